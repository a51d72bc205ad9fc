"""Tests of :mod:`aimmcal.identification.axyb` (``A_i X = Y B_i``).

Independent references: OpenCV's ``calibrateRobotWorldHandEye`` (Shah and Li methods), Tabb's
robot-world/hand-eye Dataset 1 with her reference solution, and OpenCV's exact hand-eye
regression vectors. Frames of the synthetic scenes follow the paper's use (docs/axyb.md):
``A_i = T_world_tcp``, ``B_i = T_base_flange``, ``X = T_tcp_flange``, ``Y = T_world_base``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from aimmcal.errors import DataError, IdentificationError
from aimmcal.identification.axyb import (
    PARAMETER_NAMES,
    _consistent_signs,
    _left_jacobian,
    _left_jacobian_inv,
    _quat_matrices,
    _to_wxyz,
    _whitened_jacobian,
    _whitened_residuals,
    axyb_residuals,
    refine_axyb,
    solve_axyb,
)
from aimmcal.testing import assert_jacobian_matches, assert_poses_close
from aimmcal.transforms import (
    from_xyz_euler,
    homogeneous,
    invert,
    orthonormalize,
    rot_z,
    rotation_angle,
    translation,
)

DATASETS = Path(__file__).resolve().parents[3] / "shared" / "datasets"


def dataset(*parts: str) -> Path:
    """Path of a real dataset file; skips the test when ``../shared`` is not there."""
    path = DATASETS.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real dataset not available: {path}")
    return path


# --------------------------------------------------------------------------------------
# Synthetic scenes


def _truth(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A tool ``T_flange_tcp`` of ~150 mm and a platform pose ``T_world_base`` of a few metres."""
    tool = from_xyz_euler(rng.uniform(-30, 30, 3) + [0, 0, 150], rng.uniform(-0.3, 0.3, 3))
    world_base = from_xyz_euler(
        rng.uniform(-3000, 3000, 3) * [1, 1, 0.1],
        rng.uniform(-0.05, 0.05, 3) + [0, 0, rng.uniform(-np.pi, np.pi)],
    )
    return invert(tool), world_base


