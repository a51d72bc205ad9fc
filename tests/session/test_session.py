"""The session API: a call without the command line gives the command's results document and files;
its error paths; the staging and store sequence; the truth boundary of its modules."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from aimmcal.cli import main
from aimmcal.errors import AimmcalError, DataError, IdentificationError
from aimmcal.session import (
    ProcessRequest,
    RunRequest,
    StudyRequest,
    plausibility_gate,
    process,
    run,
    study,
)

SRC = Path(__file__).resolve().parents[2] / "src"


def _tree(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def _steady(doc: dict) -> dict:
    """``doc`` without what differs between two equal runs: the stages' seconds, the folder names."""
    out = json.loads(json.dumps(doc))
    for s in out.get("stages", []):
        s.pop("seconds", None)
    return out


def _timeless(doc):
    """``doc`` without its times (keys naming ``seconds``), at any depth."""
    if isinstance(doc, dict):
        return {k: _timeless(v) for k, v in doc.items() if "seconds" not in k}
    if isinstance(doc, list):
        return [_timeless(v) for v in doc]
    return doc


def test_a_run_without_the_command_line_writes_what_the_command_writes(tmp_path, capsys):
    args = {"seed": 1, "errors": "ideal", "visits": 1, "store": False}
    session = run(RunRequest(out_dir=str(tmp_path / "api"), json_path=str(tmp_path / "api.json"), **args))
    code = main(
        ["run", "--seed", "1", "--errors", "ideal", "--visits", "1", "--no-db", "--out", str(tmp_path / "cli")]
        + ["--json", str(tmp_path / "cli.json")]
    )
    assert code == 0
    cli_doc = json.loads((tmp_path / "cli.json").read_text())
    assert _steady(session.document) == _steady(cli_doc)
    assert _steady(json.loads((tmp_path / "api.json").read_text())) == _steady(cli_doc)
    assert _tree(tmp_path / "api") == _tree(tmp_path / "cli")
    assert session.success and session.status == "ok" and session.run_id is None and not session.measured
    assert session.seed == 1 and session.out_dir == tmp_path / "api"
    assert set(session.files) >= {"results (JSON)", "report (HTML)", "calibrated robot (YAML)"}
    assert all(Path(p).is_file() and Path(p).is_relative_to(tmp_path / "api") for p in session.files.values())


def test_a_run_in_the_store_carries_its_id(tmp_path):
    db = tmp_path / "runs.sqlite"
    session = run(RunRequest(out_dir=str(tmp_path / "o"), seed=0, errors="ideal", visits=1, db_path=str(db)))
    assert session.run_id is not None and session.store_path == db
    assert session.document["run_id"] == session.run_id
    assert json.loads((tmp_path / "o" / "results.json").read_text())["run_id"] == session.run_id
    with sqlite3.connect(db) as con:
        assert con.execute("SELECT id, status FROM runs").fetchall() == [(session.run_id, "ok")]


def test_a_refused_run_is_recorded_and_writes_nothing(tmp_path):
    db = tmp_path / "runs.sqlite"
    with pytest.raises(AimmcalError, match=r"^--budget and --target-mm need --plan designed$"):
        run(RunRequest(out_dir=str(tmp_path / "o"), plan="all", budget=5, db_path=str(db)))
    assert not (tmp_path / "o").exists()
    with sqlite3.connect(db) as con:
        ((status, message),) = con.execute("SELECT status, message FROM runs").fetchall()
    assert status == "failed" and "--plan designed" in message


def test_a_cell_run_takes_no_errors_profile(tmp_path):
    with pytest.raises(AimmcalError, match=r"^--errors: the simulated cell's errors are the server's"):
        run(RunRequest(out_dir=str(tmp_path / "o"), cell="opc.tcp://127.0.0.1:4840", errors="ideal", store=False))
    assert not (tmp_path / "o").exists()


def test_an_unknown_errors_profile_is_refused(tmp_path):
    with pytest.raises(AimmcalError, match=r"^--errors: 'harsh' is neither"):
        run(RunRequest(out_dir=str(tmp_path / "o"), errors="harsh", store=False))


def test_process_without_the_command_line_gives_the_command_s_document(recorded_devices, tmp_path, capsys):
    notes: list[str] = []
    session = process(
        ProcessRequest(str(recorded_devices), out_dir=str(tmp_path / "api"), json_path=str(tmp_path / "api.json")),
        warn=notes.append,
    )
    assert main(["process", str(recorded_devices), "--out", str(tmp_path / "cli"), "--json", str(tmp_path / "cli.json")]) == 0
    cli_doc = json.loads((tmp_path / "cli.json").read_text())
    assert json.loads(json.dumps(session.document)) == cli_doc
    assert json.loads((tmp_path / "api.json").read_text()) == cli_doc
    assert _tree(tmp_path / "api") == _tree(tmp_path / "cli") == sorted(p.name for p in session.files)
    assert session.success and session.message.startswith(f"rank {cli_doc['rank']} of {cli_doc['n_parameters']}")
    assert len(session.verdicts) == 2 and all(v.success for v in session.verdicts)  # first workstation, second's base


@pytest.mark.parametrize("fraction", [1.0, -0.1])
def test_process_refuses_a_hold_out_outside_0_1(recorded_devices, tmp_path, fraction):
    with pytest.raises(AimmcalError, match=r"^--validation-fraction: must be in \[0, 1\)"):
        process(ProcessRequest(str(recorded_devices), out_dir=str(tmp_path / "o"), validation_fraction=fraction))
    assert not (tmp_path / "o").exists()


