"""``aimmcal design``: designed measurement configurations (see docs/design.md)."""

from __future__ import annotations

import json

import click
import numpy as np

from aimmcal.cli._app import cli
from aimmcal.cli._bounds import bounded
from aimmcal.cli._options import controller_calibration_option
from aimmcal.errors import DataError


def _finite(value: float, name: str, *, minimum: float = 0.0) -> float:
    if not np.isfinite(value) or value < minimum:
        raise DataError(f"must be a finite number >= {minimum:g}, got {value}", source=name)
    return float(value)


@cli.command("design")
@click.option("--robot", required=True, help="Robot file (YAML) or preset name, e.g. kuka-kr500.")
@controller_calibration_option()
@click.option("--poses", required=True, type=bounded("design --poses"), help="Number of configurations to design.")
@click.option("--criterion", required=True, help="D, A, E, O1 or I (mean predicted squared TCP error over the task).")
@click.option(
    "--task",
    "task_path",
    type=click.Path(dir_okay=False),
    help="Task configurations CSV (q1_deg..qn_deg); default --task-count random configurations.",
)
@click.option(
    "--task-count",
    default=200,
    show_default=True,
    type=bounded("design --task-count"),
    help="Random task configurations without --task.",
)
@click.option(
    "--margin-deg", default=None, type=bounded("design --margin-deg"), help="Keep candidates this far from every joint limit (deg)."
)
@click.option(
    "--min-wrist-deg", default=None, type=bounded("design --min-wrist-deg"), help="Candidates need |q5| >= this (deg; 6-axis arms)."
)
@click.option(
    "--floor-mm",
    default=None,
    type=bounded("design --floor-mm"),
    help="Candidates keep the TCP at least this high in the world (mm).",
)
@click.option(
    "--safe",
    is_flag=True,
    help="Safe pool: 10 deg margin, |q5| >= 15 deg, TCP 100 mm above the floor, singular margin 0.1 "
    "(--margin-deg/--min-wrist-deg/--floor-mm override its parts).",
)
@click.option("--candidates", default=5000, show_default=True, type=bounded("design --candidates"), help="Candidate pool size.")
@click.option("--noise-mm", default=0.1, show_default=True, type=bounded("design --noise-mm"), help="Measurement σ per axis (mm).")
@click.option("--seed", default=0, show_default=True, type=bounded("--seed"), help="Seed of the pool, task and random comparison.")
@click.option(
    "--out",
    "out_path",
    required=True,
    type=click.Path(dir_okay=False),
    help="CSV of the designed configurations (q1_deg..qn_deg), in measurement order.",
)
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the summary as JSON.")
def design_command(
    robot,
    controller_calibration,
    poses,
    criterion,
    task_path,
    task_count,
    margin_deg,
    min_wrist_deg,
    floor_mm,
    safe,
    candidates,
    noise_mm,
    seed,
    out_path,
    json_path,
) -> None:
    """Design measurement configurations for calibration (greedy + exchange over a candidate pool)."""
    from dataclasses import replace

    from aimmcal.design import PoolLimits, design_poses
    from aimmcal.design.criteria import check_criterion
    from aimmcal.io.atomic import atomic_write_text
    from aimmcal.io.joints import read_joint_csv, write_joint_csv
    from aimmcal.io.paths import check_paths
    from aimmcal.io.robot_file import load_robot

    check_paths(inputs=[robot, controller_calibration, task_path], outputs=[out_path, json_path])
    crit = check_criterion(criterion)
    if poses < 1:
        raise DataError(f"must be >= 1, got {poses}", source="--poses")
    if candidates < poses:
        raise DataError(f"must be >= --poses ({poses}), got {candidates}", source="--candidates")
    if task_count < 1:
        raise DataError(f"must be >= 1, got {task_count}", source="--task-count")
    noise = _finite(noise_mm, "--noise-mm")
    if noise <= 0:
        raise DataError(f"must be > 0, got {noise_mm}", source="--noise-mm")
    model = load_robot(robot, controller_calibration)
    limits = PoolLimits.safe(model) if safe else PoolLimits()
    if margin_deg is not None:
        limits = replace(limits, margin_rad=float(np.deg2rad(_finite(margin_deg, "--margin-deg"))))
    if min_wrist_deg is not None:
        if model.n_joints != 6:
            raise DataError(f"needs a 6-axis arm, {model.name!r} has {model.n_joints} joints", source="--min-wrist-deg")
        w = float(np.deg2rad(_finite(min_wrist_deg, "--min-wrist-deg")))
        limits = replace(limits, min_abs_q=tuple(w if j == 4 else 0.0 for j in range(6)))
    if floor_mm is not None:
        limits = replace(limits, min_tcp_height_mm=_finite(floor_mm, "--floor-mm", minimum=-np.inf))
    limits.check(model)
    task = None
    if task_path:
        task = read_joint_csv(task_path, model)
        outside = np.flatnonzero(~model.within_limits(task))
        if outside.size:
            raise DataError(f"task configuration {int(outside[0]) + 1} is outside the joint limits", source=task_path)
    s = design_poses(
        model,
        poses,
        np.random.default_rng(seed),
        criterion=crit,
        candidates=candidates,
        limits=limits,
        task_q=task,
        task_count=task_count,
        sigma_mm=noise,
    )
    d = s.design
    write_joint_csv(
        out_path,
        model,
        d.q,
        comment=(
            f"aimmcal design: {crit}-optimal, {d.n} of {candidates} candidates, robot {model.name}, seed {seed}\n"
            f"in measurement order; predicted mean TCP error {s.design_errors.mean():.4f} mm at sigma {noise} mm"
        ),
    )
    b = s.bound
    click.echo(f"{crit}: {d.message}; {d.seconds:.2f} s")
    above = (
        ""
        if b is None
        else (
            f" (bound {b.lower_bound_rms_mm:.4f} mm RMS, design {100 * (s.design_rms_mm / b.lower_bound_rms_mm - 1):.1f} % above)"
        )
    )
    click.echo(
        f"predicted TCP error over {s.q_task.shape[0]} task configurations: mean {s.design_errors.mean():.4f} mm, "
        f"max {s.design_errors.max():.4f} mm, RMS {s.design_rms_mm:.4f} mm{above}"
    )
    click.echo(f"random {d.n} poses from the same pool: mean {s.random_errors.mean():.4f} mm, RMS {s.random_rms_mm:.4f} mm")
    sh = s.design_flags.shares()
    click.echo(
        f"near a limit: {100 * sh['near_limit_any']:.0f} %, near the elbow singularity: "
        f"{100 * sh['near_elbow_singularity']:.0f} %, near the wrist singularity: "
        f"{100 * sh['near_wrist_singularity']:.0f} %"
    )
    click.echo(f"wrote {out_path}")
    if json_path:
        doc = {"command": "design", "robot": model.name, "seed": seed, "task": task_path, **s.to_dict()}
        atomic_write_text(json_path, json.dumps(doc, indent=2) + "\n")
        click.echo(f"wrote {json_path}")
