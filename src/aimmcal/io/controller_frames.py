"""Base and tool frames as robot controllers take them: KUKA KRL ``FRAME`` and ABB RAPID ``pose``.

KUKA (KRL, ``$config.dat``)
---------------------------
``FRAME {X x, Y y, Z z, A a, B b, C c}``: position in mm, orientation by three angles in
degrees, ``R = Rz(A) · Ry(B) · Rx(C)`` (rotate about ``Z`` by A, then about the new ``Y`` by
B, then about the newest ``X`` by C: intrinsic Z-Y'-X'', ``Rotation.from_euler("ZYX", [A, B,
C], degrees=True)``). The angles returned are KUKA's ranges: ``A, C ∈ (−180°, 180°]``,
``B ∈ [−90°, 90°]``; at ``B = ±90°`` (gimbal lock) ``C = 0`` and A carries the rotation.

* ``BASE_DATA[i]`` is the base (workpiece) frame in the robot's WORLD frame. With
  ``$ROBROOT = $WORLD`` (KUKA's default, and a mobile platform's root) that is the workshop or
  part frame in the robot's root frame: ``T_base_world`` of an aimmcal model, whose world is
  the frame the measurements were taken in. Each workstation gets its own index.
* ``TOOL_DATA[i]`` is the TCP in the flange frame, ``T_flange_tcp``. A position-only tool
  (3 parameters) has the flange's orientation: ``A = B = C = 0``.

ABB (RAPID)
-----------
``pose = [[x, y, z], [q1, q2, q3, q4]]``: position in mm and a unit quaternion with the scalar
first (``q1 = cos(θ/2)``; scipy's ``as_quat`` puts it last). ABB requires it normalised; the
sign is chosen with ``q1 ≥ 0``.

* ``tooldata`` ``[robhold, tframe, tload]``: ``tframe`` is ``T_flange_tcp`` (``tool0`` is the
  flange); ``tload`` the tool's mass (kg), centre of gravity (mm, in the flange frame) and
  inertia — the model's payload when it has one, else ABB's ``load0``-like placeholder to be
  replaced by the tool's real load (``LoadIdentify``).
* ``wobjdata`` ``[robhold, ufprog, ufmec, uframe, oframe]``: ``uframe`` is the user frame in
  ABB's world frame; with the robot's base frame equal to world (ABB's default) it is
  ``T_base_world``; ``oframe`` is left identity.

"The robot's base/root frame" is the model's ``base`` frame; if the controller's root frame is
elsewhere (a KUKA's ``$ROBROOT`` offset, an ABB's base frame), the frames are relative to the
model's base, not to the controller's.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.transforms import Array, check_transform, invert

#: Decimals written for positions (mm) and angles (deg) in KRL (at least 6).
KRL_DECIMALS = 6
#: Decimals of RAPID positions (mm) and quaternion components.
RAPID_POS_DECIMALS = 6
RAPID_QUAT_DECIMALS = 9
#: Largest |‖q‖ − 1| accepted in a RAPID quaternion read back (RAPID's own tolerance is looser).
QUAT_NORM_TOL = 1e-5
#: ``cos B`` below which a KUKA frame counts as gimbal-locked (B = ±90°, C set to 0).
GIMBAL_TOL = 1e-12


# --------------------------------------------------------------------------------- KUKA A, B, C
def abc_from_matrix(R: ArrayLike) -> Array:
    """KUKA ``A, B, C`` (deg) of rotation matrices ``(..., 3, 3)`` → ``(..., 3)``.

    ``R = Rz(A)·Ry(B)·Rx(C)``; ``B ∈ [−90°, 90°]``; at the gimbal lock (``cos B < 1e-12``)
    ``C = 0``.
    """
    R = np.asarray(R, dtype=float)
    cb = np.hypot(R[..., 0, 0], R[..., 1, 0])
    b = np.arctan2(-R[..., 2, 0], cb)
    lock = cb < GIMBAL_TOL
    a = np.where(lock, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), np.arctan2(R[..., 1, 0], R[..., 0, 0]))
    c = np.where(lock, 0.0, np.arctan2(R[..., 2, 1], R[..., 2, 2]))
    out = np.degrees(np.stack([a, b, c], axis=-1))
    out[..., [0, 2]] = np.where(out[..., [0, 2]] <= -180.0, out[..., [0, 2]] + 360.0, out[..., [0, 2]])
    return out + 0.0  # no -0.0 in the files


def matrix_from_abc(abc_deg: ArrayLike) -> Array:
    """Rotation matrices ``Rz(A)·Ry(B)·Rx(C)`` ``(..., 3, 3)`` of KUKA angles ``(..., 3)`` (deg)."""
    a, b, c = np.moveaxis(np.radians(np.asarray(abc_deg, dtype=float)), -1, 0)
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    return np.stack(
        [
            np.stack([ca * cb, ca * sb * sc - sa * cc, ca * sb * cc + sa * sc], axis=-1),
            np.stack([sa * cb, sa * sb * sc + ca * cc, sa * sb * cc - ca * sc], axis=-1),
            np.stack([-sb, cb * sc, cb * cc], axis=-1),
        ],
        axis=-2,
    )


def krl_frame(T: ArrayLike) -> Array:
    """``X, Y, Z, A, B, C`` (mm, deg) ``(..., 6)`` of rigid transforms ``(..., 4, 4)``."""
    T = check_transform(T, "frame")
    return np.concatenate([T[..., :3, 3], abc_from_matrix(T[..., :3, :3])], axis=-1)


def transform_from_krl(xyzabc: ArrayLike) -> Array:
    """Rigid transforms ``(..., 4, 4)`` of KUKA frames ``X, Y, Z, A, B, C`` (mm, deg) ``(..., 6)``."""
    v = np.asarray(xyzabc, dtype=float)
    if v.shape[-1:] != (6,) or not np.isfinite(v).all():
        raise DataError(f"expected finite X, Y, Z, A, B, C, got shape {v.shape}", source="KRL frame")
    T = np.zeros(v.shape[:-1] + (4, 4))
    T[..., :3, :3] = matrix_from_abc(v[..., 3:])
    T[..., :3, 3] = v[..., :3]
    T[..., 3, 3] = 1.0
    return T


def krl_frame_text(T: ArrayLike, *, decimals: int = KRL_DECIMALS) -> str:
    """``{X …,Y …,Z …,A …,B …,C …}`` of one transform (KRL ``FRAME`` aggregate)."""
    v = krl_frame(T)
    if v.shape != (6,):
        raise DataError(f"expected one 4x4 transform, got shape {np.shape(T)}", source="KRL frame")
    v = np.where(np.abs(v) < 0.5 * 10.0**-decimals, 0.0, v)  # no "-0.000000"
    return "{" + ",".join(f"{k} {x:.{decimals}f}" for k, x in zip("XYZABC", v, strict=True)) + "}"


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_KRL_FRAME = re.compile(r"\{\s*(.*?)\s*\}", re.S)
_KRL_ITEM = re.compile(rf"^\s*([XYZABC])\s+({_NUM})\s*$", re.I)


def parse_krl_frame(text: str, source: str = "KRL frame") -> Array:
    """The transform of a KRL ``FRAME`` aggregate ``{X 1.5, Y 0, Z 2, A 90, B 0, C 0}``.

    Components may come in any order; all six are required (KRL lets a FRAME omit some, but a
    base or tool frame written by a controller has all of them).

    Raises
    ------
    DataError
        No ``{…}``, a component that is not ``<letter> <number>``, one missing or given twice.
    """
    m = _KRL_FRAME.search(text)
    if m is None:
        raise DataError(f"expected a FRAME {{X …, Y …, Z …, A …, B …, C …}}, got {text.strip()[:60]!r}", source=source)
    values: dict[str, float] = {}
    for item in m.group(1).split(","):
        k = _KRL_ITEM.match(item)
        if k is None:
            raise DataError(f"expected '<X|Y|Z|A|B|C> <number>', got {item.strip()[:40]!r}", source=source)
        key = k.group(1).upper()
        if key in values:
            raise DataError(f"component {key} given twice", source=source)
        values[key] = float(k.group(2))
    missing = [c for c in "XYZABC" if c not in values]
    if missing:
        raise DataError(f"component(s) {', '.join(missing)} missing", source=source)
    return transform_from_krl([values[c] for c in "XYZABC"])


def krl_frames_text(*, bases: Mapping[int, Array], tools: Mapping[int, Array], comment: str = "") -> str:
    """``$config.dat`` lines ``BASE_DATA[i]={…}`` and ``TOOL_DATA[i]={…}`` (comments with ``;``).

    ``bases``: index → ``T_base_world`` (the workshop/part frame in the robot's root frame);
    ``tools``: index → ``T_flange_tcp``. Indices 1…32 (KUKA's ``BASE_DATA[32]``, ``TOOL_DATA[16]``
    by default; larger arrays are a controller option, so up to 128 are accepted).
    """
    lines = [f"; {line}" for line in comment.splitlines()]
    lines.append("; aimmcal: X, Y, Z in mm; A, B, C in degrees, R = Rz(A)*Ry(B)*Rx(C) (docs/controllers.md)")
    for label, frames in (("BASE_DATA", bases), ("TOOL_DATA", tools)):
        for i, T in sorted(frames.items()):
            _check_index(i, label)
            lines.append(f"{label}[{i}]={krl_frame_text(T)}")
    return "\n".join(lines) + "\n"


def _check_index(i: int, label: str) -> None:
    if not (isinstance(i, int | np.integer) and 1 <= int(i) <= 128):
        raise DataError(f"index must be an integer 1..128, got {i!r}", source=label)


_KRL_LINE = re.compile(r"^\s*(BASE_DATA|TOOL_DATA)\[\s*(\d+)\s*\]\s*=\s*(\{.*\})\s*(;.*)?$", re.I)


def parse_krl_frames(text: str, source: str = "KRL") -> dict[str, dict[int, Array]]:
    """``{"BASE_DATA": {i: T}, "TOOL_DATA": {i: T}}`` of the ``…_DATA[i]={…}`` lines of a ``.dat`` text.

    Other lines are ignored; an index given twice is refused (``source:line``).
    """
    out: dict[str, dict[int, Array]] = {"BASE_DATA": {}, "TOOL_DATA": {}}
    for n, line in enumerate(text.splitlines(), 1):
        m = _KRL_LINE.match(line)
        if m is None:
            continue
        label, i = m.group(1).upper(), int(m.group(2))
        if i in out[label]:
            raise DataError(f"{label}[{i}] given twice", source=f"{source}:{n}")
        out[label][i] = parse_krl_frame(m.group(3), f"{source}:{n}: {label}[{i}]")
    return out


# --------------------------------------------------------------------------------- ABB quaternions
def quaternion_from_matrix(R: ArrayLike) -> Array:
    """ABB quaternions ``q1..q4`` (scalar first, ``q1 ≥ 0``) ``(..., 4)`` of rotations ``(..., 3, 3)``.

    Shepperd's method: the largest of ``4 q_k²`` picks the stable formula.
    """
    R = np.asarray(R, dtype=float)
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    cand = np.stack([1 + tr, 1 + 2 * R[..., 0, 0] - tr, 1 + 2 * R[..., 1, 1] - tr, 1 + 2 * R[..., 2, 2] - tr], axis=-1)
    k = np.argmax(cand, axis=-1)
    s = np.sqrt(np.maximum(np.take_along_axis(cand, k[..., None], axis=-1)[..., 0], 0.0))  # = 2|q_k|
    r21, r12 = R[..., 2, 1], R[..., 1, 2]
    r02, r20 = R[..., 0, 2], R[..., 2, 0]
    r10, r01 = R[..., 1, 0], R[..., 0, 1]
    rows = {  # 2 q_k · (q1, q2, q3, q4) for the pivot k
        0: (s * s, r21 - r12, r02 - r20, r10 - r01),
        1: (r21 - r12, s * s, r01 + r10, r02 + r20),
        2: (r02 - r20, r01 + r10, s * s, r12 + r21),
        3: (r10 - r01, r02 + r20, r12 + r21, s * s),
    }
    q = np.zeros(R.shape[:-2] + (4,))
    for pivot, comps in rows.items():
        sel = k == pivot
        q[sel] = np.stack([np.broadcast_to(c, k.shape)[sel] for c in comps], axis=-1)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    q *= np.where(q[..., :1] < 0, -1.0, 1.0)
    return q + 0.0


def matrix_from_quaternion(q: ArrayLike, *, source: str = "quaternion") -> Array:
    """Rotation matrices ``(..., 3, 3)`` of ABB quaternions ``q1..q4`` (scalar first) ``(..., 4)``.

    Raises
    ------
    DataError
        Not finite, or ``|‖q‖ − 1| > QUAT_NORM_TOL`` (RAPID wants normalised orientations).
    """
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (4,) or not np.isfinite(q).all():
        raise DataError(f"expected finite q1..q4, got shape {q.shape}", source=source)
    norm = np.linalg.norm(q, axis=-1)
    if (np.abs(norm - 1.0) > QUAT_NORM_TOL).any():
        raise DataError(
            f"quaternion is not normalised (|q| = {float(norm.flat[np.argmax(np.abs(norm - 1.0))]):.6g})", source=source
        )
    w, x, y, z = np.moveaxis(q / norm[..., None], -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def rapid_pose(T: ArrayLike) -> tuple[Array, Array]:
    """``(trans (..., 3) mm, rot (..., 4) q1..q4)`` of rigid transforms ``(..., 4, 4)``."""
    T = check_transform(T, "frame")
    return T[..., :3, 3].copy(), quaternion_from_matrix(T[..., :3, :3])


def transform_from_rapid(trans: ArrayLike, rot: ArrayLike, *, source: str = "RAPID pose") -> Array:
    """Rigid transforms of RAPID ``pose`` values ``[[x, y, z], [q1, q2, q3, q4]]``."""
    t = np.asarray(trans, dtype=float)
    R = matrix_from_quaternion(rot, source=source)
    if t.shape != R.shape[:-1] or not np.isfinite(t).all():
        raise DataError(f"expected finite [x, y, z] matching the quaternion, got shape {t.shape}", source=source)
    T = np.zeros(t.shape[:-1] + (4, 4))
    T[..., :3, :3], T[..., :3, 3], T[..., 3, 3] = R, t, 1.0
    return T


def rapid_pose_text(T: ArrayLike) -> str:
    """``[[x,y,z],[q1,q2,q3,q4]]`` of one transform."""
    t, q = rapid_pose(T)
    if t.shape != (3,):
        raise DataError(f"expected one 4x4 transform, got shape {np.shape(T)}", source="RAPID pose")
    t = np.where(np.abs(t) < 0.5 * 10.0**-RAPID_POS_DECIMALS, 0.0, t)
    q = np.where(np.abs(q) < 0.5 * 10.0**-RAPID_QUAT_DECIMALS, 0.0, q)
    return (
        "[["
        + ",".join(f"{v:.{RAPID_POS_DECIMALS}f}" for v in t)
        + "],["
        + ",".join(f"{v:.{RAPID_QUAT_DECIMALS}f}" for v in q)
        + "]]"
    )


_POSE = re.compile(
    rf"\[\s*\[\s*({_NUM})\s*,\s*({_NUM})\s*,\s*({_NUM})\s*\]\s*,\s*"
    rf"\[\s*({_NUM})\s*,\s*({_NUM})\s*,\s*({_NUM})\s*,\s*({_NUM})\s*\]\s*\]"
)


def parse_rapid_pose(text: str, source: str = "RAPID pose") -> Array:
    """The transform of a RAPID ``pose`` literal ``[[x,y,z],[q1,q2,q3,q4]]`` (the first in ``text``)."""
    m = _POSE.search(text)
    if m is None:
        raise DataError(f"expected a pose [[x,y,z],[q1,q2,q3,q4]], got {text.strip()[:60]!r}", source=source)
    v = [float(g) for g in m.groups()]
    return transform_from_rapid(v[:3], v[3:], source=source)


@dataclass(frozen=True)
class RapidLoad:
    """RAPID ``loaddata``: mass (kg), centre of gravity (mm, flange frame), axes of moment, inertia (kg·m²)."""

    mass_kg: float = 0.001
    cog_mm: tuple[float, float, float] = (0.0, 0.0, 0.001)
    aom: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    inertia_kgm2: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def text(self) -> str:
        return (
            f"[{self.mass_kg:.6g},[{','.join(f'{v:.6f}' for v in self.cog_mm)}],"
            f"[{','.join(f'{v:.6g}' for v in self.aom)}],{','.join(f'{v:.6g}' for v in self.inertia_kgm2)}]"
        )


def _rapid_name(name: str) -> str:
    if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]{0,31}", name):
        raise DataError(f"not a RAPID identifier (a letter, then letters, digits, _; at most 32): {name!r}", source="RAPID name")
    return name


def rapid_tooldata_text(name: str, T_flange_tcp: ArrayLike, load: RapidLoad | None = None) -> str:
    """``PERS tooldata name := [TRUE,[[…],[…]],load];`` (robot-held tool)."""
    return f"PERS tooldata {_rapid_name(name)} := [TRUE,{rapid_pose_text(T_flange_tcp)},{(load or RapidLoad()).text()}];"


def rapid_wobjdata_text(name: str, T_world_uframe: ArrayLike) -> str:
    """``PERS wobjdata name := [FALSE,TRUE,"",uframe,[[0,0,0],[1,0,0,0]]];`` (fixed user frame)."""
    return f'PERS wobjdata {_rapid_name(name)} := [FALSE,TRUE,"",{rapid_pose_text(T_world_uframe)},[[0,0,0],[1,0,0,0]]];'


def rapid_frames_text(
    *, wobjs: Mapping[str, Array], tools: Mapping[str, Array], loads: Mapping[str, RapidLoad] | None = None, comment: str = ""
) -> str:
    """A RAPID module body: ``wobjdata`` (``T_base_world``) and ``tooldata`` (``T_flange_tcp``) declarations."""
    lines = [f"! {line}" for line in comment.splitlines()]
    lines.append("! aimmcal: positions in mm, orientations as quaternions [q1,q2,q3,q4], q1 = cos(angle/2) (docs/controllers.md)")
    for name, T in wobjs.items():
        lines.append(rapid_wobjdata_text(name, T))
    for name, T in tools.items():
        load = (loads or {}).get(name)
        if load is None:
            lines.append(f"! {name}: tload is a placeholder: enter the tool's mass and centre of gravity (LoadIdentify)")
        lines.append(rapid_tooldata_text(name, T, load))
    return "\n".join(lines) + "\n"


_RAPID_DECL = re.compile(r"^\s*(?:PERS|CONST|VAR|TASK\s+PERS)\s+(tooldata|wobjdata)\s+([A-Za-z][A-Za-z0-9_]*)\s*:=\s*(.*)$", re.I)


def parse_rapid_frames(text: str, source: str = "RAPID") -> dict[str, dict[str, Array]]:
    """``{"tooldata": {name: T_flange_tcp}, "wobjdata": {name: T_world_uframe}}`` of a RAPID text.

    Reads the first pose of a ``tooldata`` (``tframe``) and of a ``wobjdata`` (``uframe``,
    after the robhold/ufprog/ufmec fields); the object frame of a ``wobjdata`` must be
    identity (else it would have to be composed: refused, naming the line).
    """
    out: dict[str, dict[str, Array]] = {"tooldata": {}, "wobjdata": {}}
    for n, line in enumerate(text.splitlines(), 1):
        m = _RAPID_DECL.match(line.split("!", 1)[0])
        if m is None:
            continue
        kind, name, rest = m.group(1).lower(), m.group(2), m.group(3)
        where = f"{source}:{n}: {name}"
        if name in out[kind]:
            raise DataError(f"{kind} {name} given twice", source=f"{source}:{n}")
        poses = list(_POSE.finditer(rest))
        if not poses:
            raise DataError(f"expected a pose [[x,y,z],[q1,q2,q3,q4]] in the {kind}", source=where)
        out[kind][name] = parse_rapid_pose(poses[0].group(0), where)
        if kind == "wobjdata":
            if len(poses) < 2:
                raise DataError("expected uframe and oframe poses", source=where)
            oframe = parse_rapid_pose(poses[1].group(0), where)
            if np.abs(oframe - np.eye(4)).max() > 1e-9:
                raise DataError("the object frame (oframe) is not identity; give uframe·oframe as the uframe", source=where)
    return out


# --------------------------------------------------------------------------------- from a model
def base_and_tool(model) -> tuple[Array, Array]:
    """``(T_base_world, T_flange_tcp)`` of a model: the controller's base (workpiece) and tool frames.

    A model with several targets (``tools:``) has no single tool: use
    :func:`target_tools` for them.
    """
    return invert(model.T_world_base), np.asarray(model.T_flange_tcp, dtype=float)


def target_tools(model) -> dict[str, Array]:
    """``T_flange_tcp`` per target id of a model with targets (position only: flange orientation)."""
    out = {}
    for t in model.targets:
        T = np.eye(4)
        T[:3, 3] = [model[f"tool[{t}].{a}"] for a in "xyz"]
        out[t] = T
    return out


__all__ = [
    "RapidLoad",
    "abc_from_matrix",
    "base_and_tool",
    "krl_frame",
    "krl_frame_text",
    "krl_frames_text",
    "matrix_from_abc",
    "matrix_from_quaternion",
    "parse_krl_frame",
    "parse_krl_frames",
    "parse_rapid_frames",
    "parse_rapid_pose",
    "quaternion_from_matrix",
    "rapid_frames_text",
    "rapid_pose",
    "rapid_pose_text",
    "rapid_tooldata_text",
    "rapid_wobjdata_text",
    "target_tools",
    "transform_from_krl",
    "transform_from_rapid",
]
