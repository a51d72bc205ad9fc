"""Files of a closed chain: chain CSV (round trip, units, errors), UR's chainMeasurement.dat, connector YAML."""

from __future__ import annotations

import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.identification.chain import ChainMeasurements
from aimmcal.io.chain_files import (
    load_connector,
    read_chain_csv,
    read_ur_chain_measurement,
    save_connector,
    ur_dual_fixture,
    ur_verification_rows,
    write_chain_csv,
)
from aimmcal.transforms import from_xyz_euler

UR_TEXT = """p[0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9,1.0,1.1,1.2] f[1,2,3,4,5,6,7,8,9,10,11,12]
p[-0.1,-0.2,-0.3,-0.4,-0.5,-0.6,-0.7,-0.8,-0.9,-1.0,-1.1,-1.2] f[-1,-2,-3,-4,-5,-6,-7,-8,-9,-10,-11,-12]
#1############################

Data used to calibrate with:
  Position:
    Mean error:         0.000243359 m
    Standard deviation: 0.000131519 m
    Max error:          0.00074296 m
  Rotation:
    Mean error:         0.000591356 rad
    Standard deviation: 0.000252998 rad
    Max error:          0.00150769 rad


Verification data:
  Position:
    Mean error:         0.000257936 m
    Standard deviation: 0.00014658 m
    Max error:          0.00074052 m
  Rotation:
    Mean error:         0.000600749 rad
    Standard deviation: 0.000250141 rad
    Max error:          0.00120588 rad

#2############################
Robot1 has 2 selected parameter
Joint 0
 * theta = 0.0042 rad
   a = 0 m
Joint 1
   Dtheta = 0.0133 rad
 * beta = 0.0011 rad

Robot2 has 0 selected parameter
Joint 0
   theta = 0 rad

Base
   theta1 = -1.5707963267948966 rad
 * alpha = -1.83 rad

Tcp
 * a = 0.2 m
"""


def test_ur_chain_measurement_reader(tmp_path):
    f = tmp_path / "chainMeasurement.dat"
    f.write_text(UR_TEXT)
    data, ur = read_ur_chain_measurement(f)
    assert len(data) == 2 and data.has_torques
    np.testing.assert_allclose(data.q1[0], [0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    np.testing.assert_allclose(data.q2[1], [-0.7, -0.8, -0.9, -1.0, -1.1, -1.2])
    np.testing.assert_allclose(data.tau2[0], [7, 8, 9, 10, 11, 12])
    assert ur.calibration.position_mean_mm == pytest.approx(0.243359)
    assert ur.verification.orientation_max_mrad == pytest.approx(1.20588)
    assert ur.robot1[1] == {"Dtheta": 0.0133, "beta": 0.0011}
    assert ur.selected == {"robot1.joint1.theta", "robot1.joint2.beta", "base.alpha", "tcp.a"}
    assert ur.tcp == {"a": 0.2}


@pytest.mark.parametrize(
    ("line", "match"),
    [
        ("p[0.1,0.2] f[1,2]", "chainMeasurement.dat:2: expected 12 joint angles and 12 torques, got 2 and 2"),
        (
            "p[0.1,x,0.3,0.4,0.5,0.6,0.7,0.8,0.9,1.0,1.1,1.2] f[1,2,3,4,5,6,7,8,9,10,11,12]",
            "chainMeasurement.dat:2: expected comma-separated numbers",
        ),
        ("q 1 2 3", "chainMeasurement.dat:2: expected a line 'p\\[12 joint angles\\] f\\[12 joint torques\\]'"),
        (
            "p[0.1,nan,0.3,0.4,0.5,0.6,0.7,0.8,0.9,1.0,1.1,1.2] f[1,2,3,4,5,6,7,8,9,10,11,12]",
            "chainMeasurement.dat:2: non-finite number",
        ),
    ],
)
def test_ur_reader_names_the_bad_line(tmp_path, line, match):
    f = tmp_path / "chainMeasurement.dat"
    f.write_text(UR_TEXT.splitlines()[0] + "\n" + line + "\n")
    with pytest.raises(DataError, match=match):
        read_ur_chain_measurement(f)


def test_ur_reader_empty_and_missing(tmp_path):
    f = tmp_path / "e.dat"
    f.write_text("#1###\n")
    with pytest.raises(DataError, match="no 'p\\[...\\] f\\[...\\]' rows"):
        read_ur_chain_measurement(f)
    with pytest.raises(DataError, match="absent.dat: file not found"):
        read_ur_chain_measurement(tmp_path / "absent.dat")
    (tmp_path / "bin.dat").write_bytes(b"p[\x00\x01]")
    with pytest.raises(DataError, match="bin.dat: binary data"):
        read_ur_chain_measurement(tmp_path / "bin.dat")
    (tmp_path / "bin.csv").write_bytes(b"q1_1 [rad]\xff\n")
    with pytest.raises(DataError, match="bin.csv"):
        read_chain_csv(tmp_path / "bin.csv", joints=(1, 1))


def test_ur_verification_rows():
    m = ur_verification_rows(13)
    assert list(np.flatnonzero(m) + 1) == [6, 12]
    with pytest.raises(DataError, match="every >= 2"):
        ur_verification_rows(10, every=1)


def test_chain_csv_round_trip_with_torques_and_a_rail(tmp_path, rng):
    q1 = rng.uniform(-2, 2, (5, 7))
    q1[:, 0] *= 500  # a rail, mm
    data = ChainMeasurements(q1, rng.uniform(-2, 2, (5, 6)), rng.normal(size=(5, 7)), rng.normal(size=(5, 6)))
    pr = ((True,) + (False,) * 6, (False,) * 6)
    f = tmp_path / "c.csv"
    write_chain_csv(f, data, prismatic=pr)
    head = f.read_text().splitlines()[0]
    assert head.startswith("q1_1 [mm],q1_2 [rad]") and "tau1_1 [N]" in head and "tau2_6 [N·m]" in head
    back = read_chain_csv(f, joints=(7, 6), prismatic=pr)
    for a, b in ((data.q1, back.q1), (data.q2, back.q2), (data.tau1, back.tau1), (data.tau2, back.tau2)):
        np.testing.assert_array_equal(a, b)


def test_chain_csv_units_and_order(tmp_path):
    f = tmp_path / "c.csv"
    cols = [f"q2_{j} [deg]" for j in range(1, 4)] + [f"q1_{j} [rad]" for j in range(1, 4)]
    f.write_text(",".join(cols) + "\n" + ",".join(["90"] * 3 + ["1"] * 3) + "\n")
    d = read_chain_csv(f, joints=(3, 3))
    np.testing.assert_allclose(d.q2, np.pi / 2)
    np.testing.assert_allclose(d.q1, 1.0)
    assert not d.has_torques


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("q1_1 [rad],q2_1 [rad]\n1,x\n", "c.csv:1: 'q2_1 \\[rad\\]': not a number: 'x'"),
        ("q1_1 [rad],q2_1 [rad]\n1,2\n3\n", "c.csv:2: expected 2 values, got 1"),
        ("q1_1 [rad],q2_1 [furlong]\n1,2\n", "unit \\[furlong\\] not one of"),
        ("q1_1 [rad],q2_1 [rad],tau1_1 [N],tau2_1 [N·m]\n1,2,3,4\n", "tau1_1 \\[N\\]'.*unit \\[N\\] not one of"),
        ("q1_1 [rad],q1_1 [rad],q2_1 [rad]\n1,1,2\n", "duplicate column 'q1_1 \\[rad\\]'"),
        ("q1_1 [rad]\n1\n", "missing column q2_1"),
        ("q1_1 [rad],q2_1 [rad],tau1_1 [N·m]\n1,2,3\n", "torque columns incomplete: missing tau2_1"),
        ("q1_1 [rad],q2_1 [rad],speed\n1,2,3\n", "unknown column 'speed'"),
        ("q1_1 [rad],q2_2 [rad]\n1,2\n", "column 'q2_2 \\[rad\\]': arm 2 has joints 1..1"),
        ("q1_1 [rad],q2_1 [rad]\n", "no data rows"),
        ("", "empty file"),
        ("q1_1 [rad],q2_1 [rad]\n1,inf\n", "c.csv:1: 'q2_1 \\[rad\\]': not finite"),
    ],
)
def test_chain_csv_errors_name_file_and_row(tmp_path, text, match):
    f = tmp_path / "c.csv"
    f.write_text(text)
    with pytest.raises(DataError, match=match):
        read_chain_csv(f, joints=(1, 1))


