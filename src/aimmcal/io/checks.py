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
  ``cxx_mm2, cxy_mm2, cxz_mm2, cyy_mm2, cyz_mm2, czz_mm2`` (mm², positive definite; the unsuffixed
  ``cxx … czz`` of older files are read as the same columns): the *measurement's* uncertainty;
  the arm's repeatability is added by the monitor.

Comment lines (``#``) and blank lines are skipped; unknown columns are an error; errors name the
file and the line. Size limits as for every CSV (:mod:`aimmcal.io.text`).
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Sequence

import numpy as np

from aimmcal.errors import DataError
from aimmcal.identification.data import Measurements
from aimmcal.io.atomic import atomic_write_text
from aimmcal.io.formats import COVARIANCE_COLUMNS
from aimmcal.io.measurements import check_sigma
from aimmcal.io.point_table import PointTable, Shape, joint_scale, read_point_table
from aimmcal.kinematics.model import KinematicModel
from aimmcal.transforms import Array

_SYM = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
MAX_HOURS = 1e5


_SHAPE = Shape(
    numbers=("time_h",),
    texts=("station",),
    covariance=True,
    limits={"time_h": MAX_HOURS},
    hint="time_h, station, q1..q{n}, x, y, z and sigma_mm or " + ", ".join(COVARIANCE_COLUMNS),
)


def read_checks(path: str | os.PathLike[str], model: KinematicModel) -> list[tuple[float, tuple[str, ...], Measurements]]:
    """The checks of a check file for ``model``: ``(time_h, stations, Measurements)`` in time order.

    Each check's ``Measurements`` has the block-diagonal measurement covariance
    (``covariance_mm2``; from ``sigma_mm`` or the covariance cells) and its file lines as ``rows``.
    The file is read by :func:`aimmcal.io.point_table.read_point_table`.

    Raises
    ------
    DataError
        Missing/unknown/duplicate columns, wrong joint count, both or neither of ``sigma_mm`` and
        the covariance cells, a cell that is not a finite number or beyond its limit, a covariance
        that is not positive definite, ``time_h`` negative or decreasing, no data rows — naming the
        file and line.
    """
    table = read_point_table(path, model, _SHAPE)
    _check_rows(table, model.n_joints)
    check_sigma(table)
    cov = table.covariance()
    bad = np.linalg.eigvalsh(cov)[:, 0] <= 0
    if bad.any():
        raise DataError("covariance cxx..czz is not positive definite", source=f"{table.source}:{table.rows[int(np.argmax(bad))]}")
    return _group(table, model, cov)


def _check_rows(table: PointTable, n: int) -> None:
    """``time_h`` ≥ 0 and never decreasing, ``station`` given, no row repeated (file order)."""
    t = table.number("time_h")
    back = (t < 0) | (t < np.maximum.accumulate(np.concatenate([[0.0], t[:-1]])))
    empty = table.text["station"] == ""
    q = table.values[:, :n]
    seen: dict[tuple, int] = {}
    for i in range(len(t)):  # first error in file order, as a reader of the file meets it
        where = f"{table.source}:{table.rows[i]}"
        if back[i]:
            raise DataError(f"time_h must be >= 0 and never decrease, got {t[i]:g}", source=where)
        if empty[i]:
            raise DataError("column 'station': empty", source=where)
        key = (t[i], table.text["station"][i], *q[i])
        if key in seen:  # a copied row would count one measurement twice in the drift test
            raise DataError(
                f"station {str(table.text['station'][i])!r} at time_h {t[i]:g} in the same configuration is given twice "
                f"(first on line {seen[key]})",
                source=where,
            )
        seen[key] = int(table.rows[i])


def _group(table: PointTable, model: KinematicModel, cov: np.ndarray) -> list:
    """The rows grouped by ``time_h`` (one check each, in time order) with their block-diagonal covariance."""
    n = model.n_joints
    q = table.values[:, :n] * joint_scale(model)
    p = table.values[:, n : n + 3]
    times = table.number("time_h")
    stations = table.text["station"]
    out = []
    for t in dict.fromkeys(times.tolist()):  # checks in time order
        idx = np.flatnonzero(times == t)
        C = np.zeros((3 * idx.size, 3 * idx.size))
        C.reshape(idx.size, 3, idx.size, 3)[np.arange(idx.size), :, np.arange(idx.size), :] = cov[idx]
        m = Measurements(
            q=q[idx],
            p_world=p[idx],
            sigma_mm=np.sqrt(np.trace(cov[idx], axis1=1, axis2=2) / 3.0),
            rows=table.rows[idx],
            source=table.source,
            covariance_mm2=C,
        )
        out.append((float(t), tuple(str(stations[i]) for i in idx), m))
    return out


def write_checks(
    path: str | os.PathLike[str], checks: Sequence[tuple[float, Sequence[str], Array, Array, Array]], model: KinematicModel
) -> None:
    """Write checks ``(time_h, stations, q (n, joints) rad, p (n, 3) mm, covariance (n, 3, 3) mm²)``."""
    n = model.n_joints
    sc = joint_scale(model)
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
