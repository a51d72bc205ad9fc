"""Inverse kinematics: :func:`solve_ik` (closed-form start in a branch + Newton on the actual model)
and :func:`inverse_kinematics` (batched Levenberg–Marquardt from given starts).

:func:`solve_ik` is the one to use for targets of a program: batched over targets ``(..., 4, 4)``,
it takes the closed-form solution of the model's *ideal arm* (spherical-wrist KUKA-type or UR-type,
:mod:`aimmcal.kinematics._ik_analytic`) in the requested branch, refines it by damped Newton steps on
the actual — calibrated, no longer spherical — model, and reports every target it cannot solve
(``docs/compensation.md``). :func:`inverse_kinematics` works for any
:class:`~aimmcal.kinematics.model.KinematicModel`, nominal or calibrated, from given starts.
Both find the joint targets that bring the *calibrated* model's TCP onto a desired pose. A
compliant model (``jointJ.c``, :mod:`aimmcal.kinematics.compliance`) and one with transmission
harmonics (``jointJ.sinH``/``cosH``, :mod:`aimmcal.kinematics.transmission`) are inverted through
their exact FK and joint Jacobian, so the commanded joints pre-compensate the gravity deflection and
the transmission error.

The stages of :func:`solve_ik`, each over all targets at once:

1. **start**: the closed-form solution of the model's ideal arm (``beta`` = 0, twists rounded
   to 90°, the structure's small offsets zeroed; :func:`aimmcal.kinematics._ik_analytic.ideal_arm`)
   in the requested branch, each joint at the 2π copy nearest ``q_start`` (default 0), on the
   target corrected :data:`CORRECTIONS` times by the model's deviation from the ideal arm
   (:func:`aimmcal.kinematics._ik_analytic.corrected_solutions`);
2. **Newton**: damped Newton steps on ``model`` itself (rows independent, converged rows frozen;
   revolute joints then moved to their 2π copy nearest ``q_start`` inside the limits);
3. **fallback**, for the rows not solved, damped LM (first λ = 1e-3, ``fallback_iterations``) from,
   in turn: ``q_start``; the start after :data:`FALLBACK_CORRECTIONS` corrections; the closed
   form with φ4 (KUKA-type) / φ6 (UR-type) set to each of :data:`WRIST_GRID_RAD` (a nearly
   singular wrist); the start carried by homotopy from the ideal arm's parameters to the
   model's (:data:`HOMOTOPY_STAGES`); the elbow and wrist pushed into the branch's side
   (:data:`PUSH_MARGIN_RAD`); the start plus each of :data:`FALLBACK_OFFSETS`. The candidates run
   in three batches (``q_start`` and corrected; the wrist grid; the rest) on the rows still left,
   every candidate of every row in one call, and a row takes the first candidate in this order
   that solves it in its branch (``stage`` says which);
4. **report**: solved, status and errors per row; nothing is moved silently.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from aimmcal.errors import DataError
from aimmcal.kinematics._ik_analytic import (
    N_BRANCHES,
    IdealArm,
    analytic_solutions,
    branch_of,
    corrected_solutions,
    ideal_arm,
    nearest_copy,
    push_into_branch,
)
from aimmcal.kinematics._ik_newton import Refined, refine
from aimmcal.kinematics.fk import forward_kinematics, joint_jacobian
from aimmcal.kinematics.model import KinematicModel
from aimmcal.result import Result
from aimmcal.transforms import Array, check_transform, invert


@dataclass(frozen=True)
class IKResult(Result):
    """Result of :func:`inverse_kinematics`.

    Attributes
    ----------
    q : (..., n_joints) array
        Joint values found (rad; mm for prismatic joints).
    solved : (...) bool array
        Converged to ``tol_mm`` / ``tol_rad`` within the joint limits.
    position_error_mm : (...) array
        Remaining TCP position error (mm).
    orientation_error_rad : (...) array
        Remaining orientation error (rad); 0 when solved for position only.
    iterations : int
        Iterations of the batch.
    success : bool
        Every target solved (property).
    status : str
        ``"solved"``, ``"partly_solved"`` or ``"not_solved"`` (property).
    message : str
        How many targets were solved (property).
    """

    q: Array
    solved: Array
    position_error_mm: Array
    orientation_error_rad: Array
    iterations: int

    @property
    def success(self) -> bool:
        return bool(np.all(self.solved))

    @property
    def status(self) -> str:
        return _batch_status(self.solved)

    @property
    def message(self) -> str:
        return f"{int(np.sum(self.solved))} of {np.size(self.solved)} targets solved in {self.iterations} iterations"


def _batch_status(solved: Array) -> str:
    """``"solved"`` (every row), ``"partly_solved"`` or ``"not_solved"`` (no row) of a batch's rows."""
    if np.all(solved):
        return "solved"
    return "partly_solved" if np.any(solved) else "not_solved"


