"""The counts rule (issue 24, finding 2 and "Rules to build"): every count and duration option of
every command has a documented upper bound, checked when the command line is parsed (before any
work), refused with one line naming the option and its limit, exit 2."""

import re
from pathlib import Path

import click
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aimmcal.cli import _load_commands, main
from aimmcal.cli._app import cli
from aimmcal.cli._bounds import BOUNDS, SEED_MAX, Bound, _Bounded, bounded, bounds_markdown
from aimmcal.errors import DataError

DOCS = Path(__file__).resolve().parents[2] / "docs" / "safety.md"


def _commands():
    _load_commands()

    def walk(group, prefix):
        for name, c in group.commands.items():
            if isinstance(c, click.Group):
                yield from walk(c, [*prefix, name])
            else:
                yield " ".join([*prefix, name]), c

    return list(walk(cli, []))


def test_every_numeric_option_is_bounded():
    """A new command's numeric option without an upper limit fails here (docs/safety.md, wiring)."""
    loose = []
    for name, cmd in _commands():
        for p in cmd.params:
            t = p.type
            if isinstance(t, _Bounded):
                continue
            if isinstance(t, (click.types.IntParamType, click.types.FloatParamType)):
                if getattr(t, "min", None) is None or getattr(t, "max", None) is None:
                    loose.append(f"{name} {p.opts[0] if p.opts else p.name}")
    assert loose == []


def test_every_bound_is_used_by_its_command():
    used = {t.key for _, cmd in _commands() for t in (p.type for p in cmd.params) if isinstance(t, _Bounded)}
    assert used == set(BOUNDS)
    for name, cmd in _commands():  # the key names this command's option (or it is the shared seed bound)
        for p in cmd.params:
            if isinstance(p.type, _Bounded) and p.type.key != "--seed":
                assert p.type.key.startswith(name + " "), (name, p.type.key)
                assert p.type.key.split()[-1] in (*p.opts, p.metavar), (name, p.type.key)


def test_docs_table_is_the_bounds_table():
    assert bounds_markdown() in DOCS.read_text(encoding="utf-8")


@pytest.mark.parametrize("key", sorted(BOUNDS))
def test_bound_edges(key):
    """The limits themselves are accepted, one step beyond them refused naming the option."""
    b = BOUNDS[key]
    t = bounded(key)
    option = key.split()[-1]
    step = 1 if b.integer else max(1e-9, abs(b.high) * 1e-9)
    assert t.convert(str(b.high), None, None) == b.high
    with pytest.raises(DataError, match=rf"^{option}: must be <= .*\(limit: "):
        t.convert(str(b.high + step), None, None)
    if b.low_open:
        with pytest.raises(DataError, match=rf"^{option}: must be > "):
            t.convert(str(b.low), None, None)
    else:
        assert t.convert(str(b.low), None, None) == b.low
    with pytest.raises(DataError, match=rf"^{option}: must be >=? "):
        t.convert(str(b.low - (1 if b.integer else max(1.0, abs(b.low)))), None, None)
    if not b.integer:
        for bad in ("nan", "inf", "-inf"):
            with pytest.raises(DataError, match=rf"^{option}: must be a finite number"):
                t.convert(bad, None, None)
    else:
        with pytest.raises(DataError, match=rf"^{option}: must be an integer, got '1.5'"):
            t.convert("1.5", None, None)


def test_seed_bound_is_numpys():
    import numpy as np

    assert BOUNDS["--seed"] == Bound(0, SEED_MAX, why=BOUNDS["--seed"].why)
    np.random.default_rng(SEED_MAX)  # the largest accepted seed is a valid numpy seed


