"""Cameras known to their calibration uncertainty, mountings to their tolerance; the IR fix they give."""

import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.experiments.guidance import BALLS_PLATFORM, T_PLATFORM_BASE
from aimmcal.simulation.camera_errors import (
    CCD_MOUNTING_TOLERANCE,
    IntrinsicsUncertainty,
    MountingTolerance,
    draw_intrinsics,
    draw_mounting,
    exterior_from_points,
    ir_platform_error,
)
from aimmcal.simulation.ir_hall import BOARD, board_stations, ir_cameras
from aimmcal.transforms import apply, as_xyz_euler, from_xyz_euler, invert
from aimmcal.vision.camera import Camera, project
from aimmcal.vision.ir_array import PlatformMarkers

EXACT = IntrinsicsUncertainty(0.0, 0.0, (0.0,) * 5)


def test_drawn_intrinsics_have_the_stated_uncertainty(rng):
    cam = Camera.from_intrinsics(fx=1000.0, fy=1010.0, width=1280, height=1024, dist=[-0.05, 0.01, 0, 0, 0])
    u = IntrinsicsUncertainty(focal_rel=0.003, principal_point_px=0.5, distortion=(0.002, 0.005, 2e-4, 1e-4, 0.0))
    draws = [draw_intrinsics(cam, rng, u) for _ in range(3000)]
    K = np.array([d.K for d in draws])
    D = np.array([d.dist for d in draws])
    # sd of a sample sd from 3000 draws: 1.3 %
    assert np.std(K[:, 0, 0] / 1000.0) == pytest.approx(0.003, rel=0.06)
    assert np.std(K[:, 1, 1] / 1010.0) == pytest.approx(0.003, rel=0.06)
    np.testing.assert_allclose(K[:, :2, 2].std(axis=0), 0.5, rtol=0.06)
    np.testing.assert_allclose(D.std(axis=0)[:4], [0.002, 0.005, 2e-4, 1e-4], rtol=0.06)
    assert D[:, 4].std() == 0.0
    assert (np.abs(D.mean(axis=0) - cam.dist) <= 4 * np.array([0.002, 0.005, 2e-4, 1e-4, 0.0]) / np.sqrt(3000)).all()
    assert draws[0].name == cam.name and np.array_equal(draws[0].T_world_camera, cam.T_world_camera)
    same = draw_intrinsics(cam, rng, EXACT)
    np.testing.assert_array_equal(same.K, cam.K)
    np.testing.assert_array_equal(same.dist, cam.dist)


def test_drawn_mountings_have_the_stated_tolerance(rng):
    T0 = from_xyz_euler([0.0, 0.0, -300.0], [0.0, 0.0, 0.3])
    tol = MountingTolerance(0.5, np.deg2rad(0.2))
    d = np.array([invert(T0) @ draw_mounting(T0, tol, rng) for _ in range(4000)])  # error in the mounted frame
    xyz, ang = as_xyz_euler(d)
    np.testing.assert_allclose(xyz.std(axis=0), 0.25, rtol=0.05)
    np.testing.assert_allclose(ang.std(axis=0), np.deg2rad(0.1), rtol=0.05)
    np.testing.assert_allclose(draw_mounting(T0, MountingTolerance(0.0, 0.0), rng), T0, atol=1e-15)
    assert CCD_MOUNTING_TOLERANCE.position_mm == 0.5  # ISO 2768-m, 120-400 mm


def calibration_points():
    return np.concatenate([apply(T_ws @ T_sb, BOARD.corners) for T_ws, T_sb in board_stations()])


def test_exterior_from_points_recovers_an_exact_pose():
    cam = ir_cameras()[3]
    P = calibration_points()
    pr = project(cam, P)
    uv = np.where(pr.in_image[:, None], pr.pixels, np.nan)
    est = exterior_from_points(cam.with_pose(np.eye(4)), P, uv)
    np.testing.assert_allclose(est.T_world_camera, cam.T_world_camera, atol=1e-6)
    with pytest.raises(DataError, match="camera sees 5 calibration points, need >= 6"):
        exterior_from_points(cam, P[:5], uv[:5] * 0 + 100.0)
    with pytest.raises(DataError, match="10 points but 9 pixels"):
        exterior_from_points(cam, P[:10], uv[:9])


def test_ir_platform_error_from_intrinsics_uncertainty():
    cams = ir_cameras()
    mk = PlatformMarkers(BALLS_PLATFORM, T_PLATFORM_BASE)
    P = calibration_points()
    rng = np.random.default_rng(3)
    Tp = np.stack(
        [
            from_xyz_euler([x, y, 0.0], [0.0, 0.0, a])
            for x, y, a in zip(rng.uniform(3500, 6500, 4), rng.uniform(3500, 6500, 4), rng.uniform(-3, 3, 4), strict=True)
        ]
    )
    exact = ir_platform_error(cams, mk, Tp, P, np.random.default_rng(1), intrinsics=EXACT, trials=8)
    real = ir_platform_error(cams, mk, Tp, P, np.random.default_rng(1), trials=8)
    assert exact.located.all() and real.located.all() and exact.success and real.success
    # a 0.2 % focal error moves each PnP camera along its axis by ~0.2 % of the ~5 m to the boards
    d = np.mean([np.linalg.norm(P.mean(axis=0) - c.centre_world) for c in cams])
    assert 0.5 * 0.002 * d < real.camera_position_error_mm.mean() < 3 * 0.002 * d
    assert exact.camera_position_error_mm.mean() < 0.1 * real.camera_position_error_mm.mean()
    # the platform fix stays at the mm level: PnP on boards near the platform absorbs most of it
    assert 0.2 < exact.mean_mm < 3.0 and 0.2 < real.mean_mm < 5.0
    assert np.isfinite(real.base_error_mm).all() and real.rotation_error_rad.max() < np.deg2rad(0.5)
    with pytest.raises(DataError, match="trials must be >= 1"):
        ir_platform_error(cams, mk, Tp, P, rng, trials=0)


def test_error_paths():
    with pytest.raises(DataError, match="uncertainties must be finite and >= 0"):
        IntrinsicsUncertainty(focal_rel=-0.1)
    with pytest.raises(DataError, match="uncertainties must be finite and >= 0"):
        IntrinsicsUncertainty(distortion=(0.1, 0.1))
    with pytest.raises(DataError, match="tolerances must be finite and >= 0"):
        MountingTolerance(-1.0, 0.0)
    with pytest.raises(DataError, match="coverage_factor must be > 0"):
        MountingTolerance(1.0, 0.0, coverage_factor=0.0)
