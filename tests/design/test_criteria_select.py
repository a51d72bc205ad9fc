"""Criteria against independent computations, rank-3 updates batch = loop, greedy/exchange properties."""

from __future__ import annotations

import numpy as np
import pytest

from aimmcal.design import (
    CRITERIA,
    add_scores,
    criterion_value,
    design_problem,
    expected_norm_mm,
    plan_measurements,
    predicted_errors,
    random_design,
    select_design,
)
from aimmcal.design.select import _woodbury_add, _woodbury_remove
from aimmcal.errors import DataError
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import identify_joint
from aimmcal.kinematics import identification_jacobian, kuka_kr500, sample_configurations
from aimmcal.simulation.tcp import measure_tcp

SIGMA = 0.1


@pytest.fixture(scope="module")
def setup():
    model = kuka_kr500()
    g = np.random.default_rng(11)
    pool = sample_configurations(model, 300, g)
    task = sample_configurations(model, 40, g)
    return model, pool, task, design_problem(model, pool, task_q=task, sigma_mm=SIGMA)


def physical_rows(model, q, free, sigma=SIGMA):
    """Stacked whitened Jacobian rows (3N, p) in physical units, computed without the design module."""
    J = identification_jacobian(model, q)[:, :, model.index(list(free))]
    return J.reshape(-1, len(free)) / sigma


def test_criteria_match_numpy_on_the_physical_jacobian(setup, rng):
    model, pool, task, prob = setup
    idx = rng.choice(len(pool), 20, replace=False)
    A = physical_rows(model, pool[idx], prob.free)
    s = np.sqrt((identification_jacobian(model, pool)[:, :, model.index(list(prob.free))] ** 2).sum(1).mean(0))
    As = A / s  # column scaling of the module docs, computed independently
    sv = np.linalg.svd(As, compute_uv=False)
    assert prob.value("D", idx) == pytest.approx(np.linalg.slogdet(As.T @ As)[1], rel=1e-10)
    assert prob.value("A", idx) == pytest.approx(np.trace(np.linalg.inv(As.T @ As)), rel=1e-8)
    assert prob.value("E", idx) == pytest.approx(sv[-1] ** 2, rel=1e-8)
    assert prob.value("O1", idx) == pytest.approx(np.prod(sv) ** (1 / sv.size) / np.sqrt(20), rel=1e-10)
    # I: mean over the task of trace(J_t Σ J_tᵀ) with the physical covariance Σ = (AᵀA)⁻¹ — no scaling involved
    Sigma = np.linalg.inv(A.T @ A)
    Jt = identification_jacobian(model, task)[:, :, model.index(list(prob.free))]
    ref = np.einsum("tri,ij,trj->t", Jt, Sigma, Jt).mean()
    assert prob.value("I", idx) == pytest.approx(ref, rel=1e-8)
    # D changes by the log of the squared scales only; O1 = exp(D/2p)/sqrt(N)
    assert prob.value("D", idx) == pytest.approx(np.linalg.slogdet(A.T @ A)[1] - 2 * np.log(s).sum(), rel=1e-10)


def test_rank_deficient_values(setup):
    _, _, _, prob = setup
    few = np.arange(3)  # 9 rows for 27 parameters
    assert prob.value("D", few) == -np.inf and prob.value("A", few) == np.inf and prob.value("I", few) == np.inf
    assert prob.value("E", few) == 0.0 and prob.value("O1", few) == 0.0


def test_i_criterion_is_the_calibrations_predicted_tcp_variance(setup, rng):
    """Fit the design's poses; the result's predicted TCP covariance has trace mean = (σ̂/σ)² · I."""
    model, pool, task, prob = setup
    d = select_design(prob, 25, criterion="I")
    data = measure_tcp(model, d.q, rng, noise_mm=SIGMA)
    res = identify_joint(model, Measurements(q=data.q, p_world=data.p_world, source="sim"))
    assert res.free == prob.free
    C = res.predicted_tcp_covariance(task)
    ratio = (res.sigma_hat / SIGMA) ** 2
    assert np.trace(C, axis1=1, axis2=2).mean() == pytest.approx(ratio * d.value, rel=1e-3)
    np.testing.assert_array_equal(expected_norm_mm(C), res.predicted_error_mm(task))
    # and the design's own prediction is the same quantity at σ
    e, rms = predicted_errors(prob, d.indices)
    assert rms == pytest.approx(np.sqrt(d.value), rel=1e-12)
    assert e.mean() == pytest.approx(d.predicted_mean_mm, rel=1e-12)


