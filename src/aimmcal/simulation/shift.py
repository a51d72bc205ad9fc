"""A simulated shift after the on-line calibration: the twin's clock goes on, the hall's temperature moves.

:func:`simulate_shift` calibrates at the workshop's first workstation (the full on-line procedure,
:func:`aimmcal.workflow.online.run_procedure`; the platform then stays there) and :func:`run_shift`
lets the twin's clock run on through ``hours`` of production and, ``checks_per_hour`` times an hour,
lets the monitor (:mod:`aimmcal.workflow.monitor`, devices only) measure a check, test it and update
the model. Afterwards :func:`score_shift` — like :mod:`aimmcal.simulation.scoring`, a reader of the
truth — compares the true TCP at the workstation's task configurations with the model in use at each
check, with and without the updates.

The hall during the shift (K above its state at the end of the calibration):

* **the twin's own terms** go on where they saturate — the arm's warm-up
  (:func:`aimmcal.simulation.arm.temperature_rise`, ``2 K · (1 − e^{−t/45 min})``) and each motor's
  heating (:mod:`aimmcal.simulation.thermal_state`); the hall's *linear* drift of the calibration
  (``hall_drift_K_per_h``, ``stand_drift_K_per_h``, ``air_drift_K_per_h``: platform, stands and
  trackers' air) stops at the end of the calibration: a steady hall;
* **fluctuation** — the steady hall: three slow sinusoids (periods 1–4 h, random phases from the
  seed), RMS :data:`FLUCTUATION_RMS_K` together, on the arm's structure temperature;
* **drift** — the hall's temperature changes by ``drift_K`` at ``onset_h`` (hours after the
  calibration; drawn uniformly in ``[H/8, 3H/4]`` from the seed unless given):

  - ``thermal``: the arm's structure follows uniformly with the warm-up's time constant ``τ``,
    ``drift_K · (1 − e^{−(t − t_on)/τ})``: every link length and the tool point grow by ``1 + α ΔT``
    (:func:`aimmcal.simulation.arm.expanded`); stations and platform stay;
  - ``thermal-gradient``: the new thermal state (:func:`gradient_drift_motion`): each link follows
    with its own time constant ``τ · LINK_TAU_FACTORS[j]`` (heavy lower links lag, the wrist follows
    quickly) and grows along itself; the hall's vertical gradient rises by
    :data:`STRATIFICATION_K_PER_M_PER_K` per kelvin of the change (growth and bow by the links'
    heights, :func:`~aimmcal.simulation.thermal_state.gradient_state`); the platform under the base
    and every station's stand grow by ``α h ΔT`` with their time constants; the trackers' distance
    scale drifts with the air (:data:`~aimmcal.simulation.thermal_state.PPM_PER_K_AIR`, time
    constant :data:`AIR_TAU_MIN`; the monitor's re-measured reference reads the trackers, its
    monuments hold the scale: :func:`aimmcal.workflow.monitor.remeasured_network`). The tool point does
    not grow (its own temperature). Default :data:`DRIFT_K`.

Before each check (``MonitorOptions.remeasure_every``) the monitor re-measures the network through the
devices and reads the check against it; the twin's tracker call takes no time on its clock.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from aimmcal.errors import AimmcalError
from aimmcal.kinematics.fk import forward_kinematics, tcp_position
from aimmcal.metrology.station_model import EXPANSION_PER_K
from aimmcal.result import Result
from aimmcal.simulation.arm import (
    AsBuiltArm,
    apply_motion,
    expanded,
    gravity_moments,
    joint_axes_and_points,
    structure_motion,
    temperature_rise,
)
from aimmcal.simulation.joint_errors import backlash_visibility, lost_motion
from aimmcal.simulation.link_bending import segment_motion
from aimmcal.simulation.thermal_state import (
    PPM_PER_K_AIR,
    gradient_state,
    lagged_step,
    link_growth,
    tracker_air_scale_ppm,
    vertical_growth_mm,
)
from aimmcal.simulation.twin import DigitalTwin
from aimmcal.simulation.workshop import Simulation
from aimmcal.transforms import Array
from aimmcal.workflow import online
from aimmcal.workflow.monitor import (
    Monitor,
    MonitorOptions,
    MonitorResult,
    calibration_arm_sigma,
    calibration_inadequacy_mm2,
    check_measurements,
    check_plan,
    measure_check,
    monitor_document,
    monitored_state,
    monument_scale,
    recursive_vs_batch,
    remeasured_network,
)
from aimmcal.workflow.workshop import Workshop

DRIFTS = ("none", "thermal", "thermal-gradient")
#: Hall temperature change of ``--drift thermal`` (K): the ambient change measured around a large
#: machine tool in a hall without climate control, 8.7 °C (Sáinz de la Maza García, Sastoque Pinilla
#: & López de Lacalle, J. Manuf. Mater. Process. 9(8):267, 2025; docs/error-budget.md).
DRIFT_K = 8.7
#: RMS of the steady hall's fluctuation of the structure temperature (K): an engineering figure.
FLUCTUATION_RMS_K = 0.1
#: ``thermal-gradient``: each link's time constant over the structure's (links 1 … 6; the heavy
#: castings near the floor lag, the wrist follows quickly): engineering figures.
LINK_TAU_FACTORS = (2.0, 1.6, 1.3, 0.8, 0.6, 0.5)
#: ``thermal-gradient``: rise of the hall's vertical gradient per kelvin of its change (K/m per K;
#: warm air gathers under the roof): an engineering figure.
STRATIFICATION_K_PER_M_PER_K = 0.1
#: ``thermal-gradient``: time constants of the platform and of the stations' stands over the
#: structure's, and of the air along the trackers' beams (min): engineering figures.
PLATFORM_TAU_FACTOR = 2.0
STAND_TAU_FACTOR = 1.0
AIR_TAU_MIN = 10.0


@dataclass(frozen=True)
class HallProfile:
    """The hall after the calibration: the structure temperature it adds (K, :meth:`__call__`) and
    the drift's step for the ``thermal-gradient`` terms (:meth:`step`), as functions of the clock."""

    start_min: float  # the twin's clock at the end of the calibration
    tau_min: float  # the structure's time constant
    onset_h: float | None  # hours after the calibration; None: no drift
    drift_K: float
    amplitudes_K: tuple[float, ...]
    periods_min: tuple[float, ...]
    phases: tuple[float, ...]
    kind: str = "thermal"

    @property
    def onset_min(self) -> float | None:
        """The onset on the twin's clock (min), None without a drift."""
        return None if self.onset_h is None else self.start_min + 60.0 * self.onset_h

    def fluctuation(self, minutes: float) -> float:
        """The steady hall's fluctuation of the structure temperature (K), 0 at the calibration's end."""
        t = float(minutes) - self.start_min
        if t <= 0.0:
            return 0.0
        return float(
            sum(
                a * (np.sin(2 * np.pi * t / p + f) - np.sin(f))
                for a, p, f in zip(self.amplitudes_K, self.periods_min, self.phases, strict=True)
            )
        )

    def step(self, minutes: float, tau_factor=1.0) -> Array:
        """The drift's step as felt by a body of time constant ``τ · tau_factor`` (K; 0 without drift)."""
        return lagged_step(self.drift_K, self.onset_min, self.tau_min * np.asarray(tau_factor, float), minutes)

    def __call__(self, minutes: float) -> float:
        """The uniform structure temperature the hall adds (K): the fluctuation, and the drift's step
        for ``thermal``."""
        out = self.fluctuation(minutes)
        if self.kind == "thermal":
            out += float(self.step(minutes))
        return out

    def without_drift(self) -> HallProfile:
        return replace(self, onset_h=None)

    def frozen(self, minutes: float) -> float:
        """The clock of the calibration's linear hall drift: it stops at the calibration's end."""
        return min(float(minutes), self.start_min)


