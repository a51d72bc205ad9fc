"""The workshop description: hall, devices, workstations, the AIMM (design and certified values)
— and, for the digital twin only, a ``simulation:`` section (the as-built arm) and an
``errors:`` section (the error budget, :mod:`aimmcal.simulation.budget`).

:func:`load_workshop` returns the :class:`Workshop` (what the procedure may know);
:func:`aimmcal.simulation.workshop.load_workshop_and_simulation` also reads the twin's sections
into a :class:`~aimmcal.simulation.workshop.Simulation` (what only the twin may know). The two
never meet in one object, and this module imports nothing of :mod:`aimmcal.simulation`.
The design values the procedure derives from the workshop — each base station's certified
geometry and the end-effector's sphere target (:func:`station_designs`), the target turned by its
symmetry (:func:`rotated`) — are here too.

A workshop file is YAML (``format: aimmcal-workshop/1``), read with
:func:`aimmcal.io.yaml_io.parse_yaml` (no aliases, no duplicate keys, bounded size); every key
is documented in ``docs/workshop.md``, every unknown key is an error and every size has a
documented limit (:data:`LIMITS`), checked before any work. Lengths are mm and
angles degrees in the file; ``rpy`` triples are intrinsic X-Y-Z (``Rx·Ry·Rz``, the convention of
:func:`aimmcal.transforms.from_xyz_euler`). :func:`default_workshop_dict` is the built-in
workshop that reproduces the paper's set-up: a KR500 on a mobile platform in a 10 m hall, with
base stations around two workstations, two observation stations of four laser trackers, and an
infrared camera array.
"""

from __future__ import annotations

import copy
import functools
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from aimmcal.errors import DataError
from aimmcal.io.atomic import atomic_write_text
from aimmcal.io.text import MAX_YAML_BYTES, read_text
from aimmcal.io.yaml_io import dump_yaml, parse_yaml
from aimmcal.kinematics.model import KinematicModel
from aimmcal.kinematics.presets import PRESETS
from aimmcal.metrology.base_station import BaseStation, SphereTarget, design_base_station
from aimmcal.metrology.station_model import (
    SPHERE_RADIUS_TOLERANCE_MM,
    STATION_TOLERANCE_MM,
    TARGET_TOLERANCE_MM,
    certified_station,
    certified_target,
)
from aimmcal.transforms import Array, from_xyz_euler, invert, rot_z, translation

FORMAT = "aimmcal-workshop/1"


def _check_in_hall(hall: Array, source: str, points: list[tuple[str, Array]]) -> None:
    """Every device and workstation inside the hall box ``[0, size]`` (mm): a hall too small for its
    devices is a unit or typing error (a 1 mm hall), not a workshop."""
    for what, p in points:
        p = np.asarray(p, dtype=float)
        if not ((p >= 0.0) & (p <= hall)).all():
            raise DataError(
                f"{what} at [{', '.join(f'{v:.6g}' for v in p)}] mm is outside the hall [0, "
                f"{hall[0]:g}] × [0, {hall[1]:g}] × [0, {hall[2]:g}] mm",
                source=f"{source}: hall.size",
            )


def _pose(xyz: Any, rpy_deg: Any = (0.0, 0.0, 0.0)) -> Array:
    return from_xyz_euler(np.asarray(xyz, float), np.asarray(rpy_deg, float), "XYZ", degrees=True)


#: The built-in workstations' task volume (mm, in the platform frame of the nominal parking pose):
#: the part, a 1.4 m deep × 3 m wide × 1.4 m high box in front of the platform, which the
#: workstation's base stations surround (the paper places them "near the processing position").
TASK_VOLUME = {"min": [1300.0, -1500.0, 100.0], "max": [2700.0, 1500.0, 1500.0]}


