"""Pinhole cameras with lens distortion, in the OpenCV convention.

Camera frame (OpenCV "optical" frame): origin at the projection centre, **z forward** along
the optical axis, **x right** and **y down** in the image. Pixel ``(u, v)``: ``u`` along the
image columns (right), ``v`` along the rows (down); the centre of the top-left pixel is
``(0, 0)``. The pose of a camera is ``T_world_camera`` (the camera frame in the world), so
``p_camera = invert(T_world_camera) @ p_world``; OpenCV's ``rvec, tvec`` describe the inverse,
``T_camera_world``.

Distortion is OpenCV's five-coefficient Brown–Conrady model ``(k1, k2, p1, p2, k3)``.
Lengths in millimetres, angles in radians.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.result import Result
from aimmcal.transforms import Array, apply, check_points, check_transform, invert

__all__ = [
    "Camera",
    "Projection",
    "T_camera_world_from_rvec_tvec",
    "look_at",
    "normalized_rays",
    "project",
    "project_many",
    "rvec_tvec_from_T_camera_world",
]


def _readonly(a: ArrayLike) -> Array:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


#: Largest image width or height accepted (px): bounds the memory of rendered images.
MAX_IMAGE_SIDE = 20_000


@dataclass(frozen=True)
class Camera:
    """A calibrated pinhole camera (intrinsics, distortion, pose). Immutable.

    Attributes
    ----------
    K : (3, 3) array
        Intrinsic matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (pixels).
    dist : (5,) array
        OpenCV distortion ``(k1, k2, p1, p2, k3)`` (dimensionless).
    width, height : int
        Image size (pixels).
    T_world_camera : (4, 4) array
        Pose of the camera (OpenCV optical frame) in the world (mm).
    name : str
        Identifier used in camera files and detection CSVs.
    """

    K: Array
    dist: Array
    width: int
    height: int
    T_world_camera: Array = field(default_factory=lambda: _readonly(np.eye(4)))
    name: str = "camera"

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=float)
        if K.shape != (3, 3) or not np.isfinite(K).all():
            raise DataError(f"K must be a finite (3, 3) matrix, got shape {K.shape}", source=self.name)
        if K[0, 0] <= 0 or K[1, 1] <= 0 or abs(K[0, 1]) > 0 or np.any(K[2] != [0, 0, 1]) or np.any(K[1, 0] != 0):
            raise DataError("K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0", source=self.name)
        d = np.asarray(self.dist, dtype=float).reshape(-1)
        if d.shape != (5,) or not np.isfinite(d).all():
            raise DataError(f"dist must be 5 finite numbers (k1, k2, p1, p2, k3), got {d.shape}", source=self.name)
        if not (0 < int(self.width) <= MAX_IMAGE_SIDE and 0 < int(self.height) <= MAX_IMAGE_SIDE):
            raise DataError(
                f"image size must be from 1 to {MAX_IMAGE_SIDE} px per side, got {self.width}x{self.height}", source=self.name
            )
        T = check_transform(self.T_world_camera, f"{self.name}.T_world_camera")
        object.__setattr__(self, "K", _readonly(K))
        object.__setattr__(self, "dist", _readonly(d))
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "T_world_camera", _readonly(T))

    @classmethod
    def from_intrinsics(
        cls,
        *,
        fx: float,
        fy: float | None = None,
        cx: float | None = None,
        cy: float | None = None,
        width: int,
        height: int,
        dist: ArrayLike | None = None,
        T_world_camera: ArrayLike | None = None,
        name: str = "camera",
    ) -> Camera:
        """Build a camera from focal lengths and principal point (pixels).

        ``fy`` defaults to ``fx``; ``(cx, cy)`` to the image centre ``((w-1)/2, (h-1)/2)``.

        >>> cam = Camera.from_intrinsics(fx=1000, width=640, height=480)
        >>> cam.K[0, 2], cam.K[1, 2]
        (np.float64(319.5), np.float64(239.5))
        """
        fy = fx if fy is None else fy
        cx = (width - 1) / 2 if cx is None else cx
        cy = (height - 1) / 2 if cy is None else cy
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return cls(
            K=K,
            dist=np.zeros(5) if dist is None else np.asarray(dist, dtype=float),
            width=width,
            height=height,
            T_world_camera=np.eye(4) if T_world_camera is None else np.asarray(T_world_camera, dtype=float),
            name=name,
        )

    @functools.cached_property
    def T_camera_world(self) -> Array:
        """``invert(T_world_camera)``: maps world points into the camera frame (read-only; once per camera)."""
        return _readonly(invert(self.T_world_camera))

    @functools.cached_property
    def _rvec_tvec(self) -> tuple[Array, Array]:
        """OpenCV's ``(rvec, tvec)`` of :attr:`T_camera_world` (read-only; once per camera: every projection asks)."""
        rvec, tvec = rvec_tvec_from_T_camera_world(self.T_camera_world)
        return _readonly(rvec), _readonly(tvec)

    @functools.cached_property
    def at_origin(self) -> Camera:
        """This camera at the identity pose (``with_pose(np.eye(4))``, once per camera): for work in its own frame.

        The camera itself when its pose is already the identity, bit for bit.
        """
        if self.T_world_camera.tobytes() == np.eye(4).tobytes():
            return self
        return self.with_pose(np.eye(4))

    @property
    def centre_world(self) -> Array:
        """Projection centre in the world (mm), shape ``(3,)``."""
        return np.array(self.T_world_camera[:3, 3])

    def with_pose(self, T_world_camera: ArrayLike) -> Camera:
        """The same camera at another pose ``T_world_camera`` (4, 4)."""
        return replace(self, T_world_camera=np.asarray(T_world_camera, dtype=float))

    def max_normalized_radius(self) -> float:
        """Largest ``sqrt(x² + y²)`` of undistorted normalised coordinates inside the image.

        Points beyond 1.05 × this radius are never reported as visible: the distortion
        polynomial folds back outside the calibrated field and would map them into the image.
        """
        # computed once per intrinsics (every projection asks): the arrays are read-only
        return _max_normalized_radius(self.K.tobytes() + self.dist.tobytes(), self.width, self.height)


