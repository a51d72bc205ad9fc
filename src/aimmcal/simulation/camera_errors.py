"""Cameras known only to their calibration uncertainty, mountings known only to their tolerance.

A simulation draws the *true* devices from their nominal (calibrated / designed) values and the
published uncertainty; the estimator keeps the nominal values:

* :func:`draw_intrinsics` — a camera's true ``fx, fy, cx, cy`` and distortion: nominal plus
  ``N(0, sigma^2)`` per coefficient (:class:`IntrinsicsUncertainty`);
* :func:`draw_mounting` — a true mounting pose (the CCD on its station, the ring marker on the
  target) within a position and angle tolerance (:class:`MountingTolerance`);
* :func:`ir_platform_error` — what those figures do to the IR array's platform fix: exterior
  calibration (PnP, eq. 7) *with the nominal intrinsics* on points the *true* cameras see, then
  :func:`~aimmcal.vision.ir_array.locate_platform`, scored against the true platform pose.

The figures behind the defaults are in ``docs/error-budget.md``. Lengths in mm, angles in rad,
pixels in px.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.result import Result
from aimmcal.transforms import Array, apply, check_points, check_transform, from_xyz_euler, invert, rotation_angle
from aimmcal.vision.camera import Camera, T_camera_world_from_rvec_tvec, project
from aimmcal.vision.ir_array import PlatformMarkers, locate_platform

__all__ = [
    "CCD_MOUNTING_TOLERANCE",
    "MARKER_MOUNTING_TOLERANCE",
    "IRPlatformError",
    "IntrinsicsUncertainty",
    "MountingTolerance",
    "draw_intrinsics",
    "draw_mounting",
    "exterior_from_points",
    "ir_platform_error",
]


@dataclass(frozen=True)
class IntrinsicsUncertainty:
    """Standard uncertainties of a calibrated camera's intrinsics (1 sigma).

    Attributes
    ----------
    focal_rel : float
        Of ``fx`` and ``fy``, relative (default 0.002: 0.2 %, the middle of the 0.1-0.3 % typical
        of a checkerboard calibration).
    principal_point_px : float
        Of ``cx`` and ``cy`` (px; default 0.5).
    distortion : (5,) tuple of float
        Of ``(k1, k2, p1, p2, k3)`` (dimensionless; default ``(0.002, 0.005, 2e-4, 2e-4, 0)``).
    """

    focal_rel: float = 0.002
    principal_point_px: float = 0.5
    distortion: tuple[float, float, float, float, float] = (0.002, 0.005, 2e-4, 2e-4, 0.0)

    def __post_init__(self) -> None:
        d = tuple(float(v) for v in self.distortion)
        vals = (self.focal_rel, self.principal_point_px, *d)
        if len(d) != 5 or not all(np.isfinite(v) and v >= 0 for v in vals):
            raise DataError(
                f"uncertainties must be finite and >= 0 (5 distortion terms), got {vals}", source="IntrinsicsUncertainty"
            )
        object.__setattr__(self, "distortion", d)


@dataclass(frozen=True)
class MountingTolerance:
    """Tolerance of a mounting pose: each position axis within ``position_mm``, each rotation axis
    within ``angle_rad``; ``sigma = tolerance / coverage_factor``."""

    position_mm: float
    angle_rad: float
    coverage_factor: float = 2.0

    def __post_init__(self) -> None:
        if not all(np.isfinite(v) and v >= 0 for v in (self.position_mm, self.angle_rad)):
            raise DataError(
                f"tolerances must be finite and >= 0, got {self.position_mm}, {self.angle_rad}", source="MountingTolerance"
            )
        if not self.coverage_factor > 0:
            raise DataError(f"coverage_factor must be > 0, got {self.coverage_factor}", source="MountingTolerance")


#: The CCD on its station bracket (~300 mm lever): ISO 2768-1 class m, 120-400 mm: +-0.5 mm; angles
#: with the shorter leg 120-400 mm: +-10'.
CCD_MOUNTING_TOLERANCE = MountingTolerance(0.5, np.deg2rad(10.0 / 60.0))

#: The ring marker on the target plate (~15 mm offset): ISO 2768-1 class m, 6-30 mm: +-0.2 mm; angles
#: with the shorter leg 10-50 mm: +-30'.
MARKER_MOUNTING_TOLERANCE = MountingTolerance(0.2, np.deg2rad(0.5))


def draw_intrinsics(
    camera: Camera, rng: np.random.Generator, uncertainty: IntrinsicsUncertainty = IntrinsicsUncertainty()
) -> Camera:
    """The true camera: ``camera``'s intrinsics plus ``N(0, sigma^2)`` on each of fx, fy, cx, cy and
    the five distortion terms (independent); pose, size and name kept.

    >>> cam = Camera.from_intrinsics(fx=1000.0, width=640, height=480)
    >>> true = draw_intrinsics(cam, np.random.default_rng(0))
    >>> bool(abs(true.K[0, 0] / 1000.0 - 1) < 0.01)
    True
    """
    u = uncertainty
    f = rng.normal(0.0, u.focal_rel, 2)
    c = rng.normal(0.0, u.principal_point_px, 2)
    d = rng.normal(0.0, 1.0, 5) * np.array(u.distortion)
    K = np.array(camera.K)
    K[0, 0] *= 1.0 + f[0]
    K[1, 1] *= 1.0 + f[1]
    K[0, 2] += c[0]
    K[1, 2] += c[1]
    return replace(camera, K=K, dist=np.array(camera.dist) + d)


def draw_mounting(T_nominal: ArrayLike, tolerance: MountingTolerance, rng: np.random.Generator) -> Array:
    """A true mounting pose ``T_nominal @ Trans(d) Rot_XYZ(w)``, each axis of ``d`` (mm) and ``w``
    (rad) ``N(0, (tolerance / k)^2)``: the error is expressed in the mounted frame.

    Parameters
    ----------
    T_nominal : (4, 4) array_like
        E.g. ``T_station_camera`` or ``T_target_marker`` as designed.
    tolerance : MountingTolerance
    rng : numpy.random.Generator
    """
    T = check_transform(T_nominal, "T_nominal")
    k = tolerance.coverage_factor
    d = rng.normal(0.0, tolerance.position_mm / k, 3)
    w = rng.normal(0.0, tolerance.angle_rad / k, 3)
    return T @ from_xyz_euler(d, w)


def exterior_from_points(camera: Camera, points_world: ArrayLike, pixels: ArrayLike) -> Camera:
    """The camera's pose (eq. 7) from known world points and their pixels, with *its* intrinsics.

    :func:`cv2.solvePnP` (SQPnP) then Levenberg-Marquardt refinement over all points; the same
    solver as :func:`~aimmcal.vision.exterior.calibrate_exterior` without the image detection.

    Parameters
    ----------
    camera : Camera
        Intrinsics used by the estimator (the nominal ones); its pose is ignored.
    points_world : (n, 3) array_like
        Calibration points (e.g. board corners placed by the network), mm, n >= 6.
    pixels : (n, 2) array_like
        Their detections; NaN rows are skipped.

    Returns
    -------
    Camera
        ``camera`` at the estimated ``T_world_camera``.
    """
    P = check_points(points_world, "points_world").reshape(-1, 3)
    uv = np.asarray(pixels, dtype=float).reshape(-1, 2)
    if uv.shape[0] != P.shape[0]:
        raise DataError(f"{P.shape[0]} points but {uv.shape[0]} pixels", source=f"exterior_from_points {camera.name}")
    ok = np.isfinite(uv).all(axis=1)
    if ok.sum() < 6:
        raise DataError(f"camera sees {int(ok.sum())} calibration points, need >= 6", source=f"exterior_from_points {camera.name}")
    obj, img = P[ok].reshape(-1, 1, 3), uv[ok].reshape(-1, 1, 2)
    found, rvec, tvec = cv2.solvePnP(obj, img, camera.K, camera.dist, flags=cv2.SOLVEPNP_SQPNP)
    if not found:
        raise DataError("PnP found no pose", source=f"exterior_from_points {camera.name}")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, camera.K, camera.dist, rvec, tvec)
    return camera.with_pose(invert(T_camera_world_from_rvec_tvec(rvec, tvec)))


@dataclass(frozen=True)
class IRPlatformError(Result):
    """Result of :func:`ir_platform_error`: the IR array's platform fix against the truth, per trial.

    Attributes
    ----------
    position_error_mm : (n,) array
        ``|t_est - t_true|`` of ``T_world_platform`` (NaN where no fix).
    rotation_error_rad : (n,) array
    base_error_mm : (n,) array
        Position error of the rough ``T_world_base`` (eq. 1) through the nominal mounting.
    camera_position_error_mm : (n, n_cameras) array
        Exterior-calibration position error of each camera.
    located : (n,) bool array
        Trials with a fix (``locate_platform`` succeeded).
    statuses : tuple of str
        ``locate_platform``'s status per trial.
    success : bool
        Every trial located the platform.
    status : str
        ``"ok"`` (every trial), ``"partial"`` (some) or ``"not_located"`` (none).
    message : str
        ``"k of n trials located the platform"``.
    """

    position_error_mm: Array
    rotation_error_rad: Array
    base_error_mm: Array
    camera_position_error_mm: Array
    located: np.ndarray
    statuses: tuple[str, ...] = field(default=())

    @property
    def success(self) -> bool:
        return bool(np.all(self.located))

    @property
    def status(self) -> str:
        if self.success:
            return "ok"
        return "partial" if np.any(self.located) else "not_located"

    @property
    def message(self) -> str:
        return f"{int(np.sum(self.located))} of {np.size(self.located)} trials located the platform"

    @property
    def mean_mm(self) -> float:
        return float(np.nanmean(self.position_error_mm))

    @property
    def max_mm(self) -> float:
        return float(np.nanmax(self.position_error_mm))


def ir_platform_error(
    nominal_cameras: Sequence[Camera],
    markers: PlatformMarkers,
    T_world_platform: ArrayLike,
    calibration_points_world: ArrayLike,
    rng: np.random.Generator,
    *,
    intrinsics: IntrinsicsUncertainty = IntrinsicsUncertainty(),
    pixel_sigma: float = 0.3,
    calibration_pixel_sigma: float = 0.1,
    ball_tolerance_mm: float = 0.0,
    trials: int = 10,
) -> IRPlatformError:
    """Platform-location error of the IR array when the intrinsics are known only to ``intrinsics``.

    Per trial: every camera's true intrinsics are drawn (:func:`draw_intrinsics`; true poses as
    given); each true camera sees the calibration points (noise ``calibration_pixel_sigma``) and
    its pose is estimated with the *nominal* intrinsics (:func:`exterior_from_points`); the true
    cameras see the platform balls at ``T_world_platform[t % n]`` (noise ``pixel_sigma``) and
    :func:`~aimmcal.vision.ir_array.locate_platform` on the estimated cameras gives the fix.

    Parameters
    ----------
    nominal_cameras : sequence of Camera
        Calibrated intrinsics and the *true* poses (world, mm).
    markers : PlatformMarkers
    T_world_platform : (4, 4) or (n, 4, 4) array_like
        True platform poses to test (cycled over the trials).
    calibration_points_world : (m, 3) array_like
        Points of known world position for the exterior calibration (e.g. board corners).
    rng : numpy.random.Generator
    intrinsics : IntrinsicsUncertainty
        Zero everywhere for the reference (exact intrinsics).
    pixel_sigma, calibration_pixel_sigma : float
        Centroid / corner noise (px).
    ball_tolerance_mm : float
        Tolerance of the balls' positions on the platform (the estimator keeps the design
        layout): each axis of each ball off by ``N(0, (tol / 2)^2)`` per trial. Default 0.
    trials : int

    Returns
    -------
    IRPlatformError
    """
    from aimmcal.simulation.vision import observe_points  # the balls seen by the true cameras

    if trials < 1:
        raise DataError(f"trials must be >= 1, got {trials}", source="ir_platform_error")
    if not (np.isfinite(ball_tolerance_mm) and ball_tolerance_mm >= 0):
        raise DataError(f"ball_tolerance_mm must be finite and >= 0, got {ball_tolerance_mm}", source="ir_platform_error")
    Tp = check_transform(T_world_platform, "T_world_platform").reshape(-1, 4, 4)
    P = check_points(calibration_points_world, "calibration_points_world").reshape(-1, 3)
    n_cam = len(nominal_cameras)
    pos, rot, base, cam_err, ok, status = [], [], [], np.zeros((trials, n_cam)), [], []
    for t in range(trials):
        true = [draw_intrinsics(c, rng, intrinsics) for c in nominal_cameras]
        est = []
        for i, (nom, tc) in enumerate(zip(nominal_cameras, true, strict=True)):
            pr = project(tc, P)
            uv = np.where(pr.in_image[:, None], pr.pixels + rng.normal(0.0, calibration_pixel_sigma, pr.pixels.shape), np.nan)
            e = exterior_from_points(nom, P, uv)
            est.append(e)
            cam_err[t, i] = np.linalg.norm(e.centre_world - tc.centre_world)
        T_true = Tp[t % Tp.shape[0]]
        balls = markers.points_platform + rng.normal(0.0, ball_tolerance_mm / 2.0, markers.points_platform.shape)
        px = observe_points(true, apply(T_true, balls), pixel_sigma=pixel_sigma, rng=rng)
        fix = locate_platform(est, px, markers)
        ok.append(fix.success)
        status.append(fix.status)
        if fix.success and fix.T_world_platform is not None and fix.T_world_base is not None:
            pos.append(float(np.linalg.norm(fix.T_world_platform[:3, 3] - T_true[:3, 3])))
            rot.append(float(rotation_angle(fix.T_world_platform[:3, :3] @ T_true[:3, :3].T)))
            base.append(float(np.linalg.norm(fix.T_world_base[:3, 3] - (T_true @ markers.T_platform_base)[:3, 3])))
        else:
            pos.append(np.nan)
            rot.append(np.nan)
            base.append(np.nan)
    return IRPlatformError(np.array(pos), np.array(rot), np.array(base), cam_err, np.array(ok), tuple(status))
