"""``aimmcal monitor``: a shift after the calibration — checks, drift test, recursive update."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import click

from aimmcal.cli._app import cli
from aimmcal.cli._bounds import bounded
from aimmcal.errors import AimmcalError
from aimmcal.io.text import MAX_YAML_BYTES


@cli.command("monitor")
@click.argument("workshop", required=False, type=click.Path(dir_okay=False))
@click.option(
    "--hours",
    default=8.0,
    show_default=True,
    type=bounded("monitor --hours"),
    help="Length of the simulated shift after the calibration (h).",
)
@click.option("--checks-per-hour", default=4, show_default=True, type=bounded("monitor --checks-per-hour"), help="Checks per hour.")
@click.option(
    "--per-check",
    default=5,
    show_default=True,
    type=bounded("monitor --per-check"),
    help="Station configurations measured per check.",
)
@click.option(
    "--drift",
    type=click.Choice(["none", "thermal"]),
    default="none",
    show_default=True,
    help="none: the twin's own warm-up and a steady hall; thermal: plus a hall temperature change.",
)
@click.option(
    "--onset-h",
    type=bounded("monitor --onset-h"),
    default=None,
    help="Onset of the thermal drift (h after the calibration; default drawn from the seed in [H/8, 3H/4]).",
)
@click.option(
    "--drift-k",
    "drift_K",
    type=bounded("monitor --drift-k"),
    default=None,
    help="Hall temperature change of --drift thermal (K; default 8.7).",
)
@click.option("--seed", default=0, show_default=True, type=bounded("--seed"), help="Seed of the simulated workshop and shift.")
@click.option(
    "--checks",
    "checks_path",
    type=click.Path(dir_okay=False),
    help="Recorded check file (docs/formats.md): monitor it instead of simulating; needs --robot.",
)
@click.option("--robot", help="Calibrated robot file (or preset) the recorded checks are tested against.")
@click.option(
    "--repeatability-urad",
    default=10.0,
    show_default=True,
    type=bounded("monitor --repeatability-urad"),
    help="Recorded checks: the arm's per-visit joint repeatability σ (µrad).",
)
@click.option(
    "--prior-mm",
    default=0.05,
    show_default=True,
    type=bounded("monitor --prior-mm"),
    help="Recorded checks: σ of the robot file's lengths (mm).",
)
@click.option(
    "--prior-urad",
    default=20.0,
    show_default=True,
    type=bounded("monitor --prior-urad"),
    help="Recorded checks: σ of the robot file's angles (µrad).",
)
@click.option(
    "--plan",
    type=click.Choice(["all", "designed"]),
    default="all",
    show_default=True,
    help="Simulated shift: the calibration's plan (designed: the I-optimal order cut by --budget; faster).",
)
@click.option(
    "--budget",
    type=bounded("monitor --budget"),
    default=None,
    help="Simulated shift, --plan designed: at most this many calibration configurations.",
)
@click.option(
    "--record-checks",
    "record_path",
    type=click.Path(dir_okay=False),
    help="Simulated shift: also write its checks as a check file.",
)
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the results JSON here.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), help="Folder for the plots and results.json.")
@click.option("--db", "db_path", type=click.Path(dir_okay=False), help="Run database (SQLite); default as for aimmcal run.")
@click.option("--no-db", is_flag=True, help="Do not record the run.")
@click.option("--force", is_flag=True, help="Replace OUT even if it holds files that aimmcal did not write.")
def monitor_command(
    workshop,
    hours,
    checks_per_hour,
    per_check,
    drift,
    onset_h,
    drift_K,
    seed,
    checks_path,
    robot,
    repeatability_urad,
    prior_mm,
    prior_urad,
    plan,
    budget,
    record_path,
    json_path,
    out_dir,
    db_path,
    no_db,
    force,
) -> None:
    """Monitor a shift after the on-line calibration: checks at base stations, a drift test
    (χ² + CUSUM), the recursive update (docs/monitor.md). Simulated in the twin, or from --checks."""
    from aimmcal.io.atomic import atomic_write_text, with_path
    from aimmcal.io.outdir import check_output_file, check_output_folder, publish, stage_folder
    from aimmcal.io.store import RunStore
    from aimmcal.workflow.monitor import MonitorOptions

    if checks_path and not robot:
        raise AimmcalError("--checks needs --robot (the calibrated robot file the checks are tested against)")
    if robot and not checks_path:
        raise AimmcalError("--robot goes with --checks (a simulated shift calibrates its own robot)")
    if checks_path and (
        drift != "none" or onset_h is not None or drift_K is not None or record_path or plan != "all" or budget is not None
    ):
        raise AimmcalError(
            "--drift, --onset-h, --drift-k, --plan, --budget and --record-checks are for a simulated shift, not with --checks"
        )
    if budget is not None and plan != "designed":
        raise AimmcalError("--budget needs --plan designed")
    if onset_h is not None and onset_h >= hours:  # before the calibration of the shift, not after it
        raise AimmcalError(f"--onset-h: must be in [0, {hours:g}) hours of the shift (--hours), got {onset_h:g}")
    from aimmcal.io.paths import check_paths

    check_paths(
        inputs=[workshop, checks_path, robot],
        replaced_folders=[out_dir],
        outputs=[json_path, record_path],
        db=db_path,
        no_db=no_db,
        force=force,
    )
    if out_dir:
        check_output_folder(out_dir, replace=True, force=force)
    for f in (json_path, record_path):
        if f:
            check_output_file(f)
    options = MonitorOptions(per_check=per_check)
    raw = ""
    if workshop and Path(workshop).is_file() and Path(workshop).stat().st_size <= MAX_YAML_BYTES:
        raw = Path(workshop).read_text(encoding="utf-8", errors="replace")
    store = None if no_db else RunStore(db_path)
    try:
        if checks_path:
            doc, plots, measurements, final = _recorded(checks_path, robot, repeatability_urad, prior_mm, prior_urad, options)
        else:
            doc, plots, measurements, shift = _simulated(
                workshop, hours, checks_per_hour, drift, onset_h, drift_K, seed, options, plan, budget
            )
            final = shift.monitor.state.model
            if record_path:
                from aimmcal.io.checks import write_checks

                write_checks(record_path, shift.check_rows, shift.run.result.model)
        files = {}
        if out_dir:
            import matplotlib

            matplotlib.use("Agg")
            out = Path(out_dir)
            staging = stage_folder(out)
            try:
                from aimmcal.io.robot_file import save_robot

                save_robot(
                    final,
                    staging / "monitored_robot.yaml",
                    description="the model at the end of the monitoring (aimmcal monitor, docs/monitor.md)",
                )
                files["monitored_robot.yaml"] = str(out.resolve() / "monitored_robot.yaml")
                for name, draw in plots.items():
                    draw(staging / name)
                    files[name] = str(out.resolve() / name)
                atomic_write_text(staging / "results.json", json.dumps(doc, indent=2) + "\n")
                files["results.json"] = str(out.resolve() / "results.json")
                publish(staging, out, force=force)
            except BaseException as exc:
                shutil.rmtree(staging, ignore_errors=True)
                raise with_path(exc, out) from exc.__cause__  # a full disk names --out
        if json_path:
            atomic_write_text(json_path, json.dumps(doc, indent=2) + "\n")
        if store is not None:
            store.record_run(
                workshop_yaml=raw or f"(monitor {checks_path or workshop or 'built-in'})",
                seed=None if checks_path else seed,
                measurements=measurements,
                results=doc,
                outputs=files,
            )
    except BaseException as exc:
        if store is not None:
            cause = "interrupted by the user" if isinstance(exc, KeyboardInterrupt) else exc
            store.record_failure(raw or f"(monitor {checks_path or workshop or 'built-in'})", None if checks_path else seed, cause)
        raise
    finally:
        if store is not None:
            store.close()
    first = doc["first_alarm_h"]
    line = (
        f"{doc['checks']} checks, {len(doc['alarms_h'])} alarm(s)"
        + (f", first at {first:.2f} h" if first is not None else "")
        + f" (stated false-alarm rate {100 * doc['drift_test']['false_alarm_rate']:.2f} % of checks)"
    )
    click.echo(line)
    if doc.get("tracking"):
        tr, dr = doc["tracking"], doc["drift"]
        click.echo(
            f"drift {dr['kind']}"
            + (f" from {dr['onset_h']:.2f} h, {dr['magnitude_mm']:.3f} mm at the TCP" if dr["onset_h"] is not None else "")
            + f"; task-pose error with the update {tr['with_update_mean_mm']:.4f} mm, without "
            f"{tr['without_update_mean_mm']:.4f} mm; recursive vs batch "
            f"{doc['recursive_vs_batch_max_mm']:.2e} mm"
        )
    if out_dir:
        click.echo(f"plots and results in {out_dir}")


def _progress():
    from aimmcal.cli._progress import stage_bar
    from aimmcal.report.tables import console

    return stage_bar(console(stderr=True))


def _simulated(workshop, hours, checks_per_hour, drift, onset_h, drift_K, seed, options, plan="all", budget=None):
    from aimmcal.report.monitor import plot_checks, plot_tracking
    from aimmcal.simulation.shift import DRIFT_K, shift_document, simulate_shift
    from aimmcal.simulation.workshop import load_workshop_and_simulation
    from aimmcal.workflow.online import ProcedureOptions

    ws, sim = load_workshop_and_simulation(workshop)
    if sim is None:
        raise AimmcalError(f"{ws.source}: no 'simulation.truth': a simulated shift needs a truth (or give --checks)")
    from aimmcal.cli._progress import stage_progress

    with _progress() as bar:
        progress = stage_progress(bar)

        s = simulate_shift(
            ws,
            sim,
            seed,
            hours=hours,
            checks_per_hour=checks_per_hour,
            drift=drift,
            onset_h=onset_h,
            drift_K=DRIFT_K if drift_K is None else drift_K,
            options=options,
            procedure=ProcedureOptions(plan=plan, budget=budget),
            progress=progress,
        )
    doc = shift_document(s, seed=seed)
    mon = s.monitor
    plots = {
        "monitor_checks.png": lambda p: plot_checks(mon, p, onset_h=s.hall.onset_h),
        "monitor_tracking.png": lambda p: plot_tracking(
            mon.time_h, s.with_update_mm, s.without_update_mm, p, alarms_h=mon.alarms_h, onset_h=s.hall.onset_h
        ),
    }
    meas = {
        "time_h": mon.time_h,
        "thermal_score": mon.thermal_score,
        "with_update_mm": s.with_update_mm,
        "without_update_mm": s.without_update_mm,
    }
    return doc, plots, meas, s


def _recorded(checks_path, robot, repeatability_urad, prior_mm, prior_urad, options):
    from aimmcal.io.checks import read_checks
    from aimmcal.io.robot_file import load_robot
    from aimmcal.report.monitor import plot_checks
    from aimmcal.workflow.monitor import monitor_document, monitor_recorded

    model = load_robot(robot)
    checks = read_checks(checks_path, model)
    mon = monitor_recorded(
        model, checks, joint_sigma_rad=repeatability_urad * 1e-6, sigma_mm=prior_mm, sigma_rad=prior_urad * 1e-6, options=options
    )
    doc = monitor_document(
        mon,
        extra={
            "checks_file": str(checks_path),
            "robot": model.name,
            "prior": {"sigma_mm": prior_mm, "sigma_urad": prior_urad},
            "repeatability_urad": repeatability_urad,
        },
    )
    plots = {"monitor_checks.png": lambda p: plot_checks(mon, p)}
    return doc, plots, {"time_h": mon.time_h, "thermal_score": mon.thermal_score}, mon.state.model
