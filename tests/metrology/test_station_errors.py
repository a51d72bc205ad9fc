"""Base stations as built, certified and grown: sizes of the effects and honest covariances."""

from dataclasses import replace

import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.metrology.base_station import (
    EXPANSION_PER_K,
    LDS_SIGMA_MM,
    SensorReadings,
    certified_station,
    certified_target,
    design_base_station,
    locate_station,
    locate_target,
    measure_tcp,
    tcp_reading_jacobian,
)
from aimmcal.metrology.transfer import PointSet, UncertainPose
from aimmcal.simulation.stations import (
    as_built_station,
    as_built_target,
    grown_station,
    grown_target,
    simulate_sensor_readings,
)
from aimmcal.testing import assert_jacobian_matches
from aimmcal.transforms import apply, from_xyz_euler


@pytest.fixture
def design():
    return design_base_station()


def pose_near_nominal(station, rng):
    return from_xyz_euler(rng.uniform(-1, 1, 3), np.deg2rad(rng.uniform(-0.3, 0.3, 3))) @ station.T_station_target_nominal


def test_lds_default_is_the_papers_figure(design):
    assert LDS_SIGMA_MM >= 0.005  # "10 um within the full range": sigma no less than half of it
    np.testing.assert_array_equal(design[0].sigma, LDS_SIGMA_MM)


def test_as_built_offsets_have_the_tolerance_statistics(design, rng):
    st, tg = design
    tol = 0.010
    built = [as_built_station(st, tol, rng) for _ in range(300)]
    do = np.concatenate([b.origins - st.origins for b in built])
    ds = np.concatenate([b.smr_positions - st.smr_positions for b in built])
    np.testing.assert_allclose(do.std(axis=0), tol / 2, rtol=0.04)  # 3600 samples per axis
    np.testing.assert_allclose(ds.std(axis=0), tol / 2, rtol=0.08)  # 900
    ang = np.concatenate([np.arccos(np.clip(np.einsum("ki,ki->k", b.directions, st.directions), -1, 1)) for b in built])
    # angle between the beams: Rayleigh of the two transverse axes, mean sigma sqrt(pi/2), sigma = tol/100 mm / 2
    assert ang.mean() == pytest.approx(np.sqrt(np.pi / 2) * tol / 100 / 2, rel=0.04)
    np.testing.assert_allclose(np.linalg.norm(built[0].directions, axis=1), 1.0, atol=1e-12)
    assert built[0].certificate_sigma_mm == 0 and built[0].sensor_ids == st.sensor_ids
    c = certified_station(st, tol)
    assert c.certificate_sigma_mm == pytest.approx(0.005) and c.certificate_sigma_rad == pytest.approx(5e-5)
    np.testing.assert_array_equal(c.origins, st.origins)
    t = [as_built_target(tg, 0.004, rng, radius_tolerance_mm=0.002) for _ in range(500)]
    dc = np.concatenate([x.centres - tg.centres for x in t])
    dr = np.concatenate([x.radii - tg.radii for x in t])
    np.testing.assert_allclose(dc.std(axis=0), 0.002, rtol=0.06)
    assert dr.std() == pytest.approx(0.001, rel=0.06)
    ct = certified_target(tg, 0.004, radius_tolerance_mm=0.002)
    assert (ct.certificate_sigma_mm, ct.radius_sigma_mm) == (0.002, 0.001)


def test_tcp_reading_jacobian_equals_central_differences(design, rng):
    st, tg = design
    r = simulate_sensor_readings(replace(st, sigma=1e-12), tg, pose_near_nominal(st, rng), rng)
    tp = locate_target(st, tg, r)
    D, A = tcp_reading_jacobian(tg, tp)

    def tcp(dd):
        x = locate_target(st, tg, SensorReadings(r.station, r.sensor_ids, r.distance + dd, r.valid))
        return (x.pose.T @ tg.T_target_tcp)[:3, 3]

    assert_jacobian_matches(D, tcp, np.zeros(D.shape[1]), step=1e-4, atol=1e-7)
    # the existing sensor-noise covariance is the same propagation
    m = measure_tcp(st, tg, UncertainPose(np.eye(4), np.zeros((6, 6))), r)
    np.testing.assert_allclose(m.contributions["sensor_readings"], (D * st.sigma**2) @ D.T, rtol=1e-8, atol=1e-16)
    assert set(m.contributions) == {"station_pose", "sensor_readings", "station_geometry", "target_geometry"}
    np.testing.assert_array_equal(m.contributions["station_geometry"], 0.0)
    np.testing.assert_allclose(m.covariance, sum(m.contributions.values()))


