"""``aimmcal process`` as one call: the on-line calibration from recorded device files.

:func:`process` checks the paths, runs the procedure on the files
(:func:`aimmcal.workflow.recorded.process_recorded`), passes each fit (the first workstation's, and
the second's base) through the plausibility gate, builds the results document
(:func:`process_document`) and writes ``--out`` (the calibrated robot files: all, or none) and
``--json``. There is no truth here, and nothing of :mod:`aimmcal.simulation` is imported: the
errors are measured on held-out measurements (they include the measurement error).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from aimmcal.errors import AimmcalError
from aimmcal.result import Completed
from aimmcal.session.gate import plausibility_gate

__all__ = ["ProcessRequest", "ProcessSession", "process", "process_document"]

#: The files ``--out`` receives.
PROCESS_FILES = ("calibrated_robot.yaml", "calibrated_robot.urdf", "calibrated_base.yaml")


@dataclass(frozen=True)
class ProcessRequest:
    """What ``aimmcal process`` is asked to do: the ``devices`` folder, the ``workshop`` file (None: the
    built-in one), the hold-out share ``validation_fraction`` in [0, 1) and its ``seed``."""

    devices: str
    workshop: str | None = None
    out_dir: str | None = None
    json_path: str | None = None
    validation_fraction: float = 0.2
    seed: int = 0
    allow_large_changes: bool = False


@dataclass(frozen=True, eq=False)
class ProcessSession(Completed):
    """What :func:`process` did: the ``recorded`` run (:class:`~aimmcal.workflow.recorded.RecordedRun`),
    its ``workshop``, the plausibility ``verdicts`` (first workstation, then the second's base), the
    results ``document`` and the ``files`` written into ``--out`` (none without it)."""

    recorded: object
    workshop: object
    verdicts: tuple
    document: dict
    files: tuple[Path, ...]

    @property
    def message(self) -> str:
        r = self.recorded.result
        return f"rank {r.rank} of {r.nominal.n_parameters}, σ̂ = {r.sigma_hat:.4f} mm"


def check_process_request(request: ProcessRequest) -> None:
    """The hold-out share and the ``--out``/``--json`` checks of ``process``, before any work (the path rule,
    :func:`aimmcal.io.paths.check_paths`, is the caller's: the command line applies it to its arguments)."""
    from aimmcal.io.outdir import check_outputs

    if not 0 <= request.validation_fraction < 1:
        raise AimmcalError(f"--validation-fraction: must be in [0, 1), got {request.validation_fraction}")
    check_outputs(request.out_dir, request.json_path)


def process_document(rec, ws, devices: str, verdicts: tuple) -> dict:
    """The results document of ``process`` (``docs/workflow.md``): ``rec`` a RecordedRun of workshop ``ws``."""
    from aimmcal.identification.parameter_table import parameter_rows
    from aimmcal.report.outputs import variance_section

    r = rec.result
    doc = {
        "devices": str(devices),
        "workshop": ws.name,
        "units": {"length": "mm", "angle": "deg"},
        "calibration_measurements": len(rec.calibration),
        "validation_measurements": 0 if rec.validation is None else len(rec.validation),
        "residual": rec.residual.to_dict(),
        "validation_before": None if rec.validation_before is None else rec.validation_before.to_dict(),
        "validation_after": None if rec.validation_after is None else rec.validation_after.to_dict(),
        "rank": r.rank,
        "n_parameters": r.nominal.n_parameters,
        "fixed": {f.name: f.reason for f in r.identifiability.fixed},
        "sigma_hat_mm": r.sigma_hat,
        "parameters": parameter_rows(r),
        "not_measurable": list(rec.not_measurable),
        "plausibility": verdicts[0].to_dict(),
        "variance_test": variance_section(rec.run.variance),
    }
    if rec.second_result is not None:
        doc["second_station"] = {
            "measurements": len(rec.second_result.residuals),
            "residual_rms_mm": rec.second_result.rms_mm,
            "base": dict(zip(rec.second_result.free, map(float, rec.second_result.estimate), strict=True)),
        }
    return doc


def write_robot_files(rec, ws, folder: str, devices: str) -> tuple[Path, ...]:
    """The calibrated robot (YAML, URDF) and base pose of ``rec`` into ``folder``: all three files, or none."""
    from aimmcal.io.outdir import files_into
    from aimmcal.io.robot_file import save_robot
    from aimmcal.io.urdf import save_base_pose, save_urdf

    r = rec.result
    d = Path(folder)
    model = r.model.with_parameters(r.model.parameters, name=f"{ws.robot.name}-calibrated")
    with files_into(d) as stage:
        save_robot(model, stage / PROCESS_FILES[0], description=f"calibrated by aimmcal process from {devices}")
        save_urdf(model, stage / PROCESS_FILES[1])
        save_base_pose(model, stage / PROCESS_FILES[2], parent=ws.workstations[0].name)
    return tuple(d / name for name in PROCESS_FILES)


def process(request: ProcessRequest, *, warn: Callable[[str], None] | None = None) -> ProcessSession:
    """Run ``aimmcal process`` (module docs); ``warn`` sees every plausibility warning (default: stderr)."""
    from aimmcal.io.atomic import atomic_write_text
    from aimmcal.workflow.recorded import process_recorded
    from aimmcal.workflow.workshop import load_workshop

    check_process_request(request)
    ws = load_workshop(request.workshop)
    rec = process_recorded(ws, request.devices, validation_fraction=request.validation_fraction, seed=request.seed)
    gate = {"allow_large_changes": request.allow_large_changes, "source": str(request.devices), "warn": warn}
    verdicts = (plausibility_gate(rec.result, rec.calibration, rec.validation, **gate),)
    if rec.second_result is not None:  # second workstation: base only
        verdicts += (plausibility_gate(rec.second_result, None, None, **gate),)
    doc = process_document(rec, ws, request.devices, verdicts)
    files = write_robot_files(rec, ws, request.out_dir, request.devices) if request.out_dir else ()
    if request.json_path:
        atomic_write_text(request.json_path, json.dumps(doc, indent=2) + "\n")
    return ProcessSession(recorded=rec, workshop=ws, verdicts=verdicts, document=doc, files=files)
