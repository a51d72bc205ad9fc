"""Issue 24 (hostile input, round two): each finding reproduced as written, through the command line.

A refusal is exit 2, one line ``aimmcal: error: ...`` matching the finding's path or option, no
traceback; and nothing of the user's written, replaced or deleted (the scratch folder is compared
byte for byte before and after). The counts (finding 2) and negative seeds are in test_bounds.py.
"""

from __future__ import annotations

import errno
import hashlib
import os
import re
import shutil
import signal
import socket
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from aimmcal.cli import main

A = [sys.executable, "-c", "from aimmcal.cli import run; run()"]


def _snapshot(folder: Path) -> dict[str, str]:
    """Every entry under ``folder``: kind and content hash (links not followed)."""
    snap = {}
    for root, dirs, files in os.walk(folder):
        for n in dirs + files:
            p = Path(root) / n
            st = os.lstat(p)
            if stat.S_ISREG(st.st_mode):
                snap[str(p.relative_to(folder))] = hashlib.sha256(p.read_bytes()).hexdigest()
            elif stat.S_ISLNK(st.st_mode):
                snap[str(p.relative_to(folder))] = "link -> " + os.readlink(p)
            else:
                snap[str(p.relative_to(folder))] = f"mode {stat.S_IFMT(st.st_mode):o}"
    return snap


def cli(argv, capsys) -> tuple[int, str, str]:
    capsys.readouterr()
    code = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.err, cap.out


def refused(code: int, err: str, match: str) -> None:
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("aimmcal: error: ") and "Traceback" not in err, err
    assert re.search(match, lines[0]), lines[0]


@pytest.fixture
def w(tmp_path, hostile_ctx):
    """A scratch folder with a copy of the store (one run), a measurement CSV, a robot file and a task CSV."""
    from aimmcal.io.robot_file import save_robot
    from aimmcal.kinematics.presets import kuka_kr500

    shutil.copy(hostile_ctx.tmp.parent / "runs.sqlite", tmp_path / "runs.sqlite")
    shutil.copy(hostile_ctx.data, tmp_path / "m.csv")
    save_robot(kuka_kr500(), tmp_path / "r.yaml")
    (tmp_path / "t.csv").write_text("q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n10,-80,80,5,30,0\n-20,-100,100,0,-40,10\n")
    cwd = os.getcwd()
    os.chdir(tmp_path)
    yield tmp_path
    os.chdir(cwd)


# ------------------------------------------------------------------ finding 1: data loss, exit 0
ONTO_INPUT = [
    (["show", "1", "--db", "runs.sqlite", "--html", "runs.sqlite"], r"runs\.sqlite: is also the run database"),
    (["run", "--db", "runs.sqlite", "--json", "runs.sqlite", "--out", "o"], r"runs\.sqlite: is also the run database"),
    (["calibrate", "--robot", "kuka-kr500", "--data", "m.csv", "--json", "m.csv"], r"m\.csv: is also an input"),
    (
        [
            "simulate",
            "--robot",
            "r.yaml",
            "--truth",
            "paper",
            "--poses",
            "5",
            "--noise-mm",
            "0.1",
            "--seed",
            "1",
            "--out",
            "r.yaml",
        ],
        r"r\.yaml: is also an input",
    ),
    (
        ["design", "--robot", "kuka-kr500", "--poses", "5", "--criterion", "I", "--task", "t.csv", "--out", "t.csv"],
        r"t\.csv: is also an input",
    ),
    # the same file by another name: a hard link and a symbolic link (identity, not name)
    (
        ["design", "--robot", "kuka-kr500", "--poses", "5", "--criterion", "I", "--task", "t.csv", "--out", "HARD"],
        r"t_hard\.csv: is also an input .*\(t\.csv\)",
    ),
    (["calibrate", "--robot", "kuka-kr500", "--data", "m.csv", "--json", "SOFT"], r"m_link\.csv: is also an input .*\(m\.csv\)"),
    (["calibrate", "--robot", "kuka-kr500", "--data", "m.csv", "--json", "./sub/../m.csv"], r"is also an input"),
]


@pytest.mark.parametrize("argv, match", ONTO_INPUT, ids=[f"{a[0]} {i}" for i, (a, _) in enumerate(ONTO_INPUT)])
def test_f1_output_onto_an_input_or_the_store_is_refused(w, capsys, argv, match):
    os.link(w / "t.csv", w / "t_hard.csv")
    (w / "m_link.csv").symlink_to("m.csv")
    (w / "sub").mkdir()
    argv = [{"HARD": "t_hard.csv", "SOFT": "m_link.csv"}.get(a, a) for a in argv]
    before = _snapshot(w)
    code, err, _ = cli(argv, capsys)
    refused(code, err, match)
    assert _snapshot(w) == before


