"""Uncertainty of the whole base-station chain (paper VI.A closing paragraph) by Monte Carlo.

network distances -> self-calibration (eqs. 4-5) -> the station's 3 SMRs in the world ->
``T_world_station`` -> laser displacement readings -> sphere centres -> ``T_station_target`` ->
TCP in the world. Every trial draws fresh tracker and sensor noise and a fresh target pose within
the guidance tolerance; the estimators see only readings. The paper infers "< 0.1 mm".

Layout: station A's trackers of :mod:`aimmcal.experiments.network` (the world is A's gauge frame),
its 50 planned common points (placed within +-0.1 m, fresh per trial) plus the 3 SMRs, one base
station of :func:`aimmcal.metrology.base_station.design_base_station` standing in the hall.

Sphere centres are scored twice: the free fit of each sphere from its own three sensors
(``SphereFit``, exactly determined) and the centres adjusted to the known target layout
(``TargetPose.centres``, all readings together), each with its predicted 3D sigma
(``sqrt(trace)`` of the covariance).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aimmcal.errors import DataError
from aimmcal.experiments.network import TRACKERS_A, paper_layout
from aimmcal.metrology.base_station import (
    BaseStation,
    SphereTarget,
    certified_station,
    certified_target,
    design_base_station,
    measurable,
    measure_tcp,
)
from aimmcal.metrology.network import calibrate_network
from aimmcal.metrology.tracker import TrackerErrors
from aimmcal.result import Result
from aimmcal.simulation.stations import as_built_station, as_built_target, simulate_sensor_readings
from aimmcal.simulation.trackers import simulate_distance_readings
from aimmcal.transforms import Array, apply, from_xyz_euler

__all__ = ["BaseStationExperiment", "run_base_station_experiment"]


def _centre_stats(name: str, errors: Array, predicted: Array) -> dict[str, float]:
    """rms, percentiles and max of 3D centre errors, and the mean predicted 3D sigma (mm)."""
    return {
        f"{name}_error_rms_mm": float(np.sqrt((errors**2).mean())),
        f"{name}_error_p99_mm": float(np.quantile(errors, 0.99)),
        f"{name}_error_p999_mm": float(np.quantile(errors, 0.999)),
        f"{name}_error_max_mm": float(errors.max()),
        f"{name}_predicted_sigma3d_mm": float(predicted.mean()),
    }


#: True pose of the base station in the world (A's gauge frame): on a pedestal in the hall.
T_WORLD_STATION_TRUE = from_xyz_euler([3500.0, 4500.0, -1200.0], np.deg2rad([0.0, 0.0, 30.0]))


@dataclass(frozen=True)
class BaseStationExperiment(Result):
    """Monte Carlo results (mm); ``contribution_*`` are variances' shares of the 3D TCP error.

    The experiment raises when a trial is not measurable, so ``success`` is True and ``status``
    ``"ok"``; ``message`` gives the TCP error.
    """

    seed: int
    trials: int
    distance_noise_um: float
    sensor_noise_um: float
    tcp_errors: Array
    tcp_predicted_sigma3d: Array
    station_term_errors: Array
    reading_term_errors: Array
    predicted_station_var: float
    predicted_reading_var: float
    sphere_centre_errors: Array
    sphere_centre_predicted: Array
    adjusted_centre_errors: Array
    adjusted_centre_predicted: Array
    station: BaseStation
    target: SphereTarget
    #: Mean of ``e^T C^-1 e`` over the trials (3 when the TCP covariance is honest).
    normalized_error_mean: float = float("nan")
    #: Mean predicted variance (mm^2) of the certificate terms (station + target geometry).
    predicted_geometry_var: float = 0.0

    @property
    def success(self) -> bool:
        return True

    @property
    def status(self) -> str:
        return "ok"

    @property
    def message(self) -> str:
        return f"TCP error mean {self.tcp_errors.mean():.4f} mm, max {self.tcp_errors.max():.4f} mm over {self.trials} trials"

    def summary(self) -> dict[str, float | int | str]:
        e = self.tcp_errors
        tot = self.predicted_station_var + self.predicted_reading_var
        dom = "station_pose" if self.predicted_station_var >= self.predicted_reading_var else "sensor_readings"
        return {
            "seed": self.seed,
            "trials": self.trials,
            "distance_noise_um": self.distance_noise_um,
            "sensor_noise_um": self.sensor_noise_um,
            "tcp_error_mean_mm": float(e.mean()),
            "tcp_error_rms_mm": float(np.sqrt((e**2).mean())),
            "tcp_error_p95_mm": float(np.quantile(e, 0.95)),
            "tcp_error_max_mm": float(e.max()),
            "tcp_predicted_sigma3d_mm": float(self.tcp_predicted_sigma3d.mean()),
            "station_term_rms_mm": float(np.sqrt((self.station_term_errors**2).mean())),
            "reading_term_rms_mm": float(np.sqrt((self.reading_term_errors**2).mean())),
            "predicted_share_station_pose": float(self.predicted_station_var / tot),
            "predicted_share_sensor_readings": float(self.predicted_reading_var / tot),
            "dominant_term": dom,
            "sphere_centre_fits": int(self.sphere_centre_errors.size),
            **_centre_stats("sphere_centre", self.sphere_centre_errors, self.sphere_centre_predicted),
            **_centre_stats("adjusted_centre", self.adjusted_centre_errors, self.adjusted_centre_predicted),
            "below_0.1_mm": bool(e.max() < 0.1),
            "normalized_error_mean": float(self.normalized_error_mean),
            "predicted_geometry_sigma3d_mm": float(np.sqrt(self.predicted_geometry_var)),
        }


def run_base_station_experiment(
    *,
    seed: int = 0,
    trials: int = 200,
    distance_noise_um: float = 5.0,
    sensor_noise_um: float = 2.0,
    n_points: int = 50,
    guidance_mm: float = 2.0,
    guidance_deg: float = 0.5,
    tracker_errors: TrackerErrors | None = None,
    station_tolerance_mm: float = 0.0,
    target_tolerance_mm: float = 0.0,
    radius_tolerance_mm: float = 0.0,
) -> BaseStationExperiment:
    """Monte Carlo of the chain network -> station frame -> readings -> target pose -> TCP in world.

    Parameters
    ----------
    seed : int
    trials : int
    distance_noise_um, sensor_noise_um : float
        Tracker interferometer and displacement-sensor noise, 1 sigma (um).
    n_points : int
        Network points besides the SMRs.
    guidance_mm, guidance_deg : float
        The true target pose is the nominal one offset uniformly within +-these per axis (what
        the vision guidance leaves); every sampled pose is checked measurable.
    tracker_errors : TrackerErrors, optional
        Scale and SMR-centring/nest errors of the trackers (fresh per trial); the network then
        adds ``point_covariance()`` to the SMRs. The reading noise stays ``distance_noise_um``.
    station_tolerance_mm, target_tolerance_mm, radius_tolerance_mm : float
        Certificate tolerances: every trial measures with a fresh as-built station / target
        (:func:`~aimmcal.metrology.base_station.as_built_station`) while the estimator keeps the
        certified design and its uncertainty. Default 0 (exact geometry).
    """
    for v, name in ((distance_noise_um, "distance_noise_um"), (sensor_noise_um, "sensor_noise_um")):
        if not (np.isfinite(v) and v > 0):
            raise DataError(f"must be > 0, got {v}", source=name)
    if trials < 2:
        raise DataError(f"need >= 2 trials, got {trials}", source="trials")
    rng = np.random.default_rng(seed)
    station, target = design_base_station(sigma=sensor_noise_um * 1e-3)
    setup = _Setup(
        station=station,
        target=target,
        est_station=certified_station(station, station_tolerance_mm),
        est_target=certified_target(target, target_tolerance_mm, radius_tolerance_mm=radius_tolerance_mm),
        tracker_errors=tracker_errors,
        smr_covariance=None if tracker_errors is None else tracker_errors.point_covariance(),
        distance_sigma_mm=distance_noise_um * 1e-3,
        n_points=n_points,
        guidance_mm=guidance_mm,
        guidance_deg=guidance_deg,
        station_tolerance_mm=station_tolerance_mm,
        target_tolerance_mm=target_tolerance_mm,
        radius_tolerance_mm=radius_tolerance_mm,
    )
    runs = [_trial(setup, rng) for _ in range(trials)]
    return _experiment(setup, runs, seed=seed, distance_noise_um=distance_noise_um, sensor_noise_um=sensor_noise_um)


def _experiment(
    setup: _Setup, runs: list[_Trial], *, seed: int, distance_noise_um: float, sensor_noise_um: float
) -> BaseStationExperiment:
    """The trials' figures: per-trial arrays, and the predicted variances averaged over the trials (in their order)."""
    var_geo = var_st = var_rd = 0.0
    for t in runs:
        var_geo += t.trace_geometry / len(runs)
        var_st += t.trace_station / len(runs)
        var_rd += t.trace_readings / len(runs)
    return BaseStationExperiment(
        seed=seed,
        trials=len(runs),
        distance_noise_um=float(distance_noise_um),
        sensor_noise_um=float(sensor_noise_um),
        tcp_errors=np.array([t.tcp_error for t in runs]),
        tcp_predicted_sigma3d=np.array([t.predicted_sigma3d for t in runs]),
        station_term_errors=np.array([t.station_term_error for t in runs]),
        reading_term_errors=np.array([t.reading_term_error for t in runs]),
        predicted_station_var=float(var_st),
        predicted_reading_var=float(var_rd),
        sphere_centre_errors=np.array([e for t in runs for e in t.sphere_centre_errors]),
        sphere_centre_predicted=np.array([e for t in runs for e in t.sphere_centre_predicted]),
        adjusted_centre_errors=np.array([e for t in runs for e in t.adjusted_centre_errors]),
        adjusted_centre_predicted=np.array([e for t in runs for e in t.adjusted_centre_predicted]),
        station=setup.station,
        target=setup.target,
        normalized_error_mean=float(np.mean([t.normalized_error for t in runs])),
        predicted_geometry_var=float(var_geo),
    )


