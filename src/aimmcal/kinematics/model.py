"""The kinematic model: an immutable chain of elementary transforms.

A serial arm is described as data: a flat sequence of elementary transforms
(``Rx``, ``Ry``, ``Rz``, ``Tx``, ``Ty``, ``Tz``), each driven by one named geometric
parameter and, for the joint elements, by a joint variable added to it. Standard DH,
Craig's modified DH and Hayati's form are all just different element sequences, so
nothing in the algorithms depends on the convention, and every geometric term is a
parameter even when its nominal value is zero (``beta`` included).

The chain is

``T_world_tcp = T_world_base · Π_i T_{i-1}_i(q_i) · T_flange_tcp``      (paper eq. 9)

with

* ``T_world_base = Tx(x)·Ty(y)·Tz(z)·Rx(rx)·Ry(ry)·Rz(rz)`` — parameters ``base.x … base.rz``
  (the paper's wdx, wdy, wdz, wγx, wγy, wγz); the rotation is intrinsic X-Y-Z, i.e.
  ``Rotation.from_euler("XYZ", [rx, ry, rz])``. The last rotation, ``Rz``, is about the
  base z axis, which makes ``base.rz`` and ``joint1.theta`` exactly dependent.
* joint ``i`` (1-based), by convention:

  ========  ==============================================  ===========================
  hayati    ``Rz(θ+q)·Tz(d)·Rx(α)·Tx(a)·Ry(β)``  (eq. 8)     theta, d, alpha, a, beta
  dh        ``Rz(θ+q)·Tz(d)·Tx(a)·Rx(α)``                   theta, d, a, alpha
  mdh       ``Rx(α)·Tx(a)·Rz(θ+q)·Tz(d)``  (Craig)          alpha, a, theta, d
  ========  ==============================================  ===========================

  For a prismatic joint the variable is added to ``d`` instead of ``theta``.
* ``T_flange_tcp = Tx(x)·Ty(y)·Tz(z)`` (paper: edx, edy, edz), optionally followed by
  ``Rx(rx)·Ry(ry)·Rz(rz)`` for a full 6-DoF tool.

Parameter names are ``"joint2.beta"``, ``"base.rz"``, ``"tool.z"``. Values are millimetres
and radians.

Two optional extensions add parameters *after* the tool (a model without them has exactly the
parameters above):

* **targets** — further points measured on the flange (e.g. several SMRs on one tool plate),
  each with its own point ``tool[ID].x, tool[ID].y, tool[ID].z`` (mm, flange frame). FK takes a
  per-configuration ``target`` (ids, ``""`` = the TCP ``tool.*``); see :meth:`KinematicModel.target_codes`.
* **a load model** (:class:`aimmcal.kinematics.compliance.LoadModel`) — joint compliance
  ``Δq_j = c_j · τ_j(q)`` with one parameter ``jointJ.c`` (rad/(N·m)) per revolute joint,
  default 0; see :mod:`aimmcal.kinematics.compliance`.
* **transmission harmonics** — a per-joint angular transmission error as a Fourier series of the
  joint angle, ``Δq_j = Σ_h (s_jh sin(h q_j) + c_jh cos(h q_j))``, parameters ``jointJ.sinH`` and
  ``jointJ.cosH`` (rad) for the revolute joints and orders a model is built with (none by default);
  see :mod:`aimmcal.kinematics.transmission`.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.transforms import Array

if TYPE_CHECKING:
    from aimmcal.kinematics.compliance import LoadModel

#: Elementary transform kinds: rotation or translation about/along x, y, z.
ELEMENT_KINDS = ("Rx", "Ry", "Rz", "Tx", "Ty", "Tz")

#: Per-joint conventions: sequence of (kind, parameter) pairs; the joint variable enters
#: ``theta`` (revolute) or ``d`` (prismatic).
JOINT_CONVENTIONS: Mapping[str, tuple[tuple[str, str], ...]] = {
    "hayati": (("Rz", "theta"), ("Tz", "d"), ("Rx", "alpha"), ("Tx", "a"), ("Ry", "beta")),
    "dh": (("Rz", "theta"), ("Tz", "d"), ("Tx", "a"), ("Rx", "alpha")),
    "mdh": (("Rx", "alpha"), ("Tx", "a"), ("Rz", "theta"), ("Tz", "d")),
}

JOINT_TYPES = ("revolute", "prismatic")

BASE_PARAMETERS = (("Tx", "x"), ("Ty", "y"), ("Tz", "z"), ("Rx", "rx"), ("Ry", "ry"), ("Rz", "rz"))
TOOL_POINT_PARAMETERS = (("Tx", "x"), ("Ty", "y"), ("Tz", "z"))
TOOL_ROTATION_PARAMETERS = (("Rx", "rx"), ("Ry", "ry"), ("Rz", "rz"))

ANGULAR_PARAMETERS = frozenset({"theta", "alpha", "beta", "rx", "ry", "rz"})

#: Name of the compliance parameter of a joint: ``joint2.c`` (rad/(N·m)).
COMPLIANCE_KEY = "c"

#: Parameters of the payload's centre of mass in the flange frame (mm), present when the load has a
#: payload mass: ``payload.x``, ``payload.y``, ``payload.z``.
PAYLOAD_PARAMETERS = ("payload.x", "payload.y", "payload.z")

#: Highest harmonic order of a transmission term (``jointJ.sin1`` … ``jointJ.sin8``).
MAX_HARMONIC = 8

_TRANSMISSION_NAME = re.compile(r"^joint([1-9][0-9]*)\.(sin|cos)([1-9][0-9]*)$")

_TARGET_FORBIDDEN = set(".[], \t\n\"'#:")


def target_parameter_name(target: str, axis: str) -> str:
    """Name of a target's tool-point coordinate: ``tool[B].x``."""
    return f"tool[{target}].{axis}"