def test_as_built_geometry_bias_in_the_tcp_matches_the_certificate_covariance(design):
    """The certificate uncertainty, propagated by measure_tcp, predicts the TCP bias of as-built fixtures."""
    rng = np.random.default_rng(11)
    st, tg = design
    tol_s, tol_t, tol_r = 0.010, 0.005, 0.002
    est_st = certified_station(st, tol_s)
    est_tg = certified_target(tg, tol_t, radius_tolerance_mm=tol_r)
    exact = UncertainPose(np.eye(4), np.zeros((6, 6)))
    z, err2, pred = [], [], []
    for _ in range(200):
        true_st = replace(as_built_station(st, tol_s, rng), sigma=1e-9)  # geometry errors only
        true_tg = as_built_target(tg, tol_t, rng, radius_tolerance_mm=tol_r)
        T = pose_near_nominal(st, rng)
        m = measure_tcp(est_st, est_tg, exact, simulate_sensor_readings(true_st, true_tg, T, rng))
        assert m.success
        e = m.p_world - apply(T, tg.T_target_tcp[:3, 3])
        C = m.contributions["station_geometry"] + m.contributions["target_geometry"]
        z.append(e @ np.linalg.solve(C, e))
        err2.append(e @ e)
        pred.append(np.trace(C))
    # chi2(3) per draw: mean 3, sd of the mean sqrt(6 / 200) = 0.17
    assert 2.4 < np.mean(z) < 3.6, np.mean(z)
    assert 0.75 < np.mean(err2) / np.mean(pred) < 1.3
    # the size: a few micrometres for a 5 um sigma certificate (not nothing, not 10x)
    assert 0.002 < np.sqrt(np.mean(err2)) < 0.02


def test_smr_nest_certificate_enters_the_station_pose(design):
    rng = np.random.default_rng(5)
    st, _ = design
    tol = 0.010
    est = certified_station(st, tol)
    T = from_xyz_euler([2000.0, 1000.0, 300.0], [0.1, -0.2, 1.0])
    p_local = np.array([100.0, 50.0, 300.0])  # a TCP-like point 330 mm from the station origin
    z = []
    for _ in range(300):
        true = as_built_station(st, tol, rng)
        world = PointSet(st.smr_ids, apply(T, true.smr_positions), np.broadcast_to(np.eye(3) * 1e-12, (3, 3, 3)), "world")
        pose = locate_station(est, world)
        p, C = pose.transform_points(p_local)
        e = p - apply(T, p_local)
        z.append(e @ np.linalg.solve(C, e))
    assert 2.4 < np.mean(z) < 3.6, np.mean(z)
    # equal isotropic point covariances: the pose covariance scales with (world + certificate) variance
    world = PointSet(st.smr_ids, apply(T, st.smr_positions), np.broadcast_to(np.eye(3) * 1e-6, (3, 3, 3)), "world")
    ratio = locate_station(est, world).covariance / locate_station(st, world).covariance
    np.testing.assert_allclose(ratio[np.abs(locate_station(st, world).covariance) > 1e-14], (1e-6 + 0.005**2) / 1e-6, rtol=1e-6)


def test_thermal_growth_scales_the_geometry_about_the_origin(design):
    st, tg = design
    a, dT = EXPANSION_PER_K["aluminium"], 2.0
    g = grown_station(st, a, dT)
    f = 1 + 23e-6 * 2
    np.testing.assert_allclose(g.origins, st.origins * f)
    np.testing.assert_allclose(np.linalg.norm(g.smr_positions, axis=1), np.linalg.norm(st.smr_positions, axis=1) * f)
    np.testing.assert_array_equal(g.directions, st.directions)
    # the SMR nest 120.4 mm from the origin moves by alpha dT |p| = 5.54 um
    assert np.linalg.norm(g.smr_positions[0] - st.smr_positions[0]) == pytest.approx(46e-6 * 120.4159, rel=1e-4)
    assert g.T_station_target_nominal[2, 3] == pytest.approx(st.T_station_target_nominal[2, 3] * f)
    gt = grown_target(tg, EXPANSION_PER_K["steel"], 5.0, sphere_alpha_per_K=EXPANSION_PER_K["silicon_nitride"])
    d = np.linalg.norm(tg.centres[0] - tg.centres[2])  # diagonal of the 150 mm square
    assert np.linalg.norm(gt.centres[0] - gt.centres[2]) - d == pytest.approx(11.5e-6 * 5 * d, rel=1e-9)
    np.testing.assert_allclose(gt.radii, tg.radii * (1 + 3.2e-6 * 5))
    assert grown_station(st, a, 0.0).origins.tobytes() == st.origins.tobytes()


