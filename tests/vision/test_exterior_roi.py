"""Region-of-interest chessboard search (``board_region``, ``detect_chessboard(roi=...)``)."""

from __future__ import annotations

import numpy as np
import pytest

from aimmcal.experiments.guidance import calibrate_ir_array
from aimmcal.simulation.ir_hall import BOARD, board_stations, ir_cameras
from aimmcal.simulation.render import ImageEffects, finish_image, render_planar
from aimmcal.transforms import apply, invert
from aimmcal.vision.camera import project
from aimmcal.vision.exterior import Chessboard, board_region, detect_chessboard


def _hall_views(seed: int, n: int):
    """The first ``n`` rendered board images of the guidance hall's cameras, with their true corners."""
    rng = np.random.default_rng(seed)
    eff = ImageEffects(blur_sigma_px=0.8, noise_sigma=0.01)
    out = []
    for cam in ir_cameras():
        for T_ws, T_sb in board_stations():
            T_cb = cam.T_camera_world @ T_ws @ T_sb
            if invert(T_cb)[2, 3] >= 0:
                continue
            img = finish_image(render_planar(cam, T_cb, BOARD.target(), background=0.1, supersample=2), eff, rng)
            out.append((img, project(cam, apply(T_ws @ T_sb, BOARD.corners)).pixels))
            if len(out) == n:
                return out
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_roi_and_whole_image_corners_agree(seed):
    found = 0
    for img, truth in _hall_views(seed, 5):
        # the full-resolution search (downscale=1), in the whole image and in the board's region
        full = detect_chessboard(img, BOARD, exhaustive=False, roi=False, downscale=1)
        part = detect_chessboard(img, BOARD, exhaustive=False, roi=True, fallback=False, downscale=1)
        if not (full.success and part.success):
            continue
        found += 1
        # same order, same corners to the detector's own jitter; both near the true projection
        assert np.abs(part.pixels - full.pixels).max() < 0.1
        assert np.sqrt(((part.pixels - full.pixels) ** 2).sum(1)).mean() < 0.05
        for det in (full, part):  # the detector's order is the board's or its reverse (180°)
            d = min(np.sqrt(((p - truth) ** 2).sum(1)).mean() for p in (det.pixels, det.pixels[::-1]))
            assert 0.0 < d < 0.15
    assert found >= 3


def test_region_contains_the_board():
    for img, truth in _hall_views(3, 4):
        u0, v0, u1, v1 = board_region(img)
        assert 0 <= u0 < u1 <= img.shape[1] and 0 <= v0 < v1 <= img.shape[0]
        assert (truth[:, 0] > u0 + 10).all() and (truth[:, 0] < u1 - 10).all()
        assert (truth[:, 1] > v0 + 10).all() and (truth[:, 1] < v1 - 10).all()
        assert (u1 - u0) * (v1 - v0) < 0.3 * img.size


def test_no_region_in_a_flat_or_tiny_image(rng):
    flat = np.clip(40 + rng.normal(0, 2.5, (480, 640)), 0, 255).astype(np.uint8)
    assert board_region(flat) is None
    assert board_region(np.zeros((40, 40), np.uint8)) is None
    # a region that is most of the image is not worth cropping
    stripes = np.tile(np.repeat(np.array([0, 255], np.uint8), 16), (480, 20))
    assert board_region(stripes) is None


def test_board_missing_from_its_region_is_not_found():
    # a region of strong contrast that holds no 9x6 board: with fallback the whole image is searched
    img = np.full((600, 800), 40, np.uint8)
    img[200:300, 300:400] = 230
    assert board_region(img) is not None
    for fallback in (True, False):
        for downscale in (1, 2):
            det = detect_chessboard(img, BOARD, exhaustive=False, fallback=fallback, downscale=downscale)
            assert (det.success, det.pixels, det.status) == (False, None, "not_found")


def test_shade_parity_matches_float_modulo(rng):
    board = Chessboard(cols=9, rows=6, square_mm=150.0, margin_mm=75.0)
    x, y = rng.uniform(-300, 1600, (2, 20000))
    i, j = np.floor(x / 150.0), np.floor(y / 150.0)
    inside = (i >= -1) & (i <= 8) & (j >= -1) & (j <= 5)
    expected = np.where(inside & ((i + j) % 2 == 0), 0.0, 1.0)
    np.testing.assert_array_equal(board.target().shade(x, y), expected)


def test_finish_image_with_and_without_gradient(rng):
    img = rng.uniform(0, 1, (64, 80))
    flat = ImageEffects(gain=0.8, offset=0.1, blur_sigma_px=0.0, noise_sigma=0.0)
    expected = np.clip(np.rint((0.8 * img + 0.1) * 255.0), 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(finish_image(img, flat, rng), expected)
    grad = ImageEffects(gain=0.8, offset=0.1, gradient=(1e-3, -2e-3), blur_sigma_px=0.0, noise_sigma=0.0)
    u = np.arange(80) - 39.5
    v = np.arange(64) - 31.5
    light = 1.0 + 1e-3 * u[None, :] - 2e-3 * v[:, None]
    expected = np.clip(np.rint((0.8 * img + 0.1) * light * 255.0), 0, 255).astype(np.uint8)
    assert np.abs(finish_image(img, grad, rng).astype(int) - expected).max() <= 1


def test_calibrate_ir_array_accuracy_two_seeds():
    cams = ir_cameras()
    for seed in (0, 1):
        cal = calibrate_ir_array(cams, np.random.default_rng(seed))
        # the downscaled search finds every rendered board (the full-resolution one: 20 of 24)
        np.testing.assert_array_equal(cal.boards_found, cal.boards_seen)
        assert cal.boards_seen.sum() == 24
        assert 0.0 < cal.position_error_mm.max() < 2.0
        assert 0.0 < cal.rotation_error_rad.max() < 0.4e-3
        assert (cal.rms_px > 0.02).all() and (cal.rms_px < 0.4).all()


def test_calibrate_ir_array_pipeline_threads_change_nothing(monkeypatch):
    """Rendering ahead and solving in threads gives the calibration of one thread, to the bit."""
    import aimmcal._threads

    cams = ir_cameras()[:3]
    threaded = calibrate_ir_array(cams, np.random.default_rng(7))
    monkeypatch.setattr(aimmcal._threads, "cpu_count", lambda: 1)
    single = calibrate_ir_array(cams, np.random.default_rng(7))
    for a, b in zip(threaded.cameras, single.cameras, strict=True):
        np.testing.assert_array_equal(a.T_world_camera, b.T_world_camera)
    np.testing.assert_array_equal(threaded.rms_px, single.rms_px)
    np.testing.assert_array_equal(threaded.boards_found, single.boards_found)
