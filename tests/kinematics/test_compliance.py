"""Joint compliance under gravity (kinematics.compliance) and several targets per model."""

import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.kinematics import (
    JointSpec,
    KinematicModel,
    chain_transform,
    forward_kinematics,
    identification_jacobian,
    inverse_kinematics,
    joint_jacobian,
    kuka_kr500,
    sample_configurations,
    tcp_position,
)
from aimmcal.kinematics.compliance import (
    GRAVITY,
    LoadModel,
    compliance_deflection_mm,
    effective_joints,
    gravity_torque_jacobian,
    gravity_torques,
)
from aimmcal.testing import assert_batch_equals_loop, assert_jacobian_matches, numerical_jacobian

LINK_MASSES = [150.0, 400.0, 250.0, 60.0, 30.0, 10.0]
LINK_COM = [[0, 0, 300], [-600, 0, 50], [0, -20, 0], [0, 200, 0], [10, 0, 0], [0, 0, -40]]


def heavy_load():
    return LoadModel(payload_kg=300.0, payload_com_mm=(20.0, -10.0, 150.0), link_masses_kg=LINK_MASSES, link_com_mm=LINK_COM)


def compliant(load=None, **c):
    m = kuka_kr500().with_load(heavy_load() if load is None else load)
    return m.with_parameters({f"joint{j}.c": v for j, v in c.items()} if c else {"joint2.c": 3e-7, "joint3.c": 5e-7})


def test_unit_load_pendulum_closed_form():
    """1 kg, 1000 mm from a horizontal axis (base Rx 90°): τ = −g cos q (N·m)."""
    m = KinematicModel.from_joints(
        "pendulum", [JointSpec("hayati", "revolute", {"a": 1000.0}, (-3.0, 3.0))], base=(0, 0, 0, np.pi / 2, 0, 0), load=LoadModel()
    )
    q = np.linspace(-1.2, 1.2, 7)[:, None]
    np.testing.assert_allclose(gravity_torques(m, q)[:, 0], -GRAVITY * np.cos(q[:, 0]), rtol=1e-13, atol=1e-12)
    # vertical axis (no base rotation): gravity has no moment about it
    flat = KinematicModel.from_joints("flat", [JointSpec("hayati", "revolute", {"a": 1000.0}, (-3.0, 3.0))], load=LoadModel())
    assert np.abs(gravity_torques(flat, q)).max() < 1e-12


def _potential_derivative(model, q, load, h=1e-6):
    """τ_j = ∂(Σ m g ĝ·r / 1000)/∂q_j from positions by rigid FK of truncated chains (independent of the module)."""
    rigid = model.with_load(None)
    specs = [rigid.joint_spec(j) for j in range(rigid.n_joints)]
    base = [rigid[n] for n in rigid.base_parameter_names]

    def work(qq):
        T = chain_transform(rigid, "world", "flange", qq)
        w = load.payload_kg * (T[..., :3, :3] @ load.payload_com_mm + T[..., :3, 3])
        for k in range(rigid.n_joints):
            sub = KinematicModel.from_joints("sub", specs[: k + 1], base=base, tool=load.link_com_mm[k])
            w = w + load.link_masses_kg[k] * tcp_position(sub, qq[..., : k + 1])
        return GRAVITY * w @ load.gravity_world / 1000.0

    return numerical_jacobian(lambda dq: work(q + dq), np.zeros(model.n_joints), step=h)


def test_torques_are_the_derivative_of_the_potential_energy(rng):
    m = compliant()
    q = sample_configurations(m, 30, rng)
    tau = gravity_torques(m, q)
    ref = _potential_derivative(m, q, m.load)
    assert np.abs(tau).max() > 1e3  # a KR500 with 300 kg: kN·m at joint 2
    np.testing.assert_allclose(tau, ref, rtol=0, atol=1e-6 * np.abs(ref).max())


def test_torques_batch_equals_loop(rng):
    m = compliant()
    q = sample_configurations(m, 12, rng).reshape(3, 4, 6)
    assert gravity_torques(m, q).shape == (3, 4, 6)
    assert_batch_equals_loop(lambda q: gravity_torques(m, q), q)  # bit for bit


def test_torque_jacobian_equals_central_differences(rng):
    m = compliant()
    q = sample_configurations(m, 20, rng)
    D = gravity_torque_jacobian(m, q)
    assert_jacobian_matches(D, lambda dq: gravity_torques(m, q + dq), np.zeros(6), step=1e-6, atol=1e-8 * np.abs(D).max())