@pytest.mark.parametrize(
    "argv, dev",
    [
        (["calibrate", "--robot", "kuka-kr500", "--data", "m.csv", "--json", "/dev/null"], "/dev/null"),
        (
            [
                "simulate",
                "--robot",
                "kuka-kr500",
                "--truth",
                "paper",
                "--poses",
                "5",
                "--noise-mm",
                "0.1",
                "--seed",
                "1",
                "--out",
                "/dev/null",
            ],
            "/dev/null",
        ),
        (["calibrate", "--robot", "kuka-kr500", "--data", "m.csv", "--json", "/dev/full"], "/dev/full"),
        (["study", "--preset", "paper-noise", "--runs", "1", "--workers", "1", "--db", "/dev/null"], "/dev/null"),
    ],
)
def test_f1_device_targets_are_refused_and_stay_devices(w, capsys, argv, dev):
    # a private node of the same device where we may create one (root, as in CI): a regression then replaces
    # the test's own node, not the machine's /dev/null (which every later program would find a regular file)
    own = w / Path(dev).name
    try:
        os.mknod(own, 0o666 | stat.S_IFCHR, os.stat(dev).st_rdev)
    except (PermissionError, OSError):
        own = Path(dev)
    assert stat.S_ISCHR(os.stat(dev).st_mode), f"{dev} is no longer a device on this machine (an earlier run replaced it)"
    argv = [str(own) if a == dev else a for a in argv]
    dev = str(own)
    mode = os.stat(dev).st_mode
    code, err, _ = cli(argv, capsys)
    refused(code, err, rf"{re.escape(Path(dev).name)}: is a character device")
    assert os.stat(dev).st_mode == mode and stat.S_ISCHR(os.stat(dev).st_mode)
    assert not os.path.exists(dev + "-journal")


def _earlier_output(hostile_ctx, w) -> Path:
    """A copy of an earlier ``aimmcal run`` output folder (marker listing its files)."""
    o = w / "o"
    shutil.copytree(hostile_ctx.devices.parent, o, symlinks=True)
    return o


def test_f1_run_keeps_a_users_file_added_to_an_earlier_output(w, hostile_ctx, capsys):
    o = _earlier_output(hostile_ctx, w)
    (o / "my_notes.txt").write_text("mine\n")
    before = _snapshot(w)
    code, err, _ = cli(["run", "--out", "o", "--no-db"], capsys)
    refused(code, err, r"o: holds 'my_notes\.txt', which aimmcal did not write")
    assert _snapshot(w) == before


def test_f1_run_keeps_a_folder_with_only_a_hand_made_marker(w, capsys):
    (w / "hm").mkdir()
    (w / "hm" / ".aimmcal-output").write_text("")
    before = _snapshot(w)
    code, err, _ = cli(["run", "--out", "hm", "--no-db"], capsys)
    refused(code, err, r"hm: its \.aimmcal-output marker is not aimmcal's")
    assert _snapshot(w) == before


def test_f1_calibrate_out_with_a_folder_in_the_way_moves_nothing_in(w, capsys):
    (w / "cal" / "errors.png").mkdir(parents=True)
    before = _snapshot(w)
    code, err, _ = cli(["calibrate", "--robot", "kuka-kr500", "--data", "m.csv", "--out", "cal"], capsys)
    refused(code, err, r"^aimmcal: error: cal/errors\.png: is a folder")
    assert ".aimmcal-partial" not in err
    assert _snapshot(w) == before


def test_f1_sigterm_during_run_records_the_failure_and_leaves_no_staging(w, capsys, monkeypatch):
    """SIGTERM while the outputs are written (in the output stage, staging folder present): exit 1,
    a failed run in the store, no ``.o.partial-*`` folder, no ``o``."""
    from aimmcal.io.store import RunStore
    from aimmcal.report import outputs

    real = outputs.write_outputs
    seen = {}

    def terminated(run, scores, doc, staging, **kw):
        seen["staging"] = Path(staging)
        assert Path(staging).is_dir()
        os.kill(os.getpid(), signal.SIGTERM)
        return real(run, scores, doc, staging, **kw)  # not reached: the handler raises

    monkeypatch.setattr(outputs, "write_outputs", terminated)
    with RunStore(w / "runs.sqlite", create=False) as s:
        n = len(s.list_runs())
    code, err, _ = cli(["run", "--out", "o", "--db", "runs.sqlite"], capsys)
    assert code == 1 and err.strip().splitlines()[-1] == "aimmcal: terminated (SIGTERM)"
    assert "staging" in seen and not seen["staging"].exists()
    assert not [p.name for p in w.iterdir() if ".partial-" in p.name or p.name == "o"]
    with RunStore(w / "runs.sqlite", create=False) as s:
        runs = s.list_runs()
    assert len(runs) == n + 1 and max(runs, key=lambda r: r.id).status == "failed"
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # the handler is the command's only


