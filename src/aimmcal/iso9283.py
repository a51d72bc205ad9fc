"""ISO 9283:1998 pose accuracy (AP) and pose repeatability (RP), section 7.2.

For ``n`` cycles at one commanded pose with attained positions ``x_j`` (barycentre ``x̄``):

* ``AP_P = ‖x̄ − x_c‖`` (7.2.1: distance of the barycentre from the commanded position), with its
  components ``AP_x = x̄ − x_c``, ``AP_y``, ``AP_z``;
* ``RP_l = l̄ + 3 S_l`` with ``l_j = ‖x_j − x̄‖``, ``l̄`` their mean and
  ``S_l = sqrt(Σ (l_j − l̄)² / (n − 1))`` (7.2.2).

Orientation, when the attained orientations are measured (7.2.1 / 7.2.2):

* ``AP_a = ā − a_c``, ``AP_b = b̄ − b_c``, ``AP_c = c̄ − c_c`` (mean attained angle minus commanded);
* ``RP_a = ±3 S_a = ±3 sqrt(Σ (a_j − ā)² / (n − 1))``, likewise ``b`` and ``c``.

The standard's ``a, b, c`` are rotations about the base (world) axes ``x, y, z``. Here they are the
components of the rotation vector ``log(R_j R_refᵀ)`` in the world frame — the small rotation about
the world axes taking the reference to the attained orientation — with ``R_ref`` the commanded
orientation for AP and the (chordal) mean attained orientation for RP. For the small deviations the
standard is about this is its definition to first order, without the wrap-around and gimbal lock
of Euler angles. RP is reported as the positive half width ``3 S``.

The test poses P1…P5 lie on the diagonal plane of the standard's cube: P1 at its centre and
P2…P5 on the diagonals at 10 % of the diagonal length from the corners. The overall figures
(``ISO9283Result.AP_mm``, ``RP_mm``) are the worst of the five poses, as data sheets quote them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from aimmcal.errors import DataError
from aimmcal.kinematics.fk import forward_kinematics, tcp_position
from aimmcal.kinematics.ik import inverse_kinematics
from aimmcal.kinematics.model import KinematicModel
from aimmcal.result import Result
from aimmcal.transforms import Array

POSE_NAMES = ("P1", "P2", "P3", "P4", "P5")
STANDARD_CYCLES = 30
SEEDS = 8  # task configurations tried as IK starts for each test pose
LIMIT_MARGIN_RAD = np.deg2rad(1.0)  # a test configuration keeps this far from the joint limits
SHRINK, SHRINK_STEPS = 0.75, 6  # the default cube's edge shrinks by this factor, at most this many sizes


def pose_repeatability(attained: ArrayLike) -> Array:
    """RP_l (mm) per pose from attained positions ``(cycles, poses, 3)``.

    Example: two cycles at ±0.1 mm along x give ``l = (0.1, 0.1)``, ``S_l = 0``, RP = 0.1 mm.
    """
    x = np.asarray(attained, dtype=float)
    if x.ndim != 3 or x.shape[-1] != 3 or x.shape[0] < 2:
        raise DataError(f"attained positions must be (cycles >= 2, poses, 3), got {x.shape}", source="ISO 9283 RP")
    dist = np.linalg.norm(x - x.mean(axis=0), axis=-1)
    return dist.mean(axis=0) + 3.0 * dist.std(axis=0, ddof=1)


def pose_accuracy(attained: ArrayLike, commanded: ArrayLike) -> Array:
    """AP_P (mm) per pose: distance of the barycentre of ``(cycles, poses, 3)`` from ``(poses, 3)``."""
    x = np.asarray(attained, dtype=float)
    c = np.asarray(commanded, dtype=float)
    if x.ndim != 3 or c.shape != x.shape[1:]:
        raise DataError(f"attained {x.shape} and commanded {c.shape} positions do not match", source="ISO 9283 AP")
    return np.linalg.norm(x.mean(axis=0) - c, axis=-1)


def _check_rotations(R: ArrayLike, name: str) -> Array:
    R = np.asarray(R, dtype=float)
    if R.ndim < 2 or R.shape[-2:] != (3, 3) or not np.isfinite(R).all():
        raise DataError(f"{name} must be finite rotation matrices (..., 3, 3), got shape {R.shape}", source="ISO 9283")
    return R


def orientation_deviation(R: ArrayLike, R_ref: ArrayLike) -> Array:
    """``(a, b, c)`` (rad) of ``R`` from ``R_ref``: rotation vector of ``R R_refᵀ`` in the world frame.

    ``R``, ``R_ref`` : ``(..., 3, 3)`` world orientations (broadcast). Returns ``(..., 3)``.
    """
    R = _check_rotations(R, "attained orientations")
    Rr = _check_rotations(R_ref, "reference orientations")
    D = np.einsum("...ij,...kj->...ik", R, Rr)
    return Rotation.from_matrix(D.reshape(-1, 3, 3)).as_rotvec().reshape(D.shape[:-2] + (3,))


def mean_orientation(R: ArrayLike) -> Array:
    """Chordal mean ``(poses, 3, 3)`` of orientations ``(cycles, poses, 3, 3)``: SO(3) projection of ΣR."""
    R = _check_rotations(R, "attained orientations")
    U, _, Vt = np.linalg.svd(R.mean(axis=0))
    d = np.sign(np.linalg.det(U @ Vt))
    U[..., :, 2] *= d[..., None]
    return U @ Vt


def orientation_accuracy(attained: ArrayLike, commanded: ArrayLike) -> Array:
    """``(AP_a, AP_b, AP_c)`` (rad) per pose: ``(poses, 3)`` from ``(cycles, poses, 3, 3)`` and ``(poses, 3, 3)``."""
    R = _check_rotations(attained, "attained orientations")
    Rc = _check_rotations(commanded, "commanded orientations")
    if R.ndim != 4 or Rc.shape != R.shape[1:]:
        raise DataError(f"attained {R.shape} and commanded {Rc.shape} orientations do not match", source="ISO 9283 AP")
    return orientation_deviation(R, Rc).mean(axis=0)


def orientation_repeatability(attained: ArrayLike) -> Array:
    """``(RP_a, RP_b, RP_c) = 3 (S_a, S_b, S_c)`` (rad) per pose, ``(poses, 3)``, from ``(cycles, poses, 3, 3)``."""
    R = _check_rotations(attained, "attained orientations")
    if R.ndim != 4 or R.shape[0] < 2:
        raise DataError(f"attained orientations must be (cycles >= 2, poses, 3, 3), got {R.shape}", source="ISO 9283 RP")
    return 3.0 * orientation_deviation(R, mean_orientation(R)).std(axis=0, ddof=1)


@dataclass(frozen=True, eq=False)
class PoseFigures:
    """ISO 9283 figures of one test pose (mm, rad).

    Attributes
    ----------
    name : str
        ``"P1"`` … ``"P5"``.
    commanded_mm, barycentre_mm : (3,) arrays
        Commanded position and barycentre of the attained ones (world, mm).
    AP_mm : float
        ``AP_P``.
    AP_xyz_mm : (3,) array
        ``(AP_x, AP_y, AP_z)``.
    RP_mm : float
        ``RP_l``.
    AP_abc_rad, RP_abc_rad : (3,) arrays or None
        Orientation accuracy ``(AP_a, AP_b, AP_c)`` and repeatability ``(RP_a, RP_b, RP_c)``; None
        without measured orientations.
    """

    name: str
    commanded_mm: Array
    barycentre_mm: Array
    AP_mm: float
    AP_xyz_mm: Array
    RP_mm: float
    AP_abc_rad: Array | None
    RP_abc_rad: Array | None

    def to_dict(self) -> dict:
        d = {
            "name": self.name,
            "AP_mm": self.AP_mm,
            "AP_xyz_mm": self.AP_xyz_mm.tolist(),
            "RP_mm": self.RP_mm,
            "commanded_mm": self.commanded_mm.tolist(),
            "barycentre_mm": self.barycentre_mm.tolist(),
        }
        if self.AP_abc_rad is not None:
            d["AP_abc_deg"] = np.rad2deg(self.AP_abc_rad).tolist()
            d["RP_abc_deg"] = np.rad2deg(self.RP_abc_rad).tolist()
        return d


@dataclass(frozen=True, eq=False)
class ISO9283Result(Result):
    """ISO 9283 pose accuracy and repeatability at the test poses.

    ``AP_mm`` / ``RP_mm`` are the worst pose's; ``AP_abc_rad`` / ``RP_abc_rad`` the worst absolute
    value per angle over the poses (None without orientations). ``success`` (always: bad input
    raises), ``status`` (``"measured"``) and ``message`` (the worst AP and RP) are properties.
    """

    poses: tuple[PoseFigures, ...]
    cycles: int

    @property
    def success(self) -> bool:
        return True

    @property
    def status(self) -> str:
        return "measured"

    @property
    def message(self) -> str:
        return f"AP {self.AP_mm:.3f} mm, RP {self.RP_mm:.3f} mm over {len(self.poses)} poses and {self.cycles} cycles"

    @property
    def AP_mm(self) -> float:
        return max(p.AP_mm for p in self.poses)

    @property
    def RP_mm(self) -> float:
        return max(p.RP_mm for p in self.poses)

    @property
    def AP_abc_rad(self) -> Array | None:
        if self.poses[0].AP_abc_rad is None:
            return None
        return np.abs([p.AP_abc_rad for p in self.poses]).max(axis=0)

    @property
    def RP_abc_rad(self) -> Array | None:
        if self.poses[0].RP_abc_rad is None:
            return None
        return np.array([p.RP_abc_rad for p in self.poses]).max(axis=0)

    def to_dict(self) -> dict:
        """The results-JSON object: ``AP_mm``, ``RP_mm``, ``poses`` (count), ``cycles``, ``per_pose``
        (and ``AP_abc_deg`` / ``RP_abc_deg`` with orientations)."""
        d = {"AP_mm": self.AP_mm, "RP_mm": self.RP_mm, "poses": len(self.poses), "cycles": self.cycles}
        if self.AP_abc_rad is not None:
            d["AP_abc_deg"] = np.rad2deg(self.AP_abc_rad).tolist()
            d["RP_abc_deg"] = np.rad2deg(self.RP_abc_rad).tolist()
        d["per_pose"] = [p.to_dict() for p in self.poses]
        return d


def iso9283_figures(
    attained: ArrayLike,
    commanded: ArrayLike,
    *,
    attained_R: ArrayLike | None = None,
    commanded_R: ArrayLike | None = None,
    names: tuple[str, ...] | None = None,
) -> ISO9283Result:
    """AP and RP (positions and, when given, orientations) of every test pose.

    Parameters
    ----------
    attained : (cycles, poses, 3) array_like
        Attained (measured) TCP positions, world frame, mm; ``cycles >= 2``.
    commanded : (poses, 3) array_like
        Commanded positions (what the controller's model puts there), mm.
    attained_R : (cycles, poses, 3, 3) array_like, optional
        Measured orientations in the world; needs ``commanded_R``.
    commanded_R : (poses, 3, 3) array_like, optional
    names : tuple of str, optional
        Pose names (default ``P1``, ``P2``, …).
    """
    x = np.asarray(attained, dtype=float)
    c = np.asarray(commanded, dtype=float)
    rp = pose_repeatability(x)
    ap = pose_accuracy(x, c)
    if (attained_R is None) != (commanded_R is None):
        raise DataError("orientations need both attained_R and commanded_R", source="ISO 9283")
    ap_abc = rp_abc = None
    if attained_R is not None:
        R = _check_rotations(attained_R, "attained orientations")
        if R.shape[:2] != x.shape[:2]:
            raise DataError(f"attained orientations {R.shape} do not match positions {x.shape}", source="ISO 9283")
        ap_abc = orientation_accuracy(R, commanded_R)
        rp_abc = orientation_repeatability(R)
    names = names or tuple(f"P{i + 1}" for i in range(x.shape[1]))
    if len(names) != x.shape[1]:
        raise DataError(f"{len(names)} names for {x.shape[1]} poses", source="ISO 9283")
    bary = x.mean(axis=0)
    poses = tuple(
        PoseFigures(
            name=names[i],
            commanded_mm=c[i],
            barycentre_mm=bary[i],
            AP_mm=float(ap[i]),
            AP_xyz_mm=bary[i] - c[i],
            RP_mm=float(rp[i]),
            AP_abc_rad=None if ap_abc is None else ap_abc[i],
            RP_abc_rad=None if rp_abc is None else rp_abc[i],
        )
        for i in range(x.shape[1])
    )
    return ISO9283Result(poses=poses, cycles=int(x.shape[0]))


def cube_test_positions(centre: ArrayLike, edge_mm: float) -> Array:
    """P1…P5 ``(5, 3)`` on the diagonal plane of an axis-aligned cube (centre, edge length).

    The plane contains the cube's diagonal through (−,−,−)…(+,+,+) corners of the x–y faces:
    corners C1 = (−,−,−), C2 = (+,+,−), C3 = (+,+,+), C4 = (−,−,+) (half edge a).
    """
    c = np.asarray(centre, dtype=float)
    a = 0.5 * float(edge_mm)
    corners = c + a * np.array([[-1, -1, -1], [1, 1, -1], [1, 1, 1], [-1, -1, 1]], dtype=float)
    P = [c] + [k + 0.1 * (c - k) * 2.0 for k in corners]  # 10 % of the diagonal length from each corner
    return np.array(P)


@dataclass(frozen=True, eq=False)
class CubeTest(Result):
    """The five ISO 9283 test poses placed in a task volume and the configurations reaching them.

    Attributes
    ----------
    T_world_tcp : (5, 4, 4) array
        Commanded poses P1…P5 (world, mm): the cube's positions, with the orientation the
        configuration found for each gives (position-only IK from the nearest task
        configurations, so the orientation stays near the task's).
    q : (5, n_joints) array
        Configurations (rad) that put ``model``'s TCP at those poses: IK started from the
        ``SEEDS`` task configurations nearest the pose (the nearest that converges gives the
        branch); an unreachable pose keeps its nearest task configuration (and ``reached`` False).
    reached : (5,) bool array
        IK converged for that pose.
    centre_mm : (3,) array
    edge_mm : float
    success : bool
        All five poses reached (property).
    status : str
        ``"reached"`` or ``"not_reached"`` (property).
    message : str
        Which poses were not reached (property).
    """

    T_world_tcp: Array
    q: Array
    reached: Array
    centre_mm: Array
    edge_mm: float

    @property
    def success(self) -> bool:
        return bool(np.all(self.reached))

    @property
    def status(self) -> str:
        return "reached" if self.success else "not_reached"

    @property
    def message(self) -> str:
        if self.success:
            return f"all {len(self.reached)} test poses reached (cube edge {self.edge_mm:.0f} mm)"
        miss = [POSE_NAMES[i] for i in np.flatnonzero(~np.asarray(self.reached))]
        return f"test pose(s) {', '.join(miss)} not reached by the model's IK (cube edge {self.edge_mm:.0f} mm)"


def iso9283_test_configurations(
    model: KinematicModel,
    task_q: ArrayLike,
    edge_mm: float | None = None,
    *,
    commanded: ArrayLike | CubeTest | None = None,
    position_only: bool = False,
) -> CubeTest:
    """Place the standard's cube in the task volume and find the five test configurations by IK.

    Parameters
    ----------
    model : KinematicModel
        The model the controller commands with (nominal before, calibrated after calibration).
    task_q : (N, n_joints) array_like
        Task configurations (rad): the cube is centred on the task TCP position nearest the mean
        of them all (a reachable point in the middle of the task volume).
    edge_mm : float, optional
        Cube edge; default ``min(0.8 × the smallest extent of the task TCP positions, 1000 mm)``,
        shrunk by ``SHRINK`` (up to ``SHRINK_STEPS`` sizes) until the IK reaches all five poses.
    commanded : (5, 4, 4) array_like or CubeTest, optional
        Commanded poses to reach instead of placing a cube (e.g. the poses found for the nominal
        model, so that "before" and "after" command the same poses). A ``CubeTest`` also gives
        its configurations as the first IK starts.
    position_only : bool
        Solve the IK for the positions only (the scorer's RP). Otherwise a new cube's poses are
        solved with each start's own orientation (position-only where none converges) and
        ``commanded`` poses in full; the orientation of a new cube's solutions is commanded.
    """
    tq = model.check_joints(task_q, "task_q").reshape(-1, model.n_joints)
    p = tcp_position(model, tq)
    if commanded is None and edge_mm is None:
        edge = float(min(np.ptp(p, axis=0).min() * 0.8, 1000.0))
        for _ in range(SHRINK_STEPS):  # the default cube shrinks until the model reaches all five poses
            test = _place(model, tq, p, edge, None, position_only)
            if test.reached.all():
                break
            edge *= SHRINK
        return test
    return _place(model, tq, p, edge_mm, commanded, position_only)


def _place(
    model: KinematicModel, tq: Array, p: Array, edge_mm: float | None, commanded: ArrayLike | CubeTest | None, position_only: bool
) -> CubeTest:
    if commanded is None:
        edge = float(edge_mm)
        if not np.isfinite(edge) or edge <= 0:
            raise DataError(
                f"cube edge must be > 0 mm, got {edge:g} (task TCP positions span no volume: give edge_mm)", source="ISO 9283"
            )
        P = cube_test_positions(p[np.argmin(np.linalg.norm(p - p.mean(axis=0), axis=1))], edge)
    else:
        T = np.array(commanded.T_world_tcp if isinstance(commanded, CubeTest) else commanded, dtype=float)
        if T.shape != (5, 4, 4):
            raise DataError(f"commanded poses must be (5, 4, 4), got {T.shape}", source="ISO 9283")
        P = T[:, :3, 3]
        edge = float(np.linalg.norm(P[3] - P[1]) / (0.8 * np.sqrt(3.0))) if edge_mm is None else float(edge_mm)
    # IK from the SEEDS task configurations nearest each pose (nearest first); the first that converges wins
    k = min(SEEDS, tq.shape[0])
    order = np.argsort(np.linalg.norm(p[None, :, :] - P[:, None, :], axis=2), axis=1)[:, :k]  # (5, k)
    seeds = tq[order]
    if commanded is None:
        # a new cube: each seed's own orientation at the cube's position (the wrist stays as in the task)
        Tk = forward_kinematics(model, seeds)
        Tk[..., :3, 3] = P[:, None]
    else:
        if isinstance(commanded, CubeTest):  # the configurations found for the other model come first
            seeds = np.concatenate([commanded.q[:, None], seeds], axis=1)
        Tk = np.broadcast_to(T[:, None], seeds.shape[:2] + (4, 4))
    ik = inverse_kinematics(model, Tk, seeds, position_only=position_only)
    ok_k = ik.solved & _inside(model, ik.q)
    if commanded is None and not position_only and not ok_k.any(axis=1).all():  # fall back to the position alone
        ik2 = inverse_kinematics(model, Tk, seeds, position_only=True)
        use = ~ok_k.any(axis=1)
        ok_k = np.where(use[:, None], ik2.solved & _inside(model, ik2.q), ok_k)
        ik_q = np.where(use[:, None, None], ik2.q, ik.q)
    else:
        ik_q = ik.q
    first = np.argmax(ok_k, axis=1)
    ok = ok_k[np.arange(5), first]
    q = np.where(ok[:, None], ik_q[np.arange(5), first], seeds[:, -k])
    if commanded is None:
        T = forward_kinematics(model, q)
        T[:, :3, 3] = P
    return CubeTest(T_world_tcp=T, q=q, reached=ok, centre_mm=P[0].copy(), edge_mm=edge)


def iso9283_of_arm(
    visit,
    test: CubeTest,
    rng: np.random.Generator,
    *,
    cycles: int = STANDARD_CYCLES,
    orientation: bool = True,
    allow_unreached: bool = False,
) -> ISO9283Result:
    """ISO 9283 figures of a (simulated) arm that attains ``visit(q, rng) -> (N, 4, 4)`` at commanded ``q``.

    ``cycles`` visits of each of ``test``'s five configurations, in cycle order P1…P5; the
    commanded poses are ``test.T_world_tcp``. A pose the IK did not reach is an error unless
    ``allow_unreached`` (then its AP is meaningless; RP still is the arm's spread there).
    """
    if cycles < 2:
        raise DataError(f"ISO 9283 needs at least 2 cycles, got {cycles}", source="ISO 9283")
    if not allow_unreached and not np.all(test.reached):
        miss = [POSE_NAMES[i] for i in np.flatnonzero(~np.asarray(test.reached))]
        raise DataError(
            f"test pose(s) {', '.join(miss)} not reached by the model's IK (cube edge {test.edge_mm:.0f} mm): give a smaller edge",
            source="ISO 9283",
        )
    n = test.q.shape[0]
    T = np.asarray(visit(np.tile(test.q, (cycles, 1)), rng), dtype=float).reshape(cycles, n, 4, 4)
    Tc = test.T_world_tcp
    return iso9283_figures(
        T[..., :3, 3],
        Tc[:, :3, 3],
        attained_R=T[..., :3, :3] if orientation else None,
        commanded_R=Tc[:, :3, :3] if orientation else None,
        names=POSE_NAMES[:n],
    )


COMMAND_TOL_DEG = 1e-3
#: Largest accepted distance (mm) of a pose's mean attained position from its commanded one: an
#: uncalibrated arm misses by millimetres; metres mean positions in another unit or frame.
MAX_AP_MM = 100.0


def iso9283_from_measurements(model: KinematicModel, data, pose: ArrayLike, cycle: ArrayLike) -> ISO9283Result:
    """ISO 9283 figures from measured rows: commanded joint values, attained TCP (and orientation).

    Parameters
    ----------
    model : KinematicModel
        The robot the controller commands with (nominal or calibrated): the commanded pose of
        each test pose is its forward kinematics at the commanded joint values.
    data : Measurements
        One row per visit: ``q`` (rad) commanded, ``p_world`` (mm) attained, optionally
        ``R_world`` attained; ``rows`` and ``source`` name the file lines in messages.
    pose : (N,) str array_like
        ``P1`` … ``P5``: every one must be present in every cycle, once.
    cycle : (N,) str or int array_like
        Cycle number (integer >= 1) of each row; at least 2 cycles.

    The commanded joint values of a pose must agree over its cycles (to ``COMMAND_TOL_DEG``).
    Rows with a ``target`` other than the TCP are refused (the standard measures the TCP).
    """
    src = data.source or "measurements"
    rows = np.asarray(data.rows)
    pose, cyc = _visit_labels(data, pose, cycle, src, rows)
    index = _visit_index(pose, cyc, src, rows)
    q = data.q[index]  # (cycles, 5, n)
    _check_commands(model, q, index, src, rows)
    Tc = forward_kinematics(model, q[0])
    _check_accuracy(model, data.p_world[index], Tc, src)
    R = None if data.R_world is None else data.R_world[index]
    return iso9283_figures(
        data.p_world[index], Tc[:, :3, 3], attained_R=R, commanded_R=None if R is None else Tc[:, :3, :3], names=POSE_NAMES
    )


def _visit_labels(data, pose: ArrayLike, cycle: ArrayLike, src: str, rows: Array) -> tuple[Array, Array]:
    """The rows' pose names ``(N,)`` (upper case, each one of :data:`POSE_NAMES`) and cycle numbers ``(N,)``."""
    pose = np.array([str(p).strip().upper() for p in np.asarray(pose).ravel()])
    cyc_raw = np.asarray(cycle).ravel()
    if pose.shape[0] != len(data) or cyc_raw.shape[0] != len(data):
        raise DataError(f"{pose.shape[0]} pose and {cyc_raw.shape[0]} cycle labels for {len(data)} rows", source=src)
    if data.target is not None and (np.asarray(data.target) != "").any():
        i = int(np.argmax(np.asarray(data.target) != ""))
        raise DataError(f"ISO 9283 measures the TCP; target {str(data.target[i])!r} is not supported", source=f"{src}:{rows[i]}")
    bad = ~np.isin(pose, POSE_NAMES)
    if bad.any():
        i = int(np.argmax(bad))
        raise DataError(f"pose must be one of {', '.join(POSE_NAMES)}, got {str(pose[i])!r}", source=f"{src}:{rows[i]}")
    cyc = np.empty(len(data), dtype=int)
    for i, c in enumerate(cyc_raw):
        s = str(c).strip()
        if not s.isdigit() or int(s) < 1:
            raise DataError(f"cycle must be an integer >= 1, got {s!r}", source=f"{src}:{rows[i]}")
        cyc[i] = int(s)
    return pose, cyc


def _visit_index(pose: Array, cyc: Array, src: str, rows: Array) -> Array:
    """Row index ``(cycles, 5)`` of every pose's visit in every cycle (each exactly once)."""
    missing = [p for p in POSE_NAMES if p not in set(pose)]
    if missing:
        raise DataError(f"pose(s) {', '.join(missing)} missing (ISO 9283 needs P1..P5 in every cycle)", source=src)
    cycles = np.unique(cyc)
    if cycles.size < 2:
        raise DataError(
            f"ISO 9283 needs at least 2 cycles, got {cycles.size} (the standard asks for {STANDARD_CYCLES})", source=src
        )
    k_pose = np.searchsorted(np.array(POSE_NAMES), pose)
    k_cyc = np.searchsorted(cycles, cyc)
    index = np.full((cycles.size, len(POSE_NAMES)), -1)
    for i in range(len(pose)):
        j = index[k_cyc[i], k_pose[i]]
        if j >= 0:
            raise DataError(f"{pose[i]} of cycle {cyc[i]} given twice (first on line {rows[j]})", source=f"{src}:{rows[i]}")
        index[k_cyc[i], k_pose[i]] = i
    if (index < 0).any():
        c, p = np.argwhere(index < 0)[0]
        raise DataError(f"cycle {cycles[c]} has no {POSE_NAMES[p]} (every cycle needs P1..P5)", source=src)
    return index


def _check_commands(model: KinematicModel, q: Array, index: Array, src: str, rows: Array) -> None:
    """Every pose commanded with the same joints ``q`` ``(cycles, 5, n)`` in every cycle (:data:`COMMAND_TOL_DEG`)."""
    scale = np.array([np.pi / 180.0 if t == "revolute" else 1.0 for t in model.joint_types])
    dev = np.abs(q - q[0]) / scale
    if (dev > COMMAND_TOL_DEG).any():
        c, p, j = np.argwhere(dev > COMMAND_TOL_DEG)[0]
        raise DataError(
            f"commanded q{j + 1} of {POSE_NAMES[p]} differs by {dev[c, p, j]:.4g} from its first command "
            f"(line {rows[index[0, p]]}); a test pose is commanded identically in every cycle "
            f"(tolerance {COMMAND_TOL_DEG:g} deg or mm)",
            source=f"{src}:{rows[index[c, p]]}",
        )


def _check_accuracy(model: KinematicModel, attained: Array, Tc: Array, src: str) -> None:
    """Mean attained positions ``(cycles, 5, 3)`` within :data:`MAX_AP_MM` of the commanded TCP ``Tc`` ``(5, 4, 4)``."""
    ap = np.linalg.norm(attained.mean(axis=0) - Tc[:, :3, 3], axis=1)
    if not (ap <= MAX_AP_MM).all():
        p = int(np.argmax(np.where(np.isfinite(ap), ap, np.inf)))
        raise DataError(
            f"{POSE_NAMES[p]}: the attained positions are on average {ap[p]:.6g} mm from the commanded TCP of "
            f"robot {model.name!r} (bound {MAX_AP_MM:g} mm): are x, y, z in mm and in the robot's world "
            "frame (its base)?",
            source=src,
        )


def _inside(model: KinematicModel, q: Array) -> Array:
    """Configurations at least ``LIMIT_MARGIN_RAD`` (revolute) or 1 mm (prismatic) inside the joint limits."""
    m = np.array([LIMIT_MARGIN_RAD if t == "revolute" else 1.0 for t in model.joint_types])
    lo, hi = model.joint_limits[:, 0] + m, model.joint_limits[:, 1] - m
    return ((q >= lo) & (q <= hi)).all(axis=-1)
