"""Device replies hold what the hardware gives: tracker distances without σ, IR board images the
procedure calibrates from (eq. 7), a CCD reading computed with the nominal intrinsics."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from aimmcal.errors import DataError, NotMeasurableError
from aimmcal.experiments.guidance import calibrate_ir_array
from aimmcal.metrology.multilateration import DistanceReadings, TrackerDistances
from aimmcal.simulation.camera_errors import IntrinsicsUncertainty, draw_intrinsics
from aimmcal.simulation.ir_hall import board_views
from aimmcal.simulation.vision import MeasurableBox, SimulatedCell
from aimmcal.transforms import from_xyz_euler, translation
from aimmcal.vision.camera import Camera
from aimmcal.vision.exterior import calibrate_ir_cameras
from aimmcal.vision.marker import RingMarker
from aimmcal.workflow.workshop import default_workshop, default_workshop_dict, workshop_from_dict


def test_tracker_distances_carry_no_sigma_and_take_the_stated_one(rng):
    r = DistanceReadings.from_matrix(["T1", "T2"], ["P1", "P2", "P3"], rng.uniform(1e3, 5e3, (2, 3)), 0.007)
    reply = TrackerDistances.of(r)
    assert not hasattr(reply, "sigma")
    back = reply.with_sigma(0.007)
    for f in ("tracker_ids", "point_ids"):
        assert getattr(back, f) == getattr(r, f)
    for f in ("tracker_index", "point_index", "distance", "sigma"):
        np.testing.assert_array_equal(getattr(back, f), getattr(r, f))
    np.testing.assert_array_equal(reply.with_sigma(0.005).sigma, np.full(6, 0.005))
    with pytest.raises(DataError, match=r"reading 0 \(tracker T1, point P1\): sigma 0.0 mm"):
        reply.with_sigma(0.0)


def test_a_workshop_states_a_positive_tracker_sigma():
    d = copy.deepcopy(default_workshop_dict())
    d["network"]["distance_noise_um"] = 0.0
    with pytest.raises(DataError, match=r"ws.yaml: network.distance_noise_um: expected a value in \(0, 10000\] µm, got 0.0"):
        workshop_from_dict(d, "ws.yaml")


def test_the_procedures_eq7_equals_the_experiments_calibration():
    """Cameras solved from the board images a device gives = the experiment's render-and-solve, same stream."""
    ws = default_workshop()
    nominal = ws.ir_cameras[:2]
    true = tuple(draw_intrinsics(c, np.random.default_rng([4, i]), IntrinsicsUncertainty()) for i, c in enumerate(nominal))
    rng_a, rng_b = np.random.default_rng(11), np.random.default_rng(11)
    got = calibrate_ir_cameras(nominal, lambda i: board_views(true[i], rng_a))
    want = calibrate_ir_array(true, rng_b, nominal_cameras=nominal).cameras
    for g, w, n, t in zip(got, want, nominal, true, strict=True):
        assert g.name == n.name
        np.testing.assert_array_equal(g.K, n.K)  # solved with the nominal intrinsics
        np.testing.assert_allclose(g.T_world_camera, w.T_world_camera, atol=1e-9)
        assert 0 < np.linalg.norm(g.T_world_camera[:3, 3] - t.T_world_camera[:3, 3]) < 50.0  # an estimate


def test_a_camera_without_board_images_is_named():
    ws = default_workshop()
    with pytest.raises(NotMeasurableError, match=rf"IR camera {ws.ir_cameras[0].name}: exterior calibration failed"):
        calibrate_ir_cameras(ws.ir_cameras[:1], lambda i: [])


def _cell(reading_camera):
    true = Camera.from_intrinsics(fx=2400.0, width=1920, height=1200, dist=[-0.08, 0.05, 0.0, 0.0, 0.0])
    T_ws = from_xyz_euler([2500.0, 800.0, 1200.0], [np.pi, 0.0, 0.3])
    goal = translation([0.0, 0.0, 65.5])
    T_tcp_target = translation([0.0, 0.0, -150.0])
    T_tcp = T_ws @ goal @ np.linalg.inv(T_tcp_target)
    return SimulatedCell(
        true_tcp=lambda q: T_tcp,
        T_world_station=T_ws,
        T_station_camera=translation([0.0, 0.0, -300.0]),
        T_tcp_target=T_tcp_target,
        T_target_marker=translation([0.0, 0.0, -15.0]),
        camera=true,
        marker=RingMarker(),
        in_range=MeasurableBox(goal),
        pixel_sigma=0.0,
        reading_camera=reading_camera,
    )


def test_the_ccd_reading_uses_the_nominal_intrinsics(rng):
    q = np.zeros(6)
    exact = _cell(None)
    T_cm = exact.T_camera_marker(q)
    same = exact.read(q, rng).marker
    np.testing.assert_allclose(same.position_camera, T_cm[:3, 3], atol=1e-3)  # true intrinsics: the true pose
    nominal = Camera.from_intrinsics(fx=2400.0 * 1.01, width=1920, height=1200, dist=[-0.08, 0.05, 0.0, 0.0, 0.0])
    off = _cell(nominal).read(q, rng).marker
    assert off.success
    # a 1 % longer focal length puts the marker 1 % farther along the optical axis
    assert off.position_camera[2] / T_cm[2, 3] == pytest.approx(1.01, abs=2e-3)
