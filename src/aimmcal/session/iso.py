"""``aimmcal iso9283`` and ``aimmcal uncertainty-map`` as one call each.

:func:`iso9283` reads a measurement file with ``pose`` and ``cycle`` columns and computes the ISO 9283
pose accuracy AP and repeatability RP (:func:`aimmcal.iso9283.iso9283_from_measurements`).
:func:`uncertainty_map` calibrates from a measurement file (``--method joint``) and maps the predicted
TCP error over the task workspace, checked by a Monte Carlo of the whole fit
(:func:`aimmcal.uncertainty_map.uncertainty_map`); it draws ``uncertainty_map.png`` into ``--out``.
Both write their summary as ``--json``.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aimmcal.errors import DataError
from aimmcal.result import Completed

__all__ = [
    "ISO9283Request",
    "ISO9283Session",
    "UncertaintyMapRequest",
    "UncertaintyMapSession",
    "iso9283",
    "parse_grid",
    "uncertainty_map",
]

_UNITS = {"length": "mm", "angle": "deg"}


def _write_json(path: str | None, doc: dict) -> None:
    from aimmcal.io.atomic import atomic_write_text

    if path:
        atomic_write_text(path, json.dumps(doc, indent=2, allow_nan=True) + "\n")


@dataclass(frozen=True)
class ISO9283Request:
    """What ``aimmcal iso9283`` is asked to do (the options of ``aimmcal iso9283 --help``).

    >>> ISO9283Request(robot="kuka-kr500", data_path="iso.csv").json_path is None
    True
    """

    robot: str
    data_path: str
    json_path: str | None = None


@dataclass(frozen=True, eq=False)
class ISO9283Session(Completed):
    """What :func:`iso9283` did: the ``model``, the figures ``iso`` (:class:`aimmcal.iso9283.ISO9283Result`),
    whether the file has fewer cycles than the standard asks for (``few_cycles``) and the ``document`` (``--json``)."""

    model: object
    iso: object
    few_cycles: bool
    document: dict

    @property
    def message(self) -> str:
        return f"AP {self.iso.AP_mm:.4f} mm, RP {self.iso.RP_mm:.4f} mm over {self.iso.cycles} cycles"


def iso9283(request: ISO9283Request) -> ISO9283Session:
    """Run ``aimmcal iso9283`` (module docs); the path rule is the caller's."""
    from aimmcal.io.measurements import read_measurements
    from aimmcal.io.outdir import check_outputs
    from aimmcal.io.robot_file import load_robot
    from aimmcal.iso9283 import STANDARD_CYCLES, iso9283_from_measurements

    check_outputs(None, request.json_path)
    model = load_robot(request.robot)
    f = read_measurements(request.data_path, model, extra_columns=("pose", "cycle"))
    res = iso9283_from_measurements(model, f.measurements, f.extra["pose"], f.extra["cycle"])
    doc = {"units": dict(_UNITS), "robot": model.name, "data": str(request.data_path), "iso9283": res.to_dict()}
    _write_json(request.json_path, doc)
    return ISO9283Session(model=model, iso=res, few_cycles=res.cycles < STANDARD_CYCLES, document=doc)


def parse_grid(text: str) -> tuple[int, int, int]:
    """``"5,5,3"`` -> ``(5, 5, 3)`` (DataError naming ``--grid``).

    >>> parse_grid("5, 5, 3")
    (5, 5, 3)
    """
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != 3 or any(not p.isdigit() or not 1 <= int(p) <= 50 for p in parts):
        raise DataError(f"expected three integers 1..50 separated by commas, e.g. 5,5,3; got {text!r}", source="--grid")
    return tuple(int(p) for p in parts)  # type: ignore[return-value]


@dataclass(frozen=True)
class UncertaintyMapRequest:
    """What ``aimmcal uncertainty-map`` is asked to do (the options of ``aimmcal uncertainty-map --help``).

    >>> UncertaintyMapRequest(robot="kuka-kr500", data_path="m.csv").grid
    '5,5,3'
    """

    robot: str
    data_path: str
    task_path: str | None = None
    grid: str = "5,5,3"
    draws: int = 50
    repeatability_urad: float = 0.0
    seed: int = 0
    out_dir: str | None = None
    json_path: str | None = None


@dataclass(frozen=True, eq=False)
class UncertaintyMapSession(Completed):
    """What :func:`uncertainty_map` did: the map ``umap`` (:class:`aimmcal.uncertainty_map.UncertaintyMap`),
    the figure written (``figure``, or None without ``--out``) and the ``document`` (``--json``)."""

    umap: object
    figure: Path | None
    document: dict

    @property
    def message(self) -> str:
        d = self.document["uncertainty_map"]
        return f"predicted mean {d['predicted_mean_mm']:.4f} mm over {d['points']} grid points"


def _check_map(request: UncertaintyMapRequest) -> tuple[int, int, int]:
    """The grid, the repeatability and the outputs; returns the grid's shape."""
    from aimmcal.io.outdir import check_outputs

    shape = parse_grid(request.grid)
    if not np.isfinite(request.repeatability_urad) or request.repeatability_urad < 0:
        raise DataError(f"must be a finite number >= 0, got {request.repeatability_urad}", source="--repeatability-urad")
    check_outputs(request.out_dir, request.json_path)
    return shape


def uncertainty_map(
    request: UncertaintyMapRequest, *, busy: Callable[[str], contextlib.AbstractContextManager] | None = None
) -> UncertaintyMapSession:
    """Run ``aimmcal uncertainty-map`` (module docs); ``busy(text)``: a context manager shown while it calibrates
    and maps. The path rule is the caller's."""
    from aimmcal.identification.pipeline import calibrate
    from aimmcal.io.joints import read_joint_csv
    from aimmcal.io.measurements import read_measurements
    from aimmcal.io.robot_file import load_robot
    from aimmcal.uncertainty_map import uncertainty_map as map_uncertainty

    shape = _check_map(request)
    nominal = load_robot(request.robot)
    mf = read_measurements(request.data_path, nominal)
    task_q = read_joint_csv(request.task_path, nominal) if request.task_path else None
    rng = np.random.default_rng(request.seed)
    with (busy or (lambda text: contextlib.nullcontext()))(f"calibrating and mapping ({request.draws} Monte Carlo refits) …"):
        run = calibrate(nominal, mf.measurements, rng=rng, split=mf.split)
        umap = map_uncertainty(
            run.result,
            run.calibration,
            run.calibration.q if task_q is None else task_q,
            rng,
            shape=shape,
            joint_sigma_rad=request.repeatability_urad * 1e-6,
            draws=request.draws,
        )
    figure = None
    if request.out_dir:
        from aimmcal.report.maps import plot_uncertainty_map

        Path(request.out_dir).mkdir(parents=True, exist_ok=True)
        figure = Path(request.out_dir) / "uncertainty_map.png"
        plot_uncertainty_map(umap, figure)
    doc = {"units": dict(_UNITS), "robot": nominal.name, "data": str(request.data_path), "uncertainty_map": umap.to_dict()}
    _write_json(request.json_path, doc)
    return UncertaintyMapSession(umap=umap, figure=figure, document=doc)
