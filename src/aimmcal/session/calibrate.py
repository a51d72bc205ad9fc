"""``aimmcal calibrate`` as one call: a robot calibrated from a measurement file.

:func:`calibrate` checks the paths, reads the robot and the measurements (joint values given as the
controller's axis values are mapped to the model's), identifies the robot
(:func:`aimmcal.identification.pipeline.calibrate`, whose plausibility gate refuses an implausible
fit unless allowed), builds the results document (:func:`calibrate_document`) and writes ``--out``
(the calibrated robot YAML and URDF, its base pose and the validation plot: all, or none) and
``--json``.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aimmcal.errors import DataError
from aimmcal.result import Result

__all__ = ["CALIBRATE_FILES", "CalibrateRequest", "CalibrateSession", "calibrate", "calibrate_document", "parse_compliance_joints"]

#: The files ``--out`` receives.
CALIBRATE_FILES = ("calibrated_robot.yaml", "calibrated_robot.urdf", "calibrated_base.yaml", "errors.png")


@dataclass(frozen=True)
class CalibrateRequest:
    """What ``aimmcal calibrate`` is asked to do (the options of ``aimmcal calibrate --help``).

    ``robot``: a robot file or preset; ``data``: the measurement CSV; ``compliance``: the joints whose
    gravity compliance is identified too (``"2,3"``); ``joint_values``: ``"model"`` or ``"controller"``.
    """

    robot: str
    data: str
    controller_calibration: str | None = None
    method: str = "joint"
    orientation_sigma_deg: float = 0.01
    seed: int = 0
    validation_fraction: float = 0.25
    robust: bool = False
    compliance: str | None = None
    payload: bool = False
    allow_large_changes: bool = False
    joint_values: str = "model"
    out_dir: str | None = None
    json_path: str | None = None


@dataclass(frozen=True, eq=False)
class CalibrateSession(Result):
    """What :func:`calibrate` did: the pipeline's ``calibration`` (:class:`~aimmcal.identification.pipeline.CalibrationRun`),
    the results ``document``, the ``files`` written into ``--out`` and the ``urdf_notes`` (what the
    URDF cannot carry; empty without ``--out``)."""

    calibration: object
    document: dict
    files: tuple[Path, ...]
    urdf_notes: tuple[str, ...]

    @property
    def success(self) -> bool:
        return True  # a session that fails raises

    @property
    def status(self) -> str:
        return self.calibration.result.status

    @property
    def message(self) -> str:
        return self.calibration.result.message


def parse_compliance_joints(text: str, model) -> tuple[int, ...]:
    """``"2,3"`` -> ``(2, 3)``: distinct 1-based revolute joints of ``model`` (DataError naming ``--compliance``)."""
    parts = [p.strip() for p in str(text).split(",")]
    if not parts or any(not p.lstrip("+").isdigit() for p in parts):
        raise DataError(f"expected joint numbers separated by commas, e.g. 2,3; got {text!r}", source="--compliance")
    joints = tuple(int(p) for p in parts)
    bad = [j for j in joints if not 1 <= j <= model.n_joints]
    if bad:
        raise DataError(
            f"joint {bad[0]} does not exist (robot {model.name!r} has joints 1..{model.n_joints})", source="--compliance"
        )
    if len(set(joints)) != len(joints):
        raise DataError(f"joint {next(j for j in joints if joints.count(j) > 1)} given twice", source="--compliance")
    prismatic = [j for j in joints if model.joint_types[j - 1] != "revolute"]
    if prismatic:
        raise DataError(f"joint {prismatic[0]} is prismatic: only revolute joints have a compliance", source="--compliance")
    return joints


def _read(request: CalibrateRequest, info):
    """The measurement file, its joint values as the model's."""
    import dataclasses

    from aimmcal.io.measurements import read_measurements
    from aimmcal.kinematics.controller import to_model

    mf = read_measurements(request.data, info.model)
    if request.joint_values == "controller":
        mf = dataclasses.replace(
            mf, measurements=dataclasses.replace(mf.measurements, q=to_model(info.controller, mf.measurements.q))
        )
    return mf


def _compliance_document(r, joints) -> dict:
    names = r.model.compliance_parameter_names
    return {
        "units": "rad/(N*m)",
        "joints": list(joints or ()),
        "load": "unit load (1 kg at the TCP point)" if r.model.load.is_unit_load else "payload and link masses",
        "values": {n: r.model[n] for n in names},
        "std": {n: r.std_of(n) for n in names if n in r.free},
        "free": [n for n in names if n in r.free],
        "fixed_reasons": {n: r.identifiability.reason(n) for n in names if n not in r.free},
    }


