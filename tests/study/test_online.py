"""On-line studies (``experiment: online``): the study file, its refusals, the grid, the preset, and
runs that are ``aimmcal run`` with their seed, identical in-process and on a Dask cluster."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
from tests.study.conftest import comparable

from aimmcal.cli import main
from aimmcal.errors import DataError
from aimmcal.io.store import RunStore
from aimmcal.io.yaml_io import dump_yaml
from aimmcal.study import OnlineStudySpec, expand, load_study, parse_study, preset, run_one, run_seed, study_from_mapping
from aimmcal.study.online import FEWER_STATIONS, fewer_stations_workshop
from aimmcal.study.results import runs_csv, summarise
from aimmcal.study.task import RunResult
from aimmcal.workflow.workshop import default_workshop_dict, load_workshop, workshop_yaml


def tiny_workshop_text() -> str:
    """The built-in workshop cut down so that one run takes a few seconds: 4 + 2 stations, 3 IR cameras,
    10 task poses per workstation."""
    d = copy.deepcopy(default_workshop_dict())
    d["name"] = "tiny"
    d["stations"] = [s for s in d["stations"] if s["name"] in ("BS1", "BS2", "BS3", "BS4", "BS7", "BS8")]
    d["cameras"]["ir"] = d["cameras"]["ir"][::2][:3]
    for w in d["workstations"]:
        w["task_poses"] = 10
    return workshop_yaml(d)


#: 2 runs (2 replicates of one quick cell): the ideal profile and a designed plan of 12 configurations.
TINY_STUDY = """\
name: tiny-online
experiment: online
seed: 2
replicates: 2
grid:
  workshop: [layouts/tiny.yaml]
  errors: [ideal]
  plan: [designed]
  budget: [12]
