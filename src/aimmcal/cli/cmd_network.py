"""Measurement-network commands: ``experiment network`` (VI.A) and ``experiment base-station``."""

from __future__ import annotations

from pathlib import Path

import click

from aimmcal.cli._app import experiment
from aimmcal.cli._bounds import bounded
from aimmcal.io.paths import check_paths, into


@experiment.command("network")
@click.option("--seed", default=0, show_default=True, type=bounded("--seed"), help="Seed of the simulation.")
@click.option(
    "--distance-noise-um",
    default=5.0,
    show_default=True,
    type=bounded("experiment network --distance-noise-um"),
    help="Interferometer distance noise, 1 sigma (µm).",
)
@click.option(
    "--points",
    "n_points",
    default=50,
    show_default=True,
    type=bounded("experiment network --points"),
    help="Common points (half register, half validate).",
)
@click.option(
    "--layout",
    "point_layout",
    type=click.Choice(["planned", "uniform"]),
    default="planned",
    show_default=True,
    help="Common points at the planned positions (within ±0.1 m) or uniformly random in the volume.",
)
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False),
    help="Folder for the Fig.-12-like plot and the simulated readings as files.",
)
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the results as JSON.")
def network_command(
    seed: int, distance_noise_um: float, n_points: int, point_layout: str, out_dir: str | None, json_path: str | None
) -> None:
    """The paper's measurement-system uncertainty experiment (VI.A, eq. 14, Fig. 12)."""
    from rich.console import Console
    from rich.table import Table

    from aimmcal.session.experiments import NETWORK_FILES, NetworkRequest, network

    check_paths(folders=[out_dir], outputs=[json_path, *into(out_dir, *NETWORK_FILES)])
    request = NetworkRequest(
        seed=seed,
        distance_noise_um=distance_noise_um,
        n_points=n_points,
        point_layout=point_layout,
        out_dir=out_dir,
        json_path=json_path,
    )
    session = network(request)
    exp, s = session.experiment, session.document
    out = Console(markup=False)
    t = Table(
        title=f"VI.A: stations A and B, {n_points} common points ({point_layout}), σ_d = {distance_noise_um:g} µm, seed {seed}"
    )
    t.add_column("quantity")
    t.add_column("this run", justify="right")
    t.add_column("paper", justify="right")
    t.add_row("validation mean, A reference (mm)", f"{s['validation_mean_mm_ref_a']:.4f}", "0.0377")
    t.add_row("validation mean, B reference (mm)", f"{s['validation_mean_mm_ref_b']:.4f}", "0.0383")
    t.add_row("validation mean, errors in both (mm)", f"{s['validation_mean_mm_symmetric']:.4f}", "")
    t.add_row("transform error at validation points (mm)", f"{s['transform_error_mm']:.4f}", "")
    t.add_row("  predicted by its covariance (mm)", f"{s['transform_predicted_mm']:.4f}", "")
    t.add_row("transform rotation error (deg)", f"{s['transform_error_deg']:.2e}", "")
    t.add_row("transform translation error (mm)", f"{s['transform_error_origin_mm']:.4f}", "")
    t.add_row(
        "tracker positions, max 3D error A / B (mm)", f"{s['tracker_error_a_mm']:.4f} / {s['tracker_error_b_mm']:.4f}", "≤ 0.02"
    )
    t.add_row(
        "  predicted worst tracker 3D σ A / B (mm)", f"{s['tracker_predicted_a_mm']:.4f} / {s['tracker_predicted_b_mm']:.4f}", ""
    )
    t.add_row("network point error vs truth, A (mm)", f"{s['network_point_error_mm']:.4f}", "")
    t.add_row(f"one tracker with angles, {exp.single_tracker_spec.name} (mm)", f"{s['single_tracker_mean_mm']:.4f}", "≤ 0.075")
    t.add_row(f"{exp.igps_spec.name} (mm)", f"{s['igps_mean_mm']:.4f}", "≤ 0.3")
    t.add_row("σ0 of self-calibration A / B", f"{s['sigma0_a']:.3f} / {s['sigma0_b']:.3f}", "")
    out.print(t)
    if out_dir:
        d = Path(out_dir)
        out.print(f"wrote {d / 'fig12_common_point_errors.png'}, distances.csv and common_points_A/B.csv in {d}")
    if json_path:
        out.print(f"wrote {json_path}")


