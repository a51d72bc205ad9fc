"""``aimmcal export``: a robot into a controller's or driver's own files (docs/controllers.md)."""

from __future__ import annotations

import json

import click
import numpy as np

from aimmcal.cli._app import cli
from aimmcal.cli._options import controller_calibration_option
from aimmcal.errors import DataError

#: ``--to`` choices.
FORMATS = ("ur-calibration-conf", "ur-ros-kinematics", "urdf", "krl-frames", "rapid-frames")


def _matrix(T) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(T)]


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
    from aimmcal.io.atomic import atomic_write_text
    from aimmcal.io.outdir import check_outputs
    from aimmcal.io.paths import check_paths
    from aimmcal.io.robot_info import load_robot_info

    pose_files = [f for _, eq, f in (i.partition("=") for i in base_poses) if eq and f]
    check_paths(inputs=[robot, controller_calibration, template, *pose_files], outputs=[out_path, json_path])
    check_outputs(None, out_path, json_path)
    if template and fmt != "ur-calibration-conf":
        raise DataError("goes with --to ur-calibration-conf", source="--template")
    if ur_model and not fmt.startswith("ur-"):
        raise DataError("goes with --to ur-calibration-conf or ur-ros-kinematics", source="--ur-model")
    if base_poses and fmt not in ("krl-frames", "rapid-frames"):
        raise DataError("goes with --to krl-frames or rapid-frames", source="--base-pose")
    extra = _base_poses(base_poses, fmt)
    info = load_robot_info(robot, controller_calibration)
    model = info.model
    doc: dict = {
        "command": "export",
        "robot": model.name,
        "to": fmt,
        "out": str(out_path),
        "units": {"length": "mm", "angle": "deg"},
    }
    lines: list[str] = []
    if fmt in ("ur-calibration-conf", "ur-ros-kinematics"):
        text = _export_ur(model, fmt, ur_model, template, doc, lines, robot)
    elif fmt == "urdf":
        from aimmcal.io.urdf import model_to_urdf, urdf_omissions

        text = model_to_urdf(model, motion=info.motion)
        lines += [f"note: the URDF cannot carry the {line}" for line in urdf_omissions(model)]
    elif fmt == "krl-frames":
        text = _export_krl(model, base_index, tool_index, extra, doc)
    else:
        text = _export_rapid(model, wobj_name, tool_name, extra, doc)
    atomic_write_text(out_path, text)
    for line in lines:
        click.echo(line)
    click.echo(f"wrote {out_path} ({fmt})")
    if json_path:
        atomic_write_text(json_path, json.dumps(doc, indent=2, allow_nan=True) + "\n")
        click.echo(f"wrote {json_path}")


def _base_poses(items, fmt) -> dict:
    """``KEY=FILE`` → {index or name: T_base_world} from base-pose files (``T_world_base``)."""
    from aimmcal.io.urdf import load_base_pose
    from aimmcal.transforms import invert

    out: dict = {}
    for item in items:
        key, sep, path = str(item).partition("=")
        if not sep or not key or not path:
            raise DataError(f"expected KEY=FILE, got {item!r}", source="--base-pose")
        if fmt == "krl-frames":
            if not key.isdigit() or not 1 <= int(key) <= 128:
                raise DataError(f"expected a BASE_DATA index 1..128 before '=', got {key!r}", source="--base-pose")
            key = int(key)
        if key in out:
            raise DataError(f"{key} given twice", source="--base-pose")
        out[key] = invert(load_base_pose(path))
    return out


