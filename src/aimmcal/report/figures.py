"""Figures of an on-line calibration run: error histogram and workshop top view.

Plain inputs (arrays and tuples of floats), matplotlib (the caller's backend; the command line picks Agg), files written
atomically through :func:`aimmcal.report.plots.save_figure`. Lengths are millimetres; yaw angles
are radians, measured about the world +z axis from +x toward +y.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from aimmcal.errors import DataError
from aimmcal.report.plots import _figure, save_figure

__all__ = ["plot_error_histogram", "plot_workshop_layout", "workshop_layout_figure"]

XY = tuple[float, float]

_COLOURS = {"before": "tab:red", "after": "tab:blue", "compensated": "tab:green"}


def _errors(values: object, name: str) -> np.ndarray:
    e = np.asarray(values, dtype=float).reshape(-1)
    if e.size == 0:
        raise DataError("expected at least one per-pose error (mm), got none", source=name)
    bad = np.flatnonzero(~np.isfinite(e) | (e < 0))
    if bad.size:
        raise DataError(f"errors must be finite and >= 0 mm; pose {bad[0]} is {e[bad[0]]}", source=name)
    return e


def plot_error_histogram(
    before: Sequence[float] | np.ndarray,
    after: Sequence[float] | np.ndarray,
    compensated: Sequence[float] | np.ndarray | None,
    path: str | os.PathLike[str],
    *,
    title: str = "Position error per pose",
    bins: int = 30,
) -> None:
    """Histogram of per-pose position errors before, after calibration and after compensation.

    The three distributions usually differ by one or two orders of magnitude (mm before,
    tens of µm after), so the bins are logarithmically spaced over the common range and the
    x axis is logarithmic; the legend gives each set's mean and maximum.

    Parameters
    ----------
    before, after : array_like, shape (N,)
        Position error norms (mm) with the nominal and with the identified model.
    compensated : array_like, shape (M,), or None
        Errors (mm) after compensating the commands; ``None`` leaves it out.
    path : path-like
        Output file (``.png``, ``.pdf``, ``.svg``).
    title : str
    bins : int
        Number of bins.

    Raises
    ------
    DataError
        An empty set, or an error that is negative or not finite.
    """
    sets = {"before": _errors(before, "before"), "after": _errors(after, "after")}
    if compensated is not None:
        sets["compensated"] = _errors(compensated, "compensated")
    allv = np.concatenate(list(sets.values()))
    positive = allv[allv > 0]
    lo = positive.min() if positive.size else 1e-3
    hi = max(allv.max(), lo * 10)
    floor = lo / 2  # zero errors are drawn in the first bin
    edges = np.geomspace(floor, hi * 1.05, bins + 1)
    plt = _figure()
    fig, ax = plt.subplots(figsize=(8, 4.2))
    for name, e in sets.items():
        ax.hist(
            np.maximum(e, floor),
            bins=edges,
            alpha=0.55,
            color=_COLOURS[name],
            edgecolor=_COLOURS[name],
            linewidth=0.8,
            label=f"{name}: mean {e.mean():.4f} mm, max {e.max():.4f} mm (n = {e.size})",
        )
        ax.axvline(e.mean(), color=_COLOURS[name], ls="--", lw=1.0)
    ax.set_xscale("log")
    ax.set_xlabel("position error / mm (log scale; dashed: mean)")
    ax.set_ylabel("poses")
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.18), ncol=1, fontsize=8, frameon=False)
    save_figure(fig, path)


def _xy(v: object, where: str) -> tuple[float, float]:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise DataError(f"expected a finite (x, y) pair in mm, got {v!r}", source=where)
    return float(a[0]), float(a[1])


def _yaw(v: object, where: str) -> float:
    y = float(v)
    if not math.isfinite(y):
        raise DataError(f"expected a finite yaw in rad, got {v!r}", source=where)
    return y


def plot_workshop_layout(path: str | os.PathLike[str], **kwargs) -> None:
    """Write :func:`workshop_layout_figure` to ``path`` (atomically)."""
    save_figure(workshop_layout_figure(**kwargs), path)


#: Label offsets (points from the anchor) tried in order by :func:`_place_labels`: the first that overlaps no label
#: placed before wins; further rings when every one of these is taken.
RINGS = 5
_OFFSETS = ((5, 5), (5, -13), (-5, 5), (-5, -13), (0, 12), (0, -20), (12, -4), (-12, -4))


def _place_labels(ax, labels: list[tuple[float, float, str, str]], renderer, symbols: Sequence = ()) -> list:
    """Annotate ``labels`` (x, y, text, colour) so that no two overlap: each tries :data:`_OFFSETS` (then the same
    directions 2, 3, … times further) and keeps the first whose box is inside the axes and clear of every label
    already placed and of the ``symbols`` (artists: the device markers) (display coordinates; when none is clear,
    the first try is kept)."""
    placed, boxes = [], []
    frame = ax.get_window_extent(renderer)
    taken = [a.get_window_extent(renderer) for a in symbols]
    for x, y, text, colour in labels:
        for ring in range(1, RINGS + 1):
            for dx, dy in _OFFSETS:
                ann = ax.annotate(
                    text,
                    (x, y),
                    xytext=(ring * dx, ring * dy),
                    textcoords="offset points",
                    fontsize=8,
                    color=colour,
                    ha="left" if dx > 0 else "right" if dx < 0 else "center",
                )
                box = ann.get_window_extent(renderer).expanded(1.05, 1.1)
                inside = frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0 and box.y1 <= frame.y1
                if inside and not any(box.overlaps(b) for b in boxes) and not any(box.overlaps(b) for b in taken):
                    break
                ann.remove()
            else:
                continue
            break
        else:
            ann = ax.annotate(text, (x, y), xytext=(5, 5), textcoords="offset points", fontsize=8, color=colour)
            box = ann.get_window_extent(renderer)
        placed.append(ann)
        boxes.append(box)
    return placed


def workshop_layout_figure(
    *,
    hall_mm: tuple[float, float, float, float],
    stations: Sequence[tuple[str, XY, float]] = (),
    trackers: Sequence[tuple[str, XY]] = (),
    cameras: Sequence[tuple[str, XY, float]] = (),
    workstations: Sequence[tuple[str, XY]] = (),
    platform_poses: Sequence[tuple[str, XY, float]] = (),
    task_volumes: Sequence[tuple[str, object]] = (),
    platform_size_mm: tuple[float, float] = (1200.0, 800.0),
    camera_fov_rad: float = math.radians(60.0),
    title: str = "Workshop layout (top view)",
):
    """Top view of the workshop (a matplotlib figure): hall, base stations, trackers, cameras, workstations,
    platform poses, task volumes. Labels are placed so that no two overlap (:func:`_place_labels`).

    Parameters
    ----------
    hall_mm : (x0, x1, y0, y1)
        Hall floor rectangle in the world frame (mm).
    stations : sequence of (name, (x, y), yaw)
        Base stations: position (mm, world) and yaw (rad); drawn as a triangle pointing along yaw.
    trackers : sequence of (name, (x, y))
        Laser trackers (mm, world); drawn as stars.
    cameras : sequence of (name, (x, y), yaw)
        Cameras: position (mm) and viewing direction yaw (rad); drawn with a field-of-view wedge
        of opening ``camera_fov_rad``.
    workstations : sequence of (name, (x, y))
        Workstations (mm); drawn as squares.
    platform_poses : sequence of (label, (x, y), yaw)
        Mobile-platform poses: centre (mm) and heading (rad); drawn as the platform footprint
        ``platform_size_mm`` = (length along the heading, width) with a heading arrow.
    task_volumes : sequence of (name, corners)
        Task volumes seen from above: (4, 2) corners (mm, world) of each box's footprint, drawn hatched.
    platform_size_mm, camera_fov_rad, title
        Drawing options.

    Raises
    ------
    DataError
        A hall with ``x1 <= x0`` or ``y1 <= y0``, or a position/yaw that is not finite.
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Rectangle

    x0, x1, y0, y1 = (float(v) for v in hall_mm)
    if not (np.isfinite([x0, x1, y0, y1]).all() and x1 > x0 and y1 > y0):
        raise DataError(f"expected (x0, x1, y0, y1) with x1 > x0 and y1 > y0 in mm, got {hall_mm!r}", source="hall_mm")
    span = max(x1 - x0, y1 - y0)
    mark = 0.025 * span  # symbol size in mm
    plt = _figure()
    fig, ax = plt.subplots(figsize=(9, 9 * min(1.4, max(0.45, (y1 - y0) / (x1 - x0)))))
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=1.5, color="0.25"))
    layers = [
        _Layer([Line2D([], [], color="0.25", lw=1.5, label="hall")]),
        _draw_task_volumes(ax, task_volumes),
        _draw_platforms(ax, platform_poses, platform_size_mm),
        _draw_workstations(ax, workstations, mark),
        _draw_cameras(ax, cameras, mark, camera_fov_rad),
        _draw_stations(ax, stations, mark),
        _draw_trackers(ax, trackers),
    ]
    pad = 0.05 * span
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - pad, y1 + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x / mm (world)")
    ax.set_ylabel("y / mm (world)")
    ax.set_title(title)
    ax.grid(alpha=0.25)
    handles = [h for layer in layers for h in layer.handles]
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3, fontsize=8, frameon=False)
    symbols = [a for layer in layers for a in layer.symbols]  # device markers the labels keep clear of
    for a in symbols:
        a.set_gid("device symbol")
    _place_labels(ax, [lab for layer in layers for lab in layer.labels], _renderer(fig), symbols)
    return fig


