"""Joint compliance under gravity: ``q_eff = q + c ⊙ τ(q)``.

A joint of finite stiffness deflects in proportion to the moment about its axis. With the
gravity moment ``τ_j(q)`` (N·m) of everything the joint carries, the arm's pose is the rigid
chain evaluated at the *effective* joint values

``q_eff,j = q_j + c_j · τ_j(q)``            (``c_j`` in rad/(N·m), parameter ``jointJ.c``)

``τ(q)`` is a **fixed function of the commanded q**: it is computed from the load model's
frozen *reference geometry* (the nominal arm with its base and tool, captured when the load is
attached) and its masses, never from the parameters being fitted. FK is therefore exactly the
rigid chain at ``q_eff`` and the identification Jacobian column of ``c_j`` is exactly
``∂p/∂q_j(q_eff) · τ_j(q)``.

The moment about joint ``j`` (unit axis ``z_j`` through ``o_j``, world frame, from the reference
geometry at q) of the bodies distal to it, gravity ``g = 9.80665 m/s²`` along ``ĝ`` (default
``−z`` of the world)::

    τ_j = z_j · Σ_b  ((r_b − o_j) / 1000) × (m_b g ĝ)        (r in mm, τ in N·m)

Bodies: the **payload** (mass at a centre of mass in the flange frame) and, when given, the
**link masses** (link ``k`` = the frame after joint ``k``'s elements, i.e. where joint ``k+1``
starts; the last link's frame is the flange; link ``k`` is distal to joints ``1 … k``). A load
model with no mass at all (the default ``LoadModel()``) is the **unit load**: 1 kg at the TCP
point ``tool.x, tool.y, tool.z`` of the reference geometry. ``c`` then keeps its unit
(rad/(N·m)) but is an *effective* compliance that absorbs the actual (unknown) load.

Only revolute joints have a compliance parameter. The deflection itself is not fed back into ``τ`` (``τ`` is
evaluated at the commanded ``q``, a second-order effect of relative size ``c·∂τ/∂q`` ~ 1e-3 for
a stiff arm). :func:`aimmcal.kinematics.joint_jacobian` is exact: ``J_rigid(q_eff) · (I + diag(c)
∂τ/∂q)`` with the analytic :func:`gravity_torque_jacobian`.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.kinematics._chain import element_program, run_program
from aimmcal.transforms import Array

if TYPE_CHECKING:
    from aimmcal.kinematics.model import Element, KinematicModel

#: Standard gravity (m/s²).
GRAVITY = 9.80665

#: Mass of the unit load used when a load model has no mass at all (kg).
UNIT_LOAD_KG = 1.0


def _vector(v: ArrayLike, shape: tuple[int, ...], what: str) -> Array:
    arr = np.array(v, dtype=float)
    if arr.shape != shape or not np.isfinite(arr).all():
        raise DataError(f"expected finite values of shape {shape}, got {arr.shape}", source=f"load: {what}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class LoadModel:
    """Masses that load the joints, and the frozen geometry their moments are computed from.

    Attributes
    ----------
    payload_kg : float
        Mass at the flange (tool + workpiece), kg.
    payload_com_mm : (3,) array
        Its centre of mass in the flange frame (mm).
    link_masses_kg : (n_joints,) array or None
        Mass of each link (kg); None = not modelled.
    link_com_mm : (n_joints, 3) array or None
        Centre of mass of each link in its link frame (mm); zeros when masses are given alone.
    gravity_world : (3,) array
        Direction of gravity in the world frame (unit vector; default ``(0, 0, -1)``).
    reference : (K_flange + 3,) array or None
        The reference geometry: the value of every chain element from the world to the flange,
        then the TCP point ``x, y, z`` (filled in by the model when the load is attached; users
        leave it None).
    """

    payload_kg: float = 0.0
    payload_com_mm: Array = (0.0, 0.0, 0.0)  # type: ignore[assignment]
    link_masses_kg: Array | None = None
    link_com_mm: Array | None = None
    gravity_world: Array = (0.0, 0.0, -1.0)  # type: ignore[assignment]
    reference: Array | None = None

    def __post_init__(self) -> None:
        m = float(self.payload_kg)
        if not np.isfinite(m) or m < 0:
            raise DataError(f"payload mass must be finite and >= 0 kg, got {self.payload_kg}", source="load: payload_kg")
        object.__setattr__(self, "payload_kg", m)
        object.__setattr__(self, "payload_com_mm", _vector(self.payload_com_mm, (3,), "payload_com_mm"))
        g = _vector(self.gravity_world, (3,), "gravity_world")
        if np.linalg.norm(g) < 1e-12:
            raise DataError("gravity direction must be non-zero", source="load: gravity_world")
        object.__setattr__(self, "gravity_world", _vector(g / np.linalg.norm(g), (3,), "gravity_world"))
        if self.link_masses_kg is not None:
            lm = np.array(self.link_masses_kg, dtype=float)
            if lm.ndim != 1 or not np.isfinite(lm).all() or (lm < 0).any():
                raise DataError("link masses must be finite numbers >= 0 kg, one per joint", source="load: link_masses_kg")
            object.__setattr__(self, "link_masses_kg", _vector(lm, lm.shape, "link_masses_kg"))
            com = np.zeros((lm.size, 3)) if self.link_com_mm is None else self.link_com_mm
            object.__setattr__(self, "link_com_mm", _vector(com, (lm.size, 3), "link_com_mm"))
        elif self.link_com_mm is not None:
            raise DataError("link centres of mass given without link masses", source="load: link_com_mm")
        if self.reference is not None:
            ref = np.array(self.reference, dtype=float)
            object.__setattr__(self, "reference", _vector(ref, ref.shape, "reference"))

    @property
    def is_unit_load(self) -> bool:
        """No mass given: the moments are those of 1 kg at the reference TCP point."""
        return self.payload_kg == 0.0 and (self.link_masses_kg is None or not self.link_masses_kg.any())

    def with_reference_from(self, parameters: ArrayLike, elements: tuple[Element, ...], n_tool_elements: int) -> LoadModel:
        """This load with the reference geometry taken from ``parameters`` (if it has none yet)."""
        if self.reference is not None:
            return self
        p = np.asarray(parameters, dtype=float)
        k = len(elements) - n_tool_elements
        return dataclasses.replace(self, reference=p[[e.parameter for e in elements[: k + 3]]])

    def check_for(self, model: KinematicModel) -> None:
        """Raise DataError if the load does not fit ``model`` (link count, reference length)."""
        if self.link_masses_kg is not None and self.link_masses_kg.size != model.n_joints:
            raise DataError(f"{self.link_masses_kg.size} link masses for {model.n_joints} joints", source=f"{model.name}: load")
        if self.reference is None or self.reference.shape != (len(model.elements) - model.n_tool_elements + 3,):
            raise DataError("load model has no reference geometry for this chain", source=f"{model.name}: load")


def joint_element_ranges(model: KinematicModel) -> list[tuple[int, int]]:
    """``[start, stop)`` element indices of each joint's elements."""
    from aimmcal.kinematics.model import JOINT_CONVENTIONS

    ranges, k = [], model.n_base_elements
    for conv in model.conventions:
        n = len(JOINT_CONVENTIONS[conv])
        ranges.append((k, k + n))
        k += n
    return ranges