def _flange_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` poses ``T_base_flange`` within 1 m of the base, orientations anywhere."""
    R = Rotation.random(n, random_state=rng).as_matrix()
    return homogeneous(R, rng.uniform(-800, 800, (n, 3)) + [0, 0, 600])


def _scene(rng, n, *, sigma_r=0.0, sigma_t=0.0):
    """``A, B, X, Y`` with noise added in the residual space of ``A_i X = Y B_i``.

    ``C_i = Y B_i`` is perturbed to ``(Exp(ε_r) R_C, t_C + ε_t)`` and ``A_i = C_i X⁻¹``, so the
    residuals at the truth are exactly ``(ε_r, ε_t)`` ~ N(0, σ²) per component.
    """
    X, Y = _truth(rng)
    B = _flange_poses(rng, n)
    C = Y @ B
    C[:, :3, :3] = Rotation.from_rotvec(rng.normal(0, sigma_r, (n, 3))).as_matrix() @ C[:, :3, :3]
    C[:, :3, 3] += rng.normal(0, sigma_t, (n, 3))
    return C @ invert(X), B, X, Y


def _pose_error(T_true: np.ndarray, T_est: np.ndarray) -> np.ndarray:
    """``(φ, δt)`` with ``R_true = Exp(φ) R_est``, ``t_true = t_est + δt`` (rad, mm)."""
    phi = Rotation.from_matrix(T_true[:3, :3] @ T_est[:3, :3].T).as_rotvec()
    return np.concatenate([phi, T_true[:3, 3] - T_est[:3, 3]])


def _opencv(A: np.ndarray, B: np.ndarray, method: int) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV ``A X = Z B``: A = world2cam, B = base2gripper -> X = base2world, Z = gripper2cam."""
    R_b2w, t_b2w, R_g2c, t_g2c = cv2.calibrateRobotWorldHandEye(
        list(A[:, :3, :3]), list(A[:, :3, 3:]), list(B[:, :3, :3]), list(B[:, :3, 3:]), method=method
    )
    return homogeneous(R_b2w, t_b2w.ravel()), homogeneous(R_g2c, t_g2c.ravel())


# --------------------------------------------------------------------------------------
# Building blocks


def test_quaternion_product_matrices(rng):
    """``L(q) p`` and ``R(p) q`` are the quaternion of ``R(q) R(p)`` (scipy's composition)."""
    q = _to_wxyz(Rotation.random(50, random_state=rng).as_quat())
    p = _to_wxyz(Rotation.random(50, random_state=rng).as_quat())
    Lq, _ = _quat_matrices(q)
    _, Rp = _quat_matrices(p)
    qp = np.einsum("nij,nj->ni", Lq, p)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", Rp, q), qp, atol=1e-15)
    expected = Rotation.from_quat(q[:, [1, 2, 3, 0]]) * Rotation.from_quat(p[:, [1, 2, 3, 0]])
    np.testing.assert_allclose(np.abs(np.sum(_to_wxyz(expected.as_quat()) * qp, axis=1)), 1.0, atol=1e-14)


def test_consistent_signs_recovers_random_flips(rng):
    """Quaternion sign synchronisation, with noise and rotations near π (scalar part ~0)."""
    n = 60
    X, Y = _truth(rng)
    B = _flange_poses(rng, n)
    axes = rng.normal(size=(10, 3))
    angles = np.pi - np.geomspace(1e-9, 1e-2, 10)
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    B[:10, :3, :3] = Rotation.from_rotvec(axes * angles[:, None]).as_matrix()
    A = Y @ B @ invert(X)
    A[:, :3, :3] = Rotation.from_rotvec(rng.normal(0, 2e-3, (n, 3))).as_matrix() @ A[:, :3, :3]
    x = _to_wxyz(Rotation.from_matrix(X[:3, :3]).as_quat())
    y = _to_wxyz(Rotation.from_matrix(Y[:3, :3]).as_quat())
    a = _to_wxyz(Rotation.from_matrix(A[:, :3, :3]).as_quat()) * rng.choice([-1.0, 1.0], (n, 1))
    b = _to_wxyz(Rotation.from_matrix(B[:, :3, :3]).as_quat()) * rng.choice([-1.0, 1.0], (n, 1))
    b = b * _consistent_signs(a, b)[:, None]
    La, _ = _quat_matrices(a)
    _, Rb = _quat_matrices(b)
    ax = np.einsum("nij,j->ni", La, x)
    yb = np.einsum("nij,j->ni", Rb, y)
    # One global sign is free: either all a_i∘x = y∘b_i or all a_i∘x = -y∘b_i.
    dots = np.sum(ax * yb, axis=1)
    assert np.all(np.sign(dots) == np.sign(dots[0]))
    np.testing.assert_allclose(np.abs(dots), 1.0, atol=1e-5)  # cos(|noise| / 2)


def test_left_jacobian_and_inverse(rng):
    phi = np.concatenate([rng.normal(size=(20, 3)), 1e-6 * rng.normal(size=(5, 3)), np.zeros((1, 3))])
    eye = np.broadcast_to(np.eye(3), (26, 3, 3))
    np.testing.assert_allclose(_left_jacobian(phi) @ _left_jacobian_inv(phi), eye, atol=1e-12)
    # exp(φ + δ) ≈ exp(J_l(φ) δ) exp(φ), checked by central differences
    p = rng.normal(size=3)
    rotation = lambda phi: Rotation.from_rotvec(phi).as_matrix()  # noqa: E731
    angle = lambda Rp, Rm: Rotation.from_matrix(Rp @ Rm.T).as_rotvec()  # noqa: E731
    assert_jacobian_matches(_left_jacobian(p), rotation, p, step=1e-6, difference=angle, atol=1e-8)
    # both sides of the switch to the Taylor series (at 1e-4 rad) are exact inverses
    t = np.array([[0.6, 0.0, 0.8]]) * np.array([[0.999e-4], [1.001e-4], [3e-2]])
    np.testing.assert_allclose(_left_jacobian(t) @ _left_jacobian_inv(t), eye[:3], atol=1e-15)


def test_analytic_jacobian_matches_central_differences(rng):
    A, B, X, Y = _scene(rng, 12, sigma_r=1e-2, sigma_t=2.0)
    X0 = from_xyz_euler([5.0, -3.0, 2.0], [0.05, -0.1, 0.2]) @ X
    Y0 = from_xyz_euler([-20.0, 10.0, 4.0], [-0.1, 0.05, 0.3]) @ Y
    p_random = rng.normal(0, 1, 12) * np.tile([0.3, 0.3, 0.3, 20, 20, 20], 2)
    for p in (np.zeros(12), p_random):
        args = (A, B, X0, Y0, 1e-3, 0.5)
        J = _whitened_jacobian(p, *args)
        h = np.where(np.arange(12) % 6 < 3, 1e-6, 1e-4)
        assert_jacobian_matches(
            J, lambda x, args=args: _whitened_residuals(x, *args), p, step=h, rtol=1e-6, atol=1e-5 * np.abs(J).max()
        )


# --------------------------------------------------------------------------------------
# Synthetic recovery


@pytest.mark.parametrize("method", ["zhuang", "shah"])
@pytest.mark.parametrize("refine", [False, True])
def test_noise_free_recovery(rng, method, refine):
    A, B, X, Y = _scene(rng, 8)
    res = solve_axyb(A, B, method=method, refine=refine)
    assert_poses_close(res.X, X, mm=1e-9, rad=1e-9)
    assert_poses_close(res.Y, Y, mm=1e-9, rad=1e-9)
    assert res.rms_rotation < 1e-12 and res.rms_translation < 1e-9
    assert res.method == method and res.refined is refine
    assert res.residual_rotation.shape == res.residual_translation.shape == (8, 3)
    assert res.covariance.shape == (12, 12) and res.jacobian.shape == (48, 12)
    assert res.parameter_names == PARAMETER_NAMES
    assert res.degeneracy_ratio < 1e-10


def test_minimal_three_poses(rng):
    A, B, X, Y = _scene(rng, 3)
    res = solve_axyb(A, B)
    assert_poses_close(res.X, X, mm=1e-9, rad=1e-9)
    assert_poses_close(res.Y, Y, mm=1e-9, rad=1e-9)


def test_paper_frames_world_base_and_tool(rng):
    """Paper eq. (9): T_world_tcp = T_world_base T_base_flange T_flange_tcp -> X is the inverse tool."""
    tool = from_xyz_euler([12.0, -4.0, 180.0], [0.0, 0.1, 0.0])  # T_flange_tcp
    world_base = from_xyz_euler([2500.0, -1200.0, 350.0], [0.01, -0.02, 2.0])  # T_world_base
    base_flange = _flange_poses(rng, 10)
    world_tcp = world_base @ base_flange @ tool
    res = solve_axyb(world_tcp, base_flange)
    assert_poses_close(res.Y, world_base, mm=1e-9, rad=1e-9)
    assert_poses_close(invert(res.X), tool, mm=1e-9, rad=1e-9)


def test_pose_order_and_inputs_untouched(rng):
    A, B, _, _ = _scene(rng, 15, sigma_r=1e-3, sigma_t=0.3)
    A0, B0 = A.copy(), B.copy()
    res = solve_axyb(A, B)
    np.testing.assert_array_equal(A, A0)
    np.testing.assert_array_equal(B, B0)
    perm = rng.permutation(15)
    res_p = solve_axyb(A[perm], B[perm])
    assert_poses_close(res_p.X, res.X, mm=1e-8, rad=1e-8)
    assert_poses_close(res_p.Y, res.Y, mm=1e-8, rad=1e-8)
    np.testing.assert_allclose(res_p.residual_translation, res.residual_translation[perm], atol=1e-8)
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.X = np.eye(4)  # type: ignore[misc]


def test_refinement_is_independent_of_the_start(rng):
    A, B, _, _ = _scene(rng, 20, sigma_r=2e-3, sigma_t=0.5)
    z = solve_axyb(A, B, method="zhuang")
    s = solve_axyb(A, B, method="shah")
    assert_poses_close(z.X, s.X, mm=1e-7, rad=1e-7)
    assert_poses_close(z.Y, s.Y, mm=1e-7, rad=1e-7)
    # and the refinement lowers the (jointly weighted) cost of the closed form
    c = solve_axyb(A, B, refine=False)

    def cost(r):
        return np.sum(r.residual_rotation**2) / z.sigma_rotation**2 + np.sum(r.residual_translation**2) / z.sigma_translation**2

    assert cost(z) <= cost(c)


def test_noisy_recovery_consistent_with_covariance(rng):
    """Normalised error e = (φ_X, δt_X, φ_Y, δt_Y): eᵀ C⁻¹ e ~ χ²(12) over repeated scenes."""
    d2, z = [], []
    for _ in range(40):
        A, B, X, Y = _scene(rng, 20, sigma_r=1e-3, sigma_t=0.5)
        res = solve_axyb(A, B)
        e = np.concatenate([_pose_error(X, res.X), _pose_error(Y, res.Y)])
        d2.append(e @ np.linalg.solve(res.covariance, e))
        z.append(e / res.standard_errors)
        assert 0.5 < res.variance_factor < 2.0
        assert 0.6e-3 < res.sigma_rotation < 1.4e-3 and 0.3 < res.sigma_translation < 0.7
    d2 = np.array(d2)
    # mean of 40 χ²(12) draws: 12 ± 0.77 (1σ)
    assert 9.0 < d2.mean() < 15.5, d2.mean()
    assert 0.8 < np.std(np.concatenate(z)) < 1.2


def test_given_sigmas_give_unit_variance_factor(rng):
    A, B, X, Y = _scene(rng, 60, sigma_r=1e-3, sigma_t=0.5)
    res = solve_axyb(A, B, sigma_rotation=1e-3, sigma_translation=0.5)
    assert res.sigma_rotation == 1e-3 and res.sigma_translation == 0.5
    assert 0.8 < res.variance_factor < 1.2
    e = np.concatenate([_pose_error(X, res.X), _pose_error(Y, res.Y)])
    assert np.all(np.abs(e) < 5 * res.standard_errors)


def test_measurement_noise_on_A(rng):
    """Noise where it arises (on the measured A_i): error within a few predicted σ."""
    X, Y = _truth(rng)
    B = _flange_poses(rng, 40)
    A = Y @ B @ invert(X)
    A[:, :3, :3] = Rotation.from_rotvec(rng.normal(0, 5e-4, (40, 3))).as_matrix() @ A[:, :3, :3]
    A[:, :3, 3] += rng.normal(0, 0.2, (40, 3))
    res = solve_axyb(A, B)
    e = np.concatenate([_pose_error(X, res.X), _pose_error(Y, res.Y)])
    assert np.all(np.abs(e) < 5 * res.standard_errors)
    assert np.degrees(np.linalg.norm(e[[0, 1, 2]])) < 0.1 and np.linalg.norm(e[3:6]) < 1.0


# --------------------------------------------------------------------------------------
# OpenCV as independent reference


def test_shah_equals_opencv_shah(rng):
    A, B, _, _ = _scene(rng, 25, sigma_r=2e-3, sigma_t=1.0)
    Xc, Yc = _opencv(A, B, cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH)
    ours = solve_axyb(A, B, method="shah", refine=False)
    assert_poses_close(ours.X, Xc, mm=1e-8, rad=1e-10)
    assert_poses_close(ours.Y, Yc, mm=1e-8, rad=1e-10)


@pytest.mark.parametrize("cv_method", [cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI])
def test_noise_free_agrees_with_opencv(rng, cv_method):
    A, B, X, Y = _scene(rng, 10)
    Xc, Yc = _opencv(A, B, cv_method)
    res = solve_axyb(A, B)
    assert_poses_close(res.X, Xc, mm=1e-6, rad=1e-6)
    assert_poses_close(res.Y, Yc, mm=1e-6, rad=1e-6)


def test_noisy_close_to_opencv_li(rng):
    """Li's simultaneous solution and ours estimate the same truth: close within a few σ."""
    A, B, _, _ = _scene(rng, 40, sigma_r=1e-3, sigma_t=0.5)
    Xc, Yc = _opencv(A, B, cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI)
    res = solve_axyb(A, B)
    e = np.concatenate([_pose_error(Xc, res.X), _pose_error(Yc, res.Y)])
    assert np.all(np.abs(e) < 6 * res.standard_errors)


# --------------------------------------------------------------------------------------
# Real data


def _tabb_rows(path: Path) -> np.ndarray:
    rows = []
    for line in path.read_text().splitlines():
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        if fields[0].endswith(".png"):
            fields = fields[1:]
        rows.append([float(v) for v in fields])
    return np.array(rows)


def _tabb():
    """A_i = target2cam (T_cam_world), B_i = base2gripper (T_gripper_base), reference X, Z (mm).

    The files print rotations to 6 digits (|RᵀR - I| up to 1e-6), so they are projected onto
    SO(3) at load, as :func:`aimmcal.transforms.orthonormalize` documents for printed data.
    """
    a = _tabb_rows(dataset("tabb_rwhe_dataset1", "cali_A_target2cam.txt"))
    b = _tabb_rows(dataset("tabb_rwhe_dataset1", "robot_cali_B_base2gripper.txt")).reshape(-1, 3, 4)
    A = homogeneous(orthonormalize(a[:, :9].reshape(-1, 3, 3)), a[:, 9:12])
    B = homogeneous(orthonormalize(b[:, :, :3]), b[:, :, 3])
    text = dataset("tabb_rwhe_dataset1", "rwhe_AA_RPI_transformations.txt").read_text().splitlines()
    nums = [ln for ln in text if ln.strip() and not ln.lstrip()[0].isalpha() and not ln.startswith("#")]
    M = np.array([[float(v) for v in ln.split()] for ln in nums])
    X_ref, Z_ref = M[:4].copy(), M[4:8].copy()
    X_ref[:3, :3] = orthonormalize(X_ref[:3, :3])
    Z_ref[:3, :3] = orthonormalize(Z_ref[:3, :3])
    return A, B, X_ref, Z_ref


def _distance(T1: np.ndarray, T2: np.ndarray) -> tuple[float, float]:
    deg = float(np.degrees(rotation_angle(T1[:3, :3] @ T2[:3, :3].T)))
    return deg, float(np.linalg.norm(T1[:3, 3] - T2[:3, 3]))


def test_tabb_reference_residuals_reproduced():
    A, B, X_ref, Z_ref = _tabb()
    assert A.shape == B.shape == (88, 4, 4)
    rot, trans = axyb_residuals(A, B, X_ref, Z_ref)
    # PROVENANCE.md sec. 7: 0.3878 deg mean (Tabb's "summed angle difference" 0.387775),
    # 16.2 mm mean, 67.9 mm max
    assert np.degrees(np.linalg.norm(rot, axis=1)).mean() == pytest.approx(0.3878, abs=5e-4)
    assert np.linalg.norm(trans, axis=1).mean() == pytest.approx(16.2, abs=0.05)
    assert np.linalg.norm(trans, axis=1).max() == pytest.approx(67.9, abs=0.05)


@pytest.mark.parametrize("method", ["zhuang", "shah"])
@pytest.mark.parametrize("refine", [False, True])
def test_tabb_within_opencv_tolerance_of_reference(method, refine):
    """OpenCV's regression criterion: within 1 deg and 50 mm of Tabb's X and Z."""
    A, B, X_ref, Z_ref = _tabb()
    res = solve_axyb(A, B, method=method, refine=refine)
    for est, ref in ((res.X, X_ref), (res.Y, Z_ref)):
        deg, mm = _distance(est, ref)
        assert deg < 1.0 and mm < 50.0, (deg, mm)
    # our pose residuals are below the reference's (which minimises reprojection error instead)
    assert np.degrees(res.rotation_angle).mean() < 0.3878
    assert res.translation_distance.mean() < 16.2
    assert res.degeneracy_ratio < 0.1


def test_tabb_refined_numbers():
    """The numbers quoted in docs/axyb.md."""
    A, B, X_ref, Z_ref = _tabb()
    res = solve_axyb(A, B)
    assert np.degrees(res.rotation_angle).mean() == pytest.approx(0.3427, abs=5e-4)
    assert res.translation_distance.mean() == pytest.approx(12.44, abs=0.01)
    np.testing.assert_allclose(_distance(res.X, X_ref), (0.540, 47.9), atol=0.05)
    np.testing.assert_allclose(_distance(res.Y, Z_ref), (0.427, 41.2), atol=0.05)
    Xc, Zc = _opencv(A, B, cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH)
    shah = solve_axyb(A, B, method="shah", refine=False)
    assert_poses_close(shah.X, Xc, mm=1e-8, rad=1e-8)
    assert_poses_close(shah.Y, Zc, mm=1e-8, rad=1e-8)


def test_opencv_handeye_regression_vectors_as_axyb():
    """AX=XB data (eye-in-hand) as AX=YB: T_base_gripper · T_gripper_cam = T_base_target · T_target_cam."""
    doc = yaml.safe_load(dataset("opencv_handeye", "regression_24871_vectors.yaml").read_text())
    st = doc["stations"]

    def stack(key):
        return np.array([s[key] for s in st])

    base_gripper = homogeneous(stack("R_gripper2base"), stack("t_gripper2base"))
    cam_target = homogeneous(stack("R_target2cam"), stack("t_target2cam"))
    res = solve_axyb(base_gripper, invert(cam_target))
    assert_poses_close(res.X, np.array(doc["T_true_cam2gripper"]), mm=1e-9, rad=1e-9)
    base_target = base_gripper @ res.X @ cam_target
    assert_poses_close(base_target, np.broadcast_to(res.Y, (4, 4, 4)), mm=1e-9, rad=1e-9)


# --------------------------------------------------------------------------------------
# Bad input


def test_bad_shapes(rng):
    A, B, X, Y = _scene(rng, 5)
    with pytest.raises(DataError, match=r"A: expected shape \(N, 4, 4\), got \(4, 4\)"):
        solve_axyb(A[0], B[0])
    with pytest.raises(DataError, match=r"A: expected shape \(\.\.\., 4, 4\), got \(5, 3, 4\)"):
        solve_axyb(A[:, :3], B)
    with pytest.raises(DataError, match=r"B: expected shape \(5, 4, 4\) like A, got \(4, 4, 4\)"):
        solve_axyb(A, B[:4])
    with pytest.raises(DataError, match=r"X0: expected shape \(4, 4\), got \(1, 4, 4\)"):
        refine_axyb(A, B, X[None], Y)


def test_non_finite_and_non_rigid(rng):
    A, B, X, Y = _scene(rng, 5)
    bad = A.copy()
    bad[2, 0, 3] = np.nan
    with pytest.raises(DataError, match=r"A: non-finite entry at index 2"):
        solve_axyb(bad, B)
    bad = B.copy()
    bad[3, :3, :3] *= 1.01
    with pytest.raises(DataError, match=r"B: rotation is not orthonormal with det \+1 at index 3"):
        solve_axyb(A, bad)
    mirrored = A.copy()
    mirrored[1, :3, 0] *= -1
    with pytest.raises(DataError, match=r"A: rotation is not orthonormal with det \+1 at index 1"):
        solve_axyb(mirrored, B)
    with pytest.raises(DataError, match=r"Y0: non-finite entry"):
        refine_axyb(A, B, X, np.full((4, 4), np.inf))


def test_too_few_poses(rng):
    A, B, X, Y = _scene(rng, 2)
    with pytest.raises(IdentificationError, match=r"at least 3 poses, got 2"):
        solve_axyb(A, B)
    with pytest.raises(IdentificationError, match=r"at least 3 poses, got 2"):
        refine_axyb(A, B, X, Y)


@pytest.mark.parametrize("method", ["zhuang", "shah"])
@pytest.mark.parametrize("noise", [0.0, 1e-3])
def test_single_axis_motion_is_degenerate(rng, method, noise):
    """All B_i rotate about one fixed axis: the rotation about it is undetermined."""
    X, Y = _truth(rng)
    axis = np.array([0.3, -0.2, 0.93])
    angles = rng.uniform(-np.pi, np.pi, 12)
    R = Rotation.from_rotvec(np.outer(angles, axis / np.linalg.norm(axis))).as_matrix()
    B = homogeneous(R, rng.uniform(-800, 800, (12, 3)))
    A = Y @ B @ invert(X)
    A[:, :3, :3] = Rotation.from_rotvec(rng.normal(0, noise, (12, 3))).as_matrix() @ A[:, :3, :3]
    msg = r"rotation is undetermined: all poses rotate about one common axis"
    with pytest.raises(IdentificationError, match=msg):
        solve_axyb(A, B, method=method)


def test_pure_translations_are_degenerate(rng):
    X, Y = _truth(rng)
    B = translation(rng.uniform(-800, 800, (6, 3))) @ rot_z(0.4)
    with pytest.raises(IdentificationError, match=r"rotation is undetermined"):
        solve_axyb(Y @ B @ invert(X), B)


def test_bad_options(rng):
    A, B, X, Y = _scene(rng, 5)
    with pytest.raises(DataError, match=r"solve_axyb: unknown method 'tsai'"):
        solve_axyb(A, B, method="tsai")
    with pytest.raises(DataError, match=r"sigma_rotation: expected a finite positive number, got -1"):
        solve_axyb(A, B, sigma_rotation=-1)
    with pytest.raises(DataError, match=r"sigma_translation: expected a finite positive number, got nan"):
        refine_axyb(A, B, X, Y, sigma_translation=float("nan"))
    with pytest.raises(DataError, match=r"degeneracy_ratio: expected a finite positive number, got 0"):
        solve_axyb(A, B, degeneracy_ratio=0)


def test_no_convergence_is_reported(rng):
    A, B, X, Y = _scene(rng, 10, sigma_r=1e-3, sigma_t=0.5)
    start = from_xyz_euler([50.0, 0.0, 0.0], [0.3, 0.0, 0.0]) @ X
    with pytest.raises(IdentificationError, match=r"refine_axyb did not converge"):
        refine_axyb(A, B, start, Y, max_nfev=1)
