"""Plots (matplotlib, any backend: the library never switches it; files written atomically)."""

from __future__ import annotations

import io
import os
from collections.abc import Mapping

import numpy as np

from aimmcal.io.atomic import atomic_write_bytes


def _figure():
    # The backend is the caller's choice (the command line picks Agg); files are written with
    # savefig(format=...), which works with any backend.
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | os.PathLike[str], *, dpi: int = 130) -> None:
    """Write a matplotlib figure to ``path`` atomically and close it."""
    plt = _figure()
    buf = io.BytesIO()
    fig.savefig(buf, format=os.fspath(path).rsplit(".", 1)[-1], dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


#: Above this many poses :func:`plot_errors_per_pose` draws a per-bin summary instead of every pose.
SUMMARY_ABOVE = 2000


def _binned(e: np.ndarray, bins: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Centre pose index, median, 5 % and 95 % quantiles of ``e`` in ``bins`` consecutive pose bins (NaN ignored)."""
    edges = np.linspace(0, len(e), bins + 1).astype(int)
    centre, med, lo, hi = [], [], [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        chunk = e[a:b][np.isfinite(e[a:b])]
        if chunk.size:
            centre.append(0.5 * (a + b) + 0.5)
            q5, q50, q95 = np.quantile(chunk, [0.05, 0.5, 0.95])
            med.append(q50)
            lo.append(q5)
            hi.append(q95)
    return np.array(centre), np.array(med), np.array(lo), np.array(hi)


def plot_errors_per_pose(
    before: np.ndarray,
    after: Mapping[str, np.ndarray],
    path: str | os.PathLike[str],
    *,
    title: str = "Position error of the end-effector (cf. Fig. 15)",
    summary_above: int = SUMMARY_ABOVE,
    bins: int = 200,
) -> None:
    """Write :func:`errors_per_pose_figure` to ``path`` (atomically)."""
    save_figure(errors_per_pose_figure(before, after, title=title, summary_above=summary_above, bins=bins), path)


def errors_per_pose_figure(
    before: np.ndarray,
    after: Mapping[str, np.ndarray],
    *,
    title: str = "Position error of the end-effector (cf. Fig. 15)",
    summary_above: int = SUMMARY_ABOVE,
    bins: int = 200,
):
    """Fig.-15-like plot (a matplotlib figure): RES1 (dashed) and RES2 of each method per validation pose (mm).

    Every series stays visible where they coincide (e.g. "after" and "compensated" agree to a
    few µm): each has its own colour, line style and marker, drawn thinner the later it comes.
    With more than ``summary_above`` poses a line per pose becomes a solid block, so each
    series is drawn as its median per bin of consecutive poses (``bins`` bins) with a 5–95 %
    band, and the title says so. NaN entries (e.g. poses that could not be compensated) are
    left out.
    """
    plt = _figure()
    before = np.asarray(before, dtype=float)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True, gridspec_kw={"height_ratios": [1, 1]})
    k = np.arange(1, len(before) + 1)
    summary = len(before) > summary_above
    colours = ["tab:green", "tab:orange", "tab:red", "tab:purple"]
    styles = ["-", "--", ":", "-."]
    markers = ["o", "x", "+", "^"]

    def draw(ax, e, scale, label, colour, ls, marker, lw, z):
        e = np.asarray(e, dtype=float)
        if summary:
            c, med, lo, hi = _binned(e, bins)
            ax.fill_between(c, scale * lo, scale * hi, color=colour, alpha=0.18, lw=0, zorder=z)
            ax.plot(c, scale * med, ls, color=colour, lw=lw, label=f"{label} (median, 5–95 % band)", zorder=z + 0.5)
        else:
            every = max(1, len(e) // 40)
            ax.plot(k, scale * e, ls, color=colour, lw=lw, marker=marker, ms=4, markevery=every, mfc="none", label=label, zorder=z)

    draw(ax1, before, 1.0, f"RES1 before (mean {np.nanmean(before):.3f} mm)", "b", "--", None, 1.0, 1)
    for i, (name, e) in enumerate(after.items()):
        c, ls, mk = colours[i % len(colours)], styles[i % len(styles)], markers[i % len(markers)]
        lw = max(0.6, 1.6 - 0.5 * i)
        draw(ax1, e, 1.0, f"RES2 {name} (mean {np.nanmean(np.asarray(e, dtype=float)):.3f} mm)", c, ls, mk, lw, 2 + i)
        draw(ax2, e, 1000.0, f"RES2 {name}", c, ls, mk, lw, 2 + i)
    ax1.set_ylabel("error / mm")
    ax1.set_title(
        title
        if not summary
        else f"{title}\n({len(before)} poses: median and 5–95 % band per {int(np.ceil(len(before) / bins))} consecutive poses)"
    )
    ax1.legend(loc="upper right", fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.set_ylabel("after calibration / µm")
    ax2.set_xlabel("validation pose k")
    ax2.legend(loc="upper right", fontsize=8)
    ax2.grid(alpha=0.3)
    return fig
