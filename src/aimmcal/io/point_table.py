"""The one reader of the joints/xyz/σ/covariance CSV shape (measurement files, check files).

A file of this shape has one row per measured configuration: the joint values ``q1 … qn``
(degrees, mm for a prismatic joint), the measured TCP ``x, y, z`` (mm, world), optionally its
standard uncertainty ``sigma_mm`` or its 3 × 3 covariance ``cxx_mm2 … czz_mm2`` (mm²; the
unsuffixed ``cxx … czz`` are read as the same columns), and the further columns a format names
in its :class:`Shape` (the check file's ``time_h`` and ``station``, the measurement file's
``split``, ``target`` and orientation ``r11 … r33``). The columns are declared in
:data:`aimmcal.io.formats.MEASUREMENTS` and :data:`~aimmcal.io.formats.CHECKS`.

Unit-bearing names are accepted and converted: ``q1_deg``/``q1_rad`` (``q1_mm``/``q1_m`` for a
prismatic joint) and ``x_mm``/``x_m``. Column order is free; unknown, duplicate or missing columns,
a cell that is not a finite number or beyond its limit are one-line errors naming ``file:line``.

A plain file (no quotes, ``\\n`` line ends) is read in blocks by numpy without a Python object per
row; any other file, or any file with an error, is read again by the row-by-row reader, which
gives the exact message. Both accept the same files with the same values.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from aimmcal.errors import DataError
from aimmcal.io.formats import COVARIANCE_ALIASES, COVARIANCE_COLUMNS
from aimmcal.io.text import MAX_CSV_BYTES, IrregularText, check_delimiter, csv_lines, iter_line_blocks, numeric_cells, read_text
from aimmcal.io.values import MAX_ABS_DEG, MAX_ABS_MM, SIGMA_RANGE_MM
from aimmcal.kinematics.model import KinematicModel

__all__ = ["ROTATION_COLUMNS", "PointTable", "Shape", "read_point_table"]

ROTATION_COLUMNS = tuple(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))
_LENGTH_UNITS = {"mm": 1.0, "m": 1000.0}
_ANGLE_UNITS = {"deg": math.pi / 180.0, "rad": 1.0}


@dataclass(frozen=True)
class Shape:
    """What a format holds besides ``q1 … qn, x, y, z``.

    Attributes
    ----------
    numbers : tuple of str
        Further required number columns (the check file's ``time_h``).
    texts : tuple of str
        Further required text columns (``station``; ISO 9283's ``pose``, ``cycle``).
    optional_texts : tuple of str
        Optional text columns (``split``, ``target``).
    rotations : bool
        ``r11 … r33`` allowed (all nine or none).
    covariance : bool
        The covariance columns allowed; then exactly one of ``sigma_mm`` and the six is required.
    limits : mapping
        ``|value|`` limit of the further number columns (others: mm / deg limits of the library).
    hint : str
        How the unknown-column message lists the expected columns.
    """

    numbers: tuple[str, ...] = ()
    texts: tuple[str, ...] = ()
    optional_texts: tuple[str, ...] = ()
    rotations: bool = False
    covariance: bool = False
    limits: Mapping[str, float] = field(default_factory=dict)
    hint: str = ""


@dataclass(frozen=True, eq=False)
class _Layout:
    """A validated header: columns, which are numbers (in the order of the value array), limits, units."""

    header: list[str]
    col: dict[str, int]
    numeric: list[str]
    limit: dict[str, float]
    unit_scale: dict[str, float]
    texts: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class PointTable:
    """The cells of a file of the shape: numbers in the file's units, stripped texts, file lines.

    ``number(c)`` is column ``c`` ``(N,)`` (joints in degrees or mm, positions mm); ``q(model)``
    the joints in rad / mm; ``text[c]`` the stripped cells ``(N,)`` of a text column present.
    """

    values: np.ndarray  # (N, len(numeric))
    numeric: tuple[str, ...]
    text: dict[str, np.ndarray]
    rows: np.ndarray  # (N,) 1-based file lines
    source: str

    def number(self, column: str) -> np.ndarray:
        return self.values[:, self.numeric.index(column)]

    def has(self, column: str) -> bool:
        return column in self.numeric or column in self.text

    def block(self, columns: tuple[str, ...] | list[str]) -> np.ndarray:
        """Columns ``columns`` side by side ``(N, len(columns))``."""
        return self.values[:, [self.numeric.index(c) for c in columns]]

    def covariance(self) -> np.ndarray | None:
        """Each row's covariance ``(N, 3, 3)`` (mm²) from ``sigma_mm`` or the six cells; None without either."""
        if "sigma_mm" in self.numeric:
            return self.number("sigma_mm")[:, None, None] ** 2 * np.eye(3)
        if COVARIANCE_COLUMNS[0] not in self.numeric:
            return None
        cov = np.zeros((len(self.values), 3, 3))
        for c, (i, j) in zip(COVARIANCE_COLUMNS, ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)), strict=True):
            cov[:, i, j] = cov[:, j, i] = self.number(c)
        return cov


