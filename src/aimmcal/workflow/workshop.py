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
from aimmcal.io.formats import WORKSHOP, safe_name
from aimmcal.io.schema import located, validate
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
    """The built-in workshop as the content of a workshop file (mm, degrees).

    Longer than 80 lines because it is a table: the paper's set-up written out as the file's content
    (hall, stations, trackers, cameras, workstations), one entry per line.
    """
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
#: a value outside is refused before any work, naming the key. Read from :data:`WORKSHOP`.
LIMITS: dict[str, tuple[int, int]] = {
    key: tuple(int(v) for v in WORKSHOP.field(field).range)
    for key, field in (
        ("workstations", "workstations"),
        ("workstations[].task_poses", "workstations[].task_poses"),
        ("stations", "stations"),
        ("platform.balls", "platform.balls"),
        ("cameras.ir", "cameras.ir"),
        ("cameras.width", "cameras.ir[].width"),
        ("cameras.height", "cameras.ir[].height"),
        ("network.observation_stations", "network.observation_stations"),
        ("network.observation_stations.<name>", "network.observation_stations.<name>"),
        ("network.monuments", "network.monuments"),
        ("network.common_points", "network.common_points"),
        ("procedure.branches", "procedure.branches"),
        ("procedure.second_station_measurements", "procedure.second_station_measurements"),
        ("procedure.max_corrections", "procedure.max_corrections"),
        ("procedure.budget", "procedure.budget"),
        ("procedure.visits", "procedure.visits"),
    )
}

#: The ``simulation:`` section's numbers: key -> (default, upper limit), in the file's units.
SIMULATION_VALUES: dict[str, tuple[float, float]] = {
    k: (WORKSHOP.field(f"simulation.{k}").default, WORKSHOP.field(f"simulation.{k}").range[1])
    for k in ("parking_error_mm", "parking_error_deg", "ir_pixel_sigma", "ccd_pixel_sigma")
}


def _value(d: dict, key: str, where: str) -> Any:
    """The checked value of workshop key ``key`` in mapping ``d`` (at ``where``), or its default."""
    return WORKSHOP.value(d, key, where)


def simulation_values(sim: Any, source: str) -> dict[str, float]:
    """The checked numbers of a ``simulation:`` section (the ``truth`` robot is the twin's to load).

    Every workshop reader refuses a bad section, also ``process``, which never builds a twin.
    """
    validate(WORKSHOP, sim, source, key="simulation")
    return {k: float(_value(sim, f"simulation.{k}", f"{source}: simulation")) for k in SIMULATION_VALUES}


def _robot_ref(ref: str, folder: Path | None) -> str:
    """A robot preset name as is; a relative robot file path against the workshop file's folder."""
    if folder is None or ref in PRESETS or Path(ref).is_absolute():
        return ref
    return str(folder / ref)


def _vec(v: Any) -> Array:
    return np.asarray(v, dtype=float)


def _pose_of(d: dict) -> Array:
    """``{xyz, rpy}`` (mm, degrees; checked by the schema) as ``(4, 4)``."""
    return _pose(_vec(d["xyz"]), _vec(d.get("rpy", [0.0, 0.0, 0.0])))


def _task_box(d: dict, where: str) -> Array:
    """A workstation's ``task_volume: {min: [x, y, z], max: [x, y, z]}`` (mm, platform frame) as (2, 3)."""
    box = np.array([_vec(d["min"]), _vec(d["max"])])
    if not (box[1] > box[0]).all():
        raise DataError(f"max must exceed min on every axis, got min {box[0].tolist()} max {box[1].tolist()}", source=where)
    if (np.abs(box) > 1e5).any():
        raise DataError("expected coordinates within ±100 m of the platform (mm)", source=where)
    return box


def workshop_from_dict(data: Any, source: str = "workshop", text: str = "", *, folder: Path | None = None) -> Workshop:
    """Validate and convert the content of a workshop file (design values only).

    ``folder`` (the workshop file's folder) is where relative robot file paths are resolved. The
    ``simulation:`` and ``errors:`` sections are the twin's (:mod:`aimmcal.simulation.workshop`):
    they must be mappings (``errors`` may name a profile) and are not read here.
    """
    return _parse(data, source, text, folder=folder)


