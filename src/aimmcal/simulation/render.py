"""Synthetic images of planar targets (chessboards, ring markers) seen by a :class:`Camera`.

The simulation renders what a camera sees (the true intrinsics, the true pose); the detectors
(:mod:`aimmcal.vision.exterior`, :mod:`aimmcal.vision.marker`) only read the images. A planar
target (:class:`aimmcal.vision.planar.PlanarTarget`) is described in its own frame ``plane``: the printed face lies in ``z = 0``
and **faces -z** (the z axis points into the plate, as for OpenCV calibration boards, so a
camera looking at the face has its z axis roughly along the plate's). A camera on the +z side
sees the plate's uniform back. The shading is a vectorised function of the plane coordinates
``(x, y)`` (mm), evaluated at ``supersample²`` sub-pixel samples per pixel, through the exact
lens model (rays from :func:`cv2.undistortPoints`), and averaged: edges are anti-aliased. On a
uniform background only the pixels near an edge are supersampled (the others see one value at
every sample: the image is the same, see :func:`render_planar`).

Image effects (:func:`finish_image`): lighting gain/offset and a linear illumination gradient,
Gaussian blur (:func:`cv2.GaussianBlur`), additive Gaussian noise from an explicit ``rng``,
8-bit quantisation.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from aimmcal.errors import DataError
from aimmcal.transforms import Array, apply, check_transform, invert
from aimmcal.vision.camera import Camera, normalized_rays, project
from aimmcal.vision.planar import PlanarTarget

__all__ = ["ImageEffects", "finish_image", "ray_field", "render_planar"]


@dataclass(frozen=True)
class ImageEffects:
    """Photometric effects applied by :func:`finish_image`.

    Attributes
    ----------
    gain, offset : float
        ``I' = gain · I + offset`` (intensities in [0, 1]).
    gradient : (2,) tuple
        Extra gain per pixel along ``(u, v)``: ``I'' = I' · (1 + gu·(u - cx) + gv·(v - cy))``.
    blur_sigma_px : float
        Standard deviation of the Gaussian blur (pixels); 0 for none.
    noise_sigma : float
        Standard deviation of additive white noise (intensity units, 1/255 ≈ one grey level).
    """

    gain: float = 0.85
    offset: float = 0.08
    gradient: tuple[float, float] = (0.0, 0.0)
    blur_sigma_px: float = 1.0
    noise_sigma: float = 0.01


def render_planar(
    camera: Camera,
    T_camera_plane: ArrayLike,
    target: PlanarTarget,
    *,
    background: float = 0.05,
    supersample: int = 3,
    image: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Render a planar target into a float image (intensities in [0, 1]).

    Parameters
    ----------
    camera : Camera
        Intrinsics and distortion (its pose is not used).
    T_camera_plane : (4, 4) array_like
        Pose of the target's frame in the camera frame (mm).
    target : PlanarTarget
    background : float
        Intensity where no plate is seen (ignored when ``image`` is given).
    supersample : int
        Sub-samples per pixel along each axis.
    image : (height, width) array, optional
        An image to draw into (not modified; a copy is returned), e.g. to compose scenes.

    Returns
    -------
    (height, width) float array

    Notes
    -----
    The steps: the region of interest around the projected plate (:func:`_plate_roi`); the
    undistorted rays there (:func:`ray_field`, bilinearly interpolated at the sub-samples: the
    ray field is smooth, and undistortion is the cost); each ray's intersection with the plane
    and the shade seen there (:class:`_PlaneSampler`). On a uniform background with
    ``supersample`` > 1 only the pixels near an edge are supersampled (:func:`_render_edges`);
    otherwise every sub-sample is computed (:func:`_render_all`).
    """
    T = check_transform(T_camera_plane, "T_camera_plane")
    if supersample < 1:
        raise DataError(f"supersample must be >= 1, got {supersample}", source="render_planar")
    h, w = camera.height, camera.width
    out = np.full((h, w), float(background)) if image is None else np.array(image, dtype=float, copy=True)
    if out.shape != (h, w):
        raise DataError(f"image must be {h}x{w}, got {out.shape}", source="render_planar")
    outline_px, roi = _plate_roi(camera, T, target.extent)
    u0, u1, v0, v1 = roi
    if u1 <= u0 or v1 <= v0:
        return out
    sampler = _PlaneSampler(T, target, back=bool(invert(T)[2, 3] > 0))  # camera on the +z side sees the back of the plate
    if image is None and supersample > 1:
        near = None
        if not np.isnan(outline_px).any():
            # the pixels that can see the plate or feed an edge pixel's samples: within NEAR_OUTLINE_PX of
            # its projected outline (the corners in order around the rectangle); the others see the background
            ring = np.r_[0:9, 27:36, 17:8:-1, 26:17:-1]
            near = _near_outline(outline_px[ring], u0 - 1, v0 - 1, (v1 - v0 + 2, u1 - u0 + 2), NEAR_OUTLINE_PX)
        xy = ray_field(camera, u0 - 1, u1 + 1, v0 - 1, v1 + 1, where=near)
        _render_edges(out, roi, xy, near, sampler, float(background), supersample)
    else:
        xy = ray_field(camera, u0 - 1, u1 + 1, v0 - 1, v1 + 1)
        _render_all(out, roi, xy, sampler, background, supersample, uniform=image is None)
    return out


