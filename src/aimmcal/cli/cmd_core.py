"""Calibration-core commands: ``experiment paper``, ``calibrate``, ``simulate``."""

from __future__ import annotations

import json
from pathlib import Path

import click
import numpy as np

from aimmcal.cli._app import cli, experiment
from aimmcal.cli._bounds import bounded
from aimmcal.cli._options import controller_calibration_option
from aimmcal.errors import DataError
from aimmcal.io.atomic import atomic_write_text
from aimmcal.io.outdir import check_outputs
from aimmcal.io.paths import check_paths, into


def _write_json(path: str | Path, doc: dict) -> None:
    atomic_write_text(path, json.dumps(doc, indent=2, allow_nan=True) + "\n")


def _check_positive(value: float, name: str) -> None:
    if not np.isfinite(value) or value < 0:
        raise DataError(f"must be a finite number >= 0, got {value}", source=name)


@experiment.command("paper")
@click.option(
    "--poses", default=50, show_default=True, type=bounded("experiment paper --poses"), help="Calibration configurations."
)
@click.option(
    "--validation", default=200, show_default=True, type=bounded("experiment paper --validation"), help="Held-out configurations."
)
@click.option(
    "--noise-mm",
    default=0.1,
    show_default=True,
    type=bounded("experiment paper --noise-mm"),
    help="Measurement noise σ per world axis (mm); the paper's noise 'amplitude' read as σ.",
)
@click.option("--seed", default=0, show_default=True, type=bounded("--seed"), help="Seed of the simulation.")
@click.option(
    "--method",
    type=click.Choice(["joint", "paper"]),
    default="joint",
    show_default=True,
    help="Method whose results fill the top level of the JSON (both are always run).",
)
@click.option(
    "--design",
    "design",
    default="random",
    show_default=True,
    help="Calibration configurations: random, or designed by criterion D, A, E, O1 or I (see docs/design.md).",
)
@click.option(
    "--candidates",
    default=5000,
    show_default=True,
    type=bounded("experiment paper --candidates"),
    help="With --design: candidate pool size.",
)
@click.option(
    "--safe", is_flag=True, help="With --design: safe pool (10 deg from limits, TCP 100 mm above the floor, |q5| >= 15 deg)."
)
@click.option("--out", "out_dir", type=click.Path(file_okay=False), help="Folder for the plot and calibrated robot.")
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the results as JSON.")
def paper_command(poses, validation, noise_mm, seed, method, design, candidates, safe, out_dir, json_path) -> None:
    """The paper's KR500 calibration experiment (Tables 3–4, Fig. 15) in simulation."""
    from aimmcal.report.tables import console
    from aimmcal.session.paper import PAPER_FILES, PaperRequest, paper

    check_paths(outputs=[json_path, *into(out_dir, *PAPER_FILES)], folders=[out_dir])
    request = PaperRequest(
        poses=poses,
        validation=validation,
        noise_mm=noise_mm,
        seed=seed,
        method=method,
        design=design,
        candidates=candidates,
        safe=safe,
        out_dir=out_dir,
        json_path=json_path,
    )
    with console(stderr=True).status("simulating and identifying …") as status:
        session = paper(request, progress=status.update)
    _print_paper(session.experiment, request)


def _print_paper(exp, request) -> None:
    """Table 3 (parameters), Table 4 (validation errors), each method's fit, the design, the files written."""
    from aimmcal.identification.parameter_table import parameter_rows
    from aimmcal.report.tables import console, error_table, parameter_table

    out = console()
    rows = {m: parameter_rows(o.result, exp.truth) for m, o in exp.outcomes.items()}
    title = f"Parameters (cf. Table 3) — {request.poses} poses, σ = {request.noise_mm} mm, seed {request.seed}"
    out.print(parameter_table(rows, title=title))
    first = next(iter(exp.outcomes.values()))
    stats = {"RES1 (before)": first.evaluation.before.to_dict()}
    for m, o in exp.outcomes.items():
        stats[f"RES2 {m}"] = o.evaluation.after.to_dict()
    out.print(error_table(stats, title=f"Position error on {request.validation} validation poses (cf. Table 4)"))
    for m, o in exp.outcomes.items():
        r = o.result
        out.print(
            f"{m}: rank {r.rank} of {r.nominal.n_parameters}, condition {r.condition_number:.3g}, "
            f"{r.iterations} iterations, σ̂ = {r.sigma_hat:.4f} mm, predicted mean after = "
            f"{o.predicted_after_mean_mm:.4f} mm, reduction {100 * o.evaluation.reduction:.1f} %, {o.seconds:.2f} s"
        )
    if exp.design is not None:
        dd = exp.design
        b = f", bound {dd.bound.lower_bound_rms_mm:.4f} mm RMS" if dd.bound is not None else ""
        out.print(
            f"design {dd.design.criterion}: {dd.design.n} of {dd.q_pool.shape[0]} candidates, predicted mean "
            f"{dd.design_errors.mean():.4f} mm (random {dd.random_errors.mean():.4f}), RMS "
            f"{dd.design_rms_mm:.4f} mm{b}, {dd.design.seconds:.2f} s"
        )
    if request.out_dir:
        d = Path(request.out_dir)
        out.print(f"wrote {d / 'fig15_errors.png'} and calibrated robot files in {d}")
    if request.json_path:
        out.print(f"wrote {request.json_path}")


