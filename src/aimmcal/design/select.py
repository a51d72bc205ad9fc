"""Greedy selection and modified Fedorov exchange of measurement configurations.

Every step scores *all* candidates at once with rank-3 (one configuration = 3 rows)
Sherman–Morrison–Woodbury updates of ``M⁻¹``: with ``U_c = X_c M⁻¹`` (3 × p) and
``H_c = I₃ + X_c M⁻¹ X_cᵀ``,

* ``log det(M + X_cᵀX_c) = log det M + log det H_c``                          (D, O1)
* ``tr (M + X_cᵀX_c)⁻¹ = tr M⁻¹ − tr(H_c⁻¹ U_c U_cᵀ)``                         (A)
* ``tr W (M + X_cᵀX_c)⁻¹ = tr W M⁻¹ − tr(H_c⁻¹ U_c W U_cᵀ)``                   (I)
* ``λ_min(M + X_cᵀX_c)``: a Rayleigh–Ritz upper bound on the eigenvectors of the 3 smallest
  eigenvalues of M (closed-form 3×3 eigenvalues) ranks the pool, exact eigenvalues are computed for the best 64, and the
  short list grows until its best exact value beats every remaining upper bound          (E)

so a step costs O(K·p²) array operations and no Python loop over candidates.

**Greedy**: start from ``M₀ + εI`` (ε = 1e-6; the scaled information of one average
configuration has unit diagonal, so ε only breaks the rank deficiency of the first p/3 picks)
and add the best candidate until N are chosen (or the predicted task error reaches a target).

**Exchange** (Cook & Nachtsheim's modified Fedorov exchange, as in DETMAX/FIGAROH): for each
design point in turn, remove it (Woodbury downdate), score every candidate for the freed slot,
and swap in the best if it improves the criterion by more than ``rtol`` relative; sweeps repeat
until one makes no swap. ``M⁻¹`` is recomputed from scratch at the start of each sweep.
Ties go to the lowest pool index, so designs are deterministic for a given pool.

The final design is **ordered** greedily among its own points, so ``predicted_rms_mm[k]`` is
the predicted RMS task error after the first k + 1 measurements.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.design.criteria import DesignProblem, check_criterion, criterion_value, expected_norm_mm
from aimmcal.errors import DataError
from aimmcal.result import Result
from aimmcal.transforms import Array

RIDGE = 1e-6
RITZ_DIM = 3
SHORTLIST = 64


@dataclass(frozen=True, eq=False)
class Design(Result):
    """Result of :func:`select_design`.

    Attributes
    ----------
    indices : (n,) int array
        Chosen pool indices, in measurement order.
    q : (n, n_joints) array
        Their configurations (rad).
    criterion : str
    value : float
        Natural criterion value of the design (see :mod:`aimmcal.design.criteria`).
    greedy_value : float
        The same after the greedy phase, before exchange.
    predicted_rms_mm : (n,) array
        ``sqrt(tr W M_k⁻¹)`` after each added measurement (nan while M is rank deficient, or
        without task configurations): RMS over the task of the predicted TCP error.
    predicted_mean_mm, predicted_max_mm : float
        Over the task configurations, ``E‖δp_t‖`` (mm) of the full design (nan without a task).
    free : tuple of str
    swaps, sweeps : int
        Exchange statistics.
    seconds : float
    success : bool
    status : str
        ``"converged"`` (a sweep without swaps, or target met), ``"max_sweeps"``,
        ``"target_not_reached"``, ``"greedy_only"``.
    message : str
    """

    indices: Array
    q: Array
    criterion: str
    value: float
    greedy_value: float
    predicted_rms_mm: Array
    predicted_mean_mm: float
    predicted_max_mm: float
    free: tuple[str, ...]
    swaps: int
    sweeps: int
    seconds: float
    success: bool
    status: str
    message: str

    @property
    def n(self) -> int:
        return int(self.indices.size)


def _woodbury_add(Minv: Array, x: Array) -> Array:
    """``(M + xᵀx)⁻¹`` from ``M⁻¹`` for a (3, p) block ``x``."""
    U = x @ Minv
    H = np.eye(x.shape[0]) + U @ x.T
    return Minv - U.T @ np.linalg.solve(H, U)


def _woodbury_remove(Minv: Array, x: Array) -> Array:
    """``(M − xᵀx)⁻¹`` from ``M⁻¹``."""
    U = x @ Minv
    H = np.eye(x.shape[0]) - U @ x.T
    return Minv + U.T @ np.linalg.solve(H, U)


def _sym3_inverse_det(H: Array) -> tuple[Array, Array]:
    """Inverse and determinant of a stack of symmetric 3×3 matrices ``(K, 3, 3)`` (closed form)."""
    a, b, c = H[:, 0, 0], H[:, 0, 1], H[:, 0, 2]
    d, e, f = H[:, 1, 1], H[:, 1, 2], H[:, 2, 2]
    A = d * f - e * e
    B = c * e - b * f
    C = b * e - c * d
    det = a * A + b * B + c * C
    adj = np.stack([A, B, C, B, a * f - c * c, b * c - a * e, C, b * c - a * e, a * d - b * b], axis=1)
    return adj.reshape(-1, 3, 3) / det[:, None, None], det


def add_scores(criterion: str, M: Array, Minv: Array, X: Array, W: Array | None = None) -> Array:
    """Change of the minimised criterion ``f`` when each candidate is added to ``M``: ``(K,)``.

    ``f`` is −log det (D, O1), tr M⁻¹ (A), tr W M⁻¹ (I), −λ_min (E; for E the value returned is
    −λ_min(M + X_cᵀX_c) itself, not a change). Vectorised over the K candidates ``X`` (K, 3, p):
    one (3K × p) · (p × 2p) product, six row-wise dot products per 3×3 block and closed-form 3×3
    inverses, no loop over candidates.
    """
    c = check_criterion(criterion)
    if c == "E":
        return -_lambda_min_after(M, X)
    if c == "I" and W is None:
        raise DataError("the I criterion needs task configurations", source="criterion I")
    return _scores(c, Minv, np.ascontiguousarray(np.swapaxes(X, 0, 1)), None if c != "I" else _factor(W))


def _factor(W: Array) -> Array:
    """``L`` with ``W = L Lᵀ`` (eigen-factor: W is only positive semi-definite)."""
    lam, Q = np.linalg.eigh(W)
    return Q * np.sqrt(np.clip(lam, 0.0, None))


_PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def _gram3(A: Array, B: Array) -> Array:
    """Per-candidate ``A_k B_kᵀ`` ``(K, 3, 3)`` for row-major stacks ``A, B`` of shape (3, K, q), symmetric result."""
    v = [np.einsum("ki,ki->k", A[r], B[s]) for r, s in _PAIRS]
    return np.stack([v[0], v[1], v[2], v[1], v[3], v[4], v[2], v[4], v[5]], axis=1).reshape(-1, 3, 3)


def _scores(c: str, Minv: Array, Xr: Array, L: Array | None) -> Array:
    """:func:`add_scores` for D/O1/A/I on ``Xr`` = X in (3, K, p) layout; ``L`` factor of W for I."""
    r, K, p = Xr.shape
    X2 = Xr.reshape(r * K, p)
    B = Minv if L is None else np.hstack([Minv, Minv @ L])
    UV = (X2 @ B).reshape(r, K, B.shape[1])
    U = UV[:, :, :p]
    H = _gram3(U, Xr)
    H[:, [0, 1, 2], [0, 1, 2]] += 1.0
    Hinv, det = _sym3_inverse_det(H)
    if c in ("D", "O1"):
        return -np.log(det)
    V = U if L is None else UV[:, :, p:]
    P = _gram3(V, V)
    # tr(H⁻¹ P) with H, P symmetric
    return -np.einsum("krs,krs->k", Hinv, P)


def _sym3_lambda_min(A: Array) -> Array:
    """Smallest eigenvalue of each symmetric 3×3 matrix of ``A`` ``(K, 3, 3)`` (trigonometric closed form)."""
    q = np.trace(A, axis1=1, axis2=2) / 3.0
    off = A[:, 0, 1] ** 2 + A[:, 0, 2] ** 2 + A[:, 1, 2] ** 2
    d = A[:, [0, 1, 2], [0, 1, 2]] - q[:, None]
    p = np.sqrt(np.maximum(((d**2).sum(axis=1) + 2.0 * off) / 6.0, 1e-300))
    Bm = (A - q[:, None, None] * np.eye(3)) / p[:, None, None]
    r = np.clip(np.linalg.det(Bm) / 2.0, -1.0, 1.0)
    phi = np.arccos(r) / 3.0
    return q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)


def _lambda_min_after(M: Array, X: Array) -> Array:
    """Exact ``λ_min(M + X_cᵀX_c)`` for the candidates that matter, upper bounds for the rest (K,)."""
    lam, V = np.linalg.eigh(M)
    r = min(RITZ_DIM, lam.size)
    B = X @ V[:, :r]  # (K, 3, r)
    R = np.diag(lam[:r]) + np.swapaxes(B, 1, 2) @ B
    ritz = _sym3_lambda_min(R) if r == 3 else np.linalg.eigvalsh(R)[:, 0]  # upper bounds of λ_min
    ritz = ritz + 1e-12 * abs(lam[-1])  # keep them upper bounds despite rounding
    order = np.argsort(-ritz, kind="stable")
    out = ritz.copy()
    size = min(SHORTLIST, X.shape[0])
    done = 0
    while True:
        sel = order[done:size]
        out[sel] = np.linalg.eigvalsh(M + np.swapaxes(X[sel], 1, 2) @ X[sel])[:, 0]
        done = size
        best = out[order[:size]].max()
        if size == X.shape[0] or best >= ritz[order[size]]:
            # every candidate not evaluated exactly has an upper bound below the best exact value;
            # push them below it so the argmax is exact
            out[order[size:]] = np.minimum(out[order[size:]], best - abs(best) * 1e-12 - 1e-300)
            return out
        size = min(4 * size, X.shape[0])


def _minimised(criterion: str, problem: DesignProblem, M: Array, n: int) -> float:
    v = criterion_value(problem, criterion, M, n=n)
    return -v if criterion in ("D", "E", "O1") else v


def _order_greedily(problem: DesignProblem, criterion: str, chosen: Array, M_start: Array) -> Array:
    """Reorder ``chosen`` by greedy selection among themselves (the measurement order)."""
    M = M_start.copy()
    Minv = np.linalg.inv(M)
    rest = list(chosen)
    out = []
    while rest:
        Xr = problem.X[rest]
        s = add_scores(criterion, M, Minv, Xr, problem.W)
        k = int(np.argmin(s))
        c = rest.pop(k)
        out.append(c)
        M = M + problem.X[c].T @ problem.X[c]
        Minv = _woodbury_add(Minv, problem.X[c])
    return np.array(out, dtype=int)


def _rms_curve(problem: DesignProblem, order: Array) -> Array:
    """``sqrt(tr W M_k⁻¹)`` after each prefix of ``order`` (no ridge; nan while singular)."""
    if problem.W is None:
        return np.full(order.size, np.nan)
    G = np.einsum("kri,krj->kij", problem.X[order], problem.X[order])
    Ms = problem.M0 + np.cumsum(G, axis=0)
    lam = np.linalg.eigvalsh(Ms)
    ok = lam[:, 0] > 1e-10 * lam[:, -1]
    out = np.full(order.size, np.nan)
    if ok.any():
        inv = np.linalg.inv(Ms[ok])
        out[ok] = np.sqrt(np.einsum("ij,kji->k", problem.W, inv))
    return out


def _check_request(problem: DesignProblem, n: int, c: str, target_rms_mm: float | None, max_sweeps: int) -> int:
    """``n`` as an int after the checks of :func:`select_design`'s arguments (:class:`DataError`)."""
    K = problem.n_candidates
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise DataError(f"must be an integer >= 1, got {n}", source="number of poses")
    n = int(n)
    if n > K:
        raise DataError(f"cannot choose {n} distinct configurations from a pool of {K}", source="number of poses")
    if (c == "I" or target_rms_mm is not None) and problem.W is None:
        raise DataError("the I criterion and a target error need task configurations", source="design")
    if target_rms_mm is not None and not (np.isfinite(target_rms_mm) and target_rms_mm > 0):
        raise DataError(f"must be finite and > 0, got {target_rms_mm}", source="target error")
    if max_sweeps < 0:
        raise DataError(f"must be >= 0, got {max_sweeps}", source="max_sweeps")
    return n


