"""Multi-level vision guidance in simulation (Sec. III.C, IV.C; Figs. 8–9).

The scene (world frame, mm; floor ``z = 0``; a 10 m × 10 m hall):

* **IR camera array** — 8 low-cost cameras (1280 × 1024 px, f = 1000 px, mild barrel distortion) at
  4.5 m height on the walls (corners and mid-sides), looking at the hall centre. Their exterior
  poses are *estimated* from rendered images of four chessboards (9 × 6 inner corners, 150 mm
  squares) mounted on base stations at known poses (eq. 7); intrinsics are the vendor's
  (taken as exact).
* **Platform** — six reflective balls on masts in an asymmetric layout; the KR500 base is
  mounted at ``T_platform_base``. The planned parking pose puts the base at the paper's
  Table 2 pose; the true parking pose differs by up to ``max_parking_error_mm`` in the floor
  plane (uniform in a disc) and ``max_parking_yaw_deg`` in yaw. Ball centroids are projected
  with ``IR_PIXEL_SIGMA`` = 0.3 px noise (labelled detections).
* **Arm** — the controller uses the nominal KR500 (:func:`~aimmcal.kinematics.kuka_kr500`) on
  the IR estimate of the base; the true arm is the paper's Table 3 "actual" KR500
  (:func:`~aimmcal.kinematics.kuka_kr500_paper_truth`, a few mm from nominal at the TCP) on
  the true base, with the true tool mountings off by tenths of a mm.
* **Base station** — the metrology engineer's station model
  (:func:`aimmcal.metrology.base_station.design_base_station`, its ``measurable`` test and
  sensor readings) when importable, otherwise a :class:`~aimmcal.simulation.vision.MeasurableBox`
  of the same size (±6.5, ±6.5, ±9 mm, 3.4°). The station is placed where the nominal arm
  puts the target at ``Q_MEASURE``. The CCD (1920 × 1200 px, f = 2400 px) sits 300 mm below
  the station's centre looking up (+z) at the marker, ~350 mm away.

Per trial the CCD measurement uses the *fast path* (projected ring edges with 0.2 px noise,
:func:`~aimmcal.simulation.vision.observe_marker_edges`), which is about twice as noisy as the
rendered path measured on the same geometry; the first ``render_trials`` trials render every
CCD image (perspective, blur, noise, lighting) and run the full detector instead.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from aimmcal.errors import DataError, NotMeasurableError
from aimmcal.result import Result
from aimmcal.simulation.ir_hall import (  # the hall's cameras and boards: re-exported here
    BOARD_EFFECTS,
    _board_renders,
    _finished,
    board_views,
    ir_cameras,
)
from aimmcal.simulation.render import ImageEffects, finish_image, render_planar
from aimmcal.simulation.vision import MeasurableBox, SimulatedCell, observe_points
from aimmcal.transforms import Array, apply, from_xyz_euler, invert, rot_z, translation
from aimmcal.vision.camera import Camera
from aimmcal.vision.exterior import SEARCH_DOWNSCALE, BoardView, calibrate_exterior
from aimmcal.vision.guidance import GuidancePlan, GuidanceResult, NominalArm, guide_to_station
from aimmcal.vision.ir_array import PlatformMarkers, locate_platform, view_counts
from aimmcal.vision.marker import RingMarker, detect_marker, draw_marker_detection

__all__ = [
    "GuidanceExperiment",
    "Q_MEASURE",
    "board_views",
    "calibrate_ir_array",
    "ir_cameras",
    "marker_accuracy",
    "run_guidance_experiment",
]

#: Joint values (rad) of the nominal measuring configuration at the base station.
Q_MEASURE = np.array([0.35, 0.25, -0.35, 0.3, 0.9, 0.2])
HALL = 10_000.0
BALLS_PLATFORM = np.array(
    [
        [-700.0, -450.0, 900.0],
        [650.0, -480.0, 1100.0],
        [700.0, 420.0, 950.0],
        [-600.0, 500.0, 1250.0],
        [50.0, -520.0, 1400.0],
        [-250.0, 300.0, 800.0],
    ]
)
T_PLATFORM_BASE = translation([400.0, 0.0, 520.342])
CCD = Camera.from_intrinsics(fx=2400.0, width=1920, height=1200, dist=[-0.08, 0.05, 0.0005, -0.0003, 0.0], name="ccd")
T_STATION_CAMERA = translation([0.0, 0.0, -300.0])
T_TARGET_MARKER = translation([0.0, 0.0, -15.0])
#: Closest a platform centre comes to a wall (its balls reach 0.7 m from the centre).
PLATFORM_WALL_MARGIN_MM = 1000.0
#: Centroid noise of the IR ball detections (pixels, per axis).
IR_PIXEL_SIGMA = 0.3


@dataclass(frozen=True)
class IRCalibration(Result):
    """Estimated IR cameras and their pose errors (position mm, rotation rad).

    ``boards_seen`` / ``boards_found`` per camera: board images rendered / boards detected and used.
    :func:`calibrate_ir_array` raises when a camera cannot be calibrated, so ``success`` (every
    camera has its pose, ``status`` ``"ok"``) is False only for an empty array (``"no_cameras"``).
    """

    cameras: tuple[Camera, ...]
    position_error_mm: Array
    rotation_error_rad: Array
    rms_px: Array
    boards_seen: NDArray[np.int_] = field(default_factory=lambda: np.zeros(0, dtype=int))
    boards_found: NDArray[np.int_] = field(default_factory=lambda: np.zeros(0, dtype=int))

    @property
    def success(self) -> bool:
        return len(self.cameras) > 0

    @property
    def status(self) -> str:
        return "ok" if self.success else "no_cameras"

    @property
    def message(self) -> str:
        return f"{len(self.cameras)} IR cameras calibrated (eq. 7)"


def calibrate_ir_array(
    true_cameras: tuple[Camera, ...],
    rng: np.random.Generator,
    *,
    effects: ImageEffects | None = None,
    max_view_angle: float = np.radians(50.0),
    nominal_cameras: tuple[Camera, ...] | None = None,
    downscale: int = SEARCH_DOWNSCALE,
) -> IRCalibration:
    """Render each board in each camera that faces it, detect, and solve eq. (7) per camera.

    The images come from ``true_cameras``; the exterior poses are solved with the intrinsics of
    ``nominal_cameras`` when given (what the calibration certificate says), else the true ones.

    Boards seen from behind or more obliquely than ``max_view_angle`` (between the viewing
    direction and the board normal) are not rendered. ``downscale`` is the chessboard search's
    (:func:`~aimmcal.vision.exterior.detect_chessboard`; 1: full resolution only).
    """
    from concurrent.futures import Future, ThreadPoolExecutor

    from aimmcal._threads import cpu_count
    from aimmcal.transforms import rotation_angle

    def solve(solver: Camera, views: list[BoardView]):
        # one board on a uniform background per image: search its region only (see detect_chessboard)
        return calibrate_exterior(solver.with_pose(np.eye(4)), views, exhaustive=False, fallback=False, downscale=downscale)

    # three steps per camera in a pipeline: the ideal images (no randomness) in one thread, ahead; the
    # noise here, camera by camera, so ``rng`` is drawn in the same order as without threads and the
    # images do not depend on them; detection and solve in another thread (OpenCV and numpy's large
    # loops release the GIL)
    def now(fn, *args) -> Future:
        f: Future = Future()
        f.set_result(fn(*args))
        return f

    eff = effects or BOARD_EFFECTS
    n = len(true_cameras)
    with (
        ThreadPoolExecutor(1, thread_name_prefix="aimmcal-ir-render") as render,
        ThreadPoolExecutor(1, thread_name_prefix="aimmcal-ir-solve") as solving,
    ):
        to_render, to_solve = (render.submit, solving.submit) if cpu_count() > 1 else (now, now)
        # at most two cameras' ideal images (~10 MB each) wait
        renders = [to_render(_board_renders, true_cameras[i], max_view_angle) for i in range(min(2, n))]
        jobs = []
        for i, cam in enumerate(true_cameras):
            ideal = renders.pop(0).result()
            if i + 2 < n:
                renders.append(to_render(_board_renders, true_cameras[i + 2], max_view_angle))
            views = _finished(ideal, eff, rng)
            del ideal
            solver = cam if nominal_cameras is None else nominal_cameras[i]
            jobs.append((cam, len(views), to_solve(solve, solver, views)))
        est, perr, rerr, rms, seen, found = [], [], [], [], [], []
        for cam, n_views, job in jobs:
            cal = job.result()
            c = cal.require(NotMeasurableError).camera
            est.append(c.with_pose(c.T_world_camera))
            perr.append(np.linalg.norm(c.T_world_camera[:3, 3] - cam.T_world_camera[:3, 3]))
            rerr.append(rotation_angle(c.T_world_camera[:3, :3] @ cam.T_world_camera[:3, :3].T))
            rms.append(cal.rms_px)
            seen.append(n_views)
            found.append(len(cal.boards_used))
    named = tuple(e.with_pose(e.T_world_camera) for e in est)
    named = tuple(
        Camera(K=e.K, dist=e.dist, width=e.width, height=e.height, T_world_camera=e.T_world_camera, name=t.name)
        for e, t in zip(named, true_cameras, strict=True)
    )
    return IRCalibration(named, np.array(perr), np.array(rerr), np.array(rms), np.array(seen), np.array(found))


def marker_accuracy(
    rng: np.random.Generator,
    *,
    n: int = 10,
    distance_mm: float = 1000.0,
    camera: Camera = CCD,
    marker: RingMarker | None = None,
    effects: ImageEffects | None = None,
) -> tuple[Array, int]:
    """3-D centre errors (mm) of the rendered-image path at ``distance_mm``; and the count not found.

    Poses: centre within ±15 % of the field, tilt up to 35°, random lighting gain 0.5–1,
    illumination gradients, blur σ = 1.5 px, noise σ = 2 % (5 grey levels).
    """
    mk = marker or RingMarker()
    errs, missing = [], 0
    for _ in range(n):
        ang = rng.uniform(-0.45, 0.45, 3)
        ang[2] = rng.uniform(-np.pi, np.pi)
        half_w = 0.15 * distance_mm * camera.width / camera.K[0, 0]
        half_h = 0.15 * distance_mm * camera.height / camera.K[1, 1]
        pos = [rng.uniform(-half_w, half_w), rng.uniform(-half_h, half_h), distance_mm]
        T = from_xyz_euler(pos, ang)
        eff = effects or ImageEffects(
            gain=float(rng.uniform(0.5, 1.0)),
            offset=0.05,
            gradient=tuple(rng.uniform(-4e-4, 4e-4, 2)),
            blur_sigma_px=1.5,
            noise_sigma=0.02,
        )
        img = finish_image(render_planar(camera, T, mk.target(), background=0.2), eff, rng)
        obs = detect_marker(img, camera, mk)
        if not obs.success:
            missing += 1
            continue
        errs.append(np.linalg.norm(obs.position_camera - T[:3, 3]))
    return np.array(errs), missing


@dataclass(frozen=True)
class _Station:
    plan_goal: Array
    T_tcp_target: Array
    in_range: Callable[[Array], bool]
    measure_um: Callable[[Array, np.random.Generator], float] | None
    model: str


def _station() -> _Station:
    try:
        from aimmcal.metrology.base_station import design_base_station, locate_target, measurable
        from aimmcal.simulation.stations import simulate_sensor_readings
    except ImportError:
        goal = translation([0.0, 0.0, 65.5488])
        box = MeasurableBox(goal)
        return _Station(goal, translation([0.0, 0.0, -150.0]), box, None, "measurable box (stand-in)")
    station, target = design_base_station()

    def in_range(T: Array) -> bool:
        return bool(measurable(station, target, T))

    def measure_um(T: Array, rng: np.random.Generator) -> float:
        tp = locate_target(station, target, simulate_sensor_readings(station, target, T, rng))
        if not tp.success or tp.pose is None:
            return float("nan")
        return float(np.linalg.norm(tp.pose.T[:3, 3] - T[:3, 3]) * 1000.0)

    return _Station(
        station.T_station_target_nominal, invert(target.T_target_tcp), in_range, measure_um, "aimmcal.metrology.base_station"
    )


def _perturb(T: Array, rng: np.random.Generator, pos_mm: float, rot_rad: float) -> Array:
    return from_xyz_euler(rng.normal(0, pos_mm, 3), rng.normal(0, rot_rad, 3)) @ T


@dataclass(frozen=True)
class GuidanceExperiment(Result):
    """Result of :func:`run_guidance_experiment` (per-trial arrays; NaN where not applicable).

    Attributes
    ----------
    summary : dict
        JSON-ready figures (the ``--json`` document of ``aimmcal experiment guidance``).
    parking_error_mm : (n,) array
        True parking offset of each trial (mm).
    platform_error_mm, base_error_mm : (n,) arrays
        IR estimate vs truth: platform origin, base origin (mm).
    marker_error_mm : (m,) array
        Every CCD measurement's world error of the marker centre (mm).
    final_offset_mm : (n,) array
        True target position minus the goal at the end of each guidance (mm).
    station_error_um : (n,) array
        Base-station measurement error of the target position (µm), NaN without the metrology model.
    guided : (n,) bool array
        Trials whose guidance brought the target into the station's range.
    corrections : (n,) int array
    statuses : tuple of str
        Per trial: the guidance's status, or ``"platform_<status>"`` when the IR array failed.
    example_image : (h, w, 3) uint8 array or None
        A rendered CCD image with the detected rings drawn.
    success : bool
        Every trial guided.
    status : str
        ``"ok"`` (every trial), ``"partial"`` (some) or ``"not_guided"`` (none).
    message : str
        ``"k of n trials guided into range"``.
    """

    summary: dict[str, Any]
    parking_error_mm: Array
    platform_error_mm: Array
    base_error_mm: Array
    marker_error_mm: Array
    final_offset_mm: Array
    station_error_um: Array
    guided: NDArray[np.bool_]
    corrections: NDArray[np.int_]
    statuses: tuple[str, ...]
    example_image: NDArray[np.uint8] | None = field(default=None, repr=False)

    @property
    def success(self) -> bool:
        return bool(np.all(self.guided))

    @property
    def status(self) -> str:
        if self.success:
            return "ok"
        return "partial" if np.any(self.guided) else "not_guided"

    @property
    def message(self) -> str:
        return f"{int(np.sum(self.guided))} of {np.size(self.guided)} trials guided into range"


def _stats(x: Array) -> dict[str, float | None]:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"mean": None, "max": None, "p95": None, "n": 0}
    return {"mean": float(x.mean()), "max": float(x.max()), "p95": float(np.percentile(x, 95)), "n": int(x.size)}


@dataclass(frozen=True)
class _HallSurvey:
    """The IR array over the whole hall: coverage by the true cameras, platform fixes by the estimated ones."""

    grid_step_mm: float
    covered: NDArray[np.bool_]
    placements: int
    fixed: int
    errors_mm: Array

    def summary(self) -> dict[str, Any]:
        return {
            "grid_step_mm": self.grid_step_mm,
            "fraction_seen_by_2_cameras": float(self.covered.mean()),
            "platform_wall_margin_mm": PLATFORM_WALL_MARGIN_MM,
            "fraction_platform_located": self.fixed / self.placements,
            "platform_error_mm": _stats(self.errors_mm),
        }


def _survey_hall(
    cams_true: tuple[Camera, ...], cams: tuple[Camera, ...], markers: PlatformMarkers, step_mm: float, rng: np.random.Generator
) -> _HallSurvey:
    """Cameras seeing each grid point at 1.1 m (>= 2: covered); a platform fix at each placement, random yaw."""
    g = np.arange(step_mm / 2, HALL, step_mm)
    gx, gy = np.meshgrid(g, g)
    grid = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, 1100.0)], axis=1)
    covered = view_counts(cams_true, grid) >= 2
    # platform placements: centres at least PLATFORM_WALL_MARGIN_MM from the walls (its footprint)
    g2 = np.arange(PLATFORM_WALL_MARGIN_MM, HALL - PLATFORM_WALL_MARGIN_MM + 1.0, step_mm)
    px_, py_ = np.meshgrid(g2, g2)
    placements = np.stack([px_.ravel(), py_.ravel()], axis=1)
    errors, fixed = [], 0
    for p in placements:
        T_wp = from_xyz_euler([p[0], p[1], 0.0], [0.0, 0.0, rng.uniform(-np.pi, np.pi)])
        balls = apply(T_wp, BALLS_PLATFORM)
        fix = locate_platform(cams, observe_points(cams_true, balls, pixel_sigma=IR_PIXEL_SIGMA, rng=rng), markers)
        if fix.success and fix.T_world_platform is not None:
            fixed += 1
            errors.append(np.linalg.norm(fix.T_world_platform[:3, 3] - T_wp[:3, 3]))
    return _HallSurvey(step_mm, covered, placements.shape[0], fixed, np.array(errors))


@dataclass(frozen=True)
class _Scene:
    """The guidance workcell: the plan (nominal), the station model and the true mountings."""

    plan: GuidancePlan
    station: _Station
    truth_model: Any
    marker: RingMarker
    T_station_camera_true: Array
    T_tcp_target_true: Array
    T_target_marker_true: Array


def _scene(nominal: Any, rng: np.random.Generator) -> _Scene:
    """The station where the nominal arm puts the target at ``Q_MEASURE``; mountings a few tenths of a mm off."""
    from aimmcal.kinematics import forward_kinematics, kuka_kr500_paper_truth

    st = _station()
    T_world_target_meas = forward_kinematics(nominal, Q_MEASURE) @ st.T_tcp_target
    plan = GuidancePlan(
        T_world_station=T_world_target_meas @ invert(st.plan_goal),
        T_station_camera=T_STATION_CAMERA,
        T_station_target_goal=st.plan_goal,
        T_tcp_target=st.T_tcp_target,
        T_target_marker=T_TARGET_MARKER,
    )
    # true mountings: fixed for the experiment (one workcell)
    return _Scene(
        plan,
        st,
        kuka_kr500_paper_truth(),
        RingMarker(),
        _perturb(T_STATION_CAMERA, rng, 0.1, np.radians(0.02)),
        _perturb(st.T_tcp_target, rng, 0.3, np.radians(0.05)),
        _perturb(T_TARGET_MARKER, rng, 0.1, np.radians(0.05)),
    )


def _parked_platform(
    T_world_platform_plan: Array, max_mm: float, max_yaw_deg: float, rng: np.random.Generator
) -> tuple[float, Array]:
    """``(offset mm, T_world_platform)`` of a true parking: uniform in a disc of ``max_mm``, yaw about the parked centre."""
    r = max_mm * np.sqrt(rng.uniform())
    phi = rng.uniform(-np.pi, np.pi)
    yaw = np.radians(rng.uniform(-max_yaw_deg, max_yaw_deg))
    T_wp_true = translation([r * np.cos(phi), r * np.sin(phi), 0.0]) @ T_world_platform_plan
    c = T_wp_true[:3, 3]
    return r, translation(c) @ rot_z(yaw) @ translation(-c) @ T_wp_true


@dataclass(frozen=True)
class _Trial:
    """One parking trial: the IR fix's errors, then the guidance (``guidance`` None when the IR array failed)."""

    parking_mm: float
    status: str
    platform_error_mm: float = float("nan")
    base_error_mm: float = float("nan")
    guidance: GuidanceResult | None = None
    marker_errors_mm: tuple[float, ...] = ()
    final_offset_mm: float = float("nan")
    station_error_um: float = float("nan")
    example: NDArray[np.uint8] | None = None