def _plate_roi(camera: Camera, T: Array, extent: tuple[float, float, float, float]) -> tuple[Array, tuple[int, int, int, int]]:
    """The plate outline's pixels ``(36, 2)`` and the region of interest ``(u0, u1, v0, v1)`` (``u1``, ``v1`` exclusive).

    The region is the projected outline (9 points per side) padded by 4 px and 3 % of its size,
    clipped to the image; the whole image when the outline crosses the camera plane.
    """
    h, w = camera.height, camera.width
    x0, x1, y0, y1 = extent
    xs, ys = np.linspace(x0, x1, 9), np.linspace(y0, y1, 9)
    outline = np.concatenate(
        [
            np.stack([xs, np.full(9, y0)], 1),
            np.stack([xs, np.full(9, y1)], 1),
            np.stack([np.full(9, x0), ys], 1),
            np.stack([np.full(9, x1), ys], 1),
        ]
    )
    outline = np.concatenate([outline, np.zeros((outline.shape[0], 1))], axis=1)
    px = project(camera.at_origin, apply(T, outline)).pixels
    if np.isnan(px).any():
        return px, (0, w, 0, h)
    pad = 4 + 0.03 * (px.max(0) - px.min(0)).max()
    u0 = int(np.clip(np.floor(px[:, 0].min() - pad), 0, w))
    u1 = int(np.clip(np.ceil(px[:, 0].max() + pad) + 1, 0, w))
    v0 = int(np.clip(np.floor(px[:, 1].min() - pad), 0, h))
    v1 = int(np.clip(np.ceil(px[:, 1].max() + pad) + 1, 0, h))
    return px, (u0, u1, v0, v1)


