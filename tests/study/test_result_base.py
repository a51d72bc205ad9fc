"""A study's results on aimmcal.result.Result: a failed run is an entry, the study says how many."""

import pytest

from aimmcal.errors import IdentificationError
from aimmcal.result import Result
from aimmcal.study.engine import StudyOutcome
from aimmcal.study.task import RESULT_KEYS, RunResult


def _run(index, success):
    status, message = ("ok", "converged") if success else ("failed", "too few poses")
    return RunResult(index, index, {}, success, status, message, dict.fromkeys(RESULT_KEYS))


def test_run_and_study_results_on_the_base():
    ok, bad = _run(0, True), _run(1, False)
    assert isinstance(ok, Result) and ok.require() is ok
    with pytest.raises(IdentificationError, match="run 1: too few poses"):
        bad.require(source="run 1")
    study = StudyOutcome((ok, bad), "in-process", 1, None, 0.0, 0.0, 0.0)
    assert isinstance(study, Result) and not study.success and study.status == "failed_runs"
    assert study.message == "1 of 2 runs succeeded"
    all_ok = StudyOutcome((ok,), "in-process", 1, None, 0.0, 0.0, 0.0)
    assert all_ok.success and all_ok.status == "ok"