@dataclass(frozen=True)
class _Setup:
    """What every trial of :func:`run_base_station_experiment` shares (the design, the certificates, the options)."""

    station: BaseStation
    target: SphereTarget
    est_station: BaseStation
    est_target: SphereTarget
    tracker_errors: TrackerErrors | None
    smr_covariance: Array | None
    distance_sigma_mm: float
    n_points: int
    guidance_mm: float
    guidance_deg: float
    station_tolerance_mm: float
    target_tolerance_mm: float
    radius_tolerance_mm: float


@dataclass(frozen=True)
class _Trial:
    """One trial's errors against the truth (mm) and the traces of its predicted covariance terms (mm²)."""

    tcp_error: float
    normalized_error: float
    predicted_sigma3d: float
    station_term_error: float
    reading_term_error: float
    trace_geometry: float
    trace_station: float
    trace_readings: float
    sphere_centre_errors: Array
    sphere_centre_predicted: Array
    adjusted_centre_errors: Array
    adjusted_centre_predicted: Array


def _true_pose(setup: _Setup, rng: np.random.Generator) -> Array:
    """``T_station_target``: the nominal pose offset uniformly within the guidance tolerance, checked measurable."""
    g_mm, g_deg = setup.guidance_mm, setup.guidance_deg
    dT = from_xyz_euler(rng.uniform(-g_mm, g_mm, 3), np.deg2rad(rng.uniform(-g_deg, g_deg, 3)))
    T_st = dT @ setup.station.T_station_target_nominal
    if not measurable(setup.station, setup.target, T_st):  # pragma: no cover - tolerance chosen inside the volume
        raise DataError("guidance tolerance exceeds the measurable volume", source="guidance_mm")
    return T_st