class _Layer(NamedTuple):
    """What one kind of device added to the top view: legend handles, labels ``(x, y, text, colour)``, symbols."""

    handles: Sequence = ()
    labels: Sequence[tuple[float, float, str, str]] = ()
    symbols: Sequence = ()


def _draw_task_volumes(ax, task_volumes: Sequence[tuple[str, object]]) -> _Layer:
    """Each task volume's footprint, hatched."""
    from matplotlib.patches import Polygon, Rectangle

    for i, (name, corners) in enumerate(task_volumes):
        c = np.asarray(corners, dtype=float)
        if c.shape != (4, 2) or not np.isfinite(c).all():
            raise DataError(f"expected (4, 2) finite corners in mm, got shape {c.shape}", source=f"task_volumes[{i}]")
        ax.add_patch(
            Polygon(
                c,
                closed=True,
                facecolor="tab:blue",
                alpha=0.12,
                edgecolor="tab:blue",
                hatch="//",
                lw=1.0,
                gid=f"task volume {name}",
            )
        )
    if not len(task_volumes):
        return _Layer()
    style = {"facecolor": "tab:blue", "alpha": 0.12, "edgecolor": "tab:blue", "hatch": "//"}
    return _Layer([Rectangle((0, 0), 1, 1, **style, label="task volume (top view)")])


