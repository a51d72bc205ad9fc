"""Recorded check files of ``aimmcal monitor --checks``: station measurements taken during a shift.

Format (``docs/formats.md``, section "Check files")::

    # aimmcal checks: time_h hours since the calibration, joints in degrees, world positions in mm
    time_h,station,q1,q2,q3,q4,q5,q6,x,y,z,sigma_mm
    0.25,S3,10.0,-20.0,30.0,0.0,45.0,0.0,3512.1,4870.3,1650.2,0.02

* ``time_h`` — hours since the calibration (≥ 0, never decreasing); rows with the same ``time_h``
  form one check;
* ``station`` — the base station that measured (a name, informational);
* ``q1..qn`` — joint values the controller reported, **degrees** (mm for prismatic joints);
* ``x, y, z`` — the measured TCP position in the **world, mm**;
* either ``sigma_mm`` (standard uncertainty per axis, mm) or the six covariance cells
  ``cxx, cxy, cxz, cyy, cyz, czz`` (mm², positive definite): the *measurement's* uncertainty; the
  arm's repeatability is added by the monitor.

Comment lines (``#``) and blank lines are skipped; unknown columns are an error; errors name the
file and the line. Size limits as for every CSV (:mod:`aimmcal.io.text`).
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from aimmcal.errors import DataError
from aimmcal.identification.data import Measurements
from aimmcal.io.atomic import atomic_write_text
from aimmcal.io.text import MAX_CSV_BYTES, check_delimiter, csv_lines, numeric_cells, read_text
from aimmcal.io.values import MAX_ABS_DEG, MAX_ABS_MM, SIGMA_RANGE_MM
from aimmcal.kinematics.model import KinematicModel
from aimmcal.transforms import Array

COVARIANCE_COLUMNS = ("cxx", "cxy", "cxz", "cyy", "cyz", "czz")
_SYM = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
MAX_HOURS = 1e5


def _scale(model: KinematicModel) -> np.ndarray:
    return np.array([math.pi / 180.0 if t == "revolute" else 1.0 for t in model.joint_types])


def read_checks(path: str | os.PathLike[str], model: KinematicModel) -> list[tuple[float, tuple[str, ...], Measurements]]:
    """The checks of a check file for ``model``: ``(time_h, stations, Measurements)`` in time order.

    Each check's ``Measurements`` has the block-diagonal measurement covariance
    (``covariance_mm2``; from ``sigma_mm`` or the covariance cells) and its file lines as ``rows``.

    Raises
    ------
    DataError
        Missing/unknown/duplicate columns, wrong joint count, both or neither of ``sigma_mm`` and
        the covariance cells, a cell that is not a finite number or beyond its limit, a covariance
        that is not positive definite, ``time_h`` negative or decreasing, no data rows — naming the
        file and line.
    """
    name = str(Path(path))
    lines = csv_lines(read_text(path, max_bytes=MAX_CSV_BYTES, what="CSV"), name)
    head = next((i for i, s in enumerate(lines) if s.strip() and not s.lstrip().startswith("#")), None)
    if head is None:
        raise DataError("no header line (expected time_h,station,q1..qn,x,y,z,sigma_mm)", source=name)
    try:
        return _parse(lines, head, model, name)
    except csv.Error as exc:
        raise DataError(f"malformed CSV ({exc})", source=name) from None


def _parse(lines: list[str], head: int, model: KinematicModel, name: str) -> list:
    reader = csv.reader(io.StringIO("\n".join(lines[head:])))
    header = [h.strip() for h in next(reader)]
    where = f"{name}:{head + 1}"
    check_delimiter(header, where)
    if len(set(header)) != len(header):
        raise DataError(f"duplicate column {next(h for h in header if header.count(h) > 1)!r}", source=where)
    n = model.n_joints
    joints = [f"q{j}" for j in range(1, n + 1)]
    base = ["time_h", "station", *joints, "x", "y", "z"]
    missing = [c for c in base if c not in header]
    if missing:
        raise DataError(f"missing column(s) {missing} (robot {model.name!r} has {n} joints)", source=where)
    unknown = [c for c in header if c not in (*base, "sigma_mm", *COVARIANCE_COLUMNS)]
    if unknown:
        raise DataError(
            f"unknown column(s) {unknown} (expected time_h, station, q1..q{n}, x, y, z and sigma_mm or "
            f"{', '.join(COVARIANCE_COLUMNS)})",
            source=where,
        )
    cov_cols = [c for c in COVARIANCE_COLUMNS if c in header]
    has_sigma = "sigma_mm" in header
    if has_sigma == bool(cov_cols) or (cov_cols and len(cov_cols) != 6):
        raise DataError("give either sigma_mm or all six covariance cells cxx, cxy, cxz, cyy, cyz, czz (mm²)", source=where)
    col = {h: i for i, h in enumerate(header)}
    numeric = ["time_h", *joints, "x", "y", "z", *(["sigma_mm"] if has_sigma else list(COVARIANCE_COLUMNS))]
    limit = dict.fromkeys(numeric, MAX_ABS_MM)
    limit.update({f"q{j + 1}": MAX_ABS_DEG for j, t in enumerate(model.joint_types) if t == "revolute"})
    limit["time_h"] = MAX_HOURS
    if has_sigma:
        limit["sigma_mm"] = SIGMA_RANGE_MM[1]
    values, stations, rows = [], [], []
    seen: dict[tuple, int] = {}
    for k, row in enumerate(reader):
        line = head + 2 + k
        if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
            continue
        if len(row) != len(header):
            raise DataError(f"{len(row)} cells, header has {len(header)}", source=f"{name}:{line}")
        vals = numeric_cells(row, col, numeric, limit, f"{name}:{line}")
        t = vals[0]
        if t < 0 or (values and t < values[-1][0]):
            raise DataError(f"time_h must be >= 0 and never decrease, got {t:g}", source=f"{name}:{line}")
        if has_sigma and vals[-1] < SIGMA_RANGE_MM[0]:
            raise DataError(f"column 'sigma_mm' must be >= {SIGMA_RANGE_MM[0]:g} mm", source=f"{name}:{line}")
        st = row[col["station"]].strip()
        if not st:
            raise DataError("column 'station': empty", source=f"{name}:{line}")
        key = (t, st, *vals[1 : n + 1])
        if key in seen:  # a copied row would count one measurement twice in the drift test
            raise DataError(
                f"station {st!r} at time_h {t:g} in the same configuration is given twice (first on line {seen[key]})",
                source=f"{name}:{line}",
            )
        seen[key] = line
        values.append(vals)
        stations.append(st)
        rows.append(line)
    if not values:
        raise DataError("no data rows", source=name)
    a = np.array(values)
    q = a[:, 1 : n + 1] * _scale(model)
    p = a[:, n + 1 : n + 4]
    if has_sigma:
        cov = a[:, -1, None, None] ** 2 * np.eye(3)
    else:
        cov = np.zeros((len(a), 3, 3))
        for c, (i, j) in zip(range(6), _SYM, strict=True):
            cov[:, i, j] = cov[:, j, i] = a[:, n + 4 + c]
        bad = np.linalg.eigvalsh(cov)[:, 0] <= 0
        if bad.any():
            raise DataError("covariance cxx..czz is not positive definite", source=f"{name}:{rows[int(np.argmax(bad))]}")
    out = []
    times = a[:, 0]
    rows_a = np.array(rows)
    for t in dict.fromkeys(times.tolist()):  # checks in time order
        idx = np.flatnonzero(times == t)
        C = np.zeros((3 * idx.size, 3 * idx.size))
        C.reshape(idx.size, 3, idx.size, 3)[np.arange(idx.size), :, np.arange(idx.size), :] = cov[idx]
        m = Measurements(
            q=q[idx],
            p_world=p[idx],
            sigma_mm=np.sqrt(np.trace(cov[idx], axis1=1, axis2=2) / 3.0),
            rows=rows_a[idx],
            source=name,
            covariance_mm2=C,
        )
        out.append((float(t), tuple(stations[i] for i in idx), m))
    return out


def write_checks(
    path: str | os.PathLike[str], checks: Sequence[tuple[float, Sequence[str], Array, Array, Array]], model: KinematicModel
) -> None:
    """Write checks ``(time_h, stations, q (n, joints) rad, p (n, 3) mm, covariance (n, 3, 3) mm²)``."""
    n = model.n_joints
    sc = _scale(model)
    out = io.StringIO()
    out.write(
        "# aimmcal checks: time_h hours since the calibration, joints in degrees (mm prismatic), "
        "world positions in mm, covariance in mm² (docs/formats.md)\n"
    )
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["time_h", "station", *(f"q{j}" for j in range(1, n + 1)), "x", "y", "z", *COVARIANCE_COLUMNS])
    for t, sts, q, p, C in checks:
        for s, qi, pi, Ci in zip(sts, np.asarray(q), np.asarray(p), np.asarray(C), strict=True):
            w.writerow(
                [
                    repr(float(t)),
                    s,
                    *(repr(float(v)) for v in qi / sc),
                    *(repr(float(v)) for v in pi),
                    *(repr(float(Ci[i, j])) for i, j in _SYM),
                ]
            )
    atomic_write_text(path, out.getvalue())
