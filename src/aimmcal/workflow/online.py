"""The on-line calibration procedure (paper Fig. 2 and section III.C), as one library function.

:func:`run_procedure` is *the* procedure: ``aimmcal run`` calls it with the digital twin's
devices, ``aimmcal process`` with recorded device files. It sees a :class:`Workshop` (design
and certified values) and a :class:`~aimmcal.workflow.devices.Devices` object (device calls
only); it returns an :class:`OnlineRun` of estimates, covariances, plans and measurements, with
no truth in it. How wrong the estimates were is the scorer's business
(:mod:`aimmcal.simulation.scoring`).

Stages:

1. **network** — tracker distances → self-calibration, station transfer → ``T_world_station``
   with covariance for every base station (:func:`aimmcal.metrology.calibrate_network`);
2. **driving mode** — the IR cameras (exterior poses from calibration boards on the stations,
   eq. 7) locate the platform's balls → rough ``T_world_base`` (eq. 1);
3. **machining mode** — for each planned configuration: CCD-guided approach into a station's
   measurable volume, station readings → TCP in the world with its covariance; every measured
   configuration is visited again (the arm leaves and comes back, ``visits`` in all), so that the
   arm's repeatability is measured and averaged;
4. **identification** of the complete parameter set on site by generalised least squares with
   the measurement covariance ``C = C_station + C_sensor + C_arm`` (station pose errors shared by
   all measurements of a station; sensor errors; the arm's repeatability ``J_q Σ_q J_qᵀ`` per
   visit). The variance factor is tested (χ², :attr:`ProcedureOptions.significance`); when the
   test fails, the three components are re-weighted by variance-component estimation and the
   fit repeated. With a documented load the joints' gravity compliances are tried and kept when
   significant (then ``payload.x/y`` too), and each kept compliance must stay significant in the
   final fit;
5. **evaluation** — predicted TCP error on planned task configurations (in the workstation's task
   volume when it has one, :mod:`aimmcal.workflow.task`; then also over the whole joint space, for
   comparison) and **compensation** (joint targets from the calibrated model); with
   ``validation_fraction`` > 0, measured errors on held-out measurements;
6. **moving on** — at the second workstation only ``T_world_base`` is re-estimated from a few
   measurements; the arm's parameters carry over.

Configuration planning: each station's nominal measuring pose is reached with the target
turned by ``k · 360°/rotations`` (the sphere layout is symmetric, the TCP on its axis) and in
up to ``branches`` inverse-kinematics branches of the controller's model, so that one station
gives several joint configurations for the same TCP position.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from aimmcal.errors import IdentificationError, NotMeasurableError
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import CalibrationResult, identify_joint
from aimmcal.identification.pipeline import split_measurements
from aimmcal.kinematics.fk import forward_kinematics, identification_jacobian, joint_jacobian
from aimmcal.kinematics.ik import IKResult, inverse_kinematics
from aimmcal.kinematics.model import KinematicModel
from aimmcal.kinematics.sampling import singular_margin
from aimmcal.metrology.base_station import measure_tcp
from aimmcal.metrology.network import NetworkCalibration, calibrate_network
from aimmcal.metrology.tracker import TRACKER_ERRORS_PAPER_SPEC
from aimmcal.metrology.transfer import PointSet
from aimmcal.transforms import Array, invert, skew
from aimmcal.vision.exterior import calibrate_ir_cameras
from aimmcal.vision.guidance import GuidancePlan, NominalArm, guide_to_station
from aimmcal.vision.ir_array import PlatformMarkers, locate_platform
from aimmcal.workflow.devices import Devices
from aimmcal.workflow.inadequacy import Inadequacy, held_out_stations
from aimmcal.workflow.task import joint_space_configurations, task_configurations
from aimmcal.workflow.variance import VarianceTest, predicted_error_budget, rescaled, weighted_fit
from aimmcal.workflow.workshop import Workshop, rotated, station_designs

Progress = Callable[[str, float], None]

#: Components held at their stated scale by the re-weighting: figures that come from certificates
#: and the network's own adjustment (sensor noise, station and target geometry, station poses). Only
#: the arm's repeatability — a prior from the data sheet — is estimated: the station-shared
#: component is seen through a dozen stations whose shifts the fit partly absorbs, too few to
#: scale it (runs gave 0.5–0.9 with large scatter, which made the prediction optimistic).
VCE_FIXED = ("sensor", "target", "station")


#: Prior σ of the arm's per-visit joint error when the robot file declares none (µrad).
DEFAULT_ARM_REPEATABILITY_URAD = 10.0


#: Default pre-pose offset of the unidirectional approach (deg per joint; ≫ a reducer's lost motion, ~0.01°).
APPROACH_DEG = 0.5


@dataclass(frozen=True)
class ProcedureOptions:
    """Choices of the procedure (the workshop file's ``procedure:`` section gives some of them).

    Attributes
    ----------
    arm_repeatability_urad : float or None
        Prior σ of the arm's random joint error per visit (µrad). None (default): the robot file's
        ``repeatability_urad``, else :data:`DEFAULT_ARM_REPEATABILITY_URAD` (10 µrad, what the KR500's
        ISO 9283 RP of ±0.08 mm gives). Re-estimated by variance-component estimation.
    visits : int or None
        Visits of every measured configuration at the first workstation (the arm leaves and comes
        back between them): the repeatability is measured, not only assumed, and averaged. None
        (default): the workshop's ``procedure.visits`` (3 unless the file says otherwise).
    vce : bool
        Re-weight by variance-component estimation when the χ² test of the variance factor fails.
    significance : float
        Significance level of the two-sided χ² test of the variance factor.
    weighting : {"full", "diagonal", "station"}
        ``full``: station + sensor + arm components; ``station``: no arm term (earlier versions);
        ``diagonal``: per-measurement σ only.
    validation_fraction : float
        Share of the first workstation's measurements held out for a measured validation.
    seed : int
        Seed of the hold-out.
    compliance : tuple of int or None
        Joints (1-based) whose gravity compliance is identified. None (default): every revolute
        joint after the first is tried when the workshop documents a load, and kept when it is
        identifiable and significant (``|c| ≥ compliance_significance · σ_c``); ``()``: none.
    compliance_significance : float
    payload : bool
        With compliances identified, also identify the payload's centre of mass across the flange
        axis (``payload.x``, ``payload.y``, starting from the documented one): the gravity moments of
        a payload off the flange axis turn with the wrist, which one compliance per joint on the
        documented centre of mass cannot follow (docs/workshop.md). ``payload.z`` stays documented.
    payload_std_mm : float
        The fitted centre of mass is kept only when both coordinates are determined to this standard
        uncertainty (mm) or better; otherwise the fit is repeated with the documented one.
    plan : {"all", "designed"}
        ``all``: every configuration the planner finds (stations × turns × branches); ``designed``:
        the same candidates ordered by the I criterion over task configurations of the workstation
        (:func:`aimmcal.design.plan_measurements`), measured until the predicted RMS task error
        reaches ``measurement_target_mm`` or ``budget`` configurations were measured.
    budget, measurement_target_mm : int, float
        The designed plan's limits (configurations; mm).
    orientation : bool
        Use the orientation the stations measure (the TCP frame as three points, targets
        ``frame_x`` and ``frame_y`` of the model; with ``weighting="full"`` only). Off by default:
        on the built-in workshop it lowered the after-calibration error of seed 0 by ~10 %
        (0.106 → 0.095 mm) but made the prediction optimistic (0.064 mm predicted) and the run twice
        as long (docs/workshop.md).
    approach_deg : float
        Unidirectional approach (as the ISO 9283 test cycle reaches each pose from the same side):
        every measured pose is reached from a pre-pose ``approach_deg`` below it in every joint (each
        joint arrives moving upward), so a reducer's lost motion sits on the same flank at every
        measurement — a joint-space bias the joint zero (and, where gravity preloads the gear, the
        compliance) absorbs, not a random ±b/2 by the previous move. The task program approaches its poses the same way
        (:func:`pre_pose`; the scorer visits the task poses so). 0: no pre-pose (the arm comes from
        wherever the previous move left it).
    inadequacy : bool
        Estimate the model inadequacy from held-out stations (:mod:`aimmcal.workflow.inadequacy`,
        with ``weighting="full"``) and add it to the predicted task-pose error; the parametric
        prediction alone stays in :attr:`OnlineRun.predicted_parametric_mm`.
    """

    arm_repeatability_urad: float | None = None
    visits: int | None = None
    vce: bool = True
    significance: float = 0.05
    weighting: str = "full"
    validation_fraction: float = 0.0
    seed: int = 0
    compliance: tuple[int, ...] | None = None
    compliance_significance: float = 3.0
    payload: bool = True
    payload_std_mm: float = 20.0
    orientation: bool = False
    plan: str = "all"
    budget: int | None = None
    measurement_target_mm: float | None = None
    approach_deg: float = APPROACH_DEG
    inadequacy: bool = True


def pre_pose(q: Array, approach_rad: float) -> Array:
    """The pre-pose ``q − approach`` (rad, every joint; rows are configurations) from which ``q`` is
    approached with every joint moving upward (:attr:`ProcedureOptions.approach_deg`)."""
    return np.asarray(q, dtype=float) - float(approach_rad)


def approach(devices: Devices, q: Array, approach_rad: float) -> None:
    """Move to ``q`` through its pre-pose (approach 0: straight to ``q``)."""
    if approach_rad > 0:
        devices.move_to(pre_pose(q, approach_rad))
    devices.move_to(q)


@dataclass(frozen=True, eq=False)
class StationMeasurement:
    """One guided measurement: where the arm was, what the station reported."""

    station: str
    rotation: int
    q: Array
    p_world: Array | None
    covariance: Array | None
    corrections: int
    guidance_status: str
    reason: str
    contributions: dict | None = None  # "station_pose" and "sensor_readings" parts of the covariance (mm²)
    repeat_of: int | None = None  # index of the measurement this one repeats
    #: The measured TCP frame as three points (TCP, TCP + L·x, TCP + L·y of the TCP frame, world, mm)
    #: and their covariance parts: "sensor" (9, 9), "station_J" (9, 6) and "station_C" (6, 6) of the
    #: station's pose, for the orientation the stations measure (see :func:`frame_points`).
    frame: tuple | None = None


@dataclass(frozen=True, eq=False)
class Stage:
    name: str
    seconds: float
    summary: str


@dataclass(frozen=True, eq=False)
class OnlineRun:
    """Everything :func:`run_procedure` produced: estimates, uncertainties, plans — no truth."""

    workshop: Workshop
    options: ProcedureOptions
    network: NetworkCalibration
    ir_cameras: tuple
    rough_base: dict[str, Array]
    measurements: tuple[StationMeasurement, ...]
    data: Measurements
    result: CalibrationResult
    variance: VarianceTest
    task_q: Array
    controller: KinematicModel
    predicted_after_mm: Array  # E‖δp‖ at the task poses: parameter uncertainty and the arm's repeatability
    predicted_parameters_mm: Array  # the parameter uncertainty alone
    predicted_budget_mm: dict  # RMS task-pose error by covariance component (workflow.variance.predicted_error_budget)
    desired: Array  # task poses as the controller plans them, (N, 4, 4)
    compensation: IKResult
    second_measurements: tuple[StationMeasurement, ...] = ()
    second_result: CalibrationResult | None = None
    second_controller: KinematicModel | None = None
    second_task_q: Array | None = None
    validation: Measurements | None = None
    validation_before_mm: Array | None = None
    validation_after_mm: Array | None = None
    geometric_only: CalibrationResult | None = None
    #: With a task volume: configurations over the whole joint space and their predicted error, for
    #: comparison (the task poses then lie in the volume); None without one (the task poses are those).
    joint_space_q: Array | None = None
    predicted_joint_space_mm: Array | None = None
    #: The model inadequacy from held-out stations (None: not estimated) and the prediction without it
    inadequacy: Inadequacy | None = None
    predicted_parametric_mm: Array | None = None
    stages: tuple[Stage, ...] = ()
    summary: dict = field(default_factory=dict)

    @property
    def uncompensated(self) -> tuple[int, ...]:
        """Task poses whose compensated joints would leave the joint limits."""
        return tuple(int(i) for i in np.flatnonzero(~self.compensation.success))


def _sigma(cov: Array) -> Array:
    return np.sqrt(np.trace(cov, axis1=-2, axis2=-1) / 3.0)


def plan_configurations(
    controller: KinematicModel,
    T_world_tcp_goals: Array,
    rng: np.random.Generator,
    *,
    branches: int,
    seeds: int = 48,
    min_separation: float = 0.5,
    min_singular: float = 0.05,
    limit_margin: float = np.deg2rad(8.0),
) -> list[list[Array]]:
    """For each goal pose, up to ``branches`` distinct joint solutions of the controller's model.

    Random starts within the joint limits are solved in one batch; solutions at least
    ``limit_margin`` inside the joint limits (the guidance needs room to correct), away from
    singularities (:func:`aimmcal.kinematics.singular_margin`) and physically distinct — at least
    ``min_separation`` rad apart on some joint, revolute differences taken modulo 2π (q and
    q + 2π are the same arm pose) — are kept, most manipulable first.
    """
    lim = controller.joint_limits
    revolute = np.array([t == "revolute" for t in controller.joint_types])
    goals = np.asarray(T_world_tcp_goals, dtype=float).reshape(-1, 4, 4)
    n_goals = goals.shape[0]
    if n_goals == 0:
        return []
    # every goal's random starts in one IK batch (the draws are those of one draw per goal in turn)
    q0 = rng.uniform(lim[:, 0] * 0.9, lim[:, 1] * 0.9, size=(n_goals, seeds, controller.n_joints))
    ik = inverse_kinematics(
        controller, np.broadcast_to(goals[:, None], (n_goals, seeds, 4, 4)), q0, tol_mm=1e-3, tol_rad=1e-6, max_iterations=60
    )
    inside = ((ik.q >= lim[:, 0] + limit_margin) & (ik.q <= lim[:, 1] - limit_margin)).all(axis=-1)
    ok = ik.success & inside  # (goals, seeds)
    margin = np.full(ok.shape, -np.inf)
    if ok.any():
        margin[ok] = singular_margin(controller, ik.q[ok])
    out: list[list[Array]] = []
    for g in range(n_goals):  # greedy choice among a goal's few good solutions
        good = ik.q[g][ok[g]]
        m = margin[g][ok[g]]
        chosen: list[Array] = []
        for i in np.argsort(-m):
            if m[i] < min_singular or len(chosen) >= branches:
                break
            d = good[i] - np.array(chosen).reshape(-1, controller.n_joints)
            d = np.where(revolute, np.angle(np.exp(1j * d)), d)  # q and q + 2π are the same arm pose
            if (np.abs(d).max(axis=1, initial=0.0) > min_separation).all():
                chosen.append(good[i])
        out.append(chosen)
    return out


def _guidance_plan(ws: Workshop, net: NetworkCalibration, station: str, k: int) -> GuidancePlan:
    st, tg = station_designs(ws)[station]
    return GuidancePlan(
        T_world_station=net.T_world_station[station].T,
        T_station_camera=ws.T_station_camera,
        T_station_target_goal=st.T_station_target_nominal,
        T_tcp_target=rotated(invert(tg.T_target_tcp), k, ws.rotations),
        T_target_marker=ws.T_target_marker,
    )


#: Length (mm) of the frame points' legs: the measured TCP orientation enters the fit as two points
#: 100 mm from the TCP along the TCP frame's x and y axes (targets ``frame_x``, ``frame_y``).
FRAME_LEG_MM = 100.0
FRAME_TARGETS = ("frame_x", "frame_y")
FRAME_FLOOR_MM = 1e-3


def frame_points(ws: Workshop, net: NetworkCalibration, station: str, k: int, tp) -> tuple:
    """The measured TCP frame as three world points and the parts of their covariance.

    The station measures the target's whole pose (``tp.pose``: ``T_station_target`` with its
    6×6 covariance); the TCP frame follows from the end-effector design, turned with the target.
    The points ``TCP``, ``TCP + L x̂``, ``TCP + L ŷ`` carry the orientation to a position-only fit.
    Returns ``(points (3, 3), {"sensor": (9, 9), "station_J": (9, 6), "station_C": (6, 6)})``.
    """
    _, tg = station_designs(ws)[station]
    T_target_tcp = invert(rotated(invert(tg.T_target_tcp), k, ws.rotations))
    legs = np.array([[0.0, 0.0, 0.0], [FRAME_LEG_MM, 0.0, 0.0], [0.0, FRAME_LEG_MM, 0.0]])
    p_target = legs @ T_target_tcp[:3, :3].T + T_target_tcp[:3, 3]
    p_station, C_station = tp.pose.transform_points_joint(p_target)
    T_ws = net.T_world_station[station]
    R = T_ws.T[:3, :3]
    Rb = np.kron(np.eye(3), R)
    J = T_ws.point_jacobian(p_station).reshape(9, 6)
    points = p_station @ R.T + T_ws.T[:3, 3]
    return points, {"sensor": Rb @ C_station @ Rb.T, "station_J": J, "station_C": T_ws.covariance}


#: A reading set whose sphere centres disagree with the target's rigid layout by more than this
#: σ0 (≈ 1 expected; at most 2.9 over the 259 sets of a default run) holds a gross reading error
#: (a displacement sensor millimetres off): it is excluded and reported, never fitted.
GROSS_SIGMA0 = 10.0


def _from_readings(
    ws: Workshop,
    net: NetworkCalibration,
    station: str,
    k: int,
    q: Array,
    readings,
    corrections: int,
    status: str,
    repeat_of: int | None = None,
) -> StationMeasurement:
    st, tg = station_designs(ws)[station]
    m = measure_tcp(st, tg, net.T_world_station[station], readings)
    if not m.measurable:
        return StationMeasurement(station, k, q, None, None, corrections, status, m.reason, repeat_of=repeat_of)
    s0 = m.target.sigma0
    if np.isfinite(s0) and s0 > GROSS_SIGMA0:
        why = (
            f"gross reading error: the readings disagree with the target's sphere layout by σ0 = {s0:.3g} "
            f"(≈ 1 expected, bound {GROSS_SIGMA0:g}); excluded"
        )
        return StationMeasurement(station, k, q, None, None, corrections, status, why, repeat_of=repeat_of)
    return StationMeasurement(
        station,
        k,
        q,
        m.p_world,
        m.covariance,
        corrections,
        status,
        "measured",
        m.contributions,
        repeat_of,
        frame_points(ws, net, station, k, m.target),
    )


def _read_station(
    ws: Workshop,
    net: NetworkCalibration,
    devices: Devices,
    station: str,
    k: int,
    q: Array,
    corrections: int,
    status: str,
    repeat_of: int | None = None,
) -> StationMeasurement:
    return _from_readings(ws, net, station, k, q, devices.station_readings(station, k), corrections, status, repeat_of)


def _measure_at(
    devices: Devices,
    ws: Workshop,
    net: NetworkCalibration,
    controller: KinematicModel,
    station: str,
    k: int,
    q_start: Array,
    approach_rad: float = 0.0,
) -> StationMeasurement:
    def read(q: Array):
        devices.move_to(q)
        return devices.ccd_reading(station, k)

    g = guide_to_station(
        NominalArm(controller), read, _guidance_plan(ws, net, station, k), q_start, max_corrections=ws.max_corrections
    )
    if not g.success:
        return StationMeasurement(station, k, np.asarray(q_start), None, None, g.corrections, g.status, g.message)
    if approach_rad > 0:  # the guided pose, reached again from its pre-pose
        approach(devices, g.q[-1], approach_rad)
    return _read_station(ws, net, devices, station, k, g.q[-1], g.corrections, g.status)


def _jobs(
    ws: Workshop, net: NetworkCalibration, controller: KinematicModel, workstation: str, rng: np.random.Generator, limit: int | None
) -> list[tuple[str, int, Array]]:
    specs = ws.stations_at(workstation)
    goals = []
    for spec in specs:
        st, tg = station_designs(ws)[spec.name]
        T_ws = net.T_world_station[spec.name].T
        goals += [
            T_ws @ st.T_station_target_nominal @ invert(rotated(invert(tg.T_target_tcp), k, ws.rotations))
            for k in range(ws.rotations)
        ]
    # one IK batch for every goal of the workstation (station by station, rotation by rotation)
    plans = plan_configurations(controller, np.array(goals).reshape(-1, 4, 4), rng, branches=ws.branches)
    jobs = [(spec.name, k, q) for i, spec in enumerate(specs) for k in range(ws.rotations) for q in plans[i * ws.rotations + k]]
    if limit is not None:
        # few measurements: interleave the stations (one configuration of each in turn) so that
        # the first `limit` successful ones spread over every station that can be reached
        by_station: dict[str, list] = {}
        for job in jobs:
            by_station.setdefault(job[0], []).append(job)
        jobs = [
            by_station[n][i]
            for i in range(max(map(len, by_station.values()), default=0))
            for n in by_station
            if i < len(by_station[n])
        ]
    return jobs


def acquire(
    devices: Devices,
    ws: Workshop,
    net: NetworkCalibration,
    controller: KinematicModel,
    workstation: str,
    rng: np.random.Generator,
    *,
    limit: int | None,
    visits: int,
    progress: Progress | None,
    design: ProcedureOptions | None = None,
    plan_log: dict | None = None,
    approach_rad: float = 0.0,
) -> list[StationMeasurement]:
    """The station measurements at a workstation: guided live, or as recorded.

    A live cell is steered: planned configurations, CCD guidance, readings; every measured
    configuration is visited ``visits`` times in all (the arm leaves and comes back; with
    ``approach_rad`` every reading's visit comes from the pose's pre-pose, :func:`pre_pose`). A recording
    gives its visits in order (each reading set with the joint values the controller reported).
    """
    recorded = devices.recorded_visits(workstation)
    if recorded is not None:
        out = []
        for station, k, q, readings in recorded:
            out.append(_from_readings(ws, net, station, k, q, readings, 0, "recorded"))
        return _link_repeats(out)
    jobs = _jobs(ws, net, controller, workstation, rng, limit)
    if design is not None and design.plan == "designed" and jobs:
        jobs = _designed_order(ws, net, controller, workstation, jobs, design, visits, plan_log)
    out: list[StationMeasurement] = []
    done = 0
    total = len(jobs) if limit is None else limit
    for i, (name, k, q) in enumerate(jobs):
        m = _measure_at(devices, ws, net, controller, name, k, q, approach_rad)
        out.append(m)
        done += m.p_world is not None
        if m.p_world is not None:
            first = len(out) - 1
            for _ in range(visits - 1):
                # leave (to the pre-pose, or back to the planned start) and come back
                devices.move_to(pre_pose(m.q, approach_rad) if approach_rad > 0 else q)
                devices.move_to(m.q)
                out.append(_read_station(ws, net, devices, name, k, m.q, 0, "repeat", repeat_of=first))
        if progress:
            progress(f"guided measurements: {done}/{total} ({name})", min(done / total, 1.0) if limit else (i + 1) / total)
        if limit is not None and done >= limit:
            break
    return out


#: Joint compliance (rad/(N·m)) at which the designed plan evaluates the payload's columns: the order
#: of heavy arms' joints (stiffness 10⁶–10⁷ N·m/rad; Dumas et al. 2011), not a value of this arm.
PLAN_COMPLIANCE = 1e-7


def _designed_order(
    ws: Workshop,
    net: NetworkCalibration,
    controller: KinematicModel,
    workstation: str,
    jobs: list,
    opt: ProcedureOptions,
    visits: int,
    plan_log: dict | None,
) -> list:
    """The jobs ordered (and cut) by the I-optimal plan over the workstation's task configurations.

    Each candidate's own TCP covariance before measuring: the stated sensor σ and the arm's
    repeatability prior, divided by ``visits``. What the candidates of one station share — the
    station's pose error from the network at its nominal measuring point — is planned as it is
    fitted (:func:`covariance_components`): a translation offset per station, a nuisance parameter
    of the plan with that covariance as its prior, so a further candidate at an already measured
    station is worth less than one at a new station.
    """
    from aimmcal.design import select_design
    from aimmcal.design.criteria import design_problem

    q_pool = np.array([q for _, _, q in jobs])
    _, Jq = joint_jacobian(controller, q_pool)
    arm = (opt.arm_repeatability_urad * 1e-6) ** 2 * np.einsum("nij,nkj->nik", Jq[:, :3], Jq[:, :3])
    cov = np.empty((len(jobs), 3, 3))
    stations = list(dict.fromkeys(name for name, _, _ in jobs))
    shared = {}
    for i, (name, _, _) in enumerate(jobs):
        st, tg = station_designs(ws)[name]
        if name not in shared:
            p = (st.T_station_target_nominal @ tg.T_target_tcp)[:3, 3]
            shared[name] = net.T_world_station[name].transform_points(p)[1]
        cov[i] = (arm[i] + np.eye(3) * float(np.mean(st.sigma)) ** 2) / visits
    task = _task_q(ws, workstation, controller, np.random.default_rng(opt.seed + 7919))
    n = min(opt.budget or len(jobs), len(jobs))
    free = None
    model = controller
    if controller.load is not None:  # plan for the compliance terms the fit will try, too
        from aimmcal.identification.identifiability import analyze_identifiability

        joints = [j + 1 for j in range(1, controller.n_joints) if controller.joint_types[j] == "revolute"]
        cands = [*controller.geometric_parameter_names, *(f"joint{j}.c" for j in joints)]
        if opt.payload and PLAN_COMPLIANCE > 0:
            # the payload's columns are c_j ∂τ_j/∂c, zero at the controller's c = 0: plan at a prior
            # compliance of the arm's class so the plan sees what the fit will identify
            model = controller.with_parameters({f"joint{j}.c": PLAN_COMPLIANCE for j in joints})
            cands += [n for n in controller.payload_parameter_names if n != "payload.z"]
        free = list(analyze_identifiability(model, q_pool, candidates=cands).free)
    problem = _with_station_offsets(
        design_problem(model, q_pool, task_q=task, covariance_mm2=cov, free=free),
        [stations.index(name) for name, _, _ in jobs],
        [shared[s] for s in stations],
        np.linalg.inv(np.linalg.cholesky(cov)),
        stations,
    )
    d = select_design(problem, n, criterion="I", target_rms_mm=opt.measurement_target_mm)
    if plan_log is not None:
        plan_log.update(
            candidates=len(jobs), chosen=len(d.indices), status=d.status, predicted_rms_mm=[float(v) for v in d.predicted_rms_mm]
        )
    return [jobs[i] for i in d.indices]


def _with_station_offsets(problem, station_of: list[int], C_station: list[Array], Linv: Array, names: list[str]):
    """``problem`` with a translation offset per station (mm) as nuisance parameters: column block ``I``
    for the candidates of that station (whitened by ``Linv`` ``(K, 3, 3)``), prior information
    ``C_station⁻¹``, no weight in the task criterion."""
    K, _, p = problem.X.shape
    m = len(C_station)
    E = np.zeros((K, 3, 3 * m))
    for s in range(m):
        rows = np.flatnonzero(np.asarray(station_of) == s)
        E[rows, :, 3 * s : 3 * s + 3] = Linv[rows]
    M0 = np.zeros((p + 3 * m, p + 3 * m))
    M0[:p, :p] = problem.M0
    for s, C in enumerate(C_station):
        M0[p + 3 * s : p + 3 * s + 3, p + 3 * s : p + 3 * s + 3] = np.linalg.inv(C)
    W = np.zeros_like(M0)
    W[:p, :p] = problem.W
    task_J = np.concatenate([problem.task_J, np.zeros(problem.task_J.shape[:2] + (3 * m,))], axis=2)
    return replace(
        problem,
        X=np.concatenate([problem.X, E], axis=2),
        M0=M0,
        W=W,
        task_J=task_J,
        scale=np.concatenate([problem.scale, np.ones(3 * m)]),
        free=(*problem.free, *(f"station[{n}].{a}" for n in names for a in "xyz")),
    )


def _link_repeats(ms: list[StationMeasurement]) -> list[StationMeasurement]:
    """Mark recorded measurements whose joint values repeat an earlier one's (the same visit target)."""
    seen: dict[tuple, int] = {}
    out = []
    for i, m in enumerate(ms):
        key = (m.station, m.rotation, tuple(np.round(np.asarray(m.q), 9)))
        out.append(replace(m, repeat_of=seen[key]) if key in seen else m)
        seen.setdefault(key, i)
    return out


