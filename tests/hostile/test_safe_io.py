"""The safe readers and the output-folder rules, function by function."""

import io
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.identification.data import Measurements
from aimmcal.io import outdir
from aimmcal.io.measurements import read_measurements, write_measurements
from aimmcal.io.robot_file import robot_from_dict
from aimmcal.io.store import RunStore
from aimmcal.io.text import csv_lines, read_text
from aimmcal.io.yaml_io import MAX_DEPTH, StrictLoader, dump_yaml, parse_yaml
from aimmcal.kinematics.presets import kuka_kr500


# ------------------------------------------------------------------------------------ YAML
@pytest.mark.parametrize(
    "text, value",
    [
        ("1e3", 1000.0),
        ("1e-3", 0.001),
        ("-2.5E+2", -250.0),
        (".5", 0.5),
        ("1_000", 1000),
        ("1.0", 1.0),
        ("1", 1),
        ("x1e3", "x1e3"),
        ("1e", "1e"),
        ("'1e3'", "1e3"),
    ],
)
def test_yaml_numbers_follow_yaml_1_2(text, value):
    got = parse_yaml(f"v: {text}", "f")["v"]
    assert got == value and type(got) is type(value)


@pytest.mark.parametrize("loader", ["fast", "pure"])
def test_yaml_refusals_name_the_line(loader, monkeypatch):
    import yaml

    if loader == "pure":  # the same rules without libyaml
        from aimmcal.io import yaml_io

        monkeypatch.setattr(yaml_io, "_load", lambda text: yaml.load(text, Loader=StrictLoader))  # noqa: S506
    with pytest.raises(DataError, match=r"^f:3: malformed YAML \(duplicate key 'b' \(first at line 2\)\)$"):
        parse_yaml("a: 1\nb: 2\nb: 3\n", "f")
    with pytest.raises(DataError, match=r"^f:2: .*anchors \(&x\) are not allowed"):
        parse_yaml("a: 1\nb: &x [1]\nc: *x\n", "f")
    with pytest.raises(DataError, match=r"^f:1: .*aliases \(\*x\) are not allowed"):
        parse_yaml("a: *x\n", "f")
    nested = "[" * (MAX_DEPTH + 1) + "]" * (MAX_DEPTH + 1)
    with pytest.raises(DataError, match=r"^f:1: .*nested deeper than 32 levels"):
        parse_yaml(nested, "f")
    ok = "[" * MAX_DEPTH + "]" * MAX_DEPTH
    assert parse_yaml(ok, "f") is not None
    with pytest.raises(DataError, match=r"^f:1: .*duplicate key 'k'"):
        parse_yaml("{k: 1, k: 2}", "f")