def test_f1_sigterm_in_a_child_process_is_like_ctrl_c(w):
    """The real signal from outside, to a real process (the CLI as a user runs it)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path), OPENBLAS_NUM_THREADS="1")
    code = (
        "import os, signal, sys\n"
        "from aimmcal.simulation import twin\n"
        "real = twin.DigitalTwin.__init__\n"
        "def init(self, *a, **k):\n"
        "    os.kill(os.getpid(), signal.SIGTERM)\n"
        "    return real(self, *a, **k)\n"
        "twin.DigitalTwin.__init__ = init\n"
        "from aimmcal.cli import main\n"
        "sys.exit(main(['run', '--out', 'o', '--db', 'runs.sqlite']))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=w, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stderr
    assert r.stderr.strip().splitlines()[-1] == "aimmcal: terminated (SIGTERM)" and "Traceback" not in r.stderr
    assert not [p.name for p in w.iterdir() if ".partial-" in p.name or p.name == "o"]
    from aimmcal.io.store import RunStore

    with RunStore(w / "runs.sqlite", create=False) as s:
        assert max(s.list_runs(), key=lambda r: r.id).status == "failed"


def test_f1_second_run_into_a_symlinked_out_and_show_html_of_the_first(w, capsys):
    """Run 2 and 3 into one folder (the second through a symbolic link to it): the link stays, no
    ``.o.old-*`` is left; ``show 2 --html`` embeds none of run 3's figures under run 2's header."""
    code, err, _ = cli(["run", "--out", "o", "--db", "runs.sqlite"], capsys)
    assert code == 0, err
    (w / "olink").symlink_to("o")
    code, err, _ = cli(["run", "--out", "olink", "--db", "runs.sqlite", "--seed", "1"], capsys)
    assert code == 0, err
    assert (w / "olink").is_symlink() and os.readlink(w / "olink") == "o"
    assert sorted(p.name for p in w.iterdir() if p.name.startswith(".")) == []
    import base64

    third = {base64.b64encode(p.read_bytes()).decode()[:200] for p in (w / "o").glob("*.png")}
    assert third
    code, err, out = cli(["show", "2", "--db", "runs.sqlite", "--html", "r2.html"], capsys)
    assert code == 0, err
    assert "replaced by a later run" in out
    html = (w / "r2.html").read_text()
    assert not [b for b in third if b in html]


# ------------------------------------------------------------------ finding 4: tracebacks
def _loop(w: Path) -> str:
    (w / "loop1").symlink_to("loop2")
    (w / "loop2").symlink_to("loop1")
    return "loop1"


FS_ERRORS = [
    (["calibrate", "--robot", "kuka-kr500", "--data", "LOOP"], r"loop1: cannot be used: Too many levels of symbolic links"),
    (["monitor", "--checks", "LOOP", "--robot", "kuka-kr500", "--no-db"], r"loop1: cannot be used: Too many levels"),
    (
        ["design", "--robot", "kuka-kr500", "--poses", "5", "--criterion", "I", "--task", "LOOP", "--out", "p.csv"],
        r"loop1: cannot be used: Too many levels",
    ),
    (["study", "LOOP", "--workers", "1"], r"loop1: cannot be used: Too many levels"),
    (["calibrate", "--robot", "kuka-kr500", "--data", "a" * 300 + ".csv"], r"a{300}\.csv: cannot be used: File name too long"),
    (["calibrate", "--robot", "kuka-kr500", "--data", "afile/m.csv"], r"afile/m\.csv: cannot be used: Not a directory"),
    (["calibrate", "--robot", "kuka-kr500", "--data", "sock"], r"sock: is a socket, expected a regular file"),
    (["workshop", "--write", "afile/x"], r"afile/x: cannot be used: Not a directory"),
    (["run", "--out", "dang", "--no-db"], r"dang: is a dangling symbolic link"),
    (["calibrate", "--robot", "kuka-kr500", "--data", "m.csv", "--json", "a" * 300 + ".json"], r"File name too long"),
]


@pytest.mark.parametrize("argv, match", FS_ERRORS, ids=[f"{a[0]} {i}" for i, (a, _) in enumerate(FS_ERRORS)])
def test_f4_file_system_errors_are_one_line(w, capsys, argv, match):
    loop = _loop(w)
    (w / "afile").write_text("x\n")
    (w / "dang").symlink_to("nowhere")
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(w / "sock"))
    try:
        before = _snapshot(w)
        code, err, _ = cli([loop if a == "LOOP" else a for a in argv], capsys)
    finally:
        sock.close()
    refused(code, err, match)
    assert _snapshot(w) == before


def test_f4_loop_as_a_device_file(w, hostile_ctx, capsys):
    d = w / "devices"
    shutil.copytree(hostile_ctx.devices, d)
    (d / "tracker_distances.csv").unlink()
    (d / "tracker_distances.csv").symlink_to("tracker_distances.csv")
    code, err, _ = cli(["process", str(d)], capsys)
    refused(code, err, r"tracker_distances\.csv.*(Too many levels of symbolic links|symbolic link)")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder")
def test_f4_workshop_write_into_a_read_only_folder(w, capsys):
    (w / "ro").mkdir()
    os.chmod(w / "ro", 0o555)
    try:
        code, err, _ = cli(["workshop", "--write", "ro/x.yaml"], capsys)
    finally:
        os.chmod(w / "ro", 0o755)
    refused(code, err, r"ro/x\.yaml.*[Pp]ermission denied")


@pytest.mark.parametrize(
    "argv, named",
    [
        (["calibrate", "--robot", "kuka-kr500", "--data", "m.csv", "--json", "c.json"], "c.json"),
        (["calibrate", "--robot", "kuka-kr500", "--data", "m.csv", "--out", "cal"], "cal"),
        (
            [
                "simulate",
                "--robot",
                "kuka-kr500",
                "--truth",
                "paper",
                "--poses",
                "5",
                "--noise-mm",
                "0.1",
                "--seed",
                "1",
                "--out",
                "s.csv",
            ],
            "s.csv",
        ),
    ],
)
def test_f4_full_disk_is_one_line_naming_the_output_and_leaves_nothing(w, capsys, monkeypatch, argv, named):
    """ENOSPC when the data reach the disk (fsync): one line naming the user's output, no file."""

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    before = _snapshot(w)
    code, err, _ = cli(argv, capsys)
    refused(code, err, rf"^aimmcal: error: {re.escape(named)}(/[a-z_.]+)?: No space left on device$")
    assert _snapshot(w) == before


