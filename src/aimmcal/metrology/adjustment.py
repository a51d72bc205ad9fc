"""Joint adjustment of several observation stations that share points.

Unknowns: each non-reference station's pose and every point's position in the reference frame;
the normal equations are solved through the Schur complement of the 3x3 point blocks, so time
and memory grow linearly with the points. Poses and covariances follow the convention of
:mod:`aimmcal.metrology.uncertain`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.optimize import least_squares

from aimmcal._threads import single_blas_thread
from aimmcal.errors import DataError, IdentificationError
from aimmcal.metrology.uncertain import JointPointCovariance, PointSet, UncertainPose, _exp, _whitening, left_jacobian_so3
from aimmcal.registration import fit_rigid
from aimmcal.result import Solved
from aimmcal.transforms import Array, apply, homogeneous, invert, skew

__all__ = ["StationAdjustment", "adjust_stations"]

#: Condition number of the joint adjustment's normal matrix above which it is refused as singular.
_SINGULAR_CONDITION = 1e15


@dataclass(frozen=True)
class StationAdjustment(Solved):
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
    nfev : int
    solver_status : int
        ``least_squares``' status (> 0 converged; a result exists only then).
    message : str
        ``least_squares``' message.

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
    solver_status: int
    message: str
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


def _chain_start_poses(stations: Mapping[str, PointSet], reference: str, min_common: int) -> dict[str, Array]:
    """Start values ``T_ref_s``: closed-form fits chained breadth-first outward from the reference.

    Each station joins through the connected station it shares the most points with (at least
    ``min_common``); a station that never joins raises :class:`DataError`.
    """
    T0: dict[str, Array] = {reference: np.eye(4)}
    id_sets = {s: set(stations[s].ids) for s in stations}
    todo = [s for s in stations if s != reference]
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
    return T0


@dataclass(frozen=True)
class _Observations:
    """Every (station, point) reading of the adjustment, stacked.

    ``st`` ``(k,)`` is the station's index among the free stations (-1 = the reference), ``pt``
    ``(k,)`` the point's index in ``point_ids``, ``Q`` ``(k, 3)`` the readings in their station's
    frame (mm) and ``Wt`` ``(k, 3, 3)`` their whitening ``L^T`` (identity without covariances).
    """

    order: list[str]
    point_ids: tuple[str, ...]
    st: np.ndarray
    pt: np.ndarray
    Q: Array
    Wt: Array


def _stack_observations(stations: Mapping[str, PointSet], reference: str) -> _Observations:
    """The readings of all stations, the reference first; points numbered in order of first sight."""
    order = [reference] + [s for s in stations if s != reference]
    pid: list[str] = []
    seen: set[str] = set()
    for s in order:
        for i in stations[s].ids:
            if i not in seen:
                seen.add(i)
                pid.append(i)
    lookup = {v: j for j, v in enumerate(pid)}
    st_idx, pt_idx, q, Wl = [], [], [], []
    for k, s in enumerate(order):
        ps = stations[s]
        st_idx.append(np.full(len(ps.ids), k - 1))  # -1 = reference
        pt_idx.append(np.array([lookup[i] for i in ps.ids]))
        q.append(ps.points)
        Wl.append(_whitening(ps.covariances) if ps.covariances is not None else np.broadcast_to(np.eye(3), (len(ps.ids), 3, 3)))
    return _Observations(order, tuple(pid), np.concatenate(st_idx), np.concatenate(pt_idx), np.concatenate(q), np.concatenate(Wl))


def _start_points(obs: _Observations, T0: Mapping[str, Array]) -> Array:
    """Start points ``(n, 3)``: the mean over the stations reading each point of ``T0_s q``."""
    n = len(obs.point_ids)
    X0 = np.zeros((n, 3))
    cnt = np.bincount(obs.pt, minlength=n)
    for k, s in enumerate(obs.order):
        sel = obs.st == k - 1
        np.add.at(X0, obs.pt[sel], apply(T0[s], obs.Q[sel]))
    X0 /= cnt[:, None]
    return X0


@dataclass(frozen=True)
class _AdjustmentProblem:
    """Residuals ``L^T (R_s^T (X_j - t_s) - q_sj)`` of every reading and their sparse Jacobian.

    ``x = [(dtheta_s, dt_s) per free station (6 each), X_j per point (3 each)]`` perturbs the start
    rotations ``R0`` as ``Exp(dtheta) R0`` and the translations ``t0`` additively. ``rr``/``cc`` are
    the fixed rows and columns of the Jacobian's non-zeros.
    """

    obs: _Observations
    R0: Array
    t0: Array
    rr: np.ndarray
    cc: np.ndarray

    @property
    def p(self) -> int:
        return 6 * self.R0.shape[0]

    @property
    def n(self) -> int:
        return len(self.obs.point_ids)

    def unpack(self, x: Array) -> tuple[Array, Array, Array]:
        th = x[: self.p].reshape(-1, 6)
        R = _exp(th[:, :3]) @ self.R0
        return R, self.t0 + th[:, 3:], x[self.p :].reshape(self.n, 3)

    def _station_rotations(self, R: Array) -> Array:
        """``R_s`` of every reading's station (identity for the reference)."""
        free_obs = self.obs.st >= 0
        return np.where(free_obs[:, None, None], R[np.where(free_obs, self.obs.st, 0)], np.eye(3))

    def residuals(self, x: Array) -> Array:
        o = self.obs
        R, t, X = self.unpack(x)
        free_obs = o.st >= 0
        Rk = self._station_rotations(R)
        tk = np.where(free_obs[:, None], t[np.where(free_obs, o.st, 0)], 0.0)
        y = np.einsum("nji,nj->ni", Rk, X[o.pt] - tk)
        return np.einsum("nij,nj->ni", o.Wt, y - o.Q).ravel()

    def jacobian(self, x: Array) -> sp.csr_matrix:
        """``d r / d x``; ``d/dtheta`` of ``R0^T Exp(-theta) y`` is ``R0^T [Exp(-theta) y]_x J_l(-theta)``."""
        o = self.obs
        R, t, X = self.unpack(x)
        th = x[: self.p].reshape(-1, 6)[:, :3]
        JX = o.Wt @ np.swapaxes(self._station_rotations(R), 1, 2)  # d/dX
        fo = np.flatnonzero(o.st >= 0)
        y = X[o.pt[fo]] - t[o.st[fo]]
        Jlm = left_jacobian_so3(-th)[o.st[fo]]
        R0k = self.R0[o.st[fo]]
        Em = _exp(-th)[o.st[fo]]
        Jth = np.swapaxes(R0k, 1, 2) @ skew(np.einsum("nij,nj->ni", Em, y)) @ Jlm
        Js = np.concatenate([o.Wt[fo] @ Jth, -JX[fo]], axis=2)
        vals = np.concatenate([JX.ravel(), Js.ravel()])
        return sp.csr_matrix((vals, (self.rr, self.cc)), shape=(3 * o.Q.shape[0], self.p + 3 * self.n))


