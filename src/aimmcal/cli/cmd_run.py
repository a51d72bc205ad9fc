"""``aimmcal run``: the on-line calibration in the (simulated) workshop; ``aimmcal workshop``."""

from __future__ import annotations

from pathlib import Path

import click

from aimmcal.cli._app import cli
from aimmcal.cli._bounds import bounded
from aimmcal.cli._progress import stage_bar, stage_progress


@cli.command("run")
@click.argument("workshop", required=False, type=click.Path(dir_okay=False))
@click.option(
    "--out",
    "out_dir",
    default="aimmcal-run",
    show_default=True,
    type=click.Path(file_okay=False),
    help="Folder for the report, plots, robot files, CSVs and results.json (replaced whole at the end; "
    "only an earlier aimmcal output or an empty folder is replaced, see --force).",
)
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Also write the results JSON here.")
@click.option(
    "--seed",
    default=None,
    type=bounded("--seed"),
    help="Seed of the simulated workshop and of the planning [default: 0; with --cell: the planning's "
    "only, default the simulated cell's seed, else 0].",
)
@click.option(
    "--db",
    "db_path",
    type=click.Path(dir_okay=False),
    help="Run database (SQLite); default under the user's data directory (AIMMCAL_DB overrides).",
)
@click.option("--no-db", is_flag=True, help="Do not record the run.")
@click.option("--record", is_flag=True, help="Also write what the devices reported into OUT/devices/ (see aimmcal process).")
@click.option(
    "--errors",
    "errors",
    default=None,
    metavar="ideal|paper-spec|paper-max|FILE",
    help="Error budget of the simulated workshop (default: the workshop file's errors: section, else paper-spec).",
)
@click.option(
    "--weighting",
    type=click.Choice(["full", "station", "diagonal"]),
    default="full",
    show_default=True,
    help="Measurement covariance: station + sensor + arm repeatability, without the arm term, or diagonal.",
)
@click.option("--no-vce", is_flag=True, help="Do not re-weight by variance-component estimation when the χ² test fails.")
@click.option(
    "--plan",
    type=click.Choice(["all", "designed"]),
    default=None,
    help="Measure every planned configuration, or the I-optimal order cut by --budget / --target-mm "
    "(default: the workshop file's procedure.plan, else all).",
)
@click.option("--budget", type=bounded("run --budget"), default=None, help="Designed plan: at most this many configurations.")
@click.option(
    "--visits",
    type=click.IntRange(min=1, max=100),
    default=None,
    help="Visits of every measured configuration (default: the workshop's procedure.visits, else 3).",
)
@click.option(
    "--target-mm",
    type=bounded("run --target-mm"),
    default=None,
    help="Designed plan: stop when the predicted RMS task error reaches this (mm).",
)
@click.option(
    "--uncertainty-map",
    "umap_draws",
    type=bounded("run --uncertainty-map"),
    default=None,
    metavar="DRAWS",
    help="Also map the predicted TCP error over the task workspace, checked by DRAWS Monte Carlo refits "
    "(50 is the documented check; each refit costs a fit).",
)
@click.option(
    "--orientation", is_flag=True, help="Also fit the TCP orientation the stations measure (the TCP frame as three points; slower)."
)
@click.option(
    "--transmission",
    is_flag=True,
    help="Also try per-joint transmission harmonics (orders 1, 2) in the model selection; off by default, "
    "measured not to help enough (docs/identification.md).",
)
@click.option(
    "--allow-large-changes", is_flag=True, help="Accept a fit the plausibility gate finds implausible (docs/identification.md)."
)
@click.option("--force", is_flag=True, help="Replace OUT even if it holds files that aimmcal did not write.")
@click.option(
    "--cell",
    "cell_url",
    metavar="opc.tcp://HOST:PORT",
    help="Run against an OPC UA cell (aimmcal cell serve, docs/cell.md) instead of the in-process twin.",
)
def run_command(
    workshop,
    out_dir,
    json_path,
    seed,
    db_path,
    no_db,
    record,
    errors,
    weighting,
    no_vce,
    plan,
    budget,
    visits,
    target_mm,
    umap_draws,
    orientation,
    transmission,
    allow_large_changes,
    force,
    cell_url,
) -> None:
    """On-line calibration of the AIMM in a workshop (built-in paper workshop if WORKSHOP is omitted)."""
    from aimmcal.io.paths import check_paths
    from aimmcal.report.tables import console
    from aimmcal.session import RunRequest, run
    from aimmcal.session.run import errors_file

    check_paths(
        inputs=[workshop, errors_file(errors)],
        replaced_folders=[out_dir],
        outputs=[json_path],
        db=db_path,
        no_db=no_db,
        force=force,
    )
    request = RunRequest(
        workshop=workshop,
        out_dir=out_dir,
        json_path=json_path,
        seed=seed,
        db_path=db_path,
        store=not no_db,
        record=record,
        errors=errors,
        weighting=weighting,
        vce=not no_vce,
        plan=plan,
        budget=budget,
        visits=visits,
        target_mm=target_mm,
        uncertainty_draws=umap_draws,
        orientation=orientation,
        transmission=transmission,
        allow_large_changes=allow_large_changes,
        force=force,
        cell=cell_url,
    )
    with stage_bar(console(stderr=True)) as bar:
        session = run(request, progress=stage_progress(bar), warn=_warn)
    (_print_measured_run if session.measured else _print_run)(session)


