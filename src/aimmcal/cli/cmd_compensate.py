"""``aimmcal compensate``: a robot program made accurate for a nominal controller (``docs/compensation.md``)."""

from __future__ import annotations

import json
from pathlib import Path

import click
import numpy as np

from aimmcal.cli._app import cli
from aimmcal.cli._options import controller_calibration_option


def summary(comp, program) -> dict:
    """The JSON document of ``compensate`` (row numbers 1-based over the data rows; lines of the file)."""
    bad = comp.unreachable_rows
    counts = {str(s): int((comp.statuses == s).sum()) for s in np.unique(comp.statuses)}
    ok = comp.solved

    def _max(a):
        a = a[np.isfinite(a)]
        return float(a.max()) if a.size else None

    def _mean(a):
        a = a[np.isfinite(a)]
        return float(a.mean()) if a.size else None

    return {
        "units": {"length": "mm", "angle": "deg"},
        "kind": program.kind,
        "targets": int(len(ok)),
        "solved": int(ok.sum()),
        "unreachable": [int(i) + 1 for i in bad],
        "unreachable_lines": [int(program.lines[i]) for i in bad],
        "statuses": counts,
        "residual_max_mm": _max(comp.residual_mm[ok]),
        "residual_max_deg": _max(np.rad2deg(comp.residual_rad[ok])),
        "command_residual_max_mm": _max(comp.command_residual_mm[ok]),
        "uncompensated_mean_mm": _mean(comp.uncompensated_mm),
        "uncompensated_max_mm": _max(comp.uncompensated_mm),
    }


@cli.command("compensate")
@click.option("--robot", required=True, help="The calibrated robot (file or preset): how the arm really moves.")
@controller_calibration_option()
@click.option(
    "--controller",
    "controller",
    required=True,
    help="The controller's nominal robot (file or preset): its model, base, tool and axis mapping.",
)
@click.option(
    "--targets",
    "targets_path",
    required=True,
    type=click.Path(dir_okay=False),
    help="Program CSV: x_mm,y_mm,z_mm,a_deg,b_deg,c_deg[,branch] (world frame, KUKA A-B-C) or the "
    "controller's axes a1_deg… (docs/compensation.md).",
)
@click.option("--out", "out_path", required=True, type=click.Path(dir_okay=False), help="Compensated program CSV.")
@click.option("--branch", type=click.IntRange(0, 7), help="Branch 0…7 of Cartesian rows without a branch column.")
@click.option("--krl", "krl_path", type=click.Path(dir_okay=False), help="Also write a KRL .src (PTP E6AXIS lines).")
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the summary as JSON.")
def compensate_command(robot, controller_calibration, controller, targets_path, out_path, branch, krl_path, json_path) -> None:
    """The joints and Cartesian targets a nominal controller needs so that the calibrated arm reaches the program."""
    from aimmcal.compensation import compensate
    from aimmcal.io.outdir import check_outputs
    from aimmcal.io.paths import check_paths
    from aimmcal.io.programs import compensated_csv_text, krl_text, read_program, write_text_files
    from aimmcal.io.robot_file import load_robot
    from aimmcal.io.robot_info import load_robot_info
    from aimmcal.report.tables import console

    check_paths(inputs=[robot, controller_calibration, controller, targets_path], outputs=[out_path, krl_path, json_path])
    check_outputs(None, out_path, krl_path, json_path)
    calibrated = load_robot(robot, controller_calibration)
    info = load_robot_info(controller)
    nominal = info.model
    program = read_program(targets_path, nominal, info.controller, branch=branch)
    comp = (
        compensate(calibrated, nominal, q_nominal=program.q_nominal)
        if program.kind == "axes"
        else compensate(calibrated, nominal, T_desired=program.T_world_tcp, branch=program.branch)
    )
    comment = (
        f"aimmcal compensate: robot {calibrated.name}, controller {nominal.name}, targets {targets_path}\n"
        "lengths mm, angles deg; x,y,z,a,b,c: the controller's Cartesian target in the world frame, "
        "KUKA A-B-C (R = Rz(A)*Ry(B)*Rx(C))\n"
        f"{comp.message}"
    )
    files = {out_path: compensated_csv_text(program, comp, nominal, info.controller, comment=comment)}
    if krl_path:
        files[krl_path] = krl_text(program, comp, nominal, info.controller, name=Path(krl_path).stem, comment=comment)
    doc = summary(comp, program)
    if json_path:
        doc_full = {"robot": calibrated.name, "controller": nominal.name, "targets_file": str(targets_path), **doc}
        files[json_path] = json.dumps(doc_full, indent=2) + "\n"
    write_text_files(files)
    out = console()
    res = doc["residual_max_mm"]
    out.print(f"{comp.message}; residual max {res:.2e} mm" if res is not None else comp.message)
    if doc["unreachable"]:
        lines = ", ".join(str(v) for v in doc["unreachable_lines"][:20])
        more = " …" if len(doc["unreachable_lines"]) > 20 else ""
        console(stderr=True).print(f"not compensated (left empty in {out_path}): lines {lines}{more}")
    out.print(f"wrote {', '.join(files)}")