def hall_profile(
    kind: str,
    hours: float,
    start_min: float,
    tau_min: float,
    rng: np.random.Generator,
    *,
    onset_h: float | None = None,
    drift_K: float = DRIFT_K,
) -> HallProfile:
    """The hall's profile for a shift of ``hours`` (see module docs); ``rng`` draws phases and onset."""
    if kind not in DRIFTS:
        raise AimmcalError(f"--drift: unknown kind {kind!r} (expected one of {', '.join(DRIFTS)})")
    periods = tuple(float(p) for p in rng.uniform(60.0, 240.0, 3))
    phases = tuple(float(p) for p in rng.uniform(0.0, 2 * np.pi, 3))
    amps = (FLUCTUATION_RMS_K * np.sqrt(2.0 / 3.0),) * 3  # RMS of the sum: FLUCTUATION_RMS_K
    drawn = float(rng.uniform(hours / 8.0, 0.75 * hours))
    if kind == "none":
        return HallProfile(start_min, tau_min, None, 0.0, amps, periods, phases, kind)
    if onset_h is not None and not 0.0 <= onset_h < hours:
        raise AimmcalError(f"--onset-h: must be in [0, {hours}) hours of the shift, got {onset_h}")
    onset = drawn if onset_h is None else float(onset_h)
    return HallProfile(start_min, tau_min, onset, float(drift_K), amps, periods, phases, kind)


