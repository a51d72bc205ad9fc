"""``aimmcal run``: the on-line calibration in the (simulated) workshop; ``aimmcal workshop``."""

from __future__ import annotations

import contextlib
import shutil
from pathlib import Path

import click
import numpy as np

from aimmcal.cli._app import cli
from aimmcal.cli._bounds import bounded
from aimmcal.cli._progress import stage_bar, stage_progress
from aimmcal.errors import AimmcalError
from aimmcal.io.text import MAX_YAML_BYTES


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
    allow_large_changes,
    force,
    cell_url,
) -> None:
    """On-line calibration of the AIMM in a workshop (built-in paper workshop if WORKSHOP is omitted)."""

    from aimmcal.io.atomic import atomic_write_text, with_path
    from aimmcal.io.outdir import check_output_file, check_output_folder, publish, stage_folder
    from aimmcal.io.paths import check_paths
    from aimmcal.io.store import RunStore
    from aimmcal.report.tables import console, error_table
    from aimmcal.workflow import online
    from aimmcal.workflow.outputs import results_document, write_outputs, write_report

    errors_file = errors if errors not in (None, "ideal", "paper-spec", "paper-max") else None
    check_paths(
        inputs=[workshop, errors_file], replaced_folders=[out_dir], outputs=[json_path], db=db_path, no_db=no_db, force=force
    )
    seed_given = seed is not None
    seed = 0 if seed is None else seed
    real_cell = False
    check_output_folder(out_dir, replace=True, force=force)  # before any work: never lose a user's files
    if json_path:
        check_output_file(json_path)
    raw_text = ""
    if workshop and Path(workshop).is_file() and Path(workshop).stat().st_size <= MAX_YAML_BYTES:
        raw_text = Path(workshop).read_text(encoding="utf-8", errors="replace")
    store = None if no_db else RunStore(db_path)
    ws_text = raw_text
    from aimmcal.report.background import FigureWorkers

    # started once the IR cameras are calibrated (that stage keeps both CPUs busy): ready with
    # matplotlib when the figures are due
    figures = FigureWorkers(start=False)
    try:
        if cell_url:  # the cell has the devices and (a simulated one) the truth: nothing of aimmcal.simulation here
            from aimmcal.workflow.workshop import load_workshop

            if errors is not None:
                raise AimmcalError("--errors: the simulated cell's errors are the server's (aimmcal cell serve --errors)")
            ws, sim = load_workshop(workshop), None
        else:
            from aimmcal.simulation.scoring import score
            from aimmcal.simulation.twin import DigitalTwin
            from aimmcal.simulation.workshop import load_workshop_and_simulation

            ws, sim = load_workshop_and_simulation(workshop, errors=_errors_arg(errors))
        ws_text = ws.text
        if sim is None and not cell_url:
            raise AimmcalError(
                f"{ws.source}: no 'simulation.truth': real-device runs start from files "
                "(see docs/workshop.md), the simulated workshop needs a truth"
            )
        err = console(stderr=True)
        out = Path(out_dir)
        with stage_bar(err) as bar, contextlib.ExitStack() as stack:
            progress = stage_progress(bar)
            if cell_url:  # the devices and the truth are the cell's (docs/cell.md)
                from aimmcal.cell.client import cli_connection

                twin = stack.enter_context(cli_connection(cell_url, ws, progress))
                if not seed_given and twin.simulation_seed is not None:  # serve --seed K + run --cell = run --seed K
                    seed = twin.simulation_seed
                real_cell = not twin.simulated  # no Simulation object: held-out measured errors instead of true ones
            else:
                twin = DigitalTwin(ws, sim, seed)

            plan = plan or ws.plan
            budget = ws.plan_budget if budget is None else budget
            target_mm = ws.measurement_target_mm if target_mm is None else target_mm
            if plan == "all" and (budget is not None or target_mm is not None):
                raise AimmcalError("--budget and --target-mm need --plan designed")
            opts = online.ProcedureOptions(
                weighting=weighting,
                vce=not no_vce,
                orientation=orientation,
                plan=plan,
                budget=budget,
                measurement_target_mm=target_mm,
                visits=visits,
            )
            if real_cell:
                import dataclasses

                from aimmcal.cell.measured import VALIDATION_FRACTION

                opts = dataclasses.replace(opts, validation_fraction=VALIDATION_FRACTION)

            def on_stage(s) -> None:
                if s.name == "camera exterior calibration":
                    figures.start()

            run = online.run_procedure(
                ws, twin.devices(), np.random.default_rng([seed, 0]), options=opts, progress=progress, on_stage=on_stage
            )
            # the gate is the command's, not the procedure's (a library caller judges the fit itself)
            verdict = _plausibility_gate(
                run.result, run.data, run.validation, allow_large_changes=allow_large_changes, source=ws.source
            )
            if not real_cell:
                scoring = "scoring: the held-out task poses against the twin's truth"
                progress(scoring, 0.0)
                scores = twin.score(run) if cell_url else score(run, twin, np.random.default_rng([seed, 4]))
                progress(scoring, 1.0)
            umap = None
            if umap_draws is not None:
                from aimmcal.uncertainty_map import uncertainty_map

                mapping = f"uncertainty map: {umap_draws} Monte Carlo refits"
                progress(mapping, 0.0)
                arm_sigma = run.options.arm_repeatability_urad * 1e-6 * np.sqrt(run.variance.components.get("arm", 1.0))
                umap = uncertainty_map(
                    run.result, run.data, run.task_q, np.random.default_rng([seed, 6]), joint_sigma_rad=arm_sigma, draws=umap_draws
                )
                progress(mapping, 1.0)
            if real_cell:
                _real_cell_outputs(
                    run,
                    twin,
                    verdict,
                    seed=seed,
                    url=cell_url,
                    out=out,
                    force=force,
                    store=store,
                    ws_text=ws_text,
                    json_path=json_path,
                    progress=progress,
                    figures=figures,
                    uncertainty=umap,
                )
                return
            progress("outputs: report, figures, robot files, CSVs", 0.0)
            doc = results_document(run, scores, seed=seed)
            if umap is not None:
                doc["uncertainty_map"] = umap.to_dict()
            doc["plausibility"] = verdict.to_dict()
            measurements = {
                "q_rad": run.data.q,
                "p_world_mm": run.data.p_world,
                "sigma_mm": run.data.sigma_mm,
                "task_q_rad": run.task_q,
            }
            run_id = None
            staging = stage_folder(out)
            try:
                files, images = write_outputs(run, scores, doc, staging, uncertainty=umap, figures=figures)
                if record:
                    from aimmcal.workflow.recorded import write_device_files

                    files.update(write_device_files(twin, run.ir_cameras, staging / "devices"))
                outside = [v for v in files.values() if not Path(v).resolve().is_relative_to(staging.resolve())]
                if outside:
                    raise AimmcalError(f"{out}: refusing output paths outside the folder: {outside}")
                final = {k: str(out.resolve() / Path(v).relative_to(staging)) for k, v in files.items()}  # absolute: show --html

                def finish(new_id: int | None) -> None:
                    # inside the store's transaction: the report names the run, and a folder that cannot be
                    # published leaves no record (the failure is recorded instead)
                    if new_id is not None:
                        doc["run_id"] = new_id
                        write_report(run, doc, staging, images)
                    publish(staging, out, force=force)

                if store is None:
                    finish(None)
                else:
                    run_id = store.record_run(
                        workshop_yaml=ws_text,
                        seed=seed,
                        measurements=measurements,
                        results=doc,
                        outputs=final,
                        status="ok",
                        before_commit=finish,
                    )
            except BaseException as exc:
                figures.close(cancel=True)  # first: a worker still drawing would write into the removed folder
                shutil.rmtree(staging, ignore_errors=True)
                raise with_path(exc, out) from exc.__cause__  # a full disk names --out
            if json_path:
                import json

                atomic_write_text(json_path, json.dumps(doc, indent=2) + "\n")
            progress(f"outputs: written to {out}", 1.0)
    except BaseException as exc:  # any failure, bad input or bug or Ctrl-C, is recorded with its cause
        if store is not None:
            cause = "interrupted by the user" if isinstance(exc, KeyboardInterrupt) else exc
            store.record_failure(ws_text or raw_text or f"(unreadable workshop {workshop})", seed, cause)
        raise
    finally:
        figures.close(cancel=True)
        if store is not None:
            store.close()
    o = console()
    stats = {
        "before (nominal, IR base)": doc["before"],
        "after (calibrated on site)": doc["after"],
        "compensated task poses": doc["compensated"],
    }
    if "joint_space" in doc:  # the task poses lie in the task volume; the whole joint space for comparison
        stats[f"after, whole joint space ({doc['joint_space']['poses']} poses)"] = doc["joint_space"]["after"]
    if "second_station" in doc:
        stats[f"second workstation ({doc['second_station']['measurements']} meas.)"] = doc["second_station"]
    o.print(error_table(stats, title=f"Held-out task poses, workshop {ws.name}"))
    idf = doc["identifiability"]
    o.print(
        f"identifiable: {idf['rank']} of {idf['n_parameters']} parameters (structural {idf['structural_rank']}); "
        f"{doc['measurements']['measured']} guided measurements; reduction {100 * doc['reduction']:.1f} %"
    )
    vt = doc["variance_test"]
    o.print(
        f"variance factor {doc['variance_factor']:.2f} (χ² p = {doc['chi2_p_value']:.3g}, {vt['verdict']}); "
        f"initially {vt['initial_variance_factor']:.2f}"
        + (
            "; components re-scaled: " + ", ".join(f"{k} ×{v:.2f}" for k, v in doc["variance_components"].items())
            if doc["variance_components"]
            else ""
        )
    )
    bud = doc.get("predicted_error_budget_rms_mm") or {}
    if bud:
        parts = ", ".join(f"{k} {bud[k]:.3f}" for k in bud if k not in ("parameters", "total"))
        o.print(
            f"predicted task-pose error (RMS, mm): {bud['total']:.3f} = {parts} in quadrature "
            f"(through the parameters {bud['parameters']:.3f})"
        )
    o.print(f"report: {out / 'report.html'}" + (f"  (run {run_id} recorded in {store.path})" if run_id is not None else ""))


