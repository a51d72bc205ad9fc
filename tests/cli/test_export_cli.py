"""``aimmcal export`` and ``--controller-calibration``: a synthetic UR10e calibration.conf end to end, and the errors.

Runs without ../shared (the real files: tests/realdata/test_ur_calibration_conf.py).
"""

import json

import numpy as np
import pytest
import yaml

from aimmcal.cli import main
from aimmcal.io.controller_frames import parse_krl_frames, parse_rapid_frames
from aimmcal.io.importers import read_ur_joint_origins
from aimmcal.io.robot_file import load_robot
from aimmcal.io.ur_calibration import DELTA_KEYS, format_value, read_calibration_conf
from aimmcal.kinematics.conventions import model_from_joint_origins
from aimmcal.kinematics.fk import chain_transform
from aimmcal.kinematics.presets import kuka_kr500, ur_dh_table

#: A calibration.conf as UR writes it (section, the four deltas, UR's own keys); values: a
#: near-parallel UR10e-like set (Δd of hundreds of metres on joints 2-4, cancelling).
DELTAS = {  # from a perturbed nominal arm (σ 1 mrad, 0.2 mm), rounded to 6 digits
    "delta_theta": [0.00168662, 0.271598, -1.45568, 1.1854, 0.00128026, -0.000147095],
    "delta_a": [-0.000357266, 0.0222582, 0.35628, 0.000241963, -0.000163975, 0.0],
    "delta_d": [7.17538e-05, -197.301, -115.155, 312.457, 0.000125431, 0.000178507],
    "delta_alpha": [0.00151068, -0.000833521, 0.00169568, 0.00218321, 0.000214825, 0.0],
}
CONF = (
    "\n".join(
        [
            "[mounting]",
            *(f"{k} = [ {', '.join(format_value(v) for v in vals)}]" for k, vals in DELTAS.items()),
            "joint_checksum = [ 0xb455f77a, 0xb437b9f9, 0xb531fd6e, 0xb4249736, 0xb412c748, 0xb4159beb]",
            "calibration_status = 2 # 0 == notInitialized / 1 == notLinearised / 2 == Linearised",
            "joint_raw_offset = [ 4.2, 4.1, 1.0, 3.6, 3.6, 3.6]",
            "file_save_count = 1",
        ]
    )
    + "\n"
)