@dataclass(frozen=True, eq=False)
class _Scorer:
    """:func:`add_scores` of every pool candidate for one criterion, with the layout of ``X``
    (``Xr``, (3, K, p)) and the factor ``L`` of ``W`` (I criterion) prepared once."""

    c: str
    X: Array
    Xr: Array
    L: Array | None

    @classmethod
    def of(cls, problem: DesignProblem, c: str) -> _Scorer:
        X = problem.X
        return cls(c, X, np.ascontiguousarray(np.swapaxes(X, 0, 1)), _factor(problem.W) if c == "I" else None)

    def scores(self, M: Array, Minv: Array) -> Array:
        return -_lambda_min_after(M, self.X) if self.c == "E" else _scores(self.c, Minv, self.Xr, self.L)


def _target_met(M: Array, W: Array, target_rms_mm: float) -> bool:
    """``sqrt(tr W M⁻¹) <= target`` for the ridge-free information ``M`` (False while singular)."""
    lam = np.linalg.eigvalsh(M)
    return bool(lam[0] > 1e-10 * lam[-1] and np.sqrt(np.trace(W @ np.linalg.inv(M))) <= target_rms_mm)


def _greedy(
    problem: DesignProblem, scorer: _Scorer, M_start: Array, n: int, target_rms_mm: float | None
) -> tuple[Array, np.ndarray]:
    """Greedy phase: add the best candidate ``n`` times (or until the target is met).

    Returns the chosen indices and the ``(K,)`` mask of the taken candidates.
    """
    X, p = problem.X, problem.n_free
    M = M_start.copy()
    Minv = np.linalg.inv(M)
    taken = np.zeros(problem.n_candidates, dtype=bool)
    chosen: list[int] = []
    while len(chosen) < n:
        s = scorer.scores(M, Minv)
        s[taken] = np.inf
        j = int(np.argmin(s))
        chosen.append(j)
        taken[j] = True
        M = M + X[j].T @ X[j]
        Minv = _woodbury_add(Minv, X[j])
        if target_rms_mm is not None and len(chosen) * 3 >= p and _target_met(M - RIDGE * np.eye(p), problem.W, target_rms_mm):
            break
    return np.array(chosen, dtype=int), taken


