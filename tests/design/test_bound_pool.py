"""The relaxation bound against designs and an independent solver; candidate pools and pose flags."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from aimmcal.design import (
    PoolLimits,
    candidate_pool,
    design_poses,
    design_problem,
    pose_flags,
    random_design,
    relaxation_bound,
    select_design,
)
from aimmcal.errors import DataError
from aimmcal.kinematics import forward_kinematics, kuka_kr500, sample_configurations, singular_margin


@pytest.fixture(scope="module")
def setup():
    model = kuka_kr500()
    g = np.random.default_rng(5)
    pool = sample_configurations(model, 250, g)
    task = sample_configurations(model, 30, g)
    return model, pool, task, design_problem(model, pool, task_q=task)


def test_bound_below_every_design(setup, rng):
    _, _, _, prob = setup
    n = 18
    b = relaxation_bound(prob, n)
    assert b.success and b.gap <= 2e-3
    assert b.weights.sum() == pytest.approx(n) and b.weights.min() >= 0
    d = select_design(prob, n, criterion="I")
    # at N = 18 for 27 parameters the integer design is ~20 % above its relaxation (≈ 1 % at N = 50 of 5000)
    assert b.lower_bound_ms_mm2 <= d.value <= 1.5 * b.lower_bound_ms_mm2
    for _ in range(5):
        assert b.lower_bound_ms_mm2 <= prob.value("I", random_design(prob, n, rng))
    assert b.lower_bound_ms_mm2 <= b.relaxed_ms_mm2 <= b.lower_bound_ms_mm2 / (1 - b.gap) * (1 + 1e-12)
    assert b.lower_bound_rms_mm == pytest.approx(np.sqrt(b.lower_bound_ms_mm2))


def test_bound_matches_an_independent_solver():
    """Small pool: SLSQP on the simplex reaches the relaxed optimum, which is above the bound."""
    model = kuka_kr500()
    g = np.random.default_rng(9)
    prob = design_problem(model, sample_configurations(model, 40, g), task_q=sample_configurations(model, 10, g))
    n = 12
    G = np.einsum("kri,krj->kij", prob.X, prob.X)

    def f(w):
        return np.trace(prob.W @ np.linalg.inv(np.tensordot(w, G, 1)))

    sol = minimize(
        f,
        np.full(40, n / 40),
        method="SLSQP",
        bounds=[(0, None)] * 40,
        constraints=[{"type": "eq", "fun": lambda w: w.sum() - n}],
        options={"maxiter": 500, "ftol": 1e-14},
    )
    b = relaxation_bound(prob, n, rtol=1e-4)
    assert b.lower_bound_ms_mm2 <= sol.fun * (1 + 1e-9)
    assert b.relaxed_ms_mm2 == pytest.approx(sol.fun, rel=2e-4)


def test_bound_with_measured_configurations(setup, rng):
    model, pool, task, _ = setup
    measured = sample_configurations(model, 10, rng)
    prob = design_problem(model, pool, task_q=task, measured_q=measured)
    b = relaxation_bound(prob, 6, rtol=1e-3)
    d = select_design(prob, 6, criterion="I")
    assert b.lower_bound_ms_mm2 <= d.value
    assert b.lower_bound_ms_mm2 > 0


def test_bound_errors(setup):
    model, pool, _, prob = setup
    with pytest.raises(DataError, match="the relaxation bound needs task configurations"):
        relaxation_bound(design_problem(model, pool), 5)
    with pytest.raises(DataError, match="must be an integer >= 1, got 0"):
        relaxation_bound(prob, 0)
    with pytest.raises(DataError, match=r"rtol must be in \(0, 1\), got 2"):
        relaxation_bound(prob, 5, rtol=2)


def test_safe_pool_respects_every_limit(rng):
    model = kuka_kr500()
    lim = PoolLimits.safe(model)
    q = candidate_pool(model, 400, rng, lim)
    assert q.shape == (400, 6)
    margin = np.deg2rad(10.0)
    assert np.all(q >= model.joint_limits[:, 0] + margin) and np.all(q <= model.joint_limits[:, 1] - margin)
    assert np.all(np.abs(q[:, 4]) >= np.deg2rad(15.0))
    assert np.all(forward_kinematics(model, q)[:, 2, 3] >= 100.0)
    assert np.all(singular_margin(model, q) >= 0.1)
    flags = pose_flags(model, q, limit_fraction=0.01)
    assert not flags.wrist.any() and not flags.near_limit.any()  # 10° is more than 1 % of every range here
    np.testing.assert_array_equal(
        candidate_pool(model, 50, np.random.default_rng(3), lim), candidate_pool(model, 50, np.random.default_rng(3), lim)
    )


def test_pose_flags_against_independent_geometry(rng):
    model = kuka_kr500()
    q = sample_configurations(model, 200, rng)
    f = pose_flags(model, q)
    lim = model.joint_limits
    span = lim[:, 1] - lim[:, 0]
    ref = (q < lim[:, 0] + 0.05 * span) | (q > lim[:, 1] - 0.05 * span)
    np.testing.assert_array_equal(f.near_limit, ref)
    np.testing.assert_array_equal(f.wrist, np.abs(q[:, 4]) < np.deg2rad(15.0))
    # the elbow angle of a spherical-wrist arm with parallel axes 2-3 depends on q3 only
    q2 = sample_configurations(model, 200, rng)
    q2[:, 2] = q[:, 2]
    np.testing.assert_allclose(pose_flags(model, q2).elbow_angle_deg, f.elbow_angle_deg, atol=1e-7)
    # where the elbow is stretched, the arm is singular (translation rank lost)
    grid = np.tile(q[0], (721, 1))
    grid[:, 2] = np.linspace(-np.pi, np.pi, 721)
    ang = pose_flags(model, grid).elbow_angle_deg
    k = int(np.argmin(ang))
    assert ang[k] < 0.5
    assert singular_margin(model, grid[k]) < 0.2 * singular_margin(model, grid[(k + 120) % 721])
    assert f.shares()["near_any"] == pytest.approx(f.any.mean())


def test_pool_errors(rng):
    model = kuka_kr500()
    with pytest.raises(DataError, match="margin: 100 deg leaves no range on joint 2"):
        candidate_pool(model, 10, rng, PoolLimits(margin_rad=np.deg2rad(100)))
    with pytest.raises(DataError, match="margin: must be finite and >= 0"):
        candidate_pool(model, 10, rng, PoolLimits(margin_rad=-0.1))
    with pytest.raises(DataError, match="min_abs_q: needs 6 values, got 2"):
        candidate_pool(model, 10, rng, PoolLimits(min_abs_q=(0.1, 0.2)))
    with pytest.raises(DataError, match="candidates: must be an integer >= 1, got 0"):
        candidate_pool(model, 0, rng)
    with pytest.raises(DataError, match="candidate pool: only 0 of 10 configurations passed the pool checks"):
        candidate_pool(model, 10, rng, PoolLimits(min_tcp_height_mm=1e5), max_draws=2)


def test_design_poses_is_deterministic_for_a_seed():
    model = kuka_kr500()
    a = design_poses(model, 12, np.random.default_rng(4), candidates=200, task_count=20)
    b = design_poses(model, 12, np.random.default_rng(4), candidates=200, task_count=20)
    c = design_poses(model, 12, np.random.default_rng(5), candidates=200, task_count=20)
    np.testing.assert_array_equal(a.design.q, b.design.q)
    assert not np.array_equal(a.design.q, c.design.q)
    assert a.bound.lower_bound_rms_mm <= a.design_rms_mm < a.random_rms_mm
    doc = a.to_dict()
    assert doc["poses"] == 12 and doc["candidates"] == 200 and doc["bound"]["design_above_bound"] >= 0
    with pytest.raises(DataError, match=r"candidates: must be an integer >= the number of poses \(12\), got 5"):
        design_poses(model, 12, np.random.default_rng(4), candidates=5)