def _guide_trial(
    scene: _Scene, controller: NominalArm, T_wb_true: Array, render: bool, want_example: bool, rng: np.random.Generator
) -> tuple[GuidanceResult, tuple[float, ...], float, float, NDArray[np.uint8] | None]:
    """The CCD guidance of one trial on the true arm: its result, marker errors, final offset, station error, example."""
    from aimmcal.kinematics import forward_kinematics

    st, mk = scene.station, scene.marker
    cell = SimulatedCell(
        true_tcp=partial(forward_kinematics, scene.truth_model.with_base(T_wb_true)),
        T_world_station=scene.plan.T_world_station,
        T_station_camera=scene.T_station_camera_true,
        T_tcp_target=scene.T_tcp_target_true,
        T_target_marker=scene.T_target_marker_true,
        camera=CCD,
        marker=mk,
        in_range=st.in_range,
        pixel_sigma=0.2,
        render=render,
        render_cache={} if render and want_example else None,  # the example: the first view again
    )
    res: GuidanceResult = guide_to_station(controller, partial(cell.read, rng=rng), scene.plan, Q_MEASURE)
    marker_errs = tuple(
        float(np.linalg.norm(m - cell.T_world_marker(q)[:3, 3]))
        for q, m in zip(res.q, res.marker_world, strict=True)
        if np.isfinite(m).all()
    )
    final_off = station_um = float("nan")
    if res.q.shape[0]:
        T_st = cell.T_station_target(res.q[-1])
        final_off = float(np.linalg.norm(T_st[:3, 3] - st.plan_goal[:3, 3]))
        if res.success and st.measure_um is not None:
            station_um = st.measure_um(T_st, rng)
    example = None
    if want_example and render and res.q.shape[0]:
        img = cell.image(res.q[0], rng)
        example = draw_marker_detection(img, CCD, detect_marker(img, CCD, mk))
    return res, marker_errs, final_off, station_um, example


