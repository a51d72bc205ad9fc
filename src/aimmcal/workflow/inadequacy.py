"""Model inadequacy estimated from held-out stations: what the calibrated model does not describe.

The parametric prediction (:func:`aimmcal.workflow.stages.evaluation.predicted_error_mm`) assumes the model is
right: the error it leaves comes from the parameters' uncertainty and the arm's random visit error.
Errors of another form than the model's (a reducer's transmission error, a bending the joint
compliances do not represent, a lost motion that varies with the load) are neither: in-sample the
fit partly absorbs them and the variance factor does not see the rest as anything but visit
scatter. Out of sample they show.

Leave one station out: fit the final model structure (the same free parameters, compliances and
weights) without one station's measurements and predict them. Where the model is adequate the
held-out residual ``r = p_meas − f(x̂₋ₛ, q)`` has the covariance ``C_meas + J Σ₋ₛ Jᵀ`` (the
measurement's own, the fold fit's parameters'); what the residuals hold beyond it, pooled over the
stations, is the model inadequacy, an isotropic variance per axis

    σ_m² = max(0, Σ (‖r‖² − tr(C_meas + J Σ₋ₛ Jᵀ))) / (3 N).

It enters the predicted task-pose error beside the parametric terms (``σ_m² I`` added to the
pose's covariance). Nothing of the twin is used: the data, the model's own covariance, the stations
the procedure measured at. Held-out stations lie in other parts of the workspace than the ones
fitted, as the task poses do.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from aimmcal.errors import AimmcalError
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import CalibrationResult
from aimmcal.kinematics.fk import tcp_position
from aimmcal.result import Result
from aimmcal.transforms import Array


@dataclass(frozen=True)
class Inadequacy(Result):
    """Held-out residuals and what they hold beyond the model's own covariance.

    ``success``: at least one station was held out and predicted (``folds`` > 0); otherwise there
    is no estimate (``variance_mm2`` 0) and ``status`` says why: ``"too_few_stations"`` or
    ``"every_fold_failed"``.
    """

    variance_mm2: float  # σ_m² per axis (mm²)
    folds: int  # stations held out and predicted
    skipped: tuple[str, ...]  # stations whose fold fit failed (not counted)
    rms_held_out_mm: float  # RMS ‖r‖ over the held-out measurements
    rms_expected_mm: float  # √ mean tr(C_meas + J Σ₋ₛ Jᵀ): what an adequate model would leave

    @property
    def success(self) -> bool:
        return self.folds > 0

    @property
    def status(self) -> str:
        if self.success:
            return "estimated"
        return "every_fold_failed" if self.skipped else "too_few_stations"

    @property
    def message(self) -> str:
        if self.success:
            return f"model inadequacy {self.sigma_mm:.4f} mm per axis from {self.folds} stations held out"
        if self.skipped:
            return f"no model inadequacy: every fold failed ({', '.join(self.skipped)})"
        return "no model inadequacy: too few stations to hold out"

    @property
    def sigma_mm(self) -> float:
        return float(np.sqrt(self.variance_mm2))

    def to_dict(self) -> dict:
        return {
            "sigma_mm": self.sigma_mm,
            "method": "leave one station out",
            "folds": self.folds,
            "skipped": list(self.skipped),
            "rms_held_out_mm": self.rms_held_out_mm,
            "rms_expected_mm": self.rms_expected_mm,
        }


def marginal_blocks(data: Measurements) -> Array:
    """The ``(N, 3, 3)`` covariance blocks of each measurement (its own, marginal)."""
    C = data.covariance_mm2
    n = len(data)
    if C is None:
        s2 = np.asarray(data.sigma_mm, dtype=float) ** 2
        return s2[:, None, None] * np.eye(3)
    idx = 3 * np.arange(n)[:, None] + np.arange(3)
    return C[idx[:, :, None], idx[:, None, :]]


def excess_variance(residuals: Array, expected: Array) -> float:
    """``max(0, Σ (‖r‖² − tr C)) / (3 N)`` (mm² per axis) of residuals ``(N, 3)`` with expected
    covariances ``(N, 3, 3)``."""
    r = np.asarray(residuals, dtype=float)
    if r.size == 0:
        return 0.0
    excess = float(np.sum(r * r) - np.trace(expected, axis1=1, axis2=2).sum())
    return max(0.0, excess) / r.size


def held_out_stations(
    fit: Callable[[Measurements], CalibrationResult], data: Measurements, stations: Array, min_left: int = 2
) -> Inadequacy:
    """Leave each station out in turn (see module docs). ``stations`` ``(N,)``: the station of each
    measurement of ``data``; ``fit`` fits the final model structure to a subset. A fold whose fit
    fails (too few configurations left) is skipped and named; fewer than ``min_left`` stations: no
    estimate (variance 0, no folds)."""
    st = np.asarray(stations)
    if st.shape != (len(data),):
        raise ValueError(f"one station per measurement: {st.shape} for {len(data)} measurements")
    names = sorted(set(st.tolist()))
    if len(names) < max(min_left, 2):
        return Inadequacy(0.0, 0, (), float("nan"), float("nan"))
    res, exp, skipped = [], [], []
    for name in names:
        out = st == name
        try:
            r = fit(data.subset(~out))
        except AimmcalError:
            skipped.append(name)
            continue
        test = data.subset(out)
        res.append(test.p_world - tcp_position(r.model, test.q))
        exp.append(marginal_blocks(test) + r.predicted_tcp_covariance(test.q))
    if not res:
        return Inadequacy(0.0, 0, tuple(skipped), float("nan"), float("nan"))
    R, E = np.concatenate(res), np.concatenate(exp)
    return Inadequacy(
        excess_variance(R, E),
        len(res),
        tuple(skipped),
        float(np.sqrt(np.mean(np.sum(R * R, axis=1)))),
        float(np.sqrt(np.mean(np.trace(E, axis1=1, axis2=2)))),
    )