def _sweep(
    problem: DesignProblem, scorer: _Scorer, M_start: Array, S: Array, taken: np.ndarray, rtol: float
) -> tuple[Array, np.ndarray, int]:
    """One sweep of the modified Fedorov exchange: each chosen configuration in turn is swapped
    for the candidate that improves the criterion most by more than ``rtol``.

    Returns the new design, the new taken mask and the number of swaps.
    """
    X, c = problem.X, scorer.c
    S, taken = S.copy(), taken.copy()
    M = M_start + np.einsum("kri,krj->ij", X[S], X[S])
    Minv = np.linalg.inv(M)
    swaps = 0
    for k in range(S.size):
        i = S[k]
        M_minus = M - X[i].T @ X[i]
        Minv_minus = _woodbury_remove(Minv, X[i])
        s = scorer.scores(M_minus, Minv_minus)
        s_i = float(s[i]) if c != "E" else -float(np.linalg.eigvalsh(M)[0])
        s[taken] = np.inf
        j = int(np.argmin(s))
        if s[j] < s_i - rtol * max(abs(s_i), 1e-300) and s[j] < s_i:
            taken[i], taken[j] = False, True
            S[k] = j
            M = M_minus + X[j].T @ X[j]
            Minv = _woodbury_add(Minv_minus, X[j])
            swaps += 1
    return S, taken, swaps


