"""One run of an on-line study: ``aimmcal run``'s procedure in the digital twin, with the run's seed.

:func:`run_online` calls the public functions ``aimmcal run`` calls, in its order and with its
seeds: :func:`~aimmcal.workflow.workshop.load_workshop_and_simulation`,
``DigitalTwin(ws, sim, seed)``, :func:`~aimmcal.workflow.online.run_procedure` with
``default_rng([seed, 0])`` and :func:`~aimmcal.simulation.scoring.score` with ``default_rng([seed, 4])``,
so ``aimmcal run WORKSHOP --seed <seed> --errors <errors> --plan <plan> [--budget <budget>]``
reproduces it. Like :func:`aimmcal.study.task.run_one` it is pure, runs under one BLAS thread, and
turns an :class:`~aimmcal.errors.AimmcalError` into a failed run with its message.

The command's plausibility gate (which refuses to write an implausible robot file) is not a
reason to stop a study: the verdict is kept as ``plausible`` (see ``docs/study.md``).
"""

from __future__ import annotations

import math
import time

import numpy as np

from aimmcal._threads import single_blas_thread
from aimmcal.errors import AimmcalError, DataError
from aimmcal.study.online import OnlineRunSpec, file_sha256
from aimmcal.study.task import RunResult

__all__ = ["ONLINE_RESULT_KEYS", "run_online"]

#: The values of an on-line run (mm unless named otherwise), in the order of the results table.
ONLINE_RESULT_KEYS = (
    "before_mean_mm",
    "after_mean_mm",
    "after_max_mm",
    "compensated_mean_mm",
    "predicted_after_mean_mm",
    "variance_factor",
    "measurements",
    "second_station_mean_mm",
    "run_minutes",
    "rank",
    "plausible",
)


def _finite(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def _values(run, scores) -> dict:
    from aimmcal.identification.plausibility import check_plausibility

    verdict = check_plausibility(run.result.nominal, run.result, run.data, validation=run.validation)
    return {
        "before_mean_mm": float(scores.before.mean),
        "after_mean_mm": float(scores.after.mean),
        "after_max_mm": float(scores.after.max),
        "compensated_mean_mm": float(scores.compensated.mean),
        "predicted_after_mean_mm": _finite(float(run.predicted_after_mm.mean())),
        "variance_factor": _finite(run.result.variance_factor),
        "measurements": len(run.data),
        "second_station_mean_mm": None if scores.second_after is None else float(scores.second_after.mean),
        "run_minutes": float(scores.errors["run_minutes"]),
        "rank": int(run.result.rank),
        "plausible": bool(verdict.success),
    }


def run_online(run: OnlineRunSpec) -> RunResult:
    """Simulate one on-line calibration and score it against the twin's truth (see module docs)."""
    from aimmcal.simulation.scoring import score
    from aimmcal.simulation.twin import DigitalTwin
    from aimmcal.simulation.workshop import load_workshop_and_simulation
    from aimmcal.workflow import online

    t0, c0 = time.perf_counter(), time.thread_time()
    with single_blas_thread():
        try:
            if run.workshop_path is not None:
                try:
                    changed = file_sha256(run.workshop_path) != run.workshop_sha256
                except OSError as exc:
                    raise DataError(f"cannot read the workshop file ({exc.strerror})", source=run.workshop_path) from None
                if changed:
                    raise DataError("the workshop file changed since the study was read", source=run.workshop_path)
            ws, sim = load_workshop_and_simulation(run.workshop_path, errors=None if run.errors == "workshop" else run.errors)
            twin = DigitalTwin(ws, sim, run.seed)
            designed = run.plan == "designed"
            budget = (ws.plan_budget if run.budget is None else run.budget) if designed else None
            target = ws.measurement_target_mm if designed else None
            opts = online.ProcedureOptions(
                weighting=run.weighting, vce=run.vce, plan=run.plan, budget=budget, measurement_target_mm=target
            )
            res = online.run_procedure(ws, twin.devices(), np.random.default_rng([run.seed, 0]), options=opts)
            scores = score(res, twin, np.random.default_rng([run.seed, 4]))
            values = _values(res, scores)
        except AimmcalError as exc:
            return RunResult(
                index=run.index,
                seed=run.seed,
                params=run.params,
                success=False,
                status="failed",
                message=" ".join(str(exc).split()),
                values=dict.fromkeys(ONLINE_RESULT_KEYS),
                experiment="online",
                seconds=time.perf_counter() - t0,
                cpu_seconds=time.thread_time() - c0,
            )
    ok = bool(res.result.success)
    return RunResult(
        index=run.index,
        seed=run.seed,
        params=run.params,
        success=ok,
        status="ok" if ok else "not_converged",
        message=str(res.result.message),
        values=values,
        experiment="online",
        seconds=time.perf_counter() - t0,
        cpu_seconds=time.thread_time() - c0,
    )
