"""What ``Simulation.Score`` needs of a run, and the scores it sends back.

The scorer (:func:`aimmcal.simulation.scoring.score`) reads a run's task configurations, the models
it calibrated and planned with, its rough bases, its station poses and how its task program
approaches each pose (``options.approach_deg``); :func:`score_request`
takes exactly these from an :class:`~aimmcal.workflow.online.OnlineRun` on the client, and
:func:`run_view` gives the server an object with the same attributes. The scores travel back as
the fields of :class:`~aimmcal.simulation.scoring.Scores` (:func:`scores_fields`,
:func:`scores_from_fields`: on the client, an object with the same fields, so that the client
imports nothing of :mod:`aimmcal.simulation`; :data:`SCORE_FIELDS` is checked against ``Scores``
by the tests).
"""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace
from typing import Any

import numpy as np

from aimmcal.result import Result


def score_request(run: Any) -> dict:
    """The parts of ``run`` the scorer reads (a dict of arrays, models and names; codec-encodable)."""
    model = lambda r: None if r is None else r.model  # noqa: E731
    return {
        "task_q": run.task_q,
        "controller": run.controller,
        "model": run.result.model,
        "geometric_only": model(run.geometric_only),
        "compensation_q": run.compensation.q,
        "compensation_success": np.asarray(run.compensation.solved, dtype=bool),
        "desired": run.desired,
        "second_task_q": run.second_task_q,
        "second_controller": run.second_controller,
        "second_model": model(run.second_result),
        "rough_base": dict(run.rough_base),
        "T_world_station": {k: v.T for k, v in run.network.T_world_station.items()},
        "joint_space_q": run.joint_space_q,
        "ir_cameras": tuple(run.ir_cameras),
        "approach_deg": float(run.options.approach_deg),
    }


REQUEST_KEYS = frozenset(
    {
        "task_q",
        "controller",
        "model",
        "geometric_only",
        "compensation_q",
        "compensation_success",
        "desired",
        "second_task_q",
        "second_controller",
        "second_model",
        "rough_base",
        "T_world_station",
        "joint_space_q",
        "ir_cameras",
        "approach_deg",
    }
)


def run_view(workshop: Any, req: dict) -> SimpleNamespace:
    """An object with the attributes of an ``OnlineRun`` that the scorer reads, from a request."""
    if not isinstance(req, dict) or set(req) != REQUEST_KEYS:
        got = sorted(req) if isinstance(req, dict) else type(req).__name__
        raise ValueError(f"a score request has the keys {sorted(REQUEST_KEYS)}, got {got}")
    wrap = lambda m: None if m is None else SimpleNamespace(model=m)  # noqa: E731
    return SimpleNamespace(
        workshop=workshop,
        task_q=req["task_q"],
        controller=req["controller"],
        result=SimpleNamespace(model=req["model"]),
        geometric_only=wrap(req["geometric_only"]),
        compensation=SimpleNamespace(q=req["compensation_q"], solved=req["compensation_success"]),
        desired=req["desired"],
        second_task_q=req["second_task_q"],
        second_controller=req["second_controller"],
        second_result=wrap(req["second_model"]),
        rough_base=req["rough_base"],
        network=SimpleNamespace(T_world_station={k: SimpleNamespace(T=T) for k, T in req["T_world_station"].items()}),
        joint_space_q=req["joint_space_q"],
        ir_cameras=req["ir_cameras"],
        options=SimpleNamespace(approach_deg=float(req["approach_deg"])),  # the task program's approach (scoring.task_visits)
    )


def scores_fields(scores: Any) -> dict:
    """The fields of a ``Scores`` (a dataclass) as a dict, for the wire."""
    return {f.name: getattr(scores, f.name) for f in dataclasses.fields(scores)}


#: The fields of :class:`aimmcal.simulation.scoring.Scores`, in order.
SCORE_FIELDS = (
    "before",
    "after",
    "compensated",
    "geometric_only",
    "second_before",
    "second_after",
    "platform_error_mm",
    "base_error_mm",
    "station_error_mm",
    "ir_camera_position_error_mm_max",
    "truth_at_first",
    "errors",
    "iso9283",
    "joint_space",
)


@dataclasses.dataclass(frozen=True, eq=False)
class CellScores(Result):
    """The scores a simulated cell's ``Simulation.Score`` sent (the fields of ``Scores``, read-only).

    As :class:`~aimmcal.simulation.scoring.Scores`: ``success`` True, ``status`` ``"scored"``.
    """

    before: Any
    after: Any
    compensated: Any
    geometric_only: Any
    second_before: Any
    second_after: Any
    platform_error_mm: dict
    base_error_mm: dict
    station_error_mm: dict
    ir_camera_position_error_mm_max: float
    truth_at_first: Any
    errors: dict
    iso9283: dict | None
    joint_space: dict | None

    @property
    def success(self) -> bool:
        return True

    @property
    def status(self) -> str:
        return "scored"

    @property
    def message(self) -> str:
        return "scores sent by the simulated cell"


def scores_from_fields(fields: Any) -> CellScores:
    """The scores of :func:`scores_fields` (on the client); ValueError for another set of fields."""
    if not isinstance(fields, dict) or tuple(fields) != SCORE_FIELDS:
        got = list(fields) if isinstance(fields, dict) else type(fields).__name__
        raise ValueError(f"Simulation.Score replied with the fields {got}, expected {list(SCORE_FIELDS)}")
    return CellScores(**fields)
