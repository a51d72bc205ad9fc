"""The as-built arm of the twin: geometry plus what no geometric model holds.

Where the controller commands joint values ``q``, the true arm stands at

``q_true = q + Δq_gravity(q) + ε_visit + ε_encoder``

on a structure grown by the temperature of the moment:

* ``Δq_gravity`` — elastic joint deflection under the gravity moments of the as-built link masses
  (each spread evenly along its link — for a straight link that is the moment of its mass at the
  midpoint) and of the payload with its centre of mass off the flange axis, with a mildly
  load-dependent stiffness ``k_eff = k / (1 + ε|τ|/τ_ref)``. The identification's model is one
  linear term per joint on the *documented* masses (which differ from these by 3–25 %, payload
  125 kg on the axis against 130 kg off it): the twin never hands the estimator its own model.
* ``ε_visit`` — random joint error drawn at every visit (repeatability, ISO 9283 RP).
* ``ε_encoder`` — uniform quantisation of the joint position (± half an encoder step).
* thermal growth — every link length (``d``, ``a``) and the tool point scale by ``1 + α ΔT(t)``.

and physics of other forms than the estimator's:

* lost motion by approach direction, a visit error correlated from one move to the next, and a
  periodic gear error in ``q`` (:mod:`aimmcal.simulation.joint_errors`; the approach needs the
  arm's history of moves, kept in :class:`~aimmcal.simulation.joint_errors.JointHistory`);
* Euler–Bernoulli bending of the links under their own weight and what they carry
  (:mod:`aimmcal.simulation.link_bending`);
* motor heating per joint, the hall's vertical gradient over the arm (growth and bow), and the
  platform's growth with the hall's drift (:mod:`aimmcal.simulation.thermal_state`).

All functions are vectorised over configurations.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from aimmcal.kinematics._chain import element_program, run_program
from aimmcal.kinematics.compliance import _cross, joint_element_ranges
from aimmcal.kinematics.fk import _prepare, forward_kinematics
from aimmcal.kinematics.model import KinematicModel
from aimmcal.simulation.budget import ArmErrors
from aimmcal.simulation.joint_errors import (
    JointHistory,
    approach_sides,
    ar1,
    as_built_phases,
    backlash_visibility,
    gear_error,
    lost_motion,
)
from aimmcal.simulation.link_bending import link_bending, segment_motion
from aimmcal.simulation.thermal_state import gradient_state, heating_growth, motor_temperature_rise, vertical_growth_mm
from aimmcal.transforms import Array

G = 9.80665  # m/s²
TAU_REF_NM = 1.0e4  # reference moment of the stiffness nonlinearity (N·m)


def joint_axes_and_points(model: KinematicModel, q: ArrayLike) -> tuple[Array, Array, Array]:
    """Per configuration: each joint's axis ``(N, n, 3)`` and origin ``(N, n, 3)`` in the world, and
    the origins ``(N, n + 1, 3)`` of the link segments (joint 1 … joint n, then the flange)."""
    qf, _ = _prepare(model, q)
    N, n = qf.shape
    # the chain up to the flange element by element (the operations of fk._right_multiply, compiled once
    # per geometry): joint j's elements are the j-th range, its variable drives one of them
    ranges = joint_element_ranges(model)
    values = model.parameters[[e.parameter for e in model.elements[: ranges[-1][1]]]]
    X0, ops = element_program(model.elements, values, ranges)
    X = np.repeat(X0, N, axis=2)
    ax = np.zeros((n, 3, N))
    org = np.zeros((n, 3, N))
    run_program(X, ops, qf, ax, org, None)
    axes = ax.transpose(2, 0, 1).copy()
    origins = org.transpose(2, 0, 1).copy()
    ends = np.concatenate([origins, X[None, 3].transpose(2, 0, 1)], axis=1)
    return axes, origins, ends


def gravity_moments(model: KinematicModel, q: ArrayLike, errors: ArmErrors) -> Array:
    """Gravity moment ``(N, n)`` (N·m) about each joint axis of the distributed links and the payload.

    Link ``j`` (moved by joint ``j``) is ``mass_points`` equal point masses spread along the
    segment from joint ``j``'s origin to the next joint's (the flange for the last). Gravity is
    −z of the world.
    """
    qf, _ = _prepare(model, q)
    n = model.n_joints
    axes, origins, ends = joint_axes_and_points(model, qf)
    mp = errors.mass_points
    frac = (np.arange(mp) + 0.5) / mp
    # (N, n, mp, 3) mass points and (n, mp) masses
    pts = ends[:, :-1, None, :] + frac[None, None, :, None] * (ends[:, 1:, None, :] - ends[:, :-1, None, :])
    masses = np.repeat(np.asarray(errors.link_masses_kg, float)[:n, None] / mp, mp, axis=1)
    T_flange = forward_kinematics(model, qf, "flange")
    payload = T_flange[:, :3, :3] @ np.asarray(errors.payload_com_mm, float) + T_flange[:, :3, 3]
    tau = np.zeros((qf.shape[0], n))
    down = np.array([0.0, 0.0, -1.0])
    for j in range(n):  # loop over the 6 joints, not configurations
        r = pts[:, j:] - origins[:, j, None, None, :]  # masses beyond joint j
        F = masses[j:, :, None] * G * down  # (n-j, mp, 3) N
        Mj = _cross(r, F).sum(axis=(1, 2))  # N·mm
        Mj = Mj + _cross(payload - origins[:, j], errors.payload_kg * G * down)
        tau[:, j] = np.einsum("nk,nk->n", Mj, axes[:, j]) / 1000.0
    return tau


def gravity_deflection(model: KinematicModel, q: ArrayLike, errors: ArmErrors, tau: Array | None = None) -> Array:
    """Joint deflection ``(N, n)`` (rad) under gravity: ``τ / k · (1 + ε |τ| / τ_ref)`` (``tau``:
    the gravity moments when already computed)."""
    qf, shape = _prepare(model, q)
    if not errors.compliance:
        return np.zeros_like(qf).reshape(shape + (model.n_joints,))
    tau = gravity_moments(model, qf, errors) if tau is None else tau
    k = np.asarray(errors.joint_stiffness_Nm_per_rad, float)[: model.n_joints]
    dq = tau / k * (1.0 + errors.stiffness_nonlinearity * np.abs(tau) / TAU_REF_NM)
    return dq.reshape(shape + (model.n_joints,))


def structure_motion(model: KinematicModel, q_true: ArrayLike, errors: ArmErrors, minutes: float) -> tuple[Array, Array]:
    """TCP displacement and rotation ``(N, 3)`` (mm, rad; world) of the structure's own deformation
    at true joints ``q_true`` and time ``minutes``: link bending, motor heating, the hall's gradient
    (growth and bow) and the platform's growth. Zeros when all are off."""
    qf = np.atleast_2d(np.asarray(q_true, dtype=float))
    N, n = qf.shape
    dp, dth = np.zeros((N, 3)), np.zeros((N, 3))
    e = errors
    bend = e.link_bending
    heat = e.joint_heating
    grad = e.thermal_gradient_K_per_m != 0
    if not (bend or heat or grad or e.hall_drift_K_per_h != 0):
        return dp, dth
    if bend or heat or grad:
        _, _, ends = joint_axes_and_points(model, qf)
        T_flange = forward_kinematics(model, qf, "flange")
        p_tcp = forward_kinematics(model, qf)[:, :3, 3]
    if bend:
        payload = T_flange[:, :3, :3] @ np.asarray(e.payload_com_mm, float) + T_flange[:, :3, 3]
        d, t = link_bending(ends, p_tcp, e.link_EI_Nmm2[:n], e.link_masses_kg[:n], payload, e.payload_kg)
        dp, dth = dp + d, dth + t
    if heat or grad:
        L = np.linalg.norm(np.diff(ends, axis=1), axis=-1)
        growth = np.zeros((N, n))
        kappa = np.zeros((N, n, 3))
        if heat:
            dT = motor_temperature_rise(e.motor_heating_K[:n], e.duty_cycle, e.motor_heating_minutes, minutes)
            growth = growth + heating_growth(L, dT, e.heated_length_mm, e.expansion_per_K)
        if grad:
            g, kappa = gradient_state(ends, e.thermal_gradient_K_per_m, e.expansion_per_K)
            growth = growth + g
        d, t = segment_motion(ends, p_tcp, growth, kappa)
        dp, dth = dp + d, dth + t
    if e.hall_drift_K_per_h != 0:
        dp[:, 2] += vertical_growth_mm(e.platform_height_mm, e.expansion_per_K, e.hall_drift_K_per_h, minutes)
    return dp, dth


