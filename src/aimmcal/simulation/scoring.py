"""The scorer: the only reader of the twin's truth, after the procedure has returned.

:func:`score` visits the planned task configurations on the twin (each visit with its own random
repeatability, at the time the run ended) and compares the true TCP with what the nominal, the
calibrated and the geometric-only models predict, and the compensated task poses with their
goals. It also reports the size of each simulated error source (``errors`` of the results JSON).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from aimmcal.evaluation import ErrorStats
from aimmcal.iso9283 import iso9283_of_arm, iso9283_test_configurations
from aimmcal.kinematics.fk import tcp_position
from aimmcal.kinematics.model import KinematicModel
from aimmcal.result import Result
from aimmcal.simulation.arm import gravity_deflection, grown, structure_motion
from aimmcal.simulation.twin import DigitalTwin
from aimmcal.transforms import Array, invert
from aimmcal.workflow.online import OnlineRun, pre_pose


@dataclass(frozen=True, eq=False)
class Scores(Result):
    """How wrong the procedure was, by the twin's truth (mm).

    Scoring cannot fail: ``success`` is True, ``status`` ``"scored"``, ``message`` the mean
    task-pose error before and after.
    """

    before: ErrorStats
    after: ErrorStats
    compensated: ErrorStats
    geometric_only: ErrorStats | None
    second_before: ErrorStats | None
    second_after: ErrorStats | None
    platform_error_mm: dict[str, float]
    base_error_mm: dict[str, float]
    station_error_mm: dict[str, float]
    ir_camera_position_error_mm_max: float
    truth_at_first: KinematicModel
    errors: dict = field(default_factory=dict)
    iso9283: dict | None = None  # {"before", "after"}: ISO 9283 AP/RP of the true arm commanded by each model
    #: With a task volume: the calibration over the whole joint space, {"before", "after"[,
    #: "geometric_only"]} (ErrorStats)
    joint_space: dict | None = None

    @property
    def success(self) -> bool:
        return True

    @property
    def status(self) -> str:
        return "scored"

    @property
    def message(self) -> str:
        return f"task-pose error {self.before.mean:.4f} mm before, {self.after.mean:.4f} mm after"


def _rp(twin: DigitalTwin, controller: KinematicModel, task_q: Array, workstation: str, rng: np.random.Generator) -> float:
    """ISO 9283 RP (max over P1…P5, 30 cycles) of the simulated arm on a cube in the task volume."""
    test = iso9283_test_configurations(controller, task_q, position_only=True)
    return iso9283_of_arm(
        lambda q, r: twin.arm(workstation).T_world_tcp(q, twin.minutes, r), test, rng, orientation=False, allow_unreached=True
    ).RP_mm


def _iso9283(twin: DigitalTwin, run: OnlineRun, workstation: str, rng: np.random.Generator) -> dict | None:
    """ISO 9283 AP and RP (30 cycles at P1…P5 of a cube in the task volume) of the true arm, commanded
    by the nominal model (before) and by the calibrated one (after, the same poses); None when the
    cube's poses cannot all be reached."""

    def visit(q: Array, r: np.random.Generator) -> Array:
        return twin.arm(workstation).T_world_tcp(q, twin.minutes, r)

    tb = iso9283_test_configurations(run.controller, run.task_q)
    ta = iso9283_test_configurations(run.result.model, run.task_q, commanded=tb)
    if not (np.all(tb.reached) and np.all(ta.reached)):
        return None
    return {"before": iso9283_of_arm(visit, tb, rng).to_dict(), "after": iso9283_of_arm(visit, ta, rng).to_dict()}