def default_workshop_dict() -> dict[str, Any]:
    """The built-in workshop as the content of a workshop file (mm, degrees)."""
    # Workstation 1 puts the base where the paper's Table 2 says the IR array located it.
    base1 = _pose([3497.934, 4302.207, 520.342], [0, 0, 35])
    mount = translation([400.0, 0.0, 520.342])
    plat1 = base1 @ invert(mount)

    def station(name: str, ws: str, base: Array, xyz_base: list[float], facing: str) -> dict[str, Any]:
        """A base station at ``xyz_base`` (base frame); its z axis towards the arm (see docs)."""
        p = base[:3, :3] @ np.asarray(xyz_base, float) + base[:3, 3]
        if facing == "up":
            rpy = [0.0, 0.0, 0.0]
        else:  # facing the base horizontally: z towards the base's z axis at the station height
            d = base[:2, 3] - p[:2]
            yaw = np.degrees(np.arctan2(d[1], d[0]))
            rpy = [0.0, 90.0, 0.0]  # z_station -> +x, then turn towards the base
            return {
                "name": name,
                "workstation": ws,
                "xyz": [float(v) for v in p],
                "rpy": [rpy[0], rpy[1], 0.0],
                "yaw_deg": float(yaw),
            }
        return {"name": name, "workstation": ws, "xyz": [float(v) for v in p], "rpy": rpy, "yaw_deg": 0.0}

    yaw2 = 125.0
    base2 = _pose([6400.0, 6200.0, 520.342], [0, 0, yaw2])
    plat2 = base2 @ invert(mount)
    stations = [
        station("BS1", "WS1", base1, [1700.0, -700.0, -250.0], "up"),
        station("BS2", "WS1", base1, [1900.0, 800.0, 300.0], "up"),
        station("BS3", "WS1", base1, [1300.0, 200.0, -450.0], "up"),
        station("BS4", "WS1", base1, [2300.0, 100.0, 900.0], "side"),
        station("BS5", "WS1", base1, [1500.0, 1500.0, 1100.0], "side"),
        station("BS6", "WS1", base1, [1200.0, -1700.0, 600.0], "side"),
        station("BS10", "WS1", base1, [2100.0, -1300.0, 150.0], "up"),
        station("BS11", "WS1", base1, [800.0, 1700.0, -100.0], "up"),
        station("BS12", "WS1", base1, [2000.0, 500.0, -350.0], "up"),
        station("BS13", "WS1", base1, [1100.0, -1100.0, 900.0], "side"),
        station("BS14", "WS1", base1, [2200.0, -600.0, 700.0], "side"),
        station("BS15", "WS1", base1, [1400.0, 700.0, 500.0], "up"),
        station("BS7", "WS2", base2, [1700.0, -400.0, -200.0], "up"),
        station("BS8", "WS2", base2, [1800.0, 1000.0, 200.0], "up"),
        station("BS9", "WS2", base2, [1400.0, -1500.0, 500.0], "side"),
    ]
    trackers_a = [[1000.0, 1500.0, 300.0], [7500.0, 1800.0, 1800.0], [2500.0, 8200.0, 900.0], [6800.0, 7600.0, 4200.0]]
    trackers_b = [[9200.0, 3500.0, 600.0], [8800.0, 9300.0, 2500.0], [4200.0, 9500.0, 400.0], [9500.0, 6500.0, 4800.0]]
    return {
        "format": FORMAT,
        "name": "paper-default",
        "description": "KR500 on a mobile platform in a 10 m hall (Jian et al. 2021); two workstations",
        "units": {"length": "mm", "angle": "deg"},
        "hall": {"size": [10000.0, 10000.0, 10000.0]},
        "robot": "kuka-kr500",
        "platform": {
            "base_mounting": {"xyz": [400.0, 0.0, 520.342], "rpy": [0.0, 0.0, 0.0]},
            "balls": [
                [-700.0, -450.0, 900.0],
                [650.0, -480.0, 1100.0],
                [700.0, 420.0, 950.0],
                [-600.0, 500.0, 1250.0],
                [50.0, -520.0, 1400.0],
                [-250.0, 300.0, 800.0],
            ],
        },
        "end_effector": {
            "flange_target": {"xyz": [150.0, 120.0, 350.0], "rpy": [180.0, 0.0, 0.0]},
            "target_marker": {"xyz": [0.0, 0.0, -15.0], "rpy": [0.0, 0.0, 0.0]},
        },
        "cameras": {
            "ir": [
                {
                    "name": f"ir{k}",
                    "position": [float(x), float(y), 4500.0],
                    "look_at": [5000.0, 5000.0, 600.0],
                    "fx": 1000.0,
                    "width": 1280,
                    "height": 1024,
                    "dist": [-0.05, 0.01, 0.0, 0.0, 0.0],
                }
                for k, (x, y) in enumerate(
                    [(300, 300), (5000, 200), (9700, 300), (9800, 5000), (9700, 9700), (5000, 9800), (300, 9700), (200, 5000)]
                )
            ],
            "ccd": {"fx": 2400.0, "width": 1920, "height": 1200, "dist": [-0.08, 0.05, 0.0005, -0.0003, 0.0]},
        },
        # documented masses (design values): the end-effector payload and the KR 500 links, centres of
        # mass at mid-link in each link's frame; the as-built arm of the twin differs (errors.arm)
        "load": {
            "payload_kg": 125.0,
            "payload_com_mm": [0.0, 0.0, 250.0],
            "links": [
                {"mass_kg": 600.0, "com_mm": [-250.0, 522.5, 0.0]},
                {"mass_kg": 400.0, "com_mm": [-650.0, 0.0, 0.0]},
                {"mass_kg": 300.0, "com_mm": [-27.5, 0.0, 0.0]},
                {"mass_kg": 55.0, "com_mm": [0.0, 512.5, 0.0]},
                {"mass_kg": 35.0, "com_mm": [0.0, 0.0, 0.0]},
                {"mass_kg": 12.0, "com_mm": [0.0, 0.0, -145.0]},
            ],
        },
        "base_station_design": {
            "sphere_radius": 12.7,
            "sphere_half_spacing": 75.0,
            "sensor_sigma_um": 5.0,
            "ccd_mounting": {"xyz": [0.0, 0.0, -300.0], "rpy": [0.0, 0.0, 0.0]},
        },
        "stations": stations,
        "network": {
            "reference": "A",
            "observation_stations": {"A": trackers_a, "B": trackers_b},
            "sees": {"A": ["WS1"], "B": ["WS2"]},
            "monuments": [[500.0, 500.0, 0.0], [9500.0, 500.0, 0.0], [500.0, 9500.0, 0.0], [5000.0, 5000.0, 3000.0]],
            "common_points": 30,
            "common_region": {"min": [3000.0, 3000.0, 200.0], "max": [8000.0, 8500.0, 2800.0]},
            "distance_noise_um": 5.0,  # stated (data sheet) σ; the twin draws from errors.trackers
        },
        "workstations": [
            {
                "name": "WS1",
                "platform": {"xyz": [float(v) for v in plat1[:3, 3]], "yaw": 35.0},
                "task_poses": 60,
                "task_volume": {k: list(v) for k, v in TASK_VOLUME.items()},
            },
            {
                "name": "WS2",
                "platform": {"xyz": [float(v) for v in plat2[:3, 3]], "yaw": yaw2},
                "task_poses": 60,
                "task_volume": {k: list(v) for k, v in TASK_VOLUME.items()},
            },
        ],
        "procedure": {"rotations": 4, "branches": 3, "second_station_measurements": 10, "max_corrections": 6},
        "simulation": {
            "truth": "paper",
            "parking_error_mm": 25.0,
            "parking_error_deg": 0.5,
            "ir_pixel_sigma": 0.3,
            "ccd_pixel_sigma": 0.2,
        },
    }


