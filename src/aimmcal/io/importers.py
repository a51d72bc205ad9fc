"""Converters from third-party robot descriptions and measurement files to aimmcal objects.

Every converter validates its input and raises :class:`aimmcal.errors.DataError` with a
one-line message naming the file and row (or the table row / joint) on malformed input.
Results are in the library's units: millimetres and radians.

Robot descriptions
------------------
* :func:`model_from_dh_table` — a DH, modified-DH (Craig) or Hayati table as given.
* :func:`model_from_joint_axes` — the joint axes at the zero configuration (a point and a
  direction per axis, e.g. the twists of a product-of-exponentials model) and the flange
  pose: converted **exactly** to a Hayati, DH or MDH chain (see below).
* :func:`model_from_joint_origins` — a URDF-style chain (fixed origin ``xyz``/``rpy`` per
  joint, then a rotation about the joint's local ``z``), via :func:`model_from_joint_axes`.
* :func:`convert_convention` — the same robot in another convention, exactly
  (:func:`joint_axes` gives a model's axes at ``q = 0``).
* :func:`read_dh_csv`, :func:`ur_dh_rows`, :func:`read_ur_joint_origins`,
  :func:`check_joint_origins` — readers and checks for the formats of the shared datasets.

Exact conversion from joint axes
--------------------------------
The forward kinematics of a serial chain of revolute joints depends only on the joint axes
(lines with a positive sense) at ``q = 0`` and on the flange pose at ``q = 0``
(product-of-exponentials formula), so two chains that agree on these agree for every ``q``.
:func:`model_from_joint_axes` builds frames ``F_0 … F_n`` with ``z_{i}`` on axis ``i + 1``:

* ``F_0`` (the base): origin at the foot of the world origin on axis 1, ``x_0`` the world
  ``x`` axis made perpendicular to axis 1 (world ``y`` if axis 1 is along ``x``);
* for a pair of axes ``i, i+1`` that are not nearly parallel (``|sin∠| ≥ parallel_tol``):
  the common normal (standard DH: ``θ, d`` along axis ``i``, then ``a, α``); the sign of
  ``x_i`` is chosen to keep ``|θ_i|`` small, so ``a`` may be negative (as in UR's tables);
* for a nearly parallel pair and ``convention="hayati"``: ``d = 0``, ``x_i`` towards the point
  where axis ``i+1`` crosses the plane normal to axis ``i`` through the current origin, and
  ``α, β`` turn ``z`` onto axis ``i+1`` (Hayati & Mirmirani; no far-away common normal);
* the flange's ``z`` line is treated as axis ``n + 1``; what remains between ``F_n`` and the
  flange (a rotation about and a shift along the flange ``z``, zero for a DH flange) is moved
  into the tool, so the TCP is reproduced exactly; the model's ``flange`` frame then differs
  from the source's by that remainder.

With ``convention="dh"`` nearly parallel pairs get the standard (possibly very long) common
normal; exactly parallel pairs (``|sin∠| < 1e-12``) get ``d = 0``. ``convention="mdh"``
regroups the DH chain: ``Rx(α_{i-1})·Tx(a_{i-1})`` moves into joint ``i``, the first one into
the base and the last one into the tool.

Measurement files
-----------------
* :func:`read_rokae_joint_targets`, :func:`read_rokae_tracker_poses`,
  :func:`rokae_measurements` — a Rokae controller export (``LOCAL VAR jointtarget``) and the
  laser-tracker software's table (``MotionN`` + nominal and measured ``X Y Z Rx Ry Rz``).
* :func:`read_joint_position_tables` — a joint table and a position table with headers.
* :func:`read_smr_point_measurements` — joint angles with an SMR index per row and the
  measured SMR positions (QKM HL6 / FARO data).
* :func:`frame_from_three_points` — a user frame from three points (origin, ``+y``, ``−x``).
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from aimmcal.errors import DataError
from aimmcal.identification.data import Measurements
from aimmcal.io.text import MAX_CSV_BYTES, csv_lines, read_text
from aimmcal.kinematics.fk import chain_transform
from aimmcal.kinematics.model import JointSpec, KinematicModel
from aimmcal.transforms import Array, check_points, check_transform, homogeneous, invert

#: Keys of one row of a DH-type table (any of the three conventions).
DH_KEYS = ("theta", "d", "a", "alpha")

#: Default ``|sin∠|`` below which two consecutive axes count as nearly parallel (the same
#: threshold the identifiability analysis uses for Hayati's β).
PARALLEL_TOL = 0.1

#: Joint names of Universal Robots' URDF calibration files, base to flange.
UR_JOINTS = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")

_DEFAULT_LIMITS = (-2.0 * math.pi, 2.0 * math.pi)


# ---------------------------------------------------------------------------------- helpers
def _read_lines(path: str | os.PathLike[str]) -> tuple[str, list[str]]:
    p = Path(path)
    return str(p), csv_lines(read_text(p, max_bytes=MAX_CSV_BYTES), str(p))


def _float(cell: str, where: str, what: str) -> float:
    try:
        v = float(cell)
    except ValueError:
        raise DataError(f"{what}: not a number: {cell.strip()!r}", source=where) from None
    if not math.isfinite(v):
        raise DataError(f"{what}: not finite: {cell.strip()!r}", source=where)
    return v


def _limits(joint_limits: ArrayLike | None, n: int, source: str) -> list[tuple[float, float]]:
    if joint_limits is None:
        return [_DEFAULT_LIMITS] * n
    lim = np.asarray(joint_limits, dtype=float)
    if lim.shape != (n, 2):
        raise DataError(f"joint_limits must be ({n}, 2) (rad), got {lim.shape}", source=source)
    return [(float(a), float(b)) for a, b in lim]


# ---------------------------------------------------------------------------------- DH tables
def model_from_dh_table(
    rows: Sequence[Mapping[str, float]],
    *,
    convention: str,
    name: str = "robot",
    degrees: bool = False,
    length_scale: float = 1.0,
    joint_limits: ArrayLike | None = None,
    base: Sequence[float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    tool: Sequence[float] = (0.0, 0.0, 0.0),
    source: str = "DH table",
) -> KinematicModel:
    """A revolute-joint model from a DH-type table, in the table's own convention.

    Parameters
    ----------
    rows : sequence of mappings
        One per joint, with keys ``theta`` (joint zero offset), ``d``, ``a``, ``alpha`` and,
        for ``convention="hayati"``, optionally ``beta``. Lengths in the table's unit,
        angles in degrees if ``degrees`` else radians.
    convention : {"dh", "mdh", "hayati"}
        ``dh``: ``Rz(θ+q)·Tz(d)·Tx(a)·Rx(α)``; ``mdh`` (Craig): ``Rx(α)·Tx(a)·Rz(θ+q)·Tz(d)``;
        ``hayati``: ``Rz(θ+q)·Tz(d)·Rx(α)·Tx(a)·Ry(β)``.
    length_scale : float
        Millimetres per table length unit (1000 for metres).
    joint_limits : (n, 2) array_like, optional
        Lower/upper limit per joint (rad); default ±2π.
    base, tool
        As in :meth:`KinematicModel.from_joints` (mm, rad).

    Raises
    ------
    DataError
        A row that is not a mapping, misses a key, has an unknown key or a non-finite value
        (``source: row k``), or an unknown convention.

    Examples
    --------
    >>> m = model_from_dh_table([{"theta": 0, "d": 0.1273, "a": 0, "alpha": 90}], convention="dh",
    ...                         degrees=True, length_scale=1000.0)
    >>> round(m["joint1.d"], 6), round(m["joint1.alpha"], 6)
    (127.3, 1.570796)
    """
    if convention not in ("dh", "mdh", "hayati"):
        raise DataError(f"unknown convention {convention!r} (expected dh, mdh or hayati)", source=source)
    if not rows:
        raise DataError("the table has no rows", source=source)
    if not (math.isfinite(length_scale) and length_scale > 0):
        raise DataError(f"length_scale must be a positive number, got {length_scale}", source=source)
    allowed = set(DH_KEYS) | ({"beta"} if convention == "hayati" else set())
    ang = math.pi / 180.0 if degrees else 1.0
    limits = _limits(joint_limits, len(rows), source)
    joints = []
    for k, row in enumerate(rows):
        where = f"{source}: row {k + 1}"
        if not isinstance(row, Mapping):
            raise DataError(f"expected a mapping with keys {DH_KEYS}, got {type(row).__name__}", source=where)
        missing = [key for key in DH_KEYS if key not in row]
        unknown = sorted(set(row) - allowed)
        if missing or unknown:
            raise DataError(f"missing {missing} / unknown {unknown} keys (expected {sorted(allowed)})", source=where)
        values = {}
        for key in allowed & set(row):
            v = _float(str(row[key]), where, key)
            values[key] = v * (length_scale if key in ("d", "a") else ang)
        joints.append(JointSpec(convention, "revolute", values, limits[k]))
    return KinematicModel.from_joints(name, joints, base=base, tool=tool)


def read_dh_csv(path: str | os.PathLike[str]) -> list[dict[str, float]]:
    """Rows of a DH-type table stored as CSV, in the file's units.

    The header names the columns ``alpha``, ``a``, ``d`` and ``theta`` (or ``theta_offset``)
    in any order; a first column with an empty header (row labels such as ``Joint_1``) is
    ignored. Pass the result to :func:`model_from_dh_table` with the file's convention and
    units (the shared Rokae files: MDH, degrees and millimetres).

    Raises
    ------
    DataError
        Missing file, header without the four columns, a row with the wrong number of cells
        or a non-numeric cell (``path:line``).
    """
    name, lines = _read_lines(path)
    body = [(i + 1, line) for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")]
    if not body:
        raise DataError("no header line (expected alpha, a, d, theta)", source=name)
    header_line, header_text = body[0]
    header = [h.strip().lower() for h in next(csv.reader([header_text]))]
    header = ["theta" if h == "theta_offset" else h for h in header]
    labelled = header[0] == ""
    cols = {h: i for i, h in enumerate(header) if h}
    if sorted(cols) != sorted(DH_KEYS):
        raise DataError(f"header must name alpha, a, d, theta(_offset), got {header}", source=f"{name}:{header_line}")
    rows = []
    for line_no, text in body[1:]:
        cells = next(csv.reader([text]))
        where = f"{name}:{line_no}"
        if len(cells) != len(header):
            raise DataError(f"{len(cells)} cells, header has {len(header)}", source=where)
        rows.append({key: _float(cells[cols[key]], where, key) for key in DH_KEYS})
        if labelled and not cells[0].strip():
            raise DataError("empty row label", source=where)
    if not rows:
        raise DataError("no data rows", source=name)
    return rows


def ur_dh_rows(
    a: Sequence[float],
    d: Sequence[float],
    alpha: Sequence[float],
    theta: Sequence[float] | None = None,
    *,
    delta: Mapping[str, Sequence[float]] | None = None,
    source: str = "UR DH",
) -> list[dict[str, float]]:
    """Rows (mm, rad) of a Universal Robots standard-DH table, optionally with factory deltas.

    UR's controller (``calibration.conf``, ``urcontrol.conf``) and its ROS drivers use
    standard DH in metres and radians; a factory calibration adds ``delta_a``, ``delta_d``,
    ``delta_theta`` and ``delta_alpha`` to the nominal values. On the nearly parallel axes
    2–4 the deltas of ``d`` can be hundreds of metres (the common normal's foot runs far
    away); they cancel in the kinematics, which stays exact in double precision. Use with
    ``model_from_dh_table(rows, convention="dh")`` and convert with
    :func:`convert_convention` to get a Hayati model with small parameters.

    Parameters
    ----------
    a, d, alpha, theta : sequences of 6 floats
        Nominal values (m, rad); ``theta`` defaults to zeros.
    delta : mapping, optional
        ``delta_a``, ``delta_d``, ``delta_theta``, ``delta_alpha`` (m, rad); missing keys are zeros.
    """
    nominal = {"a": a, "d": d, "alpha": alpha, "theta": [0.0] * len(a) if theta is None else theta}
    n = len(a)
    out: list[dict[str, float]] = [{} for _ in range(n)]
    for key, values in nominal.items():
        extra = None if delta is None else delta.get(f"delta_{key}")
        for name_, seq in ((key, values), (f"delta_{key}", extra)):
            if seq is not None and len(seq) != n:
                raise DataError(f"{name_} has {len(seq)} values, expected {n}", source=source)
        for j in range(n):
            v = _float(str(values[j]), f"{source}: joint{j + 1}", key)
            if extra is not None:
                v += _float(str(extra[j]), f"{source}: joint{j + 1}", f"delta_{key}")
            out[j][key] = v * 1000.0 if key in ("a", "d") else v
    if delta is not None:
        unknown = sorted(set(delta) - {f"delta_{k}" for k in DH_KEYS})
        if unknown:
            raise DataError(f"unknown delta keys {unknown}", source=source)
    return out


# ---------------------------------------------------------------------------------- axes → model
def _unit(v: Array) -> Array:
    return v / np.linalg.norm(v)


def _signed_angle(u: Array, v: Array, axis: Array) -> float:
    """Angle (rad) turning unit ``u`` onto unit ``v`` about unit ``axis`` (both ⟂ axis)."""
    return math.atan2(float(np.cross(u, v) @ axis), float(u @ v))


@dataclass(frozen=True)
class _Step:
    theta: float
    d: float
    a: float
    alpha: float
    beta: float
    frame: Array  # (4, 4) world pose of the new frame (z on the next axis)


def _link_step(
    F: Array, P: Array, w: Array, *, hayati: bool, parallel_tol: float, target: Array | None, x_hint: Array | None
) -> _Step:
    """Parameters taking frame ``F`` (z on axis i) to a frame with z on the line ``(P, w)``.

    ``target``: preferred origin on the new line (the flange origin for the last step);
    ``x_hint``: preferred new x axis when the lines coincide.
    """
    origin, x, z = F[:3, 3], F[:3, 0], F[:3, 2]
    s = np.linalg.norm(np.cross(z, w))
    parallel = s < (parallel_tol if hayati else 1e-12)
    beta = 0.0
    if parallel:
        # plane normal to z through O (or through the target for the last step), pierced by the new line
        base_point = origin if target is None else origin + ((target - origin) @ z) * z
        t = float((base_point - P) @ z / (w @ z))
        B = P + t * w
        d = float((base_point - origin) @ z)
        A = origin + d * z
        r = B - A
        r = r - (r @ z) * z
        if np.linalg.norm(r) > 1e-9:
            xn = _unit(r)
            if xn @ x < -1e-12:
                xn = -xn
        else:  # coincident lines: keep the hinted x (the flange's, for the last step)
            hint = x if x_hint is None else x_hint
            h = hint - (hint @ z) * z
            xn = _unit(h) if np.linalg.norm(h) > 1e-9 else x
        a = float(r @ xn)
        theta = _signed_angle(x, xn, z)
        yn = np.cross(z, xn)
        wl = np.array([w @ xn, w @ yn, w @ z])  # new z in (xn, yn, z)
        if hayati:
            beta = math.atan2(wl[0], math.hypot(wl[1], wl[2]))
            alpha = math.atan2(-wl[1], wl[2])
        else:
            alpha = math.atan2(-wl[1], wl[2])  # exactly parallel: w = ±z, wl[0] = 0
        R = np.column_stack([xn, yn, z]) @ Rotation.from_euler("XY", [alpha, beta]).as_matrix()
        return _Step(theta, d, a, alpha, beta, homogeneous(R, B))
    # common normal between (O, z) and (P, w)
    n = np.cross(z, w) / s
    dP = P - origin
    # A = O + tA z, B = P + tB w with (B - A) ⟂ z and w
    M = np.array([[1.0, -(z @ w)], [z @ w, -1.0]])
    tA, tB = np.linalg.solve(M, [dP @ z, dP @ w])
    A, B = origin + tA * z, P + tB * w
    r = B - A
    # x along the normal n = z × w / s, signed as r: r ∥ n exactly, but the direction of a short r
    # (nearly intersecting axes, e.g. a UR's wrist) carries the rounding of its far-apart feet
    xn = -n if r @ n < 0 else n
    if xn @ x < -1e-12:
        xn = -xn
    theta = _signed_angle(x, xn, z)
    a = float(r @ xn)
    alpha = _signed_angle(z, w, xn)
    R = np.column_stack([xn, np.cross(w, xn), w])
    return _Step(theta, float(tA), a, alpha, 0.0, homogeneous(R, B))


def model_from_joint_axes(
    points: ArrayLike,
    directions: ArrayLike,
    *,
    T_world_flange: ArrayLike | None = None,
    tool: ArrayLike | None = None,
    convention: str = "hayati",
    name: str = "robot",
    joint_limits: ArrayLike | None = None,
    parallel_tol: float = PARALLEL_TOL,
    source: str = "joint axes",
) -> KinematicModel:
    """Exact model of a revolute arm from its joint axes at the zero configuration.

    Parameters
    ----------
    points : (n, 3) array_like
        A point on each joint axis at ``q = 0``, world frame (mm) — e.g. the ``q`` of
        product-of-exponentials twists.
    directions : (n, 3) array_like
        Each axis direction (world frame); a positive joint value turns right-handed about it.
        Normalised here.
    T_world_flange : (4, 4) array_like, optional
        Flange pose at ``q = 0`` (world, mm). Default: origin at the last axis' point, ``z``
        along the last axis, ``x`` as close to the base ``x`` as possible.
    tool : (3,) or (4, 4) array_like, optional
        Tool point (mm) or tool pose ``T_flange_tcp`` in the *source* flange frame; default
        the point ``(0, 0, 0)``. A (4, 4) tool gives a model with a 6-DoF tool.
    convention : {"hayati", "dh", "mdh"}
        See the module docs. ``"mdh"`` and ``"dh"`` use no ``β``.
    joint_limits : (n, 2) array_like, optional
        rad; default ±2π.
    parallel_tol : float
        ``|sin∠|`` below which consecutive axes get Hayati's parameters (``"hayati"`` only).

    Returns
    -------
    KinematicModel
        ``tcp_position(model, q)`` equals the source's TCP for every ``q`` (to rounding).

    Raises
    ------
    DataError
        Shapes that do not match, non-finite values, a zero direction, or a tool that is
        neither a point nor a rigid transform.

    Examples
    --------
    A planar 2R arm, axes along ``z`` at ``x = 0`` and ``x = 300`` mm, the tool 200 mm beyond
    the second axis (the default flange sits on the last axis' point):

    >>> m = model_from_joint_axes([[0, 0, 0], [300, 0, 0]], [[0, 0, 1], [0, 0, 1]], tool=[200.0, 0, 0])
    >>> from aimmcal.kinematics import tcp_position
    >>> np.round(tcp_position(m, [np.pi / 2, 0.0]), 9) + 0.0
    array([  0., 500.,   0.])
    """
    if convention not in ("hayati", "dh", "mdh"):
        raise DataError(f"unknown convention {convention!r} (expected hayati, dh or mdh)", source=source)
    P = check_points(points, f"{source}: points")
    W = check_points(directions, f"{source}: directions")
    if P.ndim != 2 or P.shape != W.shape or P.shape[0] < 1:
        raise DataError(f"points and directions must both be (n, 3), got {P.shape} and {W.shape}", source=source)
    norms = np.linalg.norm(W, axis=1)
    if (norms < 1e-12).any():
        raise DataError("zero axis direction", source=f"{source}: joint{int(np.argmax(norms < 1e-12)) + 1}")
    W = W / norms[:, None]
    n = P.shape[0]
    limits = _limits(joint_limits, n, source)
    if tool is None:
        tool_arr = np.zeros(3)
    else:
        tool_arr = np.asarray(tool, dtype=float)
        if tool_arr.shape == (4, 4):
            check_transform(tool_arr, f"{source}: tool")
        elif tool_arr.shape != (3,) or not np.isfinite(tool_arr).all():
            raise DataError(f"tool must be a point (3,) or a pose (4, 4), got {tool_arr.shape}", source=source)
    # frame F_0 on axis 1
    z0 = W[0]
    O0 = P[0] - (P[0] @ z0) * z0
    ex = np.array([1.0, 0.0, 0.0]) if abs(z0[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x0 = _unit(ex - (ex @ z0) * z0)
    F = homogeneous(np.column_stack([x0, np.cross(z0, x0), z0]), O0)
    T_base = F
    if T_world_flange is None:
        T_flange = homogeneous(_gram_schmidt_zx(W[-1], x0), P[-1])
    else:
        T_flange = check_transform(T_world_flange, f"{source}: T_world_flange")
    hayati = convention == "hayati"
    steps: list[_Step] = []
    for i in range(n):
        last = i == n - 1
        Pn, wn = (T_flange[:3, 3], T_flange[:3, 2]) if last else (P[i + 1], W[i + 1])
        step = _link_step(
            F,
            Pn,
            wn,
            hayati=hayati,
            parallel_tol=parallel_tol,
            target=T_flange[:3, 3] if last else None,
            x_hint=T_flange[:3, 0] if last else None,
        )
        steps.append(step)
        F = step.frame
    remainder = invert(F) @ T_flange  # F_n → source flange: Rz(γ)·Tz(δ) up to rounding
    if convention == "mdh":
        # regroup: Rx(α_{i-1}) Tx(a_{i-1}) moves into joint i; the last pair goes into the tool
        joints = []
        prev_alpha, prev_a = 0.0, 0.0
        for k, st in enumerate(steps):
            joints.append(JointSpec("mdh", "revolute", {"alpha": prev_alpha, "a": prev_a, "theta": st.theta, "d": st.d}, limits[k]))
            prev_alpha, prev_a = st.alpha, st.a
        tail = np.eye(4)
        tail[0, 3] = prev_a
        tail = tail @ homogeneous(Rotation.from_euler("x", prev_alpha).as_matrix(), np.zeros(3))
        remainder = tail @ remainder
    else:
        key = "hayati" if hayati else "dh"
        joints = []
        for k, st in enumerate(steps):
            vals = {"theta": st.theta, "d": st.d, "a": st.a, "alpha": st.alpha}
            if hayati:
                vals["beta"] = st.beta
            joints.append(JointSpec(key, "revolute", vals, limits[k]))
    six = tool_arr.shape == (4, 4)
    model = KinematicModel.from_joints(name, joints, tool=(0.0,) * (6 if six else 3))
    model = model.with_base(T_base)
    if six:
        return model.with_tool(remainder @ tool_arr)
    return model.with_tool(remainder[:3, :3] @ tool_arr + remainder[:3, 3])


def _gram_schmidt_zx(z: Array, x_hint: Array) -> Array:
    """Rotation with third column ``z`` and first column ``x_hint`` made perpendicular to it."""
    h = x_hint - (x_hint @ z) * z
    if np.linalg.norm(h) < 1e-9:
        h = np.array([0.0, 1.0, 0.0]) - z[1] * z
    x = _unit(h)
    return np.column_stack([x, np.cross(z, x), z])


def model_from_joint_origins(
    origins: ArrayLike,
    *,
    tool: ArrayLike | None = None,
    convention: str = "hayati",
    name: str = "robot",
    joint_limits: ArrayLike | None = None,
    parallel_tol: float = PARALLEL_TOL,
    source: str = "joint origins",
) -> KinematicModel:
    """Exact model of a URDF-style chain: ``T_base_flange(q) = Π_i O_i · Rz(q_i)``.

    Parameters
    ----------
    origins : (n, 4, 4) array_like
        Fixed transform of each joint from its parent frame (mm), e.g. from
        :func:`read_ur_joint_origins`. The child frame of the last joint is the flange.
    tool : (3,) or (4, 4) array_like, optional
        Tool point or pose in that flange frame (see :func:`model_from_joint_axes`).

    The world frame of the model is the chain's base frame.
    """
    origin_tf = check_transform(origins, source)
    if origin_tf.ndim != 3:
        raise DataError(f"expected (n, 4, 4) joint origins, got {origin_tf.shape}", source=source)
    frames = []
    T = np.eye(4)
    for k in range(origin_tf.shape[0]):
        T = T @ origin_tf[k]
        frames.append(T)
    F = np.array(frames)
    return model_from_joint_axes(
        F[:, :3, 3],
        F[:, :3, 2],
        T_world_flange=F[-1],
        tool=tool,
        convention=convention,
        name=name,
        joint_limits=joint_limits,
        parallel_tol=parallel_tol,
        source=source,
    )


def joint_axes(model: KinematicModel) -> tuple[Array, Array]:
    """Points ``(n, 3)`` (mm) and directions ``(n, 3)`` of the joint axes at ``q = 0``, world frame."""
    if "prismatic" in model.joint_types:
        raise DataError("only revolute joints are supported", source=model.name)
    points = np.zeros((model.n_joints, 3))
    dirs = np.zeros((model.n_joints, 3))
    T = np.eye(4)
    for e in model.elements:
        if e.joint is not None:
            points[e.joint] = T[:3, 3]
            dirs[e.joint] = T[:3, e.axis]
        v = model.parameters[e.parameter]
        E = np.eye(4)
        if e.is_rotation:
            E[:3, :3] = Rotation.from_euler("xyz"[e.axis], v).as_matrix()
        else:
            E[e.axis, 3] = v
        T = T @ E
    return points, dirs


def convert_convention(
    model: KinematicModel, convention: str, *, parallel_tol: float = PARALLEL_TOL, name: str | None = None
) -> KinematicModel:
    """The same robot (same world frame, same TCP for every ``q``) in another convention.

    Uses :func:`joint_axes` and :func:`model_from_joint_axes`; the flange frame is kept when
    the target convention can express it, otherwise the remainder moves into the tool (a
    3-DoF tool point stays a point). ``convert_convention(dh_model, "hayati")`` turns UR's
    hundreds-of-metres ``d`` on axes 2–4 into small ``d`` and ``β``.
    """
    points, dirs = joint_axes(model)
    T_wf = chain_transform(model, "world", "flange", np.zeros(model.n_joints))
    T_ft = model.T_flange_tcp
    tool = T_ft if model.n_tool_elements == 6 else T_ft[:3, 3]
    return model_from_joint_axes(
        points,
        dirs,
        T_world_flange=T_wf,
        tool=tool,
        convention=convention,
        name=model.name if name is None else name,
        joint_limits=model.joint_limits,
        parallel_tol=parallel_tol,
        source=model.name,
    )


# ---------------------------------------------------------------------------------- UR URDF form
def _urdf_origin(entry: Any, where: str) -> Array:
    if not isinstance(entry, Mapping):
        raise DataError("expected a mapping with x, y, z, roll, pitch, yaw", source=where)
    keys = ("x", "y", "z", "roll", "pitch", "yaw")
    missing = [k for k in keys if k not in entry]
    if missing:
        raise DataError(f"missing key(s) {missing}", source=where)
    v = [_float(str(entry[k]), where, k) for k in keys]
    R = Rotation.from_euler("xyz", v[3:]).as_matrix()  # URDF rpy: R = Rz(yaw)·Ry(pitch)·Rx(roll)
    return homogeneous(R, np.array(v[:3]) * 1000.0)


def read_ur_joint_origins(path: str | os.PathLike[str]) -> Array:
    """Joint origins ``(6, 4, 4)`` (mm) of a UR ``default_kinematics.yaml`` / calibration file.

    The file (ur_description / ur_calibration) has a mapping ``kinematics`` with entries
    ``shoulder … wrist_3`` of ``x, y, z`` (m) and URDF ``roll, pitch, yaw`` (rad,
    ``R = Rz(yaw)·Ry(pitch)·Rx(roll)``). Joint ``i`` rotates about the local ``z`` after its
    origin; the last child frame is UR's ``tool0`` / ``tool0_controller`` (the DH flange).

    Raises
    ------
    DataError
        Missing file, invalid YAML, a missing joint or key (``path: kinematics.<joint>``).
    """
    from aimmcal.io.yaml_io import parse_yaml

    name, lines = _read_lines(path)
    data = parse_yaml("\n".join(lines), name)
    kin = data.get("kinematics") if isinstance(data, Mapping) else None
    if not isinstance(kin, Mapping):
        raise DataError("no 'kinematics' mapping", source=name)
    return np.array([_urdf_origin(kin.get(j), f"{name}: kinematics.{j}") for j in UR_JOINTS])


def check_joint_origins(
    origins: ArrayLike,
    nominal: ArrayLike,
    *,
    max_angle_deg: float = 5.0,
    max_offset_mm: float = 50.0,
    source: str = "joint origins",
    names: Sequence[str] = UR_JOINTS,
) -> None:
    """Refuse calibrated joint origins that are not small corrections of the nominal ones.

    A factory calibration changes each joint origin by a fraction of a degree and well under
    a millimetre (apart from the length shuffled between the nearly parallel joints). A
    rotation off by about 180° (a "π flip", e.g. of a forearm yaw) is a broken file, not a
    calibration, even if the chain stays self-consistent.

    Raises
    ------
    DataError
        Naming the first joint whose origin rotation differs from nominal by more than
        ``max_angle_deg`` or whose translation by more than ``max_offset_mm``.
    """
    A = check_transform(origins, source)
    B = check_transform(nominal, f"{source} (nominal)")
    if A.shape != B.shape or A.ndim != 3:
        raise DataError(f"expected matching (n, 4, 4) arrays, got {A.shape} and {B.shape}", source=source)
    ang = np.degrees(Rotation.from_matrix(np.einsum("nji,njk->nik", B[:, :3, :3], A[:, :3, :3])).magnitude())
    off = np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1)
    for k in range(A.shape[0]):
        label = names[k] if k < len(names) else f"joint{k + 1}"
        if ang[k] > max_angle_deg:
            flip = " (a π flip)" if ang[k] > 170.0 else ""
            raise DataError(
                f"origin rotation differs from nominal by {ang[k]:.1f} deg{flip}; expected < {max_angle_deg:g} deg",
                source=f"{source}: {label}",
            )
        if off[k] > max_offset_mm:
            raise DataError(
                f"origin translation differs from nominal by {off[k]:.1f} mm; expected < {max_offset_mm:g} mm",
                source=f"{source}: {label}",
            )


# ---------------------------------------------------------------------------------- Rokae files
_ROKAE_TARGET = re.compile(r"^\s*LOCAL\s+VAR\s+jointtarget\s+(\w+)\s*=\s*j:\{([^}]*)\}")


def read_rokae_joint_targets(path: str | os.PathLike[str], *, n_joints: int = 6) -> tuple[list[str], Array]:
    """Names and joint values ``(N, n_joints)`` (rad) of a Rokae ``LOCAL VAR jointtarget`` export.

    Each line is ``LOCAL VAR jointtarget j1 = j:{q1,…,q6,ext} {EJ …}`` with angles in
    degrees (tabs and spaces between cells are allowed); the cells after ``n_joints`` are
    external axes and ignored.

    Raises
    ------
    DataError
        A line in another format, too few or non-numeric cells, duplicate names (``path:line``).
    """
    name, lines = _read_lines(path)
    names: list[str] = []
    q: list[list[float]] = []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        where = f"{name}:{i + 1}"
        m = _ROKAE_TARGET.match(line)
        if m is None:
            raise DataError("expected 'LOCAL VAR jointtarget NAME = j:{q1,...}'", source=where)
        cells = [c.strip() for c in m.group(2).split(",")]
        if len(cells) < n_joints:
            raise DataError(f"{len(cells)} joint values, expected at least {n_joints}", source=where)
        if m.group(1) in names:
            raise DataError(f"duplicate joint target {m.group(1)!r}", source=where)
        names.append(m.group(1))
        q.append([_float(c, where, f"q{j + 1}") for j, c in enumerate(cells[:n_joints])])
    if not q:
        raise DataError("no joint targets", source=name)
    return names, np.radians(np.array(q))


@dataclass(frozen=True, eq=False)
class TrackerPoses:
    """A laser-tracker pose table (see :func:`read_rokae_tracker_poses`).

    Attributes
    ----------
    labels : tuple of str
        ``Motion1`` … per row.
    p_nominal, p_measured : (N, 3) arrays
        Positions (mm, tracker frame) of the software's "nominal" and the measured pose.
    R_nominal, R_measured : (N, 3, 3) arrays
        Orientations, ``R = Rz(Rz)·Ry(Ry)·Rx(Rx)`` (scipy ``from_euler("xyz", [Rx, Ry, Rz])``).
    position_error, angle_error : (N,) arrays
        The software's own error columns (mm, deg).
    rows : (N,) int array
        Line numbers in the file.
    """

    labels: tuple[str, ...]
    p_nominal: Array
    R_nominal: Array
    p_measured: Array
    R_measured: Array
    position_error: Array
    angle_error: Array
    rows: Array


def read_rokae_tracker_poses(path: str | os.PathLike[str]) -> TrackerPoses:
    """Read a tracker table ``MotionN  X Y Z Rx Ry Rz (nominal)  X Y Z Rx Ry Rz (measured)  pos_err ang_err``.

    Whitespace separated; positions in mm (tracker frame), angles in degrees. The Euler
    convention ``R = Rz·Ry·Rx`` is the one that makes the orientations consistent with the
    arm's kinematics (checked on the shared data: ~0.5° spread with the nominal arm, against
    18°–36° for the other orders); the file does not state it.

    Raises
    ------
    DataError
        A row without 15 cells, a non-numeric cell, or a label not of the form ``MotionN``.
    """
    name, lines = _read_lines(path)
    labels, vals, rows = [], [], []
    for i, line in enumerate(lines):
        cells = line.split()
        if not cells:
            continue
        where = f"{name}:{i + 1}"
        if len(cells) != 15:
            raise DataError(f"{len(cells)} cells, expected 15 (label, 2 × 6 pose values, 2 errors)", source=where)
        if not re.fullmatch(r"Motion\d+", cells[0]):
            raise DataError(f"expected a label MotionN, got {cells[0]!r}", source=where)
        labels.append(cells[0])
        vals.append([_float(c, where, f"column {k + 2}") for k, c in enumerate(cells[1:])])
        rows.append(i + 1)
    if not vals:
        raise DataError("no data rows", source=name)
    v = np.array(vals)

    def rot(e: Array) -> Array:
        return Rotation.from_euler("xyz", e, degrees=True).as_matrix()

    return TrackerPoses(tuple(labels), v[:, 0:3], rot(v[:, 3:6]), v[:, 6:9], rot(v[:, 9:12]), v[:, 12], v[:, 13], np.array(rows))


def rokae_measurements(
    joint_path: str | os.PathLike[str], tracker_path: str | os.PathLike[str], *, orientation: bool = False
) -> Measurements:
    """Measurements from a Rokae joint-target export and the matching tracker table.

    Row ``k`` of the tracker table (``Motion{k}``) belongs to joint target ``j{k}``; the
    measured positions are in the tracker frame (so the world of the result is the tracker
    and ``T_world_base`` is unknown). ``orientation=True`` also attaches the measured
    orientations (see :func:`read_rokae_tracker_poses` for their convention).

    Raises
    ------
    DataError
        Different row counts, or labels that do not pair ``j{k}`` with ``Motion{k}``.
    """
    names, q = read_rokae_joint_targets(joint_path)
    poses = read_rokae_tracker_poses(tracker_path)
    if len(names) != len(poses.labels):
        raise DataError(f"{len(names)} joint targets but {len(poses.labels)} tracker rows", source=str(tracker_path))
    for k, (jn, lab) in enumerate(zip(names, poses.labels, strict=True)):
        if jn[1:] != lab[len("Motion") :]:
            raise DataError(f"row {lab} is paired with joint target {jn}", source=f"{tracker_path}:{poses.rows[k]}")
    return Measurements(
        q=q, p_world=poses.p_measured, R_world=poses.R_measured if orientation else None, rows=poses.rows, source=str(tracker_path)
    )


def read_joint_position_tables(
    joint_path: str | os.PathLike[str],
    position_path: str | os.PathLike[str],
    *,
    n_joints: int = 6,
    degrees: bool = True,
) -> Measurements:
    """Measurements from a joint table and a position table, both comma separated with a header.

    The joint table has ``n_joints`` columns (degrees if ``degrees``); the position table
    starts with ``x, y, z`` (mm; further columns, e.g. orientations, are ignored). Row ``k``
    of one belongs to row ``k`` of the other.

    Raises
    ------
    DataError
        Different row counts, a short row or a non-numeric cell (``path:line``).
    """
    tables = []
    for path, width in ((joint_path, n_joints), (position_path, 3)):
        name, lines = _read_lines(path)
        body = [(i + 1, t) for i, t in enumerate(lines) if t.strip()]
        if len(body) < 2:
            raise DataError("expected a header and at least one row", source=name)
        vals = []
        for line_no, text in body[1:]:
            cells = next(csv.reader(io.StringIO(text)))
            if len(cells) < width:
                raise DataError(f"{len(cells)} cells, expected at least {width}", source=f"{name}:{line_no}")
            vals.append([_float(c, f"{name}:{line_no}", f"column {k + 1}") for k, c in enumerate(cells[:width])])
        tables.append((name, np.array(vals), np.array([ln for ln, _ in body[1:]])))
    (jn, q, rows), (pn, p, _) = tables
    if len(q) != len(p):
        raise DataError(f"{len(q)} joint rows but {len(p)} position rows", source=pn)
    return Measurements(q=np.radians(q) if degrees else q, p_world=p, rows=rows, source=pn)


# ---------------------------------------------------------------------------------- SMR point files
def read_smr_point_measurements(
    angles_path: str | os.PathLike[str],
    positions_path: str | os.PathLike[str],
    *,
    n_joints: int = 6,
    n_targets: int = 3,
    joint_offset_deg: Sequence[float] | None = None,
) -> tuple[Measurements, Array]:
    """Measurements of one of several SMRs per pose, and the SMR index of each row.

    ``angles_path``: per line ``n_joints`` joint readings (degrees) and the SMR index
    (``1 … n_targets``), separated by tabs, spaces or commas. ``positions_path``: per line
    ``x y z`` (mm, tracker frame), same separators. Model angle = reading +
    ``joint_offset_deg`` (QKM HL6: ``(0, 0, -90, 0, 0, 0)``).

    Returns
    -------
    data : Measurements
        ``q`` (rad), ``p_world`` = the measured SMR positions (tracker frame).
    target : (N,) int array
        0-based SMR index of each row.

    Raises
    ------
    DataError
        Row count mismatch, a short row, a non-numeric cell or an SMR index out of range.
    """
    offset = np.zeros(n_joints) if joint_offset_deg is None else np.asarray(joint_offset_deg, dtype=float)
    if offset.shape != (n_joints,):
        raise DataError(f"joint_offset_deg needs {n_joints} values, got {offset.shape}", source=str(angles_path))
    parsed = []
    for path, width in ((angles_path, n_joints + 1), (positions_path, 3)):
        name, lines = _read_lines(path)
        vals, rows = [], []
        for i, line in enumerate(lines):
            cells = [c for c in re.split(r"[,\s]+", line.strip()) if c]
            if not cells:
                continue
            where = f"{name}:{i + 1}"
            if len(cells) != width:
                raise DataError(f"{len(cells)} cells, expected {width}", source=where)
            vals.append([_float(c, where, f"column {k + 1}") for k, c in enumerate(cells)])
            rows.append(i + 1)
        if not vals:
            raise DataError("no data rows", source=name)
        parsed.append((name, np.array(vals), np.array(rows)))
    (an, a, arows), (pn, p, _) = parsed
    if len(a) != len(p):
        raise DataError(f"{len(a)} joint rows but {len(p)} position rows", source=pn)
    idx = a[:, n_joints]
    bad = (idx != np.round(idx)) | (idx < 1) | (idx > n_targets)
    if bad.any():
        k = int(np.argmax(bad))
        raise DataError(f"SMR index must be an integer 1..{n_targets}, got {idx[k]:g}", source=f"{an}:{arows[k]}")
    q = np.radians(a[:, :n_joints] + offset)
    return Measurements(q=q, p_world=p, rows=arows, source=pn), idx.astype(int) - 1


def frame_from_three_points(origin: ArrayLike, y_point: ArrayLike, minus_x_point: ArrayLike) -> Array:
    """User frame ``T_tracker_user`` (4, 4) from three measured points (mm, tracker frame).

    ``x = (origin − minus_x_point)/‖·‖``; ``y`` = direction to ``y_point`` made perpendicular
    to ``x`` (Gram–Schmidt); ``z = x × y``. This is method 1 of ``getReferenceFrame`` in the
    QKM HL6 scripts, except that the script subtracts ``|y·x| x`` (equal when ``y·x ≥ 0``).

    Raises
    ------
    DataError
        Non-finite or (nearly) collinear points.
    """
    o, py, pmx = (check_points(v, "frame point") for v in (origin, y_point, minus_x_point))
    x = o - pmx
    y = py - o
    if np.linalg.norm(x) < 1e-9 or np.linalg.norm(np.cross(x, y)) < 1e-9 * np.linalg.norm(x) * max(np.linalg.norm(y), 1):
        raise DataError("the three points are (nearly) collinear or coincide", source="frame_from_three_points")
    x = _unit(x)
    y = _unit(y - (y @ x) * x)
    return homogeneous(np.column_stack([x, y, np.cross(x, y)]), o)