def gradient_drift_motion(model, q_true: Array, alpha_per_K: float, hall: HallProfile, minutes: float) -> tuple[Array, Array]:
    """TCP displacement and rotation ``(N, 3)`` of the ``thermal-gradient`` drift's arm terms at true
    joints ``q_true``: each link's lagged growth ``α ΔT_j L_j`` and the gradient's rise
    ``ΔG = STRATIFICATION · ΔT`` (growth and bow, :func:`~aimmcal.simulation.thermal_state.gradient_state`)."""
    N, n = q_true.shape
    if hall.kind != "thermal-gradient" or hall.onset_h is None:
        return np.zeros((N, 3)), np.zeros((N, 3))
    _, _, ends = joint_axes_and_points(model, q_true)
    p_tcp = forward_kinematics(model, q_true)[:, :3, 3]
    L = np.linalg.norm(np.diff(ends, axis=1), axis=-1)
    growth = link_growth(L, hall.step(minutes, LINK_TAU_FACTORS[:n]), alpha_per_K)
    dG = STRATIFICATION_K_PER_M_PER_K * float(hall.step(minutes))
    g, kappa = gradient_state(ends, dG, alpha_per_K)
    return segment_motion(ends, p_tcp, growth + g, kappa)


@dataclass(frozen=True, eq=False)
class ShiftArm(AsBuiltArm):
    """The twin's arm in the hall of the shift (``hall`` None: the twin's arm as it is)."""

    hall: HallProfile | None = None

    def temperature(self, minutes: float) -> float:
        dT = float(temperature_rise(self.errors, minutes))
        if self.hall is not None and self.errors.thermal:
            dT += self.hall(minutes)
        return dT

    def platform_rise_mm(self, minutes: float) -> float:
        """The platform's growth under the base (mm): the calibration's linear hall drift (stopped at its
        end) and, for ``thermal-gradient``, the drift's lagged step."""
        e = self.errors
        if self.hall is None:
            return float(vertical_growth_mm(e.platform_height_mm, e.expansion_per_K, e.hall_drift_K_per_h, minutes))
        rise = float(vertical_growth_mm(e.platform_height_mm, e.expansion_per_K, e.hall_drift_K_per_h, self.hall.frozen(minutes)))
        if self.hall.kind == "thermal-gradient":
            rise += e.expansion_per_K * e.platform_height_mm * float(self.hall.step(minutes, PLATFORM_TAU_FACTOR))
        return rise

    def T_world_tcp(self, q, minutes: float, rng: np.random.Generator | None) -> Array:
        return self._pose(self.true_joints(q, rng), minutes)

    def approached_tcp(self, q: Array, minutes: float) -> Array:
        """The mean visit ``(N, 4, 4)`` of ``q`` reached from below in every joint (the pre-pose approach
        of the calibration and of the checks): :meth:`true_joints` without a random draw, plus the
        gears' lost motion on that side."""
        q = np.asarray(q, dtype=float)
        e, n = self.errors, self.geometry.n_joints
        qt = self.true_joints(q, None)
        if any(x != 0 for x in e.lost_motion_urad):
            vis = backlash_visibility(gravity_moments(self.geometry, q, e), e.lost_motion_preload_Nm[:n])
            qt = qt + lost_motion(np.ones_like(q), np.asarray(e.lost_motion_urad[:n]) * 1e-6, vis)
        return self._pose(qt, minutes)

    def _pose(self, qt: Array, minutes: float) -> Array:
        """The TCP pose(s) at true joints ``qt`` in the shift's hall at ``minutes``."""
        g = expanded(self.geometry, self.errors, self.temperature(minutes))
        T = forward_kinematics(g, qt)
        q2 = qt.reshape(-1, g.n_joints)
        dp, dth = structure_motion(g, q2, replace(self.errors, hall_drift_K_per_h=0.0), minutes)  # as AsBuiltArm's
        dp[:, 2] += self.platform_rise_mm(minutes)
        if self.hall is not None:
            d2, t2 = gradient_drift_motion(g, q2, self.errors.expansion_per_K, self.hall, minutes)
            dp, dth = dp + d2, dth + t2
        if not (np.any(dp) or np.any(dth)):
            return T
        return apply_motion(T.reshape(-1, 4, 4), dp, dth).reshape(T.shape)

    def with_base(self, T_world_base: Array) -> ShiftArm:
        return ShiftArm(
            self.geometry.with_base(T_world_base), self.errors, self.hall, history=self.history, gear_phases=self.gear_phases
        )