def joint_scale(model: KinematicModel) -> np.ndarray:
    """rad (mm) per file unit of each joint column: degrees for revolute joints, mm for prismatic ones."""
    return np.array([math.pi / 180.0 if t == "revolute" else 1.0 for t in model.joint_types])


def read_point_table(path: str | Path, model: KinematicModel, shape: Shape) -> PointTable:
    """Read and validate a CSV of the shape for ``model`` (module docs); errors name ``file:line``."""
    p = Path(path)
    name = str(p)
    fast = _read_plain(p, model, name, shape)
    if fast is not None:
        return fast
    lines = csv_lines(read_text(p, max_bytes=MAX_CSV_BYTES, what="CSV"), name)
    head = next((i for i, s in enumerate(lines) if s.strip() and not s.lstrip().startswith("#")), None)
    if head is None:
        raise DataError(f"no header line (expected {_expected(model.n_joints, shape)})", source=name)
    try:
        return _parse(lines, head, model, name, shape)
    except csv.Error as exc:
        raise DataError(f"malformed CSV ({exc})", source=name) from None


def _expected(n: int, shape: Shape) -> str:
    first = "".join(f"{c}," for c in (*shape.numbers, *shape.texts) if c in ("time_h", "station"))
    return f"{first}q1..q{n},x,y,z" + (",sigma_mm" if shape.covariance else "[,split][,sigma_mm]")


def _unit_columns(header: list[str], model: KinematicModel, where: str) -> tuple[list[str], dict[str, float]]:
    """Plain column names for ``header`` and, for unit-bearing ones (``q1_rad``, ``x_m``), the
    factor to the file's plain unit (deg or mm for joints, mm for positions)."""
    plain, scale = [], {}
    for h in header:
        h = COVARIANCE_ALIASES.get(h, h)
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


def _duplicate(header: list[str], where: str) -> None:
    if len(set(header)) != len(header):
        raise DataError(f"duplicate column {next(h for h in header if header.count(h) > 1)!r}", source=where)


def _check_joint_columns(header: list[str], model: KinematicModel, where: str) -> None:
    n = model.n_joints
    joint_cols = [h for h in header if h.startswith("q") and h[1:].isdigit()]
    if sorted(joint_cols, key=lambda h: int(h[1:])) != [f"q{j}" for j in range(1, len(joint_cols) + 1)]:
        raise DataError(f"joint columns must be q1..qN, got {joint_cols}", source=where)
    if len(joint_cols) > n:
        raise DataError(f"{len(joint_cols)} joint columns but robot {model.name!r} has {n} joints", source=where)
    if len(joint_cols) < n:
        missing = [f"q{j}" for j in range(len(joint_cols) + 1, n + 1)]
        raise DataError(
            f"missing column(s) {missing} ({len(joint_cols)} joint columns but robot {model.name!r} has {n} joints)", source=where
        )


