"""Run store (SQLite): round trip, all-or-nothing writes, failed runs, bad files; ``history`` / ``show``."""

from __future__ import annotations

import json
import sqlite3
import threading

import numpy as np
import pytest

from aimmcal.cli import main
from aimmcal.errors import DataError
from aimmcal.io import store as store_mod
from aimmcal.io.store import SCHEMA_VERSION, RunStore, UnknownRunError, default_db_path

WORKSHOP = "hall: {x_mm: [0, 20000], y_mm: [0, 12000]}\nstations:\n  - {name: S1, xy_mm: [3000, 4000], yaw_deg: 0}\n"


def sample_run(rng: np.random.Generator, n: int = 12) -> dict:
    """Arguments of ``record_run`` shaped like the on-line workflow's (values are random)."""
    a = rng.normal(size=(n, 3, 3))
    cov = 1e-3 * (a @ a.transpose(0, 2, 1) + np.eye(3))
    before, after, comp = (np.abs(rng.normal(s, s / 3, n)) for s in (2.0, 0.05, 0.08))

    def stats(e):
        return {
            "mean_mm": float(e.mean()),
            "max_mm": float(e.max()),
            "std_mm": float(e.std()),
            "per_pose_mm": e.tolist(),
        }

    results = {
        "before": stats(before),
        "after": stats(after),
        "compensated": stats(comp),
        "second_station": {"mean_mm": 0.09, "max_mm": 0.2, "measurements": [[1.0, 2.0, 3.0]] * 4},
        "parameters": [
            {
                "name": "joint2.beta",
                "unit": "deg",
                "nominal": 0.0,
                "estimate": -0.2931,
                "std": 0.0012,
                "truth": -0.294,
                "fixed": None,
            },
            {
                "name": "base.z",
                "unit": "mm",
                "nominal": 0.0,
                "estimate": 0.0,
                "std": None,
                "truth": 0.3,
                "fixed": "linearly dependent on joint1.d",
            },
        ],
        "identifiability": {
            "rank": 27,
            "n_parameters": 39,
            "structural_rank": 27,
            "fixed": {"base.z": "linearly dependent on joint1.d"},
        },
        "stages": [
            {"name": "network", "seconds": 1.25, "summary": "3 stations"},
            {"name": "identify", "seconds": 0.5, "summary": "rank 27"},
        ],
    }
    return {
        "workshop_yaml": WORKSHOP,
        "seed": 7,
        "measurements": {
            "q": rng.uniform(-np.pi, np.pi, (n, 6)),
            "p_world": rng.normal(0, 1000, (n, 3)),
            "cov": cov,
            "station": np.array(["S1"] * (n // 2) + ["S2-long-name"] * (n - n // 2)),
        },
        "results": results,
        "outputs": {"errors_png": "/tmp/out/errors.png", "robot_yaml": "/tmp/out/calibrated.yaml"},
    }


def row_counts(path) -> dict[str, int]:
    con = sqlite3.connect(path)
    try:
        return {t: con.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0] for t in ("runs", "measurements", "outputs")}
    finally:
        con.close()


@pytest.fixture
def db(tmp_path):
    return tmp_path / "runs.sqlite"


# -- default path ---------------------------------------------------------------------------------


def test_default_db_path_env_then_xdg_then_home(monkeypatch, tmp_path):
    monkeypatch.setenv("AIMMCAL_DB", str(tmp_path / "x.sqlite"))
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert default_db_path() == tmp_path / "x.sqlite"
    monkeypatch.delenv("AIMMCAL_DB")
    assert default_db_path() == tmp_path / "xdg" / "aimmcal" / "runs.sqlite"
    monkeypatch.setenv("XDG_DATA_HOME", "relative/ignored")  # XDG: relative paths are invalid
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert default_db_path() == tmp_path / "home" / ".local" / "share" / "aimmcal" / "runs.sqlite"


# -- round trip -----------------------------------------------------------------------------------


def test_round_trip_arrays_and_results_equal(db, rng):
    run = sample_run(rng)
    with RunStore(db) as s:
        rid = s.record_run(**run)
    with RunStore(db, create=False) as s:  # a fresh connection reads what was committed
        rec = s.get_run(rid)
    assert rec.status == "ok" and rec.seed == 7 and rec.message == ""
    assert rec.workshop_yaml == WORKSHOP
    assert rec.results == run["results"]
    assert rec.outputs == run["outputs"]
    assert list(rec.measurements) == list(run["measurements"])
    for name, a in run["measurements"].items():
        b = rec.measurements[name]
        assert b.dtype == a.dtype and b.shape == a.shape, name
        np.testing.assert_array_equal(b, a)  # bit-exact, not approximately
    assert rec.created_utc.endswith("+00:00")


def test_numpy_values_in_results_and_non_finite_numbers(db):
    with RunStore(db) as s:
        rid = s.record_run(
            workshop_yaml="",
            seed=None,
            measurements={},
            outputs={},
            results={"before": {"mean_mm": np.float64(1.5)}, "n": np.int64(3), "v": np.arange(3), "inf": float("inf")},
        )
        rec = s.get_run(rid)
        summary = s.list_runs()[0]
    assert rec.results == {"before": {"mean_mm": 1.5}, "n": 3, "v": [0, 1, 2], "inf": float("inf")}
    assert summary.before_mean_mm == 1.5 and summary.after_mean_mm is None and summary.seed is None


def test_list_runs_headline_numbers_order_and_limit(db, rng):
    with RunStore(db) as s:
        ids = [s.record_run(**sample_run(rng)) for _ in range(3)]
        fid = s.record_failure(WORKSHOP, 3, "tracker T1 lost the SMR at pose 14")
        runs = s.list_runs()
        last2 = s.list_runs(limit=2)
        rec = s.get_run(ids[0])
    assert [r.id for r in runs] == [*ids, fid]
    assert [r.id for r in last2] == [ids[2], fid]
    r0 = runs[0]
    assert r0.before_mean_mm == rec.results["before"]["mean_mm"]
    assert r0.after_mean_mm == rec.results["after"]["mean_mm"]
    assert r0.compensated_mean_mm == rec.results["compensated"]["mean_mm"]
    assert runs[-1].status == "failed" and runs[-1].before_mean_mm is None


# -- all or nothing -------------------------------------------------------------------------------


def test_unserialisable_results_roll_back_everything(db, rng):
    with RunStore(db) as s:
        good = s.record_run(**sample_run(rng))
        before = row_counts(db)
        bad = sample_run(rng)
        bad["results"]["stages"][0]["summary"] = object()  # found only after run/measurement rows are written
        with pytest.raises(DataError, match=r"results: not JSON-serialisable .*object"):
            s.record_run(**bad)
        assert row_counts(db) == before
        assert [r.id for r in s.list_runs()] == [good]
        assert s.record_run(**sample_run(rng)) == good + 1  # the rolled-back id was not consumed


def test_bad_measurement_midway_rolls_back(db, rng):
    run = sample_run(rng)
    run["measurements"]["ragged"] = np.array([[1.0, 2.0], [3.0]], dtype=object)  # after q, p_world, cov, station
    with RunStore(db) as s:
        with pytest.raises(DataError, match=r"measurements\['ragged'\].*dtype object"):
            s.record_run(**run)
    assert row_counts(db) == {"runs": 0, "measurements": 0, "outputs": 0}


def test_interrupt_inside_the_transaction_rolls_back(db, rng, monkeypatch):
    def interrupted(results):
        raise KeyboardInterrupt

    monkeypatch.setattr(store_mod, "_encode_results", interrupted)
    with RunStore(db) as s:
        with pytest.raises(KeyboardInterrupt):
            s.record_run(**sample_run(rng))
        assert s.list_runs() == []
    assert row_counts(db) == {"runs": 0, "measurements": 0, "outputs": 0}


def test_before_commit_sees_the_id_inside_the_transaction_and_can_undo_it(db, rng):
    seen = []
    with RunStore(db) as s:
        rid = s.record_run(**sample_run(rng), before_commit=lambda i: seen.append((i, row_counts(db)["runs"])))
        # called with the new id while the row is not yet visible to another connection
        assert seen == [(rid, 0)] and row_counts(db)["runs"] == 1
        before = row_counts(db)

        def fail(i: int) -> None:
            raise OSError(f"cannot publish the folder of run {i}")

        with pytest.raises(OSError, match=rf"cannot publish the folder of run {rid + 1}"):
            s.record_run(**sample_run(rng), before_commit=fail)
        assert row_counts(db) == before
        assert s.record_run(**sample_run(rng)) == rid + 1  # the undone id was not consumed


def test_failed_run_is_recorded_with_its_cause(db):
    with RunStore(db) as s:
        rid = s.record_failure(WORKSHOP, 11, DataError("row 3: expected 6 joint values, got 5", source="m.csv"))
        rid2 = s.record_failure("", None, "  ")
        rec = s.get_run(rid)
        assert s.get_run(rid2).message == "failed (no cause given)"
    assert rec.status == "failed" and rec.seed == 11
    assert rec.message == "DataError: m.csv: row 3: expected 6 joint values, got 5"
    assert rec.results is None and rec.measurements == {} and rec.outputs == {}
    assert rec.workshop_yaml == WORKSHOP


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"status": "failed"}, "use record_failure"),
        ({"seed": 1.5}, "seed: expected an integer"),
        ({"results": [1, 2]}, "results: expected a mapping"),
        ({"measurements": {"": np.zeros(2)}}, "measurements: names must be non-empty"),
        ({"workshop_yaml": None}, "workshop_yaml: expected text"),
    ],
)
def test_bad_arguments_write_nothing(db, rng, change, match):
    run = {**sample_run(rng), **change}
    with RunStore(db) as s, pytest.raises(DataError, match=match):
        s.record_run(**run)
    assert row_counts(db)["runs"] == 0


