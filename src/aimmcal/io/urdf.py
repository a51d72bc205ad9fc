"""URDF export of a kinematic model (metres, radians), the base pose beside it, and a small URDF chain evaluator.

The arm's URDF starts at ``base_link`` (ROS-Industrial names): ``base_link`` → ``joint_1`` →
``link_1`` … ``link_n`` → (fixed) ``tool0`` → (fixed) ``tcp``. ``tool0`` is the model's
``flange`` frame (``T_base_flange``), ``tcp`` the calibrated tool point or pose
(``T_flange_tcp``). Each joint's ``origin`` carries every constant transform between the
previous joint variable and this one (including the joint's own offset, e.g. θ of
``Rz(θ + q)``), so the URDF reproduces the calibrated kinematics exactly; its ``axis`` is the
axis of the joint's variable element, and its ``<limit>`` has the model's joint limits and
the robot file's ``effort``/``velocity`` (:mod:`aimmcal.io.robot_info`; documented
defaults when the file gives none).

The base pose found by a calibration (``T_world_base`` in the frame of the measurements: a
workstation's, a tracker's) is not baked into the arm: :func:`save_base_pose` writes it to a
separate YAML file (``docs/formats.md``), to be put into a cell's URDF as a fixed joint or
published as a static transform.

``origin rpy`` is URDF's fixed-axis roll-pitch-yaw, ``R = Rz(yaw) · Ry(pitch) · Rx(roll)``
(extrinsic XYZ), which is NOT the robot and workshop files' ``rx, ry, rz`` (intrinsic XYZ,
``R = Rx · Ry · Rz``); see ``docs/conventions.md``.

URDF has no place for **joint compliance** (``jointJ.c`` and the load model), for a **transmission
error** (``jointJ.sinH``/``cosH``, :mod:`aimmcal.kinematics.transmission`) or for **several targets**
(``tool[ID].*``): the export is the rigid chain with the TCP ``tool.*`` only, so a compliant model's
URDF differs from its FK by the gravity deflection and a model with harmonics by the transmission
error. When the model has nonzero compliances or harmonics, or targets, the file says so in an XML
comment (see :func:`urdf_omissions`).
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from aimmcal.errors import DataError
from aimmcal.io.atomic import atomic_write_text
from aimmcal.io.robot_info import MotionLimits
from aimmcal.kinematics.fk import _right_multiply
from aimmcal.kinematics.model import Element, KinematicModel
from aimmcal.transforms import Array, as_xyz_euler, check_transform, from_xyz_euler, homogeneous

BASE_POSE_FORMAT = "aimmcal-base-pose/1"

_AXES = {0: "1 0 0", 1: "0 1 0", 2: "0 0 1"}


def _constant(model: KinematicModel, elements: list[Element]) -> Array:
    M = np.zeros((1, 3, 4))
    M[0, 0, 0] = M[0, 1, 1] = M[0, 2, 2] = 1.0
    for e in elements:
        _right_multiply(M, e, np.array([model.parameters[e.parameter]]))
    T = np.eye(4)
    T[:3] = M[0]
    return T


def _origin(parent: ET.Element, T: Array) -> None:
    xyz = T[:3, 3] / 1000.0
    rpy = Rotation.from_matrix(T[:3, :3]).as_euler("xyz")
    ET.SubElement(parent, "origin", xyz=" ".join(f"{v:.12g}" for v in xyz), rpy=" ".join(f"{v:.15g}" for v in rpy))


def urdf_omissions(model: KinematicModel) -> list[str]:
    """What of ``model`` a URDF cannot carry: nonzero joint compliances, nonzero transmission harmonics
    and the targets (one line each)."""
    out = []
    nonzero = [n for n in model.compliance_parameter_names if model[n] != 0.0]
    if nonzero:
        out.append(
            "joint compliance " + ", ".join(f"{n} = {model[n]:.6g} rad/(N·m)" for n in nonzero) + " (the URDF is the rigid arm)"
        )
    harmonics = [n for n in model.transmission_parameter_names if model[n] != 0.0]
    if harmonics:
        out.append(
            "transmission error "
            + ", ".join(f"{n} = {model[n] * 1e6:.6g} µrad" for n in harmonics)
            + " (the URDF's joints turn by the commanded angle)"
        )
    if model.targets:
        out.append("targets " + ", ".join(model.targets) + " (only the TCP tool.* is exported)")
    return out


def model_to_urdf(model: KinematicModel, *, motion: MotionLimits | None = None, robot_name: str | None = None) -> str:
    """URDF text of ``model``'s arm from ``base_link`` (see module docs): the rigid chain to the TCP;
    compliance, transmission error and targets are not carried.

    ``motion`` gives each joint's effort (N·m, N) and velocity (rad/s, mm/s → m/s); default
    :meth:`MotionLimits.defaults`.
    """
    motion = MotionLimits.defaults(model.joint_types) if motion is None else motion
    if motion.effort.shape != (model.n_joints,) or motion.velocity.shape != (model.n_joints,):
        raise DataError(f"motion limits for {motion.effort.shape[0]} joints, the robot has {model.n_joints}", source=model.name)
    robot = ET.Element("robot", name=robot_name or model.name)
    ET.SubElement(robot, "link", name="base_link")
    nb = model.n_base_elements
    nt = len(model.elements) - model.n_tool_elements
    pending: list[Element] = []
    parent = "base_link"
    for e in model.elements[nb:nt]:
        if e.joint is None:
            pending.append(e)
            continue
        k = e.joint
        # constant part of the variable element: its parameter value
        offset = Element(e.kind, e.parameter, None)
        T = _constant(model, [*pending, offset])
        pending = []
        child = f"link_{k + 1}"
        ET.SubElement(robot, "link", name=child)
        jt = "revolute" if e.is_rotation else "prismatic"
        joint = ET.SubElement(robot, "joint", name=f"joint_{k + 1}", type=jt)
        _origin(joint, T)
        ET.SubElement(joint, "parent", link=parent)
        ET.SubElement(joint, "child", link=child)
        ET.SubElement(joint, "axis", xyz=_AXES[e.axis])
        lo, hi = model.joint_limits[k]
        scale = 1.0 if e.is_rotation else 1e-3
        ET.SubElement(
            joint,
            "limit",
            lower=f"{lo * scale:.12g}",
            upper=f"{hi * scale:.12g}",
            effort=f"{motion.effort[k]:.12g}",
            velocity=f"{motion.velocity[k] * scale:.12g}",
        )
        parent = child
    ET.SubElement(robot, "link", name="tool0")
    j = ET.SubElement(robot, "joint", name=f"{parent}-tool0", type="fixed")
    _origin(j, _constant(model, pending))
    ET.SubElement(j, "parent", link=parent)
    ET.SubElement(j, "child", link="tool0")
    ET.SubElement(robot, "link", name="tcp")
    j = ET.SubElement(robot, "joint", name="tool0-tcp", type="fixed")
    _origin(j, _constant(model, list(model.elements[nt:])))
    ET.SubElement(j, "parent", link="tool0")
    ET.SubElement(j, "child", link="tcp")
    ET.indent(robot)
    comment = (
        "<!-- generated by aimmcal: lengths in metres, angles in radians; the arm starts at base_link, "
        "its pose in the world is in a separate base-pose file -->\n"
    )
    for line in urdf_omissions(model):
        comment += f"<!-- not carried by URDF: {line} -->\n"
    return '<?xml version="1.0"?>\n' + comment + ET.tostring(robot, encoding="unicode") + "\n"


def save_urdf(model: KinematicModel, path: str | os.PathLike[str], *, motion: MotionLimits | None = None) -> None:
    """Write :func:`model_to_urdf` atomically."""
    atomic_write_text(path, model_to_urdf(model, motion=motion))


def base_pose_document(T_parent_base: ArrayLike, *, parent: str = "world") -> dict:
    """The base-pose file content of ``T_parent_base`` ``(4, 4)`` (mm): see ``docs/formats.md``."""
    T = check_transform(T_parent_base, "T_parent_base")
    xyz, ang = as_xyz_euler(T, "XYZ", degrees=True)
    R = Rotation.from_matrix(T[:3, :3])
    return {
        "format": BASE_POSE_FORMAT,
        "parent": parent,
        "child": "base_link",
        "units": {"length": "mm", "angle": "deg"},
        "xyz": [float(v) for v in T[:3, 3]],
        "rpy": [float(v) for v in ang],
        "urdf_origin": {"xyz_m": [float(v) / 1000.0 for v in T[:3, 3]], "rpy_rad": [float(v) for v in R.as_euler("xyz")]},
        "quaternion_xyzw": [float(v) for v in R.as_quat()],
        "matrix": [[float(v) for v in row] for row in T],
    }


def save_base_pose(model: KinematicModel, path: str | os.PathLike[str], *, parent: str = "world") -> None:
    """Write ``model.T_world_base`` as a base-pose file (YAML, atomically); :func:`load_base_pose` reads it."""
    doc = base_pose_document(model.T_world_base, parent=parent)
    head = (
        f"# aimmcal base pose: T_{parent}_base_link, the pose of the arm's URDF root in the {parent} frame.\n"
        "# xyz in mm; rpy = the robot file's rx, ry, rz (intrinsic XYZ, R = Rx·Ry·Rz, degrees);\n"
        "# urdf_origin = the same pose as a URDF <origin> (metres; rpy fixed-axis, R = Rz·Ry·Rx, radians).\n"
    )
    atomic_write_text(path, head + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=120))


def load_base_pose(path: str | os.PathLike[str]) -> Array:
    """``T_parent_base`` ``(4, 4)`` (mm) from a base-pose file (its ``matrix``, checked against ``xyz``/``rpy``)."""
    name = str(path)
    try:
        doc = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise DataError(f"cannot read the base-pose file ({type(exc).__name__})", source=name) from None
    if not isinstance(doc, dict) or doc.get("format") != BASE_POSE_FORMAT:
        raise DataError(f"not a base-pose file (expected format: {BASE_POSE_FORMAT})", source=name)
    try:
        T = check_transform(np.array(doc["matrix"], dtype=float), f"{name}: matrix")
        T2 = from_xyz_euler(np.array(doc["xyz"], dtype=float), np.array(doc["rpy"], dtype=float), "XYZ", degrees=True)
    except (KeyError, TypeError, ValueError) as exc:
        raise DataError(f"malformed base pose ({exc})", source=name) from None
    if np.abs(T - T2).max() > 1e-6:
        raise DataError("matrix and xyz/rpy disagree", source=name)
    return T


def urdf_chain_pose(urdf_text: str, q: ArrayLike, *, tip: str = "tcp", root: str = "base_link") -> Array:
    """Pose of ``tip`` in ``root`` (mm) for joint values ``q`` ``(..., n)`` from URDF text.

    An independent evaluator (XML origins, axis-angle joint motion), used to verify exports.
    """
    doc = ET.fromstring(urdf_text)
    joints = {j.find("child").get("link"): j for j in doc.findall("joint")}
    chain = []
    link = tip
    while link in joints:
        chain.append(joints[link])
        link = joints[link].find("parent").get("link")
    if link != root:
        raise DataError(f"link {tip!r} is not connected to {root!r}", source="urdf")
    chain.reverse()
    q = np.asarray(q, dtype=float)
    T = np.broadcast_to(np.eye(4), q.shape[:-1] + (4, 4)).copy()
    k = 0
    for j in chain:
        o = j.find("origin")
        xyz = np.array([float(v) for v in o.get("xyz").split()]) * 1000.0
        rpy = [float(v) for v in o.get("rpy").split()]
        T = T @ homogeneous(Rotation.from_euler("xyz", rpy).as_matrix(), xyz)
        if j.get("type") in ("revolute", "continuous", "prismatic"):
            axis = np.array([float(v) for v in j.find("axis").get("xyz").split()])
            if j.get("type") == "prismatic":
                M = np.broadcast_to(np.eye(4), q.shape[:-1] + (4, 4)).copy()
                M[..., :3, 3] = q[..., k, None] * axis
            else:
                R = Rotation.from_rotvec((q[..., k, None] * axis).reshape(-1, 3)).as_matrix().reshape(q.shape[:-1] + (3, 3))
                M = homogeneous(R, np.zeros(q.shape[:-1] + (3,)))
            T = T @ M
            k += 1
    return T
