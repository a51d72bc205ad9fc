"""``aimmcal design`` and ``aimmcal experiment paper --design`` end to end, and their error paths."""

from __future__ import annotations

import json

import numpy as np
import pytest

from aimmcal.cli import main
from aimmcal.io.joints import read_joint_csv, write_joint_csv
from aimmcal.kinematics import kuka_kr500, sample_configurations

SMALL = ["--robot", "kuka-kr500", "--candidates", "200", "--task-count", "20", "--seed", "2"]


def run(args, capsys):
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def test_design_writes_poses_and_summary(tmp_path, capsys):
    csv, js = tmp_path / "poses.csv", tmp_path / "d.json"
    code, out, err = run(["design", *SMALL, "--poses", "14", "--criterion", "i", "--out", str(csv), "--json", str(js)], capsys)
    assert code == 0, err
    assert csv.read_text().splitlines()[2] == "q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg"
    q = read_joint_csv(csv, kuka_kr500())
    doc = json.loads(js.read_text())
    assert q.shape == (14, 6) and doc["poses"] == 14 and doc["criterion"] == "I"
    for key in ("predicted_mean_mm", "predicted_max_mm", "criterion_value", "bound", "random", "near"):
        assert key in doc
    assert doc["bound"]["rms_mm"] <= doc["predicted_rms_mm"] < doc["random"]["predicted_rms_mm"]
    assert doc["predicted_mean_mm"] <= doc["predicted_max_mm"]
    assert len(doc["predicted_rms_after_each_mm"]) == 14
    assert 0 <= doc["near"]["near_limit_any"] <= 1
    assert "bound" in out and "random 14 poses" in out
    # same seed, same design
    code, _, _ = run(["design", *SMALL, "--poses", "14", "--criterion", "I", "--out", str(tmp_path / "b.csv")], capsys)
    np.testing.assert_array_equal(read_joint_csv(tmp_path / "b.csv", kuka_kr500()), q)


def test_design_with_task_file_and_safe_pool(tmp_path, capsys, rng):
    model = kuka_kr500()
    task = tmp_path / "task.csv"
    write_joint_csv(task, model, sample_configurations(model, 15, rng), comment="task")
    js = tmp_path / "d.json"
    code, _, err = run(
        [
            "design",
            *SMALL,
            "--poses",
            "12",
            "--criterion",
            "D",
            "--task",
            str(task),
            "--safe",
            "--margin-deg",
            "12",
            "--out",
            str(tmp_path / "p.csv"),
            "--json",
            str(js),
        ],
        capsys,
    )
    assert code == 0, err
    doc = json.loads(js.read_text())
    assert doc["task_configurations"] == 15 and doc["pool"]["margin_deg"] == pytest.approx(12)
    assert doc["pool"]["min_abs_q_deg"][4] == pytest.approx(15) and doc["pool"]["min_tcp_height_mm"] == 100
    q = read_joint_csv(tmp_path / "p.csv", model)
    assert np.all(q >= model.joint_limits[:, 0] + np.deg2rad(12) - 1e-9)


