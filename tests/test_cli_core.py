import json

import numpy as np
import pytest

from aimmcal.cli import main
from aimmcal.io.robot_file import load_robot


def run(args, capsys):
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def test_experiment_paper_json_and_outputs(tmp_path, capsys):
    j = tmp_path / "r.json"
    code, out, err = run(
        [
            "experiment",
            "paper",
            "--poses",
            "40",
            "--validation",
            "30",
            "--seed",
            "3",
            "--out",
            str(tmp_path / "o"),
            "--json",
            str(j),
        ],
        capsys,
    )
    assert code == 0, err
    doc = json.loads(j.read_text())
    for key in ("before", "after", "predicted_after_mean_mm", "rank", "n_parameters", "fixed", "method", "parameters"):
        assert key in doc
    for key in ("mean_mm", "max_mm", "std_mm"):
        assert key in doc["before"] and key in doc["after"]
    assert doc["method"] == "joint" and set(doc["methods"]) == {"joint", "paper"}
    assert doc["rank"] == 27 and doc["n_parameters"] == 39
    assert doc["before"]["mean_mm"] > 1.0 > 0.2 > doc["after"]["mean_mm"]
    p = {r["name"]: r for r in doc["parameters"]}
    assert p["joint2.beta"]["truth"] == pytest.approx(-0.294)
    assert p["base.z"]["fixed"].startswith("linearly dependent on joint1.d")
    assert (tmp_path / "o" / "fig15_errors.png").stat().st_size > 10_000
    assert load_robot(tmp_path / "o" / "calibrated_joint.yaml").n_parameters == 39
    assert "RES2 paper" in out


def test_simulate_then_calibrate_round_trip(tmp_path, capsys):
    csv = tmp_path / "m.csv"
    code, out, err = run(
        [
            "simulate",
            "--robot",
            "kuka-kr500",
            "--truth",
            "paper",
            "--poses",
            "60",
            "--validation",
            "40",
            "--noise-mm",
            "0.02",
            "--seed",
            "5",
            "--out",
            str(csv),
        ],
        capsys,
    )
    assert code == 0, err
    assert csv.read_text().splitlines()[2].startswith("q1,q2,q3,q4,q5,q6,x,y,z")
    j = tmp_path / "c.json"
    code, out, err = run(
        ["calibrate", "--robot", "kuka-kr500", "--data", str(csv), "--out", str(tmp_path / "o"), "--json", str(j)], capsys
    )
    assert code == 0, err
    doc = json.loads(j.read_text())
    assert doc["calibration_poses"] == 60 and doc["validation_poses"] == 40
    assert doc["after"]["mean_mm"] < 0.05 < 1.0 < doc["before"]["mean_mm"]
    assert "truth" not in doc or doc["parameters"][0]["truth"] is None
    calibrated = load_robot(tmp_path / "o" / "calibrated_robot.yaml")
    from aimmcal.io.urdf import load_base_pose, urdf_chain_pose
    from aimmcal.kinematics import forward_kinematics

    q = np.zeros((2, 6)) + [[0.1], [0.5]]
    T_world_base = load_base_pose(tmp_path / "o" / "calibrated_base.yaml")
    np.testing.assert_allclose(
        T_world_base @ urdf_chain_pose((tmp_path / "o" / "calibrated_robot.urdf").read_text(), q),
        forward_kinematics(calibrated, q),
        atol=1e-6,
    )
    # the calibrated file reproduces the calibrated model
    assert calibrated["joint2.beta"] == pytest.approx(np.deg2rad(doc["parameters"][15]["estimate"]), abs=1e-12)
    # and calibrating with it as the robot leaves almost nothing to correct
    code, out, err = run(
        [
            "calibrate",
            "--robot",
            str(tmp_path / "o" / "calibrated_robot.yaml"),
            "--data",
            str(csv),
            "--json",
            str(tmp_path / "c2.json"),
        ],
        capsys,
    )
    assert code == 0, err
    assert json.loads((tmp_path / "c2.json").read_text())["before"]["mean_mm"] < 0.05


def _csv(tmp_path, body, name="bad.csv"):
    p = tmp_path / name
    p.write_text(body)
    return p


HEADER = "q1,q2,q3,q4,q5,q6,x,y,z\n"


