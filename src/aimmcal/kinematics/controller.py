"""Controller joint conventions: the robot controller's axis values versus the model's joint variables.

A kinematic model's joint variable ``q`` is whatever makes its chain simple; a controller
shows its own axis values (KUKA ``A1…A6``, ABB ``axis 1…6``, FANUC ``J1…J6``), which differ
by a sign and an offset per joint:

``q_model = sign · a_controller + offset``    (rad, or mm for a prismatic joint)

For the ``kuka-kr500`` preset (Jian et al.'s Hayati model) the upper arm is vertical and the
forearm horizontal at ``q = 0`` while KUKA's home has ``A2 = −90°, A3 = +90°``: ``q2 = A2 + 90°``,
``q3 = A3 − 90°``, the other axes equal (:data:`KR500_CONTROLLER`).

A robot file declares its mapping under ``controller`` (``docs/robots.md``; read by
:mod:`aimmcal.io.robot_info`)::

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

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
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


#: KUKA KR500 (KR C4 axis values A1…A6) for the ``kuka-kr500`` preset's joint variables.
#: The offsets follow from the preset's zero pose; the signs are +1, as the preset's limits
#: (data-sheet ranges shifted by the offsets) assume. Check a real cell by jogging one axis.
KR500_CONTROLLER = ControllerMapping(
    "KUKA KR C4", ("A1", "A2", "A3", "A4", "A5", "A6"), np.ones(6), np.deg2rad([0.0, 90.0, -90.0, 0.0, 0.0, 0.0])
)
