"""Summary plots of a study: validation error against noise σ or pose count, or per workshop layout, with its spread over seeds."""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from aimmcal.report.plots import _figure, save_figure

__all__ = ["plot_layouts", "plot_study"]

_OTHER = {"noise_mm": "poses", "poses": "noise_mm"}
_XLABEL = {"noise_mm": "measurement noise σ per axis / mm", "poses": "calibration poses N"}


def _family(robot: str) -> str:
    return "fleet" if robot.startswith("fleet-") else robot


def _succeeded(runs: Sequence[Mapping], key: Callable[[Mapping], tuple]) -> dict[tuple, list[Mapping]]:
    """The runs that succeeded with an ``after_mean_mm``, grouped by ``key(params)`` (in the runs' order)."""
    groups: dict[tuple, list[Mapping]] = {}
    for r in runs:
        if r.get("success") and r.get("after_mean_mm") is not None:
            groups.setdefault(key(r["params"]), []).append(r)
    return groups


def plot_study(runs: Sequence[Mapping], x: str, path: str | os.PathLike[str], *, title: str = "") -> None:
    """Mean validation error after calibration against ``x`` (``"noise_mm"`` or ``"poses"``).

    One line per (design, robot family, value of the other axis): the mean over the runs that
    succeeded of ``after_mean_mm``, a band of ± one standard deviation over the runs at that point
    (seeds, fleet members: fleet members are pooled), every run as a dot, and the
    covariance-predicted mean (``predicted_mean_mm``) dashed.

    Parameters
    ----------
    runs : sequence of mapping
        The ``runs`` of the study JSON.
    x : {"noise_mm", "poses"}
    path : path-like
        Image file (PNG), written atomically.
    """
    plt = _figure()
    other = _OTHER[x]
    groups = _succeeded(runs, lambda p: (p["design"], _family(p["robot"]), p[other]))
    fig, ax = plt.subplots(figsize=(7.0, 4.2))
    for i, ((design, robot, o), rs) in enumerate(sorted(groups.items(), key=lambda kv: tuple(map(str, kv[0])))):
        unit = "mm" if other == "noise_mm" else "poses"
        label = f"{design}, {robot}, {o:g} {unit}" if isinstance(o, float) else f"{design}, {robot}, {o} {unit}"
        _study_line(ax, rs, x, f"C{i % 10}", label)
    _log_axes_for_wide_ranges(
        ax, [r["params"][x] for rs in groups.values() for r in rs], [r["after_mean_mm"] for rs in groups.values() for r in rs]
    )
    ax.set_xlabel(_XLABEL[x])
    ax.set_ylabel("mean position error after calibration / mm")
    ax.set_title(
        (title + "\n" if title else "") + "validation error after calibration: mean ± 1 std over the runs of a point, "
        "dots: runs, dashed: predicted",
        fontsize=10,
    )
    ax.grid(True, alpha=0.3)
    if groups:
        ax.legend(fontsize=8)
    save_figure(fig, path)


def _study_line(ax: Any, rs: list[Mapping], x: str, colour: str, label: str) -> None:
    """One group's mean line, ± 1 std band, predicted mean (dashed) and every run (dots) against ``x``."""
    xs = np.array(sorted({r["params"][x] for r in rs}), dtype=float)
    by_x = [np.array([r["after_mean_mm"] for r in rs if r["params"][x] == v]) for v in xs]
    mean = np.array([a.mean() for a in by_x])
    std = np.array([a.std(ddof=1) if a.size > 1 else 0.0 for a in by_x])
    pred = [
        np.mean([r["predicted_mean_mm"] for r in rs if r["params"][x] == v and r["predicted_mean_mm"] is not None] or [np.nan])
        for v in xs
    ]
    ax.plot(xs, mean, "-o", color=colour, ms=4, label=label)
    ax.fill_between(xs, mean - std, mean + std, color=colour, alpha=0.18, lw=0)
    ax.plot(xs, pred, "--", color=colour, lw=1)
    dots_x = np.concatenate([np.full(a.size, v) for v, a in zip(xs, by_x, strict=True)])
    ax.plot(dots_x, np.concatenate(by_x), ".", color=colour, ms=3, alpha=0.5)