def test_f4_rich_markup_in_user_strings_is_printed_as_is(w, capsys):
    text = (w / "r.yaml").read_text()
    (w / "rb.yaml").write_text(re.sub(r"(?m)^name: .*$", 'name: "[/]"', text))
    code, err, out = cli(["calibrate", "--robot", "rb.yaml", "--data", "m.csv"], capsys)
    assert code == 0, err
    assert "Parameters of [/] from m.csv" in out
    from aimmcal.report.tables import console

    c = console()
    with c.capture() as cap:
        c.print("[bold]x workshop")
    assert cap.get().strip() == "[bold]x workshop"


def test_f4_ascii_console_encoding(w):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path), PYTHONIOENCODING="ascii", OPENBLAS_NUM_THREADS="1")
    r = subprocess.run(
        [*A, "calibrate", "--robot", "kuka-kr500", "--data", "m.csv"], cwd=w, env=env, capture_output=True, timeout=120
    )
    assert r.returncode == 0, r.stderr.decode(errors="replace")
    assert b"UnicodeEncodeError" not in r.stderr and b"parameter" in r.stdout


def test_f4_iso_cycle_count_1e30(w, capsys):
    lines = (w / "m.csv").read_text().splitlines()
    h = next(i for i, ln in enumerate(lines) if not ln.startswith("#"))
    rows = [lines[h] + ",pose,cycle"] + [ln + f",P{k % 5 + 1},{k // 5 + 1}" for k, ln in enumerate(lines[h + 1 :])]
    rows[1] = rows[1].rsplit(",", 1)[0] + ",1e30"
    (w / "iso.csv").write_text("\n".join(rows) + "\n")
    code, err, _ = cli(["iso9283", "--robot", "kuka-kr500", "--data", "iso.csv"], capsys)
    refused(code, err, r"iso\.csv:2: cycle must be an integer >= 1, got '1e30'")


