"""Measurement CSV files: joint angles and the measured TCP in the world.

Format (see ``docs/formats.md``)::

    # any comment lines first
    q1,q2,q3,q4,q5,q6,x,y,z,split
    10.0,-20.0,30.0,0.0,45.0,0.0,3512.1,4870.3,1650.2,calibration

* ``q1..qn``: joint values in **degrees** (mm for prismatic joints), one column per joint;
* ``x, y, z``: measured TCP position in the **world frame, mm**;
* ``split`` (optional): ``calibration`` or ``validation``;
* ``sigma_mm`` (optional): standard uncertainty per axis of that row's position (mm);
* ``target`` (optional): id of the point measured in that row, one of the robot's ``tools:``
  (empty = the TCP ``tool:``);
* ``r11 … r33`` (optional, all nine or none): the measured TCP orientation in the world as a
  rotation matrix, row-major (``r12`` is row 1, column 2). Each row must be orthonormal with
  determinant +1 (to 1e-6); the paper's method uses them for its AX=YB stage.

Unit-bearing names are accepted and converted: ``q1_deg``/``q1_rad`` (``q1_mm``/``q1_m`` for a
prismatic joint) and ``x_mm``/``x_m`` (likewise ``y``, ``z``); plain names keep meaning degrees
and mm. Column order is free; unknown columns are an error (so a typo is not silently ignored).
A UTF-8 BOM (Excel's "CSV UTF-8") is accepted. Values beyond :data:`~aimmcal.io.values.MAX_ABS_MM` (positions),
:data:`~aimmcal.io.values.MAX_ABS_DEG` (joint angles) or outside
:data:`~aimmcal.io.values.SIGMA_RANGE_MM` are errors, and the file
size is bounded (:mod:`aimmcal.io.text`). Errors name the file and its line number.
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass, field

import numpy as np

from aimmcal.errors import DataError
from aimmcal.identification.data import Measurements
from aimmcal.io.atomic import atomic_write_text
from aimmcal.io.point_table import ROTATION_COLUMNS, PointTable, Shape, joint_scale, read_point_table
from aimmcal.io.values import SIGMA_RANGE_MM
from aimmcal.kinematics.model import KinematicModel
from aimmcal.transforms import rotation_defects

SPLITS = ("calibration", "validation")
ORTHONORMAL_TOL = 1e-6


@dataclass(frozen=True, eq=False)
class MeasurementFile:
    """A loaded measurement CSV: the data and, if present, each row's split."""

    measurements: Measurements
    split: np.ndarray | None  # (N,) array of "calibration"/"validation" or None
    path: str
    extra: dict[str, np.ndarray] = field(default_factory=dict)  # (N,) str arrays of the asked-for extra columns


def _shape(extra_columns: tuple[str, ...]) -> Shape:
    more = "".join(f", {c}" for c in extra_columns)
    return Shape(
        texts=extra_columns,
        optional_texts=("split", "target"),
        rotations=True,
        hint="q1..q{n}, x, y, z, split, sigma_mm, target, r11..r33" + more,
    )


def read_measurements(
    path: str | os.PathLike[str], model: KinematicModel, *, extra_columns: tuple[str, ...] = ()
) -> MeasurementFile:
    """Read and validate a measurement CSV for ``model`` (:func:`aimmcal.io.point_table.read_point_table`).

    ``extra_columns`` are further required columns a command reads itself (e.g. ISO 9283's
    ``pose`` and ``cycle``); their stripped cells come back as strings in ``extra``.

    Raises
    ------
    DataError
        Missing file, missing/unknown/duplicate columns, wrong joint count, a non-numeric,
        NaN or infinite cell, an invalid split value, or no data rows — naming file and line.
    """
    table = read_point_table(path, model, _shape(tuple(extra_columns)))
    return _finish(table, tuple(extra_columns), model)


