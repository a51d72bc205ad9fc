"""``aimmcal study``: many simulated calibrations on a local or existing Dask cluster (docs/study.md)."""

from __future__ import annotations

import contextlib

import click

from aimmcal.cli._app import cli
from aimmcal.cli._bounds import bounded


class _LineProgress:
    """Progress for a file or pipe: one flushed line at every tenth of the runs."""

    def __init__(self, stream, total: int) -> None:
        self._stream, self._total, self._shown = stream, total, -1

    def __call__(self, done: int, total: int) -> None:
        step = (10 * done) // max(total, 1)
        if step != self._shown:
            self._shown = step
            self._stream.write(f"study: {done}/{total} runs\n")
            self._stream.flush()


def _table(summary: list[dict], title: str):
    from rich.table import Table

    def f(v, d=4):
        return "—" if v is None else f"{v:.{d}f}"

    if summary and "workshop" in summary[0]:
        return _online_table(summary, title)
    t = Table(title=title, header_style="bold")
    for c in (
        "noise σ / mm",
        "poses",
        "design",
        "robot",
        "runs",
        "after mean / mm",
        "± std",
        "min … max / mm",
        "predicted / mm",
        "before / mm",
        "variance factor",
    ):
        t.add_column(c, justify="left" if c in ("design", "robot") else "right")
    for row in summary:
        a = row["after_mean_mm"]
        runs = f"{row['succeeded']}" if row["succeeded"] == row["runs"] else f"{row['succeeded']} of {row['runs']}"
        std = f(a["std"]) if row["succeeded"] >= 2 else "—"  # one run has no spread
        t.add_row(
            f"{row['noise_mm']:g}",
            str(row["poses"]),
            row["design"],
            row["robot"],
            runs,
            f(a["mean"]),
            std,
            f"{f(a['min'])} … {f(a['max'])}",
            f(row["predicted_mean_mm"]),
            f(row["before_mean_mm"], 3),
            f(row["variance_factor"], 3),
        )
    return t


def _online_table(summary: list[dict], title: str):
    """Per cell: runs, after-calibration error mean ± std (min … max in the JSON), predicted, second
    workstation, measurements, simulated minutes, variance factor; mm, 3 decimals (µm)."""
    from rich.table import Table

    def f(v, d=3):
        return "—" if v is None else f"{v:.{d}f}"

    rows = []
    for row in summary:
        a = row["after_mean_mm"]
        runs = f"{row['succeeded']}" if row["succeeded"] == row["runs"] else f"{row['succeeded']} of {row['runs']}"
        if row["plausible"] != row["succeeded"]:
            runs += f" ({row['succeeded'] - row['plausible']} implausible)"
        setting = f"{row['errors']}, {row['plan']}" + ("" if row["budget"] is None else f" {row['budget']}")
        spread = f"{f(a['mean'])} ± {f(a['std'])}" if row["succeeded"] >= 2 else f(a["mean"])  # one run has no spread
        rows.append(
            (
                row["workshop"],
                setting,
                runs,
                spread,
                f(row["predicted_after_mean_mm"]),
                f(row["second_station_mean_mm"]),
                f(row["measurements"], 0),
                f(row["run_minutes"], 0),
                f(row["variance_factor"], 2),
            )
        )
    t = Table(title=title + " (mm)", header_style="bold")
    for k, c in enumerate(
        ("workshop", "errors, plan", "runs", "after ± std", "predicted", "2nd WS", "meas.", "minutes", "var. factor")
    ):
        width = max(len(r[k]) for r in rows)  # headers wrap, values do not (the workshop folds beyond 20 characters)
        t.add_column(c, justify="left" if k < 2 else "right", overflow="fold", min_width=min(width, 20) if k == 0 else width)
    for r in rows:
        t.add_row(*r)
    return t


