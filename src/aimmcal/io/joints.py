"""Joint-configuration CSV files (designed poses, task configurations).

Format (see ``docs/formats.md``)::

    # any comment lines first
    q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg
    10.0,-20.0,30.0,0.0,45.0,0.0

One column per joint, named ``q<j>_deg`` for a revolute joint (degrees) and ``q<j>_mm`` for a
prismatic one (mm), in joint order; no other columns. Errors name the file and line.
"""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path

import numpy as np

from aimmcal.errors import DataError
from aimmcal.io.atomic import atomic_write_text
from aimmcal.io.text import check_delimiter, number_rows
from aimmcal.kinematics.model import KinematicModel
from aimmcal.transforms import Array


def joint_columns(model: KinematicModel) -> list[str]:
    """``q1_deg … qn_deg`` (``_mm`` for prismatic joints)."""
    return [f"q{j + 1}_{'deg' if t == 'revolute' else 'mm'}" for j, t in enumerate(model.joint_types)]


def _scale(model: KinematicModel) -> Array:
    return np.array([math.pi / 180.0 if t == "revolute" else 1.0 for t in model.joint_types])


def write_joint_csv(path: str | os.PathLike[str], model: KinematicModel, q: Array, *, comment: str = "") -> None:
    """Write configurations ``q`` (N, n_joints) (rad / mm) as degrees / mm, atomically."""
    q = np.asarray(q, dtype=float)
    lines = [f"# {line}" for line in comment.splitlines() if line.strip()]
    lines.append(",".join(joint_columns(model)))
    lines += [",".join(f"{v:.9g}" for v in row) for row in q / _scale(model)]
    atomic_write_text(path, "\n".join(lines) + "\n")


def read_joint_csv(path: str | os.PathLike[str], model: KinematicModel) -> Array:
    """Configurations ``(N, n_joints)`` (rad / mm) from a joint CSV for ``model``.

    Raises
    ------
    DataError
        Missing file, wrong/missing/unknown columns, a cell that is not a finite number, a row
        with the wrong number of cells, no data rows, a configuration outside the robot's joint
        limits (a task the robot cannot reach) — naming the file and line.
    """
    p = Path(path)
    name = str(p)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError("file not found", source=name) from None
    except IsADirectoryError:
        raise DataError("is a directory, expected a CSV file", source=name) from None
    except UnicodeDecodeError:
        raise DataError("not a UTF-8 text file", source=name) from None
    lines = text.splitlines()
    start = next((i for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")), None)
    expected = joint_columns(model)
    if start is None:
        raise DataError(f"no header line (expected {','.join(expected)})", source=name)
    reader = csv.reader(io.StringIO("\n".join(lines[start:])))
    header = [h.strip() for h in next(reader)]
    check_delimiter(header, f"{name}:{start + 1}")
    if header != expected:
        raise DataError(
            f"header must be {','.join(expected)} for robot {model.name!r}, got {','.join(header)}", source=f"{name}:{start + 1}"
        )
    rows, line_nos = number_rows(reader, header, name, start + 2)
    if not rows:
        raise DataError("no data rows", source=name)
    q = np.array(rows) * _scale(model)
    lim = model.joint_limits
    out = (q < lim[:, 0]) | (q > lim[:, 1])
    if out.any():
        i, j = int(np.flatnonzero(out.any(axis=1))[0]), int(np.flatnonzero(out[np.flatnonzero(out.any(axis=1))[0]])[0])
        s = _scale(model)[j]
        raise DataError(
            f"{header[j]} = {rows[i][j]:g} is outside the joint limits [{lim[j, 0] / s:g}, {lim[j, 1] / s:g}] "
            f"of robot {model.name!r}",
            source=f"{name}:{line_nos[i]}",
        )
    return q