class ShiftTwin(DigitalTwin):
    """The digital twin whose arm, stands and trackers also follow the hall (``hall``, set when the
    shift begins; None: the twin as it is)."""

    def __init__(self, workshop: Workshop, simulation: Simulation, seed: int) -> None:
        super().__init__(workshop, simulation, seed)
        self.hall: HallProfile | None = None

    def arm(self, workstation: str | None = None) -> ShiftArm:
        a = super().arm(workstation)
        return ShiftArm(a.geometry, a.errors, self.hall, history=a.history, gear_phases=a.gear_phases)

    def true_geometry(self, workstation: str | None = None):
        a = self.arm(workstation)
        return expanded(a.geometry, a.errors, a.temperature(self.minutes))

    def T_world_station(self, station: str) -> Array:
        """The station's true pose: its stand's growth stops with the calibration's linear drift; for
        ``thermal-gradient`` the stand grows with the drift's lagged step."""
        if self.hall is None:
            return super().T_world_station(station)
        st = self.budget.stations
        T = self.world.T_world_station[station].copy()
        a = EXPANSION_PER_K["steel"]
        T[2, 3] += float(vertical_growth_mm(st.stand_height_mm, a, st.stand_drift_K_per_h, self.hall.frozen(self.minutes)))
        if self.hall.kind == "thermal-gradient":
            T[2, 3] += a * st.stand_height_mm * float(self.hall.step(self.minutes, STAND_TAU_FACTOR))
        return T

    def tracker_scale_ppm(self, n_trackers: int) -> Array:
        """The trackers' scale errors: the air's drift of the calibration stops at its end; for
        ``thermal-gradient`` the air follows the drift (time constant :data:`AIR_TAU_MIN`)."""
        if self.hall is None:
            return super().tracker_scale_ppm(n_trackers)
        drawn = self.world.tracker_errors.draw_scale_ppm(n_trackers, self.rng)
        air = float(tracker_air_scale_ppm(self.budget.trackers.air_drift_K_per_h, self.hall.frozen(self.minutes)))
        if self.hall.kind == "thermal-gradient" and self.hall.onset_min is not None:
            air += PPM_PER_K_AIR * float(lagged_step(self.hall.drift_K, self.hall.onset_min, AIR_TAU_MIN, self.minutes))
        return drawn + air


