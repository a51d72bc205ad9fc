"""Controller axis conventions and the robot file's effort/velocity/controller keys."""

import json

import numpy as np
import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from aimmcal.cli import main
from aimmcal.errors import DataError
from aimmcal.io.robot_file import robot_to_dict
from aimmcal.io.robot_info import DEFAULT_VELOCITY, load_robot_info, save_robot_with_info
from aimmcal.kinematics import kuka_kr500
from aimmcal.kinematics.controller import KR500_CONTROLLER, ControllerMapping, to_controller, to_model


def test_kr500_home_and_data_sheet_ranges():
    # KUKA's home A = (0, -90, 90, 0, 0, 0) is the model's zero pose (upper arm vertical, forearm horizontal)
    np.testing.assert_allclose(to_model(KR500_CONTROLLER, np.deg2rad([0, -90, 90, 0, 0, 0])), 0.0, atol=1e-15)
    # the preset's limits are the KR 500 R2830 data-sheet ranges of A1..A6 (presets docstring)
    a = np.rad2deg(to_controller(KR500_CONTROLLER, kuka_kr500().joint_limits.T)).T
    np.testing.assert_allclose(a, [[-185, 185], [-130, 20], [-100, 144], [-350, 350], [-120, 120], [-350, 350]], atol=1e-9)


@given(
    arrays(float, st.tuples(st.integers(1, 4), st.just(3)), elements=st.floats(-10, 10)),
    arrays(float, 3, elements=st.sampled_from([-1.0, 1.0])),
    arrays(float, 3, elements=st.floats(-4, 4)),
)
def test_round_trip_and_batch(a, sign, offset):
    m = ControllerMapping("c", ("J1", "J2", "J3"), sign, offset)
    np.testing.assert_allclose(to_controller(m, to_model(m, a)), a, atol=1e-12)
    np.testing.assert_array_equal(to_model(m, a), np.array([to_model(m, row) for row in a]))


def test_mapping_errors():
    with pytest.raises(DataError, match="each sign must be 1 or -1"):
        ControllerMapping("c", ("A1",), [2.0], [0.0])
    with pytest.raises(DataError, match="axis names must be unique"):
        ControllerMapping("c", ("A1", "A1"), [1.0, 1.0], [0.0, 0.0])
    with pytest.raises(DataError, match=r"expected joint values of shape \(\.\.\., 6\)"):
        to_model(KR500_CONTROLLER, np.zeros(5))


def robot_file(tmp_path, **joint_keys):
    doc = robot_to_dict(kuka_kr500())
    doc["controller"] = {
        "name": "KR C4",
        "axes": [{"name": f"A{j}", "sign": 1, "offset": o} for j, o in zip(range(1, 7), (0, 90, -90, 0, 0, 0), strict=True)],
    }
    for key, values in joint_keys.items():
        for j, v in enumerate(values):
            doc["joints"][j][key] = v
    path = tmp_path / "kr500.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path, doc


def test_robot_file_keys_round_trip(tmp_path):
    path, _ = robot_file(tmp_path, effort=[9000, 9000, 6000, 3000, 3000, 1500], velocity=[70, 70, 70, 80, 80, 120])
    info = load_robot_info(path)
    np.testing.assert_allclose(info.motion.velocity, np.deg2rad([70, 70, 70, 80, 80, 120]))
    np.testing.assert_allclose(info.motion.effort, [9000, 9000, 6000, 3000, 3000, 1500])
    np.testing.assert_allclose(info.controller.offset, KR500_CONTROLLER.offset, atol=1e-15)
    save_robot_with_info(info.model, info, tmp_path / "again.yaml")
    again = load_robot_info(tmp_path / "again.yaml")
    np.testing.assert_allclose(again.motion.velocity, info.motion.velocity, rtol=1e-15)
    assert again.controller.names == info.controller.names
    np.testing.assert_allclose(again.controller.offset, info.controller.offset, rtol=1e-15)
    preset = load_robot_info("kuka-kr500")
    assert preset.controller is KR500_CONTROLLER and preset.motion.velocity[0] == DEFAULT_VELOCITY["revolute"]


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda d: d["controller"]["axes"][1].update(sign=2), r"controller.axes\[1\].sign: sign must be 1 or -1"),
        (lambda d: d["controller"]["axes"].pop(), r"'axes' must list one entry per joint \(6\), got 5"),
        (lambda d: d["controller"].update(offsets=1), r"controller: unknown key\(s\) \['offsets'\]"),
        (lambda d: d["controller"]["axes"][2].update(name="A1"), "axis names must be unique"),
        (lambda d: d["joints"][3].update(effort=-1), r"joints\[3\].effort: effort must be > 0"),
        (lambda d: d["joints"][0].update(velocity="fast"), r"joints\[0\].velocity"),
    ],
)
def test_robot_file_key_errors(tmp_path, change, match):
    path, doc = robot_file(tmp_path)
    change(doc)
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(DataError, match=match):
        load_robot_info(path)


def test_cli_controller_values_round_trip(tmp_path, capsys):
    csv = tmp_path / "a.csv"
    assert (
        main(
            [
                "simulate",
                "--robot",
                "kuka-kr500",
                "--truth",
                "paper",
                "--poses",
                "50",
                "--validation",
                "20",
                "--noise-mm",
                "0.02",
                "--seed",
                "2",
                "--joint-values",
                "controller",
                "--out",
                str(csv),
            ]
        )
        == 0
    )
    a = np.loadtxt(csv, delimiter=",", comments="#", skiprows=3, usecols=range(6))
    assert (a[:, 1] <= 20 + 1e-9).all() and (a[:, 1] >= -130 - 1e-9).all()  # A2 in the data-sheet range
    j = tmp_path / "r.json"
    capsys.readouterr()
    assert main(["calibrate", "--robot", "kuka-kr500", "--data", str(csv), "--joint-values", "controller", "--json", str(j)]) == 0
    assert json.loads(j.read_text())["after"]["mean_mm"] < 0.05
    # read as model values, the 90° offsets are refused by the plausibility gate
    assert main(["calibrate", "--robot", "kuka-kr500", "--data", str(csv)]) == 2
    assert "q2 is outside its limits" in capsys.readouterr().err


def test_cli_urdf_has_the_robot_files_limits(tmp_path):
    path, _ = robot_file(tmp_path, velocity=[70, 70, 70, 80, 80, 120])
    csv = tmp_path / "m.csv"
    assert (
        main(
            [
                "simulate",
                "--robot",
                "kuka-kr500",
                "--truth",
                "paper",
                "--poses",
                "40",
                "--noise-mm",
                "0.02",
                "--seed",
                "3",
                "--out",
                str(csv),
            ]
        )
        == 0
    )
    assert main(["calibrate", "--robot", str(path), "--data", str(csv), "--out", str(tmp_path / "o")]) == 0
    text = (tmp_path / "o" / "calibrated_robot.urdf").read_text()
    assert f'velocity="{np.deg2rad(120):.12g}"' in text and 'effort="1000"' in text
    assert load_robot_info(tmp_path / "o" / "calibrated_robot.yaml").controller.names[0] == "A1"
