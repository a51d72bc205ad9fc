"""Laser tracker: spherical readings, their uncertainty and noisy simulated readings (eq. 3).

A tracker reads the interferometer/ADM distance ``L`` (mm) to a spherically mounted reflector
(SMR) and two encoder angles. The angles are defined exactly as in the paper's eq. (3):

* **azimuth** ``alpha`` (rad): rotation about the tracker's +z axis, measured from +x toward +y,
  in ``(-pi, pi]``;
* **zenith** ``beta`` (rad): angle between the beam and the tracker's +z axis, in ``[0, pi]``
  (``beta = pi/2`` is a horizontal beam). It is *not* an elevation above the horizon.

so that ``x = L sin(beta) cos(alpha)``, ``y = L sin(beta) sin(alpha)``, ``z = L cos(beta)``.

Specifications and MPE
----------------------
Data sheets state *maximum permissible errors* (MPE, ISO 10360-10), not standard deviations.
:class:`TrackerSpec` stores the MPEs as printed and converts them with a coverage factor ``k``:
``sigma = MPE / k``. The default ``k = 2`` follows the tracker vendors' own reading of their
sheets ("typical values are half the MPE"), i.e. the MPE is taken as an expanded uncertainty at
about 95 %. Use ``k = sqrt(3)`` for the more pessimistic "error uniformly distributed within
+-MPE" reading. The distance term applies along the beam; the transverse term
(e.g. AT960: 15 um + 6 um/m) applies to each of the two axes perpendicular to the beam.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.transforms import Array, check_points

__all__ = [
    "AT960",
    "IGPS",
    "TRACKER_ERRORS_IDEAL",
    "TRACKER_ERRORS_PAPER_SPEC",
    "TrackerErrors",
    "TrackerSpec",
    "air_refractive_index",
    "cartesian_to_spherical",
    "refractive_scale_sigma_ppm",
    "measure_with_angles",
    "reading_covariance",
    "sample_spherical_readings",
    "spherical_to_cartesian",
]


def spherical_to_cartesian(distance: ArrayLike, azimuth: ArrayLike, zenith: ArrayLike) -> Array:
    """Point in the tracker frame from a spherical reading (eq. 3).

    Parameters
    ----------
    distance : (...) array_like
        Radial distance ``L`` from the tracker origin (mm).
    azimuth : (...) array_like
        ``alpha`` (rad) about +z from +x toward +y.
    zenith : (...) array_like
        ``beta`` (rad) from +z.

    Returns
    -------
    (..., 3) array
        ``(L sin b cos a, L sin b sin a, L cos b)`` in the tracker frame (mm).

    Examples
    --------
    >>> np.round(spherical_to_cartesian(2.0, np.pi / 2, np.pi / 2), 12)
    array([0., 2., 0.])
    """
    L, a, b = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (distance, azimuth, zenith)))
    sb = np.sin(b)
    return np.stack([L * sb * np.cos(a), L * sb * np.sin(a), L * np.cos(b)], axis=-1)


def cartesian_to_spherical(points: ArrayLike) -> tuple[Array, Array, Array]:
    """Inverse of :func:`spherical_to_cartesian` (eq. 3).

    Parameters
    ----------
    points : (..., 3) array_like
        Points in the tracker frame (mm).

    Returns
    -------
    distance, azimuth, zenith : (...) arrays
        ``L`` (mm), ``alpha`` in ``(-pi, pi]`` and ``beta`` in ``[0, pi]`` (rad). On the z axis
        the azimuth is 0 by convention; at the origin all three are 0.

    Examples
    --------
    >>> L, a, b = cartesian_to_spherical([1.0, 1.0, 0.0])
    >>> round(float(L), 12), round(float(a), 12), round(float(b), 12)
    (1.414213562373, 0.785398163397, 1.570796326795)
    """
    p = np.asarray(points, dtype=float)
    if p.shape[-1:] != (3,):
        raise DataError(f"expected shape (..., 3), got {p.shape}", source="points")
    L = np.linalg.norm(p, axis=-1)
    azimuth = np.arctan2(p[..., 1], p[..., 0])
    zenith = np.arctan2(np.hypot(p[..., 0], p[..., 1]), p[..., 2])
    return L, azimuth, zenith


@dataclass(frozen=True)
class TrackerSpec:
    """Accuracy specification of a 3D measuring instrument, as printed on its data sheet.

    All MPE terms are ``a + b * L`` with ``a`` in mm and ``b`` in mm per mm (i.e. 6 um/m is
    ``6e-6``); ``L`` is the distance from the instrument (mm).

    Attributes
    ----------
    name : str
        Label for reports.
    distance_mpe_mm, distance_mpe_per_mm : float
        MPE of the distance along the beam.
    transverse_mpe_mm, transverse_mpe_per_mm : float
        MPE perpendicular to the beam (each of the two transverse axes), from the angle encoders.
    coverage_factor : float
        ``k`` in ``sigma = MPE / k`` (default 2; see module docstring).
    """

    name: str
    distance_mpe_mm: float
    distance_mpe_per_mm: float
    transverse_mpe_mm: float
    transverse_mpe_per_mm: float
    coverage_factor: float = 2.0

    def __post_init__(self) -> None:
        vals = (self.distance_mpe_mm, self.distance_mpe_per_mm, self.transverse_mpe_mm, self.transverse_mpe_per_mm)
        if not all(np.isfinite(v) and v >= 0 for v in vals):
            raise DataError(f"MPE terms must be finite and >= 0, got {vals}", source=f"TrackerSpec {self.name}")
        if not (np.isfinite(self.coverage_factor) and self.coverage_factor > 0):
            raise DataError(f"coverage factor must be > 0, got {self.coverage_factor}", source="TrackerSpec")

    def sigma_distance(self, distance: ArrayLike) -> Array:
        """Standard deviation (mm) along the beam at ``distance`` (mm)."""
        L = np.asarray(distance, dtype=float)
        return (self.distance_mpe_mm + self.distance_mpe_per_mm * L) / self.coverage_factor

    def sigma_transverse(self, distance: ArrayLike) -> Array:
        """Standard deviation (mm) of each transverse axis at ``distance`` (mm)."""
        L = np.asarray(distance, dtype=float)
        return (self.transverse_mpe_mm + self.transverse_mpe_per_mm * L) / self.coverage_factor


#: Leica AT960-like: ADM distance MPE 10 um over the full range (the paper's value), angle-based
#: transverse MPE 15 um + 6 um/m (eq. 3 readings).
AT960 = TrackerSpec("AT960-like tracker", 0.010, 0.0, 0.015, 6e-6)

#: Nikon iGPS-like system: 0.2 mm + 10 um/m, isotropic (same term along and across).
IGPS = TrackerSpec("iGPS-like system", 0.2, 10e-6, 0.2, 10e-6)


def _beam_frames(p: Array) -> tuple[Array, Array, Array]:
    """Unit beam direction and two unit transverse axes (azimuthal, zenithal) for points ``(..., 3)``."""
    L, a, b = cartesian_to_spherical(p)
    ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    e_r = np.stack([sb * ca, sb * sa, cb], axis=-1)
    e_a = np.stack([-sa, ca, np.zeros_like(a)], axis=-1)
    e_b = np.stack([cb * ca, cb * sa, -sb], axis=-1)
    return e_r, e_a, e_b


def reading_covariance(spec: TrackerSpec, points: ArrayLike) -> Array:
    """Covariance of a tracker's Cartesian reading of points, from its specification.

    Parameters
    ----------
    spec : TrackerSpec
    points : (..., 3) array_like
        Points in the tracker frame (mm), not at the origin.

    Returns
    -------
    (..., 3, 3) array
        ``sd^2 e_r e_r^T + st^2 (e_a e_a^T + e_b e_b^T)`` (mm^2), with ``e_r`` the beam direction.
    """
    p = check_points(points, "points")
    L = np.linalg.norm(p, axis=-1)
    e_r, e_a, e_b = _beam_frames(p)
    sd = spec.sigma_distance(L)[..., None, None]
    st = spec.sigma_transverse(L)[..., None, None]
    outer = lambda e: e[..., :, None] * e[..., None, :]  # noqa: E731
    return sd**2 * outer(e_r) + st**2 * (outer(e_a) + outer(e_b))


def sample_spherical_readings(
    spec: TrackerSpec,
    points: ArrayLike,
    rng: np.random.Generator,
    *,
    scale_ppm: float = 0.0,
    point_offsets: ArrayLike | None = None,
) -> tuple[Array, Array, Array]:
    """Noisy spherical readings (eq. 3) of true points, as the tracker would report them.

    The distance gets ``N(0, sigma_distance(L))``; the azimuth gets an angular error whose
    transverse displacement ``L sin(beta) d_alpha`` is ``N(0, sigma_transverse(L))``, the zenith
    one with ``L d_beta ~ N(0, sigma_transverse(L))``.

    Parameters
    ----------
    spec : TrackerSpec
    points : (..., 3) array_like
        True points in the tracker frame (mm), off the tracker's z axis.
    rng : numpy.random.Generator
        Source of the noise (explicit; never global state).
    scale_ppm : float
        Distance scale error of this tracker (ppm): the distance read is ``(1 + 1e-6 scale_ppm) L``
        (a wrong refractive index of air, see :class:`TrackerErrors`). Default 0.
    point_offsets : (..., 3) array_like, optional
        Offset of each SMR's optical centre from the point (SMR centring + nest re-seating, mm,
        tracker axes): the tracker reads ``points + point_offsets``. Default none.

    Returns
    -------
    distance, azimuth, zenith : (...) arrays
        mm, rad, rad.
    """
    p = check_points(points, "points")
    if point_offsets is not None:
        p = p + np.asarray(point_offsets, dtype=float)
    L, a, b = cartesian_to_spherical(p)
    sb = np.sin(b)
    if (L * sb <= 0).any():
        i = int(np.argmax((L * sb <= 0).ravel()))
        raise DataError(f"point {i} lies on the tracker's z axis: azimuth undefined", source="points")
    st = spec.sigma_transverse(L)
    dL = rng.normal(0.0, 1.0, L.shape) * spec.sigma_distance(L)
    da = rng.normal(0.0, 1.0, L.shape) * st / (L * sb)
    db = rng.normal(0.0, 1.0, L.shape) * st / L
    return L * (1.0 + 1e-6 * float(scale_ppm)) + dL, a + da, b + db


def measure_with_angles(spec: TrackerSpec, points: ArrayLike, rng: np.random.Generator) -> Array:
    """Cartesian points a single tracker reports with distance *and* angles (eq. 3 on noisy readings).

    Parameters
    ----------
    spec : TrackerSpec
    points : (..., 3) array_like
        True points in the tracker frame (mm).
    rng : numpy.random.Generator

    Returns
    -------
    (..., 3) array
        Measured points in the tracker frame (mm).
    """
    return spherical_to_cartesian(*sample_spherical_readings(spec, points, rng))


# ----------------------------------------------------------------------------- error budget beyond the noise


def air_refractive_index(temperature_C: ArrayLike, pressure_kPa: ArrayLike, humidity_percent: ArrayLike = 50.0) -> Array:
    """Refractive index of air by NIST's shop-floor formula (Stone & Zimmerman, NIST EMToolbox, App. B).

    ``n = 1 + 7.86e-4 p / (273 + t) - 1.5e-11 RH (t^2 + 160)`` with ``t`` in degC, ``p`` in kPa and
    ``RH`` in percent; good to about 1.5e-7 (0.15 ppm) in a workshop (NIST's stated uncertainty
    of the simplified formula). At 20 degC and 101.325 kPa its sensitivities are
    -0.96 ppm per K, +0.27 ppm per hPa and -0.008 ppm per % RH: the figures behind
    :func:`refractive_scale_sigma_ppm`.

    >>> round(float((air_refractive_index(20.0, 101.325) - 1) * 1e6), 1)
    271.4
    """
    t = np.asarray(temperature_C, dtype=float)
    p = np.asarray(pressure_kPa, dtype=float)
    rh = np.asarray(humidity_percent, dtype=float)
    return 1.0 + 7.86e-4 * p / (273.0 + t) - 1.5e-11 * rh * (t**2 + 160.0)


def refractive_scale_sigma_ppm(
    temperature_sigma_K: float,
    pressure_sigma_hPa: float,
    humidity_sigma_percent: float = 0.0,
    *,
    temperature_C: float = 20.0,
    pressure_kPa: float = 101.325,
    humidity_percent: float = 50.0,
) -> float:
    """Standard deviation (ppm) of a tracker's distance scale from the errors of its weather station.

    The tracker corrects its distances with ``n`` computed from the air temperature, pressure and
    humidity it measures; an error ``dT`` (K), ``dp`` (hPa), ``dRH`` (%) of those gives the
    relative distance error ``dn``. The sensitivities are the derivatives of
    :func:`air_refractive_index` (central differences) at the given conditions; the three
    errors are independent.

    >>> round(refractive_scale_sigma_ppm(1.0, 0.0), 3), round(refractive_scale_sigma_ppm(0.0, 1.0), 3)
    (0.958, 0.268)
    """
    h = 1e-3
    n = air_refractive_index
    dT = (n(temperature_C + h, pressure_kPa, humidity_percent) - n(temperature_C - h, pressure_kPa, humidity_percent)) / (2 * h)
    dp = (
        n(temperature_C, pressure_kPa + 0.1 * h, humidity_percent) - n(temperature_C, pressure_kPa - 0.1 * h, humidity_percent)
    ) / (0.2 * h)
    dh = (n(temperature_C, pressure_kPa, humidity_percent + h) - n(temperature_C, pressure_kPa, humidity_percent - h)) / (2 * h)
    return float(
        1e6 * np.sqrt((dT * temperature_sigma_K) ** 2 + (dp * 0.1 * pressure_sigma_hPa) ** 2 + (dh * humidity_sigma_percent) ** 2)
    )


@dataclass(frozen=True)
class TrackerErrors:
    """The error sources of a laser-tracker observation station, each switchable (0 = off).

    Tolerances are stated as on the data sheets (a maximum) and turned into a standard deviation
    per axis with ``coverage_factor`` (default 2, as for :class:`TrackerSpec`). The figures behind
    the defaults (:data:`TRACKER_ERRORS_PAPER_SPEC`) are in ``docs/error-budget.md``.

    Attributes
    ----------
    distance_sigma_mm : float
        Interferometer/ADM noise per reading, 1 sigma (mm): the ``sigma`` to pass to
        :func:`~aimmcal.simulation.trackers.simulate_distance_readings`. Default 0.005
        (AT960 ADM MPE +-10 um, k = 2; the paper's "< 10 um").
    smr_centring_mm : float
        Centring tolerance of the SMR's optical centre in its sphere (mm, radial maximum):
        a fixed 3-D offset per SMR placement, each axis ``N(0, (tol / k)^2)``. Default 0.0127
        (standard-grade 1.5-in SMR, 0.0005 in).
    nest_repeatability_mm : float
        Repeatability of re-seating an SMR in a nest (mm, maximum): a 3-D offset per seating,
        each axis ``N(0, (tol / k)^2)``. Default 0.005.
    air_temperature_sigma_K, air_pressure_sigma_hPa : float
        Error of the air temperature (K) and pressure (hPa) the tracker uses for its refractive
        index, 1 sigma: a per-tracker distance scale error ``N(0, scale_sigma_ppm)`` ppm.
        Defaults 1.0 K (a hall's vertical gradient against a station at the tracker) and 1.0 hPa.
    coverage_factor : float
        ``k`` for the tolerances above.
    """

    distance_sigma_mm: float = 0.005
    smr_centring_mm: float = 0.0127
    nest_repeatability_mm: float = 0.005
    air_temperature_sigma_K: float = 1.0
    air_pressure_sigma_hPa: float = 1.0
    coverage_factor: float = 2.0

    def __post_init__(self) -> None:
        vals = {
            "distance_sigma_mm": self.distance_sigma_mm,
            "smr_centring_mm": self.smr_centring_mm,
            "nest_repeatability_mm": self.nest_repeatability_mm,
            "air_temperature_sigma_K": self.air_temperature_sigma_K,
            "air_pressure_sigma_hPa": self.air_pressure_sigma_hPa,
        }
        for k, v in vals.items():
            if not (np.isfinite(v) and v >= 0):
                raise DataError(f"{k} must be finite and >= 0, got {v}", source="TrackerErrors")
        if not (np.isfinite(self.coverage_factor) and self.coverage_factor > 0):
            raise DataError(f"coverage_factor must be > 0, got {self.coverage_factor}", source="TrackerErrors")

    @property
    def scale_sigma_ppm(self) -> float:
        """Standard deviation of each tracker's distance scale error (ppm)."""
        return refractive_scale_sigma_ppm(self.air_temperature_sigma_K, self.air_pressure_sigma_hPa)

    @property
    def point_sigma_mm(self) -> float:
        """Standard deviation per axis of an SMR's optical centre about the nest point (mm)."""
        return float(np.hypot(self.smr_centring_mm, self.nest_repeatability_mm) / self.coverage_factor)

    def point_covariance(self) -> Array:
        """``(3, 3)`` covariance (mm^2) to add to any point whose *nest* position matters (a
        certified SMR nest on a base station, a monument, a common point read by two stations)."""
        return np.eye(3) * self.point_sigma_mm**2

    def draw_point_offsets(self, n: int, rng: np.random.Generator) -> Array:
        """Optical-centre offsets ``(n, 3)`` (mm) of ``n`` fresh SMR placements (centring + seating).

        Share one draw between observation stations that read the same placement; draw again
        for every re-seating.
        """
        if self.point_sigma_mm == 0:
            return np.zeros((int(n), 3))
        c = rng.normal(0.0, self.smr_centring_mm / self.coverage_factor, (int(n), 3))
        s = rng.normal(0.0, self.nest_repeatability_mm / self.coverage_factor, (int(n), 3))
        return c + s

    def draw_scale_ppm(self, m: int, rng: np.random.Generator) -> Array:
        """Distance scale errors ``(m,)`` (ppm) of ``m`` trackers, one per tracker and setup."""
        if self.scale_sigma_ppm == 0:
            return np.zeros(int(m))
        return rng.normal(0.0, self.scale_sigma_ppm, int(m))


#: The published figures (see ``docs/error-budget.md``).
TRACKER_ERRORS_PAPER_SPEC = TrackerErrors()

#: Interferometer noise only (5 um, the built-in workshop's ``distance_noise_um``).
TRACKER_ERRORS_IDEAL = TrackerErrors(0.005, 0.0, 0.0, 0.0, 0.0)
