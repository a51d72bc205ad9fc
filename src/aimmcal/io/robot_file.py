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
``compliance_urad_per_Nm:`` (joint compliances, µrad/(N·m), e.g. ``{joint2: 160.8}``),
``transmission_urad:`` (transmission harmonics per joint, µrad, e.g. ``{joint2: {sin1: 12.0, cos1: -4.0}}``,
:mod:`aimmcal.kinematics.transmission`) and
``controller_calibration:`` (a UR ``calibration.conf``, relative to the robot file, whose DH
deltas are added to the file's UR arm; see :mod:`aimmcal.io.ur_calibration`).

Files are read with :func:`aimmcal.io.yaml_io.parse_yaml` (no aliases, no duplicate keys,
bounded size); every problem is reported as a one-line
:class:`~aimmcal.errors.DataError` naming the file, the line and the key. The keys are declared
in :data:`aimmcal.io.formats.ROBOT`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from aimmcal.errors import DataError
from aimmcal.io.atomic import atomic_write_text
from aimmcal.io.formats import ROBOT
from aimmcal.io.schema import located
from aimmcal.io.text import MAX_YAML_BYTES, read_text
from aimmcal.io.values import MAX_ABS_DEG, MAX_ABS_MM, finite_number
from aimmcal.io.yaml_io import dump_yaml, parse_yaml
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


def _keys_of(prefix: str) -> frozenset[str]:
    """The keys :data:`~aimmcal.io.formats.ROBOT` allows in the mapping at ``prefix``."""
    return ROBOT.keys(prefix)


_TOP_KEYS = _keys_of("")
_LOAD_KEYS = _keys_of("load")
_JOINT_KEYS = _keys_of("joints[]")
#: File unit of the compliances: µrad/(N·m).
COMPLIANCE_FILE_UNIT = 1e-6
#: File unit of the transmission harmonics: µrad.
TRANSMISSION_FILE_UNIT = 1e-6
_ANGLES = {"theta", "alpha", "beta", "rx", "ry", "rz"}
#: Longest robot name (characters); it goes into titles and file contents.
MAX_NAME_CHARS = int(ROBOT.field("name").range[1])
#: Most joints a robot file may declare.
MAX_JOINTS = int(ROBOT.field("joints").range[1])
#: Largest |angle| accepted in a robot file (rad, ten turns); lengths: io.values.MAX_ABS_MM.
MAX_ABS_RAD = math.radians(MAX_ABS_DEG)


_number = finite_number


def _mapping(value: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise DataError(f"expected a mapping of name: value, got {type(value).__name__}", source=where)
    return value


def _only(d: Mapping[str, Any], allowed: frozenset[str] | set[str], where: str, expected: str | None = None) -> None:
    """Refuse the keys of ``d`` outside ``allowed`` (``expected``: how the message lists them)."""
    bad = set(d) - set(allowed)
    if bad:
        listed = expected if expected is not None else f"some of {sorted(allowed)}"
        raise DataError(f"unknown key(s) {sorted(bad)} (expected {listed})", source=where)


@dataclass(frozen=True)
class _Units:
    """The file's units: ``length`` (mm per file unit) and ``angle`` (rad per file unit), with their names."""

    length_name: str
    angle_name: str

    @property
    def length(self) -> float:
        return LENGTH_UNITS[self.length_name]

    @property
    def angle(self) -> float:
        return ANGLE_UNITS[self.angle_name]

    def scaled(self, key: str, value: Any, where: str, *, angle: bool | None = None) -> float:
        """``value`` in mm or rad (``angle``: default by the key's name), within the documented bounds."""
        angle = key in _ANGLES if angle is None else angle
        raw = _number(value, where)
        v = raw * (self.angle if angle else self.length)
        bound = MAX_ABS_RAD if angle else MAX_ABS_MM
        if abs(v) > bound:
            unit = f"{bound * 180 / math.pi:g}°" if angle else f"{bound:g} mm"
            hint = ""
            if angle and self.angle_name == "rad" and abs(raw) <= 3600:
                hint = " (units.angle is rad: if the file's angles are in degrees, say angle: deg)"
            elif not angle and self.length_name != "mm" and abs(raw) <= MAX_ABS_MM:
                hint = f" (units.length is {self.length_name}: if the file's lengths are in mm, say length: mm)"
            raise DataError(f"{value!r} is beyond the limit of ±{unit}{hint}", source=where)
        return v


def _units(data: Mapping[str, Any], source: str) -> _Units:
    units = _mapping(data.get("units", ROBOT.field("units").default), f"{source}: units")
    lu, au = units.get("length", "mm"), units.get("angle", "deg")
    if lu not in LENGTH_UNITS:
        raise DataError(f"length unit {lu!r} not one of {sorted(LENGTH_UNITS)}", source=f"{source}: units.length")
    if au not in ANGLE_UNITS:
        raise DataError(f"angle unit {au!r} not one of {sorted(ANGLE_UNITS)}", source=f"{source}: units.angle")
    return _Units(lu, au)


def robot_from_dict(data: Any, source: str = "robot", *, base_dir: str | os.PathLike[str] | None = None) -> KinematicModel:
    """Build a model from the parsed content of a robot file (keys: :data:`~aimmcal.io.formats.ROBOT`).

    ``base_dir``: where a relative ``controller_calibration`` path starts (the robot file's
    folder; default the working directory).
    """
    data = _mapping(data, source)
    _only(data, _TOP_KEYS, source)
    fmt = data.get("format", FORMAT)
    if fmt != FORMAT:
        raise DataError(f"unsupported format {fmt!r} (expected {FORMAT!r})", source=source)
    units = _units(data, source)
    name = str(data.get("name", Path(source).stem))
    if len(name) > MAX_NAME_CHARS or not name.isprintable():
        raise DataError(f"name must be at most {MAX_NAME_CHARS} printable characters, got {len(name)}", source=f"{source}: name")
    joints = _joints(data, units, source)
    base = _pose6(data.get("base", {}), units, f"{source}: base", point_allowed=False)
    tool = _pose6(data.get("tool", {}), units, f"{source}: tool", point_allowed=True)
    tools = _tools(data["tools"], units, source) if "tools" in data else None
    load, compliance = _load_from_dict(data, len(joints), source)
    transmission = _transmission_from_dict(data.get("transmission_urad"), len(joints), source)
    try:
        model = KinematicModel.from_joints(
            name, joints, base=base, tool=tool, tools=tools, load=load, compliance=compliance, transmission=transmission
        )
    except DataError as exc:
        if not transmission:
            raise
        raise DataError(str(exc), source=f"{source}: transmission_urad") from None
    if "controller_calibration" in data:
        path = _calibration_path(data["controller_calibration"], source, base_dir)
        try:
            model = with_controller_calibration(model, path)
        except DataError as exc:
            raise DataError(str(exc), source=f"{source}: controller_calibration") from None
    return model


def _joints(data: Mapping[str, Any], units: _Units, source: str) -> list[JointSpec]:
    joints_raw = data.get("joints")
    if not isinstance(joints_raw, list) or not joints_raw:
        raise DataError("'joints' must be a non-empty list", source=source)
    if len(joints_raw) > MAX_JOINTS:
        raise DataError(f"{len(joints_raw)} joints, more than the limit of {MAX_JOINTS}", source=f"{source}: joints")
    default_conv = data.get("convention", "hayati")
    return [_joint(raw, default_conv, units, f"{source}: joints[{j}]") for j, raw in enumerate(joints_raw)]


def _joint(raw: Any, default_conv: str, units: _Units, where: str) -> JointSpec:
    """One entry of ``joints`` (its convention's parameters, type and limits) in mm / rad."""
    raw = _mapping(raw, where)
    _only(raw, _JOINT_KEYS, where)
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
            values[key] = units.scaled(key, raw[key], f"{where}.{key}")
    missing = allowed - set(values) - {"beta"}
    if missing:
        raise DataError(f"missing parameter(s) {sorted(missing)}", source=where)
    lim = raw.get("limits")
    if not isinstance(lim, list) or len(lim) != 2:
        raise DataError("'limits' must be [lower, upper]", source=where)
    lo, hi = (units.scaled("limits", v, f"{where}.limits", angle=jtype == "revolute") for v in lim)
    if lo >= hi:
        raise DataError(f"limits lower {lim[0]} must be below upper {lim[1]}", source=where)
    return JointSpec(convention=conv, type=jtype, values=values, limits=(lo, hi))


def _pose6(raw: Any, units: _Units, where: str, *, point_allowed: bool) -> list[float]:
    """``base`` (all six of x … rz, or none) or ``tool`` (x, y, z, or all six, or none) in mm / rad."""
    raw = _mapping(raw, where)
    six = ("x", "y", "z", "rx", "ry", "rz")
    _only(raw, set(six), where, "x, y, z[, rx, ry, rz]" if point_allowed else "x, y, z, rx, ry, rz")
    keys = six if (not point_allowed or set(raw) & {"rx", "ry", "rz"}) else ("x", "y", "z")
    absent = [k for k in keys if k not in raw]
    if raw and absent:  # an omitted base is the identity; a partial one is a mistake
        give = "x, y, z[, rx, ry, rz], or no tool" if point_allowed else "all of x, y, z, rx, ry, rz, or no base"
        raise DataError(f"missing key(s) {absent} (give {give})", source=where)
    return [units.scaled(k, raw.get(k, 0.0), f"{where}.{k}") for k in keys]


def _tools(raw: Any, units: _Units, source: str) -> dict[str, list[float]]:
    """``tools:`` — target id → point in the flange frame (mm)."""
    tools = {}
    for t, point in _mapping(raw, f"{source}: tools").items():
        where = f"{source}: tools.{t}"
        check_target_id(t, where)
        point = _mapping(point, where)
        _only(point, _keys_of("tools.<id>"), where, "x, y, z")
        tools[t] = [units.scaled(k, point.get(k, 0.0), f"{where}.{k}") for k in ("x", "y", "z")]
    return tools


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


def _transmission_from_dict(raw: Any, n_joints: int, source: str) -> dict[str, float] | None:
    """``{"jointJ.sinH": rad, …}`` from the ``transmission_urad`` key (``{jointJ: {sinH: µrad, cosH: µrad}}``)."""
    if raw is None:
        return None
    out = {}
    for key, terms in _mapping(raw, f"{source}: transmission_urad").items():
        where = f"{source}: transmission_urad.{key}"
        j = str(key)[5:]
        if not (str(key).startswith("joint") and j.isdigit() and 1 <= int(j) <= n_joints):
            raise DataError(f"expected joint1 … joint{n_joints}, got {key!r}", source=where)
        for term, v in _mapping(terms, where).items():
            out[f"{key}.{term}"] = _number(v, f"{where}.{term}") * TRANSMISSION_FILE_UNIT
    return out


def _load_from_dict(data: Mapping[str, Any], n_joints: int, source: str):
    """``(LoadModel or None, {joint: c in rad/(N·m)})`` from the ``load`` and ``compliance_urad_per_Nm`` keys."""
    from aimmcal.kinematics.compliance import LoadModel

    if "load" not in data and "compliance_urad_per_Nm" not in data:
        return None, None
    raw = _mapping(data.get("load", {}), f"{source}: load")
    _only(raw, _LOAD_KEYS, f"{source}: load")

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
            _only(link, _keys_of("load.links[]"), where, "mass_kg, com_mm")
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
            text = read_text(path, max_bytes=MAX_YAML_BYTES, what="YAML")
            data = parse_yaml(text, str(path))
            if controller_calibration is not None and isinstance(data, Mapping) and "controller_calibration" in data:
                raise DataError(
                    "the robot file names a controller_calibration and one was given as well; give it once",
                    source=f"{path}: controller_calibration",
                )
            with located(str(path), text):  # errors name the file's line
                model = robot_from_dict(data, str(path), base_dir=path.parent)
    if controller_calibration is None:
        return model
    return with_controller_calibration(model, controller_calibration, ur_model)


_DEG = 180.0 / math.pi


def _out(key: str, v: float) -> float:
    """A value in the file's units (degrees for an angle key, else mm)."""
    return float(v * _DEG) if key in _ANGLES else float(v)


def _joint_entry(spec: JointSpec) -> dict[str, Any]:
    entry: dict[str, Any] = {"convention": spec.convention, "type": spec.type}
    for key, v in spec.values.items():
        entry[key] = _out(key, v)
    unit = _DEG if spec.type == "revolute" else 1.0
    entry["limits"] = [float(spec.limits[0] * unit), float(spec.limits[1] * unit)]
    return entry


def _load_entry(model: KinematicModel) -> dict[str, Any]:
    """The ``load:`` entry of a model with a load model (empty for the unit load)."""
    load = model.load
    entry: dict[str, Any] = {}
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
    return entry


def robot_to_dict(model: KinematicModel, *, description: str | None = None) -> dict[str, Any]:
    """The robot-file content of ``model`` (mm and degrees, full precision)."""
    d = model.as_dict()
    result: dict[str, Any] = {"format": FORMAT, "name": model.name}
    if description:
        result["description"] = description
    result["units"] = {"length": "mm", "angle": "deg"}
    result["base"] = {k.split(".")[1]: _out(k.split(".")[1], d[k]) for k in model.base_parameter_names}
    result["tool"] = {k.split(".")[1]: _out(k.split(".")[1], d[k]) for k in model.tool_parameter_names}
    if model.targets:
        result["tools"] = {t: {a: float(d[target_parameter_name(t, a)]) for a in "xyz"} for t in model.targets}
    result["joints"] = [_joint_entry(model.joint_spec(j)) for j in range(model.n_joints)]
    if model.load is not None:
        entry = _load_entry(model)
        if entry:
            result["load"] = entry
        result["compliance_urad_per_Nm"] = {
            n.split(".")[0]: float(d[n] / COMPLIANCE_FILE_UNIT) for n in model.compliance_parameter_names
        }
    if model.transmission_parameter_names:
        terms: dict[str, dict[str, float]] = {}
        for n in model.transmission_parameter_names:
            joint, term = n.split(".")
            terms.setdefault(joint, {})[term] = float(d[n] / TRANSMISSION_FILE_UNIT)
        result["transmission_urad"] = terms
    return result


def save_robot(model: KinematicModel, path: str | os.PathLike[str], *, description: str | None = None) -> None:
    """Write ``model`` as a robot file (atomically); :func:`load_robot` reads it back.

    A load model's reference geometry is not written: the loaded model computes ``τ(q)`` from
    the file's own geometry (see ``docs/robots.md``).
    """
    head = "# aimmcal robot file: lengths in mm, angles in degrees"
    if model.load is not None:
        head += ", masses in kg, compliances in µrad/(N·m)"
    if model.transmission_parameter_names:
        head += ", transmission harmonics in µrad"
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