def _log_axes_for_wide_ranges(ax: Any, xs_all: list, ys_all: list) -> None:
    """Logarithmic x (and y, when positive) when x spans a decade or more, with plain tick labels."""
    if not (xs_all and min(xs_all) > 0 and max(xs_all) / min(xs_all) >= 10):
        return
    ax.set_xscale("log")
    if min(ys_all) > 0:  # error ∝ σ (or ∝ 1/√N) is a straight line on log–log axes
        ax.set_yscale("log")
    from matplotlib.ticker import FuncFormatter

    for a in (ax.xaxis, ax.yaxis):
        a.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        a.set_minor_formatter(FuncFormatter(lambda v, _: f"{v:g}" if f"{v:.0e}"[0] in "25" else ""))


def plot_layouts(runs: Sequence[Mapping], path: str | os.PathLike[str], *, title: str = "") -> None:
    """Error after the on-line calibration per workshop layout, with its spread over the seeds.

    One column per ``workshop``, one offset marker per (errors, plan, budget): every run's
    ``after_mean_mm`` as a dot, the mean over the runs that succeeded with a ± 1 std bar, and the
    predicted mean (``predicted_after_mean_mm``) as a cross beside it.

    Parameters
    ----------
    runs : sequence of mapping
        The ``runs`` of an on-line study's JSON.
    path : path-like
        Image file (PNG), written atomically.
    """
    plt = _figure()
    layouts = list(dict.fromkeys(r["params"]["workshop"] for r in runs))
    groups = _succeeded(runs, lambda p: (p["errors"], p["plan"], p["budget"]))
    keys = sorted(groups, key=lambda k: tuple(map(str, k)))
    fig, ax = plt.subplots(figsize=(max(5.0, 1.6 * len(layouts) + 2.5), 4.2))
    width = 0.7 / max(len(keys), 1)
    for i, key in enumerate(keys):
        colour, rs = f"C{i % 10}", groups[key]
        errors, plan, budget = key
        label = f"{errors}, {plan}" + ("" if budget is None else f" ({budget} configurations)")
        for j, layout in enumerate(layouts):
            here = [r for r in rs if r["params"]["workshop"] == layout]
            if here:
                x = j + (i - (len(keys) - 1) / 2) * width
                _layout_point(ax, here, x, width, colour, label if j == 0 else None, i == 0 and j == 0)
    ax.set_xticks(range(len(layouts)), layouts, rotation=15 if len(layouts) > 3 else 0)
    ax.set_xlim(-0.6, len(layouts) - 0.4)
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("workshop layout")
    ax.set_ylabel("mean task-pose error after calibration / mm")
    ax.set_title((title + "\n" if title else "") + "mean ± 1 std over the seeds; dots: runs; ×: predicted mean", fontsize=10)
    ax.grid(True, axis="y", alpha=0.3)
    if groups:
        ax.legend(fontsize=8)
    save_figure(fig, path)


def _layout_point(ax: Any, rs: list[Mapping], x: float, width: float, colour: str, label: str | None, first: bool) -> None:
    """One group at one layout: mean ± 1 std at ``x``, its runs right, the predicted mean (×) left (labelled when ``first``)."""
    a = np.array([r["after_mean_mm"] for r in rs])
    pred = [r["predicted_after_mean_mm"] for r in rs if r.get("predicted_after_mean_mm") is not None]
    ax.errorbar([x], [a.mean()], yerr=[a.std(ddof=1) if a.size > 1 else 0.0], fmt="o", color=colour, capsize=4, ms=6, label=label)
    ax.plot(np.full(a.size, x + width * 0.25), a, ".", color=colour, ms=4, alpha=0.6)
    if pred:  # beside the mean, left; the runs right
        ax.plot([x - width * 0.25], [np.mean(pred)], "x", color=colour, ms=7, mew=1.5, label="predicted" if first else None)
