"""``calibrate-chain`` and ``experiment closed-chain``: two arms bolted flange to flange, calibrated from their
joint readings alone."""

from __future__ import annotations

import json
from pathlib import Path

import click

from aimmcal.cli._app import cli, experiment
from aimmcal.cli._bounds import bounded
from aimmcal.io.atomic import atomic_write_text
from aimmcal.io.outdir import check_outputs
from aimmcal.io.paths import check_paths, into
from aimmcal.session.chain import UR_FIXTURE


@cli.command("calibrate-chain")
@click.option(
    "--robots",
    nargs=2,
    required=True,
    metavar="A B",
    help="The two arms: robot files (YAML) or presets (e.g. ur10e ur10e); the fit starts from them.",
)
@click.option(
    "--data",
    "data_path",
    required=True,
    type=click.Path(dir_okay=False),
    help="Chain CSV (q1_1 [rad] … q2_n [rad], optional tau columns) or UR's chainMeasurement.dat.",
)
@click.option(
    "--connector",
    default=None,
    help=f"Connector YAML (connector: T_flange1_flange2, base_to_base: T_base1_base2) or {UR_FIXTURE!r} "
    "(the default for a UR chainMeasurement.dat; required for a CSV).",
)
@click.option(
    "--validation-fraction",
    type=bounded("calibrate-chain --validation-fraction"),
    default=None,
    help="Hold out this fraction of the rows at random (--seed); default: UR's split (every 6th row) "
    "for a UR file, 0.25 for a CSV.",
)
@click.option(
    "--validation-rows",
    "validation_rows",
    type=click.Path(dir_okay=False),
    default=None,
    help="File of 1-based row numbers to hold out.",
)
@click.option("--seed", default=0, show_default=True, type=bounded("--seed"), help="Seed of the random hold-out.")
@click.option(
    "--compliance", is_flag=True, help="Also fit one compliance per joint under the measured joint torques (rows must carry them)."
)
@click.option("--robust", is_flag=True, help="Soft-L1 loss: rows with outlying loop errors are left out and reported.")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False),
    help="Folder for arm1_calibrated.yaml/.urdf, arm2_calibrated.yaml/.urdf and connector_calibrated.yaml.",
)
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the results as JSON.")
def calibrate_chain_command(
    robots, data_path, connector, validation_fraction, validation_rows, seed, compliance, robust, out_dir, json_path
) -> None:
    """Calibrate two arms joined flange to flange from their joint readings (no external measurement)."""
    from aimmcal.report.tables import console
    from aimmcal.session.chain import CHAIN_FILES, ChainRequest, calibrate_chain

    check_paths(
        inputs=[data_path, connector, validation_rows, *robots],
        folders=[out_dir],
        outputs=[json_path, *into(out_dir, *CHAIN_FILES)],
    )
    request = ChainRequest(
        robots=tuple(robots),
        data=data_path,
        connector=connector,
        validation_fraction=validation_fraction,
        validation_rows=validation_rows,
        seed=seed,
        compliance=compliance,
        robust=robust,
        out_dir=out_dir,
        json_path=json_path,
    )
    session = calibrate_chain(request, busy=console(stderr=True).status)
    _print_chain(session, request)


