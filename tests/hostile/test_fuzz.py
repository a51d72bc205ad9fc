"""Property: any byte string given to a file reader gives a valid result or the package's own
error (:class:`~aimmcal.errors.AimmcalError`), never another exception.

Two sources of bytes per reader: arbitrary bytes, and a valid file of that format with random
edits (characters that matter to CSV/YAML inserted, cut or replaced), which reaches past the
header checks into the row and key validation.
"""

import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from aimmcal.errors import AimmcalError
from aimmcal.identification.data import Measurements
from aimmcal.io.measurements import read_measurements, write_measurements
from aimmcal.io.robot_file import load_robot, save_robot
from aimmcal.io.yaml_io import parse_yaml
from aimmcal.kinematics.presets import kuka_kr500
from aimmcal.metrology.files import load_distance_readings, load_point_set, load_sensor_readings
from aimmcal.vision.camera import Camera
from aimmcal.vision.files import load_cameras, load_detections, save_cameras
from aimmcal.workflow.recorded import _read_poses
from aimmcal.workflow.workshop import default_workshop_dict, load_workshop, workshop_yaml

MODEL = kuka_kr500()
CAMS = (
    Camera.from_intrinsics(fx=1000.0, width=640, height=480, name="ir0"),
    Camera.from_intrinsics(fx=1000.0, width=640, height=480, name="ir1"),
)


def _measurements_text() -> bytes:
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, (4, 6))
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "m.csv"
        write_measurements(
            p,
            MODEL,
            Measurements(q=q, p_world=rng.uniform(0, 2000, (4, 3)), sigma_mm=np.full(4, 0.02)),
            split=np.array(["calibration", "validation"] * 2),
        )
        return p.read_bytes()


def _file_text(save) -> bytes:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "f"
        save(p)
        return p.read_bytes()


VALID = {
    "workshop": workshop_yaml(default_workshop_dict()).encode(),
    "robot": _file_text(lambda p: save_robot(MODEL, p)),
    "cameras": _file_text(lambda p: save_cameras(p, CAMS)),
    "measurements": _measurements_text(),
    "distances": b"station,tracker_id,point_id,distance_mm,sigma_mm\nA,T1,P1,1000.5,0.005\nA,T2,P1,1200.0,0.005\n",
    "sensors": b"set_id,station,sensor_id,distance_mm,status\n1,BS1,U1.S1,80.0123,ok\n1,BS1,U1.S2,,out_of_range\n",
    "points": b"point_id,x_mm,y_mm,z_mm,sigma_mm\nP1,1000.0,2000.0,300.0,0.01\nP2,1.0,2.0,3.0,0.02\n",
    "detections": b"camera,point,u_px,v_px\nir0,ball1,512.31,388.02\nir1,ball1,100.0,200.0\n",
    "poses": b"set_id,workstation,station,turn,q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n1,WS1,BS1,0,1,2,3,4,5,6\n",
}

READERS = {
    "workshop": load_workshop,
    "robot": load_robot,
    "cameras": load_cameras,
    "measurements": lambda p: read_measurements(p, MODEL),
    "distances": lambda p: load_distance_readings(p, sigma_mm=0.01),
    "sensors": load_sensor_readings,
    "points": load_point_set,
    "detections": lambda p: load_detections(p, CAMS),
    "poses": lambda p: _read_poses(Path(p), 6),
}

SPECIAL = list(",\n\r\"'#:-[]{}&*!|>%@`?\t ") + [
    "1e308",
    "-1e308",
    "nan",
    "inf",
    "\ufeff",
    "\x00",
    "\xff",
    "é",
    "0",
    "-",
    "e",
    "\n  - ",
    ": ",
    "\\x",
    "..",
    "/",
]


@st.composite
def edited(draw, kind: str) -> bytes:
    text = VALID[kind].decode()
    for _ in range(draw(st.integers(1, 6))):
        i = draw(st.integers(0, len(text)))
        j = min(len(text), i + draw(st.integers(0, 12)))
        op = draw(st.sampled_from(["insert", "replace", "delete"]))
        piece = draw(st.sampled_from(SPECIAL)) if op != "delete" else ""
        text = text[:i] + piece + (text[i:] if op == "insert" else text[j:])
    return text.encode("utf-8", errors="surrogatepass")


def _check(kind: str, data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / f"input.{'yaml' if kind in ('workshop', 'robot', 'cameras') else 'csv'}"
        p.write_bytes(data)
        try:
            READERS[kind](p)
        except AimmcalError:
            pass


FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)


@pytest.mark.parametrize("kind", sorted(READERS))
@FUZZ
@given(data=st.binary(max_size=600))
def test_arbitrary_bytes(kind, data):
    _check(kind, data)


@pytest.mark.parametrize("kind", sorted(READERS))
@FUZZ
@given(data=st.data())
def test_edited_valid_file(kind, data):
    _check(kind, data.draw(edited(kind)))


@pytest.mark.parametrize("kind", sorted(READERS))
def test_the_valid_files_load(kind):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "f"
        p.write_bytes(VALID[kind])
        assert READERS[kind](p) is not None


@FUZZ
@given(text=st.text(max_size=300))
def test_parse_yaml_any_text(text):
    try:
        parse_yaml(text, "fuzz")
    except AimmcalError:
        pass
