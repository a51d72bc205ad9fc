"""The truth boundary, by imports: the procedure, ``process`` and the monitor's estimator load no
``aimmcal.simulation`` module (checked in a fresh interpreter, through ``sys.modules``).

Each command is *run*, not only imported, so every module it imports lazily is counted too.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

SRC = Path(__file__).resolve().parents[1] / "src"

#: Run in a fresh interpreter: the commands and modules named in argv[1] (JSON), then report
#: which ``aimmcal.simulation*`` modules (and which ``aimmcal*`` modules at all) are loaded.
CHILD = r"""
import importlib, json, sys
job = json.loads(sys.argv[1])
for name in job["modules"]:
    importlib.import_module(name)
codes = []
if job["argv"]:
    from aimmcal.cli import main
    for argv in job["argv"]:
        codes.append(main(argv))
loaded = sorted(m for m in sys.modules if m.startswith("aimmcal"))
print(json.dumps({"codes": codes, "loaded": loaded,
                  "simulation": [m for m in loaded if m == "aimmcal.simulation" or m.startswith("aimmcal.simulation.")]}))
"""


def _child(modules: list[str], argv: list[list[str]]) -> dict:
    env = dict(os.environ, PYTHONPATH=str(SRC), OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    out = subprocess.run(
        [sys.executable, "-c", CHILD, json.dumps({"modules": modules, "argv": argv})],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
        check=False,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


#: Everything the on-line procedure and ``process`` use, named explicitly (the runs below add what
#: they import lazily).
PROCEDURE_MODULES = [
    "aimmcal.workflow.online",
    "aimmcal.workflow.devices",
    "aimmcal.workflow.workshop",
    "aimmcal.workflow.recorded",
    "aimmcal.report.outputs",
    "aimmcal.workflow.task",
    "aimmcal.workflow.variance",
    "aimmcal.workflow.monitor",
    "aimmcal.metrology",
    "aimmcal.metrology.network",
    "aimmcal.vision.exterior",
    "aimmcal.vision.ir_array",
    "aimmcal.vision.guidance",
    "aimmcal.vision.marker",
    "aimmcal.identification.parameter_table",
    "aimmcal.cli.cmd_run",
    "aimmcal.cli.cmd_monitor",
    "aimmcal.io.checks",
]


def test_the_procedure_and_process_load_no_simulation(recorded_devices, tmp_path):
    doc = _child(
        PROCEDURE_MODULES, [["process", str(recorded_devices), "--out", str(tmp_path / "p"), "--json", str(tmp_path / "p.json")]]
    )
    assert doc["codes"] == [0]
    assert json.loads((tmp_path / "p.json").read_text())["validation_after"]  # process did its work ...
    assert "aimmcal.workflow.online" in doc["loaded"] and "aimmcal.workflow.recorded" in doc["loaded"]
    assert doc["simulation"] == []  # ... and loaded no simulation module


def test_the_monitor_estimator_loads_no_simulation(recorded_run, tmp_path):
    from aimmcal.io.checks import write_checks
    from aimmcal.io.robot_file import load_robot
    from aimmcal.kinematics.fk import tcp_position

    robot = next((recorded_run / "out").glob("calibrated_robot*.yaml"))
    model = load_robot(str(robot))
    rng = np.random.default_rng(5)
    lo, hi = model.joint_limits[:, 0], model.joint_limits[:, 1]
    checks = []
    for t in (0.25, 0.5, 0.75):
        q = lo + (hi - lo) * rng.uniform(0.3, 0.7, (5, model.n_joints))
        p = tcp_position(model, q) + rng.normal(0.0, 0.01, (5, 3))
        checks.append((t, [f"S{i}" for i in range(5)], q, p, np.broadcast_to(np.eye(3) * 1e-4, (5, 3, 3))))
    write_checks(tmp_path / "checks.csv", checks, model)
    doc = _child(
        ["aimmcal.workflow.monitor", "aimmcal.cli.cmd_monitor"],
        [["monitor", "--checks", str(tmp_path / "checks.csv"), "--robot", str(robot), "--out", str(tmp_path / "m"), "--no-db"]],
    )
    assert doc["codes"] == [0]
    assert "aimmcal.workflow.monitor" in doc["loaded"]
    assert doc["simulation"] == []


def test_the_check_would_see_a_simulation_module():
    """The same child, importing the twin, reports it (the check can fail)."""
    doc = _child(["aimmcal.workflow.online", "aimmcal.simulation.twin"], [])
    assert "aimmcal.simulation.twin" in doc["simulation"] and "aimmcal.simulation.arm" in doc["simulation"]
