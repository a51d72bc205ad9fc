"""Station transfer: rigid transforms between observation stations from common points (eq. 6).

``{}^A Q_i = {}^A_B R {}^B Q_i + {}^A_B t``. The closed form (weighted Kabsch,
:func:`aimmcal.registration.fit_rigid`) starts a weighted least-squares refinement with an
analytic Jacobian; the result carries the 6x6 covariance of the transform.

Pose uncertainty convention (used by every :class:`UncertainPose` in aimmcal.metrology): a pose
``T_a_b = [R | t]`` is perturbed as ``R = Exp(dtheta) R_hat``, ``t = t_hat + dt`` with
``delta = (dtheta_x, dtheta_y, dtheta_z, dt_x, dt_y, dt_z)``, both parts in frame ``a`` (rad, mm).
So the translation block of the covariance is directly the covariance (mm^2) of the origin of
``b`` in ``a``, and the rotation block that of a small rotation about ``a``'s axes (rad^2).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from aimmcal._threads import single_blas_thread
from aimmcal.errors import DataError, IdentificationError
from aimmcal.metrology._minpack import lm
from aimmcal.registration import fit_rigid
from aimmcal.transforms import Array, apply, check_points, check_transform, homogeneous, invert, skew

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

#: Order of the 6 pose-perturbation parameters (rad, rad, rad, mm, mm, mm).
POSE_PARAMETER_NAMES = ("rx", "ry", "rz", "tx", "ty", "tz")

#: Condition number of the joint adjustment's normal matrix above which it is refused as singular.
_SINGULAR_CONDITION = 1e15


def left_jacobian_so3(theta: ArrayLike) -> Array:
    """Left Jacobian of SO(3), ``(..., 3, 3)`` for rotation vectors ``(..., 3)`` (rad).

    ``d/dtheta [Exp(theta) q] = -[Exp(theta) q]_x J_l(theta)``;
    ``J_l = I + (1 - cos a)/a^2 [theta]_x + (a - sin a)/a^3 [theta]_x^2``, with series near 0.
    """
    th = np.asarray(theta, dtype=float)
    a = np.linalg.norm(th, axis=-1)[..., None, None]
    K = skew(th)
    small = a < 1e-4
    a_safe = np.where(small, 1.0, a)
    c1 = np.where(small, 0.5 - a**2 / 24.0, (1.0 - np.cos(a_safe)) / a_safe**2)
    c2 = np.where(small, 1.0 / 6.0 - a**2 / 120.0, (a_safe - np.sin(a_safe)) / a_safe**3)
    return np.eye(3) + c1 * K + c2 * (K @ K)


def _exp(theta: Array) -> Array:
    return Rotation.from_rotvec(np.asarray(theta, dtype=float).reshape(-1, 3)).as_matrix().reshape(theta.shape + (3,))


@dataclass(frozen=True)
class JointPointCovariance:
    """The ``(3k, 3k)`` covariance of ``k`` correlated points, kept in linear memory.

    ``C = blockdiag(blocks) + F core F^T`` with ``F = factor.reshape(3k, r)``: each point's own
    part plus a rank-``r`` coupling through ``r`` shared parameters (e.g. the tracker parameters
    of a self-calibrated station, :meth:`~aimmcal.metrology.multilateration.NetworkSolution.joint_point_covariance_factors`,
    or the station poses of a joint adjustment). ``C_ij = delta_ij B_i + F_i core F_j^T``.

    Attributes
    ----------
    blocks : (k, 3, 3) array
        Per-point part (mm^2), symmetric.
    factor : (k, 3, r) array
        Sensitivity of each point to the shared parameters (mm per parameter unit).
    core : (r, r) array
        Covariance of the shared parameters, symmetric.
    """

    blocks: Array
    factor: Array
    core: Array

    def __post_init__(self) -> None:
        B = np.asarray(self.blocks, dtype=float)
        F = np.asarray(self.factor, dtype=float)
        core = np.asarray(self.core, dtype=float)
        k = B.shape[0] if B.ndim == 3 else -1
        r = core.shape[0] if core.ndim == 2 else -1
        if B.shape != (k, 3, 3) or F.shape != (k, 3, r) or core.shape != (r, r):
            raise DataError(
                f"expected blocks (k, 3, 3), factor (k, 3, r), core (r, r), got {B.shape}, {F.shape}, {core.shape}",
                source="JointPointCovariance",
            )
        if not (np.isfinite(B).all() and np.isfinite(F).all() and np.isfinite(core).all()):
            raise DataError("blocks, factor and core must be finite", source="JointPointCovariance")
        object.__setattr__(self, "blocks", 0.5 * (B + np.swapaxes(B, 1, 2)))
        object.__setattr__(self, "factor", F)
        object.__setattr__(self, "core", 0.5 * (core + core.T))

    @property
    def n_points(self) -> int:
        return int(self.blocks.shape[0])

    def point_blocks(self) -> Array:
        """The diagonal ``(k, 3, 3)`` blocks of ``C``: each point's marginal covariance (mm^2)."""
        C = self.blocks + self.factor @ self.core @ np.swapaxes(self.factor, 1, 2)
        return 0.5 * (C + np.swapaxes(C, 1, 2))

    def to_dense(self) -> Array:
        """The full ``(3k, 3k)`` matrix (quadratic memory: for small ``k`` or checks)."""
        k = self.n_points
        F = self.factor.reshape(3 * k, -1)
        C = (F @ self.core @ F.T).reshape(k, 3, k, 3)
        C[np.arange(k), :, np.arange(k), :] += self.blocks
        C = C.reshape(3 * k, 3 * k)
        return 0.5 * (C + C.T)

    def select(self, index: ArrayLike) -> JointPointCovariance:
        """The covariance of the points ``index`` (integer array), in that order."""
        idx = np.asarray(index, dtype=np.intp)
        return JointPointCovariance(self.blocks[idx], self.factor[idx], self.core)

    def rotated(self, R: ArrayLike) -> JointPointCovariance:
        """Covariance of ``R p_i`` for every point: ``Rb C Rb^T`` with ``Rb = blockdiag(R, ..., R)``."""
        R = np.asarray(R, dtype=float)
        return JointPointCovariance(R @ self.blocks @ R.T, np.einsum("ab,kbr->kar", R, self.factor), self.core)

    def plus_low_rank(self, factor: ArrayLike, core: ArrayLike) -> JointPointCovariance:
        """``C + F2 core2 F2^T`` for an independent term, ``factor`` ``(k, 3, r2)``, ``core`` ``(r2, r2)``."""
        F2 = np.asarray(factor, dtype=float)
        c2 = np.asarray(core, dtype=float)
        r1, r2 = self.core.shape[0], c2.shape[0]
        core_all = np.zeros((r1 + r2, r1 + r2))
        core_all[:r1, :r1] = self.core
        core_all[r1:, r1:] = c2
        return JointPointCovariance(self.blocks, np.concatenate([self.factor, F2], axis=2), core_all)

    def sandwich(self, K: ArrayLike) -> Array:
        """``K C K^T`` ``(d, d)`` for ``K = [K_1 ... K_k]`` given as blocks ``(k, d, 3)``; linear in ``k``."""
        Kb = np.asarray(K, dtype=float)
        KF = np.einsum("kda,kar->dr", Kb, self.factor)
        C = np.einsum("kda,kab,keb->de", Kb, self.blocks, Kb, optimize=True) + KF @ self.core @ KF.T
        return 0.5 * (C + C.T)


