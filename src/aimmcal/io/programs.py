"""Robot programs as CSV (the input of ``aimmcal compensate``) and the compensated program (CSV, KRL).

Input, one target per row, comment lines (``#``) and blank lines skipped (``docs/compensation.md``)::

    # Cartesian targets: TCP pose in the world frame, KUKA's A-B-C (R = Rz(A)·Ry(B)·Rx(C))
    x_mm,y_mm,z_mm,a_deg,b_deg,c_deg,branch
    1500.0,200.0,900.0,180.0,0.0,180.0,0

    # or axis targets: the controller's axis values (column names from the controller's robot
    # file, lower case: a1_deg … a6_deg for a KUKA, q1_deg … for a robot file without a mapping)
    a1_deg,a2_deg,a3_deg,a4_deg,a5_deg,a6_deg
    10.0,-80.0,95.0,0.0,30.0,0.0

The ``branch`` column (``0 … 7``, :func:`aimmcal.kinematics.ik.ik_branch`) is optional; without
it every Cartesian row takes the branch given to the reader (the command's ``--branch``).
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aimmcal.errors import DataError
from aimmcal.io.atomic import atomic_write_text
from aimmcal.io.text import MAX_CSV_BYTES, csv_lines, number_rows, read_text
from aimmcal.io.values import MAX_ABS_DEG, MAX_ABS_MM
from aimmcal.kinematics.controller import ControllerMapping, to_controller, to_model
from aimmcal.kinematics.model import KinematicModel
from aimmcal.transforms import Array, as_xyz_euler, from_xyz_euler

#: Columns of a Cartesian program (mm, degrees; KUKA's A-B-C).
POSE_COLUMNS = ("x_mm", "y_mm", "z_mm", "a_deg", "b_deg", "c_deg")
#: KUKA's A-B-C: intrinsic Z-Y'-X'' (scipy's upper-case "ZYX"), ``R = Rz(A)·Ry(B)·Rx(C)``.
ABC_SEQ = "ZYX"


@dataclass(frozen=True)
class Program:
    """A program read by :func:`read_program`.

    Attributes
    ----------
    kind : {"pose", "axes"}
    T_world_tcp : (N, 4, 4) array or None
        Cartesian targets (mm), for ``kind == "pose"``.
    branch : (N,) int array or None
        Branch of each Cartesian row.
    q_nominal : (N, n_joints) array or None
        Model joint values (rad, mm) of axis rows (``kind == "axes"``), converted with the
        controller mapping.
    lines : (N,) int array
        Line number of each row in the file (1-based).
    source : str
    """

    kind: str
    T_world_tcp: Array | None
    branch: Array | None
    q_nominal: Array | None
    lines: Array
    source: str


def axis_columns(mapping: ControllerMapping, model: KinematicModel) -> list[str]:
    """``a1_deg … a6_deg``: the controller's axis names in lower case with the unit (``_mm`` for prismatic)."""
    return [
        f"{name.lower()}_{'deg' if t == 'revolute' else 'mm'}" for name, t in zip(mapping.names, model.joint_types, strict=True)
    ]


def _scale(model: KinematicModel) -> Array:
    return np.array([math.pi / 180.0 if t == "revolute" else 1.0 for t in model.joint_types])


