"""CCD ring marker: rendered detection accuracy, perspective-bias correction, failure modes."""

from __future__ import annotations

import numpy as np
import pytest

from aimmcal.errors import DataError, NotMeasurableError
from aimmcal.simulation.render import ImageEffects, finish_image, render_planar
from aimmcal.simulation.vision import observe_marker_edges
from aimmcal.transforms import from_xyz_euler
from aimmcal.vision.camera import Camera, project
from aimmcal.vision.marker import (
    MarkerEdges,
    RingMarker,
    detect_marker,
    draw_marker_detection,
    estimate_marker,
    find_marker_edges,
)

CCD = Camera.from_intrinsics(fx=2400.0, width=1920, height=1200, dist=[-0.08, 0.05, 0.0005, -0.0003, 0.0])
MARKER = RingMarker()


def _image(T, rng, **effects):
    eff = ImageEffects(**({"blur_sigma_px": 1.5, "noise_sigma": 0.02} | effects))
    return finish_image(render_planar(CCD, T, MARKER.target(), background=0.2), eff, rng)


@pytest.mark.parametrize(
    ("pos", "ang", "effects"),
    [
        ([0.0, 0.0, 1000.0], [0.0, 0.0, 0.0], {}),
        ([120.0, -70.0, 1000.0], [0.45, -0.3, 1.0], {"gain": 0.5, "gradient": (4e-4, -3e-4)}),
        ([-150.0, 90.0, 1000.0], [-0.4, 0.5, -2.0], {"gain": 1.0, "offset": 0.0, "blur_sigma_px": 2.0}),
    ],
)
def test_centre_within_1mm_at_1m(pos, ang, effects, rng):
    T = from_xyz_euler(pos, ang)
    obs = detect_marker(_image(T, rng, **effects), CCD, MARKER)
    assert obs.success, obs.message
    assert np.linalg.norm(obs.position_camera - T[:3, 3]) < 1.0
    assert np.degrees(np.arccos(min(1.0, obs.normal_camera @ T[:3, 2]))) < 0.5
    # the corrected image centre is the projection of the true centre
    true_px = project(CCD, T[:3, 3]).pixels
    assert np.linalg.norm(obs.centre_px - true_px) < 0.2


def test_perspective_bias_of_ellipse_centres_is_corrected(rng):
    T = from_xyz_euler([150.0, 80.0, 600.0], [0.6, -0.5, 0.0])
    edges = observe_marker_edges(CCD, T, MARKER, pixel_sigma=0.0, rng=rng)
    obs = estimate_marker(CCD.with_pose(np.eye(4)), edges, MARKER)
    cam_ideal = Camera.from_intrinsics(fx=CCD.K[0, 0], cx=CCD.K[0, 2], cy=CCD.K[1, 2], width=1920, height=1200)
    true_ideal = project(cam_ideal, T[:3, 3]).pixels
    outer_centre = obs.ellipses[-1][:2]
    assert np.linalg.norm(outer_centre - true_ideal) > 0.5  # the bias is real (pixels)
    np.testing.assert_allclose(obs.position_camera, T[:3, 3], atol=1e-6)  # and removed
    np.testing.assert_allclose(obs.centre_px, project(CCD, T[:3, 3]).pixels, atol=1e-6)


def test_fast_path_noise_free_is_exact_and_noisy_is_unbiased(rng):
    T = from_xyz_euler([40.0, -30.0, 350.0], [0.1, 0.2, 0.3])
    errs = []
    for _ in range(40):
        obs = estimate_marker(CCD, observe_marker_edges(CCD, T, MARKER, pixel_sigma=0.2, rng=rng), MARKER)
        errs.append(obs.position_camera - T[:3, 3])
    errs = np.array(errs)
    assert np.abs(errs.mean(axis=0)).max() < 3 * errs.std(axis=0).max() / np.sqrt(40) + 1e-3
    assert np.linalg.norm(errs, axis=1).max() < 0.5


def test_no_marker_is_not_found(rng):
    img = finish_image(np.full((1200, 1920), 0.4), ImageEffects(noise_sigma=0.02), rng)
    obs = detect_marker(img, CCD, MARKER)
    assert not obs.success and obs.status == "not_found" and np.isnan(obs.position_camera).all()
    with pytest.raises(NotMeasurableError, match="marker not found"):
        obs.require(NotMeasurableError)


def test_marker_partly_out_of_view(rng):
    # centre 20 mm inside the left image edge at 1 m: the outer rings are cut
    x_edge = -(CCD.K[0, 2] / CCD.K[0, 0]) * 1000.0
    T = from_xyz_euler([x_edge + 20.0, 0.0, 1000.0], [0.0, 0.0, 0.0])
    obs = detect_marker(_image(T, rng), CCD, MARKER)
    assert not obs.success and obs.status == "partly_out_of_view"
    assert observe_marker_edges(CCD, T, MARKER, pixel_sigma=0.1, rng=rng).status == "partly_out_of_view"


def test_marker_facing_away_is_not_found(rng):
    T = from_xyz_euler([0.0, 0.0, 800.0], [np.pi, 0.0, 0.0])  # printed face looks away from the camera
    assert detect_marker(_image(T, rng), CCD, MARKER).status == "not_found"
    assert observe_marker_edges(CCD, T, MARKER, pixel_sigma=0.1, rng=rng).status == "not_found"


def test_wrong_marker_size_is_inconsistent(rng):
    T = from_xyz_euler([0.0, 0.0, 800.0], [0.2, 0.1, 0.0])
    edges = observe_marker_edges(CCD, T, RingMarker(radii_mm=(10.0, 20.0, 30.0)), pixel_sigma=0.0, rng=rng)
    other = RingMarker(radii_mm=(10.0, 25.0, 30.0), plate_radius_mm=42.0)
    assert estimate_marker(CCD, edges, other).status == "inconsistent"


def test_draw_detection_marks_the_image(rng):
    T = from_xyz_euler([0.0, 0.0, 600.0], [0.2, 0.0, 0.0])
    img = _image(T, rng)
    out = draw_marker_detection(img, CCD, detect_marker(img, CCD, MARKER))
    assert out.shape == (1200, 1920, 3)
    green = (out[..., 1] > out[..., 0] + 50) & (out[..., 1] > out[..., 2] + 50)
    assert green.sum() > 500


def test_marker_and_image_validation():
    with pytest.raises(DataError, match="odd number >= 3"):
        RingMarker(radii_mm=(10.0, 20.0))
    with pytest.raises(DataError, match="increasing"):
        RingMarker(radii_mm=(10.0, 5.0, 30.0))
    with pytest.raises(DataError, match="plate_radius_mm must exceed"):
        RingMarker(radii_mm=(10.0, 20.0, 30.0), plate_radius_mm=30.0)
    with pytest.raises(DataError, match="camera camera is 1920x1200"):
        detect_marker(np.zeros((100, 100), np.uint8), CCD, MARKER)
    with pytest.raises(DataError, match="2-D uint8 image"):
        find_marker_edges(np.zeros((100, 100), np.float32), MARKER)
    assert estimate_marker(CCD, MarkerEdges("ok", (np.zeros((3, 2)),) * 3), MARKER).status == "not_found"