def _real_cell_outputs(
    run, conn, verdict, *, seed, url, out, force, store, ws_text, json_path, progress, figures, uncertainty
) -> None:
    """``aimmcal run --cell`` against a cell without a Simulation object (docs/cell.md): the robot files,
    results.json with the held-out measured errors, the figures that need no truth and report.html,
    and the device recording; recorded in the store."""
    import json

    from aimmcal.cell import measured
    from aimmcal.io.atomic import atomic_write_text
    from aimmcal.io.outdir import publish, stage_folder
    from aimmcal.report.tables import console, error_table
    from aimmcal.workflow.recorded import write_device_files

    progress("outputs: report, figures, robot files, results, device recording", 0.0)
    doc = measured.measured_results_document(run, seed=seed, cell=url, plausibility=verdict.to_dict())
    if uncertainty is not None:
        doc["uncertainty_map"] = uncertainty.to_dict()
    measurements = {"q_rad": run.data.q, "p_world_mm": run.data.p_world, "sigma_mm": run.data.sigma_mm, "task_q_rad": run.task_q}
    staging = stage_folder(out)
    run_id = None
    try:
        images = measured.submit_measured_figures(run, staging, figures, uncertainty)
        files = measured.write_measured_outputs(run, staging)
        files.update(write_device_files(conn, run.ir_cameras, staging / "devices"))
        files["results"] = str(staging / "results.json")
        atomic_write_text(staging / "results.json", json.dumps(doc, indent=2) + "\n")
        figures.wait()  # the report embeds them
        files.update({k: str(v) for k, v in images.items()})
        files["report (HTML)"] = str(measured.write_measured_report(run, doc, staging, images))
        final = {k: str(out.resolve() / Path(v).relative_to(staging)) for k, v in files.items()}

        def finish(new_id: int | None) -> None:
            if new_id is not None:
                doc["run_id"] = new_id
                atomic_write_text(staging / "results.json", json.dumps(doc, indent=2) + "\n")
                measured.write_measured_report(run, doc, staging, images)
            publish(staging, out, force=force)

        if store is None:
            finish(None)
        else:
            run_id = store.record_run(
                workshop_yaml=ws_text,
                seed=seed,
                measurements=measurements,
                results=doc,
                outputs=final,
                status="ok",
                before_commit=finish,
            )
    except BaseException:
        figures.close(cancel=True)  # first: a worker still drawing would write into the removed folder
        shutil.rmtree(staging, ignore_errors=True)
        raise
    if json_path:
        atomic_write_text(json_path, json.dumps(doc, indent=2) + "\n")
    progress(f"outputs: written to {out}", 1.0)
    o = console()
    o.print(
        error_table(
            {"held out, before (nominal, IR base)": doc["before"], "held out, after": doc["after"]},
            title=f"Measured TCP errors on held-out configurations, workshop {run.workshop.name} (include the measurement error)",
        )
    )
    o.print(
        f"rank {doc['identifiability']['rank']} of {doc['identifiability']['n_parameters']}; "
        f"{doc['measurements']['calibration']} measurements calibrated, {doc['measurements']['held_out']} held out; "
        f"report: {out / 'report.html'}" + (f"  (run {run_id} recorded in {store.path})" if run_id is not None else "")
    )


