"""``aimmcal experiment network|base-station|guidance`` as one call each.

:func:`network` runs the paper's measurement-system uncertainty experiment (VI.A, eq. 14, Fig. 12) and
writes the Fig.-12-like plot and the simulated readings into ``--out`` (all four files or none);
:func:`base_station` the Monte Carlo of the chain network → station frame → sensor readings → target →
TCP in world, with its error histogram; :func:`guidance` the Monte Carlo of the multi-level vision
guidance (IV.C), with an example CCD image. Each writes its summary as ``--json``; the command prints
the tables.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aimmcal.errors import DataError
from aimmcal.result import Completed

__all__ = [
    "BaseStationRequest",
    "ExperimentSession",
    "GuidanceRequest",
    "NetworkRequest",
    "base_station",
    "guidance",
    "network",
]

#: The files ``experiment network --out`` writes.
NETWORK_FILES = ("fig12_common_point_errors.png", "common_points_A.csv", "common_points_B.csv", "distances.csv")


@dataclass(frozen=True, eq=False)
class ExperimentSession(Completed):
    """What an experiment did: the ``experiment`` (the library's result), the ``document`` (``--json``)
    and the files written into ``--out`` (``written``; empty without ``--out``)."""

    experiment: object
    document: dict
    written: tuple[Path, ...] = ()

    @property
    def message(self) -> str:
        return f"{len(self.written)} file(s) written"


def _write_json(path: str | None, doc: dict, **kw) -> None:
    from aimmcal.io.atomic import atomic_write_text

    if path:
        atomic_write_text(path, json.dumps(doc, indent=2, **kw) + "\n")


def _positive(value: float, name: str) -> float:
    if not (np.isfinite(value) and value > 0):
        raise DataError(f"must be a finite number > 0, got {value}", source=name)
    return value


@dataclass(frozen=True)
class NetworkRequest:
    """What ``aimmcal experiment network`` is asked to do (its options; µm).

    >>> NetworkRequest().n_points
    50
    """

    seed: int = 0
    distance_noise_um: float = 5.0
    n_points: int = 50
    point_layout: str = "planned"
    out_dir: str | None = None
    json_path: str | None = None


def _network_files(exp, out_dir: str) -> tuple[Path, ...]:
    """The plot, both stations' common points and the distance readings, all four or none."""
    from aimmcal.experiments.network import plot_network_experiment
    from aimmcal.io.outdir import files_into
    from aimmcal.metrology.files import save_distance_readings, save_point_set
    from aimmcal.metrology.network import network_point_set

    d = Path(out_dir)
    with files_into(d) as stage:
        plot_network_experiment(exp, str(stage / NETWORK_FILES[0]))
        save_point_set(stage / NETWORK_FILES[1], network_point_set(exp.solution_a, "A"))
        save_point_set(stage / NETWORK_FILES[2], network_point_set(exp.solution_b, "B"))
        save_distance_readings(stage / NETWORK_FILES[3], {"A": exp.readings_a, "B": exp.readings_b})
    return tuple(d / f for f in NETWORK_FILES)


def network(request: NetworkRequest) -> ExperimentSession:
    """Run ``aimmcal experiment network`` (module docs); the path rule is the caller's."""
    from aimmcal.experiments.network import run_network_experiment
    from aimmcal.io.outdir import check_outputs

    _positive(request.distance_noise_um, "--distance-noise-um")
    check_outputs(request.out_dir, request.json_path)
    exp = run_network_experiment(
        seed=request.seed,
        distance_noise_um=request.distance_noise_um,
        n_points=request.n_points,
        n_register=request.n_points // 2,
        points=request.point_layout,
    )
    written = _network_files(exp, request.out_dir) if request.out_dir else ()
    doc = exp.summary()
    _write_json(request.json_path, doc, allow_nan=True)
    return ExperimentSession(experiment=exp, document=doc, written=written)


@dataclass(frozen=True)
class BaseStationRequest:
    """What ``aimmcal experiment base-station`` is asked to do (its options; µm).

    >>> BaseStationRequest().trials
    200
    """

    seed: int = 0
    trials: int = 200
    distance_noise_um: float = 5.0
    sensor_noise_um: float = 2.0
    out_dir: str | None = None
    json_path: str | None = None


def _base_station_histogram(exp, path: Path) -> None:
    """The TCP error and its two terms over the trials (µm), as a PNG."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from aimmcal.io.atomic import atomic_write_bytes

    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    ax.hist(exp.tcp_errors * 1e3, bins=30, alpha=0.7, label="TCP in world")
    ax.hist(exp.station_term_errors * 1e3, bins=30, alpha=0.5, label="station-pose term")
    ax.hist(exp.reading_term_errors * 1e3, bins=30, alpha=0.5, label="sensor-reading term")
    ax.set_xlabel("3D error (µm)")
    ax.set_ylabel("trials")
    ax.legend()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def base_station(request: BaseStationRequest) -> ExperimentSession:
    """Run ``aimmcal experiment base-station`` (module docs); the path rule is the caller's."""
    from aimmcal.experiments.base_station import run_base_station_experiment
    from aimmcal.io.outdir import check_outputs

    _positive(request.distance_noise_um, "--distance-noise-um")
    _positive(request.sensor_noise_um, "--sensor-noise-um")
    check_outputs(request.out_dir, request.json_path)
    exp = run_base_station_experiment(
        seed=request.seed,
        trials=request.trials,
        distance_noise_um=request.distance_noise_um,
        sensor_noise_um=request.sensor_noise_um,
    )
    written: tuple[Path, ...] = ()
    if request.out_dir:
        path = Path(request.out_dir) / "base_station_tcp_errors.png"
        _base_station_histogram(exp, path)
        written = (path,)
    doc = exp.summary()
    _write_json(request.json_path, doc, allow_nan=True)
    return ExperimentSession(experiment=exp, document=doc, written=written)


@dataclass(frozen=True)
class GuidanceRequest:
    """What ``aimmcal experiment guidance`` is asked to do (its options; mm and degrees).

    >>> GuidanceRequest().rough_base
    'ir'
    """

    trials: int = 1000
    seed: int = 1
    max_parking_mm: float = 50.0
    max_yaw_deg: float = 0.5
    render_trials: int = 3
    rough_base: str = "ir"
    out_dir: str | None = None
    json_path: str | None = None


def _example_image(exp, out_dir: str) -> tuple[Path, ...]:
    """The example CCD image with the detected rings drawn, when a trial was rendered and it encodes."""
    import cv2

    from aimmcal.io.atomic import atomic_write_bytes

    if exp.example_image is None:
        return ()
    ok, buf = cv2.imencode(".png", exp.example_image)
    if not ok:
        return ()
    path = Path(out_dir) / "guidance_ccd_example.png"
    atomic_write_bytes(path, buf.tobytes())
    return (path,)


def guidance(request: GuidanceRequest, *, progress: Callable[[int, int], None] | None = None) -> ExperimentSession:
    """Run ``aimmcal experiment guidance`` (module docs); ``progress(done, total)`` once with ``done`` 0
    when the checks have passed and the trials start, then after each trial. The path rule is the caller's."""
    from aimmcal.experiments.guidance import run_guidance_experiment
    from aimmcal.io.outdir import check_outputs

    check_outputs(request.out_dir, request.json_path)
    if progress:
        progress(0, request.trials)
    exp = run_guidance_experiment(
        trials=request.trials,
        seed=request.seed,
        max_parking_error_mm=request.max_parking_mm,
        max_parking_yaw_deg=request.max_yaw_deg,
        render_trials=request.render_trials,
        rough_base=request.rough_base,
        progress=progress,
    )
    written = _example_image(exp, request.out_dir) if request.out_dir else ()
    _write_json(request.json_path, exp.summary, allow_nan=True)
    return ExperimentSession(experiment=exp, document=exp.summary, written=written)