def _warn(note: str) -> None:
    click.echo(f"warning: {note}", err=True)


def _recorded_in(session) -> str:
    return f"  (run {session.run_id} recorded in {session.store_path})" if session.run_id is not None else ""


def _print_run(session) -> None:
    """The held-out task poses' errors, identifiability, variance test and predicted error budget."""
    from aimmcal.report.tables import console, error_table

    doc, o = session.document, console()
    stats = {
        "before (nominal, IR base)": doc["before"],
        "after (calibrated on site)": doc["after"],
        "compensated task poses": doc["compensated"],
    }
    if "joint_space" in doc:  # the task poses lie in the task volume; the whole joint space for comparison
        stats[f"after, whole joint space ({doc['joint_space']['poses']} poses)"] = doc["joint_space"]["after"]
    if "second_station" in doc:
        stats[f"second workstation ({doc['second_station']['measurements']} meas.)"] = doc["second_station"]
    o.print(error_table(stats, title=f"Held-out task poses, workshop {session.run.workshop.name}"))
    idf = doc["identifiability"]
    o.print(
        f"identifiable: {idf['rank']} of {idf['n_parameters']} parameters (structural {idf['structural_rank']}); "
        f"{doc['measurements']['measured']} guided measurements; reduction {100 * doc['reduction']:.1f} %"
    )
    o.print(_variance_line(doc))
    for line in _failing_groups(doc):
        o.print(line)
    bud = doc.get("predicted_error_budget_rms_mm") or {}
    if bud:
        parts = ", ".join(f"{k} {bud[k]:.3f}" for k in bud if k not in ("parameters", "total"))
        o.print(
            f"predicted task-pose error (RMS, mm): {bud['total']:.3f} = {parts} in quadrature "
            f"(through the parameters {bud['parameters']:.3f})"
        )
    o.print(f"report: {session.out_dir / 'report.html'}" + _recorded_in(session))


def _variance_line(doc: dict) -> str:
    vt = doc["variance_test"]
    rescaled = doc["variance_components"]
    return (
        f"variance factor {doc['variance_factor']:.2f} (χ² p = {doc['chi2_p_value']:.3g}, {vt['verdict']}); "
        f"initially {vt['initial_variance_factor']:.2f}"
        + ("; components re-scaled: " + ", ".join(f"{k} ×{v:.2f}" for k, v in rescaled.items()) if rescaled else "")
    )


def _failing_groups(doc: dict) -> list[str]:
    """One line per residual group that fails (Holm-corrected), when the χ² test fails after re-weighting."""
    vt = doc["variance_test"]
    if vt["passed"] or not vt["reweighted"] or not vt.get("groups"):
        return []
    bad = sorted((g for g in vt["groups"] if not g["success"]), key=lambda g: g["p_value"])
    untested = [n.split(":")[0] for n in vt.get("groups_not_tested") or []]
    tail = [f"  not tested (a single group each): {', '.join(untested)}"] if untested else []
    if not bad:
        return [f"  no residual group fails on its own ({len(vt['groups'])} groups, {vt['group_correction']}-corrected)", *tail]
    return [_group_line(g, vt["group_correction"]) for g in bad] + tail


def _group_line(g: dict, correction: str) -> str:
    """One failing group: its variance factor, or (an offset test) the common offset it found."""
    if g.get("offset_mm"):
        d = ", ".join(f"{v:+.3f}" for v in g["offset_mm"])
        what = f"common offset ({d}) mm, χ²({g['redundancy']:.0f}) = {g['variance_factor'] * g['redundancy']:.1f}"
        tail = f"({g['n_rows']} rows, p = {g['p_value']:.2g}, {correction} {g['p_adjusted']:.2g})"
        return f"  fails: {g['grouping']} {g['group']}: {what} {tail}"
    return (
        f"  fails: {g['grouping']} {g['group']}: variance factor {g['variance_factor']:.2f} "
        f"({g['n_rows']} rows, redundancy {g['redundancy']:.1f}, p = {g['p_value']:.2g}, {correction} {g['p_adjusted']:.2g})"
    )


