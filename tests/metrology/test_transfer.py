import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from aimmcal.errors import DataError
from aimmcal.metrology.transfer import (
    PointSet,
    UncertainPose,
    adjust_stations,
    left_jacobian_so3,
    match_ids,
    station_transfer,
    transfer_errors,
)
from aimmcal.testing import assert_jacobian_matches
from aimmcal.transforms import apply, from_xyz_euler, invert


def delta(T_est, T_true):
    """(dtheta, dt) with T_est = [Exp(dtheta) R, t + dt] (the module's convention)."""
    th = Rotation.from_matrix((T_est[..., :3, :3] @ T_true[:3, :3].T).reshape(-1, 3, 3)).as_rotvec()
    return np.concatenate([th.reshape(T_est.shape[:-2] + (3,)), T_est[..., :3, 3] - T_true[:3, 3]], axis=-1)


def sets(rng, n=30, s=0.01, T=None):
    T = from_xyz_euler([800, -300, 1200], [0.3, -0.4, 2.0]) if T is None else T
    pb = rng.uniform(-2000, 2000, (n, 3))
    ids = tuple(f"C{i}" for i in range(n))
    C = np.broadcast_to(np.eye(3) * s**2, (n, 3, 3))
    a = PointSet(ids, apply(T, pb) + rng.normal(0, s, (n, 3)), C, "A")
    b = PointSet(ids, pb + rng.normal(0, s, (n, 3)), C, "B")
    return T, pb, a, b


def test_left_jacobian_against_central_differences(rng):
    for th in (rng.normal(size=3), rng.normal(size=3) * 1e-6, np.array([0.0, 0.0, 3.0])):
        q = rng.normal(size=3)
        h = 1e-6
        f = lambda t, q=q: Rotation.from_rotvec(t).as_matrix() @ q  # noqa: E731
        R = Rotation.from_rotvec(th).as_matrix()
        Rq = R @ q
        S = np.array([[0, -Rq[2], Rq[1]], [Rq[2], 0, -Rq[0]], [-Rq[1], Rq[0], 0]])
        assert_jacobian_matches(-S @ left_jacobian_so3(th), f, th, step=h, atol=1e-8)


def test_exact_recovery_and_kabsch_equivalence(rng):
    T, pb, _, _ = sets(rng)
    ids = tuple(f"C{i}" for i in range(len(pb)))
    tr = station_transfer(PointSet(ids, apply(T, pb)), PointSet(ids, pb))
    np.testing.assert_allclose(tr.T_a_b, T, atol=1e-9)
    np.testing.assert_allclose(tr.closed_form, T, atol=1e-9)
    assert tr.rms < 1e-9


def test_covariance_matches_monte_carlo(rng):
    T = from_xyz_euler([800, -300, 1200], [0.3, -0.4, 2.0])
    errs, covs = [], []
    for _ in range(150):
        _, _, a, b = sets(rng, T=T)
        tr = station_transfer(a, b)
        errs.append(delta(tr.T_a_b, T))
        covs.append(tr.pose.covariance)
    errs = np.array(errs)
    C = np.mean(covs, axis=0)
    np.testing.assert_allclose(np.cov(errs.T).diagonal(), C.diagonal(), rtol=0.3)
    z = np.einsum("ni,ij,nj->n", errs, np.linalg.inv(C), errs)
    assert 4.8 < z.mean() < 7.2  # chi-square, 6 dof


def test_hold_out_and_reference_exact(rng):
    T, pb, a, b = sets(rng, n=40)
    reg, val = a.ids[:20], a.ids[20:]
    tr = station_transfer(a, b, ids=reg, reference_exact=True)
    e = transfer_errors(tr.T_a_b, a, b, val)
    assert e.shape == (20, 3)
    # both sets noisy with 10 um per axis: |e| ~ sqrt(2) * 10 um * 1.6
    assert 0.012 < np.linalg.norm(e, axis=1).mean() < 0.035
    with pytest.raises(DataError, match="reference_exact=True needs covariances for the points of b"):
        station_transfer(a, PointSet(b.ids, b.points), reference_exact=True)


def test_compose_and_inverse_covariance(rng):
    A = UncertainPose(from_xyz_euler([100, 200, 300], [0.1, 0.2, 0.3]), np.diag([1e-8, 2e-8, 3e-8, 1e-4, 2e-4, 3e-4]))
    B = UncertainPose(from_xyz_euler([-500, 50, 900], [-0.5, 0.1, 1.3]), np.diag([4e-8, 1e-8, 2e-8, 3e-4, 1e-4, 1e-4]))
    n = 20000
    dA = rng.multivariate_normal(np.zeros(6), A.covariance, n)
    dB = rng.multivariate_normal(np.zeros(6), B.covariance, n)

    def perturb(P, d):
        out = np.broadcast_to(P.T, (len(d), 4, 4)).copy()
        out[:, :3, :3] = Rotation.from_rotvec(d[:, :3]).as_matrix() @ P.T[:3, :3]
        out[:, :3, 3] += d[:, 3:]
        return out

    TC = perturb(A, dA) @ perturb(B, dB)
    C = A.compose(B)
    d = delta(TC, C.T)
    np.testing.assert_allclose(np.cov(d.T), C.covariance, atol=0.05 * np.abs(C.covariance).max())
    Ti = invert(perturb(A, dA))
    Ai = A.inverse()
    d = delta(Ti, Ai.T)
    np.testing.assert_allclose(np.cov(d.T), Ai.covariance, atol=0.05 * np.abs(Ai.covariance).max())
    p, Cp = A.transform_points([10.0, 20.0, 30.0], np.eye(3) * 1e-4)
    np.testing.assert_allclose(p, apply(A.T, [10.0, 20.0, 30.0]))
    assert Cp.shape == (3, 3)


