"""Controller joint conventions: the robot controller's axis values versus the model's joint variables.

A kinematic model's joint variable ``q`` is whatever makes its chain simple; a controller
shows its own axis values (KUKA ``A1…A6``, ABB ``axis 1…6``, FANUC ``J1…J6``), which differ
by a sign and an offset per joint:

``q_model = sign · a_controller + offset``    (rad, or mm for a prismatic joint)

For the ``kuka-kr500`` preset (Jian et al.'s Hayati model) the upper arm is vertical and the
forearm horizontal at ``q = 0`` while KUKA's home has ``A2 = −90°, A3 = +90°``: ``q2 = A2 + 90°``,
``q3 = A3 − 90°``, the other axes equal (:data:`KR500_CONTROLLER`).

A robot file declares its mapping under ``controller`` (``docs/robots.md``)::

    controller:
      name: KUKA KR C4
      axes:                             # one entry per joint, in joint order
        - {name: A1, sign: 1, offset: 0}
        - {name: A2, sign: 1, offset: 90}   # file's angle unit (deg by default)
        ...

Measurement CSVs may then hold controller values (``aimmcal calibrate --joint-values
controller``); :func:`to_model` / :func:`to_controller` convert batches ``(..., n_joints)``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.io.values import finite_number
from aimmcal.transforms import Array


@dataclass(frozen=True, eq=False)
class ControllerMapping:
    """``q_model = sign · a_controller + offset`` per joint.

    Attributes
    ----------
    controller : str
        The controller's name (free text, e.g. ``"KUKA KR C4"``).
    names : tuple of str
        The controller's axis names, in joint order (``"A1"`` …).
    sign : (n_joints,) array of ±1
    offset : (n_joints,) array
        rad for revolute joints, mm for prismatic ones.
    """

    controller: str
    names: tuple[str, ...]
    sign: Array
    offset: Array

    def __post_init__(self) -> None:
        sign = np.array(self.sign, dtype=float)
        offset = np.array(self.offset, dtype=float)
        n = len(self.names)
        if sign.shape != (n,) or offset.shape != (n,):
            raise DataError(f"{n} axis names but sign {sign.shape} and offset {offset.shape}", source="controller")
        if not np.isin(sign, (-1.0, 1.0)).all():
            raise DataError(f"each sign must be 1 or -1, got {sign.tolist()}", source="controller")
        if not np.isfinite(offset).all():
            raise DataError("offsets must be finite", source="controller")
        if len(set(self.names)) != n:
            raise DataError(f"axis names must be unique, got {list(self.names)}", source="controller")
        sign.setflags(write=False)
        offset.setflags(write=False)
        object.__setattr__(self, "sign", sign)
        object.__setattr__(self, "offset", offset)

    @property
    def n_joints(self) -> int:
        return len(self.names)

    @classmethod
    def identity(cls, n_joints: int, controller: str = "model") -> ControllerMapping:
        """The mapping of a controller whose axis values are the model's ``q1…qn``."""
        return cls(controller, tuple(f"q{j + 1}" for j in range(n_joints)), np.ones(n_joints), np.zeros(n_joints))


def to_model(mapping: ControllerMapping, a: ArrayLike) -> Array:
    """Model joint values ``q = sign · a + offset`` ``(..., n)`` from controller values ``a`` (rad, mm).

    Examples
    --------
    >>> q = to_model(KR500_CONTROLLER, np.deg2rad([0, -90, 90, 0, 0, 0]))   # KUKA's home
    >>> np.rad2deg(q).round(9).tolist()
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    """
    a = _check(mapping, a)
    return mapping.sign * a + mapping.offset


def to_controller(mapping: ControllerMapping, q: ArrayLike) -> Array:
    """Controller axis values ``a = sign · (q − offset)`` ``(..., n)`` from model values ``q`` (rad, mm)."""
    q = _check(mapping, q)
    return mapping.sign * (q - mapping.offset)


def _check(mapping: ControllerMapping, x: ArrayLike) -> Array:
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != mapping.n_joints:
        raise DataError(f"expected joint values of shape (..., {mapping.n_joints}), got {arr.shape}", source="controller")
    return arr


def mapping_from_dict(
    raw: Any, joint_types: Sequence[str], *, angle_scale: float, length_scale: float, source: str
) -> ControllerMapping:
    """Parse a robot file's ``controller`` entry (module docs); offsets scaled to rad / mm."""
    where = f"{source}: controller"
    if not isinstance(raw, Mapping):
        raise DataError(f"expected a mapping with 'axes', got {type(raw).__name__}", source=where)
    bad = set(raw) - {"name", "axes"}
    if bad:
        raise DataError(f"unknown key(s) {sorted(bad)} (expected name, axes)", source=where)
    axes = raw.get("axes")
    if not isinstance(axes, list) or len(axes) != len(joint_types):
        got = len(axes) if isinstance(axes, list) else type(axes).__name__
        raise DataError(f"'axes' must list one entry per joint ({len(joint_types)}), got {got}", source=where)
    names, signs, offsets = [], [], []
    for j, (ax, jtype) in enumerate(zip(axes, joint_types, strict=True)):
        w = f"{where}.axes[{j}]"
        if not isinstance(ax, Mapping):
            raise DataError(f"expected {{name, sign, offset}}, got {type(ax).__name__}", source=w)
        bad = set(ax) - {"name", "sign", "offset"}
        if bad:
            raise DataError(f"unknown key(s) {sorted(bad)} (expected name, sign, offset)", source=w)
        sign = finite_number(ax.get("sign", 1), f"{w}.sign")
        if sign not in (-1.0, 1.0):
            raise DataError(f"sign must be 1 or -1, got {ax.get('sign')!r}", source=f"{w}.sign")
        scale = angle_scale if jtype == "revolute" else length_scale
        names.append(str(ax.get("name", f"A{j + 1}")))
        signs.append(sign)
        offsets.append(finite_number(ax.get("offset", 0), f"{w}.offset") * scale)
    if len(set(names)) != len(names):
        raise DataError(f"axis names must be unique, got {names}", source=where)
    return ControllerMapping(str(raw.get("name", "controller")), tuple(names), np.array(signs), np.array(offsets))


def mapping_to_dict(mapping: ControllerMapping, joint_types: Sequence[str]) -> dict[str, Any]:
    """The robot-file entry of ``mapping`` (offsets in degrees / mm)."""
    axes = []
    for name, s, o, t in zip(mapping.names, mapping.sign, mapping.offset, joint_types, strict=True):
        axes.append({"name": name, "sign": int(s), "offset": float(np.rad2deg(o) if t == "revolute" else o)})
    return {"name": mapping.controller, "axes": axes}


#: KUKA KR500 (KR C4 axis values A1…A6) for the ``kuka-kr500`` preset's joint variables.
#: The offsets follow from the preset's zero pose; the signs are +1, as the preset's limits
#: (data-sheet ranges shifted by the offsets) assume. Check a real cell by jogging one axis.
KR500_CONTROLLER = ControllerMapping(
    "KUKA KR C4", ("A1", "A2", "A3", "A4", "A5", "A6"), np.ones(6), np.deg2rad([0.0, 90.0, -90.0, 0.0, 0.0, 0.0])
)
