"""Universal Robots' controller calibration: ``calibration.conf`` and ROS's ``ur_calibration`` YAML.

A UR controller keeps the arm's factory calibration in ``calibration.conf`` (section
``[mounting]``): four lists of six numbers, ``delta_theta``, ``delta_a``, ``delta_d`` and
``delta_alpha`` (m, rad), added to UR's nominal standard-DH table (``urcontrol.conf [DH]``, the
presets ``ur3e`` … ``ur16e``):

``T_base_flange(q) = Π_i Rz(θ_i + Δθ_i + q_i) · Tz(d_i + Δd_i) · Tx(a_i + Δa_i) · Rx(α_i + Δα_i)``

UR's ``base`` is DH frame 0 (joint 1 turns about its ``z``), the ``flange`` (``tool0``) is DH
frame 6. Beside the deltas the file holds keys of the controller's own (``joint_checksum``,
``calibration_status``, ``joint_raw_offset`` — the encoder offsets —, ``joint_selftest_data_crc``,
``file_save_count``): they are kept as read and written back unchanged; so are unknown keys,
comments and sections.

Near-parallel axes
------------------
Axes 2, 3 and 4 of a UR are parallel by design and tilted by a fraction of a milliradian after
calibration, so the common normals of standard DH run far away: the real files have ``Δd`` of
77 m to 1936 m on joints 2 and 3, cancelling each other. In double precision a DH chain with
2·10⁶ mm offsets loses ~10⁻⁹ mm; the conversions here therefore do their line geometry in
``numpy.longdouble`` (80-bit on x86-64 Linux; on platforms where it is plain double the results
lose that margin) and hand :func:`aimmcal.io.importers.model_from_joint_axes` points on the
axes next to the arm, so the Hayati model has small parameters and the same FK to ~10⁻¹² mm.
The export goes the other way: Hayati model → joint axes → standard-DH common normals in
``longdouble`` → deltas, so the exported ``Δd`` are again hundreds of metres where UR's are;
each normal's sign is chosen nearest UR's nominal table, so the other deltas stay small. Where
the far foot of a common normal lands is ill-conditioned (on the real files the re-exported
``Δd`` differ from the file's by up to 2.5e-12 m), the kinematics is not.

Base and tool
-------------
``calibration.conf`` describes the arm only, from UR's base (on joint 1's axis) to the flange
(on joint 6's axis). A model loaded with a controller calibration keeps the robot's
``T_world_base`` (the mounting, e.g. in a workshop) and ``T_flange_tcp``. On export the model's
base frame becomes UR's base when joint 1 turns about its ``z`` (always so for Hayati and DH
models); any remaining offset and the model's ``T_world_base`` are returned in
:class:`URCalibrationExport` (``T_world_urbase``) for the installation's mounting, and the
tool is returned as ``T_urflange_tcp``, the TCP to enter in PolyScope (position and rotation
vector, see :func:`polyscope_tcp`), which includes whatever of the model's flange is not on
joint 6's axis.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from aimmcal.errors import DataError
from aimmcal.io.atomic import atomic_write_text
from aimmcal.io.text import read_text
from aimmcal.kinematics.model import KinematicModel
from aimmcal.kinematics.presets import UR_DH_M, UR_LIMITS, universal_robot, ur_dh_table
from aimmcal.result import Result
from aimmcal.transforms import Array, homogeneous, invert

#: The delta keys of ``[mounting]``, in the file's order (m for a, d; rad for θ, α).
DELTA_KEYS = ("delta_theta", "delta_a", "delta_d", "delta_alpha")
#: Section of calibration.conf holding the deltas.
SECTION = "mounting"
#: Largest calibration.conf accepted (bytes); UR's are about 1 kB.
MAX_CONF_BYTES = 1024 * 1024
#: Joint names of UR's ROS description and of ``ur_calibration``'s YAML, base to flange.
UR_LINKS = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
#: Largest flange offset (mm, over a set of configurations) for a model to count as a UR arm
#: (calibrated URs are 1-4 mm from nominal; the nearest other model, UR3 CB-series vs ur3e, 28 mm).
UR_MATCH_MM = 10.0
#: FK agreement (mm) under which a template's deltas count as the model's arm and are kept.
SAME_ARM_MM = 1e-9
#: Deltas smaller than this (m, rad) are rounding of the conversion and exported as 0.
DELTA_ZERO = 1e-13

_LD = np.longdouble
_KEY = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*=\s*(.*?)\s*$")
_SECTION = re.compile(r"^\s*\[([^\]]+)\]\s*(#.*)?$")
_LIST = re.compile(r"^\[(.*)\]$")


# ------------------------------------------------------------------------------------ the file
@dataclass(frozen=True)
class CalibrationConf:
    """A UR ``calibration.conf``: the deltas and every line of the file.

    Attributes
    ----------
    deltas : mapping
        ``delta_theta``, ``delta_a``, ``delta_d``, ``delta_alpha`` → 6 floats each (m, rad).
    lines : tuple of str
        The file's lines (without line ends), written back unchanged except the delta lines.
    delta_lines : mapping
        Index in ``lines`` of each delta key's line.
    source : str
        Where it was read from.
    """

    deltas: Mapping[str, tuple[float, ...]]
    lines: tuple[str, ...]
    delta_lines: Mapping[str, int]
    source: str = "calibration.conf"

    @property
    def calibration_status(self) -> int | None:
        """UR's ``calibration_status`` (0 notInitialized, 1 notLinearised, 2 Linearised) or None."""
        v = _mounting_value(self, "calibration_status")
        try:
            return None if v is None else int(v)
        except ValueError:
            return None

    def with_deltas(self, deltas: Mapping[str, Sequence[float]], *, source: str | None = None) -> CalibrationConf:
        """The same file with new deltas (every other line kept)."""
        return dataclasses.replace(
            self, deltas=check_deltas(deltas, source or self.source), source=self.source if source is None else source
        )


