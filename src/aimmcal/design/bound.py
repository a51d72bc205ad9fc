"""Continuous relaxation of the I-optimal design: a lower bound on the task error of any N-point design.

Replace "choose N configurations" by weights ``w_c ≥ 0`` on the pool with ``Σ w_c = N`` and
``M(w) = M₀ + Σ_c w_c X_cᵀX_c``. The relaxed problem ``min f(w) = tr W M(w)⁻¹`` is convex, and
every N-point design (with or without repeats) is a feasible ``w``, so its minimum bounds the
I criterion of every design from that pool.

The weights are found by the **multiplicative algorithm** ``w_c ← w_c d_c / d̄``,
renormalised to ``Σ w = N``, with the directional derivatives
``d_c = −∂f/∂w_c = tr(X_c M⁻¹ W M⁻¹ X_cᵀ)`` and ``d̄ = Σ w_c d_c / N`` (Silvey, Titterington &
Torsney 1978; the exponent 1 is not proven monotone for this criterion — ½ is — but took half
the iterations of ½ on the KR500 pool, and the bound below does not depend on it). Any ``w``
certifies a lower bound of the optimum ``f*``:

* convexity (Frank–Wolfe gap): ``f* ≥ f(w) − N max_c d_c + Σ_c w_c d_c``;
* without prior information (``M₀ = 0``) ``f`` is homogeneous of degree −1, and minimising the
  linearisation at ``s·w`` over ``s > 0`` gives the tighter ``f* ≥ f(w)² / (N max_c d_c)``
  (equality at the optimum, where ``max_c d_c = f/N`` by the equivalence theorem).

The best bound over the iterations is returned, and the iteration stops when the relative gap
``(f(w) − bound) / f(w)`` is below ``rtol``. The bound is on the **mean squared** task error
(``rms = sqrt``); :attr:`RelaxationBound.relaxed_mean_mm` is ``E‖δp‖`` at the relaxed weights,
a close (not certified) estimate of the best reachable mean error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aimmcal.design.criteria import DesignProblem, expected_norm_mm, information_inverse
from aimmcal.errors import DataError
from aimmcal.result import Result
from aimmcal.transforms import Array


@dataclass(frozen=True, eq=False)
class RelaxationBound(Result):
    """Result of :func:`relaxation_bound`.

    Attributes
    ----------
    n : int
        Design size the bound is for.
    weights : (K,) array
        Relaxed design weights (sum n).
    lower_bound_ms_mm2 : float
        Certified lower bound of ``tr W M⁻¹`` (mm²) of any n-configuration design from the pool.
    relaxed_ms_mm2 : float
        ``tr W M(w)⁻¹`` at the returned weights (≥ the optimum ≥ the bound).
    relaxed_mean_mm : float
        Mean over the task of ``E‖δp_t‖`` at the returned weights.
    iterations : int
    gap : float
        ``(relaxed − bound) / relaxed``.
    success : bool
    status : str
        ``"converged"`` or ``"max_iterations"``.
    message : str
    """

    n: int
    weights: Array
    lower_bound_ms_mm2: float
    relaxed_ms_mm2: float
    relaxed_mean_mm: float
    iterations: int
    gap: float
    success: bool
    status: str
    message: str

    @property
    def lower_bound_rms_mm(self) -> float:
        """Lower bound of the RMS task error (mm)."""
        return float(np.sqrt(self.lower_bound_ms_mm2))


def relaxation_bound(problem: DesignProblem, n: int, *, rtol: float = 2e-3, max_iterations: int = 5000) -> RelaxationBound:
    """Lower bound of the I criterion of any ``n``-configuration design from the pool (see module docs)."""
    if problem.W is None:
        raise DataError("the relaxation bound needs task configurations", source="design")
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise DataError(f"must be an integer >= 1, got {n}", source="number of poses")
    if not 0 < rtol < 1:
        raise DataError(f"rtol must be in (0, 1), got {rtol}", source="relaxation_bound")
    K, p = problem.n_candidates, problem.n_free
    # upper triangles of the per-candidate information X_cᵀX_c (K, p(p+1)/2): half the memory traffic
    iu, ju = np.triu_indices(p)
    G = np.einsum("kri,krj->kij", problem.X, problem.X)[:, iu, ju]
    twice = np.where(iu == ju, 1.0, 2.0)

    def information(w: np.ndarray) -> np.ndarray:
        M = np.zeros((p, p))
        M[iu, ju] = w @ G
        M[ju, iu] = M[iu, ju]
        return problem.M0 + M

    homogeneous = not np.any(problem.M0)
    w = np.full(K, n / K)
    best_lb = -np.inf
    f = np.inf
    status = "max_iterations"
    it = 0
    for it in range(1, max_iterations + 1):  # noqa: B007 (reported)
        Minv = information_inverse(information(w), problem.free)
        A = Minv @ problem.W @ Minv
        d = G @ (A[iu, ju] * twice)  # d_c = tr(X_cᵀX_c A)
        f = float(np.trace(problem.W @ Minv))
        dmax = float(d.max())
        wd = float(w @ d)
        if not (np.isfinite(d).all() and np.isfinite(f) and wd > 0):
            raise DataError(
                f"the relaxed design's directional derivatives are not finite and positive at iteration "
                f"{it} (tr W M⁻¹ = {f:.3g}, Σ w d = {wd:.3g}): the information of the free parameters is "
                f"numerically singular",
                source="design bound",
            )
        lb = f - n * dmax + wd
        if homogeneous:
            lb = max(lb, f * f / (n * dmax))
        best_lb = max(best_lb, lb)
        if (f - best_lb) <= rtol * f:
            status = "converged"
            break
        w = w * (np.maximum(d, 0.0) / (wd / n))
        w *= n / w.sum()
    M = information(w)
    f = float(np.trace(problem.W @ information_inverse(M, problem.free)))
    best_lb = min(best_lb, f)
    mean = float(expected_norm_mm(problem.task_covariance(M)).mean())
    gap = (f - best_lb) / f
    return RelaxationBound(
        n=int(n),
        weights=w,
        lower_bound_ms_mm2=float(best_lb),
        relaxed_ms_mm2=f,
        relaxed_mean_mm=mean,
        iterations=it,
        gap=float(gap),
        success=status == "converged",
        status=status,
        message=f"relative gap {gap:.2e} after {it} iterations",
    )
