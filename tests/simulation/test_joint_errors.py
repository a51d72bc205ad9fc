"""Joint errors that are not iid draws: lost motion by approach, AR(1) visit errors, the periodic
gear term (independent computations, batch = loop, off switches)."""

from dataclasses import replace

import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.kinematics import forward_kinematics, kuka_kr500_paper_truth
from aimmcal.simulation.arm import AsBuiltArm, gravity_deflection, gravity_moments
from aimmcal.simulation.budget import ArmErrors, ErrorBudget, budget_from_dict
from aimmcal.simulation.joint_errors import (
    approach_sides,
    ar1,
    backlash_visibility,
    gear_error,
    lost_motion,
)

Q0 = np.deg2rad([10.0, 30.0, -20.0, 40.0, 50.0, 20.0])
NEW_OFF = {
    "lost_motion_urad": (0.0,) * 6,
    "visit_correlation": 0.0,
    "gear_error_urad": (0.0,) * 6,
    "link_bending": False,
    "joint_heating": False,
    "thermal_gradient_K_per_m": 0.0,
    "hall_drift_K_per_h": 0.0,
}


def test_approach_sides_follow_the_motion_and_keep_the_side_of_a_joint_at_rest():
    q = np.array([[0.0, 1.0], [0.5, 1.0], [0.2, 1.0], [0.2, 0.7], [0.2, 0.9]])
    s = approach_sides(q, [-1.0, 1.0], [1.0, -1.0])
    np.testing.assert_array_equal(s, [[1, -1], [1, -1], [-1, -1], [-1, -1], [-1, 1]])


def test_approach_sides_batch_equals_loop(rng):
    q = rng.normal(size=(40, 6))
    q[::3, 2] = q[::3, 2] * 0 + q[0, 2]  # some joints at rest between visits
    batch = approach_sides(q, None, None)
    prev, side, rows = None, None, []
    for qq in q:
        s = approach_sides(qq[None], prev, side)[0]
        rows.append(s)
        prev, side = qq, s
    np.testing.assert_array_equal(batch, np.array(rows))


def test_lost_motion_flips_sign_with_the_approach_direction_and_spans_the_full_width():
    m = kuka_kr500_paper_truth()
    width = (300.0, 300.0, 300.0, 300.0, 300.0, 300.0)
    e = replace(ErrorBudget.named("ideal").arm, lost_motion_urad=width)
    tau = gravity_moments(m, Q0[None], e)[0]
    vis = backlash_visibility(tau, e.lost_motion_preload_Nm)
    arm = AsBuiltArm(m, e)
    rng = np.random.default_rng(0)
    from_below = arm.true_joints(np.stack([Q0 - 0.01, Q0]), rng)[1]
    from_above = arm.true_joints(np.stack([Q0 + 0.01, Q0]), rng)[1]
    # the output trails the motor: short of q from below, beyond it from above
    d = from_above - from_below
    np.testing.assert_allclose(d, 300e-6 * vis, rtol=1e-12, atol=1e-15)
    assert vis[0] > 0.9 and vis[1] == 0.0 and vis[2] == 0.0  # joint 1 near unloaded (base tilt); 2, 3 held by gravity
    np.testing.assert_allclose(from_below - Q0, -150e-6 * vis, atol=1e-15)
    # the mean visit (no rng) has no lost motion and does not move the history
    visits = arm.history.visits
    np.testing.assert_allclose(arm.true_joints(Q0, None), Q0, atol=0)
    assert arm.history.visits == visits


def test_backlash_visibility_and_lost_motion_formulas():
    np.testing.assert_allclose(backlash_visibility([0.0, 50.0, 150.0, -75.0], [100.0, 100.0, 100.0, 0.0]), [1.0, 0.5, 0.0, 1.0])
    np.testing.assert_allclose(lost_motion([[1.0, -1.0, 1.0]], [2e-4, 2e-4, 4e-4], [1.0, 1.0, 0.25]), [[-1e-4, 1e-4, -0.5e-4]])


