"""Figure layout (issue 24 finding 7): legends off the limit lines, labels that do not overlap, no empty panels.

Each figure is rendered with Agg and its artists' extents compared in display coordinates.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg

from aimmcal.workflow.monitor import DriftTest


def render(fig):
    """Draw ``fig`` with Agg; its renderer (for ``get_window_extent``)."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return canvas.get_renderer()


def fake_shift(rng, n: int = 32) -> SimpleNamespace:
    """The fields :func:`checks_figure` draws, shaped like a quiet 8 h shift (what ``monitor`` gives)."""
    test = DriftTest()
    t = np.arange(1, n + 1) / 4.0
    u = rng.normal(0.0, 1.0, n)
    cusum = np.clip(np.cumsum(u) * 0.4, -0.9 * test.h, 0.9 * test.h)
    alarm = np.zeros(n, bool)
    alarm[n // 2] = True
    return SimpleNamespace(
        time_h=t,
        residual_rms_mm=rng.uniform(0.005, 0.02, n),
        thermal_score=u,
        z_rest=rng.normal(0.0, 1.0, n).clip(-2.5, 0.95 * test.z_limit),
        cusum=cusum,
        alarm=alarm,
        test=test,
    )


def test_monitor_checks_legends_do_not_cover_the_limit_lines(rng, tmp_path):
    from aimmcal.report.monitor import checks_figure, plot_checks

    mon = fake_shift(rng)
    fig = checks_figure(mon, onset_h=3.0)
    renderer = render(fig)
    limits = 0
    for ax in fig.axes:
        legend = ax.get_legend()
        if legend is None:
            continue
        box = legend.get_window_extent(renderer)
        red = [ln for ln in ax.get_lines() if ln.get_color() == "r" and ln.get_linestyle() == "--"]
        assert red, "every axes with a legend has a limit line"
        for ln in red:
            limits += 1
            # an axhline spans the axes' width at its y: its extent is the axes' box at that height
            y = ax.transData.transform((0.0, ln.get_ydata()[0]))[1]
            ab = ax.get_window_extent(renderer)
            assert ab.y0 <= y <= ab.y1, "the limit line is inside its axes"
            assert not (box.y0 <= y <= box.y1 and box.x0 < ab.x1 and box.x1 > ab.x0), (
                f"legend {box} covers the limit line at y = {y:.1f} px of axes {ab}"
            )
        # and no data point is under the legend either
        for ln in ax.get_lines():
            xy = ax.transData.transform(np.column_stack([ln.get_xdata(), ln.get_ydata()]).astype(float))
            inside = (xy[:, 0] > box.x0) & (xy[:, 0] < box.x1) & (xy[:, 1] > box.y0) & (xy[:, 1] < box.y1)
            assert not inside.any(), f"legend covers points of {ln.get_label()!r}"
    assert limits == 3  # the χ² limit and ±h
    plot_checks(mon, tmp_path / "monitor_checks.png")
    assert (tmp_path / "monitor_checks.png").stat().st_size > 10_000


def builtin_layout():
    """The built-in workshop's layout arguments, the platform's bases at their nominal parking poses."""
    from aimmcal.report.outputs import workshop_layout_arguments
    from aimmcal.workflow.workshop import default_workshop

    ws = default_workshop()
    return ws, workshop_layout_arguments(ws, {w.name: w.T_world_platform @ ws.T_platform_base for w in ws.workstations})


def test_workshop_layout_labels_do_not_overlap_and_task_volumes_are_drawn(tmp_path):
    from aimmcal.report.figures import plot_workshop_layout, workshop_layout_figure

    ws, kwargs = builtin_layout()
    fig = workshop_layout_figure(**kwargs)
    renderer = render(fig)
    (ax,) = fig.axes
    texts = [t for t in ax.texts if t.get_text()]
    names = sorted(t.get_text() for t in texts)
    expected = sorted(
        [s[0] for s in kwargs["stations"]]
        + [t[0] for t in kwargs["trackers"]]
        + [c[0] for c in kwargs["cameras"]]
        + [w[0] for w in kwargs["workstations"]]
        + [p[0] for p in kwargs["platform_poses"]]
    )
    assert names == expected  # every label once (the ones the finding names among them)
    assert {"WS1", "base WS1", "BS2", "BS12", "BS15", "ir5"} <= set(names)
    boxes = [t.get_window_extent(renderer) for t in texts]
    clash = [
        (texts[i].get_text(), texts[j].get_text())
        for i in range(len(boxes))
        for j in range(i + 1, len(boxes))
        if boxes[i].overlaps(boxes[j])
    ]
    assert clash == []
    # nor over a device's symbol (the stations' triangles, workstations' squares, trackers, cameras), inside the axes
    symbols = [a.get_window_extent(renderer) for a in [*ax.patches, *ax.get_lines()] if a.get_gid() == "device symbol"]
    assert len(symbols) == len(expected) - len(kwargs["platform_poses"])
    over = [t.get_text() for t, b in zip(texts, boxes, strict=True) if any(b.overlaps(s) for s in symbols)]
    assert over == []
    frame = ax.get_window_extent(renderer)
    assert all(frame.x0 <= b.x0 and b.x1 <= frame.x1 and frame.y0 <= b.y0 and b.y1 <= frame.y1 for b in boxes)
    # the task volumes: one hatched patch per workstation with a task volume, at its footprint
    vols = {p.get_gid(): p for p in ax.patches if (p.get_gid() or "").startswith("task volume ")}
    with_box = [w for w in ws.workstations if w.task_box_platform is not None]
    assert len(with_box) >= 2 and set(vols) == {f"task volume {w.name}" for w in with_box}
    for w in with_box:
        xy = vols[f"task volume {w.name}"].get_xy()[:4]
        # independent: the box's corner (min x, min y) of the platform frame carried into the world
        corner = w.T_world_platform @ np.array([*w.task_box_platform[0][:2], 0.0, 1.0])
        assert np.min(np.linalg.norm(xy - corner[:2], axis=1)) < 1e-6
    assert "task volume (top view)" in [h.get_text() for h in ax.get_legend().get_texts()]
    plot_workshop_layout(tmp_path / "workshop_layout.png", **kwargs)
    assert (tmp_path / "workshop_layout.png").stat().st_size > 10_000


def test_workshop_layout_task_volume_shape_checked():
    import pytest

    from aimmcal.errors import DataError
    from aimmcal.report.figures import workshop_layout_figure

    with pytest.raises(DataError, match=r"task_volumes\[0\].*\(4, 2\) finite corners"):
        workshop_layout_figure(hall_mm=(0, 10, 0, 10), task_volumes=[("WS1", [[0, 0], [1, 1]])])