@pytest.mark.parametrize("criterion", ["D", "A", "I", "O1"])
def test_add_scores_batch_equals_loop(setup, rng, criterion):
    _, _, _, prob = setup
    M = prob.information(rng.choice(prob.n_candidates, 15, replace=False))
    Minv = np.linalg.inv(M)
    s = add_scores(criterion, M, Minv, prob.X, prob.W)
    for c in rng.choice(prob.n_candidates, 25, replace=False):
        M1 = M + prob.X[c].T @ prob.X[c]
        if criterion in ("D", "O1"):
            ref = -(np.linalg.slogdet(M1)[1] - np.linalg.slogdet(M)[1])
        elif criterion == "A":
            ref = np.trace(np.linalg.inv(M1)) - np.trace(Minv)
        else:
            ref = np.trace(prob.W @ np.linalg.inv(M1)) - np.trace(prob.W @ Minv)
        assert s[c] == pytest.approx(ref, rel=1e-7, abs=1e-12 * abs(np.trace(Minv)))


def test_e_scores_exact_where_they_decide(setup, rng):
    _, _, _, prob = setup
    M = prob.information(rng.choice(prob.n_candidates, 15, replace=False))
    s = add_scores("E", M, np.linalg.inv(M), prob.X)
    exact = np.array([np.linalg.eigvalsh(M + x.T @ x)[0] for x in prob.X])
    assert int(np.argmin(s)) == int(np.argmax(exact))
    assert -s.min() == pytest.approx(exact.max(), rel=1e-10)
    assert np.all(-s <= exact.max() * (1 + 1e-12))


