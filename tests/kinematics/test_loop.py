"""The closed chain's loop model: residuals, the analytic Jacobian against central differences, closure."""

from __future__ import annotations

import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.io.chain_files import ur_dual_fixture
from aimmcal.kinematics.loop import (
    ClosedChain,
    close_loop_joints,
    joint_noise_jacobian,
    loop_jacobian,
    loop_residuals,
    loop_sides,
    so3_left_jacobian_inverse,
    so3_log,
)
from aimmcal.kinematics.model import JointSpec, KinematicModel
from aimmcal.kinematics.presets import universal_robot
from aimmcal.simulation.closed_chain import ur_pair_configurations
from aimmcal.testing import numerical_jacobian
from aimmcal.transforms import from_xyz_euler


def ur_chain() -> ClosedChain:
    X, Y = ur_dual_fixture()
    return ClosedChain.from_arms(universal_robot("ur10e"), universal_robot("ur10e"), T_flange1_flange2=X, T_base1_base2=Y)


def rail_chain() -> ClosedChain:
    """Arm 1 on a linear rail (prismatic joint 1, mm) in front of a UR10e; arm 2 a plain UR10e."""
    ur = universal_robot("ur10e")
    rail = JointSpec(
        convention="hayati",
        type="prismatic",
        values={"theta": 0.0, "d": 0.0, "a": 0.0, "alpha": -np.pi / 2, "beta": 0.0},
        limits=(-2000.0, 2000.0),
    )
    arm1 = KinematicModel.from_joints("rail-ur10e", [rail] + [ur.joint_spec(j) for j in range(6)], tool=(0.0,) * 6)
    X, Y = ur_dual_fixture()
    return ClosedChain.from_arms(arm1, universal_robot("ur10e"), T_flange1_flange2=X, T_base1_base2=Y)


def numeric_jacobian(chain, q1, q2, t1, t2, p, h_len=1e-4, h_ang=1e-6, h_c=1e-6):
    step = [h_c if chain.is_compliance(n) else (h_ang if chain.is_angular(n) else h_len) for n in chain.parameter_names]
    return numerical_jacobian(lambda x: loop_residuals(chain, q1, q2, t1, t2, parameters=x), p, step=step)


@pytest.mark.parametrize("make", [ur_chain, rail_chain])
def test_analytic_jacobian_equals_central_differences(make, rng):
    chain = make()
    n1, n2 = chain.n_joints
    q1 = rng.uniform(-2, 2, (4, n1))
    q2 = rng.uniform(-2, 2, (4, n2))
    if n1 == 7:
        q1[:, 0] = rng.uniform(-800, 800, 4)  # the rail (mm)
    t1 = rng.uniform(-50, 50, (4, n1))
    t2 = rng.uniform(-50, 50, (4, n2))
    # away from nominal, compliances included, loop far from closed (large orientation gap)
    p = chain.parameters + np.where([chain.is_compliance(n) for n in chain.parameter_names], 1e-5, 1e-3) * rng.standard_normal(
        chain.n_parameters
    )
    r, J = loop_jacobian(chain, q1, q2, t1, t2, parameters=p)
    np.testing.assert_allclose(r, loop_residuals(chain, q1, q2, t1, t2, parameters=p), atol=1e-12)
    Jn = numeric_jacobian(chain, q1, q2, t1, t2, p)
    scale = np.abs(Jn).max(axis=(0, 1), keepdims=True) + 1e-9
    assert np.abs((J - Jn) / scale).max() < 1e-6


def test_joint_noise_jacobian_equals_central_differences(rng):
    chain = ur_chain()
    q1, q2 = rng.uniform(-2, 2, (3, 6)), rng.uniform(-2, 2, (3, 6))
    Jq = joint_noise_jacobian(chain, q1, q2)
    Jn = numerical_jacobian(lambda e: loop_residuals(chain, q1 + e[:6], q2 + e[6:]), np.zeros(12), step=1e-7)
    scale = np.maximum(1, np.abs(Jq).max(axis=(0, 1)))  # per column
    np.testing.assert_allclose(Jq / scale, Jn / scale, atol=1e-5)


