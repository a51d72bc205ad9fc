"""The results of a study: the JSON document, the per-cell summary, the results table as CSV.

The summary groups the runs by their grid cell (every ``params`` value but ``replicate``) and
gives, per cell, the number of runs that succeeded and the mean, standard deviation (ddof 1),
minimum and maximum over them of ``after_mean_mm``, with the means of ``before_mean_mm``,
``predicted_mean_mm`` and ``variance_factor``. Keys are in ``docs/study.md``.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence

import numpy as np

from aimmcal.study.engine import StudyOutcome
from aimmcal.study.spec import AXES, StudySpec
from aimmcal.study.task import RESULT_KEYS, RunResult

__all__ = ["CELL_KEYS", "runs_csv", "study_document", "summarise"]

#: The ``params`` keys that name a grid cell (in the order of the table).
CELL_KEYS = tuple(reversed(AXES))


def _stat(values: list[float], fn) -> float | None:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(fn(np.asarray(v))) if v else None


def summarise(runs: Sequence[RunResult]) -> list[dict]:
    """One row per grid cell, in the order the cells first appear (see module docs)."""
    cells: dict[tuple, list[RunResult]] = {}
    for r in runs:
        cells.setdefault(tuple(r.params[k] for k in CELL_KEYS), []).append(r)
    rows = []
    for key, group in cells.items():
        ok = [r for r in group if r.success]
        after = [r.values["after_mean_mm"] for r in ok]
        rows.append({
            **dict(zip(CELL_KEYS, key, strict=True)),
            "runs": len(group),
            "succeeded": len(ok),
            "after_mean_mm": {"mean": _stat(after, np.mean), "std": _stat(after, lambda a: a.std(ddof=1) if a.size > 1 else 0.0),
                              "min": _stat(after, np.min), "max": _stat(after, np.max)},
            "after_max_mm": _stat([r.values["after_max_mm"] for r in ok], np.mean),
            "before_mean_mm": _stat([r.values["before_mean_mm"] for r in ok], np.mean),
            "predicted_mean_mm": _stat([r.values["predicted_mean_mm"] for r in ok], np.mean),
            "variance_factor": _stat([r.values["variance_factor"] for r in ok], np.mean),
        })  # fmt: skip
    return rows


def study_document(spec: StudySpec, outcome: StudyOutcome, *, preset: str | None = None) -> dict:
    """The results JSON of a study (``docs/study.md``, "JSON")."""
    results = outcome.runs
    ok = [r for r in results if r.success]

    def mean_of(key: str) -> float | None:
        return _stat([r.values[key] for r in ok], np.mean)

    return {
        "command": "study",
        "study": spec.name,
        "preset": preset,
        "description": spec.description,
        "units": {"length": "mm", "angle": "deg"},
        "seed": spec.seed,
        "experiment": "paper",
        "grid": {a: list(spec.axis_values(a)) for a in CELL_KEYS},
        "fixed": {"validation": spec.validation, "candidates": spec.candidates,
                  "orientation_noise_deg": spec.orientation_noise_deg, "methods": list(spec.methods)},
        "fleet": None if spec.fleet is None else spec.fleet.to_dict(),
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
    """The results table: one row per run (index, seed, the grid values, status, :data:`RESULT_KEYS`, seconds)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["index", "seed", *CELL_KEYS, "replicate", "status", *RESULT_KEYS, "seconds"])
    for r in results:
        w.writerow([r.index, r.seed, *(r.params[k] for k in CELL_KEYS), r.params["replicate"], r.status,
                    *("" if r.values[k] is None else repr(r.values[k]) for k in RESULT_KEYS), f"{r.seconds:.4f}"])  # fmt: skip
    return buf.getvalue()
