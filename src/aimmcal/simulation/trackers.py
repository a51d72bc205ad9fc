"""Simulated laser-tracker readings (the truth's side of eqs. 3-5).

:func:`simulate_distance_readings` is what the trackers of an observation station report for true
tracker and SMR positions: the interferometer distance with the tracker's scale error, the SMR's
centring offset, an additive offset and noise. The estimator's side (self-calibration, network
precision) is :mod:`aimmcal.metrology.multilateration`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.metrology.multilateration import DistanceReadings, predicted_distances
from aimmcal.metrology.tracker import TrackerErrors
from aimmcal.transforms import Array

__all__ = ["simulate_distance_readings"]


def simulate_distance_readings(
    tracker_positions: ArrayLike,
    points: ArrayLike,
    sigma: float | ArrayLike,
    rng: np.random.Generator,
    *,
    tracker_ids: ArrayLike | None = None,
    point_ids: ArrayLike | None = None,
    offsets: ArrayLike | None = None,
    visible: ArrayLike | None = None,
    scale_ppm: ArrayLike | None = None,
    point_offsets: ArrayLike | None = None,
    errors: TrackerErrors | None = None,
) -> DistanceReadings:
    """Noisy interferometer readings of true points by true trackers (simulation).

    The reading of tracker t of point j is

        d_tj = (1 + 1e-6 s_t) |P_j + c_j - S_t| + o_t + N(0, sigma_tj^2)

    with ``s_t`` the tracker's distance scale error (ppm, from the refractive index of air),
    ``c_j`` the offset of the SMR's optical centre from the nest point (centring + seating) and
    ``o_t`` an additive offset. With every extra term off (the defaults) only the noise is drawn.

    Parameters
    ----------
    tracker_positions : (m, 3) array_like
        True tracker origins (mm), any frame.
    points : (n, 3) array_like
        True SMR centres in the same frame (mm).
    sigma : float or (m, n) array_like
        Standard deviation of each reading (mm); stored in the readings as the stated sigma: the
        noise only (the scale and centring errors are systematic, the readings do not know them).
    rng : numpy.random.Generator
    tracker_ids, point_ids : sequences of str, optional
        Default ``T1..Tm`` and ``P1..Pn``.
    offsets : (m,) array_like, optional
        True additive distance offsets (mm).
    visible : (m, n) bool array_like, optional
        Which readings exist (line of sight). Default all.
    scale_ppm : (m,) array_like, optional
        True distance scale error of each tracker (ppm). Default: drawn from ``errors`` if given,
        else 0.
    point_offsets : (n, 3) array_like, optional
        True optical-centre offsets of the SMRs (mm), e.g. from
        :meth:`~aimmcal.metrology.tracker.TrackerErrors.draw_point_offsets` shared between the
        stations reading one placement. Default: drawn from ``errors`` if given (a fresh
        placement of every point), else 0.
    errors : TrackerErrors, optional
        Draws what is not given explicitly (scale first, then offsets, then the noise). The
        reading noise stays ``sigma``; pass ``errors.distance_sigma_mm`` for the published one.

    Examples
    --------
    A 1 ppm scale error on a 5 m distance is 5 um:

    >>> import numpy as np
    >>> r = simulate_distance_readings([[0, 0, 0.0]] * 4, [[5000.0, 0, 0]], 1e-12, np.random.default_rng(0),
    ...                                scale_ppm=[1.0, 0, 0, 0])
    >>> np.round(r.distance - 5000.0, 6)
    array([0.005, 0.   , 0.   , 0.   ])
    """
    S = np.asarray(tracker_positions, dtype=float)
    P = np.asarray(points, dtype=float)
    m, n = S.shape[0], P.shape[0]
    if errors is not None:
        scale_ppm = errors.draw_scale_ppm(m, rng) if scale_ppm is None else scale_ppm
        point_offsets = errors.draw_point_offsets(n, rng) if point_offsets is None else point_offsets
    D = _true_distances(S, P, scale_ppm=scale_ppm, offsets=offsets, point_offsets=point_offsets)
    sig = np.broadcast_to(np.asarray(sigma, dtype=float), D.shape)
    D = D + rng.normal(0.0, 1.0, D.shape) * sig
    ti, pi = np.nonzero(np.ones(D.shape, bool) if visible is None else np.asarray(visible, bool))
    return DistanceReadings(_ids(tracker_ids, "T", m), _ids(point_ids, "P", n), ti, pi, D[ti, pi], sig[ti, pi])


def _ids(ids: ArrayLike | None, prefix: str, k: int) -> tuple:
    """``ids`` as a tuple, or ``prefix1 … prefixk``."""
    return tuple(f"{prefix}{i + 1}" for i in range(k)) if ids is None else tuple(np.ravel(ids))


def _true_distances(
    S: Array, P: Array, *, scale_ppm: ArrayLike | None, offsets: ArrayLike | None, point_offsets: ArrayLike | None
) -> Array:
    """``(1 + 1e-6 s_t) |P_j + c_j - S_t| + o_t`` (m, n) (mm): the readings without their noise."""
    m, n = S.shape[0], P.shape[0]
    if point_offsets is not None:
        c = np.asarray(point_offsets, dtype=float)
        if c.shape != (n, 3):
            raise DataError(f"point_offsets must be ({n}, 3), got {c.shape}", source="simulate_distance_readings")
        P = P + c
    D = predicted_distances(S, P)
    if scale_ppm is not None:
        s = np.asarray(scale_ppm, dtype=float)
        if s.shape != (m,):
            raise DataError(f"scale_ppm must be ({m},), got {s.shape}", source="simulate_distance_readings")
        D = D * (1.0 + 1e-6 * s)[:, None]
    if offsets is not None:
        D = D + np.asarray(offsets, dtype=float)[:, None]
    return D