def _splits(table: PointTable) -> np.ndarray | None:
    if "split" not in table.text:
        return None
    split = np.char.lower(table.text["split"])
    bad = ~np.isin(split, SPLITS)
    if bad.any():
        i = int(np.argmax(bad))
        raise DataError(f"split must be one of {SPLITS}, got {split[i]!r}", source=f"{table.source}:{table.rows[i]}")
    return split


def _rotations(table: PointTable) -> np.ndarray | None:
    if not table.has("r11"):
        return None
    R = table.block(ROTATION_COLUMNS).reshape(-1, 3, 3)
    ortho, det = rotation_defects(R)
    bad = (ortho > ORTHONORMAL_TOL) | (np.abs(det - 1) > ORTHONORMAL_TOL)
    if bad.any():
        i = int(np.argmax(bad))
        raise DataError(
            f"rotation r11..r33 is not orthonormal with det +1 (|RᵀR − I| = {ortho[i]:.2e}, det = {det[i]:.6f}, "
            f"tolerance {ORTHONORMAL_TOL:g})",
            source=f"{table.source}:{table.rows[i]}",
        )
    return R


def check_sigma(table: PointTable) -> np.ndarray | None:
    """The ``sigma_mm`` column (mm), each at least the documented minimum; None without it."""
    if not table.has("sigma_mm"):
        return None
    sigma = table.number("sigma_mm")
    if (sigma < SIGMA_RANGE_MM[0]).any():
        raise DataError(
            f"column 'sigma_mm' must be >= {SIGMA_RANGE_MM[0]:g} mm",
            source=f"{table.source}:{table.rows[int(np.argmax(sigma < SIGMA_RANGE_MM[0]))]}",
        )
    return sigma


def _finish(table: PointTable, extra_columns: tuple[str, ...], model: KinematicModel) -> MeasurementFile:
    """Checks across rows and the result."""
    n = model.n_joints
    q = table.values[:, :n] * joint_scale(model)
    split = _splits(table)
    R = _rotations(table)
    sigma = check_sigma(table)
    target = None
    if "target" in table.text:
        target = table.text["target"]
        model.target_codes(target, source=table.source, rows=table.rows)  # unknown id -> DataError naming file:line
    m = Measurements(
        q=q, p_world=table.values[:, n : n + 3], R_world=R, sigma_mm=sigma, rows=table.rows, source=table.source, target=target
    )
    return MeasurementFile(m, split, table.source, {c: table.text[c] for c in extra_columns})


def write_measurements(
    path: str | os.PathLike[str],
    model: KinematicModel,
    data: Measurements,
    *,
    split: np.ndarray | None = None,
    comment: str | None = None,
) -> None:
    """Write a measurement CSV (degrees, mm) atomically; :func:`read_measurements` reads it back."""
    scale = joint_scale(model)
    n = model.n_joints
    out = io.StringIO()
    out.write("# aimmcal measurements: q1..qn in degrees (mm for prismatic joints), x, y, z in mm (world frame)\n")
    if comment:
        for line in comment.splitlines():
            out.write(f"# {line}\n")
    header = [f"q{j}" for j in range(1, n + 1)] + ["x", "y", "z"]
    if data.sigma_mm is not None:
        header.append("sigma_mm")
    if data.R_world is not None:
        header.extend(ROTATION_COLUMNS)
    if split is not None:
        header.append("split")
    if data.target is not None:
        header.append("target")
    w = csv.writer(out, lineterminator="\n")
    w.writerow(header)
    for i in range(len(data)):
        row = [repr(float(v)) for v in data.q[i] / scale] + [repr(float(v)) for v in data.p_world[i]]
        if data.sigma_mm is not None:
            row.append(repr(float(data.sigma_mm[i])))
        if data.R_world is not None:
            row.extend(repr(float(v)) for v in data.R_world[i].ravel())
        if split is not None:
            row.append(str(split[i]))
        if data.target is not None:
            row.append(str(data.target[i]))
        w.writerow(row)
    atomic_write_text(path, out.getvalue())