def _mounting_value(conf: CalibrationConf, key: str) -> str | None:
    section = None
    for line in conf.lines:
        text = line.split("#", 1)[0]
        m = _SECTION.match(line)
        if m:
            section = m.group(1).strip()
            continue
        k = _KEY.match(text)
        if k and section == SECTION and k.group(1) == key:
            return k.group(2)
    return None


def check_deltas(deltas: Mapping[str, Sequence[float]], source: str) -> dict[str, tuple[float, ...]]:
    """The four delta lists as tuples of 6 finite floats (DataError naming the key otherwise)."""
    if not isinstance(deltas, Mapping):
        raise DataError(f"expected a mapping of {', '.join(DELTA_KEYS)}", source=source)
    unknown = sorted(set(deltas) - set(DELTA_KEYS))
    missing = [k for k in DELTA_KEYS if k not in deltas]
    if unknown or missing:
        raise DataError(f"missing {missing} / unknown {unknown} delta keys", source=source)
    out = {}
    for key in DELTA_KEYS:
        v = np.asarray(deltas[key], dtype=float)
        if v.shape != (6,) or not np.isfinite(v).all():
            raise DataError(f"expected 6 finite numbers, got {np.asarray(deltas[key]).tolist()!r}", source=f"{source}: {key}")
        out[key] = tuple(float(x) for x in v)
    return out


def _parse_list(text: str, where: str) -> tuple[float, ...]:
    body = text.split("#", 1)[0].strip()
    m = _LIST.match(body)
    if m is None:
        raise DataError(f"expected a list [v1, ..., v6], got {body[:60]!r}", source=where)
    cells = [c.strip() for c in m.group(1).split(",")]
    if len(cells) != 6:
        raise DataError(f"{len(cells)} values, expected 6", source=where)
    values = []
    for k, c in enumerate(cells):
        try:
            v = float(c)
        except ValueError:
            raise DataError(f"value {k + 1} is not a number: {c[:40]!r}", source=where) from None
        if not math.isfinite(v):
            raise DataError(f"value {k + 1} is not finite: {c!r}", source=where)
        values.append(v)
    return tuple(values)


def parse_calibration_conf(text: str, source: str = "calibration.conf") -> CalibrationConf:
    """Parse the text of a ``calibration.conf`` (see :func:`read_calibration_conf`)."""
    lines = tuple(text.splitlines())
    section = None
    deltas: dict[str, tuple[float, ...]] = {}
    where_line: dict[str, int] = {}
    sections_seen = set()
    for i, line in enumerate(lines):
        where = f"{source}:{i + 1}"
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        m = _SECTION.match(line)
        if m:
            section = m.group(1).strip()
            if section == SECTION and section in sections_seen:
                raise DataError(f"section [{SECTION}] given twice", source=where)
            sections_seen.add(section)
            continue
        k = _KEY.match(line.split("#", 1)[0])
        if k is None:
            continue  # a line of a foreign form is kept verbatim
        key = k.group(1)
        if section == SECTION and key in DELTA_KEYS:
            if key in deltas:
                raise DataError(f"key {key} given twice", source=where)
            deltas[key] = _parse_list(k.group(2), f"{where}: {key}")
            where_line[key] = i
    if SECTION not in sections_seen:
        raise DataError(f"no [{SECTION}] section (expected UR's calibration.conf)", source=source)
    missing = [key for key in DELTA_KEYS if key not in deltas]
    if missing:
        raise DataError(f"[{SECTION}] has no {', '.join(missing)}", source=source)
    return CalibrationConf(deltas=deltas, lines=lines, delta_lines=where_line, source=source)


def read_calibration_conf(path: str | os.PathLike[str]) -> CalibrationConf:
    """Read UR's ``calibration.conf``.

    Raises
    ------
    DataError
        Missing or oversized file, no ``[mounting]`` section, a delta key missing or given
        twice, a list without exactly 6 finite numbers (``path:line: key``).
    """
    p = Path(path)
    return parse_calibration_conf(read_text(p, max_bytes=MAX_CONF_BYTES, what="calibration.conf"), str(p))


def format_value(v: float) -> str:
    """A number as the file writes it: the shortest text that reads back bit-equal (``0`` for zero)."""
    return "0" if v == 0.0 and math.copysign(1.0, v) > 0 else repr(float(v))


def _delta_line(key: str, values: Sequence[float]) -> str:
    return f"{key} = [ {', '.join(format_value(v) for v in values)}]"


