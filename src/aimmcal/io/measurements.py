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
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from aimmcal.errors import DataError
from aimmcal.identification.data import Measurements
from aimmcal.io.atomic import atomic_write_text
from aimmcal.io.text import MAX_CSV_BYTES, IrregularText, check_delimiter, csv_lines, iter_line_blocks, numeric_cells, read_text
from aimmcal.io.values import MAX_ABS_DEG, MAX_ABS_MM, SIGMA_RANGE_MM
from aimmcal.kinematics.model import KinematicModel
from aimmcal.transforms import rotation_defects

SPLITS = ("calibration", "validation")
_LENGTH_UNITS = {"mm": 1.0, "m": 1000.0}
_ANGLE_UNITS = {"deg": math.pi / 180.0, "rad": 1.0}
ROTATION_COLUMNS = tuple(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))
ORTHONORMAL_TOL = 1e-6


@dataclass(frozen=True, eq=False)
class MeasurementFile:
    """A loaded measurement CSV: the data and, if present, each row's split."""

    measurements: Measurements
    split: np.ndarray | None  # (N,) array of "calibration"/"validation" or None
    path: str
    extra: dict[str, np.ndarray] = field(default_factory=dict)  # (N,) str arrays of the asked-for extra columns


def _joint_scale(model: KinematicModel) -> np.ndarray:
    return np.array([math.pi / 180.0 if t == "revolute" else 1.0 for t in model.joint_types])


def _unit_columns(header: list[str], model: KinematicModel, where: str) -> tuple[list[str], dict[str, float]]:
    """Plain column names for ``header`` and, for unit-bearing ones (``q1_rad``, ``x_m``), the
    factor to the file's plain unit (deg or mm for joints, mm for positions)."""
    plain, scale = [], {}
    for h in header:
        base, _, unit = h.rpartition("_")
        is_joint = base.startswith("q") and base[1:].isdigit()
        if not base or not (is_joint or base in ("x", "y", "z")):
            plain.append(h)
            continue
        j = int(base[1:]) - 1 if is_joint else -1
        prismatic = is_joint and 0 <= j < model.n_joints and model.joint_types[j] == "prismatic"
        units = _LENGTH_UNITS if (prismatic or not is_joint) else _ANGLE_UNITS
        if unit not in units:
            raise DataError(f"column {h!r}: unit {unit!r} is not one of {sorted(units)}", source=where)
        if base in plain:
            raise DataError(f"column {base!r} given twice (as {base!r} and {h!r})", source=where)
        # factor to the plain unit: degrees for revolute joints, mm otherwise
        scale[base] = units[unit] / (_ANGLE_UNITS["deg"] if units is _ANGLE_UNITS else 1.0)
        plain.append(base)
    return plain, scale


def read_measurements(
    path: str | os.PathLike[str], model: KinematicModel, *, extra_columns: tuple[str, ...] = ()
) -> MeasurementFile:
    """Read and validate a measurement CSV for ``model``.

    ``extra_columns`` are further required columns a command reads itself (e.g. ISO 9283's
    ``pose`` and ``cycle``); their stripped cells come back as strings in ``extra``.

    Raises
    ------
    DataError
        Missing file, missing/unknown/duplicate columns, wrong joint count, a non-numeric,
        NaN or infinite cell, an invalid split value, or no data rows — naming file and line.
    """
    p = Path(path)
    name = str(p)
    fast = _read_plain(p, model, name, tuple(extra_columns))
    if fast is not None:
        return fast
    lines = csv_lines(read_text(p, max_bytes=MAX_CSV_BYTES, what="CSV"), name)
    header_line = None
    for i, line in enumerate(lines):
        if line.strip() and not line.lstrip().startswith("#"):
            header_line = i
            break
    if header_line is None:
        raise DataError("no header line (expected q1..qn,x,y,z[,split][,sigma_mm])", source=name)
    try:
        return _parse(lines, header_line, model, name, tuple(extra_columns))
    except csv.Error as exc:
        raise DataError(f"malformed CSV ({exc})", source=name) from None