def _sandwich(K: Array, C: Array | JointPointCovariance) -> Array:
    """``K C K^T`` for ``K`` as blocks ``(k, d, 3)`` and ``C`` dense ``(3k, 3k)`` or structured."""
    if isinstance(C, JointPointCovariance):
        return C.sandwich(K)
    Kf = np.swapaxes(K, 0, 1).reshape(K.shape[1], -1)  # (d, 3k)
    return Kf @ C @ Kf.T


def _rotate_dense(C: Array, R: Array) -> Array:
    """``Rb C Rb^T`` for ``Rb = blockdiag(R, ..., R)`` and ``C`` ``(3k, 3k)``, without forming ``Rb``."""
    k = C.shape[0] // 3
    C4 = C.reshape(k, 3, k, 3)
    return np.einsum("ab,ibjc,dc->iajd", R, C4, R, optimize=True).reshape(3 * k, 3 * k)


@dataclass(frozen=True)
class UncertainPose:
    """A rigid transform ``T_a_b`` with the 6x6 covariance of its perturbation (module docstring).

    Attributes
    ----------
    T : (4, 4) array
        Pose of frame b in frame a (mm).
    covariance : (6, 6) array
        Covariance of ``(dtheta, dt)`` in frame a (rad^2, rad mm, mm^2).
    """

    T: Array
    covariance: Array

    def __post_init__(self) -> None:
        T = check_transform(self.T, "UncertainPose.T")
        C = np.asarray(self.covariance, dtype=float)
        if T.shape != (4, 4) or C.shape != (6, 6) or not np.isfinite(C).all():
            raise DataError(f"expected T (4, 4) and finite covariance (6, 6), got {T.shape}, {C.shape}", source="UncertainPose")
        object.__setattr__(self, "T", T)
        object.__setattr__(self, "covariance", 0.5 * (C + C.T))

    def compose(self, other: UncertainPose) -> UncertainPose:
        """``T_a_c = T_a_b T_b_c`` with first-order covariance, the two poses independent."""
        R1, t2 = self.T[:3, :3], other.T[:3, 3]
        J1 = np.eye(6)
        J1[3:, :3] = -skew(R1 @ t2)
        J2 = np.zeros((6, 6))
        J2[:3, :3] = R1
        J2[3:, 3:] = R1
        C = J1 @ self.covariance @ J1.T + J2 @ other.covariance @ J2.T
        return UncertainPose(self.T @ other.T, C)

    def inverse(self) -> UncertainPose:
        """``T_b_a`` with its covariance (perturbation then in frame b)."""
        R, t = self.T[:3, :3], self.T[:3, 3]
        J = np.zeros((6, 6))
        J[:3, :3] = -R.T
        J[3:, :3] = -R.T @ skew(t)
        J[3:, 3:] = -R.T
        return UncertainPose(invert(self.T), J @ self.covariance @ J.T)

    def point_jacobian(self, points: ArrayLike) -> Array:
        """``d p_a / d delta`` ``(..., 3, 6)`` for ``p_a = T p_b``, points ``(..., 3)`` in frame b."""
        q = np.einsum("ij,...j->...i", self.T[:3, :3], np.asarray(points, dtype=float))
        J = np.zeros(q.shape[:-1] + (3, 6))
        J[..., :3] = -skew(q)
        J[..., 3:] = np.eye(3)
        return J

    def transform_points(self, points: ArrayLike, covariances: ArrayLike | None = None) -> tuple[Array, Array]:
        """Points ``(..., 3)`` of frame b into frame a, with ``(..., 3, 3)`` covariances (mm^2).

        Includes this pose's uncertainty (each point separately; see :meth:`transform_points_joint`)
        plus ``R C_b R^T`` for the points' own covariances if given.
        """
        p = check_points(points, "points")
        J = self.point_jacobian(p)
        C = J @ self.covariance @ np.swapaxes(J, -1, -2)
        if covariances is not None:
            R = self.T[:3, :3]
            C = C + R @ np.asarray(covariances, dtype=float) @ R.T
        return apply(self.T, p), C

    def transform_points_joint(
        self, points: ArrayLike, joint_covariance: ArrayLike | JointPointCovariance | None = None
    ) -> tuple[Array, Array | JointPointCovariance]:
        """Points ``(k, 3)`` into frame a with their joint covariance (mm^2).

        ``C_a = J C_pose J^T + Rb C_b Rb^T`` (``J`` = :meth:`point_jacobian`, ``Rb`` = blockdiag(R)).
        A dense ``(3k, 3k)`` ``joint_covariance`` (or none) gives a dense ``(3k, 3k)`` result; a
        :class:`JointPointCovariance` gives one (the pose adds a rank-6 term), in linear memory.
        """
        p = check_points(points, "points").reshape(-1, 3)
        k = p.shape[0]
        Jb = self.point_jacobian(p)
        if isinstance(joint_covariance, JointPointCovariance):
            if joint_covariance.n_points != k:
                raise DataError(
                    f"joint covariance holds {joint_covariance.n_points} points, expected {k}", source="transform_points_joint"
                )
            return apply(self.T, p), joint_covariance.rotated(self.T[:3, :3]).plus_low_rank(Jb, self.covariance)
        J = Jb.reshape(3 * k, 6)
        C = J @ self.covariance @ J.T
        if joint_covariance is not None:
            C = C + _rotate_dense(_check_joint(joint_covariance, k, "joint_covariance"), self.T[:3, :3])
        return apply(self.T, p), C