def rvec_tvec_from_T_camera_world(T_camera_world: ArrayLike) -> tuple[Array, Array]:
    """OpenCV ``(rvec, tvec)`` (rad, mm), each ``(3,)``, of ``T_camera_world`` (4, 4)."""
    T = np.asarray(T_camera_world, dtype=float)
    rvec, _ = cv2.Rodrigues(T[:3, :3])
    return rvec.reshape(3), T[:3, 3].copy()


def T_camera_world_from_rvec_tvec(rvec: ArrayLike, tvec: ArrayLike) -> Array:
    """``T_camera_world`` (4, 4) from OpenCV's ``rvec`` (rad) and ``tvec`` (mm)."""
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3, 1))
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(tvec, dtype=float).reshape(3)
    return T


@dataclass(frozen=True)
class Projection(Result):
    """Result of :func:`project`: per point, and the batch as a whole.

    Attributes
    ----------
    pixels : (..., 2) array
        Distorted pixel coordinates ``(u, v)``; NaN for points behind the camera or outside
        the calibrated field of view.
    depth : (...,) array
        z coordinate in the camera frame (mm); negative behind the camera.
    in_image : (...,) bool array
        In front of the camera (depth > ``min_depth``), inside the calibrated field and inside
        the image rectangle ``[-0.5, w - 0.5) × [-0.5, h - 0.5)``.
    success : bool
        Every point in the image.
    status : str
        ``"ok"`` (every point), ``"partly_out_of_view"`` (some) or ``"out_of_view"`` (none).
    message : str
        ``"k of n points in the image"``.
    """

    pixels: Array
    depth: Array
    in_image: Array

    @property
    def success(self) -> bool:
        return bool(np.all(self.in_image))

    @property
    def status(self) -> str:
        if self.success:
            return "ok"
        return "partly_out_of_view" if np.any(self.in_image) else "out_of_view"

    @property
    def message(self) -> str:
        return f"{int(np.sum(self.in_image))} of {np.size(self.in_image)} points in the image"


@functools.lru_cache(maxsize=256)
def _max_normalized_radius(intrinsics: bytes, w: int, h: int) -> float:
    """:meth:`Camera.max_normalized_radius` for ``K`` (9 doubles) then ``dist`` (5 doubles) as bytes."""
    v = np.frombuffer(intrinsics, dtype=float)
    K, dist = v[:9].reshape(3, 3), v[9:]
    edge = np.array(
        [
            [0, 0],
            [w - 1, 0],
            [0, h - 1],
            [w - 1, h - 1],
            [(w - 1) / 2, 0],
            [0, (h - 1) / 2],
            [w - 1, (h - 1) / 2],
            [(w - 1) / 2, h - 1],
        ],
        dtype=float,
    )
    xy = cv2.undistortPoints(edge.reshape(-1, 1, 2), K, dist).reshape(-1, 2)
    return float(np.sqrt((xy**2).sum(axis=1)).max())


def project(camera: Camera, points_world: ArrayLike, *, min_depth: float = 1.0) -> Projection:
    """Project world points into the image with :func:`cv2.projectPoints`.

    ``pixel = K · distort((x/z, y/z))`` with ``(x, y, z) = T_camera_world · p_world``
    (OpenCV's pinhole model; in the paper the cameras of Sec. IV.C).

    Parameters
    ----------
    camera : Camera
    points_world : (..., 3) array_like
        Points in the world frame (mm).
    min_depth : float
        Points closer than this (mm) in front of the camera are not visible.

    Returns
    -------
    Projection

    Examples
    --------
    >>> cam = Camera.from_intrinsics(fx=1000, width=640, height=480)
    >>> project(cam, [10.0, -20.0, 1000.0]).pixels
    array([329.5, 219.5])
    """
    p = check_points(points_world, "points_world")
    shape = p.shape[:-1]
    flat = p.reshape(-1, 3)
    pc = apply(camera.T_camera_world, flat)
    depth = pc[:, 2]
    rvec, tvec = camera._rvec_tvec
    if flat.shape[0]:
        uv, _ = cv2.projectPoints(flat.reshape(-1, 1, 3), rvec, tvec, camera.K, camera.dist)
        uv = uv.reshape(-1, 2)
    else:
        uv = np.zeros((0, 2))
    front = depth > min_depth
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.sqrt(pc[:, 0] ** 2 + pc[:, 1] ** 2) / np.where(front, depth, 1.0)
    ok = front & (r <= 1.05 * camera.max_normalized_radius())
    uv = np.where(ok[:, None], uv, np.nan)
    inside = ok & (uv[:, 0] >= -0.5) & (uv[:, 0] < camera.width - 0.5)
    inside &= (uv[:, 1] >= -0.5) & (uv[:, 1] < camera.height - 0.5)
    return Projection(pixels=uv.reshape(shape + (2,)), depth=depth.reshape(shape), in_image=inside.reshape(shape))


