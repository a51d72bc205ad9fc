"""Run-store commands: ``history`` (list recorded runs) and ``show RUN`` (one run's tables or JSON)."""

from __future__ import annotations

import json
from collections.abc import Mapping

import click

from aimmcal.cli._app import cli
from aimmcal.cli._bounds import bounded

_DB_HELP = "Run database (SQLite); default $AIMMCAL_DB, else $XDG_DATA_HOME/aimmcal/runs.sqlite."


def _mm(v: float | None) -> str:
    return "—" if v is None else f"{v:.4f}"


def _one_line(text: str, width: int = 70) -> str:
    line = " ".join(text.split())
    return line if len(line) <= width else line[: width - 1] + "…"


@cli.command("history")
@click.option("--db", "db_path", type=click.Path(dir_okay=False), help=_DB_HELP)
@click.option("--limit", type=bounded("history --limit"), help="Show only the newest N runs.")
def history_command(db_path, limit) -> None:
    """List the recorded runs: id, time (UTC), status, seed, mean error before/after/compensated (mm)."""
    from rich.table import Table

    from aimmcal.io.paths import check_paths
    from aimmcal.io.store import RunStore
    from aimmcal.report.tables import console

    check_paths(db=db_path, no_db=False, db_write=False)
    with RunStore(db_path, create=False) as store:
        runs = store.list_runs(limit=limit)
        where = store.path
    out = console()
    if not runs:
        out.print(f"no runs recorded in {where}")
        return
    t = Table(title=f"Runs in {where}", header_style="bold")
    for c, just in (
        ("run", "right"),
        ("time (UTC)", "left"),
        ("status", "left"),
        ("seed", "right"),
        ("before / mm", "right"),
        ("after / mm", "right"),
        ("compensated / mm", "right"),
        ("message", "left"),
    ):
        t.add_column(c, justify=just)
    for r in runs:
        t.add_row(
            str(r.id),
            r.created_utc,
            r.status,
            "—" if r.seed is None else str(r.seed),
            _mm(r.before_mean_mm),
            _mm(r.after_mean_mm),
            _mm(r.compensated_mean_mm),
            _one_line(r.message),
        )
    out.print(t)


def _normalised_parameter_rows(results: Mapping) -> list[dict]:
    """Rows in the form :func:`aimmcal.report.tables.parameter_table` reads (``fixed`` = reason or None)."""
    reasons = (results.get("identifiability") or {}).get("fixed") or {}
    rows = []
    for p in results.get("parameters") or []:
        fixed = p.get("fixed")
        if fixed is True:
            fixed = reasons.get(p.get("name"), "fixed")
        elif fixed is False:
            fixed = None
        rows.append(
            {
                "name": p.get("name", ""),
                "unit": p.get("unit", ""),
                "nominal": p.get("nominal"),
                "estimate": p.get("estimate"),
                "std": p.get("std"),
                "truth": p.get("truth"),
                "fixed": fixed,
                "moved": bool(p.get("moved", False)),
            }
        )
    return rows


def _print_run(out, rec) -> None:
    """A stored run: its header, then each section its results hold (errors, second station,
    identifiability, parameters, stages) and its outputs."""
    seed = "—" if rec.seed is None else rec.seed
    out.print(f"run {rec.id}  {rec.created_utc}  status {rec.status}  seed {seed}  aimmcal {rec.aimmcal_version}")
    if rec.message:
        out.print(("cause: " if rec.status == "failed" else "message: ") + rec.message)
    res = rec.results
    if res is None:
        out.print("no results recorded")
        return
    _print_errors(out, res)
    _print_second_station(out, res.get("second_station"))
    _print_identifiability(out, res.get("identifiability"))
    rows = _normalised_parameter_rows(res)
    if rows:
        from aimmcal.report.tables import parameter_table

        out.print(parameter_table({"run": rows}, title=f"Parameters of run {rec.id}"))
    _print_stages(out, res.get("stages") or [])
    if rec.outputs:
        out.print("outputs:")
        for name, p in rec.outputs.items():
            out.print(f"  {name}: {p}")