# ------------------------------------------------------------------ finding 5: hangs
def test_f5_fifo_as_data_is_refused_without_opening_it(w, capsys):
    os.mkfifo(w / "fifo")

    def hang(*_):
        raise TimeoutError("blocked on the FIFO")

    old = signal.signal(signal.SIGALRM, hang)
    signal.alarm(30)
    try:
        code, err, _ = cli(["calibrate", "--robot", "kuka-kr500", "--data", "fifo"], capsys)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    refused(code, err, r"fifo: is a FIFO \(named pipe\), expected a regular file")


# ------------------------------------------------------------------ finding 6: late or misleading
LATE = [
    (["run", "--out", "", "--no-db"], r"'': is the current, home or root folder"),
    (["run", "--out", ".", "--no-db"], r"\.: is the current, home or root folder"),
    (["run", "--out", "o", "--no-db", "--plan", "designed", "--target-mm", "nan"], r"--target-mm: must be a finite number"),
    (["monitor", "--drift", "thermal", "--drift-k", "nan", "--no-db"], r"--drift-k: must be a finite number"),
    (["monitor", "--drift", "thermal", "--onset-h", "-1", "--no-db"], r"--onset-h: must be >= 0"),
    (["monitor", "--drift", "thermal", "--onset-h", "nan", "--no-db"], r"--onset-h: must be a finite number"),
    (["monitor", "--drift", "thermal", "--hours", "2", "--onset-h", "5", "--no-db"], r"--onset-h: .*--hours"),
    (
        ["monitor", "--checks", "c.csv", "--robot", "kuka-kr500", "--repeatability-urad", "nan", "--no-db"],
        r"--repeatability-urad: must be a finite number",
    ),
]


@pytest.mark.parametrize("argv, match", LATE, ids=[f"{a[0]} {i}" for i, (a, _) in enumerate(LATE)])
def test_f6_refused_up_front_naming_the_option(w, capsys, argv, match, monkeypatch):
    """Refused before any work: the twin is never built."""
    from aimmcal.simulation import twin

    def no_work(*a, **k):
        raise AssertionError("work started before the refusal")

    monkeypatch.setattr(twin.DigitalTwin, "__init__", no_work)
    (w / "c.csv").write_text("x\n")
    before = _snapshot(w)
    code, err, _ = cli(argv, capsys)
    refused(code, err, match)
    assert _snapshot(w) == before


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only file")
def test_f6_read_only_db_refused_up_front(w, capsys):
    os.chmod(w / "runs.sqlite", 0o444)
    code, err, _ = cli(["run", "--out", "o", "--db", "runs.sqlite"], capsys)
    refused(code, err, r"runs\.sqlite: run database cannot be written")


def test_f6_read_only_db_refused_up_front_as_root_too(w, capsys, monkeypatch):
    """The store probe is a real write (``open(..., "ab")``); a read-only file system is what root meets."""
    import builtins

    real_open = builtins.open

    def ro_open(file, mode="r", *a, **k):
        if str(file).endswith("runs.sqlite") and ("a" in mode or "w" in mode):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(file))
        return real_open(file, mode, *a, **k)

    monkeypatch.setattr(builtins, "open", ro_open)
    code, err, _ = cli(["run", "--out", "o", "--db", "runs.sqlite"], capsys)
    refused(code, err, r"runs\.sqlite: run database cannot be written: Read-only file system")
    assert not (w / "o").exists()


def test_f6_semicolon_csv_says_semicolon(w, capsys):
    text = (w / "m.csv").read_text()
    (w / "semi.csv").write_text("\n".join(ln if ln.startswith("#") else ln.replace(",", ";") for ln in text.splitlines()) + "\n")
    code, err, _ = cli(["calibrate", "--robot", "kuka-kr500", "--data", "semi.csv"], capsys)
    refused(code, err, r"semi\.csv:\d+: .*semicolon")


def test_f6_robot_angle_rad_holding_degrees(w, capsys):
    text = (w / "r.yaml").read_text()
    assert "angle: deg" in text
    (w / "rad.yaml").write_text(text.replace("angle: deg", "angle: rad"))
    code, err, _ = cli(["calibrate", "--robot", "rad.yaml", "--data", "m.csv"], capsys)
    refused(code, err, r"rad\.yaml:\d+: .*(degrees|angle: deg)")


