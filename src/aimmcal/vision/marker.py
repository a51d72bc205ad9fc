"""CCD guidance marker: concentric rings on the end-effector (Sec. IV.C, Fig. 9).

The marker is a white round plate printed with concentric black and white bands: a black
disc of radius ``radii_mm[0]``, then alternately white and black rings up to the last radius,
then white up to ``plate_radius_mm``. Marker frame: origin at the common centre, z axis the
plate normal pointing **into** the plate (the printed face looks along -z, as the boards of
:mod:`aimmcal.vision.exterior`). The rings are rotationally symmetric, so the rotation about
z is not observable: an observation gives the centre (3 DoF) and the normal (2 DoF).

Measurement chain (:func:`detect_marker` for images, :func:`aimmcal.simulation.vision.observe_marker_edges` for the fast
simulated path, both ending in :func:`estimate_marker`):

1. rough pass — :func:`cv2.adaptiveThreshold`, :func:`cv2.findContours` with the contour tree,
   :func:`cv2.fitEllipse` per contour; ellipses with a common centre, the marker's polarity
   pattern (edge of a dark region seen from inside +, from outside −) and radius ratios form
   the marker;
2. sub-pixel edges — intensity profiles along the ellipse normals, crossing of the local
   mid-level ``(min + max) / 2`` (independent of lighting level and gradient);
3. ellipses of the undistorted edge points (:func:`cv2.fitEllipseDirect`) as conics ``C_i``;
4. **perspective bias**: the centre of a projected circle is not the centre of its ellipse.
   For concentric circles the image ``c`` of the true centre is the eigenvector of
   ``C_i⁻¹ C_j`` for its single (non-repeated) eigenvalue — in the plane
   ``Q_i⁻¹ Q_j = diag(1, 1, r_j²/r_i²)`` and the homography only conjugates it;
5. plane normal from the vanishing line ``l ∝ C_i c`` (the polar of the centre, ``n ∝ l`` in
   normalised coordinates), then the distance from the known radii: rays through the edge
   points meet the plane through ``s·c`` with normal ``n`` at radii ``s·ρ_i``; the least
   squares ``s·ρ_i − p_i·b = r_i`` (``p_i`` the polarity) also removes a common edge bias
   ``b`` (a threshold or blur offset moves the two edges of a band in opposite directions).

Lengths in mm, pixels in pixels.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.special import erfinv

from aimmcal.errors import DataError, NotMeasurableError
from aimmcal.result import Result
from aimmcal.transforms import Array, homogeneous
from aimmcal.vision._small import cross3, hypot3, norm3
from aimmcal.vision.camera import Camera, normalized_rays, project
from aimmcal.vision.planar import PlanarTarget

__all__ = [
    "MarkerEdges",
    "MarkerObservation",
    "RingMarker",
    "detect_marker",
    "draw_marker_detection",
    "estimate_marker",
]


@dataclass(frozen=True)
class RingMarker:
    """Geometry of a concentric-ring marker.

    Attributes
    ----------
    radii_mm : tuple of float
        Edge radii, increasing, an odd number (so the outermost band is black).
    plate_radius_mm : float
        Radius of the white plate; leave at least one band width outside the last edge.
    """

    radii_mm: tuple[float, ...] = (10.0, 20.0, 30.0)
    plate_radius_mm: float = 42.0

    def __post_init__(self) -> None:
        r = np.asarray(self.radii_mm, dtype=float)
        if r.ndim != 1 or r.size < 3 or r.size % 2 == 0:
            raise DataError(f"need an odd number >= 3 of edge radii, got {self.radii_mm}", source="RingMarker")
        if not (r > 0).all() or not (np.diff(r) > 0).all():
            raise DataError(f"edge radii must be positive and increasing, got {self.radii_mm}", source="RingMarker")
        if self.plate_radius_mm <= r[-1]:
            raise DataError("plate_radius_mm must exceed the last edge radius", source="RingMarker")
        object.__setattr__(self, "radii_mm", tuple(float(x) for x in r))

    @property
    def polarity(self) -> Array:
        """Per edge: +1 if the dark band is inside the edge, -1 if outside."""
        return np.array([1.0 if k % 2 == 0 else -1.0 for k in range(len(self.radii_mm))])

    def target(self) -> PlanarTarget:
        """The marker plate as a :class:`~aimmcal.simulation.render.PlanarTarget`."""
        radii = np.asarray(self.radii_mm)
        plate = self.plate_radius_mm

        def shade(x: Array, y: Array) -> Array:
            r = np.hypot(x, y)
            band = np.searchsorted(radii, r)  # 0 inside the first edge
            val = (band & 1).astype(float)  # black (0) in the even bands, white (1) in the odd ones
            val[band >= radii.size] = 1.0
            val[~(r <= plate)] = np.nan
            return val

        return PlanarTarget(shade=shade, extent=(-plate, plate, -plate, plate))


@dataclass(frozen=True)
class MarkerEdges(Result):
    """Edge points of the rings in one image (distorted pixels), before estimation.

    Attributes
    ----------
    status : str
        ``"ok"``, ``"not_found"`` or ``"partly_out_of_view"``.
    points : tuple of (m_i, 2) arrays
        Per edge, inner to outer (empty unless ok).
    success : bool
        ``status == "ok"``.
    message : str
        ``"marker not found"``, ``"marker partly out of view"`` or ``"ok"``.
    """

    status: str
    points: tuple[Array, ...] = ()

    @property
    def success(self) -> bool:
        return self.status == "ok"

    @property
    def message(self) -> str:
        return "ok" if self.success else f"marker {self.status.replace('_', ' ')}"


@dataclass(frozen=True)
class MarkerObservation(Result):
    """One CCD measurement of the marker (callers ``require(NotMeasurableError)``).

    Attributes
    ----------
    success : bool
        The marker was found and its rings fit its radii.
    status : str
        ``"ok"``, ``"not_found"``, ``"partly_out_of_view"`` or ``"inconsistent"`` (the rings
        do not fit the marker's radii).
    centre_px : (2,) array
        Image of the true ring centre (distorted pixels), perspective-bias corrected.
    position_camera : (3,) array
        Marker centre in the camera frame (mm).
    normal_camera : (3,) array
        Marker z axis (into the plate) in the camera frame (unit).
    T_camera_marker : (4, 4) array
        Pose with z = normal; x is the camera x axis projected on the plate (the rotation
        about the normal is not observable).
    ellipses : tuple of (5,) arrays
        ``(cx, cy, a, b, angle)`` of each undistorted edge ellipse (ideal pixels, semi-axes,
        rad).
    radius_residual_mm : (n_edges,) array
        Mean in-plane radial residual per edge after the pose refinement (mm).
    edge_bias_mm : float
        The common edge offset ``b`` (mm).
    message : str
    """

    success: bool
    status: str
    centre_px: Array
    position_camera: Array
    normal_camera: Array
    T_camera_marker: Array
    ellipses: tuple[Array, ...]
    radius_residual_mm: Array
    edge_bias_mm: float
    message: str


def _failed(status: str, message: str) -> MarkerObservation:
    nan2, nan3 = np.full(2, np.nan), np.full(3, np.nan)
    return MarkerObservation(False, status, nan2, nan3, nan3, np.full((4, 4), np.nan), (), np.zeros(0), float("nan"), message)


# ----------------------------------------------------------------------------- conics


def _conic_from_ellipse(cx: float, cy: float, a: float, b: float, angle: float) -> Array:
    """Symmetric 3x3 conic ``x^T C x = 0`` of an ellipse (semi-axes a along ``angle``, b)."""
    c, s = np.cos(angle), np.sin(angle)
    Ti = np.array([[c, s, -(c * cx + s * cy)], [-s, c, s * cx - c * cy], [0.0, 0.0, 1.0]])
    D = np.diag([1.0 / a**2, 1.0 / b**2, -1.0])
    return Ti.T @ D @ Ti


def _fit_ellipse_px(points: Array) -> tuple[Array, Array]:
    """``(params (5,), conic (3,3))`` of an ellipse fitted to ideal-pixel points."""
    m = points.mean(axis=0)
    (ex, ey), (w, h), ang = cv2.fitEllipseDirect((points - m).astype(np.float32).reshape(-1, 1, 2))
    a, b, th = w / 2.0, h / 2.0, np.radians(ang)
    params = np.array([ex + m[0], ey + m[1], a, b, th])
    return params, _conic_from_ellipse(*params)


def _concentric_centre(conics: Sequence[Array], radii: Array) -> Array:
    """Homogeneous image (z = 1) of the common centre of concentric circles' conics."""
    acc = np.zeros(3)
    wsum = 0.0
    pairs = [(i, j) for i in range(len(conics)) for j in range(i + 1, len(conics))]
    if not pairs:
        raise NotMeasurableError("need two ring conics or more for their centre")
    # every pair's C_i⁻¹ C_j and its eigen-decomposition in one batch (each matrix on its own, as one by one)
    Ms = np.linalg.solve(np.array([conics[i] for i, _ in pairs]), np.array([conics[j] for _, j in pairs]))
    all_vals, all_vecs = np.linalg.eig(Ms)
    for (i, j), vals, vecs in zip(pairs, all_vals, all_vecs, strict=True):
        a0, a1, a2 = vals.real.tolist()
        # each eigenvalue's distance to the mean of the other two (the single one stands out)
        spread = [abs(a0 - (a1 + a2) / 2.0), abs(a1 - (a0 + a2) / 2.0), abs(a2 - (a0 + a1) / 2.0)]
        k = int(np.argmax(spread))
        v = vecs[:, k].real
        if abs(v[2]) < 1e-12:
            continue
        w = abs(np.log(radii[j] / radii[i]))
        acc += w * v / v[2]
        wsum += w
    if wsum == 0:
        raise NotMeasurableError("degenerate ring conics: no finite centre")
    return acc / wsum


def estimate_marker(camera: Camera, edges: MarkerEdges, marker: RingMarker, *, max_rms_px: float = 1.5) -> MarkerObservation:
    """Marker centre and normal in the camera frame from its ring edge points.

    Parameters
    ----------
    camera : Camera
        Intrinsics and distortion of the CCD (its pose is not used).
    edges : MarkerEdges
        From :func:`detect_marker`'s edge stage or :func:`aimmcal.simulation.vision.observe_marker_edges`.
    marker : RingMarker
    max_rms_px : float
        Largest RMS edge residual (about pixels) of a consistent marker.

    Returns
    -------
    MarkerObservation
        Not ok (with the edges' status) unless every edge has at least 12 points.
    """
    if edges.status != "ok":
        return _failed(edges.status, edges.message)
    radii = np.asarray(marker.radii_mm)
    if len(edges.points) != radii.size or min(len(p) for p in edges.points) < 12:
        return _failed("not_found", "marker edges incomplete")
    K = camera.K
    conics_n: list[Array] = []
    ellipses: list[Array] = []
    rays_per_edge: list[Array] = []
    # every edge's rays from one undistortion (each point is undistorted on its own)
    bounds = np.cumsum([0] + [len(p) for p in edges.points])
    rays_all = normalized_rays(camera, np.concatenate([np.asarray(p, dtype=float).reshape(-1, 2) for p in edges.points]))
    for k in range(radii.size):
        rays = rays_all[bounds[k] : bounds[k + 1]]  # (m, 3), z = 1
        ideal = rays @ K.T
        params, C_px = _fit_ellipse_px(ideal[:, :2])
        if not np.all(np.isfinite(params)) or params[2] <= 0 or params[3] <= 0:
            return _failed("not_found", "ellipse fit failed")
        ellipses.append(params)
        conics_n.append(K.T @ C_px @ K)
        rays_per_edge.append(rays)
    c = _concentric_centre(conics_n, radii)  # normalised, z = 1
    normals = []
    for C in conics_n:
        n = C @ c
        n = n / norm3(n)
        normals.append(n if n @ c > 0 else -n)
    nrm = np.average(normals, axis=0, weights=radii)
    nrm = nrm / norm3(nrm)
    rho = np.empty(radii.size)
    for k, rays in enumerate(rays_per_edge):
        lam = (nrm @ c) / (rays @ nrm)
        rho[k] = hypot3(rays[:, 0] * lam - c[0], rays[:, 1] * lam - c[1], rays[:, 2] * lam - c[2]).mean()
    A = np.stack([rho, -marker.polarity], axis=1)
    (s, b), *_ = np.linalg.lstsq(A, radii, rcond=None)
    if not s > 0:
        return _failed("inconsistent", "marker distance fit is not positive")
    # joint refinement of centre, normal and edge bias on every edge point
    rays = rays_all
    edge_of = np.concatenate([np.full(len(rp), k) for k, rp in enumerate(rays_per_edge)])
    f = 0.5 * (K[0, 0] + K[1, 1])
    position, nrm, b, res_px, resid = _refine_pose(rays, radii[edge_of], marker.polarity[edge_of], edge_of, s * c, nrm, float(b), f)
    rms_px = float(np.sqrt(np.mean(res_px**2)))
    if not position[2] > 0 or rms_px > max_rms_px:
        return _failed("inconsistent", f"rings do not fit the marker (rms {rms_px:.2f} px > {max_rms_px} px)")
    ex = np.array([1.0, 0.0, 0.0])
    x = ex - (ex @ nrm) * nrm
    x = x / norm3(x)
    R = np.stack([x, cross3(nrm, x), nrm], axis=1)
    T = homogeneous(R, position)
    centre_px = project(camera.at_origin, position).pixels
    return MarkerObservation(True, "ok", centre_px, position, nrm, T, tuple(ellipses), resid, float(b), "ok")


def _refine_pose(
    rays: Array,
    r: Array,
    pol: Array,
    edge_of: Array,
    X0: Array,
    n0: Array,
    b0: float,
    f: float,
    iterations: int = 12,
) -> tuple[Array, Array, float, Array, Array]:
    """Gauss–Newton on ``(X, normal, b)``: in-plane radial residuals of all edge points.

    Residual of a point with ray ``v``: ``(|λ v − X| − (r + p·b)) · f / Z₀`` with
    ``λ = (n·X) / (n·v)`` (the ray meets the marker plane), i.e. about pixels. Central
    differences for the 6-column Jacobian (the residual is cheap and vectorised).
    """
    e1 = cross3(n0, np.array([1.0, 0.0, 0.0] if abs(n0[0]) < 0.9 else [0.0, 1.0, 0.0]))
    e1 /= norm3(e1)
    e2 = cross3(n0, e1)
    scale = f / X0[2]
    # the ray components as contiguous (m,) arrays: distances per component (hypot3), as
    # np.linalg.norm(..., axis=-1) adds them, without its slow reduction over a short axis
    rx, ry, rz = (np.ascontiguousarray(rays[:, j]) for j in range(3))

    def unpack(x: Array) -> tuple[Array, Array, float]:
        n = n0 + x[3] * e1 + x[4] * e2
        return x[:3], n / norm3(n), x[5]

    def residual(x: Array) -> Array:
        X, n, b = unpack(x)
        lam = (n @ X) / (rays @ n)
        return (hypot3(rx * lam - X[0], ry * lam - X[1], rz * lam - X[2]) - (r + pol * b)) * scale

    def residuals(xs: Array) -> Array:
        """``residual`` of each row of ``xs`` (k, 6), all rows at once (equal to ``residual`` to rounding)."""
        n = n0 + xs[:, 3:4] * e1 + xs[:, 4:5] * e2
        X = xs[:, :3]
        n = n / hypot3(n[:, 0], n[:, 1], n[:, 2])[:, None]
        nX = n * X
        lam = ((nX[:, 0] + nX[:, 1]) + nX[:, 2])[:, None] / (n @ rays.T)  # (k, m); the row sums of n * X
        d = hypot3(rx * lam - X[:, 0:1], ry * lam - X[:, 1:2], rz * lam - X[:, 2:3])
        return (d - (r + pol * xs[:, 5:6])) * scale

    x = np.concatenate([X0, [0.0, 0.0, b0]])
    h = np.array([1e-3, 1e-3, 1e-2, 1e-6, 1e-6, 1e-4])
    steps = np.diag(h)
    res = residual(x)
    for _ in range(iterations):
        # the 12 evaluations of the central differences in one batch: plus and minus each h_k
        both = residuals(np.concatenate([x + steps, x - steps]))
        J = ((both[:6] - both[6:]) / (2 * h[:, None])).T
        step, *_ = np.linalg.lstsq(J, -res, rcond=None)
        x_new = x + step
        res_new = residual(x_new)
        if res_new @ res_new > res @ res:
            break
        x, res = x_new, res_new
        if np.abs(step[:3]).max() < 1e-5 and np.abs(step[3:5]).max() < 1e-9:
            break
    X, n, b = unpack(x)
    per_edge = np.array([res[edge_of == k].mean() / scale for k in range(int(edge_of.max()) + 1)])
    return X, n, float(b), res, per_edge


# ----------------------------------------------------------------------------- image path


@dataclass(frozen=True)
class _Ellipse:
    params: Array  # cx, cy, a, b, angle(rad) in distorted image pixels
    polarity: float
    size: float


def _contour_ellipses(binary: NDArray[np.uint8], min_points: int) -> list[_Ellipse]:
    contours, hierarchy = cv2.findContours(binary, cv2.RETR_TREE, cv2.CHAIN_APPROX_NONE)
    if hierarchy is None:
        return []
    hier = hierarchy[0]
    out: list[_Ellipse] = []
    for i, cnt in enumerate(contours):
        if len(cnt) < min_points:
            continue
        depth, p = 0, hier[i][3]
        while p != -1:
            depth += 1
            p = hier[p][3]
        pts = cnt.reshape(-1, 2).astype(float)
        (ex, ey), (w, h), ang = cv2.fitEllipse(cnt)
        a, b = w / 2.0, h / 2.0
        if not (a > 2 and b > 2) or max(a, b) > 4 * min(a, b):
            continue
        th = np.radians(ang)
        c, s = np.cos(th), np.sin(th)
        d = pts - [ex, ey]
        xr = (c * d[:, 0] + s * d[:, 1]) / a
        yr = (-s * d[:, 0] + c * d[:, 1]) / b
        dev = np.abs(np.sqrt(xr**2 + yr**2) - 1.0) * min(a, b)
        if dev.mean() > 1.0:
            continue
        out.append(_Ellipse(np.array([ex, ey, a, b, th]), 1.0 if depth % 2 == 0 else -1.0, float(np.sqrt(a * b))))
    return out


def _find_groups(ellipses: list[_Ellipse], marker: RingMarker, shape: tuple[int, int]) -> tuple[str, list]:
    """Complete ring sets, best first; or the status ``partly_out_of_view`` / ``not_found``.

    Ellipses are grouped from the smallest outward (:func:`_concentric_groups`); a group is a
    marker when its first ``n`` ellipses match the marker's edges (:func:`_matching_edges`), best
    first by the sum of the radius-ratio errors.
    """
    radii = np.asarray(marker.radii_mm)
    n = radii.size
    complete: list[tuple[float, list[_Ellipse]]] = []
    partial = False
    for group in _concentric_groups(ellipses):
        k = _matching_edges(group, radii, marker.polarity)
        if k == n:
            err = sum(abs(group[m].size / group[0].size / (radii[m] / radii[0]) - 1.0) for m in range(n))
            complete.append((err, group[:n]))
        elif k >= 2:  # an inner part of the marker: is the rest cut off by the image border?
            partial = partial or _cut_off(group[k - 1], marker.plate_radius_mm / radii[k - 1], shape)
    complete.sort(key=lambda t: t[0])
    if complete:
        return "ok", [g for _, g in complete]
    return ("partly_out_of_view" if partial else "not_found"), []


def _concentric_groups(ellipses: list[_Ellipse]) -> list[list[_Ellipse]]:
    """Ellipses sorted by size, each unused one starting a group of the larger ones about its centre.

    A larger ellipse joins when its centre is within ``max(2, 0.1 size)`` px of the group's first
    one and it is at least 5 % larger than the group's last one.
    """
    els = sorted(ellipses, key=lambda e: e.size)
    used = [False] * len(els)
    groups = []
    for i, e in enumerate(els):
        if used[i]:
            continue
        group = [e]
        used[i] = True
        for j in range(i + 1, len(els)):
            if used[j]:
                continue
            f = els[j]
            if np.hypot(*(f.params[:2] - e.params[:2])) < max(2.0, 0.1 * e.size) and f.size > group[-1].size * 1.05:
                group.append(f)
                used[j] = True
        groups.append(group)
    return groups


def _matching_edges(group: list[_Ellipse], radii: Array, polarity: Array) -> int:
    """How many of the group's ellipses, from the innermost, match the marker's edges (polarity, radius ratio within 15 %)."""
    if group[0].polarity != polarity[0]:
        return 0
    k = 1
    while k < min(len(group), radii.size):
        ratio_ok = abs(group[k].size / group[0].size / (radii[k] / radii[0]) - 1.0) < 0.15
        if group[k].polarity != polarity[k] or not ratio_ok:
            break
        k += 1
    return k


def _cut_off(last: _Ellipse, scale: float, shape: tuple[int, int]) -> bool:
    """Whether the plate (``scale`` times the last matched ellipse) crosses the image border."""
    h, w = shape
    cx, cy, a, b, _ = last.params
    rr = max(a, b) * scale
    return bool(cx - rr < 0 or cy - rr < 0 or cx + rr > w - 1 or cy + rr > h - 1)


def _refine_edges(img: Array, group: list[_Ellipse], sample_step: float = 0.25) -> MarkerEdges:
    """Sub-pixel edge points along the normals of the rough ellipses (mid-level crossing)."""
    h, w = img.shape
    sizes = np.array([g.size for g in group])
    gaps = np.diff(np.concatenate([[0.0], sizes, [sizes[-1] * 1.25]]))
    pts_out: list[Array] = []
    for k, g in enumerate(group):
        half = 0.45 * min(gaps[k], gaps[k + 1])
        half = max(half, 2.0)
        cx, cy, a, b, th = g.params
        m = int(np.clip(2 * np.pi * g.size / 1.5, 48, 720))
        t = np.linspace(0, 2 * np.pi, m, endpoint=False)
        c, s = np.cos(th), np.sin(th)
        ex, ey = a * np.cos(t), b * np.sin(t)
        px = cx + c * ex - s * ey
        py = cy + s * ex + c * ey
        # outward normal of the ellipse in image coordinates
        nx_l, ny_l = np.cos(t) / a, np.sin(t) / b
        nx = c * nx_l - s * ny_l
        ny = s * nx_l + c * ny_l
        nn = np.hypot(nx, ny)
        nx, ny = nx / nn, ny / nn
        steps = np.arange(-half, half + 1e-9, sample_step)
        sx = (px[:, None] + steps[None, :] * nx[:, None]).astype(np.float32)
        sy = (py[:, None] + steps[None, :] * ny[:, None]).astype(np.float32)
        inside = (sx >= 0).all(1) & (sx <= w - 1).all(1) & (sy >= 0).all(1) & (sy <= h - 1).all(1)
        if inside.mean() < 0.999:
            return MarkerEdges("partly_out_of_view")
        prof = cv2.remap(img, sx, sy, cv2.INTER_LINEAR).astype(float)
        if g.polarity < 0:  # make every profile rise from dark to bright
            prof = prof[:, ::-1]
            pos = steps[::-1]
        else:
            pos = steps
        lo = prof.min(axis=1, keepdims=True)
        hi = prof.max(axis=1, keepdims=True)
        mid = 0.5 * (lo + hi)
        above = prof >= mid
        cross = above[:, 1:] & ~above[:, :-1]  # rising crossings
        centre_dist = np.abs(0.5 * (pos[1:] + pos[:-1]))[None, :]
        score = np.where(cross, centre_dist, np.inf)
        j = np.argmin(score, axis=1)
        rows = np.arange(m)
        good = np.isfinite(score[rows, j]) & ((hi - lo)[:, 0] > 12.0)
        p0 = prof[rows, j]
        p1 = prof[rows, j + 1]
        frac = (mid[:, 0] - p0) / np.where(p1 != p0, p1 - p0, 1.0)
        off = pos[j] + frac * (pos[j + 1] - pos[j])
        # blur moves the mid-level of a curved edge toward its centre of curvature by σ²/(2R):
        # estimate σ from the edge slope (central difference over ±1 px) and undo the shift
        hw = int(round(1.0 / sample_step))
        jc = np.clip(j, hw, prof.shape[1] - 1 - hw)
        slope = (prof[rows, jc + hw] - prof[rows, jc - hw]) / 2.0
        ratio = np.clip(2.0 * slope / np.maximum((hi - lo)[:, 0], 1e-9), 1e-6, 1 - 1e-6)
        sigma = float(np.median(1.0 / (np.sqrt(2.0) * erfinv(ratio[good])))) if good.any() else 0.0
        off = off + sigma**2 / (2.0 * g.size)
        edge = np.stack([px + off * nx, py + off * ny], axis=1)[good]
        if edge.shape[0] < max(12, 0.6 * m):
            return MarkerEdges("not_found")
        pts_out.append(edge)
    return MarkerEdges("ok", tuple(pts_out))


def find_marker_edges(image: NDArray[np.uint8], marker: RingMarker) -> MarkerEdges:
    """Rough ring detection and sub-pixel edge points in a grey ``uint8`` image.

    Returns :class:`MarkerEdges` with status ``"not_found"`` when no complete set of rings is
    in the image and ``"partly_out_of_view"`` when the rings are cut by the image border.
    """
    img = np.asarray(image)
    if img.ndim != 2 or img.dtype != np.uint8:
        raise DataError(f"expected a 2-D uint8 image, got {img.dtype} {img.shape}", source="detect_marker")
    h, w = img.shape
    block = max(15, (min(h, w) // 6) | 1)
    smooth = cv2.GaussianBlur(img, (0, 0), 1.5)  # the rough pass only; edges use the raw image
    binary = cv2.adaptiveThreshold(smooth, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV, block, 10)
    binary = cv2.morphologyEx(binary, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    ellipses = _contour_ellipses(binary, min_points=20)
    status, groups = _find_groups(ellipses, marker, (h, w))
    if status != "ok":
        return MarkerEdges(status)
    imgf = img.astype(np.float32)
    last = MarkerEdges("not_found")
    for group in groups:
        edges = _refine_edges(imgf, group)
        if edges.status == "ok":
            return edges
        last = edges
    return last


def detect_marker(image: NDArray[np.uint8], camera: Camera, marker: RingMarker) -> MarkerObservation:
    """Detect the ring marker in a CCD image and measure its centre and normal.

    Parameters
    ----------
    image : (h, w) uint8 array
        Grey image of ``camera`` (size must match).
    camera : Camera
        Intrinsics and distortion.
    marker : RingMarker

    Returns
    -------
    MarkerObservation
        ``success`` False with status ``"not_found"``, ``"partly_out_of_view"`` or
        ``"inconsistent"`` rather than a wrong pose.
    """
    img = np.asarray(image)
    if img.shape != (camera.height, camera.width):
        raise DataError(
            f"image is {img.shape[1]}x{img.shape[0]}, camera {camera.name} is {camera.width}x{camera.height}",
            source="detect_marker",
        )
    return estimate_marker(camera, find_marker_edges(img, marker), marker)


def draw_marker_detection(image: NDArray[np.uint8], camera: Camera, observation: MarkerObservation) -> NDArray[np.uint8]:
    """Colour copy of ``image`` with the fitted ring ellipses (green) and the corrected centre (red).

    The ellipses are drawn in the distorted image (their undistorted fit re-distorted).
    """
    img = cv2.cvtColor(np.asarray(image), cv2.COLOR_GRAY2BGR)
    if not observation.success:
        cv2.putText(img, observation.status, (20, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.2, (0, 0, 255), 2)
        return img
    Kinv = np.linalg.inv(camera.K)
    cam0 = camera.with_pose(np.eye(4))
    t = np.linspace(0, 2 * np.pi, 180)
    for cx, cy, a, b, th in observation.ellipses:
        c, s = np.cos(th), np.sin(th)
        u = cx + c * a * np.cos(t) - s * b * np.sin(t)
        v = cy + s * a * np.cos(t) + c * b * np.sin(t)
        rays = np.stack([u, v, np.ones_like(u)], axis=1) @ Kinv.T
        uv = project(cam0, rays * 1000.0).pixels
        shift = 4
        pts = np.rint(uv * (1 << shift)).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(img, [pts], True, (0, 200, 0), 1, cv2.LINE_AA, shift)
    cu, cv_ = observation.centre_px
    cv2.drawMarker(img, (int(round(cu)), int(round(cv_))), (0, 0, 255), cv2.MARKER_CROSS, 24, 1, cv2.LINE_AA)
    return img
