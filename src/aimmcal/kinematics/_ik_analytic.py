"""Closed-form inverse kinematics of the *ideal arm* behind a model (the start of :func:`~aimmcal.kinematics.ik.solve_ik`).

A calibrated arm has small non-zero ``beta``, twists that are not exact multiples of 90° and
offsets where the drawing has zeros: its wrist is no longer spherical and no closed form exists.
Its *ideal arm* (:func:`ideal_arm`) is the same model with every ``beta`` set to 0, every twist
``alpha`` rounded to the nearest multiple of 90°, the offsets the structure needs to be zero set
to 0, and no load; joint offsets ``theta``, the other lengths, the base and the tool are kept.
With ``beta = 0`` a Hayati joint ``Rz(θ+q)·Tz(d)·Rx(α)·Tx(a)`` equals the standard-DH joint
``Rz(θ+q)·Tz(d)·Tx(a)·Rx(α)`` (``Tx`` commutes with ``Rx``), so the ideal arm is a standard-DH
table ``φ_i = θ_i + q_i, d_i, a_i, α_i`` and two families have a closed form, each with 8 solutions:

``pieper`` (KUKA KR-type: spherical wrist)
    ``α1, α3, α4, α5 = ±90°``, ``α2 = 0``, ``a4 = a5 = d5 = 0``. The wrist centre
    ``W = o4`` is fixed in frame 3 at ``(0, 0, d4)`` and, in the base frame, is

    ``W = Rz(φ1)·(a1 + X, −s1·Z, 0) + (0, 0, d1 + s1·Y)``,
    ``(X, Y) = R(φ2)·[(a2, 0) + R(φ3)·u]``, ``u = (a3, −s3·d4)``, ``Z = d2 + d3``

    (``s_i = sin α_i``); the orientation ``R_3_6 = Rz(φ4)Rx(α4)Rz(φ5)Rx(α5)Rz(φ6)`` gives
    ``cos φ5 = −s4·s5·R_3_6[2, 2]``.

``ur`` (Universal Robots: three parallel axes)
    ``α1 = +90°, α2 = α3 = 0, α4 = +90°, α5 = −90°``, ``a1 = a4 = a5 = 0``. With the lateral
    offset ``D = d2 + d3 + d4``: ``p5 · z1 = D`` gives ``φ1``, ``z6 · z1 = cos φ5`` gives ``φ5``,
    ``R_6_0 z1`` gives ``φ6`` and the planar 2R problem of ``o4`` in frame 1 gives ``φ2, φ3``
    (Hawkins, "Analytic inverse kinematics for the Universal Robots UR-5/UR-10 arms", 2013).

Joint 6's constant part ``Tx(a6)·Rx(α6)`` is moved onto the target first, so both families
work with ``A6 = Rz(φ6)·Tz(d6)``.

**Branches.** A configuration's branch is an integer ``0 … 7`` made of three bits (:func:`branch_of`):

* bit 2, *shoulder*: 1 when the wrist point lies behind joint 1's axis (``pieper``: ``a1 + X < 0``,
  KUKA's "overhead area"; ``ur``: the wrist point ``o5`` projected on ``x1`` is negative);
* bit 1, *elbow*: 1 when ``sin(φ3 + γ) < 0`` (``pieper``, ``γ = atan2(u_y, u_x)``: the forearm
  on the other side of the stretched position) or ``sin φ3 < 0`` (``ur``);
* bit 0, *wrist*: 1 when ``sin φ5 < 0``.

Each branch has one solution (joint angles modulo 2π); :func:`analytic_solutions` returns it,
with each joint moved by a multiple of 2π to the copy nearest a reference configuration (then
into the joint limits when a copy fits).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.kinematics.fk import forward_kinematics
from aimmcal.kinematics.model import KinematicModel
from aimmcal.transforms import Array, invert

#: Largest |beta| and |alpha − nearest multiple of 90°| a joint may have for the ideal arm to be used (rad).
IDEAL_ANGLE_TOL = np.deg2rad(2.0)
#: Largest offset (mm) the ideal arm sets to zero (a4, a5, d5 of ``pieper``; a1, a4, a5 of ``ur``).
IDEAL_LENGTH_TOL_MM = 20.0
#: Below this |sin φ5| the wrist is singular: φ4 (``pieper``) or φ6 (``ur``) is taken from the reference.
WRIST_SINGULAR = 1e-9

FAMILIES = ("pieper", "ur")
N_BRANCHES = 8


@dataclass(frozen=True, eq=False)
class IdealArm:
    """The ideal arm of a model and the data its closed form needs.

    Attributes
    ----------
    family : {"pieper", "ur"}
    model : KinematicModel
        The ideal model (same parameter layout as the source; no load): its FK is what
        :func:`analytic_solutions` inverts exactly.
    theta, d, a, alpha : (6,) arrays
        Standard-DH table of the ideal arm (rad, mm).
    T_base_world : (4, 4) array
        Inverse of the model's base pose.
    T_tcp_six : (4, 4) array
        ``T_flange_tcp⁻¹ · Rx(−α6) · Tx(−a6)``: from the TCP to frame 6 with ``A6 = Rz(φ6)·Tz(d6)``.
    """

    family: str
    model: KinematicModel
    theta: Array
    d: Array
    a: Array
    alpha: Array
    T_base_world: Array
    T_tcp_six: Array


def _dh_values(model: KinematicModel) -> dict[str, Array] | None:
    if model.n_joints != 6 or set(model.joint_types) != {"revolute"} or set(model.conventions) - {"hayati", "dh"}:
        return None
    out = {}
    for key in ("theta", "d", "a", "alpha", "beta"):
        out[key] = np.array(
            [model[f"joint{j + 1}.{key}"] if (key != "beta" or model.conventions[j] == "hayati") else 0.0 for j in range(6)]
        )
    return out


def _family(alpha: Array) -> str | None:
    s = np.rint(np.sin(alpha)).astype(int)
    c = np.rint(np.cos(alpha)).astype(int)
    if (s[[0, 3, 4]] == (1, 1, -1)).all() and (c[1:3] == 1).all():
        return "ur"
    if (c[[0, 2, 3, 4]] == 0).all() and c[1] == 1:
        return "pieper"
    return None


def ideal_arm(model: KinematicModel) -> IdealArm | None:
    """The ideal arm of ``model`` (module docs), or None when the model is not close to a known family.

    Parameters
    ----------
    model : KinematicModel
        Six revolute joints in the Hayati or DH convention.

    Returns
    -------
    IdealArm or None
    """
    v = _dh_values(model)
    if v is None:
        return None
    quarter = np.pi / 2
    alpha = np.rint(v["alpha"] / quarter) * quarter
    if np.abs(v["alpha"] - alpha).max() > IDEAL_ANGLE_TOL or np.abs(v["beta"]).max() > IDEAL_ANGLE_TOL:
        return None
    family = _family(alpha)
    if family is None:
        return None
    a, d = v["a"].copy(), v["d"].copy()
    zero_a, zero_d = ([3, 4], [4]) if family == "pieper" else ([0, 3, 4], [])
    if np.abs(a[zero_a]).max() > IDEAL_LENGTH_TOL_MM or (zero_d and np.abs(d[zero_d]).max() > IDEAL_LENGTH_TOL_MM):
        return None
    a[zero_a] = 0.0
    d[zero_d] = 0.0
    changes: dict[str, float] = {}
    for j in range(6):
        changes[f"joint{j + 1}.alpha"] = float(alpha[j])
        changes[f"joint{j + 1}.a"] = float(a[j])
        changes[f"joint{j + 1}.d"] = float(d[j])
        if model.conventions[j] == "hayati":
            changes[f"joint{j + 1}.beta"] = 0.0
    rigid = model.with_load(None) if model.load is not None else model
    ideal = rigid.with_parameters(changes, name=f"{model.name} (ideal)")
    six = invert(ideal.T_flange_tcp) @ _rx(-alpha[5]) @ _tx(-a[5])
    return IdealArm(family, ideal, v["theta"], d, a, alpha, invert(ideal.T_world_base), six)


def _rx(angle: float) -> Array:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])


def _tx(x: float) -> Array:
    T = np.eye(4)
    T[0, 3] = x
    return T


def _dh(phi: Array, d: float, a: float, alpha: float) -> Array:
    """Standard-DH joint transforms ``Rz(φ)·Tz(d)·Tx(a)·Rx(α)`` ``(N, 4, 4)``."""
    c, s = np.cos(phi), np.sin(phi)
    ca, sa = np.cos(alpha), np.sin(alpha)
    T = np.zeros(phi.shape + (4, 4))
    T[..., 0, 0], T[..., 0, 1], T[..., 0, 2], T[..., 0, 3] = c, -s * ca, s * sa, a * c
    T[..., 1, 0], T[..., 1, 1], T[..., 1, 2], T[..., 1, 3] = s, c * ca, -c * sa, a * s
    T[..., 2, 1], T[..., 2, 2], T[..., 2, 3] = sa, ca, d
    T[..., 3, 3] = 1.0
    return T


def _rzx(phi: Array, alpha: float) -> Array:
    """Rotations ``Rz(φ)·Rx(α)`` ``(N, 3, 3)`` (the rotation of :func:`_dh`)."""
    c, s = np.cos(phi), np.sin(phi)
    ca, sa = np.cos(alpha), np.sin(alpha)
    R = np.empty(phi.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 0, 2] = c, -s * ca, s * sa
    R[..., 1, 0], R[..., 1, 1], R[..., 1, 2] = s, c * ca, -c * sa
    R[..., 2, 0], R[..., 2, 1], R[..., 2, 2] = 0.0, sa, ca
    return R


def _inv(T: Array) -> Array:
    out = np.zeros_like(T)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def _bit(branch: Array, k: int) -> Array:
    """±1 for bit ``k`` of ``branch``: +1 when the bit is 0."""
    return 1.0 - 2.0 * ((branch >> k) & 1)


def _pieper(arm: IdealArm, T06: Array, branch: Array, phi_ref: Array, free: bool) -> tuple[Array, Array]:
    d, a, al = arm.d, arm.a, arm.alpha
    s1, s3, s4, s5 = np.rint(np.sin(al[[0, 2, 3, 4]]))
    sig_s, sig_e, sig_w = _bit(branch, 2), _bit(branch, 1), _bit(branch, 0)
    W = T06[:, :3, 3] - d[5] * T06[:, :3, 2]
    Z = d[1] + d[2]
    Y = s1 * (W[:, 2] - d[0])
    h2 = W[:, 0] ** 2 + W[:, 1] ** 2 - Z**2
    reach = h2 >= 0
    h = sig_s * np.sqrt(np.maximum(h2, 0.0))
    phi1 = np.arctan2(W[:, 1], W[:, 0]) - np.arctan2(-s1 * Z, h)
    X = h - a[0]
    ux, uy = a[2], -s3 * d[3]
    nu2 = ux**2 + uy**2
    k = (X**2 + Y**2 - a[1] ** 2 - nu2) / (2 * a[1] * np.sqrt(nu2))
    reach &= np.abs(k) <= 1.0
    phi3 = sig_e * np.arccos(np.clip(k, -1.0, 1.0)) - np.arctan2(uy, ux)
    vx = a[1] + np.cos(phi3) * ux - np.sin(phi3) * uy
    vy = np.sin(phi3) * ux + np.cos(phi3) * uy
    phi2 = np.arctan2(Y, X) - np.arctan2(vy, vx)
    R03 = _rzx(phi1, al[0]) @ _rzx(phi2, al[1]) @ _rzx(phi3, al[2])
    M = np.swapaxes(R03, 1, 2) @ T06[:, :3, :3]
    sin5 = sig_w * np.hypot(M[:, 0, 2], M[:, 1, 2])
    phi5 = np.arctan2(sin5, -s4 * s5 * M[:, 2, 2])
    phi4 = np.where(
        (np.abs(sin5) > WRIST_SINGULAR) & (not free), np.arctan2(sig_w * s5 * M[:, 1, 2], sig_w * s5 * M[:, 0, 2]), phi_ref[:, 3]
    )
    # φ6 from what remains of R_3_6 (exact also at a singular wrist)
    R45 = _rzx(phi4, al[3]) @ _rzx(phi5, al[4])
    N = np.swapaxes(R45, 1, 2) @ M
    phi6 = np.arctan2(N[:, 1, 0], N[:, 0, 0])
    return np.stack([phi1, phi2, phi3, phi4, phi5, phi6], axis=1), reach


def _ur(arm: IdealArm, T06: Array, branch: Array, phi_ref: Array, free: bool) -> tuple[Array, Array]:
    d, a, al = arm.d, arm.a, arm.alpha
    sig_s, sig_e, sig_w = _bit(branch, 2), _bit(branch, 1), _bit(branch, 0)
    p6, z6 = T06[:, :3, 3], T06[:, :3, 2]
    p5 = p6 - d[5] * z6
    D = d[1] + d[2] + d[3]
    rho = np.hypot(p5[:, 0], p5[:, 1])
    reach = rho >= abs(D)
    asn = np.arcsin(np.clip(D / np.maximum(rho, 1e-300), -1.0, 1.0))
    phi1 = np.arctan2(p5[:, 1], p5[:, 0]) + np.where(sig_s > 0, asn, np.pi - asn)
    z1 = np.stack([np.sin(phi1), -np.cos(phi1), np.zeros_like(phi1)], axis=1)
    c5 = ((p6 * z1).sum(axis=1) - D) / d[5]
    reach &= np.abs(c5) <= 1.0
    phi5 = sig_w * np.arccos(np.clip(c5, -1.0, 1.0))
    s5 = np.sin(phi5)
    z1_6 = np.einsum("nji,nj->ni", T06[:, :3, :3], z1)  # R_0_6ᵀ z1
    phi6 = np.where((np.abs(s5) > WRIST_SINGULAR) & (not free), np.arctan2(-sig_w * z1_6[:, 1], sig_w * z1_6[:, 0]), phi_ref[:, 5])
    T14 = _inv(_dh(phi1, d[0], a[0], al[0])) @ T06 @ _inv(_dh(phi6, d[5], 0.0, 0.0)) @ _inv(_dh(phi5, d[4], a[4], al[4]))
    px, py = T14[:, 0, 3], T14[:, 1, 3]
    c3 = (px**2 + py**2 - a[1] ** 2 - a[2] ** 2) / (2 * a[1] * a[2])
    reach &= np.abs(c3) <= 1.0
    phi3 = sig_e * np.arccos(np.clip(c3, -1.0, 1.0))
    phi2 = np.arctan2(py, px) - np.arctan2(a[2] * np.sin(phi3), a[1] + a[2] * np.cos(phi3))
    phi4 = np.arctan2(T14[:, 1, 0], T14[:, 0, 0]) - phi2 - phi3
    return np.stack([phi1, phi2, phi3, phi4, phi5, phi6], axis=1), reach


def nearest_copy(q: Array, reference: Array, limits: Array) -> Array:
    """Each joint of ``q`` ``(N, 6)`` moved by a multiple of 2π to the copy nearest ``reference``,
    then by ±2π into ``limits`` ``(6, 2)`` when that copy lies outside and the other inside (rad)."""
    out = reference + (np.remainder(q - reference + np.pi, 2 * np.pi) - np.pi)
    lo, hi = limits[:, 0], limits[:, 1]
    up, down = out + 2 * np.pi, out - 2 * np.pi
    out = np.where((out < lo) & (up <= hi), up, out)
    return np.where((out > hi) & (down >= lo), down, out)


def analytic_solutions(
    arm: IdealArm, T_world_tcp: ArrayLike, branch: ArrayLike, reference: ArrayLike | None = None, *, free_wrist: bool = False
) -> tuple[Array, Array]:
    """The ideal arm's joints that put its TCP at ``T_world_tcp``, in ``branch``.

    Parameters
    ----------
    arm : IdealArm
    T_world_tcp : (N, 4, 4) array_like
        Targets in the world (mm).
    branch : (N,) array_like of int
        Branch of each solution, ``0 … 7`` (module docs).
    reference : (N, 6) array_like, optional
        Joints (rad) whose 2π copy each solution takes (and whose φ4 / φ6 a singular wrist keeps);
        default 0.
    free_wrist : bool
        Take φ4 (``pieper``) / φ6 (``ur``) from ``reference`` on every row, as for a singular wrist: not
        a solution unless the wrist is singular, but a start for Newton steps on a model whose wrist is
        nearly singular at the target, where the split between φ4 and φ6 is free to first order.

    Returns
    -------
    q : (N, 6) array
        Joint values (rad) of the ideal arm. Where the target is out of the ideal arm's reach the
        closest values the formulas give (``acos`` arguments clipped) are returned.
    reach : (N,) bool array
        The ideal arm reaches the target in that branch (limits not checked).
    """
    T = np.asarray(T_world_tcp, dtype=float)
    b = np.broadcast_to(np.asarray(branch, dtype=int), T.shape[:1])
    ref = np.zeros((T.shape[0], 6)) if reference is None else np.broadcast_to(np.asarray(reference, float), (T.shape[0], 6))
    T06 = arm.T_base_world @ T @ arm.T_tcp_six
    solve = _pieper if arm.family == "pieper" else _ur
    phi, reach = solve(arm, T06, b, ref + arm.theta, free_wrist)
    q = nearest_copy(phi - arm.theta, ref, arm.model.joint_limits)
    return q, reach


def branch_of(arm: IdealArm, q: ArrayLike) -> Array:
    """Branch ``0 … 7`` of joint configurations ``q`` ``(..., 6)`` (rad) on the ideal arm (module docs)."""
    q = np.asarray(q, dtype=float)
    phi = q + arm.theta
    d, a = arm.d, arm.a
    if arm.family == "pieper":
        s3 = np.rint(np.sin(arm.alpha[2]))
        ux, uy = a[2], -s3 * d[3]
        p3 = phi[..., 2]
        X = np.cos(phi[..., 1]) * (a[1] + np.cos(p3) * ux - np.sin(p3) * uy) - np.sin(phi[..., 1]) * (
            np.sin(p3) * ux + np.cos(p3) * uy
        )
        shoulder = a[0] + X < 0
        elbow = np.sin(p3 + np.arctan2(uy, ux)) < 0
    else:
        X = a[1] * np.cos(phi[..., 1]) + a[2] * np.cos(phi[..., 1] + phi[..., 2])
        shoulder = X + d[4] * np.sin(phi[..., 1] + phi[..., 2] + phi[..., 3]) < 0
        elbow = np.sin(phi[..., 2]) < 0
    wrist = np.sin(phi[..., 4]) < 0
    return 4 * shoulder.astype(int) + 2 * elbow.astype(int) + wrist.astype(int)


def ideal_fk(arm: IdealArm, q: ArrayLike) -> Array:
    """``T_world_tcp`` ``(..., 4, 4)`` of the ideal arm (its model's FK)."""
    return forward_kinematics(arm.model, q)


def push_into_branch(arm: IdealArm, q: ArrayLike, branch: ArrayLike, margin: float) -> Array:
    """``q`` ``(N, 6)`` with the elbow and wrist angles moved by ``margin`` (rad) into ``branch``'s side
    where they lie within ``margin`` of the boundary (a start for a target at a stretched / folded
    elbow or a straight wrist, where the closed form sits on the boundary itself)."""
    q = np.array(q, dtype=float)
    b = np.broadcast_to(np.asarray(branch, dtype=int), q.shape[:1])
    phi = q + arm.theta
    if arm.family == "pieper":
        s3 = np.rint(np.sin(arm.alpha[2]))
        elbow = phi[:, 2] + np.arctan2(-s3 * arm.d[3], arm.a[2])
    else:
        elbow = phi[:, 2]
    for col, angle, bit in ((2, elbow, 1), (4, phi[:, 4], 0)):
        near = np.abs(np.sin(angle)) < np.sin(margin)
        step = margin * _bit(b, bit) * np.where(np.cos(angle) >= 0, 1.0, -1.0)
        q[:, col] += np.where(near, step - np.sin(angle) * np.where(np.cos(angle) >= 0, 1.0, -1.0), 0.0)
    return q


def corrected_solutions(
    arm: IdealArm, model: KinematicModel, T_world_tcp: Array, branch: Array, reference: Array, iterations: int
) -> tuple[Array, Array]:
    """The closed form of the ideal arm on a target corrected by the model's deviation from it.

    Writing the model's FK as the ideal arm's times a deviation in the TCP frame,
    ``T_model(q) = T_ideal(q) · E(q)`` with ``E(q) = T_ideal(q)⁻¹ · T_model(q)``, the model reaches
    ``T`` where ``T_ideal(q) = T · E(q)⁻¹``. The fixed point

    ``q_{k+1} = analytic(T · E(q_k)⁻¹, branch)``,  ``q_0 = analytic(T, branch)``

    converges fast because ``E`` is a calibration-sized deviation that changes slowly with ``q``
    (each step gains about the ratio of the parameter errors to the link lengths), and — unlike a
    Newton step — it stays exact in the branch near a singular wrist, where the joints of the
    ideal arm and of the model drift far apart (φ4 / φ6 trading off).

    Parameters
    ----------
    arm : IdealArm
    model : KinematicModel
        The actual (calibrated) model whose TCP must reach the targets.
    T_world_tcp : (N, 4, 4) array
    branch : (N,) int array
    reference : (N, 6) array
        Joints (rad) whose 2π copy the solutions take.
    iterations : int
        Corrections after the plain closed form (0: the closed form itself).

    Returns
    -------
    q : (N, 6) array
        Joints (rad) after the last correction.
    reach : (N,) bool array
        The ideal arm reaches the last corrected target in the branch.
    """
    q, reach = analytic_solutions(arm, T_world_tcp, branch, reference)
    for _ in range(iterations):
        E = invert(forward_kinematics(arm.model, q)) @ forward_kinematics(model, q)
        q, reach = analytic_solutions(arm, T_world_tcp @ invert(E), branch, q)
    return q, reach


def boundary_sines(arm: IdealArm, q: ArrayLike) -> Array:
    """``(..., 2)``: the sines whose signs are the elbow and wrist bits of :func:`branch_of` (module docs):
    near 0 the configuration is close to a stretched / folded elbow or a straight wrist, where the
    calibrated arm's boundary lies elsewhere by the size of its angle errors."""
    q = np.asarray(q, dtype=float)
    phi = q + arm.theta
    if arm.family == "pieper":
        s3 = np.rint(np.sin(arm.alpha[2]))
        elbow = np.sin(phi[..., 2] + np.arctan2(-s3 * arm.d[3], arm.a[2]))
    else:
        elbow = np.sin(phi[..., 2])
    return np.stack([elbow, np.sin(phi[..., 4])], axis=-1)
