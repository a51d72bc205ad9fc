"""Program compensation ("filtering"): the targets a nominal controller must be sent so that the real arm
arrives where the part needs it.

A controller computes with its *nominal* model ``N``; the arm moves as the *calibrated* model ``C``
says. For a desired TCP pose ``T_d`` (world frame, mm) of a program row, the compensated joints
``q_c`` solve ``FK_C(q_c) = T_d`` (:func:`aimmcal.kinematics.ik.solve_ik` on ``C``, in the row's
branch, inside ``C``'s joint limits), and the compensated Cartesian target is what the nominal
controller maps onto those joints, ``T_cmd = FK_N(q_c)``: sent ``q_c`` as axis values (KRL
``E6AXIS``) or ``T_cmd`` as a Cartesian target in the same configuration (KRL ``E6POS`` with the
branch kept), the nominal controller moves the arm to ``q_c``, and the arm's TCP to ``T_d``.

Two kinds of program rows:

* a Cartesian target ``T_d`` with a branch (:func:`aimmcal.kinematics.ik.ik_branch`), solved from the
  ideal arm's closed form, each joint at the 2π copy nearest 0 inside the limits;
* controller axis values, i.e. nominal joints ``q_n``: the program's intent is where the nominal model
  puts the TCP, ``T_d = FK_N(q_n)``, and ``q_n`` gives the branch and every joint's 2π copy.

Nothing is moved silently: a row the calibrated arm cannot reach in its branch inside its joint limits
keeps NaN joints and targets and a status saying why (``docs/compensation.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.kinematics._ik_analytic import boundary_sines, ideal_arm
from aimmcal.kinematics._ik_newton import rotation_error
from aimmcal.kinematics.fk import forward_kinematics
from aimmcal.kinematics.ik import ik_branch, solve_ik
from aimmcal.kinematics.model import KinematicModel
from aimmcal.result import Result
from aimmcal.transforms import Array, check_transform

#: An axis row whose nominal elbow or wrist is this close to its branch boundary (the sine of
#: :func:`aimmcal.kinematics._ik_analytic.boundary_sines` below it) is solved in the branches across
#: those boundaries too, and the solution nearest the nominal joints is taken: the calibrated arm's
#: stretched elbow and straight wrist lie elsewhere by the size of its errors, so the nominal joints'
#: side of the boundary says nothing there (and the program's own side may be out of reach).
BOUNDARY_EITHER = 0.03


@dataclass(frozen=True)
class Compensation(Result):
    """Result of :func:`compensate` for ``N`` program rows.

    Attributes
    ----------
    q : (N, n_joints) array
        Compensated joints (rad) of the calibrated arm; NaN where not ``solved``.
    T_command : (N, 4, 4) array
        The nominal controller's Cartesian target ``FK_N(q)`` (world frame, mm); NaN where not ``solved``.
    desired : (N, 4, 4) array
        The desired TCP poses (world frame, mm).
    solved : (N,) bool array
        The row was compensated.
    statuses : (N,) array of str
        :data:`aimmcal.kinematics.ik.IK_STATUSES` of the calibrated arm's IK per row.
    branch : (N,) int array
        The branch each row was solved in (:func:`aimmcal.kinematics.ik.ik_branch`).
    residual_mm, residual_rad : (N,) arrays
        ``|FK_C(q) − T_d|``: position (mm) and rotation angle (rad) the calibrated model predicts at
        the compensated joints (~1e-9 where solved; the IK's remaining error elsewhere).
    command_residual_mm : (N,) array
        The same through the Cartesian path: the nominal model's IK of ``T_command`` in the row's
        branch, then ``FK_C`` of those joints against ``T_d`` (mm); NaN where not ``solved``.
    uncompensated_mm : (N,) array
        What the calibrated model predicts for the program as written: ``|FK_C(q_n) − T_d|`` for
        axis rows, ``|FK_C(IK_N(T_d)) − T_d|`` for Cartesian rows (mm; NaN where the nominal IK fails).
    message : str
        How many rows were compensated, how many failed with which status.
    success : bool
        Every row compensated (property).
    status : str
        ``"solved"``, ``"partly_solved"`` or ``"not_solved"`` (property).
    """

    q: Array
    T_command: Array
    desired: Array
    solved: Array
    statuses: Array
    branch: Array
    residual_mm: Array
    residual_rad: Array
    command_residual_mm: Array
    uncompensated_mm: Array
    message: str

    @property
    def success(self) -> bool:
        return bool(np.all(self.solved))

    @property
    def status(self) -> str:
        if self.success:
            return "solved"
        return "partly_solved" if np.any(self.solved) else "not_solved"

    @property
    def unreachable_rows(self) -> Array:
        """Indices (0-based) of the rows not compensated."""
        return np.flatnonzero(~self.solved)


def _joint_distance(q: Array, ref: Array) -> Array:
    """Largest joint move ``(N,)`` (rad) from ``ref`` to ``q``."""
    return np.abs(q - ref).max(axis=1)


def _pose_errors(T: Array, T_ref: Array) -> tuple[Array, Array]:
    pos = np.linalg.norm(T[:, :3, 3] - T_ref[:, :3, 3], axis=1)
    rot = np.linalg.norm(rotation_error(T_ref[:, :3, :3], T[:, :3, :3]), axis=1)
    return pos, rot


def _program_rows(
    calibrated: KinematicModel,
    nominal: KinematicModel,
    T_desired: ArrayLike | None,
    branch: ArrayLike | None,
    q_nominal: ArrayLike | None,
) -> tuple[Array, Array | None, Array]:
    """The desired poses ``(N, 4, 4)``, the start joints (axis rows; None for Cartesian rows) and the branches."""
    if nominal.n_joints != calibrated.n_joints or nominal.joint_types != calibrated.joint_types:
        raise DataError(
            f"the controller's model {nominal.name!r} has joints {nominal.joint_types}, the calibrated "
            f"{calibrated.name!r} {calibrated.joint_types}",
            source="compensate",
        )
    if (T_desired is None) == (q_nominal is None):
        raise DataError("give either T_desired (Cartesian rows) or q_nominal (axis rows)", source="compensate")
    if q_nominal is not None:
        qn = nominal.check_joints(q_nominal, "q_nominal").reshape(-1, nominal.n_joints)
        desired, start, want = forward_kinematics(nominal, qn), qn, ik_branch(calibrated, qn)
    else:
        desired = check_transform(T_desired, "T_desired").reshape(-1, 4, 4)
        if branch is None:
            raise DataError("Cartesian rows need a branch (0 … 7) each", source="compensate")
        want = np.broadcast_to(np.asarray(branch), desired.shape[:1])
        start = None
    if desired.shape[0] == 0:
        raise DataError("no program rows", source="compensate")
    return desired, start, want


def _calibrated_joints(
    calibrated: KinematicModel, desired: Array, start: Array | None, want: Array
) -> tuple[Array, Array, Array, Array]:
    """The calibrated arm's IK in each row's branch; near an elbow or wrist boundary
    (:data:`BOUNDARY_EITHER`) also across it, keeping the solution nearest ``start``.

    Returns ``(solved, q, statuses, branch)`` per row.
    """
    sol = solve_ik(calibrated, desired, q_start=start, branch=want)
    ok, q_sol, status, got = sol.solved.copy(), sol.q.copy(), sol.statuses.copy(), sol.requested_branch.copy()
    arm = ideal_arm(calibrated)
    if start is None or arm is None:
        return ok, q_sol, status, got
    near = np.abs(boundary_sines(arm, start)) < BOUNDARY_EITHER  # (N, 2): elbow (bit 1), wrist (bit 0)
    dist = np.where(ok, _joint_distance(q_sol, start), np.inf)
    for flip in (1, 2, 3):  # wrist, elbow, both
        rows = np.flatnonzero((near[:, 1] | (flip & 1 == 0)) & (near[:, 0] | (flip & 2 == 0)))
        if rows.size == 0:
            continue
        other = solve_ik(calibrated, desired[rows], q_start=start[rows], branch=want[rows] ^ flip)
        d = np.where(other.solved, _joint_distance(other.q, start[rows]), np.inf)
        better = d < dist[rows]
        r = rows[better]
        ok[r], q_sol[r], status[r], got[r], dist[r] = True, other.q[better], "solved", want[r] ^ flip, d[better]
    return ok, q_sol, status, got


def _command_path(
    calibrated: KinematicModel, nominal: KinematicModel, desired: Array, q_sol: Array, ok: Array
) -> tuple[Array, Array]:
    """The nominal controller's Cartesian targets ``FK_N(q)`` and what the calibrated arm does with them (mm)."""
    T_cmd = np.full_like(desired, np.nan)
    cmd_res = np.full(len(desired), np.nan)
    if ok.any():
        T_cmd[ok] = forward_kinematics(nominal, q_sol[ok])
        back = solve_ik(nominal, T_cmd[ok], q_start=q_sol[ok])
        pos, _ = _pose_errors(forward_kinematics(calibrated, back.q), desired[ok])
        cmd_res[ok] = np.where(back.solved, pos, np.nan)
    return T_cmd, cmd_res


def _uncompensated(
    calibrated: KinematicModel, nominal: KinematicModel, desired: Array, q_nominal: Array | None, want: Array
) -> Array:
    """``|FK_C(q_n) − T_d|`` (axis rows) or ``|FK_C(IK_N(T_d)) − T_d|`` (Cartesian rows), mm."""
    if q_nominal is not None:
        return _pose_errors(forward_kinematics(calibrated, q_nominal), desired)[0]
    plain = solve_ik(nominal, desired, branch=want)
    unc, _ = _pose_errors(forward_kinematics(calibrated, plain.q), desired)
    return np.where(plain.solved, unc, np.nan)


def _summary(ok: Array, status: Array) -> str:
    counts = {k: int((status == k).sum()) for k in np.unique(status[~ok])}
    return f"{int(ok.sum())} of {len(ok)} rows compensated" + (
        "; " + ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in counts.items()) if counts else ""
    )