def _errors(model: KinematicModel, q: Array, target: Array, position_only: bool, L: float):
    T, J = joint_jacobian(model, q)
    dp = target[:, :3, 3] - T[:, :3, 3]
    if position_only:
        e = dp / L
        Js = J[:, :3] / L
    else:
        dphi = Rotation.from_matrix(target[:, :3, :3] @ np.swapaxes(T[:, :3, :3], 1, 2)).as_rotvec()
        e = np.concatenate([dp / L, dphi], axis=1)
        Js = np.concatenate([J[:, :3] / L, J[:, 3:]], axis=1)
    return e, Js, dp


def _error_norms(e: Array, dp: Array, position_only: bool) -> tuple[Array, Array]:
    """Position error (mm) and orientation error (rad) ``(N,)`` of the scaled errors ``e`` and ``dp``."""
    pos_err = np.linalg.norm(dp, axis=1)
    rot_err = np.zeros_like(pos_err) if position_only else np.linalg.norm(e[:, 3:], axis=1)
    return pos_err, rot_err


def _damped_step(J: Array, e: Array, lam: Array, eye: Array) -> Array:
    """Levenberg–Marquardt step ``(JᵀJ + λ(I + diag JᵀJ))⁻¹ Jᵀe`` per row: ``J`` ``(N, r, n)``, ``e`` ``(N, r)``."""
    JtJ = np.einsum("nri,nrj->nij", J, J)
    g = np.einsum("nri,nr->ni", J, e)
    A = JtJ + lam[:, None, None] * (eye + np.einsum("nii->ni", JtJ)[:, :, None] * eye)
    return np.linalg.solve(A, g[..., None])[..., 0]


