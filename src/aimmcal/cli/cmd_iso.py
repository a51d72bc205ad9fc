"""ISO 9283 figures from a measurement file (``iso9283``) and the uncertainty map (``uncertainty-map``)."""

from __future__ import annotations

import click
import numpy as np

from aimmcal.cli._app import cli
from aimmcal.cli._bounds import bounded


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
    from aimmcal.io.paths import check_paths
    from aimmcal.iso9283 import STANDARD_CYCLES
    from aimmcal.report.tables import console
    from aimmcal.session.iso import ISO9283Request, iso9283

    check_paths(inputs=[robot, data_path], outputs=[json_path])
    session = iso9283(ISO9283Request(robot=robot, data_path=data_path, json_path=json_path))
    res = session.iso
    out = console()
    out.print(iso9283_table(res, title=f"ISO 9283 — {res.cycles} cycles, robot {session.model.name}"))
    if session.few_cycles:
        console(stderr=True).print(f"warning: {res.cycles} cycles; the standard asks for {STANDARD_CYCLES}")
    if json_path:
        out.print(f"wrote {json_path}")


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
    from aimmcal.io.paths import check_paths, into
    from aimmcal.report.tables import console
    from aimmcal.session.iso import UncertaintyMapRequest, uncertainty_map

    check_paths(inputs=[robot, data_path, task_path], folders=[out_dir], outputs=[json_path, *into(out_dir, "uncertainty_map.png")])
    request = UncertaintyMapRequest(
        robot=robot,
        data_path=data_path,
        task_path=task_path,
        grid=grid_text,
        draws=draws,
        repeatability_urad=repeatability_urad,
        seed=seed,
        out_dir=out_dir,
        json_path=json_path,
    )
    session = uncertainty_map(request, busy=console(stderr=True).status)
    out = console()
    d = session.document["uncertainty_map"]
    out.print(
        f"uncertainty map: {d['points']} of {d['grid_points']} grid points reached; predicted mean "
        f"{d['predicted_mean_mm']:.4f} mm, max {d['predicted_max_mm']:.4f} mm (parameters alone "
        f"{d['parameter_only_mean_mm']:.4f} mm); Monte Carlo mean {d['monte_carlo_mean_mm']:.4f} mm over "
        f"{d['monte_carlo_draws']} refits (ratio {d['monte_carlo_over_predicted']:.3f}), {session.umap.seconds:.1f} s"
    )
    if session.figure is not None:
        out.print(f"wrote {session.figure}")
    if json_path:
        out.print(f"wrote {json_path}")