def _task(tmp_path, text):
    p = tmp_path / "t.csv"
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--poses", "0", "--criterion", "I"], "--poses: must be >= 1, got 0"),
        (["--poses", "5", "--criterion", "Q"], "criterion: unknown criterion 'Q' (expected one of D, A, E, O1, I)"),
        (["--poses", "300", "--criterion", "D"], "--candidates: must be >= --poses (300), got 200"),
        (["--poses", "5", "--criterion", "D", "--noise-mm", "0"], "--noise-mm: must be > 0 mm, got 0"),
        (["--poses", "5", "--criterion", "D", "--noise-mm", "nan"], "--noise-mm: must be a finite number, got 'nan'"),
        (["--poses", "5", "--criterion", "D", "--margin-deg", "-1"], "--margin-deg: must be >= 0 deg, got -1"),
        (["--poses", "5", "--criterion", "D", "--margin-deg", "90"], "margin: 90 deg leaves no range on joint 2"),
        (["--poses", "5", "--criterion", "D", "--task-count", "0"], "--task-count: must be >= 1, got 0"),
        (["--poses", "5", "--criterion", "D", "--robot", "no-such-robot"], "no-such-robot"),
    ],
)
def test_design_bad_input_exits_2_with_one_line(tmp_path, capsys, args, message):
    code, out, err = run(["design", *SMALL, *args, "--out", str(tmp_path / "p.csv")], capsys)
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "p.csv").exists()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("q1_deg,q2_deg\n1,2\n", "t.csv:1: header must be q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg"),
        ("# only a comment\n", "t.csv: no header line"),
        ("q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n", "t.csv: no data rows"),
        ("q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n1,2,3,4,5\n", "t.csv:2: 5 cells, header has 6"),
        ("q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n1,2,x,4,5,6\n", "t.csv:2: q3_deg: expected a number, got 'x'"),
        ("q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n1,2,inf,4,5,6\n", "t.csv:2: q3_deg: expected a finite number"),
        (
            "q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n1,2,3,4,5,6\n0,150,0,0,40,0\n",
            "t.csv:3: q2_deg = 150 is outside the joint limits [-40, 110]",
        ),
    ],
)
def test_design_task_file_errors(tmp_path, capsys, text, message):
    code, _, err = run(
        ["design", *SMALL, "--poses", "5", "--criterion", "I", "--task", _task(tmp_path, text), "--out", str(tmp_path / "p.csv")],
        capsys,
    )
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


def test_design_missing_task_file(tmp_path, capsys):
    code, _, err = run(
        [
            "design",
            *SMALL,
            "--poses",
            "5",
            "--criterion",
            "I",
            "--task",
            str(tmp_path / "none.csv"),
            "--out",
            str(tmp_path / "p.csv"),
        ],
        capsys,
    )
    assert code == 2 and "none.csv: file not found" in err


def test_experiment_paper_with_designed_poses(tmp_path, capsys):
    js = tmp_path / "r.json"
    code, out, err = run(
        [
            "experiment",
            "paper",
            "--poses",
            "30",
            "--validation",
            "30",
            "--seed",
            "1",
            "--design",
            "I",
            "--candidates",
            "300",
            "--json",
            str(js),
        ],
        capsys,
    )
    assert code == 0, err
    doc = json.loads(js.read_text())
    d = doc["design"]
    assert d["criterion"] == "I" and d["candidates"] == 300
    assert d["bound"]["rms_mm"] <= d["predicted_rms_mm"] < d["random"]["predicted_rms_mm"]
    assert doc["rank"] == 27 and doc["after"]["mean_mm"] < 0.2
    assert "design I: 30 of 300 candidates" in out
    code, _, _ = run(
        ["experiment", "paper", "--poses", "30", "--validation", "30", "--seed", "1", "--json", str(tmp_path / "r0.json")], capsys
    )
    r0 = json.loads((tmp_path / "r0.json").read_text())
    assert r0["design"] == {"criterion": "random"}
    # same validation configurations, different calibration configurations
    assert r0["before"]["mean_mm"] == pytest.approx(doc["before"]["mean_mm"], rel=1e-12)
    assert r0["after"]["mean_mm"] != doc["after"]["mean_mm"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--design", "F"], "--design: unknown design 'F' (expected one of random, D, A, E, O1, I)"),
        (["--design", "D", "--candidates", "10"], "--candidates: must be >= --poses (30), got 10"),
    ],
)
def test_experiment_paper_design_errors(tmp_path, capsys, args, message):
    code, _, err = run(["experiment", "paper", "--poses", "30", "--validation", "10", *args], capsys)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