def test_rigid_and_zero_compliance_are_bit_for_bit_the_rigid_chain(rng):
    rigid = kuka_kr500()
    assert rigid.load is None and rigid.n_parameters == 39 and rigid.compliance_parameter_names == ()
    zero = rigid.with_load(heavy_load())
    # six compliances and the payload's centre of mass (three), which starts at the load's
    assert zero.n_parameters == 48 and all(zero[n] == 0.0 for n in zero.compliance_parameter_names)
    np.testing.assert_array_equal(zero.payload_com(), heavy_load().payload_com_mm)
    q = sample_configurations(rigid, 25, rng)
    np.testing.assert_array_equal(forward_kinematics(zero, q), forward_kinematics(rigid, q))
    np.testing.assert_array_equal(tcp_position(zero, q), tcp_position(rigid, q))
    for a, b in zip(joint_jacobian(zero, q), joint_jacobian(rigid, q), strict=True):
        np.testing.assert_array_equal(a, b)
    J = identification_jacobian(zero, q)
    np.testing.assert_array_equal(J[..., : rigid.n_parameters], identification_jacobian(rigid, q))
    assert np.abs(J[..., rigid.n_parameters :]).max() > 0  # the c columns exist even at c = 0


def test_fk_is_the_rigid_chain_at_the_effective_joints(rng):
    m = compliant()
    q = sample_configurations(m, 20, rng)
    q_eff = effective_joints(m, q)
    np.testing.assert_allclose(q_eff - q, m.compliance_vector() * gravity_torques(m, q), rtol=0, atol=1e-15)
    np.testing.assert_allclose(tcp_position(m, q), tcp_position(m.with_load(None), q_eff), rtol=0, atol=1e-9)
    d = compliance_deflection_mm(m, q)
    assert d.shape == (20,) and 0.05 < d.mean() < 50  # c of a few 1e-7 rad/(N·m) under kN·m
    assert compliance_deflection_mm(m.with_parameters({"joint2.c": 0, "joint3.c": 0}), q).max() == 0.0


@pytest.mark.parametrize("kind", ["position", "pose"])
def test_identification_jacobian_equals_central_differences_with_c_and_targets(rng, kind):
    m = compliant().with_targets({"A": (30.0, -20.0, 120.0), "B": (-50.0, 40.0, 80.0)})
    m = m.with_parameters({"joint5.c": 2e-6})
    q = sample_configurations(m, 15, rng)
    target = rng.choice(["", "A", "B"], 15)
    J = identification_jacobian(m, q, kind=kind, target=target)

    def pose(p):
        T = chain_transform(m, "world", "tcp", q, parameters=p, target=target)
        return T

    num = np.zeros_like(J)
    R0 = pose(m.parameters)[:, :3, :3]
    for i, name in enumerate(m.parameter_names):
        # payload columns are small (mm per mm of centre of mass, ~1e-3): a larger step keeps rounding below the check
        h = 1e-9 if m.is_compliance(name) else 1e-2 if m.is_payload(name) else 1e-4
        pp, pm = m.parameters.copy(), m.parameters.copy()
        pp[i] += h
        pm[i] -= h
        Tp, Tm = pose(pp), pose(pm)
        num[:, :3, i] = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
        if kind == "pose":  # world-frame rotation increment: vee(dR Rᵀ)
            W = (Tp[:, :3, :3] - Tm[:, :3, :3]) / (2 * h) @ np.swapaxes(R0, 1, 2)
            num[:, 3:, i] = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=-1)
    scale = np.abs(J).max(axis=(0, 1))
    scale = np.where(scale > 0, scale, 1.0)  # joint1.c: no gravity moment about the vertical axis 1
    np.testing.assert_allclose(J / scale, num / scale, rtol=0, atol=2e-7)
    # each row's tool-point columns are those of its own target only
    ta = m.index(["tool[A].x", "tool[A].y", "tool[A].z"])
    assert np.abs(J[target != "A"][:, :3][..., ta]).max() == 0.0
    np.testing.assert_allclose(
        J[target == "A"][:, :3][..., ta],
        identification_jacobian(m, q[target == "A"])[:, :3][..., m.index(["tool.x", "tool.y", "tool.z"])],
        atol=1e-12,
    )


def test_targets_move_the_tcp_frame_to_their_point(rng):
    m = kuka_kr500().with_targets({"smr1": (10.0, 20.0, 30.0)})
    q = sample_configurations(m, 8, rng)
    T_flange = chain_transform(m, "world", "flange", q)
    p = tcp_position(m, q, target=["smr1"] * 8)
    np.testing.assert_allclose(p, T_flange[:, :3, :3] @ np.array([10.0, 20.0, 30.0]) + T_flange[:, :3, 3], atol=1e-9)
    np.testing.assert_array_equal(tcp_position(m, q, target=[""] * 8), tcp_position(m, q))
    np.testing.assert_array_equal(tcp_position(m, q, target=np.ones(8, int)), p)
    assert m.target_parameter_names == ("tool[smr1].x", "tool[smr1].y", "tool[smr1].z")


