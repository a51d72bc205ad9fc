"""Batched forward kinematics and identification Jacobians.

All functions take joint values ``q`` of shape ``(..., n_joints)`` (rad, or mm for prismatic
joints) and vectorise over the leading axes; the only Python loop is over the ~40 elements
of the chain, never over configurations.

Models with a load (:mod:`aimmcal.kinematics.compliance`) and with transmission harmonics
(:mod:`aimmcal.kinematics.transmission`) are evaluated at the effective joints
``q + c ⊙ τ(q) + Δq(q)``; models with targets take an optional per-configuration ``target`` (ids, ``""``
= the TCP, or the integer codes of :meth:`~aimmcal.kinematics.model.KinematicModel.target_codes`)
selecting which point the ``tcp`` frame is (the frame keeps the TCP's orientation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.kinematics._chain import CHUNK, Step, evaluate, frames, make_plan, varying_frames
from aimmcal.kinematics.model import Element, KinematicModel
from aimmcal.transforms import Array

FRAMES = ("world", "base", "flange", "tcp")

# For a rotation about axis k, the two columns it mixes: col_i' = c·col_i + s·col_j,
# col_j' = -s·col_i + c·col_j (right-multiplication by the elementary rotation).
_ROT_COLUMNS = {0: (1, 2), 1: (2, 0), 2: (0, 1)}


def _frame_position(model: KinematicModel, frame: str) -> int:
    """Number of chain elements before ``frame``."""
    if frame == "world":
        return 0
    if frame == "base":
        return model.n_base_elements
    if frame == "flange":
        return len(model.elements) - model.n_tool_elements
    if frame == "tcp":
        return len(model.elements)
    raise DataError(f"unknown frame {frame!r} (expected one of {FRAMES})", source="frame")


def _element_values(
    model: KinematicModel, element: Element, q: Array, params: Array, points: dict[int, Array] | None = None
) -> Array:
    if points is not None and element.parameter in points:
        return params[points[element.parameter]]
    v = params[element.parameter]
    if element.joint is None:
        return np.full(q.shape[0], v)
    return v + q[:, element.joint]


def _right_multiply(M: Array, element: Element, value: Array) -> None:
    """In place: ``M ← M · E(value)`` for the top 3 rows ``M`` of shape ``(N, 3, 4)``."""
    axis = element.axis
    if element.is_rotation:
        i, j = _ROT_COLUMNS[axis]
        c = np.cos(value)[:, None]
        s = np.sin(value)[:, None]
        ci = M[:, :, i].copy()
        cj = M[:, :, j]
        M[:, :, i] = c * ci + s * cj
        M[:, :, j] = c * cj - s * ci
    else:
        M[:, :, 3] += value[:, None] * M[:, :, axis]


def _prepare(model: KinematicModel, q: ArrayLike | None) -> tuple[Array, tuple[int, ...]]:
    if q is None:
        return np.zeros((1, model.n_joints)), ()
    arr = model.check_joints(q)
    return arr.reshape(-1, model.n_joints), arr.shape[:-1]


def _effective(model: KinematicModel, qf: Array, params: Array) -> tuple[Array, Array | None]:
    """``(q_eff, τ)``: ``q + c ⊙ τ(q)`` and ``τ`` for a model with a load, ``(q, None)`` for a rigid one,
    plus the transmission error ``Δq(q)`` of a model with harmonics (``qf`` is ``(N, n)``)."""
    q_eff, tau = qf, None
    if model.load is not None:
        from aimmcal.kinematics.compliance import gravity_torques

        tau = gravity_torques(model, qf, parameters=params)
        q_eff = qf + model.compliance_vector(params) * tau
    if model.harmonic_terms:
        from aimmcal.kinematics.transmission import transmission_error

        q_eff = q_eff + transmission_error(model, qf, parameters=params)
    return q_eff, tau


def _target_points(model: KinematicModel, target: ArrayLike | None, shape: tuple[int, ...]) -> dict[int, Array] | None:
    """Per-configuration parameter index of each tool-point element ``{parameter: (N,) indices}``, or None."""
    if target is None:
        return None
    codes = model.target_codes(target)
    if codes.shape != shape:
        try:
            codes = np.broadcast_to(codes, shape)
        except ValueError:
            raise DataError(f"target shape {codes.shape} does not match the configurations {shape}", source="target") from None
    full = model.target_point_table()
    table = full[codes.reshape(-1)]  # (N, 3)
    return {int(i): table[:, a] for a, i in enumerate(full[0])}


def _to_homogeneous(M: Array, shape: tuple[int, ...]) -> Array:
    T = np.zeros((M.shape[0], 4, 4))
    T[:, :3, :] = M
    T[:, 3, 3] = 1.0
    return T.reshape(shape + (4, 4))


def chain_transform(
    model: KinematicModel,
    start: str = "world",
    end: str = "tcp",
    q: ArrayLike | None = None,
    *,
    parameters: ArrayLike | None = None,
    target: ArrayLike | None = None,
) -> Array:
    """Transform ``T_start_end`` between two frames of the chain.

    Parameters
    ----------
    model : KinematicModel
    start, end : {"world", "base", "flange", "tcp"}
        ``start`` must come before ``end`` along the chain.
    q : (..., n_joints) array_like, optional
        Joint values; only needed when joints lie between the frames.
    parameters : (p,) array_like, optional
        Parameter vector to use instead of ``model.parameters``.
    target : (...) array_like of str or int, optional
        Which point ``tcp`` is, per configuration (models with targets; see module docs).

    Returns
    -------
    (..., 4, 4) array
    """
    a, b = _frame_position(model, start), _frame_position(model, end)
    if a > b:
        raise DataError(f"frame {start!r} comes after {end!r} in the chain", source="chain_transform")
    if q is None and any(e.joint is not None for e in model.elements[a:b]):
        raise DataError(f"joint values are needed between frames {start!r} and {end!r}", source="q")
    qf, shape = _prepare(model, q)
    params = model.parameters if parameters is None else np.asarray(parameters, dtype=float)
    if q is not None:
        qf, _ = _effective(model, qf, params)
    points = _target_points(model, target, shape)
    plan = make_plan(model.elements, params, _varying(model, points), a, b)
    N = qf.shape[0]
    T = np.empty((N, 4, 4))
    T[:, 3, :3] = 0.0
    T[:, 3, 3] = 1.0
    for sl in _chunks(N):
        X = evaluate(plan, _step_values(model, a, plan, qf, params, points, sl), sl.stop - sl.start)
        T[sl, :3, :] = X.transpose(2, 1, 0)
    return T.reshape(shape + (4, 4))


def _varying(model: KinematicModel, points: dict[int, Array] | None) -> set[int]:
    """Parameters of non-joint elements kept out of the merged constants: a model with targets keeps
    its TCP point separate too, so that ``target=""`` and no target give identical results."""
    if points is None and not model.targets:
        return set()
    return set(points or ()) | {int(i) for i in model.target_point_table()[0]}


def _chunks(n: int) -> list[slice]:
    return [slice(i, min(i + CHUNK, n)) for i in range(0, n, CHUNK)]


def _step_values(
    model: KinematicModel, a: int, plan: tuple[Step, ...], qf: Array, params: Array, points: dict[int, Array] | None, sl: slice
) -> dict[int, Array]:
    """Values ``(n,)`` of each varying element of ``plan`` (chain position relative to ``a``) for rows ``sl``."""
    values = {}
    for step in plan:
        if step.kind == "C":
            continue
        k = step.elements[0]
        e = model.elements[a + k]
        if points is not None and e.parameter in points:
            values[k] = params[points[e.parameter][sl]]
        elif e.joint is None:
            values[k] = np.full(sl.stop - sl.start, params[e.parameter])
        else:
            values[k] = params[e.parameter] + qf[sl, e.joint]
    return values


def forward_kinematics(model: KinematicModel, q: ArrayLike, frame: str = "tcp", *, target: ArrayLike | None = None) -> Array:
    """Pose of ``frame`` in the world, ``T_world_frame``, for each configuration (eq. 9).

    Parameters
    ----------
    model : KinematicModel
    q : (..., n_joints) array_like
        Joint values (rad; mm for prismatic joints).
    frame : {"tcp", "flange", "base"}
    target : (...) array_like of str or int, optional
        Per configuration, the target whose point is the ``tcp`` frame (see module docs).

    Returns
    -------
    (..., 4, 4) array

    Examples
    --------
    >>> from aimmcal.kinematics import kuka_kr500
    >>> T = forward_kinematics(kuka_kr500(), [0, 0, 0, 0, 0, 0])
    >>> T.shape
    (4, 4)
    """
    return chain_transform(model, "world", frame, q, target=target)


def tcp_position(
    model: KinematicModel, q: ArrayLike, *, parameters: ArrayLike | None = None, target: ArrayLike | None = None
) -> Array:
    """TCP (or ``target``'s point) position in the world ``(..., 3)`` (mm)."""
    qf, shape = _prepare(model, q)
    params = model.parameters if parameters is None else np.asarray(parameters, dtype=float)
    qf, _ = _effective(model, qf, params)
    points = _target_points(model, target, shape)
    plan = make_plan(model.elements, params, _varying(model, points))
    N = qf.shape[0]
    p = np.empty((N, 3))
    for sl in _chunks(N):
        X = evaluate(plan, _step_values(model, 0, plan, qf, params, points, sl), sl.stop - sl.start, position_only=True)
        p[sl] = X[3].T
    return p.reshape(shape + (3,))


def _frames_before_elements(
    model: KinematicModel, qf: Array, params: Array, points: dict[int, Array] | None = None
) -> tuple[Array, Array, Array]:
    """World frame before each element: axes ``(N, K, 3)``, origins ``(N, K, 3)``, and the final M."""
    N, K = qf.shape[0], len(model.elements)
    axes = np.empty((N, K, 3))
    origins = np.empty((N, K, 3))
    M = np.zeros((N, 3, 4))
    M[:, 0, 0] = M[:, 1, 1] = M[:, 2, 2] = 1.0
    for k, e in enumerate(model.elements):
        axes[:, k] = M[:, :, e.axis]
        origins[:, k] = M[:, :, 3]
        _right_multiply(M, e, _element_values(model, e, qf, params, points))
    return axes, origins, M


def identification_jacobian(
    model: KinematicModel,
    q: ArrayLike,
    *,
    kind: str = "position",
    parameters: ArrayLike | None = None,
    target: ArrayLike | None = None,
    columns: ArrayLike | None = None,
) -> Array:
    """Analytic Jacobian of the TCP position (or pose) with respect to every parameter.

    Column ``k`` is the derivative with respect to ``model.parameter_names[k]``: for a
    rotation element about world axis ``ω`` through world point ``o``, ``ω × (p − o)``
    (and ``ω`` for the orientation rows); for a translation element along ``u``, ``u``
    (and 0). This is eqs. (11)–(13) of the paper for every parameter at once, in the world
    frame.

    Parameters
    ----------
    model : KinematicModel
    q : (..., n_joints) array_like
    kind : {"position", "pose"}
        ``"position"``: rows are ``dp`` (mm per unit). ``"pose"``: rows ``dp`` then the
        world-frame rotation increment ``dφ`` (rad per unit), so that a small parameter step
        ``δ`` moves the pose by ``R ← expm(skew(dφ·δ)) R``.
    parameters : (p,) array_like, optional
        Evaluate at these values instead of ``model.parameters``.
    target : (...) array_like of str or int, optional
        Per configuration, the target whose point is measured (see module docs).
    columns : (c,) array_like of int, optional
        Only these parameter columns, in this order (``J[..., columns]`` without building the
        whole ``J`` first: the working set stays one chunk of configurations).

    Returns
    -------
    (..., 3, p) or (..., 6, p) array, or (..., 3, c) / (..., 6, c) with ``columns``
    """
    J, _, shape = jacobian_and_position(model, q, kind=kind, parameters=parameters, target=target, columns=columns)
    return J.reshape(shape + J.shape[1:])


@dataclass(frozen=True, eq=False)
class _Columns:
    """Where each element's motion goes in the identification Jacobian of one model (fixed per call).

    ``rk``/``tk``: the rotation / translation elements; ``cols``: each element's parameter column
    (``contiguous`` when element k is column k); ``pointed``: the elements of measured points with
    their per-configuration target columns ``points``; ``complied``: ``(element, Element, column)``
    of every joint compliance ``jointJ.c``; ``harmonic``: ``(element, Element, sin column, cos column,
    term)`` of every transmission term (its factors in ``basis`` ``(N, terms, 2)``).
    """

    kind: str
    K: int
    rk: Array
    tk: Array
    cols: Array
    contiguous: bool
    points: dict | None
    pointed: list
    complied: list
    harmonic: list = ()
    basis: Array | None = None

    @classmethod
    def of(cls, model: KinematicModel, kind: str, points: dict | None, tau: Array | None, qf: Array | None = None) -> _Columns:
        K = len(model.elements)
        rot = np.array([e.is_rotation for e in model.elements])
        cols = np.array([e.parameter for e in model.elements])
        pointed = [(k, e.parameter) for k, e in enumerate(model.elements) if points is not None and e.parameter in points]
        complied = []
        if tau is not None:
            for k, e in enumerate(model.elements):
                name = f"joint{e.joint + 1}.c" if e.joint is not None else None
                if name is not None and name in model._index:
                    complied.append((k, e, model._index[name]))
        contiguous = bool(np.array_equal(cols, np.arange(K)))
        harmonic, basis = [], None
        if model.harmonic_terms and qf is not None:
            from aimmcal.kinematics.transmission import harmonic_basis

            basis = harmonic_basis(model, qf)
            driven = {e.joint: (k, e) for k, e in enumerate(model.elements) if e.joint is not None}
            harmonic = [(*driven[j], i_s, i_c, t) for t, (j, _, i_s, i_c) in enumerate(model.harmonic_terms)]
        return cls(kind, K, np.flatnonzero(rot), np.flatnonzero(~rot), cols, contiguous, points, pointed, complied, harmonic, basis)

    def point_motion(self, X3: Array, origins: Array, axes: Array, n: int) -> Array:
        """``dp`` ``(K, 3, n)``: ``ω × (p − o)`` for rotations, ``ω`` for translations."""
        rk = self.rk
        d = X3[None, :, :] - origins[rk]
        w = axes[rk]
        dp = np.empty((self.K, 3, n))
        dp[rk, 0] = w[:, 1] * d[:, 2] - w[:, 2] * d[:, 1]
        dp[rk, 1] = w[:, 2] * d[:, 0] - w[:, 0] * d[:, 2]
        dp[rk, 2] = w[:, 0] * d[:, 1] - w[:, 1] * d[:, 0]
        dp[self.tk] = axes[self.tk]
        return dp

    def fill(self, Jc: Array, dp: Array, axes: Array, tau: Array | None, sl: slice) -> None:
        """The columns of one chunk ``Jc`` ``(n, rows, p)`` (zero on entry) from the elements' motion."""
        n, K, cols, rk = Jc.shape[0], self.K, self.cols, self.rk
        if self.contiguous:
            Jc[:, :3, :K] = dp.transpose(2, 1, 0)
        else:
            Jc[:, :3, cols] = dp.transpose(2, 1, 0)
        if self.kind == "pose":
            Jc[:, 3:, cols[rk]] = axes[rk].transpose(2, 1, 0)
        if self.pointed:
            rows = np.arange(n)
            for k, i in self.pointed:
                Jc[:, :3, i] = 0.0
                Jc[rows, :3, self.points[i][sl]] = dp[k].T
        for k, e, c in self.complied:
            t = tau[sl, e.joint, None]
            Jc[:, :3, c] = dp[k].T * t
            if self.kind == "pose":
                Jc[:, 3:, c] = (axes[k].T if e.is_rotation else 0.0) * t
        for k, e, i_s, i_c, t in self.harmonic:
            for col, b in ((i_s, self.basis[sl, t, 0, None]), (i_c, self.basis[sl, t, 1, None])):
                Jc[:, :3, col] = dp[k].T * b
                if self.kind == "pose":
                    Jc[:, 3:, col] = (axes[k].T if e.is_rotation else 0.0) * b


def jacobian_and_position(
    model: KinematicModel,
    q: ArrayLike,
    *,
    kind: str = "position",
    parameters: ArrayLike | None = None,
    target: ArrayLike | None = None,
    columns: ArrayLike | None = None,
) -> tuple[Array, Array, tuple[int, ...]]:
    """:func:`identification_jacobian` ``(N, rows, c)`` and :func:`tcp_position` ``(N, 3)`` from one pass
    over the chain, flat over the configurations, and the leading shape of ``q``."""
    if kind not in ("position", "pose"):
        raise DataError(f"kind must be 'position' or 'pose', got {kind!r}", source="identification_jacobian")
    qf, shape = _prepare(model, q)
    params = model.parameters if parameters is None else np.asarray(parameters, dtype=float)
    qf_commanded = qf
    qf, tau = _effective(model, qf, params)
    points = _target_points(model, target, shape)
    plan = make_plan(model.elements, params, _varying(model, points))
    layout = _Columns.of(model, kind, points, tau, qf_commanded)
    n_rows = 3 if kind == "position" else 6
    N = qf.shape[0]
    sel = None if columns is None else np.asarray(columns, dtype=int).reshape(-1)
    J = np.zeros((N, n_rows, model.n_parameters if sel is None else sel.size))
    whole = np.zeros((min(N, CHUNK), n_rows, model.n_parameters)) if sel is not None else None
    position = np.empty((N, 3))
    payload = None
    if tau is not None and model.payload_com(params) is not None:
        from aimmcal.kinematics.compliance import payload_torque_gradient

        payload = model.compliance_vector(params)[None, :, None] * payload_torque_gradient(model, qf_commanded)
    for sl in _chunks(N):
        n = sl.stop - sl.start
        axes, origins, X = frames(plan, _step_values(model, 0, plan, qf, params, points, sl), n, layout.K)
        position[sl] = X[3].T
        dp = layout.point_motion(X[3], origins, axes, n)
        if sel is None:
            Jc = J[sl]
        else:
            Jc = whole[:n]
            Jc[:] = 0.0
        layout.fill(Jc, dp, axes, tau, sl)
        if payload is not None:
            _payload_columns(model, Jc, payload[sl], dp, axes, kind)
        if sel is not None:
            J[sl] = Jc[:, :, sel]
    return J, position, shape


def _payload_columns(model: KinematicModel, Jc: Array, D: Array, dp: Array, axes: Array, kind: str) -> None:
    """Fill the ``payload.x/y/z`` columns of one chunk ``Jc`` ``(n, rows, p)`` in place:
    ``Σ_j (∂p/∂q_j)(q_eff) c_j ∂τ_j/∂c_k`` with ``D = c ⊙ ∂τ/∂c`` ``(n, n_joints, 3)`` and the chunk's
    ``dp``, ``axes`` ``(K, 3, n)``."""
    from aimmcal.kinematics.model import PAYLOAD_PARAMETERS

    n = Jc.shape[0]
    Jq = np.zeros((n, Jc.shape[1], model.n_joints))  # rows of J per joint variable at q_eff
    for k, e in enumerate(model.elements):
        if e.joint is not None:
            Jq[:, :3, e.joint] += dp[k].T
            if kind == "pose" and e.is_rotation:
                Jq[:, 3:, e.joint] += axes[k].T
    Jc[:, :, model.index(list(PAYLOAD_PARAMETERS))] = Jq @ D


def _effective_with_derivative(model: KinematicModel, qf: Array, params: Array) -> tuple[Array, Array | None]:
    """``q_eff`` ``(N, n)`` and ``∂q_eff/∂q`` (``I + diag(c) ∂τ/∂q + diag(∂Δq/∂q)``; None for a rigid model
    without harmonics) at the flat commanded joints ``qf``."""
    n = model.n_joints
    q_eff, chain = qf, None
    if model.load is not None:
        from aimmcal.kinematics.compliance import gravity_torques_and_jacobian

        # τ and ∂τ/∂q from one evaluation of the moment arms (both at the commanded q)
        tau, dtau = gravity_torques_and_jacobian(model, qf, params)
        c = model.compliance_vector(params)
        q_eff = qf + c * tau
        chain = np.eye(n) + c[:, None] * dtau
    if model.harmonic_terms:
        from aimmcal.kinematics.transmission import transmission_error, transmission_slope

        slope = transmission_slope(model, qf, parameters=params)
        q_eff = q_eff + transmission_error(model, qf, parameters=params)
        chain = (np.eye(n) if chain is None else chain) + slope[:, :, None] * np.eye(n)
    return q_eff, chain


def joint_jacobian(model: KinematicModel, q: ArrayLike) -> tuple[Array, Array]:
    """Geometric Jacobian of the TCP with respect to the joint variables.

    With a load, the pose is that at ``q_eff = q + c ⊙ τ(q)`` and ``J`` is the rigid Jacobian at
    ``q_eff`` times ``I + diag(c) ∂τ/∂q`` (the derivative with respect to the commanded ``q``); with
    transmission harmonics ``q_eff`` adds ``Δq(q)`` and the factor ``diag(∂Δq/∂q)``.

    Returns
    -------
    T_world_tcp : (..., 4, 4) array
    J : (..., 6, n_joints) array
        Rows: TCP linear velocity (mm per rad or per mm) then angular velocity (world frame).
    """
    qf, shape = _prepare(model, q)
    params = model.parameters
    qf, chain = _effective_with_derivative(model, qf, params)
    plan = make_plan(model.elements, params, _varying(model, None))
    N = qf.shape[0]
    T = np.empty((N, 4, 4))
    T[:, 3, :3] = 0.0
    T[:, 3, 3] = 1.0
    J = np.zeros((N, 6, model.n_joints))
    # the joint elements among the plan's varying steps: (step slot, joint), rotations and translations
    varying = [model.elements[step.elements[0]] for step in plan if step.kind != "C"]
    rot = [(i, e.joint) for i, e in enumerate(varying) if e.joint is not None and e.is_rotation]
    tra = [(i, e.joint) for i, e in enumerate(varying) if e.joint is not None and not e.is_rotation]
    # every joint variable drives exactly one element (KinematicModel.from_joints), so the columns of all
    # joints are filled at once
    rs, rj = [i for i, _ in rot], [j for _, j in rot]
    ts, tj = [i for i, _ in tra], [j for _, j in tra]
    for sl in _chunks(N):
        axes, origins, X = varying_frames(plan, _step_values(model, 0, plan, qf, params, None, sl), sl.stop - sl.start)
        T[sl, :3, :] = X.transpose(2, 1, 0)
        Jc = J[sl]
        if rs:
            w = axes[rs]
            d = X[3] - origins[rs]
            Jc[:, 0, rj] += (w[:, 1] * d[:, 2] - w[:, 2] * d[:, 1]).T
            Jc[:, 1, rj] += (w[:, 2] * d[:, 0] - w[:, 0] * d[:, 2]).T
            Jc[:, 2, rj] += (w[:, 0] * d[:, 1] - w[:, 1] * d[:, 0]).T
            Jc[:, 3:, rj] += w.transpose(2, 1, 0)
        if ts:
            Jc[:, :3, tj] += axes[ts].transpose(2, 1, 0)
    if chain is not None:
        J = J @ chain
    return T.reshape(shape + (4, 4)), J.reshape(shape + (6, model.n_joints))
