"""Converters from third-party robot descriptions and measurement files to aimmcal objects.

Every converter validates its input and raises :class:`aimmcal.errors.DataError` with a
one-line message naming the file and row (or the table row / joint) on malformed input.
Results are in the library's units: millimetres and radians.

Robot descriptions (the models themselves: :mod:`aimmcal.kinematics.conventions`)
--------------------------------------------------------------------------------
* :func:`read_dh_csv`, :func:`read_ur_joint_origins`, :func:`check_joint_origins` — readers and
  checks for the formats of the shared datasets.

Measurement files
-----------------
* :func:`read_rokae_joint_targets`, :func:`read_rokae_tracker_poses`,
  :func:`rokae_measurements` — a Rokae controller export (``LOCAL VAR jointtarget``) and the
  laser-tracker software's table (``MotionN`` + nominal and measured ``X Y Z Rx Ry Rz``).
* :func:`read_joint_position_tables` — a joint table and a position table with headers.
* :func:`read_smr_point_measurements` — joint angles with an SMR index per row and the
  measured SMR positions (QKM HL6 / FARO data).
* :func:`frame_from_three_points` — a user frame from three points (origin, ``+y``, ``−x``).
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from aimmcal.errors import DataError
from aimmcal.identification.data import Measurements
from aimmcal.io.text import MAX_CSV_BYTES, csv_lines, read_text
from aimmcal.kinematics.conventions import DH_KEYS
from aimmcal.transforms import Array, check_points, check_transform, homogeneous

#: Joint names of Universal Robots' URDF calibration files, base to flange.
UR_JOINTS = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")


# ---------------------------------------------------------------------------------- helpers
def _read_lines(path: str | os.PathLike[str]) -> tuple[str, list[str]]:
    p = Path(path)
    return str(p), csv_lines(read_text(p, max_bytes=MAX_CSV_BYTES), str(p))


def _float(cell: str, where: str, what: str) -> float:
    try:
        v = float(cell)
    except ValueError:
        raise DataError(f"{what}: not a number: {cell.strip()!r}", source=where) from None
    if not math.isfinite(v):
        raise DataError(f"{what}: not finite: {cell.strip()!r}", source=where)
    return v


# ---------------------------------------------------------------------------------- DH tables
def read_dh_csv(path: str | os.PathLike[str]) -> list[dict[str, float]]:
    """Rows of a DH-type table stored as CSV, in the file's units.

    The header names the columns ``alpha``, ``a``, ``d`` and ``theta`` (or ``theta_offset``)
    in any order; a first column with an empty header (row labels such as ``Joint_1``) is
    ignored. Pass the result to :func:`model_from_dh_table` with the file's convention and
    units (the shared Rokae files: MDH, degrees and millimetres).

    Raises
    ------
    DataError
        Missing file, header without the four columns, a row with the wrong number of cells
        or a non-numeric cell (``path:line``).
    """
    name, lines = _read_lines(path)
    body = [(i + 1, line) for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")]
    if not body:
        raise DataError("no header line (expected alpha, a, d, theta)", source=name)
    header_line, header_text = body[0]
    header = [h.strip().lower() for h in next(csv.reader([header_text]))]
    header = ["theta" if h == "theta_offset" else h for h in header]
    labelled = header[0] == ""
    cols = {h: i for i, h in enumerate(header) if h}
    if sorted(cols) != sorted(DH_KEYS):
        raise DataError(f"header must name alpha, a, d, theta(_offset), got {header}", source=f"{name}:{header_line}")
    rows = []
    for line_no, text in body[1:]:
        cells = next(csv.reader([text]))
        where = f"{name}:{line_no}"
        if len(cells) != len(header):
            raise DataError(f"{len(cells)} cells, header has {len(header)}", source=where)
        rows.append({key: _float(cells[cols[key]], where, key) for key in DH_KEYS})
        if labelled and not cells[0].strip():
            raise DataError("empty row label", source=where)
    if not rows:
        raise DataError("no data rows", source=name)
    return rows


# ---------------------------------------------------------------------------------- UR URDF form
def _urdf_origin(entry: Any, where: str) -> Array:
    if not isinstance(entry, Mapping):
        raise DataError("expected a mapping with x, y, z, roll, pitch, yaw", source=where)
    keys = ("x", "y", "z", "roll", "pitch", "yaw")
    missing = [k for k in keys if k not in entry]
    if missing:
        raise DataError(f"missing key(s) {missing}", source=where)
    v = [_float(str(entry[k]), where, k) for k in keys]
    R = Rotation.from_euler("xyz", v[3:]).as_matrix()  # URDF rpy: R = Rz(yaw)·Ry(pitch)·Rx(roll)
    return homogeneous(R, np.array(v[:3]) * 1000.0)


def read_ur_joint_origins(path: str | os.PathLike[str]) -> Array:
    """Joint origins ``(6, 4, 4)`` (mm) of a UR ``default_kinematics.yaml`` / calibration file.

    The file (ur_description / ur_calibration) has a mapping ``kinematics`` with entries
    ``shoulder … wrist_3`` of ``x, y, z`` (m) and URDF ``roll, pitch, yaw`` (rad,
    ``R = Rz(yaw)·Ry(pitch)·Rx(roll)``). Joint ``i`` rotates about the local ``z`` after its
    origin; the last child frame is UR's ``tool0`` / ``tool0_controller`` (the DH flange).

    Raises
    ------
    DataError
        Missing file, invalid YAML, a missing joint or key (``path: kinematics.<joint>``).
    """
    from aimmcal.io.yaml_io import parse_yaml

    name, lines = _read_lines(path)
    data = parse_yaml("\n".join(lines), name)
    kin = data.get("kinematics") if isinstance(data, Mapping) else None
    if not isinstance(kin, Mapping):
        raise DataError("no 'kinematics' mapping", source=name)
    return np.array([_urdf_origin(kin.get(j), f"{name}: kinematics.{j}") for j in UR_JOINTS])


def check_joint_origins(
    origins: ArrayLike,
    nominal: ArrayLike,
    *,
    max_angle_deg: float = 5.0,
    max_offset_mm: float = 50.0,
    source: str = "joint origins",
    names: Sequence[str] = UR_JOINTS,
) -> None:
    """Refuse calibrated joint origins that are not small corrections of the nominal ones.

    A factory calibration changes each joint origin by a fraction of a degree and well under
    a millimetre (apart from the length shuffled between the nearly parallel joints). A
    rotation off by about 180° (a "π flip", e.g. of a forearm yaw) is a broken file, not a
    calibration, even if the chain stays self-consistent.

    Raises
    ------
    DataError
        Naming the first joint whose origin rotation differs from nominal by more than
        ``max_angle_deg`` or whose translation by more than ``max_offset_mm``.
    """
    A = check_transform(origins, source)
    B = check_transform(nominal, f"{source} (nominal)")
    if A.shape != B.shape or A.ndim != 3:
        raise DataError(f"expected matching (n, 4, 4) arrays, got {A.shape} and {B.shape}", source=source)
    ang = np.degrees(Rotation.from_matrix(np.einsum("nji,njk->nik", B[:, :3, :3], A[:, :3, :3])).magnitude())
    off = np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1)
    for k in range(A.shape[0]):
        label = names[k] if k < len(names) else f"joint{k + 1}"
        if ang[k] > max_angle_deg:
            flip = " (a π flip)" if ang[k] > 170.0 else ""
            raise DataError(
                f"origin rotation differs from nominal by {ang[k]:.1f} deg{flip}; expected < {max_angle_deg:g} deg",
                source=f"{source}: {label}",
            )
        if off[k] > max_offset_mm:
            raise DataError(
                f"origin translation differs from nominal by {off[k]:.1f} mm; expected < {max_offset_mm:g} mm",
                source=f"{source}: {label}",
            )


# ---------------------------------------------------------------------------------- Rokae files
_ROKAE_TARGET = re.compile(r"^\s*LOCAL\s+VAR\s+jointtarget\s+(\w+)\s*=\s*j:\{([^}]*)\}")


def read_rokae_joint_targets(path: str | os.PathLike[str], *, n_joints: int = 6) -> tuple[list[str], Array]:
    """Names and joint values ``(N, n_joints)`` (rad) of a Rokae ``LOCAL VAR jointtarget`` export.

    Each line is ``LOCAL VAR jointtarget j1 = j:{q1,…,q6,ext} {EJ …}`` with angles in
    degrees (tabs and spaces between cells are allowed); the cells after ``n_joints`` are
    external axes and ignored.

    Raises
    ------
    DataError
        A line in another format, too few or non-numeric cells, duplicate names (``path:line``).
    """
    name, lines = _read_lines(path)
    names: list[str] = []
    q: list[list[float]] = []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        where = f"{name}:{i + 1}"
        m = _ROKAE_TARGET.match(line)
        if m is None:
            raise DataError("expected 'LOCAL VAR jointtarget NAME = j:{q1,...}'", source=where)
        cells = [c.strip() for c in m.group(2).split(",")]
        if len(cells) < n_joints:
            raise DataError(f"{len(cells)} joint values, expected at least {n_joints}", source=where)
        if m.group(1) in names:
            raise DataError(f"duplicate joint target {m.group(1)!r}", source=where)
        names.append(m.group(1))
        q.append([_float(c, where, f"q{j + 1}") for j, c in enumerate(cells[:n_joints])])
    if not q:
        raise DataError("no joint targets", source=name)
    return names, np.radians(np.array(q))


@dataclass(frozen=True, eq=False)
class TrackerPoses:
    """A laser-tracker pose table (see :func:`read_rokae_tracker_poses`).

    Attributes
    ----------
    labels : tuple of str
        ``Motion1`` … per row.
    p_nominal, p_measured : (N, 3) arrays
        Positions (mm, tracker frame) of the software's "nominal" and the measured pose.
    R_nominal, R_measured : (N, 3, 3) arrays
        Orientations, ``R = Rz(Rz)·Ry(Ry)·Rx(Rx)`` (scipy ``from_euler("xyz", [Rx, Ry, Rz])``).
    position_error, angle_error : (N,) arrays
        The software's own error columns (mm, deg).
    rows : (N,) int array
        Line numbers in the file.
    """

    labels: tuple[str, ...]
    p_nominal: Array
    R_nominal: Array
    p_measured: Array
    R_measured: Array
    position_error: Array
    angle_error: Array
    rows: Array


def read_rokae_tracker_poses(path: str | os.PathLike[str]) -> TrackerPoses:
    """Read a tracker table ``MotionN  X Y Z Rx Ry Rz (nominal)  X Y Z Rx Ry Rz (measured)  pos_err ang_err``.

    Whitespace separated; positions in mm (tracker frame), angles in degrees. The Euler
    convention ``R = Rz·Ry·Rx`` is the one that makes the orientations consistent with the
    arm's kinematics (checked on the shared data: ~0.5° spread with the nominal arm, against
    18°–36° for the other orders); the file does not state it.

    Raises
    ------
    DataError
        A row without 15 cells, a non-numeric cell, or a label not of the form ``MotionN``.
    """
    name, lines = _read_lines(path)
    labels, vals, rows = [], [], []
    for i, line in enumerate(lines):
        cells = line.split()
        if not cells:
            continue
        where = f"{name}:{i + 1}"
        if len(cells) != 15:
            raise DataError(f"{len(cells)} cells, expected 15 (label, 2 × 6 pose values, 2 errors)", source=where)
        if not re.fullmatch(r"Motion\d+", cells[0]):
            raise DataError(f"expected a label MotionN, got {cells[0]!r}", source=where)
        labels.append(cells[0])
        vals.append([_float(c, where, f"column {k + 2}") for k, c in enumerate(cells[1:])])
        rows.append(i + 1)
    if not vals:
        raise DataError("no data rows", source=name)
    v = np.array(vals)

    def rot(e: Array) -> Array:
        return Rotation.from_euler("xyz", e, degrees=True).as_matrix()

    return TrackerPoses(tuple(labels), v[:, 0:3], rot(v[:, 3:6]), v[:, 6:9], rot(v[:, 9:12]), v[:, 12], v[:, 13], np.array(rows))


def rokae_measurements(
    joint_path: str | os.PathLike[str], tracker_path: str | os.PathLike[str], *, orientation: bool = False
) -> Measurements:
    """Measurements from a Rokae joint-target export and the matching tracker table.

    Row ``k`` of the tracker table (``Motion{k}``) belongs to joint target ``j{k}``; the
    measured positions are in the tracker frame (so the world of the result is the tracker
    and ``T_world_base`` is unknown). ``orientation=True`` also attaches the measured
    orientations (see :func:`read_rokae_tracker_poses` for their convention).

    Raises
    ------
    DataError
        Different row counts, or labels that do not pair ``j{k}`` with ``Motion{k}``.
    """
    names, q = read_rokae_joint_targets(joint_path)
    poses = read_rokae_tracker_poses(tracker_path)
    if len(names) != len(poses.labels):
        raise DataError(f"{len(names)} joint targets but {len(poses.labels)} tracker rows", source=str(tracker_path))
    for k, (jn, lab) in enumerate(zip(names, poses.labels, strict=True)):
        if jn[1:] != lab[len("Motion") :]:
            raise DataError(f"row {lab} is paired with joint target {jn}", source=f"{tracker_path}:{poses.rows[k]}")
    return Measurements(
        q=q, p_world=poses.p_measured, R_world=poses.R_measured if orientation else None, rows=poses.rows, source=str(tracker_path)
    )


def read_joint_position_tables(
    joint_path: str | os.PathLike[str],
    position_path: str | os.PathLike[str],
    *,
    n_joints: int = 6,
    degrees: bool = True,
) -> Measurements:
    """Measurements from a joint table and a position table, both comma separated with a header.

    The joint table has ``n_joints`` columns (degrees if ``degrees``); the position table
    starts with ``x, y, z`` (mm; further columns, e.g. orientations, are ignored). Row ``k``
    of one belongs to row ``k`` of the other.

    Raises
    ------
    DataError
        Different row counts, a short row or a non-numeric cell (``path:line``).
    """
    tables = []
    for path, width in ((joint_path, n_joints), (position_path, 3)):
        name, lines = _read_lines(path)
        body = [(i + 1, t) for i, t in enumerate(lines) if t.strip()]
        if len(body) < 2:
            raise DataError("expected a header and at least one row", source=name)
        vals = []
        for line_no, text in body[1:]:
            cells = next(csv.reader(io.StringIO(text)))
            if len(cells) < width:
                raise DataError(f"{len(cells)} cells, expected at least {width}", source=f"{name}:{line_no}")
            vals.append([_float(c, f"{name}:{line_no}", f"column {k + 1}") for k, c in enumerate(cells[:width])])
        tables.append((name, np.array(vals), np.array([ln for ln, _ in body[1:]])))
    (jn, q, rows), (pn, p, _) = tables
    if len(q) != len(p):
        raise DataError(f"{len(q)} joint rows but {len(p)} position rows", source=pn)
    return Measurements(q=np.radians(q) if degrees else q, p_world=p, rows=rows, source=pn)


# ---------------------------------------------------------------------------------- SMR point files
def read_smr_point_measurements(
    angles_path: str | os.PathLike[str],
    positions_path: str | os.PathLike[str],
    *,
    n_joints: int = 6,
    n_targets: int = 3,
    joint_offset_deg: Sequence[float] | None = None,
) -> tuple[Measurements, Array]:
    """Measurements of one of several SMRs per pose, and the SMR index of each row.

    ``angles_path``: per line ``n_joints`` joint readings (degrees) and the SMR index
    (``1 … n_targets``), separated by tabs, spaces or commas. ``positions_path``: per line
    ``x y z`` (mm, tracker frame), same separators. Model angle = reading +
    ``joint_offset_deg`` (QKM HL6: ``(0, 0, -90, 0, 0, 0)``).

    Returns
    -------
    data : Measurements
        ``q`` (rad), ``p_world`` = the measured SMR positions (tracker frame).
    target : (N,) int array
        0-based SMR index of each row.

    Raises
    ------
    DataError
        Row count mismatch, a short row, a non-numeric cell or an SMR index out of range.
    """
    offset = np.zeros(n_joints) if joint_offset_deg is None else np.asarray(joint_offset_deg, dtype=float)
    if offset.shape != (n_joints,):
        raise DataError(f"joint_offset_deg needs {n_joints} values, got {offset.shape}", source=str(angles_path))
    parsed = []
    for path, width in ((angles_path, n_joints + 1), (positions_path, 3)):
        name, lines = _read_lines(path)
        vals, rows = [], []
        for i, line in enumerate(lines):
            cells = [c for c in re.split(r"[,\s]+", line.strip()) if c]
            if not cells:
                continue
            where = f"{name}:{i + 1}"
            if len(cells) != width:
                raise DataError(f"{len(cells)} cells, expected {width}", source=where)
            vals.append([_float(c, where, f"column {k + 1}") for k, c in enumerate(cells)])
            rows.append(i + 1)
        if not vals:
            raise DataError("no data rows", source=name)
        parsed.append((name, np.array(vals), np.array(rows)))
    (an, a, arows), (pn, p, _) = parsed
    if len(a) != len(p):
        raise DataError(f"{len(a)} joint rows but {len(p)} position rows", source=pn)
    idx = a[:, n_joints]
    bad = (idx != np.round(idx)) | (idx < 1) | (idx > n_targets)
    if bad.any():
        k = int(np.argmax(bad))
        raise DataError(f"SMR index must be an integer 1..{n_targets}, got {idx[k]:g}", source=f"{an}:{arows[k]}")
    q = np.radians(a[:, :n_joints] + offset)
    return Measurements(q=q, p_world=p, rows=arows, source=pn), idx.astype(int) - 1


def frame_from_three_points(origin: ArrayLike, y_point: ArrayLike, minus_x_point: ArrayLike) -> Array:
    """User frame ``T_tracker_user`` (4, 4) from three measured points (mm, tracker frame).

    ``x = (origin − minus_x_point)/‖·‖``; ``y`` = direction to ``y_point`` made perpendicular
    to ``x`` (Gram–Schmidt); ``z = x × y``. This is method 1 of ``getReferenceFrame`` in the
    QKM HL6 scripts, except that the script subtracts ``|y·x| x`` (equal when ``y·x ≥ 0``).

    Raises
    ------
    DataError
        Non-finite or (nearly) collinear points.
    """
    o, py, pmx = (check_points(v, "frame point") for v in (origin, y_point, minus_x_point))
    x = o - pmx
    y = py - o
    if np.linalg.norm(x) < 1e-9 or np.linalg.norm(np.cross(x, y)) < 1e-9 * np.linalg.norm(x) * max(np.linalg.norm(y), 1):
        raise DataError("the three points are (nearly) collinear or coincide", source="frame_from_three_points")
    x = x / np.linalg.norm(x)
    y = y - (y @ x) * x
    y = y / np.linalg.norm(y)
    return homogeneous(np.column_stack([x, y, np.cross(x, y)]), o)