def _draw_platforms(ax, platform_poses: Sequence[tuple[str, XY, float]], size_mm: tuple[float, float]) -> _Layer:
    """Each platform pose's footprint (length along the heading, width) with a heading arrow."""
    from matplotlib.patches import Polygon, Rectangle

    length, width = (float(v) for v in size_mm)
    labels = []
    for i, (lab, xy, yaw) in enumerate(platform_poses):
        x, y = _xy(xy, f"platform_poses[{i}]")
        yaw = _yaw(yaw, f"platform_poses[{i}]")
        c, s = math.cos(yaw), math.sin(yaw)
        corners = np.array([[-length / 2, -width / 2], [length / 2, -width / 2], [length / 2, width / 2], [-length / 2, width / 2]])
        world = corners @ np.array([[c, s], [-s, c]]) + [x, y]
        ax.add_patch(Polygon(world, closed=True, facecolor="tab:orange", alpha=0.25, edgecolor="tab:orange"))
        ax.annotate(
            "",
            (x + 0.6 * length * c, y + 0.6 * length * s),
            (x, y),
            arrowprops={"arrowstyle": "->", "color": "tab:orange", "lw": 1.2},
        )
        labels.append((x, y, str(lab), "tab:orange"))
    if not platform_poses:
        return _Layer()
    style = {"facecolor": "tab:orange", "alpha": 0.25, "edgecolor": "tab:orange"}
    return _Layer([Rectangle((0, 0), 1, 1, **style, label="platform pose (heading arrow)")], labels)


