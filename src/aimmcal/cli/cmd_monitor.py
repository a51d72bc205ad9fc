"""``aimmcal monitor``: a shift after the calibration — checks, drift test, recursive update."""

from __future__ import annotations

import contextlib

import click

from aimmcal.cli._app import cli
from aimmcal.cli._bounds import bounded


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
    type=click.Choice(["none", "thermal", "thermal-gradient"]),
    default="none",
    show_default=True,
    help="none: the twin's own warm-up and a steady hall; thermal: plus a hall temperature change the arm follows "
    "uniformly; thermal-gradient: the change with per-link lags, a vertical gradient, platform and stand growth.",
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
    help="Hall temperature change of --drift thermal / thermal-gradient (K; default 8.7).",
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
    "--remeasure-every",
    default=1,
    show_default=True,
    type=bounded("monitor --remeasure-every"),
    help="Simulated shift: the trackers re-measure the network (monuments, common points, the stations' nests) before "
    "every N-th check and the checks read against it; 0: the calibration's network all shift (docs/monitor.md).",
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
    checks_path,
    robot,
    record_path,
    json_path,
    out_dir,
    db_path,
    no_db,
    force,
    **options,
) -> None:
    """Monitor a shift after the on-line calibration: checks at base stations, a drift test
    (χ² + CUSUM), the recursive update (docs/monitor.md). Simulated in the twin, or from --checks."""
    from aimmcal.io.paths import check_paths
    from aimmcal.session.monitor import MonitorRequest, monitor_session

    files = {"workshop": workshop, "checks_path": checks_path, "robot": robot, "record_path": record_path}
    files.update(json_path=json_path, out_dir=out_dir, db_path=db_path, no_db=no_db, force=force)
    request = MonitorRequest(**files, **options)
    request.validate()
    check_paths(
        inputs=[workshop, checks_path, robot],
        replaced_folders=[out_dir],
        outputs=[json_path, record_path],
        db=db_path,
        no_db=no_db,
        force=force,
    )
    for line in monitor_session(request, progress=_progress).lines():
        click.echo(line)


@contextlib.contextmanager
def _progress():
    """The stage bar on stderr as a ``progress(text, fraction)`` callback."""
    from aimmcal.cli._progress import stage_bar, stage_progress
    from aimmcal.report.tables import console

    with stage_bar(console(stderr=True)) as bar:
        yield stage_progress(bar)
