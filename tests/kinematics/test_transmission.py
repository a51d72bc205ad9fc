"""Transmission harmonics ``Δq_j = Σ_h s sin(h q_j) + c cos(h q_j)`` (kinematics.transmission) in FK and Jacobians."""

import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from aimmcal.errors import DataError
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import identify_joint
from aimmcal.kinematics import (
    LoadModel,
    chain_transform,
    effective_joints,
    forward_kinematics,
    identification_jacobian,
    inverse_kinematics,
    joint_jacobian,
    kuka_kr500,
    sample_configurations,
    tcp_position,
)
from aimmcal.kinematics.transmission import harmonic_error, harmonic_slope, transmission_error, transmission_slope
from aimmcal.testing import assert_batch_equals_loop, assert_jacobian_matches

HARMONICS = {"joint2.sin1": 8e-5, "joint2.cos1": -5e-5, "joint3.sin2": 4e-5, "joint3.cos2": 6e-5, "joint5.cos1": 1e-4}


def geared(load: bool = False):
    m = kuka_kr500()
    if load:
        m = m.with_load(LoadModel(payload_kg=300.0, payload_com_mm=(20.0, -10.0, 150.0))).with_parameters(
            {"joint2.c": 3e-7, "joint3.c": 5e-7}
        )
    return m.with_transmission([(2, 1), (3, 2), (5, 1)]).with_parameters(HARMONICS)


def test_terms_and_names():
    m = geared()
    assert m.transmission_terms == ((2, 1), (3, 2), (5, 1))
    assert m.transmission_parameter_names == (
        "joint2.sin1",
        "joint2.cos1",
        "joint3.sin2",
        "joint3.cos2",
        "joint5.sin1",
        "joint5.cos1",
    )
    assert m["joint5.sin1"] == 0.0 and m["joint5.cos1"] == 1e-4  # a term named once has both amplitudes
    assert m.n_parameters == kuka_kr500().n_parameters + 6
    assert all(m.is_non_geometric(n) and not m.is_angular(n) for n in m.transmission_parameter_names)
    assert not set(m.geometric_parameter_names) & set(m.transmission_parameter_names)
    assert m.non_geometric_parameter_names == m.transmission_parameter_names
    assert m.joint_spec(1).values.keys() == {"theta", "d", "alpha", "a", "beta"}
    # with_transmission keeps the values of the terms kept, starts new ones at 0, drops the others
    again = m.with_transmission([(2, 1), (6, 2)])
    assert again.transmission_terms == ((2, 1), (6, 2)) and again["joint2.sin1"] == 8e-5 and again["joint6.cos2"] == 0.0
    assert m.with_transmission([]).parameter_names == kuka_kr500().parameter_names


def test_load_targets_and_transmission_travel_together():
    m = geared(load=True).with_targets({"A": (1.0, 2.0, 3.0)})
    assert m["joint2.c"] == 3e-7 and m["joint3.sin2"] == 4e-5 and m["tool[A].z"] == 3.0
    rigid = m.with_load(None)
    assert rigid.compliance_parameter_names == () and rigid.transmission_values() == m.transmission_values()
    assert m.with_parameters({"base.x": 1.0}).harmonic_terms == m.harmonic_terms


def test_error_and_slope_equations():
    q = np.linspace(-3, 3, 7)
    np.testing.assert_allclose(harmonic_error(q, 2.0, 3.0, 2), 2 * np.sin(2 * q) + 3 * np.cos(2 * q), rtol=0, atol=1e-15)
    h = 1e-6
    num = (harmonic_error(q + h, 2.0, 3.0, 2) - harmonic_error(q - h, 2.0, 3.0, 2)) / (2 * h)
    np.testing.assert_allclose(harmonic_slope(q, 2.0, 3.0, 2), num, rtol=0, atol=1e-8)


def test_zero_and_no_harmonics_are_bit_for_bit_the_rigid_chain(rng):
    rigid = kuka_kr500()
    assert rigid.harmonic_terms == () and rigid.transmission_parameter_names == ()
    zero = rigid.with_transmission([(1, 1), (2, 1), (2, 2), (6, 2)])
    q = sample_configurations(rigid, 25, rng)
    np.testing.assert_array_equal(forward_kinematics(zero, q), forward_kinematics(rigid, q))
    np.testing.assert_array_equal(tcp_position(zero, q), tcp_position(rigid, q))
    for a, b in zip(joint_jacobian(zero, q), joint_jacobian(rigid, q), strict=True):
        np.testing.assert_array_equal(a, b)
    J = identification_jacobian(zero, q)
    np.testing.assert_array_equal(J[..., : rigid.n_parameters], identification_jacobian(rigid, q))
    assert (np.abs(J[..., rigid.n_parameters :]).max(axis=(0, 1)) > 0).all()  # the columns exist at 0


