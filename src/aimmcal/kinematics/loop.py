"""A closed kinematic chain: two serial arms joined flange to flange.

The loop closure (UR's factory dual-robot calibration, patent US 9,833,897) is

``T_base1_flange1(q1) · T_flange1_flange2 = T_base1_base2 · T_base2_flange2(q2)``

with the connector ``X = T_flange1_flange2`` (the plate bolting the flanges together) and the
base-to-base transform ``Y = T_base1_base2`` (the fixture both arms stand on). The reference frame is
arm 1's base: nothing in a loop of joint readings can place the pair in a world, so arm 1's base
parameters are not parameters of the loop.

Each side of the loop is a pose of frame ``flange2`` in ``base1``:

* ``T_A = T_base1_flange1(q1_eff) · ΔX · X0`` through arm 1,
* ``T_B = Y0 · ΔY · T_base2_flange2(q2_eff)`` through arm 2,

where ``X0``, ``Y0`` are the nominal connector and fixture and ``ΔX = Tx·Ty·Tz·Rx·Ry·Rz`` (in the
flange1 frame) and ``ΔY`` (in the base2 frame) their corrections — six small numbers each, so the
parameterisation has no gimbal lock whatever the nominal geometry. ``q_eff = q + c ⊙ τ`` is the joint
deflection under the *measured* joint torques ``τ`` (N·m, as the arm logs them) with one compliance
``c_j`` (rad/(N·m), mm/N for a prismatic joint) per joint.

The loop error of a row is ``r = [p_A − p_B, log(R_A R_Bᵀ)]``: the position gap (mm, base1 frame) and
the rotation vector of the orientation gap (rad, base1 frame). Both norms are independent of the frame
they are expressed in.

Parameter names (flat vector, mm / rad / rad/(N·m)):

* ``arm1.jointJ.theta`` … — arm 1's joint parameters (its own base and tool are not in the loop),
* ``connector.x … connector.rz`` — ``ΔX``,
* ``base2.x … base2.rz`` — ``ΔY``,
* ``arm2.jointJ.theta`` … — arm 2's joint parameters,
* ``arm1.jointJ.c``, ``arm2.jointJ.c`` — compliances.

Prismatic joints (a rail or gantry in front of an arm) are joints of the arm's model like any other:
the joint variable (mm) adds to the joint's ``d``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.kinematics.fk import chain_transform, identification_jacobian
from aimmcal.kinematics.model import BASE_PARAMETERS, KinematicModel
from aimmcal.transforms import Array, check_transform, from_xyz_euler, skew

#: Names of the six correction parameters of a transform: ``Tx·Ty·Tz·Rx·Ry·Rz`` (mm, rad).
DELTA_AXES = tuple(p for _, p in BASE_PARAMETERS)
ARMS = ("arm1", "arm2")


def delta_transform(values: ArrayLike) -> Array:
    """``Tx(x)·Ty(y)·Tz(z)·Rx(rx)·Ry(ry)·Rz(rz)`` ``(4, 4)`` from 6 values (mm, rad)."""
    v = np.asarray(values, dtype=float)
    return from_xyz_euler(v[:3], v[3:], "XYZ")


def so3_log(R: ArrayLike) -> Array:
    """Rotation vector ``(..., 3)`` (rad) of rotation matrices ``(..., 3, 3)`` (scipy's ``as_rotvec``)."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, dtype=float)
    return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec().reshape(R.shape[:-2] + (3,))


def so3_left_jacobian_inverse(phi: ArrayLike) -> Array:
    """``J_l⁻¹(φ)`` ``(..., 3, 3)``: ``log(exp([δ]) exp([φ])) = φ + J_l⁻¹(φ) δ + O(δ²)``.

    ``J_l⁻¹ = I − ½[φ]× + (1/θ² − (1 + cos θ)/(2θ sin θ)) [φ]×²`` with ``θ = ‖φ‖`` (series below 1e-4 rad).
    """
    phi = np.asarray(phi, dtype=float)
    th = np.linalg.norm(phi, axis=-1)
    K = skew(phi)
    small = th < 1e-4
    ts = np.where(small, 1.0, th)
    coef = np.where(small, 1.0 / 12.0 + th**2 / 720.0, 1.0 / ts**2 - (1 + np.cos(ts)) / (2 * ts * np.sin(ts)))
    return np.eye(3) - 0.5 * K + coef[..., None, None] * (K @ K)


@dataclass(frozen=True, eq=False)
class ClosedChain:
    """Two arms, the connector between their flanges and the fixture between their bases (immutable).

    Build one with :meth:`from_arms`; :meth:`with_parameters` returns a new chain.

    Attributes
    ----------
    arm1, arm2 : KinematicModel
        The arms as given (their joint parameters are the loop's; arm 1's base pose places the pair in
        a world for the written robot files, arm 2's base and both tools are not used in the loop).
    X0 : (4, 4) array
        Nominal connector ``T_flange1_flange2`` (mm).
    Y0 : (4, 4) array
        Nominal fixture ``T_base1_base2`` (mm).
    parameter_names : tuple of str
        See the module docs.
    parameters : (p,) array
        Their values (mm, rad, rad/(N·m)). Read-only.
    """

    arm1: KinematicModel
    arm2: KinematicModel
    X0: Array
    Y0: Array
    parameter_names: tuple[str, ...]
    parameters: Array
    _loop1: KinematicModel = field(repr=False)
    _loop2: KinematicModel = field(repr=False)
    _slices: Mapping[str, slice] = field(repr=False)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arms(
        cls,
        arm1: KinematicModel,
        arm2: KinematicModel,
        *,
        T_flange1_flange2: ArrayLike | None = None,
        T_base1_base2: ArrayLike | None = None,
    ) -> ClosedChain:
        """A chain of ``arm1`` and ``arm2`` with nominal connector ``X0`` and fixture ``Y0`` (identity if None).

        The loop models take the arms' joints (values and conventions, revolute or prismatic); the
        corrections ``ΔX``, ``ΔY`` and the compliances start at 0.
        """
        X0 = np.eye(4) if T_flange1_flange2 is None else check_transform(T_flange1_flange2, "T_flange1_flange2")
        Y0 = np.eye(4) if T_base1_base2 is None else check_transform(T_base1_base2, "T_base1_base2")
        joints1 = [arm1.joint_spec(j) for j in range(arm1.n_joints)]
        joints2 = [arm2.joint_spec(j) for j in range(arm2.n_joints)]
        loop1 = KinematicModel.from_joints(f"{arm1.name}-loop", joints1, tool=(0.0,) * 6)
        loop2 = KinematicModel.from_joints(f"{arm2.name}-loop", joints2, tool=(0.0,) * 6)
        return cls._assemble(arm1, arm2, X0, Y0, loop1, loop2, None)

    @classmethod
    def _assemble(cls, arm1, arm2, X0, Y0, loop1, loop2, values) -> ClosedChain:
        names: list[str] = []
        vals: list[float] = []
        slices: dict[str, slice] = {}

        def add(key: str, ns: list[str], vs) -> None:
            slices[key] = slice(len(names), len(names) + len(ns))
            names.extend(ns)
            vals.extend(float(v) for v in vs)

        def joint_names(m: KinematicModel) -> list[str]:
            return [n for n in m.parameter_names if n.startswith("joint")]

        j1, j2 = joint_names(loop1), joint_names(loop2)
        add("arm1", [f"arm1.{n}" for n in j1], [loop1[n] for n in j1])
        add("connector", [f"connector.{a}" for a in DELTA_AXES], [loop1[f"tool.{a}"] for a in DELTA_AXES])
        add("base2", [f"base2.{a}" for a in DELTA_AXES], [loop2[f"base.{a}"] for a in DELTA_AXES])
        add("arm2", [f"arm2.{n}" for n in j2], [loop2[n] for n in j2])
        add("c1", [f"arm1.joint{j + 1}.c" for j in range(loop1.n_joints)], np.zeros(loop1.n_joints))
        add("c2", [f"arm2.joint{j + 1}.c" for j in range(loop2.n_joints)], np.zeros(loop2.n_joints))
        p = np.array(vals) if values is None else np.asarray(values, dtype=float)
        p = np.array(p, dtype=float)
        p.setflags(write=False)
        X0 = np.array(X0, dtype=float)
        Y0 = np.array(Y0, dtype=float)
        X0.setflags(write=False)
        Y0.setflags(write=False)
        return cls(
            arm1=arm1,
            arm2=arm2,
            X0=X0,
            Y0=Y0,
            parameter_names=tuple(names),
            parameters=p,
            _loop1=loop1,
            _loop2=loop2,
            _slices=slices,
        )

    # ------------------------------------------------------------------ access
    @property
    def n_parameters(self) -> int:
        return len(self.parameter_names)

    def index(self, names: str | list[str]) -> int | list[int]:
        """Vector index of a parameter name (or a list of them); DataError for an unknown name."""
        lookup = {n: i for i, n in enumerate(self.parameter_names)}
        if isinstance(names, str):
            if names not in lookup:
                raise DataError(
                    f"unknown loop parameter {names!r} (e.g. arm1.joint2.a, connector.x, base2.rz, arm2.joint1.c)", source="chain"
                )
            return lookup[names]
        return [self.index(n) for n in names]  # type: ignore[misc]

    def __getitem__(self, name: str) -> float:
        return float(self.parameters[self.index(name)])

    @staticmethod
    def is_compliance(name: str) -> bool:
        return name.endswith(".c")

    @staticmethod
    def is_angular(name: str) -> bool:
        return name.rsplit(".", 1)[1] in {"theta", "alpha", "beta", "rx", "ry", "rz"}

    @property
    def n_joints(self) -> tuple[int, int]:
        return self._loop1.n_joints, self._loop2.n_joints

    def _split(self, p: Array) -> tuple[Array, Array, Array, Array, Array, Array]:
        s = self._slices
        return p[s["arm1"]], p[s["connector"]], p[s["base2"]], p[s["arm2"]], p[s["c1"]], p[s["c2"]]

    def _loop_vectors(self, p: Array) -> tuple[Array, Array, Array, Array]:
        """Parameter vectors of the two loop models and the compliances of ``p``."""
        a1, dx, dy, a2, c1, c2 = self._split(p)
        v1 = self._loop1.parameters.copy()
        v1[6 : 6 + a1.size] = a1
        v1[6 + a1.size :] = dx
        v2 = self._loop2.parameters.copy()
        v2[:6] = dy
        v2[6 : 6 + a2.size] = a2
        return v1, v2, c1, c2

    def T_flange1_flange2(self, parameters: ArrayLike | None = None) -> Array:
        """Connector ``X = ΔX · X0`` ``(4, 4)`` (mm)."""
        p = self.parameters if parameters is None else np.asarray(parameters, dtype=float)
        return delta_transform(self._split(p)[1]) @ self.X0

    def T_base1_base2(self, parameters: ArrayLike | None = None) -> Array:
        """Fixture ``Y = Y0 · ΔY`` ``(4, 4)`` (mm)."""
        p = self.parameters if parameters is None else np.asarray(parameters, dtype=float)
        return self.Y0 @ delta_transform(self._split(p)[2])

    def with_parameters(self, values: ArrayLike | Mapping[str, float]) -> ClosedChain:
        """A new chain with the full vector ``values`` ``(p,)`` or the named values replaced."""
        if isinstance(values, Mapping):
            new = self.parameters.copy()
            for k, v in values.items():
                new[self.index(k)] = float(v)
        else:
            new = np.asarray(values, dtype=float)
            if new.shape != self.parameters.shape:
                raise DataError(f"expected {self.n_parameters} loop parameters, got shape {new.shape}", source="chain")
        return ClosedChain._assemble(self.arm1, self.arm2, self.X0, self.Y0, self._loop1, self._loop2, new)

    def calibrated_arms(self) -> tuple[KinematicModel, KinematicModel]:
        """Both arms with the loop's joint parameters (and compliances dropped: see docs/chains.md).

        Arm 1 keeps its base and tool; arm 2's base becomes ``T_world_base1 · Y`` (its place beside arm
        1), its tool is kept.
        """
        v1, v2, _, _ = self._loop_vectors(self.parameters)
        out = []
        for arm, loop, v in ((self.arm1, self._loop1, v1), (self.arm2, self._loop2, v2)):
            values = {n: float(v[i]) for i, n in enumerate(loop.parameter_names) if n.startswith("joint")}
            out.append(arm.with_parameters({n: x for n, x in values.items() if n in arm._index}))
        T = out[0].T_world_base @ self.T_base1_base2()
        out[1] = out[1].with_base(T)
        return out[0], out[1]


# ---------------------------------------------------------------------------------------- loop evaluation
def check_chain_rows(
    chain: ClosedChain, q1: ArrayLike, q2: ArrayLike, tau1: ArrayLike | None, tau2: ArrayLike | None
) -> tuple[Array, Array, Array, Array]:
    """Validated ``(N, n1)``, ``(N, n2)`` joints and torques (zeros when None)."""
    n1, n2 = chain.n_joints
    q1 = chain._loop1.check_joints(q1, "q1").reshape(-1, n1)
    q2 = chain._loop2.check_joints(q2, "q2").reshape(-1, n2)
    if q1.shape[0] != q2.shape[0]:
        raise DataError(f"q1 has {q1.shape[0]} rows, q2 {q2.shape[0]}", source="chain")
    t1 = np.zeros_like(q1) if tau1 is None else np.asarray(tau1, dtype=float).reshape(q1.shape)
    t2 = np.zeros_like(q2) if tau2 is None else np.asarray(tau2, dtype=float).reshape(q2.shape)
    if not (np.isfinite(t1).all() and np.isfinite(t2).all()):
        raise DataError("non-finite joint torque", source="chain")
    return q1, q2, t1, t2


def loop_sides(
    chain: ClosedChain,
    q1: ArrayLike,
    q2: ArrayLike,
    tau1: ArrayLike | None = None,
    tau2: ArrayLike | None = None,
    *,
    parameters: ArrayLike | None = None,
) -> tuple[Array, Array]:
    """Both sides of the loop closure: ``T_A = T_base1_flange1(q1) X`` and ``T_B = Y T_base2_flange2(q2)``.

    Parameters
    ----------
    chain : ClosedChain
    q1 : (N, n1) array_like
        Arm 1's joint readings (rad; mm for prismatic joints).
    q2 : (N, n2) array_like
        Arm 2's joint readings.
    tau1, tau2 : (N, n1), (N, n2) array_like, optional
        Measured joint torques (N·m; N for prismatic joints) for the compliance ``q + c ⊙ τ``.
    parameters : (p,) array_like, optional
        Loop parameters instead of ``chain.parameters``.

    Returns
    -------
    T_A, T_B : (N, 4, 4) arrays
        Pose of flange2 in base1 through each arm (mm).
    """
    q1, q2, t1, t2 = check_chain_rows(chain, q1, q2, tau1, tau2)
    p = chain.parameters if parameters is None else np.asarray(parameters, dtype=float)
    v1, v2, c1, c2 = chain._loop_vectors(p)
    TA = chain_transform(chain._loop1, "world", "tcp", q1 + c1 * t1, parameters=v1) @ chain.X0
    TB = chain.Y0 @ chain_transform(chain._loop2, "world", "tcp", q2 + c2 * t2, parameters=v2)
    return TA, TB


def loop_residuals(
    chain: ClosedChain,
    q1: ArrayLike,
    q2: ArrayLike,
    tau1: ArrayLike | None = None,
    tau2: ArrayLike | None = None,
    *,
    parameters: ArrayLike | None = None,
) -> Array:
    """Loop error per row ``(N, 6)``: ``p_A − p_B`` (mm) then ``log(R_A R_Bᵀ)`` (rad), base1 frame."""
    TA, TB = loop_sides(chain, q1, q2, tau1, tau2, parameters=parameters)
    r = np.empty(TA.shape[:-2] + (6,))
    r[..., :3] = TA[..., :3, 3] - TB[..., :3, 3]
    r[..., 3:] = so3_log(TA[..., :3, :3] @ np.swapaxes(TB[..., :3, :3], -1, -2))
    return r


def _arm_pose_jacobian(loop: KinematicModel, q: Array, v: Array, tau: Array) -> tuple[Array, Array]:
    """Pose Jacobian of the loop model's flange/tcp ``(N, 6, p_loop)`` and its columns per joint variable
    times the torque ``(N, 6, n)`` (the compliance columns)."""
    J = identification_jacobian(loop, q, kind="pose", parameters=v)
    var = [e.parameter for e in loop.elements if e.joint is not None]
    joints = [e.joint for e in loop.elements if e.joint is not None]
    Jq = np.zeros(J.shape[:2] + (loop.n_joints,))
    Jq[:, :, joints] = J[:, :, var]
    return J, Jq * tau[:, None, :]


def loop_jacobian(
    chain: ClosedChain,
    q1: ArrayLike,
    q2: ArrayLike,
    tau1: ArrayLike | None = None,
    tau2: ArrayLike | None = None,
    *,
    parameters: ArrayLike | None = None,
) -> tuple[Array, Array]:
    """Analytic Jacobian of :func:`loop_residuals` with respect to every loop parameter.

    Built from :func:`~aimmcal.kinematics.fk.identification_jacobian` of each arm (world-frame pose
    rows ``dp``, ``dφ``): through arm 1, ``dp_A = dp_1 + dφ_1 × (R_1 t_X0)``, ``dφ_A = dφ_1``; through arm
    2, ``dp_B = R_Y0 dp_2``, ``dφ_B = R_Y0 dφ_2``; then ``∂r_p = dp_A − dp_B`` and
    ``∂r_φ = J_l⁻¹(e) (dφ_A − R_E dφ_B)`` with ``e = log R_E``, ``R_E = R_A R_Bᵀ``. A compliance column is
    the joint variable's column times the measured torque.

    Returns
    -------
    residuals : (N, 6) array
    J : (N, 6, p) array
        ``∂r/∂parameters`` (mm or rad per mm, rad, rad/(N·m)).
    """
    q1, q2, t1, t2 = check_chain_rows(chain, q1, q2, tau1, tau2)
    p = chain.parameters if parameters is None else np.asarray(parameters, dtype=float)
    v1, v2, c1, c2 = chain._loop_vectors(p)
    l1, l2 = chain._loop1, chain._loop2
    qe1, qe2 = q1 + c1 * t1, q2 + c2 * t2
    T1 = chain_transform(l1, "world", "tcp", qe1, parameters=v1)
    T2 = chain_transform(l2, "world", "tcp", qe2, parameters=v2)
    TA = T1 @ chain.X0
    TB = chain.Y0 @ T2
    J1, C1 = _arm_pose_jacobian(l1, qe1, v1, t1)
    J2, C2 = _arm_pose_jacobian(l2, qe2, v2, t2)
    lever = np.einsum("nij,j->ni", T1[:, :3, :3], chain.X0[:3, 3])  # R_1 t_X0, (N, 3)

    def through_arm1(Jp: Array) -> Array:
        out = Jp.copy()
        out[:, :3] += np.cross(Jp[:, 3:], lever[:, :, None], axis=1)
        return out

    RY = chain.Y0[:3, :3]

    def through_arm2(Jp: Array) -> Array:
        return np.concatenate([RY @ Jp[:, :3], RY @ Jp[:, 3:]], axis=1)

    RE = TA[:, :3, :3] @ np.swapaxes(TB[:, :3, :3], -1, -2)
    e = so3_log(RE)
    Jli = so3_left_jacobian_inverse(e)
    s = chain._slices
    N = q1.shape[0]
    J = np.zeros((N, 6, chain.n_parameters))
    A1 = through_arm1(J1[:, :, 6:])  # the loop model's base columns (fixed at 0) are not loop parameters
    n_a1 = s["arm1"].stop - s["arm1"].start
    J[:, :, s["arm1"]] = A1[:, :, :n_a1]
    J[:, :, s["connector"]] = A1[:, :, n_a1:]
    J[:, :, s["c1"]] = through_arm1(C1)
    B2 = -through_arm2(J2[:, :, : 6 + (s["arm2"].stop - s["arm2"].start)])
    J[:, :, s["base2"]] = B2[:, :, :6]
    J[:, :, s["arm2"]] = B2[:, :, 6:]
    J[:, :, s["c2"]] = -through_arm2(C2)
    # orientation rows: dφ_A enters as is, -dφ_B (already negated above) is rotated by R_E
    side2 = np.zeros(chain.n_parameters, dtype=bool)
    for key in ("base2", "arm2", "c2"):
        side2[s[key]] = True
    J[:, 3:, side2] = RE @ J[:, 3:, side2]
    J[:, 3:, :] = Jli @ J[:, 3:, :]
    r = np.empty((N, 6))
    r[:, :3] = TA[:, :3, 3] - TB[:, :3, 3]
    r[:, 3:] = e
    return r, J


def close_loop_joints(
    chain: ClosedChain,
    q1: ArrayLike,
    q2_start: ArrayLike,
    tau1: ArrayLike | None = None,
    tau2: ArrayLike | None = None,
    *,
    parameters: ArrayLike | None = None,
) -> tuple[Array, Array]:
    """Arm 2's joints ``(N, n2)`` that close the loop of ``chain`` exactly for arm 1 at ``q1``.

    Inverse kinematics (:func:`~aimmcal.kinematics.ik.inverse_kinematics`) of arm 2's loop model onto
    ``Y⁻¹ T_base1_flange1(q1 + c1 τ1) X``, started from ``q2_start`` (the branch of the start is kept);
    the compliance deflection ``c2 τ2`` is taken off the solution, so the result is arm 2's *reading*.

    Returns
    -------
    q2 : (N, n2) array
    closed : (N,) bool array
        Rows the inverse kinematics closed (to 1e-9 mm, 1e-12 rad).
    """
    from aimmcal.kinematics.ik import inverse_kinematics

    q1, q2s, t1, t2 = check_chain_rows(chain, q1, q2_start, tau1, tau2)
    p = chain.parameters if parameters is None else np.asarray(parameters, dtype=float)
    v1, v2, c1, c2 = chain._loop_vectors(p)
    TA = chain_transform(chain._loop1, "world", "tcp", q1 + c1 * t1, parameters=v1) @ chain.X0
    target = np.linalg.solve(chain.Y0, TA)
    ik = inverse_kinematics(chain._loop2.with_parameters(v2), target, q2s, tol_mm=1e-9, tol_rad=1e-12, max_iterations=200)
    return ik.q - c2 * t2, np.asarray(ik.solved, dtype=bool)


def joint_noise_jacobian(
    chain: ClosedChain,
    q1: ArrayLike,
    q2: ArrayLike,
    tau1: ArrayLike | None = None,
    tau2: ArrayLike | None = None,
    *,
    parameters: ArrayLike | None = None,
) -> Array:
    """``∂r/∂(q1, q2)`` ``(N, 6, n1 + n2)`` at the effective joints: how joint-reading errors enter the
    loop error (mm or rad per rad; per mm for a prismatic joint)."""
    q1, q2, t1, t2 = check_chain_rows(chain, q1, q2, tau1, tau2)
    p = np.array(chain.parameters if parameters is None else parameters, dtype=float)
    s = chain._slices
    qe1, qe2 = q1 + p[s["c1"]] * t1, q2 + p[s["c2"]] * t2
    p[s["c1"]] = 0.0  # with c = 0 the unit torques below do not move the joints, and the compliance
    p[s["c2"]] = 0.0  # columns are the joint columns themselves
    _, J = loop_jacobian(chain, qe1, qe2, np.ones_like(q1), np.ones_like(q2), parameters=p)
    return np.concatenate([J[:, :, s["c1"]], J[:, :, s["c2"]]], axis=2)


def ur_dual_fixture() -> tuple[Array, Array]:
    """UR's nominal dual-robot calibration fixture (UR10e, from the result block of the pairs' files).

    ``T_flange1_flange2 = Rz(π)·Tz(40)·Tx(200)·Rx(π/2)·Tz(−40)`` and
    ``T_base1_base2 = Rz(−π/2)·Tz(−75)·Tx(−400)·Rx(−105°)·Tz(75)·Rz(−π/2)`` (mm): UR's ``Tcp`` and ``Base``
    six-parameter transforms ``Rz(θ1)·Tz(d1)·Tx(a)·Rx(α)·Tz(d2)·Rz(θ2)`` at their starting values.
    """
    from aimmcal.transforms import rot_x, rot_z, trans_axis

    def ur6(t1, d1, a, al, d2, t2):
        return rot_z(t1) @ trans_axis(2, d1) @ trans_axis(0, a) @ rot_x(al) @ trans_axis(2, d2) @ rot_z(t2)

    X = ur6(np.pi, 40.0, 200.0, np.pi / 2, -40.0, 0.0)
    Y = ur6(-np.pi / 2, -75.0, -400.0, -1.8325957145940461324, 75.0, -np.pi / 2)
    return X, Y


__all__ = [
    "ARMS",
    "ClosedChain",
    "close_loop_joints",
    "delta_transform",
    "joint_noise_jacobian",
    "loop_jacobian",
    "loop_residuals",
    "loop_sides",
    "so3_left_jacobian_inverse",
    "so3_log",
    "ur_dual_fixture",
]