def _known(n: int, shape: Shape) -> list[str]:
    known = [*shape.numbers, *shape.texts, *(f"q{j}" for j in range(1, n + 1)), "x", "y", "z", "sigma_mm"]
    known += [
        *shape.optional_texts,
        *(ROTATION_COLUMNS if shape.rotations else ()),
        *(COVARIANCE_COLUMNS if shape.covariance else ()),
    ]
    return known


def _uncertainty_columns(header: list[str], shape: Shape, where: str) -> list[str]:
    """``["sigma_mm"]``, the six covariance columns, or none (a measurement file without σ)."""
    cov = [c for c in COVARIANCE_COLUMNS if c in header]
    has_sigma = "sigma_mm" in header
    if shape.covariance and (has_sigma == bool(cov) or (cov and len(cov) != 6)):
        raise DataError(
            "give either sigma_mm or all six covariance cells cxx_mm2, cxy_mm2, cxz_mm2, cyy_mm2, cyz_mm2, czz_mm2 (mm²)",
            source=where,
        )
    return ["sigma_mm"] if has_sigma else cov


def _columns(raw_header: list[str], header_line: int, model: KinematicModel, name: str, shape: Shape) -> _Layout:
    """Check the header cells (stripped) of line ``header_line`` (0-based) and lay out the columns."""
    where = f"{name}:{header_line + 1}"
    check_delimiter(raw_header, where)
    _duplicate(raw_header, where)
    header, unit_scale = _unit_columns(raw_header, model, where)
    _duplicate(header, where)
    _check_joint_columns(header, model, where)
    required = [f"q{j}" for j in range(1, model.n_joints + 1)] + ["x", "y", "z"]
    rot = _check_present(header, required, model.n_joints, shape, where)
    numeric = [*required, *_uncertainty_columns(header, shape, where), *(ROTATION_COLUMNS if rot else ()), *shape.numbers]
    texts = tuple(c for c in (*shape.texts, *shape.optional_texts) if c in header)
    return _Layout(header, {h: i for i, h in enumerate(header)}, numeric, _limits(numeric, model, shape), unit_scale, texts)


def _check_present(header: list[str], required: list[str], n: int, shape: Shape, where: str) -> bool:
    """Refuse missing and unknown columns and a partial orientation; whether ``r11 … r33`` are there."""
    missing = [c for c in [*shape.numbers, *shape.texts, *required] if c not in header]
    if missing:
        raise DataError(f"missing column(s) {missing}", source=where)
    known = _known(n, shape)
    unknown = [c for c in header if c not in known]
    if unknown:
        raise DataError(f"unknown column(s) {unknown} (expected {shape.hint.format(n=n)})", source=where)
    rot = [c for c in ROTATION_COLUMNS if c in header]
    if rot and len(rot) != 9:
        missing_r = [c for c in ROTATION_COLUMNS if c not in header]
        raise DataError(f"orientation needs all of r11..r33, missing {missing_r}", source=where)
    return bool(rot)


def _limits(numeric: list[str], model: KinematicModel, shape: Shape) -> dict[str, float]:
    """``|value|`` limit of each number column (after its unit conversion to deg / mm)."""
    limit = dict.fromkeys(numeric, MAX_ABS_MM)
    limit.update({f"q{j + 1}": MAX_ABS_DEG for j, t in enumerate(model.joint_types) if t == "revolute"})
    limit.update(dict.fromkeys(ROTATION_COLUMNS, 1.0 + 1e-6))
    limit.update(shape.limits)
    if "sigma_mm" in limit:
        limit["sigma_mm"] = SIGMA_RANGE_MM[1]
    return limit