def _print_chain(session, request) -> None:
    """The held-out loop errors before/after, the fit, the scale reference, UR's own result, the files written."""
    from aimmcal.report.tables import console

    before, after, fitted, res, out = session.before, session.after, session.fitted, session.fit, console()
    cal, chain = session.calibration, session.chain
    out.print(
        f"loop of {session.arms[0]} + {session.arms[1]}: {len(cal)} calibration rows, {len(session.validation)} held out "
        f"({session.split})"
    )
    out.print(
        f"held-out loop error before: {before.position_mean_mm:.4f} mm mean (max {before.position_max_mm:.4f}), "
        f"{before.orientation_mean_mrad:.4f} mrad"
    )
    out.print(
        f"held-out loop error after:  {after.position_mean_mm:.4f} mm mean (max {after.position_max_mm:.4f}), "
        f"{after.orientation_mean_mrad:.4f} mrad; predicted {session.predicted:.4f} mm"
    )
    out.print(
        f"fitted rows after: {fitted.position_mean_mm:.4f} mm, {fitted.orientation_mean_mrad:.4f} mrad; rank "
        f"{res.rank}, σ = {res.sigma_position_mm:.4f} mm / {1e3 * res.sigma_orientation_rad:.4f} mrad, "
        f"{res.status}"
    )
    if session.scale is not None:
        out.print(f"held for the common scale (a loop measures no length): {session.scale} = {chain[session.scale]:.4f} mm")
    ur = session.ur
    if ur is not None and ur.verification is not None:
        out.print(
            f"UR's own result (file): calibration {ur.calibration.position_mean_mm:.4f} mm / "
            f"{ur.calibration.orientation_mean_mrad:.4f} mrad, verification {ur.verification.position_mean_mm:.4f}"
            f" mm / {ur.verification.orientation_mean_mrad:.4f} mrad"
        )
    if res.downweighted_rows:
        out.print(f"rows left out by the robust loss: {', '.join(str(int(cal.rows[i])) for i in res.downweighted_rows)}")
    if request.out_dir:
        out.print(
            f"wrote arm1_calibrated.yaml/.urdf, arm2_calibrated.yaml/.urdf and connector_calibrated.yaml in {Path(request.out_dir)}"
        )
    if request.json_path:
        out.print(f"wrote {request.json_path}")


@experiment.command("closed-chain")
@click.option("--seeds", default=10, show_default=True, type=bounded("experiment closed-chain --seeds"), help="Seeds 0 … N-1.")
@click.option(
    "--rows", default=120, show_default=True, type=bounded("experiment closed-chain --rows"), help="Calibration rows per seed."
)
@click.option(
    "--held-out", default=60, show_default=True, type=bounded("experiment closed-chain --held-out"), help="Held-out rows per seed."
)
@click.option("--rail", is_flag=True, help="Arm 1 on a vertical rail (a prismatic first joint, ±100 mm).")
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write every seed and the summary as JSON.")
def closed_chain_experiment_command(seeds, rows, held_out, rail, json_path) -> None:
    """Two simulated as-built UR10e flange to flange: recovery against the twin's truth over seeds."""
    from aimmcal.experiments.closed_chain import run_closed_chain_experiment
    from aimmcal.report.tables import console

    check_paths(outputs=[json_path])
    check_outputs(None, json_path)
    err = console(stderr=True)
    with err.status(f"{seeds} seeds …"):
        doc = run_closed_chain_experiment(range(seeds), rows=rows, held_out=held_out, rail=rail)
    s = doc["summary"]
    out = console()
    out.print(f"{'rail + ' if rail else ''}UR10e pair, {seeds} seeds, {rows} rows, {held_out} held out: {s['n_free']} parameters")
    out.print(
        f"held-out loop error: before {s['before_mm']:.3f} mm, after {s['after_mm']:.4f} mm "
        f"({s['after_mrad']:.4f} mrad), predicted {s['predicted_mm']:.4f} mm"
    )
    out.print(
        f"model error (noise-free held-out rows): {s['model_error_mm']:.4f} mm, predicted {s['predicted_model_error_mm']:.4f} mm"
    )
    out.print(
        f"joint-axis angles against truth: RMS {s['angle_error_rms_urad']:.1f} µrad (nominal "
        f"{s['angle_nominal_error_rms_urad']:.0f} µrad), z RMS {s['angle_z_rms']:.3f}"
    )
    doc["command"] = "experiment closed-chain"
    doc["units"] = {"loop_error": "mm", "orientation": "mrad", "angles": "µrad"}
    if json_path:
        atomic_write_text(json_path, json.dumps(doc, indent=2, allow_nan=True) + "\n")
        out.print(f"wrote {json_path}")