def compensate(
    calibrated: KinematicModel,
    nominal: KinematicModel,
    *,
    T_desired: ArrayLike | None = None,
    branch: ArrayLike | None = None,
    q_nominal: ArrayLike | None = None,
) -> Compensation:
    """Compensated joints and Cartesian targets of a program (module docs).

    Parameters
    ----------
    calibrated : KinematicModel
        How the arm really moves (a calibrated model; compliant models are inverted with their load).
    nominal : KinematicModel
        What the controller computes with (same joints; its base and tool are the controller's frames).
    T_desired : (N, 4, 4) array_like, optional
        Cartesian program rows: desired TCP poses in the world (mm). Needs ``branch``.
    branch : int or (N,) array_like of int, optional
        Branch of each Cartesian row, ``0 … 7`` (:func:`aimmcal.kinematics.ik.ik_branch`).
    q_nominal : (N, n_joints) array_like, optional
        Axis program rows: the nominal joints (rad) the program commands; ``T_d = FK_N(q_nominal)``.

    Returns
    -------
    Compensation

    Raises
    ------
    DataError
        Both or neither of ``T_desired`` and ``q_nominal``; a Cartesian program without ``branch``;
        models with different joints; no rows.

    Examples
    --------
    >>> from aimmcal.kinematics import kuka_kr500, kuka_kr500_paper_truth
    >>> q = np.deg2rad([[10.0, 20.0, -30.0, 40.0, 50.0, 60.0]])
    >>> c = compensate(kuka_kr500_paper_truth(), kuka_kr500(), q_nominal=q)
    >>> bool(c.solved[0]), bool(c.residual_mm[0] < 1e-6), bool(c.uncompensated_mm[0] > 1.0)
    (True, True, True)
    """
    desired, start, want = _program_rows(calibrated, nominal, T_desired, branch, q_nominal)
    ok, q_sol, status, got = _calibrated_joints(calibrated, desired, start, want)
    res_mm, res_rad = _pose_errors(forward_kinematics(calibrated, q_sol), desired)
    T_cmd, cmd_res = _command_path(calibrated, nominal, desired, q_sol, ok)
    return Compensation(
        q=np.where(ok[:, None], q_sol, np.nan),
        T_command=T_cmd,
        desired=desired,
        solved=ok,
        statuses=status,
        branch=got,
        residual_mm=res_mm,
        residual_rad=res_rad,
        command_residual_mm=cmd_res,
        uncompensated_mm=_uncompensated(calibrated, nominal, desired, start if q_nominal is not None else None, want),
        message=_summary(ok, status),
    )
