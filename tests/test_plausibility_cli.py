"""Wrong data must never give a "calibrated" robot: each case of issue 9 at the command line."""

import csv
import json
import re
import shutil

import numpy as np
import pytest
import yaml

from aimmcal.cli import main
from aimmcal.errors import IdentificationError
from aimmcal.io.robot_file import robot_to_dict
from aimmcal.kinematics import kuka_kr500


@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    d = tmp_path_factory.mktemp("m")
    assert (
        main(
            [
                "simulate",
                "--robot",
                "kuka-kr500",
                "--truth",
                "paper",
                "--poses",
                "60",
                "--validation",
                "20",
                "--noise-mm",
                "0.02",
                "--seed",
                "1",
                "--out",
                str(d / "m.csv"),
            ]
        )
        == 0
    )
    lines = [ln for ln in (d / "m.csv").read_text().splitlines() if not ln.startswith("#")]
    rows = list(csv.reader(lines))
    return d, rows[0], rows[1:]


def write(path, header, rows):
    path.write_text("\n".join(",".join(r) for r in [header, *rows]) + "\n")
    return path


def variant(measured, tmp_path, kind):
    _, header, rows = measured
    h, rows = list(header), [list(r) for r in rows]
    ix = {c: i for i, c in enumerate(header)}
    if kind == "metres":
        for r in rows:
            for c in "xyz":
                r[ix[c]] = repr(float(r[ix[c]]) / 1000)
    elif kind == "swap_xy":
        h[ix["x"]], h[ix["y"]] = "y", "x"
    elif kind == "swap_q1_x":
        h[ix["q1"]], h[ix["x"]] = "x", "q1"
    elif kind == "radians":
        for r in rows:
            for j in range(6):
                r[j] = repr(float(np.deg2rad(float(r[j]))))
    return write(tmp_path / f"{kind}.csv", h, rows)


def calibrate(capsys, *args):
    code = main(["calibrate", *args])
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(code, err):
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    return err


@pytest.mark.parametrize(
    ("kind", "match"),
    [
        ("metres", r"implausible calibration: joint\d\.[ad] changed by .*positions in metres instead of mm"),
        ("swap_xy", r"(did not converge|implausible calibration).*two of the x, y, z columns are swapped"),
        # x in the q1 column (thousands of "degrees") is refused by the reader's value bound before any fit
        (
            "swap_q1_x",
            r"(implausible calibration: the residual RMS .* q1 is outside its limits .*a swapped column"
            r"|:2: column 'q1': .* is beyond the limit of 3600)",
        ),
        ("radians", r"(did not converge|implausible calibration).*the joint columns look like radians"),
    ],
)
def test_wrong_data_is_refused(measured, tmp_path, capsys, kind, match):
    csv_path = variant(measured, tmp_path, kind)
    out = tmp_path / "out"
    code, _, err = calibrate(capsys, "--robot", "kuka-kr500", "--data", str(csv_path), "--out", str(out))
    assert re.search(match, one_line_error(code, err)), err
    assert str(csv_path) in err and not out.exists()


def test_robot_file_declaring_metres_but_holding_mm(measured, tmp_path, capsys):
    d, _, _ = measured
    doc = robot_to_dict(kuka_kr500())
    doc["units"]["length"] = "m"
    robot = tmp_path / "robot.yaml"
    robot.write_text(yaml.safe_dump(doc))
    code, _, err = calibrate(capsys, "--robot", str(robot), "--data", str(d / "m.csv"), "--out", str(tmp_path / "o"))
    assert "declares units: {length: m}" in one_line_error(code, err)
    assert not (tmp_path / "o").exists()


def test_allow_large_changes_accepts_and_warns_but_not_a_non_converged_fit(measured, tmp_path, capsys):
    j = tmp_path / "r.json"
    code, _, err = calibrate(
        capsys,
        "--robot",
        "kuka-kr500",
        "--data",
        str(variant(measured, tmp_path, "metres")),
        "--allow-large-changes",
        "--json",
        str(j),
    )
    assert code == 0 and "warning: accepted (--allow-large-changes): joint" in err
    doc = json.loads(j.read_text())
    assert doc["plausibility"]["status"] == "implausible" and doc["plausibility"]["problems"]
    code, _, err = calibrate(
        capsys, "--robot", "kuka-kr500", "--data", str(variant(measured, tmp_path, "radians")), "--allow-large-changes"
    )
    assert "did not converge" in one_line_error(code, err)