def test_history_is_shared_by_every_placement_of_one_arm():
    m = kuka_kr500_paper_truth()
    arm = AsBuiltArm(m, ErrorBudget().arm)
    moved = arm.with_base(np.eye(4))
    assert moved.history is arm.history
    np.testing.assert_array_equal(moved.gear_phases, arm.gear_phases)  # the base does not change the gears
    arm.true_joints(Q0[None], np.random.default_rng(1))
    np.testing.assert_array_equal(moved.history.q_prev, Q0)


def test_ar1_batch_equals_loop_and_zero_correlation_is_the_innovations(rng):
    w = rng.normal(size=(50, 6))
    batch = ar1(w, 0.7)
    state, rows = None, []
    for ww in w:
        e = ar1(ww[None], 0.7, state)[0]
        rows.append(e)
        state = e
    np.testing.assert_allclose(batch, np.array(rows), rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(ar1(w, 0.0), w)
    # the recursion by hand
    c = np.sqrt(1 - 0.49)
    np.testing.assert_allclose(batch[5], 0.7 * batch[4] + c * w[5], rtol=1e-12)
    with pytest.raises(ValueError, match=r"visit correlation must be in \[0, 1\)"):
        ar1(w, 1.0)


@pytest.mark.parametrize("phi", [0.5, 0.8])
def test_ar1_autocorrelation_and_marginal_sigma_over_seeds(phi):
    """Lag-1 autocorrelation within its two-sided 99.9 % bound on every seed, and σ preserved."""
    n = 4000
    for seed in range(5):
        w = np.random.default_rng(seed).normal(0.0, 14e-6, (n, 1))
        e = ar1(w, phi)[:, 0]
        r1 = np.corrcoef(e[:-1], e[1:])[0, 1]
        se = np.sqrt((1 - phi**2) / n) * 1.5  # Bartlett, plus margin for the estimate's bias
        assert abs(r1 - phi) < 3.29 * se
        assert e.std() == pytest.approx(14e-6, rel=0.08)


def test_gear_error_formula_zero_mean_and_peak_to_peak_bound():
    q = np.linspace(-np.pi, np.pi, 3601)[:, None] * np.ones(6)
    ph = np.tile([[0.3, 1.1]], (6, 1))
    e = gear_error(q, 30e-6, ph)
    np.testing.assert_allclose(e[100, 0], 30e-6 * (np.sin(q[100, 0] + 0.3) + 0.5 * np.sin(2 * q[100, 0] + 1.1)))
    assert abs(e[:-1].mean()) < 1e-9
    assert e.max() - e.min() <= 3 * 30e-6
    # in the arm: the figure is a peak-to-peak bound (A = figure / 3), the mean visit carries it
    m = kuka_kr500_paper_truth()
    arm = AsBuiltArm(m, replace(ErrorBudget.named("ideal").arm, gear_error_urad=(90.0,) * 6))
    np.testing.assert_allclose(arm.true_joints(Q0, None) - Q0, gear_error(Q0, 30e-6, arm.gear_phases), rtol=1e-12)


def test_gear_phases_differ_between_as_built_arms():
    m = kuka_kr500_paper_truth()
    other = m.with_parameters({"joint2.theta": m.as_dict()["joint2.theta"] + 1e-4})
    a, b = AsBuiltArm(m, ArmErrors()), AsBuiltArm(other, ArmErrors())
    assert not np.allclose(a.gear_phases, b.gear_phases)


def test_new_joint_sources_off_reproduce_the_iid_model_to_the_bit():
    """With lost motion, correlation and gear error off the arm draws what earlier versions drew."""
    m = kuka_kr500_paper_truth()
    e = replace(ErrorBudget().arm, **NEW_OFF)
    q = np.repeat(Q0[None], 7, axis=0)
    got = AsBuiltArm(m, e).true_joints(q, np.random.default_rng(5))
    r = np.random.default_rng(5)
    old = q + gravity_deflection(m, q, e) + r.normal(0.0, 14e-6, q.shape) + r.uniform(-0.5, 0.5, q.shape) * 2e-6
    np.testing.assert_array_equal(got, old)
    # and the ideal arm is the rigid chain
    ideal = AsBuiltArm(m, ErrorBudget.named("ideal").arm)
    np.testing.assert_allclose(ideal.T_world_tcp(q, 90.0, np.random.default_rng(0)), forward_kinematics(m, q), atol=1e-9)


def test_correlated_visits_keep_the_repeatability_and_correlate_consecutive_visits():
    m = kuka_kr500_paper_truth()
    e = replace(ErrorBudget.named("ideal").arm, repeatability_urad=14.0, visit_correlation=0.8)
    arm = AsBuiltArm(m, e)
    rng = np.random.default_rng(3)
    d = np.concatenate([arm.true_joints(Q0[None], rng) for _ in range(3000)]) - Q0  # one visit per call
    assert d.std() == pytest.approx(14e-6, rel=0.1)
    r1 = np.mean([np.corrcoef(d[:-1, j], d[1:, j])[0, 1] for j in range(6)])
    assert 0.75 < r1 < 0.85


def test_budget_profiles_and_the_sources_map():
    spec, mx, ideal = ErrorBudget(), ErrorBudget.named("paper-max"), ErrorBudget.named("ideal")
    need = {
        "lost_motion",
        "correlated_joint_error",
        "link_bending",
        "joint_heating",
        "thermal_gradient",
        "stand_growth",
        "tracker_air_drift",
    }
    figs = spec.source_figures()
    assert need <= set(figs)
    assert all({"figure", "unit", "reference"} <= set(v) for v in figs.values())
    assert figs["lost_motion"]["figure"] == [145.0] * 6 and figs["lost_motion"]["simulated"]
    assert figs["stand_growth"]["simulated"] and figs["tracker_air_drift"]["simulated"]  # the twin applies them
    assert not need & set(ideal.source_figures())
    assert mx.trackers.distance_sigma_um == 10.0 and mx.stations.lds_sigma_um == 10.0
    assert spec.trackers.distance_sigma_um == 5.0 and spec.stations.lds_sigma_um == 5.0
    assert mx.arm.lost_motion_urad == (291.0,) * 6 and mx.arm.gear_error_urad == (291.0,) * 6
    assert budget_from_dict(mx.to_dict()) == mx and budget_from_dict("paper-max") == mx
    alone = spec.only("arm.visit_correlation")
    assert alone.sources() == [
        "arm.repeatability_urad",
        "arm.visit_correlation",
        "trackers.distance_sigma_um",
        "stations.lds_sigma_um",
    ]
    assert spec.only("arm.lost_motion_urad").arm.lost_motion_preload_Nm == spec.arm.lost_motion_preload_Nm
    with pytest.raises(DataError, match=r"errors.arm.visit_correlation: expected a number in \[0, 1\)"):
        budget_from_dict({"arm": {"visit_correlation": 1.0}})
    with pytest.raises(DataError, match="unknown error profile 'harsh'.*paper-max"):
        ErrorBudget.named("harsh")


def test_run_accepts_every_profile_by_name():
    from aimmcal.errors import AimmcalError
    from aimmcal.session.simulated import errors_argument as _errors_arg

    assert [_errors_arg(p) for p in ("paper-spec", "paper-max", "ideal")] == ["paper-spec", "paper-max", "ideal"]
    with pytest.raises(AimmcalError, match="--errors: 'harsh' is neither paper-spec, paper-max, ideal nor a file"):
        _errors_arg("harsh")


def test_backlash_visibility_and_lost_motion_written_out():
    # issue 20 part 4 (survivors of bench/mutate.py): max(0, 1 − |τ|/τ_p), a preload of 0 shows it all;
    # the output lags by −s·b/2·v, v = 1 by default
    v = backlash_visibility([0.0, -0.25, 0.25, 0.5, 2.0, 0.5, 3.0], [0.5, 0.5, 1.0, 0.5, 4.0, 0.0, 0.0])
    np.testing.assert_allclose(v, [1.0, 0.5, 0.75, 0.0, 0.5, 1.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(lost_motion([[1.0, -1.0, 0.0]], [2e-4, 4e-4, 1e-4]), [[-1e-4, 2e-4, 0.0]], atol=1e-18)
    np.testing.assert_allclose(lost_motion([[1.0]], [2e-4], [0.25]), [[-2.5e-5]], atol=1e-18)
