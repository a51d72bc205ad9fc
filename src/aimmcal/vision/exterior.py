"""Exterior calibration of cameras from calibration boards on base stations (paper eq. 7).

A chessboard is mounted at a known pose ``T_station_board`` on a base station whose pose
``T_world_station`` comes from the metrology network (Sec. IV.B). A camera that sees the board
finds its inner corners (:func:`cv2.findChessboardCornersSB` + :func:`cv2.cornerSubPix`) and its
pose relative to the board by PnP, so that

    T_world_camera = T_world_station · T_station_board · T_board_camera        (7)

With several boards in view, all corners are expressed in the world first and one PnP is
solved over all of them (for a single board this is exactly eq. 7).

Board frame: origin at the first inner corner, x along the rows of ``cols`` inner corners,
y along the columns, z into the board (the printed face looks along -z, see
:mod:`aimmcal.simulation.render`). The square diagonally outside the first corner is black; with
one odd and one even inner-corner count the opposite outside square is white, which fixes the
180° ambiguity of the detected corner order.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from aimmcal.errors import DataError, NotMeasurableError
from aimmcal.result import Result
from aimmcal.transforms import Array, apply, check_transform, invert
from aimmcal.vision.camera import Camera, T_camera_world_from_rvec_tvec, project
from aimmcal.vision.planar import PlanarTarget

__all__ = [
    "BoardView",
    "Chessboard",
    "ChessboardDetection",
    "ExteriorCalibration",
    "board_region",
    "calibrate_exterior",
    "calibrate_ir_cameras",
    "detect_chessboard",
]


@dataclass(frozen=True)
class Chessboard:
    """A chessboard calibration target.

    Attributes
    ----------
    cols, rows : int
        Inner corners per row and per column; one must be odd and the other even.
    square_mm : float
        Side of a square (mm).
    margin_mm : float
        White border around the outer squares (mm).
    """

    cols: int = 9
    rows: int = 6
    square_mm: float = 100.0
    margin_mm: float = 50.0

    def __post_init__(self) -> None:
        if self.cols < 3 or self.rows < 3 or (self.cols + self.rows) % 2 == 0:
            raise DataError(
                f"need >= 3 inner corners each way, one count odd and one even; got {self.cols}x{self.rows}",
                source="Chessboard",
            )
        if not self.square_mm > 0 or self.margin_mm < 0:
            raise DataError("square_mm must be > 0 and margin_mm >= 0", source="Chessboard")

    @property
    def corners(self) -> Array:
        """Inner corners in the board frame, ``(rows·cols, 3)`` (mm), in OpenCV's order."""
        j, i = np.meshgrid(np.arange(self.rows), np.arange(self.cols), indexing="ij")
        s = self.square_mm
        return np.stack([i.ravel() * s, j.ravel() * s, np.zeros(i.size)], axis=1)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """The plate's rectangle (xmin, xmax, ymin, ymax) in the board frame (mm)."""
        s, m = self.square_mm, self.margin_mm
        return (-s - m, self.cols * s + m, -s - m, self.rows * s + m)

    def target(self) -> PlanarTarget:
        """The board as a :class:`PlanarTarget` for :func:`~aimmcal.simulation.render.render_planar`."""
        s, cols, rows = self.square_mm, self.cols, self.rows

        def shade(x: Array, y: Array) -> Array:
            i = np.floor(x / s)
            j = np.floor(y / s)
            inside = (i >= -1) & (i <= cols - 1) & (j >= -1) & (j <= rows - 1)
            black = inside & ((i + j).astype(np.int64) & 1 == 0)  # integer parity: the same as % 2
            return (~black).astype(float)

        return PlanarTarget(shade=shade, extent=self.extent)


@dataclass(frozen=True)
class ChessboardDetection(Result):
    """Inner corners found in one image.

    Attributes
    ----------
    success : bool
        The board was found.
    pixels : (rows·cols, 2) array or None
        Sub-pixel corners in OpenCV's order (pixels), None when not found.
    status : str
        ``"ok"`` or ``"not_found"``.
    message : str
        ``"ok"`` or ``"chessboard not found"``.
    """

    success: bool
    pixels: Array | None
    status: str

    @property
    def message(self) -> str:
        return "ok" if self.success else "chessboard not found"


#: Downscaling of the copy in which :func:`board_region` looks for the board.
ROI_DOWNSCALE = 4