def covariance_components(ms: list[StationMeasurement], controller: KinematicModel, joint_sigma_rad: float) -> dict[str, Array]:
    """The measurement covariance ``(3N, 3N)`` of the stacked TCP positions, by component (mm²).

    * ``station`` — all measurements at one station share that station's pose error
      (``T_world_station`` from the network): its contribution, averaged over the station's
      measurements (they lie within a few mm of each other), fills every block of the station;
    * ``sensor`` — each measurement's own sensor contribution on its diagonal block;
    * ``arm`` — the arm's repeatability per visit, ``σ_q² J_p J_pᵀ`` (``J_p`` the positional
      joint Jacobian of the controller's model), on the diagonal blocks;
    * ``target`` — the sphere target's certificate uncertainty, shared by every measurement.

    The station blocks hold the station's pose (network) and geometry (certificate) uncertainty.
    """
    n = len(ms)
    stations = np.array([m.station for m in ms])
    C_st = np.zeros((3 * n, 3 * n))
    for name in dict.fromkeys(stations):
        idx = np.flatnonzero(stations == name)
        shared = np.mean(
            [ms[i].contributions["station_pose"] + ms[i].contributions.get("station_geometry", 0.0) for i in idx], axis=0
        )
        rows = (3 * idx[:, None] + np.arange(3)).ravel()
        C_st[np.ix_(rows, rows)] = np.kron(np.ones((idx.size, idx.size)), shared)
    blocks = np.array([m.contributions["sensor_readings"] for m in ms])
    _, J = joint_jacobian(controller, np.array([m.q for m in ms]))
    Jp = J[:, :3, :]
    arm = joint_sigma_rad**2 * np.einsum("nij,nkj->nik", Jp, Jp)
    out = {"station": C_st, "sensor": _block_diag(blocks), "arm": _block_diag(arm)}
    if all("target_geometry" in m.contributions for m in ms):
        # one target for every measurement: its as-built geometry is a systematic error shared by all
        # (turned with the target; averaged here like the station blocks)
        out["target"] = np.kron(np.ones((n, n)), np.mean([m.contributions["target_geometry"] for m in ms], axis=0))
    return out