def _adjustment_problem(obs: _Observations, T0: Mapping[str, Array]) -> _AdjustmentProblem:
    """The problem at the start poses, with the Jacobian's sparsity pattern (3 point columns and
    6 station columns per residual row; none for the reference station's readings)."""
    free = obs.order[1:]
    R0 = np.stack([T0[s][:3, :3] for s in free])
    t0 = np.stack([T0[s][:3, 3] for s in free])
    p, k_obs, st, pt = 6 * len(free), obs.Q.shape[0], obs.st, obs.pt
    rows = np.repeat(np.arange(3 * k_obs).reshape(k_obs, 3), 3, axis=1).reshape(k_obs, 3, 3)
    cols_x = (p + 3 * pt[:, None, None] + np.arange(3)[None, None, :]).repeat(3, 1)
    fo = np.flatnonzero(st >= 0)
    rows_s = np.repeat(np.arange(3 * k_obs).reshape(k_obs, 3)[fo], 6, axis=1).reshape(-1, 3, 6)
    cols_s = (6 * st[fo, None, None] + np.arange(6)[None, None, :]).repeat(3, 1)
    rr = np.concatenate([rows.ravel(), rows_s.ravel()])
    cc = np.concatenate([cols_x.ravel(), cols_s.ravel()])
    return _AdjustmentProblem(obs, R0, t0, rr, cc)


