"""Infrared camera array: N-view triangulation of reflective balls and the platform pose (eq. 1).

The array's cameras share fields of view over the hall (Sec. IV.C, driving mode). Each camera
reports the image centroids of the reflective balls on the mobile platform, labelled by ball
(the vendor's rigid-body tracking does the labelling; the layout is asymmetric for that
reason). Points seen by two or more cameras are triangulated — linear DLT, then Gauss–Newton
on the reprojection error — and the ball layout is fitted rigidly to them, giving
``T_world_platform`` and, through the fixed platform–base mounting, the rough

    T_world_base = T_world_platform · T_platform_base                          (1)

(the paper writes eq. (1) through the camera frame {I}; the cameras here are already in the
world through their exterior calibration, eq. (7)).

Detections are ``(n_cameras, n_points, 2)`` pixel arrays with NaN where a camera did not see
a point. Lengths in mm, pixels in pixels.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from aimmcal._threads import single_blas_thread
from aimmcal.errors import DataError
from aimmcal.registration import fit_rigid
from aimmcal.result import Result
from aimmcal.transforms import Array, apply, check_points, check_transform
from aimmcal.vision.camera import Camera, normalized_rays, project_many

__all__ = [
    "PlatformFix",
    "PlatformMarkers",
    "Triangulation",
    "locate_platform",
    "triangulate",
    "view_counts",
]


def _check_detections(cameras: Sequence[Camera], pixels: ArrayLike) -> Array:
    uv = np.asarray(pixels, dtype=float)
    if uv.ndim != 3 or uv.shape[0] != len(cameras) or uv.shape[2] != 2:
        raise DataError(f"detections must be (n_cameras={len(cameras)}, n_points, 2), got {uv.shape}", source="detections")
    if np.isinf(uv).any():
        raise DataError("infinite pixel coordinate (use NaN for 'not seen')", source="detections")
    return uv


def view_counts(cameras: Sequence[Camera], points_world: ArrayLike) -> Array:
    """Number of cameras whose image contains each point, shape ``(...)`` of ``points_world``."""
    p = check_points(points_world, "points_world")
    if len(cameras) == 0:
        return np.zeros(p.shape[:-1], dtype=int)
    return project_many(cameras, p).in_image.sum(axis=0)


@dataclass(frozen=True)
class Triangulation(Result):
    """Result of :func:`triangulate`: per point, and the batch as a whole.

    Attributes
    ----------
    points : (n, 3) array
        Triangulated points in the world (mm); NaN where not ``triangulated``.
    n_views : (n,) int array
        Cameras that saw each point.
    triangulated : (n,) bool array
        Seen by at least ``min_views`` cameras with a triangulation angle of at least
        ``min_angle`` and a converged refinement.
    rms_px : (n,) array
        RMS reprojection residual per point (pixels); NaN where not triangulated.
    statuses : (n,) array of str
        ``"ok"``, ``"not_enough_views"`` or ``"weak_geometry"``.
    success : bool
        Every point triangulated.
    status : str
        ``"ok"`` (every point), ``"partial"`` (some) or ``"not_triangulated"`` (none).
    message : str
        ``"k of n points triangulated"``.
    """

    points: Array
    n_views: Array
    triangulated: Array
    rms_px: Array
    statuses: Array

    @property
    def success(self) -> bool:
        return bool(np.all(self.triangulated))

    @property
    def status(self) -> str:
        if self.success:
            return "ok"
        return "partial" if np.any(self.triangulated) else "not_triangulated"

    @property
    def message(self) -> str:
        return f"{int(np.sum(self.triangulated))} of {np.size(self.triangulated)} points triangulated"


def _nan_to_zero(X: Array) -> Array:
    """``np.nan_to_num(X)`` (NaN to 0, ±inf to the largest finite numbers), its cheap path when no entry is infinite."""
    if np.isinf(X).any():
        return np.nan_to_num(X)
    return np.where(np.isnan(X), 0.0, X)


#: Gauss–Newton step (m, centred and scaled world) below which :func:`triangulate` stops iterating.
GN_STOP_STEP_M = 1e-12


def triangulate(
    cameras: Sequence[Camera],
    pixels: ArrayLike,
    *,
    min_views: int = 2,
    min_angle: float = np.radians(2.0),
    iterations: int = 8,
) -> Triangulation:
    """N-view triangulation: linear DLT then Gauss–Newton on the reprojection error.

    Parameters
    ----------
    cameras : sequence of Camera
        Calibrated cameras (estimated poses).
    pixels : (n_cameras, n, 2) array_like
        Detections, NaN where a camera did not see the point.
    min_views : int
        Fewest cameras for a point to count (at least 2).
    min_angle : float
        Smallest largest angle between two viewing rays of a point (rad).
    iterations : int
        Most Gauss–Newton iterations of the refinement; it stops when no point's step exceeds
        :data:`GN_STOP_STEP_M` (in the centred world scaled to metres: 1e-9 mm).

    Returns
    -------
    Triangulation

    Notes
    -----
    Each view gives normalised undistorted coordinates ``(x, y)`` (:func:`cv2.undistortPoints`)
    and the rows ``x P₃ - P₁``, ``y P₃ - P₂`` of the homogeneous system ``A X = 0`` with
    ``P = [R | t]`` of ``T_camera_world`` (world coordinates centred and scaled to metres for
    conditioning); the DLT solution is the last right singular vector, for all points at once.
    The refinement minimises ``Σ f_c² |(x, y) - π(R_c X + t_c)|²`` (``f_c`` the mean focal
    length, so the residuals are about pixels) with the analytic Jacobian, batched over points.
    """
    if min_views < 2:
        raise DataError(f"min_views must be >= 2, got {min_views}", source="triangulate")
    uv = _check_detections(cameras, pixels)
    seen = ~np.isnan(uv).any(axis=2)  # (n_cam, n)
    n_views = seen.sum(axis=0)
    enough = n_views >= min_views
    xy = _normalised_detections(cameras, uv, seen)
    frames = _CentredFrames.of(cameras)
    f = np.array([0.5 * (cam.K[0, 0] + cam.K[1, 1]) for cam in cameras])  # (n_cam,) mean focal lengths
    with single_blas_thread():
        X = _dlt(xy, seen, enough, frames)
        X = _gauss_newton(X, xy, seen & enough[None, :], enough, frames, f, iterations)
    rms, geom_ok = _triangulation_quality(X, xy, seen, enough, frames, f, n_views, min_angle)
    status = np.where(~enough, "not_enough_views", np.where(geom_ok, "ok", "weak_geometry"))
    points = np.where(geom_ok[:, None], X * frames.scale + frames.shift, np.nan)
    return Triangulation(
        points=points, n_views=n_views, triangulated=geom_ok, rms_px=np.where(geom_ok, rms, np.nan), statuses=status
    )


def _normalised_detections(cameras: Sequence[Camera], uv: Array, seen: Array) -> Array:
    """Normalised undistorted coordinates ``(n_cam, n, 2)`` of the seen detections (0 elsewhere).

    Undistorted once per set of intrinsics (each pixel is undistorted on its own, so the cameras
    that share K and dist share one call).
    """
    xy = np.zeros((*uv.shape[:2], 2))
    groups: dict[bytes, list[int]] = {}
    for c, cam in enumerate(cameras):
        groups.setdefault(cam.K.tobytes() + cam.dist.tobytes(), []).append(c)
    for members in groups.values():
        sel = np.zeros_like(seen)
        sel[members] = seen[members]
        if sel.any():
            xy[sel] = normalized_rays(cameras[members[0]], uv[sel])[:, :2]
    return xy


@dataclass(frozen=True)
class _CentredFrames:
    """The cameras' ``T_camera_world`` on the world centred at the cameras' mean centre and scaled to metres.

    ``X_world = X · scale + shift``; camera ``c`` sees ``R[c] X + t[c]``.
    """

    R: Array  # (n_cam, 3, 3)
    t: Array  # (n_cam, 3)
    shift: Array  # (3,) mm
    scale: float
    centres: Array  # (n_cam, 3) camera centres in the world (mm)

    @classmethod
    def of(cls, cameras: Sequence[Camera]) -> _CentredFrames:
        centres = np.array([cam.centre_world for cam in cameras])
        shift = centres.mean(axis=0)
        scale = 1000.0
        Tcw = np.array([cam.T_camera_world for cam in cameras])
        R = Tcw[:, :3, :3]
        t = (Tcw[:, :3, 3] + np.einsum("cij,j->ci", R, shift)) / scale  # camera from centred, scaled world
        return cls(R, t, shift, scale, centres)

    def camera_points(self, X: Array) -> Array:
        """``R_c X + t_c`` (n_cam, n, 3) of centred points ``X`` (n, 3); NaN points as 0."""
        return np.einsum("cij,nj->cni", self.R, _nan_to_zero(X)) + self.t[:, None, :]


def _dlt(xy: Array, seen: Array, enough: Array, frames: _CentredFrames) -> Array:
    """Linear triangulation (centred, scaled world): the last right singular vector of ``A X = 0``; NaN unless ``enough``."""
    P = np.concatenate([frames.R, frames.t[:, :, None]], axis=2)  # (n_cam, 3, 4)
    rows_x = xy[..., 0, None] * P[:, None, 2, :] - P[:, None, 0, :]  # (n_cam, n, 4)
    rows_y = xy[..., 1, None] * P[:, None, 2, :] - P[:, None, 1, :]
    A = np.concatenate([rows_x, rows_y], axis=0) * np.concatenate([seen, seen], axis=0)[..., None]
    A = np.swapaxes(A, 0, 1)  # (n, 2 n_cam, 4)
    sq = A * A
    norms = np.sqrt(((sq[..., 0] + sq[..., 1]) + sq[..., 2]) + sq[..., 3])[..., None]  # np.linalg.norm(A, axis=2)
    A = A / np.where(norms > 0, norms, 1.0)
    X = np.full((xy.shape[1], 3), np.nan)
    if enough.any():
        _, _, Vt = np.linalg.svd(A[enough])
        Xh = Vt[:, -1, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            X[enough] = Xh[:, :3] / Xh[:, 3:4]
    return X


def _gauss_newton(X: Array, xy: Array, w: Array, enough: Array, frames: _CentredFrames, f: Array, iterations: int) -> Array:
    """At most ``iterations`` Gauss–Newton steps on ``Σ f_c² |(x, y) - π(R_c X + t_c)|²`` (weights ``w``), batched over points.

    Stops when no point's step exceeds :data:`GN_STOP_STEP_M` (converged quadratically).
    """
    R = frames.R
    n_pts = X.shape[0]
    fw = f[:, None, None, None] * w[..., None, None]  # the Jacobian's row weights (fixed)
    dproj = np.zeros((R.shape[0], n_pts, 2, 3))  # its entries (0, 1) and (1, 0) stay zero
    for _ in range(iterations):
        Xc = frames.camera_points(X)  # (n_cam, n, 3)
        z = np.where(np.abs(Xc[..., 2]) > 1e-12, Xc[..., 2], 1e-12)
        proj = Xc[..., :2] / z[..., None]
        r = (xy - proj) * f[:, None, None] * w[..., None]  # (n_cam, n, 2)
        iz, z2 = 1 / z, z**2
        dproj[..., 0, 0] = iz
        dproj[..., 1, 1] = iz
        dproj[..., 0, 2] = -Xc[..., 0] / z2
        dproj[..., 1, 2] = -Xc[..., 1] / z2
        J = np.einsum("cnij,cjk->cnik", dproj, R) * fw
        H = np.einsum("cnik,cnil->nkl", J, J)
        g = np.einsum("cnik,cni->nk", J, r)
        ok = enough & (np.linalg.det(H[..., :, :]) > 0)
        if not ok.any():
            break
        step = np.zeros((n_pts, 3))
        step[ok] = np.linalg.solve(H[ok], g[ok][..., None])[..., 0]
        X = np.where(ok[:, None], X + step, X)
        if not np.abs(step[ok]).max() > GN_STOP_STEP_M:
            break  # the remaining steps would move no point by 1e-9 mm
    return X


def _triangulation_quality(
    X: Array, xy: Array, seen: Array, enough: Array, frames: _CentredFrames, f: Array, n_views: Array, min_angle: float
) -> tuple[Array, Array]:
    """RMS reprojection residual per point (px), and which points count: enough views, in front of
    every camera that saw them, finite, and a triangulation angle (the largest between two viewing
    rays) of at least ``min_angle``."""
    Xc = frames.camera_points(X)
    in_front = ((Xc[..., 2] > 0) | ~seen).all(axis=0)
    z = np.where(np.abs(Xc[..., 2]) > 1e-12, Xc[..., 2], 1e-12)
    res = (xy - Xc[..., :2] / z[..., None]) * f[:, None, None] * seen[..., None]
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt((res**2).sum(axis=(0, 2)) / np.maximum(n_views, 1))
    ray_dirs = (X[None, :, :] * frames.scale + frames.shift) - frames.centres[:, None, :]
    ray_dirs = ray_dirs / np.linalg.norm(ray_dirs, axis=2, keepdims=True)
    cosang = np.einsum("ani,bni->nab", ray_dirs, ray_dirs)
    pair = seen.T[:, :, None] & seen.T[:, None, :]
    with np.errstate(invalid="ignore"):
        max_angle = np.where(pair, np.arccos(np.clip(cosang, -1, 1)), 0.0).max(axis=(1, 2))
    return rms, enough & in_front & np.isfinite(X).all(axis=1) & (max_angle >= min_angle)


@dataclass(frozen=True)
class PlatformMarkers:
    """Reflective balls on the mobile platform and the platform–base mounting.

    Attributes
    ----------
    points_platform : (n, 3) array
        Ball centres in the platform frame (mm), asymmetric layout, n >= 3, not collinear.
    T_platform_base : (4, 4) array
        Pose of the manipulator base on the platform (fixed mounting, mm).
    """

    points_platform: Array
    T_platform_base: Array

    def __post_init__(self) -> None:
        p = check_points(self.points_platform, "points_platform")
        if p.ndim != 2 or p.shape[0] < 3:
            raise DataError(f"need (n >= 3, 3) ball positions, got {p.shape}", source="PlatformMarkers")
        object.__setattr__(self, "points_platform", p)
        object.__setattr__(self, "T_platform_base", check_transform(self.T_platform_base, "T_platform_base"))


@dataclass(frozen=True)
class PlatformFix(Result):
    """Result of :func:`locate_platform` (the cm-level level of the guidance; callers ``require(NotMeasurableError)``).

    Attributes
    ----------
    success : bool
        The platform was located.
    status : str
        ``"ok"``, ``"not_enough_views"`` (fewer than ``min_points`` balls triangulated) or
        ``"inconsistent"`` (the rigid fit residual exceeds ``max_rms_mm``).
    T_world_platform, T_world_base : (4, 4) array or None
        Platform pose and the rough base pose of eq. (1) (mm); None unless ok.
    points_used : (n,) bool array
        Balls that entered the fit.
    rms_mm : float
        RMS distance between triangulated balls and the fitted layout (mm).
    triangulation : Triangulation
    message : str
    """

    success: bool
    status: str
    T_world_platform: Array | None
    T_world_base: Array | None
    points_used: Array
    rms_mm: float
    triangulation: Triangulation
    message: str


def locate_platform(
    cameras: Sequence[Camera],
    pixels: ArrayLike,
    markers: PlatformMarkers,
    *,
    min_points: int = 3,
    max_rms_mm: float = 15.0,
    min_views: int = 2,
) -> PlatformFix:
    """Platform pose from IR detections of its balls, and the rough ``T_world_base`` (eq. 1).

    Parameters
    ----------
    cameras : sequence of Camera
        The calibrated IR cameras (estimated exterior poses).
    pixels : (n_cameras, n_balls, 2) array_like
        Ball centroids per camera, NaN where not seen.
    markers : PlatformMarkers
    min_points : int
        Fewest triangulated balls for a fix (>= 3).
    max_rms_mm : float
        Largest acceptable RMS of the rigid fit (mm): a larger one means a wrong detection.
    min_views : int
        Passed to :func:`triangulate`.

    Returns
    -------
    PlatformFix
    """
    if min_points < 3:
        raise DataError(f"min_points must be >= 3, got {min_points}", source="locate_platform")
    uv = _check_detections(cameras, pixels)
    if uv.shape[1] != markers.points_platform.shape[0]:
        raise DataError(
            f"detections have {uv.shape[1]} points, the platform has {markers.points_platform.shape[0]} balls",
            source="locate_platform",
        )
    tri = triangulate(cameras, uv, min_views=min_views)
    used = tri.triangulated
    n = int(used.sum())
    if n < min_points:
        return PlatformFix(
            False,
            "not_enough_views",
            None,
            None,
            used,
            float("nan"),
            tri,
            f"only {n} platform balls seen by >= {min_views} cameras, need {min_points}",
        )
    try:
        fit = fit_rigid(tri.points[used], markers.points_platform[used])
    except DataError as exc:
        return PlatformFix(False, "not_enough_views", None, None, used, float("nan"), tri, f"rigid fit: {exc}")
    if fit.rms > max_rms_mm:
        return PlatformFix(
            False,
            "inconsistent",
            None,
            None,
            used,
            fit.rms,
            tri,
            f"ball layout does not fit the triangulated points (rms {fit.rms:.1f} mm > {max_rms_mm} mm)",
        )
    T_wp = fit.T_a_b
    return PlatformFix(True, "ok", T_wp, T_wp @ markers.T_platform_base, used, fit.rms, tri, "ok")


def platform_balls_world(markers: PlatformMarkers, T_world_platform: ArrayLike) -> Array:
    """Ball centres in the world (mm), ``(n, 3)``, for a platform at ``T_world_platform``."""
    return apply(check_transform(T_world_platform, "T_world_platform"), markers.points_platform)