@dataclass(frozen=True)
class PointSet:
    """Named points measured in one frame, with optional per-point covariances.

    Attributes
    ----------
    ids : tuple of str, length n, unique
    points : (n, 3) array
        Coordinates (mm).
    covariances : (n, 3, 3) array or None
        Per-point covariance (mm^2), symmetric positive definite. ``None``: unknown (equal weights,
        a-posteriori covariances downstream).
    frame : str
        Name of the frame, for messages.
    """

    ids: tuple[str, ...]
    points: Array
    covariances: Array | None = None
    frame: str = ""

    def __post_init__(self) -> None:
        src = f"point set {self.frame}".strip()
        ids = tuple(str(i) for i in self.ids)
        p = np.asarray(self.points, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] != len(ids):
            raise DataError(f"expected points ({len(ids)}, 3) matching the ids, got {p.shape}", source=src)
        bad = ~np.isfinite(p).all(axis=1)
        if bad.any():
            i = int(np.argmax(bad))
            raise DataError(f"point {ids[i]}: non-finite coordinate {p[i].tolist()}", source=src)
        seen: dict[str, int] = {}
        for i, v in enumerate(ids):
            if v in seen:
                raise DataError(f"duplicate point id {v!r} at rows {seen[v]} and {i}", source=src)
            seen[v] = i
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "points", p)
        if self.covariances is not None:
            C = np.asarray(self.covariances, dtype=float)
            if C.shape != (len(ids), 3, 3) or not np.isfinite(C).all():
                raise DataError(f"covariances must be finite ({len(ids)}, 3, 3), got {C.shape}", source=src)
            ev = np.linalg.eigvalsh(0.5 * (C + np.swapaxes(C, 1, 2)))
            bad = ev[:, 0] <= 0
            if bad.any():
                i = int(np.argmax(bad))
                raise DataError(f"point {ids[i]}: covariance is not positive definite", source=src)
            object.__setattr__(self, "covariances", C)

    def select(self, ids: Sequence[str]) -> PointSet:
        """The given points, in that order (unknown ids raise DataError)."""
        lookup = {v: i for i, v in enumerate(self.ids)}
        missing = [i for i in ids if i not in lookup]
        if missing:
            raise DataError(f"point ids not measured: {missing[:5]}", source=f"point set {self.frame}".strip())
        idx = [lookup[i] for i in ids]
        C = None if self.covariances is None else self.covariances[idx]
        return PointSet(tuple(ids), self.points[idx], C, self.frame)


