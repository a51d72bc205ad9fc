"""The monitor's re-measured reference: the monuments' scale, the re-measured network against the twin's
stands, the stations' pose covariance counted twice, the anchor's follow-up updates."""

from types import SimpleNamespace

import numpy as np
import pytest

from aimmcal.errors import AimmcalError
from aimmcal.kinematics import kuka_kr500
from aimmcal.transforms import from_xyz_euler
from aimmcal.workflow.monitor import MonitorOptions, check_measurements, monument_scale, station_pose_component

MONUMENTS = np.array([[500.0, 500.0, 0.0], [9500.0, 500.0, 0.0], [500.0, 9500.0, 0.0], [5000.0, 5000.0, 3000.0]])


def _net(points, ids):
    """What :func:`monument_scale` reads of a network: the reference station's points by id."""
    return SimpleNamespace(reference="A", solutions={"A": SimpleNamespace(point_ids=tuple(ids), point_positions=points)})


@pytest.mark.parametrize("ppm", [-8.35, 0.0, 3.0])
def test_monument_scale_of_a_scaled_moved_frame_is_the_scale(ppm):
    T = from_xyz_euler([120.0, -40.0, 7.0], [0.01, -0.02, 0.3])
    frame = (1 + 1e-6 * ppm) * (MONUMENTS @ T[:3, :3].T + T[:3, 3])  # a gauge frame: moved, then scaled
    pts = np.vstack([frame, np.ones((2, 3))])
    k = monument_scale(_net(pts, ["M1", "M2", "M3", "M4", "C1", "C2"]), MONUMENTS)
    assert k == pytest.approx(1 + 1e-6 * ppm, abs=1e-12)


def test_monument_scale_is_the_least_squares_ratio_of_the_pairs(rng):
    noisy = MONUMENTS + rng.normal(0.0, 0.005, MONUMENTS.shape)
    pairs = [(i, j) for i in range(4) for j in range(i + 1, 4)]
    d = np.array([np.linalg.norm(MONUMENTS[i] - MONUMENTS[j]) for i, j in pairs])
    d_hat = np.array([np.linalg.norm(noisy[i] - noisy[j]) for i, j in pairs])
    k_ls = np.linalg.lstsq(d[:, None], d_hat, rcond=None)[0][0]  # the fit through the origin
    assert monument_scale(_net(noisy, ["M1", "M2", "M3", "M4"]), MONUMENTS) == pytest.approx(k_ls, rel=1e-14)


def test_monument_scale_needs_two_monuments():
    with pytest.raises(AimmcalError, match="read 1 monuments, a scale needs >= 2"):
        monument_scale(_net(MONUMENTS[:1], ["M1"]), MONUMENTS)


def _measurement(station, q, pose, sensor):
    from aimmcal.workflow.online import StationMeasurement

    C = pose + sensor
    return StationMeasurement(station, 0, q, np.zeros(3), C, 0, "ok", "", {"station_pose": pose, "sensor_readings": sensor})


def test_station_pose_component_is_shared_by_a_station_and_counted_again_when_remeasured():
    m = kuka_kr500()
    q = np.deg2rad([[10.0, 20.0, 5.0, 30.0, 40.0, 50.0], [-15.0, 25.0, 10.0, 0.0, 30.0, 20.0], [5.0, 30.0, 0.0, 10.0, 20.0, 0.0]])
    A, B = np.diag([4e-5, 5e-5, 9e-5]), np.diag([1e-5, 2e-5, 3e-5])
    ms = [_measurement("BS1", q[0], A, 1e-6 * np.eye(3)), _measurement("BS2", q[1], B, 1e-6 * np.eye(3))]
    ms.append(_measurement("BS1", q[2], A, 1e-6 * np.eye(3)))
    C = station_pose_component(ms)
    blocks = C.reshape(3, 3, 3, 3)
    for i, j in [(0, 0), (0, 2), (2, 0), (2, 2)]:
        np.testing.assert_array_equal(blocks[i, :, j, :], A)
    np.testing.assert_array_equal(blocks[1, :, 1, :], B)
    for i, j in [(0, 1), (1, 0), (1, 2), (2, 1)]:
        np.testing.assert_array_equal(blocks[i, :, j, :], 0.0)
    theta = {"station": 1.7}
    once = check_measurements(ms, m, 10e-6, theta)
    twice = check_measurements(ms, m, 10e-6, theta, remeasured=True)
    np.testing.assert_allclose(twice.covariance_mm2 - once.covariance_mm2, 1.7 * C, rtol=0, atol=1e-18)


def test_monument_scale_takes_two_monuments_and_the_ones_read():
    # two monuments are enough (one pair); a monument the station did not read is left out
    two = 1.000004 * MONUMENTS[:2]
    assert monument_scale(_net(two, ["M1", "M2"]), MONUMENTS) == pytest.approx(1.000004, abs=1e-12)
    three = 0.999998 * MONUMENTS[[0, 2, 3]]
    assert monument_scale(_net(three, ["M1", "M3", "M4"]), MONUMENTS) == pytest.approx(0.999998, abs=1e-12)