def _block_diag(blocks: Array) -> Array:
    n = blocks.shape[0]
    C = np.zeros((3 * n, 3 * n))
    idx = np.arange(n)
    C.reshape(n, 3, n, 3)[idx, :, idx, :] = blocks
    return C


def to_measurements(ms: list[StationMeasurement], source: str, *, covariance: Array | None = None) -> Measurements:
    """The measured ones of ``ms`` as :class:`Measurements` (positions, σ, full covariance)."""
    ok = [m for m in ms if m.p_world is not None]
    if not ok:
        raise NotMeasurableError(
            f"{source}: no station became measurable (guidance: "
            f"{', '.join(sorted({m.guidance_status for m in ms})) or 'no reachable configuration'})"
        )
    sig = np.maximum(_sigma(np.array([m.covariance for m in ok])), 1e-6)
    if covariance is not None:
        sig = np.maximum(np.sqrt(np.diag(covariance).reshape(-1, 3).mean(axis=1)), 1e-6)
    return Measurements(
        q=np.array([m.q for m in ok]),
        p_world=np.array([m.p_world for m in ok]),
        sigma_mm=sig,
        source=source,
        covariance_mm2=covariance,
    )


def frame_components(ms: list[StationMeasurement], controller: KinematicModel, joint_sigma_rad: float) -> dict[str, Array]:
    """:func:`covariance_components` for the frame points: ``(9N, 9N)`` per component (mm²).

    The station blocks are exact: measurements ``i``, ``j`` at one station share its pose error,
    ``J_i C_ws J_jᵀ``, plus its geometry (certificate) error, common to the three points; the
    arm term uses each point's own joint Jacobian (``J_v − [p − p_tcp]× J_ω``).
    """
    n = len(ms)
    stations = np.array([m.station for m in ms])
    C_st = np.zeros((9 * n, 9 * n))
    for name in dict.fromkeys(stations):
        idx = np.flatnonzero(stations == name)
        J = np.concatenate([ms[i].frame[1]["station_J"] for i in idx])  # (9k, 6)
        C = ms[idx[0]].frame[1]["station_C"]
        geo = np.mean([ms[i].contributions.get("station_geometry", np.zeros((3, 3))) for i in idx], axis=0)
        rows = (9 * idx[:, None] + np.arange(9)).ravel()
        C_st[np.ix_(rows, rows)] = J @ C @ J.T + np.kron(np.ones((3 * idx.size, 3 * idx.size)), geo)
    sensor = np.zeros((9 * n, 9 * n))
    arm = np.zeros((9 * n, 9 * n))
    _, Jq = joint_jacobian(controller, np.array([m.q for m in ms]))
    for i, m in enumerate(ms):  # per measurement blocks (a few hundred)
        sl = slice(9 * i, 9 * i + 9)
        # the three points of one rigid frame have 6, not 9, independent coordinates: a 1 µm floor per
        # coordinate keeps the covariance regular (the fitted frame targets absorb the rigid constraints)
        sensor[sl, sl] = m.frame[1]["sensor"] + np.eye(9) * FRAME_FLOOR_MM**2
        d = m.frame[0] - m.frame[0][0]
        Jp = np.concatenate([Jq[i, :3] - skew(dv) @ Jq[i, 3:] for dv in d])  # (9, n)
        arm[sl, sl] = joint_sigma_rad**2 * Jp @ Jp.T
    out = {"station": C_st, "sensor": sensor, "arm": arm}
    if all("target_geometry" in m.contributions for m in ms):
        tgt = np.mean([m.contributions["target_geometry"] for m in ms], axis=0)
        out["target"] = np.kron(np.ones((3 * n, 3 * n)), tgt)
    return out