@dataclass(frozen=True, eq=False)
class StationSpec:
    name: str
    workstation: str
    T_world_station: Array  # design (layout drawing); as installed it differs, the network measures it


@dataclass(frozen=True, eq=False)
class WorkstationSpec:
    name: str
    T_world_platform: Array  # where the platform is sent (nominal parking pose)
    task_poses: int
    #: The task volume (the part's box, mm) in the frame of the nominal parking pose, (2, 3) min/max
    #: rows, or None: task poses anywhere in the arm's joint space (docs/workshop.md, "Task volume").
    task_box_platform: Array | None = None


@dataclass(frozen=True, eq=False)
class Workshop:
    """A parsed workshop (mm, rad). See :func:`load_workshop`."""

    name: str
    hall_mm: Array
    robot: KinematicModel
    T_platform_base: Array
    balls_platform: Array
    T_flange_target: Array
    T_target_marker: Array
    T_station_camera: Array
    sphere_radius: float
    sphere_half_spacing: float
    sensor_sigma_mm: float
    stations: tuple[StationSpec, ...]
    trackers: dict[str, Array]
    sees: dict[str, tuple[str, ...]]
    reference: str
    monuments: Array
    common_points: int
    common_region: Array  # (2, 3)
    distance_noise_mm: float
    workstations: tuple[WorkstationSpec, ...]
    rotations: int
    branches: int
    second_station_measurements: int
    max_corrections: int
    source: str
    text: str
    plan: str = "all"  # procedure.plan: every planned configuration, or the designed order (docs/workshop.md)
    plan_budget: int | None = None  # procedure.budget: configurations of the designed plan at most
    visits: int = 3  # procedure.visits: visits of every measured configuration (the arm leaves and comes back)
    measurement_target_mm: float | None = None  # procedure.measurement_target_mm: stop the designed plan there
    controller: object = None  # the robot's controller axis mapping (aimmcal.kinematics.controller.ControllerMapping)
    arm_repeatability_urad: float | None = None  # the robot file's repeatability_urad (per-visit joint σ, µrad) or None
    load: object = None  # documented payload and link masses (aimmcal.kinematics.compliance.LoadModel) or None
    ir_cameras: tuple = ()  # the IR cameras as designed (aimmcal.vision.camera.Camera); the run calibrates their poses (eq. 7)
    ccd: object = None  # the stations' CCD camera intrinsics (aimmcal.vision.camera.Camera)

    def stations_at(self, workstation: str) -> tuple[StationSpec, ...]:
        return tuple(s for s in self.stations if s.workstation == workstation)

    def workstation(self, name: str) -> WorkstationSpec:
        for w in self.workstations:
            if w.name == name:
                return w
        raise DataError(f"no workstation {name!r}", source=self.source)


#: Documented maxima (and minima) of every size in a workshop file (docs/workshop.md, "Limits"):
#: a value outside is refused before any work, naming the key.
LIMITS: dict[str, tuple[int, int]] = {
    "workstations": (1, 32),
    "workstations[].task_poses": (1, 10_000),
    "stations": (1, 256),
    "platform.balls": (3, 64),
    "cameras.ir": (2, 64),
    "cameras.width": (16, 20_000),
    "cameras.height": (16, 20_000),
    "network.observation_stations": (1, 16),
    "network.observation_stations.<name>": (4, 32),
    "network.monuments": (0, 1_000),
    "network.common_points": (3, 5_000),
    "procedure.branches": (1, 16),
    "procedure.second_station_measurements": (2, 1_000),
    "procedure.max_corrections": (0, 100),
    "procedure.budget": (1, 10_000),
    "procedure.visits": (1, 100),
}
#: Longest name (workstation, station, observation station, camera) in characters.
MAX_NAME_CHARS = 64


