"""End to end: ``aimmcal run`` on the built-in workshop, outputs, store, and failures."""

import json
import sqlite3

import numpy as np
import pytest

from aimmcal.cli import main
from aimmcal.errors import AimmcalError
from aimmcal.io.robot_file import load_robot
from aimmcal.io.urdf import urdf_chain_pose
from aimmcal.kinematics import forward_kinematics
from aimmcal.workflow.workshop import default_workshop_dict, workshop_yaml


@pytest.fixture(scope="module")
def run_dir(recorded_run):
    return recorded_run  # one run per session (tests/conftest.py), shared with tests/test_plausibility_cli.py


def test_run_meets_the_accuracy_targets(run_dir):
    """The ideal world (rigid, perfectly repeatable arm; sensor noise only) keeps its old figures."""
    doc = json.loads((run_dir / "r.json").read_text())
    assert doc["errors"]["profile"] == "ideal"
    assert doc["errors"]["robot_repeatability_mm"] == 0.0 and doc["errors"]["compliance_max_mm"] == 0.0
    for key in ("before", "after", "compensated"):
        assert {"mean_mm", "max_mm", "std_mm"} <= set(doc[key])
    assert doc["before"]["mean_mm"] > 2.0
    assert doc["after"]["mean_mm"] <= 0.03
    assert doc["compensated"]["mean_mm"] <= 0.03
    s = doc["second_station"]
    assert s["measurements"] <= 10 and s["mean_mm"] <= 0.15
    assert {"mean_mm", "max_mm", "measurements"} <= set(s)
    idf = doc["identifiability"]
    assert idf["rank"] == idf["structural_rank"] == 27
    assert doc["guidance"]["platform_error_mm"]["WS1"] <= 10.0
    assert "never read" in doc["scoring_note"]


def test_run_outputs_load_back(run_dir):
    out = run_dir / "out"
    for name in (
        "report.html",
        "results.json",
        "calibrated_robot.yaml",
        "calibrated_robot.urdf",
        "measurements.csv",
        "station_measurements.csv",
        "task_poses.csv",
        "errors_per_pose.png",
        "error_histogram.png",
        "workshop_layout.png",
        "uncertainty_map.png",
    ):
        assert (out / name).stat().st_size > 0, name
    import csv

    rows = list(csv.DictReader((out / "task_poses.csv").read_text().splitlines()))
    r = next(r for r in rows if r["compensated_q2_deg"])
    # the KR500 controller's A2 = q2 - 90°, A3 = q3 + 90° (docs/robots.md)
    assert float(r["compensated_A2_deg"]) == pytest.approx(float(r["compensated_q2_deg"]) - 90.0, abs=1e-6)
    assert float(r["compensated_A3_deg"]) == pytest.approx(float(r["compensated_q3_deg"]) + 90.0, abs=1e-6)
    umap = json.loads((out / "results.json").read_text())["uncertainty_map"]
    assert umap["points"] > 0 and umap["predicted_mean_mm"] > 0 and np.isfinite(umap["monte_carlo_mean_mm"])
    model = load_robot(out / "calibrated_robot.yaml")
    q = np.deg2rad([[10, 20, -30, 40, 50, 60], [-50, 60, 10, -90, 30, 0]])
    np.testing.assert_allclose(
        model.T_world_base @ urdf_chain_pose((out / "calibrated_robot.urdf").read_text(), q),
        forward_kinematics(model, q),
        atol=1e-6,
    )
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "http://" not in html and "https://" not in html
    assert not [p for p in run_dir.iterdir() if ".partial-" in p.name]
    # the measurements file is the calibrate format: the same data calibrate on their own
    assert (
        main(["calibrate", "--robot", "kuka-kr500", "--data", str(out / "measurements.csv"), "--json", str(run_dir / "c.json")])
        == 0
    )


def test_report_and_results_name_the_recorded_run(run_dir):
    out = run_dir / "out"
    (rid,) = [r[0] for r in sqlite3.connect(run_dir / "runs.sqlite").execute("SELECT id FROM runs WHERE status = 'ok'")]
    assert json.loads((out / "results.json").read_text())["run_id"] == rid
    assert json.loads((run_dir / "r.json").read_text())["run_id"] == rid
    assert f"<span><b>run</b>: {rid}</span>" in (out / "report.html").read_text()  # the report's header


def test_a_folder_that_cannot_be_published_leaves_no_ok_record(tmp_path, monkeypatch, capsys):
    import aimmcal.io.outdir as outdir

    def refuse(staging, out, *, force=False):
        raise AimmcalError(f"{out}: cannot publish (test)")

    monkeypatch.setattr(outdir, "publish", refuse)
    db = tmp_path / "runs.sqlite"
    assert main(["run", "--out", str(tmp_path / "out"), "--db", str(db), "--errors", "ideal", "--visits", "1"]) == 2
    assert "cannot publish (test)" in capsys.readouterr().err
    ((status, message),) = _runs(db)
    assert status == "failed" and "cannot publish (test)" in message
    assert not (tmp_path / "out").exists() and not [p for p in tmp_path.iterdir() if ".partial-" in p.name]


