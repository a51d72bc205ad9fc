"""Files of a closed chain: the measurement CSV, UR's ``chainMeasurement.dat`` and the connector YAML.

Formats (docs/chains.md):

* **chain CSV** — header ``q1_1 [rad], …, q1_n1 [rad], q2_1 [rad], …, q2_n2 [rad]`` optionally followed
  by ``tau1_1 [N·m], …, tau2_n2 [N·m]``; one row per closed-loop configuration. Prismatic joints are
  written ``[mm]`` (torque ``[N]``). Columns may come in any order; the unit in brackets is checked
  (``rad`` or ``deg`` for angles, ``mm`` or ``m`` for lengths, ``N·m``/``Nm`` for a revolute joint's
  torque, ``N`` for a prismatic joint's force).
* **UR chainMeasurement.dat** — UR's factory dual-robot calibration log: lines
  ``p[q1_1,…,q1_6,q2_1,…,q2_6] f[τ1_1,…,τ2_6]`` (rad, N·m), then, after a line of ``#``, UR's result
  block ("Data used to calibrate with" / "Verification data" with position mean, standard deviation
  and max in m and rotation in rad), parsed for comparison only.
* **connector YAML** — ``connector: {xyz_mm: [x, y, z], rpy_deg: [r, p, y]}`` (``T_flange1_flange2``)
  and ``base_to_base: {…}`` (``T_base1_base2``), both intrinsic XYZ Euler like the robot files' base.
"""

from __future__ import annotations

import io
import os
import re
from dataclasses import dataclass

import numpy as np

from aimmcal.errors import DataError
from aimmcal.identification.chain import ChainMeasurements
from aimmcal.io.atomic import atomic_write_text
from aimmcal.io.text import MAX_CSV_BYTES, read_text
from aimmcal.kinematics.loop import ur_dual_fixture  # noqa: F401  (re-exported: the nominal fixture of UR's files)
from aimmcal.transforms import Array, as_xyz_euler, check_transform, from_xyz_euler

_P_ROW = re.compile(r"^\s*p\[([^\]]*)\]\s*f\[([^\]]*)\]\s*$")
_HEADER = re.compile(r"^\s*(q|tau)([12])_(\d+)\s*(?:\[\s*([^\]]*?)\s*\])?\s*$")
_ANGLE = {"rad": 1.0, "deg": np.pi / 180.0}
_LENGTH = {"mm": 1.0, "m": 1000.0}
_TORQUE = {"N·m": 1.0, "Nm": 1.0, "N*m": 1.0, "N m": 1.0}
_FORCE = {"N": 1.0}


@dataclass(frozen=True)
class URChainStatistics:
    """One statistics block of UR's result: position (mm) and rotation (mrad) mean, std and max."""

    position_mean_mm: float
    position_std_mm: float
    position_max_mm: float
    orientation_mean_mrad: float
    orientation_std_mrad: float
    orientation_max_mrad: float


@dataclass(frozen=True)
class URChainResult:
    """UR's own figures from the result block of ``chainMeasurement.dat`` (None / empty where absent).

    Attributes
    ----------
    calibration, verification : URChainStatistics or None
        UR's statistics of the fitted and the verification rows (standard deviations with divisor N).
    robot1, robot2 : tuple of dict
        UR's identified parameters per joint in UR's internal model, as printed (m, rad): joints 1, 4,
        5, 6 ``theta, a, d, alpha`` (DH), joints 2, 3 ``Dtheta, beta, a, b, alpha``.
    base, tcp : dict
        UR's fixture ``Base`` (robot 1 → robot 2) and connector ``Tcp`` (flange 1 → flange 2):
        ``theta1, d1, a, alpha, d2, theta2`` of ``Rz(θ1)·Tz(d1)·Tx(a)·Rx(α)·Tz(d2)·Rz(θ2)`` (m, rad).
    selected : frozenset of str
        The parameters UR estimated (marked ``*``), as ``robot1.joint2.beta``, ``base.alpha``, ``tcp.a``.
    text : str
        The whole block.
    """

    calibration: URChainStatistics | None
    verification: URChainStatistics | None
    text: str
    robot1: tuple[dict[str, float], ...] = ()
    robot2: tuple[dict[str, float], ...] = ()
    base: dict[str, float] | None = None
    tcp: dict[str, float] | None = None
    selected: frozenset[str] = frozenset()

    @property
    def n_selected(self) -> int:
        return len(self.selected)


_PARAM = re.compile(r"^\s*(\*?)\s*(\w+)\s*=\s*([-+0-9.eE]+)\s*(?:m|rad)?\s*$")