# ------------------------------------------------------------------ finding 3: wrong results accepted
def _write_rows(path: Path, q_rad, p) -> None:
    import numpy as np

    with open(path, "w") as f:
        f.write("q1,q2,q3,q4,q5,q6,x,y,z\n")
        for a, b in zip(np.rad2deg(q_rad), p, strict=True):
            f.write(",".join(repr(float(v)) for v in (*a, *b)) + "\n")


def _truth_rows(q_rad, rng, noise=0.02):
    from aimmcal.kinematics.fk import tcp_position
    from aimmcal.kinematics.presets import kuka_kr500_paper_truth

    return tcp_position(kuka_kr500_paper_truth(), q_rad) + rng.normal(0, noise, (len(q_rad), 3))


def test_f3_sixty_copies_of_one_configuration_are_no_calibration(w, capsys, rng):
    import numpy as np

    lines = (w / "m.csv").read_text().splitlines()
    h = next(i for i, ln in enumerate(lines) if not ln.startswith("#"))
    (w / "dup.csv").write_text("\n".join([lines[h]] + [lines[h + 1]] * 60) + "\n")
    code, err, _ = cli(["calibrate", "--robot", "kuka-kr500", "--data", "dup.csv", "--out", "c1"], capsys)
    refused(code, err, r"dup\.csv: rows 2 and 3 have the same joint values \(duplicate pose\)")
    # the same configuration with 1e-4° of jitter on the joints (a controller's rounding)
    q = np.tile(np.deg2rad([10.0, 20.0, -30.0, 5.0, 30.0, 0.0]), (60, 1)) + np.deg2rad(rng.normal(0, 1e-4, (60, 6)))
    _write_rows(w / "jit.csv", q, _truth_rows(q, rng))
    code, err, _ = cli(["calibrate", "--robot", "kuka-kr500", "--data", "jit.csv", "--out", "c2"], capsys)
    refused(code, err, r"jit\.csv: degenerate design: the 45 calibration rows hold only 1 distinct configuration")
    # 40 configurations that move joint 1 only: rank 7 of 27
    q = np.tile(np.deg2rad([0.0, 20.0, -30.0, 5.0, 30.0, 0.0]), (40, 1))
    q[:, 0] = np.deg2rad(np.linspace(-60, 60, 40))
    _write_rows(w / "j1.csv", q, _truth_rows(q, rng))
    code, err, _ = cli(["calibrate", "--robot", "kuka-kr500", "--data", "j1.csv", "--out", "c3"], capsys)
    refused(
        code,
        err,
        r"j1\.csv: degenerate design: the calibration configurations determine only \d of the 27 "
        r"structurally identifiable",
    )
    assert not [p for p in w.iterdir() if p.name.startswith("c")]


def test_f3_readme_step5_identifiability_of_a_calibrated_model(w, capsys):
    """README quick start steps 3-5: the calibrated file loaded back identifies the same parameters,
    well conditioned (before: condition 2.6e6, ±5596 mm on joint2.d and joint3.d)."""
    import json

    assert (
        cli(
            [
                "simulate",
                "--robot",
                "kuka-kr500",
                "--truth",
                "paper",
                "--poses",
                "60",
                "--validation",
                "40",
                "--noise-mm",
                "0.05",
                "--seed",
                "1",
                "--out",
                "m5.csv",
            ],
            capsys,
        )[0]
        == 0
    )
    assert (
        cli(["calibrate", "--robot", "kuka-kr500", "--data", "m5.csv", "--out", "cal", "--json", "cal/result.json"], capsys)[0] == 0
    )
    code, err, _ = cli(["calibrate", "--robot", "cal/calibrated_robot.yaml", "--data", "m5.csv", "--json", "r5.json"], capsys)
    assert code == 0, err
    first, again = json.loads((w / "cal" / "result.json").read_text()), json.loads((w / "r5.json").read_text())
    assert again["rank"] == first["rank"] == 27
    assert sorted(again["fixed"]) == sorted(first["fixed"])
    assert 1.0 < again["condition_number"] < 100.0, again["condition_number"]
    stds = [p["std"] for p in again["parameters"] if p["std"] is not None]
    assert stds and max(stds) < 0.1, max(stds)  # mm or deg: nothing near ±5596


def test_f3_monitor_drift_k_1e6_refused(w, capsys):
    code, err, _ = cli(["monitor", "--drift", "thermal", "--drift-k", "1e6", "--no-db"], capsys)
    refused(code, err, r"--drift-k: must be <= 50 K, got 1e6")