def match_ids(a: PointSet, b: PointSet, ids: Sequence[str] | None = None) -> tuple[str, ...]:
    """The common point ids to use for a transfer between ``a`` and ``b``.

    With ``ids=None`` both sets must hold exactly the same ids (order free); otherwise every id in
    ``ids`` must be in both. Mismatches raise :class:`DataError` listing the offending ids.
    """
    name_a, name_b = a.frame or "a", b.frame or "b"
    in_a, in_b = set(a.ids), set(b.ids)
    if ids is None:
        only_a = [i for i in a.ids if i not in in_b]
        only_b = [i for i in b.ids if i not in in_a]
        if only_a or only_b:
            raise DataError(
                f"point ids differ between stations: only in {name_a}: {only_a[:5]}, only in {name_b}: {only_b[:5]}"
                " (pass ids= to use the common subset)",
                source="match_ids",
            )
        return a.ids
    ids = tuple(str(i) for i in ids)
    for have, name in ((in_a, name_a), (in_b, name_b)):
        missing = [i for i in ids if i not in have]
        if missing:
            raise DataError(f"point ids not measured by station {name}: {missing[:5]}", source="match_ids")
    if len(set(ids)) != len(ids):
        raise DataError("ids contain duplicates", source="match_ids")
    return ids


@dataclass(frozen=True)
class StationTransfer:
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
    nfev, status : int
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
    status: int
    message: str

    @property
    def T_a_b(self) -> Array:
        return self.pose.T