@pytest.mark.parametrize(
    "body, match",
    [
        (HEADER + "0,0,0,0,0,0,1,2,abc\n", r"bad.csv:2: column 'z': not a number: 'abc'"),
        (HEADER + "0,0,0,0,0,0,1,2,3\n0,0,nan,0,0,0,1,2,3\n", r"bad.csv:3: column 'q3': not finite"),
        (HEADER + "0,0,0,0,0,0,1,inf,3\n", r"bad.csv:2: column 'y': not finite"),
        ("q1,q2,q3,q4,q5,q6,x,y\n0,0,0,0,0,0,1,2\n", r"missing column\(s\) \['z'\]"),
        ("q1,q2,q3,q4,q5,x,y,z\n0,0,0,0,0,1,2,3\n", r"5 joint columns but robot 'kuka-kr500' has 6 joints"),
        (HEADER.strip() + ",colour\n0,0,0,0,0,0,1,2,3,red\n", r"unknown column\(s\) \['colour'\]"),
        (HEADER + "0,0,0,0,0,0,1,2\n", r"bad.csv:2: 8 cells, header has 9"),
        ("# only a comment\n", r"no header line"),
        (HEADER, r"no data rows"),
        (HEADER.strip() + ",split\n0,0,0,0,0,0,1,2,3,train\n", r"split must be one of"),
    ],
)
def test_calibrate_bad_csv(tmp_path, capsys, body, match):
    p = _csv(tmp_path, body)
    out_dir = tmp_path / "out"
    code, out, err = run(
        ["calibrate", "--robot", "kuka-kr500", "--data", str(p), "--out", str(out_dir), "--json", str(tmp_path / "x.json")], capsys
    )
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    import re

    assert re.search(match, lines[0]), lines[0]
    assert not out_dir.exists() and not (tmp_path / "x.json").exists()


def _simulated(tmp_path, capsys, poses, name="s.csv", seed=1):
    p = tmp_path / name
    assert (
        run(
            [
                "simulate",
                "--robot",
                "kuka-kr500",
                "--truth",
                "paper",
                "--poses",
                str(poses),
                "--noise-mm",
                "0.02",
                "--seed",
                str(seed),
                "--out",
                str(p),
            ],
            capsys,
        )[0]
        == 0
    )
    return p


def test_calibrate_too_few_duplicate_outlier(tmp_path, capsys):
    few = _simulated(tmp_path, capsys, 10, "few.csv")
    code, _, err = run(["calibrate", "--robot", "kuka-kr500", "--data", str(few)], capsys)
    assert code == 2 and "equations for 27 identifiable parameters" in err and "few.csv" in err

    p = _simulated(tmp_path, capsys, 60)
    lines = p.read_text().splitlines()
    dup = lines[:] + [lines[5]]
    (tmp_path / "dup.csv").write_text("\n".join(dup) + "\n")
    code, _, err = run(["calibrate", "--robot", "kuka-kr500", "--data", str(tmp_path / "dup.csv")], capsys)
    assert code == 2 and "have the same joint values" in err and "rows 6 and 64" in err

    cells = lines[10].split(",")
    cells[6] = str(float(cells[6]) + 30.0)
    lines[10] = ",".join(cells)
    # a split column puts the outlier row (file line 11) into the calibration rows
    lines[2] += ",split"
    for i in range(3, len(lines)):
        lines[i] += ",calibration" if i < 48 else ",validation"
    (tmp_path / "out.csv").write_text("\n".join(lines) + "\n")
    code, _, err = run(["calibrate", "--robot", "kuka-kr500", "--data", str(tmp_path / "out.csv")], capsys)
    assert code == 2 and "out.csv:11: gross outlier" in err and len(err.strip().splitlines()) == 1
    code, out, err = run(["calibrate", "--robot", "kuka-kr500", "--data", str(tmp_path / "out.csv"), "--robust"], capsys)
    assert code == 0, err
    assert "down-weighted rows (robust loss): 11" in out


def test_bad_robot_files(tmp_path, capsys):
    data = _simulated(tmp_path, capsys, 30)
    bad = tmp_path / "robot.yaml"
    bad.write_text("joints: [\n  {theta: 0\n")
    code, _, err = run(["calibrate", "--robot", str(bad), "--data", str(data)], capsys)
    assert code == 2 and "robot.yaml" in err and "malformed YAML" in err and len(err.strip().splitlines()) == 1
    bad.write_text("joints:\n  - {theta: 0, d: 1, a: 1, alpha: 0, limits: [-1, 1], zeta: 2}\n")
    code, _, err = run(["calibrate", "--robot", str(bad), "--data", str(data)], capsys)
    assert code == 2 and "unknown key(s) ['zeta']" in err
    code, _, err = run(["calibrate", "--robot", "no-such-robot", "--data", str(data)], capsys)
    assert code == 2 and "no such robot file or preset" in err
    code, _, err = run(["calibrate", "--robot", "kuka-kr500", "--data", str(tmp_path / "missing.csv")], capsys)
    assert code == 2 and "missing.csv" in err


def test_simulate_bad_options(tmp_path, capsys):
    code, _, err = run(
        [
            "simulate",
            "--robot",
            "kuka-kr500",
            "--truth",
            "paper",
            "--poses",
            "5",
            "--noise-mm",
            "-1",
            "--seed",
            "0",
            "--out",
            str(tmp_path / "x.csv"),
        ],
        capsys,
    )
    assert code == 2 and "--noise-mm" in err and not (tmp_path / "x.csv").exists()
    code, _, err = run(["experiment", "paper", "--poses", "0"], capsys)
    assert code == 2 and "--poses" in err


def test_robots_and_version(capsys):
    assert run(["robots"], capsys)[1].split() == ["kuka-kr500", "kuka-kr500-paper-truth", "ur10e", "ur16e", "ur3e", "ur5e"]
    assert run(["--version"], capsys)[0] == 0


