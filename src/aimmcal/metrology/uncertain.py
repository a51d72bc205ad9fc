"""Uncertain poses and point sets: the covariance conventions of the metrology package.

Pose uncertainty convention (used by every :class:`UncertainPose` in aimmcal.metrology): a pose
``T_a_b = [R | t]`` is perturbed as ``R = Exp(dtheta) R_hat``, ``t = t_hat + dt`` with
``delta = (dtheta_x, dtheta_y, dtheta_z, dt_x, dt_y, dt_z)``, both parts in frame ``a`` (rad, mm).
So the translation block of the covariance is directly the covariance (mm^2) of the origin of
``b`` in ``a``, and the rotation block that of a small rotation about ``a``'s axes (rad^2).

:class:`PointSet` holds named points of one frame, :class:`JointPointCovariance` the joint
covariance of correlated points in linear memory; :mod:`aimmcal.metrology.transfer` and
:mod:`aimmcal.metrology.adjustment` estimate poses between such sets.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from aimmcal.errors import DataError
from aimmcal.transforms import Array, apply, check_points, check_transform, invert, skew

__all__ = [
    "POSE_PARAMETER_NAMES",
    "JointPointCovariance",
    "PointSet",
    "UncertainPose",
    "left_jacobian_so3",
    "match_ids",
]

#: Order of the 6 pose-perturbation parameters (rad, rad, rad, mm, mm, mm).
POSE_PARAMETER_NAMES = ("rx", "ry", "rz", "tx", "ty", "tz")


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


def _whitening(C: Array) -> Array:
    """``L^T`` with ``L L^T = C^-1`` for ``(n, 3, 3)`` covariances: ``r_w = L^T r``."""
    Cinv = np.linalg.inv(C)
    L = np.linalg.cholesky(0.5 * (Cinv + np.swapaxes(Cinv, 1, 2)))
    return np.swapaxes(L, 1, 2)


def _check_joint(C: ArrayLike | JointPointCovariance, n: int, name: str) -> Array | JointPointCovariance:
    if isinstance(C, JointPointCovariance):
        if C.n_points != n:
            raise DataError(f"expected the joint covariance of {n} points, got {C.n_points}", source=name)
        return C
    C = np.asarray(C, dtype=float)
    if C.shape != (3 * n, 3 * n) or not np.isfinite(C).all():
        raise DataError(f"expected a finite ({3 * n}, {3 * n}) covariance, got {C.shape}", source=name)
    return C
