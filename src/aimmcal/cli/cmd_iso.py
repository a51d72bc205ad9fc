"""ISO 9283 figures from a measurement file (``iso9283``) and the uncertainty map (``uncertainty-map``)."""

from __future__ import annotations

import json
from pathlib import Path

import click
import numpy as np

from aimmcal.cli._app import cli
from aimmcal.cli._bounds import bounded
from aimmcal.io.atomic import atomic_write_text
from aimmcal.io.outdir import check_outputs


def iso9283_table(result, *, title: str):
    """Rich table of an :class:`~aimmcal.iso9283.ISO9283Result` (mm; orientation in degrees)."""
    from rich.table import Table

    t = Table(title=title, header_style="bold")
    for c in ("pose", "AP (mm)", "RP (mm)"):
        t.add_column(c, justify="right")
    orient = result.AP_abc_rad is not None
    if orient:
        for c in ("AP a,b,c (deg)", "RP a,b,c (deg)"):
            t.add_column(c, justify="right")
    rows = [(p.name, p.AP_mm, p.RP_mm, p.AP_abc_rad, p.RP_abc_rad) for p in result.poses]
    rows.append(("worst", result.AP_mm, result.RP_mm, result.AP_abc_rad, result.RP_abc_rad))
    for name, ap, rp, apa, rpa in rows:
        cells = [name, f"{ap:.4f}", f"{rp:.4f}"]
        if orient:
            cells += [" ".join(f"{v:+.4f}" for v in np.rad2deg(apa)), " ".join(f"{v:.4f}" for v in np.rad2deg(rpa))]
        t.add_row(*cells)
    return t


@cli.command("iso9283")
@click.option("--robot", required=True, help="Robot file (YAML) or preset the controller commands with (nominal or calibrated).")
@click.option(
    "--data",
    "data_path",
    required=True,
    type=click.Path(dir_okay=False),
    help="Measurement CSV with pose (P1..P5) and cycle columns: commanded q1..qn (deg), attained x, y, z (mm).",
)
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the figures as JSON.")
def iso9283_command(robot, data_path, json_path) -> None:
    """ISO 9283 pose accuracy AP and repeatability RP (positions; orientations with r11..r33)."""
    from aimmcal.io.measurements import read_measurements
    from aimmcal.io.paths import check_paths
    from aimmcal.io.robot_file import load_robot
    from aimmcal.iso9283 import STANDARD_CYCLES, iso9283_from_measurements
    from aimmcal.report.tables import console

    check_paths(inputs=[robot, data_path], outputs=[json_path])
    check_outputs(None, json_path)
    model = load_robot(robot)
    f = read_measurements(data_path, model, extra_columns=("pose", "cycle"))
    res = iso9283_from_measurements(model, f.measurements, f.extra["pose"], f.extra["cycle"])
    out = console()
    out.print(iso9283_table(res, title=f"ISO 9283 — {res.cycles} cycles, robot {model.name}"))
    if res.cycles < STANDARD_CYCLES:
        console(stderr=True).print(f"warning: {res.cycles} cycles; the standard asks for {STANDARD_CYCLES}")
    if json_path:
        doc = {"units": {"length": "mm", "angle": "deg"}, "robot": model.name, "data": str(data_path), "iso9283": res.to_dict()}
        atomic_write_text(json_path, json.dumps(doc, indent=2, allow_nan=True) + "\n")
        out.print(f"wrote {json_path}")


def parse_grid(text: str) -> tuple[int, int, int]:
    """``"5,5,3"`` -> ``(5, 5, 3)`` (DataError naming ``--grid``)."""
    from aimmcal.errors import DataError

    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != 3 or any(not p.isdigit() or not 1 <= int(p) <= 50 for p in parts):
        raise DataError(f"expected three integers 1..50 separated by commas, e.g. 5,5,3; got {text!r}", source="--grid")
    return tuple(int(p) for p in parts)  # type: ignore[return-value]