def test_f3_uncertainty_map_task_outside_the_joint_limits(w, capsys):
    (w / "t170.csv").write_text("q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n10,20,-30,5,30,0\n10,170,-30,5,30,0\n")
    code, err, _ = cli(["uncertainty-map", "--robot", "kuka-kr500", "--data", "m.csv", "--task", "t170.csv"], capsys)
    refused(code, err, r"t170\.csv:3: q2_deg = 170 is outside the joint limits \[-40, 110\] of robot 'kuka-kr500'")
    code, err, _ = cli(
        ["design", "--robot", "kuka-kr500", "--poses", "5", "--criterion", "I", "--task", "t170.csv", "--out", "p.csv"], capsys
    )
    refused(code, err, r"t170\.csv:3: q2_deg = 170 is outside the joint limits")


@pytest.mark.parametrize(
    "tagged, shown",
    [("name: !!binary aGVsbG8=", "!!binary"), ("description: !!set {a, b}", "!!set"), ("name: !custom x", "!custom")],
)
def test_f3_yaml_tags_in_a_robot_file_refused(w, capsys, tagged, shown):
    text = (w / "r.yaml").read_text()
    key = tagged.split(":")[0]
    body = re.sub(rf"(?m)^{key}: .*$\n?", "", text)
    (w / "tag.yaml").write_text(body.replace("format:", f"{tagged}\nformat:", 1))
    code, err, _ = cli(["calibrate", "--robot", "tag.yaml", "--data", "m.csv"], capsys)
    refused(code, err, rf"tag\.yaml:\d+: .*the tag {shown} is not allowed")


def test_f3_duplicated_check_rows_refused(tmp_path):
    from aimmcal.errors import DataError
    from aimmcal.io.checks import read_checks
    from aimmcal.kinematics.presets import kuka_kr500

    head = "time_h,station,q1,q2,q3,q4,q5,q6,x,y,z,sigma_mm\n"
    row = "0.25,BS3,10.0,20.0,-30.0,0.0,45.0,0.0,3512.1,4870.3,1650.2,0.02\n"
    other = "0.25,BS7,-35.0,60.0,-50.0,10.0,40.0,-5.0,2987.6,5120.9,980.4,0.02\n"
    p = tmp_path / "c.csv"
    p.write_text(head + row + other)
    assert len(read_checks(p, kuka_kr500())) == 1
    p.write_text(head + row + other + row)
    with pytest.raises(
        DataError,
        match=r"c\.csv:4: station 'BS3' at time_h 0\.25 in the same configuration is given "
        r"twice \(first on line 2\)",
    ):
        read_checks(p, kuka_kr500())


def test_f3_a_1_mm_hall_with_every_device_outside_it(w, capsys, monkeypatch):
    from aimmcal.simulation import twin

    def no_work(*a, **k):
        raise AssertionError("work started before the refusal")

    monkeypatch.setattr(twin.DigitalTwin, "__init__", no_work)
    assert cli(["workshop", "--write", "ws.yaml"], capsys)[0] == 0
    text = (w / "ws.yaml").read_text()
    assert "size: [10000.0, 10000.0, 10000.0]" in text
    (w / "ws1.yaml").write_text(text.replace("size: [10000.0, 10000.0, 10000.0]", "size: [1.0, 1.0, 1.0]"))
    code, err, _ = cli(["run", "ws1.yaml", "--out", "o", "--no-db"], capsys)
    refused(
        code,
        err,
        r"ws1\.yaml:\d+: hall\.size: stations\[0\] BS1 at \[.*\] mm is outside the hall "
        r"\[0, 1\] × \[0, 1\] × \[0, 1\] mm",
    )
    assert not (w / "o").exists()


def test_f3_one_laser_reading_5_mm_off_is_excluded_and_reported(w, hostile_ctx, capsys):
    """``process`` with one displacement reading 5 mm off: the set is excluded and named (σ0 of the
    sphere layout), the fit is the one without it (before: residual max 1.67 mm, rank 29 of 32)."""
    import json

    clean, bad = w / "clean", w / "bad"
    shutil.copytree(hostile_ctx.devices, clean)
    shutil.copytree(hostile_ctx.devices, bad)
    lines = (bad / "station_readings.csv").read_text().splitlines()
    head = lines[0].split(",")
    k = next(i for i in range(1, len(lines)) if lines[i].split(",")[head.index("status")] == "ok")
    cells = lines[k].split(",")
    cells[head.index("distance_mm")] = repr(float(cells[head.index("distance_mm")]) + 5.0)
    lines[k] = ",".join(cells)
    (bad / "station_readings.csv").write_text("\n".join(lines) + "\n")
    assert cli(["process", str(clean), "--json", "clean.json"], capsys)[0] == 0
    code, err, _ = cli(["process", str(bad), "--json", "bad.json"], capsys)
    assert code == 0, err
    a, b = json.loads((w / "clean.json").read_text()), json.loads((w / "bad.json").read_text())
    assert b["rank"] == a["rank"]
    assert b["residual"]["max_mm"] < 2 * a["residual"]["max_mm"] + 0.05
    gross = [n for n in b["not_measurable"] if "gross reading error" in n]
    assert len(gross) == 1 and not [n for n in a["not_measurable"] if "gross" in n]
    assert re.search(r"warning: \S+ turn \d: gross reading error: .*σ0 = \d+", err)


