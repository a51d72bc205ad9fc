"""Sampling of measurement configurations within joint limits, away from singularities."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.kinematics.fk import chain_transform, joint_jacobian
from aimmcal.kinematics.model import KinematicModel
from aimmcal.transforms import Array


def singular_margin(model: KinematicModel, q: ArrayLike, *, length_scale_mm: float = 1000.0) -> Array:
    """Smallest singular value of the geometric Jacobian with lengths scaled by ``length_scale_mm``.

    Near 0 at a singular configuration (stretched elbow, wrist with q5 ≈ 0, wrist centre on the
    joint-1 axis). Shape ``(...)``.
    """
    _, J = joint_jacobian(model, q)
    J = J.copy()
    J[..., :3, :] /= length_scale_mm
    return np.linalg.svd(J, compute_uv=False)[..., -1]


def sample_configurations(
    model: KinematicModel,
    n: int,
    rng: np.random.Generator,
    *,
    limits: ArrayLike | None = None,
    min_singular: float = 0.05,
    min_flange_height_mm: float = 0.0,
    min_radius_mm: float = 500.0,
    max_draws: int = 200,
) -> Array:
    """``n`` joint configurations drawn uniformly within limits, rejecting poor ones.

    A configuration is kept when the scaled Jacobian's smallest singular value is at least
    ``min_singular`` (see :func:`singular_margin`), the flange is at least
    ``min_flange_height_mm`` above the base's xy-plane, and at least ``min_radius_mm`` away
    from the joint-1 axis (no reaching through the platform).

    Parameters
    ----------
    model : KinematicModel
    n : int
    rng : numpy.random.Generator
    limits : (n_joints, 2) array_like, optional
        Sampling ranges (rad), default the model's joint limits (clipped to them).

    Returns
    -------
    (n, n_joints) array

    Raises
    ------
    DataError
        If too few configurations pass after ``max_draws`` rounds.
    """
    if n < 1:
        raise DataError(f"n must be >= 1, got {n}", source="sample_configurations")
    lim = model.joint_limits if limits is None else np.asarray(limits, dtype=float)
    if lim.shape != (model.n_joints, 2):
        raise DataError(f"limits must be ({model.n_joints}, 2), got {lim.shape}", source="sample_configurations")
    lo = np.maximum(lim[:, 0], model.joint_limits[:, 0])
    hi = np.minimum(lim[:, 1], model.joint_limits[:, 1])
    kept: list[Array] = []
    count = 0
    for _ in range(max_draws):
        q = rng.uniform(lo, hi, size=(max(4 * n, 64), model.n_joints))
        T = chain_transform(model, "base", "flange", q)
        ok = (T[:, 2, 3] >= min_flange_height_mm) & (np.hypot(T[:, 0, 3], T[:, 1, 3]) >= min_radius_mm)
        ok &= singular_margin(model, q) >= min_singular
        kept.append(q[ok])
        count += int(ok.sum())
        if count >= n:
            return np.concatenate(kept)[:n]
    raise DataError(f"only {count} of {n} configurations passed the singularity/workspace checks", source="sample_configurations")