def read_program(
    path: str | os.PathLike[str], model: KinematicModel, mapping: ControllerMapping, *, branch: int | None = None
) -> Program:
    """The targets of a program CSV (module docs) for a controller with ``mapping``.

    Parameters
    ----------
    path : path-like
    model : KinematicModel
        The controller's (nominal) model: joint types and count.
    mapping : ControllerMapping
        The controller's axes (names of the axis columns; ``q = sign · a + offset``).
    branch : int, optional
        Branch of Cartesian rows without a ``branch`` column.

    Raises
    ------
    DataError
        Naming the file and line: no header, a header that is neither form, a cell that is not a
        finite number, a branch outside ``0 … 7`` or not an integer, a row with the wrong number of
        cells, no data rows; a Cartesian program with neither a ``branch`` column nor ``branch``.
    """
    name = str(Path(path))
    text = read_text(path, max_bytes=MAX_CSV_BYTES, what="CSV")
    lines = csv_lines(text, name)
    start = next((i for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")), None)
    axes = axis_columns(mapping, model)
    forms = f"{','.join(POSE_COLUMNS)}[,branch] or {','.join(axes)}"
    if start is None:
        raise DataError(f"no header line (expected {forms})", source=name)
    reader = csv.reader(io.StringIO("\n".join(lines[start:])))
    header = [h.strip() for h in next(reader)]
    if header in (list(POSE_COLUMNS), [*POSE_COLUMNS, "branch"]):
        kind = "pose"
        if "branch" not in header and branch is None:
            raise DataError(
                "Cartesian targets need a branch: add a 'branch' column (0 … 7) or give --branch", source=f"{name}:{start + 1}"
            )
    elif header == axes:
        kind = "axes"
    else:
        raise DataError(f"header must be {forms}, got {','.join(header)}", source=f"{name}:{start + 1}")

    def in_range(col: str, v: float, cell: str, where: str) -> None:
        bound = MAX_ABS_DEG if col.endswith("_deg") else MAX_ABS_MM
        if abs(v) > bound:
            raise DataError(f"{col}: {cell.strip()} is out of range (|value| <= {bound:g})", source=where)
        if col == "branch" and (v != int(v) or not 0 <= v <= 7):
            raise DataError(f"branch: expected an integer 0 … 7, got {cell.strip()!r}", source=where)

    rows, line_nos = number_rows(reader, header, name, start + 2, in_range)
    if not rows:
        raise DataError("no data rows", source=name)
    data = np.array(rows)
    if kind == "axes":
        q = to_model(mapping, data * _scale(model))
        return Program("axes", None, None, q, np.array(line_nos), name)
    T = from_xyz_euler(data[:, :3], data[:, 3:6], ABC_SEQ, degrees=True)
    b = data[:, 6].astype(int) if data.shape[1] == 7 else np.full(len(data), int(branch))  # type: ignore[arg-type]
    return Program("pose", T, b, None, np.array(line_nos), name)


def _pose_columns(T: Array) -> tuple[Array, Array]:
    """``(xyz, abc)`` (mm, degrees; KUKA's A-B-C) of ``T`` ``(N, 4, 4)``, NaN rows kept NaN."""
    ok = np.isfinite(T).all(axis=(1, 2))
    xyz, abc = as_xyz_euler(np.where(ok[:, None, None], T, np.eye(4)), ABC_SEQ, degrees=True)
    return np.where(ok[:, None], xyz, np.nan), np.where(ok[:, None], abc, np.nan)


def _cells(values: Array, fmt: str) -> list[str]:
    return ["" if not np.isfinite(v) else format(v, fmt) for v in values]


def compensated_table(
    program: Program, comp, model: KinematicModel, mapping: ControllerMapping
) -> tuple[list[str], list[list[str]]]:
    """Header and rows (strings) of the compensated program CSV (``docs/compensation.md``)."""
    n = model.n_joints
    unit = ["deg" if t == "revolute" else "mm" for t in model.joint_types]
    scale = _scale(model)
    identity = bool(np.all(mapping.sign == 1) and np.all(mapping.offset == 0))
    header = ["line", "status", *[f"q{j + 1}_{u}" for j, u in zip(range(n), unit, strict=True)]]
    if not identity:
        header += axis_columns(mapping, model)
    header += [*POSE_COLUMNS, "branch", "residual_mm", "residual_deg", "command_residual_mm", "uncompensated_mm"]
    xyz, abc = _pose_columns(comp.T_command)
    pose = np.concatenate([xyz, abc], axis=1)
    axes = to_controller(mapping, comp.q) / scale
    rows = []
    for i in range(len(comp.solved)):
        cells = [str(int(program.lines[i])), str(comp.statuses[i]), *_cells(comp.q[i] / scale, ".9f")]
        if not identity:
            cells += _cells(axes[i], ".9f")
        cells += _cells(pose[i], ".6f")
        cells += [
            str(int(comp.branch[i])),
            *_cells(np.array([comp.residual_mm[i]]), ".3e"),
            *_cells(np.rad2deg([comp.residual_rad[i]]), ".3e"),
            *_cells(np.array([comp.command_residual_mm[i], comp.uncompensated_mm[i]]), ".6g"),
        ]
        rows.append(cells)
    return header, rows


def compensated_csv_text(program: Program, comp, model: KinematicModel, mapping: ControllerMapping, *, comment: str) -> str:
    """The compensated program as CSV text: comment lines, then :func:`compensated_table`."""
    header, rows = compensated_table(program, comp, model, mapping)
    lines = [f"# {c}" for c in comment.splitlines() if c.strip()]
    lines.append(",".join(header))
    lines += [",".join(r) for r in rows]
    return "\n".join(lines) + "\n"


def krl_name(stem: str) -> str:
    """A KRL module name from a file stem: letters, digits and ``_``, starting with a letter, ≤ 24 characters."""
    s = "".join(c if (c.isascii() and c.isalnum()) or c == "_" else "_" for c in stem)
    if not s or not s[0].isalpha():
        s = "P" + s
    return s[:24]


def krl_text(program: Program, comp, model: KinematicModel, mapping: ControllerMapping, *, name: str, comment: str) -> str:
    """A KRL ``.src`` module: one ``PTP {E6AXIS: …}`` per compensated row (degrees), the compensated
    Cartesian target as an ``E6POS`` aggregate in its comment (mm, degrees, BASE = the world frame);
    rows not compensated appear as comments only.

    Raises
    ------
    DataError
        The controller's axes are not named ``A1 … A6`` (a KUKA mapping in the robot file).
    """
    want = tuple(f"A{j + 1}" for j in range(model.n_joints))
    if tuple(mapping.names) != want or model.n_joints != 6 or set(model.joint_types) != {"revolute"}:
        raise DataError(
            f"KRL needs a 6-axis KUKA controller (axes {', '.join(want)} in the controller's robot file), "
            f"got axes {', '.join(mapping.names)}",
            source="--krl",
        )
    axes = np.rad2deg(to_controller(mapping, comp.q))
    xyz, abc = _pose_columns(comp.T_command)
    out = [f"DEF {krl_name(name)}( )"]
    out += [f"; {c}" for c in comment.splitlines() if c.strip()]
    out.append("; axis values in degrees; E6POS in mm and degrees (A-B-C = Rz(A)*Ry(B)*Rx(C)) in BASE = world")
    for i in range(len(comp.solved)):
        line = int(program.lines[i])
        if not comp.solved[i]:
            out.append(f"; line {line}: not compensated ({comp.statuses[i]})")
            continue
        ax = ", ".join(f"A{j + 1} {v:.6f}" for j, v in enumerate(axes[i]))
        pos = ", ".join(f"{k} {v:.6f}" for k, v in zip("XYZABC", [*xyz[i], *abc[i]], strict=True))
        out.append(f"PTP {{E6AXIS: {ax}}} ; line {line}, E6POS {{{pos}}}, residual {comp.residual_mm[i]:.1e} mm")
    out.append("END")
    return "\n".join(out) + "\n"


def write_text_files(files: dict[str, str]) -> None:
    """Write each ``{path: text}`` atomically (after everything is computed)."""
    for path, text in files.items():
        atomic_write_text(path, text)