def _count(v: Any, key: str, where: str) -> int:
    """``v`` as an int within ``LIMITS[key]`` (an integral float such as ``1e3`` is accepted)."""
    lo, hi = LIMITS[key]
    ok = not isinstance(v, bool) and isinstance(v, int | float) and np.isfinite(v) and float(v).is_integer()
    if not ok or not lo <= v <= hi:
        raise DataError(f"{key.rsplit('.', 1)[-1]}: expected an integer from {lo} to {hi}, got {v!r}", source=where)
    return int(v)


def _length(items: Any, key: str, where: str) -> Any:
    """``items`` if it has at most ``LIMITS[key][1]`` entries (the callers check the minimum)."""
    hi = LIMITS[key][1]
    if isinstance(items, list | dict) and len(items) > hi:
        raise DataError(f"{len(items)} entries, more than the limit of {hi}", source=where)
    return items


def _name(v: Any, where: str) -> str:
    """A name that may become part of a file name: no path separator, no '..', no control character."""
    if not isinstance(v, str) or not v.strip():
        raise DataError(f"expected a non-empty name, got {v!r}", source=where)
    if len(v) > MAX_NAME_CHARS:
        raise DataError(f"name of {len(v)} characters, the limit is {MAX_NAME_CHARS}", source=where)
    if "/" in v or "\\" in v or ".." in v or not v.isprintable() or v != v.strip():
        raise DataError(
            f"name {v!r} must not hold a path separator, '..', a control character or "
            "leading/trailing spaces (it becomes part of file names)",
            source=where,
        )
    return v


def _sigma(d: Any, key: str, where: str, default: float, upper: float) -> float:
    """A non-negative noise/size value below ``upper`` (in the file's unit)."""
    v = float(_get(d, key, where, default=default))
    if not 0 <= v <= upper:
        raise DataError(f"{key}: expected a value from 0 to {upper:g}, got {v!r}", source=where)
    return v


def _stated_sigma(d: Any, key: str, where: str, upper: float) -> float:
    """A device's published σ (required, > 0): the procedure weights the device's readings by it."""
    v = _sigma(d, key, where, ..., upper)
    if not v > 0:
        raise DataError(f"{key}: the device's stated σ must be > 0, got {v!r}", source=where)
    return v


#: The ``simulation:`` section's numbers: key -> (default, upper limit), in the file's units.
SIMULATION_VALUES: dict[str, tuple[float, float]] = {
    "parking_error_mm": (25.0, 1000.0),
    "parking_error_deg": (0.5, 45.0),
    "ir_pixel_sigma": (0.3, 100.0),
    "ccd_pixel_sigma": (0.2, 100.0),
}


def simulation_values(sim: Any, source: str) -> dict[str, float]:
    """The checked numbers of a ``simulation:`` section (the ``truth`` robot is the twin's to load).

    Every workshop reader refuses a bad section, also ``process``, which never builds a twin.
    """
    if not isinstance(sim, dict):
        raise DataError("expected a mapping", source=f"{source}: simulation")
    _check_keys(sim, {"truth", *SIMULATION_VALUES}, f"{source}: simulation")
    if not isinstance(sim.get("truth"), str | None):
        raise DataError("truth: expected a robot preset name or a robot file", source=f"{source}: simulation")
    return {k: _sigma(sim, k, f"{source}: simulation", d, hi) for k, (d, hi) in SIMULATION_VALUES.items()}


def _robot_ref(ref: str, folder: Path | None) -> str:
    """A robot preset name as is; a relative robot file path against the workshop file's folder."""
    if folder is None or ref in PRESETS or Path(ref).is_absolute():
        return ref
    return str(folder / ref)


_TOP = {
    "format",
    "name",
    "description",
    "units",
    "hall",
    "robot",
    "platform",
    "end_effector",
    "base_station_design",
    "cameras",
    "stations",
    "network",
    "workstations",
    "procedure",
    "simulation",
    "errors",
    "load",
}


def _get(d: Any, key: str, where: str, kind: type | tuple = (int, float), default: Any = ...) -> Any:
    if not isinstance(d, dict):
        raise DataError(f"expected a mapping, got {type(d).__name__}", source=where)
    if key not in d:
        if default is ...:
            raise DataError(f"missing key {key!r}", source=where)
        return default
    v = d[key]
    if kind == (int, float) and (isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v)):
        raise DataError(f"{key}: expected a finite number, got {v!r}", source=where)
    if kind not in ((int, float),) and not isinstance(v, kind):
        raise DataError(f"{key}: expected {getattr(kind, '__name__', kind)}, got {type(v).__name__}", source=where)
    return v


def _vec(v: Any, n: int, where: str) -> Array:
    numbers = isinstance(v, list) and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
    a = np.asarray(v, dtype=float) if numbers else None
    if a is None or a.shape != (n,) or not np.isfinite(a).all():
        raise DataError(f"expected a list of {n} finite numbers, got {v!r}", source=where)
    return a


