"""Camera YAML and detections CSV: round trips and one-line errors naming file and row."""

from __future__ import annotations

import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.vision.camera import Camera, look_at
from aimmcal.vision.files import Detections, load_cameras, load_detections, save_cameras, save_detections


@pytest.fixture
def cams():
    return (
        Camera.from_intrinsics(
            fx=1000,
            width=1280,
            height=1024,
            dist=[-0.05, 0.01, 0, 0, 0.001],
            T_world_camera=look_at([0, 0, 4000], [3000, 3000, 0]),
            name="ir0",
        ),
        Camera.from_intrinsics(
            fx=1010,
            fy=1005,
            cx=640,
            cy=510,
            width=1280,
            height=1024,
            T_world_camera=look_at([6000, 0, 4000], [3000, 3000, 0]),
            name="ir1",
        ),
    )


def test_camera_round_trip(tmp_path, cams):
    p = tmp_path / "cams.yaml"
    save_cameras(p, cams)
    back = load_cameras(p)
    assert [c.name for c in back] == ["ir0", "ir1"]
    for a, b in zip(cams, back, strict=True):
        np.testing.assert_array_equal(a.K, b.K)
        np.testing.assert_array_equal(a.dist, b.dist)
        np.testing.assert_allclose(a.T_world_camera, b.T_world_camera, atol=1e-12)


def test_detections_round_trip(tmp_path, cams, rng):
    px = rng.uniform(0, 1000, (2, 3, 2))
    px[1, 2] = np.nan
    det = Detections(("ir0", "ir1"), ("b1", "b2", "b3"), px)
    p = tmp_path / "det.csv"
    save_detections(p, det)
    back = load_detections(p, cams, ["b1", "b2", "b3"])
    np.testing.assert_allclose(back.pixels, px, atol=1e-4)
    assert np.isnan(back.pixels[1, 2]).all()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("cameras: []\n", r"cams.yaml:1: cameras: expected at least 1 entry, got 0"),
        ("cameras: [{name: a}]\n", r"cams.yaml:1: cameras\[0\]: missing keys \['width'"),
        (
            "cameras: [{name: a, width: 10, height: 10, fx: 1, fy: 1, cx: 5, cy: 5, distortion: [0, 0],"
            " T_world_camera: [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]\n",
            r"cams.yaml:1: cameras\[0\].distortion: expected a list of 5 finite numbers",
        ),
        (
            "cameras: [{name: a, width: 10, height: 10, fx: -1, fy: 1, cx: 5, cy: 5, distortion: [0, 0, 0, 0, 0],"
            " T_world_camera: [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]\n",
            "cams.yaml: a: K must be",
        ),
        (
            "cameras: [{name: a, width: 10, height: 10, fx: 1, fy: 1, cx: 5, cy: 5, distortion: [0, 0, 0, 0, 0],"
            " T_world_camera: [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]\n",
            "not orthonormal",
        ),
        ("units: {length: m}\ncameras: [{name: a}]\n", r"cams.yaml:1: units.length: expected one of mm, got 'm'"),
        ("cameras: [\n", "malformed YAML"),
    ],
)
def test_camera_file_errors(tmp_path, text, match):
    p = tmp_path / "cams.yaml"
    p.write_text(text)
    with pytest.raises(DataError, match=match):
        load_cameras(p)


def test_duplicate_camera_names(tmp_path, cams):
    p = tmp_path / "cams.yaml"
    save_cameras(p, (cams[0], cams[0]))
    with pytest.raises(DataError, match="duplicate camera name"):
        load_cameras(p)


@pytest.mark.parametrize(
    ("body", "match"),
    [
        ("cam,point,u,v\n", r"det.csv:1: header must be camera,point,u_px,v_px"),
        ("camera,point,u_px,v_px\nir9,b1,1,2\n", r"det.csv:2: unknown camera 'ir9'"),
        ("camera,point,u_px,v_px\nir0,b1,1,2\nir0,b1,3,4\n", r"det.csv:3: second detection of b1 by ir0"),
        ("camera,point,u_px,v_px\nir0,b1,x,2\n", r"det.csv:2: u_px, v_px must be numbers"),
        ("camera,point,u_px,v_px\nir0,b1,nan,2\n", r"det.csv:2: u_px, v_px must be finite"),
        ("camera,point,u_px,v_px\nir0,b1,1,2,3\n", r"det.csv:2: expected 4 columns"),
        ("camera,point,u_px,v_px\nir0,b1,5000,2\n", r"det.csv:2: pixel \(5000.0, 2.0\) outside the 1280x1024"),
        ("camera,point,u_px,v_px\nir0,b7,1,2\n", r"det.csv:2: unknown point 'b7'"),
    ],
)
def test_detection_file_errors(tmp_path, cams, body, match):
    p = tmp_path / "det.csv"
    p.write_text(body)
    with pytest.raises(DataError, match=match):
        load_detections(p, cams, ["b1", "b2"])