def _as_built(setup: _Setup, rng: np.random.Generator) -> tuple[BaseStation, SphereTarget]:
    """The trial's true station and target: the design, or fresh as-built ones within the certificates' tolerances."""
    station, target = setup.station, setup.target
    true_station = station if setup.station_tolerance_mm == 0 else as_built_station(station, setup.station_tolerance_mm, rng)
    if setup.target_tolerance_mm == setup.radius_tolerance_mm == 0:
        return true_station, target
    return true_station, as_built_target(target, setup.target_tolerance_mm, rng, radius_tolerance_mm=setup.radius_tolerance_mm)


def _trial(setup: _Setup, rng: np.random.Generator) -> _Trial:
    """One trial: network -> station frame -> readings -> target pose -> TCP in the world, scored against the truth."""
    T_st = _true_pose(setup, rng)
    true_station, true_target = _as_built(setup, rng)
    ids = [f"P{i + 1:02d}" for i in range(setup.n_points)] + list(setup.station.smr_ids)
    allp = np.vstack([paper_layout(rng, setup.n_points)[2], apply(T_WORLD_STATION_TRUE, true_station.smr_positions)])
    readings = simulate_distance_readings(
        TRACKERS_A, allp, setup.distance_sigma_mm, rng, point_ids=ids, errors=setup.tracker_errors
    )
    T_ws = calibrate_network({"A": readings}, [setup.est_station], smr_point_covariance=setup.smr_covariance).T_world_station[
        setup.station.name
    ]
    m = measure_tcp(setup.est_station, setup.est_target, T_ws, simulate_sensor_readings(true_station, true_target, T_st, rng))
    if not m.success or m.p_world is None or m.covariance is None or m.target.pose is None:
        raise DataError(f"trial not measurable: {m.message}", source="run_base_station_experiment")
    if m.target.centres is None or m.target.centre_covariances is None:  # pragma: no cover - measurable
        raise DataError("measurable target without adjusted centres", source="run_base_station_experiment")
    p_tcp = setup.target.T_target_tcp[:3, 3]
    p_s_true = apply(T_st, p_tcp)
    p_w_true = apply(T_WORLD_STATION_TRUE, p_s_true)
    p_s_hat = apply(m.target.pose.T, p_tcp)
    centres_true = apply(T_st, true_target.centres)
    return _Trial(
        tcp_error=np.linalg.norm(m.p_world - p_w_true),
        normalized_error=float((m.p_world - p_w_true) @ np.linalg.solve(m.covariance, m.p_world - p_w_true)),
        predicted_sigma3d=np.sqrt(np.trace(m.covariance)),
        station_term_error=np.linalg.norm(apply(T_ws.T, p_s_true) - p_w_true),
        reading_term_error=np.linalg.norm(T_ws.T[:3, :3] @ (p_s_hat - p_s_true)),
        trace_geometry=np.trace(m.contributions["station_geometry"] + m.contributions["target_geometry"]),
        trace_station=np.trace(m.contributions["station_pose"]),
        trace_readings=np.trace(m.contributions["sensor_readings"]),
        sphere_centre_errors=np.linalg.norm(m.target.spheres.centres - centres_true, axis=1),
        sphere_centre_predicted=np.sqrt(np.einsum("nii->n", m.target.spheres.covariances)),
        adjusted_centre_errors=np.linalg.norm(m.target.centres - centres_true, axis=1),
        adjusted_centre_predicted=np.sqrt(np.einsum("nii->n", m.target.centre_covariances)),
    )
