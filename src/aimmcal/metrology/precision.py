"""Predicted precision of a planned observation station, before any reading (eqs. 4-5).

The a-priori covariance of :func:`~aimmcal.metrology.multilateration.self_calibrate` depends
only on the geometry and the reading sigmas, so a layout from the floor plan can be judged and
chosen without measuring (:func:`network_precision`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError, IdentificationError
from aimmcal.metrology.distances import _tracker_columns, gauge_transform
from aimmcal.transforms import Array, apply

__all__ = ["NetworkPrecision", "network_precision"]


@dataclass(frozen=True)
class NetworkPrecision:
    """Predicted precision of a *planned* observation station (:func:`network_precision`).

    Attributes
    ----------
    tracker_covariances : (m, 3, 3) array
        Covariance of each tracker position in the gauge frame (mm^2); zero where the gauge fixes it.
    tracker_sigma : (m,) array
        ``sqrt(trace)`` of each: the 3D standard deviation of the tracker position (mm).
    point_covariances : (n, 3, 3) array
        Covariance of each point in the gauge frame (mm^2).
    point_rms : float
        ``sqrt(mean trace)`` of the points' covariances in the gauge frame (mm).
    point_rms_datum_free : float
        The same after removing the six rigid-motion directions of the whole point set (the
        minimum-trace datum, mm): the part of the point errors that no rigid station transfer can
        absorb, i.e. how well the station measures the *shape* of the point set.
    """

    tracker_covariances: Array
    tracker_sigma: Array
    point_covariances: Array
    point_rms: float
    point_rms_datum_free: float

    @property
    def worst_tracker_sigma(self) -> float:
        """Largest ``tracker_sigma`` (mm)."""
        return float(self.tracker_sigma.max())


def network_precision(tracker_positions: ArrayLike, points: ArrayLike, sigma: float | ArrayLike) -> NetworkPrecision:
    """Covariances the self-calibration (eqs. 4-5) will have for a planned layout, before any reading.

    The a-priori covariance of :func:`self_calibrate` depends only on the geometry and the reading
    sigmas, not on the readings, so a layout (trackers and SMR positions from the floor plan) can be
    judged, and chosen, without truth and without measuring: the normal matrix at the planned
    geometry, every tracker reading every point, Schur-complemented as in :func:`self_calibrate`
    (same gauge, so ``tracker_covariances`` equals ``NetworkSolution.tracker_position_covariances()``
    at the same geometry).

    Parameters
    ----------
    tracker_positions : (m, 3) array_like
        Planned tracker origins in any right-handed frame (mm), numbered as in the gauge
        (:func:`gauge_transform`), m >= 4.
    points : (n, 3) array_like
        Planned SMR centres in the same frame (mm).
    sigma : float or (m, n) array_like
        Reading standard deviations (mm).

    Raises
    ------
    DataError
        Bad shapes, numbering that violates the gauge, a point on a tracker.
    IdentificationError
        A singular geometry (coplanar trackers, degenerate points).
    """
    S_in = np.asarray(tracker_positions, dtype=float)
    P_in = np.asarray(points, dtype=float)
    src = "network_precision"
    if P_in.ndim != 2 or P_in.shape[1] != 3 or P_in.shape[0] < 1 or not np.isfinite(P_in).all():
        raise DataError(f"points must be finite (n, 3), got {P_in.shape}", source=src)
    T = gauge_transform(S_in)
    S, P = apply(T, S_in), apply(T, P_in)
    m, n = S.shape[0], P.shape[0]
    sig = np.broadcast_to(np.asarray(sigma, dtype=float), (m, n))
    if not (np.isfinite(sig).all() and (sig > 0).all()):
        raise DataError("sigma must be finite and > 0", source=src)
    if (np.linalg.norm(P[None, :, :] - S[:, None, :], axis=-1) <= 0).any():
        raise DataError("a planned point coincides with a tracker", source=src)
    info, Dinv, G = _reduced_information(S, P, sig)
    Sred = info.sum(axis=0)
    dscale = 1.0 / np.sqrt(np.clip(np.diag(Sred), 1e-300, None))
    ev = np.linalg.eigvalsh(Sred * dscale[:, None] * dscale[None, :])
    if not ev[0] > 1e-12 * ev[-1]:
        raise IdentificationError("planned layout is singular: trackers coplanar or points degenerate")
    C_T = np.linalg.inv(Sred)
    C_T = 0.5 * (C_T + C_T.T)
    cols = _tracker_columns(m)
    safe = np.where(cols >= 0, cols, 0)
    ok = cols >= 0
    C_trk = np.where(ok[:, :, None] & ok[:, None, :], C_T[safe[:, :, None], safe[:, None, :]], 0.0)
    C_pts = Dinv + np.einsum("nap,pq,nbq->nab", G, C_T, G)
    # Datum-free trace: tr(C) - tr((E^T E)^-1 E^T C E), E the (3n, 6) rigid motions of the points.
    Q = P - P.mean(axis=0)
    E = np.zeros((n, 3, 6))
    E[:, :, :3] = np.eye(3)
    x, y, z = Q.T
    zero = np.zeros(n)
    E[:, :, 3:] = np.stack([np.stack([zero, z, -y], -1), np.stack([-z, zero, x], -1), np.stack([y, -x, zero], -1)], 1)
    GE = np.einsum("nap,nak->pk", G, E)
    ECE = np.einsum("nak,nab,nbl->kl", E, Dinv, E) + GE.T @ C_T @ GE
    EE = np.einsum("nak,nal->kl", E, E)
    tr = float(np.einsum("naa->", C_pts))
    tr_free = tr - float(np.trace(np.linalg.solve(EE, ECE)))
    return NetworkPrecision(
        tracker_covariances=C_trk,
        tracker_sigma=np.sqrt(np.einsum("mii->m", C_trk)),
        point_covariances=C_pts,
        point_rms=float(np.sqrt(tr / n)),
        point_rms_datum_free=float(np.sqrt(max(tr_free, 0.0) / n)),
    )


def _reduced_information(S: Array, P: Array, sig: Array) -> tuple[Array, Array, Array]:
    """Per-point contribution to the reduced (points eliminated) normal matrix of the tracker
    parameters at a planned geometry: ``M_j = J_tj^T J_tj - B_j^T D_j^-1 B_j`` (``(n, p, p)``,
    additive over points), with ``D_j^-1`` ``(n, 3, 3)`` and ``G_j = D_j^-1 B_j`` ``(n, 3, p)``.

    ``S`` (m, 3) in the gauge, ``P`` (n, 3) in the same frame, ``sig`` (m, n); every tracker reads
    every point.
    """
    m, n = S.shape[0], P.shape[0]
    diff = P[None, :, :] - S[:, None, :]
    u = diff / np.linalg.norm(diff, axis=-1)[..., None] / sig[..., None]  # weighted unit vectors (m, n, 3)
    cols = _tracker_columns(m)
    p = int(cols.max()) + 1
    Jt = np.zeros((n, m, p))  # tracker part of the Jacobian, rows grouped per point
    for t in range(m):
        for a in range(3):
            if cols[t, a] >= 0:
                Jt[:, t, cols[t, a]] = u[t, :, a]
    H = np.transpose(u, (1, 0, 2))  # (n, m, 3): minus the point part
    D = np.einsum("nma,nmb->nab", H, H)
    ev = np.linalg.eigvalsh(D)
    bad = ~(ev[:, 0] > 1e-10 * ev[:, 2])
    if bad.any():
        raise IdentificationError(f"planned point {int(np.argmax(bad))}: its position is undetermined by the trackers")
    Dinv = np.linalg.inv(D)
    Bt = -np.einsum("nma,nmp->nap", H, Jt)
    G = Dinv @ Bt
    return np.einsum("nmp,nmq->npq", Jt, Jt) - np.einsum("nap,naq->npq", Bt, G), Dinv, G


def _tracker_sigma_from_information(info: Array, m: int) -> Array:
    """``sqrt(trace)`` of each tracker's 3x3 covariance from reduced information matrices ``(..., p, p)``."""
    C = np.linalg.inv(info)
    cols = _tracker_columns(m)
    var = np.zeros(info.shape[:-2] + (m,))
    for t in range(m):
        for c in cols[t][cols[t] >= 0]:
            var[..., t] += C[..., c, c]
    return np.sqrt(var)