def inverse_kinematics(
    model: KinematicModel,
    T_world_tcp: ArrayLike,
    q0: ArrayLike,
    *,
    position_only: bool = False,
    tol_mm: float = 1e-6,
    tol_rad: float = 1e-9,
    max_iterations: int = 100,
    length_scale_mm: float = 1000.0,
) -> IKResult:
    """Joint values that put the TCP at ``T_world_tcp``, starting from ``q0``.

    Parameters
    ----------
    model : KinematicModel
    T_world_tcp : (..., 4, 4) array_like
        Target poses in the world (mm). With ``position_only`` only the translation is used.
    q0 : (..., n_joints) array_like
        Start configurations (broadcast against the targets); the solution stays in the
        branch (elbow, wrist) of the start.
    position_only : bool
        Solve for the TCP position alone (3 equations; the extra freedom stays near ``q0``).
    tol_mm, tol_rad : float
        Convergence tolerances on the position and orientation error.
    max_iterations : int
    length_scale_mm : float
        Scales position errors against orientation errors (1 rad ~ this many mm).

    Returns
    -------
    IKResult
        Never raises for an unreachable target: ``solved`` is False there.

    Notes
    -----
    Every row iterates on its own (its own damping, its own acceptance of a step), and a row that
    has converged is not evaluated again: one call over many targets and starts gives exactly what
    a loop of calls gives, and the cost per iteration is that of the rows still iterating. Solve
    many goals in one call (``T_world_tcp`` ``(G, S, 4, 4)`` against starts ``(G, S, n)``) rather than
    a loop over goals: ``iterations`` is then that of the slowest row.
    """
    target = check_transform(T_world_tcp, "T_world_tcp")
    q0 = model.check_joints(q0, "q0")
    shape = np.broadcast_shapes(target.shape[:-2], q0.shape[:-1])
    tgt = np.broadcast_to(target, shape + (4, 4)).reshape(-1, 4, 4)
    q = np.broadcast_to(q0, shape + (model.n_joints,)).reshape(-1, model.n_joints).copy()
    if max_iterations < 1:
        raise DataError(f"max_iterations must be >= 1, got {max_iterations}", source="inverse_kinematics")
    lo, hi = model.joint_limits[:, 0], model.joint_limits[:, 1]
    L = float(length_scale_mm)
    lam = np.full(q.shape[0], 1e-6)
    e, Js, dp = _errors(model, q, tgt, position_only, L)
    cost = (e**2).sum(axis=1)
    eye = np.eye(model.n_joints)
    it = 0
    for it in range(1, max_iterations + 1):  # noqa: B007 (it is reported)
        pos_err, rot_err = _error_norms(e, dp, position_only)
        done = (pos_err <= tol_mm) & (rot_err <= tol_rad)
        if done.all():
            break
        # only the rows still iterating are evaluated: a converged row never changes again, and
        # every row's step depends on that row alone (so a batch gives what a loop gives)
        a = np.flatnonzero(~done)
        q_new = np.clip(q[a] + _damped_step(Js[a], e[a], lam[a], eye), lo, hi)
        e_new, Js_new, dp_new = _errors(model, q_new, tgt[a], position_only, L)
        cost_new = (e_new**2).sum(axis=1)
        better = cost_new < cost[a]
        b = a[better]
        q[b], e[b], Js[b], dp[b], cost[b] = q_new[better], e_new[better], Js_new[better], dp_new[better], cost_new[better]
        lam[a] = np.where(better, np.maximum(lam[a] / 10, 1e-12), np.minimum(lam[a] * 10, 1e8))
    pos_err, rot_err = _error_norms(e, dp, position_only)
    solved = (pos_err <= tol_mm) & (rot_err <= tol_rad) & model.within_limits(q)
    return IKResult(
        q=q.reshape(shape + (model.n_joints,)),
        solved=solved.reshape(shape),
        position_error_mm=pos_err.reshape(shape),
        orientation_error_rad=rot_err.reshape(shape),
        iterations=it,
    )


#: Per-row statuses of :func:`solve_ik`.
IK_STATUSES = ("solved", "unreachable", "outside_joint_limits", "branch_changed", "not_converged")

#: Corrections of the target (:func:`~aimmcal.kinematics._ik_analytic.corrected_solutions`) before the
#: Newton steps of :func:`solve_ik`, and in its fallback run for the rows not solved then.
CORRECTIONS = 3
FALLBACK_CORRECTIONS = 40

#: Values (rad) of φ4 (KUKA-type) / φ6 (UR-type) tried as starts for the rows still not solved: near a
#: singular wrist the split between the two wrist angles that turn about nearly the same axis is free.
WRIST_GRID_RAD = tuple(np.linspace(-np.pi, np.pi, 12, endpoint=False))

#: Stages and Newton iterations per stage of the homotopy fallback of :func:`solve_ik`.
HOMOTOPY_STAGES = 8
HOMOTOPY_ITERATIONS = 8

#: How far (rad) the fallback start is pushed into the requested side of an elbow or wrist boundary.
PUSH_MARGIN_RAD = 0.05

#: Fixed offsets (rad) added to the closed-form start for the fallback runs of :func:`solve_ik`: the
#: wrist's near-null direction (q4 and q6 turning against each other) both ways, then all joints.
FALLBACK_OFFSETS = (
    (0.0, 0.0, 0.0, 0.2, 0.0, -0.2),
    (0.0, 0.0, 0.0, -0.2, 0.0, 0.2),
    (0.02, -0.02, 0.02, -0.02, 0.02, -0.02),
)


def _homotopy(model: KinematicModel, arm: IdealArm, target: Array, q0: Array, **kw) -> Array:
    """Track the ideal arm's solution ``q0`` ``(N, n)`` while its parameters move to the model's in
    :data:`HOMOTOPY_STAGES` equal steps (a few Newton iterations each, joints unclipped)."""
    rigid = model.with_load(None) if model.load is not None else model
    p0, p1 = arm.model.parameters, rigid.parameters
    q = q0
    for t in np.linspace(0.0, 1.0, HOMOTOPY_STAGES + 1)[1:]:
        m_t = rigid.with_parameters(p0 + t * (p1 - p0))
        q = refine(m_t, target, q, max_iterations=HOMOTOPY_ITERATIONS, damping=1e-6, **{**kw, "clip": False}).q
    return q