def _plausibility_gate(result, data, validation, *, allow_large_changes: bool, source: str):
    """The plausibility gate on a procedure's fit: raise (exit 2) unless plausible or allowed; warn on stderr."""
    from aimmcal.identification.plausibility import check_plausibility

    verdict = check_plausibility(result.nominal, result, data, validation=validation)
    verdict.require(allow_large_changes=allow_large_changes, source=source)
    for note in (*verdict.warnings, *(f"accepted (--allow-large-changes): {p.message}" for p in verdict.problems)):
        click.echo(f"warning: {note}", err=True)
    return verdict


def _errors_arg(errors: str | None):
    """``--errors``: a profile name or a YAML file holding an ``errors:`` mapping (or the mapping itself)."""
    from aimmcal.simulation.budget import PROFILES

    if errors is None or errors in PROFILES:
        return errors
    from aimmcal.io.yaml_io import load_yaml

    p = Path(errors)
    if not p.is_file():
        raise AimmcalError(f"--errors: {errors!r} is neither {', '.join(PROFILES)} nor a file")
    data = load_yaml(p)
    return data.get("errors", data) if isinstance(data, dict) else data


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
    import json

    from aimmcal.identification.parameter_table import parameter_rows
    from aimmcal.io.atomic import atomic_write_text
    from aimmcal.io.outdir import check_outputs, files_into
    from aimmcal.io.robot_file import save_robot
    from aimmcal.io.urdf import save_base_pose, save_urdf
    from aimmcal.report.tables import console, error_table
    from aimmcal.workflow.recorded import process_recorded
    from aimmcal.workflow.workshop import load_workshop

    if not 0 <= validation_fraction < 1:
        raise AimmcalError(f"--validation-fraction: must be in [0, 1), got {validation_fraction}")
    from aimmcal.io.paths import check_paths, into

    check_paths(
        inputs=[workshop],
        input_folders=[devices],
        folders=[out_dir],
        outputs=[json_path, *into(out_dir, "calibrated_robot.yaml", "calibrated_robot.urdf", "calibrated_base.yaml")],
    )
    check_outputs(out_dir, json_path)
    ws = load_workshop(workshop)
    with console(stderr=True).status(f"processing the device files in {devices} …"):
        rec = process_recorded(ws, devices, validation_fraction=validation_fraction, seed=seed)
    r = rec.result
    verdicts = [
        _plausibility_gate(r, rec.calibration, rec.validation, allow_large_changes=allow_large_changes, source=str(devices))
    ]
    if rec.second_result is not None:  # second workstation: base only
        verdicts.append(
            _plausibility_gate(rec.second_result, None, None, allow_large_changes=allow_large_changes, source=str(devices))
        )
    doc = {
        "devices": str(devices),
        "workshop": ws.name,
        "units": {"length": "mm", "angle": "deg"},
        "calibration_measurements": len(rec.calibration),
        "validation_measurements": 0 if rec.validation is None else len(rec.validation),
        "residual": rec.residual.to_dict(),
        "validation_before": None if rec.validation_before is None else rec.validation_before.to_dict(),
        "validation_after": None if rec.validation_after is None else rec.validation_after.to_dict(),
        "rank": r.rank,
        "n_parameters": r.nominal.n_parameters,
        "fixed": {f.name: f.reason for f in r.identifiability.fixed},
        "sigma_hat_mm": r.sigma_hat,
        "parameters": parameter_rows(r),
        "not_measurable": list(rec.not_measurable),
        "plausibility": verdicts[0].to_dict(),
    }
    if rec.second_result is not None:
        doc["second_station"] = {
            "measurements": len(rec.second_result.residuals),
            "residual_rms_mm": rec.second_result.rms_mm,
            "base": dict(zip(rec.second_result.free, map(float, rec.second_result.estimate), strict=True)),
        }
    o = console()
    stats = {"calibration residual": doc["residual"]}
    if rec.validation_after is not None:
        stats["held-out, before (nominal, IR base)"] = doc["validation_before"]
        stats["held-out, after"] = doc["validation_after"]
    o.print(error_table(stats, title=f"Measured TCP errors from {devices} (include the measurement error)"))
    o.print(
        f"rank {r.rank} of {r.nominal.n_parameters}, σ̂ = {r.sigma_hat:.4f} mm, "
        f"{len(rec.not_measurable)} reading sets not measurable"
    )
    for note in (n for n in rec.not_measurable if "gross reading error" in n):  # a device error is never silent
        console(stderr=True).print(f"warning: {note}")
    if out_dir:
        d = Path(out_dir)
        model = r.model.with_parameters(r.model.parameters, name=f"{ws.robot.name}-calibrated")
        with files_into(d) as stage:  # all three files, or none
            save_robot(model, stage / "calibrated_robot.yaml", description=f"calibrated by aimmcal process from {devices}")
            save_urdf(model, stage / "calibrated_robot.urdf")
            save_base_pose(model, stage / "calibrated_base.yaml", parent=ws.workstations[0].name)
        o.print(f"wrote {d / 'calibrated_robot.yaml'}, {d / 'calibrated_robot.urdf'} and {d / 'calibrated_base.yaml'}")
    if json_path:
        atomic_write_text(json_path, json.dumps(doc, indent=2) + "\n")
        o.print(f"wrote {json_path}")
