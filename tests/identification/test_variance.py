"""Variance-component estimation and the χ² test of the variance factor."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.stats import chi2

from aimmcal.errors import DataError, IdentificationError
from aimmcal.identification.variance import (
    BlockDiagonal,
    LowRank,
    estimate_variance_components,
    shared_factor,
    variance_factor_test,
)


def station_factor(n_stations: int, per_station: int) -> np.ndarray:
    """``U`` (3 n, 3 n_stations): every measurement of a station shares its 3-D offset."""
    n = n_stations * per_station
    U = np.zeros((3 * n, 3 * n_stations))
    st = np.repeat(np.arange(n_stations), per_station)
    rows = 3 * np.arange(n)[:, None] + np.arange(3)
    U[rows, 3 * st[:, None] + np.arange(3)] = 1.0
    return U


def reml(J, r, cov_of):
    """Independent reference: restricted maximum likelihood by a general optimiser (log θ)."""

    def nll(lt):
        C = cov_of(np.exp(lt))
        L = np.linalg.cholesky(C)
        Jw = np.linalg.solve(L, J)
        rw = np.linalg.solve(L, r)
        x = np.linalg.lstsq(Jw, rw, rcond=None)[0]
        e = rw - Jw @ x
        return 2 * np.log(np.diag(L)).sum() + np.linalg.slogdet(Jw.T @ Jw)[1] + e @ e

    return np.exp(minimize(nll, np.zeros(2), method="Nelder-Mead", options={"xatol": 1e-9, "fatol": 1e-12}).x)


@pytest.mark.parametrize("seed", range(5))
def test_two_groups_with_sigma_ratio_5_are_recovered(seed):
    rng = np.random.default_rng(seed)
    m, p = 1200, 8
    J = rng.normal(size=(m, p)) * rng.uniform(0.1, 100, p)  # mixed column units
    g = rng.random(m) < 0.5
    sig = np.where(g, 0.010, 0.050)
    r = J @ rng.normal(size=p) + rng.normal(size=m) * sig  # a linear problem: r at the start, not the solution
    vc = estimate_variance_components(
        J, r, [BlockDiagonal.diagonal(g * 1.0), BlockDiagonal.diagonal(~g * 1.0)], names=["fine", "coarse"], initial=[1.0, 1.0]
    )
    assert vc.success and vc.status == "converged"
    truth = np.array([0.010, 0.050]) ** 2
    z = (vc.variances - truth) / vc.std
    assert (np.abs(z) < 4).all(), z
    # predicted std: Förstner's θ sqrt(2/r_k), r_k ≈ group sizes minus their share of p
    np.testing.assert_allclose(vc.std / vc.variances, np.sqrt(2 / np.array([g.sum(), (~g).sum()])), rtol=0.02)
    assert vc.redundancy.sum() == pytest.approx(m - p, rel=1e-9)
    assert vc.variance_factor == pytest.approx(1.0, rel=1e-5)
    assert vc.names == ("fine", "coarse") and set(vc.as_dict()) == {"fine", "coarse"}


@pytest.mark.parametrize("seed", range(4))
def test_correlated_station_block_plus_diagonal_is_recovered(seed):
    rng = np.random.default_rng(100 + seed)
    U = station_factor(40, 12)
    m = U.shape[0]
    J = rng.normal(size=(m, 10))
    s_station, s_sensor = 0.020, 0.005
    e = U @ rng.normal(0, s_station, U.shape[1]) + rng.normal(0, s_sensor, m)
    comps = [LowRank(U), BlockDiagonal(np.broadcast_to(np.eye(3), (m // 3, 3, 3)))]
    vc = estimate_variance_components(J, e, comps, initial=[1e-3, 1e-3])
    assert vc.success
    z = (vc.variances - np.array([s_station, s_sensor]) ** 2) / vc.std
    assert (np.abs(z) < 4).all(), z
    # the station component has ~ 3 x 40 redundancy, the sensor one the rest
    assert 100 < vc.redundancy[0] < 121 and vc.redundancy.sum() == pytest.approx(m - 10, rel=1e-9)


def test_structured_and_dense_paths_agree_with_an_independent_reml(rng):
    U = station_factor(8, 10)
    m = U.shape[0]
    J = rng.normal(size=(m, 5))
    r = U @ rng.normal(0, 0.03, U.shape[1]) + rng.normal(0, 0.01, m)
    fast = estimate_variance_components(J, r, [LowRank(U), BlockDiagonal.diagonal(np.ones(m))], tol=1e-10)
    dense = estimate_variance_components(J, r, [U @ U.T, np.eye(m)], tol=1e-10)
    np.testing.assert_allclose(fast.variances, dense.variances, rtol=1e-7)
    np.testing.assert_allclose(fast.redundancy, dense.redundancy, rtol=1e-7)
    ref = reml(J, r, lambda t: t[0] * U @ U.T + t[1] * np.eye(m))
    np.testing.assert_allclose(fast.variances, ref, rtol=1e-3)


def test_block_components_of_different_sizes_combine(rng):
    m = 300
    J = rng.normal(size=(m, 4))
    A = rng.normal(size=(m // 3, 3, 3))
    blocks = A @ np.swapaxes(A, 1, 2) * 1e-4
    r = np.einsum("nij,nj->ni", np.linalg.cholesky(blocks), rng.normal(size=(m // 3, 3))).ravel() * 2.0
    r += rng.normal(0, 0.003, m)
    a = estimate_variance_components(J, r, [BlockDiagonal(blocks), BlockDiagonal.diagonal(np.ones(m))], tol=1e-10)
    b = estimate_variance_components(J, r, [BlockDiagonal(blocks).dense(), np.eye(m)], tol=1e-10)
    np.testing.assert_allclose(a.variances, b.variances, rtol=1e-7)


def test_single_component_equals_the_a_posteriori_variance_factor(rng):
    m, p = 500, 6
    J = rng.normal(size=(m, p))
    sig = rng.uniform(0.5, 2.0, m)
    r = rng.normal(size=m) * sig * 3.0
    vc = estimate_variance_components(J, r, [BlockDiagonal.diagonal(sig**2)])
    Jw, rw = J / sig[:, None], r / sig
    e = rw - Jw @ np.linalg.lstsq(Jw, rw, rcond=None)[0]
    assert vc.variances[0] == pytest.approx(e @ e / (m - p), rel=1e-9)
    assert vc.iterations <= 2 and vc.dof == m - p


def test_unsupported_component_goes_to_zero_and_is_reported(rng):
    m = 600
    J = rng.normal(size=(m, 3))
    U = station_factor(20, 10)
    r = rng.normal(0, 0.01, m)  # no station effect at all
    vc = estimate_variance_components(J, r, [BlockDiagonal.diagonal(np.ones(m)), LowRank(U)], initial=[1e-4, 1e-3])
    assert vc.success
    assert vc.variances[0] == pytest.approx(1e-4, rel=0.2)
    # held at zero or estimated tiny (σ_station < 0.2 σ_sensor), never negative
    assert 0 <= vc.variances[1] < 0.04 * vc.variances[0]
    assert vc.at_zero[1] == (vc.variances[1] == 0) and np.isinf(vc.std[vc.at_zero]).all()


def test_rank_deficient_jacobian_uses_the_rank(rng):
    m = 400
    J = rng.normal(size=(m, 3))
    J = np.column_stack([J, J[:, 0] + J[:, 1]])  # 4 columns, rank 3
    r = rng.normal(0, 1.0, m)
    vc = estimate_variance_components(J, r, [np.eye(m)])
    assert vc.dof == m - 3 and vc.redundancy[0] == pytest.approx(m - 3)


def test_error_paths(rng):
    J = rng.normal(size=(30, 3))
    r = rng.normal(size=30)
    with pytest.raises(DataError, match=r"expected J \(m, p\) and r \(m,\), got \(30, 3\) and \(29,\)"):
        estimate_variance_components(J, r[:-1], [np.eye(30)])
    with pytest.raises(DataError, match="need at least one covariance component"):
        estimate_variance_components(J, r, [])
    with pytest.raises(DataError, match=r"component 0 must be a finite \(30, 30\) matrix"):
        estimate_variance_components(J, r, [np.eye(29)])
    with pytest.raises(DataError, match="component 1 is 33 x 33, the problem has m = 30 rows"):
        estimate_variance_components(J, r, [np.eye(30), BlockDiagonal.diagonal(np.ones(33))])
    with pytest.raises(DataError, match="component 0 is not symmetric"):
        estimate_variance_components(J, r, [np.triu(np.ones((30, 30)))])
    with pytest.raises(DataError, match="initial must be 1 finite values > 0"):
        estimate_variance_components(J, r, [np.eye(30)], initial=[-1.0])
    with pytest.raises(DataError, match="2 names for 1 components"):
        estimate_variance_components(J, r, [np.eye(30)], names=["a", "b"])
    with pytest.raises(DataError, match="component b is zero"):
        estimate_variance_components(J, r, [np.eye(30), np.zeros((30, 30))], names=["a", "b"])
    with pytest.raises(DataError, match=r"no redundancy: m = 3 rows, rank J = 3"):
        estimate_variance_components(J[:3], r[:3], [np.eye(3)])
    with pytest.raises(DataError, match="J and r must be finite"):
        estimate_variance_components(J, np.full(30, np.nan), [np.eye(30)])
    with pytest.raises(IdentificationError, match="not positive definite"):
        estimate_variance_components(J, r, [np.diag(np.r_[np.ones(29), 0.0])])
    with pytest.raises(DataError, match=r"fixed component 'c' is not one of \['a', 'b'\]"):
        estimate_variance_components(J, r, [np.eye(30), np.eye(30)], names=["a", "b"], fixed=["c"])
    with pytest.raises(DataError, match="every component is fixed"):
        estimate_variance_components(J, r, [np.eye(30)], fixed=[0])
    with pytest.raises(DataError, match="tol must be > 0"):
        estimate_variance_components(J, r, [np.eye(30)], tol=0.0)
    with pytest.raises(DataError, match=r"blocks must be finite \(n_blocks, b, b\)"):
        BlockDiagonal(np.ones((3, 2, 3)))
    with pytest.raises(DataError, match="block 1 is not symmetric"):
        BlockDiagonal(np.stack([np.eye(2), [[1.0, 2.0], [0.0, 1.0]]]))
    with pytest.raises(DataError, match="diagonal must be a"):
        BlockDiagonal.diagonal([-1.0, 1.0])
    with pytest.raises(DataError, match=r"factor must be a finite \(m, k >= 1\) array"):
        LowRank(np.ones(5))
    with pytest.raises(DataError, match=r"alpha must be in \(0, 1\)"):
        variance_factor_test(J, r, np.eye(30), alpha=1.5)
    with pytest.raises(DataError, match="variances must be 2 finite values >= 0"):
        variance_factor_test(J, r, [np.eye(30), np.eye(30)], variances=[1.0])


# ----------------------------------------------------------------------------- χ² test


def test_chi2_statistic_equals_the_whitened_residual_norm(rng):
    m, p = 60, 4
    J = rng.normal(size=(m, p))
    A = rng.normal(size=(m, m))
    C = A @ A.T / m + np.eye(m)
    r = rng.normal(size=m)
    t = variance_factor_test(J, r, C)
    L = np.linalg.cholesky(C)
    Jw, rw = np.linalg.solve(L, J), np.linalg.solve(L, r)
    e = rw - Jw @ np.linalg.lstsq(Jw, rw, rcond=None)[0]
    assert t.statistic == pytest.approx(e @ e, rel=1e-10)
    assert t.dof == m - p and t.variance_factor == pytest.approx(e @ e / (m - p))
    F = chi2.cdf(e @ e, m - p)
    assert t.p_value == pytest.approx(2 * min(F, 1 - F), rel=1e-8)
    # components summed with variances give the same test
    t2 = variance_factor_test(J, r, [A @ A.T / m, np.eye(m)], variances=[1.0, 1.0])
    assert t2.statistic == pytest.approx(t.statistic, rel=1e-10)


def test_chi2_false_rejection_rate_is_alpha():
    rng = np.random.default_rng(7)
    m, p, n = 40, 4, 2000
    sig = rng.uniform(0.5, 2.0, m)
    cov = BlockDiagonal.diagonal(sig**2)
    J = rng.normal(size=(m, p))
    results = [variance_factor_test(J, rng.normal(size=m) * sig, cov, alpha=0.05) for _ in range(n)]
    large = sum(r.status == "too_large" for r in results)
    small = sum(r.status == "too_small" for r in results)
    # binomial(2000, 0.05): mean 100, sd 9.7; each tail binomial(2000, 0.025): mean 50, sd 7
    assert 70 <= large + small <= 130, (large, small)
    assert 28 <= large <= 75 and 28 <= small <= 75, (large, small)
    assert all(r.success == (r.status == "consistent") for r in results)
    assert all((r.p_value < 0.05) == (not r.success) for r in results)


def test_chi2_test_detects_a_missing_error_source(rng):
    m = 300
    J = rng.normal(size=(m, 6))
    stated = BlockDiagonal.diagonal(np.full(m, 0.005**2))
    r = rng.normal(0, 0.010, m)  # twice the stated sigma
    t = variance_factor_test(J, r, stated)
    assert not t.success and t.status == "too_large" and t.variance_factor > t.upper
    assert "too optimistic" in t.message
    t = variance_factor_test(J, rng.normal(0, 0.0025, m), stated)
    assert t.status == "too_small" and "too pessimistic" in t.message


def test_shared_factor_is_the_station_correlated_block_structure(rng):
    labels = ["BS1", "BS2", "BS1", "BS3", "BS2", "BS1"]
    A = rng.normal(size=(3, 3, 3))
    C = A @ np.swapaxes(A, 1, 2) * 1e-4  # one shared covariance per station, first-appearance order
    Q = shared_factor(labels, C).dense()
    g = {"BS1": 0, "BS2": 1, "BS3": 2}
    ref = np.zeros((18, 18))
    for i, a in enumerate(labels):
        for j, b in enumerate(labels):
            if a == b:
                ref[3 * i : 3 * i + 3, 3 * j : 3 * j + 3] = C[g[a]]
    np.testing.assert_allclose(Q, ref, atol=1e-15)
    # per-measurement covariances are averaged within the station
    per = np.stack([C[g[a]] * (1.0 + 0.1 * k) for k, a in enumerate(labels)])
    Q2 = shared_factor(labels, per).dense()
    np.testing.assert_allclose(Q2[:3, :3], per[[0, 2, 5]].mean(axis=0), rtol=1e-12)
    with pytest.raises(DataError, match=r"covariances must be \(6 or 3, d, d\), got \(2, 3, 3\)"):
        shared_factor(labels, C[:2])
    with pytest.raises(DataError, match="not positive semi-definite"):
        shared_factor(labels, -C)


@pytest.mark.parametrize("seed", range(3))
def test_missing_repeatability_is_detected_then_estimated(seed):
    """The issue-8 case: station-correlated sensor covariance + an unmodelled arm repeatability."""
    rng = np.random.default_rng(50 + seed)
    n, p = 200, 30
    stations = rng.integers(0, 8, n)
    A = rng.normal(size=(8, 3, 3))
    pose = A @ np.swapaxes(A, 1, 2) * (0.004**2)  # ~ 7 um shared per station
    B = rng.normal(size=(n, 3, 3))
    sensor = B @ np.swapaxes(B, 1, 2) * (0.002**2) + np.eye(3) * 1e-6
    J = rng.normal(size=(3 * n, p))
    first_seen = list(dict.fromkeys(stations.tolist()))  # shared_factor's group order
    comps = [shared_factor(stations, pose[first_seen]), BlockDiagonal(sensor), BlockDiagonal.diagonal(np.ones(3 * n))]
    rep = 0.05
    e = comps[0].factor @ rng.normal(size=comps[0].factor.shape[1])
    e += np.einsum("nij,nj->ni", np.linalg.cholesky(sensor), rng.normal(size=(n, 3))).ravel()
    e += rng.normal(0, rep, 3 * n)
    stated = variance_factor_test(J, e, comps[:2])
    assert stated.status == "too_large" and not stated.success
    # the 2 um sensor term is invisible beside a 50 um repeatability: hold it at its figure
    vc = estimate_variance_components(
        J, e, comps, names=["station", "sensor", "repeatability"], initial=[1.0, 1.0, 1e-4], fixed=["sensor"]
    )
    assert vc.success and vc.fixed.tolist() == [False, True, False] and vc.variances[1] == 1.0 and vc.std[1] == 0
    assert abs(vc.variances[2] - rep**2) < 4 * vc.std[2]
    assert 0.04 < vc.sigmas[2] < 0.06
    after = variance_factor_test(J, e, comps, variances=vc.variances)
    assert after.success and after.variance_factor == pytest.approx(1.0, abs=0.02)
