"""The streaming measurement reader gives what the whole-file reader gives: values, rows, messages.

The whole-file reader (csv module, one row at a time) is the reference: ``_read_plain`` is patched
to None to force it.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import aimmcal.io.measurements as mm
import aimmcal.io.point_table as pt
from aimmcal.errors import DataError
from aimmcal.io.text import IrregularText, iter_line_blocks
from aimmcal.kinematics import kuka_kr500

MODEL = kuka_kr500().with_targets({"A": (1.0, 2.0, 3.0)})


def whole_file(path, model, **kw):
    saved = pt._read_plain
    pt._read_plain = lambda *a, **k: None
    try:
        return mm.read_measurements(path, model, **kw)
    finally:
        pt._read_plain = saved


def outcome(reader, path, **kw):
    try:
        f = reader(path, MODEL, **kw)
    except DataError as exc:
        return ("error", str(exc))
    m = f.measurements
    return (
        "ok",
        m.q.tolist(),
        m.p_world.tolist(),
        m.rows.tolist(),
        None if m.sigma_mm is None else m.sigma_mm.tolist(),
        None if m.target is None else m.target.tolist(),
        None if f.split is None else f.split.tolist(),
        {k: v.tolist() for k, v in f.extra.items()},
    )


def table(rng, n, *, units, sigma, split, target, extra):
    header = [f"q{j}" + ("_rad" if units and j == 2 else "") for j in range(1, 7)] + ["x", "y", "z_m" if units else "z"]
    header += ["sigma_mm"] * sigma + ["split"] * split + ["target"] * target + ["pose"] * extra
    order = rng.permutation(len(header))
    rows = []
    for _ in range(n):
        r = [repr(float(v)) for v in rng.uniform(-100, 100, 6)] + [repr(float(v)) for v in rng.uniform(-3000, 3000, 3)]
        if units:
            r[1] = repr(float(rng.uniform(-1, 1)))
            r[8] = repr(float(rng.uniform(-2, 2)))
        r += [repr(float(rng.uniform(0.01, 1)))] * sigma + [str(rng.choice(["calibration", " Validation "]))] * split
        r += [str(rng.choice(["", "A", " A"]))] * target + [f"p{rng.integers(9)}"] * extra
        rows.append([r[i] for i in order])
    return [header[i] for i in order], rows


@settings(max_examples=60, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.booleans(),
    st.booleans(),
    st.booleans(),
    st.booleans(),
    st.booleans(),
    st.sampled_from(["\n", "\r\n"]),
    st.booleans(),
    st.sampled_from(["none", "blank", "comment", "cells", "bad", "quote", "cr", "nan", "limit", "split", "ragged"]),
)
def test_stream_equals_whole_file(tmp_path_factory, seed, units, sigma, split, target, extra, eol, bom, damage):
    rng = np.random.default_rng(seed)
    header, rows = table(rng, int(rng.integers(1, 40)), units=units, sigma=sigma, split=split, target=target, extra=extra)
    lines = ["# comment", ",".join(header)] + [",".join(r) for r in rows]
    k = int(rng.integers(2, len(lines) + 1))
    last, first_cell = lines[-1], lines[-1].split(",")[0]
    insert = {
        "blank": "  ",
        "comment": "  # note, with a comma",
        "cells": " , ,",
        "bad": last + "x",
        "quote": f'"{first_cell}"' + last[len(first_cell) :],
        "cr": last + "\r",
        "nan": last.replace(first_cell, "nan", 1),
        "limit": last.replace(first_cell, "1e12", 1),
        "split": last + ",extra",
        "ragged": ",".join(last.split(",")[:-1]),
    }.get(damage)
    if insert is not None:
        lines.insert(k, insert)
    path = tmp_path_factory.mktemp("stream") / "m.csv"
    path.write_bytes((("\ufeff" if bom else "") + eol.join(lines) + eol * int(rng.integers(0, 2))).encode())
    kw = {"extra_columns": ("pose",)} if extra else {}
    got = outcome(mm.read_measurements, path, **kw)
    assert got == outcome(whole_file, path, **kw)
    if damage in ("none", "blank", "comment", "cells", "quote"):
        assert got[0] == "ok", got


def test_plain_file_streams_in_blocks(tmp_path, rng):
    header, rows = table(rng, 300, units=True, sigma=True, split=True, target=True, extra=False)
    path = tmp_path / "m.csv"
    path.write_text("\n".join([",".join(header)] + [",".join(r) for r in rows]) + "\n")
    assert pt._read_plain(path, MODEL, str(path), mm._shape(())) is not None  # the streaming reader took it
    blocks = list(iter_line_blocks(path, max_bytes=10**8, block_bytes=1000))
    assert len(blocks) > 10
    assert [b[0] for b in blocks] == list(np.cumsum([1] + [len(b[1]) for b in blocks[:-1]]))
    assert sum((b[1] for b in blocks), []) == path.read_text().splitlines()
    assert outcome(mm.read_measurements, path) == outcome(whole_file, path)


@pytest.mark.parametrize("content", [b"a,b\n\x00\n", b"a,b\r1,2\n", b'"a",b\n', b"a\xff,b\n", b"a,b\n" * 100])
def test_irregular_files_are_left_to_the_whole_file_reader(tmp_path, content):
    path = tmp_path / "x.csv"
    path.write_bytes(content)
    with pytest.raises(IrregularText):
        list(iter_line_blocks(path, max_bytes=300 if len(content) > 300 else 10**6))


def test_stream_reports_the_whole_file_readers_error(tmp_path):
    path = tmp_path / "m.csv"
    path.write_text("q1,q2,q3,q4,q5,q6,x,y,z\n" + "1,2,3,4,5,6,7,8,9\n" * 5 + "1,2,3,4,5,6,7,8,zz\n")
    with pytest.raises(DataError, match=r"m.csv:7: column 'z': not a number: 'zz'"):
        mm.read_measurements(path, MODEL)