@dataclass(frozen=True)
class IKSolution(Result):
    """Result of :func:`solve_ik`.

    Attributes
    ----------
    q : (..., n_joints) array
        Joint values (rad) — the solution where ``solved``, else the best values found (inside the
        joint limits; do not command them).
    solved : (...) bool array
        Solved to ``tol_mm`` / ``tol_rad``, inside the joint limits, in the requested branch.
    statuses : (...) array of str
        Per target, one of :data:`IK_STATUSES`: ``"solved"``; ``"unreachable"`` (out of the ideal
        arm's reach in that branch and no solution found on the model); ``"outside_joint_limits"``
        (the branch's solution lies outside the limits); ``"branch_changed"`` (converged, but to
        another branch); ``"not_converged"``.
    message : str
        Summary: how many targets were solved, how many failed with which status.
    position_error_mm, orientation_error_rad : (...) arrays
        Remaining TCP error at ``q`` (mm, rad).
    branch : (...) int array
        Branch of ``q`` (``0 … 7``, :func:`ik_branch`); −1 for a model without an ideal arm.
    requested_branch : (...) int array
        The branch asked for (−1: none).
    stage : (...) array of str
        Which stage solved the row (:func:`solve_ik`): ``"newton"`` (the first pass), else the fallback
        run ``"start"``, ``"corrected"``, ``"wrist"``, ``"homotopy"``, ``"push"``, ``"offset"``; ``""`` when
        not solved.
    iterations : int
        Newton iterations of the first pass (that of the slowest row).
    success : bool
        Every target solved (property).
    status : str
        ``"solved"``, ``"partly_solved"`` or ``"not_solved"`` (property).
    """

    q: Array
    solved: Array
    statuses: Array
    message: str
    position_error_mm: Array
    orientation_error_rad: Array
    branch: Array
    requested_branch: Array
    stage: Array
    iterations: int

    @property
    def success(self) -> bool:
        return bool(np.all(self.solved))

    @property
    def status(self) -> str:
        return _batch_status(self.solved)


def ik_branch(model: KinematicModel, q: ArrayLike) -> Array:
    """Branch ``0 … 7`` of configurations ``q`` ``(..., 6)`` (rad): ``4·shoulder + 2·elbow + wrist``.

    shoulder = 1: wrist point behind joint 1's axis (KUKA's overhead area); elbow = 1: forearm on
    the far side of the stretched-arm position; wrist = 1: ``sin(θ5 + q5) < 0`` (the exact
    definitions per arm family are in :mod:`aimmcal.kinematics._ik_analytic`; ``docs/compensation.md``).

    Raises
    ------
    DataError
        For a model with no ideal arm (not a 6-joint KUKA-type or UR-type arm).
    """
    arm = ideal_arm(model)
    if arm is None:
        raise DataError("branches are defined for 6-joint spherical-wrist (KUKA-type) and UR-type arms only", source=model.name)
    return branch_of(arm, model.check_joints(q))


def _check_iterations(max_iterations: int, fallback_iterations: int) -> None:
    for key, v in (("max_iterations", max_iterations), ("fallback_iterations", fallback_iterations)):
        if v < 0 or (key == "max_iterations" and v < 1):
            raise DataError(f"{key} must be >= {1 if key == 'max_iterations' else 0}, got {v}", source="solve_ik")


def _broadcast_start(
    model: KinematicModel, arm: IdealArm | None, target: Array, q_start: ArrayLike | None, branch: ArrayLike | None
) -> tuple[tuple[int, ...], Array | None]:
    """The batch shape of targets and starts, and the starts ``(n, n_joints)`` (None without ``q_start``).

    Raises :class:`DataError` for starts that do not broadcast, and when neither a closed form
    (``arm``) and a branch nor ``q_start`` say where to start.
    """
    shape, start = target.shape[:-2], None
    if q_start is not None:
        qs = model.check_joints(q_start, "q_start")
        try:
            shape = np.broadcast_shapes(shape, qs.shape[:-1])
        except ValueError:
            raise DataError(
                f"q_start {qs.shape} does not broadcast against the targets {target.shape}", source="solve_ik"
            ) from None
        start = np.broadcast_to(qs, shape + (model.n_joints,)).reshape(-1, model.n_joints)
    if arm is None and start is None:
        raise DataError(
            f"{model.name} has no closed-form start (not a 6-joint KUKA-type or UR-type arm): give q_start", source="solve_ik"
        )
    if branch is None and start is None:
        raise DataError("give q_start or branch (0 … 7) for each target", source="solve_ik")
    return shape, start