def _print_measured_run(session) -> None:
    """A real cell's run: the held-out measured errors (they include the measurement error)."""
    from aimmcal.report.tables import console, error_table

    doc, o = session.document, console()
    o.print(
        error_table(
            {"held out, before (nominal, IR base)": doc["before"], "held out, after": doc["after"]},
            title=f"Measured TCP errors on held-out configurations, workshop {session.run.workshop.name} "
            "(include the measurement error)",
        )
    )
    o.print(
        f"rank {doc['identifiability']['rank']} of {doc['identifiability']['n_parameters']}; "
        f"{doc['measurements']['calibration']} measurements calibrated, {doc['measurements']['held_out']} held out; "
        f"report: {session.out_dir / 'report.html'}" + _recorded_in(session)
    )


@cli.command("workshop")
@click.option(
    "--write",
    "write_path",
    required=True,
    type=click.Path(dir_okay=False),
    help="Write the built-in workshop file here (edit it, then aimmcal run FILE).",
)
def workshop_command(write_path) -> None:
    """Write the built-in workshop (the paper's set-up) as a YAML file."""
    from aimmcal.io.paths import check_paths
    from aimmcal.workflow.workshop import save_default_workshop

    check_paths(outputs=[write_path])
    save_default_workshop(write_path)
    click.echo(f"wrote {write_path}")


@cli.command("process")
@click.argument("devices", type=click.Path(file_okay=False, exists=True))
@click.argument("workshop", required=False, type=click.Path(dir_okay=False))
@click.option("--out", "out_dir", type=click.Path(file_okay=False), help="Folder for calibrated_robot.yaml/.urdf.")
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the results as JSON.")
@click.option(
    "--validation-fraction",
    default=0.2,
    show_default=True,
    type=bounded("process --validation-fraction"),
    help="Share of the first workstation's measurements held out for validation (0: none).",
)
@click.option("--seed", default=0, show_default=True, type=bounded("--seed"), help="Seed of the hold-out.")
@click.option(
    "--allow-large-changes", is_flag=True, help="Accept a fit the plausibility gate finds implausible (docs/identification.md)."
)
def process_command(devices, workshop, out_dir, json_path, validation_fraction, seed, allow_large_changes) -> None:
    """The on-line calibration from recorded device files (a real cell's, or aimmcal run --record)."""
    from aimmcal.io.paths import check_paths, into
    from aimmcal.report.tables import console
    from aimmcal.session import ProcessRequest, process
    from aimmcal.session.recorded import PROCESS_FILES

    check_paths(
        inputs=[workshop],
        input_folders=[devices],
        folders=[out_dir],
        outputs=[json_path, *into(out_dir, *PROCESS_FILES)],
    )
    request = ProcessRequest(
        devices=devices,
        workshop=workshop,
        out_dir=out_dir,
        json_path=json_path,
        validation_fraction=validation_fraction,
        seed=seed,
        allow_large_changes=allow_large_changes,
    )
    notes: list[str] = []
    with console(stderr=True).status(f"processing the device files in {devices} …"):
        session = process(request, warn=notes.append)
    for note in notes:
        _warn(note)
    _print_process(session, devices, out_dir, json_path)


def _print_process(session, devices, out_dir, json_path) -> None:
    """The measured errors (calibration residual, held-out before/after), rank, σ̂, the files written."""
    from aimmcal.report.tables import console, error_table

    doc, rec, o = session.document, session.recorded, console()
    r = rec.result
    stats = {"calibration residual": doc["residual"]}
    if rec.validation_after is not None:
        stats["held-out, before (nominal, IR base)"] = doc["validation_before"]
        stats["held-out, after"] = doc["validation_after"]
    o.print(error_table(stats, title=f"Measured TCP errors from {devices} (include the measurement error)"))
    o.print(
        f"rank {r.rank} of {r.nominal.n_parameters}, σ̂ = {r.sigma_hat:.4f} mm, "
        f"{len(rec.not_measurable)} reading sets not measurable"
    )
    vt = doc["variance_test"]
    o.print(f"variance factor {r.variance_factor:.2f} ({vt['verdict']})")
    for line in _failing_groups(doc):
        o.print(line)
    for note in (n for n in rec.not_measurable if "gross reading error" in n):  # a device error is never silent
        console(stderr=True).print(f"warning: {note}")
    if out_dir:
        d = Path(out_dir)
        o.print(f"wrote {d / 'calibrated_robot.yaml'}, {d / 'calibrated_robot.urdf'} and {d / 'calibrated_base.yaml'}")
    if json_path:
        o.print(f"wrote {json_path}")
