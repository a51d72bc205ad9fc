"""``aimmcal cell serve`` + ``aimmcal run --cell``: the same numbers as in process, and a link that drops.

Real servers on 127.0.0.1 (subprocesses, free ports), a short designed plan so that the module stays
fast. The servers are started together at the top so their start-up overlaps the in-process run.
"""

from __future__ import annotations

import json
import sqlite3

import pytest
from tests.cell._servers import Link, Served
from tests.test_truth_boundary import _child

from aimmcal.cli import main
from aimmcal.io.robot_file import load_robot

SEED = 1
RUN = ["--plan", "designed", "--budget", "30", "--visits", "1"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("cellrun")
    plain, dropped = Served("--seed", str(SEED)), Served("--seed", str(SEED))
    try:
        assert (
            main(["run", *RUN, "--seed", str(SEED), "--out", str(d / "ip"), "--json", str(d / "ip.json"), "--no-db", "--record"])
            == 0
        )
        plain.ready()
        # no --seed: the planning seed is the simulated cell's (Simulation.Seed). In a fresh interpreter
        # that reports the modules the client loaded
        client = _child(
            ["aimmcal.cell.client"],
            [
                [
                    "run",
                    *RUN,
                    "--cell",
                    plain.url,
                    "--out",
                    str(d / "cell"),
                    "--json",
                    str(d / "cell.json"),
                    "--db",
                    str(d / "runs.sqlite"),
                    "--record",
                ]
            ],
        )
        assert client["codes"] == [0]
        dropped.ready()
        link = Link(dropped.port, drop_after=120, down_s=2.0)  # of ~220: in the guided measurements
        try:
            assert main(["run", *RUN, "--cell", link.url, "--out", str(d / "drop"), "--json", str(d / "drop.json"), "--no-db"]) == 0
        finally:
            link.close()
        yield d, link, client
    finally:
        plain.stop()
        dropped.stop()


def _doc(d, name):
    return json.loads((d / f"{name}.json").read_text())


def _parameters(doc):
    return {r["name"]: r["estimate"] for r in doc["parameters"]}


def _stats(doc):
    out = {k: doc[k] for k in ("before", "after", "compensated")}
    out["second"] = doc["second_station"]
    return out


def _max_diff(a, b):
    assert a.keys() == b.keys()
    return max(abs(a[k] - b[k]) for k in a)


def _held_out_diff(a, b):
    worst = 0.0
    for k in a:
        assert len(a[k]["per_pose_mm"]) == len(b[k]["per_pose_mm"]) > 0
        worst = max(worst, *(abs(x - y) for x, y in zip(a[k]["per_pose_mm"], b[k]["per_pose_mm"], strict=True)))
        worst = max(worst, abs(a[k]["max_mm"] - b[k]["max_mm"]), abs(a[k]["mean_mm"] - b[k]["mean_mm"]))
    return worst


def test_cell_run_gives_the_in_process_numbers(runs, capsys):
    d, *_ = runs
    ip, cell = _doc(d, "ip"), _doc(d, "cell")
    assert cell["seed"] == ip["seed"] == SEED
    assert _max_diff(_parameters(ip), _parameters(cell)) <= 1e-9
    assert _held_out_diff(_stats(ip), _stats(cell)) <= 1e-6
    a, b = load_robot(d / "ip" / "calibrated_robot.yaml"), load_robot(d / "cell" / "calibrated_robot.yaml")
    assert abs(a.parameters - b.parameters).max() <= 1e-9
    # a real comparison: the run calibrated something, far from the nominal
    assert ip["before"]["mean_mm"] > 1.0 > 0.2 > ip["after"]["mean_mm"]
    with sqlite3.connect(d / "runs.sqlite") as con:
        assert con.execute("SELECT status, seed FROM runs").fetchall() == [("ok", SEED)]


def test_the_recording_of_a_cell_run_is_the_in_process_recording(runs, tmp_path):
    d, *_ = runs
    ip, cell = d / "ip" / "devices", d / "cell" / "devices"
    names = sorted(p.name for p in ip.iterdir())
    assert names == sorted(p.name for p in cell.iterdir()) and "station_readings.csv" in names
    for n in names:
        assert (ip / n).read_bytes() == (cell / n).read_bytes(), n
    assert main(["process", str(cell), "--validation-fraction", "0", "--json", str(tmp_path / "p.json")]) == 0
    processed = _parameters(json.loads((tmp_path / "p.json").read_text()))
    live = _parameters(_doc(d, "cell"))
    # the files round readings to 1 nm and pixels to 1e-4 px: the same calibration to ~1e-4 (as tests/workflow)
    assert _max_diff(live, processed) < 1e-3


def test_a_dropped_link_resumes_and_gives_the_undisturbed_result(runs):
    d, link, _ = runs
    # the link went down once; the client knocked while it was down and went on on a new connection
    assert link.drops == 1 and link.refused >= 1 and link.accepted >= 2
    ip, drop = _doc(d, "ip"), _doc(d, "drop")
    assert _max_diff(_parameters(ip), _parameters(drop)) <= 1e-9
    assert _held_out_diff(_stats(ip), _stats(drop)) <= 1e-6


def test_the_client_loads_no_simulation_module(runs):
    *_, client = runs
    assert "aimmcal.cell.client" in client["loaded"] and "aimmcal.workflow.online" in client["loaded"]
    assert client["simulation"] == []


def test_the_client_rebuilds_every_field_of_the_scores():
    import dataclasses

    from aimmcal.cell.scoring import SCORE_FIELDS, scores_from_fields
    from aimmcal.simulation.scoring import Scores

    assert tuple(f.name for f in dataclasses.fields(Scores)) == SCORE_FIELDS
    with pytest.raises(ValueError, match="Simulation.Score replied with the fields"):
        scores_from_fields({"before": None})


def test_the_score_request_carries_every_attribute_the_scorer_reads():
    """Every ``run.<a>[.<b>]`` that simulation.scoring reads exists on the server's run_view (a new one
    read by the scorer and not sent made Simulation.Score fail with AttributeError)."""
    import inspect
    import re

    import numpy as np

    import aimmcal.simulation.scoring as scoring
    from aimmcal.cell.scoring import REQUEST_KEYS, run_view

    req = {k: None for k in REQUEST_KEYS} | {
        "approach_deg": 2.0,
        "T_world_station": {},
        "rough_base": {},
        "model": object(),
        "geometric_only": object(),
        "second_model": object(),
        "compensation_q": np.zeros((0, 6)),
    }
    view = run_view(object(), req)
    read = set(re.findall(r"\brun\.([a-z_]+)(?:\.([a-z_]+))?", inspect.getsource(scoring)))
    assert ("options", "approach_deg") in read  # the pattern finds what it must
    for a, b in read:
        assert hasattr(view, a), a
        if b and b not in ("items",):
            assert hasattr(getattr(view, a), b), f"{a}.{b}"
    assert view.options.approach_deg == 2.0
    with pytest.raises(ValueError, match="a score request has the keys"):
        run_view(object(), {k: None for k in REQUEST_KEYS - {"approach_deg"}})
