"""Monitoring a calibration over a shift: checks at base stations, a drift test, the recursive update.

After the on-line calibration the cell keeps working; every so often (``checks_per_hour``) the arm
visits a few of the base stations it was calibrated at (a *check*: ``per_check`` configurations
measured during calibration, each at a different station, the next ones of a round-robin over the
calibration's measured configurations). This module is the procedure side of it: it sees the
devices (:mod:`aimmcal.workflow.devices`) or a recorded check file, never the truth.

The test of one check
---------------------
The check's ``n`` measured TCP positions ``p`` (world, mm) against the current model ``f(x, q)``:

``r = p − f(x, q)``,   ``S = C_meas + C_arm + σ_m² I + J (P + Q) Jᵀ``,   ``T = rᵀ S⁻¹ r  ~  χ²(3n)``

with ``C_meas`` the station measurement's covariance (station pose and geometry, sensor, target:
:func:`aimmcal.workflow.stages.weighting.covariance_components`), ``C_arm = σ_q² J_q J_qᵀ`` the arm's
repeatability at that visit (``σ_q`` the calibration's estimate: prior × √θ_arm of its
variance-component estimation), ``σ_m²`` the calibration's model inadequacy per axis (its held-out
stations, :func:`calibration_inadequacy_mm2`: what the model leaves at the stations the checks
revisit), ``P = Λ⁻¹`` the current parameter covariance and ``Q`` the process noise since the last
update. The checks reach their configurations through the calibration's pre-pose
(:func:`measure_check`), so the gears' lost motion sits on the side the calibration fitted.
``T`` is split along the signature of a thermal drift, ``d = ∂f/∂ε``
(the TCP's motion when every link length and the tool point grow by ``1 + ε``,
:func:`thermal_direction`): the score ``u = dᵀS⁻¹r / √(dᵀS⁻¹d) ~ N(0, 1)`` and the remainder
``T − u² ~ χ²(3n − 1)``, independent of ``u`` without drift. Two rules (:class:`DriftTest`):

* **two-sided CUSUM** on ``u``: ``g⁺_k = max(0, g⁺_{k−1} + u_k − k)`` (the structure warms) and
  ``g⁻_k = max(0, g⁻_{k−1} − u_k − k)`` (it cools), alarm when either exceeds ``h``; both restart at 0
  after every alarm;
* **per-check χ²** on the remainder: alarm when ``T − u² > χ²_{1−alpha}(3n − 1)`` — any other change
  of the arm or a station, seen at once.

The thermal score is the locally most powerful test against a uniform temperature change of the
structure, and a drift has a sign: the signed CUSUM keeps it. A drift of another form (gradients,
lagging links, growing fixtures) shows in the score by its projection on the thermal signature and in
the remainder (docs/monitor.md, "Measured").
The stated false-alarm rate of both together (alarms per check without drift, long run) is
``1 / ARL₀``, the in-control average run length of the scheme: each side by the Markov chain of
Brook & Evans (1972) (:meth:`DriftTest.one_sided_run_length`), the sides and the per-check rule
combined as ``1/ARL = 1/ARL⁺ + 1/ARL⁻ + alpha`` (Van Dobben de Bruyn's approximation for the two
sides, within ~2 % of simulation). Defaults ``alpha = 0.002``, ``k = 0.5``, ``h = 3.5``: 1.20 % of
checks (one false alarm in ~83 checks, about 2.6 shifts of 8 h at 4 checks per hour; within a
false-alarm budget of 2 %); a mean shift of ``u`` by 1 is found after ~7.3 checks, by 2 after ~3.0.

The update
----------
The model is updated (:func:`aimmcal.identification.recursive.recursive_update`) at the first
measured check (it re-anchors the calibration's model, which stands for the calibration's mean
temperature, with a step of ``anchor_step_K`` in the process noise and in that check's ``S``), at an
alarm, and at each of the ``follow_checks`` checks after either (a new alarm restarts the count);
between updates it is left alone. Link lengths (``*.a``, ``*.d`` and the tool point) carry process noise
``Q = α² σ_T² Δt (g gᵀ + γ diag(g²))`` (a random walk of the structure temperature, ``σ_T`` K/√h,
``α`` the steel expansion coefficient, ``g`` the lengths, ``Δt`` since the last update: a uniform
temperature change moves all lengths together, ``γ = 0.1`` lets them move a little apart for
gradients), which also enters the test's ``S``; at the alarm ``σ_T² Δt`` gets ``ΔT_alarm²`` added —
the lengths may move by a temperature step of ``ΔT_alarm`` at once — so the detected change is
absorbed by that check and the next ones. Why not at every check: the checks revisit the calibration's stations, whose pose errors
(a few µm each, shared by every measurement at a station) the update cannot tell from new
information; counted again at every check they pull the model toward the stations' errors (docs/monitor.md, "Why
not at every check"); so the model changes only on evidence. The same update at every
check without process noise equals the batch refit of the calibration and every check
(``recursive_vs_batch_max_mm`` of ``aimmcal monitor``, :func:`recursive_vs_batch`).

The reference
-------------
The stations stand on the hall's floor: when the hall warms their stands grow, and a check read
against the stations' poses of the calibration's network would see the stations' rise as the arm's
sinking. So before each check (every ``remeasure_every`` checks) the trackers re-measure the network
— the floor monuments, the common points and the stations' SMR nests, as the procedure's network
stage does (:func:`remeasured_network`) — and the check reads against the stations' poses of that
network. The trackers' distance scale drifts with the air's temperature (the beam's wavelength); the
monuments hold the scale: the re-measured distances are scaled so that the monuments' distances in
the reference station's frame keep the ratio they had in the calibration's network
(:func:`monument_scale`), and the network is solved again. The re-measured poses carry new errors, not
those the calibrated model absorbed: each station's pose covariance enters the check's ``S`` twice
(:func:`check_measurements` with ``remeasured``). ``remeasure_every = 0``: the calibration's network
throughout.

The checks' measurements share their stations' pose errors with the calibration's: the update
treats them as independent (the recursive form cannot hold that correlation), and the test's ``S``
counts the whole station variance although the calibrated model absorbed part of it — the test is
conservative there.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import block_diag
from scipy.special import chdtrc, ndtr, ndtri  # scipy.stats' own kernels, without its import time

from aimmcal.errors import AimmcalError
from aimmcal.identification.data import Measurements
from aimmcal.identification.recursive import RecursiveState, recursive_update
from aimmcal.kinematics.fk import identification_jacobian, joint_jacobian, tcp_position
from aimmcal.kinematics.model import KinematicModel
from aimmcal.metrology.network import NetworkCalibration
from aimmcal.result import Result
from aimmcal.transforms import Array
from aimmcal.workflow import online
from aimmcal.workflow.devices import Devices
from aimmcal.workflow.online import OnlineRun
from aimmcal.workflow.stages.measurement import StationMeasurement, approach, read_station
from aimmcal.workflow.stages.network import network_stage
from aimmcal.workflow.stages.weighting import covariance_components, weighted_data
from aimmcal.workflow.variance import rescaled
from aimmcal.workflow.workshop import Workshop

#: Linear expansion of the arm's structure (1/K), steel / cast iron (docs/error-budget.md).
STEEL_EXPANSION_PER_K = 11.5e-6
#: False alarms per check without drift the test may state (the monitor's goal, docs/monitor.md).
FALSE_ALARM_BUDGET = 0.02


@dataclass(frozen=True)
class DriftTest(Result):
    """The drift test of the checks (see module docs): per-check χ² at ``alpha`` and a two-sided
    CUSUM ``(k, h)`` on the thermal score.

    As a :class:`~aimmcal.result.Result`: ``success`` when its stated false-alarm rate is within
    :data:`FALSE_ALARM_BUDGET` (``status`` ``"within_budget"`` / ``"over_budget"``)."""

    alpha: float = 0.002
    k: float = 0.5
    h: float = 3.5

    @property
    def success(self) -> bool:
        return self.false_alarm_rate() <= FALSE_ALARM_BUDGET

    @property
    def status(self) -> str:
        return "within_budget" if self.success else "over_budget"

    @property
    def message(self) -> str:
        return (
            f"stated false-alarm rate {100 * self.false_alarm_rate():.2f} % of checks "
            f"(budget {100 * FALSE_ALARM_BUDGET:g} %; alpha = {self.alpha:g}, k = {self.k:g}, h = {self.h:g})"
        )

    def __post_init__(self) -> None:
        if not 0.0 < self.alpha < 1.0:
            raise AimmcalError(f"drift test: alpha must be in (0, 1), got {self.alpha}")
        if not (self.k >= 0.0 and self.h > 0.0):
            raise AimmcalError(f"drift test: need k >= 0 and h > 0, got k = {self.k}, h = {self.h}")

    @property
    def z_limit(self) -> float:
        """The per-check χ² limit as a normal score, ``Φ⁻¹(1 − alpha)``."""
        return float(-ndtri(self.alpha))  # norm.isf

    def one_sided_run_length(self, shift: float = 0.0, *, states: int = 400) -> float:
        """Average number of checks to an alarm of the *upper* CUSUM alone, ``g⁺ = max(0, g⁺ + u − k)``,
        when ``u ~ N(shift, 1)`` (Brook–Evans Markov chain, ``states`` cells on ``[0, h]``; the lower
        side is the upper one at ``−shift``)."""
        m = states
        w = 2.0 * self.h / (2 * m - 1)
        centres = np.arange(m) * w

        def F(x: Array) -> Array:
            return ndtr(x - shift)  # norm.cdf

        # from cell i to cell j ≥ 1: g + u − k in [c_j − w/2, c_j + w/2); to 0: g + u − k < w/2
        d = centres[None, :] - centres[:, None] + self.k
        P = np.clip(F(d + w / 2) - F(d - w / 2), 0.0, None)
        P[:, 0] = F(-centres + self.k + w / 2)
        arl = np.linalg.solve(np.eye(m) - P, np.ones(m))
        return float(arl[0])

    def average_run_length(self, shift: float = 0.0, *, states: int = 400) -> float:
        """Average number of checks to an alarm of the whole scheme when the thermal score is
        ``u ~ N(shift, 1)`` and the per-check rule fires with probability ``alpha`` independently:
        ``1/ARL = 1/ARL⁺ + 1/ARL⁻ + alpha`` (the two sides combined as by Van Dobben de Bruyn (1968),
        an approximation: tested against simulation); ``shift = 0``: the in-control ARL₀."""
        up = self.one_sided_run_length(shift, states=states)
        down = self.one_sided_run_length(-shift, states=states)
        return 1.0 / (1.0 / up + 1.0 / down + self.alpha)

    def false_alarm_rate(self) -> float:
        """Stated false-alarm rate: alarms per check without drift, ``1 / ARL₀``."""
        return 1.0 / self.average_run_length(0.0)

    def step(self, sides: tuple[float, float], u: float, z_rest: float) -> tuple[tuple[float, float], bool]:
        """One check: the two sides ``(g⁺, g⁻)`` after it and the alarm, from ``sides`` before it
        (``(0, 0)`` at the start and after an alarm); see :meth:`run`."""
        up = max(0.0, sides[0] + u - self.k)
        down = max(0.0, sides[1] - u - self.k)
        return (up, down), bool(max(up, down) > self.h or z_rest > self.z_limit)

    @staticmethod
    def signed(sides: tuple[float, float]) -> float:
        """The one value shown per check: ``g⁺`` when ``g⁺ ≥ g⁻``, else ``−g⁻`` (one side is 0 unless the
        score has just changed sign; the larger one is the one nearer the alarm)."""
        return sides[0] if sides[0] >= sides[1] else -sides[1]

    def run(self, u: ArrayLike, z_rest: ArrayLike | None = None) -> tuple[Array, Array]:
        """Signed CUSUM values (:meth:`signed`) and alarms (bool) for successive checks: ``u`` the
        thermal scores, ``z_rest`` the per-check rule's input (the remainder's normal score; None: none).

        Two one-sided CUSUMs, ``g⁺ = max(0, g⁺ + u − k)`` and ``g⁻ = max(0, g⁻ − u − k)``: a warming
        and a cooling of the structure; alarm when either exceeds ``h`` or the remainder exceeds its
        limit; both restart at 0 after every alarm."""
        u = np.asarray(u, dtype=float)
        zr = np.full(u.size, -np.inf) if z_rest is None else np.asarray(z_rest, dtype=float)
        g = np.zeros(u.size)
        alarm = np.zeros(u.size, dtype=bool)
        sides = (0.0, 0.0)
        for i in range(u.size):  # sequential by nature: one step per check
            sides, alarm[i] = self.step(sides, float(u[i]), float(zr[i]))
            g[i] = self.signed(sides)
            if alarm[i]:
                sides = (0.0, 0.0)
        return g, alarm

    def to_dict(self) -> dict:
        return {"chi2_alpha": self.alpha, "cusum_k": self.k, "cusum_h": self.h, "false_alarm_rate": self.false_alarm_rate()}


def normal_score(T: ArrayLike, dof: ArrayLike) -> Array:
    """``z = Φ⁻¹(F_χ²(T; dof))``: a χ² statistic as a standard normal score (exact in distribution)."""
    return -ndtri(chdtrc(np.asarray(dof, float), np.asarray(T, float)))  # norm.isf(chi2.sf(T, dof))


@dataclass(frozen=True)
class MonitorOptions:
    """Choices of the monitoring (see module docs).

    Attributes
    ----------
    per_check : int
        Configurations measured per check (each at a different station where possible).
    test : DriftTest
    temperature_walk_K_per_sqrt_h : float
        σ of the random walk of the structure temperature the process noise models (K/√h).
    alarm_step_K : float
        Temperature step the lengths may take at once when an alarm is raised (K).
    gradient_fraction : float
        Independent share of the lengths' process noise (temperature gradients), beside the part
        common to all lengths (a uniform temperature change).
    follow_checks : int
        Checks after an alarm that update the model too.
    anchor_step_K : float
        Temperature step the lengths may have taken between the calibration and the first check (K):
        the calibration lasts hours while the structure warms, so the model it leaves stands for its
        mean temperature, not the one production starts at. The first check is tested with this
        step in its covariance and always updates the model (re-anchors it); 0 turns it off.
    expansion_per_K : float
        Expansion coefficient of the structure used for the process noise (1/K).
    remeasure_every : int
        Re-measure the stations' reference (:func:`remeasured_network`: the trackers read the
        stations' SMR nests and the floor monuments, their scale from the monuments) before every
        ``remeasure_every``-th check, and read the checks against it; 0: the calibration's network
        throughout (simulated shift; a check file states its own station poses).
    inadequacy : bool
        Add the calibration's model inadequacy (:func:`calibration_inadequacy_mm2`) to every check
        measurement's covariance (simulated shift; a check file states its own covariance).
    """

    per_check: int = 5
    test: DriftTest = field(default_factory=DriftTest)
    temperature_walk_K_per_sqrt_h: float = 0.2
    alarm_step_K: float = 3.0
    gradient_fraction: float = 0.1
    follow_checks: int = 4
    anchor_step_K: float = 1.0
    expansion_per_K: float = STEEL_EXPANSION_PER_K
    remeasure_every: int = 1
    inadequacy: bool = True

    def __post_init__(self) -> None:
        if self.per_check < 1:
            raise AimmcalError(f"monitor: per_check must be >= 1, got {self.per_check}")
        if self.remeasure_every < 0:
            raise AimmcalError(f"monitor: remeasure_every must be >= 0, got {self.remeasure_every}")
        values = (
            self.temperature_walk_K_per_sqrt_h,
            self.alarm_step_K,
            self.follow_checks,
            self.gradient_fraction,
            self.anchor_step_K,
        )
        if min(values) < 0:
            raise AimmcalError(
                "monitor: temperature_walk_K_per_sqrt_h, alarm_step_K, follow_checks, "
                "gradient_fraction and anchor_step_K must be >= 0"
            )


@dataclass(frozen=True, eq=False)
class CheckPlan:
    """The configurations checks visit, in order: ``station``, ``rotation`` (target turn) and ``q``."""

    station: tuple[str, ...]
    rotation: tuple[int, ...]
    q: Array  # (M, n_joints) rad

    def check(self, index: int, per_check: int) -> list[int]:
        """Row indices of the ``index``-th check (round robin)."""
        M = len(self.station)
        return [(index * per_check + j) % M for j in range(min(per_check, M))]


def check_plan(run: OnlineRun) -> CheckPlan:
    """The calibration's measured configurations (first visits), interleaved by station so that
    successive ones are at different stations."""
    first = [m for m in run.measurements if m.p_world is not None and m.repeat_of is None]
    if not first:
        raise AimmcalError("monitor: the calibration measured no configuration to check")
    by: dict[str, list[StationMeasurement]] = {}
    for m in first:
        by.setdefault(m.station, []).append(m)
    order = [by[s][i] for i in range(max(map(len, by.values()))) for s in by if i < len(by[s])]
    return CheckPlan(tuple(m.station for m in order), tuple(int(m.rotation) for m in order), np.array([m.q for m in order]))


def measure_check(
    devices: Devices, run: OnlineRun, plan: CheckPlan, rows: Sequence[int], network: NetworkCalibration | None = None
) -> list[StationMeasurement]:
    """One check: the arm goes to each planned configuration (it was measurable at calibration) the
    way the calibration reached it — through its pre-pose (:func:`aimmcal.workflow.stages.measurement.approach`,
    ``approach_deg`` of the calibration's options: every joint approaches from below, so the gears'
    lost motion sits on the side the calibration fitted) — and the station reads, its pose taken from
    ``network`` (default: the calibration's; :func:`remeasured_network`); devices only."""
    out = []
    net = run.network if network is None else network
    approach_rad = float(np.deg2rad(run.options.approach_deg))
    for i in rows:
        approach(devices, plan.q[i], approach_rad)
        out.append(read_station(run.workshop, net, devices, plan.station[i], plan.rotation[i], plan.q[i], 0, "check"))
    return out


def monument_scale(net: NetworkCalibration, monuments: ArrayLike) -> float:
    """The reference station's distance scale against the floor monuments: ``k`` minimising
    ``Σ (d̂_ij − k d_ij)²`` over the monument pairs, ``d̂`` their distances in the station's
    self-calibrated frame, ``d`` the stated ones (``k = Σ d̂ d / Σ d²``; 1: a right scale)."""
    sol = net.solutions[net.reference]
    m = np.asarray(monuments, dtype=float)
    ids = {p: i for i, p in enumerate(sol.point_ids)}
    have = [i for i in range(len(m)) if f"M{i + 1}" in ids]
    if len(have) < 2:
        raise AimmcalError(f"monitor: the reference station read {len(have)} monuments, a scale needs >= 2")
    est = np.asarray(sol.point_positions)[[ids[f"M{i + 1}"] for i in have]]
    i, j = np.triu_indices(len(have), 1)
    d = np.linalg.norm(m[have][i] - m[have][j], axis=1)
    d_hat = np.linalg.norm(est[i] - est[j], axis=1)
    return float(d_hat @ d / (d @ d))


@dataclass(frozen=True)
class _Replay:
    """The one device call the network stage makes, answering with given distances."""

    distances: dict

    def tracker_distances(self) -> dict:
        return self.distances


def remeasured_network(ws: Workshop, devices: Devices, scale: float = 1.0) -> tuple[NetworkCalibration, float]:
    """The stations' reference re-measured now: the trackers read the monuments, common points and
    the stations' SMR nests (:func:`~aimmcal.workflow.stages.network.network_stage`); the distances'
    common scale (the air's temperature changes the beams' wavelength) is taken from the monuments
    (:func:`monument_scale`), every distance multiplied by ``scale / k`` (``scale``: the monument
    scale the network should have, e.g. the calibration's network's, so that the model and its
    reference share one scale), and the network solved again. Returns the network and ``k / scale``."""
    raw = devices.tracker_distances()
    k = monument_scale(network_stage(ws, _Replay(raw)).calibration, ws.monuments) / scale
    scaled = {name: replace(r, distance=r.distance / k) for name, r in raw.items()}
    return network_stage(ws, _Replay(scaled)).calibration, k


def check_measurements(
    ms: Sequence[StationMeasurement],
    model: KinematicModel,
    joint_sigma_rad: float,
    theta: dict | None = None,
    *,
    source: str = "check",
    inadequacy_mm2: float = 0.0,
    remeasured: bool = False,
) -> Measurements | None:
    """The measured ones of a check as :class:`Measurements` with the covariance
    ``Σ θ_k C_k + σ_m² I`` (station, sensor, target, arm at ``joint_sigma_rad``; ``inadequacy_mm2`` the
    calibration's model inadequacy per axis, :func:`calibration_inadequacy_mm2`); None when none measured.
    ``remeasured``: the stations' poses come from a re-measured network (:func:`remeasured_network`),
    whose errors are not those the calibrated model absorbed: each station's pose covariance is
    counted twice (the calibration's network and the new one)."""
    ok = [m for m in ms if m.p_world is not None]
    if not ok:
        return None
    if inadequacy_mm2 < 0:
        raise AimmcalError(f"monitor: the model inadequacy must be >= 0 mm², got {inadequacy_mm2}")
    comps = covariance_components(ok, model, joint_sigma_rad)
    th = theta or {}
    C = sum(th.get(k, 1.0) * c for k, c in comps.items() if k != "arm") + comps["arm"]
    C = C + inadequacy_mm2 * np.eye(C.shape[0])
    if remeasured:
        C = C + th.get("station", 1.0) * station_pose_component(ok)
    return Measurements(
        q=np.array([m.q for m in ok]),
        p_world=np.array([m.p_world for m in ok]),
        sigma_mm=np.sqrt(np.diagonal(C).reshape(-1, 3).mean(axis=1)),
        source=source,
        covariance_mm2=C,
    )


def station_pose_component(ms: Sequence[StationMeasurement]) -> Array:
    """``(3n, 3n)``: the stations' pose covariance alone (network), shared by the measurements at
    one station (as the ``station`` component of :func:`~aimmcal.workflow.stages.weighting.covariance_components`,
    without the station's certificate)."""
    stations = np.array([m.station for m in ms])
    C = np.zeros((3 * len(ms), 3 * len(ms)))
    for name in dict.fromkeys(stations):
        idx = np.flatnonzero(stations == name)
        shared = np.mean([ms[i].contributions["station_pose"] for i in idx], axis=0)
        rows = (3 * idx[:, None] + np.arange(3)).ravel()
        C[np.ix_(rows, rows)] = np.kron(np.ones((idx.size, idx.size)), shared)
    return C


def with_arm(data: Measurements, model: KinematicModel, joint_sigma_rad: float) -> Measurements:
    """Recorded check rows: their stated measurement covariance plus the arm's repeatability."""
    n = len(data)
    C = np.zeros((3 * n, 3 * n))
    if data.covariance_mm2 is not None:
        C += data.covariance_mm2
    else:
        C += np.diag(np.repeat(np.asarray(data.sigma_mm, float) ** 2, 3))
    _, Jq = joint_jacobian(model, data.q)
    arm = joint_sigma_rad**2 * np.einsum("nij,nkj->nik", Jq[:, :3], Jq[:, :3])
    idx = np.arange(n)
    C.reshape(n, 3, n, 3)[idx, :, idx, :] += arm
    return replace(data, covariance_mm2=C, sigma_mm=np.sqrt(np.diagonal(C).reshape(-1, 3).mean(axis=1)))


def _is_length(name: str) -> bool:
    return (name.endswith((".a", ".d")) and not name.startswith("base.")) or name in ("tool.x", "tool.y", "tool.z")


def length_process_noise(state: RecursiveState, hours: float, step_K: float, opt: MonitorOptions) -> Array:
    """Process noise ``(p_free, p_free)`` of one check on the link lengths and the tool point (0 on every
    other parameter): a uniform temperature change moves them *together*,
    ``Q = α² (σ_T² Δt + ΔT_step²) (g gᵀ + γ diag(g²))`` with ``g`` the free lengths' values (mm) and
    ``γ`` = :attr:`MonitorOptions.gradient_fraction` an independent part for temperature gradients."""
    g = np.array([state.model[n] if _is_length(n) else 0.0 for n in state.free])
    var = opt.expansion_per_K**2 * (opt.temperature_walk_K_per_sqrt_h**2 * max(hours, 0.0) + step_K**2)
    return var * (np.outer(g, g) + opt.gradient_fraction * np.diag(g**2))


def inflated(state: RecursiveState, Q: Array) -> RecursiveState:
    """``state`` with the process noise ``Q`` (p × p) added to its covariance: ``Λ ← (Λ⁻¹ + Q)⁻¹``."""
    info = np.linalg.inv(state.covariance + Q)
    return RecursiveState(state.model, state.free, 0.5 * (info + info.T), state.updates)


def thermal_direction(model: KinematicModel, q: ArrayLike) -> Array:
    """``∂f/∂ε`` ``(N, 3)`` (mm per unit strain): how the TCP moves when every link length and the tool
    point grow by ``1 + ε`` (uniform thermal growth), at configurations ``q``."""
    names = model.parameter_names
    mask = np.array(
        [(n.endswith((".a", ".d")) and not n.startswith("base.")) or n in ("tool.x", "tool.y", "tool.z") for n in names]
    )
    J = identification_jacobian(model, q)
    return J[..., mask] @ model.parameters[mask]


@dataclass(frozen=True)
class Innovation:
    """One check against the current model: ``T = rᵀS⁻¹r`` (``dof = 3n``), the thermal score
    ``u = dᵀS⁻¹r / √(dᵀS⁻¹d)`` (N(0, 1) without drift), the remainder ``T − u²`` (χ²(3n − 1),
    independent of ``u``), and the residuals ``r (n, 3)`` (mm)."""

    T: float
    dof: int
    u: float
    rest: float
    r: Array


def innovation(state: RecursiveState, data: Measurements, process_noise: Array) -> Innovation:  # Q: (p, p)
    """The check's residuals against ``state`` with ``S = C + J (P + Q) Jᵀ`` (see module docs)."""
    r = data.p_world - tcp_position(state.model, data.q)
    J = identification_jacobian(state.model, data.q)[..., state.model.index(list(state.free))].reshape(-1, len(state.free))
    P = state.covariance + process_noise
    S = data.covariance_mm2 + J @ P @ J.T
    L = np.linalg.cholesky(0.5 * (S + S.T))
    w = np.linalg.solve(L, r.ravel())
    a = np.linalg.solve(L, thermal_direction(state.model, data.q).ravel())
    u = float(a @ w / np.linalg.norm(a))
    T = float(w @ w)
    return Innovation(T, r.size, u, max(T - u * u, 0.0), r)


@dataclass(frozen=True, eq=False)
class MonitorResult(Result):
    """What monitoring a sequence of checks gave (no truth in it).

    As a :class:`~aimmcal.result.Result`: ``success`` when at least one check was measured;
    ``status`` ``"no_alarm"``, ``"alarm"`` or ``"nothing_measured"``.

    ``time_h`` (K,) hours since the calibration; per check: ``statistic`` χ² ``T``, ``dof``,
    ``thermal_score`` ``u`` (the CUSUM's input), ``z_rest`` (normal score of the remainder ``T − u²``),
    ``cusum`` (signed, :meth:`DriftTest.signed`), ``alarm``; ``residual_rms_mm`` RMS of the
    check residuals; ``measured`` configurations; ``updated`` whether the check updated the model;
    ``models`` the model in use *before* each check
    (``models[k]``; the last entry is the model after the last check, K + 1 entries);
    ``state`` the final state; ``data`` the check measurements (None: nothing measured).
    """

    time_h: Array
    statistic: Array
    dof: Array
    cusum: Array
    alarm: Array
    residual_rms_mm: Array
    measured: Array
    updated: Array
    thermal_score: Array
    z_rest: Array
    models: tuple[KinematicModel, ...]
    state: RecursiveState
    data: tuple[Measurements | None, ...]
    test: DriftTest

    @property
    def alarms_h(self) -> list[float]:
        return [float(t) for t in self.time_h[self.alarm]]

    @property
    def success(self) -> bool:
        return bool(np.any(self.measured > 0))

    @property
    def status(self) -> str:
        if not self.success:
            return "nothing_measured"
        return "alarm" if np.any(self.alarm) else "no_alarm"

    @property
    def message(self) -> str:
        if not self.success:
            return f"{self.time_h.size} checks, none measured"
        first = f", first at {self.alarms_h[0]:.2f} h" if self.alarms_h else ""
        return f"{self.time_h.size} checks, {int(self.alarm.sum())} alarm(s){first}"


class Monitor:
    """The monitoring of one shift, check by check (the loop of :func:`monitor_checks`).

    Holds the running state; each :meth:`step` returns nothing and appends to the record, so a live
    cell (or the simulated shift) can interleave its checks with production.
    """

    def __init__(self, state: RecursiveState, options: MonitorOptions | None = None) -> None:
        self.options = options or MonitorOptions()
        self.state = state
        self._sides = (0.0, 0.0)  # the CUSUM's (g⁺, g⁻)
        self._last_update_h = 0.0
        self._follow = 0
        self.rows: list[tuple] = []
        self.models: list[KinematicModel] = [state.model]
        self.data: list[Measurements | None] = []

    def step(self, time_h: float, data: Measurements | None) -> bool:
        """Test (and on an alarm or after one, update) by one check at ``time_h`` (hours since the
        calibration); returns the alarm."""
        opt, test = self.options, self.options.test
        self.data.append(data)
        if data is None:  # nothing measurable: no statistic, no update
            self.rows.append((time_h, np.nan, 0, test.signed(self._sides), False, np.nan, 0, False, np.nan, np.nan))
            self.models.append(self.state.model)
            return False
        dt = time_h - self._last_update_h
        anchor = opt.anchor_step_K > 0 and not any(r[6] for r in self.rows)  # the first measured check
        Q = length_process_noise(self.state, dt, opt.anchor_step_K if anchor else 0.0, opt)
        inn = innovation(self.state, data, Q)
        z_rest = float(normal_score(inn.rest, inn.dof - 1)) if inn.dof > 1 else -np.inf
        sides, alarm = test.step(self._sides, inn.u, z_rest)
        g = test.signed(sides)
        self._sides = (0.0, 0.0) if alarm else sides
        update = alarm or self._follow > 0 or anchor
        self._follow = opt.follow_checks if (alarm or anchor) else max(self._follow - 1, 0)
        if update:
            if alarm:
                Q = length_process_noise(self.state, dt, max(opt.alarm_step_K, opt.anchor_step_K if anchor else 0.0), opt)
            self.state = recursive_update(inflated(self.state, Q), data)
            self._last_update_h = time_h
        self.rows.append((time_h, inn.T, inn.dof, g, alarm, float(np.sqrt(np.mean(inn.r**2))), len(data), update, inn.u, z_rest))
        self.models.append(self.state.model)
        return alarm

    def result(self) -> MonitorResult:
        cols = list(zip(*self.rows, strict=True)) if self.rows else [()] * 10
        a = [np.array(c, dtype=float) for c in cols]
        return MonitorResult(
            time_h=a[0],
            statistic=a[1],
            dof=a[2].astype(int),
            cusum=a[3],
            alarm=a[4].astype(bool),
            residual_rms_mm=a[5],
            measured=a[6].astype(int),
            updated=a[7].astype(bool),
            thermal_score=a[8],
            z_rest=a[9],
            models=tuple(self.models),
            state=self.state,
            data=tuple(self.data),
            test=self.options.test,
        )


def monitor_checks(
    state: RecursiveState,
    checks: Sequence[tuple[float, Measurements | None]],
    options: MonitorOptions | None = None,
    progress: Callable[[str, float], None] | None = None,
) -> MonitorResult:
    """Monitor a sequence of checks ``(time_h, data)`` (data with the full covariance, arm included)."""
    mon = Monitor(state, options)
    for i, (t, d) in enumerate(checks):
        mon.step(t, d)
        if progress:
            progress(f"checks: {i + 1}/{len(checks)}", (i + 1) / len(checks))
    return mon.result()


def calibration_arm_sigma(run: OnlineRun) -> float:
    """The arm's repeatability the calibration found (rad): prior × √θ_arm."""
    return run.options.arm_repeatability_urad * 1e-6 * float(np.sqrt(run.variance.components.get("arm", 1.0)))


def calibration_inadequacy_mm2(run: OnlineRun) -> float:
    """The calibration's model inadequacy per axis (mm², σ_m² of its held-out stations,
    :mod:`aimmcal.workflow.inadequacy`; 0 when it was not estimated): what its model leaves at the
    stations beyond the measurement noise — the checks revisit those stations, so it is in their
    residuals too."""
    return 0.0 if run.inadequacy is None else float(run.inadequacy.variance_mm2)


def prior_state(model: KinematicModel, *, sigma_mm: float, sigma_rad: float) -> RecursiveState:
    """A state for a calibrated robot file without its covariance: every geometric parameter free,
    independent, with σ ``sigma_mm`` (lengths, tool point, base position) or ``sigma_rad`` (angles)."""
    if not (sigma_mm > 0 and sigma_rad > 0):
        raise AimmcalError(f"monitor: prior sigmas must be > 0, got {sigma_mm} mm and {sigma_rad} rad")
    free = tuple(model.geometric_parameter_names)
    lengths = np.array([n.endswith((".a", ".d", ".x", ".y", ".z")) for n in free])
    s = np.where(lengths, sigma_mm, sigma_rad)
    return RecursiveState(model, free, np.diag(1.0 / s**2), 0)


def monitor_recorded(
    model: KinematicModel,
    checks: Sequence[tuple[float, tuple[str, ...], Measurements]],
    *,
    joint_sigma_rad: float,
    state: RecursiveState | None = None,
    sigma_mm: float = 0.05,
    sigma_rad: float = 20e-6,
    options: MonitorOptions | None = None,
    progress: Callable[[str, float], None] | None = None,
) -> MonitorResult:
    """Monitor recorded checks (:func:`aimmcal.io.checks.read_checks`) of the calibrated ``model``:
    the arm's repeatability ``joint_sigma_rad`` is added to each row's stated covariance; ``state``
    (default :func:`prior_state`) holds the calibration's parameter uncertainty."""
    st = state or prior_state(model, sigma_mm=sigma_mm, sigma_rad=sigma_rad)
    mon = Monitor(st, options)
    for i, (t, _, data) in enumerate(checks):
        mon.step(t, with_arm(data, mon.state.model, joint_sigma_rad))
        if progress:
            progress(f"checks: {i + 1}/{len(checks)}", (i + 1) / len(checks))
    return mon.result()


# ----------------------------------------------------------------------------- the batch check and the document


def calibration_data(run: online.OnlineRun) -> Measurements:
    """The calibration's measurements with the covariance its final fit used (``Σ θ_k C_k``)."""
    data, comps = weighted_data(list(run.measurements), run.controller, run.options, "calibration")
    return rescaled(data, comps, run.variance.components) if comps else data


def _stacked(parts: list[Measurements]) -> Measurements:
    C = block_diag(*[p.covariance_mm2 for p in parts])
    return Measurements(
        q=np.concatenate([p.q for p in parts]),
        p_world=np.concatenate([p.p_world for p in parts]),
        sigma_mm=np.sqrt(np.diagonal(C).reshape(-1, 3).mean(axis=1)),
        covariance_mm2=C,
        source="calibration + checks",
    )


def batch_refit(model, free: tuple[str, ...], data: Measurements, *, iterations: int = 50, tol: float = 1e-14) -> RecursiveState:
    """The weighted least-squares fit of ``data`` from ``model`` by Gauss–Newton run to convergence
    (relative step ≤ ``tol``; the trust-region fit of :func:`~aimmcal.identification.fit.identify_joint`
    stops ~1e-5 mm short of the optimum, too coarse for a 1e-6 mm comparison), as a state
    (information ``JᵀWJ`` at the solution)."""
    from scipy.linalg import cho_factor, solve_triangular

    idx = np.array(model.index(list(free)), dtype=int)
    L = cho_factor(data.covariance_mm2, lower=True)[0]
    white = lambda a: solve_triangular(L, a, lower=True, check_finite=False)  # noqa: E731
    p = model.parameters.copy()
    for _ in range(iterations):
        r = white((data.p_world - tcp_position(model, data.q, parameters=p)).ravel())
        J = white(identification_jacobian(model, data.q, parameters=p)[:, :, idx].reshape(-1, idx.size))
        dx = np.linalg.lstsq(J, r, rcond=None)[0]
        p[idx] += dx
        if np.linalg.norm(dx) <= tol * max(np.linalg.norm(p[idx]), 1.0):
            break
    new = model.with_parameters(p)
    J = white(identification_jacobian(new, data.q)[:, :, idx].reshape(-1, idx.size))
    return RecursiveState(new, tuple(free), J.T @ J, 0)


def monitored_state(result) -> RecursiveState:
    """The calibration as the monitor's state: its geometric parameters, conditioned on the compliance
    and payload values it estimated (information sub-block). A shift changes lengths and offsets, not
    stiffness or the payload; and the payload's columns are proportional to the compliances, a bilinear
    pair whose curvature would otherwise part the re-linearised update from the batch refit."""
    full = RecursiveState.from_result(result)
    keep = [i for i, n in enumerate(full.free) if not result.model.is_non_geometric(n)]
    return RecursiveState(full.model, tuple(full.free[i] for i in keep), full.information[np.ix_(keep, keep)], 0)


def recursive_vs_batch(run: online.OnlineRun, checks: list[Measurements], q: Array) -> float:
    """Largest difference (mm) in predicted TCP positions at ``q`` between the recursive update by every
    check (no process noise) and the batch refit of the calibration and all the checks, both from the
    calibration's own data refitted to convergence."""
    cal = calibration_data(run)
    start = batch_refit(run.result.model, monitored_state(run.result).free, cal)
    rec = start
    for d in checks:
        rec = recursive_update(rec, d)
    batch = batch_refit(start.model, start.free, _stacked([cal, *checks]))
    return float(np.abs(tcp_position(rec.model, q) - tcp_position(batch.model, q)).max())


def monitor_document(
    monitor: MonitorResult,
    *,
    drift: dict | None = None,
    tracking: dict | None = None,
    recursive_vs_batch_max_mm: float | None = None,
    extra: dict | None = None,
) -> dict:
    """The monitor's results JSON (keys in docs/monitor.md)."""
    alarms = monitor.alarms_h
    doc = {
        "units": {"time": "h", "length": "mm"},
        "checks": int(monitor.time_h.size),
        "alarms_h": alarms,
        "first_alarm_h": alarms[0] if alarms else None,
        "drift": drift,
        "tracking": tracking,
        "recursive_vs_batch_max_mm": recursive_vs_batch_max_mm,
        "drift_test": monitor.test.to_dict(),
        "series": {
            "time_h": monitor.time_h.tolist(),
            "chi2": _nan_none(monitor.statistic),
            "dof": monitor.dof.tolist(),
            "thermal_score": _nan_none(monitor.thermal_score),
            "z_rest": _nan_none(monitor.z_rest),
            "cusum": monitor.cusum.tolist(),
            "alarm": monitor.alarm.tolist(),
            "residual_rms_mm": _nan_none(monitor.residual_rms_mm),
            "measured": monitor.measured.tolist(),
            "updated": monitor.updated.tolist(),
        },
    }
    doc.update(extra or {})
    return doc


def _nan_none(a: Array) -> list:
    return [None if not np.isfinite(v) else float(v) for v in a]
