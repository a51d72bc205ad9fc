import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.io.robot_file import load_robot, models_equal, save_robot
from aimmcal.kinematics import (
    JointSpec,
    KinematicModel,
    forward_kinematics,
    inverse_kinematics,
    kuka_kr500,
    kuka_kr500_paper_truth,
    sample_configurations,
    singular_margin,
)
from aimmcal.testing import assert_poses_close
from aimmcal.transforms import from_xyz_euler


def test_every_geometric_term_is_a_parameter():
    m = kuka_kr500()
    assert m.n_parameters == 6 + 6 * 5 + 3
    assert "joint4.beta" in m.parameter_names and m["joint4.beta"] == 0.0
    assert m["joint2.theta"] == pytest.approx(-np.pi / 2)
    assert m["base.rz"] == pytest.approx(np.deg2rad(35))


def test_model_is_immutable():
    m = kuka_kr500()
    with pytest.raises(ValueError, match="read-only"):
        m.parameters[0] = 1.0
    with pytest.raises(AttributeError):
        m.name = "x"  # type: ignore[misc]
    m2 = m.with_parameters({"joint1.d": 1050.0})
    assert m["joint1.d"] == 1045.0 and m2["joint1.d"] == 1050.0


def test_with_base_round_trip():
    m = kuka_kr500()
    T = from_xyz_euler([1, 2, 3], [0.1, -0.2, 0.3])
    assert_poses_close(m.with_base(T).T_world_base, T, mm=1e-12, rad=1e-12)


def test_unknown_parameter_name():
    with pytest.raises(DataError, match="unknown parameter 'joint7.d'"):
        kuka_kr500().with_parameters({"joint7.d": 1.0})


def test_robot_file_round_trip(tmp_path):
    m = kuka_kr500_paper_truth()
    path = tmp_path / "truth.yaml"
    save_robot(m, path)
    back = load_robot(path)
    assert models_equal(m, back, atol=1e-12)
    assert load_robot("kuka-kr500").name == "kuka-kr500"


def test_robot_file_units_and_conventions(tmp_path):
    text = """
format: aimmcal-robot/1
name: two-link
units: {length: m, angle: rad}
joints:
  - {convention: dh, theta: 0, d: 0.4, a: 0.5, alpha: 0, limits: [-3, 3]}
  - {convention: mdh, type: prismatic, theta: 0, d: 0.1, a: 0.2, alpha: 1.5707963267948966, limits: [0, 1]}
tool: {x: 0, y: 0, z: 0.1}
"""
    p = tmp_path / "r.yaml"
    p.write_text(text)
    m = load_robot(p)
    assert m.conventions == ("dh", "mdh") and m.joint_types == ("revolute", "prismatic")
    assert m["joint1.d"] == pytest.approx(400.0) and m["tool.z"] == pytest.approx(100.0)
    T = forward_kinematics(m, [0.0, 300.0])  # prismatic joint values are mm inside
    # joint 2 (mdh): Rx(90°) Tx(200) Rz(0) Tz(100 + 300) then tool z 100: z axis becomes -y.
    np.testing.assert_allclose(T[:3, 3], [700.0, -500.0, 400.0], atol=1e-9)


@pytest.mark.parametrize(
    "content, match",
    [
        ("joints: [\n  {theta: 0", r"malformed YAML"),
        ("joints: []", r"'joints' must be a non-empty list"),
        ("joints:\n  - {theta: 0, d: 1, a: 1, alpha: 0, limits: [-1, 1], gamma: 3}", r"joints\[0\]: unknown key"),
        ("joints:\n  - {theta: 0, d: 1, a: 1, limits: [-1, 1]}", r"joints\[0\]: missing parameter.*alpha"),
        ("joints:\n  - {theta: x, d: 1, a: 1, alpha: 0, limits: [-1, 1]}", r"joints\[0\].theta: expected a number"),
        ("joints:\n  - {theta: .nan, d: 1, a: 1, alpha: 0, limits: [-1, 1]}", r"finite"),
        ("joints:\n  - {theta: 0, d: 1, a: 1, alpha: 0, limits: [1, -1]}", r"lower 1 must be below"),
        ("joints:\n  - {convention: dh, beta: 1, theta: 0, d: 1, a: 1, alpha: 0, limits: [-1, 1]}", r"'beta' does not exist"),
        ("units: {length: inch}\njoints:\n  - {theta: 0, d: 1, a: 1, alpha: 0, limits: [-1, 1]}", r"units.length"),
        ("colour: red\njoints:\n  - {theta: 0, d: 1, a: 1, alpha: 0, limits: [-1, 1]}", r"unknown key.*colour"),
        ("!!python/object/apply:os.system ['echo hi']", r"malformed YAML"),
    ],
)
def test_robot_file_errors(tmp_path, content, match):
    p = tmp_path / "bad.yaml"
    p.write_text(content)
    with pytest.raises(DataError, match=match) as info:
        load_robot(p)
    assert str(p) in str(info.value)


def test_unknown_preset():
    with pytest.raises(DataError, match="no such robot file or preset"):
        load_robot("kuka-kr9000")


def test_inverse_kinematics_round_trip(rng):
    m = kuka_kr500_paper_truth()
    q = sample_configurations(m, 50, rng)
    T = forward_kinematics(m, q)
    res = inverse_kinematics(m, T, q + rng.normal(0, 0.05, q.shape))
    assert res.solved.all()
    assert_poses_close(forward_kinematics(m, res.q), T, mm=1e-6, rad=1e-6)
    far = T.copy()
    far[:, :3, 3] += 1e5
    res = inverse_kinematics(m, far[:3], q[:3], max_iterations=20)
    assert not res.solved.any()


def test_sampling_respects_limits_and_singularities(rng):
    m = kuka_kr500()
    q = sample_configurations(m, 100, rng)
    assert q.shape == (100, 6) and m.within_limits(q).all()
    assert (singular_margin(m, q) >= 0.05).all()
    with pytest.raises(DataError, match="passed the singularity"):
        sample_configurations(m, 5, rng, limits=np.zeros((6, 2)) + [0, 1e-9], max_draws=2)


def test_from_joints_errors():
    j = JointSpec("hayati", "revolute", {"theta": 0.0}, (-1.0, 1.0))
    with pytest.raises(DataError, match="unknown convention 'sdh'"):
        KinematicModel.from_joints("r", [JointSpec("sdh", "revolute", {}, (-1, 1))])
    with pytest.raises(DataError, match="base needs 6 values"):
        KinematicModel.from_joints("r", [j], base=(0, 0, 0))
    with pytest.raises(DataError, match="unknown parameter"):
        KinematicModel.from_joints("r", [JointSpec("dh", "revolute", {"beta": 0.0}, (-1, 1))])