def project_many(cameras: Sequence[Camera], points_world: ArrayLike, *, min_depth: float = 1.0) -> Projection:
    """:func:`project` of the same points into each camera: arrays with a leading camera axis.

    ``pixels`` ``(n_cameras, ..., 2)``, ``depth`` and ``in_image`` ``(n_cameras, ...)``; each
    camera's slice is bit for bit what :func:`project` returns for it (the points are checked
    once, the camera-frame coordinates computed in one batch, ``cv2.projectPoints`` per camera).
    """
    p = check_points(points_world, "points_world")
    shape = p.shape[:-1]
    flat = p.reshape(-1, 3)
    n_cam = len(cameras)
    Tcw = np.array([cam.T_camera_world for cam in cameras]).reshape(n_cam, 4, 4)
    pc = np.einsum("cij,nj->cni", Tcw[:, :3, :3], flat) + Tcw[:, None, :3, 3]  # as apply(), per camera
    depth = pc[..., 2]
    uv = np.zeros((n_cam, flat.shape[0], 2))
    if flat.shape[0]:
        pts = flat.reshape(-1, 1, 3)
        for c, cam in enumerate(cameras):
            rvec, tvec = cam._rvec_tvec
            uv[c] = cv2.projectPoints(pts, rvec, tvec, cam.K, cam.dist)[0].reshape(-1, 2)
    front = depth > min_depth
    limit = np.array([1.05 * cam.max_normalized_radius() for cam in cameras])[:, None]
    width = np.array([cam.width - 0.5 for cam in cameras], dtype=float)[:, None]
    height = np.array([cam.height - 0.5 for cam in cameras], dtype=float)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.sqrt(pc[..., 0] ** 2 + pc[..., 1] ** 2) / np.where(front, depth, 1.0)
    ok = front & (r <= limit)
    uv = np.where(ok[..., None], uv, np.nan)
    inside = ok & (uv[..., 0] >= -0.5) & (uv[..., 0] < width)
    inside &= (uv[..., 1] >= -0.5) & (uv[..., 1] < height)
    return Projection(
        pixels=uv.reshape((n_cam,) + shape + (2,)), depth=depth.reshape((n_cam,) + shape), in_image=inside.reshape((n_cam,) + shape)
    )


def normalized_rays(camera: Camera, pixels: ArrayLike) -> Array:
    """Undistorted viewing rays ``(x, y, 1)`` in the camera frame, shape ``(..., 3)``.

    The inverse of :func:`project` up to depth: ``(x, y)`` = :func:`cv2.undistortPoints` of the
    pixels (iterative inversion of the distortion model).
    """
    uv = np.asarray(pixels, dtype=float)
    if uv.ndim < 1 or uv.shape[-1] != 2:
        raise DataError(f"pixels must have shape (..., 2), got {uv.shape}", source="normalized_rays")
    flat = uv.reshape(-1, 1, 2)
    if flat.shape[0]:
        xy = cv2.undistortPoints(
            flat, camera.K, camera.dist, criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
        ).reshape(-1, 2)
    else:
        xy = np.zeros((0, 2))
    out = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)
    return out.reshape(uv.shape[:-1] + (3,))


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)) -> Array:
    """``T_world_camera`` of a camera at ``eye`` looking at ``target`` (both (3,), mm).

    The optical axis z points from ``eye`` to ``target``; image "down" (y) is the component
    of ``-up`` orthogonal to z, and x = y × z (right in the image).

    >>> T = look_at([0, -1000, 0], [0, 0, 0])
    >>> np.round(T[:3, :3], 12) + 0.0  # + 0.0: no negative zeros
    array([[ 1.,  0.,  0.],
           [ 0.,  0.,  1.],
           [ 0., -1.,  0.]])
    """
    eye = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - eye
    n = np.linalg.norm(z)
    if n == 0:
        raise DataError("eye and target coincide", source="look_at")
    z = z / n
    up = np.asarray(up, dtype=float)
    y = -up + (up @ z) * z
    ny = np.linalg.norm(y)
    if ny < 1e-9 * np.linalg.norm(up):
        raise DataError("viewing direction is parallel to 'up'", source="look_at")
    y = y / ny
    x = np.cross(y, z)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T
