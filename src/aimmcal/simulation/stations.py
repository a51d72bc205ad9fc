"""The as-built base stations and targets, and their simulated readings (the truth's side).

:func:`as_built_station` / :func:`as_built_target` draw the true geometry of a fixture within its
certificate tolerance (what a simulation measures with), while the estimator keeps the
certificate values and their uncertainty (:func:`aimmcal.metrology.station_model.certified_station`,
:func:`~aimmcal.metrology.station_model.certified_target`); :func:`grown_station` /
:func:`grown_target` scale a geometry by thermal expansion ``alpha dT`` about its own origin;
:func:`simulate_sensor_readings` is what the station's sensors report for a true target pose.
The figures behind the defaults are in ``docs/error-budget.md``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from aimmcal.errors import DataError
from aimmcal.metrology.station_model import (
    _OK,
    BaseStation,
    SensorReadings,
    SphereTarget,
    _check_tolerance,
    _direction_sigma,
    predict_readings,
)

__all__ = ["as_built_station", "as_built_target", "grown_station", "grown_target", "simulate_sensor_readings"]


def as_built_station(
    design: BaseStation,
    tolerance_mm: float,
    rng: np.random.Generator,
    *,
    direction_tolerance_rad: float | None = None,
    coverage_factor: float = 2.0,
) -> BaseStation:
    """The true station: the design (certificate) geometry off by a certificate tolerance.

    Each sensor origin and each SMR nest moves by a 3-D offset with every axis
    ``N(0, (tolerance_mm / k)^2)``; each beam direction turns by a small rotation whose vector has
    every axis ``N(0, (direction_tolerance_rad / k)^2)`` (default ``tolerance_mm / 100 mm``: the
    beam known to the tolerance over a 100 mm lever). Ranges, noise and ids are kept. A
    simulation reads with the returned station; the estimator keeps
    :func:`certified_station` ``(design, tolerance_mm)``.

    Parameters
    ----------
    design : BaseStation
        The certified geometry (station frame, mm).
    tolerance_mm : float
        Certificate tolerance of positions (mm), ``>= 0``; default figure
        :data:`STATION_TOLERANCE_MM`.
    rng : numpy.random.Generator
    direction_tolerance_rad : float, optional
    coverage_factor : float
        ``k``: sigma = tolerance / k (default 2).

    Returns
    -------
    BaseStation
        Same ids and ranges, certificate sigmas zero (it *is* the truth).
    """
    src = f"as_built_station {design.name}"
    _check_tolerance(tolerance_mm, "tolerance_mm", src)
    _check_tolerance(direction_tolerance_rad, "direction_tolerance_rad", src)
    if not coverage_factor > 0:
        raise DataError(f"coverage_factor must be > 0, got {coverage_factor}", source=src)
    so = tolerance_mm / coverage_factor
    su = _direction_sigma(tolerance_mm, direction_tolerance_rad, coverage_factor)
    k = design.origins.shape[0]
    origins = design.origins + rng.normal(0.0, 1.0, (k, 3)) * so
    R = Rotation.from_rotvec(rng.normal(0.0, 1.0, (k, 3)) * su).as_matrix()
    dirs = np.einsum("kij,kj->ki", R, design.directions)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    smr = design.smr_positions + rng.normal(0.0, 1.0, design.smr_positions.shape) * so
    return replace(design, origins=origins, directions=dirs, smr_positions=smr, certificate_sigma_mm=0.0, certificate_sigma_rad=0.0)


def as_built_target(
    design: SphereTarget,
    tolerance_mm: float,
    rng: np.random.Generator,
    *,
    radius_tolerance_mm: float = 0.0,
    coverage_factor: float = 2.0,
) -> SphereTarget:
    """The true sphere target: centres off by ``N(0, (tolerance_mm / k)^2)`` per axis, radii by
    ``N(0, (radius_tolerance_mm / k)^2)``; ``T_target_tcp`` kept (the tool is identified anyway).

    The estimator keeps :func:`certified_target` ``(design, tolerance_mm, radius_tolerance_mm=...)``.
    Default figures: :data:`TARGET_TOLERANCE_MM`, :data:`SPHERE_RADIUS_TOLERANCE_MM`.
    """
    _check_tolerance(tolerance_mm, "tolerance_mm", "as_built_target")
    _check_tolerance(radius_tolerance_mm, "radius_tolerance_mm", "as_built_target")
    if not coverage_factor > 0:
        raise DataError(f"coverage_factor must be > 0, got {coverage_factor}", source="as_built_target")
    q = design.centres.shape[0]
    c = design.centres + rng.normal(0.0, 1.0, (q, 3)) * tolerance_mm / coverage_factor
    r = design.radii + rng.normal(0.0, 1.0, q) * radius_tolerance_mm / coverage_factor
    return SphereTarget(c, r, design.T_target_tcp)


def _growth(alpha_per_K: float, delta_T_K: float, src: str) -> float:
    if not (np.isfinite(alpha_per_K) and np.isfinite(delta_T_K)):
        raise DataError(f"alpha_per_K and delta_T_K must be finite, got {alpha_per_K}, {delta_T_K}", source=src)
    f = 1.0 + alpha_per_K * delta_T_K
    if not f > 0:
        raise DataError(f"1 + alpha dT must be > 0, got {f}", source=src)
    return f


def grown_station(station: BaseStation, alpha_per_K: float, delta_T_K: float) -> BaseStation:
    """The station after a uniform temperature change: every position scaled by ``1 + alpha dT``
    about the station origin (sensor origins, SMR nests, the nominal target position); beam
    directions, ranges and noise unchanged (a uniform expansion keeps the angles).

    >>> from aimmcal.metrology.station_model import EXPANSION_PER_K, design_base_station
    >>> st, _ = design_base_station()
    >>> g = grown_station(st, EXPANSION_PER_K["aluminium"], 2.0)
    >>> round(float(np.linalg.norm(g.smr_positions[0] - st.smr_positions[0]) * 1000), 3)  # um
    5.539
    """
    f = _growth(alpha_per_K, delta_T_K, f"grown_station {station.name}")
    T = station.T_station_target_nominal.copy()
    T[:3, 3] *= f
    return replace(station, origins=station.origins * f, smr_positions=station.smr_positions * f, T_station_target_nominal=T)


def grown_target(
    target: SphereTarget, alpha_per_K: float, delta_T_K: float, *, sphere_alpha_per_K: float | None = None
) -> SphereTarget:
    """The target after a uniform temperature change: sphere centres and the TCP position scaled
    by ``1 + alpha dT`` about the target origin (the plate's material), radii by
    ``1 + sphere_alpha dT`` (the spheres' material; default: the same ``alpha``)."""
    f = _growth(alpha_per_K, delta_T_K, "grown_target")
    fr = f if sphere_alpha_per_K is None else _growth(sphere_alpha_per_K, delta_T_K, "grown_target")
    T = target.T_target_tcp.copy()
    T[:3, 3] *= f
    return replace(target, centres=target.centres * f, radii=target.radii * fr, T_target_tcp=T)


def simulate_sensor_readings(
    station: BaseStation, target: SphereTarget, T_station_target: ArrayLike, rng: np.random.Generator
) -> SensorReadings:
    """Readings the station would report for a true target pose: noise ``N(0, sigma)`` on each
    in-range reading; sensors that cannot read (miss, grazing, range, blocked) report invalid."""
    s, status = predict_readings(station, target, T_station_target)
    if s.ndim != 1:
        raise DataError("simulate one pose at a time", source="simulate_sensor_readings")
    ok = status == _OK
    d = np.where(ok, s + rng.normal(0.0, 1.0, s.shape) * station.sigma, np.nan)
    return SensorReadings(station.name, station.sensor_ids, d, ok)
