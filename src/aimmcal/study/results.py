"""The results of a study: the JSON document, the per-cell summary, the results table as CSV.

The summary groups the runs by their grid cell (every ``params`` value but ``replicate``) and
gives, per cell, the number of runs that succeeded and the mean, standard deviation (ddof 1),
minimum and maximum over them of ``after_mean_mm``, with the means of the experiment's other
numbers (:data:`SUMMARY_MEANS`). Keys are in ``docs/study.md``.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence

import numpy as np

from aimmcal.study.engine import StudyOutcome
from aimmcal.study.online import ONLINE_AXES
from aimmcal.study.online_task import ONLINE_RESULT_KEYS
from aimmcal.study.spec import AXES, StudySpec
from aimmcal.study.task import RESULT_KEYS, RunResult

__all__ = ["CELL_KEYS", "SUMMARY_MEANS", "cell_keys", "result_keys", "runs_csv", "study_document", "summarise"]

#: The ``params`` keys that name a grid cell of the paper experiment (in the order of the table).
CELL_KEYS = tuple(reversed(AXES))

#: Per experiment: the run values whose mean over a cell's successful runs the summary gives.
SUMMARY_MEANS = {
    "paper": ("after_max_mm", "before_mean_mm", "predicted_mean_mm", "variance_factor"),
    "online": (
        "after_max_mm",
        "before_mean_mm",
        "compensated_mean_mm",
        "predicted_after_mean_mm",
        "variance_factor",
        "measurements",
        "second_station_mean_mm",
        "run_minutes",
    ),
}


def cell_keys(experiment: str) -> tuple[str, ...]:
    """The ``params`` keys that name a grid cell of ``experiment`` (``"paper"`` or ``"online"``)."""
    return ONLINE_AXES if experiment == "online" else CELL_KEYS


def result_keys(experiment: str) -> tuple[str, ...]:
    """The numbers of a run of ``experiment``, in the order of the results table."""
    return ONLINE_RESULT_KEYS if experiment == "online" else RESULT_KEYS


def _experiment(runs: Sequence[RunResult]) -> str:
    return runs[0].experiment if runs else "paper"


def _stat(values: list[float], fn) -> float | None:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(fn(np.asarray(v))) if v else None


def summarise(runs: Sequence[RunResult]) -> list[dict]:
    """One row per grid cell, in the order the cells first appear (see module docs)."""
    experiment = _experiment(runs)
    keys = cell_keys(experiment)
    cells: dict[tuple, list[RunResult]] = {}
    for r in runs:
        cells.setdefault(tuple(r.params[k] for k in keys), []).append(r)
    rows = []
    for key, group in cells.items():
        ok = [r for r in group if r.success]
        after = [r.values["after_mean_mm"] for r in ok]
        row = {
            **dict(zip(keys, key, strict=True)),
            "runs": len(group),
            "succeeded": len(ok),
            "after_mean_mm": {
                "mean": _stat(after, np.mean),
                "std": _stat(after, lambda a: a.std(ddof=1) if a.size > 1 else 0.0),
                "min": _stat(after, np.min),
                "max": _stat(after, np.max),
            },
        }
        row.update({k: _stat([r.values[k] for r in ok], np.mean) for k in SUMMARY_MEANS[experiment]})
        if experiment == "online":
            row["plausible"] = sum(bool(r.values["plausible"]) for r in ok)
        rows.append(row)
    return rows


def study_document(spec: StudySpec, outcome: StudyOutcome, *, preset: str | None = None) -> dict:
    """The results JSON of a study (``docs/study.md``, "JSON")."""
    results = outcome.runs
    ok = [r for r in results if r.success]

    def mean_of(key: str) -> float | None:
        return _stat([r.values[key] for r in ok], np.mean)

    experiment = getattr(spec, "experiment", "paper")
    if experiment == "online":
        setup = {
            "grid": {a: list(spec.axis_values(a)) for a in ONLINE_AXES},
            "fixed": {"weighting": spec.weighting, "vce": spec.vce},
            "workshops": {k: w.to_dict() for k, w in spec.workshops.items()},
        }
    else:
        setup = {
            "grid": {a: list(spec.axis_values(a)) for a in CELL_KEYS},
            "fixed": {
                "validation": spec.validation,
                "candidates": spec.candidates,
                "orientation_noise_deg": spec.orientation_noise_deg,
                "methods": list(spec.methods),
            },
            "fleet": None if spec.fleet is None else spec.fleet.to_dict(),
        }
    return {
        "command": "study",
        "study": spec.name,
        "preset": preset,
        "description": spec.description,
        "units": {"length": "mm", "angle": "deg"},
        "seed": spec.seed,
        "experiment": experiment,
        **setup,
        "n_runs": len(results),
        "succeeded": len(ok),
        "failed": [r.index for r in results if not r.success],
        "engine": outcome.engine,
        "workers": outcome.workers,
        "scheduler": outcome.scheduler,
        "wall_seconds": outcome.wall_seconds,
        "startup_seconds": outcome.startup_seconds,
        "compute_seconds": outcome.compute_seconds,
        "run_seconds_total": float(sum(r.seconds for r in results)),
        "run_cpu_seconds_total": float(sum(r.cpu_seconds for r in results)),
        # headline numbers of the run store (means over the runs that succeeded)
        "before": {"mean_mm": mean_of("before_mean_mm")},
        "after": {"mean_mm": mean_of("after_mean_mm")},
        "summary": summarise(results),
        "runs": [r.to_dict() for r in results],
    }


def runs_csv(results: Sequence[RunResult]) -> str:
    """The results table: one row per run (index, seed, the grid values, status, :func:`result_keys`, seconds;
    an empty cell for a missing value)."""
    experiment = _experiment(results)
    cells, values = cell_keys(experiment), result_keys(experiment)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["index", "seed", *cells, "replicate", "status", *values, "seconds"])
    for r in results:
        w.writerow(
            [
                r.index,
                r.seed,
                *("" if r.params[k] is None else r.params[k] for k in cells),
                r.params["replicate"],
                r.status,
                *("" if r.values[k] is None else repr(r.values[k]) for k in values),
                f"{r.seconds:.4f}",
            ]
        )
    return buf.getvalue()
