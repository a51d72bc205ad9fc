"""A simulated shift after the on-line calibration: the twin's clock goes on, the hall's temperature moves.

:func:`simulate_shift` calibrates at the workshop's first workstation (the full on-line procedure,
:func:`aimmcal.workflow.online.run_procedure`; the platform then stays there), lets the twin's
clock run on through ``hours`` of production and, ``checks_per_hour`` times an hour, lets the
monitor (:mod:`aimmcal.workflow.monitor`, devices only) measure a check, test it and update the
model. Afterwards :func:`score_shift` — like :mod:`aimmcal.simulation.scoring`, a reader of
the truth — compares the true TCP at the workstation's task configurations with the model in use
at each check, with and without the updates.

Temperature of the arm's structure (uniform over the arm, K above the start of the calibration):

``ΔT(t) = warm-up(t) + fluctuation(t) + drift(t)``

* **warm-up** — the twin's own (:func:`aimmcal.simulation.arm.temperature_rise`,
  ``2 K · (1 − e^{−t/45 min})``): it goes on rising after the calibration (which lasts about two
  hours of twin time at three visits per configuration). That *is* a drift, in every shift,
  ``--drift none`` included: ~0.1 K left after the calibration, a few µm at the TCP.
* **fluctuation** — the hall held steady: three slow sinusoids (periods 1–4 h, random phases from
  the seed), RMS :data:`FLUCTUATION_RMS_K` together; from the end of the calibration on.
* **drift** (``thermal`` only) — the hall's temperature changes by ``drift_K`` at ``onset_h``
  (hours after the calibration; drawn uniformly in ``[H/8, 3H/4]`` from the seed unless given)
  and the structure follows with the warm-up's time constant:
  ``drift_K · (1 − e^{−(t − t_on)/τ})``. Default :data:`DRIFT_K`.

Only the arm grows with the hall (every link length and the tool point by ``1 + α ΔT``,
:func:`aimmcal.simulation.arm.expanded`); the base stations, their poses and the platform are
left as calibrated (a limitation: a real hall's floor and fixtures move too).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from aimmcal.errors import AimmcalError
from aimmcal.kinematics.fk import forward_kinematics, tcp_position
from aimmcal.simulation.arm import AsBuiltArm, apply_motion, expanded, structure_motion, temperature_rise
from aimmcal.simulation.twin import DigitalTwin
from aimmcal.simulation.workshop import Simulation
from aimmcal.transforms import Array
from aimmcal.workflow import online
from aimmcal.workflow.monitor import (
    Monitor,
    MonitorOptions,
    MonitorResult,
    calibration_arm_sigma,
    check_measurements,
    check_plan,
    measure_check,
    monitor_document,
    monitored_state,
    recursive_vs_batch,
)
from aimmcal.workflow.workshop import Workshop

DRIFTS = ("none", "thermal")
#: Hall temperature change of ``--drift thermal`` (K): the ambient change measured around a large
#: machine tool in a hall without climate control, 8.7 °C (Sáinz de la Maza García, Sastoque Pinilla
#: & López de Lacalle, J. Manuf. Mater. Process. 9(8):267, 2025; docs/error-budget.md).
DRIFT_K = 8.7
#: RMS of the steady hall's fluctuation of the structure temperature (K): an engineering figure.
FLUCTUATION_RMS_K = 0.1


@dataclass(frozen=True)
class HallProfile:
    """The structure temperature the hall adds after the calibration (K), as a function of the clock."""

    start_min: float  # the twin's clock at the end of the calibration
    tau_min: float  # the structure's time constant
    onset_h: float | None  # hours after the calibration; None: no drift
    drift_K: float
    amplitudes_K: tuple[float, ...]
    periods_min: tuple[float, ...]
    phases: tuple[float, ...]

    def __call__(self, minutes: float) -> float:
        t = float(minutes) - self.start_min
        if t <= 0.0:
            return 0.0
        out = sum(
            a * (np.sin(2 * np.pi * t / p + f) - np.sin(f))
            for a, p, f in zip(self.amplitudes_K, self.periods_min, self.phases, strict=True)
        )
        if self.onset_h is not None and t > 60.0 * self.onset_h:
            out += self.drift_K * (1.0 - np.exp(-(t - 60.0 * self.onset_h) / self.tau_min))
        return float(out)

    def without_drift(self) -> HallProfile:
        return replace(self, onset_h=None)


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
        raise AimmcalError(f"--drift: unknown kind {kind!r} (expected none or thermal)")
    periods = tuple(float(p) for p in rng.uniform(60.0, 240.0, 3))
    phases = tuple(float(p) for p in rng.uniform(0.0, 2 * np.pi, 3))
    amps = (FLUCTUATION_RMS_K * np.sqrt(2.0 / 3.0),) * 3  # RMS of the sum: FLUCTUATION_RMS_K
    drawn = float(rng.uniform(hours / 8.0, 0.75 * hours))
    if kind == "none":
        return HallProfile(start_min, tau_min, None, 0.0, amps, periods, phases)
    if onset_h is not None and not 0.0 <= onset_h < hours:
        raise AimmcalError(f"--onset-h: must be in [0, {hours}) hours of the shift, got {onset_h}")
    return HallProfile(start_min, tau_min, drawn if onset_h is None else float(onset_h), float(drift_K), amps, periods, phases)


@dataclass(frozen=True, eq=False)
class ShiftArm(AsBuiltArm):
    """The twin's arm with the hall's temperature on top of its own warm-up."""

    hall: HallProfile | None = None

    def temperature(self, minutes: float) -> float:
        dT = float(temperature_rise(self.errors, minutes))
        if self.hall is not None and self.errors.thermal:
            dT += self.hall(minutes)
        return dT

    def T_world_tcp(self, q, minutes: float, rng: np.random.Generator | None) -> Array:
        g = expanded(self.geometry, self.errors, self.temperature(minutes))
        qt = self.true_joints(q, rng)
        T = forward_kinematics(g, qt)
        dp, dth = structure_motion(g, qt.reshape(-1, g.n_joints), self.errors, minutes)  # as AsBuiltArm.T_world_tcp
        if not (np.any(dp) or np.any(dth)):
            return T
        return apply_motion(T.reshape(-1, 4, 4), dp, dth).reshape(T.shape)

    def with_base(self, T_world_base: Array) -> ShiftArm:
        return ShiftArm(
            self.geometry.with_base(T_world_base), self.errors, self.hall, history=self.history, gear_phases=self.gear_phases
        )


class ShiftTwin(DigitalTwin):
    """The digital twin whose arm also follows the hall (``hall``, set when the shift begins)."""

    def __init__(self, workshop: Workshop, simulation: Simulation, seed: int) -> None:
        super().__init__(workshop, simulation, seed)
        self.hall: HallProfile | None = None

    def arm(self, workstation: str | None = None) -> ShiftArm:
        a = super().arm(workstation)
        return ShiftArm(a.geometry, a.errors, self.hall, history=a.history, gear_phases=a.gear_phases)

    def true_geometry(self, workstation: str | None = None):
        a = self.arm(workstation)
        return expanded(a.geometry, a.errors, a.temperature(self.minutes))


@dataclass(frozen=True, eq=False)
class ShiftRun:
    """A simulated shift: the calibration, the hall, the monitoring, the batch check, the scores."""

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
    true0 = arm.T_world_tcp(q, t0, None)[:, :3, 3]
    out: dict[str, list] = {"with": [], "without": [], "change_with": [], "change_without": []}
    for k, t in enumerate(minutes):  # one step per check, batched over the task configurations
        p_true = arm.T_world_tcp(q, float(t), None)[:, :3, 3]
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
    calm = ShiftArm(arm.geometry, arm.errors, hall.without_drift())
    d = arm.T_world_tcp(run.task_q, minutes, None)[:, :3, 3] - calm.T_world_tcp(run.task_q, minutes, None)[:, :3, 3]
    return float(np.linalg.norm(d, axis=1).max())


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
    """Calibrate at the first workstation, then monitor a shift of ``hours`` (see module docs)."""
    if not hours > 0 or checks_per_hour < 1:
        raise AimmcalError(f"monitor: need hours > 0 and checks_per_hour >= 1, got {hours} and {checks_per_hour}")
    n_checks = int(round(hours * checks_per_hour))
    if n_checks < 1:
        raise AimmcalError(f"monitor: {hours} h at {checks_per_hour} checks per hour is no check")
    opt = options or MonitorOptions()
    t0 = time.perf_counter()
    ws1 = replace(ws, workstations=ws.workstations[:1])
    twin = ShiftTwin(ws1, sim, seed)
    run = online.run_procedure(ws1, twin.devices(), np.random.default_rng([seed, 0]), options=procedure, progress=progress)
    t_cal = time.perf_counter() - t0
    start = twin.minutes
    hall = hall_profile(
        drift, hours, start, sim.budget.arm.warmup_minutes, np.random.default_rng([seed, 11]), onset_h=onset_h, drift_K=drift_K
    )
    twin.hall = hall
    # ---- the procedure's side: devices only
    devices = twin.devices()
    plan = check_plan(run)
    sigma_q = calibration_arm_sigma(run)
    mon = Monitor(monitored_state(run.result), opt)
    minutes, rows = [], []
    for k in range(n_checks):
        t_h = (k + 1) / checks_per_hour
        twin.minutes = start + 60.0 * t_h  # production between the checks (the truth's clock)
        minutes.append(twin.minutes)
        ms = measure_check(devices, run, plan, plan.check(k, opt.per_check))
        mon.step(t_h, check_measurements(ms, mon.state.model, sigma_q, run.variance.components))
        ok = [m for m in ms if m.p_world is not None]
        rows.append(
            (
                t_h,
                tuple(m.station for m in ok),
                np.array([m.q for m in ok]).reshape(-1, len(plan.q[0])),
                np.array([m.p_world for m in ok]).reshape(-1, 3),
                np.array([m.covariance for m in ok]).reshape(-1, 3, 3),
            )
        )
        if progress:
            progress(f"checks: {k + 1}/{n_checks}", (k + 1) / n_checks)
    result = mon.result()
    t_mon = time.perf_counter() - t0 - t_cal
    # ---- recursive (no process noise) against the batch refit of all the data
    checks = [d for d in result.data if d is not None]
    rvb = recursive_vs_batch(run, checks, np.concatenate([run.task_q, plan.q]))
    # ---- the scorer's side: the truth
    minutes_a = np.array(minutes)
    sc = score_shift(twin, run, result, minutes_a)
    mag = drift_magnitude_mm(twin, run, hall, float(minutes_a[-1]))
    seconds = {"calibration": t_cal, "monitoring": t_mon, "total": time.perf_counter() - t0}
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
    )


def shift_document(s: ShiftRun, *, seed: int) -> dict:
    """:func:`monitor_document` of a simulated shift (drift, tracking, the batch check, timings)."""
    drift = {"kind": s.kind, "onset_h": s.hall.onset_h, "magnitude_mm": s.magnitude_mm, "hall_K": s.hall.drift_K}
    tracking = {
        "with_update_mean_mm": float(s.with_update_mm.mean()),
        "without_update_mean_mm": float(s.without_update_mm.mean()),
        "with_update_mm": s.with_update_mm.tolist(),
        "without_update_mm": s.without_update_mm.tolist(),
        "change_with_update_mean_mm": float(s.change_with_mm.mean()),
        "change_without_update_mean_mm": float(s.change_without_mm.mean()),
    }
    extra = {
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