def test_history_and_show(run_dir, capsys):
    capsys.readouterr()
    assert main(["history", "--db", str(run_dir / "runs.sqlite")]) == 0
    assert "ok" in capsys.readouterr().out
    assert main(["show", "1", "--db", str(run_dir / "runs.sqlite"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["results"]["after"]["mean_mm"] <= 0.1


def _runs(db):
    with sqlite3.connect(db) as con:
        return con.execute("SELECT status, message FROM runs ORDER BY id").fetchall()


def test_corrupt_workshop_recorded_as_failure(tmp_path, capsys):
    bad = tmp_path / "ws.yaml"
    bad.write_text("name: broken\nstations: [\n")
    db = tmp_path / "runs.sqlite"
    code = main(["run", str(bad), "--out", str(tmp_path / "out"), "--db", str(db)])
    err = capsys.readouterr().err
    assert code == 2 and "malformed YAML" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()
    ((status, message),) = _runs(db)
    assert status == "failed" and "malformed YAML" in message


def test_unmeasurable_stations_recorded_as_failure(tmp_path, capsys):
    d = default_workshop_dict()
    for s in d["stations"]:
        if s["workstation"] == "WS1":
            s["xyz"] = [9000.0, 9000.0, 6000.0]  # out of the arm's reach
    p = tmp_path / "far.yaml"
    p.write_text(workshop_yaml(d))
    db = tmp_path / "runs.sqlite"
    code = main(["run", str(p), "--out", str(tmp_path / "out"), "--db", str(db)])
    err = capsys.readouterr().err
    assert code == 2 and "no station became measurable" in err
    assert not (tmp_path / "out").exists()
    ((status, message),) = _runs(db)
    assert status == "failed" and "no station became measurable" in message


def test_killed_run_recorded(tmp_path, monkeypatch, capsys):
    import aimmcal.workflow.online as online

    def killed(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(online, "run_procedure", killed)
    db = tmp_path / "runs.sqlite"
    assert main(["run", "--out", str(tmp_path / "out"), "--db", str(db)]) == 1
    ((status, message),) = _runs(db)
    assert status == "failed" and "interrupted" in message
    assert not (tmp_path / "out").exists()


def test_recorded_device_files_give_the_same_calibration(run_dir, tmp_path):
    devices = run_dir / "out" / "devices"
    assert {p.name for p in devices.iterdir()} >= {
        "tracker_distances.csv",
        "ir_cameras.yaml",
        "ir_detections_WS1.csv",
        "station_readings.csv",
        "station_poses.csv",
    }
    assert (
        main(
            [
                "process",
                str(devices),
                "--validation-fraction",
                "0",
                "--json",
                str(tmp_path / "p.json"),
                "--out",
                str(tmp_path / "o"),
            ]
        )
        == 0
    )
    live = {r["name"]: r["estimate"] for r in json.loads((run_dir / "r.json").read_text())["parameters"]}
    files = {r["name"]: r["estimate"] for r in json.loads((tmp_path / "p.json").read_text())["parameters"]}
    # the files round readings to 1 nm and pixels to 1e-4 px: the same calibration to ~1e-4
    assert max(abs(live[k] - files[k]) for k in live) < 1e-3
    # the geometry (base, 6 Hayati joints, tool point) and the procedure's six joint compliances (load: in the workshop)
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == [
        "calibrated_base.yaml",
        "calibrated_robot.urdf",
        "calibrated_robot.yaml",
    ]  # no staging left
    calibrated = load_robot(tmp_path / "o" / "calibrated_robot.yaml")
    assert len(calibrated.geometric_parameter_names) == 39 and len(calibrated.compliance_parameter_names) == 6
    assert main(["process", str(devices), "--json", str(tmp_path / "h.json")]) == 0
    held = json.loads((tmp_path / "h.json").read_text())
    assert held["validation_after"]["mean_mm"] < 0.1 < 1.0 < held["validation_before"]["mean_mm"]


def test_process_bad_device_file(run_dir, tmp_path, capsys):
    import shutil

    devices = tmp_path / "devices"
    shutil.copytree(run_dir / "out" / "devices", devices)
    lines = (devices / "station_poses.csv").read_text().splitlines()
    lines[3] = lines[3].replace(",", ",x", 1)
    (devices / "station_poses.csv").write_text("\n".join(lines) + "\n")
    capsys.readouterr()
    assert main(["process", str(devices)]) == 2
    err = capsys.readouterr().err
    assert "station_poses.csv:4" in err and len(err.strip().splitlines()) == 1


def test_unexpected_crash_recorded(tmp_path, monkeypatch):
    import aimmcal.workflow.online as online

    def crash(*args, **kwargs):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(online, "run_procedure", crash)
    db = tmp_path / "runs.sqlite"
    with pytest.raises(RuntimeError, match="solver exploded"):
        main(["run", "--out", str(tmp_path / "out"), "--db", str(db)])
    ((status, message),) = _runs(db)
    assert status == "failed" and message == "RuntimeError: solver exploded"
    assert not (tmp_path / "out").exists()


def test_a_failure_while_the_figures_are_drawn_leaves_no_folder(tmp_path, monkeypatch, capsys):
    """The figure workers are stopped before the staging folder goes: nothing of the run is left behind."""
    import aimmcal.report.outputs as outputs

    def broken(*args, **kwargs):
        raise AimmcalError("task_poses.csv: cannot write (test)")

    import shutil
    import time

    real_rmtree = shutil.rmtree

    def slow_rmtree(path, *args, **kwargs):  # the removal, then time for a live worker to write a figure
        real_rmtree(path, *args, **kwargs)
        time.sleep(1.5)

    monkeypatch.setattr(outputs, "_csv_text", broken)  # after the figures were sent to the workers
    monkeypatch.setattr(shutil, "rmtree", slow_rmtree)
    assert main(["run", "--out", str(tmp_path / "out"), "--no-db", "--errors", "ideal", "--visits", "1"]) == 2
    assert "cannot write (test)" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # no staging folder brought back by a figure