def test_fk_is_the_rigid_chain_at_the_effective_joints(rng):
    m = geared(load=True)
    q = sample_configurations(m, 20, rng)
    dq = np.zeros_like(q)  # independent sum of the terms
    dq[:, 1] = 8e-5 * np.sin(q[:, 1]) - 5e-5 * np.cos(q[:, 1])
    dq[:, 2] = 4e-5 * np.sin(2 * q[:, 2]) + 6e-5 * np.cos(2 * q[:, 2])
    dq[:, 4] = 1e-4 * np.cos(q[:, 4])
    np.testing.assert_allclose(transmission_error(m, q), dq, rtol=0, atol=1e-18)
    from aimmcal.kinematics.compliance import gravity_torques

    q_eff = effective_joints(m, q)
    np.testing.assert_allclose(q_eff - q, m.compliance_vector() * gravity_torques(m, q) + dq, rtol=0, atol=1e-15)
    plain = m.with_load(None).with_transmission([])
    np.testing.assert_allclose(tcp_position(m, q), tcp_position(plain, q_eff), rtol=0, atol=1e-9)


def test_error_and_slope_batch_equal_loop(rng):
    m = geared()
    q = sample_configurations(m, 12, rng).reshape(3, 4, 6)
    assert_batch_equals_loop(lambda x: transmission_error(m, x), q)
    assert_batch_equals_loop(lambda x: transmission_slope(m, x), q)
    assert_batch_equals_loop(lambda x: identification_jacobian(m, x), q, atol=1e-12)
    assert_batch_equals_loop(lambda x: joint_jacobian(m, x)[1], q, atol=1e-12)


@pytest.mark.parametrize("kind", ["position", "pose"])
def test_identification_jacobian_equals_central_differences(rng, kind):
    m = geared(load=True).with_targets({"A": (30.0, -20.0, 120.0)})
    q = sample_configurations(m, 12, rng)
    target = rng.choice(["", "A"], 12)
    J = identification_jacobian(m, q, kind=kind, target=target)
    R0 = chain_transform(m, "world", "tcp", q, target=target)[:, :3, :3]

    def pose(p):
        T = chain_transform(m, "world", "tcp", q, parameters=p, target=target)
        if kind == "position":
            return T[:, :3, 3].ravel()
        W = T[:, :3, :3] @ np.swapaxes(R0, 1, 2)  # world-frame rotation from the reference: vee of its log
        return np.concatenate([T[:, :3, 3], Rotation.from_matrix(W).as_rotvec()], axis=1).ravel()

    cols = m.index(list(m.transmission_parameter_names) + ["joint2.theta", "joint2.c"])
    step = np.array([1e-9 if m.is_compliance(m.parameter_names[i]) else 1e-5 for i in cols])

    def fun(x):
        p = m.parameters.copy()
        p[cols] = x
        return pose(p)

    A = J[..., cols].reshape(-1, len(cols))
    assert_jacobian_matches(A, fun, m.parameters[cols], step=step, atol=1e-6 * np.abs(A).max())


def test_joint_jacobian_is_the_derivative_of_fk(rng):
    for m in (geared(), geared(load=True)):
        q = sample_configurations(m, 10, rng)
        _, J = joint_jacobian(m, q)
        rigid = joint_jacobian(m.with_transmission([]), q)[1]
        assert np.abs(J - rigid).max() > 1e-3  # the slope of Δq changes J (mm per rad)
        assert_jacobian_matches(
            J[:, :3], lambda dq, m=m, q=q: tcp_position(m, q + dq), np.zeros(6), step=1e-6, atol=1e-6 * np.abs(J[:, :3]).max()
        )


def test_inverse_kinematics_compensates_the_transmission_error(rng):
    m = geared()
    q = sample_configurations(m, 20, rng)
    target = forward_kinematics(m, q + 0.01)
    res = inverse_kinematics(m, target, q)
    ok = res.solved
    assert ok.mean() > 0.8
    np.testing.assert_allclose(forward_kinematics(m, res.q[ok])[:, :3, 3], target[ok, :3, 3], atol=1e-5)
    plain = inverse_kinematics(m.with_transmission([]), target, q)
    assert np.abs(plain.q[ok] - res.q[ok]).max() > 2e-5  # the gearless arm would command other joints