def _print_errors(out, res: Mapping) -> None:
    """The TCP errors before, after and compensated, where the results hold them."""
    from aimmcal.report.tables import error_table

    stats = {}
    for key, label in (("before", "before (nominal)"), ("after", "after (identified)"), ("compensated", "compensated")):
        s = res.get(key)
        if isinstance(s, Mapping) and all(k in s for k in ("max_mm", "mean_mm", "std_mm")):
            stats[label] = s
    if stats:
        n = len((res.get("before") or {}).get("per_pose_mm") or [])
        out.print(error_table(stats, title=f"Position error of the TCP{f' on {n} poses' if n else ''}"))


def _print_second_station(out, second) -> None:
    if not isinstance(second, Mapping):
        return
    from rich.table import Table

    t = Table(title="Check at the second station", header_style="bold")
    for c in ("", "mean / mm", "max / mm", "measurements"):
        t.add_column(c, justify="right" if c else "left")
    m = second.get("measurements")
    count = len(m) if isinstance(m, list) else m
    t.add_row("second station", _mm(second.get("mean_mm")), _mm(second.get("max_mm")), "—" if count is None else str(count))
    out.print(t)


def _print_identifiability(out, ident) -> None:
    if not isinstance(ident, Mapping):
        return
    from rich.table import Table

    out.print(
        f"identifiability: rank {ident.get('rank', '—')} of {ident.get('n_parameters', '—')} parameters, "
        f"structural rank {ident.get('structural_rank', '—')}, {len(ident.get('fixed') or {})} fixed"
    )
    fixed = ident.get("fixed") or {}
    if fixed:
        t = Table(title="Fixed parameters", header_style="bold")
        t.add_column("parameter")
        t.add_column("why", overflow="fold")
        for name, why in fixed.items():
            t.add_row(str(name), str(why))
        out.print(t)


def _print_stages(out, stages: list) -> None:
    if not stages:
        return
    from rich.table import Table

    t = Table(title="Stages", header_style="bold")
    t.add_column("stage")
    t.add_column("seconds", justify="right")
    t.add_column("summary", overflow="fold")
    for s in stages:
        sec = s.get("seconds")
        t.add_row(str(s.get("name", "")), "—" if sec is None else f"{sec:.2f}", str(s.get("summary", "")))
    out.print(t)


@cli.command("show")
@click.argument("run_id", metavar="RUN", type=bounded("show RUN"))
@click.option("--db", "db_path", type=click.Path(dir_okay=False), help=_DB_HELP)
@click.option(
    "--json", "as_json", is_flag=True, help="Print the run as JSON (results, outputs, measurement shapes, workshop YAML)."
)
@click.option(
    "--html",
    "html_path",
    type=click.Path(dir_okay=False),
    help="Also write a self-contained HTML report, embedding the run's PNG outputs that still exist.",
)
def show_command(run_id, db_path, as_json, html_path) -> None:
    """Reprint one recorded run: errors, second station, identifiability, parameters, stages."""

    from aimmcal.io.paths import check_paths
    from aimmcal.io.store import RunStore
    from aimmcal.report.html import write_html_report
    from aimmcal.report.tables import console

    check_paths(outputs=[html_path], db=db_path, no_db=False, db_write=False)
    with RunStore(db_path, create=False) as store:
        rec = store.get_run(run_id)
    if as_json:
        click.echo(json.dumps(rec.to_dict(), indent=2, allow_nan=True))
    else:
        _print_run(console(), rec)
    if html_path:
        pngs = {name: p for name, p in rec.outputs.items() if p.lower().endswith(".png")}
        same = rec.unchanged_outputs()  # a later run into the same folder replaced them: not this run's
        images = {name: p for name, p in pngs.items() if name in same}
        res = rec.results or {}
        meta = {
            "run": rec.id,
            **({"robot": res["robot"]} if "robot" in res else {}),
            **({"workshop": res["workshop"]} if "workshop" in res else {}),
            "time (UTC)": rec.created_utc,
            "status": rec.status,
            "seed": "—" if rec.seed is None else rec.seed,
            "message": rec.message,
        }
        write_html_report(
            html_path,
            title=f"aimmcal run {rec.id}",
            results=rec.results or {},
            images=images,
            meta=meta,
            workshop_yaml=rec.workshop_yaml,
        )
        gone = sorted(set(pngs) - set(images))
        note = f" (plots no longer on disk or replaced by a later run: {', '.join(gone)})" if gone else ""
        click.echo(f"wrote {html_path}{note}", err=as_json)