def transmission_parameter_name(joint: int, kind: str, order: int) -> str:
    """Name of a transmission harmonic's amplitude: ``joint2.sin1`` (``kind`` "sin" or "cos", joint 1-based)."""
    return f"joint{joint}.{kind}{order}"


def parse_transmission_name(name: str) -> tuple[int, str, int] | None:
    """``(joint (1-based), "sin" | "cos", order)`` of a transmission parameter name, else None."""
    m = _TRANSMISSION_NAME.match(name)
    return None if m is None else (int(m.group(1)), m.group(2), int(m.group(3)))


def check_target_id(target: object, where: str) -> str:
    """A valid target id (non-empty, no ``. [ ] ,`` quotes, ``#``, ``:`` or white space) or DataError."""
    if not isinstance(target, str) or not target or set(target) & _TARGET_FORBIDDEN:
        raise DataError(f"target id must be a non-empty word without . [ ] , : # quotes or spaces, got {target!r}", source=where)
    return target


@dataclass(frozen=True)
class Element:
    """One elementary transform of the chain.

    Attributes
    ----------
    kind : str
        One of :data:`ELEMENT_KINDS`.
    parameter : int
        Index of the parameter (in :attr:`KinematicModel.parameter_names`) giving its value.
    joint : int or None
        Index (0-based) of the joint variable added to the parameter, or None.
    """

    kind: str
    parameter: int
    joint: int | None = None

    @property
    def axis(self) -> int:
        return "xyz".index(self.kind[1])

    @property
    def is_rotation(self) -> bool:
        return self.kind[0] == "R"


@dataclass(frozen=True)
class JointSpec:
    """Description of one joint as written in a robot file (values in mm and rad)."""

    convention: str
    type: str
    values: Mapping[str, float]
    limits: tuple[float, float]


def _readonly(a: ArrayLike) -> Array:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


def _add_elements(
    names: list[str], values: list[float], elements: list[Element], prefix: str, layout, given: Sequence[float]
) -> None:
    """Append the fixed (non-joint) elements of ``layout`` with the values ``given`` (base or tool)."""
    for (kind, pname), v in zip(layout, given, strict=True):
        elements.append(Element(kind, len(names)))
        names.append(f"{prefix}.{pname}")
        values.append(float(v))


