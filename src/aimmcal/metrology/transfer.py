"""Station transfer: rigid transforms between observation stations from common points (eq. 6).

``{}^A Q_i = {}^A_B R {}^B Q_i + {}^A_B t``. The closed form (weighted Kabsch,
:func:`aimmcal.registration.fit_rigid`) starts a weighted least-squares refinement with an
analytic Jacobian; the result carries the 6x6 covariance of the transform.

Poses and covariances follow :mod:`aimmcal.metrology.uncertain` (re-exported here with the joint
adjustment of several stations, :mod:`aimmcal.metrology.adjustment`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from aimmcal._threads import single_blas_thread
from aimmcal.errors import DataError
from aimmcal.metrology._minpack import lm
from aimmcal.metrology.adjustment import StationAdjustment, adjust_stations
from aimmcal.metrology.uncertain import (
    POSE_PARAMETER_NAMES,
    JointPointCovariance,
    PointSet,
    UncertainPose,
    _check_joint,
    _exp,
    _sandwich,
    _whitening,
    left_jacobian_so3,
    match_ids,
)
from aimmcal.registration import fit_rigid
from aimmcal.result import Solved
from aimmcal.transforms import Array, apply, check_transform, homogeneous, skew

__all__ = [
    "POSE_PARAMETER_NAMES",
    "JointPointCovariance",
    "PointSet",
    "StationAdjustment",
    "StationTransfer",
    "UncertainPose",
    "adjust_stations",
    "left_jacobian_so3",
    "match_ids",
    "station_transfer",
    "transfer_errors",
]


@dataclass(frozen=True)
class StationTransfer(Solved):
    """Result of :func:`station_transfer`.

    Attributes
    ----------
    pose : UncertainPose
        ``T_a_b`` and its 6x6 covariance (a-priori if the inputs had covariances, else
        a-posteriori, i.e. scaled by ``sigma0**2``).
    point_ids : tuple of str
    residuals : (n, 3) array
        ``p_a - T_a_b p_b`` per common point (mm).
    rms : float
        RMS residual distance (mm).
    sigma0 : float
        A-posteriori standard deviation of unit weight (NaN if dof = 0).
    dof : int
    closed_form : (4, 4) array
        The closed-form (Kabsch) starting value.
    nfev : int
    solver_status : int
        ``least_squares``' status (> 0 converged; a result exists only then, so ``success`` is
        always True and ``status`` ``"converged"``).
    message : str
    """

    pose: UncertainPose
    point_ids: tuple[str, ...]
    residuals: Array
    rms: float
    sigma0: float
    dof: int
    closed_form: Array
    nfev: int
    solver_status: int
    message: str

    @property
    def T_a_b(self) -> Array:
        return self.pose.T


@dataclass(frozen=True)
class _RigidObjective:
    """Whitened residuals ``L_i^T (p_a_i - (Exp(x_theta) R0 p_b_i + t0 + x_t))`` and their Jacobian (eq. 6).

    ``x = (dtheta, dt)`` perturbs the closed-form start ``(R0, t0)`` as in
    :mod:`aimmcal.metrology.uncertain`; ``Wt`` ``(n, 3, 3)`` holds the whitening ``L_i^T``.
    """

    pa: Array
    pb: Array
    R0: Array
    t0: Array
    Wt: Array

    def model(self, x: Array) -> tuple[Array, Array, Array]:
        """``R``, ``t`` and the rotated points ``pb Rᵀ`` at ``x``."""
        R = _exp(x[:3]) @ self.R0
        return R, self.t0 + x[3:], self.pb @ R.T

    def residuals(self, x: Array) -> Array:
        _, t, q = self.model(x)
        e = self.pa - q - t
        return np.einsum("nij,nj->ni", self.Wt, e).ravel()

    def jacobian(self, x: Array) -> Array:
        _, _, q = self.model(x)
        n = q.shape[0]
        Jl = left_jacobian_so3(x[:3])
        J = np.zeros((n, 3, 6))
        J[:, :, :3] = np.einsum("nij,njk,kl->nil", self.Wt, skew(q), Jl)
        J[:, :, 3:] = -self.Wt
        return J.reshape(3 * n, 6)


def _point_covariances(A: PointSet, B: PointSet, reference_exact: bool) -> tuple[Array, Array, bool]:
    """Per-point covariances ``(C_a, C_b)`` of the two sets (zeros where absent) and whether any exist."""
    n = len(A.ids)
    have_cov = A.covariances is not None or B.covariances is not None
    Ca = np.zeros((n, 3, 3)) if (A.covariances is None or reference_exact) else A.covariances
    Cb = np.zeros((n, 3, 3)) if B.covariances is None else B.covariances
    if reference_exact and B.covariances is None:
        raise DataError("reference_exact=True needs covariances for the points of b", source="station_transfer")
    return Ca, Cb, have_cov


def _combined_whitening(Ca: Array, Cb: Array, R0: Array, have_cov: bool) -> Array:
    """``L_i^T`` of ``W_i = (C_a_i + R0 C_b_i R0^T)^-1`` (identity without covariances)."""
    if not have_cov:
        return np.broadcast_to(np.eye(3), (Ca.shape[0], 3, 3))
    C = Ca + R0 @ Cb @ R0.T
    if (np.linalg.eigvalsh(C)[:, 0] <= 0).any():
        raise DataError("combined covariance of a common point is singular", source="station_transfer")
    return _whitening(C)


def _estimate_jacobian(pb: Array, R: Array, Wt: Array) -> Array:
    """Whitened Jacobian blocks ``(n, 3, 6)`` in the tangent at the estimate (``x = 0`` about ``R``)."""
    q = pb @ R.T
    Jb = np.zeros((pb.shape[0], 3, 6))
    Jb[:, :, :3] = Wt @ skew(q)
    Jb[:, :, 3:] = -Wt
    return Jb


def _transfer_covariance(
    Jb: Array,
    Wt: Array,
    R: Array,
    sigma0: float,
    have_cov: bool,
    joint_covariance_a: ArrayLike | None,
    joint_covariance_b: ArrayLike | None,
) -> Array:
    """6x6 covariance of ``T_a_b``: ``N^-1`` (a priori), ``sigma0^2 N^-1`` (no covariances) or the
    sandwich rule ``K Ce K^T`` with the joint covariances, ``K = N^-1 J^T blockdiag(L_i^T)``."""
    n = Jb.shape[0]
    J = Jb.reshape(3 * n, 6)
    N = J.T @ J
    if np.linalg.cond(N) > 1e14:
        raise DataError("common points are degenerate (collinear): transform undetermined", source="station_transfer")
    Ninv = np.linalg.inv(N)
    if joint_covariance_a is not None or joint_covariance_b is not None:
        # Ce = Ca + Rb Cb Rb^T; K (d delta / d e up to a sign) held as per-point (6, 3) blocks K_i: linear in n.
        K = Ninv @ (np.swapaxes(Jb, 1, 2) @ Wt)
        cov = np.zeros((6, 6))
        if joint_covariance_a is not None:
            cov += _sandwich(K, _check_joint(joint_covariance_a, n, "joint_covariance_a"))
        if joint_covariance_b is not None:
            cov += _sandwich(K @ R, _check_joint(joint_covariance_b, n, "joint_covariance_b"))
        return cov
    if have_cov:
        return Ninv
    return Ninv * sigma0**2


def station_transfer(
    a: PointSet,
    b: PointSet,
    *,
    ids: Sequence[str] | None = None,
    reference_exact: bool = False,
    joint_covariance_a: ArrayLike | None = None,
    joint_covariance_b: ArrayLike | None = None,
    max_nfev: int = 50,
) -> StationTransfer:
    """Rigid transform ``T_a_b`` from common points (eq. 6): closed form, then weighted refinement.

    Minimises ``sum_i r_i^T W_i r_i`` with ``r_i = p_a_i - (R p_b_i + t)`` and
    ``W_i = (C_a_i + R C_b_i R^T)^-1`` (errors in both sets), or ``(R C_b_i R^T)^-1`` with
    ``reference_exact=True`` (frame a taken as the error-free reference). Without covariances all
    weights are equal and the result is the Kabsch solution.

    Parameters
    ----------
    a, b : PointSet
        The common points in frames a and b (mm).
    ids : sequence of str, optional
        Which common points to use (e.g. the registration half); default: all, which must match.
    reference_exact : bool
        Weight by the covariance of ``b`` only.
    joint_covariance_a, joint_covariance_b : (3n, 3n) array_like or JointPointCovariance, optional
        Full covariances of the used points (order of ``ids``) when they are correlated (e.g. all
        measured by one tracker network). Used to propagate the transform's covariance by the
        sandwich rule; the weights stay the per-point blocks. A :class:`JointPointCovariance`
        (block-diagonal + low rank) keeps the cost linear in ``n``; a dense matrix costs ``O(n^2)``.
    max_nfev : int

    Returns
    -------
    StationTransfer

    Raises
    ------
    DataError
        Mismatched ids, fewer than 3 points, collinear points, bad covariances.
    """
    use = match_ids(a, b, ids)
    n = len(use)
    if n < 3:
        raise DataError(f"station transfer needs >= 3 common points, got {n}", source="station_transfer")
    A, B = a.select(use), b.select(use)
    Ca, Cb, have_cov = _point_covariances(A, B, reference_exact)
    fit0 = fit_rigid(A.points, B.points, 1.0 / np.einsum("nii->n", Ca + Cb) if have_cov else None)
    R0, t0 = fit0.T_a_b[:3, :3], fit0.T_a_b[:3, 3]
    Wt = _combined_whitening(Ca, Cb, R0, have_cov)
    obj = _RigidObjective(A.points, B.points, R0, t0, Wt)
    with single_blas_thread():
        res = lm(obj.residuals, np.zeros(6), obj.jacobian, xtol=1e-14, ftol=1e-14, max_nfev=max_nfev)
    res.require(source="station transfer did not converge")
    R, t, _ = obj.model(res.x)
    T = homogeneous(R, t)
    r = obj.residuals(res.x)
    dof = 3 * n - 6
    sigma0 = float(np.sqrt(r @ r / dof)) if dof > 0 else float("nan")
    with single_blas_thread():
        cov = _transfer_covariance(
            _estimate_jacobian(B.points, R, Wt), Wt, R, sigma0, have_cov, joint_covariance_a, joint_covariance_b
        )
    e = A.points - apply(T, B.points)
    return StationTransfer(
        pose=UncertainPose(T, cov),
        point_ids=use,
        residuals=e,
        rms=float(np.sqrt((e**2).sum(axis=1).mean())),
        sigma0=sigma0,
        dof=dof,
        closed_form=fit0.T_a_b,
        nfev=int(res.nfev),
        solver_status=int(res.solver_status),
        message=str(res.message),
    )


def transfer_errors(T_a_b: ArrayLike, a: PointSet, b: PointSet, ids: Sequence[str] | None = None) -> Array:
    """Hold-out validation: per-point error vectors ``p_a - T_a_b p_b`` (mm), ``(n, 3)``.

    Use points that were *not* used to estimate ``T_a_b``; ``np.linalg.norm(..., axis=1)`` gives the
    absolute position errors (the paper's Fig. 12).
    """
    use = match_ids(a, b, ids)
    T = check_transform(T_a_b, "T_a_b")
    return a.select(use).points - apply(T, b.select(use).points)