@dataclass(frozen=True, eq=False)
class ShiftRun(Result):
    """A simulated shift: the calibration, the hall, the monitoring, the batch check, the scores
    (``success``, ``status``, ``message``: the monitoring's, :class:`~aimmcal.workflow.monitor.MonitorResult`)."""

    run: online.OnlineRun
    kind: str
    hall: HallProfile
    minutes: Array  # the twin's clock at each check (min)
    monitor: MonitorResult
    options: MonitorOptions
    recursive_vs_batch_max_mm: float
    with_update_mm: Array  # (K,) mean task-pose error of the model in use at each check
    without_update_mm: Array  # (K,)
    magnitude_mm: float
    seconds: dict
    check_rows: tuple = ()  # (time_h, stations, q, p, covariance (n, 3, 3)) per check: a check file's content
    change_with_mm: Array | None = None  # (K,) error of the change since the calibration (see score_shift)
    change_without_mm: Array | None = None  # (K,) the true TCP change itself
    effect: DriftEffect | None = None
    reference_scale_ppm: tuple = ()  # (time_h, ppm) of each re-measured reference: the scale removed

    @property
    def success(self) -> bool:
        return self.monitor.success

    @property
    def status(self) -> str:
        return self.monitor.status

    @property
    def message(self) -> str:
        return self.monitor.message


@dataclass(frozen=True, eq=False)
class DriftEffect(Result):
    """The drift's effect at the task poses over the shift (the scorer's, :func:`drift_effect`).

    ``hours`` the grid (h after the calibration), ``effect_mm`` the mean over the task configurations of
    ``‖p_drift(q, t) − p_calm(q, t)‖`` (the same hall without the drift), ``calibration_mm`` the
    calibration's own error (mean task-pose error of its model at its end), ``effect_2x_h`` the first
    grid hour where the effect exceeds twice that (None: never). ``success`` always (a figure, not a
    check); ``status`` ``"event"`` when the effect reaches twice the calibration's error, else ``"no_event"``."""

    hours: Array
    effect_mm: Array
    calibration_mm: float
    effect_2x_h: float | None

    success = True

    @property
    def status(self) -> str:
        return "no_event" if self.effect_2x_h is None else "event"

    @property
    def message(self) -> str:
        if self.effect_2x_h is None:
            return f"the drift stays below 2 x the calibration's {self.calibration_mm:.4f} mm at the task poses"
        return f"the drift exceeds 2 x the calibration's {self.calibration_mm:.4f} mm at the task poses at {self.effect_2x_h:.2f} h"


def _task_positions(arm: ShiftArm, q: Array, minutes: float, approach_deg: float) -> Array:
    """The true TCP's mean visit at the task configurations, reached as the run reaches its poses."""
    if approach_deg > 0:
        return arm.approached_tcp(q, minutes)[:, :3, 3]
    return arm.T_world_tcp(q, minutes, None)[:, :3, 3]


def calm_arm(arm: ShiftArm, hall: HallProfile) -> ShiftArm:
    """The same arm (its gears and history) in the same hall without the drift."""
    return ShiftArm(arm.geometry, arm.errors, hall.without_drift(), history=arm.history, gear_phases=arm.gear_phases)


