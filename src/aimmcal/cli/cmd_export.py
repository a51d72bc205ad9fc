"""``aimmcal export``: a robot into a controller's or driver's own files (docs/controllers.md)."""

from __future__ import annotations

import click

from aimmcal.cli._app import cli
from aimmcal.cli._options import controller_calibration_option
from aimmcal.session.export import FORMATS


@cli.command("export")
@click.option("--robot", required=True, help="Robot file (YAML), preset name or calibrated robot file (calibrated_robot.yaml).")
@controller_calibration_option()
@click.option("--to", "fmt", required=True, type=click.Choice(FORMATS), help="What to write (docs/controllers.md).")
@click.option("--out", "out_path", required=True, type=click.Path(dir_okay=False), help="File to write.")
@click.option(
    "--ur-model",
    default=None,
    help="UR formats: the preset whose nominal DH the deltas are relative to (default: the nearest UR arm).",
)
@click.option(
    "--template",
    type=click.Path(dir_okay=False),
    help="ur-calibration-conf: the robot's own calibration.conf; its other keys (joint_raw_offset, "
    "checksums) are kept, only the delta lines change.",
)
@click.option(
    "--base-index",
    default=1,
    show_default=True,
    type=click.IntRange(1, 128),
    help="krl-frames: BASE_DATA index of the workshop (part) frame.",
)
@click.option(
    "--tool-index",
    default=1,
    show_default=True,
    type=click.IntRange(1, 128),
    help="krl-frames: TOOL_DATA index of the tool (targets: consecutive indices from here).",
)
@click.option(
    "--base-pose",
    "base_poses",
    multiple=True,
    metavar="KEY=FILE",
    help="krl-frames / rapid-frames: one more workstation's base, from a base-pose file (calibrated_base.yaml, "
    "T_world_base): KEY is its BASE_DATA index (KRL) or wobjdata name (RAPID). Repeatable.",
)
@click.option("--wobj-name", default="wobj_aimmcal", show_default=True, help="rapid-frames: wobjdata name.")
@click.option("--tool-name", default="tool_aimmcal", show_default=True, help="rapid-frames: tooldata name.")
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write what was exported as JSON.")
def export_command(
    robot,
    controller_calibration,
    fmt,
    out_path,
    ur_model,
    template,
    base_index,
    tool_index,
    base_poses,
    wobj_name,
    tool_name,
    json_path,
) -> None:
    """Export a (calibrated) robot to UR's calibration.conf or ROS kinematics YAML, URDF, KRL or RAPID frames."""
    from aimmcal.io.paths import check_paths
    from aimmcal.session.export import ExportRequest, base_pose_files, export

    check_paths(inputs=[robot, controller_calibration, template, *base_pose_files(base_poses)], outputs=[out_path, json_path])
    request = ExportRequest(
        robot=robot,
        fmt=fmt,
        out_path=out_path,
        controller_calibration=controller_calibration,
        ur_model=ur_model,
        template=template,
        base_index=base_index,
        tool_index=tool_index,
        base_poses=tuple(base_poses),
        wobj_name=wobj_name,
        tool_name=tool_name,
        json_path=json_path,
    )
    session = export(request)
    for line in session.notes:
        click.echo(line)
    click.echo(f"wrote {out_path} ({fmt})")
    if json_path:
        click.echo(f"wrote {json_path}")
