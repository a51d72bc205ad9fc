"""Plots of a monitored shift: the check statistic with its limits and alarms; the task-pose error."""

from __future__ import annotations

import os

import numpy as np

from aimmcal.report.plots import _figure, save_figure
from aimmcal.workflow.monitor import MonitorResult

#: Legends of :func:`checks_figure` sit right of the axes (never over a limit line or a data point).
LEGEND_OUTSIDE = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "borderaxespad": 0.0, "fontsize": 7}


def plot_checks(mon: MonitorResult, path: str | os.PathLike[str], *, onset_h: float | None = None) -> None:
    """Write :func:`checks_figure` to ``path`` (atomically)."""
    save_figure(checks_figure(mon, onset_h=onset_h), path)


def checks_figure(mon: MonitorResult, *, onset_h: float | None = None):
    """Check residual RMS (µm); the thermal score ``u`` and the remainder's normal score with the
    per-check χ² limit; the signed CUSUM (``g⁺`` or ``−g⁻``) with its limits ``±h``; the alarms; over the shift (hours since the
    calibration). The legends are outside the axes, so they cover neither the limits nor the data."""
    plt = _figure()
    fig, ax = plt.subplots(3, 1, figsize=(11, 7), sharex=True)
    t = mon.time_h
    ax[0].plot(t, 1000 * mon.residual_rms_mm, "o-", ms=3)
    ax[0].set_ylabel("check residual RMS (µm)")
    ax[1].plot(t, mon.thermal_score, "o-", ms=3, label="thermal score u")
    ax[1].plot(t, mon.z_rest, "s-", ms=3, label="remainder T − u² as a normal score")
    ax[1].axhline(mon.test.z_limit, color="r", ls="--", label=f"χ² limit of the remainder (α = {mon.test.alpha:g})")
    ax[1].set_ylabel("scores")
    ax[2].plot(t, mon.cusum, "o-", ms=3, label=f"two-sided CUSUM of u (k = {mon.test.k:g}): g⁺, or −g⁻")
    ax[2].axhline(mon.test.h, color="r", ls="--", label=f"±h = {mon.test.h:g}")
    ax[2].axhline(-mon.test.h, color="r", ls="--")
    ax[2].set_ylabel("CUSUM g⁺ / −g⁻")
    ax[2].set_xlabel("hours since the calibration")
    for a in ax:
        for i, ta in enumerate(t[mon.alarm]):
            a.axvline(ta, color="orange", lw=1.5, label="alarm" if i == 0 and a is ax[1] else None)
        if onset_h is not None:
            a.axvline(onset_h, color="k", ls=":", label="drift onset" if a is ax[1] else None)
    ax[1].legend(**LEGEND_OUTSIDE)
    ax[2].legend(**LEGEND_OUTSIDE)
    fig.suptitle(
        f"{t.size} checks, {int(mon.alarm.sum())} alarm(s); false-alarm rate {100 * mon.test.false_alarm_rate():.2f} % of checks"
    )
    return fig


def plot_tracking(
    time_h: np.ndarray,
    with_mm: np.ndarray,
    without_mm: np.ndarray,
    path: str | os.PathLike[str],
    *,
    alarms_h: list[float] = (),
    onset_h: float | None = None,
) -> None:
    """Mean task-pose error (mm) of the model in use at each check, with and without the updates."""
    plt = _figure()
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(time_h, with_mm, "o-", ms=3, label=f"with the update (mean {np.mean(with_mm):.3f} mm)")
    ax.plot(time_h, without_mm, "s-", ms=3, label=f"without (mean {np.mean(without_mm):.3f} mm)")
    for i, ta in enumerate(alarms_h):
        ax.axvline(ta, color="orange", lw=1.5, label="alarm" if i == 0 else None)
    if onset_h is not None:
        ax.axvline(onset_h, color="k", ls=":", label="drift onset")
    ax.set_xlabel("hours since the calibration")
    ax.set_ylabel("mean task-pose error (mm)")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    save_figure(fig, path)