def new_calibration_conf(deltas: Mapping[str, Sequence[float]], *, source: str = "calibration.conf") -> CalibrationConf:
    """A ``calibration.conf`` with the deltas only (``calibration_status = 2``).

    UR's own keys (``joint_raw_offset``: the encoder offsets, checksums) belong to the robot and
    are not invented: merge the deltas into the robot's file (:meth:`CalibrationConf.with_deltas`).
    """
    d = check_deltas(deltas, source)
    lines = [
        f"[{SECTION}]",
        *(_delta_line(k, d[k]) for k in DELTA_KEYS),
        "calibration_status = 2 # 0 == notInitialized / 1 == notLinearised / 2 == Linearised",
    ]
    return CalibrationConf(deltas=d, lines=tuple(lines), delta_lines={k: i + 1 for i, k in enumerate(DELTA_KEYS)}, source=source)


def calibration_conf_text(conf: CalibrationConf) -> str:
    """The file's text: every line as read, the delta lines rewritten where their values changed."""
    original = parse_calibration_conf("\n".join(conf.lines), conf.source).deltas
    lines = list(conf.lines)
    for key, i in conf.delta_lines.items():
        values = conf.deltas[key]
        if any(a != b or math.copysign(1, a) != math.copysign(1, b) for a, b in zip(values, original[key], strict=True)):
            lines[i] = _delta_line(key, values)
    return "\n".join(lines) + "\n"


def write_calibration_conf(conf: CalibrationConf, path: str | os.PathLike[str]) -> None:
    """Write ``conf`` atomically; :func:`read_calibration_conf` reads the same values back."""
    atomic_write_text(path, calibration_conf_text(conf))


# ------------------------------------------------------------------------------------ DH geometry
def ur_dh(nominal: Mapping[str, Sequence[float]], deltas: Mapping[str, Sequence[float]] | None) -> dict[str, Array]:
    """``nominal + delta`` per DH key (``theta, d, a, alpha``; m, rad), summed in double as UR does."""
    out = {}
    for key in ("theta", "d", "a", "alpha"):
        v = np.array(nominal[key], dtype=float)
        if deltas is not None:
            v = v + np.array(deltas[f"delta_{key}"], dtype=float)
        out[key] = v
    return out


def _rz(t):
    c, s = np.cos(t), np.sin(t)
    R = np.eye(4, dtype=_LD)
    R[0, 0], R[0, 1], R[1, 0], R[1, 1] = c, -s, s, c
    return R


def _rx(t):
    c, s = np.cos(t), np.sin(t)
    R = np.eye(4, dtype=_LD)
    R[1, 1], R[1, 2], R[2, 1], R[2, 2] = c, -s, s, c
    return R


def _tr(axis: int, v):
    T = np.eye(4, dtype=_LD)
    T[axis, 3] = v
    return T


def _dh_frames_ld(dh_m: Mapping[str, Array]) -> Array:
    """DH frames ``F_0 … F_n`` at ``q = 0`` in ``longdouble``, ``(n + 1, 4, 4)`` (mm)."""
    th, d, a, al = (np.asarray(dh_m[k], dtype=float).astype(_LD) for k in ("theta", "d", "a", "alpha"))
    frames = [np.eye(4, dtype=_LD)]
    for i in range(th.shape[0]):
        frames.append(frames[-1] @ _rz(th[i]) @ _tr(2, d[i] * 1000) @ _tr(0, a[i] * 1000) @ _rx(al[i]))
    return np.array(frames)


def model_from_ur_dh(dh_m: Mapping[str, Sequence[float]], *, name: str = "ur", joint_limits: Any = UR_LIMITS) -> KinematicModel:
    """Hayati model (mm, rad) with exactly the FK of a UR standard-DH table (m, rad).

    The joint axes are computed in ``longdouble`` and each is represented by its point next to
    the previous axis' point, so the hundreds-of-metres common normals of a calibrated table do
    not enter the double-precision model. Base = UR's base (identity), tool = the remainder
    between the Hayati frame 6 and UR's flange (6-DoF, identity to rounding).
    """
    F = _dh_frames_ld(dh_m)
    n = F.shape[0] - 1
    points = np.zeros((n, 3), dtype=_LD)
    dirs = F[:n, :3, 2]
    ref = F[0, :3, 3]
    for i in range(n):
        P, w = F[i, :3, 3], dirs[i]
        points[i] = P + ((ref - P) @ w) * w  # the point of axis i+1 nearest the previous one
        ref = points[i]
    from aimmcal.kinematics.conventions import model_from_joint_axes

    return model_from_joint_axes(
        points.astype(float),
        dirs.astype(float),
        T_world_flange=F[n].astype(float),
        tool=np.eye(4),
        convention="hayati",
        name=name,
        joint_limits=joint_limits,
        source=name,
    )


def _angle(u, v, axis):
    return np.arctan2(np.cross(u, v) @ axis, u @ v)


def _wrap(v):
    return (v + np.pi) % (2 * np.pi) - np.pi


def _sign_cost(x, z, w, r, xn, nominal_mm, i):
    """Distance of the DH row given by the normal ``xn`` from the nominal row (rad; a per 100 mm)."""
    return (
        abs(_wrap(_angle(z, w, xn) - nominal_mm["alpha"][i]))
        + abs(r @ xn - nominal_mm["a"][i]) / 100
        + 1e-3 * abs(_wrap(_angle(x, xn, z) - nominal_mm["theta"][i]))
    )