def _run(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def conf(tmp_path):
    p = tmp_path / "calibration.conf"
    p.write_text(CONF)
    return p


def _dh_chain(deltas, q):
    """UR's calibrated DH chain of the ur10e table (mm), longdouble, written here independently."""
    nom = ur_dh_table("ur10e")
    ld = np.longdouble
    T = np.broadcast_to(np.eye(4, dtype=ld), q.shape[:-1] + (4, 4))
    for i in range(6):
        t = ld(deltas["delta_theta"][i]) + q[..., i].astype(ld)
        d = (ld(nom["d"][i]) + ld(deltas["delta_d"][i])) * 1000
        a = (ld(nom["a"][i]) + ld(deltas["delta_a"][i])) * 1000
        al = ld(nom["alpha"][i]) + ld(deltas["delta_alpha"][i])
        A = np.zeros(q.shape[:-1] + (4, 4), dtype=ld)
        ct, st, ca, sa = np.cos(t), np.sin(t), np.cos(al), np.sin(al)
        A[..., 0, 0], A[..., 0, 1], A[..., 0, 2], A[..., 0, 3] = ct, -st * ca, st * sa, a * ct
        A[..., 1, 0], A[..., 1, 1], A[..., 1, 2], A[..., 1, 3] = st, ct * ca, -ct * sa, a * st
        A[..., 2, 1], A[..., 2, 2], A[..., 2, 3], A[..., 3, 3] = sa, ca, d, 1
        T = T @ A
    return T.astype(float)


def test_preset_plus_conf_is_urs_calibrated_chain(conf):
    model = load_robot("ur10e", conf)
    q = np.random.default_rng(0).uniform(-2 * np.pi, 2 * np.pi, (1000, 6))
    T = chain_transform(model, "base", "tcp", q)
    ref = _dh_chain(DELTAS, q)
    assert np.abs(T[:, :3, 3] - ref[:, :3, 3]).max() < 1e-9
    assert np.abs(T[:, :3, :3] - ref[:, :3, :3]).max() < 1e-12
    nominal = chain_transform(load_robot("ur10e"), "base", "tcp", q)
    assert np.linalg.norm(T[:, :3, 3] - nominal[:, :3, 3], axis=1).mean() > 0.5  # the deltas do something


def test_export_conf_with_template_returns_the_file(conf, tmp_path, capsys):
    out, js = tmp_path / "out.conf", tmp_path / "out.json"
    code, stdout, err = _run(
        [
            "export",
            "--robot",
            "ur10e",
            "--controller-calibration",
            conf,
            "--to",
            "ur-calibration-conf",
            "--template",
            conf,
            "--out",
            out,
            "--json",
            js,
        ],
        capsys,
    )
    assert code == 0, err
    assert out.read_text() == CONF
    doc = json.loads(js.read_text())
    assert doc["ur_model"] == "ur10e" and doc["max_fk_error_mm"] < 1e-9
    assert doc["deltas_m_rad"] == DELTAS
    assert "PolyScope TCP" in stdout
    # without a template: UR's keys are not invented, the deltas agree to the conversion's rounding
    code, _, err = _run(
        ["export", "--robot", "ur10e", "--controller-calibration", conf, "--to", "ur-calibration-conf", "--out", out], capsys
    )
    assert code == 0, err
    back = read_calibration_conf(out)
    assert "joint_raw_offset" not in out.read_text() and back.calibration_status == 2
    for k in DELTA_KEYS:
        np.testing.assert_allclose(back.deltas[k], DELTAS[k], rtol=0, atol=1e-9 if k == "delta_d" else 1e-12)


def test_export_ros_kinematics_is_the_same_arm(conf, tmp_path, capsys):
    out = tmp_path / "kinematics.yaml"
    code, _, err = _run(
        ["export", "--robot", "ur10e", "--controller-calibration", conf, "--to", "ur-ros-kinematics", "--out", out], capsys
    )
    assert code == 0, err
    assert yaml.safe_load(out.read_text())["kinematics"]["hash"].startswith("calib_")
    q = np.random.default_rng(1).uniform(-np.pi, np.pi, (500, 6))
    T = chain_transform(model_from_joint_origins(read_ur_joint_origins(out)), "base", "flange", q)
    ref = _dh_chain(DELTAS, q)
    assert np.abs(T[:, :3, 3] - ref[:, :3, 3]).max() < 1e-9
    assert np.abs(T[:, :3, :3] - ref[:, :3, :3]).max() < 1e-12


def test_simulate_calibrate_export_round_trip(conf, tmp_path, capsys):
    """Truth = ur10e + conf; calibrate the nominal ur10e; the exported conf + mounting + TCP is the calibrated robot."""
    m = tmp_path / "m.csv"
    code, _, err = _run(
        [
            "simulate",
            "--robot",
            "ur10e",
            "--truth",
            "ur10e",
            "--truth-controller-calibration",
            conf,
            "--poses",
            50,
            "--validation",
            30,
            "--noise-mm",
            0,
            "--seed",
            3,
            "--out",
            m,
        ],
        capsys,
    )
    assert code == 0, err
    # the nominal with the same calibration is the truth: nothing left to calibrate
    code, _, err = _run(
        ["calibrate", "--robot", "ur10e", "--controller-calibration", conf, "--data", m, "--json", tmp_path / "c0.json"], capsys
    )
    assert code == 0, err
    assert json.loads((tmp_path / "c0.json").read_text())["before"]["mean_mm"] < 1e-9
    code, _, err = _run(
        ["calibrate", "--robot", "ur10e", "--data", m, "--out", tmp_path / "cal", "--json", tmp_path / "c.json"], capsys
    )
    assert code == 0, err
    c = json.loads((tmp_path / "c.json").read_text())
    assert c["before"]["mean_mm"] > 0.5 and c["after"]["mean_mm"] < 1e-6
    out, js = tmp_path / "cal.conf", tmp_path / "e.json"
    code, _, err = _run(
        [
            "export",
            "--robot",
            tmp_path / "cal" / "calibrated_robot.yaml",
            "--to",
            "ur-calibration-conf",
            "--template",
            conf,
            "--out",
            out,
            "--json",
            js,
        ],
        capsys,
    )
    assert code == 0, err
    doc = json.loads(js.read_text())
    assert read_calibration_conf(out).lines[5:] == tuple(CONF.splitlines())[5:]  # UR's keys kept
    calibrated = load_robot(tmp_path / "cal" / "calibrated_robot.yaml")
    installed = load_robot("ur10e", out)
    q = np.random.default_rng(2).uniform(-np.pi, np.pi, (1000, 6))
    p_cal = chain_transform(calibrated, "world", "tcp", q)[:, :3, 3]
    T_inst = np.array(doc["T_world_urbase"]) @ chain_transform(installed, "base", "tcp", q) @ np.array(doc["T_urflange_tcp"])
    assert np.abs(T_inst[:, :3, 3] - p_cal).max() < 1e-9
    truth = load_robot("ur10e", conf)
    assert np.abs(chain_transform(truth, "world", "tcp", q)[:, :3, 3] - p_cal).max() < 1e-5


def test_export_krl_and_rapid_frames(tmp_path, capsys):
    model = kuka_kr500()
    krl, rapid, js = tmp_path / "frames.dat", tmp_path / "frames.mod", tmp_path / "f.json"
    code, _, err = _run(
        ["export", "--robot", "kuka-kr500", "--to", "krl-frames", "--base-index", 4, "--tool-index", 2, "--out", krl, "--json", js],
        capsys,
    )
    assert code == 0, err
    frames = parse_krl_frames(krl.read_text(), str(krl))
    assert set(frames["BASE_DATA"]) == {4} and set(frames["TOOL_DATA"]) == {2}
    np.testing.assert_allclose(model.T_world_base @ frames["BASE_DATA"][4], np.eye(4), atol=1e-6)
    np.testing.assert_allclose(frames["TOOL_DATA"][2], model.T_flange_tcp, atol=1e-6)
    assert len(json.loads(js.read_text())["BASE_DATA"]["4"]) == 6
    code, _, err = _run(
        [
            "export",
            "--robot",
            "kuka-kr500",
            "--to",
            "rapid-frames",
            "--wobj-name",
            "wobj_ws1",
            "--tool-name",
            "tool_cal",
            "--out",
            rapid,
        ],
        capsys,
    )
    assert code == 0, err
    r = parse_rapid_frames(rapid.read_text(), str(rapid))
    np.testing.assert_allclose(model.T_world_base @ r["wobjdata"]["wobj_ws1"], np.eye(4), atol=1e-6)
    np.testing.assert_allclose(r["tooldata"]["tool_cal"], model.T_flange_tcp, atol=1e-6)


def test_export_urdf(tmp_path, capsys):
    out = tmp_path / "r.urdf"
    code, _, err = _run(["export", "--robot", "ur10e", "--to", "urdf", "--out", out], capsys)
    assert code == 0, err
    assert "<robot" in out.read_text() and out.read_text().count("<joint") >= 6


def test_robot_file_key(conf, tmp_path, capsys):
    """A robot file with UR's DH joints and ``controller_calibration:`` (relative to the file) = preset + conf."""
    nom = ur_dh_table("ur10e")
    joints = [
        {
            "convention": "dh",
            "theta": 0.0,
            "d": nom["d"][i] * 1000,
            "a": nom["a"][i] * 1000,
            "alpha": float(np.degrees(nom["alpha"][i])),
            "limits": [-360, 360],
        }
        for i in range(6)
    ]
    doc = {
        "name": "my-ur10e",
        "units": {"length": "mm", "angle": "deg"},
        "joints": joints,
        "tool": {"x": 0, "y": 0, "z": 50},
        "controller_calibration": "calibration.conf",
    }
    (tmp_path / "sub").mkdir()
    robot = tmp_path / "my_ur10e.yaml"
    robot.write_text(yaml.safe_dump(doc))
    model = load_robot(robot)
    q = np.random.default_rng(4).uniform(-np.pi, np.pi, (300, 6))
    ref = _dh_chain(DELTAS, q)
    T = chain_transform(model, "base", "tcp", q)
    np.testing.assert_allclose(T[:, :3, 3], ref[:, :3, 3] + 50 * ref[:, :3, 2], atol=1e-9)
    # the key and the option both: refused
    code, _, err = _run(
        ["export", "--robot", robot, "--controller-calibration", conf, "--to", "urdf", "--out", tmp_path / "x.urdf"], capsys
    )
    assert code == 2 and "controller_calibration: the robot file names a controller_calibration" in err
    assert not (tmp_path / "x.urdf").exists()


def _conf_with(tmp_path, text):
    p = tmp_path / "bad.conf"
    p.write_text(text)
    return p


BAD_CONFS = [
    ("[other]\nx = 1\n", "bad.conf: no \\[mounting\\] section"),
    (CONF.replace("delta_alpha", "delta_beta"), "bad.conf: \\[mounting\\] has no delta_alpha"),
    (CONF.replace("delta_a = [ -0.000357266,", "delta_a = [ ,"), "bad.conf:3: delta_a: value 1 is not a number: ''"),
    (CONF.replace("delta_d = [ 7.17538e-05,", "delta_d = ["), "bad.conf:4: delta_d: 5 values, expected 6"),
    (CONF.replace("delta_d = [ 7.17538e-05,", "delta_d = [ nan,"), "bad.conf:4: delta_d: value 1 is not finite"),
    (CONF.replace("delta_d = [ 7.17538e-05,", "delta_d = [ zero,"), "bad.conf:4: delta_d: value 1 is not a number"),
    (CONF.replace("delta_d = [", "delta_d = (").replace("0.000178507]", "0.000178507)"), "bad.conf:4: delta_d: expected a list"),
    (CONF + "delta_d = [1, 2, 3, 4, 5, 6]\n", "bad.conf:10: key delta_d given twice"),
    (CONF + "[mounting]\n", "bad.conf:10: section \\[mounting\\] given twice"),
]


@pytest.mark.parametrize(("text", "match"), BAD_CONFS)
def test_bad_calibration_conf_exits_2_naming_file_and_key(tmp_path, capsys, text, match):
    import re

    out = tmp_path / "x.urdf"
    code, _, err = _run(
        ["export", "--robot", "ur10e", "--controller-calibration", _conf_with(tmp_path, text), "--to", "urdf", "--out", out], capsys
    )
    assert code == 2
    assert re.search(match, err), err
    assert "Traceback" not in err and not out.exists()


def test_cli_errors(conf, tmp_path, capsys):
    out = tmp_path / "x.out"
    cases = [
        (
            ["export", "--robot", "ur10e", "--controller-calibration", tmp_path / "none.conf", "--to", "urdf"],
            "none.conf: file not found",
        ),
        (
            ["export", "--robot", "kuka-kr500", "--controller-calibration", conf, "--to", "urdf"],
            "kuka-kr500: a controller calibration adds UR's DH deltas to UR's nominal arm",
        ),
        (["export", "--robot", "kuka-kr500", "--to", "ur-calibration-conf"], "kuka-kr500: not a UR arm: the nearest nominal UR"),
        (
            ["export", "--robot", "kuka-kr500", "--to", "krl-frames", "--template", conf],
            "--template: goes with --to ur-calibration-conf",
        ),
        (["export", "--robot", "ur10e", "--to", "ur-calibration-conf", "--ur-model", "ur7"], "not a UR model: 'ur7'"),
        (["export", "--robot", "ur10e", "--to", "urdf", "--ur-model", "ur10e"], "--ur-model: goes with --to ur-"),
        (["export", "--robot", "ur10e", "--to", "ur-ros-kinematics", "--ur-model", "ur5e"], "ur10e: not a UR arm"),
        (
            ["export", "--robot", "ur10e", "--to", "ur-ros-kinematics", "--json", out],
            "x.out: is also another output of this command",
        ),
        (["export", "--robot", "kuka-kr500", "--to", "rapid-frames", "--tool-name", "9tool"], "RAPID name: not a RAPID identifier"),
        (
            ["export", "--robot", "ur10e", "--to", "ur-calibration-conf", "--template", tmp_path / "none.conf"],
            "none.conf: file not found",
        ),
        (
            [
                "simulate",
                "--robot",
                "kuka-kr500",
                "--truth",
                "paper",
                "--truth-controller-calibration",
                conf,
                "--poses",
                5,
                "--noise-mm",
                0,
                "--seed",
                0,
            ],
            "--truth-controller-calibration: goes with a UR --truth",
        ),
    ]
    for args, match in cases:
        if "--out" not in args:
            args = [*args, "--out", out]
        code, _, err = _run(args, capsys)
        assert code == 2, (args, err)
        assert match in err, (args, err)
        assert "Traceback" not in err
        assert not out.exists() or "--json" in args
    code, _, err = _run(["export", "--robot", "ur10e", "--to", "frames", "--out", out], capsys)
    assert code == 2 and "'frames' is not one of" in err


@pytest.mark.parametrize(
    ("value", "match"),
    [
        (5, "controller_calibration: expected the file name of a UR calibration.conf"),
        ("missing.conf", "controller_calibration: no such file"),
        ("calibration.conf", "the DH joints are not in UR's form"),
    ],
)
def test_robot_file_key_errors(tmp_path, capsys, value, match):
    robot = tmp_path / "r.yaml"
    (tmp_path / "calibration.conf").write_text(CONF)
    doc = {
        "name": "r",
        "joints": [{"convention": "dh", "theta": 0, "d": 0, "a": 100, "alpha": 0, "limits": [-90, 90]} for _ in range(6)],
        "controller_calibration": value,
    }
    robot.write_text(yaml.safe_dump(doc))
    code, _, err = _run(["export", "--robot", robot, "--to", "urdf", "--out", tmp_path / "x.urdf"], capsys)
    assert code == 2 and match in err and str(robot) in err


def test_krl_and_rapid_take_more_workstations(tmp_path, capsys):
    """Each workstation's base (a base-pose file, T_world_base) gets its own BASE_DATA index / wobjdata."""
    from aimmcal.io.controller_frames import transform_from_krl
    from aimmcal.io.urdf import save_base_pose

    model = kuka_kr500()
    T_ws2 = transform_from_krl([2500.0, -800.0, 10.0, 120.0, 0.5, -0.25])
    station = model.with_base(T_ws2)
    save_base_pose(station, tmp_path / "ws2_base.yaml")
    krl = tmp_path / "f.dat"
    code, _, err = _run(
        ["export", "--robot", "kuka-kr500", "--to", "krl-frames", "--base-pose", f"7={tmp_path / 'ws2_base.yaml'}", "--out", krl],
        capsys,
    )
    assert code == 0, err
    frames = parse_krl_frames(krl.read_text())
    assert set(frames["BASE_DATA"]) == {1, 7}
    np.testing.assert_allclose(T_ws2 @ frames["BASE_DATA"][7], np.eye(4), atol=1e-6)
    rapid = tmp_path / "f.mod"
    code, _, err = _run(
        [
            "export",
            "--robot",
            "kuka-kr500",
            "--to",
            "rapid-frames",
            "--base-pose",
            f"wobj_ws2={tmp_path / 'ws2_base.yaml'}",
            "--out",
            rapid,
        ],
        capsys,
    )
    assert code == 0, err
    np.testing.assert_allclose(T_ws2 @ parse_rapid_frames(rapid.read_text())["wobjdata"]["wobj_ws2"], np.eye(4), atol=1e-6)
    bad = [
        (["--to", "krl-frames", "--base-pose", "x=y"], "--base-pose: expected a BASE_DATA index 1..128"),
        (["--to", "krl-frames", "--base-pose", "7"], "--base-pose: expected KEY=FILE"),
        (["--to", "krl-frames", "--base-pose", f"1={tmp_path / 'ws2_base.yaml'}"], "BASE_DATA[1] is --base-index's"),
        (
            [
                "--to",
                "krl-frames",
                "--base-pose",
                f"2={tmp_path / 'ws2_base.yaml'}",
                "--base-pose",
                f"2={tmp_path / 'ws2_base.yaml'}",
            ],
            "--base-pose: 2 given twice",
        ),
        (["--to", "urdf", "--base-pose", f"2={tmp_path / 'ws2_base.yaml'}"], "--base-pose: goes with --to krl-frames"),
        (["--to", "krl-frames", "--base-pose", f"2={tmp_path / 'none.yaml'}"], "none.yaml: cannot read the base-pose"),
        (["--to", "rapid-frames", "--base-pose", f"2ws={tmp_path / 'ws2_base.yaml'}"], "not a RAPID identifier"),
    ]
    for args, match in bad:
        out = tmp_path / "bad.out"
        code, _, err = _run(["export", "--robot", "kuka-kr500", *args, "--out", out], capsys)
        assert code == 2 and match in err, (args, err)
        assert not out.exists()