def score_shift(twin: ShiftTwin, run: online.OnlineRun, monitor: MonitorResult, minutes: Array) -> dict[str, Array]:
    """Task-pose errors (mm) at each check of the model in use before it, with and without the updates.

    ``with``/``without``: mean over the task configurations of ``‖p_true(q, t) − f(x, q)‖``, the true
    arm's mean visit (no repeatability draw: the error of the model, not of one visit);
    ``change_with``/``change_without``: the same for what changed since the end of the calibration,
    ``‖(p_true(q, t) − p_true(q, t₀)) − (f(x_t, q) − f(x₀, q))‖`` — how well the updates follow the
    drift, without the calibration's own error (``change_without`` is the true TCP drift itself).
    The scorer's: reads the truth."""
    q = run.task_q
    arm = twin.arm(run.workshop.workstations[0].name)
    p0 = tcp_position(run.result.model, q)
    t0 = float(minutes[0]) - 60.0 * float(monitor.time_h[0])
    true0 = _task_positions(arm, q, t0, run.options.approach_deg)
    out: dict[str, list] = {"with": [], "without": [], "change_with": [], "change_without": []}
    for k, t in enumerate(minutes):  # one step per check, batched over the task configurations
        p_true = _task_positions(arm, q, float(t), run.options.approach_deg)
        pk = tcp_position(monitor.models[k], q)
        out["with"].append(np.linalg.norm(p_true - pk, axis=1).mean())
        out["without"].append(np.linalg.norm(p_true - p0, axis=1).mean())
        out["change_with"].append(np.linalg.norm((p_true - true0) - (pk - p0), axis=1).mean())
        out["change_without"].append(np.linalg.norm(p_true - true0, axis=1).mean())
    return {k: np.array(v) for k, v in out.items()}


def drift_magnitude_mm(twin: ShiftTwin, run: online.OnlineRun, hall: HallProfile, minutes: float) -> float:
    """Largest TCP displacement over the task configurations that the added drift causes at ``minutes``."""
    if hall.onset_h is None:
        return 0.0
    arm = twin.arm(run.workshop.workstations[0].name)
    d = _task_positions(arm, run.task_q, minutes, run.options.approach_deg) - _task_positions(
        calm_arm(arm, hall), run.task_q, minutes, run.options.approach_deg
    )
    return float(np.linalg.norm(d, axis=1).max())


def drift_effect(
    twin: ShiftTwin, run: online.OnlineRun, hall: HallProfile, hours: float, *, step_h: float = 1.0 / 12.0
) -> DriftEffect:
    """The drift's effect at the task poses on a grid of ``step_h`` over the shift (see :class:`DriftEffect`)."""
    q = run.task_q
    arm = twin.arm(run.workshop.workstations[0].name)
    calm = calm_arm(arm, hall)
    cal = float(
        np.linalg.norm(
            _task_positions(calm, q, hall.start_min, run.options.approach_deg) - tcp_position(run.result.model, q), axis=1
        ).mean()
    )
    grid = np.arange(0.0, hours + 1e-9, step_h)
    if hall.onset_h is None:
        return DriftEffect(grid, np.zeros(grid.size), cal, None)
    eff = np.array(
        [
            np.linalg.norm(
                _task_positions(arm, q, m, run.options.approach_deg) - _task_positions(calm, q, m, run.options.approach_deg), axis=1
            ).mean()
            for m in hall.start_min + 60.0 * grid  # one step per grid time, batched over the task poses
        ]
    )
    over = np.flatnonzero(eff > 2.0 * cal)
    return DriftEffect(grid, eff, cal, float(grid[over[0]]) if over.size else None)


def calibrate_shift(
    ws: Workshop,
    sim: Simulation,
    seed: int,
    *,
    procedure: online.ProcedureOptions | None = None,
    progress: Callable[[str, float], None] | None = None,
) -> tuple[ShiftTwin, online.OnlineRun]:
    """The shift's calibration: the on-line procedure at the first workstation of a :class:`ShiftTwin`
    (the twin's hall not set yet). The twin is left at the calibration's end; copy it
    (``copy.deepcopy``) to run several shifts from one calibration."""
    ws1 = replace(ws, workstations=ws.workstations[:1])
    twin = ShiftTwin(ws1, sim, seed)
    run = online.run_procedure(ws1, twin.devices(), np.random.default_rng([seed, 0]), options=procedure, progress=progress)
    return twin, run


