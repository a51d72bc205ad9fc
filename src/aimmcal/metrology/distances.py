"""Interferometer distances of an observation station and the paper's gauge (eqs. 4-5).

:class:`DistanceReadings` holds one station's readings (tracker, point, distance, sigma);
:class:`TrackerDistances` the same as a tracker reports them, without sigma. The gauge frame
(``S1`` at the origin, ``S2`` on +x, ``S3`` in the xy-plane, ``S4`` above it) fixes six of the
tracker coordinates; :func:`gauge_transform` moves any layout into it and :func:`min_points`
counts the points that determine the rest. :mod:`aimmcal.metrology.multilateration` estimates
the layout, :mod:`aimmcal.metrology.precision` predicts its precision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.transforms import Array, homogeneous

__all__ = [
    "DistanceReadings",
    "TrackerDistances",
    "gauge_transform",
    "min_points",
    "predicted_distances",
]

IntArray = np.ndarray


def _ids(values: ArrayLike, what: str) -> tuple[str, ...]:
    ids = tuple(str(v) for v in np.asarray(values, dtype=object).ravel())
    seen: set[str] = set()
    for i, v in enumerate(ids):
        if v in seen:
            raise DataError(f"duplicate id {v!r} at index {i}", source=what)
        seen.add(v)
    return ids


@dataclass(frozen=True)
class DistanceReadings:
    """Interferometer distances of one observation station, one entry per reading.

    Attributes
    ----------
    tracker_ids : tuple of str, length m
    point_ids : tuple of str, length n
    tracker_index, point_index : (k,) int arrays
        Which tracker read which point for each reading.
    distance : (k,) array
        Measured distance from the tracker origin to the SMR centre (mm).
    sigma : (k,) array
        Standard deviation of each reading (mm), > 0.

    Missing readings (occlusions) are simply absent. Use :meth:`from_matrix` for the dense case.
    Construction validates everything and raises :class:`~aimmcal.errors.DataError` naming the
    reading index, tracker id and point id of the first bad entry.
    """

    tracker_ids: tuple[str, ...]
    point_ids: tuple[str, ...]
    tracker_index: IntArray
    point_index: IntArray
    distance: Array
    sigma: Array

    def __post_init__(self) -> None:
        src = "distance readings"
        object.__setattr__(self, "tracker_ids", _ids(self.tracker_ids, "tracker_ids"))
        object.__setattr__(self, "point_ids", _ids(self.point_ids, "point_ids"))
        ti = np.asarray(self.tracker_index)
        pi = np.asarray(self.point_index)
        d = np.asarray(self.distance, dtype=float)
        s = np.broadcast_to(np.asarray(self.sigma, dtype=float), d.shape).copy()
        k = d.shape[0] if d.ndim == 1 else -1
        if d.ndim != 1 or ti.shape != (k,) or pi.shape != (k,):
            raise DataError(f"tracker_index {ti.shape}, point_index {pi.shape}, distance {d.shape} must all be (k,)", source=src)
        if not (np.issubdtype(ti.dtype, np.integer) and np.issubdtype(pi.dtype, np.integer)):
            raise DataError("tracker_index and point_index must be integer arrays", source=src)
        m, n = len(self.tracker_ids), len(self.point_ids)
        bad = (ti < 0) | (ti >= m) | (pi < 0) | (pi >= n)
        if bad.any():
            i = int(np.argmax(bad))
            raise DataError(f"reading {i}: index ({ti[i]}, {pi[i]}) outside {m} trackers x {n} points", source=src)

        def where(i: int) -> str:
            return f"reading {i} (tracker {self.tracker_ids[ti[i]]}, point {self.point_ids[pi[i]]})"

        bad = ~np.isfinite(d)
        if bad.any():
            i = int(np.argmax(bad))
            raise DataError(f"{where(i)}: distance is {d[i]}, expected a finite number of mm", source=src)
        bad = d <= 0
        if bad.any():
            i = int(np.argmax(bad))
            raise DataError(f"{where(i)}: distance {d[i]} mm, expected > 0", source=src)
        bad = ~(np.isfinite(s) & (s > 0))
        if bad.any():
            i = int(np.argmax(bad))
            raise DataError(f"{where(i)}: sigma {s[i]} mm, expected finite and > 0", source=src)
        key = ti.astype(np.int64) * n + pi
        order = np.argsort(key, kind="stable")
        dup = np.flatnonzero(np.diff(key[order]) == 0)
        if dup.size:
            i = int(order[dup[0] + 1])
            raise DataError(f"{where(i)}: the same tracker read the same point twice", source=src)
        object.__setattr__(self, "tracker_index", ti.astype(np.intp))
        object.__setattr__(self, "point_index", pi.astype(np.intp))
        object.__setattr__(self, "distance", d)
        object.__setattr__(self, "sigma", s)

    @classmethod
    def from_matrix(cls, tracker_ids: ArrayLike, point_ids: ArrayLike, distances: ArrayLike, sigma: ArrayLike) -> DistanceReadings:
        """Readings from a dense ``(m, n)`` matrix of distances (mm) and matching/broadcast sigmas (mm)."""
        D = np.asarray(distances, dtype=float)
        tid, pid = list(np.ravel(tracker_ids)), list(np.ravel(point_ids))
        if D.shape != (len(tid), len(pid)):
            raise DataError(f"distances must be ({len(tid)}, {len(pid)}), got {D.shape}", source="distance readings")
        S = np.broadcast_to(np.asarray(sigma, dtype=float), D.shape)
        ti, pi = np.meshgrid(np.arange(D.shape[0]), np.arange(D.shape[1]), indexing="ij")
        return cls(tuple(tid), tuple(pid), ti.ravel(), pi.ravel(), D.ravel(), S.ravel())

    @property
    def n_trackers(self) -> int:
        return len(self.tracker_ids)

    @property
    def n_points(self) -> int:
        return len(self.point_ids)

    def subset_points(self, point_ids: ArrayLike) -> DistanceReadings:
        """Readings of the given points only (in that order); unknown ids raise DataError."""
        want = [str(p) for p in np.ravel(point_ids)]
        lookup = {p: i for i, p in enumerate(self.point_ids)}
        missing = [p for p in want if p not in lookup]
        if missing:
            raise DataError(f"point ids not in the readings: {missing[:5]}", source="subset_points")
        new_index = np.full(self.n_points, -1)
        new_index[[lookup[p] for p in want]] = np.arange(len(want))
        keep = new_index[self.point_index] >= 0
        return DistanceReadings(
            self.tracker_ids,
            tuple(want),
            self.tracker_index[keep],
            new_index[self.point_index[keep]],
            self.distance[keep],
            self.sigma[keep],
        )


@dataclass(frozen=True)
class TrackerDistances:
    """What one observation station's trackers report: distances, and no uncertainty.

    A tracker gives its readings; how uncertain they are is the device's published figure, which
    the procedure states (:meth:`with_sigma`, the workshop's ``network.distance_noise_um``). Fields
    as in :class:`DistanceReadings`, without ``sigma``.
    """

    tracker_ids: tuple[str, ...]
    point_ids: tuple[str, ...]
    tracker_index: IntArray
    point_index: IntArray
    distance: Array

    @classmethod
    def of(cls, readings: DistanceReadings) -> TrackerDistances:
        """The reply of a tracker that took ``readings`` (their sigma dropped)."""
        return cls(
            readings.tracker_ids,
            readings.point_ids,
            readings.tracker_index.copy(),
            readings.point_index.copy(),
            readings.distance.copy(),
        )

    def with_sigma(self, sigma_mm: float | ArrayLike) -> DistanceReadings:
        """The readings with a stated standard deviation (mm, one or one per reading); validated."""
        return DistanceReadings(self.tracker_ids, self.point_ids, self.tracker_index, self.point_index, self.distance, sigma_mm)


def min_points(n_trackers: int, *, offsets: bool = False) -> int:
    """Smallest number of points, each read by all trackers, that determines eqs. (4)-(5).

    ``m n >= 3m - 6 + 3n (+ m)``; e.g. 6 for four trackers (the paper), 10 with offsets.

    >>> min_points(4), min_points(4, offsets=True), min_points(6)
    (6, 10, 4)
    """
    m = int(n_trackers)
    if m < 4:
        raise DataError(f"multilateration needs at least 4 trackers, got {m}", source="min_points")
    p = 3 * m - 6 + (m if offsets else 0)
    return max(-(-p // (m - 3)), 1)


def _tracker_columns(m: int) -> IntArray:
    """(m, 3) column of each tracker coordinate in the parameter vector, -1 where fixed by the gauge."""
    cols = np.full((m, 3), -1, dtype=np.intp)
    cols[1, 0] = 0
    cols[2, :2] = (1, 2)
    cols[3, :] = (3, 4, 5)
    if m > 4:
        cols[4:, :] = 6 + np.arange(3 * (m - 4)).reshape(m - 4, 3)
    return cols


def _tracker_parameter_names(tracker_ids: tuple[str, ...], offsets: bool) -> tuple[str, ...]:
    cols = _tracker_columns(len(tracker_ids))
    names = [""] * int(cols.max() + 1)
    for t, row in enumerate(cols):
        for c, col in enumerate(row):
            if col >= 0:
                names[col] = f"{tracker_ids[t]}.{'xyz'[c]}"
    if offsets:
        names += [f"{t}.offset" for t in tracker_ids]
    return tuple(names)


def gauge_transform(tracker_positions: ArrayLike) -> Array:
    """``T_gauge_frame``: the rigid transform that puts trackers into the paper's gauge.

    Parameters
    ----------
    tracker_positions : (m, 3) array_like
        Tracker origins S1..Sm in any right-handed frame (mm), m >= 4.

    Returns
    -------
    (4, 4) array
        ``T`` with ``apply(T, S1) = 0``, ``apply(T, S2)`` on +x, ``apply(T, S3)`` in the xy-plane
        with y > 0, and ``apply(T, S4)`` with z > 0.

    Raises
    ------
    DataError
        If S1, S2, S3 are collinear or S4 lies below the S1-S2-S3 plane (wrong numbering).
    """
    S = np.asarray(tracker_positions, dtype=float)
    if S.ndim != 2 or S.shape[1] != 3 or S.shape[0] < 4:
        raise DataError(f"expected (m >= 4, 3) tracker positions, got {S.shape}", source="gauge_transform")
    ex = S[1] - S[0]
    ex = ex / np.linalg.norm(ex)
    v = S[2] - S[0]
    ez = np.cross(ex, v)
    nz = np.linalg.norm(ez)
    if nz < 1e-9 * np.linalg.norm(v):
        raise DataError("trackers S1, S2, S3 are collinear: the gauge is undefined", source="gauge_transform")
    ez = ez / nz
    if ez @ (S[3] - S[0]) <= 0:
        raise DataError(
            "S4 lies below the plane S1-S2-S3 (negative triple product): renumber the trackers",
            source="gauge_transform",
        )
    ey = np.cross(ez, ex)
    R = np.stack([ex, ey, ez])  # rows: gauge axes in the input frame -> R maps frame -> gauge
    return homogeneous(R, -R @ S[0])


def predicted_distances(tracker_positions: ArrayLike, points: ArrayLike) -> Array:
    """Distances (mm) ``|P_j - S_t|`` of eq. (4), shape ``(..., m, n)`` for ``(..., m, 3)`` and ``(..., n, 3)``."""
    S = np.asarray(tracker_positions, dtype=float)
    P = np.asarray(points, dtype=float)
    return np.linalg.norm(P[..., None, :, :] - S[..., :, None, :], axis=-1)
