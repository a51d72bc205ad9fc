"""The paper's calibration experiment (section VI.B, Tables 1–4, Fig. 15) in simulation.

Truth is Table 3's "theoretical" KR500, nominal is Tables 1–2. Calibration and
validation configurations are drawn within the joint limits away from singularities
(:func:`aimmcal.kinematics.sample_configurations`); the measuring device adds Gaussian
noise of σ = ``noise_mm`` per axis to the true TCP positions (and, for the AX=YB stage of
the paper's method, reports orientations with σ = ``orientation_noise_deg`` per axis).
The estimators see only these measurements; truth is used afterwards for RES1/RES2.

With ``design`` other than ``"random"`` the calibration configurations are *designed*
(:func:`aimmcal.design.design_poses` on the nominal model, criterion ``design``): a pool of
``candidates`` configurations and 200 task configurations are drawn from a second generator
``default_rng([seed, 1])``, so the validation configurations and the measurement noise are the
same draws as in the random experiment of the same seed and size. The design assumes the
measurement σ = ``noise_mm`` (at least 1 µm, so that a noise-free run still has a finite prediction).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from aimmcal.design import DesignSummary, PoolLimits, design_poses
from aimmcal.design.criteria import CRITERIA
from aimmcal.errors import DataError
from aimmcal.evaluation import Evaluation, evaluate
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import CalibrationResult, identify_joint
from aimmcal.identification.paper import identify_paper
from aimmcal.identification.parameter_table import parameter_rows
from aimmcal.kinematics.model import KinematicModel
from aimmcal.kinematics.presets import kuka_kr500, kuka_kr500_paper_truth
from aimmcal.kinematics.sampling import sample_configurations
from aimmcal.result import Result
from aimmcal.simulation.tcp import measure_tcp
from aimmcal.transforms import Array

METHODS = ("joint", "paper")
DESIGNS = ("random", *CRITERIA)


@dataclass(frozen=True, eq=False)
class MethodOutcome(Result):
    """One identification method's result and its evaluation on the validation poses.

    ``success`` and ``message`` are the identification's; ``status`` ``"ok"`` or ``"identification_failed"``.
    """

    result: CalibrationResult
    evaluation: Evaluation
    predicted_after_mm: Array
    seconds: float

    @property
    def predicted_after_mean_mm(self) -> float:
        return float(self.predicted_after_mm.mean())

    @property
    def success(self) -> bool:
        return bool(self.result.success)

    @property
    def status(self) -> str:
        return "ok" if self.success else "identification_failed"

    @property
    def message(self) -> str:
        return str(self.result.message)


@dataclass(frozen=True, eq=False)
class PaperExperiment(Result):
    """Everything the experiment produced (inputs, truth for scoring, outcomes per method).

    ``success``: every method's identification succeeded (``status`` ``"ok"``, else ``"partial"``
    or ``"failed"``).
    """

    nominal: KinematicModel
    truth: KinematicModel
    q_calibration: Array
    q_validation: Array
    noise_mm: float
    seed: int
    outcomes: dict[str, MethodOutcome]
    design: DesignSummary | None = None

    @property
    def success(self) -> bool:
        return all(o.success for o in self.outcomes.values())

    @property
    def status(self) -> str:
        if self.success:
            return "ok"
        return "partial" if any(o.success for o in self.outcomes.values()) else "failed"

    @property
    def message(self) -> str:
        ok = [m for m, o in self.outcomes.items() if o.success]
        return f"{len(ok)} of {len(self.outcomes)} methods identified ({', '.join(ok) or 'none'})"


def run_paper_experiment(
    *,
    poses: int = 50,
    validation: int = 200,
    noise_mm: float = 0.1,
    seed: int = 0,
    methods: Sequence[str] = METHODS,
    orientation_noise_deg: float = 0.005,
    nominal: KinematicModel | None = None,
    truth: KinematicModel | None = None,
    progress: Callable[[str], None] | None = None,
    design: str = "random",
    candidates: int = 5000,
    pool_limits: PoolLimits | None = None,
) -> PaperExperiment:
    """Simulate, identify with each method, and evaluate (see module docs)."""
    if poses < 1 or validation < 1:
        raise DataError(f"poses and validation must be >= 1, got {poses} and {validation}", source="experiment paper")
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise DataError(f"unknown method {unknown[0]!r} (expected one of {METHODS})", source="--method")
    crit = design if design == "random" else str(design).upper()
    if crit not in DESIGNS:
        raise DataError(f"unknown design {design!r} (expected one of {', '.join(DESIGNS)})", source="--design")
    nominal = kuka_kr500() if nominal is None else nominal
    truth = kuka_kr500_paper_truth() if truth is None else truth
    rng = np.random.default_rng(seed)
    q_cal = sample_configurations(nominal, poses, rng)
    q_val = sample_configurations(nominal, validation, rng)
    summary = None
    if crit != "random":
        if progress:
            progress(f"designing {poses} poses ({crit}) from {candidates} candidates")
        summary = design_poses(
            nominal,
            poses,
            np.random.default_rng([seed, 1]),
            criterion=crit,
            candidates=candidates,
            limits=pool_limits,
            sigma_mm=max(noise_mm, 1e-3),
        )
        q_cal = summary.design.q
    data = measure_tcp(truth, q_cal, rng, noise_mm=noise_mm, orientation_noise_rad=np.deg2rad(orientation_noise_deg))
    p_val = measure_tcp(truth, q_val, rng, noise_mm=0.0).p_world
    positions_only = Measurements(q=data.q, p_world=data.p_world, sigma_mm=data.sigma_mm, source=data.source)
    outcomes = {}
    for method in methods:
        if progress:
            progress(f"identifying ({method})")
        t0 = time.perf_counter()
        if method == "joint":
            result = identify_joint(nominal, positions_only)
        else:
            result = identify_paper(nominal, data)
        seconds = time.perf_counter() - t0
        outcomes[method] = MethodOutcome(
            result=result,
            evaluation=evaluate(nominal, result.model, q_val, p_val),
            predicted_after_mm=result.predicted_error_mm(q_val),
            seconds=seconds,
        )
    return PaperExperiment(nominal, truth, q_cal, q_val, noise_mm, seed, outcomes, summary)


def outcome_summary(outcome: MethodOutcome, truth: KinematicModel | None = None) -> dict:
    """The JSON object of one method (see ``docs/formats.md``)."""
    r = outcome.result
    return {
        "method": r.method,
        "before": outcome.evaluation.before.to_dict(per_pose=True),
        "after": outcome.evaluation.after.to_dict(per_pose=True),
        "reduction": outcome.evaluation.reduction,
        "predicted_after_mean_mm": outcome.predicted_after_mean_mm,
        "rank": r.rank,
        "n_parameters": r.nominal.n_parameters,
        "n_free": len(r.free),
        "condition_number": r.condition_number,
        "fixed": list(r.fixed),
        "fixed_reasons": {f.name: f.reason for f in r.identifiability.fixed},
        "sigma_hat_mm": r.sigma_hat,
        "calibration_rms_mm": r.rms_mm,
        "iterations": r.iterations,
        "status": r.solver_status,
        "message": r.message,
        "seconds": outcome.seconds,
        "parameters": parameter_rows(r, truth),
    }


def experiment_summary(exp: PaperExperiment, primary: str) -> dict:
    """JSON document: the ``primary`` method's fields at top level, all methods under ``methods``."""
    methods = {m: outcome_summary(o, exp.truth) for m, o in exp.outcomes.items()}
    doc = {
        "experiment": "paper",
        "units": {"length": "mm", "angle": "deg"},
        "seed": exp.seed,
        "poses": int(exp.q_calibration.shape[0]),
        "validation": int(exp.q_validation.shape[0]),
        "noise_mm": exp.noise_mm,
        "noise_model": "Gaussian, sigma per world axis",
    }
    doc.update(methods[primary])
    doc["methods"] = methods
    doc["design"] = design_record(exp)
    return doc


def design_record(exp: PaperExperiment) -> dict:
    """The ``design`` object of the results JSON: criterion, pool, bound, prediction at design time."""
    if exp.design is None:
        return {"criterion": "random"}
    full = exp.design.to_dict()
    keep = (
        "criterion",
        "candidates",
        "task_configurations",
        "sigma_mm",
        "pool",
        "criterion_value",
        "predicted_mean_mm",
        "predicted_max_mm",
        "predicted_rms_mm",
        "bound",
        "random",
        "near",
        "swaps",
        "sweeps",
        "design_seconds",
        "seconds",
        "status",
        "message",
    )
    return {k: full[k] for k in keep}