def _ur_parameters(block: str) -> dict:
    """UR's parameter listing (``Robot1 has …``, ``Joint k``, ``Base``, ``Tcp``) of the last result."""
    out: dict = {"robot1": [], "robot2": [], "base": None, "tcp": None, "selected": set()}
    section: str | None = None
    current: dict[str, float] | None = None
    for line in block.splitlines():
        head = line.strip()
        if head.startswith("Robot1 has") or head.startswith("Robot2 has"):
            section = "robot1" if head.startswith("Robot1") else "robot2"
            out[section] = []
            current = None
        elif head.startswith("Joint ") and section in ("robot1", "robot2"):
            current = {}
            out[section].append(current)
        elif head in ("Base", "Tcp"):
            section = head.lower()
            current = {}
            out[section] = current
        else:
            m = _PARAM.match(line)
            if m and current is not None and section is not None:
                current[m.group(2)] = float(m.group(3))
                if m.group(1):
                    where = f"{section}.joint{len(out[section])}" if section.startswith("robot") else section
                    out["selected"].add(f"{where}.{m.group(2)}")
    return out


def _floats(text: str, where: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise DataError(f"expected comma-separated numbers, got {text[:40]!r}", source=where) from None
    if not np.isfinite(values).all():
        raise DataError("non-finite number", source=where)
    return values


def _statistics(block: str) -> URChainStatistics | None:
    num = r"([-+0-9.eE]+)"
    pos = re.search(rf"Position:\s*Mean error:\s*{num} m\s*Standard deviation:\s*{num} m\s*Max error:\s*{num} m", block)
    rot = re.search(rf"Rotation:\s*Mean error:\s*{num} rad\s*Standard deviation:\s*{num} rad\s*Max error:\s*{num} rad", block)
    if pos is None or rot is None:
        return None
    p = [1000.0 * float(v) for v in pos.groups()]
    o = [1000.0 * float(v) for v in rot.groups()]
    return URChainStatistics(*p, *o)


def read_ur_chain_measurement(
    path: str | os.PathLike[str], *, joints: tuple[int, int] = (6, 6)
) -> tuple[ChainMeasurements, URChainResult]:
    """Rows and UR's result of a ``chainMeasurement.dat`` (see module docs).

    Parameters
    ----------
    path : path
    joints : (n1, n2)
        Joints per arm (6 + 6 for UR's pairs).

    Returns
    -------
    ChainMeasurements
        ``rows`` are the file's line numbers (1-based).
    URChainResult

    Raises
    ------
    DataError
        A ``p[...] f[...]`` line with the wrong count or a bad number (naming file:line), no rows.
    """
    src = str(path)
    text = read_text(path, max_bytes=MAX_CSV_BYTES, what="UR chainMeasurement")
    n = joints[0] + joints[1]
    P, F, rows = [], [], []
    lines = text.splitlines()
    end = len(lines)
    for i, line in enumerate(lines, start=1):
        if line.startswith("#"):
            end = i - 1
            break
        if not line.strip():
            continue
        m = _P_ROW.match(line)
        if m is None:
            raise DataError("expected a line 'p[12 joint angles] f[12 joint torques]'", source=f"{src}:{i}")
        p = _floats(m.group(1), f"{src}:{i}")
        f = _floats(m.group(2), f"{src}:{i}")
        if len(p) != n or len(f) != n:
            raise DataError(f"expected {n} joint angles and {n} torques, got {len(p)} and {len(f)}", source=f"{src}:{i}")
        P.append(p)
        F.append(f)
        rows.append(i)
    if not P:
        raise DataError("no 'p[...] f[...]' rows", source=src)
    P_, F_ = np.array(P), np.array(F)
    data = ChainMeasurements(P_[:, : joints[0]], P_[:, joints[0] :], F_[:, : joints[0]], F_[:, joints[0] :], np.array(rows), src)
    block = "\n".join(lines[end:])
    calib = verif = None
    if "Data used to calibrate with" in block:
        head, _, tail = block.partition("Verification data")
        calib = _statistics(head)
        verif = _statistics(tail) if tail else None
    par = _ur_parameters(block)
    return data, URChainResult(
        calib, verif, block, tuple(par["robot1"]), tuple(par["robot2"]), par["base"], par["tcp"], frozenset(par["selected"])
    )


#: UR's dual-robot calibration holds out every 6th row (rows 6, 12, … of the 289): found by evaluating
#: UR's own identified parameters, which reproduces the result block's calibration and verification
#: orientation statistics (mean, std, max) to the printed 6 digits on this split only (tests/realdata).
UR_VERIFICATION_EVERY = 6


def ur_verification_rows(n: int, every: int = UR_VERIFICATION_EVERY) -> np.ndarray:
    """Boolean mask ``(n,)`` of UR's verification rows: every ``every``-th row (1-based rows every, 2·every, …)."""
    if n < 1 or every < 2:
        raise DataError(f"need n >= 1 rows and every >= 2, got n={n}, every={every}", source="ur_verification_rows")
    return (np.arange(n) % every) == every - 1


def _unit_factor(kind: str, unit: str | None, prismatic: bool, where: str) -> float:
    if kind == "q":
        table = _LENGTH if prismatic else _ANGLE
        default = "mm" if prismatic else "rad"
    else:
        table = _FORCE if prismatic else _TORQUE
        default = "N" if prismatic else "N·m"
    u = default if unit is None or unit == "" else unit
    if u not in table:
        raise DataError(f"unit [{u}] not one of {sorted(table)}", source=where)
    return table[u]


def read_chain_csv(
    path: str | os.PathLike[str], *, joints: tuple[int, int], prismatic: tuple[tuple[bool, ...], tuple[bool, ...]] | None = None
) -> ChainMeasurements:
    """Rows of a chain CSV (see module docs) for arms of ``joints = (n1, n2)`` joints.

    ``prismatic``: per arm, which joints are prismatic (their columns are mm / N).

    Raises
    ------
    DataError
        Missing or duplicate columns, a wrong unit, a bad number (naming file:row, row 1 = first data row).
    """
    src = str(path)
    pr = prismatic or ((False,) * joints[0], (False,) * joints[1])
    table = _chain_table(read_text(path, max_bytes=MAX_CSV_BYTES, what="chain CSV"), src)
    header, body = table[0], table[1:]
    cols = _chain_columns(header, joints, pr, src)
    has_tau = any(k[0] == "tau" for k in cols)
    if not body:
        raise DataError("no data rows", source=src)
    out = _chain_values(body, header, cols, src)

    def stack(kind: str, arm: int) -> Array:
        return np.column_stack([out[(kind, arm, j)] for j in range(1, joints[arm - 1] + 1)])

    return ChainMeasurements(
        stack("q", 1),
        stack("q", 2),
        stack("tau", 1) if has_tau else None,
        stack("tau", 2) if has_tau else None,
        np.arange(1, len(body) + 1),
        src,
    )


def _chain_table(text: str, src: str) -> list[list[str]]:
    """The rows of a chain CSV without blank and comment rows (the header first)."""
    import csv

    try:
        table = [
            r
            for r in csv.reader(io.StringIO(text, newline=""))
            if r and not (len(r) == 1 and not r[0].strip()) and not r[0].lstrip().startswith("#")
        ]
    except csv.Error as exc:
        raise DataError(f"cannot read: {exc}", source=src) from None
    if not table:
        raise DataError("empty file (expected a header q1_1 [rad], …)", source=src)
    return table


def _chain_columns(
    header: list[str], joints: tuple[int, int], pr: tuple[tuple[bool, ...], tuple[bool, ...]], src: str
) -> dict[tuple[str, int, int], tuple[int, float]]:
    """``(kind, arm, joint) -> (column, factor to rad / mm / N·m / N)`` of a checked header."""
    cols: dict[tuple[str, int, int], tuple[int, float]] = {}
    for c, h in enumerate(header):
        m = _HEADER.match(h)
        if m is None:
            raise DataError(f"unknown column {h!r} (expected q1_1 [rad] … q2_n [rad], tau1_1 [N·m] …)", source=f"{src}:header")
        kind, arm, j, unit = m.group(1), int(m.group(2)), int(m.group(3)), m.group(4)
        if not 1 <= j <= joints[arm - 1]:
            raise DataError(f"column {h!r}: arm {arm} has joints 1..{joints[arm - 1]}", source=f"{src}:header")
        key = (kind, arm, j)
        if key in cols:
            raise DataError(f"duplicate column {h!r}", source=f"{src}:header")
        cols[key] = (c, _unit_factor(kind, unit, pr[arm - 1][j - 1], f"{src}:header {h!r}"))
    for arm in (1, 2):
        for j in range(1, joints[arm - 1] + 1):
            if ("q", arm, j) not in cols:
                raise DataError(f"missing column q{arm}_{j}", source=f"{src}:header")
    if any(k[0] == "tau" for k in cols):
        missing = [f"tau{a}_{j}" for a in (1, 2) for j in range(1, joints[a - 1] + 1) if ("tau", a, j) not in cols]
        if missing:
            raise DataError(f"torque columns incomplete: missing {missing[0]}", source=f"{src}:header")
    return cols


def _chain_values(
    body: list[list[str]], header: list[str], cols: dict[tuple[str, int, int], tuple[int, float]], src: str
) -> dict[tuple[str, int, int], Array]:
    """Each column's values ``(N,)`` in rad / mm / N·m / N; errors name ``file:row`` (row 1 = first data row)."""
    out = {k: np.empty(len(body)) for k in cols}
    for r, row in enumerate(body, start=1):
        if len(row) != len(header):
            raise DataError(f"expected {len(header)} values, got {len(row)}", source=f"{src}:{r}")
        for key, (c, factor) in cols.items():
            try:
                v = float(row[c])
            except ValueError:
                raise DataError(f"{header[c]!r}: not a number: {row[c]!r}", source=f"{src}:{r}") from None
            if not np.isfinite(v):
                raise DataError(f"{header[c]!r}: not finite: {row[c]!r}", source=f"{src}:{r}")
            out[key][r - 1] = v * factor
    return out


def write_chain_csv(
    path: str | os.PathLike[str], data: ChainMeasurements, *, prismatic: tuple[tuple[bool, ...], tuple[bool, ...]] | None = None
) -> None:
    """Write ``data`` as a chain CSV (rad / mm, N·m / N; full precision), atomically."""
    n1, n2 = data.q1.shape[1], data.q2.shape[1]
    pr = prismatic or ((False,) * n1, (False,) * n2)
    head = [f"q{a}_{j + 1} [{'mm' if pr[a - 1][j] else 'rad'}]" for a, n in ((1, n1), (2, n2)) for j in range(n)]
    arrays = [data.q1, data.q2]
    if data.has_torques:
        head += [f"tau{a}_{j + 1} [{'N' if pr[a - 1][j] else 'N·m'}]" for a, n in ((1, n1), (2, n2)) for j in range(n)]
        arrays += [data.tau1, data.tau2]
    M = np.concatenate(arrays, axis=1)
    lines = [",".join(head)] + [",".join(repr(float(v)) for v in row) for row in M]
    atomic_write_text(path, "\n".join(lines) + "\n")


# ----------------------------------------------------------------------------------------- connector YAML
def _pose(value: object, where: str) -> Array:
    if not isinstance(value, dict) or set(value) - {"xyz_mm", "rpy_deg"}:
        raise DataError("expected a mapping with xyz_mm: [x, y, z] and rpy_deg: [r, p, y]", source=where)
    xyz = value.get("xyz_mm", [0.0, 0.0, 0.0])
    rpy = value.get("rpy_deg", [0.0, 0.0, 0.0])
    for key, v in (("xyz_mm", xyz), ("rpy_deg", rpy)):
        if (
            not isinstance(v, list)
            or len(v) != 3
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) for x in v)
        ):
            raise DataError(f"{key} must be a list of 3 finite numbers, got {v!r}", source=f"{where}.{key}")
    return from_xyz_euler(np.array(xyz, dtype=float), np.array(rpy, dtype=float), "XYZ", degrees=True)