def fork_twin(twin: ShiftTwin) -> ShiftTwin:
    """A copy of a calibrated twin that runs on alone: its clock, random streams, device log and the
    arm's gear memory copied, the drawn world shared (immutable). Several shifts from one calibration
    (the measurement script ``bench/monitor_table.py``) start from forks."""
    new = copy.copy(twin)
    new.rng = copy.deepcopy(twin.rng)
    new._ir_rng = copy.deepcopy(twin._ir_rng)
    new.log = {"tracker": twin.log["tracker"], "ir": dict(twin.log["ir"]), "station": list(twin.log["station"])}
    new.T_world_platform = dict(twin.T_world_platform)
    arm = twin.world.arm
    new.world = replace(twin.world, arm=replace(arm, history=copy.deepcopy(arm.history)))
    new._arms = {}
    return new


def _check_row(t_h: float, ms: list, n_joints: int) -> tuple:
    ok = [m for m in ms if m.p_world is not None]
    return (
        t_h,
        tuple(m.station for m in ok),
        np.array([m.q for m in ok]).reshape(-1, n_joints),
        np.array([m.p_world for m in ok]).reshape(-1, 3),
        np.array([m.covariance for m in ok]).reshape(-1, 3, 3),
    )


def run_shift(
    twin: ShiftTwin,
    run: online.OnlineRun,
    seed: int,
    *,
    hours: float,
    checks_per_hour: int,
    drift: str = "none",
    onset_h: float | None = None,
    drift_K: float = DRIFT_K,
    options: MonitorOptions | None = None,
    progress: Callable[[str, float], None] | None = None,
    calibration_s: float = 0.0,
) -> ShiftRun:
    """Monitor a shift of ``hours`` on ``twin`` after its calibration ``run`` (see module docs); the
    twin's clock and hall advance (a calibrated twin serves one shift)."""
    n_checks = _n_checks(hours, checks_per_hour)
    opt = options or MonitorOptions()
    t0 = time.perf_counter()
    start = twin.minutes
    tau = twin.budget.arm.warmup_minutes
    hall = hall_profile(drift, hours, start, tau, np.random.default_rng([seed, 11]), onset_h=onset_h, drift_K=drift_K)
    twin.hall = hall
    # ---- the procedure's side: devices only
    devices = twin.devices()
    plan = check_plan(run)
    sigma_q = calibration_arm_sigma(run)
    inad = calibration_inadequacy_mm2(run) if opt.inadequacy else 0.0
    mon = Monitor(monitored_state(run.result), opt)
    minutes, rows, scales = [], [], []
    net = run.network
    cal_scale = monument_scale(run.network, run.workshop.monuments) if opt.remeasure_every else 1.0
    for k in range(n_checks):
        t_h = (k + 1) / checks_per_hour
        twin.minutes = start + 60.0 * t_h  # production between the checks (the truth's clock)
        minutes.append(twin.minutes)
        if opt.remeasure_every and k % opt.remeasure_every == 0:
            net, scale = remeasured_network(run.workshop, devices, cal_scale)
            scales.append((t_h, 1e6 * (scale - 1.0)))
        idx = plan.check(k, opt.per_check)
        ms = measure_check(devices, run, plan, idx, net)
        data = check_measurements(
            ms, mon.state.model, sigma_q, run.variance.components, inadequacy_mm2=inad, remeasured=opt.remeasure_every > 0
        )
        mon.step(t_h, data)
        rows.append(_check_row(t_h, ms, len(plan.q[0])))
        if progress:
            progress(f"checks: {k + 1}/{n_checks}", (k + 1) / n_checks)
    result = mon.result()
    t_mon = time.perf_counter() - t0
    # ---- recursive (no process noise) against the batch refit of all the data
    checks = [d for d in result.data if d is not None]
    rvb = recursive_vs_batch(run, checks, np.concatenate([run.task_q, plan.q]))
    # ---- the scorer's side: the truth
    minutes_a = np.array(minutes)
    sc = score_shift(twin, run, result, minutes_a)
    mag = drift_magnitude_mm(twin, run, hall, float(minutes_a[-1]))
    effect = drift_effect(twin, run, hall, hours)
    seconds = {"calibration": calibration_s, "monitoring": t_mon, "total": calibration_s + time.perf_counter() - t0}
    return ShiftRun(
        run,
        drift,
        hall,
        minutes_a,
        result,
        opt,
        rvb,
        sc["with"],
        sc["without"],
        mag,
        seconds,
        tuple(rows),
        sc["change_with"],
        sc["change_without"],
        effect,
        tuple(scales),
    )