# The finding 2 (and the negative seeds of finding 4), each as written: refused before any
# work (the command body never runs: nothing is written), one line naming the option and its limit.
FINDING_2 = [
    (
        [
            "simulate",
            "--robot",
            "kuka-kr500",
            "--truth",
            "paper",
            "--poses",
            "10000000",
            "--noise-mm",
            "0.1",
            "--seed",
            "1",
            "--out",
            "OUT/m.csv",
        ],
        r"--poses: must be <= 1 000 000, got 10000000",
    ),
    (
        ["design", "--robot", "kuka-kr500", "--poses", "30", "--criterion", "D", "--candidates", "100000000", "--out", "OUT/p.csv"],
        r"--candidates: must be <= 200 000, got 100000000",
    ),
    (["experiment", "network", "--points", "1000000000", "--out", "OUT"], r"--points: must be <= 2 000, got 1000000000"),
    (["study", "--preset", "paper-noise", "--runs", "1000000000", "--out", "OUT"], r"--runs: must be <= 1 000 000, got 1000000000"),
    (["monitor", "--hours", "1e9", "--out", "OUT"], r"--hours: must be <= 168 h, got 1e9"),
    (["monitor", "--checks-per-hour", "1000000000", "--out", "OUT"], r"--checks-per-hour: must be <= 60, got 1000000000"),
    (["monitor", "--hours", "inf", "--out", "OUT"], r"--hours: must be a finite number, got 'inf'"),
    (["experiment", "base-station", "--trials", "1000000000", "--out", "OUT"], r"--trials: must be <= 100 000, got 1000000000"),
    (["experiment", "guidance", "--trials", "1000000000", "--out", "OUT"], r"--trials: must be <= 20 000, got 1000000000"),
    (
        ["run", "--uncertainty-map", "1000000000", "--out", "OUT", "--no-db"],
        r"--uncertainty-map: must be <= 10 000, got 1000000000",
    ),
    (["show", "1000000000000000000000000000000"], r"RUN: must be <= 9 223 372 036 854 775 807"),
]
NEGATIVE_SEED = [
    ["calibrate", "--robot", "kuka-kr500", "--data", "DATA", "--seed", "-1"],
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
        "-1",
        "--out",
        "OUT/m.csv",
    ],
    ["run", "--out", "OUT", "--no-db", "--seed", "-1"],
    ["design", "--robot", "kuka-kr500", "--poses", "5", "--criterion", "D", "--seed", "-1", "--out", "OUT/p.csv"],
    ["monitor", "--seed", "-1", "--out", "OUT"],
    ["uncertainty-map", "--robot", "kuka-kr500", "--data", "DATA", "--seed", "-1"],
    ["experiment", "paper", "--seed", "-1", "--out", "OUT"],
    ["experiment", "network", "--seed", "-1", "--out", "OUT"],
]


def _run(argv, tmp_path, capsys):
    data = tmp_path / "m.csv"
    data.write_text("q1,q2,q3,q4,q5,q6,x,y,z\n")
    argv = [a.replace("OUT", str(tmp_path / "out")).replace("DATA", str(data)) for a in argv]
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # refused before any work: nothing written
    return code, err


@pytest.mark.parametrize("argv, match", FINDING_2, ids=[" ".join(a[:3]) for a, _ in FINDING_2])
def test_finding2_unbounded_counts_refused_up_front(argv, match, tmp_path, capsys):
    code, err = _run(argv, tmp_path, capsys)
    assert code == 2
    assert err.startswith("aimmcal: error: ") and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert re.search(match, err), err


@pytest.mark.parametrize("argv", NEGATIVE_SEED, ids=[" ".join(a[:2]) for a in NEGATIVE_SEED])
def test_finding4_negative_seed_refused(argv, tmp_path, capsys):
    code, err = _run(argv, tmp_path, capsys)
    assert code == 2 and err.strip() == "aimmcal: error: --seed: must be >= 0, got -1"


@settings(max_examples=300, deadline=None)
@given(
    key=st.sampled_from(sorted(BOUNDS)),
    text=st.one_of(
        st.integers().map(str),
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.text(max_size=30),
        st.sampled_from(["1e309", "-0", "0x10", "1_000", " 5 ", "", "nan", "1e-400"]),
    ),
)
def test_any_option_text_is_a_value_in_range_or_one_line_naming_the_option(key, text):
    """Property (the fuzz part of the counts rule): whatever the user types, the value is in range
    (finite, integer where asked) or the refusal is a DataError naming the option."""
    b = BOUNDS[key]
    try:
        v = bounded(key).convert(text, None, None)
    except DataError as exc:
        assert str(exc).startswith(key.split()[-1] + ": must be ") and "\n" not in str(exc)
        return
    assert b.low <= v <= b.high and not (b.low_open and v == b.low)
    assert isinstance(v, int) if b.integer else (isinstance(v, float) and v == v and abs(v) != float("inf"))