def test_chaining_three_stations_and_joint_adjustment(rng):
    n, s = 30, 0.01
    T_ab = from_xyz_euler([800, -300, 1200], [0.3, -0.4, 2.0])
    T_ac = from_xyz_euler([-1500, 400, 100], [-0.2, 0.1, -1.0])
    X = rng.uniform(-2000, 2000, (n, 3))
    ids = tuple(f"C{i}" for i in range(n))
    C = np.broadcast_to(np.eye(3) * s**2, (n, 3, 3))

    def obs(T, sel):
        return PointSet(tuple(ids[i] for i in sel), apply(invert(T), X[sel]) + rng.normal(0, s, (len(sel), 3)), C[: len(sel)])

    st = {"A": obs(np.eye(4), range(0, 20)), "B": obs(T_ab, range(5, 30)), "C": obs(T_ac, range(10, 30))}
    adj = adjust_stations(st, "A")
    for name, T in (("B", T_ab), ("C", T_ac)):
        d = delta(adj.poses[name].T, T)
        z = d @ np.linalg.solve(adj.poses[name].covariance, d)
        assert z < 25  # chi-square 6 dof, generous
    assert 0.7 < adj.sigma0 < 1.3
    np.testing.assert_allclose(adj.points[: len(ids)][np.argsort(adj.point_ids)], X[np.argsort(ids)], atol=0.05)
    # A-C share points 10..19 only: the chained pairwise estimate agrees with the adjustment.
    ab = station_transfer(st["A"], st["B"], ids=ids[5:20])
    bc = station_transfer(st["B"], st["C"], ids=ids[10:30])
    chained = ab.pose.compose(bc.pose)
    d = delta(chained.T, T_ac)
    assert d @ np.linalg.solve(chained.covariance, d) < 25


def test_errors(rng):
    _, _, a, b = sets(rng, n=10)
    c = PointSet(b.ids[:8] + ("X1", "X2"), b.points, b.covariances, "B")
    with pytest.raises(DataError, match=r"point ids differ between stations: only in A: \['C8', 'C9'\], only in B: \['X1', 'X2'\]"):
        station_transfer(a, c)
    with pytest.raises(DataError, match=r"point ids not measured by station B: \['C9'\]"):
        match_ids(a, c, ids=["C1", "C9"])
    with pytest.raises(DataError, match="station transfer needs >= 3 common points, got 2"):
        station_transfer(a, b, ids=["C1", "C2"])
    line = PointSet(("a", "b", "c", "d"), np.outer(np.arange(4.0), [1, 2, 3]))
    with pytest.raises(DataError, match="collinear"):
        station_transfer(line, line)
    with pytest.raises(DataError, match=r"point C1: non-finite coordinate"):
        PointSet(("C0", "C1"), np.array([[0, 0, 0], [np.nan, 0, 0.0]]))
    with pytest.raises(DataError, match="duplicate point id 'C0' at rows 0 and 1"):
        PointSet(("C0", "C0"), np.zeros((2, 3)))
    with pytest.raises(DataError, match="point C0: covariance is not positive definite"):
        PointSet(("C0",), np.zeros((1, 3)), np.zeros((1, 3, 3)))
    far = PointSet(("Z1", "Z2", "Z3"), np.eye(3))
    with pytest.raises(DataError, match=r"stations \['F'\] share fewer than 3 points with the rest"):
        adjust_stations({"A": a, "F": far}, "A")
    with pytest.raises(DataError, match="reference station 'Q' not among"):
        adjust_stations({"A": a, "B": b}, "Q")


def _capture(monkeypatch, *modules):
    """Record the (fun, jac, x0) each least-squares call of ``modules`` receives (``least_squares`` or the
    MINPACK shortcut ``lm``)."""
    from scipy.optimize import least_squares as real

    from aimmcal.metrology._minpack import lm as real_lm

    seen = []

    def spy(fun, x0, jac, **kw):
        seen.append((fun, jac, np.array(x0, dtype=float)))
        return real(fun, x0, jac=jac, **kw)

    def spy_lm(fun, x0, jac, **kw):
        seen.append((fun, jac, np.array(x0, dtype=float)))
        return real_lm(fun, x0, jac, **kw)

    for module in modules:
        for name, fake in (("least_squares", spy), ("lm", spy_lm)):
            if hasattr(module, name):
                monkeypatch.setattr(module, name, fake)
    return seen


def _check_jacobian(fun, jac, x, h=1e-5):
    J = jac(x)
    J = J.toarray() if hasattr(J, "toarray") else J
    assert_jacobian_matches(J, fun, x, step=h, atol=1e-6 * max(1.0, np.abs(J).max()))


def test_refinement_jacobians_equal_central_differences(monkeypatch, rng):
    import aimmcal.metrology.adjustment as amod
    import aimmcal.metrology.transfer as tmod

    seen = _capture(monkeypatch, tmod, amod)
    _, _, a, b = sets(rng, n=6)
    station_transfer(a, b)
    T_ac = from_xyz_euler([-1500, 400, 100], [-0.2, 0.1, -1.0])
    c = PointSet(a.ids, apply(invert(T_ac), a.points), a.covariances, "C")
    adjust_stations({"A": a, "B": b, "C": c}, "A")
    assert len(seen) == 2
    for fun, jac, x0 in seen:
        x = x0 + np.r_[rng.normal(0, 0.05, 6), rng.normal(0, 1.0, x0.size - 6)] if x0.size > 6 else rng.normal(0, 0.05, 6)
        _check_jacobian(fun, jac, x)