def _moment_arms(model: KinematicModel, qf: Array, parameters: Array | None = None, *, flange: bool = False) -> tuple:
    """Joint axes ``z`` ``(N, n, 3)``, distal first moments about each axis point ``u = S − m o`` (kg·mm),
    distal masses ``m`` ``(n,)`` and ``ĝ g / 1000`` ``(3,)``, from the reference geometry at ``qf``
    (and, with ``flange``, the flange rotation ``(N, 3, 3)`` of the reference geometry last).

    The payload's centre of mass is the model's ``payload.x/y/z`` (of ``parameters``, default the
    model's) where it has them, else the load's ``payload_com_mm``."""
    N, n = qf.shape
    load = model.load
    ref = load.reference
    X0, ops = element_program(model.elements, ref, joint_element_ranges(model))
    X = np.repeat(X0, N, axis=2)
    ax = np.zeros((n, 3, N))
    org = np.zeros((n, 3, N))
    links = None if load.link_masses_kg is None else np.empty((n, 4, 3, N))
    run_program(X, ops, qf, ax, org, links)
    axes = ax.transpose(2, 0, 1).copy()
    origins = org.transpose(2, 0, 1).copy()
    link_r = np.zeros((N, n, 3))
    if links is not None:
        L = links.transpose(0, 3, 2, 1).copy()  # (n, N, 3, 4): each link frame as the (N, 3, 4) top rows
        for j in range(n):  # the joints, not the configurations
            link_r[:, j] = L[j, :, :, :3] @ load.link_com_mm[j] + L[j, :, :, 3]
    M = X.transpose(2, 1, 0).copy()
    # M is the flange now; the unit load sits at the reference TCP point
    if load.is_unit_load:
        payload_m, payload_r = UNIT_LOAD_KG, M[:, :, :3] @ ref[-3:] + M[:, :, 3]
    else:
        com = model.payload_com(parameters)
        payload_m, payload_r = load.payload_kg, M[:, :, :3] @ (load.payload_com_mm if com is None else com) + M[:, :, 3]
    # first moments of the bodies distal to each joint: S_j = Σ m r, m_j = Σ m (links k >= j, payload)
    S = np.broadcast_to(payload_m * payload_r[:, None, :], (N, n, 3)).copy()
    mass = np.full(n, payload_m)
    if load.link_masses_kg is not None and not load.is_unit_load:
        lm = load.link_masses_kg
        S += np.cumsum((lm[None, :, None] * link_r)[:, ::-1], axis=1)[:, ::-1]
        mass = mass + np.cumsum(lm[::-1])[::-1]
    out = (axes, S - mass[None, :, None] * origins, mass, GRAVITY * load.gravity_world / 1000.0)
    return out + (M[:, :, :3].copy(),) if flange else out


