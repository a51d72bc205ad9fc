"""Block/sparse network algebra equals the dense 3n x 3n algebra it replaced.

The references here are small private re-implementations of the dense code (``np.kron`` block
rotations, the dense whitening matrix, the dense normal matrix and its inverse), built
independently of the production functions, and used only at sizes where dense is cheap.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

import aimmcal.metrology.adjustment as tmod
from aimmcal.errors import DataError, IdentificationError
from aimmcal.experiments.network import COMMON_MAX, COMMON_MIN, TRACKERS_A
from aimmcal.metrology.multilateration import self_calibrate
from aimmcal.metrology.network import network_point_set
from aimmcal.metrology.transfer import (
    JointPointCovariance,
    PointSet,
    UncertainPose,
    adjust_stations,
    station_transfer,
)
from aimmcal.simulation.trackers import simulate_distance_readings
from aimmcal.transforms import apply, from_xyz_euler, invert, skew

RTOL = 1e-9


def rel(a, b):
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / np.abs(np.asarray(b)).max())


def random_structured(rng, k, r):
    A = rng.normal(size=(k, 3, 3))
    blocks = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(3)
    F = rng.normal(size=(k, 3, r))
    Q = rng.normal(size=(r, r))
    return JointPointCovariance(blocks, F, Q @ Q.T)


def dense_reference(jc):
    """Entry by entry: C_ij = delta_ij B_i + F_i core F_j^T."""
    k = jc.n_points
    C = np.zeros((3 * k, 3 * k))
    for i in range(k):
        for j in range(k):
            C[3 * i : 3 * i + 3, 3 * j : 3 * j + 3] = jc.factor[i] @ jc.core @ jc.factor[j].T + (jc.blocks[i] if i == j else 0)
    return C


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(1, 12), r=st.integers(1, 8), d=st.integers(1, 7))
def test_structured_covariance_equals_dense(seed, k, r, d):
    rng = np.random.default_rng(seed)
    jc = random_structured(rng, k, r)
    C = dense_reference(jc)
    np.testing.assert_allclose(jc.to_dense(), C, rtol=RTOL, atol=RTOL * np.abs(C).max())
    np.testing.assert_allclose(jc.to_dense(), jc.to_dense().T, rtol=0, atol=0)
    assert np.linalg.eigvalsh(jc.to_dense())[0] > -1e-9 * np.abs(C).max()  # PSD
    np.testing.assert_allclose(jc.point_blocks(), [C[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] for i in range(k)], rtol=RTOL)
    R = from_xyz_euler([0, 0, 0], rng.normal(size=3))[:3, :3]
    Rb = np.kron(np.eye(k), R)
    np.testing.assert_allclose(jc.rotated(R).to_dense(), Rb @ C @ Rb.T, atol=RTOL * np.abs(C).max())
    K = rng.normal(size=(k, d, 3))
    Kd = np.concatenate(list(K), axis=1)  # (d, 3k)
    ref = Kd @ C @ Kd.T
    np.testing.assert_allclose(jc.sandwich(K), ref, atol=RTOL * np.abs(ref).max())
    idx = rng.permutation(k)[: max(1, k // 2)]
    ix = (3 * idx[:, None] + np.arange(3)).ravel()
    np.testing.assert_allclose(jc.select(idx).to_dense(), C[np.ix_(ix, ix)], atol=RTOL * np.abs(C).max())
    F2 = rng.normal(size=(k, 3, 2))
    np.testing.assert_allclose(
        jc.plus_low_rank(F2, np.eye(2)).to_dense(), C + F2.reshape(3 * k, 2) @ F2.reshape(3 * k, 2).T, atol=RTOL * np.abs(C).max()
    )


def test_structured_covariance_errors(rng):
    shapes = r"expected blocks \(k, 3, 3\), factor \(k, 3, r\), core \(r, r\), got \(2, 3, 3\), \(3, 3, 1\), \(1, 1\)"
    with pytest.raises(DataError, match=shapes):
        JointPointCovariance(np.zeros((2, 3, 3)), np.zeros((3, 3, 1)), np.eye(1))
    with pytest.raises(DataError, match="blocks, factor and core must be finite"):
        JointPointCovariance(np.full((1, 3, 3), np.nan), np.zeros((1, 3, 1)), np.eye(1))
    jc = random_structured(rng, 4, 2)
    pose = UncertainPose(np.eye(4), np.eye(6) * 1e-6)
    with pytest.raises(DataError, match="joint covariance holds 4 points, expected 3"):
        pose.transform_points_joint(np.zeros((3, 3)), jc)


def network(rng, n):
    P = rng.uniform(COMMON_MIN, COMMON_MAX, (n, 3))
    ids = tuple(f"P{i}" for i in range(n))
    T = from_xyz_euler([2800, 8400, -2000], [0.3, -0.2, 2.3])
    sa = self_calibrate(simulate_distance_readings(TRACKERS_A, P, 0.005, rng, point_ids=ids))
    sb = self_calibrate(simulate_distance_readings(TRACKERS_A, apply(invert(T), P), 0.005, rng, point_ids=ids))
    return sa, sb


def test_solution_joint_covariance_equals_dense_einsum(rng):
    sa, _ = network(rng, 40)
    ids = [sa.point_ids[i] for i in rng.permutation(40)[:15]]
    idx = sa.point_index(ids)
    G, CT = sa._gain[idx], sa.tracker_covariance
    ref = np.einsum("iap,pq,jbq->iajb", G, CT, G)  # the dense formula it replaced
    local = sa.point_covariances[idx] - np.einsum("iap,pq,ibq->iab", G, CT, G)
    ref[np.arange(15), :, np.arange(15), :] += local
    ref = ref.reshape(45, 45)
    C = sa.joint_point_covariance(ids)
    np.testing.assert_allclose(C, ref, rtol=RTOL, atol=RTOL * np.abs(ref).max())
    np.testing.assert_allclose(sa.joint_point_covariance_factors(ids).point_blocks(), sa.point_covariances[idx], rtol=1e-9)
    assert np.linalg.eigvalsh(C)[0] > 0


def whitening(C):
    L = np.linalg.cholesky(np.linalg.inv(C))
    return np.swapaxes(L, 1, 2)


def dense_transfer_covariance(tr, A, B, Ca_joint, Cb_joint, reference_exact):
    """The dense sandwich rule of the original station_transfer (kron, dense whitening matrix)."""
    n = len(tr.point_ids)
    R0, R = tr.closed_form[:3, :3], tr.T_a_b[:3, :3]
    Ca = np.zeros((n, 3, 3)) if reference_exact else A.covariances
    Wt = whitening(Ca + R0 @ B.covariances @ R0.T)
    q = B.points @ R.T
    J = np.zeros((n, 3, 6))
    for i in range(n):
        J[i, :, :3] = Wt[i] @ skew(q[i])
        J[i, :, 3:] = -Wt[i]
    J = J.reshape(3 * n, 6)
    Ninv = np.linalg.inv(J.T @ J)
    Wb = np.zeros((3 * n, 3 * n))
    for i in range(n):
        Wb[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = Wt[i]
    Rb = np.kron(np.eye(n), R)
    Ce = Ca_joint + Rb @ Cb_joint @ Rb.T
    K = Ninv @ J.T @ Wb
    return K @ Ce @ K.T


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("reference_exact", [True, False])
def test_station_transfer_structured_equals_dense(seed, reference_exact):
    rng = np.random.default_rng(seed)
    sa, sb = network(rng, 30)
    A, B = network_point_set(sa, "A"), network_point_set(sb, "B")
    reg = sa.point_ids[:20]
    Fa, Fb = sa.joint_point_covariance_factors(reg), sb.joint_point_covariance_factors(reg)
    Da, Db = Fa.to_dense(), Fb.to_dense()
    kw = {"ids": reg, "reference_exact": reference_exact}
    fast = station_transfer(A, B, joint_covariance_a=Fa, joint_covariance_b=Fb, **kw)
    dense_in = station_transfer(A, B, joint_covariance_a=Da, joint_covariance_b=Db, **kw)
    ref = dense_transfer_covariance(fast, A.select(reg), B.select(reg), Da, Db, reference_exact)
    np.testing.assert_allclose(fast.pose.covariance, ref, rtol=RTOL, atol=RTOL * np.abs(ref).max())
    np.testing.assert_allclose(dense_in.pose.covariance, ref, rtol=RTOL, atol=RTOL * np.abs(ref).max())
    np.testing.assert_array_equal(fast.T_a_b, dense_in.T_a_b)
    assert np.linalg.eigvalsh(fast.pose.covariance)[0] > 0
    only_b = station_transfer(A, B, joint_covariance_b=Fb, **kw)
    ref_b = dense_transfer_covariance(fast, A.select(reg), B.select(reg), np.zeros_like(Da), Db, reference_exact)
    np.testing.assert_allclose(only_b.pose.covariance, ref_b, rtol=RTOL, atol=RTOL * np.abs(ref_b).max())


def test_station_transfer_joint_covariance_errors(rng):
    sa, sb = network(rng, 20)
    A, B = network_point_set(sa, "A"), network_point_set(sb, "B")
    reg = sa.point_ids[:10]
    with pytest.raises(DataError, match="expected the joint covariance of 10 points, got 11"):
        station_transfer(A, B, ids=reg, joint_covariance_a=sa.joint_point_covariance_factors(sa.point_ids[:11]))
    with pytest.raises(DataError, match=r"expected a finite \(30, 30\) covariance, got \(33, 33\)"):
        station_transfer(A, B, ids=reg, joint_covariance_b=np.eye(33))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_transform_points_joint_structured_equals_kron(seed):
    rng = np.random.default_rng(seed)
    jc = random_structured(rng, 6, 4)
    Qc = rng.normal(size=(6, 6)) * 1e-3
    pose = UncertainPose(from_xyz_euler(rng.normal(0, 500, 3), rng.normal(size=3)), Qc @ Qc.T)
    p = rng.normal(0, 1000, (6, 3))
    J = pose.point_jacobian(p).reshape(18, 6)
    Rb = np.kron(np.eye(6), pose.T[:3, :3])
    ref = J @ pose.covariance @ J.T + Rb @ jc.to_dense() @ Rb.T
    x1, C1 = pose.transform_points_joint(p, jc)
    x2, C2 = pose.transform_points_joint(p, jc.to_dense())
    np.testing.assert_array_equal(x1, x2)
    np.testing.assert_allclose(C1.to_dense(), ref, atol=RTOL * np.abs(ref).max())
    np.testing.assert_allclose(C2, ref, atol=RTOL * np.abs(ref).max())


def three_stations(rng, n, s=0.01):
    T_ab = from_xyz_euler([800, -300, 1200], [0.3, -0.4, 2.0])
    T_ac = from_xyz_euler([-1500, 400, 100], [-0.2, 0.1, -1.0])
    X = rng.uniform(-2000, 2000, (n, 3))
    ids = tuple(f"C{i}" for i in range(n))
    C = np.eye(3) * s**2 * rng.uniform(0.5, 2.0, (n, 1, 1))

    def obs(T, sel):
        sel = np.asarray(sel)
        return PointSet(tuple(ids[i] for i in sel), apply(invert(T), X[sel]) + rng.normal(0, s, (sel.size, 3)), C[sel])

    return {"A": obs(np.eye(4), range(0, 2 * n // 3)), "B": obs(T_ab, range(n // 6, n)), "C": obs(T_ac, range(n // 3, n))}


def dense_adjustment(adj, stations):
    """Dense Jacobian at the estimate (pose perturbations about the estimate, points), its
    gradient ``J^T r`` and the inverse of the dense normal matrix."""
    free = [s for s in stations if s != adj.reference]
    lookup = {v: j for j, v in enumerate(adj.point_ids)}
    p, n = 6 * len(free), len(adj.point_ids)
    rows_J, rows_r = [], []
    for s, ps in stations.items():
        T = adj.poses[s].T
        R, t = T[:3, :3], T[:3, 3]
        Wt = whitening(ps.covariances)
        for i, pid in enumerate(ps.ids):
            X = adj.points[lookup[pid]]
            Ji = np.zeros((3, p + 3 * n))
            Ji[:, p + 3 * lookup[pid] : p + 3 * lookup[pid] + 3] = R.T
            if s != adj.reference:
                k = free.index(s)
                Ji[:, 6 * k : 6 * k + 3] = R.T @ skew(X - t)  # d/dtheta of R^T Exp(-theta) (X - t)
                Ji[:, 6 * k + 3 : 6 * k + 6] = -R.T
            rows_J.append(Wt[i] @ Ji)
            rows_r.append(Wt[i] @ (R.T @ (X - t) - ps.points[i]))
    J, r = np.concatenate(rows_J), np.concatenate(rows_r)
    return J, J.T @ r, np.linalg.inv(J.T @ J)


@pytest.mark.parametrize("seed,n", [(0, 12), (1, 30), (2, 60)])
def test_adjust_stations_equals_dense_normal_matrix(seed, n):
    rng = np.random.default_rng(seed)
    stations = three_stations(rng, n)
    adj = adjust_stations(stations, "A")
    J, g, cov = dense_adjustment(adj, stations)
    # The estimate is the least-squares minimum: the dense gradient vanishes (relative to |J| |r|).
    assert np.abs(g).max() < 1e-9 * np.abs(J).max() * np.sqrt(adj.sigma0**2 * J.shape[0])
    np.testing.assert_allclose(adj.covariance, cov, rtol=RTOL, atol=RTOL * np.abs(cov).max())
    assert rel(adj.covariance, cov) < RTOL
    np.testing.assert_allclose(adj.station_covariance, cov[:12, :12], atol=RTOL * np.abs(cov[:12, :12]).max())
    ix = 12 + 3 * np.arange(len(adj.point_ids))[:, None] + np.arange(3)
    np.testing.assert_allclose(
        adj.point_covariances, cov[ix[:, :, None], ix[:, None, :]], atol=RTOL * np.abs(adj.point_covariances).max()
    )
    C = adj.point_joint_covariance.to_dense()
    np.testing.assert_allclose(C, C.T, rtol=0, atol=1e-15 * np.abs(C).max())
    assert np.linalg.eigvalsh(C)[0] > 0


def random_adjustment_jacobian(rng, p, n, k_obs, rank_deficient=False):
    """Sparse (3 k_obs, p + 3n) Jacobian with the adjustment's structure: each 3-row reading sees
    one point (3 columns) and the shared parameters."""
    pt = np.concatenate([np.arange(n), rng.integers(0, n, k_obs - n)])
    J = np.zeros((3 * k_obs, p + 3 * n))
    for i, j in enumerate(pt):
        J[3 * i : 3 * i + 3, :p] = rng.normal(size=(3, p))
        J[3 * i : 3 * i + 3, p + 3 * j : p + 3 * j + 3] = rng.normal(size=(3, 3)) + 3 * np.eye(3)
    if rank_deficient:
        J[:, 1] = J[:, 0]
    return sp.csr_matrix(J), J


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_schur_solve_equals_dense_inverse_and_step(seed):
    rng = np.random.default_rng(seed)
    p, n = 12, 25
    Js, Jd = random_adjustment_jacobian(rng, p, n, 3 * n)
    r = rng.normal(size=Jd.shape[0])
    cov_s, G, Dinv, cond, step = tmod._schur_solve(Js, p, n, r)
    cov = np.linalg.inv(Jd.T @ Jd)
    jc = JointPointCovariance(Dinv, -G, cov_s)
    np.testing.assert_allclose(cov_s, cov[:p, :p], atol=RTOL * np.abs(cov).max())
    np.testing.assert_allclose(jc.to_dense(), cov[p:, p:], atol=RTOL * np.abs(cov).max())
    np.testing.assert_allclose(-(G @ cov_s).reshape(3 * n, p), cov[p:, :p], atol=RTOL * np.abs(cov).max())
    np.testing.assert_allclose(step, -cov @ Jd.T @ r, atol=RTOL * np.abs(step).max())
    exact = np.linalg.cond(Jd.T @ Jd)
    assert exact / 100 < cond <= exact * (1 + 1e-9)  # a lower bound, close to the exact value
    *_, cond_bad, step_bad = tmod._schur_solve(random_adjustment_jacobian(rng, p, n, 3 * n, True)[0], p, n, r)
    assert not cond_bad <= 1e15 and step_bad is None


def test_adjust_stations_singular_normal_matrix_refused(monkeypatch, rng):
    real = tmod._schur_solve

    def singular(J, p, n, r=None):
        cov_s, G, Dinv, _, step = real(J, p, n, r)
        return cov_s, G, Dinv, 1e16, step

    monkeypatch.setattr(tmod, "_schur_solve", singular)
    with pytest.raises(IdentificationError, match=r"station adjustment is singular \(condition 1\.0e\+16\)"):
        adjust_stations(three_stations(rng, 12), "A")


def test_station_transfer_memory_is_linear():
    # 5000 common points: a dense (15000, 15000) joint covariance alone would take 1.8 GB.
    rng = np.random.default_rng(7)
    n = 5000
    k, r = n, 6
    Fa, Fb = random_structured(rng, k, r), random_structured(rng, k, r)
    T = from_xyz_euler([100, 200, 300], [0.1, 0.2, 0.3])
    pb = rng.uniform(-2000, 2000, (n, 3))
    ids = tuple(f"Q{i}" for i in range(n))
    Cs = np.broadcast_to(np.eye(3) * 1e-4, (n, 3, 3))
    a, b = PointSet(ids, apply(T, pb), Cs, "A"), PointSet(ids, pb, Cs, "B")
    tracemalloc.start()
    tr = station_transfer(a, b, joint_covariance_a=Fa, joint_covariance_b=Fb)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 100e6, f"peak {peak / 1e6:.0f} MB"
    np.testing.assert_allclose(tr.T_a_b, T, atol=1e-9)
