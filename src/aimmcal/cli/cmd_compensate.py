"""``aimmcal compensate``: a robot program made accurate for a nominal controller (``docs/compensation.md``)."""

from __future__ import annotations

import click

from aimmcal.cli._app import cli
from aimmcal.cli._options import controller_calibration_option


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
    from aimmcal.io.paths import check_paths
    from aimmcal.report.tables import console
    from aimmcal.session.compensate import CompensateRequest, compensate

    check_paths(inputs=[robot, controller_calibration, controller, targets_path], outputs=[out_path, krl_path, json_path])
    request = CompensateRequest(
        robot=robot,
        controller=controller,
        targets_path=targets_path,
        out_path=out_path,
        controller_calibration=controller_calibration,
        branch=branch,
        krl_path=krl_path,
        json_path=json_path,
    )
    session = compensate(request)
    comp, doc = session.compensation, session.summary
    out = console()
    res = doc["residual_max_mm"]
    out.print(f"{comp.message}; residual max {res:.2e} mm" if res is not None else comp.message)
    if doc["unreachable"]:
        lines = ", ".join(str(v) for v in doc["unreachable_lines"][:20])
        more = " …" if len(doc["unreachable_lines"]) > 20 else ""
        console(stderr=True).print(f"not compensated (left empty in {out_path}): lines {lines}{more}")
    out.print(f"wrote {', '.join(session.written)}")
