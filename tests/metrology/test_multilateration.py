import numpy as np
import pytest

from aimmcal.errors import DataError, IdentificationError
from aimmcal.experiments.network import COMMON_MAX, COMMON_MIN, TRACKERS_A
from aimmcal.metrology.multilateration import (
    DistanceReadings,
    _adjustment,
    gauge_transform,
    min_points,
    predicted_distances,
    self_calibrate,
    trilaterate_linear,
)
from aimmcal.simulation.trackers import simulate_distance_readings
from aimmcal.testing import assert_jacobian_matches
from aimmcal.transforms import apply, from_xyz_euler


def layout(rng, n=50):
    return TRACKERS_A.copy(), rng.uniform(COMMON_MIN, COMMON_MAX, (n, 3))


def test_min_points_matches_paper():
    assert min_points(4) == 6  # 4n >= 6 + 3n
    assert min_points(4, offsets=True) == 10
    assert min_points(5) == 5
    with pytest.raises(DataError, match="at least 4 trackers, got 3"):
        min_points(3)


def test_gauge_transform_properties(rng):
    S = rng.uniform(-5000, 5000, (5, 3))
    if np.cross(S[1] - S[0], S[2] - S[0]) @ (S[3] - S[0]) < 0:
        S[[1, 2]] = S[[2, 1]]
    G = apply(gauge_transform(S), S)
    np.testing.assert_allclose(G[0], 0, atol=1e-9)
    np.testing.assert_allclose(G[1, 1:], 0, atol=1e-9)
    assert G[1, 0] > 0 and abs(G[2, 2]) < 1e-9 and G[2, 1] > 0 and G[3, 2] > 0
    # distances are invariant
    np.testing.assert_allclose(predicted_distances(G, G), predicted_distances(S, S), atol=1e-8)
    S[3] = S[0] - np.cross(S[1] - S[0], S[2] - S[0]) * 1e-4
    with pytest.raises(DataError, match="S4 lies below the plane"):
        gauge_transform(S)


def test_analytic_jacobian_equals_central_differences(rng):
    S, P = layout(rng, 12)
    r = simulate_distance_readings(S, P, 0.005, rng)
    for offsets in (False, True):
        fun, jac, _ = _adjustment(r, offsets)
        x = np.concatenate(
            [[3100, 2800, 8600, 2500, 2600, 2600.0], rng.normal(0, 1, 4 if offsets else 0), (P + rng.normal(0, 5, P.shape)).ravel()]
        )
        J = jac(x).toarray()
        assert_jacobian_matches(J, fun, x, step=1e-3, rtol=1e-6, atol=1e-6 * np.abs(J).max())


def test_recovers_trackers_with_50_points(rng):
    S, P = layout(rng)
    sol = self_calibrate(simulate_distance_readings(S, P, 0.005, rng))
    err = np.linalg.norm(sol.tracker_positions - S, axis=1)  # TRACKERS_A are in gauge form already
    assert err.max() <= 0.02
    assert 0.7 < sol.sigma0 < 1.3
    assert sol.dof == 200 - 156
    # r^T r = sigma0^2 dof sigma^2 exactly (equal sigmas)
    np.testing.assert_allclose((sol.residuals**2).sum(), sol.sigma0**2 * sol.dof * 0.005**2, rtol=1e-9)


def test_errors_agree_with_predicted_covariance(rng):
    S, P = layout(rng, 30)
    z_t, z_p = [], []
    for _ in range(40):
        sol = self_calibrate(simulate_distance_readings(S, P, 0.005, rng))
        e = (sol.tracker_positions - S)[[1, 2, 2, 3, 3, 3], [0, 0, 1, 0, 1, 2]]
        z_t.append(e @ np.linalg.solve(sol.tracker_covariance, e))
        d = sol.point_positions - P
        z_p.append(np.einsum("ni,nij,nj->n", d, np.linalg.inv(sol.point_covariances), d).mean())
    # chi-square with 6 dof for the gauge parameters, mean 3 per point
    assert 4.0 < np.mean(z_t) < 8.5
    assert 2.2 < np.mean(z_p) < 3.9


def test_offsets_recovered(rng):
    S, P = layout(rng, 60)
    off = np.array([0.3, -0.2, 0.1, 0.25])
    sol = self_calibrate(simulate_distance_readings(S, P, 0.002, rng, offsets=off), offsets=True)
    sd = np.sqrt(np.diag(sol.tracker_covariance))[-4:]
    assert (np.abs(sol.offsets - off) < 4 * sd).all()
    assert sol.parameter_names[-1] == "T4.offset"


def test_frame_independence_and_joint_covariance(rng):
    # Trackers anywhere in the hall: the solution lands in the gauge frame.
    S, P = layout(rng)
    T = from_xyz_euler([1000, -200, 50], [0.2, -0.1, 2.0])
    sol = self_calibrate(simulate_distance_readings(apply(T, S), apply(T, P), 0.005, rng))
    assert np.linalg.norm(sol.tracker_positions - S, axis=1).max() < 0.05
    C = sol.joint_point_covariance(["P1", "P2"])
    np.testing.assert_allclose(C[:3, :3], sol.point_covariances[0], rtol=1e-10)
    assert np.abs(C[:3, 3:]).max() > 0  # correlated through the trackers
    np.testing.assert_allclose(C, C.T)


