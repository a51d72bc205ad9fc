"""Joint identification of all identifiable parameters by nonlinear least squares.

Residuals are the per-axis differences ``p_measured − p_model`` (mm) of the TCP position
(eq. 11), optionally weighted by ``1/σ``; the Jacobian is the analytic identification
Jacobian of :func:`aimmcal.kinematics.identification_jacobian` restricted to the free
parameters; columns are scaled by their norms (``x_scale="jac"``). The standard
uncertainty of the estimate is ``σ̂² (JᵀJ)⁻¹`` with ``σ̂² = SSR / (m − p)``.

A plain fit hands scipy not the ``3N × k`` problem but the R factor of ``[J | r]`` (``(k + 1) × (k + 1)``,
built in blocks of :data:`REDUCE_BLOCK` poses): same cost, gradient and ``JᵀJ`` at every ``x``, hence the
same steps, with memory and per-iteration work independent of ``N`` (docs/identification.md).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import solve_triangular
from scipy.optimize import least_squares

from aimmcal._threads import one_blas_thread, single_blas_thread
from aimmcal.errors import IdentificationError
from aimmcal.identification.data import Measurements
from aimmcal.identification.identifiability import IdentifiabilityReport, analyze_identifiability
from aimmcal.kinematics.fk import identification_jacobian, jacobian_and_position, tcp_position
from aimmcal.kinematics.model import KinematicModel
from aimmcal.result import Result
from aimmcal.transforms import Array

LOSSES = ("linear", "huber", "soft_l1", "cauchy")
#: Configurations per block in :meth:`CalibrationResult.predicted_error_mm` (a block of 4000 draws is 8 MB).
PREDICTION_CHUNK = 256
#: Poses per block when the least-squares problem is reduced to its R factor (12 288 rows); 0 hands
#: scipy the whole m-row problem instead (what ``bench/bench_core.py`` does to time finite differences).
REDUCE_BLOCK = 4096


@dataclass(frozen=True, eq=False)
class CalibrationResult(Result):
    """Frozen result of an identification.

    Attributes
    ----------
    method : str
        ``"joint"`` or ``"paper"``.
    nominal : KinematicModel
        The model the identification started from.
    model : KinematicModel
        The calibrated model (fixed parameters keep their starting values).
    free : tuple of str
        Names of the estimated parameters.
    estimate, std : (p_free,) arrays
        Estimates and standard uncertainties (mm, rad).
    covariance : (p_free, p_free) array
        ``σ̂² (JᵀJ)⁻¹`` (mm², rad², mixed).
    residuals : (N, 3) array
        ``p_measured − p_model`` per pose and axis at the solution (mm).
    sigma_hat : float
        Estimated measurement standard deviation per axis (mm): ``sqrt(SSR / (3N − p))`` of
        the unweighted residuals.
    variance_factor : float
        ``s²`` of the weighted residuals (≈ 1 when the stated ``sigma_mm`` are right; 1.0
        when no uncertainties were given, the covariance then uses ``sigma_hat``).
    identifiability : IdentifiabilityReport
        Rank, condition number, fixed parameters and why.
    jacobian : (3N, p_free) array
        Unweighted identification Jacobian at the solution.
    iterations : int
        Function evaluations (joint fit) or outer loops (paper method).
    solver_status : int
        The status code of :func:`scipy.optimize.least_squares` (``> 0``: converged).
    message : str
        The solver's message.
    success : bool
        The fit gave an estimate (joint fit: ``solver_status > 0``; paper method: a finite RMS).
    status : str
        ``"converged"`` (``solver_status > 0``) or ``"not_converged"`` (property).
    downweighted_rows : tuple of int
        Source rows whose robust weight fell below 0.5 (empty with ``loss="linear"``).
    history : tuple of float
        RMS residual (mm) after each outer iteration (paper method) or start/end (joint fit).
    """

    method: str
    nominal: KinematicModel
    model: KinematicModel
    free: tuple[str, ...]
    estimate: Array
    std: Array
    covariance: Array
    residuals: Array
    sigma_hat: float
    variance_factor: float
    identifiability: IdentifiabilityReport
    jacobian: Array
    iterations: int
    solver_status: int
    message: str
    success: bool
    downweighted_rows: tuple[int, ...] = ()
    history: tuple[float, ...] = field(default_factory=tuple)

    @property
    def status(self) -> str:
        return "converged" if self.solver_status > 0 else "not_converged"

    @property
    def rank(self) -> int:
        return self.identifiability.rank

    @property
    def condition_number(self) -> float:
        return self.identifiability.condition_number

    @property
    def fixed(self) -> tuple[str, ...]:
        return self.identifiability.fixed_names

    @property
    def rms_mm(self) -> float:
        return float(np.sqrt((self.residuals**2).sum(axis=1).mean()))

    def std_of(self, name: str) -> float:
        """Standard uncertainty of a free parameter (nan if fixed)."""
        return float(self.std[self.free.index(name)]) if name in self.free else float("nan")

    def predicted_tcp_covariance(self, q: ArrayLike, *, target: ArrayLike | None = None) -> Array:
        """Covariance ``(N, 3, 3)`` (mm²) of the calibrated TCP (or ``target``'s point) at ``q``: ``J Σ Jᵀ``."""
        J = identification_jacobian(self.model, q, target=target, columns=self.model.index(list(self.free)))
        return (J @ self.covariance) @ np.swapaxes(J, -1, -2)

    def predicted_error_mm(self, q: ArrayLike, *, samples: int = 4000, seed: int = 0, target: ArrayLike | None = None) -> Array:
        """Expected TCP position error ``E‖δp‖`` (mm) at each configuration of ``q``.

        ``δp ~ N(0, J Σ Jᵀ)``: the error the parameter uncertainty alone leaves at a
        pose. The expectation of the norm is evaluated with a fixed set of ``samples``
        standard normal draws (local generator ``seed``), so the value is reproducible.
        Configurations are taken :data:`PREDICTION_CHUNK` at a time (the draws make a
        ``(chunk, samples)`` array).
        """
        C = self.predicted_tcp_covariance(q, target=target)
        w = np.clip(np.linalg.eigvalsh(C), 0.0, None)
        z2 = np.random.default_rng(seed).standard_normal((samples, 3)) ** 2
        flat = w.reshape(-1, 3)
        out = np.empty(flat.shape[0])
        for i in range(0, flat.shape[0], PREDICTION_CHUNK):
            out[i : i + PREDICTION_CHUNK] = np.sqrt(np.einsum("nk,sk->ns", flat[i : i + PREDICTION_CHUNK], z2)).mean(axis=-1)
        return out.reshape(w.shape[:-1])


def _check_enough(n_rows: int, n_free: int, source: str) -> None:
    if n_rows < n_free:
        raise IdentificationError(
            f"{source}: {n_rows // 3} usable poses give {n_rows} equations for {n_free} identifiable parameters; "
            f"need at least {int(np.ceil(n_free / 3))} poses (2–3× that is advisable)"
        )


def covariance_from_jacobian(J: Array, residuals: Array, n_free: int, *, n_rows: int | None = None) -> tuple[Array, float]:
    """``s² (JᵀJ)⁻¹`` via the SVD of the column-scaled ``J``, ``s² = ‖r‖² / (m − p)``; returns ``(cov, s)``.

    With whitened ``J`` and residuals, ``s²`` is the variance factor (≈ 1 when the stated
    uncertainties are right); with plain ones it is the per-axis noise variance (mm²).
    ``n_rows``: the number of equations ``m`` when ``J`` and ``residuals`` are a reduced form
    with the same ``JᵀJ`` and ``‖r‖²`` (the R factor of ``[J | r]``); default ``J.shape[0]``.
    """
    m = J.shape[0] if n_rows is None else n_rows
    dof = max(m - n_free, 1)
    s2 = float((residuals**2).sum() / dof)
    norms = np.linalg.norm(J, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    A = J / norms
    if A.shape[0] > A.shape[1]:
        A = np.linalg.qr(A, mode="r")  # same JᵀJ, p × p
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    inv = (Vt.T / s**2) @ Vt
    cov = s2 * inv / np.outer(norms, norms)
    return cov, float(np.sqrt(s2))


def _compliance_names(nominal: KinematicModel, compliance: Sequence[int] | None) -> list[str]:
    """``jointJ.c`` of the 1-based revolute joints in ``compliance`` (checked)."""
    names = []
    for j in compliance or ():
        if isinstance(j, bool) or not isinstance(j, (int, np.integer)) or not 1 <= j <= nominal.n_joints:
            raise IdentificationError(f"compliance joints are 1-based joint numbers 1..{nominal.n_joints}, got {j!r}")
        if nominal.joint_types[j - 1] != "revolute":
            raise IdentificationError(f"joint {j} is prismatic: only revolute joints have a compliance")
        names.append(f"joint{j}.c")
    return names


def _with_compliance(
    nominal: KinematicModel,
    start: KinematicModel,
    compliance: Sequence[int] | None,
    free: Sequence[str] | None,
    candidates: Sequence[str] | None,
):
    """Attach the load model (unit load if none), re-freeze its reference, add the ``jointJ.c`` to free/candidates."""
    if compliance is None and nominal.load is None and start.load is None:
        return nominal, start, free, candidates
    from aimmcal.kinematics.compliance import LoadModel

    names = _compliance_names(nominal, compliance)
    load = nominal.load or start.load or LoadModel()
    placed = (*start.base_parameter_names, *start.tool_parameter_names)
    reference = nominal.with_parameters({n: start[n] for n in placed})
    nominal = nominal.with_load(load, reference=reference)
    start = start.with_load(load, reference=reference)
    if start.parameter_names != nominal.parameter_names:
        raise IdentificationError(
            f"the initial model {start.name!r} does not have the parameters of {nominal.name!r} "
            f"(targets {start.targets} vs {nominal.targets})"
        )
    free, candidates = _asked(nominal, names, free, candidates)
    return nominal, start, free, candidates


def _asked(
    nominal: KinematicModel, names: Sequence[str], free: Sequence[str] | None, candidates: Sequence[str] | None
) -> tuple[list[str] | None, list[str] | None]:
    """``free`` (or, when the choice is automatic, ``candidates``, default the geometric parameters)
    with the non-geometric ``names`` asked for appended."""
    if not names:
        return free, candidates
    if free is not None:
        return list(free) + [n for n in names if n not in set(free)], candidates
    base = list(nominal.geometric_parameter_names) if candidates is None else list(candidates)
    return free, base + [n for n in names if n not in set(base)]


def _transmission_terms(nominal: KinematicModel, transmission: Sequence[tuple[int, int]]) -> list[tuple[int, int]]:
    """The ``(joint (1-based), order)`` terms asked for (checked: revolute joints, orders 1 … 8)."""
    from aimmcal.kinematics.model import MAX_HARMONIC

    terms = []
    for term in transmission:
        try:
            j, h = (int(v) for v in term)
        except (TypeError, ValueError):
            raise IdentificationError(f"a transmission term is (joint, order), got {term!r}") from None
        if not 1 <= j <= nominal.n_joints or nominal.joint_types[j - 1] != "revolute":
            raise IdentificationError(f"transmission term {term!r}: joints are revolute joints 1..{nominal.n_joints}")
        if not 1 <= h <= MAX_HARMONIC:
            raise IdentificationError(f"transmission term {term!r}: orders are 1..{MAX_HARMONIC}")
        terms.append((j, h))
    return terms


def _with_transmission(
    nominal: KinematicModel,
    start: KinematicModel,
    transmission: Sequence[tuple[int, int]] | None,
    free: Sequence[str] | None,
    candidates: Sequence[str] | None,
):
    """Give both models the transmission terms (the start's values kept, new ones at 0) and add their
    ``jointJ.sinH``/``cosH`` to free/candidates."""
    if not transmission:
        return nominal, start, free, candidates
    terms = sorted(set(_transmission_terms(nominal, transmission)) | set(start.transmission_terms))
    nominal, start = nominal.with_transmission(terms), start.with_transmission(terms)
    asked = set(_transmission_terms(nominal, transmission))
    names = [n for n in nominal.transmission_parameter_names if _term_of(n) in asked]
    free, candidates = _asked(nominal, names, free, candidates)
    return nominal, start, free, candidates


def _term_of(name: str) -> tuple[int, int]:
    from aimmcal.kinematics.model import parse_transmission_name

    j, _, h = parse_transmission_name(name)
    return j, h


#: ρ(z) of scipy's robust losses (z = (f / C)²): the robust objective is C² Σ ρ(z).
_RHO = {
    "huber": lambda z: np.where(z <= 1, z, 2 * np.sqrt(z) - 1),
    "soft_l1": lambda z: 2 * (np.sqrt(1 + z) - 1),
    "cauchy": np.log1p,
}
#: ρ'(z): the weight of a residual with z = (f / C)² under each loss.
_WEIGHT = {"huber": lambda z: np.where(z <= 1, 1.0, z**-0.5), "soft_l1": lambda z: (1 + z) ** -0.5, "cauchy": lambda z: 1 / (1 + z)}


class _Evaluations:
    """The last evaluations of one :func:`identify_joint` call, where scipy asks twice at the same ``x``.

    The one mutable object of a fit, shared by its passes and written only by the
    :class:`_JointProblem` methods named below:

    - ``fun_x``, ``fun_R``: the reduced problem's R at the last :meth:`_JointProblem.fun_reduced`
      call (scipy asks for the Jacobian at the same ``x`` next: :meth:`~_JointProblem.jac_reduced`
      reuses it);
    - ``jac_x``, ``jac_R``: R at the last :meth:`~_JointProblem.jac_reduced` call (the whitened
      ``[J | r]`` at the solution gives the covariance);
    - ``full_x``, ``full_J``: the unweighted Jacobian of the last :meth:`~_JointProblem.jac` call
      with every row in (scipy evaluates it at every accepted step, the solution included).
    """

    __slots__ = ("fun_x", "fun_R", "jac_x", "jac_R", "full_x", "full_J")

    def __init__(self) -> None:
        self.fun_x = self.fun_R = self.jac_x = self.jac_R = self.full_x = self.full_J = None

    @staticmethod
    def at(x_cached: Array | None, value: Array | None, x: Array) -> Array | None:
        """``value`` when it was computed at exactly ``x``, else None."""
        return value if x_cached is not None and np.array_equal(x_cached, x) else None


def _whitener(data: Measurements, w: Array, rows: Array):
    """``a -> W a`` for stacked (3m,) residuals or (3m, p) Jacobians of the rows in ``rows``."""
    if data.covariance_mm2 is None:
        w3 = np.repeat(w[rows], 3)
        return lambda a: a * (w3 if a.ndim == 1 else w3[:, None])
    keep3 = np.repeat(rows, 3)
    L = np.linalg.cholesky(data.covariance_mm2[np.ix_(keep3, keep3)])
    return lambda a: solve_triangular(L, a, lower=True, check_finite=False)


@dataclass(frozen=True, eq=False)
class _JointProblem:
    """One pass of :func:`identify_joint`: residuals ``p_measured − p_model`` of the rows in, whitened.

    ``x`` are the values of the free parameters (columns ``idx`` of the model's vector, the others
    at ``base``); ``w`` the per-row ``1/σ``; ``robust_v`` ``(N, 3)`` the per-component weights of an
    IRLS pass (None: plain). The methods are pure functions of ``x`` except for the reuse of
    ``memo`` (:class:`_Evaluations`).
    """

    start: KinematicModel
    data: Measurements
    codes: Array | None
    idx: Array
    base: Array
    w: Array
    rows_in: Array
    white: Callable[[Array], Array]
    memo: _Evaluations
    robust_v: Array | None = None

    @classmethod
    def build(cls, start: KinematicModel, data: Measurements, codes: Array | None, idx: Array) -> _JointProblem:
        w = np.ones(len(data)) if data.sigma_mm is None else 1.0 / data.sigma_mm
        rows_in = np.ones(len(data), dtype=bool)
        white = _whitener(data, w, rows_in)
        return cls(start, data, codes, idx, start.parameters.copy(), w, rows_in, white, _Evaluations())

    def with_rows(self, rows_in: Array) -> _JointProblem:
        """The plain problem of the rows ``rows_in`` (bool ``(N,)``)."""
        return replace(self, rows_in=rows_in, white=_whitener(self.data, self.w, rows_in), robust_v=None)

    @property
    def k(self) -> int:
        return len(self.idx)

    def params(self, x: Array) -> Array:
        p = self.base.copy()
        p[self.idx] = x
        return p

    def _target(self, rows: Array) -> Array | None:
        return None if self.codes is None else self.codes[rows]

    def fun(self, x: Array) -> Array:
        """Whitened residuals ``(3m,)`` of the rows in."""
        d, r_in = self.data, self.rows_in
        r = d.p_world[r_in] - tcp_position(self.start, d.q[r_in], parameters=self.params(x), target=self._target(r_in))
        return self.white(r.ravel())

    def jac(self, x: Array) -> Array:
        """``∂fun/∂x`` ``(3m, k)``; with every row in, the unweighted Jacobian is kept in ``memo``."""
        d, r_in = self.data, self.rows_in
        J = identification_jacobian(
            self.start, d.q[r_in], parameters=self.params(x), target=self._target(r_in), columns=self.idx
        ).reshape(-1, self.k)
        if r_in.all():
            self.memo.full_x, self.memo.full_J = x.copy(), J  # white() returns a new array
        W = self.white(J)
        W *= -1.0
        return W

    def residuals_all(self, x: Array) -> Array:
        """Weighted residuals ``(N, 3)`` of every row (no covariance: per-row σ weights)."""
        d = self.data
        return (d.p_world - tcp_position(self.start, d.q, parameters=self.params(x), target=self.codes)) * self.w[:, None]

    def reduced(self, x: Array) -> Array:
        """R factor ``(k + 1, k + 1)`` of ``[∂fun/∂x | fun]`` over the rows in, built block by block."""
        d, k = self.data, self.k
        p_ = self.params(x)
        rows = np.flatnonzero(self.rows_in)
        R = np.zeros((0, k + 1))
        for i in range(0, rows.size, REDUCE_BLOCK):
            r = rows[i : i + REDUCE_BLOCK]
            Jr, pos, _ = jacobian_and_position(self.start, d.q[r], parameters=p_, target=self._target(r), columns=self.idx)
            w3 = np.repeat(self.w[r], 3)
            if self.robust_v is not None:
                w3 = w3 * self.robust_v[r].ravel()
            A = np.empty((3 * r.size, k + 1))
            A[:, :k] = Jr.reshape(-1, k)
            A[:, :k] *= -w3[:, None]
            A[:, k] = (d.p_world[r] - pos).ravel() * w3
            R = np.linalg.qr(np.concatenate([R, A]), mode="r")
        if R.shape[0] < k + 1:
            R = np.concatenate([R, np.zeros((k + 1 - R.shape[0], k + 1))])
        return R

    def fun_reduced(self, x: Array) -> Array:
        """``Qᵀf`` ``(k + 1,)``: the last column of :meth:`reduced` (kept in ``memo`` for :meth:`jac_reduced`)."""
        R = self.reduced(x)
        self.memo.fun_x, self.memo.fun_R = x.copy(), R
        return R[:, self.k].copy()

    def jac_reduced(self, x: Array) -> Array:
        """``R_J`` ``(k + 1, k)``: the first ``k`` columns of :meth:`reduced` (the residual call's when at ``x``)."""
        R = _Evaluations.at(self.memo.fun_x, self.memo.fun_R, x)
        if R is None:
            R = self.reduced(x)
        self.memo.jac_x, self.memo.jac_R = x.copy(), R
        return R[:, : self.k].copy()


@dataclass(frozen=True)
class _SolverOptions:
    max_nfev: int
    ftol: float
    xtol: float
    gtol: float


def _solve(
    problem: _JointProblem, x_start: Array, loss: str, opts: _SolverOptions, f_scale: float = 1.0, *, need_fun: bool = False
):
    """One :func:`scipy.optimize.least_squares` run (trust-region reflective) on ``problem``.

    A plain fit with per-row weights gets the ``(k + 1)``-row problem ``[R_J | Qᵀf]`` of the QR
    factorisation ``[J | f] = Q R``, which has the same cost, gradient and ``JᵀJ`` at every ``x``
    (so the same trust-region steps) without an ``m × k`` matrix per iteration.
    """
    small = loss == "linear" and problem.data.covariance_mm2 is None and not need_fun and REDUCE_BLOCK > 0
    with single_blas_thread():
        return least_squares(
            problem.fun_reduced if small else problem.fun,
            x_start,
            jac=problem.jac_reduced if small else problem.jac,
            x_scale="jac",
            method="trf",
            loss=loss,
            f_scale=f_scale,
            max_nfev=opts.max_nfev,
            ftol=opts.ftol,
            xtol=opts.xtol,
            gtol=opts.gtol,
        )


def _robust_cost(f: Array, C: float, rho) -> float:
    """The robust objective ``C² Σ ρ((f / C)²)``."""
    return C**2 * float(rho((f / C) ** 2).sum())


def _irls(problem: _JointProblem, loss: str, x0: Array, f_scale_sigma: float, opts: _SolverOptions) -> tuple[Array, Array, float]:
    """Robust pass by iteratively re-weighted least squares; returns ``(x, residuals (m, 3), C)``.

    A plain solve from ``x0`` gives the scale ``C = f_scale_sigma · 1.4826 · MAD`` of its residuals;
    then, repeatedly, every residual component gets the weight ``sqrt(ρ'(z))`` of its current
    ``z = (f / C)²`` (the ``robust_v`` of the pass's problem) and the weighted problem is solved
    from the last solution, until the robust objective ``C² Σ ρ(z)`` falls by less than ``ftol``
    of itself (or ``max_nfev`` passes). Each pass does not raise the objective (the weighted
    problem majorises it for these concave ρ), and its fixed point has the robust gradient zero.
    """
    x = _solve(problem, x0, "linear", opts).x
    f = problem.residuals_all(x)
    mad = 1.4826 * np.median(np.abs(f - np.median(f)))
    C = f_scale_sigma * max(mad, 1e-12)
    rho, weight = _RHO[loss], _WEIGHT[loss]
    cost = _robust_cost(f, C, rho)
    for _ in range(max(1, opts.max_nfev)):
        weighted = replace(problem, robust_v=np.sqrt(weight((f / C) ** 2)))
        x_new = _solve(weighted, x, "linear", opts).x
        f_new = problem.residuals_all(x_new)
        cost_new = _robust_cost(f_new, C, rho)
        if cost_new > cost:  # cannot happen in exact arithmetic: rounding at the optimum
            break
        done = cost - cost_new <= opts.ftol * cost
        x, f, cost = x_new, f_new, cost_new
        if done:
            break
    return x, f, C


def _robust_fit(
    problem: _JointProblem, x0: Array, loss: str, f_scale_sigma: float, opts: _SolverOptions
) -> tuple[_JointProblem, object, tuple[int, ...]]:
    """Plain pass, robust pass scaled by the residual spread, then a plain pass on the inliers.

    Inliers are the rows whose robust weight is >= 0.5, so the covariance is that of ordinary least
    squares. Without a full covariance the robust pass is IRLS on the reduced problem (memory
    bounded, no ``m × k`` matrix), to the stationary point of ``C² Σ ρ(f²/C²)`` that scipy's robust
    loss solves for (the same gradient ``Σ ρ'(z) f ∇f = 0``; docs/identification.md). Returns the
    inliers' problem, its solution and the source rows left out.
    """
    data = problem.data
    if data.covariance_mm2 is None and REDUCE_BLOCK > 0:
        x_rob, f_rob, f_scale = _irls(problem, loss, x0, f_scale_sigma, opts)
    else:
        pre = _solve(problem, x0, "linear", opts, need_fun=True)  # its residuals give the robust scale
        mad = 1.4826 * np.median(np.abs(pre.fun - np.median(pre.fun)))
        f_scale = f_scale_sigma * max(mad, 1e-12)
        rob = _solve(problem, pre.x, loss, opts, f_scale)
        x_rob, f_rob = rob.x, rob.fun
    z = (np.abs(f_rob.reshape(-1, 3)) / f_scale) ** 2
    weights = _WEIGHT[loss](z).min(axis=1)
    downweighted = tuple(int(r) for r in data.rows[weights < 0.5])
    inliers = problem.with_rows(weights >= 0.5)
    _check_enough(3 * int(inliers.rows_in.sum()), problem.k, data.source)
    return inliers, _solve(inliers, x_rob, "linear", opts), downweighted


def _free_parameters(
    nominal: KinematicModel,
    start: KinematicModel,
    data: Measurements,
    codes: Array | None,
    free: Sequence[str] | None,
    candidates: Sequence[str] | None,
    rank_tol: float | None,
) -> tuple[IdentifiabilityReport, tuple[str, ...], Array]:
    """The identifiability report, the free parameters' names and their columns ``idx``.

    Identifiability is a property of the design (nominal arm: designed parallel axes are exactly
    parallel there), evaluated with the starting base and tool — and the starting compliances, which
    the payload's columns are proportional to (joint values only: the axes stay as designed).
    """
    kw = {} if rank_tol is None else {"rank_tol": rank_tol}
    placed = (
        *start.base_parameter_names,
        *start.tool_parameter_names,
        *start.target_parameter_names,
        *start.compliance_parameter_names,
        *start.transmission_parameter_names,
    )
    report = analyze_identifiability(
        nominal.with_parameters({n: start[n] for n in placed}),
        data.q,
        candidates=candidates if free is None else free,
        target=codes,
        **kw,
    )
    names = report.free if free is None else tuple(n for n in nominal.parameter_names if n in set(free))
    idx = np.array(nominal.index(list(names)), dtype=int)
    if free is not None and report.rank < len(names):
        lost = [f.name for f in report.fixed if f.name in set(names)]
        raise IdentificationError(
            f"{data.source}: the configurations determine only {report.rank} of the {len(names)} requested parameters; "
            f"{', '.join(lost)} cannot be separated ({report.fixed[0].reason if report.fixed else 'rank deficient'}); "
            f"measure at more, better spread positions"
        )
    _check_enough(3 * len(data), max(len(idx), report.structural_rank if free is None else 0), data.source)
    return report, names, idx


def _at_solution(problem: _JointProblem, model: KinematicModel, x: Array) -> tuple[Array, Array, Array, float]:
    """Unweighted Jacobian ``(3N, k)``, residuals ``(N, 3)``, covariance and ``s`` at the solution ``x``.

    The Jacobian and the whitened ``[J | r]`` are those scipy's last calls computed at ``x`` when
    it did (``memo``), else they are computed here.
    """
    data, k, memo = problem.data, problem.k, problem.memo
    J = _Evaluations.at(memo.full_x, memo.full_J, x)
    if J is not None:
        res = data.p_world - tcp_position(model, data.q, target=problem.codes)
    else:
        J, pos, _ = jacobian_and_position(model, data.q, target=problem.codes, columns=problem.idx)
        J = J.reshape(-1, k)
        res = data.p_world - pos
    keep = np.repeat(problem.rows_in, 3)
    R = _Evaluations.at(memo.jac_x, memo.jac_R, x)
    if R is not None:  # whitened [J | r] at the solution: same JᵀJ and ‖r‖² as the m rows
        cov, s = covariance_from_jacobian(R[:, :k], R[:, k], k, n_rows=int(keep.sum()))
    else:
        cov, s = covariance_from_jacobian(problem.white(J[keep]), problem.white(res.ravel()[keep]), k)
    return J, res, cov, s


def _joint_result(
    nominal: KinematicModel,
    problem: _JointProblem,
    report: IdentifiabilityReport,
    names: tuple[str, ...],
    sol,
    downweighted: tuple[int, ...],
    start_rms: float,
) -> CalibrationResult:
    """The :class:`CalibrationResult` of the solution ``sol`` of ``problem`` (its last pass)."""
    data = problem.data
    model = problem.start.with_parameters(problem.params(sol.x))
    J, res, cov, s = _at_solution(problem, model, sol.x)
    keep = np.repeat(problem.rows_in, 3)
    weighted = data.sigma_mm is not None or data.covariance_mm2 is not None
    return CalibrationResult(
        method="joint",
        nominal=nominal,
        model=model,
        free=names,
        estimate=sol.x.copy(),
        std=np.sqrt(np.diag(cov)),
        covariance=cov,
        residuals=res,
        sigma_hat=float(np.sqrt((res.ravel()[keep] ** 2).sum() / max(int(keep.sum()) - problem.k, 1))),
        variance_factor=float(s**2) if weighted else 1.0,
        identifiability=report,
        jacobian=J,
        iterations=int(sol.nfev),
        solver_status=int(sol.status),
        message=str(sol.message),
        success=bool(sol.status > 0),
        downweighted_rows=downweighted,
        history=(start_rms, float(np.sqrt((res**2).sum(1).mean()))),
    )


@one_blas_thread
def identify_joint(
    nominal: KinematicModel,
    data: Measurements,
    *,
    free: Sequence[str] | None = None,
    candidates: Sequence[str] | None = None,
    initial: KinematicModel | None = None,
    loss: str = "linear",
    f_scale_sigma: float = 3.0,
    max_nfev: int = 200,
    ftol: float = 1e-12,
    xtol: float = 1e-12,
    gtol: float = 1e-12,
    rank_tol: float | None = None,
    compliance: Sequence[int] | None = None,
    transmission: Sequence[tuple[int, int]] | None = None,
) -> CalibrationResult:
    """Fit all identifiable parameters at once (trust-region reflective, analytic Jacobian).

    The whole call runs with one BLAS thread (see :mod:`aimmcal._threads` and docs/benchmarks.md).

    Parameters
    ----------
    nominal : KinematicModel
        Starting model (its values are also the values of fixed parameters).
    data : Measurements
        Joint values and measured TCP positions in the world.
    free : sequence of str, optional
        Parameters to estimate. Default: chosen by :func:`analyze_identifiability` at the
        starting model among ``candidates``.
    candidates : sequence of str, optional
        Restrict the automatic choice to these.
    initial : KinematicModel, optional
        Start from these values instead of ``nominal`` (e.g. after a base/tool initialiser).
    loss : {"linear", "huber", "soft_l1", "cauchy"}
        Robust loss of :func:`scipy.optimize.least_squares`; ``f_scale`` is
        ``f_scale_sigma`` times a robust (MAD) estimate of the per-axis noise after a plain
        first pass. Rows whose robust weight falls below 0.5 are reported in
        ``downweighted_rows`` and left out of a final plain pass (and of the covariance).
    max_nfev, ftol, xtol, gtol : optimizer controls.
    compliance : sequence of int, optional
        Joints (1-based, revolute) whose compliance ``jointJ.c`` (rad/(N·m)) is estimated too
        (added to ``free``, or to the candidates). A nominal without a load model gets the unit
        load (:class:`~aimmcal.kinematics.compliance.LoadModel()`). Whenever the model has a
        load, ``τ(q)`` is computed from the nominal arm placed with the *starting* base and tool
        (the result's model carries that reference).
    transmission : sequence of (joint, order), optional
        Transmission harmonics (:mod:`aimmcal.kinematics.transmission`) whose amplitudes
        ``jointJ.sinH``, ``jointJ.cosH`` (rad) are estimated too (added to ``free``, or to the
        candidates); the models get the terms (the initial model's values kept, new ones at 0).

    Rows of ``data`` with a ``target`` are predicted with that target's point ``tool[ID].*``
    (the robot needs those targets); the target points are identified like the tool.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    IdentificationError
        Fewer equations than identifiable parameters, or an unknown loss.
    """
    data.check_for(nominal.n_joints)
    if loss not in LOSSES:
        raise IdentificationError(f"unknown loss {loss!r} (expected one of {LOSSES})")
    start = nominal if initial is None else initial
    nominal, start, free, candidates = _with_transmission(nominal, start, transmission, free, candidates)
    nominal, start, free, candidates = _with_compliance(nominal, start, compliance, free, candidates)
    codes = None if data.target is None else nominal.target_codes(data.target, source=data.source, rows=data.rows)
    report, names, idx = _free_parameters(nominal, start, data, codes, free, candidates, rank_tol)
    problem = _JointProblem.build(start, data, codes, idx)
    opts = _SolverOptions(max_nfev, ftol, xtol, gtol)
    x0 = problem.base[idx]
    start_rms = float(np.sqrt(((data.p_world - tcp_position(start, data.q, target=codes)) ** 2).sum(axis=1).mean()))
    problem, sol, downweighted = _fit(problem, x0, loss, f_scale_sigma, opts)
    return _joint_result(nominal, problem, report, names, sol, downweighted, start_rms)


def _fit(problem: _JointProblem, x0: Array, loss: str, f_scale_sigma: float, opts: _SolverOptions):
    """The solution of ``problem`` from ``x0``: plain, or robust (:func:`_robust_fit`: the problem of its
    last plain pass and the rows it left out)."""
    if loss != "linear":
        return _robust_fit(problem, x0, loss, f_scale_sigma, opts)
    return problem, _solve(problem, x0, "linear", opts), ()
