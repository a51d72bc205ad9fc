"""What a robot file says beyond the geometry: joint effort/velocity limits and the controller's axes.

:func:`load_robot_info` returns the :class:`~aimmcal.kinematics.model.KinematicModel` of
:func:`~aimmcal.kinematics.robot_file.load_robot` together with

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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from aimmcal.errors import DataError
from aimmcal.io.values import finite_number
from aimmcal.kinematics.controller import KR500_CONTROLLER, ControllerMapping, mapping_from_dict
from aimmcal.kinematics.model import KinematicModel
from aimmcal.kinematics.presets import PRESETS
from aimmcal.kinematics.robot_file import ANGLE_UNITS, LENGTH_UNITS, load_robot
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
    :func:`~aimmcal.kinematics.robot_file.load_robot`).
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
    """Write ``model`` as a robot file (as :func:`~aimmcal.kinematics.robot_file.save_robot`) keeping
    ``info``'s effort/velocity and a non-identity controller mapping, so a calibrated file keeps them
    (targets, load and compliances are written as by ``save_robot``)."""
    from aimmcal.io.atomic import atomic_write_text
    from aimmcal.kinematics.controller import mapping_to_dict
    from aimmcal.kinematics.robot_file import robot_to_dict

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
    text += " (velocity: deg/s or mm/s, effort: N·m or N)\n"
    atomic_write_text(path, text + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100))