def gravity_torques(model: KinematicModel, q: ArrayLike, *, parameters: ArrayLike | None = None) -> Array:
    """Gravity moment about each joint axis ``(..., n_joints)`` (N·m) at commanded joints ``q``.

    Computed from the model's load (masses and frozen reference geometry, see module docs) and
    its payload centre of mass (``parameters``, default the model's); zero for prismatic joints.
    A model without a load gives zeros.

    Examples
    --------
    A 1 kg unit load 1000 mm from a horizontal joint axis: about 9.807 N·m.
    """
    arr = model.check_joints(q)
    qf = arr.reshape(-1, model.n_joints)
    if model.load is None:
        return np.zeros(arr.shape)
    arms = _moment_arms(model, qf, None if parameters is None else np.asarray(parameters, dtype=float))
    return _torques(model, arms, _cross(arms[1], arms[3])).reshape(arr.shape)


def _cross(a: Array, b: Array) -> Array:
    """``a × b`` over the last axis (broadcast): the operations of ``np.cross``, in its order, without
    its per-call overhead (axis moves and input copies), so the results are the same to the bit."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    c0, c1, c2 = out[..., 0], out[..., 1], out[..., 2]
    np.multiply(a1, b2, out=c0)
    c0 -= a2 * b1
    np.multiply(a2, b0, out=c1)
    c1 -= a0 * b2
    np.multiply(a0, b1, out=c2)
    c2 -= a1 * b0
    return out


def _torques(model: KinematicModel, arms: tuple, uG: Array) -> Array:
    """``τ`` ``(N, n)`` from :func:`_moment_arms` ``arms`` and ``uG = u × G`` ``(N, n, 3)``."""
    tau = np.einsum("nji,nji->nj", arms[0], uG)
    tau[:, ~_revolute(model)] = 0.0
    return tau


def gravity_torques_and_jacobian(model: KinematicModel, qf: Array, parameters: Array | None = None) -> tuple[Array, Array]:
    """:func:`gravity_torques` ``(N, n)`` and :func:`gravity_torque_jacobian` ``(N, n, n)`` of the flat
    configurations ``qf`` ``(N, n)`` from one evaluation of the moment arms (a model with a load)."""
    arms = _moment_arms(model, qf, parameters)
    uG = _cross(arms[1], arms[3])
    return _torques(model, arms, uG), _torque_jacobian(model, arms, uG)


def payload_torque_gradient(model: KinematicModel, q: ArrayLike) -> Array:
    """``∂τ_j/∂(payload.x, .y, .z)`` ``(..., n_joints, 3)`` (N·m per mm) at commanded ``q``.

    ``τ_j = z_j · (u_j × G) = u_j · (G × z_j)`` and the payload adds ``m R_f c`` to every ``u_j``
    (``c`` its centre of mass in the flange frame, ``R_f`` the reference flange rotation), so the
    gradient is ``m R_fᵀ (G × z_j)`` — independent of ``c``: the moments are linear in it. Zeros
    for a model without payload parameters and for prismatic joints.
    """
    arr = model.check_joints(q)
    qf = arr.reshape(-1, model.n_joints)
    out = np.zeros((qf.shape[0], model.n_joints, 3))
    if model.load is None or model.payload_com() is None:
        return out.reshape(arr.shape + (3,))
    z, _, _, g, Rf = _moment_arms(model, qf, flange=True)
    out = model.load.payload_kg * np.einsum("nik,nji->njk", Rf, _cross(g, z))
    out[:, ~_revolute(model)] = 0.0
    return out.reshape(arr.shape + (3,))


def _revolute(model: KinematicModel) -> Array:
    return np.array([t == "revolute" for t in model.joint_types])


def gravity_torque_jacobian(model: KinematicModel, q: ArrayLike) -> Array:
    """``∂τ_j/∂q_k`` ``(..., n_joints, n_joints)`` (N·m per rad, or per mm for a prismatic ``q_k``).

    Analytic: a revolute ``q_k`` rotates everything distal to joint ``k`` about its axis
    ``z_k``; for ``k < j`` that includes joint ``j``'s axis (``d τ_j = (z_k×z_j)·(u_j×G) +
    z_j·((z_k×u_j)×G)``), for ``k ≥ j`` only the bodies distal to ``k`` (``d τ_j = z_j·((z_k×u_k)×G)``),
    with ``u`` the distal first moments about the axis points and ``G = g ĝ / 1000``.
    """
    arr = model.check_joints(q)
    qf = arr.reshape(-1, model.n_joints)
    n = model.n_joints
    if model.load is None:
        return np.zeros(arr.shape + (n,))
    arms = _moment_arms(model, qf)
    return _torque_jacobian(model, arms, _cross(arms[1], arms[3])).reshape(arr.shape + (n,))


@functools.lru_cache(maxsize=16)
def _joint_pairs(revolute: tuple[bool, ...]) -> tuple[Array, Array, Array]:
    """Joint pairs ``(j, k)`` with ``k < j`` and ``k`` revolute (``j`` and ``k`` indices) and the mask ``k >= j``."""
    n = len(revolute)
    j_idx, k_idx = np.indices((n, n))
    jj, kk = np.nonzero((k_idx < j_idx) & np.array(revolute, dtype=bool)[None, :])
    upper = k_idx >= j_idx
    for a in (jj, kk, upper):
        a.setflags(write=False)
    return jj, kk, upper


def _torque_jacobian(model: KinematicModel, arms: tuple, uG: Array) -> Array:
    """``∂τ/∂q`` ``(N, n, n)`` from :func:`_moment_arms` ``arms`` and ``uG = u × G`` ``(N, n, 3)``."""
    z, u, mass, g = arms[:4]
    n = model.n_joints
    rev = _revolute(model)
    jj, kk, upper = _joint_pairs(tuple(rev.tolist()))
    # k < j: rigid rotation of joint j's axis and its distal bodies about z_k (revolute k only), evaluated
    # for those pairs (j, k) only
    zk, zj, uj = z[:, kk], z[:, jj], u[:, jj]  # (N, pairs, 3)
    before = np.zeros((z.shape[0], n, n))
    before[:, jj, kk] = np.einsum("npi,npi->np", _cross(zk, zj), uG[:, jj]) + np.einsum(
        "npi,npi->np", zj, _cross(_cross(zk, uj), g)
    )
    # k >= j: the bodies distal to k move: by z_k × u_k (revolute) or m_k z_k (prismatic)
    du = np.where(rev[None, :, None], _cross(z, u), mass[None, :, None] * z)  # (N, k, 3)
    after = np.einsum("nji,nki->njk", z, _cross(du, g))
    D = before + np.where(upper, after, 0.0)
    D[:, ~rev, :] = 0.0
    return D


def effective_joints(model: KinematicModel, q: ArrayLike, *, parameters: ArrayLike | None = None) -> Array:
    """``q + c ⊙ τ(q) + Δq(q)`` ``(..., n_joints)``: the joint values the rigid chain is evaluated at.

    ``c`` (and the transmission harmonics of ``Δq``, :mod:`aimmcal.kinematics.transmission`) come from
    ``parameters`` (default the model's); a model without a load or harmonics returns ``q``.
    """
    from aimmcal.kinematics.fk import _effective

    arr = model.check_joints(q)
    if model.load is None and not model.harmonic_terms:
        return arr
    p = model.parameters if parameters is None else np.asarray(parameters, dtype=float)
    return _effective(model, arr.reshape(-1, model.n_joints), p)[0].reshape(arr.shape)


def compliance_deflection_mm(model: KinematicModel, q: ArrayLike) -> Array:
    """TCP displacement ``‖p(q_eff) − p_rigid(q)‖`` ``(...)`` (mm) that the compliance causes at ``q``."""
    from aimmcal.kinematics.fk import tcp_position

    rigid = model.with_parameters({n: 0.0 for n in model.compliance_parameter_names})
    return np.linalg.norm(tcp_position(model, q) - tcp_position(rigid, q), axis=-1)
