"""``aimmcal experiment guidance``: Monte Carlo of the multi-level vision guidance (IV.C)."""

from __future__ import annotations

import click

from aimmcal.cli._app import experiment
from aimmcal.cli._bounds import bounded


@experiment.command("guidance")
@click.option("--trials", default=1000, show_default=True, type=bounded("experiment guidance --trials"), help="Monte Carlo trials.")
@click.option("--seed", default=1, show_default=True, type=bounded("--seed"), help="Seed of the parking errors and the noise.")
@click.option(
    "--max-parking-error",
    "max_parking_mm",
    default=50.0,
    show_default=True,
    type=click.FloatRange(0.0, 500.0),
    help="Platform parking error bound in the floor plane (mm).",
)
@click.option(
    "--max-parking-yaw",
    "max_yaw_deg",
    default=0.5,
    show_default=True,
    type=click.FloatRange(0.0, 10.0),
    help="Platform parking yaw error bound (degrees).",
)
@click.option(
    "--render-trials",
    default=3,
    show_default=True,
    type=bounded("experiment guidance --render-trials"),
    help="First trials whose CCD images are rendered and detected (the rest: projected edges).",
)
@click.option(
    "--rough-base",
    type=click.Choice(["ir", "planned"]),
    default="ir",
    show_default=True,
    help="Controller's base: the IR estimate, or the planned parking pose (stress test of the CCD loop).",
)
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False),
    help="Folder for the example CCD image with the detected rings drawn (PNG).",
)
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the summary as JSON.")
def guidance_command(
    trials: int,
    seed: int,
    max_parking_mm: float,
    max_yaw_deg: float,
    render_trials: int,
    rough_base: str,
    out_dir: str | None,
    json_path: str | None,
) -> None:
    """Platform (IR array, cm) → marker (CCD, mm) → station (sensors, µm) over parking errors."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
    from rich.table import Table

    from aimmcal.io.paths import check_paths, into
    from aimmcal.session.experiments import GuidanceRequest, guidance

    check_paths(folders=[out_dir], outputs=[json_path, *into(out_dir, "guidance_ccd_example.png")])
    request = GuidanceRequest(
        trials=trials,
        seed=seed,
        max_parking_mm=max_parking_mm,
        max_yaw_deg=max_yaw_deg,
        render_trials=render_trials,
        rough_base=rough_base,
        out_dir=out_dir,
        json_path=json_path,
    )
    err = Console(stderr=True, markup=False)
    with Progress(
        TextColumn("guidance trials"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), console=err, transient=True
    ) as bar:
        task = bar.add_task("trials", total=trials)

        def progress(done: int, total: int) -> None:
            if done == 0 and not err.is_terminal:  # a bar shows nothing off a terminal: say what runs (it takes seconds)
                err.file.write(f"guidance: {trials} trials ({render_trials} rendered) …\n")
                err.file.flush()
            bar.update(task, completed=done)

        session = guidance(request, progress=progress)
    exp, s = session.experiment, session.document
    out = Console(markup=False)

    def mm(d: dict, fmt: str = ".3f") -> str:
        return "n/a" if d["mean"] is None else f"{d['mean']:{fmt}} / {d['max']:{fmt}}"

    t = Table(
        title=f"Vision guidance, {trials} trials, parking error ≤ {max_parking_mm:g} mm / "
        f"{max_yaw_deg:g}°, rough base: {rough_base}, seed {seed}"
    )
    t.add_column("level")
    t.add_column("mean / max", justify="right")
    t.add_row("IR array: platform position error (mm)", mm(s["platform_error_mm"], ".2f"))
    t.add_row("IR array: rough base position error (mm)", mm(s["base_error_mm"], ".2f"))
    t.add_row("IR array over the hall: platform error (mm)", mm(s["hall_coverage"]["platform_error_mm"], ".2f"))
    t.add_row("CCD: marker centre error in world (mm)", mm(s["marker_error_mm"]))
    t.add_row("CCD at 1 m, rendered: marker centre error (mm)", mm(s["marker_1m"]["error_mm"]))
    t.add_row("guidance: final target offset from goal (mm)", mm(s["final_offset_mm"]))
    t.add_row("station: target position error (µm)", mm(s["station_error_um"], ".2f"))
    it = s["iterations"]
    t.add_row("corrections (successful trials)", "n/a" if it["mean"] is None else f"{it['mean']:.2f} / {it['max']}")
    t.add_row("success rate", f"{100 * s['success_rate']:.1f} %")
    out.print(t)
    out.print(f"station model: {s['station_model']}; outcomes: {s['status_counts']}")
    for path in session.written:
        out.print(f"wrote {path}")
    if out_dir and exp.example_image is None:
        out.print("no rendered trial: use --render-trials >= 1 for the example image")
    if json_path:
        out.print(f"wrote {json_path}")