def _run_trial(
    scene: _Scene,
    cams_true: tuple[Camera, ...],
    cams: tuple[Camera, ...],
    nominal: Any,
    *,
    max_parking_error_mm: float,
    max_parking_yaw_deg: float,
    planned_base: bool,
    render: bool,
    want_example: bool,
    rng: np.random.Generator,
) -> _Trial:
    """One trial: park, locate the platform with the IR array (eq. 1), then guide the target with the CCD.

    The controller's base is the IR fix's, or the planned one when ``planned_base``.
    """
    T_world_platform_plan = nominal.T_world_base @ invert(T_PLATFORM_BASE)
    r, T_wp_true = _parked_platform(T_world_platform_plan, max_parking_error_mm, max_parking_yaw_deg, rng)
    T_wb_true = T_wp_true @ T_PLATFORM_BASE
    balls = apply(T_wp_true, BALLS_PLATFORM)
    markers = PlatformMarkers(BALLS_PLATFORM, T_PLATFORM_BASE)
    fix = locate_platform(cams, observe_points(cams_true, balls, pixel_sigma=IR_PIXEL_SIGMA, rng=rng), markers)
    if not fix.success or fix.T_world_base is None or fix.T_world_platform is None:
        return _Trial(r, f"platform_{fix.status}")
    controller = NominalArm(nominal.with_base(nominal.T_world_base if planned_base else fix.T_world_base))
    res, marker_errs, final_off, station_um, example = _guide_trial(scene, controller, T_wb_true, render, want_example, rng)
    return _Trial(
        parking_mm=r,
        status=res.status,
        platform_error_mm=float(np.linalg.norm(fix.T_world_platform[:3, 3] - T_wp_true[:3, 3])),
        base_error_mm=float(np.linalg.norm(fix.T_world_base[:3, 3] - T_wb_true[:3, 3])),
        guidance=res,
        marker_errors_mm=marker_errs,
        final_offset_mm=final_off,
        station_error_um=station_um,
        example=example,
    )


