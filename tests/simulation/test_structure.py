"""Link bending (Euler–Bernoulli) and the non-uniform thermal state against textbook formulas."""

from dataclasses import replace

import numpy as np
import pytest

from aimmcal.kinematics import forward_kinematics, kuka_kr500_paper_truth
from aimmcal.kinematics.model import JointSpec, KinematicModel
from aimmcal.simulation.arm import AsBuiltArm, G, structure_motion
from aimmcal.simulation.budget import ErrorBudget
from aimmcal.simulation.link_bending import cantilever_tip, link_bending
from aimmcal.simulation.thermal_state import (
    gradient_state,
    motor_temperature_rise,
    tracker_air_scale_ppm,
    vertical_growth_mm,
)

IDEAL = ErrorBudget.named("ideal").arm
X, Z = np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 1.0]])


def _planar_arm(lengths=(1000.0, 800.0)) -> KinematicModel:
    """Two revolute joints with horizontal axes (world y), links along x at q = 0."""
    joints = [JointSpec("dh", "revolute", {"a": L}, (-np.pi, np.pi)) for L in lengths]
    return KinematicModel.from_joints("planar", joints, base=(0, 0, 0, np.pi / 2, 0, 0), tool=(0.0, 0.0, 0.0))


@pytest.mark.parametrize("case", ["tip force", "own weight", "tip moment"])
def test_cantilever_matches_the_textbook_deflections(case):
    L, EI = np.array([1200.0]), 4.0e13
    zero = np.zeros((1, 3))
    if case == "tip force":
        P = 3000.0
        th, de = cantilever_tip(X, L, EI, -P * Z, zero, zero)
        delta, theta = P * L**3 / (3 * EI), P * L**2 / (2 * EI)
    elif case == "own weight":
        w = 2.5  # N/mm
        th, de = cantilever_tip(X, L, EI, zero, zero, -w * Z)
        delta, theta = w * L**4 / (8 * EI), w * L**3 / (6 * EI)
    else:
        M = 2.0e6  # N·mm, turning the tip down (about +y)
        th, de = cantilever_tip(X, L, EI, zero, np.array([[0.0, M, 0.0]]), zero)
        delta, theta = M * L**2 / (2 * EI), M * L / EI
    np.testing.assert_allclose(de, [[0.0, 0.0, -delta[0]]], rtol=1e-12, atol=1e-15)  # the tip goes down
    np.testing.assert_allclose(th, [[0.0, theta[0], 0.0]], rtol=1e-12, atol=1e-18)  # and slopes down (+y turns x to −z)


def test_axial_load_does_not_bend_a_vertical_link():
    th, de = cantilever_tip(Z, np.array([1000.0]), 1e13, -5e3 * Z, np.zeros((1, 3)), -1.0 * Z)
    np.testing.assert_array_equal(th, 0.0)
    np.testing.assert_array_equal(de, 0.0)


def test_horizontal_two_link_arm_sags_as_the_superposed_cantilevers():
    L1, L2, EI1, EI2, m1, m2, mp = 1000.0, 800.0, 6e13, 2e13, 200.0, 80.0, 150.0
    arm = _planar_arm((L1, L2))
    e = replace(
        IDEAL, link_bending=True, link_EI_Nmm2=(EI1, EI2), link_masses_kg=(m1, m2), payload_kg=mp, payload_com_mm=(0.0, 0.0, 0.0)
    )
    q = np.zeros((1, 2))
    dz = (AsBuiltArm(arm, e).T_world_tcp(q, 0.0, None) - forward_kinematics(arm, q))[0, 2, 3]
    # independent: link 2 a cantilever under the payload and its weight; link 1 under link 2 + payload
    Wp, W2, w1, w2 = mp * G, m2 * G, m1 * G / L1, m2 * G / L2
    d2 = Wp * L2**3 / (3 * EI2) + w2 * L2**4 / (8 * EI2)
    F1, M1 = Wp + W2, Wp * L2 + W2 * L2 / 2
    d1 = F1 * L1**3 / (3 * EI1) + M1 * L1**2 / (2 * EI1) + w1 * L1**4 / (8 * EI1)
    t1 = F1 * L1**2 / (2 * EI1) + M1 * L1 / EI1 + w1 * L1**3 / (6 * EI1)
    assert dz == pytest.approx(-(d1 + t1 * L2 + d2), rel=1e-9)