def apply_motion(T: Array, dp: Array, dth: Array) -> Array:
    """``T`` ``(N, 4, 4)`` moved by ``dp`` and turned by the rotation vector ``dth`` (world, about the TCP)."""
    out = T.copy()
    out[:, :3, 3] += dp
    if np.any(dth):
        out[:, :3, :3] = Rotation.from_rotvec(dth).as_matrix() @ T[:, :3, :3]
    return out


def temperature_rise(errors: ArmErrors, minutes: ArrayLike) -> Array:
    """Structure temperature above the start ``ΔT(t) = warmup_K (1 − exp(−t/τ))`` (K)."""
    t = np.asarray(minutes, dtype=float)
    if not errors.thermal:
        return np.zeros_like(t)
    return errors.warmup_K * (1.0 - np.exp(-t / errors.warmup_minutes))


def grown(model: KinematicModel, errors: ArmErrors, minutes: float) -> KinematicModel:
    """The geometry at time ``minutes``: link lengths and tool point scaled by ``1 + α ΔT``."""
    return expanded(model, errors, float(temperature_rise(errors, minutes)))


def expanded(model: KinematicModel, errors: ArmErrors, dT: float) -> KinematicModel:
    """The geometry at a structure temperature ``dT`` (K) above the start: link lengths and tool
    point scaled by ``1 + α dT`` (:func:`grown` at ``dT = ΔT(t)``; the shift monitor adds the hall's)."""
    if dT == 0.0:
        return model
    s = 1.0 + errors.expansion_per_K * dT
    scaled = {n: v * s for n, v in model.as_dict().items() if n.startswith("tool.") and n[-1] in "xyz" or n.endswith((".a", ".d"))}
    return model.with_parameters(scaled)


