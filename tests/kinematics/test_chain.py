"""The merged-constant, chunked chain evaluation equals the element-by-element product.

Reference: the chain multiplied element by element (``_right_multiply`` on ``(N, 3, 4)``, what
``forward_kinematics`` did before the merged evaluation) and the Jacobian built from the frame
before every element, on random models of every convention, joint type, tool kind, with targets
and with a load and compliances; chunk boundaries are exercised with a tiny chunk size.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import aimmcal.kinematics.fk as fk
from aimmcal.errors import DataError
from aimmcal.kinematics import (
    JointSpec,
    KinematicModel,
    chain_transform,
    forward_kinematics,
    identification_jacobian,
    joint_jacobian,
    kuka_kr500,
    tcp_position,
)
from aimmcal.kinematics.compliance import LoadModel, payload_torque_gradient
from aimmcal.kinematics.model import JOINT_CONVENTIONS


def random_model(rng: np.random.Generator, *, six_dof_tool: bool, targets: bool, load: bool) -> KinematicModel:
    n = int(rng.integers(1, 7))
    joints = []
    for _ in range(n):
        conv = str(rng.choice(list(JOINT_CONVENTIONS)))
        kind = "prismatic" if rng.random() < 0.2 else "revolute"
        values = {
            p: float(rng.uniform(-2, 2) if p in ("theta", "alpha", "beta") else rng.uniform(-800, 800))
            for _, p in JOINT_CONVENTIONS[conv]
        }
        joints.append(JointSpec(conv, kind, values, (-3.0, 3.0) if kind == "revolute" else (-300.0, 300.0)))
    base = [*rng.uniform(-3000, 3000, 3), *rng.uniform(-3, 3, 3)]
    tool = [*rng.uniform(-300, 300, 3), *(rng.uniform(-3, 3, 3) if six_dof_tool else ())]
    tools = {"A": rng.uniform(-200, 200, 3).tolist(), "B": rng.uniform(-200, 200, 3).tolist()} if targets else None
    comp = None
    if load and any(j.type == "revolute" for j in joints):
        comp = {j + 1: float(rng.uniform(1e-7, 1e-6)) for j in range(n) if joints[j].type == "revolute"}
    return KinematicModel.from_joints(
        "random",
        joints,
        base=base,
        tool=tool,
        tools=tools,
        load=LoadModel(payload_kg=float(rng.uniform(1, 500))) if comp else None,
        compliance=comp,
    )


def reference_chain(model, a, b, q, params, points):
    """Element-by-element product of ``model.elements[a:b]`` at effective joints ``q`` ``(N, n)``."""
    M = np.zeros((q.shape[0], 3, 4))
    M[:, 0, 0] = M[:, 1, 1] = M[:, 2, 2] = 1.0
    for e in model.elements[a:b]:
        fk._right_multiply(M, e, fk._element_values(model, e, q, params, points))
    return M


def reference_jacobian(model, q, kind, target):
    qf, shape = fk._prepare(model, q)
    params = model.parameters
    qf, tau = fk._effective(model, qf, params)
    points = fk._target_points(model, target, shape)
    axes, origins, M = fk._frames_before_elements(model, qf, params, points)
    p = M[:, :, 3]
    J = np.zeros((qf.shape[0], 3 if kind == "position" else 6, model.n_parameters))
    rows = np.arange(qf.shape[0])
    for k, e in enumerate(model.elements):
        dp = np.cross(axes[:, k], p - origins[:, k]) if e.is_rotation else axes[:, k]
        if points is not None and e.parameter in points:
            J[rows, :3, points[e.parameter]] = dp
        else:
            J[:, :3, e.parameter] = dp
            if kind == "pose" and e.is_rotation:
                J[:, 3:, e.parameter] = axes[:, k]
        name = f"joint{e.joint + 1}.c" if e.joint is not None else None
        if tau is not None and name in model._index:
            J[:, :3, model._index[name]] = dp * tau[:, e.joint, None]
            if kind == "pose":
                J[:, 3:, model._index[name]] = (axes[:, k] if e.is_rotation else 0.0) * tau[:, e.joint, None]
    if tau is not None and model.payload_com() is not None:
        # payload centre of mass: Σ_j (joint j's column at q_eff) · c_j ∂τ_j/∂c, joint by joint
        D = payload_torque_gradient(model, q)
        c = model.compliance_vector()
        for k, e in enumerate(model.elements):
            if e.joint is None:
                continue
            dp = np.cross(axes[:, k], p - origins[:, k]) if e.is_rotation else axes[:, k]
            for a, name in enumerate(model.payload_parameter_names):
                J[:, :3, model._index[name]] += dp * (c[e.joint] * D[:, e.joint, a])[:, None]
                if kind == "pose" and e.is_rotation:
                    J[:, 3:, model._index[name]] += axes[:, k] * (c[e.joint] * D[:, e.joint, a])[:, None]
    return J


def reference_joint_jacobian(model, q):
    """The rigid joint Jacobian at ``q`` from the frame before every element (no load)."""
    qf, _ = fk._prepare(model, q)
    axes, origins, M = fk._frames_before_elements(model, qf, model.parameters)
    p = M[:, :, 3]
    J = np.zeros((qf.shape[0], 6, model.n_joints))
    for k, e in enumerate(model.elements):
        if e.joint is not None and e.is_rotation:
            J[:, :3, e.joint] += np.cross(axes[:, k], p - origins[:, k])
            J[:, 3:, e.joint] += axes[:, k]
        elif e.joint is not None:
            J[:, :3, e.joint] += axes[:, k]
    return M, J


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.booleans(), st.booleans(), st.booleans(), st.sampled_from([1, 3, 4096]))
def test_merged_chain_equals_element_product(seed, six_dof_tool, targets, load, chunk):
    rng = np.random.default_rng(seed)
    model = random_model(rng, six_dof_tool=six_dof_tool, targets=targets, load=load)
    N = int(rng.integers(1, 12))
    lo, hi = model.joint_limits[:, 0], model.joint_limits[:, 1]
    q = rng.uniform(lo, hi, size=(N, model.n_joints))
    target = rng.choice(["", "A", "B"], size=N) if targets else None
    qe, _ = fk._effective(model, q, model.parameters)
    points = fk._target_points(model, target, (N,))
    saved = fk.CHUNK
    fk.CHUNK = chunk
    try:
        ref = reference_chain(model, 0, len(model.elements), qe, model.parameters, points)
        np.testing.assert_allclose(forward_kinematics(model, q, target=target)[:, :3], ref, rtol=0, atol=1e-9)
        np.testing.assert_allclose(tcp_position(model, q, target=target), ref[:, :, 3], rtol=0, atol=1e-9)
        for start, end in (("world", "base"), ("base", "flange"), ("flange", "tcp"), ("base", "tcp")):
            a, b = fk._frame_position(model, start), fk._frame_position(model, end)
            np.testing.assert_allclose(
                chain_transform(model, start, end, q)[:, :3],
                reference_chain(model, a, b, qe, model.parameters, None),
                rtol=0,
                atol=1e-9,
            )
        for kind in ("position", "pose"):
            J = identification_jacobian(model, q, kind=kind, target=target)
            Jr = reference_jacobian(model, q, kind, target)
            scale = np.maximum(np.abs(Jr).max(axis=(0, 1)), 1.0)
            np.testing.assert_allclose(J / scale, Jr / scale, rtol=0, atol=1e-12)
            sel = rng.permutation(model.n_parameters)[: int(rng.integers(1, model.n_parameters + 1))]
            np.testing.assert_array_equal(identification_jacobian(model, q, kind=kind, target=target, columns=sel), J[..., sel])
        if not load:
            T, Jq = joint_jacobian(model, q)
            M, Jqr = reference_joint_jacobian(model, q)
            np.testing.assert_allclose(T[:, :3], M, rtol=0, atol=1e-9)
            np.testing.assert_allclose(Jq, Jqr, rtol=0, atol=1e-9)
    finally:
        fk.CHUNK = saved


def test_chunks_cover_every_configuration(rng, monkeypatch):
    model = kuka_kr500()
    q = rng.uniform(-2, 2, size=(10, 6))
    whole = forward_kinematics(model, q), tcp_position(model, q), identification_jacobian(model, q, kind="pose")
    monkeypatch.setattr(fk, "CHUNK", 3)  # chunks of 3, 3, 3, 1
    for a, b in zip(
        whole, (forward_kinematics(model, q), tcp_position(model, q), identification_jacobian(model, q, kind="pose")), strict=True
    ):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_constant_stretch_needs_no_joints():
    model = kuka_kr500()
    T = chain_transform(model, "world", "base")
    assert T.shape == (4, 4)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    np.testing.assert_allclose(T[:3], reference_chain(model, 0, 6, np.zeros((1, 6)), model.parameters, None)[0], rtol=0, atol=1e-12)


@pytest.mark.parametrize("frame", ["flange", "tcp"])
def test_joint_stretch_without_joints_is_refused(frame):
    with pytest.raises(DataError, match="joint values are needed between frames 'base' and"):
        chain_transform(kuka_kr500(), "base", frame)


def test_no_configurations():
    model = kuka_kr500().with_targets({"A": (1.0, 2.0, 3.0)})
    q = np.zeros((0, 6))
    assert forward_kinematics(model, q).shape == (0, 4, 4)
    assert tcp_position(model, q, target=np.zeros(0, int)).shape == (0, 3)
    assert identification_jacobian(model, q, kind="pose").shape == (0, 6, model.n_parameters)
    assert identification_jacobian(model, q, columns=[0, 5]).shape == (0, 3, 2)
    T, J = joint_jacobian(model, q)
    assert T.shape == (0, 4, 4) and J.shape == (0, 6, 6)