@cli.command("uncertainty-map")
@click.option("--robot", required=True, help="Nominal robot file (YAML) or preset.")
@click.option(
    "--data",
    "data_path",
    required=True,
    type=click.Path(dir_okay=False),
    help="Measurement CSV (docs/formats.md): calibrated with --method joint, then mapped.",
)
@click.option(
    "--task",
    "task_path",
    type=click.Path(dir_okay=False),
    help="Task configurations (joint CSV, q1_deg..): the grid spans their TCP box (10-90 % quantiles). "
    "Default: the calibration poses.",
)
@click.option("--grid", "grid_text", default="5,5,3", show_default=True, help="Grid points along world x, y, z.")
@click.option("--draws", default=50, show_default=True, type=bounded("uncertainty-map --draws"), help="Monte Carlo refits.")
@click.option(
    "--repeatability-urad",
    default=0.0,
    show_default=True,
    type=bounded("uncertainty-map --repeatability-urad"),
    help="The arm's repeatability per joint (µrad, standard deviation), added to the prediction and the Monte Carlo.",
)
@click.option(
    "--seed",
    default=0,
    show_default=True,
    type=bounded("--seed"),
    help="Seed of the hold-out (no split column) and the Monte Carlo.",
)
@click.option("--out", "out_dir", type=click.Path(file_okay=False), help="Folder for uncertainty_map.png.")
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the map's summary as JSON.")
def uncertainty_map_command(robot, data_path, task_path, grid_text, draws, repeatability_urad, seed, out_dir, json_path) -> None:
    """Predicted TCP error over the task workspace, checked by a Monte Carlo of the whole fit."""
    from aimmcal.errors import DataError
    from aimmcal.identification.pipeline import calibrate
    from aimmcal.io.joints import read_joint_csv
    from aimmcal.io.measurements import read_measurements
    from aimmcal.io.paths import check_paths, into
    from aimmcal.io.robot_file import load_robot
    from aimmcal.report.maps import plot_uncertainty_map
    from aimmcal.report.tables import console
    from aimmcal.uncertainty_map import uncertainty_map

    check_paths(inputs=[robot, data_path, task_path], folders=[out_dir], outputs=[json_path, *into(out_dir, "uncertainty_map.png")])
    shape = parse_grid(grid_text)
    if not np.isfinite(repeatability_urad) or repeatability_urad < 0:
        raise DataError(f"must be a finite number >= 0, got {repeatability_urad}", source="--repeatability-urad")
    check_outputs(out_dir, json_path)
    nominal = load_robot(robot)
    mf = read_measurements(data_path, nominal)
    task_q = read_joint_csv(task_path, nominal) if task_path else None
    rng = np.random.default_rng(seed)
    err = console(stderr=True)
    with err.status(f"calibrating and mapping ({draws} Monte Carlo refits) …"):
        run = calibrate(nominal, mf.measurements, rng=rng, split=mf.split)
        umap = uncertainty_map(
            run.result,
            run.calibration,
            run.calibration.q if task_q is None else task_q,
            rng,
            shape=shape,
            joint_sigma_rad=repeatability_urad * 1e-6,
            draws=draws,
        )
    out = console()
    d = umap.to_dict()
    out.print(
        f"uncertainty map: {d['points']} of {d['grid_points']} grid points reached; predicted mean "
        f"{d['predicted_mean_mm']:.4f} mm, max {d['predicted_max_mm']:.4f} mm (parameters alone "
        f"{d['parameter_only_mean_mm']:.4f} mm); Monte Carlo mean {d['monte_carlo_mean_mm']:.4f} mm over "
        f"{d['monte_carlo_draws']} refits (ratio {d['monte_carlo_over_predicted']:.3f}), {umap.seconds:.1f} s"
    )
    if out_dir:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        plot_uncertainty_map(umap, Path(out_dir) / "uncertainty_map.png")
        out.print(f"wrote {Path(out_dir) / 'uncertainty_map.png'}")
    if json_path:
        doc = {"units": {"length": "mm", "angle": "deg"}, "robot": nominal.name, "data": str(data_path), "uncertainty_map": d}
        atomic_write_text(json_path, json.dumps(doc, indent=2, allow_nan=True) + "\n")
        out.print(f"wrote {json_path}")
