"""Is the stated measurement covariance right? Test the variance factor, re-weight when it fails.

After a generalised least-squares fit with covariance ``C = Σ_k C_k`` (``k``: station pose and
geometry, sensor readings, arm repeatability, target geometry), the variance factor is tested
against 1 (two-sided χ², :func:`aimmcal.identification.variance.variance_factor_test`). When the
test fails, the components are re-scaled, ``C = Σ θ_k C_k``, by variance-component estimation
(:func:`aimmcal.identification.variance.estimate_variance_components`, Förstner) and the fit is
repeated until the factors settle. Components given as ``fixed`` keep their stated scale (a
known figure the data cannot separate from a much larger one, e.g. the displacement sensors'
noise beside the arm's repeatability).

The final fit's residuals are then tested group by group (:func:`with_residual_groups`,
:mod:`aimmcal.identification.residual_groups`): by station, by time (visit order), by the side each
joint approached from, by the sign and the size of each joint's gravity moment and by each joint's
range half (:func:`residual_groupings`), so that a test that fails names where it fails.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace

import numpy as np

from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import CalibrationResult
from aimmcal.identification.residual_groups import residual_group_test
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


#: Time slices of the acquisition (equal numbers of the fit's measurements, in visit order).
TIME_SLICES = 4


def _visit_labels(visit: Array, slices: int) -> Array:
    """``"k/slices"``: the slice of each measurement's visit index, equal counts in visit order."""
    rank = np.argsort(np.argsort(visit, kind="stable"), kind="stable")
    k = np.minimum(rank * slices // max(visit.size, 1), slices - 1) + 1
    return np.char.add(np.char.add(k.astype(str), "/"), str(slices))


def _side_labels(q_visits: Array, approach_rad: float) -> Array:
    """``(n_visits, n_joints)`` ``"up"``/``"down"``/``"still"``: the side each joint came from into each visit.

    With a pre-pose approach (``approach_rad > 0``) every joint arrives moving upward. Without, the
    sign of ``q − q_previous`` of the commanded joints in visit order (the first visit: ``"still"``);
    a guided visit's last correction moves are not in the record, the previous visit stands for them.
    """
    if approach_rad > 0:
        return np.full(q_visits.shape, "up")
    d = np.diff(q_visits, axis=0, prepend=q_visits[:1])
    return np.where(d > 0, "up", np.where(d < 0, "down", "still"))


def residual_groupings(
    stations: Sequence[str],
    q_visits: Array,
    measured: Array,
    point_of_row: Array,
    tau: Array,
    *,
    approach_rad: float,
    slices: int = TIME_SLICES,
) -> dict[str, Array]:
    """Labels of each fit row for :func:`~aimmcal.identification.residual_groups.residual_group_test`.

    Parameters
    ----------
    stations : (n_visits,) str
        The station each visit measured (every visit, measured or not, in visit order).
    q_visits : (n_visits, n_joints) array
        The commanded joints of each visit (rad).
    measured : (N,) int array
        Visit index of each of the fit's points (data row).
    point_of_row : (3N,) int array
        The fit's point of each residual row (``repeat(arange(N), 3)``).
    tau : (N, n_joints) array
        Gravity moment about each joint at each point (N·m; the fit's model), zeros without a load.
    approach_rad : float
        The procedure's pre-pose approach (0: none).

    Returns
    -------
    dict
        ``station``, ``time`` (``"k/slices"``: equal numbers of points in visit order; the measurements
        carry no timestamps), per joint ``j``: ``direction jj`` (``up``/``down``),
        ``gravity jj`` (``τ>0``/``τ<0``: the flank the load holds the gear on), ``load jj``
        (``light``/``heavy``: ``|τ|`` below or above its median; a reducer's lost motion shows where
        the load is light), ``range jj`` (``low``/``high``: below or above the median of the fit's
        joint values; a periodic gear error or any joint-angle-dependent error).
    """
    st = np.asarray(stations).astype(str)
    qv = np.asarray(q_visits, dtype=float)
    vis = np.asarray(measured, dtype=int)
    pr = np.asarray(point_of_row, dtype=int)
    side = _side_labels(qv, approach_rad)[vis]
    q = qv[vis]
    out = {"station": st[vis][pr], "time": _visit_labels(vis, slices)[pr]}
    for j in range(qv.shape[1]):
        out[f"direction j{j + 1}"] = side[pr, j]
    for j in range(qv.shape[1]):
        out[f"gravity j{j + 1}"] = np.where(tau[:, j] >= 0, "τ>0", "τ<0")[pr]
    load = np.abs(tau)
    for j in range(qv.shape[1]):
        out[f"load j{j + 1}"] = np.where(load[:, j] > np.median(load[:, j]), "heavy", "light")[pr]
    for j in range(qv.shape[1]):
        out[f"range j{j + 1}"] = np.where(q[:, j] > np.median(q[:, j]), "high", "low")[pr]
    return out


def acquisition_groupings(
    measurements: Sequence, data: Measurements, n_acquired: int, model, *, approach_rad: float
) -> dict[str, Array]:
    """:func:`residual_groupings` of a fit's ``data`` from the acquisition's visits.

    ``measurements``: every visit in order (``station``, ``q``, ``p_world`` None when not measured);
    ``n_acquired``: the points of the acquisition's data before any hold-out (one per measured visit,
    or three with the measured orientation's frame points); ``data.rows`` index them.
    """
    from aimmcal.kinematics.compliance import gravity_torques

    ok = np.flatnonzero([m.p_world is not None for m in measurements])
    per = max(n_acquired // max(ok.size, 1), 1)
    visit = ok[np.asarray(data.rows, dtype=int) // per]
    return residual_groupings(
        [m.station for m in measurements],
        np.array([m.q for m in measurements]),
        visit,
        np.repeat(np.arange(len(data)), 3),
        gravity_torques(model, data.q),
        approach_rad=approach_rad,
    )


def with_residual_groups(
    test: VarianceFactorTest,
    result: CalibrationResult,
    components: Mapping[str, Array],
    groupings: Mapping[str, Array],
) -> VarianceFactorTest:
    """``test`` with the final fit's residuals tested by group, under the covariance it weighted with
    (``Σ θ_k C_k``, the components as re-scaled), and each station for a common 3-D offset;
    ``test`` unchanged without components."""
    if not components:
        return test
    C = sum(test.components.get(k, 1.0) * Q for k, Q in components.items())
    r = result.residuals
    offsets = ("station",) if "station" in groupings else ()
    g = residual_group_test(
        result.jacobian, r.ravel(), C, groupings, alpha=test.alpha, offsets=offsets, axes=np.tile(np.arange(r.shape[1]), r.shape[0])
    )
    return replace(test, groups=g)


def by_group(
    test: VarianceFactorTest,
    result: CalibrationResult,
    components: Mapping[str, Array],
    acquisition,
    data: Measurements,
    approach_deg: float,
) -> VarianceFactorTest:
    """:func:`with_residual_groups` of the final fit of ``data`` (an
    :class:`~aimmcal.workflow.stages.acquisition.Acquisition`'s, less any hold-out), grouped by
    :func:`acquisition_groupings` with the procedure's approach (deg)."""
    if not components:
        return test
    groups = acquisition_groupings(
        acquisition.measurements, data, len(acquisition.data), result.model, approach_rad=float(np.deg2rad(approach_deg))
    )
    return with_residual_groups(test, result, components, groups)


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