def test_design_on_a_calibrated_ur_and_a_controller_calibration(tmp_path, capsys):
    """The tilted axes 2-4 of a calibrated UR (synthetic calibration.conf): design runs, its file loads back."""
    from tests.cli.test_export_cli import CONF

    from aimmcal.io.robot_file import load_robot

    conf, m = tmp_path / "calibration.conf", tmp_path / "m.csv"
    conf.write_text(CONF)
    code, _, err = run(
        [
            "simulate",
            "--robot",
            "ur10e",
            "--truth",
            "ur10e",
            "--truth-controller-calibration",
            str(conf),
            "--poses",
            "50",
            "--validation",
            "20",
            "--noise-mm",
            "0",
            "--seed",
            "3",
            "--out",
            str(m),
        ],
        capsys,
    )
    assert code == 0, err
    code, _, err = run(["calibrate", "--robot", "ur10e", "--data", str(m), "--out", str(tmp_path / "cal")], capsys)
    assert code == 0, err
    robot = tmp_path / "cal" / "calibrated_robot.yaml"
    cal = load_robot(str(robot))
    assert abs(cal["joint3.alpha"]) > 1e-4  # the calibrated axes are tilted: the case that crashed
    common = ["--poses", "10", "--criterion", "D", "--candidates", "300", "--task-count", "50", "--seed", "1"]
    for i, how in enumerate([["--robot", str(robot)], ["--robot", "ur10e", "--controller-calibration", str(conf)]]):
        out, js = tmp_path / f"d{i}.csv", tmp_path / f"d{i}.json"
        code, text, err = run(["design", *how, *common, "--out", str(out), "--json", str(js)], capsys)
        assert code == 0, err
        assert "Traceback" not in err and "wrote" in text
        q = read_joint_csv(out, cal)
        assert q.shape == (10, 6) and np.isfinite(q).all()
        doc = json.loads(js.read_text())
        assert np.isfinite(doc["criterion_value"]) and "joint2.beta" in doc["free_parameters"]
        assert "joint2.d" not in doc["free_parameters"] and "joint3.d" not in doc["free_parameters"]
        # two-sided: below a random design of the pool, above the certified bound
        assert 0 < doc["bound"]["rms_mm"] <= doc["predicted_rms_mm"] < doc["random"]["predicted_rms_mm"]


def test_calibrate_and_uncertainty_map_from_a_calibrated_ur(tmp_path, capsys):
    """A calibrated UR file (noisy fit, 63 mm TCP) as the nominal of a recalibration and an uncertainty map.

    Before the near-parallel rule the greedy choice freed joint2.d and joint3.d (condition ~1e7):
    the recalibration moved joint3.d by metres (8.8 m here) and was refused as implausible.
    """
    from tests.cli.test_export_cli import CONF

    from aimmcal.io.robot_file import load_robot, save_robot

    conf = tmp_path / "calibration.conf"
    conf.write_text(CONF)
    tool = {"tool.x": 60.0, "tool.y": -20.0, "tool.z": 120.0}
    save_robot(load_robot("ur10e", conf).with_parameters(tool), tmp_path / "truth.yaml")
    save_robot(load_robot("ur10e").with_parameters(tool), tmp_path / "nominal.yaml")
    for s in (1, 2):
        code, _, err = run(
            [
                "simulate",
                "--robot",
                "ur10e",
                "--truth",
                str(tmp_path / "truth.yaml"),
                "--poses",
                "60",
                "--validation",
                "40",
                "--noise-mm",
                "0.02",
                "--seed",
                str(s),
                "--out",
                str(tmp_path / f"m{s}.csv"),
            ],
            capsys,
        )
        assert code == 0, err
    code, _, err = run(
        [
            "calibrate",
            "--robot",
            str(tmp_path / "nominal.yaml"),
            "--data",
            str(tmp_path / "m1.csv"),
            "--out",
            str(tmp_path / "cal"),
        ],
        capsys,
    )
    assert code == 0, err
    robot = str(tmp_path / "cal" / "calibrated_robot.yaml")
    js = tmp_path / "c.json"
    code, _, err = run(["calibrate", "--robot", robot, "--data", str(tmp_path / "m2.csv"), "--json", str(js)], capsys)
    assert code == 0, err
    doc = json.loads(js.read_text())
    assert 1 < doc["condition_number"] < 100 and "joint2.beta takes its place" in doc["fixed_reasons"]["joint2.d"]
    assert 0.01 < doc["sigma_hat_mm"] < 0.03 and doc["after"]["mean_mm"] < 0.05  # noise 0.02 mm per axis
    js = tmp_path / "u.json"
    code, _, err = run(
        ["uncertainty-map", "--robot", robot, "--data", str(tmp_path / "m2.csv"), "--draws", "10", "--json", str(js)], capsys
    )
    assert code == 0, err
    u = json.loads(js.read_text())["uncertainty_map"]
    assert u["failed_draws"] == 0 and 0.5 < u["monte_carlo_over_predicted"] < 2