def _whitening(C: Array) -> Array:
    """``L^T`` with ``L L^T = C^-1`` for ``(n, 3, 3)`` covariances: ``r_w = L^T r``."""
    Cinv = np.linalg.inv(C)
    L = np.linalg.cholesky(0.5 * (Cinv + np.swapaxes(Cinv, 1, 2)))
    return np.swapaxes(L, 1, 2)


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
    have_cov = A.covariances is not None or B.covariances is not None
    Ca = np.zeros((n, 3, 3)) if (A.covariances is None or reference_exact) else A.covariances
    Cb = np.zeros((n, 3, 3)) if B.covariances is None else B.covariances
    if reference_exact and B.covariances is None:
        raise DataError("reference_exact=True needs covariances for the points of b", source="station_transfer")
    weights = None
    if have_cov:
        weights = 1.0 / np.einsum("nii->n", Ca + Cb)
    fit0 = fit_rigid(A.points, B.points, weights)
    R0, t0 = fit0.T_a_b[:3, :3], fit0.T_a_b[:3, 3]
    if have_cov:
        C = Ca + R0 @ Cb @ R0.T
        if (np.linalg.eigvalsh(C)[:, 0] <= 0).any():
            raise DataError("combined covariance of a common point is singular", source="station_transfer")
        Wt = _whitening(C)
    else:
        Wt = np.broadcast_to(np.eye(3), (n, 3, 3))
    pa, pb = A.points, B.points

    last: list = [None, None]  # the solver asks for the residuals and the Jacobian at the same x in turn

    def model(x: Array) -> tuple[Array, Array, Array]:
        """``R``, ``t`` and the rotated points ``pb Rᵀ`` at ``x`` (evaluated once per x)."""
        key = x.tobytes()
        if last[0] != key:
            R = _exp(x[:3]) @ R0
            last[0], last[1] = key, (R, t0 + x[3:], pb @ R.T)
        return last[1]

    def fun(x: Array) -> Array:
        _, t, q = model(x)
        e = pa - q - t
        return np.einsum("nij,nj->ni", Wt, e).ravel()

    def jac(x: Array) -> Array:
        _, _, q = model(x)
        Jl = left_jacobian_so3(x[:3])
        J = np.zeros((n, 3, 6))
        J[:, :, :3] = np.einsum("nij,njk,kl->nil", Wt, skew(q), Jl)
        J[:, :, 3:] = -Wt
        return J.reshape(3 * n, 6)

    with single_blas_thread():
        res = lm(fun, np.zeros(6), jac, xtol=1e-14, ftol=1e-14, max_nfev=max_nfev)
    if res.status <= 0:
        raise IdentificationError(f"station transfer did not converge: {res.message}")
    R, t, _ = model(res.x)
    T = homogeneous(R, t)
    # Covariance in the tangent at the estimate (x = 0 about R_hat).
    q = pb @ R.T
    Jb = np.zeros((n, 3, 6))
    Jb[:, :, :3] = Wt @ skew(q)
    Jb[:, :, 3:] = -Wt
    J = Jb.reshape(3 * n, 6)
    r = fun(res.x)
    dof = 3 * n - 6
    sigma0 = float(np.sqrt(r @ r / dof)) if dof > 0 else float("nan")
    with single_blas_thread():
        N = J.T @ J
        if np.linalg.cond(N) > 1e14:
            raise DataError("common points are degenerate (collinear): transform undetermined", source="station_transfer")
        Ninv = np.linalg.inv(N)
        if joint_covariance_a is not None or joint_covariance_b is not None:
            # Sandwich rule cov = K Ce K^T, Ce = Ca + Rb Cb Rb^T, K = N^-1 J^T blockdiag(L_i^T)
            # (d delta / d e up to a sign), held as per-point (6, 3) blocks K_i: linear in n.
            K = Ninv @ (np.swapaxes(Jb, 1, 2) @ Wt)
            cov = np.zeros((6, 6))
            if joint_covariance_a is not None:
                cov += _sandwich(K, _check_joint(joint_covariance_a, n, "joint_covariance_a"))
            if joint_covariance_b is not None:
                cov += _sandwich(K @ R, _check_joint(joint_covariance_b, n, "joint_covariance_b"))
        elif have_cov:
            cov = Ninv
        else:
            cov = Ninv * sigma0**2
    e = pa - apply(T, pb)
    return StationTransfer(
        pose=UncertainPose(T, cov),
        point_ids=use,
        residuals=e,
        rms=float(np.sqrt((e**2).sum(axis=1).mean())),
        sigma0=sigma0,
        dof=dof,
        closed_form=fit0.T_a_b,
        nfev=int(res.nfev),
        status=int(res.status),
        message=str(res.message),
    )


def _check_joint(C: ArrayLike | JointPointCovariance, n: int, name: str) -> Array | JointPointCovariance:
    if isinstance(C, JointPointCovariance):
        if C.n_points != n:
            raise DataError(f"expected the joint covariance of {n} points, got {C.n_points}", source=name)
        return C
    C = np.asarray(C, dtype=float)
    if C.shape != (3 * n, 3 * n) or not np.isfinite(C).all():
        raise DataError(f"expected a finite ({3 * n}, {3 * n}) covariance, got {C.shape}", source=name)
    return C


def transfer_errors(T_a_b: ArrayLike, a: PointSet, b: PointSet, ids: Sequence[str] | None = None) -> Array:
    """Hold-out validation: per-point error vectors ``p_a - T_a_b p_b`` (mm), ``(n, 3)``.

    Use points that were *not* used to estimate ``T_a_b``; ``np.linalg.norm(..., axis=1)`` gives the
    absolute position errors (the paper's Fig. 12).
    """
    use = match_ids(a, b, ids)
    T = check_transform(T_a_b, "T_a_b")
    return a.select(use).points - apply(T, b.select(use).points)


