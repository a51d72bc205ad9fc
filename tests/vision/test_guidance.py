"""Guidance loop with a stand-in arm: convergence, explicit failures, the measurable box."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.simulation.vision import MeasurableBox, SimulatedCell
from aimmcal.testing import assert_rotation
from aimmcal.transforms import as_xyz_euler, from_xyz_euler, invert, rotation_angle, translation
from aimmcal.vision.camera import Camera
from aimmcal.vision.guidance import GuidancePlan, guide_to_station, rotation_between
from aimmcal.vision.marker import RingMarker

CCD = Camera.from_intrinsics(fx=2400.0, width=1920, height=1200, dist=[-0.08, 0.05, 0.0005, -0.0003, 0.0])
GOAL = translation([0.0, 0.0, 65.5])
T_STATION_CAMERA = translation([0.0, 0.0, -300.0])
T_TCP_TARGET = translation([0.0, 0.0, -150.0])
T_TARGET_MARKER = translation([0.0, 0.0, -15.0])
T_WORLD_STATION = from_xyz_euler([2500.0, 800.0, 1200.0], [np.pi, 0.0, 0.3])
T_WORLD_BASE = from_xyz_euler([1000.0, 500.0, 500.0], [0.0, 0.0, 0.2])


@dataclass(frozen=True)
class StandInArm:
    """A 6-DoF 'Cartesian' arm: q = (x, y, z, rx, ry, rz) of the TCP in the base frame."""

    T_world_base: np.ndarray

    def tcp(self, q):
        return self.T_world_base @ from_xyz_euler(q[:3], q[3:])

    def solve(self, T_world_tcp, q0):
        xyz, ang = as_xyz_euler(invert(self.T_world_base) @ T_world_tcp)
        return np.concatenate([xyz, ang]), True


def true_tcp(q, T_world_base_true):
    """The physical arm: 0.1 % scale error, joint offsets, a tool offset (a few mm in all)."""
    q = np.asarray(q, dtype=float)
    T = T_world_base_true @ from_xyz_euler(q[:3] * 1.001, q[3:] + [2e-4, -3e-4, 5e-4])
    return T @ translation([0.8, -0.5, 0.6])


def _setup(base_error_mm, rng, **plan_kw):
    true_base = from_xyz_euler(rng.normal(0, 1, 3) * base_error_mm / np.sqrt(3), rng.normal(0, 1e-3, 3)) @ T_WORLD_BASE
    plan = GuidancePlan(T_WORLD_STATION, T_STATION_CAMERA, GOAL, T_TCP_TARGET, T_TARGET_MARKER, **plan_kw)
    cell = SimulatedCell(
        true_tcp=partial(true_tcp, T_world_base_true=true_base),
        T_world_station=T_WORLD_STATION,
        T_station_camera=from_xyz_euler([0.05, -0.05, 0.1], [1e-4, 0.0, -1e-4]) @ T_STATION_CAMERA,
        T_tcp_target=T_TCP_TARGET,
        T_target_marker=T_TARGET_MARKER,
        camera=CCD,
        marker=RingMarker(),
        in_range=MeasurableBox(GOAL),
    )
    goal_tcp = T_WORLD_STATION @ GOAL @ invert(T_TCP_TARGET)
    q0 = np.concatenate(as_xyz_euler(invert(T_WORLD_BASE) @ goal_tcp))
    return StandInArm(T_WORLD_BASE), cell, plan, q0


@pytest.mark.parametrize("base_error_mm", [5.0, 20.0])
def test_guidance_reaches_the_measurable_volume(base_error_mm, rng):
    arm, cell, plan, q0 = _setup(base_error_mm, rng)
    res = guide_to_station(arm, partial(cell.read, rng=rng), plan, q0)
    assert res.success and res.status == "in_range", res.message
    assert 1 <= res.corrections <= 3
    assert res.station_in_range[-1] and not res.station_in_range[0]  # the first stop is the standoff
    final = cell.T_station_target(res.q[-1])
    assert np.linalg.norm(final[:3, 3] - GOAL[:3, 3]) < 1.0
    # the CCD's reports (in the world) match the true marker to a fraction of a mm
    for q, m in zip(res.q, res.marker_world, strict=True):
        assert np.linalg.norm(m - cell.T_world_marker(q)[:3, 3]) < 0.5


def test_rendered_ccd_path_also_converges(rng):
    arm, cell, plan, q0 = _setup(10.0, rng)
    cell = SimulatedCell(**{**cell.__dict__, "render": True})
    res = guide_to_station(arm, partial(cell.read, rng=rng), plan, q0, max_corrections=3)
    assert res.success, res.message


def test_marker_out_of_view_is_an_explicit_failure(rng):
    arm, cell, plan, q0 = _setup(0.0, rng)
    far = SimulatedCell(**{**cell.__dict__, "true_tcp": lambda q: translation([250.0, 0.0, 0.0]) @ cell.true_tcp(q)})
    res = guide_to_station(arm, partial(far.read, rng=rng), plan, q0)
    assert not res.success and res.status in {"marker_not_found", "marker_partly_out_of_view"}
    assert res.corrections == 0 and np.isnan(res.marker_world[0]).all()


def test_ik_failure_and_correction_budget(rng):
    arm, cell, plan, q0 = _setup(5.0, rng)

    class Unreachable(StandInArm):
        def solve(self, T_world_tcp, q0):
            return np.asarray(q0), False

    res = guide_to_station(Unreachable(T_WORLD_BASE), partial(cell.read, rng=rng), plan, q0)
    assert not res.success and res.status == "ik_failed" and res.q.shape == (0, 6)
    res = guide_to_station(arm, partial(cell.read, rng=rng), plan, q0, max_corrections=0)
    assert not res.success and res.status == "max_corrections"
    with pytest.raises(DataError, match="max_corrections must be >= 0"):
        guide_to_station(arm, partial(cell.read, rng=rng), plan, q0, max_corrections=-1)


def test_measurable_box():
    box = MeasurableBox(GOAL)
    assert box(GOAL)
    assert box(translation([6.0, -6.0, 8.5]) @ GOAL)
    assert not box(translation([0.0, 7.0, 0.0]) @ GOAL)
    assert not box(GOAL @ from_xyz_euler([0, 0, 0], [0.0, 0.0, np.radians(4.0)]))


def test_rotation_between(rng):
    for _ in range(20):
        a, b = rng.normal(size=3), rng.normal(size=3)
        R = rotation_between(a, b)
        np.testing.assert_allclose(R @ (a / np.linalg.norm(a)), b / np.linalg.norm(b), atol=1e-12)
        assert_rotation(R, atol=1e-12)
        n = np.cross(a, b)
        assert rotation_angle(R) == pytest.approx(np.arctan2(np.linalg.norm(n), a @ b))
    np.testing.assert_allclose(rotation_between([0, 0, 1], [0, 0, 2]), np.eye(3))
    with pytest.raises(DataError, match="opposite vectors"):
        rotation_between([0, 0, 1], [0, 0, -1])


def test_plan_validation():
    with pytest.raises(DataError, match="approach_standoff_mm must be >= 0"):
        GuidancePlan(T_WORLD_STATION, T_STATION_CAMERA, GOAL, T_TCP_TARGET, T_TARGET_MARKER, approach_standoff_mm=-1)
    with pytest.raises(DataError, match="T_tcp_target"):
        GuidancePlan(T_WORLD_STATION, T_STATION_CAMERA, GOAL, np.eye(3), T_TARGET_MARKER)
