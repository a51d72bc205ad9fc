"""Chessboard search in a downscaled copy with corner refinement on the full image (``downscale``)."""

from __future__ import annotations

import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.simulation.ir_hall import BOARD as HALL_BOARD
from aimmcal.simulation.ir_hall import board_views, ir_cameras
from aimmcal.simulation.render import ImageEffects, finish_image, render_planar
from aimmcal.transforms import apply, from_xyz_euler, translation
from aimmcal.vision.camera import Camera, project
from aimmcal.vision.exterior import Chessboard, detect_chessboard

BOARD = Chessboard(cols=9, rows=6, square_mm=60.0, margin_mm=30.0)
CAM = Camera.from_intrinsics(fx=1000, width=1280, height=1024, dist=[-0.05, 0.01, 0, 0, 0], name="cam")
EFFECTS = ImageEffects(blur_sigma_px=0.8, noise_sigma=0.01)


def _error(pixels, truth):
    """Mean corner distance (px) to the true projections, in the board's order or its reverse (180°)."""
    return min(np.sqrt(((p - truth) ** 2).sum(1)).mean() for p in (pixels, pixels[::-1]))


def _random_view(rng, square_px, supersample=6):
    """A rendered board whose squares are ~``square_px`` pixels, tilted up to 40°, and its true corners."""
    dist = BOARD.square_mm * CAM.K[0, 0] / square_px
    ang = rng.uniform(-0.7, 0.7, 3)
    ang[2] = rng.uniform(-np.pi, np.pi)
    centre = [rng.uniform(-0.3, 0.3) * dist, rng.uniform(-0.25, 0.25) * dist, dist]
    T = from_xyz_euler(centre, ang) @ translation([-4 * BOARD.square_mm, -2.5 * BOARD.square_mm, 0.0])
    img = finish_image(render_planar(CAM, T, BOARD.target(), background=0.1, supersample=supersample), EFFECTS, rng)
    return img, project(CAM, apply(T, BOARD.corners)).pixels


def test_downscaled_corners_match_true_projections():
    # finely rendered boards (6x6 samples per pixel), so the error is the detector's, not the renderer's aliasing
    rng = np.random.default_rng(12)
    new, old = [], []
    for _ in range(8):
        img, truth = _random_view(rng, rng.uniform(18.0, 40.0))
        det = detect_chessboard(img, BOARD, exhaustive=False)
        assert det.success and det.pixels.shape == (54, 2)
        new.append(_error(det.pixels, truth))
        ref = detect_chessboard(img, BOARD, exhaustive=False, downscale=1)
        if ref.success:
            old.append(_error(ref.pixels, truth))
    new_a = np.array(new)
    # measured: mean 0.026 px, worst view 0.043 px; the full-resolution search: mean 0.07 px
    assert 0.005 < new_a.mean() < 0.04
    assert new_a.max() < 0.08
    assert len(old) >= 6 and new_a.mean() < np.mean(old)


def test_hall_boards_all_found_and_near_the_truth():
    # the guidance hall's boards as calibrate_ir_array renders them (2x2 samples per pixel: its aliasing
    # of ~0.1 px dominates both searches' errors)
    rng = np.random.default_rng(3)
    new, old, missed_old = [], [], 0
    for cam in ir_cameras()[:4]:
        for view in board_views(cam, rng):
            img, truth = view.image, project(cam, apply(view.T_world_board, HALL_BOARD.corners)).pixels
            det = detect_chessboard(img, HALL_BOARD, exhaustive=False, fallback=False)
            assert det.success
            new.append(_error(det.pixels, truth))
            ref = detect_chessboard(img, HALL_BOARD, exhaustive=False, fallback=False, downscale=1)
            if ref.success:
                old.append(_error(ref.pixels, truth))
            else:
                missed_old += 1
    # measured: 12 boards, mean 0.089 px (worst 0.19); the full-resolution search found 10, mean 0.098 px
    assert len(new) == 12 and 0.02 < np.mean(new) < 0.12 and max(new) < 0.25
    assert missed_old >= 1 and np.mean(new) < np.mean(old) + 0.02


def test_small_squares_fall_back_to_full_resolution(rng):
    # squares of ~7.5 px (3.7 px in the downscaled copy): found only by the full-resolution search
    T = from_xyz_euler([0.0, 0.0, 8000.0], [0.3, -0.2, 0.1]) @ translation([-240.0, -150.0, 0.0])
    img = finish_image(render_planar(CAM, T, BOARD.target(), background=0.1, supersample=4), EFFECTS, rng)
    truth = project(CAM, apply(T, BOARD.corners)).pixels
    det = detect_chessboard(img, BOARD, exhaustive=False)
    ref = detect_chessboard(img, BOARD, exhaustive=False, downscale=1)
    assert det.success and ref.success
    np.testing.assert_array_equal(det.pixels, ref.pixels)
    assert 0.0 < _error(det.pixels, truth) < 0.3


@pytest.mark.parametrize("downscale", [0, 1.5, -2])
def test_bad_downscale_rejected(downscale):
    with pytest.raises(DataError, match="downscale must be an integer >= 1"):
        detect_chessboard(np.zeros((600, 800), np.uint8), BOARD, downscale=downscale)
