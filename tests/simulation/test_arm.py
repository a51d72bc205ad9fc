"""The as-built arm's error sources: each has the size its figure predicts (independent computations)."""

from dataclasses import replace

import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.iso9283 import cube_test_positions, pose_accuracy, pose_repeatability
from aimmcal.kinematics import forward_kinematics, kuka_kr500_paper_truth
from aimmcal.kinematics.fk import joint_jacobian
from aimmcal.kinematics.model import JointSpec, KinematicModel
from aimmcal.simulation.arm import AsBuiltArm, G, gravity_deflection, gravity_moments, grown, temperature_rise
from aimmcal.simulation.budget import ArmErrors, ErrorBudget, budget_from_dict

RIGID = 1e15  # N·m/rad: a joint that does not deflect


def _planar_arm(lengths=(1000.0, 800.0)) -> KinematicModel:
    """Two revolute joints with horizontal axes (world y), links along x at q = 0."""
    joints = [JointSpec("dh", "revolute", {"a": L}, (-np.pi, np.pi)) for L in lengths]
    return KinematicModel.from_joints("planar", joints, base=(0, 0, 0, np.pi / 2, 0, 0), tool=(0.0, 0.0, 0.0))


def test_gravity_moment_of_a_planar_arm_matches_the_lever_rule():
    arm = _planar_arm()
    e = ArmErrors(link_masses_kg=(20.0, 10.0), mass_points=4, payload_kg=5.0, payload_com_mm=(0.0, 0.0, 0.0))
    q = np.array([[0.0, 0.0], [0.3, -0.7], [-1.1, 0.4]])
    tau = gravity_moments(arm, q, e)
    # independent: horizontal lever arms of each mass (links uniform: centre of mass at mid-length)
    c1, c12 = np.cos(q[:, 0]), np.cos(q[:, 0] + q[:, 1])
    x_l1, x_l2 = 500.0 * c1, 1000.0 * c1 + 400.0 * c12
    x_tip = 1000.0 * c1 + 800.0 * c12
    tau1 = G * (20.0 * x_l1 + 10.0 * x_l2 + 5.0 * x_tip) / 1000.0
    tau2 = G * (10.0 * (x_l2 - 1000.0 * c1) + 5.0 * (x_tip - 1000.0 * c1)) / 1000.0
    # the base's Rx(90°) turns the joint axes to world −y: a weight at +x gives a moment along −z × … = +y·…
    np.testing.assert_allclose(np.abs(tau), np.abs(np.column_stack([tau1, tau2])), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(tau[:, 0] / tau1, tau[0, 0] / tau1[0], rtol=1e-12)  # one consistent sign


def test_payload_deflection_lowers_the_tcp_by_reach_times_moment_over_stiffness():
    arm = _planar_arm((1500.0, 1000.0))
    k2 = 4e6
    e = ArmErrors(
        link_masses_kg=(0.0, 0.0),
        payload_kg=200.0,
        payload_com_mm=(0.0, 0.0, 0.0),
        stiffness_nonlinearity=0.0,
        joint_stiffness_Nm_per_rad=(RIGID, k2),
    )
    q = np.array([[0.0, 0.0]])  # stretched horizontally
    bent = forward_kinematics(arm, q + gravity_deflection(arm, q, e))[0, :3, 3]
    rigid = forward_kinematics(arm, q)[0, :3, 3]
    tau2 = 200.0 * G * 1.0  # N·m at 1 m from joint 2
    assert bent[2] - rigid[2] == pytest.approx(-1000.0 * tau2 / k2, rel=1e-4)  # the TCP sags
    assert abs(bent[0] - rigid[0]) < 1e-3


def test_stiffness_nonlinearity_softens_with_load():
    arm = _planar_arm()
    base = ArmErrors(
        link_masses_kg=(0.0, 0.0),
        payload_kg=500.0,
        payload_com_mm=(0.0, 0.0, 0.0),
        stiffness_nonlinearity=0.0,
        joint_stiffness_Nm_per_rad=(3e6, 3e6),
    )
    soft = replace(base, stiffness_nonlinearity=0.2)
    q = np.zeros((1, 2))
    tau = gravity_moments(arm, q, base)[0]
    ratio = gravity_deflection(arm, q, soft)[0] / gravity_deflection(arm, q, base)[0]
    np.testing.assert_allclose(ratio, 1.0 + 0.2 * np.abs(tau) / 1e4, rtol=1e-12)


def test_repeatability_spreads_the_tcp_like_the_joint_jacobian(rng):
    m = kuka_kr500_paper_truth()
    e = replace(ErrorBudget.named("ideal").arm, repeatability_urad=20.0)
    arm = AsBuiltArm(m, e)
    q = np.deg2rad([10.0, 30.0, -20.0, 40.0, 50.0, 20.0])
    visits = arm.T_world_tcp(np.repeat(q[None], 4000, axis=0), 0.0, rng)[:, :3, 3]
    _, J = joint_jacobian(m, q)
    expected = (20e-6) ** 2 * J[:3] @ J[:3].T
    cov = np.cov(visits.T)
    assert np.trace(cov) / np.trace(expected) == pytest.approx(1.0, abs=0.08)


def test_encoder_steps_are_uniform_within_half_a_step(rng):
    m = kuka_kr500_paper_truth()
    e = replace(ErrorBudget.named("ideal").arm, encoder_lsb_urad=4.0)
    q = np.zeros((20000, 6))
    d = AsBuiltArm(m, e).true_joints(q, rng) - q
    assert np.abs(d).max() <= 2e-6 + 1e-15
    assert d.std() == pytest.approx(4e-6 / np.sqrt(12.0), rel=0.03)


def test_thermal_growth_scales_lengths_by_alpha_delta_t():
    arm = _planar_arm((1500.0, 1000.0))
    e = ArmErrors(expansion_per_K=11.5e-6, warmup_K=2.0, warmup_minutes=30.0)
    assert temperature_rise(e, 0.0) == 0.0
    assert temperature_rise(e, 30.0) == pytest.approx(2.0 * (1 - np.exp(-1.0)))
    q = np.zeros((1, 2))
    warm = forward_kinematics(grown(arm, e, 1e6), q)[0, :3, 3]  # fully warmed: ΔT = 2 K
    cold = forward_kinematics(arm, q)[0, :3, 3]
    assert np.linalg.norm(warm) - np.linalg.norm(cold) == pytest.approx(2500.0 * 11.5e-6 * 2.0, rel=1e-6)
    off = replace(e, thermal=False)
    assert grown(arm, off, 60.0) is arm


def test_paper_spec_arm_is_in_the_kr500_class(rng):
    """ISO 9283 RP of the simulated KR500 in the range of its data sheet (±0.08 mm); compliance ≥ 0.3 mm."""
    m = kuka_kr500_paper_truth()
    e = ErrorBudget().arm
    arm = AsBuiltArm(m, e)
    T0 = forward_kinematics(m, np.deg2rad([0.0, 20.0, 10.0, 0.0, 60.0, 0.0]))
    P = cube_test_positions(T0[:3, 3], 600.0)
    from aimmcal.kinematics.ik import inverse_kinematics

    T = np.broadcast_to(T0, (5, 4, 4)).copy()
    T[:, :3, 3] = P
    ik = inverse_kinematics(m, T, np.broadcast_to(np.deg2rad([0.0, 20.0, 10.0, 0.0, 60.0, 0.0]), (5, 6)))
    assert ik.solved.all()
    att = arm.T_world_tcp(np.tile(ik.q, (30, 1)), 0.0, rng)[:, :3, 3].reshape(30, 5, 3)
    rp = pose_repeatability(att)
    assert 0.04 <= rp.max() <= 0.12
    # without lost motion the barycentre of 30 visits is near the mean visit; with it, every cycle
    # approaches each pose from the same neighbour, so the lost motion is a bias (AP), not a spread (RP)
    still = AsBuiltArm(m, replace(e, lost_motion_urad=(0.0,) * 6))
    att0 = still.T_world_tcp(np.tile(ik.q, (30, 1)), 0.0, rng)[:, :3, 3].reshape(30, 5, 3)
    assert pose_accuracy(att0, still.T_world_tcp(ik.q, 0.0, None)[:, :3, 3]).max() < pose_repeatability(att0).max()
    assert pose_accuracy(att, arm.T_world_tcp(ik.q, 0.0, None)[:, :3, 3]).max() > rp.max()
    bent = forward_kinematics(m, ik.q + gravity_deflection(m, ik.q, e))[:, :3, 3]
    assert np.linalg.norm(bent - forward_kinematics(m, ik.q)[:, :3, 3], axis=1).max() >= 0.3


def test_iso9283_cube_positions():
    P = cube_test_positions([0.0, 0.0, 0.0], 1000.0)
    np.testing.assert_allclose(P[0], 0.0)
    # 10 % of the diagonal (1000·√3) from the corners: 0.8 of the half diagonal from the centre
    np.testing.assert_allclose(np.linalg.norm(P[1:], axis=1), 0.8 * 500.0 * np.sqrt(3.0))
    with pytest.raises(DataError, match="cycles >= 2"):
        pose_repeatability(np.zeros((1, 5, 3)))
    with pytest.raises(DataError, match="do not match"):
        pose_accuracy(np.zeros((3, 5, 3)), np.zeros((4, 3)))


def test_budget_round_trip_and_errors():
    b = ErrorBudget()
    assert budget_from_dict(b.to_dict()) == b
    assert budget_from_dict("ideal") == ErrorBudget.named("ideal")
    assert budget_from_dict({"profile": "ideal", "arm": {"thermal": True}}).arm.thermal
    alone = ErrorBudget().only("arm.compliance")
    assert alone.sources() == ["arm.compliance", "trackers.distance_sigma_um", "stations.lds_sigma_um"]
    assert alone.profile == "ideal+arm.compliance" and alone.arm.payload_kg == ErrorBudget().arm.payload_kg
    assert ErrorBudget.named("ideal").sources() == ["trackers.distance_sigma_um", "stations.lds_sigma_um"]
    with pytest.raises(DataError, match="unknown error profile 'harsh'"):
        ErrorBudget.named("harsh")
    with pytest.raises(DataError, match=r"errors.arm: unknown key\(s\) \['stiff'\]"):
        budget_from_dict({"arm": {"stiff": 1}})
    with pytest.raises(DataError, match="errors.trackers.air_temperature_K: expected a finite number >= 0"):
        budget_from_dict({"trackers": {"air_temperature_K": -1}})
    with pytest.raises(DataError, match="errors.arm.compliance: expected true or false"):
        budget_from_dict({"arm": {"compliance": "yes"}})
    with pytest.raises(DataError, match="errors.arm.link_masses_kg: expected a list of 6"):
        budget_from_dict({"arm": {"link_masses_kg": [1, 2]}})
    with pytest.raises(DataError, match="unknown error source 'arm.gears'"):
        ErrorBudget().only("arm.gears")