def _export_ur(model, fmt, ur_model, template, doc, lines, robot) -> str:
    from aimmcal.io.ur_calibration import (
        calibration_conf_from_model,
        calibration_conf_text,
        polyscope_tcp,
        read_calibration_conf,
        ur_ros_kinematics,
        ur_ros_kinematics_text,
    )

    if fmt == "ur-calibration-conf":
        tmpl = read_calibration_conf(template) if template else None
        conf, exp = calibration_conf_from_model(model, template=tmpl, ur_model=ur_model)
        text = calibration_conf_text(conf)
    else:
        kin, exp = ur_ros_kinematics(model, ur_model=ur_model)
        text = ur_ros_kinematics_text(kin, comment=f"exported by aimmcal from {robot} ({exp.ur_model} nominal DH)")
        doc["hash"] = kin["kinematics"]["hash"]
    tcp = polyscope_tcp(exp.T_urflange_tcp)
    doc.update(
        {
            "ur_model": exp.ur_model,
            "deltas_m_rad": {k: list(v) for k, v in exp.deltas.items()},
            "max_fk_error_mm": exp.max_fk_error_mm,
            "T_world_urbase": _matrix(exp.T_world_urbase),
            "T_urflange_tcp": _matrix(exp.T_urflange_tcp),
            "polyscope_tcp_m_rotvec": list(tcp),
        }
    )
    lines.append(
        f"{exp.ur_model}: deltas relative to UR's nominal DH; FK of the export equals the model to "
        f"{exp.max_fk_error_mm:.2g} mm (1000 configurations)"
    )
    lines.append("PolyScope TCP [x, y, z (m), rx, ry, rz (rotation vector, rad)]: [" + ", ".join(f"{v:.9f}" for v in tcp) + "]")
    if np.abs(exp.T_world_urbase - np.eye(4)).max() > 1e-9:
        lines.append(f"the model's world -> UR base (the mounting; not part of the file), mm: {_matrix(exp.T_world_urbase)}")
    return text


def _export_krl(model, base_index, tool_index, extra, doc) -> str:
    from aimmcal.io.controller_frames import base_and_tool, krl_frame, krl_frames_text, target_tools

    T_bw, T_ft = base_and_tool(model)
    if base_index in extra:
        raise DataError(f"BASE_DATA[{base_index}] is --base-index's (the robot file's base)", source="--base-pose")
    bases = {base_index: T_bw, **extra}
    tools = target_tools(model) if model.targets else {"tcp": T_ft}
    if tool_index + len(tools) - 1 > 128:
        raise DataError(f"{len(tools)} tools from index {tool_index} go beyond TOOL_DATA[128]", source="--tool-index")
    indexed = {tool_index + k: T for k, T in enumerate(tools.values())}
    comment = (
        f"aimmcal export of {model.name}: BASE_DATA[{base_index}] = the world (workshop/part) frame in the "
        f"robot's base frame (T_base_world); TOOL_DATA = T_flange_tcp"
        + "".join(f"\nTOOL_DATA[{tool_index + k}]: target {t}" for k, t in enumerate(tools) if model.targets)
    )
    doc["BASE_DATA"] = {str(i): [float(v) for v in krl_frame(T)] for i, T in sorted(bases.items())}
    doc["TOOL_DATA"] = {str(i): [float(v) for v in krl_frame(T)] for i, T in indexed.items()}
    return krl_frames_text(bases=bases, tools=indexed, comment=comment)


def _export_rapid(model, wobj_name, tool_name, extra, doc) -> str:
    from aimmcal.io.controller_frames import (
        RapidLoad,
        base_and_tool,
        rapid_frames_text,
        rapid_pose,
        target_tools,
    )

    T_bw, T_ft = base_and_tool(model)
    if wobj_name in extra:
        raise DataError(f"{wobj_name} is --wobj-name's (the robot file's base)", source="--base-pose")
    wobjs = {wobj_name: T_bw, **extra}
    if model.targets:
        tools = {f"{tool_name}_{t}": T for t, T in target_tools(model).items()}
    else:
        tools = {tool_name: T_ft}
    loads = {}
    if model.load is not None and model.load.payload_kg > 0:
        for name in tools:
            loads[name] = RapidLoad(model.load.payload_kg, tuple(float(v) for v in model.load.payload_com_mm))
    doc["wobjdata"] = {n: {"trans": rapid_pose(T)[0].tolist(), "rot": rapid_pose(T)[1].tolist()} for n, T in wobjs.items()}
    doc["tooldata"] = {n: {"trans": rapid_pose(T)[0].tolist(), "rot": rapid_pose(T)[1].tolist()} for n, T in tools.items()}
    comment = (
        f"aimmcal export of {model.name}: {wobj_name}.uframe = the world (workshop/part) frame in the robot's "
        "base frame (T_base_world); tframe = T_flange_tcp"
    )
    return rapid_frames_text(wobjs=wobjs, tools=tools, loads=loads, comment=comment)