def _weighted_data(
    ms: list[StationMeasurement], controller: KinematicModel, options: ProcedureOptions, source: str
) -> tuple[Measurements, dict[str, Array]]:
    ok = [m for m in ms if m.p_world is not None]
    if not ok:
        to_measurements(ms, source)  # raises with the guidance statuses
    if options.orientation and options.weighting == "full":
        comps = frame_components(ok, controller, options.arm_repeatability_urad * 1e-6)
        C = sum(comps.values())
        data = Measurements(
            q=np.repeat(np.array([m.q for m in ok]), 3, axis=0),
            p_world=np.concatenate([m.frame[0] for m in ok]),
            sigma_mm=np.sqrt(np.diagonal(C).reshape(-1, 3).mean(axis=1)),
            source=source,
            covariance_mm2=C,
            target=np.tile(["", *FRAME_TARGETS], len(ok)),
        )
        return data, comps
    comps = covariance_components(ok, controller, options.arm_repeatability_urad * 1e-6)
    if options.weighting == "station":
        comps.pop("arm")
    elif options.weighting == "diagonal":
        d = np.diagonal(sum(comps.values())).reshape(-1, 3).mean(axis=1)
        return Measurements(
            q=np.array([m.q for m in ok]), p_world=np.array([m.p_world for m in ok]), sigma_mm=np.sqrt(d), source=source
        ), {}
    elif options.weighting != "full":
        raise IdentificationError(f"unknown weighting {options.weighting!r} (expected full, station or diagonal)")
    return to_measurements(ok, source, covariance=sum(comps.values())), comps