@cli.command("calibrate")
@click.option("--robot", required=True, help="Robot file (YAML) or preset name, e.g. kuka-kr500.")
@controller_calibration_option()
@click.option(
    "--data",
    "data_path",
    required=True,
    type=click.Path(dir_okay=False),
    help="Measurement CSV: q1..qn (deg), x, y, z (mm, world), optional split, sigma_mm.",
)
@click.option(
    "--method",
    type=click.Choice(["joint", "paper", "pose"]),
    default="joint",
    show_default=True,
    help="joint: all parameters from positions; paper: the two-stage method; pose: positions and orientations.",
)
@click.option(
    "--orientation-sigma-deg",
    type=bounded("calibrate --orientation-sigma-deg"),
    default=0.01,
    show_default=True,
    help="With --method pose: σ of each measured rotation component (deg).",
)
@click.option(
    "--seed", default=0, show_default=True, type=bounded("--seed"), help="Seed of the hold-out when there is no split column."
)
@click.option(
    "--validation-fraction",
    default=0.25,
    show_default=True,
    type=bounded("calibrate --validation-fraction"),
    help="Share of the rows held out for validation when the file has no split column (0: none).",
)
@click.option("--robust", is_flag=True, help="Soft-L1 loss: down-weight outlier rows and report them instead of refusing.")
@click.option(
    "--compliance",
    "compliance_text",
    default=None,
    help="Also identify the gravity compliance of these joints (1-based, comma-separated, e.g. 2,3).",
)
@click.option(
    "--payload",
    is_flag=True,
    help="With --compliance: also identify the payload's centre of mass across the flange axis (payload.x/y; "
    "the robot file's load: needs a payload mass).",
)
@click.option(
    "--allow-large-changes",
    is_flag=True,
    help="Accept a fit the plausibility gate finds implausible (docs/identification.md); never a non-converged one.",
)
@click.option(
    "--joint-values",
    type=click.Choice(["model", "controller"]),
    default="model",
    show_default=True,
    help="controller: the q columns hold the controller's axis values (A1…, the robot file's 'controller' "
    "mapping, docs/robots.md).",
)
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False),
    help="Folder for calibrated_robot.yaml, calibrated_robot.urdf (metres), calibrated_base.yaml and a plot.",
)
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the results as JSON.")
def calibrate_command(
    robot,
    controller_calibration,
    data_path,
    method,
    orientation_sigma_deg,
    seed,
    validation_fraction,
    robust,
    compliance_text,
    payload,
    allow_large_changes,
    joint_values,
    out_dir,
    json_path,
) -> None:
    """Calibrate a robot from a measurement file; write the calibrated robot file."""
    from aimmcal.report.tables import console
    from aimmcal.session.calibrate import CALIBRATE_FILES, CalibrateRequest, calibrate

    check_paths(
        inputs=[robot, controller_calibration, data_path],
        folders=[out_dir],
        outputs=[json_path, *into(out_dir, *CALIBRATE_FILES)],
    )
    request = CalibrateRequest(
        robot=robot,
        data=data_path,
        controller_calibration=controller_calibration,
        method=method,
        orientation_sigma_deg=orientation_sigma_deg,
        seed=seed,
        validation_fraction=validation_fraction,
        robust=robust,
        compliance=compliance_text,
        payload=payload,
        allow_large_changes=allow_large_changes,
        joint_values=joint_values,
        out_dir=out_dir,
        json_path=json_path,
    )
    err = console(stderr=True)
    session = calibrate(request, busy=err.status)
    for note in session.calibration.warnings:
        err.print(f"warning: {note}", markup=False, highlight=False)
    _print_calibration(session, request)