def test_good_data_pass_and_say_so(measured, tmp_path, capsys):
    d, _, _ = measured
    j = tmp_path / "r.json"
    code, out, err = calibrate(capsys, "--robot", "kuka-kr500", "--data", str(d / "m.csv"), "--json", str(j))
    assert code == 0 and "warning" not in err
    doc = json.loads(j.read_text())
    assert doc["plausibility"]["success"] and doc["warnings"] == [] and doc["before_aligned"] is not None
    assert "before (nominal, base/tool fitted)" in out


def test_few_poses_say_the_base_tool_fit_was_skipped_and_warn(measured, tmp_path, capsys):
    _, header, rows = measured
    # 10 calibration + 3 validation rows: below the 13 of the base/tool initialiser, 30 equations for 27 parameters
    small = write(
        tmp_path / "small.csv", header, [r[:-1] + ["calibration" if i < 10 else "validation"] for i, r in enumerate(rows[:13])]
    )
    j = tmp_path / "r.json"
    code, out, err = calibrate(capsys, "--robot", "kuka-kr500", "--data", str(small), "--json", str(j))
    assert code == 0, err
    assert "warning: base/tool not initialised from the data (the linear base/tool initialiser needs >= 13 poses, got 10)" in err
    assert "warning: 27 parameters from 10 poses (30 equations)" in err
    assert "base/tool fitted" not in out
    doc = json.loads(j.read_text())
    assert doc["before_aligned"] is None and len(doc["warnings"]) == 2


def process(capsys, *args):
    code = main(["process", *args])
    out, err = capsys.readouterr()
    return code, out, err


def corrupted_devices(recorded_devices, tmp_path, q1):
    dev = tmp_path / "devices"
    shutil.copytree(recorded_devices, dev)
    path = dev / "station_poses.csv"
    lines = path.read_text().splitlines()
    cells = lines[5].split(",")
    cells[4] = q1(float(cells[4]))
    lines[5] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    return dev


def test_process_refuses_a_joint_angle_of_1e308(recorded_devices, tmp_path, capsys):
    # the recorded-device reader bounds the value itself (±3600°), before any fit; a value within that
    # bound but outside the joint limits is refused by aimmcal.workflow.recorded (next test's neighbour)
    dev = corrupted_devices(recorded_devices, tmp_path, lambda q: "1e308")
    code, _, err = process(capsys, str(dev), "--out", str(tmp_path / "o"))
    assert "station_poses.csv:6: joint angle beyond the limit of ±3600°" in one_line_error(code, err)
    assert not (tmp_path / "o").exists()
    dev = corrupted_devices(recorded_devices, tmp_path / "b", lambda q: "1000.0")
    code, _, err = process(capsys, str(dev), "--out", str(tmp_path / "o"))
    assert "station_poses.csv:6: set 5: joint angles outside the robot's joint limits" in one_line_error(code, err)
    assert not (tmp_path / "o").exists()


def test_process_refuses_a_wrong_joint_angle_within_the_limits(recorded_devices, tmp_path, capsys):
    """2° off on one set passes the reader; the gate refuses the fit, wherever the row falls."""
    dev = corrupted_devices(recorded_devices, tmp_path, lambda q: repr(q + 2.0))
    for seed in ("0", "1"):
        code, _, err = process(capsys, str(dev), "--seed", seed, "--out", str(tmp_path / "o"))
        assert re.search(
            r"implausible calibration: the (held-out )?residual RMS [0-9.e+]+ mm per axis is", one_line_error(code, err)
        ), err
        assert "--allow-large-changes accepts it" in err and not (tmp_path / "o").exists()


def test_process_good_files_pass(recorded_devices, tmp_path, capsys):
    j = tmp_path / "p.json"
    code, _, err = process(capsys, str(recorded_devices), "--json", str(j))
    assert code == 0, err
    v = json.loads(j.read_text())["plausibility"]
    # the recorded world is --errors ideal: the stated covariance (with the arm's repeatability) overstates the
    # actual errors, s² is the initial variance factor of the run's own χ² test (an independent computation)
    live = json.loads((recorded_devices.parent / "results.json").read_text())
    initial = live["variance_test"]["initial_variance_factor"]
    assert live["plausibility"]["success"] and 0.9 < live["plausibility"]["residual_ratio"] ** 2 / initial < 1.1
    assert v["success"] and 0.7 < v["residual_ratio"] ** 2 / initial < 1.4  # 80 % of the rows