@dataclass(frozen=True)
class StationAdjustment:
    """Result of :func:`adjust_stations`: all stations and points in the reference frame.

    Attributes
    ----------
    reference : str
    poses : dict str -> UncertainPose
        ``T_reference_station`` for each station (identity with zero covariance for the reference).
    point_ids : tuple of str
    points : (n, 3) array
        Adjusted point positions in the reference frame (mm).
    point_covariances : (n, 3, 3) array
    residuals : dict str -> (n_s, 3) array
        Per station, ``p_s - T_ref_s^-1 X`` in the station frame (mm), in the order of its point set.
    sigma0 : float
    dof : int
    station_covariance : (6 (s-1), 6 (s-1)) array
        Joint covariance of the non-reference stations' pose perturbations (order of ``poses``
        minus the reference; each pose's 6x6 block is its ``UncertainPose.covariance``).
    point_joint_covariance : JointPointCovariance
        Joint covariance of all points (mm^2) in linear memory: per-point blocks plus the coupling
        through the station poses (Schur complement of the normal equations).
    nfev, status : int

    The full covariance of stations and points is :attr:`covariance` (dense, quadratic memory).
    """

    reference: str
    poses: dict[str, UncertainPose]
    point_ids: tuple[str, ...]
    points: Array
    point_covariances: Array
    residuals: dict[str, Array]
    sigma0: float
    dof: int
    station_covariance: Array
    point_joint_covariance: JointPointCovariance
    nfev: int
    status: int
    _station_factor: Array = field(repr=False)

    @property
    def covariance(self) -> Array:
        """Full ``(6 (s-1) + 3n)`` square covariance, stations then points (dense: small networks).

        ``[[M S^-1 M^T, -M S^-1 G^T], [-G S^-1 M^T, D^-1 + G S^-1 G^T]]`` from the stored factors.
        """
        pj = self.point_joint_covariance
        F = np.concatenate([self._station_factor, pj.factor.reshape(-1, pj.core.shape[0])])
        C = F @ pj.core @ F.T
        p = self._station_factor.shape[0]
        ix = p + 3 * np.arange(pj.n_points)[:, None] + np.arange(3)  # (n, 3) rows of each point
        C[ix[:, :, None], ix[:, None, :]] += pj.blocks
        return C


