"""The sensitivity study's cases, summary and command-line errors (the runs themselves are in docs/workshop.md)."""

import numpy as np
import pytest

from aimmcal.cli import main
from aimmcal.errors import DataError
from aimmcal.experiments.sensitivity import markdown_table, sensitivity_cases, summarise
from aimmcal.simulation.budget import NOT_APPLIED, ErrorBudget


def test_cases_cover_every_source_alone_and_the_estimator_choices():
    cases = sensitivity_cases()
    labels = [c.label for c in cases]
    ideal = set(ErrorBudget.named("ideal").sources())
    for src in ErrorBudget().sources():
        if src not in ideal and src not in NOT_APPLIED:
            case = next(c for c in cases if c.label == f"ideal + {src}")
            # a correlation of the visit error needs the visit error it correlates
            extra = {"arm.repeatability_urad"} if src == "arm.visit_correlation" else set()
            assert set(case.budget.sources()) == ideal | {src} | extra
    assert "paper-spec (all sources)" in labels
    full = ErrorBudget()
    for src in set(full.sources()) - ideal:
        case = next(c for c in cases if c.label == f"paper-spec without {src}")
        assert set(case.budget.sources()) == set(full.sources()) - {src}
        assert case.budget.arm == full.arm or src.startswith("arm.")  # only the left-out section changes
    weights = {c.options.weighting for c in cases if c.label.startswith("paper-spec,")}
    assert weights == {"diagonal", "station", "full"}


def test_without_switches_one_source_off_and_names_an_unknown_one():
    spec = ErrorBudget()
    off = spec.without("stations.stand_drift_K_per_h")
    assert off.stations.stand_drift_K_per_h == 0.0 and off.stations.stand_height_mm == spec.stations.stand_height_mm
    assert off.arm == spec.arm and off.trackers == spec.trackers and off.profile == "paper-spec-stations.stand_drift_K_per_h"
    assert spec.without("arm.compliance").arm.compliance is False
    for bad in ("arm.gears", "arm.lost_motion_preload_Nm", "nothing"):  # not a switch
        with pytest.raises(DataError, match="unknown error source"):
            spec.without(bad)


def test_summary_and_table():
    rows = [
        {
            "case": "a",
            "seed": s,
            "after_mean_mm": m,
            "predicted_mm": 0.1,
            "variance_factor": 1.0,
            "initial_variance_factor": float("nan"),
        }
        for s, m in ((0, 0.1), (1, 0.3))
    ]
    (s,) = summarise(rows)
    assert s["seeds"] == 2 and np.isclose(s["after_mean_mm"], 0.2) and np.isclose(s["after_worst_seed_mm"], 0.3)
    table = markdown_table([s])
    assert "| a | 0.2000 | 0.3000 | 0.1000 | — → 1.00 |\n" in table and "joint space" not in table
    # with a task volume the whole joint space's columns are averaged and shown as well
    for r, j in zip(rows, (0.4, 0.6), strict=True):
        r.update(joint_space_mean_mm=j, joint_space_predicted_mm=0.45)
    (s,) = summarise(rows)
    assert np.isclose(s["joint_space_mean_mm"], 0.5)
    table = markdown_table([s])
    assert "whole joint space / mm" in table and "| a | 0.2000 | 0.3000 | 0.1000 | — → 1.00 | 0.5000 | 0.4500 |" in table


def test_bad_options(capsys):
    assert main(["experiment", "sensitivity", "--seeds", "x"]) == 2
    assert "--seeds: expected comma-separated integers" in capsys.readouterr().err
    assert main(["experiment", "sensitivity", "--case", "no such case"]) == 2
    assert "--case: no case label contains no such case" in capsys.readouterr().err