def task_visits(twin: DigitalTwin, run: OnlineRun, q: Array, workstation: str, rng: np.random.Generator) -> Array:
    """True TCP positions ``(N, 3)`` of the task program's visits of ``q``, in order, each reached the
    way the run's procedure reaches its measured poses: through the pre-pose of its unidirectional
    approach (``run.options.approach_deg``; 0: straight from the previous task pose)."""
    a = np.deg2rad(run.options.approach_deg)
    q = np.asarray(q, dtype=float)
    if a <= 0 or len(q) == 0:
        return twin.visit_tcp(q, workstation=workstation, rng=rng)
    both = np.stack([pre_pose(q, a), q], axis=1).reshape(-1, q.shape[1])  # pre-pose, pose, pre-pose, ...
    return twin.visit_tcp(both, workstation=workstation, rng=rng)[1::2]


def score(run: OnlineRun, twin: DigitalTwin, rng: np.random.Generator) -> Scores:
    """Score ``run`` against ``twin``'s truth; ``rng`` draws the scoring visits' repeatability.

    The draws, in order: the task visits (:func:`_task_errors`), the second workstation's
    (:func:`_second_errors`), the ISO 9283 cube's stream, the repeatability figure's when the
    cube is not reached, the joint-space comparison set's stream (:func:`_joint_space_errors`).
    """
    ws = run.workshop
    ws1 = ws.workstations[0].name
    before, after, geo, compensated = _task_errors(twin, run, ws1, rng)
    second_before, second_after = _second_errors(twin, run, rng)
    plat, base, station, cam = _location_errors(twin, run)
    truth = twin.true_geometry(ws1)
    errors = _error_sources(twin, run, ws1, plat)
    iso = _iso9283(twin, run, ws1, np.random.default_rng(rng.integers(2**63)))
    if twin.budget.arm.repeatability_urad > 0:
        # one RP figure: the standard's, of the arm commanded by the nominal model (the cube's poses
        # reached by position-only IK where the full pose is not reachable)
        errors["robot_repeatability_mm"] = iso["before"]["RP_mm"] if iso else _rp(twin, run.controller, run.task_q, ws1, rng)
    return Scores(
        before=before,
        after=after,
        compensated=compensated,
        geometric_only=geo,
        second_before=second_before,
        second_after=second_after,
        joint_space=_joint_space_errors(twin, run, ws1, rng),
        platform_error_mm=plat,
        base_error_mm=base,
        station_error_mm=station,
        ir_camera_position_error_mm_max=max(cam) if cam else float("nan"),
        truth_at_first=truth,
        errors=errors,
        iso9283=iso,
    )


def _task_errors(
    twin: DigitalTwin, run: OnlineRun, ws1: str, rng: np.random.Generator
) -> tuple[ErrorStats, ErrorStats, ErrorStats | None, ErrorStats]:
    """Task-pose errors of the nominal, calibrated and geometric-only models; the compensated poses against their goals."""
    actual = task_visits(twin, run, run.task_q, ws1, rng)
    before = ErrorStats.of(np.linalg.norm(actual - tcp_position(run.controller, run.task_q), axis=1))
    after = ErrorStats.of(np.linalg.norm(actual - tcp_position(run.result.model, run.task_q), axis=1))
    geo = None
    if run.geometric_only is not None:
        geo = ErrorStats.of(np.linalg.norm(actual - tcp_position(run.geometric_only.model, run.task_q), axis=1))
    ok = run.compensation.solved
    reached = task_visits(twin, run, run.compensation.q[ok], ws1, rng)
    compensated = ErrorStats.of(np.linalg.norm(reached - run.desired[ok, :3, 3], axis=1))
    return before, after, geo, compensated


def _second_errors(twin: DigitalTwin, run: OnlineRun, rng: np.random.Generator) -> tuple[ErrorStats | None, ErrorStats | None]:
    """The second workstation's task-pose errors before and after (None without one)."""
    if run.second_result is None:
        return None, None
    ws = run.workshop
    ws2 = ws.workstations[1].name
    a2 = task_visits(twin, run, run.second_task_q, ws2, rng)
    second_before = ErrorStats.of(np.linalg.norm(a2 - tcp_position(run.second_controller, run.second_task_q), axis=1))
    second_after = ErrorStats.of(np.linalg.norm(a2 - tcp_position(run.second_result.model, run.second_task_q), axis=1))
    return second_before, second_after


