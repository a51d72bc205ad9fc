"""Robot files (YAML) and preset names.

A robot file describes a :class:`~aimmcal.kinematics.model.KinematicModel`; the format is
documented in ``docs/robots.md``. Minimal example::

    format: aimmcal-robot/1
    name: my-arm
    units: {length: mm, angle: deg}
    convention: hayati            # default for joints that do not say
    base: {x: 0, y: 0, z: 0, rx: 0, ry: 0, rz: 0}
    tool: {x: 0, y: 0, z: 100}    # add rx, ry, rz for a 6-DoF tool
    joints:
      - {theta: 0, d: 400, a: 25, alpha: -90, limits: [-170, 170]}
      - {theta: -90, d: 0, a: 560, alpha: 0, beta: 0, limits: [-90, 150]}

Optional keys (see ``docs/robots.md``): ``tools:`` (target id -> point in the flange, file
length unit), ``load:`` (payload and link masses for joint compliance, kg and mm) and
``compliance_urad_per_Nm:`` (joint compliances, µrad/(N·m), e.g. ``{joint2: 160.8}``) and
``controller_calibration:`` (a UR ``calibration.conf``, relative to the robot file, whose DH
deltas are added to the file's UR arm; see :mod:`aimmcal.io.ur_calibration`).

Files are read with :func:`aimmcal.io.yaml_io.load_yaml` (no aliases, no duplicate keys,
bounded size); every problem is reported as a one-line
:class:`~aimmcal.errors.DataError` naming the file and the key.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from aimmcal.errors import DataError
from aimmcal.io.atomic import atomic_write_text
from aimmcal.io.values import MAX_ABS_DEG, MAX_ABS_MM, finite_number
from aimmcal.io.yaml_io import dump_yaml, load_yaml
from aimmcal.kinematics.model import (
    JOINT_CONVENTIONS,
    JOINT_TYPES,
    JointSpec,
    KinematicModel,
    check_target_id,
    target_parameter_name,
)
from aimmcal.kinematics.presets import PRESETS, UR_DH_M

FORMAT = "aimmcal-robot/1"
LENGTH_UNITS = {"mm": 1.0, "m": 1000.0}
ANGLE_UNITS = {"deg": math.pi / 180.0, "rad": 1.0}
_TOP_KEYS = {
    "format",
    "name",
    "units",
    "convention",
    "base",
    "tool",
    "joints",
    "description",
    "tools",
    "load",
    "compliance_urad_per_Nm",
    "controller",
    "repeatability_urad",  # these two: read by kinematics.robot_info
    "controller_calibration",
}
_LOAD_KEYS = {"payload_kg", "payload_com_mm", "links", "gravity_world"}
#: File unit of the compliances: µrad/(N·m).
COMPLIANCE_FILE_UNIT = 1e-6
_JOINT_KEYS = {
    "convention",
    "type",
    "limits",
    "theta",
    "d",
    "a",
    "alpha",
    "beta",
    "effort",
    "velocity",
}  # effort, velocity: read by aimmcal.io.robot_info
_ANGLES = {"theta", "alpha", "beta", "rx", "ry", "rz"}
#: Longest robot name (characters); it goes into titles and file contents.
MAX_NAME_CHARS = 200
#: Most joints a robot file may declare.
MAX_JOINTS = 64
#: Largest |angle| accepted in a robot file (rad, ten turns); lengths: io.values.MAX_ABS_MM.
MAX_ABS_RAD = math.radians(MAX_ABS_DEG)


_number = finite_number


def _mapping(value: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise DataError(f"expected a mapping of name: value, got {type(value).__name__}", source=where)
    return value


def robot_from_dict(data: Any, source: str = "robot", *, base_dir: str | os.PathLike[str] | None = None) -> KinematicModel:
    """Build a model from the parsed content of a robot file (see module docs).

    ``base_dir``: where a relative ``controller_calibration`` path starts (the robot file's
    folder; default the working directory).
    """
    data = _mapping(data, source)
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise DataError(f"unknown key(s) {sorted(unknown)} (expected some of {sorted(_TOP_KEYS)})", source=source)
    fmt = data.get("format", FORMAT)
    if fmt != FORMAT:
        raise DataError(f"unsupported format {fmt!r} (expected {FORMAT!r})", source=source)
    units = _mapping(data.get("units", {"length": "mm", "angle": "deg"}), f"{source}: units")
    lu, au = units.get("length", "mm"), units.get("angle", "deg")
    if lu not in LENGTH_UNITS:
        raise DataError(f"length unit {lu!r} not one of {sorted(LENGTH_UNITS)}", source=f"{source}: units.length")
    if au not in ANGLE_UNITS:
        raise DataError(f"angle unit {au!r} not one of {sorted(ANGLE_UNITS)}", source=f"{source}: units.angle")
    ls, as_ = LENGTH_UNITS[lu], ANGLE_UNITS[au]

    def scaled(key: str, value: Any, where: str, *, angle: bool | None = None) -> float:
        angle = key in _ANGLES if angle is None else angle
        v = _number(value, where) * (as_ if angle else ls)
        bound = MAX_ABS_RAD if angle else MAX_ABS_MM
        if abs(v) > bound:
            unit = f"{bound * 180 / math.pi:g}°" if angle else f"{bound:g} mm"
            hint = ""
            if angle and au == "rad" and abs(_number(value, where)) <= 3600:
                hint = " (units.angle is rad: if the file's angles are in degrees, say angle: deg)"
            elif not angle and lu != "mm" and abs(_number(value, where)) <= MAX_ABS_MM:
                hint = f" (units.length is {lu}: if the file's lengths are in mm, say length: mm)"
            raise DataError(f"{value!r} is beyond the limit of ±{unit}{hint}", source=where)
        return v

    name = str(data.get("name", Path(source).stem))
    if len(name) > MAX_NAME_CHARS or not name.isprintable():
        raise DataError(f"name must be at most {MAX_NAME_CHARS} printable characters, got {len(name)}", source=f"{source}: name")
    default_conv = data.get("convention", "hayati")
    joints_raw = data.get("joints")
    if not isinstance(joints_raw, list) or not joints_raw:
        raise DataError("'joints' must be a non-empty list", source=source)
    if len(joints_raw) > MAX_JOINTS:
        raise DataError(f"{len(joints_raw)} joints, more than the limit of {MAX_JOINTS}", source=f"{source}: joints")
    joints = []
    for j, raw in enumerate(joints_raw):
        where = f"{source}: joints[{j}]"
        raw = _mapping(raw, where)
        bad = set(raw) - _JOINT_KEYS
        if bad:
            raise DataError(f"unknown key(s) {sorted(bad)} (expected some of {sorted(_JOINT_KEYS)})", source=where)
        conv = raw.get("convention", default_conv)
        if conv not in JOINT_CONVENTIONS:
            raise DataError(f"unknown convention {conv!r} (expected one of {sorted(JOINT_CONVENTIONS)})", source=where)
        jtype = raw.get("type", "revolute")
        if jtype not in JOINT_TYPES:
            raise DataError(f"unknown joint type {jtype!r} (expected revolute or prismatic)", source=where)
        allowed = {p for _, p in JOINT_CONVENTIONS[conv]}
        values = {}
        for key in ("theta", "d", "a", "alpha", "beta"):
            if key in raw:
                if key not in allowed:
                    raise DataError(f"parameter {key!r} does not exist in convention {conv}", source=where)
                values[key] = scaled(key, raw[key], f"{where}.{key}")
        missing = allowed - set(values) - {"beta"}
        if missing:
            raise DataError(f"missing parameter(s) {sorted(missing)}", source=where)
        lim = raw.get("limits")
        if not isinstance(lim, list) or len(lim) != 2:
            raise DataError("'limits' must be [lower, upper]", source=where)
        lo, hi = (scaled("limits", v, f"{where}.limits", angle=jtype == "revolute") for v in lim)
        if lo >= hi:
            raise DataError(f"limits lower {lim[0]} must be below upper {lim[1]}", source=where)
        joints.append(JointSpec(convention=conv, type=jtype, values=values, limits=(lo, hi)))

    base_raw = _mapping(data.get("base", {}), f"{source}: base")
    bad = set(base_raw) - {"x", "y", "z", "rx", "ry", "rz"}
    if bad:
        raise DataError(f"unknown key(s) {sorted(bad)} (expected x, y, z, rx, ry, rz)", source=f"{source}: base")
    absent = [k for k in ("x", "y", "z", "rx", "ry", "rz") if k not in base_raw]
    if base_raw and absent:  # an omitted base is the identity; a partial one is a mistake
        raise DataError(f"missing key(s) {absent} (give all of x, y, z, rx, ry, rz, or no base)", source=f"{source}: base")
    base = [scaled(k, base_raw.get(k, 0.0), f"{source}: base.{k}") for k in ("x", "y", "z", "rx", "ry", "rz")]
    tool_raw = _mapping(data.get("tool", {}), f"{source}: tool")
    bad = set(tool_raw) - {"x", "y", "z", "rx", "ry", "rz"}
    if bad:
        raise DataError(f"unknown key(s) {sorted(bad)} (expected x, y, z[, rx, ry, rz])", source=f"{source}: tool")
    keys = ("x", "y", "z", "rx", "ry", "rz") if set(tool_raw) & {"rx", "ry", "rz"} else ("x", "y", "z")
    absent = [k for k in keys if k not in tool_raw]
    if tool_raw and absent:
        raise DataError(f"missing key(s) {absent} (give x, y, z[, rx, ry, rz], or no tool)", source=f"{source}: tool")
    tool = [scaled(k, tool_raw.get(k, 0.0), f"{source}: tool.{k}") for k in keys]
    tools = None
    if "tools" in data:
        tools = {}
        for t, point in _mapping(data["tools"], f"{source}: tools").items():
            where = f"{source}: tools.{t}"
            check_target_id(t, where)
            point = _mapping(point, where)
            bad = set(point) - {"x", "y", "z"}
            if bad:
                raise DataError(f"unknown key(s) {sorted(bad)} (expected x, y, z)", source=where)
            tools[t] = [scaled(k, point.get(k, 0.0), f"{where}.{k}") for k in ("x", "y", "z")]
    load, compliance = _load_from_dict(data, len(joints), source)
    model = KinematicModel.from_joints(name, joints, base=base, tool=tool, tools=tools, load=load, compliance=compliance)
    if "controller_calibration" in data:
        path = _calibration_path(data["controller_calibration"], source, base_dir)
        try:
            model = with_controller_calibration(model, path)
        except DataError as exc:
            raise DataError(str(exc), source=f"{source}: controller_calibration") from None
    return model


def _calibration_path(value: Any, source: str, base_dir: str | os.PathLike[str] | None) -> Path:
    where = f"{source}: controller_calibration"
    if not isinstance(value, str) or not value.strip():
        raise DataError(f"expected the file name of a UR calibration.conf, got {value!r}", source=where)
    path = Path(value)
    if not path.is_absolute():
        path = Path(base_dir if base_dir is not None else ".") / path
    if not path.is_file():
        raise DataError(f"no such file: {path}", source=where)
    return path


def with_controller_calibration(
    model: KinematicModel, calibration_conf: str | os.PathLike[str], ur_model: str | None = None
) -> KinematicModel:
    """``model``'s UR arm with a ``calibration.conf``'s deltas (:func:`aimmcal.io.ur_calibration.apply_controller_calibration`)."""
    from aimmcal.io.ur_calibration import apply_controller_calibration, read_calibration_conf

    return apply_controller_calibration(model, read_calibration_conf(calibration_conf), ur_model=ur_model)


def _load_from_dict(data: Mapping[str, Any], n_joints: int, source: str):
    """``(LoadModel or None, {joint: c in rad/(N·m)})`` from the ``load`` and ``compliance_urad_per_Nm`` keys."""
    from aimmcal.kinematics.compliance import LoadModel

    if "load" not in data and "compliance_urad_per_Nm" not in data:
        return None, None
    raw = _mapping(data.get("load", {}), f"{source}: load")
    bad = set(raw) - _LOAD_KEYS
    if bad:
        raise DataError(f"unknown key(s) {sorted(bad)} (expected some of {sorted(_LOAD_KEYS)})", source=f"{source}: load")

    def triple(v: Any, where: str) -> list[float]:
        if not isinstance(v, list) or len(v) != 3:
            raise DataError("expected [x, y, z]", source=where)
        return [_number(c, where) for c in v]

    kw: dict[str, Any] = {}
    if "payload_kg" in raw:
        kw["payload_kg"] = _number(raw["payload_kg"], f"{source}: load.payload_kg")
    if "payload_com_mm" in raw:
        kw["payload_com_mm"] = triple(raw["payload_com_mm"], f"{source}: load.payload_com_mm")
    if "gravity_world" in raw:
        kw["gravity_world"] = triple(raw["gravity_world"], f"{source}: load.gravity_world")
    if "links" in raw:
        links = raw["links"]
        if not isinstance(links, list) or len(links) != n_joints:
            raise DataError(f"'links' must be a list of {n_joints} entries (one per joint)", source=f"{source}: load.links")
        masses, coms = [], []
        for k, link in enumerate(links):
            where = f"{source}: load.links[{k}]"
            link = _mapping(link, where)
            bad = set(link) - {"mass_kg", "com_mm"}
            if bad:
                raise DataError(f"unknown key(s) {sorted(bad)} (expected mass_kg, com_mm)", source=where)
            masses.append(_number(link.get("mass_kg", 0.0), f"{where}.mass_kg"))
            coms.append(triple(link.get("com_mm", [0.0, 0.0, 0.0]), f"{where}.com_mm"))
        kw["link_masses_kg"], kw["link_com_mm"] = masses, coms
    try:
        load = LoadModel(**kw)
    except DataError as exc:
        raise DataError(str(exc), source=source) from None
    compliance = {}
    for key, v in _mapping(data.get("compliance_urad_per_Nm", {}), f"{source}: compliance_urad_per_Nm").items():
        where = f"{source}: compliance_urad_per_Nm.{key}"
        j = str(key)[5:]
        if not (str(key).startswith("joint") and j.isdigit() and 1 <= int(j) <= n_joints):
            raise DataError(f"expected joint1 … joint{n_joints}, got {key!r}", source=where)
        compliance[int(j)] = _number(v, where) * COMPLIANCE_FILE_UNIT
    return load, compliance


def load_robot(
    robot: str | os.PathLike[str] | KinematicModel, controller_calibration: str | os.PathLike[str] | None = None
) -> KinematicModel:
    """A model from a preset name (``"kuka-kr500"``), a robot file path, or a model (returned as is).

    ``controller_calibration``: a UR ``calibration.conf`` whose DH deltas are added to the
    robot's UR arm (a UR preset: UR's published table; a robot file: its own DH joints, see
    :func:`aimmcal.io.ur_calibration.nominal_ur_dh`), as the robot-file key of that name does.

    Raises
    ------
    DataError
        Unknown preset, unreadable or malformed file (one line naming file and key); a
        calibration given both ways, or for a robot that is not a UR arm.
    """
    if isinstance(robot, KinematicModel):
        model, ur_model = robot, None
    else:
        text = str(robot)
        ur_model = text if text in UR_DH_M else None
        if text in PRESETS:
            model = PRESETS[text]()
        else:
            path = Path(text)
            if not path.exists():
                raise DataError(f"no such robot file or preset (presets: {', '.join(sorted(PRESETS))})", source=text)
            data = load_yaml(path)
            if controller_calibration is not None and isinstance(data, Mapping) and "controller_calibration" in data:
                raise DataError(
                    "the robot file names a controller_calibration and one was given as well; give it once",
                    source=f"{path}: controller_calibration",
                )
            model = robot_from_dict(data, str(path), base_dir=path.parent)
    if controller_calibration is None:
        return model
    return with_controller_calibration(model, controller_calibration, ur_model)


def robot_to_dict(model: KinematicModel, *, description: str | None = None) -> dict[str, Any]:
    """The robot-file content of ``model`` (mm and degrees, full precision)."""
    deg = 180.0 / math.pi

    def out(key: str, v: float) -> float:
        return float(v * deg) if key in _ANGLES else float(v)

    d = model.as_dict()
    joints = []
    for j in range(model.n_joints):
        spec = model.joint_spec(j)
        entry: dict[str, Any] = {"convention": spec.convention, "type": spec.type}
        for key, v in spec.values.items():
            entry[key] = out(key, v)
        unit = deg if spec.type == "revolute" else 1.0
        entry["limits"] = [float(spec.limits[0] * unit), float(spec.limits[1] * unit)]
        joints.append(entry)
    result: dict[str, Any] = {"format": FORMAT, "name": model.name}
    if description:
        result["description"] = description
    result["units"] = {"length": "mm", "angle": "deg"}
    result["base"] = {k.split(".")[1]: out(k.split(".")[1], d[k]) for k in model.base_parameter_names}
    result["tool"] = {k.split(".")[1]: out(k.split(".")[1], d[k]) for k in model.tool_parameter_names}
    if model.targets:
        result["tools"] = {t: {a: float(d[target_parameter_name(t, a)]) for a in "xyz"} for t in model.targets}
    result["joints"] = joints
    load = model.load
    if load is not None:
        entry = {}
        if load.payload_kg or load.payload_com_mm.any():
            entry["payload_kg"] = load.payload_kg
            com = model.payload_com()  # the identified centre of mass where the model has one
            entry["payload_com_mm"] = [float(v) for v in (load.payload_com_mm if com is None else com)]
        if load.link_masses_kg is not None:
            entry["links"] = [
                {"mass_kg": float(m), "com_mm": [float(v) for v in c]}
                for m, c in zip(load.link_masses_kg, load.link_com_mm, strict=True)
            ]
        if not np.array_equal(load.gravity_world, [0.0, 0.0, -1.0]):
            entry["gravity_world"] = [float(v) for v in load.gravity_world]
        if entry:
            result["load"] = entry
        result["compliance_urad_per_Nm"] = {
            n.split(".")[0]: float(d[n] / COMPLIANCE_FILE_UNIT) for n in model.compliance_parameter_names
        }
    return result


def save_robot(model: KinematicModel, path: str | os.PathLike[str], *, description: str | None = None) -> None:
    """Write ``model`` as a robot file (atomically); :func:`load_robot` reads it back.

    A load model's reference geometry is not written: the loaded model computes ``τ(q)`` from
    the file's own geometry (see ``docs/robots.md``).
    """
    head = "# aimmcal robot file: lengths in mm, angles in degrees"
    if model.load is not None:
        head += ", masses in kg, compliances in µrad/(N·m)"
    text = (
        head + "\n" + dump_yaml(robot_to_dict(model, description=description), sort_keys=False, default_flow_style=None, width=100)
    )
    atomic_write_text(path, text)


def models_equal(a: KinematicModel, b: KinematicModel, *, atol: float = 1e-12) -> bool:
    """Same structure and parameter values within ``atol`` (mm, rad)."""
    return (
        a.parameter_names == b.parameter_names
        and a.elements == b.elements
        and a.joint_types == b.joint_types
        and bool(np.allclose(a.parameters, b.parameters, rtol=0, atol=atol))
        and bool(np.allclose(a.joint_limits, b.joint_limits, rtol=0, atol=atol))
    )
