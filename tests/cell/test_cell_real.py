"""``aimmcal run --cell`` against a cell without a ``Simulation`` object (as a real cell): the run
reports measured errors on held-out configurations, writes the robot files, the recording, the
figures that need no truth (the uncertainty map among them) and report.html."""

from __future__ import annotations

import json
import sqlite3

from tests.cell._servers import Served

from aimmcal.cli import main
from aimmcal.io.robot_file import load_robot

RUN = ["--plan", "designed", "--budget", "30", "--visits", "1"]


def test_a_real_cell_reports_held_out_measured_errors(tmp_path, capsys):
    srv = Served("--seed", "1", "--no-simulation")
    try:
        srv.ready()
        db, out = tmp_path / "runs.sqlite", tmp_path / "out"
        assert (
            main(
                [
                    "run",
                    *RUN,
                    "--cell",
                    srv.url,
                    "--out",
                    str(out),
                    "--json",
                    str(tmp_path / "r.json"),
                    "--db",
                    str(db),
                    "--uncertainty-map",
                    "3",
                ]
            )
            == 0
        )
        text = capsys.readouterr()
    finally:
        srv.stop()
    doc = json.loads((tmp_path / "r.json").read_text())
    assert "held-out configurations" in doc["scoring_note"] and doc["seed"] == 0  # no Simulation.Seed: the default
    n = doc["measurements"]["held_out"]
    assert n > 0 and doc["before"]["n"] == doc["after"]["n"] == n and doc["measurements"]["calibration"] > n
    # the calibration worked on configurations it did not use (measured errors include the measurement's)
    assert doc["before"]["mean_mm"] > 1.0 > 0.3 > doc["after"]["mean_mm"]
    assert all(r["truth"] is None for r in doc["parameters"])  # nobody knows the truth
    figures = {"errors_per_pose.png", "error_histogram.png", "uncertainty_map.png", "designed_plan.png", "workshop_layout.png"}
    assert {p.name for p in out.iterdir()} >= {
        "calibrated_robot.yaml",
        "calibrated_robot.urdf",
        "calibrated_base.yaml",
        "results.json",
        "devices",
        "report.html",
        *figures,
    }
    for f in figures:
        assert (out / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f
    # the report: the held-out measured errors (not true ones), every figure embedded, the run's id
    html = (out / "report.html").read_text(encoding="utf-8")
    assert "real cell" in html and "held-out configurations" in html and html.count("data:image/png;base64,") == 5
    assert f"{doc['after']['mean_mm']:.4f}" in html and doc["run_id"] == 1
    assert doc["uncertainty_map"]["monte_carlo_draws"] + doc["uncertainty_map"]["failed_draws"] == 3
    assert len(load_robot(out / "calibrated_robot.yaml").parameters) > 0
    assert "Score" not in text.err and "held out, after" in text.out
    with sqlite3.connect(db) as con:
        assert con.execute("SELECT status FROM runs").fetchall() == [("ok",)]
    # the recording of the real cell's run processes like any recording
    assert main(["process", str(out / "devices"), "--json", str(tmp_path / "p.json")]) == 0
