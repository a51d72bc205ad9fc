"""Numerical inverse kinematics (batched Levenberg–Marquardt on the geometric Jacobian).

Works for any :class:`~aimmcal.kinematics.model.KinematicModel`, nominal or calibrated,
which is what compensation needs: the joint targets that bring the *calibrated* model's
TCP onto a desired pose. A compliant model (``jointJ.c``, :mod:`aimmcal.kinematics.compliance`)
is inverted through its exact FK and joint Jacobian, so the commanded joints pre-compensate the
gravity deflection.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from aimmcal.errors import DataError
from aimmcal.kinematics.fk import joint_jacobian
from aimmcal.kinematics.model import KinematicModel
from aimmcal.transforms import Array, check_transform


@dataclass(frozen=True)
class IKResult:
    """Result of :func:`inverse_kinematics`.

    Attributes
    ----------
    q : (..., n_joints) array
        Joint values found (rad; mm for prismatic joints).
    success : (...) bool array
        Converged to ``tol_mm`` / ``tol_rad`` within the joint limits.
    position_error_mm : (...) array
        Remaining TCP position error (mm).
    orientation_error_rad : (...) array
        Remaining orientation error (rad); 0 when solved for position only.
    iterations : int
        Iterations of the batch.
    """

    q: Array
    success: Array
    position_error_mm: Array
    orientation_error_rad: Array
    iterations: int


def _errors(model: KinematicModel, q: Array, target: Array, position_only: bool, L: float):
    T, J = joint_jacobian(model, q)
    dp = target[:, :3, 3] - T[:, :3, 3]
    if position_only:
        e = dp / L
        Js = J[:, :3] / L
    else:
        dphi = Rotation.from_matrix(target[:, :3, :3] @ np.swapaxes(T[:, :3, :3], 1, 2)).as_rotvec()
        e = np.concatenate([dp / L, dphi], axis=1)
        Js = np.concatenate([J[:, :3] / L, J[:, 3:]], axis=1)
    return e, Js, dp


def inverse_kinematics(
    model: KinematicModel,
    T_world_tcp: ArrayLike,
    q0: ArrayLike,
    *,
    position_only: bool = False,
    tol_mm: float = 1e-6,
    tol_rad: float = 1e-9,
    max_iterations: int = 100,
    length_scale_mm: float = 1000.0,
) -> IKResult:
    """Joint values that put the TCP at ``T_world_tcp``, starting from ``q0``.

    Parameters
    ----------
    model : KinematicModel
    T_world_tcp : (..., 4, 4) array_like
        Target poses in the world (mm). With ``position_only`` only the translation is used.
    q0 : (..., n_joints) array_like
        Start configurations (broadcast against the targets); the solution stays in the
        branch (elbow, wrist) of the start.
    position_only : bool
        Solve for the TCP position alone (3 equations; the extra freedom stays near ``q0``).
    tol_mm, tol_rad : float
        Convergence tolerances on the position and orientation error.
    max_iterations : int
    length_scale_mm : float
        Scales position errors against orientation errors (1 rad ~ this many mm).

    Returns
    -------
    IKResult
        Never raises for an unreachable target: ``success`` is False there.

    Notes
    -----
    Every row iterates on its own (its own damping, its own acceptance of a step), and a row that
    has converged is not evaluated again: one call over many targets and starts gives exactly what
    a loop of calls gives, and the cost per iteration is that of the rows still iterating. Solve
    many goals in one call (``T_world_tcp`` ``(G, S, 4, 4)`` against starts ``(G, S, n)``) rather than
    a loop over goals: ``iterations`` is then that of the slowest row.
    """
    target = check_transform(T_world_tcp, "T_world_tcp")
    q0 = model.check_joints(q0, "q0")
    shape = np.broadcast_shapes(target.shape[:-2], q0.shape[:-1])
    tgt = np.broadcast_to(target, shape + (4, 4)).reshape(-1, 4, 4)
    q = np.broadcast_to(q0, shape + (model.n_joints,)).reshape(-1, model.n_joints).copy()
    if max_iterations < 1:
        raise DataError(f"max_iterations must be >= 1, got {max_iterations}", source="inverse_kinematics")
    lo, hi = model.joint_limits[:, 0], model.joint_limits[:, 1]
    L = float(length_scale_mm)
    lam = np.full(q.shape[0], 1e-6)
    e, Js, dp = _errors(model, q, tgt, position_only, L)
    cost = (e**2).sum(axis=1)
    eye = np.eye(model.n_joints)
    it = 0
    for it in range(1, max_iterations + 1):  # noqa: B007 (it is reported)
        pos_err = np.linalg.norm(dp, axis=1)
        rot_err = np.zeros_like(pos_err) if position_only else np.linalg.norm(e[:, 3:], axis=1)
        done = (pos_err <= tol_mm) & (rot_err <= tol_rad)
        if done.all():
            break
        # only the rows still iterating are evaluated: a converged row never changes again, and
        # every row's step depends on that row alone (so a batch gives what a loop gives)
        a = np.flatnonzero(~done)
        Ja, ea = Js[a], e[a]
        JtJ = np.einsum("nri,nrj->nij", Ja, Ja)
        g = np.einsum("nri,nr->ni", Ja, ea)
        A = JtJ + lam[a, None, None] * (eye + np.einsum("nii->ni", JtJ)[:, :, None] * eye)
        step = np.linalg.solve(A, g[..., None])[..., 0]
        q_new = np.clip(q[a] + step, lo, hi)
        e_new, Js_new, dp_new = _errors(model, q_new, tgt[a], position_only, L)
        cost_new = (e_new**2).sum(axis=1)
        better = cost_new < cost[a]
        b = a[better]
        q[b], e[b], Js[b], dp[b], cost[b] = q_new[better], e_new[better], Js_new[better], dp_new[better], cost_new[better]
        lam[a] = np.where(better, np.maximum(lam[a] / 10, 1e-12), np.minimum(lam[a] * 10, 1e8))
    pos_err = np.linalg.norm(dp, axis=1)
    rot_err = np.zeros_like(pos_err) if position_only else np.linalg.norm(e[:, 3:], axis=1)
    success = (pos_err <= tol_mm) & (rot_err <= tol_rad) & model.within_limits(q)
    return IKResult(
        q=q.reshape(shape + (model.n_joints,)),
        success=success.reshape(shape),
        position_error_mm=pos_err.reshape(shape),
        orientation_error_rad=rot_err.reshape(shape),
        iterations=it,
    )