def _parse(
    lines: list[str], header_line: int, model: KinematicModel, name: str, extra_columns: tuple[str, ...] = ()
) -> MeasurementFile:
    reader = csv.reader(io.StringIO("\n".join(lines[header_line:])))
    layout = _columns([h.strip() for h in next(reader)], header_line, model, name, extra_columns)
    header, col, numeric, limit, unit_scale = (layout.header, layout.col, layout.numeric, layout.limit, layout.unit_scale)
    values, splits, rows, targets = [], [], [], []
    extras: dict[str, list[str]] = {c: [] for c in extra_columns}
    for k, row in enumerate(reader):
        line_no = header_line + 2 + k
        if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
            continue
        if len(row) != len(header):
            raise DataError(f"{len(row)} cells, header has {len(header)}", source=f"{name}:{line_no}")
        vals = numeric_cells(row, col, numeric, limit, f"{name}:{line_no}", unit_scale)
        if "split" in col:
            s = row[col["split"]].strip().lower()
            if s not in SPLITS:
                raise DataError(f"split must be one of {SPLITS}, got {s!r}", source=f"{name}:{line_no}")
            splits.append(s)
        if "target" in col:
            targets.append(row[col["target"]].strip())
        for c in extra_columns:
            extras[c].append(row[col[c]].strip())
        values.append(vals)
        rows.append(line_no)
    if not values:
        raise DataError("no data rows", source=name)
    return _finish(
        np.array(values),
        np.array(splits) if splits else None,
        np.array(rows),
        targets,
        {c: np.array(v, dtype=str) for c, v in extras.items()},
        layout,
        model,
        name,
    )


@dataclass(frozen=True)
class _Layout:
    """The validated header of a measurement file: columns, which are numbers, their limits and units."""

    header: list[str]
    col: dict[str, int]
    numeric: list[str]
    limit: dict[str, float]
    unit_scale: dict[str, float]
    rot_present: bool


def _columns(raw_header: list[str], header_line: int, model: KinematicModel, name: str, extra_columns: tuple[str, ...]) -> _Layout:
    """Check the header cells (stripped) of line ``header_line`` (0-based) and lay out the columns."""
    check_delimiter(raw_header, f"{name}:{header_line + 1}")
    if len(set(raw_header)) != len(raw_header):
        dup = next(h for h in raw_header if raw_header.count(h) > 1)
        raise DataError(f"duplicate column {dup!r}", source=f"{name}:{header_line + 1}")
    header, unit_scale = _unit_columns(raw_header, model, f"{name}:{header_line + 1}")
    n = model.n_joints
    joint_cols = [h for h in header if h.startswith("q") and h[1:].isdigit()]
    if len(set(header)) != len(header):
        dup = next(h for h in header if header.count(h) > 1)
        raise DataError(f"duplicate column {dup!r}", source=f"{name}:{header_line + 1}")
    if sorted(joint_cols, key=lambda h: int(h[1:])) != [f"q{j}" for j in range(1, len(joint_cols) + 1)]:
        raise DataError(f"joint columns must be q1..qN, got {joint_cols}", source=f"{name}:{header_line + 1}")
    if len(joint_cols) != n:
        raise DataError(
            f"{len(joint_cols)} joint columns but robot {model.name!r} has {n} joints", source=f"{name}:{header_line + 1}"
        )
    required = [f"q{j}" for j in range(1, n + 1)] + ["x", "y", "z"]
    missing = [c for c in required + list(extra_columns) if c not in header]
    if missing:
        raise DataError(f"missing column(s) {missing}", source=f"{name}:{header_line + 1}")
    known = set(required) | {"split", "sigma_mm", "target"} | set(ROTATION_COLUMNS) | set(extra_columns)
    unknown = [c for c in header if c not in known]
    if unknown:
        more = "".join(f", {c}" for c in extra_columns)
        raise DataError(
            f"unknown column(s) {unknown} (expected q1..q{n}, x, y, z, split, sigma_mm, target, r11..r33{more})",
            source=f"{name}:{header_line + 1}",
        )
    rot_present = [c for c in ROTATION_COLUMNS if c in header]
    if rot_present and len(rot_present) != 9:
        missing_r = [c for c in ROTATION_COLUMNS if c not in header]
        raise DataError(f"orientation needs all of r11..r33, missing {missing_r}", source=f"{name}:{header_line + 1}")
    col = {h: i for i, h in enumerate(header)}
    numeric = required + (["sigma_mm"] if "sigma_mm" in col else []) + (list(ROTATION_COLUMNS) if rot_present else [])
    limit = {c: MAX_ABS_MM for c in numeric}
    limit.update({f"q{j + 1}": MAX_ABS_DEG for j, t in enumerate(model.joint_types) if t == "revolute"})
    limit.update({c: 1.0 + 1e-6 for c in ROTATION_COLUMNS})
    if "sigma_mm" in limit:
        limit["sigma_mm"] = SIGMA_RANGE_MM[1]
    return _Layout(header, col, numeric, limit, unit_scale, bool(rot_present))