@dataclass(frozen=True)
class _PlaneSampler:
    """The intensity seen along camera rays ``(rx, ry, 1)``: the ray meets the plane ``z = 0`` of ``T`` at λ.

    With the plane's normal ``n`` and point ``t`` (camera frame), ``λ = t·n / (r·n)``; the hit is
    ``R^T (λ r - t)`` in plane coordinates, shaded by the target (its back value when ``back``).
    """

    T: Array
    target: PlanarTarget
    back: bool

    def __call__(self, rx: Array, ry: Array, bg: float | Array) -> Array:
        """The values along the rays (any shape; ``bg`` where no plate is hit)."""
        T, target = self.T, self.target
        n, t, R = T[:3, 2], T[:3, 3], T[:3, :3]
        x0, x1, y0, y1 = target.extent
        tn = t @ n
        # in place where the plain expressions would make temporaries: the same operations in the same order
        denom = rx * n[0]
        denom += ry * n[1]
        denom += n[2]  # rx n0 + ry n1 + n2
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = np.divide(tn, denom, out=denom)
        hit = np.isfinite(lam)
        hit &= lam > 0
        np.copyto(lam, 0.0, where=~hit)
        dx = lam * rx
        dx -= t[0]
        dy = lam * ry
        dy -= t[1]
        dz = lam - t[2]
        px = dx * R[0, 0]  # plane coordinates: dx R00 + dy R10 + dz R20, …
        px += dy * R[1, 0]
        px += dz * R[2, 0]
        py = dx * R[0, 1]
        py += dy * R[1, 1]
        py += dz * R[2, 1]
        on = px >= x0
        on &= px <= x1
        on &= py >= y0
        on &= py <= y1
        on &= hit
        if self.back:
            val = np.full(px.shape, float(target.back_value))
        else:
            off = ~on
            np.copyto(px, 0.0, where=off)
            np.copyto(py, 0.0, where=off)
            val = np.asarray(target.shade(px, py), dtype=float)
        on &= ~np.isnan(val)
        return np.where(on, val, bg)