def _task_box(d: Any, where: str) -> Array:
    """A workstation's ``task_volume: {min: [x, y, z], max: [x, y, z]}`` (mm, platform frame) as (2, 3)."""
    _check_keys(d, {"min", "max"}, where)
    box = np.array([_vec(_get(d, k, where, list), 3, f"{where}.{k}") for k in ("min", "max")])
    if not (box[1] > box[0]).all():
        raise DataError(f"max must exceed min on every axis, got min {box[0].tolist()} max {box[1].tolist()}", source=where)
    if (np.abs(box) > 1e5).any():
        raise DataError("expected coordinates within ±100 m of the platform (mm)", source=where)
    return box


def _pose_of(d: Any, where: str) -> Array:
    if not isinstance(d, dict) or set(d) - {"xyz", "rpy"}:
        raise DataError("expected {xyz: [x, y, z], rpy: [rx, ry, rz]}", source=where)
    return _pose(_vec(d.get("xyz"), 3, f"{where}.xyz"), _vec(d.get("rpy", [0.0, 0.0, 0.0]), 3, f"{where}.rpy"))


def _check_keys(d: Any, allowed: set[str], where: str) -> None:
    if not isinstance(d, dict):
        raise DataError(f"expected a mapping, got {type(d).__name__}", source=where)
    bad = set(d) - allowed
    if bad:
        raise DataError(f"unknown key(s) {sorted(bad)} (expected some of {sorted(allowed)})", source=where)


def workshop_from_dict(data: Any, source: str = "workshop", text: str = "", *, folder: Path | None = None) -> Workshop:
    """Validate and convert the content of a workshop file (design values only).

    ``folder`` (the workshop file's folder) is where relative robot file paths are resolved. The
    ``simulation:`` and ``errors:`` sections are the twin's (:mod:`aimmcal.simulation.workshop`):
    they must be mappings (``errors`` may name a profile) and are not read here.
    """
    return _parse(data, source, text, folder=folder)


