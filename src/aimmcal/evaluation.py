"""Evaluation of positioning accuracy: the paper's RES1 / RES2 (eqs. 15–16).

``RES1(k) = ‖p_actual(k) − p_nominal(k)‖`` (before calibration) and
``RES2(k) = ‖p_actual(k) − p_calibrated(k)‖`` (after), over held-out configurations
``k``. In simulation ``p_actual`` is the true TCP (no measurement noise); on real data it
is the measured one, so the reported error then includes the measurement noise.
Standard deviations are sample standard deviations (``ddof=1``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.kinematics.fk import tcp_position
from aimmcal.kinematics.model import KinematicModel
from aimmcal.result import Result
from aimmcal.transforms import Array


@dataclass(frozen=True, eq=False)
class ErrorStats:
    """Statistics of per-pose position errors (mm)."""

    per_pose: Array
    mean: float
    max: float
    std: float
    rms: float

    @classmethod
    def of(cls, errors: ArrayLike) -> ErrorStats:
        e = np.asarray(errors, dtype=float)
        if e.ndim != 1 or e.size == 0:
            raise DataError(f"expected a non-empty 1-D array of errors, got shape {e.shape}", source="ErrorStats")
        return cls(
            per_pose=e,
            mean=float(e.mean()),
            max=float(e.max()),
            std=float(e.std(ddof=1)) if e.size > 1 else 0.0,
            rms=float(np.sqrt((e**2).mean())),
        )

    def to_dict(self, *, per_pose: bool = False) -> dict:
        d = {"mean_mm": self.mean, "max_mm": self.max, "std_mm": self.std, "rms_mm": self.rms, "n": int(self.per_pose.size)}
        if per_pose:
            d["per_pose_mm"] = self.per_pose.tolist()
        return d


def position_errors(model: KinematicModel, q: ArrayLike, p_reference: ArrayLike, *, target: ArrayLike | None = None) -> Array:
    """``‖p_reference − p_model(q)‖`` per configuration ``(N,)`` (mm); ``target``: measured point per row."""
    p = np.asarray(p_reference, dtype=float)
    pred = tcp_position(model, q, target=target)
    if p.shape != pred.shape:
        raise DataError(f"reference positions {p.shape} do not match configurations {pred.shape}", source="evaluate")
    return np.linalg.norm(p - pred, axis=-1)


@dataclass(frozen=True, eq=False)
class Evaluation(Result):
    """RES1 (``before``) and RES2 (``after``) on the same configurations (a measurement of the
    errors, not a step that can fail: ``success`` is always True)."""

    before: ErrorStats
    after: ErrorStats

    @property
    def success(self) -> bool:
        return True

    @property
    def status(self) -> str:
        return "evaluated"

    @property
    def message(self) -> str:
        return f"mean error {self.before.mean:.4g} mm before, {self.after.mean:.4g} mm after"

    @property
    def reduction(self) -> float:
        """Relative reduction of the mean error, ``1 − mean(RES2)/mean(RES1)``."""
        return 1.0 - self.after.mean / self.before.mean if self.before.mean > 0 else float("nan")


def evaluate(nominal: KinematicModel, calibrated: KinematicModel, q: ArrayLike, p_actual: ArrayLike) -> Evaluation:
    """RES1 and RES2 (eqs. 15–16) at configurations ``q`` with actual positions ``p_actual`` (mm)."""
    return Evaluation(
        before=ErrorStats.of(position_errors(nominal, q, p_actual)),
        after=ErrorStats.of(position_errors(calibrated, q, p_actual)),
    )