def _significant(r: CalibrationResult, name: str, k: float) -> bool:
    """Whether parameter ``name`` was identified and is at least ``k`` standard uncertainties from 0."""
    return name in r.free and abs(r.estimate[r.free.index(name)]) >= k * r.std_of(name)


def _compliance_joints(
    opt: ProcedureOptions, nominal: KinematicModel, trial: Callable[[tuple[int, ...]], CalibrationResult]
) -> tuple[tuple[int, ...], CalibrationResult | None]:
    """The joints whose compliance is identified (see :attr:`ProcedureOptions.compliance`) and the
    trial fit that chose them (None when none was needed)."""
    if opt.compliance is not None:
        return tuple(opt.compliance), None
    if nominal.load is None:
        return (), None
    candidates = tuple(j + 1 for j in range(1, nominal.n_joints) if nominal.joint_types[j] == "revolute")
    r = trial(candidates)
    return tuple(j for j in candidates if _significant(r, f"joint{j}.c", opt.compliance_significance)), r


def predicted_error_mm(
    result: CalibrationResult, q: Array, joint_variance_rad2: float, *, samples: int = 4000, inadequacy_mm2: float = 0.0
) -> Array:
    """``E‖δp‖`` at each configuration with ``δp ~ N(0, J Σ Jᵀ + σ_q² J_q J_qᵀ + σ_m² I)``: the
    calibrated model's parameter uncertainty, at that visit the arm's own repeatability, and the
    model inadequacy per axis (:mod:`aimmcal.workflow.inadequacy`; 0: none)."""
    C = result.predicted_tcp_covariance(q)
    if inadequacy_mm2 > 0:
        C = C + inadequacy_mm2 * np.eye(3)
    if joint_variance_rad2 > 0:
        _, Jq = joint_jacobian(result.model, q)
        C = C + joint_variance_rad2 * np.einsum("nij,nkj->nik", Jq[:, :3], Jq[:, :3])
    w = np.clip(np.linalg.eigvalsh(C), 0.0, None)
    z2 = np.random.default_rng(0).standard_normal((samples, 3)) ** 2
    return np.sqrt(np.einsum("nk,sk->ns", w, z2)).mean(axis=-1)


