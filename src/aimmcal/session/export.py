"""``aimmcal export`` as one call: a (calibrated) robot into a controller's or driver's own files (docs/controllers.md).

:func:`export` checks the outputs and which options go with which ``--to``, reads the robot, builds the
file's text (UR ``calibration.conf`` or ROS kinematics YAML, URDF, KRL or RAPID frames), writes it and
the summary (``--json``), and returns the notes the command prints.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from aimmcal.errors import DataError
from aimmcal.result import Completed

__all__ = ["FORMATS", "ExportRequest", "ExportSession", "export"]

#: ``--to`` choices.
FORMATS = ("ur-calibration-conf", "ur-ros-kinematics", "urdf", "krl-frames", "rapid-frames")


@dataclass(frozen=True)
class ExportRequest:
    """What ``aimmcal export`` is asked to do (the options of ``aimmcal export --help``).

    >>> ExportRequest(robot="ur10e", fmt="urdf", out_path="ur10e.urdf").base_index
    1
    """

    robot: str
    fmt: str
    out_path: str
    controller_calibration: str | None = None
    ur_model: str | None = None
    template: str | None = None
    base_index: int = 1
    tool_index: int = 1
    base_poses: tuple[str, ...] = ()
    wobj_name: str = "wobj_aimmcal"
    tool_name: str = "tool_aimmcal"
    json_path: str | None = None


@dataclass(frozen=True, eq=False)
class ExportSession(Completed):
    """What :func:`export` did: the ``notes`` to print (one line each) and the ``document`` (``--json``)."""

    notes: tuple[str, ...]
    document: dict

    @property
    def message(self) -> str:
        return f"wrote {self.document['out']} ({self.document['to']})"


def _matrix(T) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(T)]


def _check(request: ExportRequest) -> None:
    """The outputs and the options that go with one ``--to`` only (the path rule is the caller's)."""
    from aimmcal.io.outdir import check_outputs

    check_outputs(None, request.out_path, request.json_path)
    if request.template and request.fmt != "ur-calibration-conf":
        raise DataError("goes with --to ur-calibration-conf", source="--template")
    if request.ur_model and not request.fmt.startswith("ur-"):
        raise DataError("goes with --to ur-calibration-conf or ur-ros-kinematics", source="--ur-model")
    if request.base_poses and request.fmt not in ("krl-frames", "rapid-frames"):
        raise DataError("goes with --to krl-frames or rapid-frames", source="--base-pose")


def base_pose_files(items) -> list[str]:
    """The files of ``KEY=FILE`` items (the inputs of the path rule); malformed items are :func:`_base_poses`'s."""
    return [f for _, eq, f in (str(i).partition("=") for i in items) if eq and f]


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


def _text(request: ExportRequest, info, extra: dict, doc: dict, lines: list[str]) -> str:
    """The exported file's text for ``--to`` (adds the format's entries to ``doc`` and its notes to ``lines``)."""
    model, fmt = info.model, request.fmt
    if fmt in ("ur-calibration-conf", "ur-ros-kinematics"):
        harmonics = [n for n in model.transmission_parameter_names if model[n] != 0.0]
        if harmonics:  # the controller's DH turns each joint by the commanded angle
            lines.append(
                "note: the UR file cannot carry the transmission error "
                + ", ".join(f"{n} = {model[n] * 1e6:.6g} µrad" for n in harmonics)
                + " (compensate the joint targets instead: aimmcal compensate)"
            )
        return _export_ur(model.with_transmission(()), fmt, request.ur_model, request.template, doc, lines, request.robot)
    if fmt == "urdf":
        from aimmcal.io.urdf import model_to_urdf, urdf_omissions

        lines += [f"note: the URDF cannot carry the {line}" for line in urdf_omissions(model)]
        return model_to_urdf(model, motion=info.motion)
    if fmt == "krl-frames":
        return _export_krl(model, request.base_index, request.tool_index, extra, doc)
    return _export_rapid(model, request.wobj_name, request.tool_name, extra, doc)


def export(request: ExportRequest) -> ExportSession:
    """Run ``aimmcal export`` (module docs): writes ``--out`` and ``--json``."""
    from aimmcal.io.atomic import atomic_write_text
    from aimmcal.io.robot_info import load_robot_info

    _check(request)
    extra = _base_poses(request.base_poses, request.fmt)
    info = load_robot_info(request.robot, request.controller_calibration)
    doc: dict = {
        "command": "export",
        "robot": info.model.name,
        "to": request.fmt,
        "out": str(request.out_path),
        "units": {"length": "mm", "angle": "deg"},
    }
    lines: list[str] = []
    text = _text(request, info, extra, doc, lines)
    atomic_write_text(request.out_path, text)
    if request.json_path:
        atomic_write_text(request.json_path, json.dumps(doc, indent=2, allow_nan=True) + "\n")
    return ExportSession(notes=tuple(lines), document=doc)