def _add_joint(names: list[str], values: list[float], elements: list[Element], robot: str, j: int, spec: JointSpec) -> None:
    """Append joint ``j`` (0-based)'s elements in its convention's layout (missing values 0)."""
    if spec.convention not in JOINT_CONVENTIONS:
        raise DataError(
            f"unknown convention {spec.convention!r} (expected one of {sorted(JOINT_CONVENTIONS)})",
            source=f"{robot}: joint{j + 1}",
        )
    if spec.type not in JOINT_TYPES:
        raise DataError(f"unknown joint type {spec.type!r} (expected revolute or prismatic)", source=f"{robot}: joint{j + 1}")
    layout = JOINT_CONVENTIONS[spec.convention]
    known = {p for _, p in layout}
    extra = set(spec.values) - known
    if extra:
        raise DataError(
            f"unknown parameter(s) {sorted(extra)} for convention {spec.convention} (expected {sorted(known)})",
            source=f"{robot}: joint{j + 1}",
        )
    variable = "theta" if spec.type == "revolute" else "d"
    for kind, pname in layout:
        elements.append(Element(kind, len(names), j if pname == variable else None))
        names.append(f"joint{j + 1}.{pname}")
        values.append(float(spec.values.get(pname, 0.0)))


def _add_targets(names: list[str], values: list[float], robot: str, tools: Mapping[str, Sequence[float]]) -> None:
    """Append the ``tool[ID].x/y/z`` of every further measured point."""
    for t, point in tools.items():
        check_target_id(t, f"{robot}: tools")
        if len(point) != 3:
            raise DataError(f"a target needs 3 values (x, y, z), got {len(point)}", source=f"{robot}: tools.{t}")
        for a, v in zip("xyz", point, strict=True):
            names.append(target_parameter_name(t, a))
            values.append(float(v))


def _add_load(
    names: list[str], values: list[float], robot: str, joints: Sequence[JointSpec], load: LoadModel, compliance: Mapping[int, float]
) -> None:
    """Append every revolute joint's compliance (the given values, else 0) and the payload's centre of mass."""
    for j, spec in enumerate(joints):
        if spec.type == "revolute":
            names.append(f"joint{j + 1}.{COMPLIANCE_KEY}")
            values.append(0.0)
    for j, v in compliance.items():
        key = f"joint{j}.{COMPLIANCE_KEY}"
        if key not in names:
            raise DataError(f"no compliance parameter {key} (revolute joints 1..{len(joints)} have one)", source=robot)
        values[names.index(key)] = float(v)
    if load.payload_kg > 0:
        names.extend(PAYLOAD_PARAMETERS)
        values.extend(float(v) for v in load.payload_com_mm)


def _transmission_terms(robot: str, joints: Sequence[JointSpec], transmission: Mapping[str, float]) -> list[tuple[int, int]]:
    """The ``(joint (1-based), order)`` terms named in ``transmission``, sorted (checked: revolute joints,
    orders ``1 … MAX_HARMONIC``)."""
    terms = set()
    for key in transmission:
        parsed = parse_transmission_name(str(key))
        if parsed is None:
            raise DataError(f"a transmission parameter is named jointJ.sinH or jointJ.cosH, got {key!r}", source=robot)
        j, _, h = parsed
        if not 1 <= j <= len(joints) or joints[j - 1].type != "revolute":
            raise DataError(f"{key}: no revolute joint {j} (joints 1..{len(joints)})", source=robot)
        if h > MAX_HARMONIC:
            raise DataError(f"{key}: harmonic order {h} above {MAX_HARMONIC}", source=robot)
        terms.add((j, h))
    return sorted(terms)


def _add_transmission(
    names: list[str], values: list[float], robot: str, joints: Sequence[JointSpec], transmission: Mapping[str, float]
) -> None:
    """Append ``jointJ.sinH, jointJ.cosH`` of every term named in ``transmission`` (the given values, else 0)."""
    for j, h in _transmission_terms(robot, joints, transmission):
        for kind in ("sin", "cos"):
            key = transmission_parameter_name(j, kind, h)
            names.append(key)
            values.append(float(transmission.get(key, 0.0)))


def _harmonic_table(names: Sequence[str]) -> tuple[tuple[int, int, int, int], ...]:
    """``(joint (0-based), order, sin index, cos index)`` of every transmission term among ``names``."""
    index = {n: i for i, n in enumerate(names)}
    terms = []
    for i, n in enumerate(names):
        parsed = parse_transmission_name(n)
        if parsed is not None and parsed[1] == "sin":
            j, _, h = parsed
            cos = index.get(transmission_parameter_name(j, "cos", h))
            if cos is None:
                raise DataError(f"transmission term {n} has no {transmission_parameter_name(j, 'cos', h)}", source=n)
            terms.append((j - 1, h, i, cos))
    return tuple(terms)