def _n_checks(hours: float, checks_per_hour: int) -> int:
    if not hours > 0 or checks_per_hour < 1:
        raise AimmcalError(f"monitor: need hours > 0 and checks_per_hour >= 1, got {hours} and {checks_per_hour}")
    n_checks = int(round(hours * checks_per_hour))
    if n_checks < 1:
        raise AimmcalError(f"monitor: {hours} h at {checks_per_hour} checks per hour is no check")
    return n_checks


def simulate_shift(
    ws: Workshop,
    sim: Simulation,
    seed: int,
    *,
    hours: float,
    checks_per_hour: int,
    drift: str = "none",
    onset_h: float | None = None,
    drift_K: float = DRIFT_K,
    options: MonitorOptions | None = None,
    procedure: online.ProcedureOptions | None = None,
    progress: Callable[[str, float], None] | None = None,
) -> ShiftRun:
    """Calibrate at the first workstation (:func:`calibrate_shift`), then monitor a shift of ``hours``
    (:func:`run_shift`; see module docs)."""
    _n_checks(hours, checks_per_hour)
    if drift not in DRIFTS:
        raise AimmcalError(f"--drift: unknown kind {drift!r} (expected one of {', '.join(DRIFTS)})")
    t0 = time.perf_counter()
    twin, run = calibrate_shift(ws, sim, seed, procedure=procedure, progress=progress)
    return run_shift(
        twin,
        run,
        seed,
        hours=hours,
        checks_per_hour=checks_per_hour,
        drift=drift,
        onset_h=onset_h,
        drift_K=drift_K,
        options=options,
        progress=progress,
        calibration_s=time.perf_counter() - t0,
    )


def shift_document(s: ShiftRun, *, seed: int) -> dict:
    """:func:`monitor_document` of a simulated shift (drift, tracking, the batch check, timings)."""
    e = s.effect
    drift = {
        "kind": s.kind,
        "onset_h": s.hall.onset_h,
        "magnitude_mm": s.magnitude_mm,
        "hall_K": s.hall.drift_K,
        "effect_2x_h": None if e is None else e.effect_2x_h,
        "calibration_error_mm": None if e is None else e.calibration_mm,
        "effect_end_mm": None if e is None else float(e.effect_mm[-1]),
    }
    tracking = {
        "with_update_mean_mm": float(s.with_update_mm.mean()),
        "without_update_mean_mm": float(s.without_update_mm.mean()),
        "with_update_mm": s.with_update_mm.tolist(),
        "without_update_mm": s.without_update_mm.tolist(),
        "change_with_update_mean_mm": float(s.change_with_mm.mean()),
        "change_without_update_mean_mm": float(s.change_without_mm.mean()),
    }
    extra = {
        "reference": {
            "remeasure_every_checks": s.options.remeasure_every,
            "remeasured": len(s.reference_scale_ppm),
            "scale_removed_ppm": [p for _, p in s.reference_scale_ppm],
        },
        "seed": seed,
        "workshop": s.run.workshop.name,
        "seconds": s.seconds,
        "calibration": {
            "measurements": len(s.run.data),
            "clock_min": float(s.minutes[0] - 60.0 * s.monitor.time_h[0]),
            "arm_repeatability_urad": calibration_arm_sigma(s.run) * 1e6,
            "predicted_after_mean_mm": float(np.mean(s.run.predicted_after_mm)),
        },
    }
    return monitor_document(
        s.monitor, drift=drift, tracking=tracking, recursive_vs_batch_max_mm=s.recursive_vs_batch_max_mm, extra=extra
    )