def test_recorded_run_report_items(recorded_devices):
    """The run behind the fixture: camera stage timed, base pose file beside the URDF, report header."""
    from aimmcal.io.robot_file import load_robot
    from aimmcal.io.urdf import load_base_pose, urdf_chain_pose
    from aimmcal.kinematics import forward_kinematics

    out = recorded_devices.parent
    doc = json.loads((out / "results.json").read_text())
    # the procedure's own stage, right after the network (run_procedure times it)
    names = [s["name"] for s in doc["stages"]]
    assert names[:2] == ["network", "camera exterior calibration"]
    cams = doc["stages"][1]
    assert cams["seconds"] > 0 and cams["summary"].startswith("8 IR cameras")
    html = (out / "report.html").read_text()
    assert "camera exterior calibration" in html and "kuka-kr500" in html and "date (UTC)" in html
    assert "Mean error reduced by <b>" in html and doc["robot"] == "kuka-kr500"
    model = load_robot(out / "calibrated_robot.yaml")
    q = np.deg2rad([[10, 20, -30, 40, 50, 60]])
    np.testing.assert_allclose(
        load_base_pose(out / "calibrated_base.yaml") @ urdf_chain_pose((out / "calibrated_robot.urdf").read_text(), q),
        forward_kinematics(model, q),
        atol=1e-6,
    )


def test_show_html_has_run_id_robot_date_and_reduction(recorded_run, tmp_path, capsys):
    page = tmp_path / "r.html"
    assert main(["show", "1", "--db", str(recorded_run / "runs.sqlite"), "--html", str(page)]) == 0
    html = page.read_text()
    for text in (
        "<b>run</b>: 1",
        "<b>robot</b>: kuka-kr500",
        "<b>time (UTC)</b>: 20",
        "Mean error reduced by <b>9",
        "camera exterior calibration",
    ):
        assert text in html, text


def implausible_fit():
    """A good fit of simulated data whose joint2.a was then moved 100 mm (bound: 5 % of 1300 mm = 65 mm)."""
    import dataclasses

    from aimmcal.identification.data import Measurements
    from aimmcal.identification.fit import identify_joint
    from aimmcal.kinematics import kuka_kr500_paper_truth, sample_configurations, tcp_position

    rng = np.random.default_rng(5)
    nominal = kuka_kr500()
    q = sample_configurations(nominal, 40, rng)
    data = Measurements(
        q, tcp_position(kuka_kr500_paper_truth(), q) + rng.normal(0, 0.02, (40, 3)), sigma_mm=np.full(40, 0.02), source="run"
    )
    good = identify_joint(nominal, data)
    model = good.model.with_parameters({"joint2.a": good.model["joint2.a"] + 100.0})
    moved = dataclasses.replace(data, p_world=tcp_position(model, q) + good.residuals)
    return dataclasses.replace(good, model=model), moved


def test_run_refuses_an_implausible_procedure_fit(tmp_path, monkeypatch, capsys):
    """aimmcal run judges run.result after the procedure: exit 2, one line, nothing written, failure recorded."""
    import sqlite3
    from types import SimpleNamespace

    import aimmcal.workflow.online as online

    result, data = implausible_fit()
    monkeypatch.setattr(online, "run_procedure", lambda *a, **k: SimpleNamespace(result=result, data=data, validation=None))
    db = tmp_path / "runs.sqlite"
    code = main(["run", "--out", str(tmp_path / "out"), "--db", str(db)])
    err = one_line_error(code, capsys.readouterr().err)
    assert re.search(r"implausible calibration: joint2\.a changed by \+100\.\d+ mm .*--allow-large-changes accepts it", err)
    assert not (tmp_path / "out").exists()
    with sqlite3.connect(db) as con:
        ((status, message),) = con.execute("SELECT status, message FROM runs").fetchall()
    assert status == "failed" and "joint2.a changed by" in message


def test_run_gate_accepts_with_allow_large_changes_and_warns(capsys):
    from aimmcal.session import plausibility_gate as _plausibility_gate

    result, data = implausible_fit()
    v = _plausibility_gate(result, data, None, allow_large_changes=True, source="ws.yaml")
    assert not v.success and v.problems[0].name == "joint2.a"
    assert re.match(
        r"warning: accepted \(--allow-large-changes\): joint2\.a changed by \+100\.\d+ mm \(nominal 1300 mm, "
        r"bound ±65 mm\)\n$",
        capsys.readouterr().err,
    )
    with pytest.raises(IdentificationError, match=r"^ws.yaml: implausible calibration: joint2\.a changed by \+100\.\d+ mm"):
        _plausibility_gate(result, data, None, allow_large_changes=False, source="ws.yaml")