def test_inverse_kinematics_compensates_the_deflection(rng):
    m = compliant()
    q = sample_configurations(m, 20, rng)
    target = forward_kinematics(m, q + 0.01)
    res = inverse_kinematics(m, target, q)
    ok = res.solved
    assert ok.mean() > 0.8
    np.testing.assert_allclose(forward_kinematics(m, res.q[ok])[:, :3, 3], target[ok, :3, 3], atol=1e-5)
    rigid = inverse_kinematics(m.with_load(None), target, q)
    assert np.abs(rigid.q[ok] - res.q[ok]).max() > 1e-4  # the rigid arm would command different joints


def test_joint_jacobian_is_the_derivative_of_fk_with_compliance(rng):
    m = compliant()
    q = sample_configurations(m, 10, rng)
    _, J = joint_jacobian(m, q)
    assert_jacobian_matches(
        J[:, :3], lambda dq: tcp_position(m, q + dq), np.zeros(6), step=1e-6, atol=1e-6 * np.abs(J[:, :3]).max()
    )


def test_with_load_and_targets_keep_values():
    m = compliant().with_targets({"A": (1.0, 2.0, 3.0)})
    assert m["joint2.c"] == 3e-7 and m["tool[A].z"] == 3.0
    again = m.with_load(LoadModel(payload_kg=5.0))
    assert again["joint2.c"] == 3e-7 and again["tool[A].z"] == 3.0 and again.load.payload_kg == 5.0
    rigid = m.with_load(None)
    assert rigid.compliance_parameter_names == () and rigid.targets == ("A",)
    assert m.with_parameters({"base.x": 1.0}).load is m.load  # the frozen reference travels with the model
    assert m.joint_spec(1).values.keys() == {"theta", "d", "alpha", "a", "beta"}


def test_reference_geometry_is_frozen(rng):
    """τ does not change when the fitted parameters change, only when the reference is re-frozen."""
    m = compliant()
    q = sample_configurations(m, 5, rng)
    moved = m.with_parameters({"joint2.a": m["joint2.a"] + 50.0})
    np.testing.assert_array_equal(gravity_torques(moved, q), gravity_torques(m, q))
    refrozen = moved.with_load(moved.load, reference=moved)
    assert np.abs(gravity_torques(refrozen, q) - gravity_torques(m, q)).max() > 1.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"payload_kg": -1.0}, "payload mass must be finite and >= 0"),
        ({"payload_com_mm": (0, 0)}, "payload_com_mm"),
        ({"gravity_world": (0, 0, 0)}, "gravity direction must be non-zero"),
        ({"link_com_mm": [[0, 0, 0]] * 6}, "link centres of mass given without link masses"),
        ({"link_masses_kg": [1.0, -2.0]}, "link masses must be finite numbers >= 0"),
    ],
)
def test_load_model_errors(kwargs, match):
    with pytest.raises(DataError, match=match):
        LoadModel(**kwargs)


def test_model_errors():
    with pytest.raises(DataError, match="2 link masses for 6 joints"):
        kuka_kr500().with_load(LoadModel(link_masses_kg=[1.0, 2.0]))
    spec = kuka_kr500().joint_spec(0)
    with pytest.raises(DataError, match="compliance values need a load model"):
        KinematicModel.from_joints("x", [spec], compliance={1: 1e-6})
    prismatic = JointSpec("hayati", "prismatic", {"theta": 0.0, "d": 0.0, "alpha": 0.0, "a": 0.0}, (0.0, 100.0))
    with pytest.raises(DataError, match=r"no compliance parameter joint2.c"):
        KinematicModel.from_joints("x", [spec, prismatic], load=LoadModel(), compliance={2: 1e-6})
    for bad in ("", "a.b", "x y", "t[1]"):
        with pytest.raises(DataError, match="target id must be a non-empty word"):
            kuka_kr500().with_targets({bad: (0.0, 0.0, 0.0)})
    with pytest.raises(DataError, match="a target needs 3 values"):
        kuka_kr500().with_targets({"A": (0.0, 0.0)})


def test_target_code_errors(rng):
    m = kuka_kr500().with_targets({"A": (0.0, 0.0, 1.0)})
    with pytest.raises(DataError, match=r"data.csv:7: unknown target 'B' \(targets of kuka-kr500: A\)"):
        m.target_codes(np.array(["A", "B"]), source="data.csv", rows=[6, 7])
    with pytest.raises(DataError, match="none: the robot file has no 'tools:'"):
        kuka_kr500().target_codes(["A"])
    with pytest.raises(DataError, match="target code 2 out of range 0..1"):
        m.target_codes(np.array([0, 2]))
    q = sample_configurations(m, 3, rng)
    with pytest.raises(DataError, match="target shape"):
        tcp_position(m, q, target=["A", "A"])
