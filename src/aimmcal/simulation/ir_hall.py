"""The simulated hall of the guidance experiment and the twin: its eight IR cameras and calibration boards.

The true cameras (:func:`ir_cameras`), the boards on their stations (:func:`board_stations`, Fig. 8) and
their rendered images (:func:`board_views`): what the IR array's exterior calibration (eq. 7) is
given in :mod:`aimmcal.experiments.guidance` and by the digital twin's ``ir_board_views`` call.
"""

from __future__ import annotations

import numpy as np

from aimmcal.simulation.render import ImageEffects, finish_image, render_planar
from aimmcal.transforms import Array, apply, from_xyz_euler, invert, translation
from aimmcal.vision.camera import Camera, look_at
from aimmcal.vision.exterior import BoardView, Chessboard

__all__ = ["BOARD", "BOARD_EFFECTS", "BOARD_TILT_DEG", "board_stations", "board_views", "ir_cameras"]

BOARD = Chessboard(cols=9, rows=6, square_mm=150.0, margin_mm=75.0)

BOARD_TILT_DEG = 45.0


def ir_cameras() -> tuple[Camera, ...]:
    """The 8 true IR cameras of the hall."""
    xy = [(300, 300), (5000, 200), (9700, 300), (9800, 5000), (9700, 9700), (5000, 9800), (300, 9700), (200, 5000)]
    cams = []
    for k, (x, y) in enumerate(xy):
        T = look_at([x, y, 4500.0], [5000.0, 5000.0, 600.0])
        cams.append(
            Camera.from_intrinsics(
                fx=1000.0, width=1280, height=1024, dist=[-0.05, 0.01, 0.0, 0.0, 0.0], T_world_camera=T, name=f"ir{k}"
            )
        )
    return tuple(cams)


def board_stations() -> tuple[tuple[Array, Array], ...]:
    """``(T_world_station, T_station_board)`` of the eight calibration boards (Fig. 8).

    Each station stands 2 m from the hall centre in the direction of one camera; its board is
    tilted 50° from horizontal, facing outward (toward that camera) and up.
    """
    out = []
    w, h = BOARD.cols * BOARD.square_mm, BOARD.rows * BOARD.square_mm
    for cam in ir_cameras():
        d = cam.centre_world[:2] - 5000.0
        yaw = float(np.arctan2(d[1], d[0]))
        c = np.array([5000.0, 5000.0]) + 2000.0 * np.array([np.cos(yaw), np.sin(yaw)])
        T_ws = from_xyz_euler([c[0], c[1], 0.0], [0.0, 0.0, yaw])  # station x points outward
        # board: its printed face looks along f = sin(50°) x_s + cos(50°) z_s (outward, up);
        # z_board = -f, x_board = y_s, y_board = z_board × x_board
        tilt = np.radians(BOARD_TILT_DEG)
        zb = -np.array([np.sin(tilt), 0.0, np.cos(tilt)])
        xb = np.array([0.0, 1.0, 0.0])
        R = np.eye(4)
        R[:3, 0], R[:3, 1], R[:3, 2] = xb, np.cross(zb, xb), zb
        T_sb = translation([0.0, 0.0, 1300.0]) @ R @ translation([-w / 2, -h / 2, 0.0])
        out.append((T_ws, T_sb))
    return tuple(out)


def _board_renders(camera: Camera, max_view_angle: float) -> list[tuple[Array, Array, Array]]:
    """The ideal images ``(image, T_world_station, T_station_board)`` of the boards ``camera`` sees (no noise)."""
    target = BOARD.target()
    out = []
    for T_ws, T_sb in board_stations():
        T_cb = camera.T_camera_world @ T_ws @ T_sb
        if invert(T_cb)[2, 3] >= 0:  # the camera sees the back of this board: nothing to render
            continue
        corners_cam = apply(T_cb, BOARD.corners)
        if not (corners_cam[:, 2] > 0).all():
            continue
        view = corners_cam.mean(axis=0)
        if np.arccos(view @ T_cb[:3, 2] / np.linalg.norm(view)) > max_view_angle:
            continue  # too oblique to be worth detecting
        out.append((render_planar(camera, T_cb, target, background=0.1, supersample=2), T_ws, T_sb))
    return out


def _finished(renders: list[tuple[Array, Array, Array]], eff: ImageEffects, rng: np.random.Generator) -> list[BoardView]:
    return [BoardView(finish_image(img, eff, rng), BOARD, T_ws, T_sb) for img, T_ws, T_sb in renders]


#: Lens effects of the IR cameras' board images: blur σ = 0.8 px, noise σ = 0.01.
BOARD_EFFECTS = ImageEffects(blur_sigma_px=0.8, noise_sigma=0.01)


def board_views(
    camera: Camera,
    rng: np.random.Generator,
    *,
    effects: ImageEffects | None = None,
    max_view_angle: float = np.radians(50.0),
) -> list[BoardView]:
    """The hall's boards rendered in ``camera`` (true pose), skipping those seen from behind or too obliquely.

    A board is rendered when all its corners are in front of the camera and the angle between the
    viewing direction (to the corners' centroid) and the board normal is at most ``max_view_angle``;
    lens effects ``effects`` (default :data:`BOARD_EFFECTS`), 2×2 samples per pixel.
    """
    return _finished(_board_renders(camera, max_view_angle), effects or BOARD_EFFECTS, rng)