def _joint_limits(robot: str, joints: Sequence[JointSpec]) -> Array:
    """The limits ``(n, 2)``, finite with lower < upper."""
    limits = np.array([spec.limits for spec in joints], dtype=float)
    if not np.isfinite(limits).all() or (limits[:, 0] >= limits[:, 1]).any():
        j = int(np.argmax(~np.isfinite(limits).all(axis=1) | (limits[:, 0] >= limits[:, 1])))
        raise DataError(f"joint limits must be finite with lower < upper, got {limits[j]}", source=f"{robot}: joint{j + 1}")
    return limits


@dataclass(frozen=True, eq=False)
class KinematicModel:
    """Immutable kinematic description of an arm with its base, tool, targets and load.

    Build one with :meth:`from_joints` (or load a robot file with
    :func:`aimmcal.kinematics.load_robot`); never mutate it — :meth:`with_parameters`,
    :meth:`with_base` and :meth:`with_tool` return new models.

    Attributes
    ----------
    name : str
    parameter_names : tuple of str
        Names of all geometric parameters, in vector order: base, joints, tool.
    parameters : (p,) array
        Their values (mm, rad). Read-only.
    elements : tuple of Element
        The chain, from world to tcp.
    n_joints : int
    joint_types : tuple of str
    conventions : tuple of str
        Convention of each joint.
    joint_limits : (n_joints, 2) array
        Lower and upper limit of each joint variable (rad or mm). Read-only.
    n_base_elements, n_tool_elements : int
        How many leading / trailing elements form ``T_world_base`` / ``T_flange_tcp``.
    targets : tuple of str
        Ids of further measured points on the flange (parameters ``tool[ID].x/y/z``); empty
        for a model with one tool point.
    load : LoadModel or None
        Gravity load model for joint compliance (parameters ``jointJ.c``); None = rigid arm.
    harmonic_terms : tuple of (joint, order, sin index, cos index)
        The transmission terms (joint 0-based) and their parameters' indices, from the parameter
        names (empty for a model without ``jointJ.sinH``/``jointJ.cosH``).
    """

    name: str
    parameter_names: tuple[str, ...]
    parameters: Array
    elements: tuple[Element, ...]
    n_joints: int
    joint_types: tuple[str, ...]
    conventions: tuple[str, ...]
    joint_limits: Array
    n_base_elements: int = 6
    n_tool_elements: int = 3
    targets: tuple[str, ...] = ()
    load: LoadModel | None = None
    _index: Mapping[str, int] = field(default_factory=dict, repr=False, compare=False)
    harmonic_terms: tuple[tuple[int, int, int, int], ...] = field(default=(), repr=False, compare=False, init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "parameters", _readonly(self.parameters))
        object.__setattr__(self, "joint_limits", _readonly(self.joint_limits))
        object.__setattr__(self, "_index", {n: i for i, n in enumerate(self.parameter_names)})
        object.__setattr__(self, "harmonic_terms", _harmonic_table(self.parameter_names))
        if self.targets or self.load is not None:
            object.__setattr__(self, "targets", tuple(self.targets))
            for t in self.targets:
                for a in "xyz":
                    if target_parameter_name(t, a) not in self._index:
                        raise DataError(f"target {t!r} has no parameter {target_parameter_name(t, a)}", source=self.name)
            if self.load is not None:
                self.load.check_for(self)
        if self.parameters.shape != (len(self.parameter_names),):
            raise DataError(f"{len(self.parameter_names)} parameter names but {self.parameters.shape} values", source=self.name)
        if not np.isfinite(self.parameters).all():
            bad = self.parameter_names[int(np.argmax(~np.isfinite(self.parameters)))]
            raise DataError("parameter value is not finite", source=f"{self.name}: {bad}")

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_joints(
        cls,
        name: str,
        joints: Sequence[JointSpec],
        *,
        base: Sequence[float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        tool: Sequence[float] = (0.0, 0.0, 0.0),
        tools: Mapping[str, Sequence[float]] | None = None,
        load: LoadModel | None = None,
        compliance: Mapping[int, float] | None = None,
        transmission: Mapping[str, float] | None = None,
    ) -> KinematicModel:
        """Build a model from joint descriptions.

        Parameters
        ----------
        name : str
        joints : sequence of JointSpec
            Per joint: convention (``"hayati"``, ``"dh"``, ``"mdh"``), type, parameter values
            (mm, rad; missing ones default to 0) and joint limits.
        base : 6 floats
            ``x, y, z`` (mm), ``rx, ry, rz`` (rad) of ``T_world_base``.
        tool : 3 or 6 floats
            Tool point ``x, y, z`` (mm) in the flange frame, optionally ``rx, ry, rz`` (rad).
        tools : mapping target id -> 3 floats, optional
            Further measured points in the flange frame (mm); parameters ``tool[ID].x/y/z``.
        load : LoadModel, optional
            Gravity load for joint compliance; adds ``jointJ.c`` (rad/(N·m)) for every revolute
            joint and, when it has a payload mass, ``payload.x/y/z`` (its centre of mass in the
            flange frame, mm, starting at the load's ``payload_com_mm``). Its reference geometry
            defaults to this model's geometry.
        compliance : mapping joint (1-based) -> c (rad/(N·m)), optional
            Compliance values (needs ``load``); missing joints are 0.
        transmission : mapping name -> value (rad), optional
            Transmission harmonics ``jointJ.sinH``/``jointJ.cosH`` (revolute joints, orders 1 … 8):
            each term named adds both its sine and cosine parameters (the one not given is 0), after
            every other parameter, sorted by joint and order.
        """
        if len(base) != 6:
            raise DataError(f"base needs 6 values (x, y, z, rx, ry, rz), got {len(base)}", source=name)
        if len(tool) not in (3, 6):
            raise DataError(f"tool needs 3 (point) or 6 (pose) values, got {len(tool)}", source=name)
        if not joints:
            raise DataError("a robot needs at least one joint", source=name)
        names: list[str] = []
        values: list[float] = []
        elements: list[Element] = []
        _add_elements(names, values, elements, "base", BASE_PARAMETERS, base)
        for j, spec in enumerate(joints):
            _add_joint(names, values, elements, name, j, spec)
        _add_elements(
            names, values, elements, "tool", TOOL_POINT_PARAMETERS + (TOOL_ROTATION_PARAMETERS if len(tool) == 6 else ()), tool
        )
        _add_targets(names, values, name, tools or {})
        if compliance and load is None:
            raise DataError("compliance values need a load model", source=name)
        if load is not None:
            _add_load(names, values, name, joints, load, compliance or {})
        if transmission:
            _add_transmission(names, values, name, joints, transmission)
        limits = _joint_limits(name, joints)
        return cls(
            name=name,
            parameter_names=tuple(names),
            parameters=np.array(values),
            elements=tuple(elements),
            n_joints=len(joints),
            joint_types=tuple(s.type for s in joints),
            conventions=tuple(s.convention for s in joints),
            joint_limits=limits,
            n_base_elements=6,
            n_tool_elements=len(tool),
            targets=tuple(tools or ()),
            load=None if load is None else load.with_reference_from(np.array(values), tuple(elements), len(tool)),
        )

    # ------------------------------------------------------------------ access
    @property
    def n_parameters(self) -> int:
        return len(self.parameter_names)

    def index(self, names: str | Sequence[str]) -> int | list[int]:
        """Vector index of one parameter name, or a list of indices for several.

        Raises
        ------
        DataError
            For a name the model does not have (the message lists a few valid ones).
        """
        if isinstance(names, str):
            try:
                return self._index[names]
            except KeyError:
                raise DataError(
                    f"unknown parameter {names!r} (this robot has e.g. {', '.join(self.parameter_names[:3])}, "
                    f"…, {self.parameter_names[-1]})",
                    source=self.name,
                ) from None
        return [self.index(n) for n in names]  # type: ignore[misc]

    def __getitem__(self, name: str) -> float:
        return float(self.parameters[self.index(name)])

    def as_dict(self) -> dict[str, float]:
        """Parameter values by name (mm, rad)."""
        return dict(zip(self.parameter_names, self.parameters.tolist(), strict=True))

    def is_angular(self, name: str) -> bool:
        """True if the parameter is a geometric angle (rad), False for a length (mm), a compliance or a
        transmission amplitude (an angle too, but of the joint error, not of the geometry)."""
        return name.split(".", 1)[1] in ANGULAR_PARAMETERS

    @staticmethod
    def is_compliance(name: str) -> bool:
        """True for a joint compliance parameter ``jointJ.c`` (rad/(N·m))."""
        return name.startswith("joint") and name.endswith(f".{COMPLIANCE_KEY}")

    @staticmethod
    def is_payload(name: str) -> bool:
        """True for a payload centre-of-mass parameter ``payload.x/y/z`` (mm, flange frame)."""
        return name in PAYLOAD_PARAMETERS

    @staticmethod
    def is_transmission(name: str) -> bool:
        """True for a transmission harmonic ``jointJ.sinH`` / ``jointJ.cosH`` (rad)."""
        return parse_transmission_name(name) is not None

    @classmethod
    def is_non_geometric(cls, name: str) -> bool:
        """True for a compliance, payload or transmission parameter (what a rigid-chain model does not have)."""
        return cls.is_compliance(name) or cls.is_payload(name) or cls.is_transmission(name)

    @property
    def payload_parameter_names(self) -> tuple[str, ...]:
        """``payload.x/y/z`` (empty without a load with a payload mass)."""
        return tuple(n for n in self.parameter_names if self.is_payload(n))

    @property
    def non_geometric_parameter_names(self) -> tuple[str, ...]:
        """Compliances, payload parameters, then transmission harmonics."""
        return self.compliance_parameter_names + self.payload_parameter_names + self.transmission_parameter_names

    @property
    def transmission_parameter_names(self) -> tuple[str, ...]:
        """``jointJ.sinH``, ``jointJ.cosH`` names, in vector order (empty without transmission terms)."""
        return tuple(n for n in self.parameter_names if self.is_transmission(n))

    @property
    def transmission_terms(self) -> tuple[tuple[int, int], ...]:
        """``(joint (1-based), order)`` of every transmission term."""
        return tuple((j + 1, h) for j, h, _, _ in self.harmonic_terms)

    def payload_com(self, parameters: ArrayLike | None = None) -> Array | None:
        """Payload centre of mass in the flange frame ``(3,)`` (mm) from the parameters; None without one."""
        if "payload.x" not in self._index:
            return None
        p = self.parameters if parameters is None else np.asarray(parameters, dtype=float)
        return p[[self._index[n] for n in PAYLOAD_PARAMETERS]]

    @property
    def compliance_parameter_names(self) -> tuple[str, ...]:
        """``jointJ.c`` names (empty without a load model)."""
        return tuple(n for n in self.parameter_names if self.is_compliance(n))

    @property
    def geometric_parameter_names(self) -> tuple[str, ...]:
        """All parameters except the compliances, the payload and the transmission harmonics (the default
        identification candidates)."""
        return tuple(n for n in self.parameter_names if not self.is_non_geometric(n))

    @property
    def target_parameter_names(self) -> tuple[str, ...]:
        """``tool[ID].x/y/z`` of every target, in order."""
        return tuple(target_parameter_name(t, a) for t in self.targets for a in "xyz")

    def compliance_vector(self, parameters: ArrayLike | None = None) -> Array:
        """Compliance ``c`` per joint ``(n_joints,)`` (rad/(N·m); 0 for joints without a parameter)."""
        p = self.parameters if parameters is None else np.asarray(parameters, dtype=float)
        c = np.zeros(self.n_joints)
        for j in range(self.n_joints):
            i = self._index.get(f"joint{j + 1}.{COMPLIANCE_KEY}")
            if i is not None:
                c[j] = p[i]
        return c

    def target_point_table(self) -> Array:
        """Parameter indices ``(1 + n_targets, 3)`` of each target's x, y, z; row 0 is the TCP ``tool.*``."""
        rows = [self.index(["tool.x", "tool.y", "tool.z"])]
        rows += [self.index([target_parameter_name(t, a) for a in "xyz"]) for t in self.targets]
        return np.array(rows, dtype=int)

    def target_codes(self, target: ArrayLike, *, source: str = "target", rows: ArrayLike | None = None) -> Array:
        """Integer codes of per-configuration target ids: 0 for ``""`` (the TCP), k for ``targets[k - 1]``.

        Integer input is checked to lie in ``0 … n_targets`` and returned as is.

        Raises
        ------
        DataError
            An id that is not one of :attr:`targets` (naming ``source`` and the row).
        """
        arr = np.asarray(target)
        where = np.arange(arr.size) if rows is None else np.asarray(rows)
        if arr.dtype.kind in "iu":
            bad = (arr < 0) | (arr > len(self.targets))
            if bad.any():
                i = int(np.argmax(bad.ravel()))
                raise DataError(
                    f"target code {int(arr.ravel()[i])} out of range 0..{len(self.targets)}", source=f"{source}:{where.ravel()[i]}"
                )
            return arr.astype(int)
        lookup = {"": 0, **{t: k + 1 for k, t in enumerate(self.targets)}}
        flat = arr.ravel()
        ids, inverse = np.unique(flat.astype(str), return_inverse=True)
        codes = np.empty(len(ids), dtype=int)
        for u, t in enumerate(ids):
            if t not in lookup:
                i = int(np.argmax(flat.astype(str) == t))
                known = ", ".join(self.targets) if self.targets else "none: the robot file has no 'tools:'"
                raise DataError(
                    f"unknown target {str(t)!r} (targets of {self.name}: {known})", source=f"{source}:{where.ravel()[i]}"
                )
            codes[u] = lookup[t]
        return codes[inverse].reshape(arr.shape)

    @property
    def angular_mask(self) -> Array:
        """Boolean mask of angular parameters, in vector order."""
        return np.array([self.is_angular(n) for n in self.parameter_names])

    @property
    def base_parameter_names(self) -> tuple[str, ...]:
        return self.parameter_names[: self.n_base_elements]

    @property
    def tool_parameter_names(self) -> tuple[str, ...]:
        """``tool.x … tool.z`` [``tool.rx … tool.rz``]: the TCP (not the targets)."""
        start = len(self.elements) - self.n_tool_elements
        return self.parameter_names[start : len(self.elements)]

    @property
    def T_world_base(self) -> Array:
        """Pose of the base in the world, ``(4, 4)``."""
        from aimmcal.kinematics.fk import chain_transform

        return chain_transform(self, "world", "base")

    @property
    def T_flange_tcp(self) -> Array:
        """Pose of the tool centre point in the flange frame, ``(4, 4)``."""
        from aimmcal.kinematics.fk import chain_transform

        return chain_transform(self, "flange", "tcp")

    def joint_spec(self, j: int) -> JointSpec:
        """Joint ``j`` (0-based) as a :class:`JointSpec` with its current values."""
        prefix = f"joint{j + 1}."
        values = {n[len(prefix) :]: v for n, v in self.as_dict().items() if n.startswith(prefix) and not self.is_non_geometric(n)}
        return JointSpec(
            convention=self.conventions[j],
            type=self.joint_types[j],
            values=values,
            limits=(float(self.joint_limits[j, 0]), float(self.joint_limits[j, 1])),
        )

    # ------------------------------------------------------------------ new models
    def with_parameters(self, values: ArrayLike | Mapping[str, float], *, name: str | None = None) -> KinematicModel:
        """A new model with some or all parameter values replaced.

        Parameters
        ----------
        values : (p,) array_like or mapping name -> value
            A full vector in :attr:`parameter_names` order, or a mapping of the values to change.
        """
        if isinstance(values, Mapping):
            new = self.parameters.copy()
            for k, v in values.items():
                new[self.index(k)] = float(v)
        else:
            new = np.asarray(values, dtype=float)
            if new.shape != self.parameters.shape:
                raise DataError(f"expected {self.n_parameters} parameter values, got shape {new.shape}", source=self.name)
        return KinematicModel(
            name=self.name if name is None else name,
            parameter_names=self.parameter_names,
            parameters=new,
            elements=self.elements,
            n_joints=self.n_joints,
            joint_types=self.joint_types,
            conventions=self.conventions,
            joint_limits=self.joint_limits,
            n_base_elements=self.n_base_elements,
            n_tool_elements=self.n_tool_elements,
            targets=self.targets,
            load=self.load,
        )

    def _rebuilt(
        self,
        *,
        tools: Mapping[str, Sequence[float]] | None,
        load: LoadModel | None,
        transmission: Mapping[str, float] | None = None,
    ) -> KinematicModel:
        joints = [self.joint_spec(j) for j in range(self.n_joints)]
        comp = {}
        if load is not None:
            c = self.compliance_vector()
            comp = {j + 1: float(c[j]) for j in range(self.n_joints) if c[j] != 0.0}
            com = self.payload_com()
            if com is not None and load is self.load:  # keep the identified centre of mass
                load = dataclasses.replace(load, payload_com_mm=com)
        return KinematicModel.from_joints(
            self.name,
            joints,
            base=[self[n] for n in self.base_parameter_names],
            tool=[self[n] for n in self.tool_parameter_names],
            tools=tools,
            load=load,
            compliance=comp,
            transmission=self.transmission_values() if transmission is None else transmission,
        )

    def transmission_values(self) -> dict[str, float]:
        """The transmission harmonics by name (rad); empty without transmission terms."""
        return {n: self[n] for n in self.transmission_parameter_names}

    def with_transmission(self, terms: Sequence[tuple[int, int]]) -> KinematicModel:
        """A new model with exactly these transmission terms ``(joint (1-based), order)``: the values of
        terms it has are kept, new ones start at 0, terms not listed go (``()``: none)."""
        old = self.transmission_values()
        names = [transmission_parameter_name(j, k, h) for j, h in terms for k in ("sin", "cos")]
        tools = {t: [self[target_parameter_name(t, a)] for a in "xyz"] for t in self.targets}
        return self._rebuilt(tools=tools, load=self.load, transmission={n: old.get(n, 0.0) for n in names})

    def with_targets(self, tools: Mapping[str, Sequence[float]]) -> KinematicModel:
        """A new model whose targets are ``tools`` (id -> point in the flange, mm); load and compliance kept."""
        return self._rebuilt(tools=tools, load=self.load)

    def with_load(self, load: LoadModel | None, *, reference: KinematicModel | None = None) -> KinematicModel:
        """A new model with this load model (None: rigid, the ``jointJ.c`` parameters go).

        The load's reference geometry (what ``τ(q)`` is computed from) is ``reference``'s
        geometry if given, else the load's own reference if it has one, else this model's.
        Compliance values already in the model are kept.
        """
        if load is not None and reference is not None:
            load = dataclasses.replace(load, reference=None).with_reference_from(
                reference.parameters, reference.elements, reference.n_tool_elements
            )
        tools = {t: [self[target_parameter_name(t, a)] for a in "xyz"] for t in self.targets}
        return self._rebuilt(tools=tools, load=load)

    def with_base(self, T_world_base: ArrayLike) -> KinematicModel:
        """A new model whose base parameters reproduce ``T_world_base`` ``(4, 4)``."""
        from aimmcal.transforms import as_xyz_euler, check_transform

        T = check_transform(T_world_base, "T_world_base")
        xyz, ang = as_xyz_euler(T, "XYZ")
        return self.with_parameters(dict(zip(self.base_parameter_names, [*xyz, *ang], strict=True)))

    def with_tool(self, tool: ArrayLike) -> KinematicModel:
        """A new model with the tool point ``(3,)`` (mm) or tool pose ``(4, 4)`` replaced."""
        from aimmcal.transforms import as_xyz_euler, check_transform

        t = np.asarray(tool, dtype=float)
        if t.shape == (3,):
            return self.with_parameters(dict(zip(("tool.x", "tool.y", "tool.z"), t, strict=True)))
        T = check_transform(t, "T_flange_tcp")
        xyz, ang = as_xyz_euler(T, "XYZ")
        if self.n_tool_elements == 3:
            if np.abs(ang).max() > 1e-12:
                raise DataError("this robot has a tool point only; a rotated tool pose was given", source=self.name)
            return self.with_parameters(dict(zip(("tool.x", "tool.y", "tool.z"), xyz, strict=True)))
        return self.with_parameters(dict(zip(self.tool_parameter_names, [*xyz, *ang], strict=True)))

    def check_joints(self, q: ArrayLike, name: str = "q") -> Array:
        """Validate joint values ``(..., n_joints)`` (finite, right width); return them as float."""
        arr = np.asarray(q, dtype=float)
        if arr.ndim == 0 or arr.shape[-1] != self.n_joints:
            raise DataError(f"expected joint values of shape (..., {self.n_joints}), got {arr.shape}", source=name)
        if not np.isfinite(arr).all():
            flat = arr.reshape(-1, self.n_joints)
            raise DataError(f"non-finite joint value at index {int(np.argmax(~np.isfinite(flat).all(axis=1)))}", source=name)
        return arr

    def within_limits(self, q: ArrayLike) -> Array:
        """Boolean ``(...)``: every joint of each configuration within its limits."""
        arr = np.asarray(q, dtype=float)
        return ((arr >= self.joint_limits[:, 0]) & (arr <= self.joint_limits[:, 1])).all(axis=-1)