def dh_from_lines(
    points: Array, dirs: Array, T_base_flange: Array, nominal_mm: Mapping[str, Sequence[float]] | None = None
) -> dict[str, Array]:
    """Standard-DH ``theta, d, a, alpha`` (mm, rad; ``longdouble``) of revolute axes and a flange.

    Axis 1 must be the base ``z`` through the base origin, and the flange's ``z`` must lie on
    the last axis (UR's form: ``a_n = α_n = 0``); frame ``i`` has ``z`` on axis ``i + 1`` and
    ``x`` along the common normal. The normal's sign is free (it flips the signs of ``a`` and
    ``α`` and turns ``θ`` by π); it is chosen nearest ``nominal_mm`` (``a``, ``alpha``, ``theta``;
    mm, rad) when given — so the deltas to UR's table stay small even where near-parallel axes
    swing ``θ`` towards ±90° —, else so that ``|θ_i| ≤ 90°``.
    Exactly parallel axes (``|sin∠| < 1e-15``) get ``d = 0``.
    """
    P = np.asarray(points, dtype=float).astype(_LD)
    W = np.asarray(dirs, dtype=float).astype(_LD)
    W = W / np.sqrt((W * W).sum(axis=1))[:, None]
    U = np.asarray(T_base_flange, dtype=float).astype(_LD)
    n = P.shape[0]
    R = np.eye(3, dtype=_LD)
    o = np.zeros(3, dtype=_LD)
    out = {k: np.zeros(n, dtype=_LD) for k in ("theta", "d", "a", "alpha")}
    for i in range(n):
        x, z = R[:, 0], R[:, 2]
        if i == n - 1:  # onto the flange: same line
            xn = U[:3, 0]
            out["theta"][i] = _angle(x, xn, z)
            out["d"][i] = (U[:3, 3] - o) @ z
            R, o = U[:3, :3], U[:3, 3]
            continue
        Pn, w = P[i + 1], W[i + 1]
        cr = np.cross(z, w)
        s2 = cr @ cr
        dP = Pn - o
        c = z @ w
        if s2 < _LD(1e-30):  # exactly parallel: the normal from the current origin
            tA = _LD(0)
            B = Pn + ((o - Pn) @ w) * w
            r = B - o
            nrm = np.sqrt(r @ r)
            xn = r / nrm if nrm > 1e-9 else x
        else:
            tA = (dP @ z - c * (dP @ w)) / s2
            tB = c * tA - dP @ w
            B = Pn + tB * w
            r = B - (o + tA * z)
            xn = cr / np.sqrt(s2)
            if r @ xn < 0:
                xn = -xn
        if nominal_mm is None:
            if xn @ x < 0:
                xn = -xn
        elif _sign_cost(x, z, w, r, -xn, nominal_mm, i) < _sign_cost(x, z, w, r, xn, nominal_mm, i):
            xn = -xn
        out["theta"][i] = _angle(x, xn, z)
        out["d"][i] = tA
        out["a"][i] = r @ xn
        out["alpha"][i] = _angle(z, w, xn)
        R = np.column_stack([xn, np.cross(w, xn), w])
        o = B
    return out


# ------------------------------------------------------------------------------------ UR models
def nominal_ur_dh(model: KinematicModel, ur_model: str | None = None) -> tuple[str, dict[str, tuple[float, ...]]]:
    """``(name, nominal DH table in m, rad)`` a controller calibration is added to.

    ``ur_model`` (a preset name) gives UR's published table; else a model with 6 revolute DH
    joints gives its own table; else a model equal to a UR preset's nominal arm (1e-6 mm) gives
    that preset's table.

    Raises
    ------
    DataError
        Neither (a calibrated Hayati model, another robot).
    """
    if ur_model is not None:
        if ur_model not in UR_DH_M:
            raise DataError(f"not a UR model: {ur_model!r} (expected one of {', '.join(UR_DH_M)})", source=model.name)
        return ur_model, ur_dh_table(ur_model)
    _check_ur_shape(model)
    if all(c == "dh" for c in model.conventions):
        table = {
            k: tuple(model[f"joint{j}.{k}"] / (1000.0 if k in ("a", "d") else 1.0) for j in range(1, 7))
            for k in ("theta", "d", "a", "alpha")
        }
        _check_ur_form(table, model.name)
        return model.name, table
    name, err = closest_ur_model(model)
    if err > 1e-6:
        raise DataError(
            "a controller calibration adds UR's DH deltas to UR's nominal arm: give a UR preset "
            f"({', '.join(UR_DH_M)}) or a robot file with 6 DH joints (this model is {err:.3g} mm from "
            f"the nominal {name})",
            source=model.name,
        )
    return name, ur_dh_table(name)


#: UR's DH form: α (rad) and the lengths that are zero (m) in every UR table.
_UR_ALPHA = (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0)
_UR_ZERO = (("a", 0), ("a", 3), ("a", 4), ("a", 5), ("d", 1), ("d", 2))