def calibrate_document(run, request: CalibrateRequest, robot_name: str, joints) -> dict:
    """The results document of ``calibrate`` (``docs/identification.md``): ``run`` the pipeline's result."""
    from aimmcal.identification.parameter_table import parameter_rows

    r = run.result
    doc = {
        "command": "calibrate",
        "robot": robot_name,
        "data": str(request.data),
        "units": {"length": "mm", "angle": "deg"},
        "method": request.method,
        "calibration_poses": len(run.calibration),
        "validation_poses": len(run.validation),
        "before": run.before.to_dict(per_pose=True),
        "before_aligned": run.before_aligned.to_dict(per_pose=True) if run.base_tool_fitted else None,
        "plausibility": run.plausibility.to_dict(),
        "warnings": list(run.warnings),
        "after": run.after.to_dict(per_pose=True),
        "predicted_after_mean_mm": float(run.predicted_after_mm.mean()),
        "rank": r.rank,
        "n_parameters": r.nominal.n_parameters,
        "condition_number": r.condition_number,
        "fixed": list(r.fixed),
        "fixed_reasons": {f.name: f.reason for f in r.identifiability.fixed},
        "sigma_hat_mm": r.sigma_hat,
        "downweighted_rows": list(r.downweighted_rows),
        "iterations": r.iterations,
        "status": r.solver_status,
        "message": r.message,
        "parameters": parameter_rows(r),
    }
    if r.model.load is not None:
        doc["compliance"] = _compliance_document(r, joints)
    if r.model.payload_parameter_names:
        doc["payload_com_mm"] = {n: r.model[n] for n in r.model.payload_parameter_names}
        doc["payload_com_std_mm"] = {n: r.std_of(n) for n in r.model.payload_parameter_names if n in r.free}
    if r.model.targets:
        doc["targets"] = {t: [r.model[f"tool[{t}].{a}"] for a in "xyz"] for t in r.model.targets}
    return doc


def write_calibrated_files(run, info, request: CalibrateRequest) -> tuple[tuple[Path, ...], tuple[str, ...]]:
    """The calibrated robot (YAML with the robot file's extras, URDF), its base pose and the validation plot
    into ``--out``: all four files, or none. Returns the paths and what the URDF cannot carry."""
    from aimmcal.io.outdir import files_into
    from aimmcal.io.robot_info import save_robot_with_info
    from aimmcal.io.urdf import save_base_pose, save_urdf, urdf_omissions
    from aimmcal.report.plots import plot_errors_per_pose

    r, nominal, d = run.result, info.model, Path(request.out_dir)
    calibrated = r.model.with_parameters(r.model.parameters, name=f"{nominal.name}-calibrated")
    before_label = "nominal arm, base/tool fitted" if run.base_tool_fitted else "nominal as given"
    with files_into(d) as stage:
        save_robot_with_info(calibrated, info, stage / CALIBRATE_FILES[0], description=f"calibrated by aimmcal from {request.data}")
        save_urdf(calibrated, stage / CALIBRATE_FILES[1], motion=info.motion)
        save_base_pose(calibrated, stage / CALIBRATE_FILES[2], parent=f"frame of {Path(request.data).name}")
        plot_errors_per_pose(
            run.before_aligned.per_pose,
            {request.method: run.after.per_pose},
            stage / CALIBRATE_FILES[3],
            title=f"Validation error of {nominal.name} (before: {before_label})",
        )
    return tuple(d / name for name in CALIBRATE_FILES), tuple(urdf_omissions(calibrated))


def calibrate(
    request: CalibrateRequest, *, busy: Callable[[str], contextlib.AbstractContextManager] | None = None
) -> CalibrateSession:
    """Run ``aimmcal calibrate`` (module docs); ``busy(text)``: a context manager shown while the robot is identified."""
    from aimmcal.identification.pipeline import calibrate as identify
    from aimmcal.io.atomic import atomic_write_text
    from aimmcal.io.outdir import check_outputs
    from aimmcal.io.robot_info import load_robot_info

    check_outputs(request.out_dir, request.json_path)  # the path rule is the caller's (the command line's)
    info = load_robot_info(request.robot, request.controller_calibration)
    nominal = info.model
    joints = None if request.compliance is None else parse_compliance_joints(request.compliance, nominal)
    mf = _read(request, info)
    with (busy or (lambda text: contextlib.nullcontext()))(f"identifying {nominal.name} from {len(mf.measurements)} poses …"):
        sigma_deg = request.orientation_sigma_deg
        if not (np.isfinite(sigma_deg) and sigma_deg > 0):
            raise DataError(f"must be finite and > 0, got {sigma_deg}", source="--orientation-sigma-deg")
        run = identify(
            nominal,
            mf.measurements,
            rng=np.random.default_rng(request.seed),
            split=mf.split,
            validation_fraction=request.validation_fraction,
            method=request.method,
            robust=request.robust,
            orientation_sigma_rad=float(np.deg2rad(sigma_deg)),
            compliance=joints,
            payload=request.payload,
            allow_large_changes=request.allow_large_changes,
        )
    doc = calibrate_document(run, request, nominal.name, joints)
    files, notes = write_calibrated_files(run, info, request) if request.out_dir else ((), ())
    if request.json_path:
        atomic_write_text(request.json_path, json.dumps(doc, indent=2, allow_nan=True) + "\n")
    return CalibrateSession(calibration=run, document=doc, files=files, urdf_notes=notes)