def test_f6_device_joints_in_radians_refused_up_front(w, hostile_ctx, capsys, monkeypatch):
    import math

    from aimmcal.workflow import online

    def no_work(*a, **k):
        raise AssertionError("the procedure started before the refusal")

    monkeypatch.setattr(online, "run_procedure", no_work)
    d = w / "devices"
    shutil.copytree(hostile_ctx.devices, d)
    lines = (d / "station_poses.csv").read_text().splitlines()
    rows = [lines[0]] + [
        ",".join(c[:4] + [repr(math.radians(float(v))) for v in c[4:]]) for c in (ln.split(",") for ln in lines[1:] if ln.strip())
    ]
    (d / "station_poses.csv").write_text("\n".join(rows) + "\n")
    code, err, _ = cli(["process", str(d)], capsys)
    refused(
        code,
        err,
        r"station_poses\.csv: every joint angle of the \d+ rows is within ±6\.28: the q\*_deg columns look "
        r"like radians",
    )


# ------------------------------------------------------------------ finding 7: smaller
def test_f7_piped_progress_prints_a_stage_once(capsys):
    import io

    from aimmcal.cli._progress import LineProgress, stage_progress

    s = io.StringIO()
    progress = stage_progress(LineProgress(s))
    progress("scoring: the held-out task poses", 0.0)
    progress("scoring: the held-out task poses", 1.0)
    progress("outputs: report, figures", 0.0)
    progress("outputs: written to o", 1.0)
    assert s.getvalue() == "scoring: the held-out task poses …\noutputs: report, figures …\noutputs: written to o: done\n"


def test_f7_method_paper_without_orientations_says_so(w, capsys):
    code, err, _ = cli(["calibrate", "--robot", "kuka-kr500", "--data", "m.csv", "--method", "paper"], capsys)
    assert code == 0, err
    assert "warning: --method paper without orientation columns (r11..r33): stage 1 is the position fit" in err


def test_f7_fixed_reasons_name_options_not_api(rng):
    """The report's "fixed — why" column: the option to pass, not the library call."""
    from aimmcal.identification.identifiability import analyze_identifiability
    from aimmcal.kinematics.compliance import LoadModel
    from aimmcal.kinematics.presets import kuka_kr500
    from aimmcal.kinematics.sampling import sample_configurations

    model = kuka_kr500().with_load(LoadModel(), reference=kuka_kr500())
    rep = analyze_identifiability(model, sample_configurations(model, 30, rng))
    assert rep.reason("joint3.c") == "joint compliance: not asked for (--compliance)"
    assert not [f.reason for f in rep.fixed if "identify_joint(" in f.reason]


def test_f7_calibrate_validation_fraction_has_help(capsys):
    code, _, out = cli(["calibrate", "--help"], capsys)
    assert code == 0
    assert re.search(r"--validation-fraction\s+FLOAT\s+Share of the rows held out", out)


def test_f7_guidance_says_what_runs_off_a_terminal(w, capsys):
    code, err, _ = cli(["experiment", "guidance", "--trials", "3", "--render-trials", "0"], capsys)
    assert code == 0, err
    assert err.splitlines()[0] == "guidance: 3 trials (0 rendered) …"


def test_f7_one_run_per_cell_study_shows_no_spread_and_one_worker(w, capsys):
    code, err, out = cli(["study", "--preset", "paper-noise", "--runs", "2", "--workers", "1", "--no-db"], capsys)
    assert code == 0, err
    rows = [ln for ln in out.splitlines() if ln.startswith("│") and "random" in ln]
    assert len(rows) == 2 and all(ln.split("│")[7].strip() == "—" for ln in rows)  # the "± std" column
    assert "0.0000" not in "".join(ln.split("│")[7] for ln in rows)
    assert "engine in-process, 1 worker;" in out