def _finish(
    arr: np.ndarray,
    split: np.ndarray | None,
    rows: np.ndarray,
    targets,
    extras: dict[str, np.ndarray],
    layout: _Layout,
    model: KinematicModel,
    name: str,
) -> MeasurementFile:
    """Checks across rows and the result, from the numeric cells ``arr`` ``(N, len(numeric))`` and line numbers."""
    n = model.n_joints
    col, rot_present = layout.col, layout.rot_present
    q = arr[:, :n] * _joint_scale(model)
    sigma = arr[:, n + 3] if "sigma_mm" in col else None
    R = None
    if rot_present:
        R = arr[:, -9:].reshape(-1, 3, 3)
        ortho, det = rotation_defects(R)
        bad = (ortho > ORTHONORMAL_TOL) | (np.abs(det - 1) > ORTHONORMAL_TOL)
        if bad.any():
            i = int(np.argmax(bad))
            raise DataError(
                f"rotation r11..r33 is not orthonormal with det +1 (|RᵀR − I| = {ortho[i]:.2e}, det = {det[i]:.6f}, "
                f"tolerance {ORTHONORMAL_TOL:g})",
                source=f"{name}:{rows[i]}",
            )
    if sigma is not None and (sigma < SIGMA_RANGE_MM[0]).any():
        raise DataError(
            f"column 'sigma_mm' must be >= {SIGMA_RANGE_MM[0]:g} mm",
            source=f"{name}:{rows[int(np.argmax(sigma < SIGMA_RANGE_MM[0]))]}",
        )
    target = None
    if len(targets):
        target = np.array(targets, dtype=str)
        model.target_codes(target, source=name, rows=np.array(rows))  # unknown id -> DataError naming file:line
    m = Measurements(q=q, p_world=arr[:, n : n + 3], R_world=R, sigma_mm=sigma, rows=np.array(rows), source=name, target=target)
    return MeasurementFile(m, split, name, extras)


def _skipped(line: str) -> bool:
    """A blank row, a row of empty cells or a comment row (``#`` first), as the row loop of :func:`_parse` skips."""
    return not line.replace(",", "").strip() or line.lstrip().startswith("#")


def _read_plain(p: Path, model: KinematicModel, name: str, extra_columns: tuple[str, ...]) -> MeasurementFile | None:
    """The streaming reader: blocks of lines parsed by numpy, no Python object per row kept.

    Returns None when the file is not plain (quotes, unusual line ends, too large, not UTF-8 —
    see :func:`~aimmcal.io.text.iter_line_blocks`) or when anything in it is wrong: the whole-file
    reader then reads it again and gives the exact message (or handles the quoting). So both
    readers accept the same files with the same values.
    """
    layout = None
    values: list[np.ndarray] = []
    rows: list[np.ndarray] = []
    strings: dict[str, list[np.ndarray]] = {}
    try:
        for first, lines in iter_line_blocks(p, max_bytes=MAX_CSV_BYTES):
            start = 0
            if layout is None:
                i = next((i for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")), None)
                if i is None:
                    continue
                layout = _columns([h.strip() for h in lines[i].split(",")], first - 1 + i, model, name, extra_columns)
                text_cols = [c for c in ("split", "target", *extra_columns) if c in layout.col]
                strings = {c: [] for c in text_cols}
                start = i + 1
            keep = [j for j in range(start, len(lines)) if not _skipped(lines[j])]
            if not keep:
                continue
            kept = [lines[j] for j in keep]
            n_cells = len(layout.header)
            if any(line.count(",") != n_cells - 1 for line in kept):
                return None
            use = [layout.col[c] for c in layout.numeric]
            arr = np.loadtxt(kept, delimiter=",", usecols=use, dtype=float, comments=None, ndmin=2, quotechar=None)
            arr *= np.array([layout.unit_scale.get(c, 1.0) for c in layout.numeric])
            lim = np.array([layout.limit[c] for c in layout.numeric])
            if not (np.isfinite(arr).all() and (np.abs(arr) <= lim).all()):
                return None
            if strings:
                cells = [line.split(",") for line in kept]
                for c in strings:
                    k = layout.col[c]
                    v = [r[k].strip() for r in cells]
                    if c == "split":
                        v = [x.lower() for x in v]
                        if not set(v) <= set(SPLITS):
                            return None
                    strings[c].append(np.array(v, dtype=str))
            values.append(arr)
            rows.append(first + np.array(keep))
        if layout is None or not values:
            return None
        cat = {c: np.array(np.concatenate(v).tolist(), dtype=str) for c, v in strings.items()}
        return _finish(
            np.concatenate(values),
            cat.get("split"),
            np.concatenate(rows),
            cat.get("target", []),
            {c: cat[c] for c in extra_columns},
            layout,
            model,
            name,
        )
    except (IrregularText, DataError, ValueError):
        return None


def write_measurements(
    path: str | os.PathLike[str],
    model: KinematicModel,
    data: Measurements,
    *,
    split: np.ndarray | None = None,
    comment: str | None = None,
) -> None:
    """Write a measurement CSV (degrees, mm) atomically; :func:`read_measurements` reads it back."""
    scale = _joint_scale(model)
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