def _parse(lines: list[str], header_line: int, model: KinematicModel, name: str, shape: Shape) -> PointTable:
    """The row-by-row reader (any CSV; the exact message on an error)."""
    reader = csv.reader(io.StringIO("\n".join(lines[header_line:])))
    layout = _columns([h.strip() for h in next(reader)], header_line, model, name, shape)
    values, rows = [], []
    texts: dict[str, list[str]] = {c: [] for c in layout.texts}
    for k, row in enumerate(reader):
        line_no = header_line + 2 + k
        if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
            continue
        if len(row) != len(layout.header):
            raise DataError(f"{len(row)} cells, header has {len(layout.header)}", source=f"{name}:{line_no}")
        values.append(numeric_cells(row, layout.col, layout.numeric, layout.limit, f"{name}:{line_no}", layout.unit_scale))
        for c in layout.texts:
            texts[c].append(row[layout.col[c]].strip())
        rows.append(line_no)
    if not values:
        raise DataError("no data rows", source=name)
    text = {c: np.array(v, dtype=str) for c, v in texts.items()}
    return PointTable(np.array(values), tuple(layout.numeric), text, np.array(rows), name)


def _skipped(line: str) -> bool:
    """A blank row, a row of empty cells or a comment row (``#`` first), as the row loop of :func:`_parse` skips."""
    return not line.replace(",", "").strip() or line.lstrip().startswith("#")


def _block(lines: list[str], start: int, layout: _Layout) -> tuple[list[int], np.ndarray, dict[str, list[str]]] | None:
    """The kept lines' indices, numbers (scaled, checked) and texts of one block; None when the block is not plain."""
    keep = [j for j in range(start, len(lines)) if not _skipped(lines[j])]
    if not keep:
        return keep, np.zeros((0, len(layout.numeric))), {c: [] for c in layout.texts}
    kept = [lines[j] for j in keep]
    if any(line.count(",") != len(layout.header) - 1 for line in kept):
        return None
    use = [layout.col[c] for c in layout.numeric]
    arr = np.loadtxt(kept, delimiter=",", usecols=use, dtype=float, comments=None, ndmin=2, quotechar=None)
    arr *= np.array([layout.unit_scale.get(c, 1.0) for c in layout.numeric])
    lim = np.array([layout.limit[c] for c in layout.numeric])
    if not (np.isfinite(arr).all() and (np.abs(arr) <= lim).all()):
        return None
    cells = [line.split(",") for line in kept] if layout.texts else []
    return keep, arr, {c: [r[layout.col[c]].strip() for r in cells] for c in layout.texts}


def _read_plain(p: Path, model: KinematicModel, name: str, shape: Shape) -> PointTable | None:
    """The streaming reader: blocks of lines parsed by numpy, no Python object per row kept.

    Returns None when the file is not plain (quotes, unusual line ends, too large, not UTF-8 —
    see :func:`~aimmcal.io.text.iter_line_blocks`) or when anything in it is wrong: the whole-file
    reader then reads it again and gives the exact message (or handles the quoting).
    """
    layout = None
    values: list[np.ndarray] = []
    rows: list[np.ndarray] = []
    texts: dict[str, list[str]] = {}
    try:
        for first, lines in iter_line_blocks(p, max_bytes=MAX_CSV_BYTES):
            start = 0
            if layout is None:
                i = next((i for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")), None)
                if i is None:
                    continue
                layout = _columns([h.strip() for h in lines[i].split(",")], first - 1 + i, model, name, shape)
                texts = {c: [] for c in layout.texts}
                start = i + 1
            got = _block(lines, start, layout)
            if got is None:
                return None
            keep, arr, cells = got
            if keep:
                values.append(arr)
                rows.append(first + np.array(keep))
                for c in layout.texts:
                    texts[c].extend(cells[c])
        if layout is None or not values:
            return None
        text = {c: np.array(v, dtype=str) for c, v in texts.items()}
        return PointTable(np.concatenate(values), tuple(layout.numeric), text, np.concatenate(rows), name)
    except (IrregularText, DataError, ValueError):
        return None