def adjust_stations(
    stations: Mapping[str, PointSet],
    reference: str,
    *,
    min_common: int = 3,
    max_nfev: int = 100,
    polish_steps: int = 3,
) -> StationAdjustment:
    """Joint adjustment of several observation stations that share points.

    Unknowns: the pose ``T_ref_s`` of every non-reference station (6 each) and every point's
    position in the reference frame (3 each); one 3-vector residual per (station, point) reading,
    ``L^T (R_s^T (X_j - t_s) - q_sj)`` whitened by the reading's covariance (identity if none).
    Starting values chain pairwise closed-form fits outward from the reference.

    Parameters
    ----------
    stations : mapping name -> PointSet
        Each station's points in its own frame; a point id means the same physical point
        everywhere. Each PointSet should carry covariances (else all readings weigh 1/mm^2).
    reference : str
        The station whose frame is the result's frame.
    min_common : int
        Minimum number of points a station must share with the already connected stations.
    max_nfev : int
        Passed to :func:`scipy.optimize.least_squares` (sparse ``lsmr`` trust-region steps).
    polish_steps : int
        Exact Gauss-Newton steps afterwards (Schur complement of the 3x3 point blocks, linear in
        the number of points), since the ``lsmr`` steps are inexact.

    The covariance comes from the same Schur complement: the stations' joint covariance is
    dense (``6 (s-1)`` square), the points' a :class:`JointPointCovariance` (block-diagonal plus
    the coupling through the station poses), so time and memory grow linearly with the points.

    Raises
    ------
    DataError
        Unknown reference, a station not connected by >= ``min_common`` shared points, fewer
        than two stations.
    """
    names = list(stations)
    if reference not in stations:
        raise DataError(f"reference station {reference!r} not among {names}", source="adjust_stations")
    if len(names) < 2:
        raise DataError("need at least two stations", source="adjust_stations")
    # Start values by breadth-first chaining of closed-form fits.
    T0: dict[str, Array] = {reference: np.eye(4)}
    id_sets = {s: set(stations[s].ids) for s in names}
    todo = [s for s in names if s != reference]
    while todo:
        progress = False
        for s in list(todo):
            best = None
            for c in T0:
                common = [i for i in stations[s].ids if i in id_sets[c]]
                if len(common) >= min_common and (best is None or len(common) > len(best[1])):
                    best = (c, common)
            if best is not None:
                c, common = best
                fit = fit_rigid(stations[c].select(common).points, stations[s].select(common).points)
                T0[s] = T0[c] @ fit.T_a_b
                todo.remove(s)
                progress = True
        if not progress:
            raise DataError(
                f"stations {todo} share fewer than {min_common} points with the rest: not connected",
                source="adjust_stations",
            )
    order = [reference] + [s for s in names if s != reference]
    free = order[1:]
    pid: list[str] = []
    seen: set[str] = set()
    for s in order:
        for i in stations[s].ids:
            if i not in seen:
                seen.add(i)
                pid.append(i)
    lookup = {v: j for j, v in enumerate(pid)}
    n, ns = len(pid), len(free)
    st_idx, pt_idx, q, Wl = [], [], [], []
    for k, s in enumerate(order):
        ps = stations[s]
        st_idx.append(np.full(len(ps.ids), k - 1))  # -1 = reference
        pt_idx.append(np.array([lookup[i] for i in ps.ids]))
        q.append(ps.points)
        Wl.append(_whitening(ps.covariances) if ps.covariances is not None else np.broadcast_to(np.eye(3), (len(ps.ids), 3, 3)))
    st = np.concatenate(st_idx)
    pt = np.concatenate(pt_idx)
    Q = np.concatenate(q)
    Wt = np.concatenate(Wl)
    k_obs = Q.shape[0]
    # Start points: mean over stations of T0 q.
    X0 = np.zeros((n, 3))
    cnt = np.bincount(pt, minlength=n)
    for k, s in enumerate(order):
        sel = st == k - 1
        np.add.at(X0, pt[sel], apply(T0[s], Q[sel]))
    X0 /= cnt[:, None]
    R0 = np.stack([T0[s][:3, :3] for s in free])
    t0 = np.stack([T0[s][:3, 3] for s in free])
    p = 6 * ns
    free_obs = st >= 0
    sidx = np.where(free_obs, st, 0)

    def unpack(x: Array) -> tuple[Array, Array, Array]:
        th = x[:p].reshape(ns, 6)
        R = _exp(th[:, :3]) @ R0
        return R, t0 + th[:, 3:], x[p:].reshape(n, 3)

    def fun(x: Array) -> Array:
        R, t, X = unpack(x)
        Rk = np.where(free_obs[:, None, None], R[sidx], np.eye(3))
        tk = np.where(free_obs[:, None], t[sidx], 0.0)
        y = np.einsum("nji,nj->ni", Rk, X[pt] - tk)
        return np.einsum("nij,nj->ni", Wt, y - Q).ravel()

    rows = np.repeat(np.arange(3 * k_obs).reshape(k_obs, 3), 3, axis=1).reshape(k_obs, 3, 3)
    cols_x = (p + 3 * pt[:, None, None] + np.arange(3)[None, None, :]).repeat(3, 1)
    fo = np.flatnonzero(free_obs)
    rows_s = np.repeat(np.arange(3 * k_obs).reshape(k_obs, 3)[fo], 6, axis=1).reshape(-1, 3, 6)
    cols_s = (6 * st[fo, None, None] + np.arange(6)[None, None, :]).repeat(3, 1)
    rr = np.concatenate([rows.ravel(), rows_s.ravel()])
    cc = np.concatenate([cols_x.ravel(), cols_s.ravel()])

    def jac(x: Array) -> sp.csr_matrix:
        R, t, X = unpack(x)
        th = x[:p].reshape(ns, 6)[:, :3]
        Rk = np.where(free_obs[:, None, None], R[sidx], np.eye(3))
        JX = Wt @ np.swapaxes(Rk, 1, 2)  # d/dX
        y = X[pt[fo]] - t[st[fo]]
        Jlm = left_jacobian_so3(-th)[st[fo]]
        R0k = R0[st[fo]]
        Em = _exp(-th)[st[fo]]
        # d/dtheta of R0^T Exp(-theta) y = R0^T [Exp(-theta) y]_x J_l(-theta)
        Jth = np.swapaxes(R0k, 1, 2) @ skew(np.einsum("nij,nj->ni", Em, y)) @ Jlm
        Js = np.concatenate([Wt[fo] @ Jth, -JX[fo]], axis=2)
        vals = np.concatenate([JX.ravel(), Js.ravel()])
        return sp.csr_matrix((vals, (rr, cc)), shape=(3 * k_obs, p + 3 * n))

    x0 = np.concatenate([np.zeros(p), X0.ravel()])
    with single_blas_thread():
        res = least_squares(
            fun,
            x0,
            jac=jac,
            method="trf",
            tr_solver="lsmr",
            x_scale="jac",
            ftol=1e-14,
            xtol=1e-14,
            gtol=None,
            max_nfev=max_nfev,
        )
        if res.status <= 0:
            raise IdentificationError(f"station adjustment did not converge: {res.message}")
        # Polish with exact Gauss-Newton steps (Schur complement; the lsmr trust-region steps are inexact).
        x = res.x
        for _ in range(polish_steps):
            *_, cond, step = _schur_solve(jac(x), p, n, fun(x))
            if not cond <= _SINGULAR_CONDITION:
                break
            x = x + step
            if np.abs(step).max() < 1e-12 * max(1.0, float(np.abs(x).max())):
                break
        cov_s, G, Dinv, cond, _ = _schur_solve(jac(x), p, n)
    if not cond <= _SINGULAR_CONDITION:
        raise IdentificationError(f"station adjustment is singular (condition {cond:.1e})")
    r = fun(x)
    dof = r.size - x0.size
    sigma0 = float(np.sqrt(r @ r / dof)) if dof > 0 else float("nan")
    R, t, X = unpack(x)
    # Re-express the rotation covariance in the tangent at the estimate (x_theta is not 0 there):
    # cov -> M cov M^T with M = blockdiag(J_l(theta_i), I) on the station parameters only.
    th = x[:p].reshape(ns, 6)[:, :3]
    M = np.zeros((ns, 6, 6))
    M[:, :3, :3] = left_jacobian_so3(th)
    M[:, 3:, 3:] = np.eye(3)
    Ms = np.zeros((p, p))
    for i in range(ns):
        Ms[6 * i : 6 * i + 6, 6 * i : 6 * i + 6] = M[i]
    cov_st = Ms @ cov_s @ Ms.T
    poses = {reference: UncertainPose(np.eye(4), np.zeros((6, 6)))}
    for i, s in enumerate(free):
        poses[s] = UncertainPose(homogeneous(R[i], t[i]), cov_st[6 * i : 6 * i + 6, 6 * i : 6 * i + 6])
    joint = JointPointCovariance(Dinv, -G, cov_s)
    resid = {}
    for k, s in enumerate(order):
        sel = st == k - 1
        Tinv = invert(poses[s].T)
        resid[s] = Q[sel] - apply(Tinv, X[pt[sel]])
    return StationAdjustment(
        reference=reference,
        poses=poses,
        point_ids=tuple(pid),
        points=X,
        point_covariances=joint.point_blocks(),
        residuals=resid,
        sigma0=sigma0,
        dof=int(dof),
        station_covariance=cov_st,
        point_joint_covariance=joint,
        nfev=int(res.nfev),
        status=int(res.status),
        _station_factor=Ms,
    )