def _requested_branch(arm: IdealArm, start: Array | None, branch: ArrayLike | None, shape: tuple[int, ...]) -> Array:
    """The branch ``(n,)`` asked for each target: ``branch`` broadcast, else that of ``start``."""
    if branch is None:
        return branch_of(arm, start)
    b = np.asarray(branch)
    if b.dtype.kind not in "iu" or b.size == 0 or b.min() < 0 or b.max() >= N_BRANCHES:
        raise DataError(f"branch must be integers 0 … {N_BRANCHES - 1}, got {b.ravel()[:4].tolist()}", source="solve_ik")
    try:
        return np.broadcast_to(b, shape).reshape(-1).astype(int)
    except ValueError:
        raise DataError(f"branch {b.shape} does not broadcast against the targets {shape}", source="solve_ik") from None


def _settle(model: KinematicModel, arm: IdealArm | None, r: Refined, ref: Array, want: Array) -> tuple[Array, Array]:
    """Joints at their 2π copy near the reference ``ref`` and inside the limits; solved in the branch ``want``?"""
    qr = r.q if arm is None else nearest_copy(r.q, ref, model.joint_limits)
    got = r.converged & model.within_limits(qr)
    if arm is not None:
        got &= branch_of(arm, qr) == want
    return qr, got


def _fallback_tiers(has_start: bool, has_arm: bool) -> list[list[str]]:
    """The fallback candidates of :func:`solve_ik` in their three batches, in the order they are tried."""
    tiers: list[list[str]] = [["start"] if has_start else []]
    if has_arm:
        tiers[0].append("corrected")
        tiers.append(["wrist"] * len(WRIST_GRID_RAD))
        tiers.append(["homotopy", "push", *["offset"] * len(FALLBACK_OFFSETS)])
    return tiers


def _fallback_starts(
    model: KinematicModel,
    arm: IdealArm | None,
    tier: list[str],
    tgt: Array,
    left: Array,
    start: Array | None,
    ref: Array,
    q0: Array,
    want: Array,
    reach: Array,
    kw: dict,
) -> list[Array]:
    """One start ``(len(left), n)`` per candidate of ``tier`` for the rows ``left``.

    The ``"corrected"`` candidate also updates ``reach[left]`` (the ideal arm's reach after the
    :data:`FALLBACK_CORRECTIONS` corrections).
    """
    starts = []
    if "wrist" in tier:  # the grid's closed form on the target corrected at the first start
        E = invert(forward_kinematics(arm.model, q0[left])) @ forward_kinematics(model, q0[left])
        t_wrist = tgt[left] @ invert(E)
    for k, kind in enumerate(tier):
        if kind == "start":
            starts.append(start[left])
        elif kind == "corrected":
            qi, reach[left] = corrected_solutions(arm, model, tgt[left], want[left], ref[left], FALLBACK_CORRECTIONS)
            starts.append(qi)
        elif kind == "wrist":
            wr = ref[left].copy()
            wr[:, 3 if arm.family == "pieper" else 5] = WRIST_GRID_RAD[k - tier.index("wrist")]
            starts.append(analytic_solutions(arm, t_wrist, want[left], wr, free_wrist=True)[0])
        elif kind == "homotopy":
            starts.append(_homotopy(model, arm, tgt[left], q0[left], **kw))
        elif kind == "push":
            starts.append(push_into_branch(arm, q0[left], want[left], PUSH_MARGIN_RAD))
        else:
            starts.append(q0[left] + np.asarray(FALLBACK_OFFSETS[k - tier.index("offset")]))
    return starts


