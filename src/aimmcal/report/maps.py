"""The uncertainty map's figure: top views of the task workspace, one per height, coloured by predicted error."""

from __future__ import annotations

import os

import numpy as np

from aimmcal.report.plots import _figure, save_figure


def uncertainty_map_figure(umap, *, title: str = "Predicted TCP error over the task workspace"):
    """A matplotlib figure of an :class:`~aimmcal.uncertainty_map.UncertaintyMap`.

    One top view (world x–y, mm) per z slice of the grid; each reached point is coloured by its
    predicted ``E‖δp‖`` (µm, one colour scale for all slices); unreached grid points are grey
    crosses. A slice without a reached point is left out (the title says so). The title states how many grid
    points were reached and the predicted and Monte Carlo means.
    """
    plt = _figure()
    g = umap.grid
    T = g.T_world_tcp
    z_all = T[:, 2, 3]
    reached_z = np.round(umap.points_mm[:, 2], 6)
    all_z = np.unique(np.round(z_all, 6))
    zs = all_z[np.isin(all_z, reached_z)]  # no empty panel
    fig, axes = plt.subplots(1, len(zs), figsize=(4.2 * len(zs) + 1.2, 4.2), squeeze=False, sharey=True)
    vmin, vmax = 1000.0 * umap.predicted_mm.min(), 1000.0 * umap.predicted_mm.max()
    sc = None
    for ax, z in zip(axes[0], zs, strict=False):
        k = reached_z == z
        sc = ax.scatter(
            umap.points_mm[k, 0],
            umap.points_mm[k, 1],
            c=1000.0 * umap.predicted_mm[k],
            cmap="viridis",
            vmin=vmin,
            vmax=vmax,
            s=90,
            edgecolors="k",
            linewidths=0.4,
        )
        miss = (~g.reached) & (np.round(z_all, 6) == z)
        if miss.any():
            ax.scatter(T[miss, 0, 3], T[miss, 1, 3], marker="x", c="0.6", s=30, label="not reachable")
            ax.legend(loc="upper right", fontsize=7)
        ax.set_title(f"z = {z:.0f} mm", fontsize=9)
        ax.set_xlabel("x / mm")
        ax.margins(0.12)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("y / mm")
    fig.colorbar(sc, ax=axes[0].tolist(), label="predicted E‖δp‖ / µm")
    mc = umap.monte_carlo_mean_mm
    sub = f"{len(umap.points_mm)} of {len(z_all)} grid points reachable"
    if len(zs) < len(all_z):
        sub += f" ({len(all_z) - len(zs)} height(s) without one left out)"
    sub += f"; predicted mean {1000 * umap.predicted_mean_mm:.1f} µm, max {1000 * umap.predicted_max_mm:.1f} µm"
    if np.isfinite(mc):
        sub += f"; Monte Carlo ({umap.draws - umap.failed_draws} refits) mean {1000 * mc:.1f} µm"
    fig.suptitle(f"{title}\n{sub}", fontsize=10, y=1.06)
    return fig


def plot_uncertainty_map(umap, path: str | os.PathLike[str], **kwargs) -> None:
    """Write :func:`uncertainty_map_figure` to ``path`` (e.g. ``uncertainty_map.png``), atomically."""
    save_figure(uncertainty_map_figure(umap, **kwargs), path)
