"""The small-array helpers of the vision hot paths give numpy's results bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from aimmcal.vision._small import cross3, hypot3, norm3
from aimmcal.vision.camera import Camera


@pytest.mark.parametrize("shape", [(1, 3), (7, 3), (288, 3), (12, 288, 3), (5000, 3)])
def test_hypot3_is_norm_along_the_last_axis(shape):
    rng = np.random.default_rng(len(shape) + shape[0])
    v = rng.normal(size=shape) * rng.uniform(0.01, 1e3, size=shape)
    ref = np.linalg.norm(v, axis=-1)
    got = hypot3(v[..., 0], v[..., 1], v[..., 2])
    assert got.tobytes() == ref.tobytes()
    # the other order of the sums differs often on such data: the check above can fail
    s = v * v
    assert (np.sqrt(s[..., 0] + (s[..., 1] + s[..., 2])) != ref).any() or ref.size < 100


def test_norm3_and_cross3_are_numpys():
    rng = np.random.default_rng(3)
    for _ in range(2000):
        a, b = rng.normal(size=3) * 10 ** rng.uniform(-3, 3), rng.normal(size=3)
        assert norm3(a) == np.linalg.norm(a)
        assert cross3(a, b).tobytes() == np.cross(a, b).tobytes()
    M = rng.normal(size=(4, 3))
    assert norm3(M[:, 1]) == np.linalg.norm(M[:, 1])  # a strided view


def test_at_origin_is_with_pose_identity():
    T = np.eye(4)
    T[:3, 3] = [100.0, -20.0, 3.0]
    cam = Camera.from_intrinsics(fx=900.0, width=640, height=480, T_world_camera=T, name="c")
    o = cam.at_origin
    assert o is cam.at_origin  # once per camera
    assert o.T_world_camera.tobytes() == np.eye(4).tobytes() and o.name == "c"
    assert o.K.tobytes() == cam.K.tobytes() and o.dist.tobytes() == cam.dist.tobytes()
    home = Camera.from_intrinsics(fx=900.0, width=640, height=480)
    assert home.at_origin is home


def test_project_many_is_project_per_camera():
    from aimmcal.simulation.ir_hall import ir_cameras
    from aimmcal.vision.camera import project, project_many

    rng = np.random.default_rng(7)
    cams = ir_cameras()
    for shape in [(1, 3), (40, 3), (5, 7, 3), (0, 3)]:
        p = rng.uniform([-2000, -2000, -500], [12000, 12000, 5000], size=shape)
        many = project_many(cams, p)
        for c, cam in enumerate(cams):
            one = project(cam, p)
            assert many.pixels[c].tobytes() == one.pixels.tobytes()
            assert many.depth[c].tobytes() == one.depth.tobytes()
            assert (many.in_image[c] == one.in_image).all()
        assert many.in_image.any() or p.size == 0


def test_observe_points_draws_as_one_draw_per_camera():
    from aimmcal.experiments.guidance import BALLS_PLATFORM
    from aimmcal.simulation.ir_hall import ir_cameras
    from aimmcal.simulation.vision import observe_points
    from aimmcal.vision.camera import project

    cams = ir_cameras()
    p = BALLS_PLATFORM + [5000.0, 5000.0, 0.0]
    r1, r2 = np.random.default_rng(4), np.random.default_rng(4)
    got = observe_points(cams, p, pixel_sigma=0.3, rng=r1)
    for c, cam in enumerate(cams):
        pr = project(cam, p)
        ref = np.where(pr.in_image[:, None], pr.pixels + r2.normal(0.0, 0.3, size=pr.pixels.shape), np.nan)
        assert got[c].tobytes() == ref.tobytes()
    assert r1.bit_generator.state == r2.bit_generator.state and np.isfinite(got).any()