def _centre_values(xy: NDArray[np.float32], near: NDArray[np.bool_] | None, sampler: _PlaneSampler, background: float) -> Array:
    """The value seen at every pixel centre of the ray field (only where ``near``; ``background`` elsewhere)."""
    band = max(1, RENDER_BAND_SAMPLES // xy.shape[1])  # bands of rows that stay in the cache (values per ray)
    if near is None:
        lab = np.empty(xy.shape[:2])
        for r0 in range(0, xy.shape[0], band):
            rows_xy = xy[r0 : r0 + band]
            lab[r0 : r0 + band] = sampler(rows_xy[..., 0].astype(float), rows_xy[..., 1].astype(float), background)
        return lab
    lab = np.full(xy.shape[:2], background)
    for r0 in range(0, xy.shape[0], band):
        sel = near[r0 : r0 + band]
        rays_near = xy[r0 : r0 + band][sel]  # (k, 2)
        if rays_near.shape[0]:
            lab[r0 : r0 + band][sel] = sampler(rays_near[:, 0].astype(float), rays_near[:, 1].astype(float), background)
    return lab


def _uniform_pixels(lab: Array) -> NDArray[np.bool_]:
    """Pixels (the ROI: ``lab`` without its one-pixel ring) whose 5 × 5 neighbourhood of centres is uniform.

    A pixel whose 3 × 3 neighbourhood of centres all see the same value lies inside one uniform
    patch of the scene (its samples are within half a pixel of its centre; a patch edge crossing
    them would separate some of these nine centres, unless the scene has features narrower than
    about a pixel); the same for its 8 neighbours (where they exist) is the margin for slivers.
    """
    hs, ws = lab.shape[0] - 2, lab.shape[1] - 2
    centre = lab[1:-1, 1:-1]
    same = np.ones((hs + 2, ws + 2), dtype=bool)  # 3 × 3 neighbourhood uniform (ROI and its ring)
    same[1:-1, 1:-1] = False
    inner = np.ones((hs, ws), dtype=bool)
    for di in (0, 1, 2):
        for dj in (0, 1, 2):
            inner &= lab[di : di + hs, dj : dj + ws] == centre
    same[1:-1, 1:-1] = inner
    uniform = inner.copy()
    for di in (0, 1, 2):
        for dj in (0, 1, 2):
            uniform &= same[di : di + hs, dj : dj + ws]
    return uniform


def _render_edges(
    out: Array,
    roi: tuple[int, int, int, int],
    xy: NDArray[np.float32],
    near: NDArray[np.bool_] | None,
    sampler: _PlaneSampler,
    background: float,
    s: int,
) -> None:
    """Supersampling only where it can matter, into ``out`` (uniform background).

    Every pixel of a uniform neighbourhood (:func:`_uniform_pixels`) has its centre's value at each
    of its samples; the other pixels get every sample computed, exactly as :func:`_render_all`.
    Every pixel's mean of its ``s × s`` samples is added as numpy's mean over the sample axes of
    the whole pass adds them: each row of samples left to right, then the row sums top to bottom,
    divided by s² (checked bitwise against that pass in tests/vision/test_render_speed.py).
    """
    u0, u1, v0, v1 = roi
    ws, hs = u1 - u0, v1 - v0
    lab = _centre_values(xy, near, sampler, background)
    centre = lab[1:-1, 1:-1]
    ei, ej = np.nonzero(~_uniform_pixels(lab))  # pixels to supersample (ROI-relative)
    acc = out[v0:v1, u0:u1]  # written in place
    band = max(1, RENDER_BAND_SAMPLES // ws)  # bands of rows that stay in the cache
    for r0 in range(0, hs, band):
        acc[r0 : r0 + band] = _mean_of_equal_samples(centre[r0 : r0 + band], s, s)
    if ei.size:
        rx, ry = _edge_sample_rays(xy, ei, ej, u0, v0, s)
        m = rx.size
        vals = np.empty(m)
        for k0 in range(0, m, RENDER_BAND_SAMPLES):  # in pieces that stay in the cache (values per sample)
            k1 = min(m, k0 + RENDER_BAND_SAMPLES)
            vals[k0:k1] = sampler(rx[k0:k1].astype(float), ry[k0:k1].astype(float), background)
        acc[ei, ej] = _mean_of_samples(vals.reshape(ei.size, s, s))


def _edge_sample_rays(xy: NDArray[np.float32], ei: Array, ej: Array, u0: int, v0: int, s: int) -> tuple[Array, Array]:
    """The rays ``(rx, ry)`` (flat, ``len(ei)·s²``) at the ``s × s`` sub-samples of ROI pixels ``(ei, ej)``.

    ``xy`` is the ray field of the ROI and its one-pixel ring (its pixel ``(0, 0)`` is image pixel ``(u0 - 1, v0 - 1)``).

    The sample positions are one flat list laid out in rows of ``REMAP_COLS`` (:func:`cv2.remap`'s
    maps must have fewer than 2^15 rows and columns); each sample is interpolated on its own.
    """
    offs = (np.arange(s) + 0.5) / s - 0.5
    su = ((ej + u0)[:, None] + offs[None, :] - (u0 - 1)).astype(np.float32)  # (m, s) along u
    sv = ((ei + v0)[:, None] + offs[None, :] - (v0 - 1)).astype(np.float32)  # (m, s) along v
    m = ei.size * s * s
    cols = min(m, REMAP_COLS)
    mu = np.zeros(-(-m // cols) * cols, dtype=np.float32)
    mv = np.zeros_like(mu)
    mu[:m] = np.broadcast_to(su[:, None, :], (ei.size, s, s)).reshape(-1)
    mv[:m] = np.broadcast_to(sv[:, :, None], (ei.size, s, s)).reshape(-1)
    mu, mv = mu.reshape(-1, cols), mv.reshape(-1, cols)
    rx = cv2.remap(np.ascontiguousarray(xy[..., 0]), mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    ry = cv2.remap(np.ascontiguousarray(xy[..., 1]), mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return rx.reshape(-1)[:m], ry.reshape(-1)[:m]


def _render_all(
    out: Array,
    roi: tuple[int, int, int, int],
    xy: NDArray[np.float32],
    sampler: _PlaneSampler,
    background: float,
    s: int,
    *,
    uniform: bool,
) -> None:
    """Every ``s × s`` sub-sample of every ROI pixel, averaged into ``out`` (over its values when not ``uniform``).

    In bands of pixel rows small enough for the cache: every sample is computed on its own and
    every pixel averages its own samples, so the bands give the image one whole pass would.
    """
    u0, u1, v0, v1 = roi
    ws = u1 - u0
    offs = (np.arange(s) + 0.5) / s - 0.5
    uu = (np.arange(u0, u1)[:, None] + offs[None, :]).reshape(-1) - (u0 - 1)
    vv = (np.arange(v0, v1)[:, None] + offs[None, :]).reshape(-1) - (v0 - 1)
    mu, mv = np.meshgrid(uu.astype(np.float32), vv.astype(np.float32))
    rx_all = cv2.remap(np.ascontiguousarray(xy[..., 0]), mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    ry_all = cv2.remap(np.ascontiguousarray(xy[..., 1]), mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    band = max(1, RENDER_BAND_SAMPLES // (ws * s * s))
    for r0 in range(v0, v1, band):
        r1 = min(v1, r0 + band)
        rows = slice((r0 - v0) * s, (r1 - v0) * s)
        # a uniform background (no ``image`` given) is one number: no per-sample copy of it
        bg = float(background) if uniform else np.repeat(np.repeat(out[r0:r1, u0:u1], s, axis=0), s, axis=1)
        samples = sampler(rx_all[rows].astype(float), ry_all[rows].astype(float), bg)
        out[r0:r1, u0:u1] = samples.reshape(r1 - r0, s, ws, s).mean(axis=(1, 3))


def _mean_of_equal_samples(c: Array, s_rows: int, s_cols: int) -> Array:
    """:func:`_mean_of_samples` of samples that all equal ``c`` (per pixel), with the same additions, done once per row."""
    row = c.copy()
    for _ in range(1, s_cols):
        row += c
    total = row
    for _ in range(1, s_rows):
        total = total + row
    return total / float(s_rows * s_cols)


def _mean_of_samples(x: Array) -> Array:
    """Mean over the last two axes (sample rows, samples in a row), in numpy's order for ``mean(axis=(1, 3))``.

    ``x[..., a, b]`` is sample ``b`` of row ``a`` of a pixel; the row sums (left to right) are
    added top to bottom and divided by the number of samples.
    """
    s_rows, s_cols = x.shape[-2:]
    total = None
    for a in range(s_rows):
        row = x[..., a, 0].copy()
        for b in range(1, s_cols):
            row += x[..., a, b]
        total = row if total is None else total + row
    assert total is not None
    return total / float(s_rows * s_cols)


#: Samples per band of :func:`render_planar` (a band's temporaries stay in the CPU cache).
RENDER_BAND_SAMPLES = 1 << 14
#: Row length of the sample maps :func:`render_planar` hands to :func:`cv2.remap` for the edge pixels.
REMAP_COLS = 4096
#: Cameras (distinct intrinsics) whose ray fields are kept; the least recently used go first.
RAY_FIELD_CAMERAS = 4
#: Rows of the strips in which :func:`ray_field` keeps a camera's rays (allocated when first used).
RAY_STRIP_ROWS = 64
#: Per camera, per strip of ``RAY_STRIP_ROWS`` rows of the pixels -1 … h (all w + 2 columns, -1 … w):
#: the rays ``(rows, w + 2, 2)`` float32 and which of them are computed.
_RAY_FIELDS: OrderedDict[bytes, dict[int, tuple[NDArray[np.float32], NDArray[np.bool_]]]] = OrderedDict()


def ray_field(camera: Camera, u0: int, u1: int, v0: int, v1: int, *, where: NDArray[np.bool_] | None = None) -> NDArray[np.float32]:
    """Undistorted normalised ray coordinates ``(x, y)`` at the pixel centres ``u0 ≤ u < u1``, ``v0 ≤ v < v1``.

    Shape ``(v1 - v0, u1 - u0, 2)``, float32; pixels from -1 to ``width`` / ``height`` (one beyond
    the image on each side). Each value is :func:`~aimmcal.vision.camera.normalized_rays` of that
    pixel, computed once per camera: the rays depend only on the intrinsics and distortion (not
    the pose), so they are kept per pixel (in strips of ``RAY_STRIP_ROWS`` rows, made when first
    needed), keyed by those values (for the last ``RAY_FIELD_CAMERAS`` cameras), and only the
    pixels an image needs and no earlier image computed are undistorted. With ``where`` (bool,
    the shape of the window) only those pixels are guaranteed; the others hold a ray computed
    earlier or zero.
    """
    w, h = camera.width, camera.height
    if not (-1 <= u0 < u1 <= w + 1 and -1 <= v0 < v1 <= h + 1):
        raise DataError(f"ray field [{u0}, {u1}) x [{v0}, {v1}) outside the image and its border", source="ray_field")
    key = camera.K.tobytes() + camera.dist.tobytes() + np.array([w, h]).tobytes()
    strips = _RAY_FIELDS.pop(key, None)
    if strips is None:
        strips = {}
        while len(_RAY_FIELDS) >= RAY_FIELD_CAMERAS:
            _RAY_FIELDS.popitem(last=False)
    _RAY_FIELDS[key] = strips  # most recently used last
    t, cols = RAY_STRIP_ROWS, slice(u0 + 1, u1 + 1)
    # rows are counted from pixel row -1 (= 0) here: the window is rows r0 … r1 - 1
    r0, r1 = v0 + 1, v1 + 1
    parts = []  # (strip, first row, its pixels to compute)
    for i in range(r0 // t, -(-r1 // t)):
        g0 = i * t
        a, b = max(r0, g0), min(r1, g0 + t)
        if i not in strips:
            n = min(t, h + 2 - g0)
            strips[i] = (np.zeros((n, w + 2, 2), dtype=np.float32), np.zeros((n, w + 2), dtype=bool))
        todo = ~strips[i][1][a - g0 : b - g0, cols]
        if where is not None:
            todo &= where[a - r0 : b - r0]
        vv, uu = np.nonzero(todo)
        if vv.size:
            parts.append((i, a, vv, uu))
    if parts:
        pix = np.concatenate([np.stack([uu + u0, vv + (a - 1)], axis=-1) for _, a, vv, uu in parts]).astype(float)
        rays = normalized_rays(camera, pix)[:, :2].astype(np.float32)
        k = 0
        for i, a, vv, uu in parts:
            field, done = strips[i]
            rows, cs = vv + (a - i * t), uu + (u0 + 1)
            field[rows, cs] = rays[k : k + vv.size]
            done[rows, cs] = True
            k += vv.size
    out = np.empty((v1 - v0, u1 - u0, 2), dtype=np.float32)
    for i in range(r0 // t, -(-r1 // t)):
        g0 = i * t
        a, b = max(r0, g0), min(r1, g0 + t)
        out[a - r0 : b - r0] = strips[i][0][a - g0 : b - g0, cols]
    return out


def _near_outline(pixels: Array, u0: int, v0: int, shape: tuple[int, int], margin: int) -> NDArray[np.bool_]:
    """Pixels of the window at ``(u0, v0)`` of ``shape`` (rows, cols) within ``margin`` pixels (each way) of a polygon.

    ``pixels`` (n, 2): the polygon's corners in order (distorted pixels). Filled with
    :func:`cv2.fillPoly` (1/16 pixel precision) and grown by a square of side ``2 margin + 1``.
    """
    shift = 4
    pts = np.rint((pixels - [u0, v0]) * (1 << shift)).astype(np.int32).reshape(-1, 1, 2)
    mask = np.zeros(shape, dtype=np.uint8)
    cv2.fillPoly(mask, [pts], 1, lineType=cv2.LINE_8, shift=shift)
    cv2.polylines(mask, [pts], True, 1, lineType=cv2.LINE_8, shift=shift)  # thin slivers: their outline too
    mask = cv2.dilate(mask, np.ones((2 * margin + 1, 2 * margin + 1), np.uint8))
    return mask.astype(bool)


#: Margin (pixels) around a target's projected outline within which :func:`render_planar` evaluates rays.
NEAR_OUTLINE_PX = 6


def finish_image(image: NDArray[np.float64], effects: ImageEffects, rng: np.random.Generator) -> NDArray[np.uint8]:
    """Apply lighting, blur and noise to a float image; quantise to ``uint8``.

    Parameters
    ----------
    image : (h, w) float array
        Ideal intensities in [0, 1] (not modified).
    effects : ImageEffects
    rng : numpy.random.Generator
        Source of the sensor noise.
    """
    img = np.asarray(image, dtype=float)
    h, w = img.shape
    gu, gv = effects.gradient
    box = None
    if gu == 0 and gv == 0 and effects.blur_sigma_px > 0 and img.size:
        box = _blur_box(img, effects.blur_sigma_px)
    result = np.empty((h, w), dtype=np.uint8)
    # noise and quantisation in bands of rows that stay in the cache: the generator draws the
    # bands' noise in the order one whole-image draw would (row-major), so the image is the same
    band = max(1, RENDER_BAND_SAMPLES // max(w, 1))
    noise = np.empty((min(band, h), w))
    if box is not None:
        # the blurred image is the blurred background row outside the rows r0:r1 and their band's
        # blur inside: each band of rows is put together in a reused buffer, no whole float image
        background, (r0, r1), (q0, q1), blurred = _blur_parts(img, box, effects)
        buf = np.empty((min(band, h), w))

        def rows(a: int, b: int) -> NDArray[np.float64]:
            o = buf[: b - a]
            o[...] = background
            c0, c1 = max(a, r0), min(b, r1)
            if c1 > c0:
                o[c0 - a : c1 - a, q0:q1] = blurred[c0 - r0 : c1 - r0]
            return o
    else:
        # lighting, gradient and blur in blocks of rows grown by the kernel's half width (clipped to
        # the image, where OpenCV's border rule applies as on the whole image): every window sees
        # what it sees in the whole image, and no whole-image temporaries are made
        k = _blur_radius(effects.blur_sigma_px) if effects.blur_sigma_px > 0 else 0
        block = band * max(1, -(-16 * k // band))  # whole noise bands, the margins a small part
        u = np.arange(w) - (w - 1) / 2
        v = np.arange(h) - (h - 1) / 2

        def lit(a: int, b: int) -> NDArray[np.float64]:
            a0, b0 = max(0, a - k), min(h, b + k)
            o = effects.gain * img[a0:b0]
            o += effects.offset
            if gu != 0 or gv != 0:  # a uniform light multiplies by exactly 1: skipped
                o *= 1.0 + gu * u[None, :] + gv * v[a0:b0, None]
            if effects.blur_sigma_px > 0:
                o = cv2.GaussianBlur(o, (0, 0), effects.blur_sigma_px)
            return o[a - a0 : b - a0]

        held = [0, 0, np.empty((0, w))]  # first row, end row, their values

        def rows(a: int, b: int) -> NDArray[np.float64]:
            if not (held[0] <= a and b <= held[1]):
                held[0], held[1] = a, min(h, a + block)
                held[2] = lit(a, held[1])
            return held[2][a - held[0] : b - held[0]]

    for a in range(0, h, band):
        o = rows(a, min(h, a + band))
        if effects.noise_sigma > 0:
            # rng.normal(0, σ) is 0 + σ · standard_normal, the same draws: into one reused buffer
            z = noise[: o.shape[0]]
            rng.standard_normal(out=z)
            z *= effects.noise_sigma
            o += z
        o *= 255.0
        np.rint(o, out=o)
        np.clip(o, 0, 255, out=result[a : a + band], casting="unsafe")  # whole numbers in [0, 255]: exact
    return result


def _blur_radius(sigma: float) -> int:
    """Half width of OpenCV's Gaussian kernel for ``sigma`` on a float image (``ksize = round(8 σ + 1) | 1``)."""
    return (int(round(sigma * 8 + 1)) | 1) // 2


def _blur_box(img: NDArray[np.float64], sigma: float) -> tuple[int, int] | None:
    """``(r0, r1)``: the rows whose blur can differ from a uniform background's; None if that does not pay.

    The background is ``img[0, 0]``; the rows are those holding another value, grown by the
    kernel's half width. None when they are more than three quarters of the image.
    """
    c = img[0, 0]
    rows = np.flatnonzero((img != c).any(axis=1))
    h = img.shape[0]
    if rows.size == 0:
        return 0, 0
    k = _blur_radius(sigma)
    r0, r1 = max(0, int(rows[0]) - k), min(h, int(rows[-1]) + 1 + k)
    return None if r1 - r0 > 0.75 * h else (r0, r1)


def _blur_uniform_outside(img: NDArray[np.float64], box: tuple[int, int], effects: ImageEffects) -> NDArray[np.float64]:
    """``GaussianBlur(gain · img + offset)`` of an image uniform (``img[0, 0]``) outside the rows ``box`` (:func:`_blur_box`).

    Rows whose kernel windows hold the background alone get the blur of a uniform image (one
    whole-width strip of background blurred the same way: OpenCV's result may depend on the column
    in its last bit); the other rows are the blur of a whole-width band of rows around them, grown by
    the kernel's half width (clipped to the image, where OpenCV's border rule then applies as on the
    whole image), so every window sees what it sees in the whole image.
    """
    background, (r0, r1), (q0, q1), blurred = _blur_parts(img, box, effects)
    out = np.empty(img.shape)
    out[...] = background
    out[r0:r1, q0:q1] = blurred
    return out


#: Column alignment (pixels) of the part of an image :func:`_blur_parts` blurs: OpenCV's row and column
#: passes then see every column at the same vector position as in the whole image (bitwise the same).
BLUR_ALIGN_PX = 64


def _blur_parts(
    img: NDArray[np.float64], box: tuple[int, int], effects: ImageEffects
) -> tuple[NDArray[np.float64], tuple[int, int], tuple[int, int], NDArray[np.float64]]:
    """:func:`_blur_uniform_outside` in parts: blurred background row ``(w,)``, rows, columns, their blur.

    Returns ``(background, (r0, r1), (q0, q1), blurred)`` with ``blurred`` of shape ``(r1 - r0, q1 - q0)``.

    Outside ``[r0, r1) × [q0, q1)`` every kernel window holds the background alone. The blur of
    the box is that of its rows' band (grown by the kernel's half width ``k``) cut to the columns
    that differ from the background, grown by ``2 k`` and out to multiples of ``BLUR_ALIGN_PX`` (or the
    image border); of that only the columns whose windows lie inside it are kept.
    """
    h, w = img.shape
    sigma = effects.blur_sigma_px
    k = _blur_radius(sigma)
    bg = effects.gain * np.full((1, w), img[0, 0])  # the background, even where row 0 is not all background
    bg += effects.offset
    strip = cv2.GaussianBlur(np.repeat(bg, 4 * k + 3, axis=0), (0, 0), sigma)
    r0, r1 = box
    cols = np.flatnonzero((img[r0:r1] != img[0, 0]).any(axis=0)) if r1 > r0 else np.zeros(0, dtype=int)
    if cols.size == 0:
        return strip[2 * k + 1], (0, 0), (0, 0), np.empty((0, 0))
    al = BLUR_ALIGN_PX
    b0 = max(0, (int(cols[0]) - 2 * k) // al * al)
    b1 = min(w, -(-(int(cols[-1]) + 1 + 2 * k) // al) * al)
    q0, q1 = (b0 + k if b0 > 0 else 0), (b1 - k if b1 < w else w)
    a0, a1 = max(0, r0 - k), min(h, r1 + k)
    band = effects.gain * img[a0:a1, b0:b1]
    band += effects.offset
    return strip[2 * k + 1], (r0, r1), (q0, q1), cv2.GaussianBlur(band, (0, 0), sigma)[r0 - a0 : r1 - a0, q0 - b0 : q1 - b0]
