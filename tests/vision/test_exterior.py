"""Exterior calibration from rendered chessboards (eq. 7) and its failure modes."""

from __future__ import annotations

import numpy as np
import pytest

from aimmcal.errors import DataError, NotMeasurableError
from aimmcal.simulation.render import ImageEffects, finish_image, render_planar
from aimmcal.transforms import from_xyz_euler, invert, rot_z, rotation_angle
from aimmcal.vision.camera import Camera, look_at
from aimmcal.vision.exterior import BoardView, Chessboard, calibrate_exterior, detect_chessboard

BOARD = Chessboard(cols=9, rows=6, square_mm=60.0, margin_mm=30.0)
T_WORLD_STATION = from_xyz_euler([2000.0, 1000.0, 0.0], [0.0, 0.0, 0.4])
# board standing upright on the station, face toward the station's -x
T_STATION_BOARD = from_xyz_euler([0.0, -240.0, 1200.0], [np.pi / 2, 0.0, -np.pi / 2])


def _camera(T_world_camera):
    return Camera.from_intrinsics(
        fx=1400, width=1280, height=1024, dist=[-0.06, 0.02, 0, 0, 0], T_world_camera=T_world_camera, name="cam"
    )


def _view(cam, rng, T_station_board=T_STATION_BOARD):
    T_wb = T_WORLD_STATION @ T_station_board
    img = finish_image(
        render_planar(cam, cam.T_camera_world @ T_wb, BOARD.target(), background=0.1),
        ImageEffects(blur_sigma_px=0.8, noise_sigma=0.01),
        rng,
    )
    return BoardView(img, BOARD, T_WORLD_STATION, T_station_board)


def _board_centre_world(T_station_board=T_STATION_BOARD):
    return (T_WORLD_STATION @ T_station_board @ np.array([4 * 60.0, 2.5 * 60.0, 0.0, 1.0]))[:3]


def test_eq7_recovers_camera_pose(rng):
    centre = _board_centre_world()
    normal_out = -(T_WORLD_STATION @ T_STATION_BOARD)[:3, 2]  # the face looks along -z_board
    eye = centre + 2500.0 * normal_out + np.array([300.0, -200.0, 400.0])
    truth = _camera(look_at(eye, centre))
    cal = calibrate_exterior(truth.with_pose(np.eye(4)), [_view(truth, rng)])
    assert cal.success and cal.status == "ok" and cal.rms_px < 0.3
    est = cal.require(NotMeasurableError).camera.T_world_camera
    assert np.linalg.norm(est[:3, 3] - truth.T_world_camera[:3, 3]) < 5.0
    assert rotation_angle(est[:3, :3] @ truth.T_world_camera[:3, :3].T) < 2e-3
    # eq. (7) composition: T_world_camera = T_world_station · T_station_board · T_board_camera
    T_board_camera = invert(T_WORLD_STATION @ T_STATION_BOARD) @ est
    np.testing.assert_allclose(T_WORLD_STATION @ T_STATION_BOARD @ T_board_camera, est, atol=1e-9)


def test_board_rotated_half_turn_keeps_corner_order(rng):
    """A board mounted upside down gives the same camera pose once its pose is known."""
    flipped = T_STATION_BOARD @ from_xyz_euler([8 * 60.0, 5 * 60.0, 0.0], [0.0, 0.0, 0.0]) @ rot_z(np.pi)
    centre = _board_centre_world(flipped)
    normal_out = -(T_WORLD_STATION @ flipped)[:3, 2]
    truth = _camera(look_at(centre + 2000.0 * normal_out + [0.0, 0.0, 300.0], centre))
    cal = calibrate_exterior(truth.with_pose(np.eye(4)), [_view(truth, rng, flipped)])
    assert cal.success
    assert np.linalg.norm(cal.require(NotMeasurableError).camera.T_world_camera[:3, 3] - truth.T_world_camera[:3, 3]) < 5.0


def test_no_board_is_not_found():
    cam = _camera(np.eye(4))
    img = np.full((1024, 1280), 40, np.uint8)
    assert not detect_chessboard(img, BOARD, exhaustive=False).success
    cal = calibrate_exterior(cam, [BoardView(img, BOARD, T_WORLD_STATION, T_STATION_BOARD)], exhaustive=False)
    assert not cal.success and cal.status == "not_found" and cal.camera is None
    with pytest.raises(NotMeasurableError, match="no calibration board detected"):
        cal.require(NotMeasurableError)


def test_camera_behind_the_board_is_not_found(rng):
    centre = _board_centre_world()
    normal_out = -(T_WORLD_STATION @ T_STATION_BOARD)[:3, 2]
    behind = _camera(look_at(centre - 2500.0 * normal_out, centre))  # sees the plate's plain back
    cal = calibrate_exterior(behind.with_pose(np.eye(4)), [_view(behind, rng)], exhaustive=False)
    assert not cal.success and cal.status == "not_found"


@pytest.mark.parametrize(("cols", "rows"), [(8, 6), (2, 5)])
def test_symmetric_or_tiny_boards_rejected(cols, rows):
    with pytest.raises(DataError, match="one count odd and one even"):
        Chessboard(cols=cols, rows=rows)


def test_detect_rejects_colour_images():
    with pytest.raises(DataError, match="2-D uint8 image"):
        detect_chessboard(np.zeros((10, 10, 3), np.uint8), BOARD)