def _check_ur_form(table: Mapping[str, Sequence[float]], source: str) -> None:
    """A DH table in UR's form (α = 90°, 0, 0, 90°, −90°, 0 within 1 mrad; a1 = a4 = a5 = a6 = d2 = d3 = 0)."""
    bad_alpha = np.abs(np.asarray(table["alpha"]) - _UR_ALPHA) > 1e-3
    bad_zero = [f"{k}{i + 1}" for k, i in _UR_ZERO if abs(table[k][i]) > 1e-9]
    if bad_alpha.any() or bad_zero:
        what = [f"alpha{i + 1}" for i in np.flatnonzero(bad_alpha)] + bad_zero
        raise DataError(
            f"the DH joints are not in UR's form (α = 90°, 0, 0, 90°, −90°, 0; a1 = a4 = a5 = a6 = "
            f"d2 = d3 = 0): {', '.join(what)} differ; a controller calibration adds UR's deltas to UR's table",
            source=source,
        )


def _check_ur_shape(model: KinematicModel) -> None:
    if model.n_joints != 6 or any(t != "revolute" for t in model.joint_types):
        raise DataError(
            f"not a UR arm: {model.n_joints} joints ({', '.join(model.joint_types)}), expected 6 revolute", source=model.name
        )


def _probe_configurations() -> Array:
    return np.random.default_rng(20260101).uniform(-np.pi, np.pi, (32, 6))


def _check_configurations() -> Array:
    """The 1000 fixed configurations an export's FK agreement is measured on."""
    return np.random.default_rng(1).uniform(-2 * np.pi, 2 * np.pi, (1000, 6))


def closest_ur_model(model: KinematicModel) -> tuple[str, float]:
    """``(preset, max flange offset in mm)`` of the nominal UR arm nearest to ``model``'s arm.

    Compares ``T_base_flange`` positions on 32 fixed configurations (the base pose and the tool
    are not part of the arm).
    """
    best = ("", math.inf)
    for name in UR_DH_M:
        err = _distance_to(model, name)
        if err < best[1]:
            best = (name, err)
    return best


def _distance_to(model: KinematicModel, ur_model: str) -> float:
    """Largest flange-position difference (mm) of ``model``'s arm from the nominal ``ur_model`` (32 configurations)."""
    from aimmcal.kinematics.fk import chain_transform

    _check_ur_shape(model)
    q = _probe_configurations()
    p = chain_transform(model, "base", "flange", q)[..., :3, 3]
    ref = chain_transform(universal_robot(ur_model), "base", "flange", q)[..., :3, 3]
    return float(np.abs(p - ref).max())


def apply_controller_calibration(model: KinematicModel, conf: CalibrationConf, *, ur_model: str | None = None) -> KinematicModel:
    """``model``'s arm replaced by UR's nominal DH + ``conf``'s deltas (exact Hayati model).

    The nominal table is :func:`nominal_ur_dh` ``(model, ur_model)``. The model's name,
    ``T_world_base``, ``T_flange_tcp`` (re-expressed in the new flange, which is UR's flange to
    rounding), targets, joint limits and load are kept.
    """
    _, nominal = nominal_ur_dh(model, ur_model)
    arm = model_from_ur_dh(ur_dh(nominal, conf.deltas), name=model.name, joint_limits=model.joint_limits)
    remainder = arm.T_flange_tcp  # model frame 6 → UR flange
    T_ft = remainder @ model.T_flange_tcp
    joints = [arm.joint_spec(j) for j in range(6)]
    tools = {
        t: (remainder[:3, :3] @ np.array([model[f"tool[{t}].{a}"] for a in "xyz"]) + remainder[:3, 3]).tolist()
        for t in model.targets
    }
    load = None if model.load is None else dataclasses.replace(model.load, reference=None)
    comp = None
    if load is not None:
        c = model.compliance_vector()
        comp = {j + 1: float(c[j]) for j in range(6) if c[j] != 0.0}
    new = KinematicModel.from_joints(
        model.name,
        joints,
        base=[model[n] for n in model.base_parameter_names],
        tool=[0.0] * model.n_tool_elements,
        tools=tools or None,
        load=load,
        compliance=comp,
        transmission=model.transmission_values(),
    )
    if model.n_tool_elements == 6:
        return new.with_tool(T_ft)
    return new.with_tool(T_ft[:3, 3])


def load_robot_with_calibration(
    robot: str | os.PathLike[str] | KinematicModel, calibration_conf: str | os.PathLike[str] | CalibrationConf | None
) -> KinematicModel:
    """A robot (preset name, robot file or model) with a UR ``calibration.conf`` applied.

    As :func:`~aimmcal.io.robot_file.load_robot` ``(robot, calibration_conf)``; also
    takes a parsed :class:`CalibrationConf`. A UR preset name (``ur10e``) takes UR's published
    DH; a robot file with DH joints its own table (see :func:`nominal_ur_dh`).

    Raises
    ------
    DataError
        A robot that is not a UR arm, a robot file that already names a ``controller_calibration``,
        or a malformed calibration file.
    """
    from aimmcal.io.robot_file import load_robot

    if not isinstance(calibration_conf, CalibrationConf):
        return load_robot(robot, calibration_conf)
    ur = str(robot) if not isinstance(robot, KinematicModel) and str(robot) in UR_DH_M else None
    return apply_controller_calibration(load_robot(robot), calibration_conf, ur_model=ur)


