"""Cameras: projection against an independent pinhole + Brown–Conrady formula, conventions, errors."""

from __future__ import annotations

import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.testing import assert_transform
from aimmcal.transforms import apply, from_xyz_euler, invert
from aimmcal.vision.camera import Camera, look_at, normalized_rays, project


def _reference_project(K, dist, T_camera_world, p):
    """OpenCV's model written out: pinhole, radial k1 k2 k3, tangential p1 p2."""
    pc = apply(T_camera_world, p)
    x, y = pc[..., 0] / pc[..., 2], pc[..., 1] / pc[..., 2]
    k1, k2, p1, p2, k3 = dist
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=-1)


@pytest.fixture
def cam() -> Camera:
    T = from_xyz_euler([100.0, -50.0, 2000.0], [np.pi + 0.1, -0.05, 0.3])
    return Camera.from_intrinsics(
        fx=1200, fy=1190, cx=650, cy=500, width=1280, height=1024, dist=[-0.08, 0.02, 0.001, -0.0007, 0.003], T_world_camera=T
    )


def test_projection_matches_reference_formula(cam, rng):
    pc = np.stack([rng.uniform(-600, 600, 200), rng.uniform(-450, 450, 200), rng.uniform(1500, 2500, 200)], 1)
    pw = apply(cam.T_world_camera, pc)
    pr = project(cam, pw)
    ref = _reference_project(cam.K, cam.dist, cam.T_camera_world, pw)
    ok = pr.in_image
    assert ok.mean() > 0.5
    np.testing.assert_allclose(pr.pixels[ok], ref[ok], atol=1e-6)
    np.testing.assert_allclose(pr.depth, pc[:, 2], atol=1e-9)


def test_batch_shape_and_behind_camera(cam):
    p = np.zeros((2, 3, 3))
    p[...] = apply(cam.T_world_camera, [0.0, 0.0, 1000.0])
    p[1, 2] = apply(cam.T_world_camera, [0.0, 0.0, -1000.0])  # behind
    pr = project(cam, p)
    assert pr.pixels.shape == (2, 3, 2) and pr.in_image.shape == (2, 3)
    assert not pr.in_image[1, 2] and np.isnan(pr.pixels[1, 2]).all()
    np.testing.assert_allclose(pr.pixels[0, 0], cam.K[:2, 2], atol=1e-9)


def test_far_off_axis_point_is_not_folded_into_the_image():
    cam = Camera.from_intrinsics(fx=500, width=640, height=480, dist=[-0.4, 0.0, 0, 0, 0])
    # far outside the field the cubic radial model folds back toward the centre
    pr = project(cam, [[3000.0, 0.0, 1000.0]])
    assert not pr.in_image[0]


def test_rays_invert_projection(cam, rng):
    uv = np.stack([rng.uniform(0, 1279, 50), rng.uniform(0, 1023, 50)], 1)
    rays = normalized_rays(cam, uv)
    pw = apply(cam.T_world_camera, rays * 1800.0)
    np.testing.assert_allclose(project(cam, pw).pixels, uv, atol=1e-6)


def test_look_at_is_opencv_frame():
    T = look_at([0.0, -1000.0, 500.0], [0.0, 0.0, 500.0])
    cam = Camera.from_intrinsics(fx=800, width=640, height=480, T_world_camera=T)
    R = T[:3, :3]
    assert_transform(T, atol=1e-12)
    np.testing.assert_allclose(R[:, 2], [0, 1, 0], atol=1e-12)  # z forward
    # a point above the target (world +z) appears above the centre (smaller v: y is down)
    uv = project(cam, [[0.0, 0.0, 600.0]]).pixels[0]
    assert uv[1] < cam.K[1, 2]
    # a point to the right (world +x when looking along +y with z up) has larger u
    assert project(cam, [[100.0, 0.0, 500.0]]).pixels[0, 0] > cam.K[0, 2]
    np.testing.assert_allclose(invert(cam.T_camera_world), T, atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"fx": -1.0}, "fx, fy > 0"),
        ({"dist": [0.1, 0.2]}, "5 finite numbers"),
        ({"width": 0}, "image size must be from 1"),
        ({"T_world_camera": np.diag([1.0, 1.0, 2.0, 1.0])}, "not orthonormal"),
    ],
)
def test_camera_validation(kwargs, match):
    args = {"fx": 1000.0, "width": 640, "height": 480} | kwargs
    with pytest.raises(DataError, match=match):
        Camera.from_intrinsics(**args)


def test_look_at_errors():
    with pytest.raises(DataError, match="coincide"):
        look_at([1, 2, 3], [1, 2, 3])
    with pytest.raises(DataError, match="parallel"):
        look_at([0, 0, 0], [0, 0, 5])