@experiment.command("base-station")
@click.option("--seed", default=0, show_default=True, type=bounded("--seed"), help="Seed of the simulation.")
@click.option(
    "--trials", default=200, show_default=True, type=bounded("experiment base-station --trials"), help="Monte Carlo trials."
)
@click.option(
    "--distance-noise-um",
    default=5.0,
    show_default=True,
    type=bounded("experiment base-station --distance-noise-um"),
    help="Tracker interferometer noise, 1 sigma (µm).",
)
@click.option(
    "--sensor-noise-um",
    default=2.0,
    show_default=True,
    type=bounded("experiment base-station --sensor-noise-um"),
    help="Laser displacement sensor noise, 1 sigma (µm).",
)
@click.option("--out", "out_dir", type=click.Path(file_okay=False), help="Folder for the error histogram.")
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the results as JSON.")
def base_station_command(
    seed: int, trials: int, distance_noise_um: float, sensor_noise_um: float, out_dir: str | None, json_path: str | None
) -> None:
    """Monte Carlo of the chain network → station frame → sensor readings → target → TCP in world."""
    from rich.console import Console
    from rich.table import Table

    from aimmcal.session.experiments import BaseStationRequest, base_station

    check_paths(folders=[out_dir], outputs=[json_path, *into(out_dir, "base_station_tcp_errors.png")])
    request = BaseStationRequest(
        seed=seed,
        trials=trials,
        distance_noise_um=distance_noise_um,
        sensor_noise_um=sensor_noise_um,
        out_dir=out_dir,
        json_path=json_path,
    )
    session = base_station(request)
    s = session.document
    out = Console(markup=False)
    t = Table(
        title=f"Base-station chain, {trials} trials, σ_d = {distance_noise_um:g} µm, σ_sensor = {sensor_noise_um:g} µm, seed {seed}"
    )
    t.add_column("quantity")
    t.add_column("value", justify="right")
    t.add_row("TCP error in world, mean / RMS (mm)", f"{s['tcp_error_mean_mm']:.4f} / {s['tcp_error_rms_mm']:.4f}")
    t.add_row("TCP error 95th percentile / max (mm)", f"{s['tcp_error_p95_mm']:.4f} / {s['tcp_error_max_mm']:.4f}")
    t.add_row("predicted 3D σ (mm)", f"{s['tcp_predicted_sigma3d_mm']:.4f}")
    t.add_row("station-pose term RMS (mm)", f"{s['station_term_rms_mm']:.4f}")
    t.add_row("sensor-reading term RMS (mm)", f"{s['reading_term_rms_mm']:.4f}")
    t.add_row(
        "predicted variance share: station pose / readings",
        f"{100 * s['predicted_share_station_pose']:.1f} % / {100 * s['predicted_share_sensor_readings']:.1f} %",
    )
    t.add_row("dominant term", str(s["dominant_term"]))
    for key, label in (("sphere_centre", "free fit, 3 sensors"), ("adjusted_centre", "adjusted to the layout")):
        t.add_row(
            f"sphere centres ({label}): RMS / 99.9 % / max 3D error (mm)",
            f"{s[key + '_error_rms_mm']:.4f} / {s[key + '_error_p999_mm']:.4f} / {s[key + '_error_max_mm']:.4f}",
        )
        t.add_row("  predicted 3D σ (mm)", f"{s[key + '_predicted_sigma3d_mm']:.4f}")
    t.add_row("all trials below 0.1 mm (paper's claim)", "yes" if s["below_0.1_mm"] else "NO")
    out.print(t)
    for path in session.written:
        out.print(f"wrote {path}")
    if json_path:
        out.print(f"wrote {json_path}")