def test_bending_batch_equals_loop_and_off_is_zero(rng):
    m = kuka_kr500_paper_truth()
    q = rng.uniform(-0.6, 0.6, (7, 6))
    e = ErrorBudget().arm
    dp, dth = structure_motion(m, q, e, 30.0)
    for i in range(len(q)):
        a, b = structure_motion(m, q[i : i + 1], e, 30.0)
        np.testing.assert_allclose(a[0], dp[i], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(b[0], dth[i], rtol=1e-12, atol=1e-15)
    z = structure_motion(m, q, IDEAL, 30.0)
    assert not np.any(z[0]) and not np.any(z[1])
    # on a KR500 carrying 130 kg the links bend by tenths of a millimetre at the TCP, not by microns or metres
    only = ErrorBudget().only("arm.link_bending").arm
    assert 0.02 < np.linalg.norm(structure_motion(m, q, only, 0.0)[0], axis=1).max() < 1.0
    # structure_motion's bending is link_bending on the arm's segments and payload
    from aimmcal.simulation.arm import joint_axes_and_points

    _, _, ends = joint_axes_and_points(m, q)
    Tf = forward_kinematics(m, q, "flange")
    payload = Tf[:, :3, :3] @ np.asarray(only.payload_com_mm) + Tf[:, :3, 3]
    direct = link_bending(
        ends, forward_kinematics(m, q)[:, :3, 3], only.link_EI_Nmm2, only.link_masses_kg, payload, only.payload_kg
    )
    np.testing.assert_allclose(direct[0], structure_motion(m, q, only, 0.0)[0], rtol=1e-12, atol=1e-12)


def test_motor_heating_stretches_a_straight_arm_by_alpha_dt_h():
    arm = _planar_arm((1000.0, 200.0))
    e = replace(
        IDEAL,
        joint_heating=True,
        motor_heating_K=(10.0, 6.0),
        duty_cycle=0.5,
        motor_heating_minutes=60.0,
        heated_length_mm=300.0,
        expansion_per_K=11.5e-6,
    )
    assert motor_temperature_rise((10.0, 6.0), 0.5, 60.0, 60.0) == pytest.approx(np.array([5.0, 3.0]) * (1 - np.exp(-1)))
    q = np.zeros((1, 2))
    dx = (AsBuiltArm(arm, e).T_world_tcp(q, 1e9, None) - forward_kinematics(arm, q))[0, 0, 3]
    assert dx == pytest.approx(11.5e-6 * (5.0 * 300.0 + 3.0 * 200.0), rel=1e-9)  # link 2 is shorter than h


def test_vertical_gradient_grows_a_raised_link_and_bows_a_horizontal_one():
    ends = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, 1000.0], [1500.0, 0.0, 1000.0]]])
    growth, kappa = gradient_state(ends, 1.0, 11.5e-6)
    # the column's centre is 0.5 m up (+0.5 K), the arm's 1 m up (+1 K)
    np.testing.assert_allclose(growth, [[11.5e-6 * 0.5 * 1000.0, 11.5e-6 * 1.0 * 1500.0]], rtol=1e-12)
    # a bimetal: warm top → bows down; tip drop α ΔT_across L² / (2 h) with ΔT_across = G h → α G L² / 2
    np.testing.assert_allclose(kappa[0, 0], 0.0, atol=1e-20)  # ∇T along the column: no bow
    arm = _planar_arm((1500.0, 1e-9))
    e = replace(IDEAL, thermal_gradient_K_per_m=1.0)
    dz = (AsBuiltArm(arm, e).T_world_tcp(np.zeros((1, 2)), 0.0, None) - forward_kinematics(arm, np.zeros((1, 2))))[0, 2, 3]
    assert dz == pytest.approx(-11.5e-6 * 1e-3 * 1500.0**2 / 2, rel=1e-9)


def test_platform_stand_and_tracker_drift_with_the_hall():
    assert vertical_growth_mm(600.0, 11.5e-6, 0.5, 120.0) == pytest.approx(11.5e-6 * 600.0 * 1.0)
    assert tracker_air_scale_ppm(0.5, 120.0) == pytest.approx(-0.96)
    m = kuka_kr500_paper_truth()
    e = replace(IDEAL, hall_drift_K_per_h=0.5, platform_height_mm=600.0)
    q = np.zeros((2, 6))
    d = AsBuiltArm(m, e).T_world_tcp(q, 120.0, None) - forward_kinematics(m, q)
    np.testing.assert_allclose(d[:, :3, 3], [[0.0, 0.0, 11.5e-6 * 600.0]] * 2, atol=1e-12)
