"""IR array: N-view triangulation (against cv2.triangulatePoints) and the platform pose (eq. 1)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from aimmcal.errors import DataError, NotMeasurableError
from aimmcal.simulation.vision import observe_points
from aimmcal.transforms import apply, from_xyz_euler, rotation_angle, translation
from aimmcal.vision.camera import Camera, look_at, normalized_rays
from aimmcal.vision.ir_array import PlatformMarkers, locate_platform, triangulate, view_counts

BALLS = np.array(
    [
        [-700.0, -450.0, 900.0],
        [650.0, -480.0, 1100.0],
        [700.0, 420.0, 950.0],
        [-600.0, 500.0, 1250.0],
        [50.0, -520.0, 1400.0],
        [-250.0, 300.0, 800.0],
    ]
)
MARKERS = PlatformMarkers(BALLS, translation([400.0, 0.0, 520.0]))


@pytest.fixture(scope="module")
def cameras() -> tuple[Camera, ...]:
    eyes = [(0, 0), (6000, 0), (6000, 6000), (0, 6000)]
    return tuple(
        Camera.from_intrinsics(
            fx=1000,
            width=1280,
            height=1024,
            dist=[-0.05, 0.01, 0, 0, 0],
            T_world_camera=look_at([x, y, 4000.0], [3000.0, 3000.0, 800.0]),
            name=f"ir{k}",
        )
        for k, (x, y) in enumerate(eyes)
    )


def test_two_view_dlt_matches_opencv(cameras, rng):
    pts = np.stack([rng.uniform(2000, 4000, 20), rng.uniform(2000, 4000, 20), rng.uniform(500, 1500, 20)], 1)
    uv = observe_points(cameras[:2], pts, pixel_sigma=0.5, rng=rng)
    tri = triangulate(cameras[:2], uv, iterations=0)  # linear DLT only
    Ps = []
    xy = []
    for c, cam in enumerate(cameras[:2]):
        Ps.append(cam.T_camera_world[:3, :])
        xy.append(normalized_rays(cam, uv[c])[:, :2].T)
    Xh = cv2.triangulatePoints(Ps[0], Ps[1], xy[0], xy[1])
    ref = (Xh[:3] / Xh[3]).T
    # both are the algebraic DLT; with noise they differ by row scaling and conditioning (ours
    # normalises rows and centres the world), so agree to the noise level, and exactly without
    np.testing.assert_allclose(tri.points, ref, atol=5.0)
    uv0 = observe_points(cameras[:2], pts, pixel_sigma=0.0, rng=rng)
    xy0 = [normalized_rays(cam, uv0[c])[:, :2].T for c, cam in enumerate(cameras[:2])]
    Xh0 = cv2.triangulatePoints(Ps[0], Ps[1], xy0[0], xy0[1])
    np.testing.assert_allclose(triangulate(cameras[:2], uv0, iterations=0).points, (Xh0[:3] / Xh0[3]).T, atol=1e-4)


def test_nview_refinement_recovers_points(cameras, rng):
    pts = np.stack([rng.uniform(1500, 4500, 50), rng.uniform(1500, 4500, 50), rng.uniform(500, 1500, 50)], 1)
    exact = triangulate(cameras, observe_points(cameras, pts, pixel_sigma=0.0, rng=rng))
    np.testing.assert_allclose(exact.points, pts, atol=1e-6)
    noisy = triangulate(cameras, observe_points(cameras, pts, pixel_sigma=0.3, rng=rng))
    assert noisy.triangulated.all() and (noisy.n_views == 4).all()
    err = np.linalg.norm(noisy.points - pts, axis=1)
    assert err.max() < 5.0
    # refinement does not do worse than the linear solution in reprojection
    lin = triangulate(cameras, observe_points(cameras, pts, pixel_sigma=0.3, rng=np.random.default_rng(5)), iterations=0)
    ref = triangulate(cameras, observe_points(cameras, pts, pixel_sigma=0.3, rng=np.random.default_rng(5)))
    assert np.nanmean(ref.rms_px) <= np.nanmean(lin.rms_px) + 1e-9


def test_point_seen_by_one_camera_is_not_enough(cameras, rng):
    pts = np.array([[3000.0, 3000.0, 1000.0], [3100.0, 2900.0, 900.0]])
    uv = observe_points(cameras, pts, pixel_sigma=0.2, rng=rng)
    uv[1:, 1] = np.nan  # point 1 only in camera 0
    tri = triangulate(cameras, uv)
    assert tri.triangulated.tolist() == [True, False]
    assert tri.statuses[1] == "not_enough_views" and np.isnan(tri.points[1]).all()
    assert tri.n_views.tolist() == [4, 1]


def test_tiny_baseline_is_weak_geometry(rng):
    a = Camera.from_intrinsics(fx=1000, width=1280, height=1024, T_world_camera=look_at([0, 0, 0], [0, 5000, 0]))
    b = a.with_pose(look_at([10.0, 0, 0], [10.0, 5000, 0]))
    uv = observe_points([a, b], [[0.0, 8000.0, 0.0]], pixel_sigma=0.0, rng=rng)
    tri = triangulate([a, b], uv)
    assert not tri.triangulated[0] and tri.statuses[0] == "weak_geometry"


def test_platform_pose_and_rough_base(cameras, rng):
    T_wp = from_xyz_euler([3000.0, 2800.0, 0.0], [0.0, 0.0, 0.7])
    uv = observe_points(cameras, apply(T_wp, BALLS), pixel_sigma=0.3, rng=rng)
    fix = locate_platform(cameras, uv, MARKERS)
    assert fix.success and fix.points_used.all()
    assert np.linalg.norm(fix.T_world_platform[:3, 3] - T_wp[:3, 3]) < 10.0
    assert rotation_angle(fix.T_world_platform[:3, :3] @ T_wp[:3, :3].T) < 5e-3
    # eq. (1): the rough base through the fixed mounting
    np.testing.assert_allclose(fix.require(NotMeasurableError).T_world_base, fix.T_world_platform @ MARKERS.T_platform_base)


def test_platform_not_enough_views(cameras, rng):
    T_wp = from_xyz_euler([3000.0, 2800.0, 0.0], [0.0, 0.0, 0.7])
    uv = observe_points(cameras, apply(T_wp, BALLS), pixel_sigma=0.3, rng=rng)
    uv[1:, 2:] = np.nan  # balls 2.. seen by camera 0 only
    fix = locate_platform(cameras, uv, MARKERS)
    assert not fix.success and fix.status == "not_enough_views" and fix.T_world_base is None
    with pytest.raises(NotMeasurableError, match="only 2 platform balls seen by >= 2 cameras"):
        fix.require(NotMeasurableError)


def test_platform_inconsistent_detection(cameras, rng):
    T_wp = from_xyz_euler([3000.0, 2800.0, 0.0], [0.0, 0.0, 0.7])
    pts = apply(T_wp, BALLS)
    pts[3] += [0.0, 0.0, 300.0]  # a stray reflection labelled as ball 3
    fix = locate_platform(cameras, observe_points(cameras, pts, pixel_sigma=0.3, rng=rng), MARKERS)
    assert not fix.success and fix.status == "inconsistent"


def test_coverage_counts(cameras):
    assert view_counts(cameras, [[3000.0, 3000.0, 1000.0], [3000.0, 3000.0, 99999.0]]).tolist() == [4, 0]


def test_input_errors(cameras):
    with pytest.raises(DataError, match="detections must be"):
        triangulate(cameras, np.zeros((2, 3, 2)))
    with pytest.raises(DataError, match="min_views must be >= 2"):
        triangulate(cameras, np.zeros((4, 3, 2)), min_views=1)
    with pytest.raises(DataError, match="the platform has 6 balls"):
        locate_platform(cameras, np.zeros((4, 3, 2)), MARKERS)
    with pytest.raises(DataError, match="need \\(n >= 3, 3\\) ball positions"):
        PlatformMarkers(BALLS[:2], np.eye(4))