def _parse(data: Any, source: str, text: str, *, folder: Path | None = None) -> Workshop:
    """Check ``data`` against :data:`~aimmcal.io.formats.WORKSHOP` (errors name file, line and key),
    then build the :class:`Workshop` section by section; the checks across sections (names
    defined and unique, everything inside the hall) follow the schema's."""
    validate(WORKSHOP, data, source, text=text)
    with located(source, text):
        return _build(data, source, text, folder)


def _build(data: dict, source: str, text: str, folder: Path | None) -> Workshop:
    hall = _hall(data, source)
    info = _robot_info(data, source, folder)
    workstations = _workstations(data["workstations"], source)
    ws_names = [w.name for w in workstations]
    stations = _stations(data["stations"], ws_names, source)
    net = _network(data["network"], ws_names, f"{source}: network")
    _check_in_hall(
        hall,
        source,
        [(f"stations[{i}] {s.name}", s.T_world_station[:3, 3]) for i, s in enumerate(stations)]
        + [(f"network.observation_stations.{k} tracker {j}", a[j]) for k, a in net["trackers"].items() for j in range(len(a))]
        + [(f"network.monuments[{j}]", m) for j, m in enumerate(net["monuments"])]
        + [(f"workstations[{i}] {w.name} platform", w.T_world_platform[:3, 3]) for i, w in enumerate(workstations)],
    )
    ir_cameras, ccd = _cameras(data.get("cameras"), f"{source}: cameras")
    load = None
    if "load" in data:
        from aimmcal.io.robot_file import _load_from_dict

        load, _ = _load_from_dict({"load": data["load"]}, info.model.n_joints, source)
    platform, ee, bsd = data["platform"], data["end_effector"], _value(data, "base_station_design", source)
    where_bsd = f"{source}: base_station_design"
    return Workshop(
        name=data["name"] if "name" in data else Path(source).stem,
        hall_mm=hall,
        robot=info.model,
        T_platform_base=_pose_of(platform["base_mounting"]),
        balls_platform=_vec(platform["balls"]),
        T_flange_target=_pose_of(ee["flange_target"]),
        T_target_marker=_pose_of(ee["target_marker"]),
        T_station_camera=_pose_of(_value(bsd, "base_station_design.ccd_mounting", where_bsd)),
        sphere_radius=float(_value(bsd, "base_station_design.sphere_radius", where_bsd)),
        sphere_half_spacing=float(_value(bsd, "base_station_design.sphere_half_spacing", where_bsd)),
        sensor_sigma_mm=float(_value(bsd, "base_station_design.sensor_sigma_um", where_bsd)) / 1000.0,
        stations=tuple(stations),
        workstations=tuple(workstations),
        **net,
        **_procedure(_value(data, "procedure", source), f"{source}: procedure"),
        source=source,
        text=text,
        load=load,
        controller=info.controller,
        arm_repeatability_urad=info.repeatability_urad,
        ir_cameras=ir_cameras,
        ccd=ccd,
    )


def _hall(data: dict, source: str) -> Array:
    """``hall.size`` (mm), each side in (0, 10⁶]."""
    hall = _vec(data["hall"]["size"])
    if not ((hall > 0) & (hall <= 1e6)).all():
        raise DataError(f"expected 3 sizes in (0, 1e6] mm, got {hall.tolist()}", source=f"{source}: hall.size")
    return hall


def _robot_info(data: dict, source: str, folder: Path | None):
    """The robot file's (or preset's) :class:`~aimmcal.io.robot_info.RobotInfo`; its errors under ``robot``."""
    from aimmcal.io.robot_info import load_robot_info

    try:
        return load_robot_info(_robot_ref(data["robot"], folder))
    except DataError as exc:
        raise DataError(str(exc), source=f"{source}: robot") from None


def _unique(names: list[str], what: str, where: str) -> None:
    if len(set(names)) != len(names):
        raise DataError(f"{what} names must be unique", source=where)


