"""Model inadequacy from held-out stations; the unidirectional approach of measured and task poses."""

import numpy as np
import pytest

from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import identify_joint
from aimmcal.kinematics import kuka_kr500, kuka_kr500_paper_truth, sample_configurations, tcp_position
from aimmcal.workflow.inadequacy import excess_variance, held_out_stations, marginal_blocks
from aimmcal.workflow.online import approach, pre_pose, predicted_error_mm


def test_excess_variance_is_the_residuals_beyond_their_covariance():
    r = np.array([[0.03, 0.0, 0.04], [0.0, 0.01, 0.0]])
    C = np.stack([np.eye(3) * 1e-4, np.diag([1e-4, 0.0, 2e-4])])
    # written out: (0.0025 + 0.0001 − 0.0003 − 0.0003) / 6
    assert excess_variance(r, C) == pytest.approx((0.0025 + 0.0001 - 0.0003 - 0.0003) / 6, rel=1e-12)
    assert excess_variance(r, C * 100) == 0.0  # more expected than seen: no inadequacy, not a negative one
    assert excess_variance(np.zeros((0, 3)), np.zeros((0, 3, 3))) == 0.0


def test_marginal_blocks_are_the_diagonal_blocks():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(9, 9))
    C = A @ A.T
    d = Measurements(q=np.zeros((3, 6)), p_world=np.zeros((3, 3)), sigma_mm=np.ones(3), covariance_mm2=C)
    B = marginal_blocks(d)
    for i in range(3):
        np.testing.assert_array_equal(B[i], C[3 * i : 3 * i + 3, 3 * i : 3 * i + 3])
    d2 = Measurements(q=np.zeros((2, 6)), p_world=np.zeros((2, 3)), sigma_mm=np.array([0.1, 0.2]))
    np.testing.assert_allclose(marginal_blocks(d2), [np.eye(3) * 0.01, np.eye(3) * 0.04])


def _truth_p(truth, q, extra_urad):
    """The truth's TCP with a joint error of a form no kinematic model has: ``A sin(3 q)`` per joint."""
    return tcp_position(truth, q + extra_urad * 1e-6 * np.sin(3.0 * q))


def _clusters(nominal, n, rng):
    centres = sample_configurations(nominal, n, rng)
    return np.concatenate([c + rng.normal(0, np.deg2rad(8.0), (15, 6)) for c in centres])


def _stations_data(extra_urad: float, rng: np.random.Generator):
    """Six clusters ("stations") of 15 configurations; the truth is a perturbed KR500 with
    ``extra_urad`` of a third-harmonic joint error, measured with the stated σ = 0.01 mm."""
    nominal = kuka_kr500()
    truth = kuka_kr500_paper_truth()
    q = _clusters(nominal, 6, rng)
    st = np.repeat([f"S{i}" for i in range(6)], 15)
    p = _truth_p(truth, q, extra_urad) + rng.normal(0, 0.01, (len(q), 3))
    data = Measurements(q=q, p_world=p, sigma_mm=np.full(len(q), 0.01))
    return nominal, truth, data, st


@pytest.mark.parametrize("extra", [0.0, 60.0])
def test_held_out_stations_find_what_the_model_does_not_know(extra):
    rng = np.random.default_rng(5)
    nominal, truth, data, st = _stations_data(extra, rng)
    inad = held_out_stations(lambda d: identify_joint(nominal, d), data, st)
    assert inad.folds == 6 and inad.skipped == ()
    # the reference, from the truth: the full fit's error at new stations (fresh clusters, no noise)
    # beyond its own parameter covariance, per axis
    r = identify_joint(nominal, data)
    q = _clusters(nominal, 30, rng)
    e = _truth_p(truth, q, extra) - tcp_position(r.model, q)
    ref = (np.sum(e * e) / len(q) - np.trace(r.predicted_tcp_covariance(q), axis1=1, axis2=2).mean()) / 3.0
    if extra == 0.0:
        assert inad.sigma_mm < 0.006  # an adequate model: (almost) nothing beyond σ = 0.01 mm and the parameters
    else:
        assert ref > 0.02**2  # the form the model lacks leaves ≥ 0.02 mm per axis at new stations
        assert 0.6 <= inad.sigma_mm / np.sqrt(ref) <= 1.6, (inad.sigma_mm, np.sqrt(ref))


