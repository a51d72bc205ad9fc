"""The results of a run against a real cell: measured errors on held-out configurations, no truth.

A cell without a ``Simulation`` object has nobody who knows the true TCP. ``aimmcal run --cell``
then holds out :data:`VALIDATION_FRACTION` of the first workstation's measured configurations
(the procedure's ``validation_fraction``), calibrates on the rest, and reports the held-out
measured TCP errors before (nominal model, IR base) and after the calibration — as ``aimmcal
process`` does for recorded files. These include the measurement error. The outputs are the
calibrated robot files, ``results.json`` (:func:`measured_results_document`) and the device
recording (``devices/``, always: a real cell's readings are the record of the run).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from aimmcal.evaluation import ErrorStats

#: Share of the first workstation's measured configurations held out for the measured errors.
VALIDATION_FRACTION = 0.2


def measured_results_document(run: Any, *, seed: int, cell: str, plausibility: dict) -> dict:
    """``results.json`` of a run against a real cell (keys documented in docs/cell.md)."""
    from aimmcal.identification.parameter_table import parameter_rows

    r = run.result
    if run.validation_before_mm is None or run.validation_after_mm is None:
        raise ValueError("a run against a real cell needs held-out measurements (validation_fraction > 0)")
    before, after = ErrorStats.of(run.validation_before_mm), ErrorStats.of(run.validation_after_mm)
    return {
        "workshop": run.workshop.name,
        "robot": run.workshop.robot.name,
        "seed": seed,
        "cell": cell,
        "units": {"length": "mm", "angle": "deg"},
        "scoring_note": "measured TCP errors on held-out configurations (they include the measurement error): "
        "the cell has no Simulation object, so no true error",
        "before": before.to_dict(per_pose=True),
        "after": after.to_dict(per_pose=True),
        "measurements": {"calibration": len(run.data), "held_out": len(run.validation)},
        "identifiability": {"rank": r.rank, "n_parameters": r.nominal.n_parameters},
        "sigma_hat_mm": r.sigma_hat,
        "variance_factor": r.variance_factor,
        "parameters": parameter_rows(r),
        "stages": [{"name": s.name, "seconds": s.seconds, "summary": s.summary} for s in run.stages],
        "plausibility": plausibility,
    }


def write_measured_outputs(run: Any, staging: Path) -> dict[str, str]:
    """The calibrated robot files of a real-cell run into ``staging``; returns the paths by name."""
    from aimmcal.io.robot_file import save_robot
    from aimmcal.io.urdf import save_base_pose, save_urdf

    ws = run.workshop
    model = run.result.model.with_parameters(run.result.model.parameters, name=f"{ws.robot.name}-calibrated")
    files = {
        "calibrated robot": staging / "calibrated_robot.yaml",
        "URDF": staging / "calibrated_robot.urdf",
        "calibrated base": staging / "calibrated_base.yaml",
    }
    save_robot(model, files["calibrated robot"], description="calibrated by aimmcal run --cell (a real cell)")
    save_urdf(model, files["URDF"])
    save_base_pose(model, files["calibrated base"], parent=ws.workstations[0].name)
    return {k: str(v) for k, v in files.items()}
