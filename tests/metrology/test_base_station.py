import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.metrology.base_station import (
    SensorReadings,
    design_base_station,
    fit_sphere_centres,
    locate_station,
    locate_target,
    measurable,
    measurable_mask,
    measurable_volume,
    measure_tcp,
    predict_readings,
)
from aimmcal.metrology.transfer import PointSet, UncertainPose
from aimmcal.simulation.stations import simulate_sensor_readings
from aimmcal.testing import assert_jacobian_matches
from aimmcal.transforms import apply, from_xyz_euler, translation


@pytest.fixture
def bs():
    # the numbers below (and in docs/metrology.md) are for a 2 um sensor; the default is the paper's 5 um
    return design_base_station(sigma=0.002)


def near_nominal(station, rng, mm=1.5, deg=0.5):
    d = from_xyz_euler(rng.uniform(-mm, mm, 3), np.deg2rad(rng.uniform(-deg, deg, 3)))
    return d @ station.T_station_target_nominal


def test_geometry_is_physical(bs):
    station, target = bs
    s, status = predict_readings(station, target, station.T_station_target_nominal)
    np.testing.assert_allclose(s, 80.0, atol=1e-9)  # standoff, middle of 55..105
    assert (status == 0).all()
    # three sensors per unit at 120 degrees, all aimed at the nominal centre of their sphere
    c = apply(station.T_station_target_nominal, target.centres)
    for j in range(4):
        u = station.directions[station.sphere_index == j]
        assert u.shape == (3, 3)
        horiz = u[:, :2] / np.linalg.norm(u[:, :2], axis=1, keepdims=True)
        np.testing.assert_allclose(horiz @ horiz.T, [[1, -0.5, -0.5], [-0.5, 1, -0.5], [-0.5, -0.5, 1]], atol=1e-12)
        o = station.origins[station.sphere_index == j]
        perp = np.cross(c[j] - o, u)
        np.testing.assert_allclose(perp, 0, atol=1e-9)


def test_ray_sphere_reference_value(bs):
    # Independent check: a sphere shifted by (0, 0, dz) is hit where |o + s u - c| = r; solve by bisection.
    station, target = bs
    T = translation([0.7, -0.4, 1.1]) @ station.T_station_target_nominal
    s, status = predict_readings(station, target, T)
    c = apply(T, target.centres)[station.sphere_index]
    for k in range(len(s)):
        f = lambda t, k=k: np.linalg.norm(station.origins[k] + t * station.directions[k] - c[k]) - target.radii[0]  # noqa: E731
        lo, hi = 0.0, 80.0 + 12.7
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if f(mid) > 0 else (lo, mid)
        assert abs(s[k] - lo) < 1e-9


def test_reading_jacobian_equals_central_differences(bs, rng):
    # d s / d c = n / (u . n): checked through predict_readings (translations move every centre by the same vector).
    station, target = bs
    T = near_nominal(station, rng)
    h = 1e-4
    s0, _ = predict_readings(station, target, T)
    c = apply(T, target.centres)[station.sphere_index]
    hit = station.origins + s0[:, None] * station.directions
    n = (hit - c) / target.radii[0]
    J = n / np.einsum("ij,ij->i", station.directions, n)[:, None]
    assert_jacobian_matches(J, lambda t: predict_readings(station, target, translation(t) @ T)[0], np.zeros(3), step=h, atol=1e-7)


def test_sphere_centres_within_10um_and_covariance(bs, rng):
    station, target = bs  # sigma 2 um
    errs, z, sig, adj, z_adj, sig_adj = [], [], [], [], [], []
    for _ in range(60):
        T = near_nominal(station, rng)
        r = simulate_sensor_readings(station, target, T, rng)
        fit = fit_sphere_centres(station, target, r)
        true = apply(T, target.centres)
        e = fit.centres - true
        errs.append(np.linalg.norm(e, axis=1))
        z.append(np.einsum("qi,qij,qj->q", e, np.linalg.inv(fit.covariances), e))
        sig.append(np.sqrt(np.einsum("qii->q", fit.covariances)))
        tp = locate_target(station, target, r)
        np.testing.assert_allclose(tp.spheres.centres, fit.centres)
        e = tp.centres - true
        adj.append(np.linalg.norm(e, axis=1))
        z_adj.append(np.einsum("qi,qij,qj->q", e, np.linalg.pinv(tp.centre_covariances, hermitian=True), e))
        sig_adj.append(np.sqrt(np.einsum("qii->q", tp.centre_covariances)))
    errs, adj = np.array(errs), np.array(adj)
    # Free fit: 3 readings, 3 unknowns per sphere, predicted 3D sigma ~3.7 um (99.9 % of fits <= ~9 um;
    # docs/metrology.md); the layout-adjusted centres use all 12 readings: ~2.5 um.
    assert 0.0034 < np.mean(sig) < 0.0040 and 0.0023 < np.mean(sig_adj) < 0.0027
    assert errs.max() <= 0.010 and adj.max() <= 0.010
    assert np.sqrt((adj**2).mean()) < np.sqrt((errs**2).mean())
    assert 2.3 < np.mean(z) < 3.8  # chi-square 3 dof
    assert 2.2 < np.mean(z_adj) < 3.8  # each adjusted centre: 3 dof (its covariance is full rank here)


