"""Batched damped Newton (Levenberg–Marquardt) refinement of joint values on any model.

Every row iterates on its own — its own damping, its own acceptance of a step — and a row that
has converged is not evaluated again, so one call over many rows gives what a loop of calls
gives and an iteration costs what the rows still iterating cost.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from aimmcal.kinematics.fk import joint_jacobian
from aimmcal.kinematics.model import KinematicModel
from aimmcal.result import Result
from aimmcal.transforms import Array

#: A row whose damping λ reaches this (steps rejected again and again) has stalled and stops.
LAMBDA_MAX = 1e8
#: A row whose cost falls by less than this fraction over ``STALL_WINDOW`` iterations (a local
#: minimum that accepts ever smaller steps) has stalled and stops.
STALL_GAIN = 0.05
STALL_WINDOW = 10

#: Above this angle (rad) the orientation error is taken from scipy's ``Rotation`` (exact near π).
_LOG_SWITCH_RAD = 3.0


def rotation_error(R_target: Array, R: Array) -> Array:
    """Rotation vector ``φ`` ``(N, 3)`` (rad, world frame) with ``R_target = expm(skew(φ)) · R``."""
    E = R_target @ np.swapaxes(R, 1, 2)
    v = 0.5 * np.stack([E[:, 2, 1] - E[:, 1, 2], E[:, 0, 2] - E[:, 2, 0], E[:, 1, 0] - E[:, 0, 1]], axis=1)
    s = np.linalg.norm(v, axis=1)
    c = 0.5 * (E[:, 0, 0] + E[:, 1, 1] + E[:, 2, 2] - 1.0)
    angle = np.arctan2(s, c)
    scale = np.where(s > 1e-300, angle / np.maximum(s, 1e-300), 1.0)
    out = v * scale[:, None]
    far = angle > _LOG_SWITCH_RAD
    if far.any():
        out[far] = Rotation.from_matrix(E[far]).as_rotvec()
    return out


@dataclass(frozen=True)
class Refined(Result):
    """Rows after :func:`refine`: joints ``(N, n)``, errors ``(N,)`` (mm, rad) and convergence ``(N,)``.

    ``success`` (every row converged), ``status`` and ``message`` describe the batch (properties).
    """

    q: Array
    position_error_mm: Array
    orientation_error_rad: Array
    converged: Array
    iterations: int

    @property
    def success(self) -> bool:
        return bool(np.all(self.converged))

    @property
    def status(self) -> str:
        return "converged" if self.success else "not_converged"

    @property
    def message(self) -> str:
        return f"{int(np.sum(self.converged))} of {np.size(self.converged)} rows converged in {self.iterations} iterations"


def _residual(model: KinematicModel, q: Array, target: Array, L: float) -> tuple[Array, Array, Array]:
    T, J = joint_jacobian(model, q)
    dp = target[:, :3, 3] - T[:, :3, 3]
    dphi = rotation_error(target[:, :3, :3], T[:, :3, :3])
    e = np.concatenate([dp / L, dphi], axis=1)
    J = J.copy()
    J[:, :3] /= L
    return e, J, dp


def refine(
    model: KinematicModel,
    target: Array,
    q0: Array,
    *,
    tol_mm: float,
    tol_rad: float,
    max_iterations: int,
    damping: float,
    length_scale_mm: float,
    clip: bool = True,
) -> Refined:
    """Damped Newton steps from ``q0`` ``(N, n)`` toward ``target`` ``(N, 4, 4)``, clipped to the joint limits
    (``clip``; without it the caller moves the revolute joints to a 2π copy inside the limits afterwards).

    The step solves ``(JᵀJ + λ(I + diag JᵀJ)) δ = Jᵀe`` with ``e = (Δp / L, Δφ)``; an accepted step
    (lower cost) divides ``λ`` by 10, a rejected one multiplies it by 10. ``damping`` is the first ``λ``;
    a row whose ``λ`` reaches :data:`LAMBDA_MAX`, or whose cost falls by less than :data:`STALL_GAIN`
    over :data:`STALL_WINDOW` iterations, has stalled (a local minimum) and stops iterating.
    """
    lo, hi = model.joint_limits[:, 0], model.joint_limits[:, 1]
    if not clip:
        lo, hi = np.full_like(lo, -np.inf), np.full_like(hi, np.inf)
    L = float(length_scale_mm)
    q = np.clip(q0, lo, hi).copy()
    n = q.shape[0]
    lam = np.full(n, float(damping))
    e, J, dp = _residual(model, q, target, L)
    cost = (e**2).sum(axis=1)
    eye = np.eye(model.n_joints)
    it = 0
    stalled = np.zeros(n, dtype=bool)
    checkpoint = cost.copy()
    for it in range(1, max_iterations + 1):  # noqa: B007 (it is reported)
        if it % STALL_WINDOW == 0:  # a row gaining less than STALL_GAIN over the window has stalled
            stalled |= cost > (1.0 - STALL_GAIN) * checkpoint
            checkpoint = cost.copy()
        done = (np.linalg.norm(dp, axis=1) <= tol_mm) & (np.linalg.norm(e[:, 3:], axis=1) <= tol_rad)
        done |= (lam >= LAMBDA_MAX) | stalled  # stalled: steps rejected again and again, or no gain
        if done.all():
            break
        a = np.flatnonzero(~done)
        Ja, ea = J[a], e[a]
        JtJ = np.einsum("nri,nrj->nij", Ja, Ja)
        g = np.einsum("nri,nr->ni", Ja, ea)
        A = JtJ + lam[a, None, None] * (eye + np.einsum("nii->ni", JtJ)[:, :, None] * eye)
        step = np.linalg.solve(A, g[..., None])[..., 0]
        q_new = np.clip(q[a] + step, lo, hi)
        e_new, J_new, dp_new = _residual(model, q_new, target[a], L)
        cost_new = (e_new**2).sum(axis=1)
        better = cost_new < cost[a]
        b = a[better]
        q[b], e[b], J[b], dp[b], cost[b] = q_new[better], e_new[better], J_new[better], dp_new[better], cost_new[better]
        lam[a] = np.where(better, np.maximum(lam[a] / 10, 1e-15), np.minimum(lam[a] * 10, LAMBDA_MAX))
    pos = np.linalg.norm(dp, axis=1)
    rot = np.linalg.norm(e[:, 3:], axis=1)
    return Refined(q, pos, rot, (pos <= tol_mm) & (rot <= tol_rad), it)