def test_so3_helpers(rng):
    phi = rng.normal(size=(5, 3))
    R = from_xyz_euler(np.zeros(3), np.zeros(3), "XYZ")[:3, :3]
    assert np.allclose(so3_log(R), 0)
    from scipy.spatial.transform import Rotation

    Rs = Rotation.from_rotvec(phi).as_matrix()
    np.testing.assert_allclose(so3_log(Rs), Rotation.from_matrix(Rs).as_rotvec())
    d = 1e-7 * rng.normal(size=3)
    for k in range(5):
        lhs = so3_log(Rotation.from_rotvec(d).as_matrix() @ Rs[k])
        # log(exp(δ) exp(φ)) = φ + J_l⁻¹(φ) δ
        np.testing.assert_allclose(lhs, so3_log(Rs[k]) + so3_left_jacobian_inverse(so3_log(Rs[k])) @ d, atol=1e-12)
    np.testing.assert_allclose(so3_left_jacobian_inverse(np.array([1e-6, 0, 0])), np.eye(3), atol=1e-6)


def test_closed_loop_has_zero_residual_and_sides_agree(rng):
    chain = ur_chain()
    q1, q2s = ur_pair_configurations(20, rng)
    q2, ok = close_loop_joints(chain, q1, q2s)
    assert ok.all()
    r = loop_residuals(chain, q1, q2)
    assert np.abs(r[:, :3]).max() < 1e-8 and np.abs(r[:, 3:]).max() < 1e-10
    TA, TB = loop_sides(chain, q1, q2)
    np.testing.assert_allclose(TA, TB, atol=1e-8)
    # batch == loop
    single = np.array([loop_residuals(chain, q1[i], q2[i] + 1e-3)[0] for i in range(3)])
    np.testing.assert_allclose(single, loop_residuals(chain, q1[:3], q2[:3] + 1e-3), atol=1e-12)


def test_residual_norms_do_not_depend_on_the_reference_frame(rng):
    """The loop error's norms are those of the same gap seen from any frame: rotating arm 1's base
    frame about joint 1 (θ1 + δ, fixture turned with it) rotates the error vector, keeps its norms."""
    chain = ur_chain()
    q1, q2 = rng.uniform(-2, 2, (5, 6)), rng.uniform(-2, 2, (5, 6))
    r0 = loop_residuals(chain, q1, q2)
    q1b = q1.copy()
    q1b[:, 0] += 0.3
    Rz = from_xyz_euler(np.zeros(3), np.array([0, 0, 0.3]), "XYZ")
    turned = ClosedChain.from_arms(chain.arm1, chain.arm2, T_flange1_flange2=chain.X0, T_base1_base2=Rz @ chain.Y0)
    r1 = loop_residuals(turned, q1b, q2)
    np.testing.assert_allclose(np.linalg.norm(r1[:, :3], axis=1), np.linalg.norm(r0[:, :3], axis=1), rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(r1[:, 3:], axis=1), np.linalg.norm(r0[:, 3:], axis=1), rtol=1e-10)


def test_calibrated_arms_place_arm2_beside_arm1():
    chain = ur_chain().with_parameters({"base2.x": 1.0, "arm2.joint3.a": -570.0})
    a1, a2 = chain.calibrated_arms()
    np.testing.assert_allclose(a2.T_world_base, a1.T_world_base @ chain.T_base1_base2(), atol=1e-12)
    assert a2["joint3.a"] == -570.0


def test_bad_inputs_are_named():
    chain = ur_chain()
    with pytest.raises(DataError, match="q1 has 2 rows, q2 3"):
        loop_residuals(chain, np.zeros((2, 6)), np.zeros((3, 6)))
    with pytest.raises(DataError, match="non-finite joint torque"):
        loop_residuals(chain, np.zeros((1, 6)), np.zeros((1, 6)), np.full((1, 6), np.nan), np.zeros((1, 6)))
    with pytest.raises(DataError, match="unknown loop parameter 'arm3.joint1.a'"):
        chain.index("arm3.joint1.a")
    with pytest.raises(DataError, match="expected 84 loop parameters"):
        chain.with_parameters(np.zeros(3))