def _task_q(ws: Workshop, workstation: str, model: KinematicModel, rng: np.random.Generator, n: int | None = None) -> Array:
    """The workstation's task configurations of ``model`` (:func:`~aimmcal.workflow.task.task_configurations`;
    ``n`` default its ``task_poses``)."""
    spec = ws.workstation(workstation)
    return task_configurations(
        model,
        spec.task_poses if n is None else n,
        rng,
        T_world_platform=spec.T_world_platform,
        box_platform=spec.task_box_platform,
        where=f"{ws.source}: workstation {workstation}: task_volume",
    )


def check_task_volumes(ws: Workshop) -> None:
    """Refuse, before any device is used, a task volume the arm cannot reach from the workstation's
    nominal parking pose (:class:`~aimmcal.errors.DataError` naming the workstation). Its own
    generator: the procedure's random stream is not touched."""
    for spec in ws.workstations:
        if spec.task_box_platform is not None:
            _task_q(ws, spec.name, ws.robot.with_base(spec.T_world_platform @ ws.T_platform_base), np.random.default_rng(0), 1)


def resolved_options(ws: Workshop, options: ProcedureOptions | None) -> ProcedureOptions:
    """``options`` (default :class:`ProcedureOptions`) with what they leave None filled in: the visits
    from the workshop's ``procedure.visits``; the arm's repeatability prior from the robot file's
    ``repeatability_urad``, else 10 µrad."""
    opt = options or ProcedureOptions()
    if opt.visits is None:
        opt = replace(opt, visits=ws.visits)
    if opt.arm_repeatability_urad is None:
        declared = ws.arm_repeatability_urad
        opt = replace(opt, arm_repeatability_urad=DEFAULT_ARM_REPEATABILITY_URAD if declared is None else float(declared))
    return opt