def _first_solving(
    model: KinematicModel,
    arm: IdealArm | None,
    tgt: Array,
    left: Array,
    starts: list[Array],
    ref: Array,
    want: Array,
    iterations: int,
    kw: dict,
) -> tuple[Array, Array, Refined, Array, Array]:
    """Refine every candidate of every row in one batch; a row takes its first candidate that solves it.

    Returns the rows solved, the index of their candidate, the batch's :class:`Refined`, the
    solved rows' entries in it and their settled joints.
    """
    K, L = len(starts), left.size
    cand_rows = np.tile(left, K)
    r = refine(model, tgt[cand_rows], np.concatenate(starts), max_iterations=iterations, damping=1e-3, **kw)
    qr, got = _settle(model, arm, r, ref[cand_rows], want[cand_rows])
    got = got.reshape(K, L)
    has = got.any(axis=0)
    first_k = np.argmax(got, axis=0)[has]
    pick = first_k * L + np.flatnonzero(has)
    return left[has], first_k, r, pick, qr[pick]


def _newton(
    model: KinematicModel, arm: IdealArm | None, tgt: Array, q0: Array, ref: Array, want: Array, iterations: int, kw: dict
) -> tuple[Refined, tuple[Array, Array, Array, Array, Array, Array]]:
    """Stage 2 of :func:`solve_ik`: Newton from the closed-form starts; the per-row arrays
    ``(q, ok, pos, rot, converged, stage)`` it leaves."""
    first = refine(model, tgt, q0, max_iterations=iterations, damping=1e-9, **kw)
    rows = np.arange(tgt.shape[0])
    q, ok = _settle(model, arm, first, ref[rows], want[rows])
    pos, rot = first.position_error_mm.copy(), first.orientation_error_rad.copy()
    stage = np.where(ok, "newton", "").astype(object)
    return first, (q, ok, pos, rot, first.converged.copy(), stage)


def _fallback(
    model: KinematicModel,
    arm: IdealArm | None,
    tgt: Array,
    start: Array | None,
    ref: Array,
    q0: Array,
    want: Array,
    reach: Array,
    iterations: int,
    kw: dict,
    rows_out: tuple[Array, Array, Array, Array, Array, Array],
) -> None:
    """Stage 3 of :func:`solve_ik`: the fallback runs, batch after batch, on the rows still not solved.

    ``rows_out`` are the per-row arrays ``(q, ok, pos, rot, converged, stage)`` of the solution so
    far; the rows a run solves are written into them (and ``reach`` by the ``"corrected"`` run).
    """
    q, ok, pos, rot, converged, stage = rows_out
    for tier in _fallback_tiers(start is not None, arm is not None):
        left = np.flatnonzero(~ok)
        if left.size == 0:
            break
        if tier:
            starts = _fallback_starts(model, arm, tier, tgt, left, start, ref, q0, want, reach, kw)
            take, first_k, r, pick, q_take = _first_solving(model, arm, tgt, left, starts, ref, want, iterations, kw)
            q[take], pos[take], rot[take] = q_take, r.position_error_mm[pick], r.orientation_error_rad[pick]
            converged[take], ok[take], stage[take] = True, True, np.asarray(tier, dtype=object)[first_k]


def _row_statuses(ok: Array, converged: Array, have: Array, want: Array, fits: Array, reach: Array) -> Array:
    """One of :data:`IK_STATUSES` per row (later rules win: solved over unreachable over limits …)."""
    status = np.full(ok.shape, "not_converged", dtype=object)
    status[converged & (have != want)] = "branch_changed"
    status[~ok & ~fits] = "outside_joint_limits"
    status[~ok & ~reach] = "unreachable"
    status[ok] = "solved"
    return status.astype(str)


def _summary(status: Array) -> str:
    """``"k of n targets solved; …"`` with the count of every failing status."""
    counts = {s: int((status == s).sum()) for s in IK_STATUSES[1:] if (status == s).any()}
    return f"{int((status == 'solved').sum())} of {status.size} targets solved" + (
        "; " + ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in counts.items()) if counts else ""
    )


def _initial_solutions(
    model: KinematicModel, arm: IdealArm | None, tgt: Array, start: Array | None, branch: ArrayLike | None, shape
) -> tuple[Array, Array, Array, Array]:
    """Stage 1 of :func:`solve_ik`: requested branch, closed-form start, in reach, inside the limits (each ``(n, …)``)."""
    n = tgt.shape[0]
    if arm is None:
        return np.full(n, -1), start, np.ones(n, bool), np.ones(n, bool)
    want = _requested_branch(arm, start, branch, shape)
    q0, reach = corrected_solutions(arm, model, tgt, want, start if start is not None else np.zeros((n, 6)), CORRECTIONS)
    return want, q0, reach, model.within_limits(q0)