def test_target_pose_and_tcp_against_truth_and_covariance(bs, rng):
    station, target = bs
    T_ws = UncertainPose(from_xyz_euler([3000, 4000, -1000], [0.0, 0.0, 0.5]), np.diag([1e-10] * 3 + [1e-4] * 3))
    z_pose, z_tcp = [], []
    for _ in range(60):
        T = near_nominal(station, rng)
        r = simulate_sensor_readings(station, target, T, rng)
        m = measure_tcp(station, target, T_ws, r)
        assert m.success and m.p_world is not None
        tp = m.target
        th = tp.pose.T[:3, :3] @ T[:3, :3].T
        from scipy.spatial.transform import Rotation

        d = np.r_[Rotation.from_matrix(th).as_rotvec(), tp.pose.T[:3, 3] - T[:3, 3]]
        z_pose.append(d @ np.linalg.solve(tp.pose.covariance, d))
        # readings term only (T_ws exact here): compare the station-frame TCP error with its covariance
        p_true = apply(T_ws.T @ T, target.T_target_tcp[:3, 3])
        e = apply(T_ws.T @ tp.pose.T, target.T_target_tcp[:3, 3]) - p_true
        z_tcp.append(e @ np.linalg.solve(m.contributions["sensor_readings"], e))
        np.testing.assert_allclose(m.covariance, sum(m.contributions.values()))
    assert 4.5 < np.mean(z_pose) < 7.5
    assert 2.2 < np.mean(z_tcp) < 3.8


def test_not_measurable_is_explicit(bs, rng):
    station, target = bs
    T = station.T_station_target_nominal
    r = simulate_sensor_readings(station, target, T, rng)
    d = r.distance.copy()
    v = r.valid.copy()
    v[4] = False  # U2.S2 reports out of range
    m = measure_tcp(station, target, UncertainPose(np.eye(4), np.zeros((6, 6))), SensorReadings("BS1", r.sensor_ids, d, v))
    assert not m.success and m.p_world is None and m.covariance is None
    assert "3 of 4 spheres measured, need 4: sphere 2: sensor U2.S2 out of range (no reading)" in m.message
    # with 3 spheres allowed, the pose is still measured from the other three
    tp = locate_target(station, target, SensorReadings("BS1", r.sensor_ids, d, v), min_spheres=3)
    assert tp.success and np.isnan(tp.spheres.centres[1]).all()
    d[0] = 120.0  # a reading that claims ok but lies outside the sensor's range
    tp = locate_target(station, target, SensorReadings("BS1", r.sensor_ids, d, r.valid))
    assert not tp.success and "sensor U1.S1 reading 120.000 mm outside [55, 105] mm" in tp.message
    # target far away: the simulator reports every sensor invalid, nothing is made up
    far = simulate_sensor_readings(station, target, translation([0, 0, 40]) @ T, rng)
    assert not far.valid.any() and np.isnan(far.distance).all()
    assert not locate_target(station, target, far).success


def test_measurable_reasons(bs):
    station, target = bs
    T0 = station.T_station_target_nominal
    assert measurable(station, target, T0)
    cases = {
        "beam misses sphere": translation([0, 0, 30]) @ T0,
        "incidence above 30 deg": translation([8, 0, 0]) @ T0,
    }
    for why, T in cases.items():
        m = measurable(station, target, T)
        assert not m and why in m.message and "spheres readable, need 4" in m.message
    narrow = design_base_station(range_min=79.0, range_max=81.0)[0]
    m = measurable(narrow, target, translation([0, 0, 3]) @ T0)
    assert not m and "outside range [79, 81] mm" in m.message
    # a beam crossing a neighbouring sphere first is blocked: shift the target by one sphere spacing
    moved = measurable(station, target, translation([150.0, 0, 0]) @ T0)
    assert not moved
    with pytest.raises(DataError, match=r"min_spheres must be in \[3, 4\], got 2"):
        measurable(station, target, T0, min_spheres=2)


