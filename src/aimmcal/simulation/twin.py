"""The digital twin of the workshop: the only place that knows the truth.

The twin draws the *as-built* world once, from the workshop's design values, their tolerances,
the error budget (:mod:`aimmcal.simulation.budget`) and the seed: the true arm (geometry plus
gravity compliance, repeatability, encoder quantisation and thermal growth,
:mod:`aimmcal.simulation.arm`), the stations as installed, the true camera intrinsics and
mountings. It answers the procedure only through :meth:`DigitalTwin.devices` — an object with
device calls and nothing else (:class:`aimmcal.workflow.devices.Devices`), whose calls go over a
wire of plain values to the twin serving them in its own thread (:func:`serve`): nothing
reachable from the device object leads to the twin (``docs/devices.md``). The scorer
(:mod:`aimmcal.simulation.scoring`) alone reads the truth, after the procedure has returned.

The replies hold what the hardware gives: tracker distances without a sigma, the IR cameras'
board images (rendered with the true cameras; the procedure solves their poses), the CCD's marker
measurement computed with the CCD's nominal intrinsics (the image is formed by the true ones).

The twin keeps a clock (minutes since the start of the run): every visit of a station costs
``minutes_per_visit``, and the structure warms up with it.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from aimmcal.kinematics.model import KinematicModel
from aimmcal.metrology.base_station import BaseStation, SensorReadings, SphereTarget, measurable
from aimmcal.metrology.multilateration import TrackerDistances
from aimmcal.metrology.station_model import EXPANSION_PER_K
from aimmcal.metrology.tracker import TrackerErrors
from aimmcal.simulation.arm import AsBuiltArm
from aimmcal.simulation.budget import ErrorBudget
from aimmcal.simulation.camera_errors import (
    CCD_MOUNTING_TOLERANCE,
    MARKER_MOUNTING_TOLERANCE,
    IntrinsicsUncertainty,
    draw_intrinsics,
    draw_mounting,
)
from aimmcal.simulation.stations import as_built_station, as_built_target, grown_station, simulate_sensor_readings
from aimmcal.simulation.thermal_state import tracker_air_scale_ppm, vertical_growth_mm
from aimmcal.simulation.trackers import simulate_distance_readings
from aimmcal.simulation.vision import SimulatedCell, observe_points
from aimmcal.simulation.workshop import Simulation
from aimmcal.transforms import Array, apply, from_xyz_euler, invert
from aimmcal.vision.camera import Camera
from aimmcal.vision.exterior import BoardView
from aimmcal.vision.guidance import CellReading
from aimmcal.vision.marker import RingMarker
from aimmcal.workflow.devices import Devices, wired_devices
from aimmcal.workflow.workshop import Workshop, rotated, station_designs


def _small_pose(rng: np.random.Generator, mm: float, deg: float) -> Array:
    return from_xyz_euler(rng.normal(0.0, mm, 3), rng.normal(0.0, np.deg2rad(deg), 3))


@dataclass(frozen=True, eq=False)
class AsBuiltWorld:
    """What the twin drew once from the design, the tolerances, the budget and the seed."""

    arm: AsBuiltArm  # geometry on a unit base; placed on the platform at each workstation
    T_world_station: Mapping[str, Array]
    stations: Mapping[str, BaseStation]  # true station geometry (the estimator has the certificate)
    target: SphereTarget  # the true sphere target (one end-effector for all stations)
    tracker_errors: TrackerErrors
    ir_cameras: tuple[Camera, ...]
    ccd: Camera
    T_station_camera: Array
    T_target_marker: Array


def draw_as_built(ws: Workshop, sim: Simulation, rng: np.random.Generator) -> AsBuiltWorld:
    """The as-built world of a workshop (see module docs)."""
    b = sim.budget
    st = b.stations
    designs = station_designs(ws)
    poses = {s.name: s.T_world_station @ _small_pose(rng, st.installation_mm, st.installation_deg) for s in ws.stations}
    stations = {}
    for s in ws.stations:
        design, _ = designs[s.name]
        true = _with_sigma(design, st.lds_sigma_um / 1000.0)
        if st.geometry_tolerance_um > 0:
            true = as_built_station(true, st.geometry_tolerance_um / 1000.0, rng)
        if st.thermal_K > 0:
            true = grown_station(true, EXPANSION_PER_K["steel"], st.thermal_K)
        stations[s.name] = true
    target = next(iter(designs.values()))[1]
    if st.target_tolerance_um > 0:
        target = as_built_target(target, st.target_tolerance_um / 1000.0, rng)
    v = b.vision
    unc = IntrinsicsUncertainty(
        focal_rel=v.focal_rel,
        principal_point_px=v.principal_px,
        distortion=(0.0,) * 5 if v.focal_rel == 0 and v.principal_px == 0 else IntrinsicsUncertainty().distortion,
    )
    vary = v.focal_rel > 0 or v.principal_px > 0
    ir = tuple(draw_intrinsics(c, rng, unc) for c in ws.ir_cameras) if vary else ws.ir_cameras
    ccd = draw_intrinsics(ws.ccd, rng, unc) if vary else ws.ccd
    T_sc = draw_mounting(ws.T_station_camera, CCD_MOUNTING_TOLERANCE, rng) if v.mounting else ws.T_station_camera
    T_tm = draw_mounting(ws.T_target_marker, MARKER_MOUNTING_TOLERANCE, rng) if v.mounting else ws.T_target_marker
    phases = rng.uniform(0.0, 2.0 * np.pi, (sim.truth.n_joints, 2))  # the gears' phases (drawn last: the rest is unchanged)
    return AsBuiltWorld(
        arm=AsBuiltArm(sim.truth, b.arm, gear_phases=phases),
        T_world_station=MappingProxyType(poses),
        stations=MappingProxyType(stations),
        target=target,
        tracker_errors=b.trackers.tracker_errors(),
        ir_cameras=ir,
        ccd=ccd,
        T_station_camera=T_sc,
        T_target_marker=T_tm,
    )


def _with_sigma(station: BaseStation, sigma_mm: float) -> BaseStation:
    from dataclasses import replace

    return replace(station, sigma=float(sigma_mm))


def serve(handlers: Mapping[str, Callable], requests: queue.SimpleQueue) -> None:
    """Answer ``(name, args, reply)`` requests with ``handlers[name](*args)`` until a ``None``.

    The reply is ``(True, value)`` or ``(False, exception)``; an exception travels without its
    traceback and chained exceptions (their frames hold the twin).
    """
    while (request := requests.get()) is not None:
        name, args, reply = request
        try:
            reply.put((True, handlers[name](*args)))
        except BaseException as exc:  # noqa: BLE001 - every failure goes back to the caller
            reply.put((False, _bare(exc)))
            del exc


def _bare(exc: BaseException) -> BaseException:
    exc.__traceback__ = None
    exc.__cause__ = exc.__context__ = None
    exc.__suppress_context__ = True
    return exc


class DigitalTwin:
    """The simulated workshop. Holds the truth; answers the procedure only through :meth:`devices`."""

    def __init__(self, workshop: Workshop, simulation: Simulation, seed: int) -> None:
        self.workshop = workshop
        self.simulation = simulation
        self.world = draw_as_built(workshop, simulation, np.random.default_rng([seed, 3]))
        self.rng = np.random.default_rng([seed, 1])
        self._ir_rng = np.random.default_rng([seed, 2])
        self.marker = RingMarker()
        self.minutes = 0.0
        self.T_world_platform: dict[str, Array] = {}
        self.workstation: str | None = None
        self._q: Array | None = None  # commanded joints of the current visit
        self._T_tcp: Array | None = None  # true TCP pose of the current visit
        self.common_points: Array | None = None
        #: What the devices reported, in order (for writing device files): ``tracker``, ``ir``
        #: (workstation -> pixels) and ``station`` (list of (workstation, station, turn, q, readings)).
        self.log: dict = {"tracker": None, "ir": {}, "station": []}
        self._arms: dict[str, tuple] = {}  # workstation -> (base key, world arm, AsBuiltArm on that base)

    @property
    def budget(self) -> ErrorBudget:
        return self.simulation.budget

    def T_world_station(self, station: str) -> Array:
        """The true pose of ``station`` now: as installed, lifted by its stand's growth in the
        drifting hall (:func:`~aimmcal.simulation.thermal_state.vertical_growth_mm`, steel)."""
        st = self.budget.stations
        T = self.world.T_world_station[station]
        if st.stand_drift_K_per_h == 0:
            return T
        T = T.copy()
        T[2, 3] += float(vertical_growth_mm(st.stand_height_mm, EXPANSION_PER_K["steel"], st.stand_drift_K_per_h, self.minutes))
        return T

    def tracker_scale_ppm(self, n_trackers: int) -> Array:
        """Distance scale errors (ppm) of ``n_trackers`` trackers read now: the drawn weather-data
        error plus the air's drift since the start (:func:`~aimmcal.simulation.thermal_state.tracker_air_scale_ppm`)."""
        drawn = self.world.tracker_errors.draw_scale_ppm(n_trackers, self.rng)
        return drawn + float(tracker_air_scale_ppm(self.budget.trackers.air_drift_K_per_h, self.minutes))

    # ----------------------------------------------------------------- the device interface
    def devices(self) -> Devices:
        """The device calls of this workshop, over a wire to this twin (see :func:`serve`).

        Each call starts nothing new: one thread per device object serves its requests in order
        and stops when the object is gone.
        """
        handlers = {
            "tracker_distances": self._tracker_distances,
            "ir_board_views": self._ir_board_views,
            "drive_to": self._drive_to,
            "ir_detections": self._ir_detections,
            "move_to": self._move_to,
            "ccd_reading": self._ccd_reading,
            "station_readings": self._station_readings,
        }
        requests: queue.SimpleQueue = queue.SimpleQueue()
        threading.Thread(target=serve, args=(handlers, requests), name="aimmcal-twin", daemon=True).start()
        return wired_devices(requests, handlers)  # the object and its calls gone: the thread ends

    # ----------------------------------------------------------------- devices (private)
    def _tracker_distances(self) -> dict[str, TrackerDistances]:
        """Interferometer distances of each observation station to its SMRs (monuments, common
        points, the base stations' SMR nests as installed); no sigma (the tracker gives none)."""
        w = self.workshop
        lo, hi = w.common_region
        if self.common_points is None:
            self.common_points = self.rng.uniform(lo, hi, size=(w.common_points, 3))
        common = self.common_points
        te = self.world.tracker_errors
        placed: dict[str, Array] = {}  # one SMR placement per point id, read by every station that sees it
        out = {}
        for name, trackers in w.trackers.items():
            ids = [f"M{i + 1}" for i in range(len(w.monuments))] if name == w.reference else []
            pts = [w.monuments] if name == w.reference else []
            ids += [f"C{i + 1}" for i in range(len(common))]
            pts.append(common)
            for s in w.stations:
                if s.workstation in w.sees[name]:
                    ids += list(self.world.stations[s.name].smr_ids)
                    pts.append(apply(self.T_world_station(s.name), self.world.stations[s.name].smr_positions))
            P = np.concatenate(pts)
            new = [i for i in ids if i not in placed]
            placed.update(zip(new, te.draw_point_offsets(len(new), self.rng), strict=True))
            r = simulate_distance_readings(
                trackers,
                P,
                te.distance_sigma_mm,
                self.rng,
                tracker_ids=[f"{name}.T{i + 1}" for i in range(len(trackers))],
                point_ids=ids,
                scale_ppm=self.tracker_scale_ppm(len(trackers)),
                point_offsets=np.array([placed[i] for i in ids]),
            )
            out[name] = TrackerDistances.of(r)
        self.log["tracker"] = out
        return out

    def _ir_board_views(self, camera: int) -> list[BoardView]:
        """IR camera ``camera``'s images of the calibration boards it sees (rendered with the true
        camera, new noise from the twin's IR stream: the run's figures assume each camera is asked
        once, in order, as :func:`~aimmcal.vision.exterior.calibrate_ir_cameras` does)."""
        from aimmcal.simulation.ir_hall import board_views

        i = int(camera)
        if not 0 <= i < len(self.world.ir_cameras):
            raise ValueError(f"no IR camera {camera!r} (the array has {len(self.world.ir_cameras)})")
        return board_views(self.world.ir_cameras[i], self._ir_rng)

    def _drive_to(self, workstation: str) -> None:
        """Park the platform at a workstation, with the platform's own parking error."""
        spec = self.workshop.workstation(workstation)
        s = self.simulation
        err = from_xyz_euler(
            self.rng.normal(0, s.parking_error_mm, 3) * [1, 1, 0.1], self.rng.normal(0, s.parking_error_rad, 3) * [0.1, 0.1, 1]
        )
        self.T_world_platform[workstation] = spec.T_world_platform @ err
        self.workstation = workstation
        self._q = self._T_tcp = None

    def _ir_detections(self) -> Array:
        """IR-camera centroids ``(n_cameras, n_balls, 2)`` of the platform's balls (NaN: not seen)."""
        T = self.T_world_platform[self.workstation]
        px = observe_points(
            self.world.ir_cameras, apply(T, self.workshop.balls_platform), pixel_sigma=self.simulation.ir_pixel_sigma, rng=self.rng
        )
        self.log["ir"][self.workstation] = px
        return px

    def _move_to(self, q: Array) -> Array:
        """Command the arm to ``q`` and let it settle: a new visit (repeatability drawn, time passes)."""
        q = np.array(q, dtype=float)
        self.minutes += self.budget.arm.minutes_per_visit
        self._q = q
        self._T_tcp = self.arm().T_world_tcp(q[None], self.minutes, self.rng)[0]
        return q.copy()  # the controller reports the commanded (encoder) joint values

    def _cell(self, station: str, k: int) -> SimulatedCell:
        w = self.workshop
        tg = self.world.target
        st_true = self.world.stations[station]
        T_tcp_target = rotated(invert(tg.T_target_tcp), k, w.rotations)
        T_now = self._T_tcp

        def in_range(T_station_target: Array) -> bool:
            return bool(measurable(st_true, tg, T_station_target))

        return SimulatedCell(
            true_tcp=lambda _q: T_now,
            T_world_station=self.T_world_station(station),
            T_station_camera=self.world.T_station_camera,
            T_tcp_target=T_tcp_target,
            T_target_marker=self.world.T_target_marker,
            camera=self.world.ccd,
            reading_camera=self.workshop.ccd,
            marker=self.marker,
            in_range=in_range,
            pixel_sigma=self.simulation.ccd_pixel_sigma,
        )

    def _require_visit(self) -> None:
        if self._T_tcp is None:
            raise RuntimeError("no arm visit: call move_to(q) first")

    def _ccd_reading(self, station: str, turn: int) -> CellReading:
        """The station CCD's marker measurement and the in-range signal, arm at the current visit."""
        self._require_visit()
        return self._cell(station, turn).read(self._q, self.rng)

    def _station_readings(self, station: str, turn: int) -> SensorReadings:
        """Laser-displacement readings of ``station`` with the arm at rest at the current visit."""
        self._require_visit()
        cell = self._cell(station, turn)
        r = simulate_sensor_readings(self.world.stations[station], self.world.target, cell.T_station_target(self._q), self.rng)
        self.log["station"].append((self.workstation, station, turn, np.array(self._q, dtype=float), r))
        return r

    # ----------------------------------------------------------------- truth (the scorer's)
    def arm(self, workstation: str | None = None) -> AsBuiltArm:
        """The true arm on its true base at ``workstation`` (default: the current one)."""
        wsn = self.workstation if workstation is None else workstation
        T = self.T_world_platform[wsn] @ self.workshop.T_platform_base
        # the arm is immutable: the one built for this base is reused while the base stays (a visit
        # asks for it every time; building it converts the base to parameters)
        key = T.tobytes()
        hit = self._arms.get(wsn)
        if hit is not None and hit[0] == key and hit[1] is self.world.arm:
            return hit[2]
        arm = self.world.arm.with_base(T)
        self._arms[wsn] = (key, self.world.arm, arm)
        return arm

    def visit_tcp(self, q: Array, *, workstation: str | None = None, rng: np.random.Generator | None = None) -> Array:
        """True TCP positions ``(N, 3)`` of fresh visits of ``q`` now (repeatability drawn from ``rng``)."""
        return self.arm(workstation).T_world_tcp(np.asarray(q, float), self.minutes, rng)[..., :3, 3]

    def true_base(self, workstation: str | None = None) -> Array:
        """True ``T_world_base`` at a workstation."""
        return self.arm(workstation).geometry.T_world_base

    def true_geometry(self, workstation: str | None = None) -> KinematicModel:
        """The true geometric model on its true base (at the temperature of now)."""
        from aimmcal.simulation.arm import grown

        return grown(self.arm(workstation).geometry, self.budget.arm, self.minutes)