def _schur_solve(J: sp.spmatrix, p: int, n: int, r: Array | None = None) -> tuple[Array, Array, Array, float, Array | None]:
    """Inverse of the normal matrix ``N = J^T J`` of an adjustment with ``p`` shared parameters
    followed by ``n`` points (3 each) whose blocks of ``N`` are 3x3 (each residual sees one point),
    and with residuals ``r`` the Gauss-Newton step ``N dx = -J^T r``.

    ``N = [[A, B], [B^T, D]]``, ``D = blockdiag(D_i)``; with ``G = D^-1 B^T`` ``(n, 3, p)`` and
    ``S = A - B G``: ``N^-1 = [[S^-1, -S^-1 G^T], [-G S^-1, D^-1 + G S^-1 G^T]]``. Linear in ``n``.
    Returns ``S^-1``, ``G``, ``D^-1``, a condition estimate of ``N`` (the largest eigenvalue of
    ``A`` and the ``D_i`` over the smallest of ``S`` and the ``D_i``: by interlacing a lower bound
    of the exact condition number, close to it) and the step (``None`` without ``r``).
    """
    J = sp.csc_matrix(J)
    Js, Jp = J[:, :p], J[:, p:]
    A = (Js.T @ Js).toarray()
    B = (Js.T @ Jp).toarray()  # (p, 3n)
    Dsp = (Jp.T @ Jp).tocoo()
    D = np.zeros((n, 3, 3))
    np.add.at(D, (Dsp.row // 3, Dsp.row % 3, Dsp.col % 3), Dsp.data)
    ev_d = np.linalg.eigvalsh(D)
    if not ev_d[:, 0].min() > 0:
        return np.zeros((p, p)), np.zeros((n, 3, p)), np.zeros((n, 3, 3)), float("inf"), None
    Dinv = np.linalg.inv(D)
    G = Dinv @ B.T.reshape(n, 3, p)
    S = A - np.einsum("pna,naq->pq", B.reshape(p, n, 3), G)
    S = 0.5 * (S + S.T)
    ev_s = np.linalg.eigvalsh(S)
    lo = min(float(ev_s[0]), float(ev_d[:, 0].min()))
    hi = max(float(np.linalg.eigvalsh(A)[-1]), float(ev_d[:, 2].max()))
    cond = hi / lo if lo > 0 else float("inf")
    if not cond <= _SINGULAR_CONDITION:
        return np.zeros((p, p)), G, Dinv, cond, None
    cov_s = np.linalg.inv(S)
    cov_s = 0.5 * (cov_s + cov_s.T)
    step = None
    if r is not None:
        b_s, b_p = -(Js.T @ r), -(Jp.T @ r).reshape(n, 3)
        dx_s = cov_s @ (b_s - np.einsum("nap,na->p", G, b_p))
        dx_p = np.einsum("nab,nb->na", Dinv, b_p) - G @ dx_s
        step = np.concatenate([dx_s, dx_p.ravel()])
    return cov_s, G, Dinv, cond, step
