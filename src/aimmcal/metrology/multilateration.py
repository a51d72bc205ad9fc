"""Multilateration self-calibration of an observation station of laser trackers (eqs. 4-5).

``m >= 4`` trackers read only interferometer distances ``d_tj`` to ``n`` SMR positions. The
unknowns are the tracker positions in the station's *gauge frame* and the point positions:

* ``S1 = (0, 0, 0)``, ``S2 = (X2, 0, 0)`` with ``X2 > 0``, ``S3 = (X3, Y3, 0)`` with ``Y3 > 0``,
  ``S4 = (X4, Y4, Z4)`` with ``Z4 > 0`` (the paper's gauge), trackers 5.. free: ``3m - 6``
  tracker parameters;
* optionally one additive distance offset per tracker (``m`` more, e.g. an unknown
  bird-bath/dead-path constant), named ``"T.offset"``;
* ``3n`` point coordinates.

Each reading gives one residual (eq. 5) ``r_tj = d_tj - (|P_j - S_t| + o_t)``. Distances
alone cannot tell a layout from its mirror image: the sign ``Z4 > 0`` chooses it, so number the
trackers such that S4 lies on the side of the plane S1-S2-S3 from which S1 -> S2 -> S3 turns
counter-clockwise (positive triple product). The problem is determined when the number of
readings reaches the number of unknowns: with every tracker reading every point,
``m n >= 3m - 6 + 3n`` (+ ``m``), i.e. ``n >= 6`` for four trackers (the paper's ``4n >= 6 + 3n``)
and ``n >= 10`` with offsets. Coplanar trackers make the problem singular and are refused.

The initial guess is computed from the readings alone (no truth, no layout file): a rank-3
factorisation of the doubly differenced squared distances gives the trackers up to an affine
map, which the remaining distance equations fix linearly (Kuang, Burgess, Åström, ICASSP 2013);
points then follow by linear trilateration. This needs at least 10 points read by all
trackers; otherwise pass ``initial_trackers``.

The estimate is a sparse least-squares adjustment (``scipy.optimize.least_squares``, analytic
CSR Jacobian, cost ~linear in ``n``); its covariance comes from the Schur complement of the
normal equations, also linear in ``n``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike
from scipy.optimize import least_squares

from aimmcal._threads import single_blas_thread
from aimmcal.errors import DataError, IdentificationError
from aimmcal.metrology.distances import (
    DistanceReadings,
    IntArray,
    TrackerDistances,
    _tracker_columns,
    _tracker_parameter_names,
    gauge_transform,
    min_points,
    predicted_distances,
)
from aimmcal.metrology.precision import NetworkPrecision, network_precision
from aimmcal.metrology.precision import _reduced_information as _reduced_information
from aimmcal.metrology.precision import _tracker_sigma_from_information as _tracker_sigma_from_information
from aimmcal.metrology.uncertain import JointPointCovariance
from aimmcal.result import Solved
from aimmcal.transforms import Array, apply

__all__ = [
    "DistanceReadings",
    "TrackerDistances",
    "NetworkPrecision",
    "NetworkSolution",
    "gauge_transform",
    "min_points",
    "network_precision",
    "predicted_distances",
    "self_calibrate",
    "trilaterate_linear",
]


def trilaterate_linear(tracker_positions: ArrayLike, readings: DistanceReadings) -> Array:
    """Closed-form (linearised) positions of all points from known trackers (eq. 4).

    Uses ``-2 S_t . P + |P|^2 = d^2 - |S_t|^2``, linear in ``(P, |P|^2)``, solved per point in one
    batched 4x4 solve. Needs every point read by at least 4 non-coplanar trackers. Intended as an
    initial guess; :func:`self_calibrate` refines it.

    Returns
    -------
    (n, 3) array
        Points in the trackers' frame (mm).
    """
    S = np.asarray(tracker_positions, dtype=float)
    scale = max(float(np.abs(S).max()), 1.0)
    Ss = S / scale
    ds = readings.distance / scale
    n = readings.n_points
    count = np.bincount(readings.point_index, minlength=n)
    if (count < 4).any():
        j = int(np.argmax(count < 4))
        raise DataError(
            f"point {readings.point_ids[j]} is read by {count[j]} trackers, need >= 4 for a closed-form position "
            "(or pass initial_points)",
            source="trilaterate",
        )
    A = np.concatenate([-2.0 * Ss[readings.tracker_index], np.ones((ds.size, 1))], axis=1)  # (k, 4)
    rhs = ds**2 - (Ss[readings.tracker_index] ** 2).sum(axis=1)
    N = np.zeros((n, 4, 4))
    b = np.zeros((n, 4))
    np.add.at(N, readings.point_index, A[:, :, None] * A[:, None, :])
    np.add.at(b, readings.point_index, A * rhs[:, None])
    cond = np.linalg.cond(N)
    if not np.isfinite(cond).all() or (cond > 1e12).any():
        j = int(np.argmax(~np.isfinite(cond) | (cond > 1e12)))
        raise DataError(
            f"point {readings.point_ids[j]}: the trackers reading it are coplanar, position undetermined",
            source="trilaterate",
        )
    x = np.linalg.solve(N, b[..., None])[..., 0]
    return x[:, :3] * scale


def _closed_form_trackers(readings: DistanceReadings) -> Array:
    """Tracker positions in the gauge frame from distances only (see module docstring)."""
    m, n = readings.n_trackers, readings.n_points
    count = np.bincount(readings.point_index, minlength=n)
    full = np.flatnonzero(count == m)
    if full.size < 10:
        raise DataError(
            f"the closed-form initial guess needs >= 10 points read by all {m} trackers, got {full.size}; "
            "pass initial_trackers (approximate positions, e.g. from the layout plan)",
            source="self_calibrate",
        )
    D = np.full((m, n), np.nan)
    D[readings.tracker_index, readings.point_index] = readings.distance
    D = D[:, full]
    scale = float(np.median(D))
    D2 = (D / scale) ** 2
    E = D2[1:] - D2[0]  # |s_i|^2 - 2 s_i.p_j
    B = E - E.mean(axis=1, keepdims=True)  # -2 s_i.(p_j - pbar)
    U, sv, Vt = np.linalg.svd(B, full_matrices=False)
    if sv.size < 3 or sv[2] < 1e-4 * sv[0]:
        ratio = sv[2] / sv[0] if sv.size >= 3 else 0.0
        raise DataError(
            f"trackers (or points) are coplanar: 3rd/1st singular value of the distance differences is "
            f"{ratio:.1e}; eqs. (4)-(5) are singular, move one tracker out of the plane",
            source="self_calibrate",
        )
    S_hat = (U[:, :3] * sv[:3]).T  # (3, m-1)
    P_hat = Vt[:3]  # (3, n')
    # D_1j = |pbar|^2 + 2 b.p_hat_j + p_hat_j^T Q p_hat_j, unknowns c=|pbar|^2, b=L^T pbar, Q=L^T L.
    ph = P_hat.T
    iu = np.triu_indices(3)
    quad = ph[:, iu[0]] * ph[:, iu[1]] * np.where(iu[0] == iu[1], 1.0, 2.0)
    A = np.concatenate([np.ones((ph.shape[0], 1)), 2.0 * ph, quad], axis=1)
    with single_blas_thread():
        sol = np.linalg.lstsq(A, D2[0], rcond=None)[0]
    Q = np.zeros((3, 3))
    Q[iu] = sol[4:]
    Q = Q + np.triu(Q, 1).T
    w, V = np.linalg.eigh(Q)
    if w[0] <= 0:
        raise IdentificationError("closed-form initial guess failed (indefinite metric from the distances); pass initial_trackers")
    L = (V * np.sqrt(w)) @ V.T
    s = np.zeros((m, 3))
    s[1:] = -0.5 * np.linalg.solve(L.T, S_hat).T
    s *= scale
    # Distances do not see handedness: mirror if needed so that S4 is above the plane.
    normal = np.cross(s[1] - s[0], s[2] - s[0])
    if normal @ (s[3] - s[0]) < 0:
        s[:, 2] *= -1.0
    try:
        T = gauge_transform(s)
    except DataError as exc:
        raise DataError(f"closed-form trackers unusable ({exc}); pass initial_trackers", source="self_calibrate") from exc
    return apply(T, s)


def _planarity(S: Array) -> float:
    sv = np.linalg.svd(S - S.mean(axis=0), compute_uv=False)
    return float(sv[2] / sv[0])


@dataclass(frozen=True)
class NetworkSolution(Solved):
    """Result of :func:`self_calibrate`: one observation station in its gauge frame.

    Attributes
    ----------
    tracker_ids, point_ids : tuple of str
    tracker_positions : (m, 3) array
        Tracker origins S_t in the gauge frame (mm).
    point_positions : (n, 3) array
        Point (SMR centre) positions in the gauge frame (mm).
    offsets : (m,) array
        Estimated distance offsets (mm); zeros if not estimated.
    parameter_names : tuple of str
        Names of the tracker parameters (``"T2.x"``, ..., ``"T1.offset"``).
    tracker_parameters : (p,) array
        Their values (mm).
    tracker_covariance : (p, p) array
        A-priori covariance of the tracker parameters (mm^2), from the reading sigmas.
    point_covariances : (n, 3, 3) array
        A-priori covariance of each point (mm^2), gauge-frame axes.
    residuals : (k,) array
        Per reading ``d - (|P - S| + o)`` (mm), in the readings' order.
    sigma0 : float
        A-posteriori standard deviation of unit weight ``sqrt(r^T W r / dof)``; ~1 if the sigmas
        are right. Multiply covariances by ``sigma0**2`` for the a-posteriori version.
    dof : int
        Readings minus unknowns.
    condition : float
        Condition number of the (column-scaled) reduced normal matrix of the tracker parameters.
    nfev : int
    solver_status : int
        ``least_squares``' status (> 0 converged; a solution exists only then, so ``success`` is
        always True and ``status`` ``"converged"``).
    message : str
    """

    tracker_ids: tuple[str, ...]
    point_ids: tuple[str, ...]
    tracker_positions: Array
    point_positions: Array
    offsets: Array
    parameter_names: tuple[str, ...]
    tracker_parameters: Array
    tracker_covariance: Array
    point_covariances: Array
    residuals: Array
    sigma0: float
    dof: int
    condition: float
    nfev: int
    solver_status: int
    message: str
    _gain: Array = field(repr=False)

    def point_index(self, point_ids: ArrayLike) -> IntArray:
        """Indices of the given point ids; unknown ids raise DataError."""
        lookup = {p: i for i, p in enumerate(self.point_ids)}
        want = [str(p) for p in np.ravel(point_ids)]
        missing = [p for p in want if p not in lookup]
        if missing:
            raise DataError(f"point ids not in this network: {missing[:5]}", source="NetworkSolution")
        return np.array([lookup[p] for p in want], dtype=np.intp)

    def joint_point_covariance_factors(self, point_ids: ArrayLike) -> JointPointCovariance:
        """Joint covariance of the given points in linear memory (mm^2): ``C_ij = delta_ij D_i^-1 +
        G_i C_T G_j^T``, the points correlated through the common tracker parameters (blocks
        ``D_i^-1``, factor ``G``, core ``C_T``; see :class:`~aimmcal.metrology.uncertain.JointPointCovariance`)."""
        idx = self.point_index(point_ids)
        G = self._gain[idx]  # (k, 3, p)
        local = self.point_covariances[idx] - G @ self.tracker_covariance @ np.swapaxes(G, 1, 2)
        return JointPointCovariance(local, G, self.tracker_covariance)

    def joint_point_covariance(self, point_ids: ArrayLike) -> Array:
        """Full covariance ``(3k, 3k)`` (mm^2) of the given points (dense form of
        :meth:`joint_point_covariance_factors`; quadratic memory, prefer the factors for many points)."""
        return self.joint_point_covariance_factors(point_ids).to_dense()

    def tracker_position_covariances(self) -> Array:
        """Per-tracker ``(m, 3, 3)`` covariance of the positions (mm^2); gauge-fixed entries are 0."""
        cols = _tracker_columns(len(self.tracker_ids))
        ok = cols >= 0
        safe = np.where(ok, cols, 0)
        C = self.tracker_covariance[safe[:, :, None], safe[:, None, :]]
        return np.where(ok[:, :, None] & ok[:, None, :], C, 0.0)


def _unpack(x: Array, m: int, n: int, offsets: bool) -> tuple[Array, Array, Array]:
    cols = _tracker_columns(m)
    p_t = 3 * m - 6
    S = np.where(cols >= 0, x[np.where(cols >= 0, cols, 0)], 0.0)
    o = x[p_t : p_t + m] if offsets else np.zeros(m)
    p0 = p_t + (m if offsets else 0)
    return S, o, x[p0:].reshape(n, 3)


def _check_coverage(readings: DistanceReadings, offsets: bool) -> None:
    """Refuse readings that cannot determine eqs. (4)-(5): too few trackers, points or readings,
    a point read by fewer than 3 trackers or a tracker reading fewer than 3 points."""
    m, n = readings.n_trackers, readings.n_points
    src = "self_calibrate"
    if m < 4:
        raise DataError(f"multilateration needs at least 4 trackers, got {m}", source=src)
    need = min_points(m, offsets=offsets)
    n_unknown = 3 * m - 6 + (m if offsets else 0) + 3 * n
    if n < need or readings.distance.size < n_unknown:
        raise DataError(
            f"{m} trackers{' with offsets' if offsets else ''} need >= {need} points "
            f"({m}n >= {3 * m - 6}{f' + {m}' if offsets else ''} + 3n) and >= {n_unknown} readings; "
            f"got {n} points, {readings.distance.size} readings",
            source=src,
        )
    per_point = np.bincount(readings.point_index, minlength=n)
    if (per_point < 3).any():
        j = int(np.argmax(per_point < 3))
        raise DataError(f"point {readings.point_ids[j]} is read by {per_point[j]} trackers, need >= 3", source=src)
    per_tracker = np.bincount(readings.tracker_index, minlength=m)
    if (per_tracker < 3).any():
        t = int(np.argmax(per_tracker < 3))
        raise DataError(f"tracker {readings.tracker_ids[t]} reads {per_tracker[t]} points, need >= 3", source=src)


def _start_layout(
    readings: DistanceReadings, initial_trackers: ArrayLike | None, initial_points: ArrayLike | None, min_planarity: float
) -> tuple[Array, Array]:
    """Start trackers ``S0`` ``(m, 3)`` and points ``P0`` ``(n, 3)`` in the gauge frame.

    Trackers from the closed form of the distances or from ``initial_trackers`` moved into the
    gauge (near-coplanar ones refused); points by linear trilateration or from ``initial_points``
    (same frame as ``initial_trackers``).
    """
    m, n = readings.n_trackers, readings.n_points
    src = "self_calibrate"
    if initial_trackers is None:
        S0 = _closed_form_trackers(readings)
        T0 = np.eye(4)
    else:
        S_in = np.asarray(initial_trackers, dtype=float)
        if S_in.shape != (m, 3) or not np.isfinite(S_in).all():
            raise DataError(f"initial_trackers must be finite ({m}, 3), got {S_in.shape}", source=src)
        T0 = gauge_transform(S_in)
        S0 = apply(T0, S_in)
    plan = _planarity(S0)
    if plan < min_planarity:
        raise DataError(
            f"trackers are nearly coplanar (out-of-plane/in-plane spread {plan:.3f} < {min_planarity}); "
            "eqs. (4)-(5) are singular, move one tracker out of the plane",
            source=src,
        )
    if initial_points is None:
        return S0, trilaterate_linear(S0, readings)
    P_in = np.asarray(initial_points, dtype=float)
    if P_in.shape != (n, 3) or not np.isfinite(P_in).all():
        raise DataError(f"initial_points must be finite ({n}, 3), got {P_in.shape}", source=src)
    return S0, apply(T0, P_in)


def _polish_network(schur, x: Array, steps: int) -> Array:
    """Exact Gauss-Newton steps on the Schur-complemented normal equations (``lsmr`` is inexact)."""
    for _ in range(steps):
        *_, step, _ = schur(x)
        x = x + step
        if np.abs(step).max() < 1e-10 * max(1.0, float(np.abs(x).max())):
            break
    return x


def _check_solution(S: Array, min_planarity: float) -> None:
    """Refuse a solution in the mirror layout (``Z4 <= 0``) or with near-coplanar trackers."""
    if S[3, 2] <= 0:
        raise IdentificationError("solution flipped to the mirror layout (Z4 <= 0); check the tracker numbering")
    if _planarity(S) < min_planarity:
        raise DataError(
            f"trackers are nearly coplanar (out-of-plane/in-plane spread {_planarity(S):.3f} < {min_planarity})",
            source="self_calibrate",
        )


def self_calibrate(
    readings: DistanceReadings,
    *,
    offsets: bool = False,
    initial_trackers: ArrayLike | None = None,
    initial_points: ArrayLike | None = None,
    min_planarity: float = 0.05,
    ftol: float = 1e-12,
    xtol: float = 1e-12,
    max_nfev: int = 100,
    lsmr_tol: float = 1e-12,
    polish_steps: int = 3,
) -> NetworkSolution:
    """Self-calibrate an observation station from tracker distances only (eqs. 4-5).

    Parameters
    ----------
    readings : DistanceReadings
        ``m >= 4`` trackers, ``n`` points; every point read by >= 3 trackers (>= 4 without
        ``initial_points``).
    offsets : bool
        Also estimate one additive distance offset per tracker (mm).
    initial_trackers : (m, 3) array_like, optional
        Approximate tracker positions in any right-handed frame (mm), e.g. from the layout plan;
        they are moved into the gauge. Default: the closed-form guess from the distances.
    initial_points : (n, 3) array_like, optional
        Approximate points in the same frame as ``initial_trackers``. Default: linear trilateration.
    min_planarity : float
        Refuse layouts whose smallest/largest singular value of the centred tracker positions is
        below this (the trackers are then nearly coplanar and eqs. (4)-(5) nearly singular).
    ftol, xtol, max_nfev
        Passed to :func:`scipy.optimize.least_squares`.
    lsmr_tol : float
        ``atol``/``btol`` of its sparse ``lsmr`` trust-region solver (the defaults, 1e-6, stall
        on the offset problem, whose columns are nearly dependent).
    polish_steps : int
        Exact Gauss-Newton steps (Schur complement) after ``least_squares``, whose sparse
        ``lsmr`` trust-region steps are inexact.

    Returns
    -------
    NetworkSolution

    Raises
    ------
    DataError
        Fewer than 4 trackers, fewer points than :func:`min_points`, a point read by too few
        trackers, or near-coplanar trackers.
    IdentificationError
        If the adjustment does not converge or its normal matrix is singular.
    """
    _check_coverage(readings, offsets)
    m = readings.n_trackers
    S0, P0 = _start_layout(readings, initial_trackers, initial_points, min_planarity)
    x0 = np.concatenate([_pack_trackers(S0, _tracker_columns(m)), np.zeros(m if offsets else 0), P0.ravel()])
    fun, jac, schur = _adjustment(readings, offsets)
    schur(x0)  # refuses a singular geometry before iterating (raises IdentificationError)
    res = _least_squares(fun, jac, x0, ftol=ftol, xtol=xtol, max_nfev=max_nfev, lsmr_tol=lsmr_tol)
    x = _polish_network(schur, res.x, polish_steps)
    return _network_solution(readings, offsets, x, res, schur, fun, min_planarity)


def _least_squares(fun, jac, x0: Array, *, ftol: float, xtol: float, max_nfev: int, lsmr_tol: float):
    """``least_squares`` (trust region, sparse ``lsmr`` steps) on eqs. (4)-(5); not converging
    raises :class:`IdentificationError`."""
    with single_blas_thread():
        res = least_squares(
            fun,
            x0,
            jac=jac,
            method="trf",
            tr_solver="lsmr",
            x_scale="jac",
            ftol=ftol,
            xtol=xtol,
            gtol=None,
            max_nfev=max_nfev,
            tr_options={"atol": lsmr_tol, "btol": lsmr_tol},
        )
    if res.status <= 0:
        raise IdentificationError(f"multilateration did not converge: {res.message}")
    return res


def _network_solution(
    readings: DistanceReadings, offsets: bool, x: Array, res, schur, fun, min_planarity: float
) -> NetworkSolution:
    """The :class:`NetworkSolution` at the solution ``x``: covariances from the Schur complement,
    residuals in mm, ``sigma0``; a mirrored or near-coplanar layout is refused."""
    m, n = readings.n_trackers, readings.n_points
    p = 3 * m - 6 + (m if offsets else 0)
    cov_t, point_cov, gain, _, cond = schur(x)
    r = fun(x)
    S, o, P = _unpack(x, m, n, offsets)
    _check_solution(S, min_planarity)
    dof = readings.distance.size - x.size
    return NetworkSolution(
        tracker_ids=readings.tracker_ids,
        point_ids=readings.point_ids,
        tracker_positions=S,
        point_positions=P,
        offsets=o.copy(),
        parameter_names=_tracker_parameter_names(readings.tracker_ids, offsets),
        tracker_parameters=x[:p].copy(),
        tracker_covariance=cov_t,
        point_covariances=point_cov,
        residuals=r * readings.sigma,
        sigma0=float(np.sqrt(r @ r / dof)) if dof > 0 else float("nan"),
        dof=int(dof),
        condition=float(cond),
        nfev=int(res.nfev),
        solver_status=int(res.status),
        message=str(res.message),
        _gain=gain,
    )


def _adjustment(readings: DistanceReadings, offsets: bool) -> tuple:
    """Residual, sparse Jacobian and Schur solver of eqs. (4)-(5) for parameter vectors ``x``.

    ``x = [tracker parameters (3m - 6), offsets (m, optional), points (3n)]``; residuals are
    ``(d - |P - S| - o) / sigma``.
    """
    m, n = readings.n_trackers, readings.n_points
    cols = _tracker_columns(m)
    p_t = 3 * m - 6
    p = p_t + (m if offsets else 0)
    ti, pi = readings.tracker_index, readings.point_index
    w = 1.0 / readings.sigma
    k = ti.size

    # Sparsity structure (fixed): 3 tracker cols (masked), 1 offset col, 3 point cols per reading.
    t_cols = cols[ti]  # (k, 3)
    t_ok = t_cols >= 0
    p_cols = p + 3 * pi[:, None] + np.arange(3)
    rows_t = np.repeat(np.arange(k), 3).reshape(k, 3)
    row_list = [rows_t[t_ok], rows_t.ravel()]
    col_list = [t_cols[t_ok], p_cols.ravel()]
    if offsets:
        row_list.append(np.arange(k))
        col_list.append(p_t + ti)
    rows = np.concatenate(row_list)
    colsj = np.concatenate(col_list)

    def geometry(x: Array) -> tuple[Array, Array, Array]:
        S, o, P = _unpack(x, m, n, offsets)
        diff = P[pi] - S[ti]
        dist = np.linalg.norm(diff, axis=1)
        return diff / dist[:, None], dist, o

    def fun(x: Array) -> Array:
        _, dist, o = geometry(x)
        return (readings.distance - dist - o[ti]) * w

    def jac(x: Array) -> sp.csr_matrix:
        u, _, _ = geometry(x)
        uw = u * w[:, None]
        vals = [uw[t_ok], -uw.ravel()]
        if offsets:
            vals.append(-w)
        return sp.csr_matrix((np.concatenate(vals), (rows, colsj)), shape=(k, x.size))

    point_sum = sp.csr_matrix((np.ones(k), (pi, np.arange(k))), shape=(n, k))

    def schur(x: Array) -> tuple[Array, Array, Array, Array, float]:
        J = jac(x)
        return _schur(J[:, :p].toarray(), -geometry(x)[0] * w[:, None], point_sum, fun(x))

    return fun, jac, schur


def _pack_trackers(S: Array, cols: IntArray) -> Array:
    out = np.zeros(int(cols.max()) + 1)
    ok = cols >= 0
    out[cols[ok]] = S[ok]
    return out


def _schur(Jt: Array, H: Array, point_sum: sp.csr_matrix, r: Array) -> tuple[Array, Array, Array, Array, float]:
    """Covariances and the Gauss-Newton step from the normal equations, eliminating the points.

    ``Jt`` (k, p) is the tracker part of the Jacobian, ``H`` (k, 3) the point part (one point per
    reading), ``point_sum`` (n, k) sums readings per point, ``r`` (k,) the weighted residuals.
    ``N = [[A, B], [B^T, D]]`` with ``D`` block-diagonal 3x3: ``C_T = (A - B D^-1 B^T)^-1``,
    ``G_i = D_i^-1 B_i^T``, ``C_Pi = D_i^-1 + G_i C_T G_i^T``. Cost linear in ``n``.
    """
    n, k = point_sum.shape
    p = Jt.shape[1]
    A = Jt.T @ Jt
    D = (point_sum @ (H[:, :, None] * H[:, None, :]).reshape(k, 9)).reshape(n, 3, 3)
    Bt = (point_sum @ (H[:, :, None] * Jt[:, None, :]).reshape(k, 3 * p)).reshape(n, 3, p)
    gt = -(Jt.T @ r)
    gp = -(point_sum @ (H * r[:, None]))
    ev_d = np.linalg.eigvalsh(D)
    bad = ~(ev_d[:, 0] > 1e-10 * ev_d[:, 2])
    if bad.any():
        j = int(np.argmax(bad))
        raise IdentificationError(f"point index {j}: its position is undetermined (the trackers reading it are degenerate)")
    Dinv = np.linalg.inv(D)
    G = Dinv @ Bt  # (n, 3, p)
    Sred = A - np.einsum("nap,naq->pq", Bt, G)
    dscale = 1.0 / np.sqrt(np.clip(np.diag(Sred), 1e-300, None))
    Ss = Sred * dscale[:, None] * dscale[None, :]
    ev = np.linalg.eigvalsh(Ss)
    cond = float(ev[-1] / ev[0]) if ev[0] > 0 else float("inf")
    if not np.isfinite(cond) or cond > 1e12:
        raise IdentificationError(
            f"multilateration normal matrix is singular (condition {cond:.1e}): trackers coplanar or points degenerate"
        )
    cov_t = dscale[:, None] * np.linalg.inv(Ss) * dscale[None, :]
    cov_t = 0.5 * (cov_t + cov_t.T)
    point_cov = Dinv + np.einsum("nap,pq,nbq->nab", G, cov_t, G)
    dt = cov_t @ (gt - np.einsum("nap,na->p", G, gp))
    dp = np.einsum("nab,nb->na", Dinv, gp) - np.einsum("nap,p->na", G, dt)
    return cov_t, point_cov, G, np.concatenate([dt, dp.ravel()]), cond