def test_yaml_bomb_refused_before_expansion(monkeypatch):
    from aimmcal.io import yaml_io

    bomb = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [{', '.join(['*' + p] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi", strict=True)
    )
    events = []
    check = yaml_io._check_event
    monkeypatch.setattr(yaml_io, "_check_event", lambda event, depth: (events.append(event), check(event, depth)))
    with pytest.raises(DataError, match=r"^bomb\.yaml:1: .*anchors \(&a\)"):
        parse_yaml(bomb, "bomb.yaml")
    # refused at the first anchor: stream, document, mapping, key "a", the anchored list; no alias read
    assert len(events) == 5 and events[-1].anchor == "a"


def test_dump_yaml_writes_shared_values_twice_and_reads_back():
    shared = [1.0, 2.0, 3.0]
    d = {"a": shared, "b": shared, "c": {"x": 1e-3}}
    text = dump_yaml(d, sort_keys=False)
    assert "&" not in text and "*" not in text
    assert parse_yaml(text, "f") == d


# ------------------------------------------------------------------------------------ text
def test_read_text_bom_size_binary_and_encoding(tmp_path):
    p = tmp_path / "a.csv"
    p.write_bytes(b"\xef\xbb\xbfx,y\n1,2\n")
    assert read_text(p, max_bytes=100) == "x,y\n1,2\n"
    with pytest.raises(DataError, match=r"a\.csv: larger than the limit of 5 bytes"):
        read_text(p, max_bytes=5)
    p.write_bytes(b"x,y\n1,\x002\n")
    with pytest.raises(DataError, match=r"a\.csv: binary data"):
        read_text(p, max_bytes=100)
    p.write_bytes(b"# ok\n# M\xfcller\n")
    with pytest.raises(DataError, match=r"a\.csv: not UTF-8 text \(byte 0xfc at line 2\)"):
        read_text(p, max_bytes=100)
    with pytest.raises(DataError, match=r"nope\.csv: file not found"):
        read_text(tmp_path / "nope.csv", max_bytes=100)
    with pytest.raises(DataError, match="is a folder"):
        read_text(tmp_path, max_bytes=100)


class _CountedFile:
    """A binary file that records the size of each read."""

    def __init__(self, f, reads):
        self.f, self.reads = f, reads

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.f.close()

    def read(self, size=-1):
        data = self.f.read(size)
        self.reads.append(len(data))
        return data


def test_read_text_stops_reading_endless_input(tmp_path, monkeypatch):
    from aimmcal.io import text

    opened, reads = [], []

    def counted_open(path, mode="r", *args, **kwargs):
        opened.append(str(path))
        return _CountedFile(open(path, mode, *args, **kwargs), reads)

    monkeypatch.setattr(text, "open", counted_open, raising=False)
    with pytest.raises(DataError, match="/dev/zero: is a device, expected a regular"):
        read_text("/dev/zero", max_bytes=1 << 30)
    assert opened == []  # refused before it is opened: not one byte read
    big = tmp_path / "big.csv"
    big.write_bytes(b"x" * (4 << 20))
    with pytest.raises(DataError, match="big.csv: larger than the limit of 1000 bytes"):
        read_text(big, max_bytes=1000)
    assert opened == [str(big)] and sum(reads) == 1001  # max_bytes + 1 of the 4 MiB, then it stops


def test_csv_lines_names_the_long_line():
    with pytest.raises(DataError, match=r"^f:3: line of 70000 characters"):
        csv_lines("a\nb\n" + "x" * 70000 + "\n", "f")


# ---------------------------------------------------------------------------- measurements
def _write(tmp_path, rng):
    model = kuka_kr500()
    m = Measurements(q=rng.uniform(-1, 1, (5, 6)), p_world=rng.uniform(-3000, 3000, (5, 3)))
    p = tmp_path / "m.csv"
    write_measurements(p, model, m)
    return model, p


def test_unit_bearing_columns_convert(tmp_path, rng):
    model, p = _write(tmp_path, rng)
    plain = read_measurements(p, model).measurements
    lines = p.read_text().splitlines()
    head = lines[1].split(",")
    rows = [np.array(ln.split(","), float) for ln in lines[2:]]
    conv = {"q": (np.pi / 180, "_rad"), "x": (1e-3, "_m")}
    scale = np.array([conv["q"][0]] * 6 + [conv["x"][0]] * 3)
    new_head = [h + ("_rad" if h.startswith("q") else "_m") for h in head]
    p2 = tmp_path / "m_units.csv"
    p2.write_text(",".join(new_head) + "\n" + "\n".join(",".join(repr(float(v)) for v in r * scale) for r in rows) + "\n")
    got = read_measurements(p2, model).measurements
    np.testing.assert_allclose(got.q, plain.q, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got.p_world, plain.p_world, rtol=1e-12, atol=1e-9)
    p3 = tmp_path / "m_deg_mm.csv"  # the explicit plain units read like plain names
    p3.write_text(",".join(h + ("_deg" if h.startswith("q") else "_mm") for h in head) + "\n" + "\n".join(lines[2:]) + "\n")
    np.testing.assert_allclose(read_measurements(p3, model).measurements.q, plain.q, rtol=0, atol=0)


def test_prismatic_joint_units(tmp_path):
    model = robot_from_dict(
        {
            "joints": [
                {"theta": 0, "d": 0, "a": 100, "alpha": 0, "limits": [-90, 90]},
                {"type": "prismatic", "theta": 0, "d": 0, "a": 0, "alpha": 0, "limits": [0, 500]},
            ]
        }
    )
    p = tmp_path / "p.csv"
    p.write_text("q1_rad,q2_m,x,y,z\n0.5,0.25,1,2,3\n")
    q = read_measurements(p, model).measurements.q
    np.testing.assert_allclose(q, [[0.5, 250.0]])
    p.write_text("q1,q2_deg,x,y,z\n0.5,0.25,1,2,3\n")
    with pytest.raises(DataError, match=r"p\.csv:1: column 'q2_deg': unit 'deg' is not one of \['m', 'mm'\]"):
        read_measurements(p, model)


# ------------------------------------------------------------------------------- out folders
def _marker_folder(path):
    """An earlier aimmcal output: built by stage_folder + publish (its marker lists old.txt)."""
    s = outdir.stage_folder(path)
    (s / "old.txt").write_text("old")
    outdir.publish(s, path)


def test_publish_replaces_only_aimmcal_output(tmp_path):
    out = tmp_path / "out"
    _marker_folder(out)
    s = outdir.stage_folder(out)
    (s / "new.txt").write_text("new")
    outdir.publish(s, out)
    assert sorted(p.name for p in out.iterdir()) == [outdir.MARKER, "new.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    with pytest.raises(DataError, match=r"mine: holds files that aimmcal did not write"):
        outdir.check_output_folder(mine, replace=True)
    s = outdir.stage_folder(mine)
    with pytest.raises(DataError, match="holds files"):
        outdir.publish(s, mine)
    assert (mine / "notes.txt").read_text() == "keep"
    outdir.publish(s, mine, force=True)
    assert not (mine / "notes.txt").exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    outdir.check_output_folder(empty, replace=True)


def test_published_folder_follows_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        s = outdir.stage_folder(tmp_path / "out")
        outdir.publish(s, tmp_path / "out")
    finally:
        os.umask(old)
    assert (tmp_path / "out").stat().st_mode & 0o777 == 0o750


def test_stale_staging_folders_are_cleaned(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(dead.stdout)
    stale = tmp_path / f".out.partial-{dead_pid}-abc"
    _marker_folder(stale)
    foreign = tmp_path / f".out.partial-{dead_pid}-xyz"  # not ours: no marker
    foreign.mkdir()
    live = tmp_path / f".out.partial-{os.getppid()}-def"  # a run still going
    _marker_folder(live)
    other = tmp_path / f".other.partial-{dead_pid}-abc"
    _marker_folder(other)
    removed = outdir.clean_stale_staging(tmp_path / "out")
    assert removed == [stale]
    assert foreign.exists() and live.exists() and other.exists()
    old = time.time() - 8 * 24 * 3600  # a week-old staging folder goes even if the pid is reused
    os.utime(live, (old, old))
    assert outdir.clean_stale_staging(tmp_path / "out") == [live]


def test_output_paths_checked(tmp_path):
    (tmp_path / "afile").write_text("x")
    with pytest.raises(DataError, match=r"afile/sub: cannot be created: .*afile is a file"):
        outdir.check_output_folder(tmp_path / "afile" / "sub")
    with pytest.raises(DataError, match=r"afile: exists and is not a folder"):
        outdir.check_output_folder(tmp_path / "afile")
    with pytest.raises(DataError, match=r"is a folder, expected a file name"):
        outdir.check_output_file(tmp_path)
    with pytest.raises(DataError, match=r"/proc/x/r\.json: cannot be written"):
        outdir.check_output_file("/proc/x/r.json")
    outdir.check_outputs(tmp_path / "new" / "deeper", tmp_path / "new" / "r.json")
    assert not (tmp_path / "new").exists()  # checking creates nothing
    assert [p.name for p in tmp_path.iterdir()] == ["afile"]


@pytest.mark.parametrize("name", ["../x.csv", "a/b.csv", "a\\b.csv", "..", "x\x00.csv", "x\n.csv", ""])
def test_safe_child_refuses_escaping_names(tmp_path, name):
    with pytest.raises(DataError, match="would leave the output folder"):
        outdir.safe_child(tmp_path, name)


def test_run_stores_absolute_output_paths(hostile_ctx):
    store = RunStore(hostile_ctx.devices.parent.parent / "runs.sqlite")
    try:
        rec = store.get_run(store.run_ids()[-1])
    finally:
        store.close()
    assert rec.outputs and all(os.path.isabs(p) and os.path.exists(p) for p in rec.outputs.values())
    assert (hostile_ctx.devices.parent / outdir.MARKER).is_file()


# --------------------------------------------------------------------------- newcomer friction
def test_progress_off_a_terminal_is_one_flushed_line_per_stage():
    from aimmcal.cli._progress import LineProgress

    class Stream(io.StringIO):
        flushes = 0

        def flush(self):
            Stream.flushes += 1

    s = Stream()
    with LineProgress(s) as bar:
        t = bar.add_task("network", total=1.0)
        bar.update(t, completed=0.5)
        bar.update(t, completed=1.0, description="network: 11 stations")
        bar.update(t, completed=1.0)
    assert s.getvalue() == "network …\nnetwork: 11 stations: done\n"
    assert Stream.flushes == 2


def test_plots_keep_the_callers_backend(tmp_path):
    code = (
        "import matplotlib; matplotlib.use('pdf'); import numpy as np\n"
        "from aimmcal.report.plots import plot_errors_per_pose\n"
        f"plot_errors_per_pose(np.ones(3), {{'joint': np.ones(3) * 0.1}}, {str(tmp_path / 'e.png')!r})\n"
        "print(matplotlib.get_backend())"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=dict(os.environ, MPLBACKEND=""))
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "pdf"
    assert (tmp_path / "e.png").read_bytes()[:4] == b"\x89PNG"


def test_workshop_limits_are_documented():
    from pathlib import Path

    from aimmcal.workflow.workshop import LIMITS

    doc = (Path(__file__).resolve().parents[2] / "docs" / "workshop.md").read_text()

    def fmt(n: int) -> str:
        return f"{n:,}".replace(",", " ")

    for key, (lo, hi) in LIMITS.items():
        assert f"{fmt(lo)} … {fmt(hi)}" in doc, key