def test_held_out_stations_name_a_fold_that_cannot_be_fitted():
    from aimmcal.errors import IdentificationError

    nominal, _, data, st = _stations_data(0.0, np.random.default_rng(5))
    calls = []

    def fit(d):
        calls.append(len(d))
        if len(calls) == 2:
            raise IdentificationError("too few configurations")
        return identify_joint(nominal, d)

    inad = held_out_stations(fit, data, st)
    assert inad.folds == 5 and inad.skipped == ("S1",)
    with pytest.raises(ValueError, match="one station per measurement"):
        held_out_stations(fit, data, st[:-1])
    assert held_out_stations(fit, data, np.full(len(st), "S0")).folds == 0  # one station: no estimate


def test_inadequacy_adds_to_the_predicted_error():
    nominal, _, data, st = _stations_data(0.0, np.random.default_rng(5))
    r = identify_joint(nominal, data)
    q = data.q[:10]
    base = predicted_error_mm(r, q, 0.0)
    s2 = 0.03**2
    more = predicted_error_mm(r, q, 0.0, inadequacy_mm2=s2)
    # E‖δ‖ of N(0, C + s² I), by an independent Monte Carlo
    C = r.predicted_tcp_covariance(q) + s2 * np.eye(3)
    z = np.random.default_rng(9).standard_normal((20000, 3))
    mc = np.array([np.linalg.norm(z @ np.linalg.cholesky(c).T, axis=1).mean() for c in C])
    np.testing.assert_allclose(more, mc, rtol=0.02)
    assert np.all(more > base)


def test_approach_goes_through_the_pre_pose():
    moves = []

    class Dev:
        def move_to(self, q):
            moves.append(np.array(q))
            return q

    q = np.deg2rad([10.0, -20.0, 30.0, 0.0, 45.0, 5.0])
    approach(Dev(), q, np.deg2rad(0.5))
    assert len(moves) == 2
    np.testing.assert_allclose(moves[0], q - np.deg2rad(0.5))
    np.testing.assert_array_equal(moves[1], q)
    assert np.all(moves[1] > moves[0])  # every joint arrives moving upward
    moves.clear()
    approach(Dev(), q, 0.0)
    assert len(moves) == 1
    np.testing.assert_array_equal(pre_pose(q[None], 0.1), q[None] - 0.1)


def test_a_unidirectional_approach_makes_lost_motion_the_same_at_every_visit():
    from dataclasses import replace
    from types import SimpleNamespace

    from aimmcal.simulation.scoring import task_visits
    from aimmcal.simulation.twin import DigitalTwin
    from aimmcal.simulation.workshop import load_workshop_and_simulation

    ws, sim = load_workshop_and_simulation(None)
    sim = replace(sim, budget=sim.budget.only("arm.lost_motion_urad"))  # lost motion alone: no random error
    twin = DigitalTwin(ws, sim, 0)
    twin._drive_to(ws.workstations[0].name)
    q = np.deg2rad([[5.0, -10.0, 20.0, 10.0, 40.0, 0.0]])
    above, below = q + np.deg2rad(3.0), q - np.deg2rad(3.0)
    rng = np.random.default_rng(0)
    # straight to q: the side depends on where the arm came from (joint 1 shows the lost motion)
    from_above = twin.visit_tcp(np.concatenate([above, q]), rng=rng)[1]
    from_below = twin.visit_tcp(np.concatenate([below, q]), rng=rng)[1]
    assert np.linalg.norm(from_above - from_below) > 0.05
    # through the pre-pose: the same flank whatever came before
    uni = SimpleNamespace(options=SimpleNamespace(approach_deg=0.5))
    twin.visit_tcp(above, rng=rng)
    a = task_visits(twin, uni, q, None, rng)
    twin.visit_tcp(below, rng=rng)
    b = task_visits(twin, uni, q, None, rng)
    np.testing.assert_allclose(a, b, atol=1e-9)
    np.testing.assert_allclose(a[0], from_below, atol=1e-9)  # the approach from below