def test_concurrent_writers_each_get_their_own_run(db, rng):
    runs = [sample_run(np.random.default_rng(i), n=5) for i in range(4)]
    RunStore(db).close()  # schema first, so the threads only append
    ids: list[int] = []
    errors: list[BaseException] = []

    def writer(run):
        try:
            with RunStore(db) as s:
                for _ in range(5):
                    ids.append(s.record_run(**run))
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=writer, args=(r,)) for r in runs]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert sorted(ids) == list(range(1, 21))
    assert row_counts(db) == {"runs": 20, "measurements": 80, "outputs": 40}


def test_busy_database_is_a_one_line_error(db, rng, monkeypatch):
    RunStore(db).close()
    holder = sqlite3.connect(db, isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")
    monkeypatch.setattr(store_mod, "BUSY_TIMEOUT_S", 0.05)
    try:
        with RunStore(db) as s, pytest.raises(DataError, match=r"runs\.sqlite: cannot start a write.*locked"):
            s.record_run(**sample_run(rng))
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    assert row_counts(db)["runs"] == 0


# -- files that are not run databases -------------------------------------------------------------


def test_corrupt_file_names_the_file(tmp_path):
    bad = tmp_path / "garbage.sqlite"
    bad.write_bytes(b"this is not an SQLite file at all\n" * 50)
    with pytest.raises(DataError, match=r"garbage\.sqlite: not an aimmcal run database \(SQLite: file is not a database"):
        RunStore(bad)
    assert bad.read_bytes().startswith(b"this is not")  # left alone


def test_other_sqlite_database_and_newer_schema_are_refused(tmp_path):
    other = tmp_path / "other.sqlite"
    con = sqlite3.connect(other)
    con.execute("CREATE TABLE inventory (x)")
    con.commit()
    con.close()
    with pytest.raises(DataError, match=r"other\.sqlite: not an aimmcal run database .*inventory"):
        RunStore(other)
    newer = tmp_path / "newer.sqlite"
    RunStore(newer).close()
    con = sqlite3.connect(newer)
    con.execute("UPDATE schema_version SET version = ?", (SCHEMA_VERSION + 1,))
    con.commit()
    con.close()
    with pytest.raises(DataError, match="written by a newer aimmcal"):
        RunStore(newer)


def test_read_only_open_does_not_create(tmp_path):
    missing = tmp_path / "sub" / "none.sqlite"
    with pytest.raises(DataError, match=r"none\.sqlite: no run database here"):
        RunStore(missing, create=False)
    assert not missing.exists()


def test_unknown_run_id(db, rng):
    with RunStore(db) as s:
        with pytest.raises(UnknownRunError, match=r"no run 1 \(no runs recorded\)"):
            s.get_run(1)
        s.record_run(**sample_run(rng))
        s.record_run(**sample_run(rng))
        with pytest.raises(UnknownRunError, match=r"runs\.sqlite: no run 99 \(runs 1–2 recorded\)"):
            s.get_run(99)


# -- command line ---------------------------------------------------------------------------------


def cli(args, capsys):
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def filled_db(db, rng, monkeypatch):
    monkeypatch.setenv("AIMMCAL_DB", str(db.parent / "never-used.sqlite"))  # never the user's own database
    with RunStore(db) as s:
        s.record_run(**sample_run(rng), message="first")
        s.record_failure(WORKSHOP, 2, "station S2 not visible from tracker T1")
    return db


def test_history_lists_runs(filled_db, capsys):
    code, out, err = cli(["history", "--db", str(filled_db)], capsys)
    assert code == 0, err
    with RunStore(filled_db) as s:
        ok = s.list_runs()[0]
    assert "Runs in" in out and "compensated / mm" in out
    assert f"{ok.before_mean_mm:.4f}" in out and f"{ok.after_mean_mm:.4f}" in out
    assert "failed" in out and "station S2 not visible" in out
    code, out, _ = cli(["history", "--db", str(filled_db), "--limit", "1"], capsys)
    assert code == 0 and "failed" in out and "first" not in out


def test_show_prints_headline_tables(filled_db, capsys):
    code, out, err = cli(["show", "1", "--db", str(filled_db)], capsys)
    assert code == 0, err
    for text in (
        "run 1",
        "Position error of the TCP on 12 poses",
        "after (identified)",
        "compensated",
        "Check at the second station",
        "identifiability: rank 27 of 39 parameters, structural rank 27",
        "joint2.beta",
        "linearly dependent on joint1.d",
        "network",
        "errors_png",
    ):
        assert text in out, text
    code, out, err = cli(["show", "2", "--db", str(filled_db)], capsys)
    assert code == 0, err
    assert "status failed" in out and "cause: station S2 not visible" in out


def test_show_json(filled_db, capsys):
    code, out, err = cli(["show", "1", "--db", str(filled_db), "--json"], capsys)
    assert code == 0, err
    doc = json.loads(out)
    assert doc["id"] == 1 and doc["status"] == "ok" and doc["message"] == "first"
    assert doc["results"]["identifiability"]["rank"] == 27
    assert doc["measurements"]["q"] == {"dtype": "float64", "shape": [12, 6]}
    assert doc["workshop_yaml"] == WORKSHOP


def test_cli_errors_are_one_line_exit_2(filled_db, tmp_path, capsys):
    code, out, err = cli(["show", "42", "--db", str(filled_db)], capsys)
    assert code == 2 and err.count("\n") == 1 and "no run 42 (runs 1–2 recorded)" in err
    garbage = tmp_path / "notadb.sqlite"
    garbage.write_text("name,value\nx,1\n" * 100)
    for args in (["history", "--db", str(garbage)], ["show", "1", "--db", str(garbage)]):
        code, out, err = cli(args, capsys)
        assert code == 2 and err.count("\n") == 1, err
        assert "notadb.sqlite: not an aimmcal run database" in err
    code, out, err = cli(["history", "--db", str(tmp_path / "missing.sqlite")], capsys)
    assert code == 2 and "missing.sqlite: no run database here" in err
    assert not (tmp_path / "missing.sqlite").exists()


def test_history_of_empty_database(db, capsys):
    RunStore(db).close()
    code, out, err = cli(["history", "--db", str(db)], capsys)
    assert code == 0 and "no runs recorded in" in out


def test_show_writes_html_report_from_the_store(db, tmp_path, rng, capsys):
    from aimmcal.report.figures import plot_error_histogram

    run = sample_run(rng)
    png = tmp_path / "errors.png"
    plot_error_histogram(
        run["results"]["before"]["per_pose_mm"],
        run["results"]["after"]["per_pose_mm"],
        run["results"]["compensated"]["per_pose_mm"],
        png,
    )
    run["outputs"] = {"errors_png": str(png), "gone_png": str(tmp_path / "deleted.png")}
    with RunStore(db) as s:
        rid = s.record_run(**run)
    html = tmp_path / "r.html"
    code, out, err = cli(["show", str(rid), "--db", str(db), "--json", "--html", str(html)], capsys)
    assert code == 0, err
    json.loads(out)  # stdout stays pure JSON; the note goes to stderr
    assert "plots no longer on disk or replaced by a later run: gone_png" in err
    text = html.read_text()
    assert text.count("data:image/png;base64,") == 1 and "joint2.beta" in text