def test_check_covariance_is_the_weighted_components_the_inadequacy_and_the_pose_again(rng):
    from aimmcal.kinematics import joint_jacobian
    from aimmcal.workflow.online import StationMeasurement

    m = kuka_kr500()
    q = np.deg2rad(rng.uniform([-30, 10, -20, -40, 20, -60], [30, 50, 20, 40, 60, 60], (5, 6)))
    poses = {"BS1": np.diag([4e-5, 5e-5, 9e-5]), "BS2": np.diag([1e-5, 2e-5, 3e-5]), "BS3": np.diag([7e-5, 1e-5, 2e-5])}
    names = ["BS1", "BS2", "BS3", "BS1", "BS3"]
    target = np.diag([2e-6, 3e-6, 5e-6])
    ms = []
    for i, n in enumerate(names):
        parts = {"station_pose": poses[n], "sensor_readings": (1 + i) * 1e-6 * np.eye(3), "target_geometry": target}
        ms.append(StationMeasurement(n, 0, q[i], np.zeros(3), poses[n], 0, "ok", "", parts))
    # written out: θ_station (stations' pose blocks within a station) + θ_sensor (own blocks) + target
    # (shared by all, θ 1) + arm σ² J Jᵀ (own blocks, never scaled) + σ_m² I
    _, J = joint_jacobian(m, q)
    expected = np.zeros((5, 3, 5, 3))
    for i, a in enumerate(names):
        expected[i, :, i, :] += 0.6 * (1 + i) * 1e-6 * np.eye(3) + (10e-6) ** 2 * J[i, :3] @ J[i, :3].T
        for j, b in enumerate(names):
            expected[i, :, j, :] += target + (1.7 * poses[a] if a == b else 0.0)
    expected = expected.reshape(15, 15) + 0.002 * np.eye(15)
    theta = {"station": 1.7, "sensor": 0.6}
    got = check_measurements(ms, m, 10e-6, theta, inadequacy_mm2=0.002)
    np.testing.assert_allclose(got.covariance_mm2, expected, rtol=1e-12, atol=1e-18)
    # σ per measurement: the root of its own three diagonal entries' mean
    np.testing.assert_allclose(got.sigma_mm, np.sqrt(np.diagonal(expected).reshape(5, 3).mean(axis=1)), rtol=1e-12)
    # three stations: each station's pose shared within it only
    P = station_pose_component(ms).reshape(5, 3, 5, 3)
    for i, a in enumerate(names):
        for j, b in enumerate(names):
            np.testing.assert_array_equal(P[i, :, j, :], poses[a] if a == b else 0.0)
    again = check_measurements(ms, m, 10e-6, theta, inadequacy_mm2=0.002, remeasured=True)
    np.testing.assert_allclose(again.covariance_mm2, expected + 1.7 * P.reshape(15, 15), rtol=1e-12, atol=1e-18)
    # without a re-weighting every component at its stated scale, the pose counted once more
    plain = check_measurements(ms, m, 10e-6, remeasured=True).covariance_mm2
    stated = check_measurements(ms, m, 10e-6, {"station": 1.0, "sensor": 1.0, "target": 1.0}).covariance_mm2
    np.testing.assert_allclose(plain, stated + P.reshape(15, 15), rtol=1e-12, atol=1e-18)


def test_monitor_options_reject_a_negative_remeasure_interval():
    assert MonitorOptions().remeasure_every == 1
    with pytest.raises(AimmcalError, match="remeasure_every must be >= 0"):
        MonitorOptions(remeasure_every=-1)


# Measured (this test's body, printed, seeds 0-2; ShiftTwin at 120 min, thermal-gradient 8.7 K from
# then, re-measured 4 h later): the re-measured stations' mean z error (mm) against the twin's stands, the
# calibration-time network's, and the scale removed (ppm, the air's -0.96 ppm/K x 8.7 K = -8.35 ppm and
# the trackers' drawn weather-data errors).
REMEASURED = {0: (-0.0131, -0.1060, -4.81), 1: (0.0218, -0.1039, -10.19), 2: (-0.0126, -0.1105, -8.42)}


@pytest.mark.parametrize("seed", sorted(REMEASURED))
def test_the_remeasured_network_follows_the_stands_and_removes_the_air_scale(seed):
    from dataclasses import replace

    from aimmcal.simulation.shift import ShiftTwin, hall_profile
    from aimmcal.simulation.workshop import load_workshop_and_simulation
    from aimmcal.workflow.monitor import remeasured_network
    from aimmcal.workflow.stages.network import network_stage

    ws, sim = load_workshop_and_simulation(None)
    ws = replace(ws, workstations=ws.workstations[:1])
    twin = ShiftTwin(ws, sim, seed)
    devices = twin.devices()
    cal = network_stage(ws, devices).calibration
    k0 = monument_scale(cal, ws.monuments)
    twin.minutes = 120.0
    twin.hall = hall_profile("thermal-gradient", 8, 120.0, twin.budget.arm.warmup_minutes, np.random.default_rng(0), onset_h=0.0)
    twin.minutes = 360.0
    net, k = remeasured_network(ws, devices, k0)
    names = [s.name for s in ws.stations]
    z_true = np.array([twin.T_world_station(n)[2, 3] for n in names])
    err_new = float(np.mean([net.T_world_station[n].T[2, 3] for n in names] - z_true))
    err_cal = float(np.mean([cal.T_world_station[n].T[2, 3] for n in names] - z_true))
    new, old, ppm = REMEASURED[seed]
    assert err_new == pytest.approx(new, abs=0.005) and abs(err_new) < 0.035
    assert err_cal == pytest.approx(old, abs=0.005) and err_cal < -0.09  # the stands rose 0.111 mm
    assert 1e6 * (k - 1) == pytest.approx(ppm, abs=0.2)