def _draw_workstations(ax, workstations: Sequence[tuple[str, XY]], mark: float) -> _Layer:
    """Each workstation as a grey square of side ``2 mark``."""
    from matplotlib.patches import Rectangle

    labels, symbols = [], []
    for i, (name, xy) in enumerate(workstations):
        x, y = _xy(xy, f"workstations[{i}]")
        symbols.append(ax.add_patch(Rectangle((x - mark, y - mark), 2 * mark, 2 * mark, facecolor="0.6", edgecolor="0.2")))
        labels.append((x + mark, y + mark, str(name), "0.2"))
    handles = [Rectangle((0, 0), 1, 1, facecolor="0.6", edgecolor="0.2", label="workstation")] if workstations else []
    return _Layer(handles, labels, symbols)


def _draw_cameras(ax, cameras: Sequence[tuple[str, XY, float]], mark: float, fov_rad: float) -> _Layer:
    """Each camera as a square with its field-of-view wedge (radius ``4 mark``)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Wedge

    labels, symbols = [], []
    for i, (name, xy, yaw) in enumerate(cameras):
        x, y = _xy(xy, f"cameras[{i}]")
        yaw = _yaw(yaw, f"cameras[{i}]")
        half = math.degrees(fov_rad) / 2
        style = {"facecolor": "tab:purple", "alpha": 0.15, "edgecolor": "tab:purple"}
        ax.add_patch(Wedge((x, y), 4 * mark, math.degrees(yaw) - half, math.degrees(yaw) + half, **style))
        symbols += ax.plot(x, y, "s", color="tab:purple", ms=6)
        labels.append((x, y, str(name), "tab:purple"))
    handles = [Line2D([], [], marker="s", ls="", color="tab:purple", label="camera (field of view)")] if cameras else []
    return _Layer(handles, labels, symbols)


def _draw_stations(ax, stations: Sequence[tuple[str, XY, float]], mark: float) -> _Layer:
    """Each base station as a triangle pointing along its yaw."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Polygon

    labels, symbols = [], []
    for i, (name, xy, yaw) in enumerate(stations):
        x, y = _xy(xy, f"stations[{i}]")
        yaw = _yaw(yaw, f"stations[{i}]")
        c, s = math.cos(yaw), math.sin(yaw)
        tri = np.array([[1.2 * mark, 0], [-0.8 * mark, 0.7 * mark], [-0.8 * mark, -0.7 * mark]])
        outline = tri @ np.array([[c, s], [-s, c]]) + [x, y]
        symbols.append(ax.add_patch(Polygon(outline, closed=True, facecolor="tab:green", edgecolor="darkgreen")))
        labels.append((x, y, str(name), "darkgreen"))
    handles = [Line2D([], [], marker=">", ls="", color="tab:green", ms=8, label="base station (yaw)")] if stations else []
    return _Layer(handles, labels, symbols)


def _draw_trackers(ax, trackers: Sequence[tuple[str, XY]]) -> _Layer:
    """Each laser tracker as a red star."""
    from matplotlib.lines import Line2D

    labels, symbols = [], []
    for i, (name, xy) in enumerate(trackers):
        x, y = _xy(xy, f"trackers[{i}]")
        symbols += ax.plot(x, y, "*", color="tab:red", ms=14, mec="darkred")
        labels.append((x, y, str(name), "darkred"))
    handles = [Line2D([], [], marker="*", ls="", color="tab:red", ms=12, label="laser tracker")] if trackers else []
    return _Layer(handles, labels, symbols)


def _renderer(fig):
    """A renderer of ``fig`` after a draw (the layout, e.g. the equal aspect, applied): the canvas's own, or Agg's."""
    get = getattr(fig.canvas, "get_renderer", None)
    if get is None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        FigureCanvasAgg(fig)
        get = fig.canvas.get_renderer
    fig.canvas.draw()
    return get()


def plot_predicted_curve(predicted_rms_mm, path) -> None:
    """The designed plan's predicted RMS task error (mm) after each added configuration."""
    import matplotlib.pyplot as plt

    y = np.asarray(predicted_rms_mm, dtype=float)
    fig, ax = plt.subplots(figsize=(6.0, 3.2))
    ax.plot(np.arange(1, y.size + 1), y, marker=".", lw=1)
    ax.set_xlabel("configurations measured")
    ax.set_ylabel("predicted RMS task error / mm")
    ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
