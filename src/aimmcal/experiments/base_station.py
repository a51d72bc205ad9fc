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
class BaseStationExperiment:
    """Monte Carlo results (mm); ``contribution_*`` are variances' shares of the 3D TCP error."""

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
    est_station = certified_station(station, station_tolerance_mm)
    est_target = certified_target(target, target_tolerance_mm, radius_tolerance_mm=radius_tolerance_mm)
    smr_cov = None if tracker_errors is None else tracker_errors.point_covariance()
    z, var_geo = [], 0.0
    ids = [f"P{i + 1:02d}" for i in range(n_points)] + list(station.smr_ids)
    p_tcp = target.T_target_tcp[:3, 3]
    tcp_err, pred, st_err, rd_err, sc_err, sc_pred, ac_err, ac_pred = [], [], [], [], [], [], [], []
    var_st = var_rd = 0.0
    for _ in range(trials):
        dT = from_xyz_euler(rng.uniform(-guidance_mm, guidance_mm, 3), np.deg2rad(rng.uniform(-guidance_deg, guidance_deg, 3)))
        T_st = dT @ station.T_station_target_nominal
        if not measurable(station, target, T_st):  # pragma: no cover - tolerance chosen inside the volume
            raise DataError("guidance tolerance exceeds the measurable volume", source="guidance_mm")
        true_station = station if station_tolerance_mm == 0 else as_built_station(station, station_tolerance_mm, rng)
        true_target = (
            target
            if target_tolerance_mm == radius_tolerance_mm == 0
            else as_built_target(target, target_tolerance_mm, rng, radius_tolerance_mm=radius_tolerance_mm)
        )
        smr_world = apply(T_WORLD_STATION_TRUE, true_station.smr_positions)
        allp = np.vstack([paper_layout(rng, n_points)[2], smr_world])
        obs = {
            "A": simulate_distance_readings(TRACKERS_A, allp, distance_noise_um * 1e-3, rng, point_ids=ids, errors=tracker_errors)
        }
        cal = calibrate_network(obs, [est_station], smr_point_covariance=smr_cov)
        T_ws = cal.T_world_station[station.name]
        readings = simulate_sensor_readings(true_station, true_target, T_st, rng)
        m = measure_tcp(est_station, est_target, T_ws, readings)
        if not m.success or m.p_world is None or m.covariance is None or m.target.pose is None:
            raise DataError(f"trial not measurable: {m.message}", source="run_base_station_experiment")
        p_s_true = apply(T_st, p_tcp)
        p_w_true = apply(T_WORLD_STATION_TRUE, p_s_true)
        p_s_hat = apply(m.target.pose.T, p_tcp)
        tcp_err.append(np.linalg.norm(m.p_world - p_w_true))
        z.append(float((m.p_world - p_w_true) @ np.linalg.solve(m.covariance, m.p_world - p_w_true)))
        var_geo += np.trace(m.contributions["station_geometry"] + m.contributions["target_geometry"]) / trials
        st_err.append(np.linalg.norm(apply(T_ws.T, p_s_true) - p_w_true))
        rd_err.append(np.linalg.norm(T_ws.T[:3, :3] @ (p_s_hat - p_s_true)))
        pred.append(np.sqrt(np.trace(m.covariance)))
        var_st += np.trace(m.contributions["station_pose"]) / trials
        var_rd += np.trace(m.contributions["sensor_readings"]) / trials
        centres_true = apply(T_st, true_target.centres)
        sc_err.extend(np.linalg.norm(m.target.spheres.centres - centres_true, axis=1))
        sc_pred.extend(np.sqrt(np.einsum("nii->n", m.target.spheres.covariances)))
        if m.target.centres is None or m.target.centre_covariances is None:  # pragma: no cover - measurable
            raise DataError("measurable target without adjusted centres", source="run_base_station_experiment")
        ac_err.extend(np.linalg.norm(m.target.centres - centres_true, axis=1))
        ac_pred.extend(np.sqrt(np.einsum("nii->n", m.target.centre_covariances)))
    return BaseStationExperiment(
        seed=seed,
        trials=trials,
        distance_noise_um=float(distance_noise_um),
        sensor_noise_um=float(sensor_noise_um),
        tcp_errors=np.array(tcp_err),
        tcp_predicted_sigma3d=np.array(pred),
        station_term_errors=np.array(st_err),
        reading_term_errors=np.array(rd_err),
        predicted_station_var=float(var_st),
        predicted_reading_var=float(var_rd),
        sphere_centre_errors=np.array(sc_err),
        sphere_centre_predicted=np.array(sc_pred),
        adjusted_centre_errors=np.array(ac_err),
        adjusted_centre_predicted=np.array(ac_pred),
        station=station,
        target=target,
        normalized_error_mean=float(np.mean(z)),
        predicted_geometry_var=float(var_geo),
    )