def test_woodbury_updates(setup, rng):
    _, _, _, prob = setup
    M = prob.information(rng.choice(prob.n_candidates, 15, replace=False))
    x = prob.X[7]
    np.testing.assert_allclose(_woodbury_add(np.linalg.inv(M), x), np.linalg.inv(M + x.T @ x), rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(_woodbury_remove(np.linalg.inv(M + x.T @ x), x), np.linalg.inv(M), rtol=1e-7, atol=1e-12)


def _better_or_equal(c, a, b):
    """a no worse than b in criterion c (natural values)."""
    return a >= b * (1 - 1e-12) if c in ("D", "E", "O1") else a <= b * (1 + 1e-12)


@pytest.mark.parametrize("criterion", CRITERIA)
def test_exchange_never_worse_than_greedy_and_beats_random(setup, rng, criterion):
    _, _, _, prob = setup
    ex = select_design(prob, 20, criterion=criterion)
    gr = select_design(prob, 20, criterion=criterion, exchange=False)
    assert gr.status == "greedy_only" and ex.success
    assert ex.greedy_value == pytest.approx(gr.value, rel=1e-9)
    assert _better_or_equal(criterion, ex.value, gr.value)
    assert ex.indices.size == 20 == np.unique(ex.indices).size
    for _ in range(5):
        r = random_design(prob, 20, rng)
        assert _better_or_equal(criterion, ex.value, prob.value(criterion, r))
        assert not _better_or_equal(criterion, prob.value(criterion, r), ex.value)


def test_exchange_reaches_a_local_optimum(setup):
    """No single swap of the I design with any candidate improves it (the exchange's stopping rule)."""
    _, _, _, prob = setup
    d = select_design(prob, 15, criterion="I")
    assert d.status == "converged"
    best = d.value
    rest = np.setdiff1d(np.arange(prob.n_candidates), d.indices)
    for k in range(d.n):
        trial = np.tile(d.indices, (rest.size, 1))
        trial[:, k] = rest
        vals = [criterion_value(prob, "I", prob.information(t), n=d.n) for t in trial[::7]]
        assert min(vals) >= best * (1 - 1e-8)


def test_order_and_predicted_curve(setup):
    _, _, _, prob = setup
    d = select_design(prob, 20, criterion="I")
    c = d.predicted_rms_mm
    finite = np.isfinite(c)
    assert not finite[:8].any() and finite[9:].all()  # 27 parameters need 9 configurations
    assert np.all(np.diff(c[finite]) <= 1e-12)
    assert c[-1] == pytest.approx(np.sqrt(d.value), rel=1e-9)
    for k in (9, 14):
        assert c[k] == pytest.approx(np.sqrt(prob.value("I", d.indices[: k + 1])), rel=1e-8)


def test_target_mode_stops_at_the_target(setup):
    model, pool, task, prob = setup
    full = select_design(prob, 30, criterion="I")
    target = float(full.predicted_rms_mm[20])
    d = plan_measurements(model, pool, task, target_rms_mm=target, sigma_mm=SIGMA)
    assert d.status == "converged" and d.predicted_rms_mm[-1] <= target
    assert np.isnan(d.predicted_rms_mm[-2]) or d.predicted_rms_mm[-2] > target
    assert d.n <= 21
    miss = plan_measurements(model, pool, task, n=12, target_rms_mm=1e-4, sigma_mm=SIGMA)
    assert miss.status == "target_not_reached" and not miss.success and miss.n == 12


def test_measured_configurations_and_per_candidate_covariance(setup, rng):
    model, pool, task, prob = setup
    measured = sample_configurations(model, 12, rng)
    d = plan_measurements(model, pool, task, n=5, measured_q=measured, sigma_mm=SIGMA)
    assert np.isfinite(d.predicted_rms_mm).all()
    ref = design_problem(model, np.concatenate([measured, pool]), task_q=task, sigma_mm=SIGMA, free=d.free)
    all_idx = np.concatenate([np.arange(12), 12 + d.indices])
    assert d.predicted_rms_mm[-1] == pytest.approx(np.sqrt(ref.value("I", all_idx)), rel=1e-9)
    # scaling every covariance by 4 doubles the error and leaves the design unchanged
    base = plan_measurements(model, pool, task, n=15, sigma_mm=SIGMA)
    cov = np.broadcast_to(np.eye(3) * (2 * SIGMA) ** 2, (len(pool), 3, 3))
    scaled = plan_measurements(model, pool, task, n=15, covariance_mm2=cov)
    np.testing.assert_array_equal(scaled.indices, base.indices)
    assert scaled.predicted_rms_mm[-1] == pytest.approx(2 * base.predicted_rms_mm[-1], rel=1e-9)
    # a candidate measured badly is avoided
    bad = np.array(cov)
    bad[base.indices[0]] *= 1e6
    assert base.indices[0] not in plan_measurements(model, pool, task, n=15, covariance_mm2=bad).indices


def test_deterministic_for_a_pool(setup):
    _, _, _, prob = setup
    a = select_design(prob, 18, criterion="D")
    b = select_design(prob, 18, criterion="D")
    np.testing.assert_array_equal(a.indices, b.indices)


def test_errors(setup):
    model, pool, task, prob = setup
    with pytest.raises(DataError, match="unknown criterion 'X'"):
        select_design(prob, 5, criterion="X")
    with pytest.raises(DataError, match="must be an integer >= 1, got 0"):
        select_design(prob, 0)
    with pytest.raises(DataError, match="cannot choose 301 distinct configurations from a pool of 300"):
        select_design(prob, 301)
    no_task = design_problem(model, pool)
    with pytest.raises(DataError, match="need task configurations"):
        select_design(no_task, 5, criterion="I")
    with pytest.raises(DataError, match="the I criterion needs task configurations"):
        no_task.value("I", np.arange(12))
    with pytest.raises(DataError, match="target error: must be finite and > 0"):
        select_design(prob, 5, target_rms_mm=-1.0)
    with pytest.raises(DataError, match=r"candidate covariance: covariance must be \(300, 3, 3\)"):
        design_problem(model, pool, covariance_mm2=np.ones((3, 3)))
    bad = np.broadcast_to(np.eye(3), (300, 3, 3)).copy()
    bad[4] = -np.eye(3)
    with pytest.raises(DataError, match="covariance of candidate 4 is not positive definite"):
        design_problem(model, pool, covariance_mm2=bad)
    with pytest.raises(DataError, match="sigma_mm must be finite and > 0"):
        design_problem(model, pool, sigma_mm=0.0)
    with pytest.raises(DataError, match=r"candidate pool: expected a non-empty \(N, 6\) array"):
        design_problem(model, pool[:, :5])
    p = pool.copy()
    p[3, 2] = np.nan
    with pytest.raises(DataError, match="candidate pool: row 3 is not finite"):
        design_problem(model, p)
    with pytest.raises(DataError, match="unknown parameter 'joint9.d'"):
        design_problem(model, pool, free=["joint9.d"])
    with pytest.raises(DataError, match="give the number of measurements or a target error"):
        plan_measurements(model, pool, task)


def test_closed_form_3x3_smallest_eigenvalue(rng):
    from aimmcal.design.select import _sym3_inverse_det, _sym3_lambda_min

    A = rng.standard_normal((200, 3, 3))
    A = A + np.swapaxes(A, 1, 2)
    A[:3] = np.eye(3) * 2.5  # triple eigenvalue
    A[3] = np.diag([1.0, 1.0, 4.0])  # double smallest
    np.testing.assert_allclose(_sym3_lambda_min(A), np.linalg.eigvalsh(A)[:, 0], atol=1e-12)
    inv, det = _sym3_inverse_det(A)
    np.testing.assert_allclose(det, np.linalg.det(A), rtol=1e-10, atol=1e-12)
    ok = np.abs(det) > 1e-3
    np.testing.assert_allclose(inv[ok], np.linalg.inv(A[ok]), rtol=1e-8, atol=1e-10)


def test_design_results_on_the_result_base():
    from aimmcal.design.bound import RelaxationBound
    from aimmcal.design.plan import DesignSummary
    from aimmcal.design.select import Design
    from aimmcal.result import Result

    assert all(issubclass(c, Result) for c in (Design, RelaxationBound, DesignSummary))
