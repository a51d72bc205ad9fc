"""What a robot file says beyond the geometry: joint effort/velocity limits and the controller's axes.

:func:`load_robot_info` returns the :class:`~aimmcal.kinematics.model.KinematicModel` of
:func:`~aimmcal.io.robot_file.load_robot` together with

* :class:`MotionLimits` from the optional per-joint keys ``effort`` (N·m, or N for a
  prismatic joint) and ``velocity`` (the file's angle unit per second, or length unit per
  second), used in the URDF's ``<limit>``; a joint without them gets
  :data:`DEFAULT_EFFORT` / :data:`DEFAULT_VELOCITY` (placeholders for a 500 kg-class arm, NOT a
  data sheet: write your robot's values into its file);
* ``repeatability_urad`` (optional, top level): the arm's random joint error per visit, σ in µrad
  (every joint), the prior of the measurement covariance's arm term in ``aimmcal run`` /
  ``process`` (re-estimated there by variance-component estimation from repeated visits);
* the :class:`~aimmcal.kinematics.controller.ControllerMapping` of the optional top-level
  ``controller`` key (identity when absent; :data:`~aimmcal.kinematics.controller.KR500_CONTROLLER`
  for the ``kuka-kr500`` presets).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from aimmcal.errors import DataError
from aimmcal.io.formats import ROBOT
from aimmcal.io.robot_file import ANGLE_UNITS, LENGTH_UNITS, load_robot
from aimmcal.io.values import finite_number
from aimmcal.kinematics.controller import KR500_CONTROLLER, ControllerMapping
from aimmcal.kinematics.model import KinematicModel
from aimmcal.kinematics.presets import PRESETS
from aimmcal.transforms import Array

#: Effort used when a joint gives none: revolute (N·m), prismatic (N).
DEFAULT_EFFORT = {"revolute": 1000.0, "prismatic": 1000.0}
#: Velocity used when a joint gives none: revolute (rad/s, = 90 °/s), prismatic (mm/s).
DEFAULT_VELOCITY = {"revolute": math.pi / 2, "prismatic": 500.0}
#: Controller mappings of the built-in robots (the others: identity).
PRESET_CONTROLLERS = {"kuka-kr500": KR500_CONTROLLER, "kuka-kr500-paper-truth": KR500_CONTROLLER}


@dataclass(frozen=True, eq=False)
class MotionLimits:
    """Per-joint effort ``(n,)`` (N·m or N) and velocity ``(n,)`` (rad/s or mm/s) limits, all > 0."""

    effort: Array
    velocity: Array

    def __post_init__(self) -> None:
        for key in ("effort", "velocity"):
            a = np.array(getattr(self, key), dtype=float)
            if a.ndim != 1 or not np.isfinite(a).all() or (a <= 0).any():
                raise DataError(f"{key} limits must be finite and > 0, got {a.tolist()}", source="robot")
            a.setflags(write=False)
            object.__setattr__(self, key, a)

    @classmethod
    def defaults(cls, joint_types: tuple[str, ...]) -> MotionLimits:
        return cls(np.array([DEFAULT_EFFORT[t] for t in joint_types]), np.array([DEFAULT_VELOCITY[t] for t in joint_types]))


@dataclass(frozen=True, eq=False)
class RobotInfo:
    """A robot file's model, motion limits and controller mapping."""

    model: KinematicModel
    motion: MotionLimits
    controller: ControllerMapping
    repeatability_urad: float | None = None


def mapping_from_dict(
    raw: Any, joint_types: Sequence[str], *, angle_scale: float, length_scale: float, source: str
) -> ControllerMapping:
    """Parse a robot file's ``controller`` entry (module docs); offsets scaled to rad / mm."""
    where = f"{source}: controller"
    if not isinstance(raw, Mapping):
        raise DataError(f"expected a mapping with 'axes', got {type(raw).__name__}", source=where)
    bad = set(raw) - ROBOT.keys("controller")
    if bad:
        raise DataError(f"unknown key(s) {sorted(bad)} (expected name, axes)", source=where)
    axes = raw.get("axes")
    if not isinstance(axes, list) or len(axes) != len(joint_types):
        got = len(axes) if isinstance(axes, list) else type(axes).__name__
        raise DataError(f"'axes' must list one entry per joint ({len(joint_types)}), got {got}", source=where)
    names, signs, offsets = [], [], []
    for j, (ax, jtype) in enumerate(zip(axes, joint_types, strict=True)):
        w = f"{where}.axes[{j}]"
        if not isinstance(ax, Mapping):
            raise DataError(f"expected {{name, sign, offset}}, got {type(ax).__name__}", source=w)
        bad = set(ax) - ROBOT.keys("controller.axes[]")
        if bad:
            raise DataError(f"unknown key(s) {sorted(bad)} (expected name, sign, offset)", source=w)
        sign = finite_number(ax.get("sign", 1), f"{w}.sign")
        if sign not in (-1.0, 1.0):
            raise DataError(f"sign must be 1 or -1, got {ax.get('sign')!r}", source=f"{w}.sign")
        scale = angle_scale if jtype == "revolute" else length_scale
        names.append(str(ax.get("name", f"A{j + 1}")))
        signs.append(sign)
        offsets.append(finite_number(ax.get("offset", 0), f"{w}.offset") * scale)
    if len(set(names)) != len(names):
        raise DataError(f"axis names must be unique, got {names}", source=where)
    return ControllerMapping(str(raw.get("name", "controller")), tuple(names), np.array(signs), np.array(offsets))