def _exchange(
    problem: DesignProblem, scorer: _Scorer, M_start: Array, S: Array, taken: np.ndarray, max_sweeps: int, rtol: float
) -> tuple[Array, int, int, str]:
    """Sweeps until one makes no swap (``"converged"``) or ``max_sweeps`` (``"max_sweeps"``).

    Returns the design, the swaps, the sweeps run and the status.
    """
    swaps = 0
    for sweeps in range(1, max_sweeps + 1):
        S, taken, made = _sweep(problem, scorer, M_start, S, taken, rtol)
        swaps += made
        if not made:
            return S, swaps, sweeps, "converged"
    return S, swaps, max_sweeps, "max_sweeps"


def _task_errors(problem: DesignProblem, Mf: Array, curve: Array) -> tuple[float, float]:
    """Mean and max over the task of ``E‖δp_t‖`` (mm) for information ``Mf`` (nan without a task)."""
    if problem.task_J is None or not np.isfinite(curve[-1]):
        return float("nan"), float("nan")
    e = expected_norm_mm(problem.task_covariance(Mf))
    return float(e.mean()), float(e.max())


def _design_message(
    status: str, c: str, size: int, swaps: int, sweeps: int, max_sweeps: int, curve: Array, target: float | None
) -> str:
    """The one-line message of a :class:`Design` with this ``status``."""
    if status == "converged":
        return f"{c}-optimal design of {size} configurations after {swaps} swaps in {sweeps} sweeps"
    if status == "max_sweeps":
        return f"exchange stopped after {max_sweeps} sweeps ({swaps} swaps) while still improving"
    if status == "target_not_reached":
        return f"the predicted task error {curve[-1]:.4g} mm after {size} configurations is above the target {target} mm"
    return f"greedy {c} design of {size} configurations (no exchange)"


