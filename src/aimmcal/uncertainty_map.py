"""The uncertainty map: predicted TCP error of a calibrated model over the task workspace, and its check.

A grid of TCP positions spans the box of the task TCP positions; every grid point keeps one
orientation (that of one of the task configurations nearest the box centre: the one with which
the IK reaches the most grid points) and is reached by IK from the nearest task configurations
(points the IK does not reach are left out). At each configuration
``q`` the predicted TCP error is

    δp ~ N(0, C),   C = J_θ Σ_θ J_θᵀ + σ_q² J_q J_qᵀ,   predicted = E‖δp‖,

``Σ_θ`` the calibration's parameter covariance (``CalibrationResult.covariance``), ``J_θ`` the
identification Jacobian, ``J_q`` the positional joint Jacobian and ``σ_q`` the arm's repeatability
per joint (rad). ``E‖δp‖`` is evaluated with a fixed set of standard normal draws (as
:meth:`CalibrationResult.predicted_error_mm`), so the value is reproducible.

The check is a Monte Carlo of the whole fit: the calibrated model plays the truth; each draw
puts measurement noise from the stated covariance on its predicted measurements (``sigma_mm``
times ``sqrt(s²)``, the full ``covariance_mm2`` times ``s²``, or ``σ̂`` without stated
uncertainties — the noise level the parameter covariance was computed with), refits with
:func:`~aimmcal.identification.fit.identify_joint` (same free parameters, same data otherwise),
and measures ``‖p(refit, q) − p(calibrated, q + δq)‖`` at every grid point with a fresh
repeatability draw ``δq ~ N(0, σ_q² I)``. The mean over draws and points should match the
predicted mean (the ratio is ``monte_carlo_mean_mm / predicted_mean_mm``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import CalibrationResult, identify_joint
from aimmcal.kinematics.fk import forward_kinematics, joint_jacobian, tcp_position
from aimmcal.kinematics.ik import inverse_kinematics
from aimmcal.kinematics.model import KinematicModel
from aimmcal.result import Result
from aimmcal.transforms import Array

SEEDS = 8  # task configurations tried as IK starts for each grid point
ORIENTATIONS = 4  # candidate grid orientations (of the task configurations nearest the box centre)
NORM_SAMPLES = 4000
QLO = 0.1  # the grid's box: these quantiles (and 1 - QLO) of the task TCP positions per axis


@dataclass(frozen=True, eq=False)
class WorkspaceGrid:
    """Grid points of the task workspace and the configurations reaching them.

    Attributes
    ----------
    shape : (3,) tuple of int
        Points along x, y, z of the box.
    lower_mm, upper_mm : (3,) arrays
        The box (world, mm): the :data:`QLO` and ``1 - QLO`` quantiles of the task TCP positions per axis.
    T_world_tcp : (M, 4, 4) array
        All grid poses, x fastest: one common orientation, or at a point it does not reach, that of the nearest
        task configuration that does.
    q : (M, n_joints) array
        IK solutions (rad); rows where ``reached`` is False are meaningless.
    reached : (M,) bool array
    """

    shape: tuple[int, int, int]
    lower_mm: Array
    upper_mm: Array
    T_world_tcp: Array
    q: Array
    reached: Array


def workspace_grid(model: KinematicModel, task_q: ArrayLike, shape: tuple[int, int, int] = (5, 5, 3)) -> WorkspaceGrid:
    """Grid of TCP positions over the box of the task TCP positions, by IK.

    The box spans the :data:`QLO` to ``1 - QLO`` quantiles of the task TCP positions per axis (the min–max box of
    poses spread over the joint space has its corners out of reach: 20 of 75 points were reachable, the top
    slice none). Each point takes the orientation common to the grid (that of one of the :data:`ORIENTATIONS`
    task configurations nearest the box centre, the one reaching the most points); a point it does not reach
    takes that of the nearest of its :data:`SEEDS` nearest task configurations that reaches it.

    Parameters
    ----------
    model : KinematicModel
        The model whose IK places the grid (the calibrated one).
    task_q : (N, n_joints) array_like
        Task configurations (rad).
    shape : (nx, ny, nz)
        Points along each world axis (a 1 puts that axis at the box centre).
    """
    shape = tuple(int(s) for s in shape)
    if len(shape) != 3 or min(shape) < 1:
        raise DataError(f"grid shape must be three integers >= 1, got {shape}", source="uncertainty map")
    tq = model.check_joints(task_q, "task_q").reshape(-1, model.n_joints)
    p = tcp_position(model, tq)
    lo, hi = np.quantile(p, [QLO, 1 - QLO], axis=0)
    axes = [np.linspace(lo[k], hi[k], shape[k]) if shape[k] > 1 else np.array([0.5 * (lo[k] + hi[k])]) for k in range(3)]
    Z, Y, X = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    P = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    centre = 0.5 * (lo + hi)
    # candidate orientations: those of the ORIENTATIONS task configurations nearest the box centre;
    # the one that reaches the most grid points is kept (ties: the nearest)
    cand = np.argsort(np.linalg.norm(p - centre, axis=1))[: min(ORIENTATIONS, tq.shape[0])]
    Rc = forward_kinematics(model, tq[cand])[:, :3, :3]
    T = np.broadcast_to(np.eye(4), (len(cand), len(P), 4, 4)).copy()
    T[..., :3, :3] = Rc[:, None]
    T[..., :3, 3] = P
    k = min(SEEDS, tq.shape[0])
    order = np.argsort(np.linalg.norm(p[None, :, :] - P[:, None, :], axis=2), axis=1)[:, :k]  # (M, k)
    ik = inverse_kinematics(model, T[:, :, None], tq[order][None])  # (c, M, k)
    best = int(np.argmax(ik.solved.any(axis=2).sum(axis=1)))
    success, qs = ik.solved[best], ik.q[best]
    first = np.argmax(success, axis=1)
    idx = np.arange(len(P))
    T, q, reached = T[best], qs[idx, first], success[idx, first].copy()
    # a point the common orientation does not reach takes that of its nearest task configuration that reaches it
    # (IK from that configuration): the grid covers the task workspace, not only the part one orientation reaches
    miss = np.flatnonzero(~reached)
    if miss.size:
        Rn = forward_kinematics(model, tq[order[miss]].reshape(-1, model.n_joints))[:, :3, :3].reshape(miss.size, k, 3, 3)
        Tn = np.broadcast_to(np.eye(4), (miss.size, k, 4, 4)).copy()
        Tn[..., :3, :3] = Rn
        Tn[..., :3, 3] = P[miss, None]
        own = inverse_kinematics(model, Tn[:, :, None], tq[order[miss]][:, :, None])  # (miss, k, 1)
        ok = own.solved[..., 0]
        j = np.argmax(ok, axis=1)
        got = ok[np.arange(miss.size), j]
        T[miss[got]] = Tn[got, j[got]]
        q[miss[got]] = own.q[got, j[got], 0]
        reached[miss[got]] = True
    return WorkspaceGrid(shape=shape, lower_mm=lo, upper_mm=hi, T_world_tcp=T, q=q, reached=reached)


def expected_norm_mm(C: ArrayLike, *, samples: int = NORM_SAMPLES, seed: int = 0) -> Array:
    """``E‖δp‖`` (mm) for ``δp ~ N(0, C)``, ``C`` of shape ``(..., 3, 3)`` (mm²), with fixed draws."""
    w = np.clip(np.linalg.eigvalsh(np.asarray(C, dtype=float)), 0.0, None)
    z2 = np.random.default_rng(seed).standard_normal((samples, 3)) ** 2
    return np.sqrt(np.einsum("...k,sk->...s", w, z2)).mean(axis=-1)


def predicted_covariance(result: CalibrationResult, q: ArrayLike, joint_sigma_rad: float = 0.0) -> Array:
    """``C = J_θ Σ_θ J_θᵀ + σ_q² J_q J_qᵀ`` ``(N, 3, 3)`` (mm²) of the calibrated TCP at ``q`` ``(N, n)``."""
    C = result.predicted_tcp_covariance(q)
    if joint_sigma_rad > 0:
        _, Jq = joint_jacobian(result.model, q)
        C = C + joint_sigma_rad**2 * np.einsum("nij,nkj->nik", Jq[:, :3], Jq[:, :3])
    return C


@dataclass(frozen=True, eq=False)
class UncertaintyMap(Result):
    """Predicted and Monte-Carlo TCP error (mm) at the reached grid points.

    ``success`` is True when every Monte Carlo refit succeeded (``status`` ``"ok"``, else
    ``"failed_draws"``); ``message`` counts them.

    Attributes
    ----------
    grid : WorkspaceGrid
    points_mm : (M, 3) array
        Reached grid points (world, mm).
    q : (M, n_joints) array
    predicted_mm : (M,) array
        ``E‖δp‖`` from the parameter covariance and the repeatability.
    parameter_mm : (M,) array
        The same from the parameter covariance alone.
    monte_carlo_mm : (M,) array
        Mean over the draws of the refit's error (nan if no draw was made).
    draws, failed_draws : int
        Monte Carlo refits made and refits that did not succeed (left out).
    joint_sigma_rad : float
    seconds : float
        Wall time of the Monte Carlo.
    """

    grid: WorkspaceGrid
    points_mm: Array
    q: Array
    predicted_mm: Array
    parameter_mm: Array
    monte_carlo_mm: Array
    draws: int
    failed_draws: int
    joint_sigma_rad: float
    seconds: float

    @property
    def success(self) -> bool:
        return self.failed_draws == 0

    @property
    def status(self) -> str:
        return "ok" if self.success else "failed_draws"

    @property
    def message(self) -> str:
        return f"{self.draws - self.failed_draws} of {self.draws} Monte Carlo refits succeeded"

    @property
    def predicted_mean_mm(self) -> float:
        return float(self.predicted_mm.mean())

    @property
    def predicted_max_mm(self) -> float:
        return float(self.predicted_mm.max())

    @property
    def monte_carlo_mean_mm(self) -> float:
        return float(self.monte_carlo_mm.mean())

    @property
    def ratio(self) -> float:
        """Monte Carlo mean / predicted mean (≈ 1 when the covariance tells the truth)."""
        return self.monte_carlo_mean_mm / self.predicted_mean_mm

    def to_dict(self) -> dict:
        """The results-JSON object ``uncertainty_map``."""
        return {
            "points": int(len(self.points_mm)),
            "grid": list(self.grid.shape),
            "grid_points": int(self.grid.reached.size),
            "predicted_mean_mm": self.predicted_mean_mm,
            "predicted_max_mm": self.predicted_max_mm,
            "parameter_only_mean_mm": float(self.parameter_mm.mean()),
            "monte_carlo_mean_mm": self.monte_carlo_mean_mm,
            "monte_carlo_over_predicted": self.ratio,
            "monte_carlo_draws": self.draws - self.failed_draws,
            "failed_draws": self.failed_draws,
            "repeatability_urad": self.joint_sigma_rad * 1e6,
            "box_mm": [self.grid.lower_mm.tolist(), self.grid.upper_mm.tolist()],
        }


def _noise_factor(result: CalibrationResult, data: Measurements, rng: np.random.Generator, draws: int) -> Array:
    """``(draws, N, 3)`` measurement noise with the stated covariance scaled by the fit's ``s²``."""
    n = len(data)
    z = rng.standard_normal((draws, n, 3))
    if data.covariance_mm2 is not None:
        L = np.linalg.cholesky(np.asarray(data.covariance_mm2) * result.variance_factor)
        return (z.reshape(draws, 3 * n) @ L.T).reshape(draws, n, 3)
    if data.sigma_mm is not None:
        return z * (np.asarray(data.sigma_mm) * np.sqrt(result.variance_factor))[None, :, None]
    return z * result.sigma_hat


