"""aimmcal.testing: each check passes on a right input and fails, saying why and where, on a wrong one."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.spatial.transform import Rotation

from aimmcal.testing import (
    assert_batch_equals_loop,
    assert_jacobian_matches,
    assert_poses_close,
    assert_rotation,
    assert_transform,
    numerical_jacobian,
    pose_difference,
)


def _poses(rng, n):
    T = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    T[:, :3, :3] = Rotation.random(n, random_state=rng).as_matrix()
    T[:, :3, 3] = rng.normal(0, 1000, (n, 3))
    return T


def _f(x):
    return np.array([np.sin(x[0]) * x[1], x[1] ** 3, np.exp(x[2])])


def _df(x):
    return np.array([[np.cos(x[0]) * x[1], np.sin(x[0]), 0.0], [0.0, 3 * x[1] ** 2, 0.0], [0.0, 0.0, np.exp(x[2])]])


# --------------------------------------------------------------------------------------
# numerical_jacobian, pose_difference


def test_numerical_jacobian_of_a_polynomial_is_exact_to_rounding():
    x = np.array([0.3, -1.2, 0.5])
    np.testing.assert_allclose(numerical_jacobian(_f, x, step=1e-5), _df(x), rtol=0, atol=1e-9)
    # per-coordinate steps, and outputs of any shape: the parameter axis is last
    J = numerical_jacobian(lambda x: np.outer(x, x), x, step=[1e-3, 1e-4, 1e-5])
    assert J.shape == (3, 3, 3)
    np.testing.assert_allclose(J[:, :, 0], [[2 * x[0], x[1], x[2]], [x[1], 0, 0], [x[2], 0, 0]], atol=1e-9)


def test_numerical_jacobian_errors():
    with pytest.raises(ValueError, match=r"x must be a vector \(n,\), got shape \(2, 2\)"):
        numerical_jacobian(np.sum, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="step must be positive and finite"):
        numerical_jacobian(np.sum, np.zeros(3), step=[1e-6, 0.0, 1e-6])
    with pytest.raises(ValueError, match="broadcast"):
        numerical_jacobian(np.sum, np.zeros(3), step=[1e-6, 1e-6])


def test_pose_difference_of_a_small_rotation_is_its_rotation_vector(rng):
    T = _poses(rng, 4)
    phi = rng.normal(0, 1e-3, (4, 3))
    dT = np.broadcast_to(np.eye(4), (4, 4, 4)).copy()
    dT[:, :3, :3] = Rotation.from_rotvec(phi).as_matrix()
    dT[:, :3, 3] = [1.0, 2.0, 3.0]
    d = pose_difference(dT @ T, T)  # world-frame rotation R₊ R₋ᵀ = exp(φ)
    assert d.shape == (4, 6)
    np.testing.assert_allclose(d[:, 3:], phi, atol=1e-15)
    np.testing.assert_allclose(d[:, :3], (dT @ T)[:, :3, 3] - T[:, :3, 3], atol=1e-12)


# --------------------------------------------------------------------------------------
# assert_jacobian_matches


def test_jacobian_matches_passes_on_the_analytic_jacobian():
    x = np.array([0.3, -1.2, 0.5])
    assert_jacobian_matches(_df(x), _f, x, atol=1e-8)
    assert_jacobian_matches(csr_matrix(_df(x)), _f, x, atol=1e-8)  # sparse, as least_squares' jac returns


def test_jacobian_matches_fails_on_a_wrong_entry_and_names_it():
    x = np.array([0.3, -1.2, 0.5])
    J = _df(x)
    J[1, 2] = 1e-3
    with pytest.raises(AssertionError, match=r"differs from central differences at \(1, 2\): 0.001 vs 0"):
        assert_jacobian_matches(J, _f, x, atol=1e-6)
    with pytest.raises(AssertionError, match="in the columns of joint 2"):
        assert_jacobian_matches(J, _f, x, atol=1e-6, err_msg="in the columns of joint 2")
    # an rtol admits a relative error, not an absolute one on a zero entry
    with pytest.raises(AssertionError, match="rtol 0.1"):
        assert_jacobian_matches(J, _f, x, atol=0.0, rtol=0.1)
    J = _df(x)
    J[0, 0] = np.nan
    with pytest.raises(AssertionError, match=r"at \(0, 0\): nan"):
        assert_jacobian_matches(J, _f, x)


def test_jacobian_matches_fails_on_a_wrong_shape():
    x = np.array([0.3, -1.2, 0.5])
    with pytest.raises(AssertionError, match=r"shape \(3, 2\), central differences \(3, 3\)"):
        assert_jacobian_matches(_df(x)[:, :2], _f, x)


def test_jacobian_matches_with_pose_difference(rng):
    # T(x) = exp([x]×) T₀ (world-frame rotation vector x): ∂φ/∂x = I at x = 0, ∂t/∂x = -[t₀]×
    T0 = _poses(rng, 1)[0]
    t0 = T0[:3, 3]

    def pose(x):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(x).as_matrix()
        return T @ T0

    skew = np.array([[0, -t0[2], t0[1]], [t0[2], 0, -t0[0]], [-t0[1], t0[0], 0]])
    J = np.concatenate([-skew, np.eye(3)])
    assert_jacobian_matches(J, pose, np.zeros(3), difference=pose_difference, atol=1e-6)
    J[4, 1] = 2.0
    with pytest.raises(AssertionError, match=r"at \(4, 1\): 2 vs 1 "):
        assert_jacobian_matches(J, pose, np.zeros(3), difference=pose_difference)


# --------------------------------------------------------------------------------------
# assert_rotation, assert_transform


def test_rotation_and_transform_pass_on_proper_ones(rng):
    T = _poses(rng, 6).reshape(2, 3, 4, 4)
    assert_transform(T)
    assert_transform(np.eye(4))
    assert_rotation(T[..., :3, :3])


def test_rotation_fails_on_shape_scale_reflection_and_nan(rng):
    R = Rotation.random(3, random_state=rng).as_matrix()
    with pytest.raises(AssertionError, match=r"shape \(\.\.\., 3, 3\), got \(3, 4\)"):
        assert_rotation(np.zeros((3, 4)))
    bad = R.copy()
    bad[2] *= 1.001
    with pytest.raises(AssertionError, match=r"not orthonormal at \(2,\): max \|RᵀR - I\| = 0.002"):
        assert_rotation(bad)
    assert_rotation(bad, atol=3e-3)  # within a looser tolerance
    bad = R.copy()
    bad[1] = -bad[1]
    with pytest.raises(AssertionError, match=r"reflection at \(1,\): det R = -1.000000"):
        assert_rotation(bad)
    bad = R.copy()
    bad[0, 1, 1] = np.nan
    with pytest.raises(AssertionError, match=r"non-finite entry at \(0,\)"):
        assert_rotation(bad, err_msg="rotations of the base")
    with pytest.raises(AssertionError, match="rotations of the base"):
        assert_rotation(bad, err_msg="rotations of the base")


def test_transform_fails_on_shape_last_row_rotation_and_nan(rng):
    T = _poses(rng, 4)
    with pytest.raises(AssertionError, match=r"shape \(\.\.\., 4, 4\), got \(3, 3\)"):
        assert_transform(np.eye(3))
    bad = T.copy()
    bad[3, 3, 0] = 1e-6
    with pytest.raises(AssertionError, match=r"last row is not \[0, 0, 0, 1\] at \(3,\): off by 1e-06"):
        assert_transform(bad)
    bad = T.copy()
    bad[1, :3, :3] = -bad[1, :3, :3]
    with pytest.raises(AssertionError, match=r"rotation block is a reflection at \(1,\)"):
        assert_transform(bad)
    bad = T.copy()
    bad[2, 0, 0] += 1e-6
    with pytest.raises(AssertionError, match=r"rotation block is not orthonormal at \(2,\)"):
        assert_transform(bad)
    bad = T.copy()
    bad[0, 0, 3] = np.inf
    with pytest.raises(AssertionError, match=r"non-finite entry at \(0,\)"):
        assert_transform(bad)


# --------------------------------------------------------------------------------------
# assert_poses_close


def test_poses_close_passes_within_and_fails_outside_mm_and_rad(rng):
    T = _poses(rng, 5)
    moved = T.copy()
    moved[3, :3, 3] += [3e-4, 0.0, 4e-4]  # 0.5 µm at item 3
    assert_poses_close(moved, T, mm=5.1e-4)
    with pytest.raises(AssertionError, match=r"poses differ by 0.0005 mm at \(3,\)"):
        assert_poses_close(moved, T, mm=4.9e-4)
    turned = T.copy()
    turned[1, :3, :3] = Rotation.from_rotvec([0.0, 2e-7, 0.0]).as_matrix() @ T[1, :3, :3]
    assert_poses_close(turned, T, rad=2.01e-7)
    with pytest.raises(AssertionError, match=r"poses differ by 2e-07 rad at \(1,\)"):
        assert_poses_close(turned, T, rad=1.99e-7)
    # a half turn: the angle is pi, not a clipped chord
    flipped = T.copy()
    flipped[0, :3, :3] = Rotation.from_rotvec([0.0, 0.0, np.pi]).as_matrix() @ T[0, :3, :3]
    with pytest.raises(AssertionError, match=r"poses differ by 3.14 rad at \(0,\)"):
        assert_poses_close(flipped, T, rad=1.0)


def test_poses_close_broadcasts_desired_and_checks_shapes_and_last_rows(rng):
    T = _poses(rng, 1)[0]
    assert_poses_close(np.broadcast_to(T, (2, 3, 4, 4)), T)
    with pytest.raises(AssertionError, match=r"do not broadcast to the actual \(2, 4, 4\)"):
        assert_poses_close(np.stack([T, T]), np.stack([T, T, T]))
    with pytest.raises(AssertionError, match=r"shape \(\.\.\., 4, 4\), got \(4, 4\) and \(3, 3\)"):
        assert_poses_close(T, np.eye(3))
    bad = T.copy()
    bad[3, 1] = 1e-3
    with pytest.raises(AssertionError, match=r"last rows differ by 0.001 at \(\)"):
        assert_poses_close(bad, T)
    bad = T.copy()
    bad[0, 3] = np.nan
    with pytest.raises(AssertionError, match="poses differ by inf mm"):
        assert_poses_close(bad, T, err_msg="T_world_base")


# --------------------------------------------------------------------------------------
# assert_batch_equals_loop


def test_batch_equals_loop_passes_on_batched_functions(rng):
    x = rng.normal(size=(2, 3, 4))
    assert_batch_equals_loop(lambda v: np.linalg.norm(v, axis=-1), x)
    assert_batch_equals_loop(np.cos, x, core_ndim=0)
    assert_batch_equals_loop(lambda a, b: a @ b, (rng.normal(size=(5, 3, 3)), rng.normal(size=(5, 3, 3))), core_ndim=2)


def test_batch_equals_loop_fails_on_a_function_that_mixes_items(rng):
    x = rng.normal(size=(4, 3))
    with pytest.raises(AssertionError, match=r"batch differs from the loop at item \(0,\)"):
        assert_batch_equals_loop(lambda v: v - v.mean(), x)
    # within a tolerance that covers the mixing
    assert_batch_equals_loop(lambda v: v + 1e-12 * v.mean(), x, atol=1e-10)
    with pytest.raises(AssertionError, match=r"result of the batch has shape \(\), the batch is \(4,\)"):
        assert_batch_equals_loop(np.sum, x)
    with pytest.raises(AssertionError, match=r"item \(0,\): result has shape \(3,\), the batch's item \(\)"):
        assert_batch_equals_loop(lambda v: v if v.ndim == 1 else v.sum(axis=-1), x)


def test_batch_equals_loop_errors(rng):
    with pytest.raises(ValueError, match="core_ndim 2 does not fit"):
        assert_batch_equals_loop(np.cos, np.zeros(3), core_ndim=2)
    with pytest.raises(ValueError, match=r"batch shapes differ: \[\(2,\), \(3,\)\]"):
        assert_batch_equals_loop(np.add, (np.zeros((2, 3)), np.zeros((3, 3))))