def load_connector(path: str | os.PathLike[str]) -> tuple[Array, Array]:
    """``(T_flange1_flange2, T_base1_base2)`` ``(4, 4)`` (mm) from a connector YAML (see module docs).

    A missing ``base_to_base`` is the identity.
    """
    from aimmcal.io.yaml_io import load_yaml

    src = str(path)
    doc = load_yaml(path)
    if not isinstance(doc, dict) or "connector" not in doc:
        raise DataError("expected a mapping with 'connector:' (and optionally 'base_to_base:')", source=src)
    extra = set(doc) - {"connector", "base_to_base", "description"}
    if extra:
        raise DataError(f"unknown key {sorted(extra)[0]!r}", source=src)
    X = _pose(doc["connector"], f"{src}: connector")
    Y = _pose(doc.get("base_to_base", {}), f"{src}: base_to_base")
    return X, Y


def connector_document(T_flange1_flange2, T_base1_base2, *, description: str | None = None) -> dict:
    """The connector YAML's mapping for two transforms (mm)."""
    doc: dict = {}
    if description:
        doc["description"] = description
    for key, T in (("connector", T_flange1_flange2), ("base_to_base", T_base1_base2)):
        xyz, ang = as_xyz_euler(check_transform(T, key), "XYZ", degrees=True)
        doc[key] = {"xyz_mm": [float(v) for v in xyz], "rpy_deg": [float(v) for v in ang]}
    return doc


def save_connector(path: str | os.PathLike[str], T_flange1_flange2, T_base1_base2, *, description: str | None = None) -> None:
    """Write a connector YAML atomically."""
    import yaml

    atomic_write_text(
        path, yaml.safe_dump(connector_document(T_flange1_flange2, T_base1_base2, description=description), sort_keys=False)
    )