def select_design(
    problem: DesignProblem,
    n: int,
    *,
    criterion: str = "I",
    target_rms_mm: float | None = None,
    exchange: bool = True,
    max_sweeps: int = 30,
    rtol: float = 1e-9,
) -> Design:
    """Choose ``n`` configurations from the pool (greedy, then modified Fedorov exchange).

    Parameters
    ----------
    problem : DesignProblem
        From :func:`aimmcal.design.criteria.design_problem`.
    n : int
        Number of configurations (the maximum when ``target_rms_mm`` is given).
    criterion : {"D", "A", "E", "O1", "I"}
    target_rms_mm : float, optional
        Stop adding once the predicted RMS task error ``sqrt(tr W M⁻¹)`` (mm) is at or below
        this (needs task configurations); the design is exchanged at that size and cut after
        the first measurement at which its ordered curve meets the target.
    exchange : bool
        Run the exchange phase (else ``status="greedy_only"``).
    max_sweeps : int
    rtol : float
        Relative improvement a swap must bring.

    Returns
    -------
    Design
    """
    t0 = time.perf_counter()
    c = check_criterion(criterion)
    n = _check_request(problem, n, c, target_rms_mm, max_sweeps)
    M_start = problem.M0 + RIDGE * np.eye(problem.n_free)
    scorer = _Scorer.of(problem, c)
    S, taken = _greedy(problem, scorer, M_start, n, target_rms_mm)
    greedy_value = criterion_value(problem, c, problem.information(S), n=S.size)
    swaps = sweeps = 0
    status = "greedy_only"
    if exchange and max_sweeps > 0:
        S, swaps, sweeps, status = _exchange(problem, scorer, M_start, S, taken, max_sweeps, rtol)
    order = _order_greedily(problem, c, S, M_start)
    curve = _rms_curve(problem, order)
    if target_rms_mm is not None:
        met = np.flatnonzero(curve <= target_rms_mm)
        status = "converged" if met.size else "target_not_reached"
        if met.size:
            order, curve = order[: met[0] + 1], curve[: met[0] + 1]
    Mf = problem.information(order)
    value = criterion_value(problem, c, Mf, n=order.size)
    mean, mx = _task_errors(problem, Mf, curve)
    return Design(
        indices=order,
        q=problem.q_pool[order],
        criterion=c,
        value=value,
        greedy_value=greedy_value,
        predicted_rms_mm=curve,
        predicted_mean_mm=mean,
        predicted_max_mm=mx,
        free=problem.free,
        swaps=swaps,
        sweeps=sweeps,
        seconds=time.perf_counter() - t0,
        success=status in ("converged", "greedy_only") and bool(np.isfinite(value)),
        status=status,
        message=_design_message(status, c, order.size, swaps, sweeps, max_sweeps, curve, target_rms_mm),
    )


def predicted_errors(problem: DesignProblem, indices: ArrayLike) -> tuple[Array, float]:
    """``(E‖δp_t‖ per task configuration (T,), RMS over the task)`` (mm) of the design ``indices``.

    The same quantity for any set of configurations in the pool (e.g. a random design).
    """
    M = problem.information(indices)
    C = problem.task_covariance(M)
    return expected_norm_mm(C), float(np.sqrt(np.trace(C, axis1=1, axis2=2).mean()))


def random_design(problem: DesignProblem, n: int, rng: np.random.Generator) -> Array:
    """``n`` distinct pool indices drawn uniformly (the baseline a design is compared with)."""
    if n > problem.n_candidates:
        raise DataError(f"cannot choose {n} from a pool of {problem.n_candidates}", source="number of poses")
    return np.sort(rng.choice(problem.n_candidates, size=n, replace=False))
