"""Robot models from DH-type tables and from joint axes, and exact conversion between conventions.

Results are in the library's units: millimetres and radians; bad input raises
:class:`aimmcal.errors.DataError` with a one-line message naming the table row or joint.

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
* :func:`ur_dh_rows` — the rows of a Universal Robots DH table with factory deltas.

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
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from aimmcal.errors import DataError
from aimmcal.kinematics.fk import chain_transform
from aimmcal.kinematics.model import JointSpec, KinematicModel
from aimmcal.transforms import Array, check_points, check_transform, homogeneous, invert

#: Keys of one row of a DH-type table (any of the three conventions).
DH_KEYS = ("theta", "d", "a", "alpha")

#: Default ``|sin∠|`` below which two consecutive axes count as nearly parallel (the same
#: threshold the identifiability analysis uses for Hayati's β).
PARALLEL_TOL = 0.1

_DEFAULT_LIMITS = (-2.0 * math.pi, 2.0 * math.pi)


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
    P, W = _axes(points, directions, source)
    limits = _limits(joint_limits, P.shape[0], source)
    tool_arr = _tool(tool, source)
    F = _first_frame(P[0], W[0])
    T_base = F
    if T_world_flange is None:
        T_flange = homogeneous(_gram_schmidt_zx(W[-1], F[:3, 0]), P[-1])
    else:
        T_flange = check_transform(T_world_flange, f"{source}: T_world_flange")
    steps = _steps(F, P, W, T_flange, hayati=convention == "hayati", parallel_tol=parallel_tol)
    remainder = invert(steps[-1].frame) @ T_flange  # F_n → source flange: Rz(γ)·Tz(δ) up to rounding
    if convention == "mdh":
        joints, tail = _mdh_joints(steps, limits)
        remainder = tail @ remainder
    else:
        joints = _dh_joints(steps, limits, hayati=convention == "hayati")
    six = tool_arr.shape == (4, 4)
    model = KinematicModel.from_joints(name, joints, tool=(0.0,) * (6 if six else 3))
    model = model.with_base(T_base)
    if six:
        return model.with_tool(remainder @ tool_arr)
    return model.with_tool(remainder[:3, :3] @ tool_arr + remainder[:3, 3])


def _axes(points: ArrayLike, directions: ArrayLike, source: str) -> tuple[Array, Array]:
    """Checked axis points ``(n, 3)`` and unit directions ``(n, 3)``."""
    P = check_points(points, f"{source}: points")
    W = check_points(directions, f"{source}: directions")
    if P.ndim != 2 or P.shape != W.shape or P.shape[0] < 1:
        raise DataError(f"points and directions must both be (n, 3), got {P.shape} and {W.shape}", source=source)
    norms = np.linalg.norm(W, axis=1)
    if (norms < 1e-12).any():
        raise DataError("zero axis direction", source=f"{source}: joint{int(np.argmax(norms < 1e-12)) + 1}")
    return P, W / norms[:, None]


def _tool(tool: ArrayLike | None, source: str) -> Array:
    """The tool as a point ``(3,)`` or a pose ``(4, 4)`` (checked); the origin when None."""
    if tool is None:
        return np.zeros(3)
    tool_arr = np.asarray(tool, dtype=float)
    if tool_arr.shape == (4, 4):
        check_transform(tool_arr, f"{source}: tool")
    elif tool_arr.shape != (3,) or not np.isfinite(tool_arr).all():
        raise DataError(f"tool must be a point (3,) or a pose (4, 4), got {tool_arr.shape}", source=source)
    return tool_arr


def _first_frame(P0: Array, z0: Array) -> Array:
    """``F_0`` on axis 1: origin at the foot of the world origin, ``x`` the world ``x`` (or ``y``) made ⟂ (module docs)."""
    O0 = P0 - (P0 @ z0) * z0
    ex = np.array([1.0, 0.0, 0.0]) if abs(z0[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x0 = _unit(ex - (ex @ z0) * z0)
    return homogeneous(np.column_stack([x0, np.cross(z0, x0), z0]), O0)


def _steps(F: Array, P: Array, W: Array, T_flange: Array, *, hayati: bool, parallel_tol: float) -> list[_Step]:
    """One :func:`_link_step` per joint, the last onto the flange's ``z`` line."""
    n = P.shape[0]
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
    return steps


def _mdh_joints(steps: list[_Step], limits: list[tuple[float, float]]) -> tuple[list[JointSpec], Array]:
    """MDH joints: ``Rx(α_{i-1}) Tx(a_{i-1})`` moves into joint ``i``; the last pair is returned for the tool."""
    joints = []
    prev_alpha, prev_a = 0.0, 0.0
    for k, st in enumerate(steps):
        joints.append(JointSpec("mdh", "revolute", {"alpha": prev_alpha, "a": prev_a, "theta": st.theta, "d": st.d}, limits[k]))
        prev_alpha, prev_a = st.alpha, st.a
    tail = np.eye(4)
    tail[0, 3] = prev_a
    return joints, tail @ homogeneous(Rotation.from_euler("x", prev_alpha).as_matrix(), np.zeros(3))


def _dh_joints(steps: list[_Step], limits: list[tuple[float, float]], *, hayati: bool) -> list[JointSpec]:
    """DH (or Hayati, with β) joints, one per step."""
    key = "hayati" if hayati else "dh"
    joints = []
    for k, st in enumerate(steps):
        vals = {"theta": st.theta, "d": st.d, "a": st.a, "alpha": st.alpha}
        if hayati:
            vals["beta"] = st.beta
        joints.append(JointSpec(key, "revolute", vals, limits[k]))
    return joints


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
