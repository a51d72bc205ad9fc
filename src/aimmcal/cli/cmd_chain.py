"""``calibrate-chain`` and ``experiment closed-chain``: two arms bolted flange to flange, calibrated from their
joint readings alone."""

from __future__ import annotations

import json
from pathlib import Path

import click
import numpy as np

from aimmcal.cli._app import cli, experiment
from aimmcal.cli._bounds import bounded
from aimmcal.errors import DataError
from aimmcal.io.atomic import atomic_write_text
from aimmcal.io.outdir import check_outputs, files_into
from aimmcal.io.paths import check_paths, into

#: ``--connector`` value naming UR's nominal dual-robot calibration fixture (the default for UR files).
UR_FIXTURE = "ur-dual-fixture"


def is_ur_chain_file(path: str | Path) -> bool:
    """A UR ``chainMeasurement.dat`` (its first non-empty line is a ``p[...] f[...]`` row)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096)  # bounded: a pipe or /dev/zero is refused later by the reader
    except OSError:
        return False
    return head.lstrip().startswith(b"p[")


def read_validation_rows(path: str | Path, n: int) -> np.ndarray:
    """Mask ``(n,)`` from a file of 1-based row numbers (commas, spaces or lines; ``#`` comments)."""
    from aimmcal.io.text import MAX_CSV_BYTES, read_text

    src = str(path)
    text = read_text(path, max_bytes=MAX_CSV_BYTES, what="row-number file")
    mask = np.zeros(n, dtype=bool)
    for k, line in enumerate(text.splitlines(), start=1):
        for tok in line.split("#", 1)[0].replace(",", " ").split():
            if not tok.isdigit() or not 1 <= int(tok) <= n:
                raise DataError(f"expected a row number in 1..{n}, got {tok!r}", source=f"{src}:{k}")
            mask[int(tok) - 1] = True
    if not mask.any():
        raise DataError("no row numbers", source=src)
    return mask


def _stats(e) -> dict:
    return {
        "n_rows": e.n_rows,
        "position_mean_mm": e.position_mean_mm,
        "position_std_mm": e.position_std_mm,
        "position_max_mm": e.position_max_mm,
        "orientation_mean_mrad": e.orientation_mean_mrad,
        "orientation_std_mrad": e.orientation_std_mrad,
        "orientation_max_mrad": e.orientation_max_mrad,
    }


def _ur_stats(s) -> dict | None:
    return None if s is None else dict(s.__dict__)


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
    from aimmcal.identification.chain import identify_chain, loop_errors
    from aimmcal.io.chain_files import (
        load_connector,
        read_chain_csv,
        read_ur_chain_measurement,
        save_connector,
        ur_dual_fixture,
        ur_verification_rows,
    )
    from aimmcal.io.robot_info import load_robot_info, save_robot_with_info
    from aimmcal.io.urdf import save_urdf
    from aimmcal.kinematics.loop import ClosedChain
    from aimmcal.report.tables import console

    check_paths(
        inputs=[data_path, connector, validation_rows, *robots],
        folders=[out_dir],
        outputs=[
            json_path,
            *into(
                out_dir,
                "arm1_calibrated.yaml",
                "arm1_calibrated.urdf",
                "arm2_calibrated.yaml",
                "arm2_calibrated.urdf",
                "connector_calibrated.yaml",
            ),
        ],
    )
    check_outputs(out_dir, json_path)
    if validation_fraction is not None and validation_rows is not None:
        raise DataError("give --validation-fraction or --validation-rows, not both", source="--validation-rows")
    if validation_fraction is not None and not (np.isfinite(validation_fraction) and 0 < validation_fraction < 1):
        raise DataError(f"must be in (0, 1), got {validation_fraction}", source="--validation-fraction")
    infos = [load_robot_info(r) for r in robots]
    arm1, arm2 = (i.model for i in infos)
    ur_file = is_ur_chain_file(data_path)
    ur = None
    if ur_file:
        data, ur = read_ur_chain_measurement(data_path, joints=(arm1.n_joints, arm2.n_joints))
    else:
        pr = tuple(tuple(t == "prismatic" for t in a.joint_types) for a in (arm1, arm2))
        data = read_chain_csv(data_path, joints=(arm1.n_joints, arm2.n_joints), prismatic=pr)  # type: ignore[arg-type]
    if connector is None and not ur_file:
        raise DataError("a chain CSV needs --connector (a connector YAML, see docs/chains.md)", source="--connector")
    X, Y = ur_dual_fixture() if (connector or UR_FIXTURE) == UR_FIXTURE else load_connector(connector)
    chain = ClosedChain.from_arms(arm1, arm2, T_flange1_flange2=X, T_base1_base2=Y)
    if compliance and not data.has_torques:
        raise DataError("--compliance needs joint torques (tau columns / f[...] values); the rows have none", source=str(data_path))
    if validation_rows is not None:
        held = read_validation_rows(validation_rows, len(data))
        split = f"rows of {validation_rows}"
    elif validation_fraction is None and ur_file:
        held = ur_verification_rows(len(data))
        split = "UR's verification rows (every 6th)"
    else:
        f = 0.25 if validation_fraction is None else validation_fraction
        k = int(round(f * len(data)))
        if not 1 <= k < len(data):
            raise DataError(f"{f} of {len(data)} rows holds out {k}", source="--validation-fraction")
        held = np.zeros(len(data), dtype=bool)
        held[np.random.default_rng(seed).choice(len(data), k, replace=False)] = True
        split = f"random {f:g} (seed {seed})"
    cal, val = data.subset(~held), data.subset(held)
    candidates = [n for n in chain.parameter_names if compliance or not chain.is_compliance(n)]
    err = console(stderr=True)
    with err.status(f"identifying the loop of {arm1.name} + {arm2.name} from {len(cal)} rows …"):
        res = identify_chain(chain, cal, candidates=candidates, loss="soft_l1" if robust else "linear")
    before, after = loop_errors(chain, val), loop_errors(res.chain, val)
    fitted = loop_errors(res.chain, cal.subset(res.rows_used))
    predicted = float(res.predicted_loop_error_mm(val).mean())
    out = console()
    out.print(f"loop of {arm1.name} + {arm2.name}: {len(cal)} calibration rows, {len(val)} held out ({split})")
    out.print(
        f"held-out loop error before: {before.position_mean_mm:.4f} mm mean (max {before.position_max_mm:.4f}), "
        f"{before.orientation_mean_mrad:.4f} mrad"
    )
    out.print(
        f"held-out loop error after:  {after.position_mean_mm:.4f} mm mean (max {after.position_max_mm:.4f}), "
        f"{after.orientation_mean_mrad:.4f} mrad; predicted {predicted:.4f} mm"
    )
    out.print(
        f"fitted rows after: {fitted.position_mean_mm:.4f} mm, {fitted.orientation_mean_mrad:.4f} mrad; rank "
        f"{res.rank}, σ = {res.sigma_position_mm:.4f} mm / {1e3 * res.sigma_orientation_rad:.4f} mrad, "
        f"{res.status}"
    )
    scale = next((f.name for f in res.identifiability.fixed if f.reason.startswith("common scale")), None)
    if scale is not None:
        out.print(f"held for the common scale (a loop measures no length): {scale} = {chain[scale]:.4f} mm")
    if ur is not None and ur.verification is not None:
        out.print(
            f"UR's own result (file): calibration {ur.calibration.position_mean_mm:.4f} mm / "
            f"{ur.calibration.orientation_mean_mrad:.4f} mrad, verification {ur.verification.position_mean_mm:.4f}"
            f" mm / {ur.verification.orientation_mean_mrad:.4f} mrad"
        )
    if res.downweighted_rows:
        out.print(f"rows left out by the robust loss: {', '.join(str(int(cal.rows[i])) for i in res.downweighted_rows)}")
    params = []
    for i, n in enumerate(chain.parameter_names):
        free = n in res.free
        params.append(
            {
                "name": n,
                "unit": "rad/(N*m)" if chain.is_compliance(n) else ("rad" if chain.is_angular(n) else "mm"),
                "nominal": float(chain.parameters[i]),
                "estimate": float(res.chain.parameters[i]),
                "std": res.std_of(n) if free else None,
                "fixed": None if free else res.identifiability.reason(n),
            }
        )
    doc = {
        "command": "calibrate-chain",
        "robots": list(robots),
        "data": str(data_path),
        "units": {"length": "mm", "angle": "rad", "orientation_error": "mrad", "compliance": "rad/(N*m)"},
        "split": split,
        "calibration_rows": [int(r) for r in cal.rows],
        "validation_rows": [int(r) for r in val.rows],
        "before": _stats(before),
        "after": _stats(after),
        "calibration": _stats(fitted),
        "predicted_after_mean_mm": predicted,
        "rank": res.rank,
        "n_parameters": chain.n_parameters,
        "scale_reference": scale,
        "sigma_position_mm": res.sigma_position_mm,
        "sigma_orientation_mrad": 1e3 * res.sigma_orientation_rad,
        "downweighted_rows": [int(cal.rows[i]) for i in res.downweighted_rows],
        "status": res.status,
        "iterations": res.iterations,
        "parameters": params,
        "T_flange1_flange2": res.chain.T_flange1_flange2().tolist(),
        "T_base1_base2": res.chain.T_base1_base2().tolist(),
        "ur_result": None
        if ur is None
        else {"calibration": _ur_stats(ur.calibration), "verification": _ur_stats(ur.verification), "n_selected": ur.n_selected},
    }
    if out_dir:
        d = Path(out_dir)
        a1, a2 = res.chain.calibrated_arms()
        note = f"calibrated by aimmcal calibrate-chain from {data_path}"
        with files_into(d) as stage:
            for k, (arm, info) in enumerate(((a1, infos[0]), (a2, infos[1])), start=1):
                named = arm.with_parameters(arm.parameters, name=f"{arm.name}-arm{k}-calibrated")
                save_robot_with_info(
                    named, info, stage / f"arm{k}_calibrated.yaml", description=f"{note} (arm {k}; base in arm 1's base frame)"
                )
                save_urdf(named, stage / f"arm{k}_calibrated.urdf", motion=info.motion)
            save_connector(
                stage / "connector_calibrated.yaml", res.chain.T_flange1_flange2(), res.chain.T_base1_base2(), description=note
            )
        out.print(f"wrote arm1_calibrated.yaml/.urdf, arm2_calibrated.yaml/.urdf and connector_calibrated.yaml in {d}")
    if json_path:
        atomic_write_text(json_path, json.dumps(doc, indent=2, allow_nan=True) + "\n")
        out.print(f"wrote {json_path}")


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