def _polish(problem: _AdjustmentProblem, x: Array, steps: int) -> Array:
    """Exact Gauss-Newton steps (Schur complement): the ``lsmr`` trust-region steps are inexact."""
    for _ in range(steps):
        *_, cond, step = _schur_solve(problem.jacobian(x), problem.p, problem.n, problem.residuals(x))
        if not cond <= _SINGULAR_CONDITION:
            break
        x = x + step
        if np.abs(step).max() < 1e-12 * max(1.0, float(np.abs(x).max())):
            break
    return x


def _tangent_map(x: Array, p: int) -> Array:
    """``M = blockdiag(J_l(theta_s), I)`` ``(p, p)``: re-expresses the station covariance in the
    tangent at the estimate (``x_theta`` is not 0 there) as ``M cov M^T``."""
    ns = p // 6
    th = x[:p].reshape(ns, 6)[:, :3]
    M = np.zeros((ns, 6, 6))
    M[:, :3, :3] = left_jacobian_so3(th)
    M[:, 3:, 3:] = np.eye(3)
    Ms = np.zeros((p, p))
    for i in range(ns):
        Ms[6 * i : 6 * i + 6, 6 * i : 6 * i + 6] = M[i]
    return Ms


def _station_residuals(obs: _Observations, poses: Mapping[str, UncertainPose], X: Array) -> dict[str, Array]:
    """Per station ``q - T_ref_s^-1 X`` in its own frame (mm)."""
    resid = {}
    for k, s in enumerate(obs.order):
        sel = obs.st == k - 1
        resid[s] = obs.Q[sel] - apply(invert(poses[s].T), X[obs.pt[sel]])
    return resid


def _solve(problem: _AdjustmentProblem, x0: Array, max_nfev: int, polish_steps: int) -> tuple:
    """Sparse trust-region least squares (``lsmr`` steps), polished by exact Gauss-Newton steps.

    Returns ``least_squares``' result, the solution and the Schur factors ``S^-1``, ``G``, ``D^-1``
    of its normal matrix; a failed solve or a singular normal matrix raises
    :class:`IdentificationError`.
    """
    with single_blas_thread():
        res = least_squares(
            problem.residuals,
            x0,
            jac=problem.jacobian,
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
        x = _polish(problem, res.x, polish_steps)
        cov_s, G, Dinv, cond, _ = _schur_solve(problem.jacobian(x), problem.p, problem.n)
    if not cond <= _SINGULAR_CONDITION:
        raise IdentificationError(f"station adjustment is singular (condition {cond:.1e})")
    return res, x, cov_s, G, Dinv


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
    T0 = _chain_start_poses(stations, reference, min_common)
    obs = _stack_observations(stations, reference)
    problem = _adjustment_problem(obs, T0)
    p = problem.p
    x0 = np.concatenate([np.zeros(p), _start_points(obs, T0).ravel()])
    res, x, cov_s, G, Dinv = _solve(problem, x0, max_nfev, polish_steps)
    r = problem.residuals(x)
    dof = r.size - x0.size
    R, t, X = problem.unpack(x)
    Ms = _tangent_map(x, p)
    cov_st = Ms @ cov_s @ Ms.T
    poses = {reference: UncertainPose(np.eye(4), np.zeros((6, 6)))}
    for i, s in enumerate(obs.order[1:]):
        poses[s] = UncertainPose(homogeneous(R[i], t[i]), cov_st[6 * i : 6 * i + 6, 6 * i : 6 * i + 6])
    joint = JointPointCovariance(Dinv, -G, cov_s)
    return StationAdjustment(
        reference=reference,
        poses=poses,
        point_ids=obs.point_ids,
        points=X,
        point_covariances=joint.point_blocks(),
        residuals=_station_residuals(obs, poses, X),
        sigma0=float(np.sqrt(r @ r / dof)) if dof > 0 else float("nan"),
        dof=int(dof),
        station_covariance=cov_st,
        point_joint_covariance=joint,
        nfev=int(res.nfev),
        solver_status=int(res.status),
        message=str(res.message),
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
