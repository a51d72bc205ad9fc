"""``aimmcal study`` end to end: JSON, output folder, run store, engines, error paths."""

from __future__ import annotations

import json

import pytest
from tests.study.conftest import comparable

from aimmcal.cli import main
from aimmcal.io.store import RunStore

STUDY = """\
name: cli-tiny
seed: 5
replicates: 1
grid:
  noise_mm: [0.02, 0.1]
  poses: [20, 30]
fixed:
  validation: 20
"""


def run(args, capsys):
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def test_preset_in_process_writes_json_folder_and_store(tmp_path, capsys):
    j, out_dir, db = tmp_path / "s.json", tmp_path / "out", tmp_path / "runs.sqlite"
    code, out, err = run(
        [
            "study",
            "--preset",
            "paper-noise",
            "--runs",
            "3",
            "--workers",
            "1",
            "--json",
            str(j),
            "--out",
            str(out_dir),
            "--db",
            str(db),
        ],
        capsys,
    )
    assert code == 0, err
    doc = json.loads(j.read_text())
    assert doc["command"] == "study" and doc["preset"] == "paper-noise" and doc["engine"] == "in-process"
    assert doc["workers"] == 1 and doc["n_runs"] == 3 and doc["seed"] == 0
    assert [r["index"] for r in doc["runs"]] == [0, 1, 2]
    assert [r["params"]["noise_mm"] for r in doc["runs"]] == [0.01, 0.02, 0.05]
    assert set(doc["runs"][0]["methods"]) == {"joint", "paper"}
    assert json.loads((out_dir / "results.json").read_text()) == doc
    assert (out_dir / "runs.csv").read_text().count("\n") == 4
    assert (out_dir / "error_vs_noise.png").stat().st_size > 10_000
    assert "paper-noise" in (out_dir / "study.yaml").read_text()
    assert "study: 3/3 runs" in err and "engine in-process" in out
    with RunStore(db, create=False) as store:
        (summary,) = store.list_runs()
        rec = store.get_run(summary.id)
    assert summary.status == "ok" and summary.seed == 0
    assert summary.after_mean_mm == pytest.approx(sum(r["after_mean_mm"] for r in doc["runs"]) / 3)
    assert rec.measurements["after_mean_mm"].tolist() == [r["after_mean_mm"] for r in doc["runs"]]
    assert rec.results["runs"] == doc["runs"]


def test_study_file_on_a_scheduler_matches_in_process(tmp_path, capsys, dask_cluster):
    f = tmp_path / "cli-tiny.yaml"
    f.write_text(STUDY)
    docs = {}
    for name, extra in (("one", ["--workers", "1"]), ("dask", ["--scheduler", dask_cluster.scheduler_address])):
        j = tmp_path / f"{name}.json"
        code, out, err = run(["study", str(f), "--no-db", "--json", str(j), "--seed", "8", *extra], capsys)
        assert code == 0, err
        docs[name] = json.loads(j.read_text())
    assert docs["dask"]["engine"] == "dask" and docs["dask"]["workers"] == 2 and docs["one"]["seed"] == 8
    assert comparable(docs["dask"]["runs"]) == comparable(docs["one"]["runs"])
    assert docs["one"]["grid"]["poses"] == [20, 30]


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["study"], "study: give either a study file or --preset NAME (not both)"),
        (["study", "x.yaml", "--preset", "paper-noise"], "study: give either a study file or --preset NAME (not both)"),
        (["study", "--preset", "nope"], "--preset: unknown preset 'nope'"),
        (["study", "missing.yaml"], "missing.yaml: file not found"),
    ],
)
def test_errors_are_one_line_exit_2(args, match, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = run([*args, "--no-db"], capsys)
    assert code == 2 and err.strip().startswith("aimmcal: error: ") and match in err and err.count("\n") == 1


def test_bad_study_file_names_the_key(tmp_path, capsys):
    f = tmp_path / "bad.yaml"
    f.write_text("grid:\n  noise_mm: [0.1, oops]\n")
    code, out, err = run(["study", str(f), "--no-db"], capsys)
    assert code == 2 and err == f"aimmcal: error: {f}: grid.noise_mm[1]: expected a number from 0 to 100, got 'oops'\n"


def test_unreachable_scheduler_is_recorded_as_failed(tmp_path, capsys, monkeypatch):
    from aimmcal.study import engine

    monkeypatch.setattr(engine, "CONNECT_TIMEOUT_S", 0.5)
    db = tmp_path / "runs.sqlite"
    code, out, err = run(
        ["study", "--preset", "paper-noise", "--runs", "1", "--scheduler", "tcp://127.0.0.1:9", "--db", str(db)], capsys
    )
    assert code == 2 and "--scheduler: cannot reach a Dask scheduler" in err
    with RunStore(db, create=False) as store:
        (summary,) = store.list_runs()
    assert summary.status == "failed" and "cannot reach" in summary.message