def _check_guidance_options(trials: int, rough_base: str) -> None:
    if trials < 1:
        raise DataError(f"trials must be >= 1, got {trials}", source="run_guidance_experiment")
    if rough_base not in ("ir", "planned"):
        raise DataError(f"rough_base must be 'ir' or 'planned', got {rough_base!r}", source="run_guidance_experiment")


def run_guidance_experiment(
    *,
    trials: int = 1000,
    seed: int = 1,
    max_parking_error_mm: float = 50.0,
    max_parking_yaw_deg: float = 0.5,
    render_trials: int = 3,
    marker_checks: int = 10,
    coverage_step_mm: float = 500.0,
    rough_base: str = "ir",
    progress: Callable[[int, int], None] | None = None,
) -> GuidanceExperiment:
    """Monte Carlo of the three guidance levels over platform parking errors.

    Parameters
    ----------
    trials : int
        Parking errors simulated.
    seed : int
        Seed of the one ``numpy.random.Generator`` that drives everything.
    max_parking_error_mm, max_parking_yaw_deg : float
        Parking error bounds (uniform in a disc; uniform yaw).
    render_trials : int
        Trials (the first ones) whose CCD images are rendered and detected.
    marker_checks : int
        Rendered marker images at 1 m for the mm-level accuracy figure.
    coverage_step_mm : float
        Grid step of the hall coverage map.
    rough_base : {"ir", "planned"}
        The controller's base: the IR array's estimate (eq. 1), or — a stress test of the CCD
        loop alone — the planned parking pose, so the whole parking error reaches the CCD.
    progress : callable, optional
        ``progress(done, total)`` after each trial.
    """
    _check_guidance_options(trials, rough_base)
    from aimmcal.kinematics import kuka_kr500

    rng = np.random.default_rng(seed)
    cams_true = ir_cameras()
    ircal = calibrate_ir_array(cams_true, rng)
    nominal = kuka_kr500()
    hall = _survey_hall(cams_true, ircal.cameras, PlatformMarkers(BALLS_PLATFORM, T_PLATFORM_BASE), coverage_step_mm, rng)
    scene = _scene(nominal, rng)
    runs: list[_Trial] = []
    example: NDArray[np.uint8] | None = None
    for i in range(trials):
        runs.append(
            _run_trial(
                scene,
                cams_true,
                ircal.cameras,
                nominal,
                max_parking_error_mm=max_parking_error_mm,
                max_parking_yaw_deg=max_parking_yaw_deg,
                planned_base=rough_base == "planned",
                render=i < render_trials,
                want_example=example is None,
                rng=rng,
            )
        )
        example = runs[-1].example if example is None else example
        if progress:
            progress(i + 1, trials)
    m1, m1_missing = marker_accuracy(rng, n=marker_checks)
    arrays = _trial_arrays(runs)
    setup = {
        "trials": trials,
        "seed": seed,
        "station_model": scene.station.model,
        "max_parking_error_mm": max_parking_error_mm,
        "max_parking_yaw_deg": max_parking_yaw_deg,
        "rough_base": rough_base,
    }
    summary = _guidance_summary(setup, arrays, ircal, hall)
    summary["marker_1m"] = {"error_mm": _stats(m1), "not_found": m1_missing, "images": marker_checks}
    summary["rendered_trials"] = min(render_trials, trials)
    summary["ccd_fast_path_pixel_sigma"] = 0.2
    return GuidanceExperiment(summary=summary, **arrays, example_image=example)