def _location_errors(twin: DigitalTwin, run: OnlineRun) -> tuple[dict[str, float], dict[str, float], dict[str, float], list[float]]:
    """Position errors (mm) of the located platforms, rough bases, stations and IR cameras (eq. 7) against the truth."""
    ws = run.workshop
    T_base_platform = invert(ws.T_platform_base)
    plat = {
        k: float(np.linalg.norm((T @ T_base_platform)[:3, 3] - twin.T_world_platform[k][:3, 3])) for k, T in run.rough_base.items()
    }
    base = {k: float(np.linalg.norm(T[:3, 3] - twin.true_base(k)[:3, 3])) for k, T in run.rough_base.items()}
    station = {
        s.name: float(np.linalg.norm(run.network.T_world_station[s.name].T[:3, 3] - twin.world.T_world_station[s.name][:3, 3]))
        for s in ws.stations
    }
    cam = [
        float(np.linalg.norm(c.T_world_camera[:3, 3] - t.T_world_camera[:3, 3]))
        for c, t in zip(run.ir_cameras, twin.world.ir_cameras, strict=True)
    ]
    return plat, base, station, cam


def _error_sources(twin: DigitalTwin, run: OnlineRun, ws1: str, plat: dict[str, float]) -> dict:
    """The size of each simulated error source (``errors`` of the results JSON; the repeatability is set by :func:`score`)."""
    arm = twin.budget.arm
    g = twin.arm(ws1).geometry
    p_rigid = tcp_position(g, run.task_q)
    p_bent = tcp_position(g, run.task_q + gravity_deflection(g, run.task_q, arm))
    p_cold = tcp_position(grown(g, arm, 0.0), run.task_q)
    p_warm = tcp_position(grown(g, arm, twin.minutes), run.task_q)
    b = twin.budget
    bend, _ = structure_motion(g, run.task_q, twin.budget.only("arm.link_bending").arm, twin.minutes)
    return {
        "profile": b.profile,
        "sources": b.source_figures(),
        "robot_repeatability_mm": 0.0,  # the ISO 9283 RP of the nominal-commanded cube (score)
        "compliance_max_mm": float(np.linalg.norm(p_bent - p_rigid, axis=1).max()),
        "thermal_max_mm": float(np.linalg.norm(p_warm - p_cold, axis=1).max()),
        "link_bending_max_mm": float(np.linalg.norm(bend, axis=1).max()) if arm.link_bending else 0.0,
        "run_minutes": float(twin.minutes),
        "tracker_distance_sigma_um": b.trackers.distance_sigma_um,
        "smr_centring_sigma_um": b.trackers.smr_centring_um / 2.0,  # the tolerance is a k = 2 figure
        "lds_sigma_um": b.stations.lds_sigma_um,
        "station_geometry_sigma_um": b.stations.geometry_tolerance_um / 2.0,
        "ir_platform_error_mm": max(plat.values()),
    }


def _joint_space_errors(twin: DigitalTwin, run: OnlineRun, ws1: str, rng: np.random.Generator) -> dict | None:
    """With a task volume, the models over the run's joint-space comparison set (drawn last: the stream above is unchanged)."""
    if run.joint_space_q is None:
        return None
    aj = task_visits(twin, run, run.joint_space_q, ws1, np.random.default_rng(rng.integers(2**63)))
    return {
        k: ErrorStats.of(np.linalg.norm(aj - tcp_position(m, run.joint_space_q), axis=1))
        for k, m in (
            ("before", run.controller),
            ("after", run.result.model),
            ("geometric_only", getattr(run.geometric_only, "model", None)),
        )
        if m is not None
    }