def test_the_gate_tells_warn_and_raises_without_allow():
    from tests.test_plausibility_cli import implausible_fit

    result, data = implausible_fit()
    notes: list[str] = []
    verdict = plausibility_gate(result, data, None, allow_large_changes=True, source="ws.yaml", warn=notes.append)
    assert not verdict.success and verdict.problems[0].name == "joint2.a"
    assert notes and notes[-1].startswith("accepted (--allow-large-changes): joint2.a changed by")
    with pytest.raises(IdentificationError, match=r"^ws.yaml: implausible calibration: joint2\.a changed by"):
        plausibility_gate(result, data, None, allow_large_changes=False, source="ws.yaml", warn=notes.append)


def test_a_study_needs_a_file_or_a_preset(tmp_path):
    with pytest.raises(DataError, match=r"give either a study file or --preset NAME \(not both\)"):
        study(StudyRequest(store=False))
    with pytest.raises(DataError, match=r"give either a study file or --preset NAME \(not both\)"):
        study(StudyRequest(study_file=str(tmp_path / "s.yaml"), preset="paper-noise", store=False))


def test_a_study_without_the_command_line_writes_what_the_command_writes(tmp_path, capsys):
    lines: list[str] = []
    session = study(
        StudyRequest(preset="paper-noise", runs=2, workers=1, out_dir=str(tmp_path / "api"), db_path=str(tmp_path / "db")),
        on_start=lines.append,
    )
    code = main(["study", "--preset", "paper-noise", "--runs", "2", "--workers", "1", "--out", str(tmp_path / "cli"), "--no-db"])
    assert code == 0
    assert lines == ["study paper-noise: 2 runs, seed 0, engine in-process"]
    api, cli_doc = (_timeless(json.loads((tmp_path / d / "results.json").read_text())) for d in ("api", "cli"))
    assert api == cli_doc == _timeless(json.loads(json.dumps(session.document)))
    assert _tree(tmp_path / "api") == _tree(tmp_path / "cli")
    assert session.run_id is not None and session.store_path == tmp_path / "db" and not session.online


def test_publish_staged_publishes_whole_or_removes_the_staging(tmp_path):
    from aimmcal.io.store import RunStore
    from aimmcal.session.recording import publish_staged

    def write(staging):
        (staging / "a.txt").write_text("a")
        return {"a": str(staging / "a.txt")}, {}

    seen = []
    doc: dict = {"before": {"mean_mm": 1.0}}
    with RunStore(tmp_path / "db") as store:
        run_id, files = publish_staged(
            tmp_path / "out",
            doc,
            write=write,
            rewrite=lambda staging, d, images: seen.append((Path(staging).is_dir(), d["run_id"])),
            store=store,
            record={"workshop_yaml": "w", "seed": 0, "measurements": {"x": np.zeros(2)}},
        )
    assert seen == [(True, run_id)] and doc["run_id"] == run_id
    assert files == {"a": str((tmp_path / "out").resolve() / "a.txt")} and (tmp_path / "out" / "a.txt").read_text() == "a"

    stopped = []

    def broken(staging):
        (staging / "b.txt").write_text("b")
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match=r"No space left on device: '.*new'"):
        publish_staged(tmp_path / "new", {}, write=broken, rewrite=None, store=None, record={}, on_error=lambda: stopped.append(1))
    assert stopped == [1] and sorted(p.name for p in tmp_path.iterdir()) == ["db", "out"]


def test_publish_staged_refuses_a_file_outside_the_folder(tmp_path):
    from aimmcal.session.recording import publish_staged

    def write(staging):
        return {"elsewhere": str(tmp_path / "x.txt")}, {}

    with pytest.raises(AimmcalError, match=r"refusing output paths outside the folder"):
        publish_staged(tmp_path / "out", {}, write=write, rewrite=None, store=None, record={})
    assert not (tmp_path / "out").exists()


CHILD = r"""
import json, sys
import aimmcal.session, aimmcal.session.cell, aimmcal.session.recorded, aimmcal.session.run, aimmcal.session.study
from aimmcal.session import ProcessRequest, process
s = process(ProcessRequest(sys.argv[1]), warn=lambda note: None)
print(json.dumps({"rank": s.document["rank"], "simulation": sorted(m for m in sys.modules if m.startswith("aimmcal.simulation"))}))
"""


def test_the_session_of_process_loads_no_simulation(recorded_devices):
    env = dict(os.environ, PYTHONPATH=str(SRC), OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(recorded_devices)], capture_output=True, text=True, env=env, timeout=600, check=False
    )
    assert out.returncode == 0, out.stderr[-3000:]
    doc = json.loads(out.stdout.strip().splitlines()[-1])
    assert doc["rank"] > 0 and doc["simulation"] == []


def test_run_request_options_reach_the_procedure():
    # `aimmcal run --transmission` → RunRequest.transmission → ProcedureOptions.transmission (off by default)
    from aimmcal.session.run import procedure_options
    from aimmcal.workflow.workshop import default_workshop

    ws = default_workshop()
    assert procedure_options(ws, RunRequest(), measured=False).transmission is False
    opts = procedure_options(ws, RunRequest(transmission=True, vce=False, weighting="station"), measured=False)
    assert opts.transmission is True and opts.vce is False and opts.weighting == "station"
    with pytest.raises(AimmcalError, match="--budget and --target-mm need --plan designed"):
        procedure_options(ws, RunRequest(plan="all", budget=10), measured=False)


def test_run_help_names_the_transmission_switch(capsys):
    assert main(["run", "--help"]) == 0
    assert "--transmission" in capsys.readouterr().out