def _print_calibration(session, request) -> None:
    """The parameters, the validation errors before/after, rank and σ̂, the files written."""
    from aimmcal.identification.parameter_table import parameter_rows
    from aimmcal.report.tables import console, error_table, parameter_table

    run, out = session.calibration, console()
    r = run.result
    name = session.document["robot"]
    out.print(parameter_table({request.method: parameter_rows(r)}, title=f"Parameters of {name} from {request.data}"))
    rows_ = {"before (nominal as given)": run.before.to_dict()}
    if run.base_tool_fitted:
        rows_["before (nominal, base/tool fitted)"] = run.before_aligned.to_dict()
    rows_["after"] = run.after.to_dict()
    out.print(error_table(rows_, title=f"Position error on {len(run.validation)} validation poses"))
    out.print(
        f"rank {r.rank} of {r.nominal.n_parameters}, condition {r.condition_number:.3g}, σ̂ = {r.sigma_hat:.4f} mm, "
        f"predicted mean after = {run.predicted_after_mm.mean():.4f} mm"
    )
    if r.downweighted_rows:
        out.print(f"down-weighted rows (robust loss): {', '.join(map(str, r.downweighted_rows))}")
    if request.out_dir:
        d = Path(request.out_dir)
        for line in session.urdf_notes:
            out.print(f"note: calibrated_robot.urdf cannot carry the {line}; calibrated_robot.yaml has it")
        out.print(
            f"wrote {d / 'calibrated_robot.yaml'}, {d / 'calibrated_robot.urdf'} (arm from base_link), "
            f"{d / 'calibrated_base.yaml'} (its base pose) and {d / 'errors.png'}"
        )
    if request.json_path:
        out.print(f"wrote {request.json_path}")


@cli.command("simulate")
@click.option("--robot", required=True, help="Nominal robot (file or preset): gives the joint count and limits.")
@controller_calibration_option()
@click.option(
    "--truth",
    required=True,
    help="Robot file with the actual parameters (may add a load and compliances), or 'paper' (Table 3, KR500).",
)
@controller_calibration_option("--truth-controller-calibration", "truth_controller_calibration", "--truth")
@click.option("--poses", required=True, type=bounded("simulate --poses"), help="Calibration poses.")
@click.option(
    "--validation",
    default=0,
    show_default=True,
    type=bounded("simulate --validation"),
    help="Extra validation poses (adds a split column).",
)
@click.option("--noise-mm", required=True, type=bounded("simulate --noise-mm"), help="Position noise σ per axis (mm).")
@click.option(
    "--orientation-noise-deg",
    type=bounded("simulate --orientation-noise-deg"),
    default=None,
    help="Also report the TCP orientation (r11..r33 columns) with this σ per axis (deg).",
)
@click.option("--seed", required=True, type=bounded("--seed"), help="Seed of the poses and the noise.")
@click.option(
    "--joint-values",
    type=click.Choice(["model", "controller"]),
    default="model",
    show_default=True,
    help="controller: write the controller's axis values (the robot file's 'controller' mapping) in q1…qn.",
)
@click.option("--out", "out_path", required=True, type=click.Path(dir_okay=False), help="CSV to write.")
def simulate_command(
    robot,
    controller_calibration,
    truth,
    truth_controller_calibration,
    poses,
    validation,
    noise_mm,
    orientation_noise_deg,
    seed,
    joint_values,
    out_path,
) -> None:
    """Write a measurement CSV of a simulated robot (what a TCP measuring device would report)."""
    from aimmcal.identification.data import Measurements
    from aimmcal.io.measurements import write_measurements
    from aimmcal.io.robot_file import load_robot
    from aimmcal.kinematics.presets import kuka_kr500_paper_truth
    from aimmcal.kinematics.sampling import sample_configurations
    from aimmcal.simulation.tcp import measure_tcp

    check_paths(inputs=[robot, controller_calibration, truth, truth_controller_calibration], outputs=[out_path])
    _check_positive(noise_mm, "--noise-mm")
    check_outputs(None, out_path)
    nominal = load_robot(robot, controller_calibration)
    if truth == "paper" and truth_controller_calibration:
        raise DataError("goes with a UR --truth, not 'paper'", source="--truth-controller-calibration")
    actual = kuka_kr500_paper_truth() if truth == "paper" else load_robot(truth, truth_controller_calibration)
    if actual.geometric_parameter_names != nominal.geometric_parameter_names:  # a truth may add compliance
        raise DataError(f"truth robot {actual.name!r} does not have the structure of {nominal.name!r}", source="--truth")
    rng = np.random.default_rng(seed)
    q = sample_configurations(nominal, poses + validation, rng)
    if orientation_noise_deg is not None:
        _check_positive(orientation_noise_deg, "--orientation-noise-deg")
    m = measure_tcp(
        actual,
        q,
        rng,
        noise_mm=noise_mm,
        orientation_noise_rad=None if orientation_noise_deg is None else np.deg2rad(orientation_noise_deg),
    )
    q_out = m.q
    if joint_values == "controller":
        from aimmcal.io.robot_info import load_robot_info
        from aimmcal.kinematics.controller import to_controller

        q_out = to_controller(load_robot_info(robot, controller_calibration).controller, m.q)
    m = Measurements(q=q_out, p_world=m.p_world, R_world=m.R_world, source=out_path)
    split = np.array(["calibration"] * poses + ["validation"] * validation) if validation else None
    write_measurements(
        out_path,
        nominal,
        m,
        split=split,
        comment=f"simulated: robot {nominal.name}, truth {actual.name}, noise {noise_mm} mm, seed {seed}"
        + ("; joint columns hold the controller's axis values" if joint_values == "controller" else ""),
    )
    click.echo(f"wrote {poses + validation} poses to {out_path}")