def mapping_to_dict(mapping: ControllerMapping, joint_types: Sequence[str]) -> dict[str, Any]:
    """The robot-file entry of ``mapping`` (offsets in degrees / mm)."""
    axes = []
    for name, s, o, t in zip(mapping.names, mapping.sign, mapping.offset, joint_types, strict=True):
        axes.append({"name": name, "sign": int(s), "offset": float(np.rad2deg(o) if t == "revolute" else o)})
    return {"name": mapping.controller, "axes": axes}


def robot_info_from_dict(data: Any, model: KinematicModel, source: str = "robot") -> RobotInfo:
    """Motion limits and controller mapping from a parsed robot file whose model is ``model``."""
    motion = MotionLimits.defaults(model.joint_types)
    controller = ControllerMapping.identity(model.n_joints)
    if not isinstance(data, dict):
        return RobotInfo(model, motion, controller)
    units = data.get("units") or {}
    a_s = ANGLE_UNITS[units.get("angle", "deg")]
    l_s = LENGTH_UNITS[units.get("length", "mm")]
    effort, velocity = motion.effort.copy(), motion.velocity.copy()
    for j, raw in enumerate(data.get("joints") or []):
        where = f"{source}: joints[{j}]"
        scale = a_s if model.joint_types[j] == "revolute" else l_s
        if "effort" in raw:
            effort[j] = finite_number(raw["effort"], f"{where}.effort")
        if "velocity" in raw:
            velocity[j] = finite_number(raw["velocity"], f"{where}.velocity") * scale
        for key, arr in (("effort", effort), ("velocity", velocity)):
            if not arr[j] > 0:
                raise DataError(f"{key} must be > 0, got {raw[key]!r}", source=f"{where}.{key}")
    if "controller" in data:
        controller = mapping_from_dict(data["controller"], model.joint_types, angle_scale=a_s, length_scale=l_s, source=source)
    repeatability = None
    if "repeatability_urad" in data:
        repeatability = finite_number(data["repeatability_urad"], f"{source}: repeatability_urad")
        if not 0 < repeatability <= 1e4:
            raise DataError(
                f"expected a joint σ in (0, 10000] µrad, got {data['repeatability_urad']!r}", source=f"{source}: repeatability_urad"
            )
    return RobotInfo(model, MotionLimits(effort, velocity), controller, repeatability)


def load_robot_info(
    robot: str | os.PathLike[str] | KinematicModel, controller_calibration: str | os.PathLike[str] | None = None
) -> RobotInfo:
    """:class:`RobotInfo` of a preset name, a robot file, or a model (defaults for the last).

    ``controller_calibration``: a UR ``calibration.conf`` applied to the model (see
    :func:`~aimmcal.io.robot_file.load_robot`).
    """
    model = load_robot(robot, controller_calibration)  # validates the file (and refuses a malformed one) first
    text = str(robot) if not isinstance(robot, KinematicModel) else ""
    if text in PRESET_CONTROLLERS:  # a preset name wins over a file of that name, as in load_robot
        return RobotInfo(model, MotionLimits.defaults(model.joint_types), PRESET_CONTROLLERS[text])
    if text in PRESETS or not text or not Path(text).is_file():
        return RobotInfo(model, MotionLimits.defaults(model.joint_types), ControllerMapping.identity(model.n_joints))
    from aimmcal.io.yaml_io import load_yaml

    return robot_info_from_dict(load_yaml(text), model, text)


def save_robot_with_info(
    model: KinematicModel, info: RobotInfo, path: str | os.PathLike[str], *, description: str | None = None
) -> None:
    """Write ``model`` as a robot file (as :func:`~aimmcal.io.robot_file.save_robot`) keeping
    ``info``'s effort/velocity and a non-identity controller mapping, so a calibrated file keeps them
    (targets, load, compliances and transmission harmonics are written as by ``save_robot``)."""
    from aimmcal.io.atomic import atomic_write_text
    from aimmcal.io.robot_file import robot_to_dict

    doc = robot_to_dict(model, description=description)
    for j, entry in enumerate(doc["joints"]):
        unit = 180.0 / math.pi if model.joint_types[j] == "revolute" else 1.0
        entry["effort"] = float(info.motion.effort[j])
        entry["velocity"] = float(info.motion.velocity[j] * unit)
    c = info.controller
    if not (np.all(c.sign == 1) and np.all(c.offset == 0)):
        doc["controller"] = mapping_to_dict(c, model.joint_types)
    if info.repeatability_urad is not None:
        doc["repeatability_urad"] = float(info.repeatability_urad)
    text = "# aimmcal robot file: lengths in mm, angles in degrees"
    if model.load is not None:
        text += ", masses in kg, compliances in µrad/(N·m)"
    if model.transmission_parameter_names:
        text += ", transmission harmonics in µrad"
    text += " (velocity: deg/s or mm/s, effort: N·m or N)\n"
    atomic_write_text(path, text + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100))