def _workstations(raw: list[dict], source: str) -> list[WorkstationSpec]:
    out = []
    for i, w in enumerate(raw):
        where = f"{source}: workstations[{i}]"
        p = w["platform"]
        box = _task_box(w["task_volume"], f"{where}.task_volume") if "task_volume" in w else None
        T = _pose(_vec(p["xyz"]), [0.0, 0.0, float(p["yaw"])])
        out.append(WorkstationSpec(w["name"], T, int(w["task_poses"]), box))
    _unique([w.name for w in out], "workstation", f"{source}: workstations")
    return out


def _stations(raw: list[dict], ws_names: list[str], source: str) -> list[StationSpec]:
    out = []
    for i, s in enumerate(raw):
        where = f"{source}: stations[{i}]"
        if s["workstation"] not in ws_names:
            raise DataError(f"workstation {s['workstation']!r} is not defined", source=f"{where}.workstation")
        yaw = float(_value(s, "stations[].yaw_deg", where))
        T = _pose(_vec(s["xyz"]), [0.0, 0.0, yaw]) @ _pose([0.0, 0.0, 0.0], _vec(_value(s, "stations[].rpy", where)))
        out.append(StationSpec(s["name"], s["workstation"], T))
    _unique([s.name for s in out], "station", f"{source}: stations")
    return out


def _network(net: dict, ws_names: list[str], where: str) -> dict[str, Any]:
    """The tracker network's design values (``Workshop`` fields), cross-checked."""
    trackers = {}
    for k, v in net["observation_stations"].items():
        safe_name(k, f"{where}.observation_stations")
        trackers[str(k)] = _vec(v)
    sees = {}
    for k, v in net["sees"].items():
        undefined = [x for x in v if x not in ws_names]
        if undefined:
            raise DataError(f"workstation(s) {undefined} are not defined", source=f"{where}.sees.{k}")
        sees[str(k)] = tuple(v)
    if set(sees) != set(trackers):
        raise DataError("'sees' must name the workstations each observation station sees", source=where)
    if net["reference"] not in trackers:
        raise DataError(f"reference {net['reference']!r} is not an observation station", source=f"{where}.reference")
    region = net["common_region"]
    return {
        "trackers": trackers,
        "sees": sees,
        "reference": net["reference"],
        "monuments": _vec(net["monuments"]).reshape(-1, 3),
        "common_points": int(net["common_points"]),
        "common_region": np.array([_vec(region["min"]), _vec(region["max"])]),
        "distance_noise_mm": float(net["distance_noise_um"]) / 1000.0,
    }


def _procedure(proc: dict, where: str) -> dict[str, Any]:
    """The ``procedure:`` settings (``Workshop`` fields), defaults from the schema."""
    keys = ("rotations", "branches", "second_station_measurements", "max_corrections", "plan", "visits")
    out: dict[str, Any] = {k: _value(proc, f"procedure.{k}", where) for k in keys}
    out["plan_budget"] = _value(proc, "procedure.budget", where)
    target = _value(proc, "procedure.measurement_target_mm", where)
    out["measurement_target_mm"] = None if target is None else float(target)
    return out


def _camera(c: dict, where: str, *, name: str, pose: Array | None):
    from aimmcal.vision.camera import Camera

    kw = {k: float(c[k]) for k in ("fy", "cx", "cy") if k in c}
    try:
        return Camera.from_intrinsics(
            fx=float(c["fx"]),
            width=int(c["width"]),
            height=int(c["height"]),
            dist=c.get("dist", [0.0] * 5),
            T_world_camera=pose,
            name=c.get("name", name),
            **kw,
        )
    except DataError as exc:
        raise DataError(str(exc), source=where) from None


def _cameras(raw: Any, where: str) -> tuple[tuple, object]:
    """The IR camera array (true poses from ``position``/``look_at``) and the CCD intrinsics."""
    from aimmcal.vision.camera import look_at

    if raw is None:
        raw = default_workshop_dict()["cameras"]
    ir = []
    for i, c in enumerate(raw["ir"]):
        pose = look_at(_vec(c["position"]), _vec(c["look_at"]))
        ir.append(_camera(c, f"{where}.ir[{i}]", name=f"ir{i}", pose=pose))
    _unique([c.name for c in ir], "IR camera", f"{where}.ir")
    ccd = _camera(raw["ccd"], f"{where}.ccd", name="ccd", pose=None)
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