def test_a_grown_station_read_with_its_design_shifts_the_tcp_by_about_alpha_dT(design, rng):
    st, tg = design
    T = st.T_station_target_nominal
    g = replace(grown_station(st, EXPANSION_PER_K["aluminium"], 3.0), sigma=1e-9)
    m = measure_tcp(st, tg, UncertainPose(np.eye(4), np.zeros((6, 6))), simulate_sensor_readings(g, tg, T, rng))
    e = m.p_world - apply(T, tg.T_target_tcp[:3, 3])
    # the sensors move outward by alpha dT |o| (~ 100-150 um * ... ): the error is of that order, not zero
    scale = 23e-6 * 3 * np.linalg.norm(st.origins, axis=1).mean()
    assert 0.2 * scale < np.linalg.norm(e) < 3 * scale


def test_error_paths(design, rng):
    st, tg = design
    with pytest.raises(DataError, match="tolerance_mm must be finite and >= 0, got -1"):
        as_built_station(st, -1.0, rng)
    with pytest.raises(DataError, match="coverage_factor must be > 0"):
        certified_station(st, 0.01, coverage_factor=0.0)
    with pytest.raises(DataError, match="radius_tolerance_mm must be finite and >= 0"):
        as_built_target(tg, 0.01, rng, radius_tolerance_mm=np.nan)
    with pytest.raises(DataError, match=r"1 \+ alpha dT must be > 0"):
        grown_station(st, 1.0, -2.0)
    with pytest.raises(DataError, match="certificate_sigma_mm must be finite and >= 0"):
        replace(st, certificate_sigma_mm=-0.1)
    with pytest.raises(DataError, match="radius_sigma_mm must be finite and >= 0"):
        replace(tg, radius_sigma_mm=-0.1)
    r = simulate_sensor_readings(st, tg, st.T_station_target_nominal @ from_xyz_euler([0, 0, 40.0], [0, 0, 0]), rng)
    tp = locate_target(st, tg, r)
    assert not tp.success
    with pytest.raises(DataError, match="not measurable: no sensitivities"):
        tcp_reading_jacobian(tg, tp)


def test_the_whole_chain_with_the_sensor_budget_has_an_honest_covariance():
    """Network (centring, nests) -> station (as built) -> readings (5 um) -> TCP: e^T C^-1 e ~ chi2(3)."""
    from aimmcal.experiments.base_station import run_base_station_experiment
    from aimmcal.metrology.tracker import TrackerErrors

    budget = dict(
        sensor_noise_um=5.0,
        station_tolerance_mm=0.010,
        target_tolerance_mm=0.005,
        radius_tolerance_mm=0.001,
        tracker_errors=TrackerErrors(air_temperature_sigma_K=0.0, air_pressure_sigma_hPa=0.0),
    )
    s = run_base_station_experiment(seed=3, trials=40, **budget).summary()
    # chi2(3) mean of 40 draws: 3 +- 0.39
    assert 1.9 < s["normalized_error_mean"] < 4.3, s["normalized_error_mean"]
    assert s["predicted_geometry_sigma3d_mm"] == pytest.approx(0.0087, rel=0.1)
    assert 0.012 < s["tcp_error_mean_mm"] < 0.04  # the paper's "within 0.1 mm"


def test_network_adds_the_smr_point_covariance(design, rng):
    from aimmcal.experiments.network import TRACKERS_A
    from aimmcal.metrology.network import calibrate_network
    from aimmcal.simulation.trackers import simulate_distance_readings

    st, _ = design
    T = from_xyz_euler([3500.0, 4500.0, -1200.0], [0.0, 0.0, 0.5])
    P = np.vstack([rng.uniform([3000, 3000, 200], [8000, 8500, 2800], (30, 3)), apply(T, st.smr_positions)])
    ids = [f"P{i}" for i in range(30)] + list(st.smr_ids)
    obs = {"A": simulate_distance_readings(TRACKERS_A, P, 0.005, rng, point_ids=ids)}
    plain = calibrate_network(obs, [st]).T_world_station[st.name]
    more = calibrate_network(obs, [st], smr_point_covariance=np.eye(3) * 0.01**2).T_world_station[st.name]
    # 10 um per axis on each of 3 SMRs: their centroid gains trace sigma^2 = 1e-4 mm^2; the station
    # origin, off the centroid, at least that and a lever-arm share of the rotation
    added = np.trace(more.covariance[3:, 3:]) - np.trace(plain.covariance[3:, 3:])
    assert 0.9e-4 < added < 4e-4, added
    with pytest.raises(DataError, match=r"smr_point_covariance must be a finite \(3, 3\) array, got \(3,\)"):
        calibrate_network(obs, [st], smr_point_covariance=np.ones(3))