def test_connector_yaml_round_trip_and_errors(tmp_path):
    X, Y = ur_dual_fixture()
    f = tmp_path / "fixture.yaml"
    save_connector(f, X, Y, description="UR dual fixture")
    X2, Y2 = load_connector(f)
    np.testing.assert_allclose(X2, X, atol=1e-12)
    np.testing.assert_allclose(Y2, Y, atol=1e-12)
    # UR's connector Rz(π)·Tz(40)·Tx(200)·Rx(π/2)·Tz(−40), by hand: Rz(π)·([200, 0, 40] + Rx(π/2)·[0, 0, −40])
    np.testing.assert_allclose(X[:3, 3], [-200.0, -40.0, 40.0], atol=1e-12)
    T = from_xyz_euler(np.array([1.0, 2.0, 3.0]), np.array([10.0, 20.0, 30.0]), "XYZ", degrees=True)
    f.write_text("connector: {xyz_mm: [1, 2, 3], rpy_deg: [10, 20, 30]}\n")
    X3, Y3 = load_connector(f)
    np.testing.assert_allclose(X3, T, atol=1e-12)
    np.testing.assert_allclose(Y3, np.eye(4))
    for text, match in (
        ("base_to_base: {}\n", "expected a mapping with 'connector:'"),
        ("connector: {xyz_mm: [1, 2]}\n", "connector.xyz_mm: xyz_mm must be a list of 3"),
        ("connector: {}\nwheels: 4\n", "unknown key 'wheels'"),
        ("connector: {xyz: [1, 2, 3]}\n", "expected a mapping with xyz_mm"),
    ):
        f.write_text(text)
        with pytest.raises(DataError, match=match):
            load_connector(f)


def test_the_connector_example_of_the_docs_is_urs_fixture(tmp_path):
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "chains.md").read_text()
    block = text.split("```yaml\n", 1)[1].split("```", 1)[0]
    f = tmp_path / "fixture.yaml"
    f.write_text(block)
    X, Y = load_connector(f)
    X0, Y0 = ur_dual_fixture()
    np.testing.assert_allclose(X, X0, atol=1e-9)
    np.testing.assert_allclose(Y[:3, 3], Y0[:3, 3], atol=1e-3)
    np.testing.assert_allclose(Y[:3, :3], Y0[:3, :3], atol=1e-12)
