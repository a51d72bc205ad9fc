"""``aimmcal design``: designed measurement configurations (see docs/design.md)."""

from __future__ import annotations

import click

from aimmcal.cli._app import cli
from aimmcal.cli._bounds import bounded
from aimmcal.cli._options import controller_calibration_option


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
    from aimmcal.io.paths import check_paths
    from aimmcal.session.design import DesignRequest, design

    check_paths(inputs=[robot, controller_calibration, task_path], outputs=[out_path, json_path])
    request = DesignRequest(
        robot=robot,
        poses=poses,
        criterion=criterion,
        out_path=out_path,
        controller_calibration=controller_calibration,
        task_path=task_path,
        task_count=task_count,
        margin_deg=margin_deg,
        min_wrist_deg=min_wrist_deg,
        floor_mm=floor_mm,
        safe=safe,
        candidates=candidates,
        noise_mm=noise_mm,
        seed=seed,
        json_path=json_path,
    )
    _print_design(design(request), request)


def _print_design(session, request) -> None:
    """The design's message, its predicted TCP error against the bound and a random design, the shares near
    a limit or a singularity, the files written."""
    s = session.summary
    d, b = s.design, s.bound
    click.echo(f"{session.criterion}: {d.message}; {d.seconds:.2f} s")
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
    click.echo(f"wrote {request.out_path}")
    if request.json_path:
        click.echo(f"wrote {request.json_path}")
