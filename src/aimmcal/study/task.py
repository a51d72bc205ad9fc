"""One run of a study: the paper experiment with the run's seed, noise, poses, design and robot.

:func:`run_one` is the function every engine calls (in this process, or pickled by reference to
a Dask worker, which must be able to ``import aimmcal``). It is pure: its result depends only on
the :class:`~aimmcal.study.grid.RunSpec`, and it runs under one BLAS thread whatever the
worker's environment, so results are bit-identical across engines. An identification that
cannot succeed (an :class:`~aimmcal.errors.AimmcalError`) is a failed run with its message, not
a failed study; anything else is a bug and propagates.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from aimmcal._threads import single_blas_thread
from aimmcal.errors import AimmcalError
from aimmcal.result import Result
from aimmcal.study.grid import RunSpec

__all__ = ["RESULT_KEYS", "RunResult", "run_one"]

#: The numeric keys of a run (mm unless named otherwise), in the order of the results table.
RESULT_KEYS = (
    "before_mean_mm",
    "before_max_mm",
    "after_mean_mm",
    "after_max_mm",
    "after_rms_mm",
    "predicted_mean_mm",
    "variance_factor",
    "sigma_hat_mm",
    "rank",
    "condition_number",
    "iterations",
)


@dataclass(frozen=True)
class RunResult(Result):
    """What one run produced (see ``docs/study.md``, "JSON").

    ``status`` is ``"ok"``, ``"not_converged"`` (the first method's fit did not converge) or
    ``"failed"`` (an :class:`~aimmcal.errors.AimmcalError`, e.g. too few poses; ``message`` says it).
    ``values`` holds :data:`RESULT_KEYS` for the first method (``None`` for a failed run);
    ``methods`` the same per method; ``seconds`` is the run's own wall time on its worker and
    ``cpu_seconds`` the CPU time of the thread that ran it (the only fields that differ between
    engines: on a shared machine the wall time grows with the load, the CPU time hardly).
    ``experiment`` is ``"paper"`` or ``"online"`` (whose ``values`` are
    :data:`aimmcal.study.online_task.ONLINE_RESULT_KEYS`, without ``methods`` and the design prediction).
    """

    index: int
    seed: int
    params: dict
    success: bool
    status: str
    message: str
    values: dict
    methods: dict = field(default_factory=dict)
    design_predicted_mean_mm: float | None = None
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    experiment: str = "paper"

    def to_dict(self) -> dict:
        doc = {
            "index": self.index,
            "seed": self.seed,
            "params": dict(self.params),
            "success": self.success,
            "status": self.status,
            "message": self.message,
        }
        doc.update(self.values)
        if self.experiment == "paper":
            doc["design_predicted_mean_mm"] = self.design_predicted_mean_mm
            doc["methods"] = {m: dict(v) for m, v in self.methods.items()}
        doc["seconds"] = self.seconds
        doc["cpu_seconds"] = self.cpu_seconds
        return doc


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _values(outcome) -> dict:
    r, ev = outcome.result, outcome.evaluation
    return {
        "before_mean_mm": float(ev.before.mean),
        "before_max_mm": float(ev.before.max),
        "after_mean_mm": float(ev.after.mean),
        "after_max_mm": float(ev.after.max),
        "after_rms_mm": float(ev.after.rms),
        "predicted_mean_mm": _finite(outcome.predicted_after_mean_mm),
        "variance_factor": _finite(r.variance_factor),
        "sigma_hat_mm": _finite(r.sigma_hat),
        "rank": int(r.rank),
        "condition_number": _finite(r.condition_number),
        "iterations": int(r.iterations),
    }


def truth_of(run: RunSpec):
    """The simulated arm of ``run``: the paper's Table-3 arm or the fleet member."""
    from aimmcal.kinematics.presets import kuka_kr500_paper_truth
    from aimmcal.study.fleet import fleet_robot

    if run.robot == "paper":
        return kuka_kr500_paper_truth()
    return fleet_robot(run.fleet, run.study_seed, int(run.robot.split("-", 1)[1]))


def run_one(run) -> RunResult:
    """Simulate, identify and evaluate one run (see module docs): a :class:`RunSpec` of the paper
    experiment, or an :class:`~aimmcal.study.online.OnlineRunSpec` (:func:`aimmcal.study.online_task.run_online`)."""
    from aimmcal.experiments.paper import run_paper_experiment

    if not isinstance(run, RunSpec):
        from aimmcal.study.online_task import run_online

        return run_online(run)

    t0, c0 = time.perf_counter(), time.thread_time()
    with single_blas_thread():
        try:
            exp = run_paper_experiment(
                poses=run.poses,
                validation=run.validation,
                noise_mm=run.noise_mm,
                seed=run.seed,
                methods=run.methods,
                orientation_noise_deg=run.orientation_noise_deg,
                truth=truth_of(run),
                design=run.design,
                candidates=run.candidates,
            )
        except AimmcalError as exc:
            return RunResult(
                index=run.index,
                seed=run.seed,
                params=run.params,
                success=False,
                status="failed",
                message=" ".join(str(exc).split()),
                values=dict.fromkeys(RESULT_KEYS),
                seconds=time.perf_counter() - t0,
                cpu_seconds=time.thread_time() - c0,
            )
    methods = {m: _values(o) for m, o in exp.outcomes.items()}
    first = exp.outcomes[run.methods[0]].result
    design = None if exp.design is None else _finite(float(exp.design.design_errors.mean()))
    return RunResult(
        index=run.index,
        seed=run.seed,
        params=run.params,
        success=bool(first.success),
        status="ok" if first.success else "not_converged",
        message=str(first.message),
        values=methods[run.methods[0]],
        methods=methods,
        design_predicted_mean_mm=design,
        seconds=time.perf_counter() - t0,
        cpu_seconds=time.thread_time() - c0,
    )