def _trial_arrays(runs: list[_Trial]) -> dict[str, Any]:
    """The per-trial arrays of :class:`GuidanceExperiment` (NaN where a trial did not get that far)."""
    g = [t.guidance for t in runs]
    return {
        "parking_error_mm": np.array([t.parking_mm for t in runs], dtype=float),
        "platform_error_mm": np.array([t.platform_error_mm for t in runs], dtype=float),
        "base_error_mm": np.array([t.base_error_mm for t in runs], dtype=float),
        "marker_error_mm": np.array([e for t in runs for e in t.marker_errors_mm]),
        "final_offset_mm": np.array([t.final_offset_mm for t in runs], dtype=float),
        "station_error_um": np.array([t.station_error_um for t in runs], dtype=float),
        "guided": np.array([r is not None and r.success for r in g], dtype=bool),
        "corrections": np.array([0 if r is None else r.corrections for r in g], dtype=int),
        "statuses": tuple(t.status for t in runs),
    }


def _guidance_summary(setup: dict[str, Any], arrays: dict[str, Any], ircal: IRCalibration, hall: _HallSurvey) -> dict[str, Any]:
    """The JSON figures of the trials, the IR calibration and the hall survey (after the ``setup`` keys)."""
    guided, corrections, statuses = arrays["guided"], arrays["corrections"], list(arrays["statuses"])
    return {
        **setup,
        "success_rate": float(guided.mean()),
        "iterations": {
            "mean": float(corrections[guided].mean()) if guided.any() else None,
            "max": int(corrections[guided].max()) if guided.any() else None,
        },
        "platform_error_mm": _stats(arrays["platform_error_mm"]),
        "base_error_mm": _stats(arrays["base_error_mm"]),
        "marker_error_mm": _stats(arrays["marker_error_mm"]),
        "final_offset_mm": _stats(arrays["final_offset_mm"]),
        "station_error_um": _stats(arrays["station_error_um"]),
        "status_counts": {s: statuses.count(s) for s in sorted(set(statuses))},
        "ir_calibration": {
            "position_error_mm": _stats(ircal.position_error_mm),
            "rotation_error_mrad": _stats(ircal.rotation_error_rad * 1000.0),
            "rms_px": _stats(ircal.rms_px),
        },
        "hall_coverage": hall.summary(),
    }
