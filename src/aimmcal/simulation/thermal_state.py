"""A thermal state of the cell that is not one uniform scale (the twin's; see also
:func:`aimmcal.simulation.arm.temperature_rise`, the uniform warm-up it adds to).

* **Motor heating per joint** — each joint's motor and reducer warm the housing of the link they
  drive: ``ΔT_j(t) = ΔT_full,j · duty · (1 − exp(−t/τ_m))`` over a heated length ``h`` of that link,
  which grows by ``α ΔT_j min(h, L_j)`` along the link.
* **Vertical gradient of the hall** (warm air rises, ``G`` K/m): a link whose centre stands
  ``z`` above the arm's base is ``G z`` warmer — a growth ``α G z L`` that depends on the pose — and
  bows with the constant curvature ``κ = α (∇T × e)`` (the warm upper side is longer).
* **Growth of the platform and of the stations' stands** with the hall's drift ``r`` (K/h):
  ``α h r t``, vertical.
* **Tracker drift with the air temperature**: the distance scale of a tracker whose weather data
  were taken at the start drifts by ``−0.96 ppm/K · r t`` (NIST shop-floor formula, the slope used
  by :mod:`aimmcal.metrology.tracker`).

All lengths mm, temperatures K, times minutes. The arm's terms enter
:meth:`aimmcal.simulation.arm.AsBuiltArm.T_world_tcp`; the stand and tracker terms are functions
for the twin's stations and trackers (wiring: see ``docs/error-budget.md``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.transforms import Array

#: Distance scale change of a tracker beam per kelvin of air (ppm/K; NIST EMToolbox shop-floor formula).
PPM_PER_K_AIR = -0.96


def motor_temperature_rise(full_K: ArrayLike, duty: float, tau_minutes: float, minutes: ArrayLike) -> Array:
    """Per-joint housing temperature rise ``(..., n)`` (K): ``ΔT_full · duty · (1 − exp(−t/τ))``.

    Examples
    --------
    >>> float(motor_temperature_rise([10.0], 0.5, 60.0, 1e9)[0])
    5.0
    """
    t = np.asarray(minutes, dtype=float)[..., None]
    return np.asarray(full_K, dtype=float) * duty * (1.0 - np.exp(-t / tau_minutes))


def heating_growth(lengths_mm: Array, dT_joint_K: ArrayLike, heated_mm: float, alpha_per_K: float) -> Array:
    """Elongation ``(N, n)`` (mm) of each link from its joint's heating: ``α ΔT_j min(h, L_j)``."""
    return alpha_per_K * np.asarray(dT_joint_K, dtype=float) * np.minimum(heated_mm, lengths_mm)


def gradient_state(ends: Array, gradient_K_per_m: float, alpha_per_K: float) -> tuple[Array, Array]:
    """Growth ``(N, n)`` (mm) and bow curvature ``(N, n, 3)`` (rad/mm) of each link in a vertical
    gradient ``G`` (K/m) of the hall, temperatures taken relative to the arm's base (``ends[:, 0]``).

    Growth ``α G (z_mid − z_base) L``; curvature ``α (∇T × e)`` with ``∇T = (0, 0, G/1000)`` K/mm.
    """
    seg = ends[:, 1:] - ends[:, :-1]
    L = np.linalg.norm(seg, axis=-1)
    z_mid = 0.5 * (ends[:, 1:, 2] + ends[:, :-1, 2]) - ends[:, :1, 2]
    growth = alpha_per_K * gradient_K_per_m / 1000.0 * z_mid * L
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.where(L[..., None] > 0, seg / np.where(L > 0, L, 1.0)[..., None], 0.0)
    gradT = np.array([0.0, 0.0, gradient_K_per_m / 1000.0])
    kappa = alpha_per_K * np.cross(gradT, e)
    return growth, kappa


def hall_drift_K(drift_K_per_h: float, minutes: ArrayLike) -> Array:
    """The hall's temperature change since the start ``r t`` (K; ``r`` in K/h, ``t`` in minutes)."""
    return drift_K_per_h * np.asarray(minutes, dtype=float) / 60.0


def vertical_growth_mm(height_mm: float, alpha_per_K: float, drift_K_per_h: float, minutes: ArrayLike) -> Array:
    """Rise (mm) of the top of a column of height ``h`` standing in the drifting hall: ``α h r t``
    (the platform under the arm's base; a station's stand)."""
    return alpha_per_K * height_mm * hall_drift_K(drift_K_per_h, minutes)


def tracker_air_scale_ppm(drift_K_per_h: float, minutes: ArrayLike) -> Array:
    """Distance scale error (ppm) of a tracker whose weather data date from the start:
    ``−0.96 ppm/K · r t``. Add it to the tracker's drawn scale for readings taken at ``minutes``."""
    return PPM_PER_K_AIR * hall_drift_K(drift_K_per_h, minutes)


def lagged_step(step_K: float, onset_min: float | None, tau_minutes: ArrayLike, minutes: ArrayLike) -> Array:
    """The temperature (K) of a body with time constant ``τ`` after its surroundings stepped by
    ``step_K`` at ``onset_min``: ``step_K · (1 − exp(−(t − t_on)/τ))`` after the onset, 0 before (and
    everywhere when ``onset_min`` is None). ``tau_minutes`` may be a vector (one body each).

    Examples
    --------
    >>> float(lagged_step(2.0, 10.0, 30.0, 5.0))
    0.0
    >>> round(float(lagged_step(2.0, 10.0, 30.0, 40.0)), 4)
    1.2642
    """
    tau = np.asarray(tau_minutes, dtype=float)
    t = np.asarray(minutes, dtype=float)[..., None] if tau.ndim else np.asarray(minutes, dtype=float)
    if onset_min is None:
        return np.zeros(np.broadcast_shapes(np.shape(t), tau.shape))
    dt = np.maximum(t - float(onset_min), 0.0)
    return float(step_K) * (1.0 - np.exp(-dt / tau))


def link_growth(lengths_mm: Array, dT_link_K: ArrayLike, alpha_per_K: float) -> Array:
    """Elongation ``(N, n)`` (mm) of each link at its own temperature change: ``α ΔT_j L_j``."""
    return alpha_per_K * np.asarray(dT_link_K, dtype=float) * np.asarray(lengths_mm, dtype=float)
