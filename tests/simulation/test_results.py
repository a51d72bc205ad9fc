"""Scores and the experiments' results on :class:`aimmcal.result.Result`."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from aimmcal.cell.scoring import CellScores
from aimmcal.errors import IdentificationError
from aimmcal.experiments.base_station import BaseStationExperiment
from aimmcal.experiments.closed_chain import SeedOutcome
from aimmcal.experiments.network import LayoutDesign, NetworkExperiment
from aimmcal.experiments.paper import MethodOutcome, PaperExperiment
from aimmcal.result import Result
from aimmcal.simulation.scoring import Scores


@pytest.mark.parametrize(
    "cls", [Scores, CellScores, BaseStationExperiment, SeedOutcome, LayoutDesign, NetworkExperiment, MethodOutcome, PaperExperiment]
)
def test_every_result_is_a_result(cls):
    assert issubclass(cls, Result)


def _outcome(success: bool) -> MethodOutcome:
    fit = SimpleNamespace(success=success, message="converged" if success else "the cost still fell")
    return MethodOutcome(result=fit, evaluation=None, predicted_after_mm=None, seconds=0.0)  # type: ignore[arg-type]


def _paper(**outcomes: MethodOutcome) -> PaperExperiment:
    return PaperExperiment(None, None, None, None, 0.0, 0, outcomes)  # type: ignore[arg-type]


def test_method_outcome_is_its_identification():
    assert (_outcome(True).success, _outcome(True).status, _outcome(True).message) == (True, "ok", "converged")
    with pytest.raises(IdentificationError, match="the cost still fell"):
        _outcome(False).require()
    assert _outcome(False).status == "identification_failed"


def test_paper_experiment_reports_its_methods():
    both = _paper(joint=_outcome(True), paper=_outcome(True))
    assert (both.success, both.status, both.message) == (True, "ok", "2 of 2 methods identified (joint, paper)")
    one = _paper(joint=_outcome(True), paper=_outcome(False))
    assert (one.success, one.status) == (False, "partial")
    none = _paper(joint=_outcome(False))
    assert (none.status, none.message) == ("failed", "0 of 1 methods identified (none)")
    with pytest.raises(IdentificationError, match="0 of 1 methods identified"):
        none.require()