def solve_ik(
    model: KinematicModel,
    T_world_tcp: ArrayLike,
    *,
    q_start: ArrayLike | None = None,
    branch: ArrayLike | None = None,
    tol_mm: float = 1e-6,
    tol_rad: float = 1e-8,
    max_iterations: int = 12,
    fallback_iterations: int = 100,
    length_scale_mm: float = 1000.0,
) -> IKSolution:
    """Joints that put the TCP at each target, in a given branch, on the actual (calibrated) model.

    Stages (module docs), over all targets at once: closed-form start, Newton, fallback, report.

    Parameters
    ----------
    model : KinematicModel
        Six revolute joints (Hayati or DH) close to a KUKA-type or UR-type arm for the closed-form
        start; any other model needs ``q_start`` (Newton from there, no branch).
    T_world_tcp : (..., 4, 4) array_like
        Target TCP poses in the world (mm).
    q_start : (..., n_joints) array_like, optional
        A configuration (rad) in each target's branch (the program's previous point, the nominal joints):
        it sets the branch (unless ``branch`` is given) and every joint's 2π copy; broadcast.
    branch : int or (...) array_like of int, optional
        The branch ``0 … 7`` (:func:`ik_branch`); needed when ``q_start`` is not given.
    tol_mm, tol_rad : float
        A target is solved when the TCP is within ``tol_mm`` (mm) and ``tol_rad`` (rad) of it.
    max_iterations, fallback_iterations : int
        Newton iterations of stage 2, of each fallback run.
    length_scale_mm : float
        Scales position errors against orientation errors in the steps (1 rad ~ this many mm).

    Returns
    -------
    IKSolution

    Raises
    ------
    DataError
        Neither ``q_start`` nor ``branch`` given; a branch outside ``0 … 7``; no ideal arm and no
        ``q_start``; shapes that do not broadcast.

    Examples
    --------
    >>> from aimmcal.kinematics import forward_kinematics, kuka_kr500_paper_truth
    >>> m = kuka_kr500_paper_truth()
    >>> q = np.array([0.3, 0.2, -0.4, 0.5, 0.6, -0.7])
    >>> sol = solve_ik(m, forward_kinematics(m, q), branch=ik_branch(m, q))
    >>> bool(sol.success), str(sol.statuses), bool(np.allclose(sol.q, q, atol=1e-9))
    (True, 'solved', True)
    """
    target = check_transform(T_world_tcp, "T_world_tcp")
    _check_iterations(max_iterations, fallback_iterations)
    arm = ideal_arm(model)
    shape, start = _broadcast_start(model, arm, target, q_start, branch)
    tgt = np.broadcast_to(target, shape + (4, 4)).reshape(-1, 4, 4)
    want, q0, reach, fits = _initial_solutions(model, arm, tgt, start, branch, shape)
    ref = start if start is not None else np.zeros((tgt.shape[0], model.n_joints))
    kw = {"tol_mm": tol_mm, "tol_rad": tol_rad, "length_scale_mm": length_scale_mm, "clip": arm is None}
    first, rows_out = _newton(model, arm, tgt, q0, ref, want, max_iterations, kw)
    if fallback_iterations > 0:
        _fallback(model, arm, tgt, start, ref, q0, want, reach, fallback_iterations, kw, rows_out)
    q, ok, pos, rot, converged, stage = rows_out
    have = branch_of(arm, q) if arm is not None else np.full(tgt.shape[0], -1)
    status = _row_statuses(ok, converged, have, want, fits, reach)
    return IKSolution(
        q=q.reshape(shape + (model.n_joints,)),
        solved=ok.reshape(shape),
        statuses=status.reshape(shape),
        message=_summary(status),
        position_error_mm=pos.reshape(shape),
        orientation_error_rad=rot.reshape(shape),
        branch=have.reshape(shape),
        requested_branch=want.reshape(shape),
        stage=stage.astype(str).reshape(shape),
        iterations=first.iterations,
    )
