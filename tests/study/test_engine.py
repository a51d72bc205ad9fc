"""Engines: the same per-run results in-process, on a Dask cluster and on a local process cluster;
a run equals the paper experiment it stands for; failures and bad addresses."""

from __future__ import annotations

import math

import numpy as np
import pytest
from tests.study.conftest import comparable

from aimmcal.errors import DataError
from aimmcal.experiments.paper import run_paper_experiment
from aimmcal.study import engine as engine_module
from aimmcal.study import expand, fleet_robot, run_one, run_study, study_document, study_from_mapping


@pytest.fixture(scope="module")
def in_process(tiny_spec):
    runs = expand(tiny_spec)
    seen = []
    outcome = run_study(runs, workers=1, progress=lambda done, total: seen.append((done, total)))
    assert seen == [(i + 1, len(runs)) for i in range(len(runs))]
    return runs, outcome


def test_in_process_outcome(in_process, tiny_spec):
    runs, outcome = in_process
    assert outcome.engine == "in-process" and outcome.workers == 1 and outcome.scheduler is None
    assert [r.index for r in outcome.runs] == list(range(8))
    assert all(r.success and r.status == "ok" for r in outcome.runs)
    assert outcome.wall_seconds >= outcome.compute_seconds > 0
    doc = study_document(tiny_spec, outcome)
    assert doc["engine"] == "in-process" and doc["n_runs"] == 8 and doc["failed"] == []
    r0 = doc["runs"][0]
    assert r0["params"] == {"noise_mm": 0.02, "poses": 20, "design": "random", "robot": "paper", "replicate": 0}
    for key in ("index", "seed", "after_mean_mm", "after_max_mm", "before_mean_mm", "predicted_mean_mm", "variance_factor"):
        assert key in r0
    assert len(doc["summary"]) == 4 and all(row["runs"] == 2 for row in doc["summary"])


def test_dask_cluster_gives_identical_runs(in_process, dask_cluster):
    runs, local = in_process
    seen = []
    remote = run_study(runs, scheduler=dask_cluster.scheduler_address, progress=lambda d, t: seen.append(d))
    assert remote.engine == "dask" and remote.workers == 2 and remote.scheduler == dask_cluster.scheduler_address
    assert sorted(seen) == list(range(1, 9))
    assert comparable([r.to_dict() for r in remote.runs]) == comparable([r.to_dict() for r in local.runs])


def test_local_process_cluster_gives_identical_runs(in_process):
    runs, local = in_process
    outcome = run_study(runs[:3], workers=2)
    assert outcome.engine == "local" and outcome.workers == 2
    assert comparable([r.to_dict() for r in outcome.runs]) == comparable([r.to_dict() for r in local.runs[:3]])


def test_a_run_is_the_paper_experiment_with_its_seed(in_process):
    runs, outcome = in_process
    run, res = runs[5], outcome.runs[5]
    exp = run_paper_experiment(poses=run.poses, validation=run.validation, noise_mm=run.noise_mm, seed=run.seed, methods=("joint",))
    o = exp.outcomes["joint"]
    assert res.values["after_mean_mm"] == o.evaluation.after.mean
    assert res.values["before_max_mm"] == o.evaluation.before.max
    assert res.values["predicted_mean_mm"] == o.predicted_after_mean_mm
    assert res.values["variance_factor"] == o.result.variance_factor


def test_error_tracks_noise_and_its_prediction_over_seeds():
    spec = study_from_mapping(
        {"seed": 1, "replicates": 4, "grid": {"noise_mm": [0.02, 0.2], "poses": [40]}, "fixed": {"validation": 50}}
    )
    out = run_study(expand(spec), workers=1).runs
    for noise in (0.02, 0.2):
        rs = [r for r in out if r.params["noise_mm"] == noise]
        after = np.mean([r.values["after_mean_mm"] for r in rs])
        pred = np.mean([r.values["predicted_mean_mm"] for r in rs])
        vf = np.mean([r.values["variance_factor"] for r in rs])
        assert 0.6 < after / pred < 1.6
        assert 0.5 < vf < 1.6  # σ̂² / σ² of the fits
        assert 0.15 * noise < after < 2.0 * noise
        assert all(r.values["before_mean_mm"] > 3.0 for r in rs)  # the Table-3 arm is millimetres off nominal


def test_fleet_run_uses_the_member_as_truth():
    spec = study_from_mapping(
        {"seed": 4, "grid": {"robot": ["fleet"], "poses": [30]}, "fleet": {"size": 2}, "fixed": {"validation": 20}}
    )
    runs = expand(spec)
    assert [r.robot for r in runs] == ["fleet-0", "fleet-1"]
    res = run_one(runs[1])
    exp = run_paper_experiment(
        poses=30, validation=20, noise_mm=0.1, seed=runs[1].seed, methods=("joint",), truth=fleet_robot(spec.fleet, 4, 1)
    )
    assert res.values["after_mean_mm"] == exp.outcomes["joint"].evaluation.after.mean


def test_designed_run_reports_the_design_prediction():
    spec = study_from_mapping({"grid": {"design": ["I"], "poses": [30]}, "fixed": {"validation": 20, "candidates": 200}})
    res = run_one(expand(spec)[0])
    assert res.success and res.params["design"] == "I"
    assert 0 < res.design_predicted_mean_mm < 1.0


def test_a_run_that_cannot_be_identified_is_a_failed_run_not_a_failed_study():
    spec = study_from_mapping({"grid": {"poses": [3]}, "fixed": {"validation": 5}})
    res = run_study(expand(spec), workers=1).runs[0]
    assert not res.success and res.status == "failed" and "\n" not in res.message and res.message
    assert all(res.values[k] is None for k in ("after_mean_mm", "predicted_mean_mm"))
    doc = res.to_dict()
    assert doc["after_mean_mm"] is None and math.isfinite(doc["seconds"])


def test_bad_engine_arguments(tiny_spec, monkeypatch):
    runs = expand(tiny_spec)[:1]
    with pytest.raises(DataError, match=r"^--workers: expected an integer >= 1, got 0$"):
        run_study(runs, workers=0)
    with pytest.raises(DataError, match=r"^--start-method: expected one of fork, spawn, got 'x'$"):
        run_study(runs, workers=2, start_method="x")
    monkeypatch.setattr(engine_module, "CONNECT_TIMEOUT_S", 0.5)
    with pytest.raises(DataError, match=r"^--scheduler: cannot reach a Dask scheduler at 'tcp://127\.0\.0\.1:9'"):
        run_study(runs, scheduler="tcp://127.0.0.1:9")


def test_engine_choice(monkeypatch):
    from aimmcal.study.engine import engine_for

    assert engine_for(1, None) == "in-process" and engine_for(3, None) == "local"
    assert engine_for(1, "tcp://127.0.0.1:8786") == "dask"
    monkeypatch.setattr(engine_module, "default_workers", lambda: 1)
    assert engine_for(None, None) == "in-process"
    monkeypatch.setattr(engine_module, "default_workers", lambda: 2)
    assert engine_for(None, None) == "local"
