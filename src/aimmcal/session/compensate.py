"""``aimmcal compensate`` as one call: a robot program made accurate for a nominal controller (docs/compensation.md).

:func:`compensate` reads the calibrated robot, the controller's nominal robot and the program (the
controller's axes or Cartesian targets), computes the joints and Cartesian targets the nominal controller
needs so that the calibrated arm reaches the program (:func:`aimmcal.compensation.compensate`) and
writes the compensated CSV, the KRL ``.src`` (``--krl``) and the summary (``--json``) together.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aimmcal.result import Result

__all__ = ["CompensateRequest", "CompensateSession", "compensate", "summary"]


@dataclass(frozen=True)
class CompensateRequest:
    """What ``aimmcal compensate`` is asked to do (the options of ``aimmcal compensate --help``).

    >>> CompensateRequest(robot="cal.yaml", controller="kuka-kr500", targets_path="t.csv", out_path="c.csv").branch is None
    True
    """

    robot: str
    controller: str
    targets_path: str
    out_path: str
    controller_calibration: str | None = None
    branch: int | None = None
    krl_path: str | None = None
    json_path: str | None = None


@dataclass(frozen=True, eq=False)
class CompensateSession(Result):
    """What :func:`compensate` did: the ``compensation`` (:class:`aimmcal.compensation.Compensation`), the
    :func:`summary` (``summary``), the ``document`` (``--json``) and the files ``written``."""

    compensation: object
    summary: dict
    document: dict
    written: tuple[str, ...]

    @property
    def success(self) -> bool:
        return True  # a session that fails raises; unreachable rows are in the summary

    @property
    def status(self) -> str:
        return "ok"

    @property
    def message(self) -> str:
        return str(self.compensation.message)


def _finite_max(a) -> float | None:
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else None


def _finite_mean(a) -> float | None:
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else None


def summary(comp, program) -> dict:
    """The summary of a compensation (row numbers 1-based over the data rows; lines of the file)."""
    bad = comp.unreachable_rows
    counts = {str(s): int((comp.statuses == s).sum()) for s in np.unique(comp.statuses)}
    ok = comp.solved
    return {
        "units": {"length": "mm", "angle": "deg"},
        "kind": program.kind,
        "targets": int(len(ok)),
        "solved": int(ok.sum()),
        "unreachable": [int(i) + 1 for i in bad],
        "unreachable_lines": [int(program.lines[i]) for i in bad],
        "statuses": counts,
        "residual_max_mm": _finite_max(comp.residual_mm[ok]),
        "residual_max_deg": _finite_max(np.rad2deg(comp.residual_rad[ok])),
        "command_residual_max_mm": _finite_max(comp.command_residual_mm[ok]),
        "uncompensated_mean_mm": _finite_mean(comp.uncompensated_mm),
        "uncompensated_max_mm": _finite_max(comp.uncompensated_mm),
    }


def compensate(request: CompensateRequest) -> CompensateSession:
    """Run ``aimmcal compensate`` (module docs); the path rule is the caller's."""
    from aimmcal.compensation import compensate as compensate_program
    from aimmcal.io.outdir import check_outputs
    from aimmcal.io.programs import compensated_csv_text, krl_text, read_program, write_text_files
    from aimmcal.io.robot_file import load_robot
    from aimmcal.io.robot_info import load_robot_info

    check_outputs(None, request.out_path, request.krl_path, request.json_path)
    calibrated = load_robot(request.robot, request.controller_calibration)
    info = load_robot_info(request.controller)
    nominal = info.model
    program = read_program(request.targets_path, nominal, info.controller, branch=request.branch)
    comp = (
        compensate_program(calibrated, nominal, q_nominal=program.q_nominal)
        if program.kind == "axes"
        else compensate_program(calibrated, nominal, T_desired=program.T_world_tcp, branch=program.branch)
    )
    comment = (
        f"aimmcal compensate: robot {calibrated.name}, controller {nominal.name}, targets {request.targets_path}\n"
        "lengths mm, angles deg; x,y,z,a,b,c: the controller's Cartesian target in the world frame, "
        "KUKA A-B-C (R = Rz(A)*Ry(B)*Rx(C))\n"
        f"{comp.message}"
    )
    files = {request.out_path: compensated_csv_text(program, comp, nominal, info.controller, comment=comment)}
    if request.krl_path:
        stem = Path(request.krl_path).stem
        files[request.krl_path] = krl_text(program, comp, nominal, info.controller, name=stem, comment=comment)
    doc = summary(comp, program)
    document = {"robot": calibrated.name, "controller": nominal.name, "targets_file": str(request.targets_path), **doc}
    if request.json_path:
        files[request.json_path] = json.dumps(document, indent=2) + "\n"
    write_text_files(files)
    return CompensateSession(compensation=comp, summary=doc, document=document, written=tuple(files))
