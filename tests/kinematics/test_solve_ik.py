"""solve_ik: closed-form start of the ideal arm in a branch + Newton on the calibrated model."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from aimmcal.errors import DataError
from aimmcal.kinematics import PRESETS, forward_kinematics, joint_jacobian, kuka_kr500, kuka_kr500_paper_truth
from aimmcal.kinematics._ik_analytic import N_BRANCHES, analytic_solutions, branch_of, ideal_arm
from aimmcal.kinematics._ik_newton import _residual, rotation_error
from aimmcal.kinematics.ik import IK_STATUSES, ik_branch, inverse_kinematics, solve_ik
from aimmcal.testing import assert_jacobian_matches


def calibrated_ur10e(rng: np.random.Generator):
    """A UR10e with calibration-sized errors on every joint parameter, the base and the tool
    (no longer an exact UR arm: its wrist axes are not exactly perpendicular, nor 2/3/4 parallel)."""
    m = PRESETS["ur10e"]()
    dx = np.zeros(m.n_parameters)
    for i, name in enumerate(m.parameter_names):
        if name.endswith((".theta", ".alpha", ".beta", ".rx", ".ry", ".rz")):
            dx[i] = rng.normal(0.0, 1e-3)
        else:
            dx[i] = rng.normal(0.0, 0.5)
    return m.with_parameters(m.parameters + dx, name="ur10e (calibrated)")


def _models(rng):
    return {"kr500": kuka_kr500_paper_truth(), "ur10e": calibrated_ur10e(rng)}


def _draw(model, rng, n):
    lo, hi = model.joint_limits.T
    return rng.uniform(lo, hi, size=(n, model.n_joints))


@pytest.mark.parametrize("name", ["kuka-kr500", "ur10e", "ur3e"])
def test_analytic_round_trip_all_eight_branches(rng, name):
    # the ideal arm is a nominal arm: FK of random joints, then all 8 branches' closed forms of that pose
    arm = ideal_arm(PRESETS[name]())
    q = _draw(arm.model, rng, 400)
    T = forward_kinematics(arm.model, q)
    own = branch_of(arm, q)
    assert len(np.unique(own)) == N_BRANCHES  # the sample visits every branch
    for b in range(N_BRANCHES):
        qb, reach = analytic_solutions(arm, T, np.full(len(q), b), q)
        assert reach.mean() > 0.2  # the other shoulder side reaches less far
        Tb = forward_kinematics(arm.model, qb[reach])
        np.testing.assert_allclose(Tb[:, :3, 3], T[reach, :3, 3], rtol=0, atol=1e-8)
        np.testing.assert_allclose(Tb[:, :3, :3], T[reach, :3, :3], rtol=0, atol=1e-11)
        assert (branch_of(arm, qb[reach]) == b).all()
        # the drawing branch gives back the drawing joints (2π copies taken near them)
        mine = reach & (own == b)
        np.testing.assert_allclose(qb[mine], q[mine], rtol=0, atol=1e-7)


def test_analytic_batch_equals_loop(rng):
    arm = ideal_arm(kuka_kr500())
    q = _draw(arm.model, rng, 6)
    T = forward_kinematics(arm.model, q)
    b = rng.integers(0, N_BRANCHES, 6)
    batch, reach = analytic_solutions(arm, T, b, q)
    for i in range(6):
        one, r1 = analytic_solutions(arm, T[i : i + 1], b[i : i + 1], q[i : i + 1])
        np.testing.assert_array_equal(one[0], batch[i])
        assert r1[0] == reach[i]


def test_rotation_error_matches_scipy(rng):
    R1 = Rotation.random(200, random_state=rng)
    R2 = Rotation.random(200, random_state=rng)
    got = rotation_error(R1.as_matrix(), R2.as_matrix())
    want = (R1 * R2.inv()).as_rotvec()
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    small = Rotation.from_rotvec(rng.normal(0, 1e-7, (50, 3)))
    np.testing.assert_allclose(
        rotation_error((small * R2[:50]).as_matrix(), R2[:50].as_matrix()), small.as_rotvec(), rtol=0, atol=1e-15
    )


@pytest.mark.parametrize("name", ["kr500", "ur10e"])
def test_newton_jacobian_matches_central_differences(rng, name):
    # the residual e = (Δp / L, Δφ) of the Newton step at the target itself has de/dq = −J
    m = _models(rng)[name]
    q = _draw(m, rng, 5)
    L = 1000.0
    T0 = forward_kinematics(m, q)
    _, J, _ = _residual(m, q, T0, L)
    assert_jacobian_matches(-J, lambda dq: _residual(m, q + dq, T0, L)[0], np.zeros(m.n_joints), step=1e-6, atol=1e-7)
    # and J is the model's geometric Jacobian with the position rows scaled by 1/L
    _, Jg = joint_jacobian(m, q)
    np.testing.assert_allclose(J[:, :3] * L, Jg[:, :3], rtol=1e-14, atol=1e-9)


@pytest.mark.parametrize("name", ["kr500", "ur10e"])
def test_solve_ik_round_trip_keeps_the_branch(rng, name):
    m = _models(rng)[name]
    q = _draw(m, rng, 3000)
    T = forward_kinematics(m, q)
    sol = solve_ik(m, T, branch=ik_branch(m, q))
    assert sol.solved.mean() >= 0.999
    ok = sol.solved
    assert (sol.statuses[ok] == "solved").all() and set(np.unique(sol.statuses)) <= set(IK_STATUSES)
    assert (sol.branch[ok] == ik_branch(m, q)[ok]).all()
    Tq = forward_kinematics(m, sol.q[ok])
    assert np.linalg.norm(Tq[:, :3, 3] - T[ok, :3, 3], axis=1).max() <= 1e-6
    assert sol.position_error_mm[ok].max() <= 1e-6 and sol.orientation_error_rad[ok].max() <= 1e-8
    assert m.within_limits(sol.q[ok]).all()
    # mostly one solution per branch (mod 2π): solved rows give back the drawing joints (near a singularity the
    # calibrated arm has two close solutions in one branch: the few rows that differ)
    d = np.abs(np.angle(np.exp(1j * (sol.q[ok] - q[ok])))).max(axis=1)
    assert np.mean(d < 1e-5) >= 0.99


def test_solve_ik_batch_equals_loop(rng):
    m = kuka_kr500_paper_truth()
    q = _draw(m, rng, 8)
    T = forward_kinematics(m, q)
    start = q + rng.normal(0, 0.1, q.shape)
    batch = solve_ik(m, T, q_start=start)
    for i in range(8):
        one = solve_ik(m, T[i], q_start=start[i])
        np.testing.assert_allclose(one.q, batch.q[i], rtol=0, atol=1e-12)
        assert one.statuses == batch.statuses[i] and one.branch == batch.branch[i]


def test_solve_ik_unreachable_rows_get_a_status(rng):
    m = kuka_kr500_paper_truth()
    q = _draw(m, rng, 4)
    T = forward_kinematics(m, q)
    T[1, :3, 3] += 1e5  # 100 m away
    T[3, 2, 3] += 4000.0
    sol = solve_ik(m, T, branch=ik_branch(m, q))
    assert list(sol.statuses) == ["solved", "unreachable", "solved", "unreachable"]
    assert list(sol.solved) == [True, False, True, False]
    assert "2 of 4 targets solved; 2 unreachable" == sol.message


def test_solve_ik_needs_a_branch_or_a_start():
    m = kuka_kr500()
    T = forward_kinematics(m, np.zeros(6))
    with pytest.raises(DataError, match="give q_start or branch"):
        solve_ik(m, T)
    with pytest.raises(DataError, match=r"branch must be integers 0 … 7"):
        solve_ik(m, T, branch=8)
    with pytest.raises(DataError, match=r"branch must be integers"):
        solve_ik(m, T, branch=1.0)
    with pytest.raises(DataError, match="does not broadcast"):
        solve_ik(m, np.stack([T, T, T]), q_start=np.zeros((2, 6)))
    with pytest.raises(DataError, match="max_iterations must be >= 1"):
        solve_ik(m, T, branch=0, max_iterations=0)


def test_old_ik_is_the_baseline(rng):
    # the same targets from one mid-range start: the old IK fails some that solve_ik solves in their branch
    m = kuka_kr500_paper_truth()
    q = _draw(m, rng, 300)
    T = forward_kinematics(m, q)
    old = inverse_kinematics(m, T, np.mean(m.joint_limits, axis=1), tol_mm=1e-6, tol_rad=1e-8)
    new = solve_ik(m, T, branch=ik_branch(m, q))
    assert new.solved.mean() > old.solved.mean()
    assert new.solved.mean() >= 0.99


def _near_boundary(model, rng, n, column, tol):
    """Reachable joints with the elbow (column 0) or the wrist (column 1) within ``tol`` rad of its
    branch boundary: the stretched / folded elbow (the workspace edge) or the straight wrist."""
    arm = ideal_arm(model)
    q = _draw(model, rng, 10 * n)
    if column == 0:
        s3 = np.rint(np.sin(arm.alpha[2]))
        gamma = np.arctan2(-s3 * arm.d[3], arm.a[2]) if arm.family == "pieper" else 0.0
        j, zero = 2, -gamma - arm.theta[2]
    else:
        j, zero = 4, -arm.theta[4]
    q[:, j] = zero + np.pi * rng.integers(-2, 3, len(q)) + rng.uniform(-tol, tol, len(q))
    return q[model.within_limits(q)][:n]


@pytest.mark.parametrize("name", ["kr500", "ur10e"])
@pytest.mark.parametrize(("column", "label"), [(0, "elbow"), (1, "wrist")])
def test_targets_near_singularities_and_the_edge_converge(rng, name, column, label):
    # FK of the drawing joints: reachable by construction, so each must be solved in its branch
    m = _models(rng)[name]
    q = _near_boundary(m, rng, 300, column, 0.01)  # sine below 0.01
    assert len(q) == 300
    T = forward_kinematics(m, q)
    b = ik_branch(m, q)
    sol = solve_ik(m, T, branch=b)
    assert sol.solved.mean() >= 0.98, (label, sol.message)
    ok = sol.solved
    Tq = forward_kinematics(m, sol.q[ok])
    assert np.linalg.norm(Tq[:, :3, 3] - T[ok, :3, 3], axis=1).max() <= 1e-6
    assert (ik_branch(m, sol.q[ok]) == b[ok]).all()
    # the old IK from starts within 0.3 rad, same targets: the baseline solve_ik must not fall below
    old = inverse_kinematics(m, T, q + rng.uniform(-0.3, 0.3, q.shape), tol_mm=1e-6, tol_rad=1e-8)
    assert sol.solved.mean() >= (old.solved & (ik_branch(m, old.q) == b)).mean()


def test_solve_ik_with_a_start_keeps_its_turns(rng):
    # UR joints span ±2π: the start's 2π copy (KUKA's Turn) is kept
    m = _models(rng)["ur10e"]
    q = _draw(m, rng, 500)
    T = forward_kinematics(m, q)
    sol = solve_ik(m, T, q_start=q + rng.uniform(-0.05, 0.05, q.shape), branch=ik_branch(m, q))
    ok = sol.solved
    assert ok.mean() >= 0.99
    near = np.abs(sol.q[ok] - q[ok]).max(axis=1) < 1e-5
    assert near.mean() >= 0.99  # the same joints, not another copy
