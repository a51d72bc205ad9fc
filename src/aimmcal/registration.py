"""Rigid point-set registration (Kabsch / Umeyama, optionally weighted).

Given matched points ``p_a`` (frame a) and ``p_b`` (frame b), find ``T_a_b`` minimising
``sum_i w_i |p_a_i - T_a_b · p_b_i|^2`` — the closed form of the paper's eq. (6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.result import Result
from aimmcal.transforms import Array, apply, check_points, homogeneous


@dataclass(frozen=True)
class RigidFit(Result):
    """Result of :func:`fit_rigid` (a closed form: bad input raises, so ``success`` is always True).

    Attributes
    ----------
    T_a_b : (4, 4) array
        Pose of frame b in frame a.
    residuals : (n, 3) array
        ``p_a - T_a_b · p_b`` per point (mm).
    rms : float
        Root-mean-square residual distance (mm).
    """

    T_a_b: Array
    residuals: Array
    rms: float

    @property
    def success(self) -> bool:
        return True

    @property
    def status(self) -> str:
        return "fitted"

    @property
    def message(self) -> str:
        return f"rms residual {self.rms:.3g} mm over {len(self.residuals)} points"


def fit_rigid(p_a: ArrayLike, p_b: ArrayLike, weights: ArrayLike | None = None) -> RigidFit:
    """Closed-form rigid transform from matched points (weighted Kabsch).

    Parameters
    ----------
    p_a, p_b : (n, 3) array_like
        The same ``n >= 3`` physical points in frames a and b (mm); not all collinear.
    weights : (n,) array_like, optional
        Non-negative weights (e.g. inverse variances). Default: equal.

    Returns
    -------
    RigidFit

    Raises
    ------
    DataError
        On shape mismatch, fewer than 3 points, non-finite values, or collinear points.

    Examples
    --------
    >>> pb = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> fit = fit_rigid(pb + [1, 2, 3], pb)
    >>> np.round(fit.T_a_b[:3, 3], 12)
    array([1., 2., 3.])
    """
    pa = check_points(p_a, "p_a")
    pb = check_points(p_b, "p_b")
    if pa.ndim != 2 or pa.shape != pb.shape:
        raise DataError(f"p_a {pa.shape} and p_b {pb.shape} must both be (n, 3)", source="fit_rigid")
    n = pa.shape[0]
    if n < 3:
        raise DataError(f"need at least 3 common points, got {n}", source="fit_rigid")
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (n,) or not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
        raise DataError("weights must be n finite non-negative numbers, not all zero", source="fit_rigid")
    w = w / w.sum()
    ca = w @ pa
    cb = w @ pb
    A = pa - ca
    B = pb - cb
    H = (B * w[:, None]).T @ A
    U, S, Vt = np.linalg.svd(H)
    spread = np.sqrt(max((w @ (B**2).sum(axis=1)), 1e-300))
    if S[1] <= 1e-9 * spread**2:
        raise DataError("points are collinear: the rotation about their line is undetermined", source="fit_rigid")
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    t = ca - R @ cb
    T = homogeneous(R, t)
    res = pa - apply(T, pb)
    return RigidFit(T_a_b=T, residuals=res, rms=float(np.sqrt((res**2).sum(axis=1).mean())))
