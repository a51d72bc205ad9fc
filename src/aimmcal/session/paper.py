"""``aimmcal experiment paper`` as one call: the paper's KR500 calibration experiment in simulation.

:func:`paper` checks the numbers and the outputs, runs the experiment
(:func:`aimmcal.experiments.paper.run_paper_experiment`: both methods, optionally on designed
configurations), builds its summary (:func:`aimmcal.experiments.paper.experiment_summary`) and writes
``--out`` (the Fig. 15 plot and a calibrated robot per method: all, or none) and ``--json``.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aimmcal.errors import DataError
from aimmcal.result import Completed

__all__ = ["PAPER_FILES", "PaperRequest", "PaperSession", "paper"]

#: The files ``--out`` receives.
PAPER_FILES = ("fig15_errors.png", "calibrated_joint.yaml", "calibrated_paper.yaml")


@dataclass(frozen=True)
class PaperRequest:
    """What ``aimmcal experiment paper`` is asked to do (the options of its ``--help``)."""

    poses: int = 50
    validation: int = 200
    noise_mm: float = 0.1
    seed: int = 0
    method: str = "joint"
    design: str = "random"
    candidates: int = 5000
    safe: bool = False
    out_dir: str | None = None
    json_path: str | None = None


@dataclass(frozen=True, eq=False)
class PaperSession(Completed):
    """What :func:`paper` did: the ``experiment`` (:class:`aimmcal.experiments.paper.PaperExperiment`), its
    summary ``document`` and the ``files`` written into ``--out``."""

    experiment: object
    document: dict
    files: tuple[Path, ...]

    @property
    def message(self) -> str:
        return f"{len(self.experiment.outcomes)} methods"


def _check(request: PaperRequest) -> None:
    """The numbers and the ``--out``/``--json`` checks (the path rule is the caller's)."""
    from aimmcal.io.outdir import check_outputs

    if not np.isfinite(request.noise_mm) or request.noise_mm < 0:
        raise DataError(f"must be a finite number >= 0, got {request.noise_mm}", source="--noise-mm")
    check_outputs(request.out_dir, request.json_path)
    if request.design != "random" and request.candidates < request.poses:
        raise DataError(f"must be >= --poses ({request.poses}), got {request.candidates}", source="--candidates")


def write_paper_files(exp, request: PaperRequest) -> tuple[Path, ...]:
    """The Fig. 15 plot (validation errors before/after per method) and a calibrated robot file per method."""
    from aimmcal.io.outdir import files_into
    from aimmcal.io.robot_file import save_robot
    from aimmcal.report.plots import plot_errors_per_pose

    d = Path(request.out_dir)
    first = next(iter(exp.outcomes.values()))
    with files_into(d) as stage:
        plot_errors_per_pose(
            first.evaluation.before.per_pose,
            {m: o.evaluation.after.per_pose for m, o in exp.outcomes.items()},
            stage / PAPER_FILES[0],
        )
        for m, o in exp.outcomes.items():
            save_robot(
                o.result.model.with_parameters(o.result.model.parameters, name=f"kuka-kr500-calibrated-{m}"),
                stage / f"calibrated_{m}.yaml",
                description=f"calibrated by aimmcal experiment paper ({m}), seed {request.seed}",
            )
    return (d / PAPER_FILES[0], *(d / f"calibrated_{m}.yaml" for m in exp.outcomes))


def paper(request: PaperRequest, *, progress: Callable[[str], None] | None = None) -> PaperSession:
    """Run ``aimmcal experiment paper`` (module docs); ``progress(text)`` sees each step of the experiment."""
    from aimmcal.design import PoolLimits
    from aimmcal.experiments.paper import experiment_summary, run_paper_experiment
    from aimmcal.io.atomic import atomic_write_text
    from aimmcal.kinematics.presets import kuka_kr500

    _check(request)
    exp = run_paper_experiment(
        poses=request.poses,
        validation=request.validation,
        noise_mm=request.noise_mm,
        seed=request.seed,
        progress=progress,
        design=request.design,
        candidates=request.candidates,
        pool_limits=PoolLimits.safe(kuka_kr500()) if request.safe else None,
    )
    doc = experiment_summary(exp, request.method)
    files = write_paper_files(exp, request) if request.out_dir else ()
    if request.json_path:
        atomic_write_text(request.json_path, json.dumps(doc, indent=2, allow_nan=True) + "\n")
    return PaperSession(experiment=exp, document=doc, files=files)