def _parse(data: Any, source: str, text: str, *, folder: Path | None = None) -> Workshop:
    _check_keys(data, _TOP, source)
    simulation_values(data.get("simulation", {}), source)  # the twin's section: checked here, read by the twin
    if not isinstance(data.get("errors"), dict | str | None):
        raise DataError("expected a profile name or a mapping", source=f"{source}: errors")
    desc = data.get("description", "")
    if not isinstance(desc, str) or len(desc) > 10_000:
        raise DataError("expected a text of at most 10000 characters", source=f"{source}: description")
    if data.get("format", FORMAT) != FORMAT:
        raise DataError(f"unsupported format {data.get('format')!r} (expected {FORMAT!r})", source=source)
    units = data.get("units", {"length": "mm", "angle": "deg"})
    if units != {"length": "mm", "angle": "deg"}:
        raise DataError(f"workshop files use units {{length: mm, angle: deg}}, got {units}", source=f"{source}: units")
    hall = _vec(_get(data.get("hall", {}), "size", f"{source}: hall", list), 3, f"{source}: hall.size")
    if not ((hall > 0) & (hall <= 1e6)).all():
        raise DataError(f"expected 3 sizes in (0, 1e6] mm, got {hall.tolist()}", source=f"{source}: hall.size")
    try:
        from aimmcal.io.robot_info import load_robot_info

        info = load_robot_info(_robot_ref(_get(data, "robot", source, str), folder))
        robot = info.model
    except DataError as exc:
        raise DataError(str(exc), source=f"{source}: robot") from None
    plat = data.get("platform", {})
    _check_keys(plat, {"base_mounting", "balls"}, f"{source}: platform")
    T_pb = _pose_of(_get(plat, "base_mounting", f"{source}: platform", dict), f"{source}: platform.base_mounting")
    balls = _length(_get(plat, "balls", f"{source}: platform", list), "platform.balls", f"{source}: platform")
    try:
        balls = np.asarray(balls, dtype=float)
    except (TypeError, ValueError):
        raise DataError("balls must be a list of >= 3 [x, y, z]", source=f"{source}: platform") from None
    if balls.ndim != 2 or balls.shape[1] != 3 or balls.shape[0] < 3 or not np.isfinite(balls).all():
        raise DataError(f"balls must be a list of >= 3 [x, y, z], got shape {balls.shape}", source=f"{source}: platform")
    ee = data.get("end_effector", {})
    _check_keys(ee, {"flange_target", "target_marker"}, f"{source}: end_effector")
    T_ft = _pose_of(_get(ee, "flange_target", f"{source}: end_effector", dict), f"{source}: end_effector.flange_target")
    T_tm = _pose_of(_get(ee, "target_marker", f"{source}: end_effector", dict), f"{source}: end_effector.target_marker")
    bsd = data.get("base_station_design", {})
    _check_keys(bsd, {"sphere_radius", "sphere_half_spacing", "sensor_sigma_um", "ccd_mounting"}, f"{source}: base_station_design")
    T_sc = _pose_of(bsd.get("ccd_mounting", {"xyz": [0.0, 0.0, -300.0]}), f"{source}: base_station_design.ccd_mounting")
    stations = []
    raw_st = _length(_get(data, "stations", source, list), "stations", f"{source}: stations")
    raw_ws = _length(_get(data, "workstations", source, list), "workstations", f"{source}: workstations")
    ws_names = [w.get("name") if isinstance(w, dict) else None for w in raw_ws]
    if not raw_st:
        raise DataError("at least one base station is needed", source=f"{source}: stations")
    for i, s in enumerate(raw_st):
        where = f"{source}: stations[{i}]"
        _check_keys(s, {"name", "workstation", "xyz", "rpy", "yaw_deg"}, where)
        name = _name(_get(s, "name", where, str), f"{where}.name")
        ws = _get(s, "workstation", where, str)
        if ws not in ws_names:
            raise DataError(f"workstation {ws!r} is not defined", source=where)
        T = _pose(_vec(_get(s, "xyz", where, list), 3, f"{where}.xyz"), [0.0, 0.0, float(_get(s, "yaw_deg", where, default=0.0))])
        T = T @ _pose([0.0, 0.0, 0.0], _vec(s.get("rpy", [0.0, 0.0, 0.0]), 3, f"{where}.rpy"))
        stations.append(StationSpec(name, ws, T))
    if len({s.name for s in stations}) != len(stations):
        raise DataError("station names must be unique", source=f"{source}: stations")
    net = _get(data, "network", source, dict)
    _check_keys(
        net,
        {"reference", "observation_stations", "sees", "monuments", "common_points", "common_region", "distance_noise_um"},
        f"{source}: network",
    )
    trackers = {}
    obs = _get(net, "observation_stations", f"{source}: network", dict)
    for k, v in _length(obs, "network.observation_stations", f"{source}: network.observation_stations").items():
        _name(k, f"{source}: network.observation_stations")
        _length(v, "network.observation_stations.<name>", f"{source}: network.observation_stations.{k}")
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise DataError("expected a list of [x, y, z]", source=f"{source}: network.observation_stations.{k}") from None
        if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] < 4 or not np.isfinite(a).all():
            raise DataError(f"needs >= 4 trackers [x, y, z], got shape {a.shape}", source=f"{source}: network.{k}")
        trackers[str(k)] = a
    sees = {}
    for k, v in _get(net, "sees", f"{source}: network", dict).items():
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            raise DataError(f"expected a list of workstation names, got {v!r}", source=f"{source}: network.sees.{k}")
        undefined = [x for x in v if x not in ws_names]
        if undefined:
            raise DataError(f"workstation(s) {undefined} are not defined", source=f"{source}: network.sees.{k}")
        sees[str(k)] = tuple(v)
    if set(sees) != set(trackers):
        raise DataError("'sees' must name the workstations each observation station sees", source=f"{source}: network")
    reference = _get(net, "reference", f"{source}: network", str)
    if reference not in trackers:
        raise DataError(f"reference {reference!r} is not an observation station", source=f"{source}: network")
    region = _get(net, "common_region", f"{source}: network", dict)
    _check_keys(region, {"min", "max"}, f"{source}: network.common_region")
    monuments = _length(_get(net, "monuments", f"{source}: network", list), "network.monuments", f"{source}: network.monuments")
    try:
        monuments = np.asarray(monuments, dtype=float).reshape(-1, 3)
    except (TypeError, ValueError):
        raise DataError("expected a list of [x, y, z]", source=f"{source}: network.monuments") from None
    if not np.isfinite(monuments).all():
        raise DataError("expected finite numbers", source=f"{source}: network.monuments")
    workstations = []
    for i, w in enumerate(raw_ws):
        where = f"{source}: workstations[{i}]"
        _check_keys(w, {"name", "platform", "task_poses", "task_volume"}, where)
        p = _get(w, "platform", where, dict)
        _check_keys(p, {"xyz", "yaw"}, f"{where}.platform")
        T = _pose(
            _vec(_get(p, "xyz", f"{where}.platform", list), 3, f"{where}.platform.xyz"),
            [0.0, 0.0, float(_get(p, "yaw", f"{where}.platform"))],
        )
        box = _task_box(w["task_volume"], f"{where}.task_volume") if "task_volume" in w else None
        workstations.append(
            WorkstationSpec(
                _name(_get(w, "name", where, str), f"{where}.name"),
                T,
                _count(_get(w, "task_poses", where), "workstations[].task_poses", where),
                box,
            )
        )
    if len(workstations) < 1:
        raise DataError("at least one workstation is needed", source=source)
    if len(set(ws_names)) != len(ws_names):
        raise DataError("workstation names must be unique", source=f"{source}: workstations")
    _check_in_hall(
        hall,
        source,
        [(f"stations[{i}] {s.name}", s.T_world_station[:3, 3]) for i, s in enumerate(stations)]
        + [(f"network.observation_stations.{k} tracker {j}", a[j]) for k, a in trackers.items() for j in range(len(a))]
        + [(f"network.monuments[{j}]", m) for j, m in enumerate(monuments)]
        + [(f"workstations[{i}] {w.name} platform", w.T_world_platform[:3, 3]) for i, w in enumerate(workstations)],
    )
    proc = data.get("procedure", {})
    _check_keys(
        proc,
        {
            "rotations",
            "branches",
            "second_station_measurements",
            "max_corrections",
            "plan",
            "budget",
            "visits",
            "measurement_target_mm",
        },
        f"{source}: procedure",
    )
    plan = _get(proc, "plan", f"{source}: procedure", str, default="all")
    if plan not in ("all", "designed"):
        raise DataError(f"plan: expected all or designed, got {plan!r}", source=f"{source}: procedure")
    plan_budget = proc.get("budget")
    if plan_budget is not None:
        plan_budget = _count(_get(proc, "budget", f"{source}: procedure"), "procedure.budget", f"{source}: procedure")
    target = proc.get("measurement_target_mm")
    if target is not None:
        target = float(_get(proc, "measurement_target_mm", f"{source}: procedure"))
        if not target > 0:
            raise DataError(f"measurement_target_mm: must be > 0, got {target}", source=f"{source}: procedure")
    ir_cameras, ccd = _cameras(data.get("cameras"), f"{source}: cameras")
    load = None
    if "load" in data:
        from aimmcal.io.robot_file import _load_from_dict

        load, _ = _load_from_dict({"load": data["load"]}, robot.n_joints, source)
    rotations = _get(proc, "rotations", f"{source}: procedure", default=4)
    if rotations not in (1, 2, 4) or isinstance(rotations, bool):
        raise DataError(f"rotations must be 1, 2 or 4 (the target's symmetry), got {rotations}", source=f"{source}: procedure")
    return Workshop(
        name=_name(data["name"], f"{source}: name") if "name" in data else Path(source).stem,
        hall_mm=hall,
        robot=robot,
        T_platform_base=T_pb,
        balls_platform=balls,
        T_flange_target=T_ft,
        T_target_marker=T_tm,
        T_station_camera=T_sc,
        sphere_radius=_sigma(bsd, "sphere_radius", f"{source}: base_station_design", 12.7, 1000.0),
        sphere_half_spacing=_sigma(bsd, "sphere_half_spacing", f"{source}: base_station_design", 75.0, 1000.0),
        sensor_sigma_mm=_sigma(bsd, "sensor_sigma_um", f"{source}: base_station_design", 5.0, 1e4) / 1000.0,
        stations=tuple(stations),
        trackers=trackers,
        sees=sees,
        reference=reference,
        monuments=monuments,
        common_points=_count(_get(net, "common_points", f"{source}: network"), "network.common_points", f"{source}: network"),
        common_region=np.array(
            [
                _vec(region.get("min"), 3, f"{source}: network.common_region.min"),
                _vec(region.get("max"), 3, f"{source}: network.common_region.max"),
            ]
        ),
        distance_noise_mm=_stated_sigma(net, "distance_noise_um", f"{source}: network", 1e4) / 1000.0,
        workstations=tuple(workstations),
        rotations=rotations,
        branches=_count(_get(proc, "branches", f"{source}: procedure", default=3), "procedure.branches", f"{source}: procedure"),
        second_station_measurements=_count(
            _get(proc, "second_station_measurements", f"{source}: procedure", default=10),
            "procedure.second_station_measurements",
            f"{source}: procedure",
        ),
        max_corrections=_count(
            _get(proc, "max_corrections", f"{source}: procedure", default=6), "procedure.max_corrections", f"{source}: procedure"
        ),
        plan=plan,
        plan_budget=plan_budget,
        visits=_count(_get(proc, "visits", f"{source}: procedure", default=3), "procedure.visits", f"{source}: procedure"),
        measurement_target_mm=target,
        source=source,
        text=text,
        load=load,
        controller=info.controller,
        arm_repeatability_urad=info.repeatability_urad,
        ir_cameras=ir_cameras,
        ccd=ccd,
    )


