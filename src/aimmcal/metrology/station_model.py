"""The physical base station (paper IV.A-B, Fig. 4): design, certified geometry, measurability, readings.

A base station is a precisely machined fixture with measuring *units*; each unit holds three
laser displacement sensors (LDS) 120 degrees apart on a circle, tilted so that their beams
converge on one ceramic sphere of the *target* (a group of spheres of known radius and layout
mounted on the robot flange). Every sensor is a known ray ``o + s u`` in the station frame
(emission point ``o``, unit direction ``u``) with a measuring range ``[range_min, range_max]``
and a noise ``sigma``; it reads the distance ``s`` along its beam to the first sphere surface it
hits.

A reading can fail physically (beam misses the sphere, grazing incidence, distance outside the
range, beam blocked by another sphere): such a sensor reports *out of range*; it is never turned
into a number. :func:`measurable` predicts this for a target pose (used to decide when the vision
guidance is done), :func:`measurable_volume` describes how far from the nominal measuring pose
the target may be.

The real fixture differs from its design: the estimator keeps the certificate values and their
uncertainty (:func:`certified_station`, :func:`certified_target`). Drawing the true geometry
within the tolerance, its thermal growth and simulated readings are the simulation's
(:mod:`aimmcal.simulation.stations`: ``as_built_*``, ``grown_*``, ``simulate_sensor_readings``).
The figures behind the defaults are in ``docs/error-budget.md``.

The estimation from readings (sphere centres, target pose, TCP in the world) is in
:mod:`aimmcal.metrology.base_station`, which re-exports everything here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from aimmcal.errors import DataError
from aimmcal.result import Result
from aimmcal.transforms import Array, apply, check_transform, translation

__all__ = [
    "EXPANSION_PER_K",
    "LDS_SIGMA_MM",
    "SPHERE_RADIUS_TOLERANCE_MM",
    "STATION_TOLERANCE_MM",
    "TARGET_TOLERANCE_MM",
    "BaseStation",
    "Measurability",
    "MeasurableVolume",
    "SensorReadings",
    "SphereTarget",
    "certified_station",
    "certified_target",
    "design_base_station",
    "measurable",
    "measurable_mask",
    "measurable_volume",
    "predict_readings",
]

#: Laser displacement sensor noise, 1 sigma (mm): the paper's "10 um within the full range"
#: (Keyence IL) read as an expanded uncertainty, k = 2.
LDS_SIGMA_MM = 0.005

#: Certificate tolerance of a station's sensor beams and SMR nests (mm; sigma = tolerance / 2).
STATION_TOLERANCE_MM = 0.010

#: Certificate tolerance of the target's sphere centres (mm; CMM, sigma = tolerance / 2).
TARGET_TOLERANCE_MM = 0.005

#: Tolerance of a certified ceramic sphere radius (mm; sigma = tolerance / 2).
SPHERE_RADIUS_TOLERANCE_MM = 0.001

#: Linear thermal expansion coefficients (1/K) near 20 degC.
EXPANSION_PER_K = {
    "steel": 11.5e-6,
    "cast_iron": 10.5e-6,
    "aluminium": 23.0e-6,
    "invar": 1.2e-6,
    "granite": 7.0e-6,
    "silicon_nitride": 3.2e-6,
    "alumina": 7.5e-6,
    "zirconia": 10.5e-6,
}


def _check_sigma(v: float, name: str, src: str) -> None:
    if not (np.isfinite(v) and v >= 0):
        raise DataError(f"{name} must be finite and >= 0, got {v}", source=src)


@dataclass(frozen=True)
class SphereTarget:
    """The ceramic sphere group on the flange.

    Attributes
    ----------
    centres : (q, 3) array
        Sphere centres in the target frame (mm), q >= 3, not collinear.
    radii : (q,) array
        Sphere radii (mm).
    T_target_tcp : (4, 4) array
        Pose of the TCP in the target frame (from the tool design / a tool calibration).
    certificate_sigma_mm : float
        Standard uncertainty per axis of each certified sphere centre (mm); 0: exact. Propagated
        by :func:`~aimmcal.metrology.base_station.measure_tcp` (``"target_geometry"``).
    radius_sigma_mm : float
        Standard uncertainty of each certified radius (mm); 0: exact.
    """

    centres: Array
    radii: Array
    T_target_tcp: Array
    certificate_sigma_mm: float = 0.0
    radius_sigma_mm: float = 0.0

    def __post_init__(self) -> None:
        _check_sigma(self.certificate_sigma_mm, "certificate_sigma_mm", "SphereTarget")
        _check_sigma(self.radius_sigma_mm, "radius_sigma_mm", "SphereTarget")
        c = np.asarray(self.centres, dtype=float)
        r = np.broadcast_to(np.asarray(self.radii, dtype=float), c.shape[:1]).copy()
        if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] < 3 or not np.isfinite(c).all():
            raise DataError(f"centres must be finite (q >= 3, 3), got {c.shape}", source="SphereTarget")
        if not (np.isfinite(r).all() and (r > 0).all()):
            raise DataError("radii must be finite and > 0", source="SphereTarget")
        object.__setattr__(self, "centres", c)
        object.__setattr__(self, "radii", r)
        object.__setattr__(self, "T_target_tcp", check_transform(self.T_target_tcp, "T_target_tcp"))


@dataclass(frozen=True)
class BaseStation:
    """Immutable description of one base station (all in the station frame, mm / rad).

    Attributes
    ----------
    name : str
    sensor_ids : tuple of str, length k
        E.g. ``"U1.S2"`` (unit 1, sensor 2).
    origins : (k, 3) array
        Laser emission points.
    directions : (k, 3) array
        Unit beam directions.
    sphere_index : (k,) int array
        Index into the target's spheres that each sensor is aimed at.
    range_min, range_max : (k,) arrays
        Measuring range of each sensor along its beam (mm).
    sigma : (k,) array
        Reading noise, 1 sigma (mm).
    max_incidence : float
        Largest angle between beam and surface normal that still gives a reading (rad).
    smr_ids : tuple of str
        Ids of the SMR nests on the fixture (as measured by the tracker network).
    smr_positions : (s, 3) array
        SMR centres in the station frame (from the fixture's measurement certificate), s >= 3.
    T_station_target_nominal : (4, 4) array
        The nominal measuring pose of the target (all beams aimed at the sphere centres).
    certificate_sigma_mm : float
        Standard uncertainty per axis of the certified sensor origins and SMR nest positions (mm);
        0: exact. Propagated by :func:`~aimmcal.metrology.base_station.measure_tcp`
        (``"station_geometry"``) and :func:`~aimmcal.metrology.base_station.locate_station`.
    certificate_sigma_rad : float
        Standard uncertainty per axis of the certified beam directions (rad, a small rotation).
    """

    name: str
    sensor_ids: tuple[str, ...]
    origins: Array
    directions: Array
    sphere_index: np.ndarray
    range_min: Array
    range_max: Array
    sigma: Array
    max_incidence: float
    smr_ids: tuple[str, ...]
    smr_positions: Array
    T_station_target_nominal: Array
    certificate_sigma_mm: float = 0.0
    certificate_sigma_rad: float = 0.0

    def __post_init__(self) -> None:
        src = f"base station {self.name}"
        _check_sigma(self.certificate_sigma_mm, "certificate_sigma_mm", src)
        _check_sigma(self.certificate_sigma_rad, "certificate_sigma_rad", src)
        ids = tuple(str(s) for s in self.sensor_ids)
        k = len(ids)
        o, u = _checked_beams(ids, self.origins, self.directions, src)
        si = np.asarray(self.sphere_index)
        if si.shape != (k,) or not np.issubdtype(si.dtype, np.integer) or (si < 0).any():
            raise DataError(f"sphere_index must be (k,) non-negative integers, got {si.shape}", source=src)
        lo, hi, s = _checked_sensor_ranges(k, self.range_min, self.range_max, self.sigma, src)
        smr = np.asarray(self.smr_positions, dtype=float)
        if smr.ndim != 2 or smr.shape[1] != 3 or smr.shape[0] < 3 or smr.shape[0] != len(self.smr_ids):
            raise DataError(f"need >= 3 SMR positions (s, 3) matching smr_ids, got {smr.shape}", source=src)
        if not 0 < self.max_incidence < np.pi / 2:
            raise DataError(f"max_incidence must be in (0, pi/2) rad, got {self.max_incidence}", source=src)
        object.__setattr__(self, "sensor_ids", ids)
        object.__setattr__(self, "origins", o)
        object.__setattr__(self, "directions", u)
        object.__setattr__(self, "sphere_index", si.astype(np.intp))
        object.__setattr__(self, "range_min", lo)
        object.__setattr__(self, "range_max", hi)
        object.__setattr__(self, "sigma", s)
        object.__setattr__(self, "smr_ids", tuple(str(i) for i in self.smr_ids))
        object.__setattr__(self, "smr_positions", smr)
        object.__setattr__(self, "T_station_target_nominal", check_transform(self.T_station_target_nominal, src))


def _checked_beams(ids: tuple[str, ...], origins: ArrayLike, directions: ArrayLike, src: str) -> tuple[Array, Array]:
    """Sensor origins and unit beam directions ``(k, 3)`` as float arrays, or :class:`DataError`."""
    k = len(ids)
    o = np.asarray(origins, dtype=float)
    u = np.asarray(directions, dtype=float)
    if o.shape != (k, 3) or u.shape != (k, 3) or not (np.isfinite(o).all() and np.isfinite(u).all()):
        raise DataError(f"origins/directions must be finite ({k}, 3), got {o.shape}, {u.shape}", source=src)
    norm = np.linalg.norm(u, axis=1)
    if (np.abs(norm - 1.0) > 1e-9).any():
        i = int(np.argmax(np.abs(norm - 1.0) > 1e-9))
        raise DataError(f"sensor {ids[i]}: direction is not a unit vector (norm {norm[i]:.6f})", source=src)
    return o, u


def _checked_sensor_ranges(
    k: int, range_min: ArrayLike, range_max: ArrayLike, sigma: ArrayLike, src: str
) -> tuple[Array, Array, Array]:
    """Per-sensor ``(range_min, range_max, sigma)`` broadcast to ``(k,)``, or :class:`DataError`."""
    lo = np.broadcast_to(np.asarray(range_min, dtype=float), (k,)).copy()
    hi = np.broadcast_to(np.asarray(range_max, dtype=float), (k,)).copy()
    s = np.broadcast_to(np.asarray(sigma, dtype=float), (k,)).copy()
    if not (np.isfinite(lo).all() and np.isfinite(hi).all() and (lo >= 0).all() and (hi > lo).all()):
        raise DataError("sensor ranges must satisfy 0 <= range_min < range_max", source=src)
    if not (np.isfinite(s).all() and (s > 0).all()):
        raise DataError("sensor sigma must be finite and > 0", source=src)
    return lo, hi, s


def design_base_station(
    *,
    name: str = "BS1",
    sphere_radius: float = 12.7,
    sphere_half_spacing: float = 75.0,
    cone_half_angle: float = np.deg2rad(45.0),
    standoff: float = 80.0,
    range_min: float = 55.0,
    range_max: float = 105.0,
    sigma: float = LDS_SIGMA_MM,
    max_incidence: float = np.deg2rad(30.0),
    tcp_offset: ArrayLike = (0.0, 0.0, 150.0),
) -> tuple[BaseStation, SphereTarget]:
    """A physically sensible station/target pair (the paper's Fig. 4 with four units).

    Target: four spheres of radius ``sphere_radius`` at ``(+-a, +-a, 0)`` in the target frame
    (``a = sphere_half_spacing``), hanging below the flange plate; the TCP at ``tcp_offset``.
    Station: four units on the station's xy-plane, unit j right below sphere j at the nominal
    pose; each unit's three sensors sit 120 degrees apart on a circle and look up and inward at
    ``cone_half_angle`` from +z, aimed at the nominal sphere centre, reading ``standoff`` (mm) there
    (middle of a Keyence IL-065-like range of 55-105 mm; sigma ``LDS_SIGMA_MM`` = 5 um, the
    paper's 10 um figure at k = 2). The three beam directions of
    a unit are then well spread (45 degrees: the centre is about equally well determined along and
    across the unit axis). Three SMR nests sit on the fixture at different heights.

    Returns
    -------
    (BaseStation, SphereTarget)
    """
    a = float(sphere_half_spacing)
    corners = np.array([[a, a], [-a, a], [-a, -a], [a, -a]])
    L = standoff + sphere_radius
    height = L * np.cos(cone_half_angle)
    centres_target = np.column_stack([corners, np.zeros(4)])
    T_nom = translation([0.0, 0.0, height])
    c_station = apply(T_nom, centres_target)
    origins, dirs, sph, ids = [], [], [], []
    for j in range(4):
        phase = np.arctan2(corners[j, 1], corners[j, 0])  # first sensor on the outer side of the unit
        for i in range(3):
            phi = phase + 2.0 * np.pi * i / 3.0
            u = np.array([-np.sin(cone_half_angle) * np.cos(phi), -np.sin(cone_half_angle) * np.sin(phi), np.cos(cone_half_angle)])
            origins.append(c_station[j] - L * u)
            dirs.append(u)
            sph.append(j)
            ids.append(f"U{j + 1}.S{i + 1}")
    smr = np.array([[1.6 * a, 0.0, 10.0], [-1.6 * a, 0.8 * a, 40.0], [-0.8 * a, -1.6 * a, 25.0]])
    station = BaseStation(
        name=name,
        sensor_ids=tuple(ids),
        origins=np.array(origins),
        directions=np.array(dirs),
        sphere_index=np.array(sph),
        range_min=range_min,
        range_max=range_max,
        sigma=sigma,
        max_incidence=max_incidence,
        smr_ids=tuple(f"{name}.SMR{i + 1}" for i in range(3)),
        smr_positions=smr,
        T_station_target_nominal=T_nom,
    )
    target = SphereTarget(centres_target, np.full(4, sphere_radius), translation(np.asarray(tcp_offset, float)))
    return station, target


# ----------------------------------------------------------------------------- certified


def _direction_sigma(tolerance_mm: float, direction_tolerance_rad: float | None, k: float) -> float:
    return (tolerance_mm / 100.0 if direction_tolerance_rad is None else direction_tolerance_rad) / k


def _check_tolerance(v: float | None, name: str, src: str) -> None:
    if v is not None and not (np.isfinite(v) and v >= 0):
        raise DataError(f"{name} must be finite and >= 0, got {v}", source=src)


def certified_station(
    design: BaseStation, tolerance_mm: float, *, direction_tolerance_rad: float | None = None, coverage_factor: float = 2.0
) -> BaseStation:
    """The estimator's station: the certificate values with the certificate's uncertainty attached.

    ``certificate_sigma_mm = tolerance_mm / k`` and ``certificate_sigma_rad`` as in
    :func:`aimmcal.simulation.stations.as_built_station` (same defaults), so the two describe the same
    tolerance.
    """
    src = f"certified_station {design.name}"
    _check_tolerance(tolerance_mm, "tolerance_mm", src)
    _check_tolerance(direction_tolerance_rad, "direction_tolerance_rad", src)
    if not coverage_factor > 0:
        raise DataError(f"coverage_factor must be > 0, got {coverage_factor}", source=src)
    return replace(
        design,
        certificate_sigma_mm=tolerance_mm / coverage_factor,
        certificate_sigma_rad=_direction_sigma(tolerance_mm, direction_tolerance_rad, coverage_factor),
    )


def certified_target(
    design: SphereTarget, tolerance_mm: float, *, radius_tolerance_mm: float = 0.0, coverage_factor: float = 2.0
) -> SphereTarget:
    """The estimator's target: certificate values with ``certificate_sigma_mm = tolerance_mm / k``
    and ``radius_sigma_mm = radius_tolerance_mm / k``."""
    _check_tolerance(tolerance_mm, "tolerance_mm", "certified_target")
    _check_tolerance(radius_tolerance_mm, "radius_tolerance_mm", "certified_target")
    if not coverage_factor > 0:
        raise DataError(f"coverage_factor must be > 0, got {coverage_factor}", source="certified_target")
    return replace(
        design, certificate_sigma_mm=tolerance_mm / coverage_factor, radius_sigma_mm=radius_tolerance_mm / coverage_factor
    )


# ----------------------------------------------------------------------------- geometry / prediction

_OK, _MISS, _GRAZING, _RANGE, _BLOCKED = 0, 1, 2, 3, 4


def _ray_sphere(o: Array, u: Array, c: Array, r: Array) -> tuple[Array, Array]:
    """First intersection distance along rays with spheres (NaN if missed) and cos(incidence).

    Broadcasting: ``o, u (..., 3)``, ``c (..., 3)``, ``r (...)``.
    """
    w = c - o
    along = np.einsum("...i,...i->...", w, u)
    perp2 = np.einsum("...i,...i->...", w, w) - along**2
    disc = r**2 - perp2
    hit = (disc >= 0) & (along > 0)
    root = np.sqrt(np.where(hit, disc, 0.0))
    s = np.where(hit, along - root, np.nan)
    cos_inc = np.where(hit, root / r, 0.0)  # |u . n| at the hit point
    return s, cos_inc


def predict_readings(station: BaseStation, target: SphereTarget, T_station_target: ArrayLike) -> tuple[Array, Array]:
    """Noise-free readings and per-sensor status for target poses.

    Parameters
    ----------
    station : BaseStation
    target : SphereTarget
    T_station_target : (..., 4, 4) array_like

    Returns
    -------
    distance : (..., k) array
        Predicted reading (mm) along each beam to its own sphere; NaN where there is none.
    status : (..., k) int array
        0 ok, 1 beam misses its sphere, 2 incidence above ``max_incidence``, 3 outside the
        measuring range, 4 beam blocked by another sphere first.
    """
    T = check_transform(T_station_target, "T_station_target")
    if target.centres.shape[0] <= int(station.sphere_index.max()):
        raise DataError(
            f"station {station.name} aims at sphere {int(station.sphere_index.max())} but the target has "
            f"{target.centres.shape[0]} spheres",
            source="predict_readings",
        )
    c = apply(T[..., None, :, :], target.centres)  # (..., q, 3)
    o, u = station.origins, station.directions
    s_all, cos_all = _ray_sphere(o[:, None, :], u[:, None, :], c[..., None, :, :], target.radii)  # (..., k, q)
    own = station.sphere_index
    s_own = np.take_along_axis(s_all, np.broadcast_to(own[:, None], s_all.shape[:-1] + (1,)), axis=-1)[..., 0]
    cos_own = np.take_along_axis(cos_all, np.broadcast_to(own[:, None], cos_all.shape[:-1] + (1,)), axis=-1)[..., 0]
    other = np.ones(s_all.shape[-1], bool)[None, :] & (np.arange(s_all.shape[-1])[None, :] != own[:, None])
    s_other = np.where(other, s_all, np.nan)
    first_other = np.nanmin(np.where(np.isnan(s_other), np.inf, s_other), axis=-1)
    status = np.zeros(s_own.shape, dtype=np.intp)
    missed = np.isnan(s_own)
    status[missed] = _MISS
    grazing = ~missed & (cos_own < np.cos(station.max_incidence))
    status[grazing] = _GRAZING
    out = ~missed & ~grazing & ((s_own < station.range_min) | (s_own > station.range_max))
    status[out] = _RANGE
    blocked = ~missed & (first_other < s_own)
    status[blocked] = _BLOCKED
    return s_own, status


def _status_text(station: BaseStation, i: int, status: int, s: float) -> str:
    sid = station.sensor_ids[i]
    if status == _MISS:
        return f"sensor {sid}: beam misses sphere {station.sphere_index[i] + 1}"
    if status == _GRAZING:
        return f"sensor {sid}: incidence above {np.rad2deg(station.max_incidence):.0f} deg on sphere {station.sphere_index[i] + 1}"
    if status == _RANGE:
        return f"sensor {sid}: distance {s:.2f} mm outside range [{station.range_min[i]:g}, {station.range_max[i]:g}] mm"
    if status == _BLOCKED:
        return f"sensor {sid}: beam blocked by another sphere"
    return f"sensor {sid}: ok"


def _sphere_ok(station: BaseStation, sensor_ok: Array, n_spheres: int) -> Array:
    """(..., q) True where every sensor aimed at the sphere reads and there are >= 3 of them."""
    onehot = station.sphere_index[:, None] == np.arange(n_spheres)[None, :]  # (k, q)
    bad = (~sensor_ok)[..., :, None] & onehot
    count = onehot.sum(axis=0)
    return ~bad.any(axis=-2) & (count >= 3)


@dataclass(frozen=True)
class Measurability(Result):
    """Answer of :func:`measurable`: can the station measure the target at this pose, and if not why.

    Attributes
    ----------
    success : bool
        The pose is measurable (also the truth value of the result).
    message : str
        ``"measurable"`` or the first failing condition (sensor id and why).
    sensor_status : (k,) int array
        0 ok, 1 miss, 2 grazing, 3 out of range, 4 blocked (see :func:`predict_readings`).
    predicted_distance : (k,) array
        Noise-free readings (mm), NaN where none.
    spheres_measured : int
        Spheres whose sensors all read.
    """

    success: bool
    message: str
    sensor_status: np.ndarray
    predicted_distance: Array
    spheres_measured: int

    @property
    def status(self) -> str:
        """``"measurable"`` or ``"not_measurable"``."""
        return "measurable" if self.success else "not_measurable"

    def __bool__(self) -> bool:
        return self.success


def measurable_mask(
    station: BaseStation, target: SphereTarget, T_station_target: ArrayLike, *, min_spheres: int | None = None
) -> np.ndarray:
    """Batched :func:`measurable`: ``(...)`` bool for target poses ``(..., 4, 4)``."""
    q = target.centres.shape[0]
    need = q if min_spheres is None else int(min_spheres)
    _, status = predict_readings(station, target, T_station_target)
    return _sphere_ok(station, status == _OK, q).sum(axis=-1) >= need


def measurable(
    station: BaseStation, target: SphereTarget, T_station_target: ArrayLike, *, min_spheres: int | None = None
) -> Measurability:
    """Is this target pose measurable by the station, and if not, why.

    Parameters
    ----------
    station : BaseStation
    target : SphereTarget
    T_station_target : (4, 4) array_like
        The (estimated) target pose in the station frame, e.g. from the CCD guidance.
    min_spheres : int, optional
        Spheres that must be fully read (each by all its sensors). Default: all of them (the
        paper: "all laser displacement measuring units can measure the target"); 3 is the minimum
        for a pose.

    Returns
    -------
    Measurability
        Truthy if measurable.
    """
    T = check_transform(T_station_target, "T_station_target")
    if T.shape != (4, 4):
        raise DataError(f"expected one pose (4, 4), got {T.shape}; use measurable_mask for batches", source="measurable")
    q = target.centres.shape[0]
    need = q if min_spheres is None else int(min_spheres)
    if not 3 <= need <= q:
        raise DataError(f"min_spheres must be in [3, {q}], got {need}", source="measurable")
    s, status = predict_readings(station, target, T)
    ok_spheres = int(_sphere_ok(station, status == _OK, q).sum())
    ok = ok_spheres >= need
    if ok:
        reason = "measurable"
    else:
        i = int(np.argmax(status != _OK))
        reason = f"{ok_spheres} of {q} spheres readable, need {need}: " + _status_text(station, i, int(status[i]), float(s[i]))
    return Measurability(bool(ok), reason, status, s, ok_spheres)


@dataclass(frozen=True)
class MeasurableVolume:
    """How far the target may be from the nominal measuring pose and still be measurable.

    Attributes
    ----------
    T_station_target_nominal : (4, 4) array
    translation_limits : (3, 2) array
        For pure translations along the station's x, y, z axes: the most negative and most
        positive offset (mm) that stays measurable.
    rotation_limits : (3, 2) array
        For pure rotations about the station's x, y, z axes through the target origin (rad).
    translation_radius : float
        Smallest measurable translation limit over ``n_directions`` sampled directions (mm):
        a translation tolerance ball at the nominal orientation.
    rotation_radius : float
        Same for rotation vectors (rad) at the nominal position.
    """

    T_station_target_nominal: Array
    translation_limits: Array
    rotation_limits: Array
    translation_radius: float
    rotation_radius: float

    def describe(self) -> str:
        t, r = self.translation_limits, np.rad2deg(self.rotation_limits)
        return (
            f"translation x [{t[0, 0]:.1f}, {t[0, 1]:.1f}] y [{t[1, 0]:.1f}, {t[1, 1]:.1f}] "
            f"z [{t[2, 0]:.1f}, {t[2, 1]:.1f}] mm (ball {self.translation_radius:.1f} mm); rotation x "
            f"[{r[0, 0]:.2f}, {r[0, 1]:.2f}] y [{r[1, 0]:.2f}, {r[1, 1]:.2f}] z [{r[2, 0]:.2f}, {r[2, 1]:.2f}] deg "
            f"(ball {np.rad2deg(self.rotation_radius):.2f} deg)"
        )


def _fibonacci_sphere(n: int) -> Array:
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5**0.5) * i
    rho = np.sqrt(1 - z**2)
    return np.column_stack([rho * np.cos(phi), rho * np.sin(phi), z])


def measurable_volume(
    station: BaseStation,
    target: SphereTarget,
    *,
    min_spheres: int | None = None,
    max_translation: float = 50.0,
    max_rotation: float = np.deg2rad(20.0),
    n_directions: int = 200,
    bisections: int = 30,
) -> MeasurableVolume:
    """Tolerance of the target pose around ``station.T_station_target_nominal`` (bisection).

    Along each probed direction the limit is found by bisection between 0 and ``max_*``; it
    assumes the measurable set along a ray from the nominal pose is an interval (true for this
    geometry, where every constraint grows monotonically with the offset). The ball radii come
    from ``n_directions`` Fibonacci-sphere directions: a sampled, not a guaranteed, bound; use
    :func:`measurable` on the actual pose for the final decision.

    Raises
    ------
    DataError
        If the nominal pose itself is not measurable.
    """
    T0 = station.T_station_target_nominal
    if not measurable(station, target, T0, min_spheres=min_spheres):
        raise DataError(
            f"nominal pose not measurable: {measurable(station, target, T0, min_spheres=min_spheres).message}",
            source="measurable_volume",
        )
    axes = np.vstack([np.eye(3), -np.eye(3)])
    dirs = np.vstack([axes, _fibonacci_sphere(n_directions)])

    def limits(make: Callable[[Array], Array], top: float) -> Array:
        lo = np.zeros(dirs.shape[0])
        hi = np.full(dirs.shape[0], top)
        ok_top = measurable_mask(station, target, make(dirs * top), min_spheres=min_spheres)
        for _ in range(bisections):
            mid = 0.5 * (lo + hi)
            ok = measurable_mask(station, target, make(dirs * mid[:, None]), min_spheres=min_spheres)
            lo = np.where(ok, mid, lo)
            hi = np.where(ok, hi, mid)
        return np.where(ok_top, top, lo)

    def shifted(v: Array) -> Array:
        return translation(v) @ T0

    def rotated(w: Array) -> Array:
        R = Rotation.from_rotvec(w).as_matrix()
        out = np.broadcast_to(T0, w.shape[:-1] + (4, 4)).copy()
        out[..., :3, :3] = R @ T0[:3, :3]
        return out

    lt = limits(shifted, max_translation)
    lr = limits(rotated, max_rotation)
    return MeasurableVolume(
        T_station_target_nominal=T0,
        translation_limits=np.column_stack([-lt[3:6], lt[0:3]]),
        rotation_limits=np.column_stack([-lr[3:6], lr[0:3]]),
        translation_radius=float(lt.min()),
        rotation_radius=float(lr.min()),
    )


# ----------------------------------------------------------------------------- readings


@dataclass(frozen=True)
class SensorReadings:
    """One set of readings of a base station's sensors.

    Attributes
    ----------
    station : str
        Name of the base station.
    sensor_ids : tuple of str
        In any order; matched to the station by id.
    distance : (k,) array
        Reading along the beam (mm); ignored (may be NaN) where ``valid`` is False.
    valid : (k,) bool array
        False where the sensor reported *out of range* / no signal.
    """

    station: str
    sensor_ids: tuple[str, ...]
    distance: Array
    valid: np.ndarray

    def __post_init__(self) -> None:
        src = f"sensor readings {self.station}"
        ids = tuple(str(s) for s in self.sensor_ids)
        d = np.asarray(self.distance, dtype=float)
        v = np.asarray(self.valid, dtype=bool)
        if d.shape != (len(ids),) or v.shape != d.shape:
            raise DataError(f"distance {d.shape} and valid {v.shape} must be ({len(ids)},)", source=src)
        bad = v & ~np.isfinite(d)
        if bad.any():
            i = int(np.argmax(bad))
            raise DataError(
                f"sensor {ids[i]}: reading is {d[i]}; expected a finite distance in mm or the status out_of_range",
                source=src,
            )
        if len(set(ids)) != len(ids):
            raise DataError("duplicate sensor ids", source=src)
        object.__setattr__(self, "sensor_ids", ids)
        object.__setattr__(self, "distance", d)
        object.__setattr__(self, "valid", v)
