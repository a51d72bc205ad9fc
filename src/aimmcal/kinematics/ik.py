"""Inverse kinematics: :func:`solve_ik` (closed-form start in a branch + Newton on the actual model)
and :func:`inverse_kinematics` (batched Levenberg–Marquardt from given starts).

:func:`solve_ik` is the one to use for targets of a program: batched over targets ``(..., 4, 4)``,
it takes the closed-form solution of the model's *ideal arm* (spherical-wrist KUKA-type or UR-type,
:mod:`aimmcal.kinematics._ik_analytic`) in the requested branch, refines it by damped Newton steps on
the actual — calibrated, no longer spherical — model, and reports every target it cannot solve
(``docs/compensation.md``). :func:`inverse_kinematics` works for any
:class:`~aimmcal.kinematics.model.KinematicModel`, nominal or calibrated, from given starts.
Both find the joint targets that bring the *calibrated* model's TCP onto a desired pose. A
compliant model (``jointJ.c``, :mod:`aimmcal.kinematics.compliance`) is inverted through its
exact FK and joint Jacobian, so the commanded joints pre-compensate the gravity deflection.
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
from aimmcal.transforms import Array, check_transform, invert


@dataclass(frozen=True)
class IKResult:
    """Result of :func:`inverse_kinematics`.

    Attributes
    ----------
    q : (..., n_joints) array
        Joint values found (rad; mm for prismatic joints).
    success : (...) bool array
        Converged to ``tol_mm`` / ``tol_rad`` within the joint limits.
    position_error_mm : (...) array
        Remaining TCP position error (mm).
    orientation_error_rad : (...) array
        Remaining orientation error (rad); 0 when solved for position only.
    iterations : int
        Iterations of the batch.
    """

    q: Array
    success: Array
    position_error_mm: Array
    orientation_error_rad: Array
    iterations: int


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
        Never raises for an unreachable target: ``success`` is False there.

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
        pos_err = np.linalg.norm(dp, axis=1)
        rot_err = np.zeros_like(pos_err) if position_only else np.linalg.norm(e[:, 3:], axis=1)
        done = (pos_err <= tol_mm) & (rot_err <= tol_rad)
        if done.all():
            break
        # only the rows still iterating are evaluated: a converged row never changes again, and
        # every row's step depends on that row alone (so a batch gives what a loop gives)
        a = np.flatnonzero(~done)
        Ja, ea = Js[a], e[a]
        JtJ = np.einsum("nri,nrj->nij", Ja, Ja)
        g = np.einsum("nri,nr->ni", Ja, ea)
        A = JtJ + lam[a, None, None] * (eye + np.einsum("nii->ni", JtJ)[:, :, None] * eye)
        step = np.linalg.solve(A, g[..., None])[..., 0]
        q_new = np.clip(q[a] + step, lo, hi)
        e_new, Js_new, dp_new = _errors(model, q_new, tgt[a], position_only, L)
        cost_new = (e_new**2).sum(axis=1)
        better = cost_new < cost[a]
        b = a[better]
        q[b], e[b], Js[b], dp[b], cost[b] = q_new[better], e_new[better], Js_new[better], dp_new[better], cost_new[better]
        lam[a] = np.where(better, np.maximum(lam[a] / 10, 1e-12), np.minimum(lam[a] * 10, 1e8))
    pos_err = np.linalg.norm(dp, axis=1)
    rot_err = np.zeros_like(pos_err) if position_only else np.linalg.norm(e[:, 3:], axis=1)
    success = (pos_err <= tol_mm) & (rot_err <= tol_rad) & model.within_limits(q)
    return IKResult(
        q=q.reshape(shape + (model.n_joints,)),
        success=success.reshape(shape),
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
class IKSolution:
    """Result of :func:`solve_ik`.

    Attributes
    ----------
    q : (..., n_joints) array
        Joint values (rad) — the solution where ``success``, else the best values found (inside the
        joint limits; do not command them).
    success : (...) bool array
        Solved to ``tol_mm`` / ``tol_rad``, inside the joint limits, in the requested branch.
    status : (...) array of str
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
    """

    q: Array
    success: Array
    status: Array
    message: str
    position_error_mm: Array
    orientation_error_rad: Array
    branch: Array
    requested_branch: Array
    stage: Array
    iterations: int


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

    Stages, each over all targets at once:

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
    4. **report**: success, status and errors per row; nothing is moved silently.

    Parameters
    ----------
    model : KinematicModel
        Six revolute joints (Hayati or DH) close to a KUKA-type or UR-type arm for the closed-form
        start; any other model needs ``q_start`` (Newton from there, no branch).
    T_world_tcp : (..., 4, 4) array_like
        Target TCP poses in the world (mm).
    q_start : (..., n_joints) array_like, optional
        A configuration in each target's branch (e.g. the program's previous point or the nominal
        controller's joints, rad); it sets the branch (unless ``branch`` is given) and the 2π copy
        of every joint. Broadcast against the targets.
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
    >>> bool(sol.success), str(sol.status), bool(np.allclose(sol.q, q, atol=1e-9))
    (True, 'solved', True)
    """
    target = check_transform(T_world_tcp, "T_world_tcp")
    for key, v in (("max_iterations", max_iterations), ("fallback_iterations", fallback_iterations)):
        if v < 0 or (key == "max_iterations" and v < 1):
            raise DataError(f"{key} must be >= {1 if key == 'max_iterations' else 0}, got {v}", source="solve_ik")
    shape = target.shape[:-2]
    start = None
    if q_start is not None:
        qs = model.check_joints(q_start, "q_start")
        try:
            shape = np.broadcast_shapes(shape, qs.shape[:-1])
        except ValueError:
            raise DataError(
                f"q_start {qs.shape} does not broadcast against the targets {target.shape}", source="solve_ik"
            ) from None
        start = np.broadcast_to(qs, shape + (model.n_joints,)).reshape(-1, model.n_joints)
    arm = ideal_arm(model)
    if arm is None and start is None:
        raise DataError(
            f"{model.name} has no closed-form start (not a 6-joint KUKA-type or UR-type arm): give q_start", source="solve_ik"
        )
    if branch is None and start is None:
        raise DataError("give q_start or branch (0 … 7) for each target", source="solve_ik")
    tgt = np.broadcast_to(target, shape + (4, 4)).reshape(-1, 4, 4)
    n = tgt.shape[0]
    if arm is None:
        want = np.full(n, -1)
        q0, reach, fits = start, np.ones(n, bool), np.ones(n, bool)
    else:
        if branch is None:
            want = branch_of(arm, start)
        else:
            b = np.asarray(branch)
            if b.dtype.kind not in "iu" or b.size == 0 or b.min() < 0 or b.max() >= N_BRANCHES:
                raise DataError(f"branch must be integers 0 … {N_BRANCHES - 1}, got {b.ravel()[:4].tolist()}", source="solve_ik")
            try:
                want = np.broadcast_to(b, shape).reshape(-1).astype(int)
            except ValueError:
                raise DataError(f"branch {b.shape} does not broadcast against the targets {shape}", source="solve_ik") from None
        q0, reach = corrected_solutions(arm, model, tgt, want, start if start is not None else np.zeros((n, 6)), CORRECTIONS)
        fits = model.within_limits(q0)

    ref = start if start is not None else np.zeros((n, model.n_joints))
    kw = {"tol_mm": tol_mm, "tol_rad": tol_rad, "length_scale_mm": length_scale_mm, "clip": arm is None}

    def settle(r: Refined, rows: Array) -> tuple[Array, Array]:
        """Joints at their 2π copy near the reference and inside the limits; solved in the branch?"""
        qr = r.q if arm is None else nearest_copy(r.q, ref[rows], model.joint_limits)
        got = r.converged & model.within_limits(qr)
        if arm is not None:
            got &= branch_of(arm, qr) == want[rows]
        return qr, got

    rows = np.arange(n)
    first = refine(model, tgt, q0, max_iterations=max_iterations, damping=1e-9, **kw)
    q, ok = settle(first, rows)
    pos, rot = first.position_error_mm.copy(), first.orientation_error_rad.copy()
    converged = first.converged.copy()
    stage = np.where(ok, "newton", "").astype(object)
    tiers: list[list[str]] = [["start"] if start is not None else []]
    if arm is not None:
        tiers[0].append("corrected")
        tiers.append(["wrist"] * len(WRIST_GRID_RAD))
        tiers.append(["homotopy", "push", *["offset"] * len(FALLBACK_OFFSETS)])
    for tier in tiers:
        left = np.flatnonzero(~ok)
        if left.size == 0 or fallback_iterations == 0:
            break
        if not tier:
            continue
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
        # every candidate of every row in one batch; a row takes its first candidate that solves it
        K, L = len(tier), left.size
        cand_rows = np.tile(left, K)
        r = refine(model, tgt[cand_rows], np.concatenate(starts), max_iterations=fallback_iterations, damping=1e-3, **kw)
        qr, got = settle(r, cand_rows)
        got = got.reshape(K, L)
        has = got.any(axis=0)
        first_k = np.argmax(got, axis=0)[has]
        pick = first_k * L + np.flatnonzero(has)
        take = left[has]
        q[take], pos[take], rot[take] = qr[pick], r.position_error_mm[pick], r.orientation_error_rad[pick]
        converged[take] = True
        ok[take] = True
        stage[take] = np.asarray(tier, dtype=object)[first_k]
    have = branch_of(arm, q) if arm is not None else np.full(n, -1)
    status = np.full(n, "not_converged", dtype=object)
    status[converged & (have != want)] = "branch_changed"
    status[~ok & ~fits] = "outside_joint_limits"
    status[~ok & ~reach] = "unreachable"
    status[ok] = "solved"
    status = status.astype(str)
    counts = {s: int((status == s).sum()) for s in IK_STATUSES[1:] if (status == s).any()}
    message = f"{int(ok.sum())} of {n} targets solved" + (
        "; " + ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in counts.items()) if counts else ""
    )
    return IKSolution(
        q=q.reshape(shape + (model.n_joints,)),
        success=ok.reshape(shape),
        status=status.reshape(shape),
        message=message,
        position_error_mm=pos.reshape(shape),
        orientation_error_rad=rot.reshape(shape),
        branch=have.reshape(shape),
        requested_branch=want.reshape(shape),
        stage=stage.astype(str).reshape(shape),
        iterations=first.iterations,
    )
