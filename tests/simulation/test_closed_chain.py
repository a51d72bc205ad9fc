"""The simulated closed chain (and the experiment over it): recovery against truth, with a rail too."""

from __future__ import annotations

import json

import numpy as np
import pytest

from aimmcal.cli import main
from aimmcal.errors import DataError
from aimmcal.experiments.closed_chain import axis_angles, run_closed_chain_experiment, run_seed, ur_pair_chain
from aimmcal.identification.chain import analyze_loop_identifiability, loop_residuals
from aimmcal.simulation.closed_chain import (
    ChainTolerances,
    as_built_chain,
    close_loop,
    closed_configurations,
    simulate_chain_measurements,
)


@pytest.mark.parametrize("rail", [False, True])
def test_recovery_against_truth_over_seeds(rail):
    """Every parameter of the truth drawn; 4 seeds. The held-out loop error drops > 100x and matches
    the prediction; the joint-axis angles (independent of the loop's gauges) come back to ~10-30 µrad
    from ~5000 µrad, with errors the covariance predicts (z RMS two-sided)."""
    doc = run_closed_chain_experiment(range(4), rail=rail)
    s = doc["summary"]
    assert s["n_free"] == (50 if rail else 47)
    assert s["before_mm"] > 100 * s["after_mm"]
    assert 0.8 < s["after_mm"] / s["predicted_mm"] < 1.25
    assert 0.6 < s["model_error_mm"] / s["predicted_model_error_mm"] < 1.6
    assert s["angle_nominal_error_rms_urad"] > 100 * s["angle_error_rms_urad"]
    assert 0.6 < s["angle_z_rms"] < 1.5
    if rail:  # the rail's axis against both arms' first revolute axes is among the angles
        assert doc["angle_names"][0] == "arm1: axis 1 to 2"
        assert all(abs(sd["angle_error_urad"][0]) < 5 * 30 for sd in doc["seeds"])


def test_rail_is_identifiable_and_named():
    chain = ur_pair_chain(rail=True)
    rng = np.random.default_rng(2)
    q1, q2s = closed_configurations(chain, 80, rng, rail_stroke_mm=100.0)
    from aimmcal.identification.chain import ChainMeasurements

    rep = analyze_loop_identifiability(chain, ChainMeasurements(q1, close_loop(chain, q1, q2s)))
    why = {f.name: f.reason for f in rep.fixed}
    # the rail is arm 1's joint 1: its turn and offset are the loop's reference frame
    assert "reference frame" in why["arm1.joint1.theta"] and "reference frame" in why["arm1.joint1.d"]
    assert "arm1.joint2.alpha" in rep.free and "base2.rx" in rep.free and "base2.ry" in rep.free


def test_simulated_rows_close_the_true_loop_to_the_joint_noise():
    chain = ur_pair_chain()
    rng = np.random.default_rng(5)
    truth = as_built_chain(chain, ChainTolerances(), rng)
    q1, q2s = closed_configurations(truth, 30, rng)
    clean, q1t, q2t = simulate_chain_measurements(truth, q1, q2s, rng, joint_noise_urad=0.0)
    assert np.abs(loop_residuals(truth, clean.q1, clean.q2)[:, :3]).max() < 1e-7
    noisy, _, _ = simulate_chain_measurements(truth, q1, q2s, rng)
    r = np.linalg.norm(loop_residuals(truth, noisy.q1, noisy.q2)[:, :3], axis=1)
    assert 0.005 < r.mean() < 0.05  # 13 µrad per joint over ~1 m levers, 12 joints
    assert np.abs(loop_residuals(chain, clean.q1, clean.q2)).max() > 1.0  # the nominal chain does not close it


def test_as_built_draw_and_hold():
    chain = ur_pair_chain()
    t = as_built_chain(chain, ChainTolerances(), np.random.default_rng(0), only=["arm2.joint3.a"], hold={"base2.x": 1.0})
    moved = np.flatnonzero(t.parameters != chain.parameters)
    assert [chain.parameter_names[i] for i in moved] == ["base2.x", "arm2.joint3.a"]
    assert np.allclose(axis_angles(chain)[0][:1], np.pi / 2)  # UR joint 1 ⟂ joint 2


def test_errors():
    with pytest.raises(DataError, match="need rows >= 10"):
        run_seed(0, rows=3)
    with pytest.raises(DataError, match="joint_noise_urad must be >= 0"):
        simulate_chain_measurements(
            ur_pair_chain(), np.zeros((1, 6)), np.zeros((1, 6)), np.random.default_rng(0), joint_noise_urad=-1.0
        )


def test_experiment_cli(tmp_path, capsys):
    j = tmp_path / "e.json"
    assert main(["experiment", "closed-chain", "--seeds", "2", "--rows", "60", "--held-out", "20", "--json", str(j)]) == 0
    doc = json.loads(j.read_text())
    assert len(doc["seeds"]) == 2 and doc["summary"]["n_free"] == 47
    assert "joint-axis angles against truth" in capsys.readouterr().out
