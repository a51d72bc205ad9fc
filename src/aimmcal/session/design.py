"""``aimmcal design`` as one call: measurement configurations designed for a calibration (docs/design.md).

:func:`design` checks the paths and the numbers, builds the candidate pool's limits, reads the task
configurations (or draws ``task_count`` at random), designs the configurations
(:func:`aimmcal.design.design_poses`: greedy + exchange over the pool) and writes them, in measurement
order, as a joint CSV (``--out``) and the summary as ``--json``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace

import numpy as np

from aimmcal.errors import DataError
from aimmcal.result import Completed

__all__ = ["DesignRequest", "DesignSession", "design", "pool_limits"]


@dataclass(frozen=True)
class DesignRequest:
    """What ``aimmcal design`` is asked to do (the options of ``aimmcal design --help``; degrees and mm)."""

    robot: str
    poses: int
    criterion: str
    out_path: str
    controller_calibration: str | None = None
    task_path: str | None = None
    task_count: int = 200
    margin_deg: float | None = None
    min_wrist_deg: float | None = None
    floor_mm: float | None = None
    safe: bool = False
    candidates: int = 5000
    noise_mm: float = 0.1
    seed: int = 0
    json_path: str | None = None


@dataclass(frozen=True, eq=False)
class DesignSession(Completed):
    """What :func:`design` did: the checked ``criterion``, the ``model``, the design ``summary``
    (:class:`aimmcal.design.DesignSummary`), the measurement σ ``noise_mm`` and the ``document`` (``--json``)."""

    criterion: str
    model: object
    summary: object
    noise_mm: float
    document: dict

    @property
    def message(self) -> str:
        return str(self.summary.design.message)


def _finite(value: float, name: str, *, minimum: float = 0.0) -> float:
    if not np.isfinite(value) or value < minimum:
        raise DataError(f"must be a finite number >= {minimum:g}, got {value}", source=name)
    return float(value)


def _check(request: DesignRequest) -> tuple[str, float]:
    """The numbers; returns the checked criterion and σ (the path rule is the caller's)."""
    from aimmcal.design.criteria import check_criterion

    crit = check_criterion(request.criterion)
    if request.poses < 1:
        raise DataError(f"must be >= 1, got {request.poses}", source="--poses")
    if request.candidates < request.poses:
        raise DataError(f"must be >= --poses ({request.poses}), got {request.candidates}", source="--candidates")
    if request.task_count < 1:
        raise DataError(f"must be >= 1, got {request.task_count}", source="--task-count")
    noise = _finite(request.noise_mm, "--noise-mm")
    if noise <= 0:
        raise DataError(f"must be > 0, got {request.noise_mm}", source="--noise-mm")
    return crit, noise


def pool_limits(request: DesignRequest, model):
    """The candidate pool's limits: the safe pool or none, with the request's margin, wrist and floor."""
    from aimmcal.design import PoolLimits

    limits = PoolLimits.safe(model) if request.safe else PoolLimits()
    if request.margin_deg is not None:
        limits = replace(limits, margin_rad=float(np.deg2rad(_finite(request.margin_deg, "--margin-deg"))))
    if request.min_wrist_deg is not None:
        if model.n_joints != 6:
            raise DataError(f"needs a 6-axis arm, {model.name!r} has {model.n_joints} joints", source="--min-wrist-deg")
        w = float(np.deg2rad(_finite(request.min_wrist_deg, "--min-wrist-deg")))
        limits = replace(limits, min_abs_q=tuple(w if j == 4 else 0.0 for j in range(6)))
    if request.floor_mm is not None:
        limits = replace(limits, min_tcp_height_mm=_finite(request.floor_mm, "--floor-mm", minimum=-np.inf))
    limits.check(model)
    return limits


def _task(request: DesignRequest, model):
    """The task configurations of ``--task`` (rad), or None (random ones)."""
    from aimmcal.io.joints import read_joint_csv

    if not request.task_path:
        return None
    task = read_joint_csv(request.task_path, model)
    outside = np.flatnonzero(~model.within_limits(task))
    if outside.size:
        raise DataError(f"task configuration {int(outside[0]) + 1} is outside the joint limits", source=request.task_path)
    return task


def design(request: DesignRequest) -> DesignSession:
    """Run ``aimmcal design`` (module docs)."""
    from aimmcal.design import design_poses
    from aimmcal.io.atomic import atomic_write_text
    from aimmcal.io.joints import write_joint_csv
    from aimmcal.io.robot_file import load_robot

    crit, noise = _check(request)
    model = load_robot(request.robot, request.controller_calibration)
    limits = pool_limits(request, model)
    task = _task(request, model)
    s = design_poses(
        model,
        request.poses,
        np.random.default_rng(request.seed),
        criterion=crit,
        candidates=request.candidates,
        limits=limits,
        task_q=task,
        task_count=request.task_count,
        sigma_mm=noise,
    )
    d = s.design
    write_joint_csv(
        request.out_path,
        model,
        d.q,
        comment=(
            f"aimmcal design: {crit}-optimal, {d.n} of {request.candidates} candidates, robot {model.name}, seed {request.seed}\n"
            f"in measurement order; predicted mean TCP error {s.design_errors.mean():.4f} mm at sigma {noise} mm"
        ),
    )
    doc = {"command": "design", "robot": model.name, "seed": request.seed, "task": request.task_path, **s.to_dict()}
    if request.json_path:
        atomic_write_text(request.json_path, json.dumps(doc, indent=2) + "\n")
    return DesignSession(criterion=crit, model=model, summary=s, noise_mm=noise, document=doc)
