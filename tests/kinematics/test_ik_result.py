"""The IK batch results: per-target arrays under their own names, the batch as success/status/message."""

from __future__ import annotations

import numpy as np

from aimmcal.compensation import compensate
from aimmcal.iso9283 import iso9283_test_configurations
from aimmcal.kinematics import forward_kinematics, kuka_kr500, kuka_kr500_paper_truth, sample_configurations
from aimmcal.kinematics.ik import ik_branch, inverse_kinematics, solve_ik
from aimmcal.result import Result


def _targets():
    m = kuka_kr500_paper_truth()
    q = sample_configurations(m, 4, np.random.default_rng(2))
    T = forward_kinematics(m, q)
    T[1, :3, 3] += 1e5  # out of reach
    return m, q, T


def test_solve_ik_reports_the_batch_and_each_target():
    m, q, T = _targets()
    sol = solve_ik(m, T, branch=ik_branch(m, q))
    assert isinstance(sol, Result)
    assert sol.solved.tolist() == [True, False, True, True] and sol.statuses[1] == "unreachable"
    assert sol.success is False and sol.status == "partly_solved" and sol.message.startswith("3 of 4 targets solved")
    one = solve_ik(m, T[0], branch=ik_branch(m, q[0]))
    assert one.success is True and one.status == "solved"
    none = solve_ik(m, T[1:2], branch=ik_branch(m, q[1:2]))
    assert none.status == "not_solved"


def test_inverse_kinematics_reports_the_batch_and_each_target():
    m, q, T = _targets()
    res = inverse_kinematics(m, T, q, max_iterations=30)
    assert isinstance(res, Result)
    assert res.solved.tolist() == [True, False, True, True]
    assert res.success is False and res.status == "partly_solved" and "3 of 4 targets solved" in res.message


def test_compensation_and_cube_test_report_the_batch():
    m, q, T = _targets()
    c = compensate(m, kuka_kr500(), T_desired=T, branch=ik_branch(m, q))
    assert isinstance(c, Result) and c.solved.tolist() == [True, False, True, True]
    assert c.status == "partly_solved" and not c.success and c.unreachable_rows.tolist() == [1]
    cube = iso9283_test_configurations(m, sample_configurations(m, 40, np.random.default_rng(3)))
    assert isinstance(cube, Result) and cube.success == bool(cube.reached.all())
    assert cube.status == ("reached" if cube.success else "not_reached") and "cube edge" in cube.message