def test_orientation_columns_and_paper_method(tmp_path, capsys):
    csv = tmp_path / "pose.csv"
    code, _, err = run(
        [
            "simulate",
            "--robot",
            "kuka-kr500",
            "--truth",
            "paper",
            "--poses",
            "50",
            "--validation",
            "30",
            "--noise-mm",
            "0.02",
            "--orientation-noise-deg",
            "0.002",
            "--seed",
            "4",
            "--out",
            str(csv),
        ],
        capsys,
    )
    assert code == 0, err
    header = csv.read_text().splitlines()[2].split(",")
    assert header[9:18] == [f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)]
    j = tmp_path / "p.json"
    code, _, err = run(["calibrate", "--robot", "kuka-kr500", "--data", str(csv), "--method", "paper", "--json", str(j)], capsys)
    assert code == 0, err
    assert json.loads(j.read_text())["after"]["mean_mm"] < 0.05
    code, _, err = run(
        [
            "calibrate",
            "--robot",
            "kuka-kr500",
            "--data",
            str(csv),
            "--method",
            "pose",
            "--orientation-sigma-deg",
            "0.002",
            "--json",
            str(j),
            "--out",
            str(tmp_path / "po"),
        ],
        capsys,
    )
    assert code == 0, err
    doc = json.loads(j.read_text())
    assert doc["after"]["mean_mm"] < 0.05 and doc["rank"] == 30 and doc["n_parameters"] == 42
    assert load_robot(tmp_path / "po" / "calibrated_robot.yaml").n_tool_elements == 6
    lines = csv.read_text().splitlines()
    cells = lines[7].split(",")
    cells[9] = str(float(cells[9]) + 0.01)  # r11 perturbed: no longer a rotation
    lines[7] = ",".join(cells)
    bad = tmp_path / "badrot.csv"
    bad.write_text("\n".join(lines) + "\n")
    code, _, err = run(["calibrate", "--robot", "kuka-kr500", "--data", str(bad)], capsys)
    assert code == 2 and "badrot.csv:8: rotation r11..r33 is not orthonormal" in err
    plain = _simulated(tmp_path, capsys, 30, "plain.csv")
    code, _, err = run(["calibrate", "--robot", "kuka-kr500", "--data", str(plain), "--method", "pose"], capsys)
    assert code == 2 and "--method pose needs measured orientations" in err
    partial = tmp_path / "partial.csv"
    partial.write_text("q1,q2,q3,q4,q5,q6,x,y,z,r11\n0,0,0,0,0,0,1,2,3,1\n")
    code, _, err = run(["calibrate", "--robot", "kuka-kr500", "--data", str(partial)], capsys)
    assert code == 2 and "needs all of r11..r33" in err


def test_out_folder_gets_every_file_or_none(tmp_path, monkeypatch, capsys):
    """A failure after some of calibrate's files are written leaves --out as it was (files_into)."""
    import aimmcal.report.plots as plots
    from aimmcal.errors import DataError

    data = tmp_path / "m.csv"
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
                "0.05",
                "--seed",
                "1",
                "--out",
                str(data),
            ]
        )
        == 0
    )
    out = tmp_path / "out"
    out.mkdir()
    (out / "errors.png").write_bytes(b"the user's own file")
    (out / "notes.txt").write_text("keep me")

    def broken_plot(*args, **kwargs):
        raise DataError("plot failed (test)")

    monkeypatch.setattr(plots, "plot_errors_per_pose", broken_plot)
    assert main(["calibrate", "--robot", "kuka-kr500", "--data", str(data), "--out", str(out)]) == 2
    assert "plot failed (test)" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["errors.png", "notes.txt"]  # no half of the outputs
    assert (out / "errors.png").read_bytes() == b"the user's own file"
    monkeypatch.undo()
    assert main(["calibrate", "--robot", "kuka-kr500", "--data", str(data), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "calibrated_base.yaml",
        "calibrated_robot.urdf",
        "calibrated_robot.yaml",
        "errors.png",
        "notes.txt",
    ]
    assert (out / "errors.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and (out / "notes.txt").read_text() == "keep me"


def test_files_into_moves_files_only_when_the_block_succeeds(tmp_path):
    from aimmcal.errors import DataError
    from aimmcal.io.outdir import MARKER, files_into

    new = tmp_path / "new"
    with pytest.raises(RuntimeError, match="half-way"), files_into(new) as stage:
        (stage / "a.txt").write_text("a")
        raise RuntimeError("half-way")
    assert not new.exists()  # created by the call, removed with the failure
    with files_into(new) as stage:
        (stage / "a.txt").write_text("a")
        (stage / "sub").mkdir()
    assert sorted(p.name for p in new.iterdir()) == ["a.txt", "sub"] and not (new / MARKER).exists()
    with pytest.raises(DataError, match=r"new: 'sub' exists already; refusing to merge a folder into it"), files_into(new) as stage:
        (stage / "sub").mkdir()
    # a killed command's staging folder (its process gone) is removed by the next call
    stale = new / ".aimmcal-partial-999999999-x"
    stale.mkdir()
    (stale / MARKER).write_text("x")
    with files_into(new):
        pass
    assert not stale.exists() and sorted(p.name for p in new.iterdir()) == ["a.txt", "sub"]
