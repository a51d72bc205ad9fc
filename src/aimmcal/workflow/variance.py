"""Is the stated measurement covariance right? Test the variance factor, re-weight when it fails.

After a generalised least-squares fit with covariance ``C = Σ_k C_k`` (``k``: station pose and
geometry, sensor readings, arm repeatability, target geometry), the variance factor is tested
against 1 (two-sided χ², :func:`aimmcal.identification.variance.variance_factor_test`). When the
test fails, the components are re-scaled, ``C = Σ θ_k C_k``, by variance-component estimation
(:func:`aimmcal.identification.variance.estimate_variance_components`, Förstner) and the fit is
repeated until the factors settle. Components given as ``fixed`` keep their stated scale (a
known figure the data cannot separate from a much larger one, e.g. the displacement sensors'
noise beside the arm's repeatability).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace

import numpy as np

from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import CalibrationResult
from aimmcal.identification.variance import VarianceFactorTest, estimate_variance_components, variance_factor_test
from aimmcal.transforms import Array

#: The χ² test of the final fit's variance factor, with the re-weighting that preceded it: the one
#: variance test of the package, :class:`aimmcal.identification.variance.VarianceFactorTest`.
VarianceTest = VarianceFactorTest


def rescaled(data: Measurements, components: Mapping[str, Array], theta: Mapping[str, float]) -> Measurements:
    """``data`` with the covariance ``Σ θ_k C_k``."""
    C = sum(theta[k] * Q for k, Q in components.items())
    return replace(data, covariance_mm2=C, sigma_mm=np.sqrt(np.diagonal(C).reshape(-1, 3).mean(axis=1)))


def weighted_fit(
    fit: Callable[[Measurements], CalibrationResult],
    data: Measurements,
    components: Mapping[str, Array],
    *,
    significance: float = 0.05,
    vce: bool = True,
    fixed: Sequence[str] = (),
    max_rounds: int = 4,
    tol: float = 1e-3,
) -> tuple[CalibrationResult, VarianceFactorTest]:
    """Fit, test the variance factor, and re-weight the components by VCE when the test fails."""
    names = list(components)
    Qs = [components[k] for k in names]
    result = fit(data)

    def test(res: CalibrationResult, theta: Mapping[str, float]):
        return variance_factor_test(
            res.jacobian, res.residuals.ravel(), Qs, variances=[theta[k] for k in names], alpha=significance
        )

    theta = dict.fromkeys(names, 1.0)
    first = test(result, theta) if names else None
    t = first
    reweighted = False
    if names and vce and not first.success:
        reweighted = True
        for _ in range(max_rounds):
            vc = estimate_variance_components(
                result.jacobian,
                result.residuals.ravel(),
                Qs,
                names=names,
                initial=[theta[k] for k in names],
                fixed=[k for k in fixed if k in names],
            )
            new = {k: float(max(v, 1e-9)) for k, v in zip(names, vc.variances, strict=True)}
            change = max(abs(new[k] / theta[k] - 1.0) for k in names)
            theta = new
            result = fit(rescaled(data, components, theta))
            if change < tol:
                break
        t = test(result, theta)
    if t is None:
        return result, _untested(result, 3 * len(data) - len(result.free), significance)
    return result, replace(
        t,
        reweighted=reweighted,
        components=dict(theta),
        initial_variance_factor=first.variance_factor,
        initial_p_value=first.p_value,
    )


def _untested(result: CalibrationResult, dof: int, significance: float) -> VarianceFactorTest:
    """No stated covariance components: the fit's own variance factor, untested (``success``)."""
    nan = float("nan")
    return VarianceFactorTest(
        statistic=nan,
        dof=dof,
        variance_factor=float(result.variance_factor),
        p_value=nan,
        alpha=significance,
        lower=nan,
        upper=nan,
        success=True,
        status="untested",
        message="no stated covariance components: the variance factor is not tested",
    )


def predicted_error_budget(
    result: CalibrationResult,
    components: Mapping[str, Array],
    theta: Mapping[str, float],
    task_jacobian: Array,
    visit_joint_covariance: Array | None = None,
) -> dict[str, float]:
    """What each measurement-covariance component costs at the task poses, through the parameters (mm RMS).

    With ``C = Σ θ_k C_k`` and the GLS estimator ``x̂ = A p``, ``A = (Jᵀ C⁻¹ J)⁻¹ Jᵀ C⁻¹``, component
    ``k`` contributes ``Σ_k = θ_k A C_k Aᵀ`` to the parameter covariance (the ``Σ_k`` add up to
    ``(Jᵀ C⁻¹ J)⁻¹``). Each entry is ``sqrt(mean_i tr(J_i Σ_k J_iᵀ))`` over the task Jacobians
    ``J_i`` ``(n, 3, p)``; they add in quadrature to ``parameters``. ``visit_joint_covariance``
    (``(n, 3, 3)``, the arm's own scatter at each task visit) adds ``visit`` and the ``total``.
    """
    from scipy.linalg import cho_factor, cho_solve

    J = result.jacobian
    C = sum(theta.get(k, 1.0) * Q for k, Q in components.items())
    CiJ = cho_solve(cho_factor(C), J)
    A = np.linalg.solve(J.T @ CiJ, CiJ.T)  # (p, 3N)
    Jt = np.asarray(task_jacobian, dtype=float)
    out: dict[str, float] = {}
    total = 0.0
    for k, Q in components.items():
        S = theta.get(k, 1.0) * (A @ Q @ A.T)
        v = float(np.einsum("nri,ij,nrj->n", Jt, S, Jt).mean())
        out[k] = float(np.sqrt(max(v, 0.0)))
        total += v
    out["parameters"] = float(np.sqrt(total))
    if visit_joint_covariance is not None:
        v = float(np.trace(visit_joint_covariance, axis1=-2, axis2=-1).mean())
        out["visit"] = float(np.sqrt(v))
        total += v
    out["total"] = float(np.sqrt(total))
    return out
