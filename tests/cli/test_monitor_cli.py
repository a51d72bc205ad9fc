"""``aimmcal monitor``: a short simulated shift, its outputs, the recorded-file path and its errors."""

import copy
import json

import pytest

from aimmcal.cli import main
from aimmcal.workflow.monitor import MonitorOptions
from aimmcal.workflow.workshop import default_workshop_dict, workshop_yaml


def _small_workshop(tmp_path):
    """WS1 only, its stations, two turns and one branch: a quick calibration (~10 s on an idle machine)."""
    d = copy.deepcopy(default_workshop_dict())
    d["workstations"] = d["workstations"][:1]
    d["stations"] = [s for s in d["stations"] if s["workstation"] == "WS1"]
    d["network"]["sees"]["B"] = []
    d["workstations"][0]["task_poses"] = 30
    d["procedure"].update(rotations=2, branches=1)
    p = tmp_path / "ws.yaml"
    p.write_text(workshop_yaml(d))
    return p


def _run(args, capsys):
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def shift(tmp_path_factory):
    d = tmp_path_factory.mktemp("monitor")
    code = main(
        [
            "monitor",
            str(_small_workshop(d)),
            "--hours",
            "1",
            "--checks-per-hour",
            "4",
            "--drift",
            "thermal",
            "--onset-h",
            "0.3",
            "--seed",
            "1",
            "--json",
            str(d / "m.json"),
            "--out",
            str(d / "out"),
            "--db",
            str(d / "runs.sqlite"),
            "--record-checks",
            str(d / "checks.csv"),
        ]
    )
    assert code == 0
    return d


def test_monitor_json_has_the_documented_keys(shift):
    doc = json.loads((shift / "m.json").read_text())
    assert {"checks", "alarms_h", "first_alarm_h", "drift", "tracking", "recursive_vs_batch_max_mm"} <= set(doc)
    assert doc["checks"] == 4 and isinstance(doc["alarms_h"], list)
    assert doc["first_alarm_h"] == (doc["alarms_h"][0] if doc["alarms_h"] else None)
    assert set(doc["drift"]) >= {"kind", "onset_h", "magnitude_mm", "effect_2x_h"} and doc["drift"]["kind"] == "thermal"
    e2x = doc["drift"]["effect_2x_h"]
    assert e2x is None or 0.3 <= e2x <= 1.0
    assert doc["drift"]["onset_h"] == 0.3 and 0.01 < doc["drift"]["magnitude_mm"] < 1.0
    t = doc["tracking"]
    assert 0 < t["with_update_mean_mm"] < 1 and 0 < t["without_update_mean_mm"] < 1
    assert 0 <= doc["recursive_vs_batch_max_mm"] < 1e-3
    assert 0 < doc["drift_test"]["false_alarm_rate"] < 0.02
    for name in ("monitor_checks.png", "monitor_tracking.png", "results.json", "monitored_robot.yaml"):
        assert (shift / "out" / name).stat().st_size > 0


def test_recorded_checks_of_the_shift_are_monitored(shift, capsys, tmp_path):
    rows = [r for r in (shift / "checks.csv").read_text().splitlines() if not r.startswith("#")]
    assert rows[0].startswith("time_h,station,q1") and len(rows) == 1 + 4 * MonitorOptions().per_check
    code, out, err = _run(
        [
            "monitor",
            "--checks",
            str(shift / "checks.csv"),
            "--robot",
            str(shift / "out" / "monitored_robot.yaml"),
            "--json",
            str(tmp_path / "r.json"),
            "--no-db",
        ],
        capsys,
    )
    assert code == 0, err
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["checks"] == 4 and doc["tracking"] is None and doc["drift"] is None
    assert "4 checks" in out


def test_monitor_json_says_how_often_the_reference_was_remeasured(shift):
    ref = json.loads((shift / "m.json").read_text())["reference"]
    # the default --remeasure-every 1: the network is re-measured before each of the 4 checks
    assert ref["remeasure_every_checks"] == 1 and ref["remeasured"] == 4 and len(ref["scale_removed_ppm"]) == 4


def test_monitor_remeasure_every_is_bounded_and_only_for_a_simulated_shift(shift, capsys):
    code, _, err = _run(["monitor", "--remeasure-every", "-1", "--no-db"], capsys)
    assert code == 2 and "--remeasure-every" in err and len(err.strip().splitlines()) == 1
    code, _, err = _run(
        ["monitor", "--checks", str(shift / "checks.csv"), "--robot", "kuka-kr500", "--remeasure-every", "0", "--no-db"], capsys
    )
    assert code == 2 and "--remeasure-every and --record-checks are for a simulated shift" in err


def test_monitor_errors_are_one_line(shift, capsys, tmp_path):
    code, _, err = _run(["monitor", "--checks", str(shift / "checks.csv"), "--no-db"], capsys)
    assert code == 2 and "--checks needs --robot" in err and len(err.strip().splitlines()) == 1
    bad = tmp_path / "bad.csv"
    lines = (shift / "checks.csv").read_text().splitlines()
    cells = lines[3].split(",")
    cells[2] = "abc"
    lines[3] = ",".join(cells)
    bad.write_text("\n".join(lines) + "\n")
    code, _, err = _run(["monitor", "--checks", str(bad), "--robot", "kuka-kr500", "--no-db"], capsys)
    assert code == 2 and "bad.csv:4" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    code, _, err = _run(
        ["monitor", "--checks", str(shift / "checks.csv"), "--robot", "kuka-kr500", "--drift", "thermal", "--no-db"], capsys
    )
    assert code == 2 and "are for a simulated shift" in err
    code, _, err = _run(["monitor", "--budget", "10", "--no-db"], capsys)
    assert code == 2 and "--budget needs --plan designed" in err
