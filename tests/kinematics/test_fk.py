import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tests.conftest import dataset

from aimmcal.errors import DataError
from aimmcal.kinematics import (
    JointSpec,
    KinematicModel,
    chain_transform,
    forward_kinematics,
    identification_jacobian,
    joint_jacobian,
    kuka_kr500,
    kuka_kr500_paper_truth,
    tcp_position,
)
from aimmcal.testing import (
    assert_batch_equals_loop,
    assert_jacobian_matches,
    assert_poses_close,
    numerical_jacobian,
    pose_difference,
)


def hayati_closed_form(theta, d, a, alpha, beta):
    """Eq. (8) of the paper written out (with cos/sin of alpha where the print dropped them)."""
    ct, st_, ca, sa, cb, sb = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    return np.array(
        [
            [ct * cb - st_ * sa * sb, -st_ * ca, ct * sb + st_ * sa * cb, a * ct],
            [st_ * cb + ct * sa * sb, ct * ca, st_ * sb - ct * sa * cb, a * st_],
            [-ca * sb, sa, ca * cb, d],
            [0, 0, 0, 1],
        ]
    )


def reference_fk(model, q):
    """Independent FK: eq. (8) per joint, Rotation-based base, explicit tool point."""
    from scipy.spatial.transform import Rotation

    v = model.as_dict()
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("XYZ", [v["base.rx"], v["base.ry"], v["base.rz"]]).as_matrix()
    T[:3, 3] = [v["base.x"], v["base.y"], v["base.z"]]
    for i in range(6):
        p = lambda k, i=i: v[f"joint{i + 1}.{k}"]  # noqa: E731
        T = T @ hayati_closed_form(p("theta") + q[i], p("d"), p("a"), p("alpha"), p("beta"))
    return T @ np.array([v["tool.x"], v["tool.y"], v["tool.z"], 1.0])


@pytest.mark.parametrize("make", [kuka_kr500, kuka_kr500_paper_truth])
def test_fk_matches_closed_form_eq8(make, rng):
    model = make()
    q = rng.uniform(-np.pi, np.pi, size=(25, 6))
    p = tcp_position(model, q)
    ref = np.array([reference_fk(model, qi)[:3] for qi in q])
    np.testing.assert_allclose(p, ref, atol=1e-9)


def test_kr500_reference_pose():
    # q = 0: upper arm vertical, forearm horizontal; flange at x = 500 + 1025 + 290, z = 1045 + 1300 - 55.
    T = chain_transform(kuka_kr500(), "base", "flange", np.zeros(6))
    np.testing.assert_allclose(T[:3, 3], [1815.0, 0.0, 2290.0], atol=1e-9)
    np.testing.assert_allclose(T[:3, 2], [1.0, 0.0, 0.0], atol=1e-12)


def test_batch_equals_loop(rng):
    model = kuka_kr500_paper_truth()
    q = rng.uniform(-2, 2, size=(3, 4, 6))
    assert forward_kinematics(model, q).shape == (3, 4, 4, 4)
    assert_batch_equals_loop(lambda q: forward_kinematics(model, q), q, atol=1e-12)
    assert identification_jacobian(model, q).shape == (3, 4, 3, model.n_parameters)
    assert_batch_equals_loop(lambda q: identification_jacobian(model, q), q, atol=1e-12)


def test_chain_composition(rng):
    model = kuka_kr500_paper_truth()
    q = rng.uniform(-2, 2, size=(10, 6))
    T = forward_kinematics(model, q)
    composed = model.T_world_base @ chain_transform(model, "base", "flange", q) @ model.T_flange_tcp
    assert_poses_close(T, composed, mm=1e-9, rad=1e-9)
    assert_poses_close(forward_kinematics(model, q, "flange") @ model.T_flange_tcp, T, mm=1e-9, rad=1e-9)


def _central_difference(model, q, kind, h_len=1e-4, h_ang=1e-7):
    step = np.where([model.is_angular(n) for n in model.parameter_names], h_ang, h_len)
    T = lambda p: chain_transform(model, "world", "tcp", q, parameters=p)  # noqa: E731
    if kind == "position":
        return numerical_jacobian(lambda p: T(p)[..., :3, 3], model.parameters, step=step)
    return numerical_jacobian(T, model.parameters, step=step, difference=pose_difference)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["position", "pose"]))
def test_jacobian_matches_central_differences(seed, kind):
    model = kuka_kr500_paper_truth()
    q = np.random.default_rng(seed).uniform(-np.pi, np.pi, size=(4, 6))
    J = identification_jacobian(model, q, kind=kind)
    Jn = _central_difference(model, q, kind)
    scale = np.abs(Jn).max()
    np.testing.assert_allclose(J, Jn, atol=2e-6 * scale)


def test_jacobian_near_singular_configurations():
    model = kuka_kr500()
    q = np.array([[0.0, 0.3, -np.pi / 2 - np.arctan2(55, 1025), 0.0, 0.0, 0.0], [0.1, 0.2, 0.3, 1.0, 1e-9, -1.0]])
    np.testing.assert_allclose(identification_jacobian(model, q), _central_difference(model, q, "position"), atol=1e-4)


def test_joint_jacobian_matches_differences(rng):
    model = kuka_kr500_paper_truth()
    q = rng.uniform(-2, 2, size=6)
    _, J = joint_jacobian(model, q)
    assert_jacobian_matches(J[:3], lambda q: tcp_position(model, q), q, step=1e-7, atol=1e-4)


def test_pybotics_ur10_mdh_reference():
    path = dataset("pybotics", "ur10-joints-poses.csv")
    data = np.loadtxt(path, delimiter=",", comments="#")
    table = np.genfromtxt(dataset("pybotics", "pybotics_mdh_models.csv"), delimiter=",", comments="#", dtype=str)
    rows = table[table[:, 0] == "ur10"][:, 2:].astype(float)
    joints = [
        JointSpec("mdh", "revolute", {"alpha": al, "a": a, "theta": th, "d": d}, (-2 * np.pi, 2 * np.pi)) for al, a, th, d in rows
    ]
    model = KinematicModel.from_joints("ur10", joints)
    T = chain_transform(model, "base", "flange", np.deg2rad(data[:, :6]))
    np.testing.assert_allclose(T, data[:, 6:].reshape(-1, 4, 4), atol=1e-9)


def test_bad_joint_arrays():
    model = kuka_kr500()
    with pytest.raises(DataError, match=r"shape \(\.\.\., 6\)"):
        forward_kinematics(model, np.zeros(5))
    with pytest.raises(DataError, match="non-finite joint value at index 1"):
        forward_kinematics(model, [[0] * 6, [0, 0, np.nan, 0, 0, 0]])
    with pytest.raises(DataError, match="unknown frame"):
        forward_kinematics(model, np.zeros(6), frame="elbow")
    with pytest.raises(DataError, match="kind must be"):
        identification_jacobian(model, np.zeros(6), kind="orientation")
