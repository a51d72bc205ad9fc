"""The paper's uncertainty verification of the measurement system (section VI.A, Figs. 10-12).

A 10 m x 10 m x 10 m hall; observation station A (4 trackers) and B (4 trackers, placed so that
``T_A_B`` is the paper's eq. (14) with the printed rotation orthonormalised); 50 common points in
the common field of view. Each station self-calibrates from its interferometer distances only
(eqs. 4-5); 25 points register B to A (eq. 6), 25 validate. For comparison the same points are
measured by one tracker with angles (eq. 3, AT960-like specification) and by an iGPS-like system.

Frames: the simulation's world is station A's true gauge frame (the hall is given in it). The
estimators see only the simulated readings; the truth is used afterwards for the error figures.

Hall layout (A frame, mm): floor at z = -2500, hall x in [-1500, 8500], y in [-500, 9500],
z in [-2500, 7500]. The common volume (around the workpieces) is x in [1500, 5500],
y in [2000, 7000], z in [-1500, 2500]. Layout rules (:func:`layout_problems`): trackers 0.25 m
from the walls, 0.5-5 m above the floor (stands, platforms, a gallery; B's T1 is where eq. (14)
puts B's origin, 0.48 m), at least 1.5 m from the common volume, a station's four trackers well
out of one plane.

The layout was *designed*, without truth, by :func:`design_layout`: both stations' trackers
(B's gauge fixed in the hall by eq. (14)) and the 50 common points (on a 0.5 m grid of the
common volume) minimise the predicted worst tracker standard deviation from the self-calibration
covariance at 5 um (:func:`~aimmcal.metrology.multilateration.network_precision`), subject to the
layout rules and a bound on the points' datum-free rms sigma (12 um), so that the trackers are not
improved at the expense of the points. Predicted: worst tracker sigma 5.5 um (A) and 5.5 um (B);
with points drawn uniformly in the volume instead, 9.7 um (A) and 13.9 um (B) on average. The experiment places the
SMR nests within +-0.1 m of the planned positions (``points="planned"``, default) or uniformly at
random (``points="uniform"``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError, IdentificationError
from aimmcal.metrology.multilateration import (
    DistanceReadings,
    NetworkPrecision,
    NetworkSolution,
    _reduced_information,
    _tracker_sigma_from_information,
    gauge_transform,
    network_precision,
    self_calibrate,
)
from aimmcal.metrology.network import network_point_set
from aimmcal.metrology.tracker import AT960, IGPS, TrackerSpec, measure_with_angles
from aimmcal.metrology.transfer import StationTransfer, station_transfer, transfer_errors
from aimmcal.result import Result
from aimmcal.simulation.trackers import simulate_distance_readings
from aimmcal.transforms import Array, apply, homogeneous, invert, orthonormalize, rotation_angle

__all__ = [
    "HALL_MAX",
    "HALL_MIN",
    "PLANNED_POINTS",
    "LayoutDesign",
    "NetworkExperiment",
    "design_layout",
    "layout_problems",
    "paper_T_a_b",
    "paper_layout",
    "plot_network_experiment",
    "run_network_experiment",
]

#: The paper's eq. (14) as printed (rotation rounded to 4 digits, translation in mm).
EQ14_R = np.array([[-0.4005, -0.234, -0.8859], [-0.8850, 0.3491, 0.3079], [0.2372, 0.9074, -0.3469]])
EQ14_T = np.array([2817.427, 8438.486, -2020.100])

HALL_MIN = np.array([-1500.0, -500.0, -2500.0])
HALL_MAX = HALL_MIN + 10_000.0
COMMON_MIN = np.array([1500.0, 2000.0, -1500.0])
COMMON_MAX = np.array([5500.0, 7000.0, 2500.0])

# ------------------------------------------------------------------------------------------ layout rules
#: Rules every planned tracker obeys (A frame, mm), checked by :func:`layout_problems`: inside the
#: hall at least this far from the walls, ...
WALL_MARGIN_MM = 250.0
#: ... its origin 0.5-5 m above the floor (stands, platforms, a gallery), ...
STAND_HEIGHT_MM = (500.0, 5000.0)
#: ... at least 1.5 m from the common volume (no tracker stands among the workpieces), ...
CLEARANCE_MM = 1500.0
#: ... and the four trackers of a station well out of one plane (smallest/largest singular value of
#: the centred positions; :func:`~aimmcal.metrology.multilateration.self_calibrate` refuses < 0.05).
MIN_PLANARITY = 0.1
#: Design constraint: datum-free rms point sigma of each station with the planned points, 5 um readings.
POINT_RMS_BOUND_MM = 0.012
#: The SMR nests are placed within +-this (per axis, uniform) of their planned positions.
PLACEMENT_MM = 100.0

#: Station A's trackers in A's gauge frame (mm): chosen by :func:`design_layout` (see there).
TRACKERS_A = np.array([[0.0, 0.0, 0.0], [6510.0, 0.0, 0.0], [1940.0, 8510.0, 0.0], [-10.0, 3600.0, 2360.0]])
#: Station B's trackers in B's gauge frame (mm): chosen by :func:`design_layout`; eq. (14) fixes B's
#: gauge in the hall, so T1 stands where eq. (14) puts B's origin (0.48 m above the floor).
TRACKERS_B_LOCAL = np.array([[0.0, 0.0, 0.0], [7060.0, 0.0, 0.0], [5160.0, 3250.0, 0.0], [3890.0, 230.0, 2760.0]])
#: The 50 planned common points (A frame, mm): chosen by :func:`design_layout` on a 0.5 m grid.
PLANNED_POINTS = np.array(
    [
        [1500, 2000, -1500],
        [1500, 2000, 500],
        [1500, 2000, 1000],
        [1500, 2000, 2500],
        [1500, 2500, 1000],
        [1500, 3000, 2500],
        [1500, 3500, 2500],
        [1500, 4000, 2500],
        [1500, 4500, 2500],
        [1500, 5000, -1500],
        [1500, 5000, 2500],
        [1500, 5500, -1500],
        [1500, 5500, 2500],
        [1500, 6000, -1500],
        [1500, 6000, 2500],
        [1500, 6500, -1500],
        [1500, 6500, 500],
        [1500, 7000, -1500],
        [1500, 7000, -1000],
        [1500, 7000, -500],
        [1500, 7000, 0],
        [1500, 7000, 500],
        [1500, 7000, 2500],
        [2000, 2000, -1500],
        [2000, 2000, 500],
        [2000, 5000, 2500],
        [2000, 5500, 2500],
        [2000, 6000, 2500],
        [2500, 2000, -1500],
        [2500, 2000, 500],
        [2500, 6500, 2500],
        [3500, 2000, -1500],
        [4000, 2000, -1500],
        [4000, 2000, -500],
        [4500, 2000, -1500],
        [4500, 2000, -1000],
        [5000, 2000, -1500],
        [5000, 7000, -1500],
        [5500, 2000, 1000],
        [5500, 2000, 1500],
        [5500, 2000, 2500],
        [5500, 2500, 500],
        [5500, 2500, 1500],
        [5500, 6000, 500],
        [5500, 7000, -1500],
        [5500, 7000, -500],
        [5500, 7000, 0],
        [5500, 7000, 500],
        [5500, 7000, 1000],
        [5500, 7000, 1500],
    ],
    dtype=float,
)


def paper_T_a_b() -> Array:
    """``T_A_B`` of eq. (14) with the printed rotation orthonormalised (polar decomposition)."""
    return homogeneous(orthonormalize(EQ14_R), EQ14_T)


def _planarity(S: Array) -> float:
    sv = np.linalg.svd(S - S.mean(axis=0), compute_uv=False)
    return float(sv[2] / sv[0])


def _rule_violations(world: Array, *, margin: float = 0.0, height_exempt: int | None = None) -> Array:
    """(m, 2) violations (mm, >= 0) per tracker: walls and stand height; clearance from the common volume."""
    lo = np.r_[HALL_MIN[:2] + WALL_MARGIN_MM, HALL_MIN[2] + STAND_HEIGHT_MM[0]] + margin
    hi = np.r_[HALL_MAX[:2] - WALL_MARGIN_MM, HALL_MIN[2] + STAND_HEIGHT_MM[1]] - margin
    out_lo, out_hi = np.maximum(lo - world, 0.0), np.maximum(world - hi, 0.0)
    if height_exempt is not None:
        out_lo[height_exempt, 2] = out_hi[height_exempt, 2] = 0.0
    gap = np.maximum(np.maximum(COMMON_MIN - world, world - COMMON_MAX), 0.0)
    short = np.maximum(CLEARANCE_MM + margin - np.linalg.norm(gap, axis=1), 0.0)
    return np.column_stack([(out_lo + out_hi).sum(axis=1), short])


def layout_problems(trackers_a: ArrayLike, trackers_b_local: ArrayLike) -> list[str]:
    """Every broken layout rule, as text (empty list: the layout is admissible).

    ``trackers_a`` in A's gauge frame (= the hall's frame), ``trackers_b_local`` in B's gauge frame
    (placed in the hall by eq. (14)). Rules: the module constants ``WALL_MARGIN_MM``,
    ``STAND_HEIGHT_MM`` (not for B's T1, which eq. (14) fixes at 0.48 m), ``CLEARANCE_MM``,
    ``MIN_PLANARITY``, and the gauge numbering (:func:`~aimmcal.metrology.multilateration.gauge_transform`).
    """
    problems = []
    for name, local, T, exempt in (("A", trackers_a, np.eye(4), None), ("B", trackers_b_local, paper_T_a_b(), 0)):
        S = np.asarray(local, dtype=float)
        try:
            G = apply(gauge_transform(S), S)
        except DataError as exc:
            problems.append(f"station {name}: {exc}")
            continue
        if np.abs(G - S).max() > 1e-6:
            problems.append(f"station {name}: trackers are not in gauge form (S1 = 0, S2 on +x, S3 in xy, y > 0)")
        world = apply(T, S)
        v = _rule_violations(world, height_exempt=exempt)
        for t in range(len(S)):
            if v[t, 0] > 0:
                problems.append(
                    f"station {name} T{t + 1} at {np.round(world[t])} mm: outside the hall/stand-height rules by {v[t, 0]:.0f} mm"
                )
            if v[t, 1] > 0:
                problems.append(
                    f"station {name} T{t + 1}: {CLEARANCE_MM - v[t, 1]:.0f} mm from the common volume, need {CLEARANCE_MM:.0f}"
                )
        if _planarity(S) < MIN_PLANARITY:
            problems.append(f"station {name}: trackers nearly coplanar (planarity {_planarity(S):.3f} < {MIN_PLANARITY})")
    return problems


def _gauge_layout(v: Array) -> Array:
    """Four trackers in gauge form from ``(X2, X3, Y3, X4, Y4, Z4)``."""
    return np.array([[0.0, 0.0, 0.0], [v[0], 0.0, 0.0], [v[1], v[2], 0.0], [v[3], v[4], v[5]]])


@dataclass(frozen=True)
class LayoutDesign(Result):
    """Result of :func:`design_layout` (mm).

    :func:`design_layout` raises when no layout obeys the rules, so ``success`` is True and
    ``status`` ``"designed"``; ``message`` gives the predicted worst tracker sigmas.
    """

    trackers_a: Array
    trackers_b_local: Array
    points: Array
    precision_a: NetworkPrecision
    precision_b: NetworkPrecision

    def summary(self) -> dict[str, float]:
        return {
            "worst_tracker_sigma_a_mm": self.precision_a.worst_tracker_sigma,
            "worst_tracker_sigma_b_mm": self.precision_b.worst_tracker_sigma,
            "point_rms_datum_free_a_mm": self.precision_a.point_rms_datum_free,
            "point_rms_datum_free_b_mm": self.precision_b.point_rms_datum_free,
        }

    @property
    def success(self) -> bool:
        return True

    @property
    def status(self) -> str:
        return "designed"

    @property
    def message(self) -> str:
        a, b = self.precision_a.worst_tracker_sigma, self.precision_b.worst_tracker_sigma
        return f"predicted worst tracker sigma {a * 1e3:.1f} um (A), {b * 1e3:.1f} um (B)"


def design_layout(
    *,
    n_points: int = 50,
    sigma_mm: float = 0.005,
    point_rms_bound_mm: float = POINT_RMS_BOUND_MM,
    grid_mm: float = 500.0,
    rounds: int = 3,
    seed: int = 0,
    maxiter: int = 300,
    popsize: int = 20,
    round_to_mm: float = 10.0,
) -> LayoutDesign:
    """Choose both stations' trackers and the common points from the predicted covariance (no truth).

    Criterion: the **predicted worst tracker standard deviation** (largest ``sqrt(trace)`` of the
    trackers' 3x3 covariances in their gauge, :func:`~aimmcal.metrology.multilateration.network_precision`)
    at ``sigma_mm`` readings, every tracker reading every point. Alternating, ``rounds`` times, then
    the trackers once more:

    * *trackers* (per station, 6 gauge coordinates ``X2, X3, Y3, X4, Y4, Z4``; B's placed in the hall
      by eq. (14)): minimise the station's worst tracker sigma with ``scipy.optimize.differential_evolution``
      (seeded), subject to the layout rules (:func:`layout_problems`) and to the constraint that the
      station's datum-free rms point sigma stays <= ``point_rms_bound_mm``. Without that constraint the
      optimum huddles the four trackers at one corner of the volume: their own positions are then
      precise in their gauge, but the points, which are what the network is for, become 2-3x worse;
    * *points*: exchange algorithm (Fedorov-style) on a ``grid_mm`` grid of the common volume: swap
      planned points for grid nodes while the larger of the two stations' worst tracker sigma
      decreases (the reduced normal matrix is a sum over points, so each swap is a rank update).

    Each station's search starts from the documented layout (:data:`TRACKERS_A`,
    :data:`TRACKERS_B_LOCAL`, a member of the first population), so even a short search returns a
    layout that obeys the rules. Trackers are rounded to ``round_to_mm`` (rules enforced with that
    margin). Takes a few minutes.
    """
    T_ab = paper_T_a_b()
    T_ba = invert(T_ab)
    rng = np.random.default_rng(seed)
    axes = [np.arange(lo, hi + 1e-9, grid_mm) for lo, hi in zip(COMMON_MIN, COMMON_MAX, strict=True)]
    cand = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    if cand.shape[0] < n_points:
        raise DataError(f"grid of {cand.shape[0]} nodes cannot hold {n_points} points", source="design_layout")
    sel = rng.choice(cand.shape[0], n_points, replace=False)
    search = _TrackerSearch(sigma_mm, point_rms_bound_mm, 0.5 * np.sqrt(3.0) * round_to_mm, maxiter, popsize)
    # the documented layout seeds each station's population (scipy keeps x0 in it), so the best member
    # obeys the rules even after a few generations; with x0 None a short search could end infeasible
    va, vb = (S[[1, 2, 2, 3, 3, 3], [0, 0, 1, 0, 1, 2]] for S in (TRACKERS_A, TRACKERS_B_LOCAL))
    for r in range(rounds + 1):
        va = search.trackers(np.eye(4), cand[sel], None, va, rng)
        vb = search.trackers(T_ab, cand[sel], 0, vb, rng)
        if r < rounds:
            sel = _exchange_points(_gauge_layout(va), _gauge_layout(vb), sel, cand, T_ba, sigma_mm, rng)
    SA = _gauge_layout(np.round(va / round_to_mm) * round_to_mm)
    SB = _gauge_layout(np.round(vb / round_to_mm) * round_to_mm)
    P = cand[np.sort(sel)]
    return LayoutDesign(SA, SB, P, network_precision(SA, P, sigma_mm), network_precision(SB, apply(T_ba, P), sigma_mm))


#: Bounds of the gauge coordinates ``(X2, X3, Y3, X4, Y4, Z4)`` in :func:`design_layout`'s search (mm).
_GAUGE_BOUNDS = [
    (100.0, 12000.0),
    (-12000.0, 12000.0),
    (100.0, 12000.0),
    (-12000.0, 12000.0),
    (-12000.0, 12000.0),
    (100.0, 12000.0),
]


def _layout_objective(
    v: Array, T: Array, P_local: Array, exempt: int | None, margin: float, sigma_mm: float, point_rms_bound_mm: float
) -> float:
    """Worst tracker sigma of gauge layout ``v`` plus the excess of the point rms over its bound; above 1 for a broken rule."""
    S = _gauge_layout(v)
    bad = _rule_violations(apply(T, S), margin=margin, height_exempt=exempt).sum()
    bad += 1e4 * max(MIN_PLANARITY - _planarity(S), 0.0)
    if bad > 0:
        return 1.0 + 1e-4 * bad
    try:
        pr = network_precision(S, P_local, sigma_mm)
    except Exception:  # singular geometry: as bad as a broken rule
        return 1.0
    return pr.worst_tracker_sigma + 10.0 * max(pr.point_rms_datum_free - point_rms_bound_mm, 0.0)


@dataclass(frozen=True)
class _TrackerSearch:
    """The settings of :func:`design_layout`'s tracker search (one station at a time)."""

    sigma_mm: float
    point_rms_bound_mm: float
    margin: float
    maxiter: int
    popsize: int

    def trackers(self, T: Array, P_world: Array, exempt: int | None, x0: Array | None, rng: np.random.Generator) -> Array:
        """The station's gauge coordinates minimising :func:`_layout_objective` (``differential_evolution``, from ``x0``)."""
        from scipy.optimize import differential_evolution

        P_local = apply(invert(T), P_world)
        res = differential_evolution(
            _layout_objective,
            _GAUGE_BOUNDS,
            args=(T, P_local, exempt, self.margin, self.sigma_mm, self.point_rms_bound_mm),
            seed=int(rng.integers(2**31)),
            maxiter=self.maxiter,
            popsize=self.popsize,
            tol=1e-9,
            polish=True,
            x0=x0,
        )
        if res.fun >= 1.0:  # every member broke a rule (cannot happen from a feasible x0; kept as a guard)
            raise IdentificationError(
                f"design_layout: no tracker layout obeying the rules after {self.maxiter} generations; raise maxiter or popsize"
            )
        return res.x


def _worst_sigma(IA: Array, IB: Array) -> Array:
    """The larger of the two stations' worst tracker sigma from their reduced information matrices."""
    return np.maximum(_tracker_sigma_from_information(IA, 4).max(-1), _tracker_sigma_from_information(IB, 4).max(-1))


def _exchange_points(
    SA: Array, SB: Array, sel: Array, cand: Array, T_ba: Array, sigma_mm: float, rng: np.random.Generator
) -> Array:
    """Fedorov-style exchange: swap planned points (``cand[sel]``) for grid nodes while :func:`_worst_sigma` decreases."""
    full = np.full((4, cand.shape[0]), sigma_mm)
    MA = _reduced_information(SA, cand, full)[0]
    MB = _reduced_information(SB, apply(T_ba, cand), full)[0]
    sel = sel.copy()
    IA, IB = MA[sel].sum(axis=0), MB[sel].sum(axis=0)
    best = float(_worst_sigma(IA, IB))
    for _ in range(50):
        improved = False
        for pos in rng.permutation(sel.size):
            ia, ib = IA - MA[sel[pos]], IB - MB[sel[pos]]
            with np.errstate(all="ignore"):
                try:
                    c = _worst_sigma(ia[None] + MA, ib[None] + MB)
                except np.linalg.LinAlgError:
                    continue
            c = np.where(np.isfinite(c), c, np.inf)
            c[sel] = np.inf
            j = int(np.argmin(c))
            if c[j] < best * (1 - 1e-9):
                sel[pos], IA, IB, best, improved = j, ia + MA[j], ib + MB[j], float(c[j]), True
        if not improved:
            break
    return sel


def paper_layout(rng: np.random.Generator, n_points: int = 50, *, points: str = "planned") -> tuple[Array, Array, Array]:
    """True trackers of A and B and the common points, all in A's frame (mm).

    ``points="planned"``: the :data:`PLANNED_POINTS` in random order (cycled if ``n_points > 50``),
    each placed within ``+-PLACEMENT_MM`` per axis of its planned position (clipped to the common
    volume); ``"uniform"``: uniformly random in the common volume.

    Returns
    -------
    trackers_a : (4, 3), trackers_b : (4, 3), points : (n_points, 3)
    """
    trackers_b = apply(paper_T_a_b(), TRACKERS_B_LOCAL)
    if points == "planned":
        k = PLANNED_POINTS.shape[0]
        idx = np.concatenate([rng.permutation(k) for _ in range(-(-n_points // k))])[:n_points]
        jitter = rng.uniform(-PLACEMENT_MM, PLACEMENT_MM, (n_points, 3))
        pts = np.clip(PLANNED_POINTS[idx] + jitter, COMMON_MIN, COMMON_MAX)
    elif points == "uniform":
        pts = rng.uniform(COMMON_MIN, COMMON_MAX, (n_points, 3))
    else:
        raise DataError(f"points must be 'planned' or 'uniform', got {points!r}", source="paper_layout")
    everything = np.vstack([TRACKERS_A, trackers_b, pts])
    if (everything < HALL_MIN).any() or (everything > HALL_MAX).any():  # pragma: no cover - layout constant
        raise DataError("layout leaves the 10 m hall", source="paper_layout")
    return TRACKERS_A.copy(), trackers_b, pts


@dataclass(frozen=True)
class NetworkExperiment(Result):
    """Everything the VI.A experiment measured (mm, degrees where named ``_deg``).

    The experiment raises when a step fails, so ``success`` is True and ``status`` ``"ok"``;
    ``message`` gives the validation error of B in A.
    """

    seed: int
    distance_noise_um: float
    points: str
    point_ids: tuple[str, ...]
    register_ids: tuple[str, ...]
    validate_ids: tuple[str, ...]
    errors_ref_a: Array
    errors_ref_b: Array
    errors_symmetric: Array
    transfer_ref_a: StationTransfer
    T_a_b_true: Array
    transform_error_mm: float
    transform_error_origin_mm: float
    transform_error_deg: float
    transform_predicted_mm: float
    readings_a: DistanceReadings
    readings_b: DistanceReadings
    solution_a: NetworkSolution
    solution_b: NetworkSolution
    tracker_error_a_mm: float
    tracker_error_b_mm: float
    tracker_predicted_a_mm: float
    tracker_predicted_b_mm: float
    network_point_error_mm: float
    single_tracker_errors: Array
    igps_errors: Array
    single_tracker_spec: TrackerSpec
    igps_spec: TrackerSpec

    def summary(self) -> dict[str, float | int | str]:
        """JSON-ready numbers."""
        return {
            "seed": self.seed,
            "distance_noise_um": self.distance_noise_um,
            "points": self.points,
            "n_common_points": len(self.point_ids),
            "n_register": len(self.register_ids),
            "n_validate": len(self.validate_ids),
            "validation_mean_mm_ref_a": float(self.errors_ref_a.mean()),
            "validation_mean_mm_ref_b": float(self.errors_ref_b.mean()),
            "validation_max_mm_ref_a": float(self.errors_ref_a.max()),
            "validation_max_mm_ref_b": float(self.errors_ref_b.max()),
            "validation_mean_mm_symmetric": float(self.errors_symmetric.mean()),
            "transform_error_mm": self.transform_error_mm,
            "transform_error_origin_mm": self.transform_error_origin_mm,
            "transform_error_deg": self.transform_error_deg,
            "transform_predicted_mm": self.transform_predicted_mm,
            "tracker_error_a_mm": self.tracker_error_a_mm,
            "tracker_error_b_mm": self.tracker_error_b_mm,
            "tracker_predicted_a_mm": self.tracker_predicted_a_mm,
            "tracker_predicted_b_mm": self.tracker_predicted_b_mm,
            "network_point_error_mm": self.network_point_error_mm,
            "sigma0_a": self.solution_a.sigma0,
            "sigma0_b": self.solution_b.sigma0,
            "single_tracker_mean_mm": float(self.single_tracker_errors.mean()),
            "single_tracker_max_mm": float(self.single_tracker_errors.max()),
            "igps_mean_mm": float(self.igps_errors.mean()),
            "igps_max_mm": float(self.igps_errors.max()),
            "single_tracker_spec": self.single_tracker_spec.name,
            "igps_spec": self.igps_spec.name,
        }

    @property
    def success(self) -> bool:
        return True

    @property
    def status(self) -> str:
        return "ok"

    @property
    def message(self) -> str:
        return f"validation error of B in A: mean {self.errors_ref_a.mean() * 1e3:.1f} um over {len(self.validate_ids)} points"


def run_network_experiment(
    *,
    seed: int = 0,
    distance_noise_um: float = 5.0,
    n_points: int = 50,
    n_register: int = 25,
    single_tracker: TrackerSpec = AT960,
    igps: TrackerSpec = IGPS,
    points: str = "planned",
) -> NetworkExperiment:
    """Run the VI.A experiment once.

    Parameters
    ----------
    seed : int
        Seeds the one ``numpy.random.Generator`` used for layout and all readings.
    distance_noise_um : float
        Interferometer distance noise, 1 sigma (um).
    n_points, n_register : int
        Common points, and how many of them register (the rest validate).
    single_tracker, igps : TrackerSpec
        Specifications for the comparison measurements.
    points : {"planned", "uniform"}
        Common points at the planned positions (:data:`PLANNED_POINTS`, placed within
        ``+-PLACEMENT_MM``, random order, so a random register/validate split) or uniformly random
        in the common volume (see :func:`paper_layout`).
    """
    if not (np.isfinite(distance_noise_um) and distance_noise_um > 0):
        raise DataError(f"must be > 0, got {distance_noise_um}", source="distance_noise_um")
    if not 3 <= n_register <= n_points - 1:
        raise DataError(f"need 3 <= n_register < n_points, got {n_register} of {n_points}", source="n_register")
    rng = np.random.default_rng(seed)
    SA, SB, P = paper_layout(rng, n_points, points=points)
    ids = tuple(f"P{i + 1:02d}" for i in range(n_points))
    sigma = distance_noise_um * 1e-3
    readings_a = simulate_distance_readings(SA, P, sigma, rng, point_ids=ids)
    readings_b = simulate_distance_readings(SB, P, sigma, rng, point_ids=ids)
    sol_a, sol_b = self_calibrate(readings_a), self_calibrate(readings_b)
    reg, val = ids[:n_register], ids[n_register:]
    transfers = _transfers(sol_a, sol_b, reg, val)
    # Scoring against truth. The true T_A_B is between the *true* gauge frames.
    P_val = P[n_register:]
    # Comparison: one tracker with angles at A's S1 (axes of A), and an iGPS-like system.
    single = np.linalg.norm(measure_with_angles(single_tracker, P_val - SA[0], rng) + SA[0] - P_val, axis=1)
    ig = np.linalg.norm(measure_with_angles(igps, P_val - SA[0], rng) + SA[0] - P_val, axis=1)
    return NetworkExperiment(
        seed=seed,
        distance_noise_um=float(distance_noise_um),
        points=points,
        point_ids=ids,
        register_ids=reg,
        validate_ids=val,
        **transfers,
        T_a_b_true=paper_T_a_b(),
        **_transform_scores(transfers["transfer_ref_a"], P_val),
        readings_a=readings_a,
        readings_b=readings_b,
        solution_a=sol_a,
        solution_b=sol_b,
        **_tracker_scores(sol_a, sol_b, SA, SB),
        network_point_error_mm=float(np.linalg.norm(sol_a.point_positions - P, axis=1).mean()),
        single_tracker_errors=single,
        igps_errors=ig,
        single_tracker_spec=single_tracker,
        igps_spec=igps,
    )


def _transfers(sol_a: NetworkSolution, sol_b: NetworkSolution, reg: tuple[str, ...], val: tuple[str, ...]) -> dict[str, Any]:
    """B registered to A on the points ``reg`` (eq. 6; A as exact reference, B as exact reference, symmetric),
    and each transfer's position errors of the validation points ``val`` (mm)."""
    A, B = network_point_set(sol_a, "A"), network_point_set(sol_b, "B")
    Ca, Cb = sol_a.joint_point_covariance_factors(reg), sol_b.joint_point_covariance_factors(reg)
    tr_a = station_transfer(A, B, ids=reg, reference_exact=True, joint_covariance_a=Ca, joint_covariance_b=Cb)
    tr_b = station_transfer(B, A, ids=reg, reference_exact=True)
    tr_s = station_transfer(A, B, ids=reg)
    return {
        "errors_ref_a": np.linalg.norm(transfer_errors(tr_a.T_a_b, A, B, val), axis=1),
        "errors_ref_b": np.linalg.norm(transfer_errors(tr_b.T_a_b, B, A, val), axis=1),
        "errors_symmetric": np.linalg.norm(transfer_errors(tr_s.T_a_b, A, B, val), axis=1),
        "transfer_ref_a": tr_a,
    }


def _transform_scores(tr_a: StationTransfer, P_val: Array) -> dict[str, float]:
    """The estimated ``T_A_B`` against the true one: mean displacement of the validation points, origin, angle; predicted."""
    T_true = paper_T_a_b()
    D = tr_a.T_a_b @ invert(T_true)
    disp = np.linalg.norm(apply(D, P_val) - P_val, axis=1)
    J = tr_a.pose.point_jacobian(apply(invert(tr_a.T_a_b), P_val))
    pred = np.sqrt(np.einsum("nij,jk,nik->n", J, tr_a.pose.covariance, J))
    return {
        "transform_error_mm": float(disp.mean()),
        "transform_error_origin_mm": float(np.linalg.norm(tr_a.T_a_b[:3, 3] - T_true[:3, 3])),
        "transform_error_deg": float(np.rad2deg(rotation_angle(D[:3, :3]))),
        "transform_predicted_mm": float(pred.mean()),
    }


def _tracker_scores(sol_a: NetworkSolution, sol_b: NetworkSolution, SA: Array, SB: Array) -> dict[str, float]:
    """Largest tracker position error of each self-calibration (in its true gauge) and its predicted sigma (mm)."""
    T_true = paper_T_a_b()
    return {
        "tracker_error_a_mm": float(np.linalg.norm(sol_a.tracker_positions - SA, axis=1).max()),
        "tracker_error_b_mm": float(np.linalg.norm(sol_b.tracker_positions - apply(invert(T_true), SB), axis=1).max()),
        "tracker_predicted_a_mm": float(np.sqrt(np.einsum("mii->m", sol_a.tracker_position_covariances())).max()),
        "tracker_predicted_b_mm": float(np.sqrt(np.einsum("mii->m", sol_b.tracker_position_covariances())).max()),
    }


def plot_network_experiment(exp: NetworkExperiment, path: str) -> None:
    """A Fig.-12-like plot: absolute position error of the validation points per reference frame,
    with the single-tracker and iGPS-like errors for comparison (PNG, written atomically)."""
    import io

    import matplotlib.pyplot as plt

    from aimmcal.io.atomic import atomic_write_bytes

    x = np.arange(1, len(exp.validate_ids) + 1)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 7), constrained_layout=True)
    ax1.plot(x, exp.errors_ref_a * 1e3, "o-", label=f"B in A (mean {exp.errors_ref_a.mean() * 1e3:.1f} µm)")
    ax1.plot(x, exp.errors_ref_b * 1e3, "s-", label=f"A in B (mean {exp.errors_ref_b.mean() * 1e3:.1f} µm)")
    ax1.set_ylabel("absolute position error (µm)")
    ax1.set_title(f"Common points, station transfer validation (σ_d = {exp.distance_noise_um:g} µm, seed {exp.seed})")
    ax1.legend()
    ax1.grid(alpha=0.3)
    ax2.semilogy(x, exp.errors_ref_a * 1e3, "o-", label="multilateration network (B in A)")
    ax2.semilogy(x, exp.single_tracker_errors * 1e3, "^-", label=exp.single_tracker_spec.name + " (angles)")
    ax2.semilogy(x, exp.igps_errors * 1e3, "v-", label=exp.igps_spec.name)
    ax2.set_xlabel("validation point")
    ax2.set_ylabel("error (µm)")
    ax2.set_ylim(top=ax2.get_ylim()[1] * 4)
    ax2.legend(loc="upper center", ncol=3, fontsize=8)
    ax2.grid(alpha=0.3, which="both")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
