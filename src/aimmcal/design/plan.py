"""One-call entry points: plan measurements for a workflow, or design poses as ``aimmcal design`` does."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.design.bound import RelaxationBound, relaxation_bound
from aimmcal.design.criteria import check_criterion, criterion_value, design_problem
from aimmcal.design.pool import PoolLimits, PoseFlags, candidate_pool, pose_flags
from aimmcal.design.select import Design, predicted_errors, random_design, select_design
from aimmcal.errors import DataError
from aimmcal.kinematics.model import KinematicModel
from aimmcal.kinematics.sampling import sample_configurations
from aimmcal.result import Result
from aimmcal.transforms import Array


def plan_measurements(
    model: KinematicModel,
    q_pool: ArrayLike,
    task_q: ArrayLike,
    *,
    n: int | None = None,
    target_rms_mm: float | None = None,
    criterion: str = "I",
    sigma_mm: float = 0.1,
    covariance_mm2: ArrayLike | None = None,
    measured_q: ArrayLike | None = None,
    measured_sigma_mm: float | None = None,
    measured_covariance_mm2: ArrayLike | None = None,
    free: Sequence[str] | None = None,
    exchange: bool = True,
) -> Design:
    """Which candidates to measure, in order, and the predicted task error after each.

    Parameters
    ----------
    model : KinematicModel
        Current model (nominal or the latest estimate); Jacobians are taken there.
    q_pool : (K, n_joints) array_like
        Configurations that can be measured (rad).
    task_q : (T, n_joints) array_like
        Configurations the calibrated robot must be accurate at (rad).
    n : int, optional
        Number of measurements (the maximum with ``target_rms_mm``; default the pool size).
    target_rms_mm : float, optional
        Stop once the predicted RMS task error reaches this (mm).
    criterion : {"I", "D", "A", "E", "O1"}
    sigma_mm, covariance_mm2 :
        Measurement σ per axis (mm) of every candidate, or per-candidate covariances (K, 3, 3) (mm²).
    measured_q, measured_sigma_mm, measured_covariance_mm2 :
        Configurations already measured and their uncertainty (prior information).
    free : sequence of str, optional
        Parameters to plan for (default: identifiable on pool + measured).
    exchange : bool

    Returns
    -------
    Design
        ``indices`` into ``q_pool`` in measurement order; ``predicted_rms_mm[k]`` after the
        first k + 1 of them (with the already measured ones).
    """
    if n is None and target_rms_mm is None:
        raise DataError("give the number of measurements or a target error", source="plan_measurements")
    problem = design_problem(
        model,
        q_pool,
        task_q=task_q,
        sigma_mm=sigma_mm,
        covariance_mm2=covariance_mm2,
        measured_q=measured_q,
        measured_sigma_mm=measured_sigma_mm,
        measured_covariance_mm2=measured_covariance_mm2,
        free=free,
    )
    return select_design(
        problem, problem.n_candidates if n is None else n, criterion=criterion, target_rms_mm=target_rms_mm, exchange=exchange
    )


@dataclass(frozen=True, eq=False)
class DesignSummary(Result):
    """Result of :func:`design_poses`: the design, its bound and the random comparison
    (``success``, ``status`` and ``message`` are the design's).

    Attributes
    ----------
    design : Design
    bound : RelaxationBound or None
    q_pool, q_task : arrays (rad)
    limits : PoolLimits
    random_indices : (n,) int array
        A random design of the same size from the same pool (the comparison).
    design_errors, random_errors : (T,) arrays
        Predicted ``E‖δp_t‖`` (mm) at the task configurations.
    design_rms_mm, random_rms_mm : float
    random_value : float
        The criterion of the random design.
    design_flags, random_flags : PoseFlags
    sigma_mm : float
    seconds : float
        Wall time of pool, design and bound together.
    """

    design: Design
    bound: RelaxationBound | None
    q_pool: Array
    q_task: Array
    limits: PoolLimits
    random_indices: Array
    design_errors: Array
    random_errors: Array
    design_rms_mm: float
    random_rms_mm: float
    random_value: float
    design_flags: PoseFlags
    random_flags: PoseFlags
    sigma_mm: float
    seconds: float

    @property
    def success(self) -> bool:
        return self.design.success

    @property
    def status(self) -> str:
        return self.design.status

    @property
    def message(self) -> str:
        return self.design.message

    def to_dict(self) -> dict:
        """JSON document (see ``docs/design.md``)."""
        d, b = self.design, self.bound
        lim = self.limits

        def finite(v: float) -> float | None:
            return float(v) if np.isfinite(v) else None

        return {
            "units": {"length": "mm", "angle": "deg"},
            "criterion": d.criterion,
            "poses": d.n,
            "candidates": int(self.q_pool.shape[0]),
            "task_configurations": int(self.q_task.shape[0]),
            "sigma_mm": self.sigma_mm,
            "pool": {
                "margin_deg": float(np.rad2deg(lim.margin_rad)),
                "min_singular": lim.min_singular,
                "min_flange_height_mm": lim.min_flange_height_mm,
                "min_radius_mm": lim.min_radius_mm,
                "min_tcp_height_mm": lim.min_tcp_height_mm,
                "min_abs_q_deg": [float(np.rad2deg(v)) for v in lim.min_abs_q],
            },
            "free_parameters": list(d.free),
            "criterion_value": finite(d.value),
            "greedy_criterion_value": finite(d.greedy_value),
            "predicted_mean_mm": float(self.design_errors.mean()),
            "predicted_max_mm": float(self.design_errors.max()),
            "predicted_rms_mm": self.design_rms_mm,
            "predicted_rms_after_each_mm": [finite(v) for v in d.predicted_rms_mm],
            "bound": None
            if b is None
            else {
                "rms_mm": b.lower_bound_rms_mm,
                "relaxed_rms_mm": float(np.sqrt(b.relaxed_ms_mm2)),
                "relaxed_mean_mm": b.relaxed_mean_mm,
                "design_above_bound": self.design_rms_mm / b.lower_bound_rms_mm - 1.0,
                "gap": b.gap,
                "iterations": b.iterations,
                "status": b.status,
            },
            "random": {
                "predicted_mean_mm": float(self.random_errors.mean()),
                "predicted_max_mm": float(self.random_errors.max()),
                "predicted_rms_mm": self.random_rms_mm,
                "criterion_value": finite(self.random_value),
                "near": self.random_flags.shares(),
            },
            "near": self.design_flags.shares(),
            "swaps": d.swaps,
            "sweeps": d.sweeps,
            "design_seconds": d.seconds,
            "seconds": self.seconds,
            "success": d.success,
            "status": d.status,
            "message": d.message,
        }


def design_poses(
    model: KinematicModel,
    n: int,
    rng: np.random.Generator,
    *,
    criterion: str = "I",
    candidates: int = 5000,
    limits: PoolLimits | None = None,
    task_q: ArrayLike | None = None,
    task_count: int = 200,
    sigma_mm: float = 0.1,
    bound: bool = True,
) -> DesignSummary:
    """Draw a pool, design ``n`` poses, bound them, and compare with ``n`` random poses of the pool.

    The generator is used, in this order, for the pool (:func:`candidate_pool`), the task
    configurations when ``task_q`` is not given (``task_count`` from
    :func:`aimmcal.kinematics.sample_configurations`: the working volume, not the measurement pool),
    and the random comparison.
    """
    t0 = time.perf_counter()
    c = check_criterion(criterion)
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise DataError(f"must be an integer >= 1, got {n}", source="poses")
    if isinstance(candidates, bool) or int(candidates) != candidates or candidates < n:
        raise DataError(f"must be an integer >= the number of poses ({n}), got {candidates}", source="candidates")
    lim = PoolLimits() if limits is None else limits
    pool = candidate_pool(model, int(candidates), rng, lim)
    if task_q is None:
        if isinstance(task_count, bool) or int(task_count) != task_count or task_count < 1:
            raise DataError(f"must be an integer >= 1, got {task_count}", source="task count")
        task = sample_configurations(model, int(task_count), rng)
    else:
        task = np.asarray(task_q, dtype=float)
    problem = design_problem(model, pool, task_q=task, sigma_mm=sigma_mm)
    rows = problem.X.shape[1]
    if int(n) * rows < problem.n_free:
        raise DataError(
            f"{int(n)} poses give {int(n) * rows} equations for the {problem.n_free} free parameters; "
            f"ask for at least {-(-problem.n_free // rows)}",
            source="poses",
        )
    design = select_design(problem, int(n), criterion=c)
    rb = relaxation_bound(problem, int(n)) if bound else None
    seconds = time.perf_counter() - t0
    rnd = random_design(problem, int(n), rng)
    de, drms = predicted_errors(problem, design.indices)
    re_, rrms = predicted_errors(problem, rnd)
    return DesignSummary(
        design=design,
        bound=rb,
        q_pool=pool,
        q_task=task,
        limits=lim,
        random_indices=rnd,
        design_errors=de,
        random_errors=re_,
        design_rms_mm=drms,
        random_rms_mm=rrms,
        random_value=criterion_value(problem, c, problem.information(rnd), n=rnd.size),
        design_flags=pose_flags(model, design.q),
        random_flags=pose_flags(model, pool[rnd]),
        sigma_mm=float(sigma_mm),
        seconds=seconds,
    )