def board_region(image: NDArray[np.uint8]) -> tuple[int, int, int, int] | None:
    """The image's largest region of high local contrast, padded: ``(u0, v0, u1, v1)`` (pixels).

    A chessboard is the densest patch of strong edges in its image. The region is found on a
    copy downscaled ``ROI_DOWNSCALE``× (:func:`cv2.resize`, area averaging, which also averages
    the sensor noise down): a 3×3 morphological gradient, thresholded at a quarter of its
    maximum (and at least 8 grey levels), dilated by one cell so the squares join, and the
    largest 8-connected component kept. Its bounding box is padded by 10 % of its larger
    side (at least 24 px) and clipped to the image; ``u1``, ``v1`` are exclusive. None when the
    image has no such edges or the region covers more than half of the image (then the whole
    image is as cheap to search). Uses only the image, never a predicted projection.
    """
    img = np.asarray(image)
    h, w = img.shape
    f = ROI_DOWNSCALE
    if h < 16 * f or w < 16 * f:
        return None
    small = cv2.resize(img, (w // f, h // f), interpolation=cv2.INTER_AREA)
    grad = cv2.morphologyEx(small, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8))
    peak = int(grad.max())
    mask = (grad > max(8, peak // 4)).astype(np.uint8)
    if not mask.any():
        return None
    mask = cv2.dilate(mask, np.ones((3, 3), np.uint8))
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    x, y, bw, bh = (int(v) * f for v in stats[k, :4])
    pad = max(24, int(0.1 * max(bw, bh)))
    u0, v0, u1, v1 = max(0, x - pad), max(0, y - pad), min(w, x + bw + pad), min(h, y + bh + pad)
    if (u1 - u0) * (v1 - v0) > 0.5 * w * h:
        return None
    return u0, v0, u1, v1


#: Downscaling of the first chessboard search in :func:`detect_chessboard` (1: full resolution only).
SEARCH_DOWNSCALE = 2
#: Half window of the corner refinement after a downscaled search, as a fraction of the smallest
#: spacing between neighbouring corners (pixels): the window stops short of the next corner.
REFINE_WINDOW_FRACTION = 0.5


def _search(img: NDArray[np.uint8], size: tuple[int, int], roi: bool) -> Array | None:
    """:func:`cv2.findChessboardCornersSB` in ``img`` (in its :func:`board_region` if ``roi``); (n, 2) or None."""
    region = board_region(img) if roi else None
    if region is None:
        ok, corners = cv2.findChessboardCornersSB(img, size, flags=0)
        return corners.reshape(-1, 2).astype(float) if ok else None
    u0, v0, u1, v1 = region
    ok, corners = cv2.findChessboardCornersSB(np.ascontiguousarray(img[v0:v1, u0:u1]), size, flags=0)
    return corners.reshape(-1, 2).astype(float) + np.array([u0, v0], dtype=float) if ok else None


def _refine(img: NDArray[np.uint8], corners: Array, half_window: int) -> Array:
    out = cv2.cornerSubPix(
        img,
        corners.astype(np.float32).reshape(-1, 1, 2),
        (half_window, half_window),
        (-1, -1),
        (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 60, 1e-4),
    )
    return out.reshape(-1, 2).astype(float)


def _corner_spacing(corners: Array, board: Chessboard) -> float:
    """Smallest distance between neighbouring corners of the grid (pixels)."""
    g = corners.reshape(board.rows, board.cols, 2)
    along = np.linalg.norm(np.diff(g, axis=1), axis=2).min()
    across = np.linalg.norm(np.diff(g, axis=0), axis=2).min()
    return float(min(along, across))


def _downscaled_search(img: NDArray[np.uint8], board: Chessboard, f: int, roi: bool, refine_window_px: int) -> Array | None:
    """Search a copy downscaled ``f``× (area averaging), map the corners back, refine on ``img``."""
    h, w = (img.shape[0] // f) * f, (img.shape[1] // f) * f
    small = cv2.resize(img[:h, :w], (w // f, h // f), interpolation=cv2.INTER_AREA)
    coarse = _search(small, (board.cols, board.rows), roi)
    if coarse is None:
        return None
    coarse = f * coarse + (f - 1) / 2.0  # small pixel i averages full pixels f·i … f·i + f − 1
    half = refine_window_px or int(REFINE_WINDOW_FRACTION * _corner_spacing(coarse, board))
    if half < 2:  # squares of under 4 px: too small to refine here (the full-resolution search follows)
        return None
    fine = _refine(img, coarse, half)
    # the coarse corners are good to a few tenths of a pixel: a refined corner that moved by more
    # than f pixels has locked onto something else (then the full-resolution search decides)
    if not np.isfinite(fine).all() or np.abs(fine - coarse).max() > f:
        return None
    return fine


def detect_chessboard(
    image: NDArray[np.uint8],
    board: Chessboard,
    *,
    refine_window_px: int = 0,
    exhaustive: bool = True,
    roi: bool = True,
    fallback: bool = True,
    downscale: int = SEARCH_DOWNSCALE,
) -> ChessboardDetection:
    """Find the inner corners of ``board`` in a grey ``uint8`` image.

    Uses OpenCV's sector-based detector :func:`cv2.findChessboardCornersSB`. The classic
    :func:`cv2.findChessboardCorners` took 5–50 s per 3-megapixel image on the project's 2-core
    machines (most when no board is there) against 0.2 s here.

    ``downscale`` > 1 (default :data:`SEARCH_DOWNSCALE`) searches first in a copy of the image
    downscaled that many times (:func:`cv2.resize`, area averaging; in its :func:`board_region`
    when ``roi``), maps the corners back (small pixel ``i`` is full pixel ``f·i + (f − 1)/2``)
    and refines them on the full image with :func:`cv2.cornerSubPix`, half window
    ``refine_window_px`` or, when 0, :data:`REFINE_WINDOW_FRACTION` of the smallest spacing
    between neighbouring corners. On rendered boards of the guidance hall this finds more boards
    (the oblique ones the full-resolution search misses) in about a third of the time, and its
    corners are closer to the true projections (``docs/vision.md``). When it finds nothing (e.g.
    squares under ~8 px), or a refined corner moves by more than ``downscale`` pixels, the
    full-resolution search below runs; ``downscale=1`` runs only that one.

    Full-resolution search: the detector's own sub-pixel corners, plus
    :func:`cv2.cornerSubPix` with half window ``refine_window_px`` when > 0 (keep it below half
    a square's size in pixels). ``roi`` searches first in :func:`board_region` (found from the
    image alone; 4–8× fewer pixels for a board filling a tenth of the image) and, with
    ``fallback``, searches the whole image (and, with ``exhaustive``, retries with
    ``CALIB_CB_EXHAUSTIVE | CALIB_CB_ACCURACY``: smaller, more oblique boards; ~2 s) when the
    board is not found there; without ``fallback``, a board missed in a found region is reported
    ``"not_found"`` (for images whose only contrast is the board, as rendered scenes: a failed
    search is the slowest case). The detector's sub-pixel corners depend on where the image
    starts at the level of a few hundredths of a pixel (shifting a whole image by one column
    moves them by up to ~0.04 px), so ROI and whole-image corners agree to that level.
    """
    img = np.asarray(image)
    if img.ndim != 2 or img.dtype != np.uint8:
        raise DataError(f"expected a 2-D uint8 image, got {img.dtype} {img.shape}", source="detect_chessboard")
    if int(downscale) != downscale or downscale < 1:
        raise DataError(f"downscale must be an integer >= 1, got {downscale!r}", source="detect_chessboard")
    size = (board.cols, board.rows)
    if downscale > 1 and min(img.shape) >= 32 * downscale:
        fine = _downscaled_search(img, board, int(downscale), roi, refine_window_px)
        if fine is not None:
            return ChessboardDetection(True, fine, "ok")
    ok, corners = False, None
    region = board_region(img) if roi else None
    if region is not None:
        u0, v0, u1, v1 = region
        ok, corners = cv2.findChessboardCornersSB(np.ascontiguousarray(img[v0:v1, u0:u1]), size, flags=0)
        if ok:
            corners = corners.reshape(-1, 1, 2).astype(float) + np.array([u0, v0], dtype=float)
    if not ok and (region is None or fallback):
        ok, corners = cv2.findChessboardCornersSB(img, size, flags=0)
    if not ok and exhaustive and (region is None or fallback):  # small or oblique boards: the slower exhaustive search
        flags = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
        ok, corners = cv2.findChessboardCornersSB(img, size, flags=flags)
    if not ok:
        return ChessboardDetection(False, None, "not_found")
    pixels = corners.reshape(-1, 2).astype(float)
    if refine_window_px > 0:
        pixels = _refine(img, pixels, refine_window_px)
    return ChessboardDetection(True, pixels, "ok")


@dataclass(frozen=True)
class BoardView:
    """One calibration board seen by the camera being calibrated.

    Attributes
    ----------
    image : (h, w) uint8 array
        The camera's image.
    board : Chessboard
    T_world_station : (4, 4) array
        Pose of the base station carrying the board (from the metrology network, mm).
    T_station_board : (4, 4) array
        Pose of the board on the station (by construction of the fixture, mm).
    """

    image: NDArray[np.uint8]
    board: Chessboard
    T_world_station: Array
    T_station_board: Array

    @property
    def T_world_board(self) -> Array:
        """``T_world_station · T_station_board`` (the first two factors of eq. 7)."""
        return check_transform(self.T_world_station, "T_world_station") @ check_transform(self.T_station_board, "T_station_board")


@dataclass(frozen=True)
class ExteriorCalibration(Result):
    """Result of :func:`calibrate_exterior` (callers ``require(NotMeasurableError)``).

    Attributes
    ----------
    success : bool
        True when a pose was determined.
    status : str
        ``"ok"``, ``"not_found"`` (no board detected) or ``"behind"`` (a solution would put
        the camera behind a board's printed face or a board behind the camera: rejected).
    camera : Camera or None
        The input camera with ``T_world_camera`` estimated (None unless ok).
    boards_used : tuple of int
        Indices of the views whose board was detected.
    residuals_px : (n, 2) array
        Reprojection residuals of all used corners (pixels).
    rms_px : float
        Root-mean-square reprojection residual (pixels); NaN unless ok.
    message : str
    """

    success: bool
    status: str
    camera: Camera | None
    boards_used: tuple[int, ...]
    residuals_px: Array
    rms_px: float
    message: str


def _sample(img: NDArray[np.uint8], uv: Array) -> float:
    u, v = int(round(uv[0])), int(round(uv[1]))
    h, w = img.shape
    if not (1 <= u < w - 1 and 1 <= v < h - 1):
        return float("nan")
    return float(img[v - 1 : v + 2, u - 1 : u + 2].mean())


def _orient(img: NDArray[np.uint8], board: Chessboard, pixels: Array, camera: Camera) -> Array:
    """Put detected corners in the board's order: the outside square at corner 0 is black."""
    obj = board.corners
    ok, rvec, tvec = cv2.solvePnP(obj, pixels, camera.K, camera.dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return pixels
    T_cb = T_camera_world_from_rvec_tvec(rvec, tvec)
    s = board.square_mm
    probes = np.array([[-s / 2, -s / 2, 0.0], [(board.cols - 0.5) * s, (board.rows - 0.5) * s, 0.0]])
    uv = project(camera.with_pose(invert(T_cb)), probes).pixels
    first, last = _sample(img, uv[0]), _sample(img, uv[1])
    if np.isfinite(first) and np.isfinite(last) and first > last:
        return pixels[::-1].copy()
    return pixels


def calibrate_exterior(
    camera: Camera,
    views: Sequence[BoardView],
    *,
    exhaustive: bool = True,
    roi: bool = True,
    fallback: bool = True,
    downscale: int = SEARCH_DOWNSCALE,
) -> ExteriorCalibration:
    """Estimate ``T_world_camera`` from calibration boards at known poses (eq. 7).

    Parameters
    ----------
    camera : Camera
        Known intrinsics and distortion; its pose is ignored and replaced.
    views : sequence of BoardView
        Images of boards by this camera, with the boards' world poses.
    exhaustive, roi, fallback : bool
    downscale : int
        Passed to :func:`detect_chessboard`.

    Returns
    -------
    ExteriorCalibration
        ``success`` False with status ``"not_found"`` if no board is detected, ``"behind"`` if the
        only solution has the camera behind a board (impossible for a seen printed face).

    Notes
    -----
    Detection: :func:`detect_chessboard` (:func:`cv2.findChessboardCornersSB` in a 2×
    downscaled copy, first in its :func:`board_region`, corners refined by
    :func:`cv2.cornerSubPix` on the full image). Pose: per board
    :data:`cv2.SOLVEPNP_IPPE` (planar) for the corner order check, then one
    :data:`cv2.SOLVEPNP_SQPNP` over the world coordinates of every detected corner, refined
    by Levenberg–Marquardt (:func:`cv2.solvePnPRefineLM`).
    """
    obj_world, img_pts, used = _detected_corners(
        camera, views, exhaustive=exhaustive, roi=roi, fallback=fallback, downscale=downscale
    )
    if not used:
        return _not_calibrated("not_found", (), f"{camera.name}: no calibration board detected")
    W = np.concatenate(obj_world)
    P = np.concatenate(img_pts)
    T_world_camera = _pnp(camera, W, P)
    if T_world_camera is None:
        return _not_calibrated("not_found", tuple(used), f"{camera.name}: PnP failed")
    est = camera.with_pose(T_world_camera)
    behind = _board_behind(views, used, obj_world, T_world_camera, est)
    if behind is not None:
        return _not_calibrated("behind", tuple(used), f"{camera.name}: pose puts the camera behind board {behind}: rejected")
    proj = project(est, W).pixels
    res = P - proj
    rms = float(np.sqrt(np.nanmean((res**2).sum(axis=1))))
    return ExteriorCalibration(True, "ok", est, tuple(used), res, rms, "ok")


def _not_calibrated(status: str, used: tuple[int, ...], message: str) -> ExteriorCalibration:
    return ExteriorCalibration(False, status, None, used, np.zeros((0, 2)), float("nan"), message)


def _detected_corners(camera: Camera, views: Sequence[BoardView], **search: Any) -> tuple[list[Array], list[Array], list[int]]:
    """Per view whose board is detected (:func:`detect_chessboard` with ``search``): its corners in the
    world (mm), their pixels in the board's order (:func:`_orient`), and the view's index."""
    obj_world: list[Array] = []
    img_pts: list[Array] = []
    used: list[int] = []
    for k, view in enumerate(views):
        det = detect_chessboard(view.image, view.board, **search)
        if not det.success or det.pixels is None:
            continue
        pix = _orient(view.image, view.board, det.pixels, camera)
        obj_world.append(apply(view.T_world_board, view.board.corners))
        img_pts.append(pix)
        used.append(k)
    return obj_world, img_pts, used


def _pnp(camera: Camera, W: Array, P: Array) -> Array | None:
    """``T_world_camera`` from world points ``W`` and their pixels ``P``: SQPnP, then Levenberg–Marquardt; None if PnP fails.

    Solved on the coordinates about the points' centroid (conditioning).
    """
    centre = W.mean(axis=0)
    Wc = W - centre
    ok, rvec, tvec = cv2.solvePnP(Wc, P, camera.K, camera.dist, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        return None
    rvec, tvec = cv2.solvePnPRefineLM(Wc, P, camera.K, camera.dist, rvec, tvec)
    T_world_camera = invert(T_camera_world_from_rvec_tvec(rvec, tvec))
    T_world_camera[:3, 3] += centre
    return T_world_camera


def _board_behind(
    views: Sequence[BoardView], used: list[int], obj_world: list[Array], T_world_camera: Array, est: Camera
) -> int | None:
    """The first used view whose board is behind the camera ``est`` or whose printed face the camera is behind, else None."""
    for k, wpts in zip(used, obj_world, strict=True):
        T_board_camera = invert(views[k].T_world_board) @ T_world_camera
        depth = apply(est.T_camera_world, wpts)[:, 2]
        if T_board_camera[2, 3] >= 0 or (depth <= 0).any():
            return k
    return None


def board_view_pose(camera_T_world_camera: ArrayLike, T_world_board: ArrayLike) -> Array:
    """``T_camera_board`` for rendering: ``invert(T_world_camera) · T_world_board`` (4, 4)."""
    return invert(check_transform(camera_T_world_camera, "T_world_camera")) @ check_transform(T_world_board, "T_world_board")


def calibrate_ir_cameras(
    nominal_cameras: Sequence[Camera], board_views: Callable[[int], Sequence[BoardView]], *, downscale: int = SEARCH_DOWNSCALE
) -> tuple[Camera, ...]:
    """The exterior poses of an IR camera array (eq. 7) from the board images each camera gives.

    ``board_views(i)`` is camera ``i``'s images of the boards it sees (a device call); each pose is
    solved with the camera's nominal intrinsics (its certificate) over all its boards, one board per
    image searched in its region only. Camera ``i + 1``'s images are fetched while camera ``i``'s
    pose is solved (in a worker thread). Raises :class:`~aimmcal.errors.NotMeasurableError`
    naming the camera when one cannot be calibrated.
    """
    from concurrent.futures import ThreadPoolExecutor

    def solve(cam: Camera, views: Sequence[BoardView]) -> Camera:
        cal = calibrate_exterior(cam.with_pose(np.eye(4)), list(views), exhaustive=False, fallback=False, downscale=downscale)
        if not cal.success or cal.camera is None:
            raise NotMeasurableError(f"IR camera {cam.name}: exterior calibration failed ({cal.message})")
        c = cal.camera
        return Camera(K=c.K, dist=c.dist, width=c.width, height=c.height, T_world_camera=c.T_world_camera, name=cam.name)

    with ThreadPoolExecutor(1, thread_name_prefix="aimmcal-ir-solve") as pool:
        jobs = [pool.submit(solve, cam, board_views(i)) for i, cam in enumerate(nominal_cameras)]
        return tuple(j.result() for j in jobs)
