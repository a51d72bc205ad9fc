"""Simulated devices of the guidance: the true arm, the station CCD and the station's sensors.

Only this module knows the truth (true kinematics, true base, true mountings). It produces what
the devices would report — CCD marker measurements (fast projected edges with pixel noise, or
rendered images run through :func:`~aimmcal.vision.marker.detect_marker`) and the station's
"all sensors in range" signal — as :class:`~aimmcal.vision.guidance.CellReading` values; and the
IR cameras' centroids of the platform's balls (:func:`observe_points`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from aimmcal.errors import DataError
from aimmcal.simulation.render import ImageEffects, finish_image, render_planar
from aimmcal.transforms import Array, apply, check_points, check_transform, invert, rotation_angle
from aimmcal.vision.camera import Camera, project, project_many
from aimmcal.vision.guidance import CellReading
from aimmcal.vision.marker import MarkerEdges, RingMarker, detect_marker, estimate_marker

__all__ = ["MeasurableBox", "SimulatedCell", "observe_marker_edges", "observe_points"]


def observe_points(
    cameras: Sequence[Camera],
    points_world: ArrayLike,
    *,
    pixel_sigma: float,
    rng: np.random.Generator,
    occluded: ArrayLike | None = None,
) -> Array:
    """Simulated centroid detections of world points by each camera.

    Parameters
    ----------
    cameras : sequence of Camera
        The *true* cameras (simulator side).
    points_world : (n, 3) array_like
        Ball centres in the world (mm).
    pixel_sigma : float
        Standard deviation of the centroid noise (pixels, per axis).
    rng : numpy.random.Generator
    occluded : (n_cameras, n) bool array_like, optional
        Sight lines blocked by the scene.

    Returns
    -------
    (n_cameras, n, 2) array
        Pixels, NaN where the point is outside the image, behind the camera or occluded.
    """
    p = check_points(points_world, "points_world")
    if len(cameras) == 0:
        return np.full((0, p.shape[0], 2), np.nan)
    pr = project_many(cameras, p)
    # one draw for every camera: the same numbers, in the same order, as one draw per camera
    uv = pr.pixels + rng.normal(0.0, pixel_sigma, size=pr.pixels.shape)
    seen = pr.in_image
    if occluded is not None:
        seen = seen & ~np.asarray(occluded, dtype=bool)
    return np.where(seen[..., None], uv, np.nan)


def observe_marker_edges(
    camera: Camera,
    T_camera_marker: ArrayLike,
    marker: RingMarker,
    *,
    pixel_sigma: float,
    rng: np.random.Generator,
    points_per_edge: int = 96,
) -> MarkerEdges:
    """Simulated ring edge points: projected circles plus pixel noise (Monte Carlo path).

    The cheap stand-in for rendering and :func:`detect_marker`: each edge is ``points_per_edge``
    points of the true circle, projected with the lens model, with isotropic Gaussian noise of
    ``pixel_sigma`` (pixels). A marker whose printed face looks away from the camera is
    ``"not_found"``; one with an edge point outside the image (or too close to its border to
    be measured) is ``"partly_out_of_view"``.
    """
    T = check_transform(T_camera_marker, "T_camera_marker")
    if invert(T)[2, 3] >= 0:
        return MarkerEdges("not_found")
    t = np.linspace(0.0, 2 * np.pi, points_per_edge, endpoint=False)
    radii = np.asarray(marker.radii_mm)
    circle = np.stack([radii[:, None] * np.cos(t), radii[:, None] * np.sin(t), np.zeros((radii.size, t.size))], axis=-1)
    pr = project(camera.at_origin, apply(T, circle))
    margin = 3.0
    inside = pr.in_image & (pr.pixels[..., 0] >= margin) & (pr.pixels[..., 0] <= camera.width - 1 - margin)
    inside &= (pr.pixels[..., 1] >= margin) & (pr.pixels[..., 1] <= camera.height - 1 - margin)
    if not inside.any():
        return MarkerEdges("not_found")
    if not inside.all():
        return MarkerEdges("partly_out_of_view")
    noisy = pr.pixels + rng.normal(0.0, pixel_sigma, size=pr.pixels.shape)
    return MarkerEdges("ok", tuple(noisy[k] for k in range(radii.size)))


@dataclass(frozen=True)
class MeasurableBox:
    """Stand-in for a base station's "every sensor in range" test: a box and a rotation ball.

    Attributes
    ----------
    T_station_target_nominal : (4, 4) array
        Centre of the measurable volume (nominal measuring pose).
    half_size_mm : (3,) tuple
        Half extents along the station axes (mm).
    max_rotation_rad : float
        Largest rotation away from the nominal orientation (rad).
    """

    T_station_target_nominal: Array
    half_size_mm: tuple[float, float, float] = (6.5, 6.5, 9.0)
    max_rotation_rad: float = float(np.radians(3.4))

    def __call__(self, T_station_target: ArrayLike) -> bool:
        T = check_transform(T_station_target, "T_station_target")
        N = self.T_station_target_nominal
        d = np.abs(T[:3, 3] - N[:3, 3])
        ang = float(rotation_angle(T[:3, :3] @ N[:3, :3].T))
        return bool((d <= np.asarray(self.half_size_mm)).all() and ang <= self.max_rotation_rad)


@dataclass(frozen=True)
class SimulatedCell:
    """The true workcell around one base station.

    Attributes
    ----------
    true_tcp : callable
        ``q -> T_world_tcp`` (4, 4) of the *true* arm on its *true* base (a function of ``q``:
        it is called once per distinct ``q`` the cell is asked about, and the pose kept).
    T_world_station, T_station_camera, T_tcp_target, T_target_marker : (4, 4) arrays
        True poses (mm).
    camera : Camera
        The CCD's true intrinsics and distortion (they form the image).
    marker : RingMarker
    in_range : callable
        ``T_station_target -> bool``: the station's sensors all read (metrology model or a
        :class:`MeasurableBox`).
    pixel_sigma : float
        Edge-point noise of the fast path (pixels).
    render : bool
        Render images and detect the rings instead of the fast path.
    effects : ImageEffects
        Image effects of the rendered path.
    render_cache : dict, optional
        Where :meth:`image` keeps the noiseless rendering of each view it has rendered (a
        rendering depends on the view alone), so an image of a view seen before is not rendered
        again; None keeps none.
    tcp_memo : dict, optional
        Where ``true_tcp``'s poses are kept, keyed by the function and the joint values (so a
        copy of the cell with another ``true_tcp`` may share it); None: a new one for this cell.
    reading_camera : Camera, optional
        The intrinsics the reading is computed with (the marker pose from the edges or the image):
        a real vision controller has the CCD's nominal (certified) ones; None: ``camera``'s.
    """

    true_tcp: Callable[[Array], Array]
    T_world_station: Array
    T_station_camera: Array
    T_tcp_target: Array
    T_target_marker: Array
    camera: Camera
    marker: RingMarker
    in_range: Callable[[Array], bool]
    pixel_sigma: float = 0.2
    render: bool = False
    effects: ImageEffects = field(default_factory=lambda: ImageEffects(blur_sigma_px=1.2, noise_sigma=0.01))
    render_cache: dict | None = field(default=None, repr=False, compare=False)
    tcp_memo: dict | None = field(default=None, repr=False, compare=False)
    reading_camera: Camera | None = None

    def _tcp(self, q: ArrayLike) -> Array:
        """``true_tcp(q)``, computed once per distinct ``q`` (the readings, the scoring and the
        example image ask about the same joint values)."""
        q = np.asarray(q, dtype=float)
        key = (self.true_tcp, q.shape, q.tobytes())
        T = self.tcp_memo.get(key)
        if T is None:
            T = self.tcp_memo[key] = self.true_tcp(q)
        return T

    def T_station_target(self, q: ArrayLike) -> Array:
        """True target pose in the station frame at joint values ``q``."""
        return invert(self.T_world_station) @ self._tcp(q) @ self.T_tcp_target

    def T_world_marker(self, q: ArrayLike) -> Array:
        """True marker pose in the world."""
        return self._tcp(q) @ self.T_tcp_target @ self.T_target_marker

    def T_camera_marker(self, q: ArrayLike) -> Array:
        """True marker pose in the CCD frame."""
        return invert(self.T_world_station @ self.T_station_camera) @ self.T_world_marker(q)

    def image(self, q: ArrayLike, rng: np.random.Generator) -> NDArray[np.uint8]:
        """The CCD image with the arm at ``q`` (a new noise draw from ``rng`` each call).

        With a ``render_cache``, each view's noiseless rendering is kept there (the box of
        pixels that differ from the background) and a second image of a view already seen (a
        repeated read, an example image) only gets its new noise.
        """
        T = self.T_camera_marker(q)
        key = T.tobytes()
        bg = 0.15
        kept = None if self.render_cache is None else self.render_cache.get(key)
        if kept is None:
            ideal = render_planar(self.camera, T, self.marker.target(), background=bg)
            if self.render_cache is not None:
                differs = ideal != bg
                rows, cols = np.flatnonzero(differs.any(axis=1)), np.flatnonzero(differs.any(axis=0))
                box = (rows[0], rows[-1] + 1, cols[0], cols[-1] + 1) if rows.size else (0, 0, 0, 0)
                self.render_cache[key] = (box, ideal[box[0] : box[1], box[2] : box[3]].copy())
        else:
            box, crop = kept
            ideal = np.full((self.camera.height, self.camera.width), bg)
            ideal[box[0] : box[1], box[2] : box[3]] = crop
        return finish_image(ideal, self.effects, rng)

    def read(self, q: ArrayLike, rng: np.random.Generator) -> CellReading:
        """Device reports with the arm at ``q``: the CCD's marker measurement and the station's signal."""
        T_cm = self.T_camera_marker(q)
        solver = self.camera if self.reading_camera is None else self.reading_camera
        if self.render:
            obs = detect_marker(self.image(q, rng), solver, self.marker)
        else:
            edges = observe_marker_edges(self.camera, T_cm, self.marker, pixel_sigma=self.pixel_sigma, rng=rng)
            obs = estimate_marker(solver, edges, self.marker)
        return CellReading(marker=obs, station_in_range=bool(self.in_range(self.T_station_target(q))))

    def __post_init__(self) -> None:
        for name in ("T_world_station", "T_station_camera", "T_tcp_target", "T_target_marker"):
            object.__setattr__(self, name, check_transform(getattr(self, name), name))
        if self.pixel_sigma < 0:
            raise DataError(f"pixel_sigma must be >= 0, got {self.pixel_sigma}", source="SimulatedCell")
        if self.tcp_memo is None:
            object.__setattr__(self, "tcp_memo", {})