def uncertainty_map(
    result: CalibrationResult,
    data: Measurements,
    task_q: ArrayLike,
    rng: np.random.Generator,
    *,
    shape: tuple[int, int, int] = (5, 5, 3),
    joint_sigma_rad: float = 0.0,
    draws: int = 50,
) -> UncertaintyMap:
    """Predicted TCP error over the task workspace, checked by a Monte Carlo of the whole fit.

    Parameters
    ----------
    result : CalibrationResult
        A joint fit (:func:`~aimmcal.identification.fit.identify_joint`) of ``data``.
    data : Measurements
        The data of that fit (its ``q``, ``target``, ``sigma_mm`` / ``covariance_mm2`` are reused;
        its positions are replaced by the draws').
    task_q : (N, n_joints) array_like
        Task configurations (rad) whose TCP box the grid spans.
    rng : numpy.random.Generator
        Draws the measurement noise and the repeatability of the Monte Carlo.
    shape : (nx, ny, nz)
        Grid points per world axis.
    joint_sigma_rad : float
        The arm's repeatability per joint (rad, standard deviation); 0 leaves it out.
    draws : int
        Monte Carlo refits (0: prediction only, ``monte_carlo_mm`` nan).
    """
    import time

    if not np.isfinite(joint_sigma_rad) or joint_sigma_rad < 0:
        raise DataError(f"joint_sigma_rad must be finite and >= 0, got {joint_sigma_rad}", source="uncertainty map")
    if int(draws) < 0:
        raise DataError(f"draws must be >= 0, got {draws}", source="uncertainty map")
    grid = workspace_grid(result.model, task_q, shape)
    if not grid.reached.any():
        raise DataError(f"no grid point of the {shape} grid is reachable by IK with the task orientation", source="uncertainty map")
    q = grid.q[grid.reached]
    pred = expected_norm_mm(predicted_covariance(result, q, joint_sigma_rad))
    par = expected_norm_mm(predicted_covariance(result, q, 0.0))
    t0 = time.perf_counter()
    draws = int(draws)
    p_true = tcp_position(result.model, data.q, target=data.target)
    noise = _noise_factor(result, data, rng, draws)
    errors, failed = [], 0
    for d in range(draws):  # one refit per draw: the fit itself is the batch
        m = Measurements(
            q=data.q,
            p_world=p_true + noise[d],
            sigma_mm=data.sigma_mm,
            covariance_mm2=data.covariance_mm2,
            target=data.target,
            source=f"Monte Carlo draw {d}",
        )
        fit = identify_joint(result.nominal, m, free=result.free, initial=result.model)
        dq = rng.normal(0.0, joint_sigma_rad, q.shape) if joint_sigma_rad > 0 else 0.0
        if not fit.success:
            failed += 1
            continue
        errors.append(np.linalg.norm(tcp_position(fit.model, q) - tcp_position(result.model, q + dq), axis=1))
    mc = np.mean(errors, axis=0) if errors else np.full(len(q), np.nan)
    return UncertaintyMap(
        grid=grid,
        points_mm=grid.T_world_tcp[grid.reached, :3, 3],
        q=q,
        predicted_mm=pred,
        parameter_mm=par,
        monte_carlo_mm=mc,
        draws=draws,
        failed_draws=failed,
        joint_sigma_rad=float(joint_sigma_rad),
        seconds=time.perf_counter() - t0,
    )