def _camera(c: Any, where: str, *, name: str, pose: Array | None):
    from aimmcal.vision.camera import Camera

    _check_keys(c, {"name", "position", "look_at", "fx", "fy", "cx", "cy", "width", "height", "dist"}, where)
    dist = c.get("dist", [0.0] * 5)
    if not isinstance(dist, list) or len(dist) not in (4, 5, 8) or not all(isinstance(v, int | float) for v in dist):
        raise DataError(f"dist: expected 4, 5 or 8 numbers, got {dist!r}", source=where)
    kw = {k: float(_get(c, k, where)) for k in ("fy", "cx", "cy") if k in c}
    width = _count(_get(c, "width", where), "cameras.width", where)
    height = _count(_get(c, "height", where), "cameras.height", where)
    cam_name = _name(c.get("name", name), f"{where}.name")
    try:
        return Camera.from_intrinsics(
            fx=float(_get(c, "fx", where)), width=width, height=height, dist=dist, T_world_camera=pose, name=cam_name, **kw
        )
    except DataError as exc:
        raise DataError(str(exc), source=where) from None


def _cameras(raw: Any, where: str) -> tuple[tuple, object]:
    """The IR camera array (true poses from ``position``/``look_at``) and the CCD intrinsics."""
    from aimmcal.vision.camera import look_at

    if raw is None:
        raw = default_workshop_dict()["cameras"]
    _check_keys(raw, {"ir", "ccd"}, where)
    ir = []
    for i, c in enumerate(_length(_get(raw, "ir", where, list), "cameras.ir", f"{where}.ir")):
        w = f"{where}.ir[{i}]"
        _check_keys(c, {"name", "position", "look_at", "fx", "fy", "cx", "cy", "width", "height", "dist"}, w)
        pose = look_at(_vec(c.get("position"), 3, f"{w}.position"), _vec(c.get("look_at"), 3, f"{w}.look_at"))
        ir.append(_camera(c, w, name=f"ir{i}", pose=pose))
    if len(ir) < 2:
        raise DataError("the IR array needs at least 2 cameras", source=f"{where}.ir")
    if len({c.name for c in ir}) != len(ir):
        raise DataError("IR camera names must be unique", source=f"{where}.ir")
    ccd = _camera(_get(raw, "ccd", where, dict), f"{where}.ccd", name="ccd", pose=None)
    return tuple(ir), ccd