@dataclass(frozen=True, eq=False)
class AsBuiltArm:
    """The true arm: geometry (on its true base) and its non-geometric behaviour."""

    geometry: KinematicModel
    errors: ArmErrors
    #: the gears' memory of the moves (shared by every placement of this arm, see with_base)
    history: JointHistory = field(default_factory=JointHistory, kw_only=True, repr=False)
    #: phases (n, 2) of the periodic gear errors, fixed per as-built arm (drawn from its geometry)
    gear_phases: Array | None = field(default=None, kw_only=True, repr=False)

    def __post_init__(self) -> None:
        if self.gear_phases is None:
            names = self.geometry.parameter_names
            joint = [p for p, name in zip(self.geometry.parameters, names, strict=True) if not name.startswith("base.")]
            object.__setattr__(self, "gear_phases", as_built_phases(joint, self.geometry.n_joints))

    def true_joints(self, q: ArrayLike, rng: np.random.Generator | None) -> Array:
        """Joint values the arm really stands at when ``q`` is commanded (one visit per row, rows in
        visit order).

        With ``rng`` the rows are visits: the arm's history (the approach direction of each joint,
        the correlated error) is read and advanced. ``rng`` None is the mean visit: no random error,
        no lost motion (its mean over the approach directions), the history untouched.
        """
        qf = np.asarray(q, dtype=float)
        e = self.errors
        n = self.geometry.n_joints
        lost = rng is not None and any(x != 0 for x in e.lost_motion_urad)
        tau = gravity_moments(self.geometry, qf, e) if (e.compliance or lost) else None
        out = qf + gravity_deflection(self.geometry, qf, e, tau)
        if any(x != 0 for x in e.gear_error_urad):
            out = out + gear_error(qf, np.asarray(e.gear_error_urad[:n]) * 1e-6 / 3.0, self.gear_phases)
        if rng is not None:
            h = self.history
            q2 = np.atleast_2d(qf)
            if e.repeatability_urad > 0:
                w = rng.normal(0.0, e.repeatability_urad * 1e-6, qf.shape)
                if e.visit_correlation > 0:
                    w2 = ar1(np.atleast_2d(w), e.visit_correlation, h.ar_state)
                    h.ar_state = w2[-1].copy()
                    w = w2.reshape(qf.shape)
                out = out + w
            if e.encoder_lsb_urad > 0:
                out = out + rng.uniform(-0.5, 0.5, qf.shape) * e.encoder_lsb_urad * 1e-6
            if lost:
                sides = approach_sides(q2, h.q_prev, h.side)
                vis = backlash_visibility(np.atleast_2d(tau), e.lost_motion_preload_Nm[:n])
                out = out + lost_motion(sides, np.asarray(e.lost_motion_urad[:n]) * 1e-6, vis).reshape(qf.shape)
                h.side = sides[-1].copy()
            h.q_prev = q2[-1].copy()
            h.visits += q2.shape[0]
        return out

    def T_world_tcp(self, q: ArrayLike, minutes: float, rng: np.random.Generator | None) -> Array:
        """True TCP pose(s) at commanded ``q`` and time ``minutes``; ``rng`` None: the mean visit."""
        g = grown(self.geometry, self.errors, minutes)
        qt = self.true_joints(q, rng)
        T = forward_kinematics(g, qt)
        dp, dth = structure_motion(g, qt.reshape(-1, g.n_joints), self.errors, minutes)
        if not (np.any(dp) or np.any(dth)):
            return T
        return apply_motion(T.reshape(-1, 4, 4), dp, dth).reshape(T.shape)

    def with_base(self, T_world_base: Array) -> AsBuiltArm:
        return AsBuiltArm(self.geometry.with_base(T_world_base), self.errors, history=self.history, gear_phases=self.gear_phases)
