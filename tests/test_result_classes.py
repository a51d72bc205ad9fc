"""One result type: every result class of the package derives from :class:`aimmcal.result.Result`.

A result class is found by what it carries, not by a list: a dataclass of ``aimmcal`` with a scalar field
named like an outcome flag (``success``, ``status``, ``ok``, ``found``, ``valid``, ``passed``,
``measurable``, ``converged``; per-entry arrays of a batch such as a sensor mask are data, not flags), or
one that derives from ``Result`` (private records of one function, ``_Name``, aside). Each must
derive from ``Result``, be frozen, and offer ``success``,
``status`` and ``message`` (fields, properties or class constants); the old flag names must be gone.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import pkgutil

import pytest

import aimmcal
from aimmcal.errors import IdentificationError, NotMeasurableError
from aimmcal.result import Result

FLAGS = {"success", "status", "ok", "found", "valid", "passed", "measurable", "converged"}
OLD_FLAGS = FLAGS - {"success", "status"}
# imported for its side effects in a worker process only (renices itself, sets the backend)
SKIP = {"aimmcal.report._figure_worker"}
# records that carry a status without being an outcome of a computation
RECORDS = {
    "aimmcal.io.store.RunRecord": "a stored run's row: its status is the recorded run's",
    "aimmcal.io.store.RunSummary": "a listed run of the store: its status is the recorded run's",
}
PER_ENTRY = ("Array", "ndarray", "NDArray", "tuple", "list")


def _flag_fields(cls) -> set[str]:
    return {f.name for f in dataclasses.fields(cls) if f.name in FLAGS and not any(t in str(f.type) for t in PER_ENTRY)}


def _modules():
    for info in pkgutil.walk_packages(aimmcal.__path__, "aimmcal."):
        if info.name not in SKIP:
            yield importlib.import_module(info.name)


def _result_like_classes():
    seen = {}
    for mod in _modules():
        for _, cls in inspect.getmembers(mod, inspect.isclass):
            if cls.__module__ != mod.__name__ or not dataclasses.is_dataclass(cls) or cls.__name__.startswith("_"):
                continue
            name = f"{cls.__module__}.{cls.__qualname__}"
            if name not in RECORDS and (_flag_fields(cls) or issubclass(cls, Result)):
                seen[name] = cls
    return seen


CLASSES = _result_like_classes()


def test_the_search_finds_the_package_results():
    names = {n.rsplit(".", 1)[1] for n in CLASSES}
    # a few that must be among them: if the search found none of these, it would check nothing
    assert {"CalibrationResult", "IKResult", "PlausibilityVerdict", "VarianceFactorTest", "MonitorResult"} <= names
    assert len(CLASSES) >= 40


@pytest.mark.parametrize("name", sorted(CLASSES))
def test_result_class_on_the_base(name):
    cls = CLASSES[name]
    assert issubclass(cls, Result), f"{name} does not derive from aimmcal.result.Result"
    assert cls.__dataclass_params__.frozen, f"{name} is not frozen"
    fields = {f.name for f in dataclasses.fields(cls)}
    for attr in ("success", "status", "message"):
        assert attr in fields or inspect.getattr_static(cls, attr, None) is not None, (
            f"{name} has no {attr} field, property or constant"
        )
    old = _flag_fields(cls) & OLD_FLAGS
    assert not old, f"{name} still has the flag(s) {sorted(old)}"


@dataclasses.dataclass(frozen=True)
class _Step(Result):
    success: bool
    status: str
    message: str


def test_require_returns_the_result_or_raises_its_message():
    ok = _Step(True, "converged", "3 iterations")
    assert ok.require() is ok
    with pytest.raises(IdentificationError, match=r"^the cost still fell$"):
        _Step(False, "not_converged", "the cost still fell").require()
    with pytest.raises(NotMeasurableError, match=r"^station BS3: out of range$"):
        _Step(False, "not_measurable", "out of range").require(NotMeasurableError, source="station BS3")
    with pytest.raises(IdentificationError, match=r"^not_converged$"):
        _Step(False, "not_converged", "").require()