# ------------------------------------------------------------------------------------ export
@dataclass(frozen=True, eq=False)
class URCalibrationExport(Result):
    """A model's arm in UR's terms (see :func:`ur_calibration_from_model`).

    Attributes
    ----------
    ur_model : str
        The preset whose nominal DH the deltas are relative to.
    deltas : mapping
        ``delta_theta, delta_a, delta_d, delta_alpha`` → 6 floats (m, rad).
    dh : mapping
        ``theta, d, a, alpha`` → 6 floats: ``nominal + delta`` as the controller sums them (m, rad).
    T_base_urbase : (4, 4) array
        UR's base in the model's base frame (identity when joint 1 turns about the base z).
    T_world_urbase : (4, 4) array
        UR's base in the model's world (the mounting), mm.
    T_urflange_tcp : (4, 4) array
        The model's TCP in UR's flange frame (mm): the controller's TCP.
    T_urflange_flange : (4, 4) array
        The model's flange in UR's flange frame (identity to rounding for a UR-form model).
    max_fk_error_mm : float
        Largest TCP position difference between the model and ``dh`` (evaluated in longdouble)
        over 1000 fixed configurations.
    success, status, message
        ``status`` ``"exported"``.
    """

    ur_model: str
    deltas: Mapping[str, tuple[float, ...]]
    dh: Mapping[str, tuple[float, ...]]
    T_base_urbase: Array
    T_world_urbase: Array
    T_urflange_tcp: Array
    T_urflange_flange: Array
    max_fk_error_mm: float
    success: bool = True
    status: str = "exported"
    message: str = ""