def test_determined_case_needs_initial_guess(rng):
    S, P = layout(rng, 8)
    r = simulate_distance_readings(S, P, 0.001, rng)
    with pytest.raises(DataError, match=r"needs >= 10 points read by all 4 trackers, got 8"):
        self_calibrate(r)
    sol = self_calibrate(r, initial_trackers=S + rng.normal(0, 20, S.shape))
    assert np.linalg.norm(sol.tracker_positions - S, axis=1).max() < 1.0


def test_too_few_points(rng):
    S, P = layout(rng, 5)
    with pytest.raises(DataError, match=r"4 trackers need >= 6 points \(4n >= 6 \+ 3n\).*got 5 points"):
        self_calibrate(simulate_distance_readings(S, P, 0.005, rng), initial_trackers=S)
    S, P = layout(rng, 9)
    with pytest.raises(DataError, match=r"with offsets need >= 10 points"):
        self_calibrate(simulate_distance_readings(S, P, 0.005, rng), offsets=True)


def test_coplanar_trackers_refused(rng):
    _, P = layout(rng)
    S = np.array([[0, 0, 0], [6000, 0, 0], [1000, 7000, 0], [5000, 5000, 0.0]])
    with pytest.raises(DataError, match="coplanar"):
        self_calibrate(simulate_distance_readings(S, P, 0.005, rng))
    S[3, 2] = 150.0  # 2 % out of plane
    with pytest.raises(DataError, match=r"nearly coplanar \(out-of-plane/in-plane spread 0.0"):
        self_calibrate(simulate_distance_readings(S, P, 0.005, rng))
    S[3, 2] = 0.001  # exactly singular geometry, checks disabled: the normal matrix says so
    with pytest.raises(IdentificationError, match="singular"):
        self_calibrate(simulate_distance_readings(S, P, 0.005, rng), initial_trackers=S, initial_points=P, min_planarity=0.0)


def test_bad_readings(rng):
    S, P = layout(rng, 12)
    D = predicted_distances(S, P)
    D[2, 7] = np.nan
    with pytest.raises(DataError, match=r"reading 31 \(tracker T3, point P8\): distance is nan"):
        DistanceReadings.from_matrix(["T1", "T2", "T3", "T4"], [f"P{i + 1}" for i in range(12)], D, 0.005)
    with pytest.raises(DataError, match="distance -1.0 mm, expected > 0"):
        DistanceReadings(("T1",), ("P1",), np.array([0]), np.array([0]), np.array([-1.0]), np.array([0.005]))
    with pytest.raises(DataError, match="the same tracker read the same point twice"):
        DistanceReadings(("T1",), ("P1",), np.array([0, 0]), np.array([0, 0]), np.array([1.0, 1.0]), 0.005)
    with pytest.raises(DataError, match="duplicate id 'P1' at index 1"):
        DistanceReadings(("T1",), ("P1", "P1"), np.array([0]), np.array([0]), np.array([1.0]), 0.005)
    with pytest.raises(DataError, match=r"sigma 0.0 mm, expected finite and > 0"):
        DistanceReadings(("T1",), ("P1",), np.array([0]), np.array([0]), np.array([1.0]), 0.0)
    vis = np.ones((4, 12), bool)
    vis[:2, 3] = False
    r = simulate_distance_readings(S, P, 0.005, rng, visible=vis)
    with pytest.raises(DataError, match="point P4 is read by 2 trackers, need >= 3"):
        self_calibrate(r)
    with pytest.raises(DataError, match="at least 4 trackers, got 3"):
        self_calibrate(simulate_distance_readings(S[:3], P, 0.005, rng))


def test_occluded_readings_and_linear_trilateration(rng):
    S, P = layout(rng, 40)
    vis = np.ones((4, 40), bool)
    vis[rng.integers(0, 4, 8), np.arange(8)] = False  # 8 points seen by 3 trackers only
    r = simulate_distance_readings(S, P, 1e-9, rng, visible=vis)
    full = r.subset_points([f"P{i + 1}" for i in range(8, 40)])
    np.testing.assert_allclose(trilaterate_linear(S, full), P[8:], atol=1e-6)
    noisy = simulate_distance_readings(S, P, 0.005, rng, visible=vis)
    with pytest.raises(DataError, match="point P1 is read by 3 trackers, need >= 4 for a closed-form position"):
        self_calibrate(noisy)
    # 3 readings fix a point up to a mirror image: an approximate position (e.g. from the layout) decides.
    sol = self_calibrate(noisy, initial_trackers=S, initial_points=P + rng.normal(0, 10, P.shape))
    assert np.linalg.norm(sol.tracker_positions - S, axis=1).max() < 0.05
    assert np.linalg.norm(sol.point_positions - P, axis=1).max() < 0.5
