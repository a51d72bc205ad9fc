"""Batched inverse kinematics: one call over many goals and starts gives what a loop of calls gives."""

import numpy as np
import pytest

from aimmcal.kinematics import (
    forward_kinematics,
    inverse_kinematics,
    kuka_kr500,
    kuka_kr500_paper_truth,
    sample_configurations,
)
from aimmcal.kinematics.compliance import LoadModel
from aimmcal.workflow.online import plan_configurations


def _goals(model, rng, n):
    return forward_kinematics(model, sample_configurations(model, n, rng))


@pytest.mark.parametrize("compliant", [False, True])
def test_batch_equals_loop_over_goals(rng, compliant):
    # random starts: some rows converge in a few iterations, some never (the batch keeps iterating those)
    m = kuka_kr500_paper_truth()
    if compliant:
        m = m.with_load(LoadModel(payload_kg=300.0)).with_parameters({"joint2.c": 2e-6, "joint3.c": 1e-6})
    T = _goals(m, rng, 3)
    lim = m.joint_limits
    q0 = rng.uniform(lim[:, 0] * 0.9, lim[:, 1] * 0.9, size=(3, 10, m.n_joints))
    batch = inverse_kinematics(m, np.broadcast_to(T[:, None], (3, 10, 4, 4)), q0, tol_mm=1e-3, tol_rad=1e-6, max_iterations=40)
    assert 0 < batch.solved.sum() < batch.solved.size  # both kinds of rows are in the batch
    for g in range(3):
        for i in range(10):
            one = inverse_kinematics(m, T[g], q0[g, i], tol_mm=1e-3, tol_rad=1e-6, max_iterations=40)
            np.testing.assert_allclose(batch.q[g, i], one.q, rtol=0, atol=1e-12)
            assert batch.solved[g, i] == one.solved
            assert batch.position_error_mm[g, i] == pytest.approx(one.position_error_mm, abs=1e-9)
    ok = batch.solved
    goal = np.broadcast_to(T[:, None], q0.shape[:2] + (4, 4))[ok]
    np.testing.assert_allclose(forward_kinematics(m, batch.q[ok])[:, :3, 3], goal[:, :3, 3], atol=1e-3)


def test_plan_configurations_batch_equals_per_goal(rng):
    m = kuka_kr500()
    T = _goals(m, rng, 4)
    seed = int(rng.integers(1 << 31))
    together = plan_configurations(m, T, np.random.default_rng(seed), branches=3, seeds=16)
    r = np.random.default_rng(seed)
    apart = [plan_configurations(m, T[i : i + 1], r, branches=3, seeds=16)[0] for i in range(4)]
    assert [len(c) for c in together] == [len(c) for c in apart]
    assert sum(map(len, together)) > 0
    for a, b in zip(together, apart, strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)
    # every kept solution reaches its goal and the kept branches of a goal are distinct
    for g, qs in enumerate(together):
        for q in qs:
            np.testing.assert_allclose(forward_kinematics(m, q)[:3, 3], T[g, :3, 3], atol=1e-3)
        for i in range(len(qs)):
            for j in range(i):
                d = np.angle(np.exp(1j * (qs[i] - qs[j])))
                assert np.abs(d).max() > 0.5
    assert plan_configurations(m, np.zeros((0, 4, 4)), np.random.default_rng(0), branches=2) == []