def _ur_frames(model: KinematicModel) -> tuple[Array, Array, Array, Array]:
    """Joint axes (points, dirs) in the model's base frame, UR's base and UR's flange there."""
    from aimmcal.kinematics.conventions import joint_axes
    from aimmcal.kinematics.fk import chain_transform

    _check_ur_shape(model)
    arm = model.with_base(np.eye(4))
    points, dirs = joint_axes(arm)
    dirs = dirs / np.linalg.norm(dirs, axis=1)[:, None]
    F = chain_transform(arm, "world", "flange", np.zeros(6))
    z0 = dirs[0]
    x_hint = np.array([1.0, 0.0, 0.0]) if abs(z0[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x0 = x_hint - (x_hint @ z0) * z0
    x0 /= np.linalg.norm(x0)
    B = homogeneous(np.column_stack([x0, np.cross(z0, x0), z0]), points[0] - (points[0] @ z0) * z0)
    if np.abs(B - np.eye(4)).max() < 1e-14:
        B = np.eye(4)
    w = dirs[-1]
    o = points[-1] + ((F[:3, 3] - points[-1]) @ w) * w
    xf = F[:3, 0] - (F[:3, 0] @ w) * w
    if np.linalg.norm(xf) < 1e-9:
        xf = F[:3, 1] - (F[:3, 1] @ w) * w
    xf /= np.linalg.norm(xf)
    U = homogeneous(np.column_stack([xf, np.cross(w, xf), w]), o)
    return points, dirs, B, U


def ur_calibration_from_model(model: KinematicModel, *, ur_model: str | None = None) -> URCalibrationExport:
    """The ``calibration.conf`` deltas of ``model``'s arm relative to UR's nominal DH.

    ``ur_model`` defaults to :func:`closest_ur_model` (refused beyond :data:`UR_MATCH_MM`).

    Raises
    ------
    DataError
        Not 6 revolute joints, or no UR arm within :data:`UR_MATCH_MM` of the model.
    """
    if ur_model is None:
        ur_model, err = closest_ur_model(model)
        if err > UR_MATCH_MM:
            raise DataError(
                f"not a UR arm: the nearest nominal UR ({ur_model}) is {err:.0f} mm away "
                f"(at most {UR_MATCH_MM:g} mm for a calibrated UR)",
                source=model.name,
            )
    elif ur_model not in UR_DH_M:
        raise DataError(f"not a UR model: {ur_model!r} (expected one of {', '.join(UR_DH_M)})", source=model.name)
    else:
        err = _distance_to(model, ur_model)
        if err > UR_MATCH_MM:
            raise DataError(
                f"not a UR arm of model {ur_model}: {err:.0f} mm from its nominal arm "
                f"(at most {UR_MATCH_MM:g} mm for a calibrated UR)",
                source=model.name,
            )
    points, dirs, B, U = _ur_frames(model)
    Binv = invert(B)
    p_u = points @ Binv[:3, :3].T + Binv[:3, 3]
    w_u = dirs @ Binv[:3, :3].T
    U_u = Binv @ U
    nominal = ur_dh_table(ur_model)
    nominal_mm = {k: [v * (1000.0 if k in ("a", "d") else 1.0) for v in nominal[k]] for k in ("a", "alpha", "theta")}
    dh = dh_from_lines(p_u, w_u, U_u, nominal_mm)
    deltas, table = {}, {}
    for key in ("theta", "d", "a", "alpha"):
        v = dh[key] / 1000 if key in ("a", "d") else dh[key]
        nom = np.array(nominal[key], dtype=float)
        delta = (v - nom.astype(_LD)).astype(float)
        delta[np.abs(delta) < DELTA_ZERO] = 0.0
        if key in ("a", "alpha"):
            delta[5] = 0.0  # the flange is on axis 6 by construction
        deltas[f"delta_{key}"] = tuple(float(x) for x in delta)
        table[key] = tuple(float(x) for x in nom + delta)
    from aimmcal.kinematics.fk import chain_transform

    T_uf = invert(U) @ chain_transform(model.with_base(np.eye(4)), "world", "flange", np.zeros(6))
    err = fk_error_mm(model, table, _check_configurations(), T_base_urbase=B, T_urflange_flange=T_uf)
    return URCalibrationExport(
        ur_model=ur_model,
        deltas=deltas,
        dh=table,
        T_base_urbase=B,
        T_world_urbase=model.T_world_base @ B,
        T_urflange_tcp=T_uf @ model.T_flange_tcp,
        T_urflange_flange=T_uf,
        max_fk_error_mm=err,
        message=f"{ur_model}: deltas relative to UR's nominal DH; FK agrees to {err:.2g} mm",
    )


def dh_flange_poses(dh_m: Mapping[str, Sequence[float]], q: Any) -> Array:
    """``T_base_flange(q)`` ``(N, 4, 4)`` (mm) of a standard-DH table (m, rad) in ``longdouble``."""
    qq = np.asarray(q, dtype=float).astype(_LD)
    th, d, a, al = (np.asarray(dh_m[k], dtype=float).astype(_LD) for k in ("theta", "d", "a", "alpha"))
    T = np.broadcast_to(np.eye(4, dtype=_LD), qq.shape[:-1] + (4, 4)).copy()
    for i in range(th.shape[0]):
        t = th[i] + qq[..., i]
        ct, st, ca, sa = np.cos(t), np.sin(t), np.cos(al[i]), np.sin(al[i])
        A = np.zeros(qq.shape[:-1] + (4, 4), dtype=_LD)
        A[..., 0, 0], A[..., 0, 1], A[..., 0, 2], A[..., 0, 3] = ct, -st * ca, st * sa, a[i] * 1000 * ct
        A[..., 1, 0], A[..., 1, 1], A[..., 1, 2], A[..., 1, 3] = st, ct * ca, -ct * sa, a[i] * 1000 * st
        A[..., 2, 1], A[..., 2, 2], A[..., 2, 3], A[..., 3, 3] = sa, ca, d[i] * 1000, 1
        T = T @ A
    return T


def fk_error_mm(
    model: KinematicModel,
    dh_m: Mapping[str, Sequence[float]],
    q: Any,
    *,
    T_base_urbase: Array | None = None,
    T_urflange_flange: Array | None = None,
) -> float:
    """Largest flange-position difference (mm) between ``model``'s arm and a DH table over ``q``."""
    from aimmcal.kinematics.fk import chain_transform

    T_model = chain_transform(model, "base", "flange", q)
    T_dh = dh_flange_poses(dh_m, q)
    if T_base_urbase is not None:
        T_dh = np.asarray(T_base_urbase).astype(_LD) @ T_dh
    if T_urflange_flange is not None:
        T_dh = T_dh @ np.asarray(T_urflange_flange).astype(_LD)
    return float(np.abs(T_model[..., :3, 3] - T_dh[..., :3, 3].astype(float)).max())


def calibration_conf_from_model(
    model: KinematicModel, *, template: CalibrationConf | None = None, ur_model: str | None = None
) -> tuple[CalibrationConf, URCalibrationExport]:
    """``(calibration.conf, export details)``; ``template`` (the robot's own file) keeps its other keys.

    When the template's own deltas already give the model's arm (FK within
    :data:`SAME_ARM_MM` on the 1000 check configurations), they are kept as they are, so a model
    made from a file exports that file unchanged (the conversion would only move the last digits
    of the ill-conditioned ``Δd``).
    """
    exp = ur_calibration_from_model(model, ur_model=ur_model)
    if template is None:
        return new_calibration_conf(exp.deltas), exp
    nominal = ur_dh_table(exp.ur_model)
    table = {
        k: tuple((np.array(nominal[k], dtype=float) + np.array(template.deltas[f"delta_{k}"])).tolist())
        for k in ("theta", "d", "a", "alpha")
    }
    err = fk_error_mm(
        model, table, _check_configurations(), T_base_urbase=exp.T_base_urbase, T_urflange_flange=exp.T_urflange_flange
    )
    if err <= SAME_ARM_MM:
        exp = dataclasses.replace(
            exp,
            deltas=dict(template.deltas),
            dh=table,
            max_fk_error_mm=err,
            message=f"{exp.message}; the template's deltas give the same arm ({err:.2g} mm): kept",
        )
    return template.with_deltas(exp.deltas), exp


def polyscope_tcp(T_urflange_tcp: Array) -> tuple[float, ...]:
    """PolyScope's TCP ``[x, y, z, rx, ry, rz]`` (m, rotation vector in rad) of ``T_flange_tcp`` (mm)."""
    T = np.asarray(T_urflange_tcp, dtype=float)
    rv = Rotation.from_matrix(T[:3, :3]).as_rotvec()
    return tuple(float(v) + 0.0 if abs(v) > 1e-15 else 0.0 for v in (*(T[:3, 3] / 1000.0), *rv))


# ------------------------------------------------------------------------------------ ROS YAML
def _libstdcxx_hash(data: bytes, seed: int = 0xC70F6907) -> int:
    """``std::hash<std::string>`` of libstdc++ on 64-bit (``_Hash_bytes``, a MurmurHash2 variant)."""
    mask = (1 << 64) - 1
    mul = (0xC6A4A793 << 32) + 0x5BD1E995

    def shift_mix(v: int) -> int:
        return v ^ (v >> 47)

    n = len(data)
    aligned = n & ~7
    h = (seed ^ (n * mul)) & mask
    for i in range(0, aligned, 8):
        k = (shift_mix((int.from_bytes(data[i : i + 8], "little") * mul) & mask) * mul) & mask
        h = ((h ^ k) * mul) & mask
    if n & 7:
        h = ((h ^ int.from_bytes(data[aligned:], "little")) * mul) & mask
    h = (shift_mix(h) * mul) & mask
    return shift_mix(h)


def kinematics_hash(dh_m: Mapping[str, Sequence[float]]) -> str:
    """The ``hash`` ur_robot_driver compares with the robot's (ur_client_library's ``KinematicsInfo::toHash``).

    The controller's DH (m, rad) printed per joint as ``θ d a α`` with C++'s default stream
    format (``%g``, 6 digits), hashed with libstdc++'s ``std::hash<std::string>``.

    >>> from aimmcal.kinematics.presets import ur_dh_table
    >>> kinematics_hash(ur_dh_table("ur10e"))  # default_kinematics.yaml of ur10e says the same
    'calib_5119701370761913513'
    """
    text = "".join(format(float(dh_m[k][i]), ".6g") for i in range(6) for k in ("theta", "d", "a", "alpha"))
    return f"calib_{_libstdcxx_hash(text.encode())}"


def ur_joint_origins_from_model(model: KinematicModel) -> tuple[Array, Array, Array]:
    """URDF joint origins ``(6, 4, 4)`` (mm) of ``model``'s arm from UR's base to UR's flange.

    ``T_urbase_urflange(q) = Π_i O_i · Rz(q_i)``; also returns ``T_base_urbase`` and
    ``T_urflange_flange`` (see :class:`URCalibrationExport`). Exact for any convention of
    revolute joints about ``z`` (the joint offset ``θ`` goes into ``O_i``).
    """
    from aimmcal.kinematics.fk import chain_transform

    points, dirs, B, U = _ur_frames(model)
    arm = model.with_base(np.eye(4))
    q0 = np.zeros(6)
    K = [B]
    for j in range(6):  # frame right after joint j's variable element, at q = 0
        K.append(_after_joint(arm, j, q0))
    origins = [invert(K[j]) @ K[j + 1] for j in range(6)]
    origins[5] = invert(K[5]) @ U  # UR's flange differs from K_6 by a rotation about / shift along axis 6
    T_uf = invert(U) @ chain_transform(arm, "world", "flange", q0)
    return np.array(origins), B, T_uf


def _after_joint(model: KinematicModel, j: int, q: Array) -> Array:
    from aimmcal.kinematics.fk import _right_multiply

    M = np.zeros((1, 3, 4))
    M[0, 0, 0] = M[0, 1, 1] = M[0, 2, 2] = 1.0
    for e in model.elements:
        v = model.parameters[e.parameter] + (q[e.joint] if e.joint is not None else 0.0)
        _right_multiply(M, e, np.array([v]))
        if e.joint == j:
            if e.kind != "Rz":
                raise DataError(f"joint {j + 1} does not turn about z", source=model.name)
            break
    T = np.eye(4)
    T[:3] = M[0]
    return T


def ur_ros_kinematics(model: KinematicModel, *, ur_model: str | None = None) -> tuple[dict[str, Any], URCalibrationExport]:
    """``ur_calibration``'s YAML document of ``model``'s arm and the export details.

    ``kinematics: {shoulder: {x, y, z, roll, pitch, yaw}, …, wrist_3: …, hash: calib_…}`` in
    metres and URDF rpy (``R = Rz(yaw)·Ry(pitch)·Rx(roll)``), read by ur_description as
    ``kinematics_params``; the hash is :func:`kinematics_hash` of the DH the controller holds
    once the exported ``calibration.conf`` is installed.
    """
    exp = ur_calibration_from_model(model, ur_model=ur_model)
    origins, _, _ = ur_joint_origins_from_model(model)
    rpy = Rotation.from_matrix(origins[:, :3, :3]).as_euler("xyz")
    kin: dict[str, Any] = {}
    for k, link in enumerate(UR_LINKS):
        x, y, z = (float(v) for v in origins[k, :3, 3] / 1000.0)
        kin[link] = {"x": x, "y": y, "z": z, "roll": float(rpy[k, 0]), "pitch": float(rpy[k, 1]), "yaw": float(rpy[k, 2])}
    kin["hash"] = kinematics_hash(exp.dh)
    return {"kinematics": kin}, exp


def ur_ros_kinematics_text(doc: Mapping[str, Any], *, comment: str = "") -> str:
    """The YAML text of :func:`ur_ros_kinematics`'s document (full precision)."""
    from aimmcal.io.yaml_io import dump_yaml

    head = "# ur_calibration kinematics (ur_description kinematics_params): metres, URDF rpy in radians\n"
    if comment:
        head += "".join(f"# {line}\n" for line in comment.splitlines())
    return head + dump_yaml(dict(doc), sort_keys=False, default_flow_style=False)