def test_blocked_beam(bs):
    station, target = bs
    from aimmcal.metrology.base_station import SphereTarget

    # put a fifth sphere right on U1.S1's beam, between sensor and sphere 1
    o, u = station.origins[0], station.directions[0]
    blocker = apply(np.linalg.inv(station.T_station_target_nominal), o + 30.0 * u)
    t5 = SphereTarget(np.vstack([target.centres, blocker]), np.r_[target.radii, 5.0], target.T_target_tcp)
    m = measurable(station, t5, station.T_station_target_nominal, min_spheres=4)
    assert not m and "sensor U1.S1: beam blocked by another sphere" in m.message


def test_measurable_volume_consistent_with_measurable(bs):
    station, target = bs
    vol = measurable_volume(station, target, n_directions=60)
    assert 3.0 < vol.translation_radius < 10.0 and np.deg2rad(1.0) < vol.rotation_radius < np.deg2rad(10.0)
    T0 = station.T_station_target_nominal
    for axis in range(3):
        lim = vol.translation_limits[axis, 1]
        e = np.eye(3)[axis]
        assert measurable(station, target, translation(0.99 * lim * e) @ T0)
        assert not measurable(station, target, translation(1.01 * lim * e) @ T0)
    assert "translation x [" in vol.describe()
    # batch mask equals single calls
    Ts = np.stack([translation([x, 0, 0]) @ T0 for x in np.linspace(-10, 10, 9)])
    assert list(measurable_mask(station, target, Ts)) == [bool(measurable(station, target, T)) for T in Ts]


def test_locate_station_from_smrs(bs, rng):
    station, _ = bs
    T = from_xyz_euler([3500, 4500, -1200], [0.01, -0.02, 0.5])
    s = 0.01
    errs = []
    for _ in range(100):
        w = apply(T, station.smr_positions) + rng.normal(0, s, (3, 3))
        pose = locate_station(station, PointSet(station.smr_ids, w, np.broadcast_to(np.eye(3) * s**2, (3, 3, 3))))
        errs.append(pose.T[:3, 3] - T[:3, 3])
    np.testing.assert_allclose(np.std(errs, axis=0), np.sqrt(np.diag(pose.covariance)[3:]), rtol=0.35)
    with pytest.raises(DataError, match="the SMRs' world covariances are needed"):
        locate_station(station, PointSet(station.smr_ids, w))
    with pytest.raises(DataError, match=r"point ids not measured: \['BS1.SMR3'\]"):
        locate_station(station, PointSet(station.smr_ids[:2], w[:2], np.broadcast_to(np.eye(3), (2, 3, 3))))


def test_reading_errors(bs, rng):
    station, target = bs
    r = simulate_sensor_readings(station, target, station.T_station_target_nominal, rng)
    d = r.distance.copy()
    d[3] = np.nan
    msg = r"sensor U2.S1: reading is nan; expected a finite distance in mm or the status out_of_range"
    with pytest.raises(DataError, match=msg):
        SensorReadings("BS1", r.sensor_ids, d, r.valid)
    with pytest.raises(DataError, match=r"readings are for station 'BS2', not 'BS1'"):
        locate_target(station, target, SensorReadings("BS2", r.sensor_ids, r.distance, r.valid))
    ids = r.sensor_ids[:-1] + ("U9.S9",)
    with pytest.raises(DataError, match=r"sensor ids do not match the station: missing \['U4.S3'\], unknown \['U9.S9'\]"):
        locate_target(station, target, SensorReadings("BS1", ids, r.distance, r.valid))
    with pytest.raises(DataError, match="direction is not a unit vector"):
        from dataclasses import replace

        replace(station, directions=station.directions * 2)


def test_sphere_fit_jacobian_equals_central_differences(bs, rng, monkeypatch):
    import aimmcal.metrology.base_station as bmod

    real = bmod.lm
    station, target = bs
    seen = []

    def spy(fun, x0, jac, **kw):
        seen.append((fun, jac, np.array(x0)))
        return real(fun, x0, jac, **kw)

    monkeypatch.setattr(bmod, "lm", spy)
    T = near_nominal(station, rng)
    fit_sphere_centres(station, target, simulate_sensor_readings(station, target, T, rng))
    fun, jac, x0 = seen[0]
    x = x0 + rng.normal(0, 0.3, x0.size)
    assert_jacobian_matches(jac(x), fun, x, step=1e-5, atol=1e-5 * np.abs(jac(x)).max())