@cli.command("study")
@click.argument("study_file", required=False, type=click.Path(dir_okay=False))
@click.option(
    "--preset",
    "preset_name",
    default=None,
    metavar="NAME",
    help="A built-in study instead of a file: paper-noise (the paper experiment over noise levels and "
    "seeds), fleet-poses (as-built fleet over pose counts) or layouts (aimmcal run in two workshop "
    "layouts; its workshop files are written into --out).",
)
@click.option(
    "--runs",
    type=bounded("study --runs"),
    default=None,
    help="Run only the first N runs (replicates added or cut as needed; every grid cell covered as evenly as N allows).",
)
@click.option(
    "--workers",
    type=bounded("study --workers"),
    default=None,
    help="1: in this process (no Dask); N: a local Dask cluster of N processes, one BLAS thread each [default: the usable CPUs].",
)
@click.option(
    "--scheduler",
    default=None,
    metavar="ADDRESS",
    help="Run on an existing Dask distributed cluster, e.g. tcp://127.0.0.1:8786 (its workers must import aimmcal).",
)
@click.option(
    "--start-method",
    type=click.Choice(["fork", "spawn"]),
    default=None,
    help="How the local cluster starts its worker processes [default: fork on Linux, else spawn].",
)
@click.option("--seed", type=bounded("--seed"), default=None, help="Study seed (overrides the file's seed).")
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the results JSON here.")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False),
    help="Folder for results.json, runs.csv (the results table), study.yaml and the summary plots.",
)
@click.option(
    "--db",
    "db_path",
    type=click.Path(dir_okay=False),
    help="Run database (SQLite); default under the user's data directory (AIMMCAL_DB overrides).",
)
@click.option("--no-db", is_flag=True, help="Do not record the study.")
def study_command(
    study_file, preset_name, runs, workers, scheduler, start_method, seed, json_path, out_dir, db_path, no_db
) -> None:
    """Many simulated calibrations (noise × poses × design × robot × seeds, or aimmcal run over workshop
    layouts × errors × plan × seeds) from STUDY_FILE or --preset."""
    from aimmcal.io.paths import check_paths, into
    from aimmcal.report.tables import console
    from aimmcal.session import StudyRequest, study
    from aimmcal.session.study import STUDY_FILES

    check_paths(
        inputs=[study_file],
        folders=[out_dir],
        db=db_path,
        no_db=no_db,
        outputs=[json_path, *into(out_dir, *STUDY_FILES)],
    )
    request = StudyRequest(
        study_file=study_file,
        preset=preset_name,
        runs=runs,
        workers=workers,
        scheduler=scheduler,
        start_method=start_method,
        seed=seed,
        json_path=json_path,
        out_dir=out_dir,
        db_path=db_path,
        store=not no_db,
    )
    err = console(stderr=True)
    session = study(
        request, progress=lambda total: _progress(err, total), on_start=lambda line: err.print(line, markup=False, highlight=False)
    )
    _print_study(session, out_dir, json_path)


@contextlib.contextmanager
def _progress(err, total: int):
    """The engine's ``advance(done, total)``: a rich bar on a terminal, a line every tenth of the runs elsewhere."""
    if not err.is_terminal:
        yield _LineProgress(err.file, total)
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    # no refresh thread (auto_refresh=False): the local cluster may fork its workers from this process
    columns = (TextColumn("{task.description}", markup=False), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=err, auto_refresh=False) as bar:
        task = bar.add_task("runs", total=total)

        def advance(done: int, total: int) -> None:
            bar.update(task, completed=done)
            bar.refresh()

        yield advance


def _print_study(session, out_dir, json_path) -> None:
    """The summary table, the run count and the engine's times, the files written, the store's run id."""
    from aimmcal.report.tables import console

    doc, outcome, spec = session.document, session.outcome, session.spec
    out = console()
    what = (
        "held-out task poses after the on-line calibration"
        if session.online
        else f"validation error after calibration ({spec.methods[0]} method)"
    )
    out.print(_table(doc["summary"], f"Study {spec.name}: {what}"))
    failed = f", {len(doc['failed'])} failed (indices {doc['failed'][:10]})" if doc["failed"] else ""
    workers_text = f"{outcome.workers} worker{'s' if outcome.workers != 1 else ''}"
    out.print(
        f"{doc['n_runs']} runs{failed}; engine {outcome.engine}, {workers_text}; "
        f"{outcome.wall_seconds:.1f} s wall ({outcome.startup_seconds:.1f} s start-up, "
        f"{outcome.compute_seconds:.1f} s computing)",
        markup=False,
        highlight=False,
    )
    for where in ([out_dir] if out_dir else []) + ([json_path] if json_path else []):
        out.print(f"wrote {where}", markup=False, highlight=False)
    if session.run_id is not None:
        out.print(f"recorded as run {session.run_id} in {session.store_path}", markup=False, highlight=False)