def default_workshop() -> Workshop:
    """The built-in workshop (see :func:`default_workshop_dict`)."""
    d = default_workshop_dict()
    return workshop_from_dict(copy.deepcopy(d), "built-in:paper-default", workshop_yaml(d))


def workshop_yaml(data: dict[str, Any]) -> str:
    """YAML text of a workshop dict."""
    return "# aimmcal workshop file: lengths in mm, angles in degrees (docs/workshop.md)\n" + dump_yaml(
        data, sort_keys=False, default_flow_style=None, width=110
    )


def load_workshop(path: str | os.PathLike[str] | None) -> Workshop:
    """A workshop from a YAML file, or the built-in one for ``None`` (design values only; the twin's
    sections are read by :func:`aimmcal.simulation.workshop.load_workshop_and_simulation`).

    Raises
    ------
    DataError
        Missing file, malformed YAML (with the line), unknown or missing keys, bad values.
    """
    data, source, text, folder = read_workshop_file(path)
    return _parse(data, source, text, folder=folder)


def read_workshop_file(path: str | os.PathLike[str] | None) -> tuple[dict, str, str, Path | None]:
    """The parsed YAML of a workshop file (the built-in one for ``None``), its source name, its text
    and its folder (where relative robot files are resolved)."""
    if path is None:
        d = default_workshop_dict()
        return copy.deepcopy(d), "built-in:paper-default", workshop_yaml(d), None
    p = Path(path)
    if not p.exists():
        raise DataError("no such workshop file", source=str(p))
    text = read_text(p, max_bytes=MAX_YAML_BYTES, what="YAML")
    return parse_yaml(text, str(p)), str(p), text, p.parent


def save_default_workshop(path: str | os.PathLike[str]) -> None:
    """Write the built-in workshop as a file (it loads back with :func:`load_workshop`)."""
    atomic_write_text(path, workshop_yaml(default_workshop_dict()))


# ----------------------------------------------------------------------------- design values of the stations


@functools.lru_cache(maxsize=16)
def station_designs(ws: Workshop) -> Mapping[str, tuple[BaseStation, SphereTarget]]:
    """Each base station's certified geometry and the end-effector's sphere target (design values
    with their certificate uncertainty: :data:`STATION_TOLERANCE_MM`, :data:`TARGET_TOLERANCE_MM`).

    The target's ``T_target_tcp`` follows from the end-effector design: the TCP is the robot
    file's nominal tool point, the target sits at ``T_flange_target`` on the flange. Computed
    once per (immutable) workshop; the mapping is read-only.
    """
    out = {}
    nominal_tool = ws.robot.T_flange_tcp
    T_target_tcp = invert(ws.T_flange_target) @ nominal_tool
    for s in ws.stations:
        st, tg = design_base_station(
            name=s.name,
            sphere_radius=ws.sphere_radius,
            sphere_half_spacing=ws.sphere_half_spacing,
            sigma=ws.sensor_sigma_mm,
            tcp_offset=T_target_tcp[:3, 3],
        )
        target = certified_target(
            SphereTarget(tg.centres, tg.radii, T_target_tcp), TARGET_TOLERANCE_MM, radius_tolerance_mm=SPHERE_RADIUS_TOLERANCE_MM
        )
        out[s.name] = (certified_station(st, STATION_TOLERANCE_MM), target)
    return MappingProxyType(out)


def rotated(T_tcp_target: Array, k: int, rotations: int) -> Array:
    """``T_tcp_target`` of the target turned by ``k · 360°/rotations`` about its z axis.

    The sphere layout is symmetric under these turns and the TCP lies on the axis, so the turned
    frame describes the same physical target with its spheres relabelled.
    """
    return T_tcp_target @ rot_z(2.0 * np.pi * k / rotations)