"""


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("online")
    (d / "layouts").mkdir()
    (d / "layouts" / "tiny.yaml").write_text(tiny_workshop_text())
    (d / "tiny-online.yaml").write_text(TINY_STUDY)
    d.joinpath("no-truth.yaml").write_text(tiny_workshop_text().replace("truth: paper", "truth: null"))
    return d


def test_study_file_is_read_and_workshops_resolved_from_its_folder(folder):
    spec = load_study(folder / "tiny-online.yaml")
    assert isinstance(spec, OnlineStudySpec) and spec.experiment == "online" and spec.name == "tiny-online"
    assert spec.grid == {"workshop": ("layouts/tiny.yaml",), "errors": ("ideal",), "plan": ("designed",), "budget": (12,)}
    ref = spec.workshops["layouts/tiny.yaml"]
    assert ref.path == str((folder / "layouts" / "tiny.yaml").resolve()) and ref.name == "tiny" and ref.stations == 6
    assert len(ref.sha256) == 64 and spec.text == TINY_STUDY and spec.n_runs == 2


def test_defaults_and_the_all_plan_takes_no_budget():
    spec = study_from_mapping({"experiment": "online"})
    assert spec.grid == {"workshop": ("builtin",), "errors": ("paper-spec",), "plan": ("all",), "budget": (None,)}
    assert spec.workshops["builtin"].path is None and spec.workshops["builtin"].stations == 15
    assert spec.weighting == "full" and spec.vce is True and spec.n_runs == 1
    grid = {"errors": ["ideal", "paper-spec"], "plan": ["all", "designed"], "budget": [10, 20]}
    spec = study_from_mapping({"experiment": "online", "replicates": 2, "grid": grid})
    cells = [(c["errors"], c["plan"], c["budget"]) for c in spec.cell_list()]
    assert cells == [
        ("ideal", "all", None),
        ("ideal", "designed", 10),
        ("ideal", "designed", 20),
        ("paper-spec", "all", None),
        ("paper-spec", "designed", 10),
        ("paper-spec", "designed", 20),
    ]
    assert spec.cells == 6 and spec.n_runs == 12
    again = parse_study(dump_yaml(spec.to_dict(), sort_keys=False), "again")
    assert again.grid == spec.grid and again.replicates == 2 and again.experiment == "online"


def test_runs_replicates_outer_seeds_from_study_seed_and_index(folder):
    spec = study_from_mapping(
        {
            "experiment": "online",
            "seed": 9,
            "replicates": 3,
            "grid": {"errors": ["ideal", "paper-spec"], "plan": ["designed"], "budget": [8]},
        }
    )
    runs = expand(spec)
    assert [r.seed for r in runs] == [run_seed(9, i) for i in range(6)]
    assert [(r.replicate, r.errors) for r in runs[:3]] == [(0, "ideal"), (0, "paper-spec"), (1, "ideal")]
    assert runs[1].params == {"workshop": "builtin", "errors": "paper-spec", "plan": "designed", "budget": 8, "replicate": 0}
    assert expand(spec, 4) == runs[:4] and len(expand(spec, 8)) == 8  # a cut study is a prefix of a longer one
    assert runs[0].workshop_path is None and runs[0].weighting == "full"


def test_preset_layouts_writes_its_workshops(tmp_path):
    with pytest.raises(DataError, match=r"^--preset: preset 'layouts' writes workshop files: give the folder for them$"):
        preset("layouts")
    spec = preset("layouts", folder=tmp_path)
    assert spec.grid["workshop"] == ("builtin", "workshops/fewer-stations.yaml") and spec.n_runs == 6
    assert spec.grid["errors"] == ("paper-spec",) and spec.grid["plan"] == ("all",)
    fewer = load_workshop(tmp_path / "workshops" / "fewer-stations.yaml")
    assert [s.name for s in fewer.stations] == list(FEWER_STATIONS) and fewer.name == "paper-default-6-stations"
    assert spec.workshops["workshops/fewer-stations.yaml"].stations == 9 and spec.workshops["builtin"].stations == 15
    (tmp_path / "study.yaml").write_text(spec.text)  # what --out holds: it reads back beside its workshops
    assert (
        load_study(tmp_path / "study.yaml").workshops["workshops/fewer-stations.yaml"].sha256
        == spec.workshops["workshops/fewer-stations.yaml"].sha256
    )
    with pytest.raises(DataError, match=r"^keep: no station\(s\) \['BS99'\] in the built-in workshop"):
        fewer_stations_workshop(["BS1", "BS99"], name="x")


BAD = [
    ("grid: {layout: [builtin]}", r"^s\.yaml: grid: unknown key 'layout' \(expected one of workshop, errors, plan, budget\)$"),
    ("grid: {errors: [perfect]}", r"^s\.yaml: grid\.errors\[0\]: expected one of ideal, paper-spec, workshop, got 'perfect'$"),
    ("grid: {plan: [all, some]}", r"^s\.yaml: grid\.plan\[1\]: expected one of all, designed, got 'some'$"),
    ("grid: {plan: [designed], budget: [0]}", r"^s\.yaml: grid\.budget\[0\]: expected an integer from 1 to 10000, got 0$"),
    ("grid: {plan: [designed], budget: [5, 5]}", r"^s\.yaml: grid\.budget\[1\]: value 5 given twice$"),
    ("grid: {budget: [5]}", r"^s\.yaml: grid\.budget: a budget limits the designed plan: grid\.plan has no 'designed'$"),
    ("grid: {workshop: [nope.yaml]}", r"^s\.yaml: grid\.workshop\[0\]: no such workshop file 'nope\.yaml' \(relative to "),
    ("grid: {workshop: [builtin, builtin]}", r"^s\.yaml: grid\.workshop\[1\]: value 'builtin' given twice$"),
    ("grid: {workshop: [3]}", r"^s\.yaml: grid\.workshop\[0\]: expected 'builtin' or a workshop file path, got 3$"),
    (
        "grid: {workshop: [no-truth.yaml]}",
        r"^s\.yaml: grid\.workshop\[0\]: no-truth\.yaml: no 'simulation\.truth' \(a study simulates the workshop",
    ),
    ("grid: {workshop: [bad.yaml]}", r"^s\.yaml: grid\.workshop\[0\]: .*bad\.yaml: .*stations"),
    ("fixed: {weighting: heavy}", r"^s\.yaml: fixed\.weighting: expected one of full, station, diagonal, got 'heavy'$"),
    ("fixed: {vce: 1}", r"^s\.yaml: fixed\.vce: expected true or false, got 1$"),
    ("fixed: {validation: 10}", r"^s\.yaml: fixed: unknown key 'validation' \(expected one of weighting, vce\)$"),
    ("fleet: {size: 2}", r"^s\.yaml: unknown key 'fleet' \(expected one of format, name"),
    ("replicates: 0", r"^s\.yaml: replicates: expected an integer from 1 to 10000, got 0$"),
]


@pytest.mark.parametrize(("text", "match"), BAD, ids=[t[:40] for t, _ in BAD])
def test_every_refusal_is_one_line_naming_the_file_and_key(text, match, folder):
    (folder / "bad.yaml").write_text(tiny_workshop_text().replace("stations:", "stations: 3\nx_stations:", 1))
    with pytest.raises(DataError, match=match) as info:
        parse_study("experiment: online\n" + text, "s.yaml", folder=folder)
    assert "\n" not in str(info.value)


def test_unknown_experiment_is_refused():
    with pytest.raises(DataError, match=r"^s\.yaml: experiment: expected one of paper, online, got 'network'$"):
        parse_study("experiment: network", "s.yaml")


def _result(i: int, workshop: str, after: float | None, *, plausible: bool = True) -> RunResult:
    values = dict.fromkeys(
        (
            "before_mean_mm",
            "after_max_mm",
            "compensated_mean_mm",
            "predicted_after_mean_mm",
            "variance_factor",
            "measurements",
            "second_station_mean_mm",
            "run_minutes",
            "rank",
        ),
        1.0,
    )
    values.update(after_mean_mm=after, plausible=plausible)
    return RunResult(
        index=i,
        seed=i,
        params={"workshop": workshop, "errors": "ideal", "plan": "all", "budget": None, "replicate": i // 2},
        success=after is not None,
        status="ok" if after is not None else "failed",
        message="",
        values=values,
        experiment="online",
    )


def test_summary_per_layout_and_csv():
    rs = [
        _result(0, "a.yaml", 0.1),
        _result(1, "b.yaml", 0.3),
        _result(2, "a.yaml", 0.2, plausible=False),
        _result(3, "b.yaml", None),
    ]
    rows = summarise(rs)
    assert [(r["workshop"], r["runs"], r["succeeded"], r["plausible"]) for r in rows] == [("a.yaml", 2, 2, 1), ("b.yaml", 2, 1, 1)]
    assert rows[0]["after_mean_mm"] == {
        "mean": pytest.approx(0.15),
        "std": pytest.approx(np.std([0.1, 0.2], ddof=1)),
        "min": 0.1,
        "max": 0.2,
    }
    assert rows[1]["after_mean_mm"]["std"] == 0.0 and rows[0]["run_minutes"] == 1.0
    lines = runs_csv(rs).splitlines()
    assert lines[0].startswith("index,seed,workshop,errors,plan,budget,replicate,status,before_mean_mm,after_mean_mm")
    assert lines[4].split(",")[:8] == ["3", "3", "b.yaml", "ideal", "all", "", "1", "failed"]


def test_layout_plot(tmp_path):
    from aimmcal.report.study_plots import plot_layouts

    runs = [{**_result(i, w, a).to_dict()} for i, (w, a) in enumerate([("a", 0.1), ("a", 0.12), ("b", 0.3), ("b", 0.25)])]
    plot_layouts(runs, tmp_path / "p.png", title="t")
    assert (tmp_path / "p.png").stat().st_size > 10_000


def test_changed_workshop_file_is_a_failed_run_not_a_failed_study(tmp_path):
    (tmp_path / "w.yaml").write_text(tiny_workshop_text())
    spec = study_from_mapping({"experiment": "online", "grid": {"workshop": ["w.yaml"]}}, source="s", folder=tmp_path)
    (tmp_path / "w.yaml").write_text(tiny_workshop_text() + "# edited\n")
    res = run_one(expand(spec)[0])
    assert not res.success and res.status == "failed" and res.experiment == "online"
    assert res.message == f"{tmp_path / 'w.yaml'}: the workshop file changed since the study was read"
    assert all(v is None for v in res.values.values())


def test_cli_in_process_and_on_a_cluster_give_identical_runs_that_aimmcal_run_reproduces(folder, tmp_path, capsys, dask_cluster):
    docs = {}
    out_dir, db = tmp_path / "out", tmp_path / "runs.sqlite"
    for name, extra in (
        ("one", ["--workers", "1", "--out", str(out_dir), "--db", str(db)]),
        ("dask", ["--scheduler", dask_cluster.scheduler_address, "--no-db"]),
    ):
        j = tmp_path / f"{name}.json"
        code = main(["study", str(folder / "tiny-online.yaml"), "--json", str(j), *extra])
        out, err = capsys.readouterr()
        assert code == 0, err
        docs[name] = json.loads(j.read_text())
    one, dask = docs["one"], docs["dask"]
    assert one["engine"] == "in-process" and dask["engine"] == "dask" and one["experiment"] == "online"
    assert comparable(dask["runs"]) == comparable(one["runs"])
    assert [r["seed"] for r in one["runs"]] == [run_seed(2, 0), run_seed(2, 1)]
    r0 = one["runs"][0]
    assert r0["success"] and r0["params"] == {
        "workshop": "layouts/tiny.yaml",
        "errors": "ideal",
        "plan": "designed",
        "budget": 12,
        "replicate": 0,
    }
    assert "methods" not in r0 and r0["measurements"] == 36 and r0["run_minutes"] > 0
    assert 0.0 < r0["after_mean_mm"] < 0.3 < 2.0 < r0["before_mean_mm"]  # the ideal twin: tens of µm after, mm before
    assert one["runs"][0]["after_mean_mm"] != one["runs"][1]["after_mean_mm"]  # two seeds, two workshops as built
    assert one["workshops"]["layouts/tiny.yaml"]["stations"] == 6 and len(one["summary"]) == 1
    assert (out_dir / "error_per_layout.png").stat().st_size > 10_000
    assert (out_dir / "runs.csv").read_text().count("\n") == 3 and "layouts/tiny.yaml" in (out_dir / "study.yaml").read_text()
    with RunStore(db, create=False) as store:
        (summary,) = store.list_runs()
        rec = store.get_run(summary.id)
    assert rec.measurements["after_mean_mm"].tolist() == [r["after_mean_mm"] for r in one["runs"]]
    assert rec.measurements["predicted_mean_mm"].tolist() == [r["predicted_after_mean_mm"] for r in one["runs"]]
    # run 1 alone, by the command the docs give
    j = tmp_path / "run.json"
    code = main(
        [
            "run",
            str(folder / "layouts" / "tiny.yaml"),
            "--seed",
            str(one["runs"][1]["seed"]),
            "--errors",
            "ideal",
            "--plan",
            "designed",
            "--budget",
            "12",
            "--no-db",
            "--out",
            str(tmp_path / "run"),
            "--json",
            str(j),
        ]
    )
    capsys.readouterr()
    assert code == 0
    doc, r1 = json.loads(j.read_text()), one["runs"][1]
    assert doc["after"]["mean_mm"] == r1["after_mean_mm"] and doc["after"]["max_mm"] == r1["after_max_mm"]
    assert doc["predicted_after_mean_mm"] == r1["predicted_after_mean_mm"] and doc["variance_factor"] == r1["variance_factor"]
    assert doc["measurements"]["count"] == r1["measurements"] and doc["errors"]["run_minutes"] == r1["run_minutes"]
    assert doc["second_station"]["mean_mm"] == r1["second_station_mean_mm"]


def test_cli_bad_online_study_names_the_key(folder, tmp_path, capsys):
    f = tmp_path / "bad.yaml"
    f.write_text("experiment: online\ngrid:\n  workshop: [builtin, missing.yaml]\n")
    code = main(["study", str(f), "--no-db"])
    out, err = capsys.readouterr()
    assert code == 2
    assert err == f"aimmcal: error: {f}: grid.workshop[1]: no such workshop file 'missing.yaml' (relative to {tmp_path})\n"


def test_cli_preset_layouts_writes_its_workshops_into_out(tmp_path, capsys, monkeypatch):
    """The command's wiring for an on-line preset (the runs replaced by made-up results: ~2 min of work otherwise)."""
    import aimmcal.study
    from aimmcal.study.engine import StudyOutcome

    seen = []

    def fake_run_study(runs, **kwargs):
        seen.append([(r.workshop, r.workshop_path) for r in runs])
        return StudyOutcome(
            runs=tuple(_result(r.index, r.workshop, 0.1 + 0.01 * r.index) for r in runs),
            engine="in-process",
            workers=1,
            scheduler=None,
            wall_seconds=0.0,
            startup_seconds=0.0,
            compute_seconds=0.0,
        )

    monkeypatch.setattr(aimmcal.study, "run_study", fake_run_study)
    out_dir = tmp_path / "out"
    code = main(["study", "--preset", "layouts", "--workers", "1", "--no-db", "--out", str(out_dir)])
    out, err = capsys.readouterr()
    assert code == 0, err
    written = out_dir / "workshops" / "fewer-stations.yaml"
    assert seen[0][:2] == [("builtin", None), ("workshops/fewer-stations.yaml", str(written.resolve()))] and len(seen[0]) == 6
    assert load_study(out_dir / "study.yaml").workshops["workshops/fewer-stations.yaml"].path == str(written.resolve())
    assert (out_dir / "error_per_layout.png").is_file() and "Study layouts" in out
    code = main(["study", "--preset", "layouts", "--workers", "1", "--no-db", "--runs", "2"])  # no --out: a temporary folder
    capsys.readouterr()
    path = seen[1][1][1]
    assert code == 0 and path.endswith("workshops/fewer-stations.yaml") and "aimmcal-study-" in path
    assert not Path(path).exists()  # removed when the study ended
