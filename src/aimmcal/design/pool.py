"""Candidate pools of measurement configurations, and how close a design comes to limits and singularities.

:func:`candidate_pool` draws configurations uniformly within the joint limits shrunk by a margin
and keeps those that pass every check (vectorised rejection sampling, like
:func:`aimmcal.kinematics.sample_configurations`, whose checks it includes):

* singular margin (smallest singular value of the length-scaled geometric Jacobian,
  :func:`aimmcal.kinematics.singular_margin`) at least ``min_singular``;
* flange at least ``min_flange_height_mm`` above the base's xy-plane and ``min_radius_mm`` from
  the joint-1 axis (no reaching through the platform);
* TCP at least ``min_tcp_height_mm`` above the floor (world z = 0), if given;
* ``|q_j| ≥ min_abs_q[j]`` per joint (a 6-axis arm's wrist singularity is q5 = 0).

:data:`SAFE` is the safe pool: 10° from every limit, TCP 100 mm above the floor,
|q5| ≥ 15°, singular margin 0.1.

:func:`pose_flags` says which configurations are near a joint limit (within ``limit_fraction``
of the joint's range), near the wrist singularity (|q5| below ``wrist_deg``) or near the elbow
singularity: the angle at the joint-3 axis between joint 2's axis and the wrist centre (the point
of axis 5 closest to axis 4), in the plane normal to the parallel axes 2 and 3, within
``elbow_deg`` of 0° (stretched) or 180° (folded). Points and directions of the joint axes come
from the geometric Jacobian: for a revolute joint with unit axis ω and TCP velocity column v,
``p + ω × v`` is the point of the axis nearest the TCP p. The wrist and elbow flags assume a
6-axis arm with parallel axes 2–3 and a spherical wrist (the KR500); other arms get ``False``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.kinematics.fk import chain_transform, joint_jacobian
from aimmcal.kinematics.model import KinematicModel
from aimmcal.kinematics.sampling import singular_margin
from aimmcal.transforms import Array


@dataclass(frozen=True)
class PoolLimits:
    """Checks a candidate configuration must pass (see module docs). Angles in rad, lengths in mm."""

    margin_rad: float = 0.0
    min_singular: float = 0.05
    min_flange_height_mm: float = 0.0
    min_radius_mm: float = 500.0
    min_tcp_height_mm: float | None = None
    min_abs_q: tuple[float, ...] = ()

    def check(self, model: KinematicModel) -> None:
        """Raise :class:`DataError` for values that cannot describe a pool of ``model``."""
        lim = model.joint_limits
        if not (np.isfinite(self.margin_rad) and self.margin_rad >= 0):
            raise DataError(f"must be finite and >= 0, got {np.rad2deg(self.margin_rad)} deg", source="margin")
        if np.any(lim[:, 1] - lim[:, 0] <= 2 * self.margin_rad):
            j = int(np.flatnonzero(lim[:, 1] - lim[:, 0] <= 2 * self.margin_rad)[0]) + 1
            raise DataError(f"{np.rad2deg(self.margin_rad):g} deg leaves no range on joint {j}", source="margin")
        if self.min_abs_q and len(self.min_abs_q) != model.n_joints:
            raise DataError(f"needs {model.n_joints} values, got {len(self.min_abs_q)}", source="min_abs_q")
        if any(not np.isfinite(v) or v < 0 for v in self.min_abs_q):
            raise DataError("values must be finite and >= 0", source="min_abs_q")

    @classmethod
    def safe(cls, model: KinematicModel) -> PoolLimits:
        """The safe pool of the module docs (|q5| ≥ 15° only for a 6-axis arm)."""
        wrist = tuple(np.deg2rad(15.0) if j == 4 else 0.0 for j in range(model.n_joints)) if model.n_joints == 6 else ()
        return cls(margin_rad=float(np.deg2rad(10.0)), min_singular=0.1, min_tcp_height_mm=100.0, min_abs_q=wrist)


def candidate_pool(
    model: KinematicModel, n: int, rng: np.random.Generator, limits: PoolLimits | None = None, *, max_draws: int = 200
) -> Array:
    """``n`` configurations ``(n, n_joints)`` (rad) drawn uniformly and passing ``limits``.

    Raises
    ------
    DataError
        Bad limits, or fewer than ``n`` configurations passed after ``max_draws`` rounds.
    """
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise DataError(f"must be an integer >= 1, got {n}", source="candidates")
    lim = PoolLimits() if limits is None else limits
    lim.check(model)
    lo = model.joint_limits[:, 0] + lim.margin_rad
    hi = model.joint_limits[:, 1] - lim.margin_rad
    need = np.asarray(lim.min_abs_q, dtype=float) if lim.min_abs_q else np.zeros(model.n_joints)
    kept: list[Array] = []
    count = 0
    for _ in range(max_draws):
        q = rng.uniform(lo, hi, size=(max(4 * n, 64), model.n_joints))
        T = chain_transform(model, "base", "flange", q)
        ok = (T[:, 2, 3] >= lim.min_flange_height_mm) & (np.hypot(T[:, 0, 3], T[:, 1, 3]) >= lim.min_radius_mm)
        ok &= np.all(np.abs(q) >= need, axis=1)
        if lim.min_tcp_height_mm is not None:
            ok &= chain_transform(model, "world", "tcp", q)[:, 2, 3] >= lim.min_tcp_height_mm
        ok[ok] = singular_margin(model, q[ok]) >= lim.min_singular
        kept.append(q[ok])
        count += int(ok.sum())
        if count >= n:
            return np.concatenate(kept)[:n]
    raise DataError(f"only {count} of {n} configurations passed the pool checks", source="candidate pool")


@dataclass(frozen=True, eq=False)
class PoseFlags:
    """Per configuration: near a limit (per joint), near the wrist / elbow singularity.

    Attributes
    ----------
    near_limit : (N, n_joints) bool array
    wrist : (N,) bool array
    elbow : (N,) bool array
    elbow_angle_deg : (N,) array
        Angle at joint 3 between joint 2 and the wrist centre (0 stretched, 180 folded; nan if
        not a 6-axis arm).
    """

    near_limit: Array
    wrist: Array
    elbow: Array
    elbow_angle_deg: Array

    @property
    def any(self) -> Array:
        """``(N,)``: near a limit on any joint, or near either singularity."""
        return self.near_limit.any(axis=1) | self.wrist | self.elbow

    def shares(self) -> dict:
        """Fractions of the configurations (JSON-ready)."""
        return {
            "near_limit_any": float(self.near_limit.any(axis=1).mean()),
            "near_limit_per_joint": [float(v) for v in self.near_limit.mean(axis=0)],
            "near_wrist_singularity": float(self.wrist.mean()),
            "near_elbow_singularity": float(self.elbow.mean()),
            "near_any": float(self.any.mean()),
        }


def pose_flags(
    model: KinematicModel, q: ArrayLike, *, limit_fraction: float = 0.05, wrist_deg: float = 15.0, elbow_deg: float = 10.0
) -> PoseFlags:
    """Which configurations of ``q`` (N, n_joints) are near limits or singularities (see module docs)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    lim = model.joint_limits
    span = lim[:, 1] - lim[:, 0]
    near = (q - lim[:, 0] < limit_fraction * span) | (lim[:, 1] - q < limit_fraction * span)
    N = q.shape[0]
    if model.n_joints != 6:
        false = np.zeros(N, dtype=bool)
        return PoseFlags(near, false, false, np.full(N, np.nan))
    wrist = np.abs(q[:, 4]) < np.deg2rad(wrist_deg)
    T, J = joint_jacobian(model, q)
    p = T[:, :3, 3]
    w_axis = J[:, 3:, :]  # (N, 3, 6) unit axes
    pts = p[:, :, None] + np.cross(w_axis, J[:, :3, :], axis=1)  # point of each axis nearest the TCP
    # wrist centre: point of axis 5 closest to axis 4
    a4, a5, o4, o5 = w_axis[:, :, 3], w_axis[:, :, 4], pts[:, :, 3], pts[:, :, 4]
    b = np.einsum("ni,ni->n", a4, a5)
    r = o5 - o4
    denom = np.maximum(1 - b**2, 1e-12)
    t5 = (b * np.einsum("ni,ni->n", a4, r) - np.einsum("ni,ni->n", a5, r)) / denom
    wc = o5 + t5[:, None] * a5
    n2 = w_axis[:, :, 1]

    def planar(v: Array) -> Array:
        return v - np.einsum("ni,ni->n", v, n2)[:, None] * n2

    u = planar(pts[:, :, 2] - pts[:, :, 1])
    v = planar(wc - pts[:, :, 2])
    cosang = np.einsum("ni,ni->n", u, v) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1), 1e-300)
    ang = np.rad2deg(np.arccos(np.clip(cosang, -1.0, 1.0)))
    elbow = (ang < elbow_deg) | (ang > 180.0 - elbow_deg)
    return PoseFlags(near, wrist, elbow, ang)