def _planar_points(q, lengths, s, c):
    """An independent forward model: the KR500's joint-2/3 plane as a 2-link planar arm whose joints carry
    ``s_j sin(q_j) + c_j cos(q_j)`` (plain numpy, not the package's chain)."""
    a1 = q[:, 0] + s[0] * np.sin(q[:, 0]) + c[0] * np.cos(q[:, 0])
    a2 = q[:, 1] + s[1] * np.sin(q[:, 1]) + c[1] * np.cos(q[:, 1])
    x = lengths[0] * np.cos(a1) + lengths[1] * np.cos(a1 + a2)
    z = lengths[0] * np.sin(a1) + lengths[1] * np.sin(a1 + a2)
    return x, z


def test_fit_recovers_known_harmonics_from_independent_data(rng):
    """A planar arm in the model's convention (two joints about y, links along x) measured by an independent
    forward model: the fit with the harmonic terms recovers the amplitudes it was built with, and scipy's
    own least squares on the independent model agrees."""
    from aimmcal.kinematics import JointSpec, KinematicModel

    L = (800.0, 600.0)
    joints = [
        JointSpec("mdh", "revolute", {"alpha": -np.pi / 2}, (-3.0, 3.0)),
        JointSpec("mdh", "revolute", {"a": L[0]}, (-3.0, 3.0)),
    ]
    model = KinematicModel.from_joints("planar", joints, tool=(L[1], 0.0, 0.0))
    s, c = np.array([1.2e-4, -0.7e-4]), np.array([0.5e-4, 0.9e-4])
    q = rng.uniform(-2.5, 2.5, (60, 2))
    x, z = _planar_points(q, L, s, c)
    # the model's mdh chain: Rx(-90°) turns the plane; its point is (x, 0, -z) in the package's frame
    p_true = np.stack([x, np.zeros_like(x), -z], axis=1)
    nominal = model.with_transmission([(1, 1), (2, 1)])
    np.testing.assert_allclose(
        tcp_position(
            nominal.with_parameters({"joint1.sin1": s[0], "joint1.cos1": c[0], "joint2.sin1": s[1], "joint2.cos1": c[1]}), q
        ),
        p_true,
        rtol=0,
        atol=1e-9,
    )
    noise = rng.normal(0.0, 1e-4, p_true.shape)
    data = Measurements(q=q, p_world=p_true + noise)
    free = list(nominal.transmission_parameter_names)
    r = identify_joint(nominal, data, free=free)
    got = np.array([r.model[n] for n in free])
    want = np.array([s[0], c[0], s[1], c[1]])
    np.testing.assert_allclose(got, want, rtol=0, atol=5 * r.std.max())
    assert r.std.max() < 2e-6

    def independent(v):
        xx, zz = _planar_points(q, L, v[[0, 2]], v[[1, 3]])
        return (np.stack([xx, np.zeros_like(xx), -zz], axis=1) - (p_true + noise)).ravel()

    ref = least_squares(independent, np.zeros(4), x_scale=1e-4, xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    "transmission, match",
    [
        ({"joint2.tan1": 0.0}, "named jointJ.sinH or jointJ.cosH"),
        ({"joint9.sin1": 0.0}, "no revolute joint 9"),
        ({"joint2.sin9": 0.0}, "harmonic order 9 above 8"),
        ({"joint2.c": 0.0}, "named jointJ.sinH"),
    ],
)
def test_model_errors(transmission, match):
    m = kuka_kr500()
    joints = [m.joint_spec(j) for j in range(6)]
    with pytest.raises(DataError, match=match):
        type(m).from_joints("x", joints, transmission=transmission)


def test_prismatic_joint_has_no_transmission_term():
    from aimmcal.kinematics import JointSpec, KinematicModel

    joints = [JointSpec("dh", "prismatic", {}, (0.0, 100.0)), JointSpec("dh", "revolute", {}, (-3.0, 3.0))]
    with pytest.raises(DataError, match="no revolute joint 1"):
        KinematicModel.from_joints("p", joints, transmission={"joint1.sin1": 0.0})
    assert KinematicModel.from_joints("p", joints, transmission={"joint2.cos2": 1e-5}).transmission_terms == ((2, 2),)


def test_a_sine_without_its_cosine_is_refused():
    m = kuka_kr500().with_transmission([(2, 1)])
    names = tuple(n for n in m.parameter_names if n != "joint2.cos1")
    with pytest.raises(DataError, match="has no joint2.cos1"):
        type(m)(
            name="x",
            parameter_names=names,
            parameters=np.zeros(len(names)),
            elements=m.elements,
            n_joints=6,
            joint_types=m.joint_types,
            conventions=m.conventions,
            joint_limits=m.joint_limits,
        )