def run_procedure(
    ws: Workshop,
    devices: Devices,
    rng: np.random.Generator,
    *,
    options: ProcedureOptions | None = None,
    progress: Progress | None = None,
    on_stage: Callable[[Stage], None] | None = None,
) -> OnlineRun:
    """The whole on-line procedure (see module docs) against ``devices``.

    Parameters
    ----------
    ws : Workshop
        Design and certified values (no truth).
    devices : Devices
        Device calls only (:mod:`aimmcal.workflow.devices`): the twin's, a recording's, a cell's.
    rng : numpy.random.Generator
        The procedure's own randomness (configuration planning, task poses).
    options : ProcedureOptions, optional
    progress : callable(message, fraction), optional
    on_stage : callable(Stage), optional
        Called as each stage ends (``Stage.name``: ``"network"``, ``"camera exterior calibration"``,
        ``"driving mode"``, ``"machining mode"``, ``"identification"``, ``"evaluation"``,
        ``"second workstation"``), e.g. to start other work once a busy stage is over.
    """
    opt = resolved_options(ws, options)
    check_task_volumes(ws)
    stages: list[Stage] = []
    t0 = time.perf_counter()

    def stage(name: str, summary: str) -> None:
        nonlocal t0
        now = time.perf_counter()
        stages.append(Stage(name, now - t0, summary))
        t0 = now
        if on_stage:
            on_stage(stages[-1])
        if progress:
            progress(f"{name}: {summary}", 1.0)

    # 1. network ---------------------------------------------------------------------------
    designs = station_designs(ws)
    monuments = PointSet(
        tuple(f"M{i + 1}" for i in range(len(ws.monuments))),
        ws.monuments,
        np.broadcast_to(np.eye(3) * 1e-6, (len(ws.monuments), 3, 3)).copy(),
        "world",
    )
    # the trackers give distances; their uncertainty is the device's published figure (the workshop's)
    distances = {name: r.with_sigma(ws.distance_noise_mm) for name, r in devices.tracker_distances().items()}
    net = calibrate_network(
        distances,
        [designs[s.name][0] for s in ws.stations],
        reference=ws.reference,
        world_points=monuments,
        smr_point_covariance=TRACKER_ERRORS_PAPER_SPEC.point_covariance(),
    )
    worst = max(float(np.sqrt(np.trace(net.T_world_station[s.name].covariance[3:, 3:]))) for s in ws.stations)
    stage("network", f"{len(ws.stations)} base stations located, largest position uncertainty {worst:.4f} mm")

    board_views = getattr(devices, "ir_board_views", None)
    if board_views is not None:  # a live cell: the cameras' board images -> exterior poses (eq. 7)
        cams = calibrate_ir_cameras(ws.ir_cameras, board_views)
        stage("camera exterior calibration", f"{len(cams)} IR cameras, eq. 7 from their board images")
    else:  # a recording: the cameras as the recorded run calibrated them
        cams = tuple(devices.ir_cameras())
        stage("camera exterior calibration", f"{len(cams)} IR cameras (recorded calibration)")

    def drive(workstation: str) -> Array:
        devices.drive_to(workstation)
        fix = locate_platform(cams, devices.ir_detections(), PlatformMarkers(ws.balls_platform, ws.T_platform_base))
        return fix.require(NotMeasurableError).T_world_base

    # 2. driving mode ----------------------------------------------------------------------
    ws1 = ws.workstations[0].name
    rough = {ws1: drive(ws1)}
    nominal = ws.robot if ws.load is None else ws.robot.with_load(ws.load)
    if opt.orientation and opt.weighting == "full":
        tool = np.array([nominal[n] for n in ("tool.x", "tool.y", "tool.z")])
        nominal = nominal.with_targets(
            {FRAME_TARGETS[0]: tool + [FRAME_LEG_MM, 0.0, 0.0], FRAME_TARGETS[1]: tool + [0.0, FRAME_LEG_MM, 0.0]}
        )
    controller = nominal.with_base(rough[ws1])
    stage("driving mode", f"platform at {ws1} located by the IR array")

    # 3. machining mode --------------------------------------------------------------------
    plan_log: dict = {}
    ms = acquire(
        devices,
        ws,
        net,
        controller,
        ws1,
        rng,
        limit=None,
        visits=opt.visits,
        progress=progress,
        design=opt,
        plan_log=plan_log,
        approach_rad=np.deg2rad(opt.approach_deg),
    )
    data_all, comps = _weighted_data(ms, controller, opt, f"{ws.name}:{ws1}")
    stage("machining mode", f"{len(data_all)} of {len(ms)} configurations measured at {len(ws.stations_at(ws1))} stations")

    # 4. identification --------------------------------------------------------------------
    validation = None
    data = data_all
    if opt.validation_fraction > 0:
        data, validation = split_measurements(
            data_all, None, validation_fraction=opt.validation_fraction, rng=np.random.default_rng(opt.seed)
        )
        keep = np.isin(data_all.rows, data.rows)
        rows3 = np.repeat(keep, 3)
        comps = {k: c[np.ix_(rows3, rows3)] for k, c in comps.items()}

    def fit(
        d: Measurements, joints: tuple[int, ...] = (), start: KinematicModel = controller, extra: tuple[str, ...] = ()
    ) -> CalibrationResult:
        cands = [*nominal.geometric_parameter_names, *extra] if extra else None
        try:
            return identify_joint(nominal, d, initial=start, compliance=joints or None, candidates=cands)
        except IdentificationError as exc:
            raise IdentificationError(f"{exc} (the stations at {ws1} gave too few configurations)") from None

    joints, trial = _compliance_joints(opt, nominal, lambda j: fit(data, j))
    # the payload's centre of mass: its columns are c_j ∂τ_j/∂c, zero at c = 0, so it is fitted from the
    # trial's compliances on
    # — across the flange axis only (payload.x, payload.y): along it, the moment it adds is nearly
    # proportional to the one the compliances already scale (payload.z went hundreds of mm astray)
    payload = tuple(n for n in nominal.payload_parameter_names if n != "payload.z") if opt.payload and joints else ()
    start = controller
    if payload and trial is not None:  # the trial's values, less the compliances it found insignificant
        start = trial.model.with_parameters(
            {n: 0.0 for n in trial.model.compliance_parameter_names if int(n[len("joint") :].split(".")[0]) not in joints}
        )
    result, variance = weighted_fit(
        lambda d: fit(d, joints, start, payload),
        data,
        comps,
        significance=opt.significance,
        vce=opt.vce and bool(comps),
        fixed=VCE_FIXED,
    )
    if payload and not all(n in result.free and result.std_of(n) <= opt.payload_std_mm for n in payload):
        # a centre of mass the data do not determine (small compliances: its columns are c-sized) only adds
        # variance: keep the documented one
        payload = ()
        result, variance = weighted_fit(
            lambda d: fit(d, joints), data, comps, significance=opt.significance, vce=opt.vce and bool(comps), fixed=VCE_FIXED
        )
    if opt.compliance is None and joints:
        # the trial chose the compliances on the documented centre of mass; with the centre of mass
        # fitted, a compliance whose moment comes mostly from it (joint 4 under an off-axis payload)
        # trades against it: each compliance kept must be significant in the final fit as well
        weak = tuple(j for j in joints if not _significant(result, f"joint{j}.c", opt.compliance_significance))
        if weak:
            joints = tuple(j for j in joints if j not in weak)
            payload = payload if joints else ()
            start = start.with_parameters({f"joint{j}.c": 0.0 for j in weak})
            result, variance = weighted_fit(
                lambda d: fit(d, joints, start, payload),
                data,
                comps,
                significance=opt.significance,
                vce=opt.vce and bool(comps),
                fixed=VCE_FIXED,
            )
    geometric = None
    if joints:
        geometric = fit(rescaled(data, comps, variance.components) if comps else data)
    rep = result.identifiability
    stage(
        "identification",
        f"rank {rep.rank} of {result.nominal.n_parameters} (structural {rep.structural_rank}), "
        f"compliance of joints {', '.join(map(str, joints)) or 'none'}; variance factor "
        f"{variance.variance_factor:.2f} ({variance.verdict})",
    )

    # 5. evaluation and compensation ---------------------------------------------------------
    spec1 = ws.workstation(ws1)
    # task poses in the workstation's task volume (or over the joint space), 5° inside the joint limits
    task_q = _task_q(ws, ws1, controller, rng)
    desired = forward_kinematics(controller, task_q)  # the task poses as the controller plans them
    comp = inverse_kinematics(result.model, desired, task_q, tol_mm=1e-6, tol_rad=1e-9)
    if not comp.success.any():
        raise IdentificationError("compensation: inverse kinematics of the calibrated model failed at every task pose")
    arm_var = (opt.arm_repeatability_urad * 1e-6) ** 2 * variance.components.get("arm", 1.0)
    inad = None
    if opt.inadequacy and comps and opt.weighting == "full":
        # the final structure and weights, each station held out in turn (data rows: one per measurement,
        # or three per measurement with the orientation's frame points)
        st_rows = np.array([m.station for m in ms if m.p_world is not None])
        if len(data_all) != len(st_rows):
            st_rows = np.repeat(st_rows, len(data_all) // len(st_rows))
        st_rows = st_rows[np.isin(data_all.rows, data.rows)] if validation is not None else st_rows
        inad = held_out_stations(
            lambda d: fit(d, joints, result.model, payload), rescaled(data, comps, variance.components), st_rows
        )
    inad_var = inad.variance_mm2 if inad is not None else 0.0
    parametric = predicted_error_mm(result, task_q, arm_var if opt.weighting == "full" else 0.0)
    predicted = predicted_error_mm(result, task_q, arm_var if opt.weighting == "full" else 0.0, inadequacy_mm2=inad_var)
    budget = {}
    if comps:
        _, Jq = joint_jacobian(result.model, task_q)
        visit = arm_var * np.einsum("nij,nkj->nik", Jq[:, :3], Jq[:, :3]) if opt.weighting == "full" else None
        Jt = identification_jacobian(result.model, task_q)[..., result.model.index(list(result.free))]
        budget = predicted_error_budget(result, comps, variance.components, Jt, visit)
        if inad is not None:
            budget["model_inadequacy"] = float(np.sqrt(3.0 * inad_var))
            budget["total"] = float(np.hypot(budget["total"], budget["model_inadequacy"]))
    predicted_params = result.predicted_error_mm(task_q)
    val_before = val_after = None
    if validation is not None:
        val_before = np.linalg.norm(validation.p_world - forward_kinematics(controller, validation.q)[:, :3, 3], axis=1)
        val_after = np.linalg.norm(validation.p_world - forward_kinematics(result.model, validation.q)[:, :3, 3], axis=1)
    held = "" if inad is None else f" (parametric {parametric.mean():.4f}, model inadequacy {inad.sigma_mm:.4f} mm per axis)"
    stage(
        "evaluation",
        f"predicted task-pose error {predicted.mean():.4f} mm{held}; {comp.success.sum()} of {len(task_q)} task poses compensated",
    )

    # 6. second workstation ----------------------------------------------------------------
    second: tuple[StationMeasurement, ...] = ()
    second_result = arm = q2 = None
    if len(ws.workstations) > 1:
        ws2 = ws.workstations[1].name
        rough[ws2] = drive(ws2)
        arm = result.model.with_base(rough[ws2])
        second = tuple(
            acquire(
                devices,
                ws,
                net,
                arm,
                ws2,
                rng,
                limit=ws.second_station_measurements,
                visits=1,
                progress=progress,
                approach_rad=np.deg2rad(opt.approach_deg),
            )
        )
        data2, comps2 = _weighted_data(list(second), arm, opt, f"{ws.name}:{ws2}")
        if comps2 and variance.reweighted:  # the components as re-estimated at the first workstation
            data2 = rescaled(data2, comps2, variance.components)
        second_result = identify_joint(arm, data2, free=list(arm.base_parameter_names))
        q2 = _task_q(ws, ws2, arm, rng)
        stage("second workstation", f"{ws2}: base re-estimated from {len(data2)} measurements")
    joint_q = predicted_joint = None
    if spec1.task_box_platform is not None:  # for comparison: the same calibration over the whole joint space
        joint_q = joint_space_configurations(controller, spec1.task_poses, np.random.default_rng(rng.integers(2**63)))
        predicted_joint = predicted_error_mm(result, joint_q, arm_var if opt.weighting == "full" else 0.0, inadequacy_mm2=inad_var)
    return OnlineRun(
        workshop=ws,
        options=opt,
        joint_space_q=joint_q,
        predicted_joint_space_mm=predicted_joint,
        network=net,
        ir_cameras=tuple(cams),
        rough_base=rough,
        measurements=tuple(ms),
        data=data,
        result=result,
        variance=variance,
        task_q=task_q,
        controller=controller,
        predicted_after_mm=predicted,
        predicted_parameters_mm=predicted_params,
        predicted_budget_mm=budget,
        desired=desired,
        geometric_only=geometric,
        compensation=comp,
        second_measurements=second,
        second_result=second_result,
        second_controller=arm,
        second_task_q=q2,
        validation=validation,
        validation_before_mm=val_before,
        validation_after_mm=val_after,
        stages=tuple(stages),
        summary={"plan": opt.plan, **plan_log},
        inadequacy=inad,
        predicted_parametric_mm=parametric,
    )
