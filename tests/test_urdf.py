"""URDF export: an independent parser (yourdfpy) reproduces the model's FK; ROS-Industrial names; limits; base-pose file."""

import io

import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.io.robot_info import MotionLimits
from aimmcal.io.urdf import (
    base_pose_document,
    load_base_pose,
    model_to_urdf,
    save_base_pose,
    save_urdf,
    urdf_chain_pose,
)
from aimmcal.kinematics import JointSpec, KinematicModel, forward_kinematics, kuka_kr500_paper_truth
from aimmcal.kinematics.fk import chain_transform

yourdfpy = pytest.importorskip("yourdfpy")


def parsed(text):
    return yourdfpy.URDF.load(io.StringIO(text), build_scene_graph=True, load_meshes=False)


def fk_by_yourdfpy(urdf, q, frame, model):
    """T_base_link_frame (mm) for each row of q (rad, mm), computed by yourdfpy (rad, m)."""
    out = []
    scale = np.array([1.0 if t == "revolute" else 1e-3 for t in model.joint_types])
    for row in np.atleast_2d(q) * scale:
        urdf.update_cfg(dict(zip(urdf.actuated_joint_names, row, strict=True)))
        T = urdf.get_transform(frame, "base_link").copy()
        T[:3, 3] *= 1000.0
        out.append(T)
    return np.array(out)


def mixed_model():
    joints = [
        JointSpec("mdh", "revolute", {"alpha": 0.3, "a": 100.0, "theta": 0.2, "d": 50.0}, (-3.0, 3.0)),
        JointSpec("dh", "prismatic", {"theta": 0.1, "d": 20.0, "a": 30.0, "alpha": -0.5}, (0.0, 500.0)),
        JointSpec("hayati", "revolute", {"theta": -0.4, "d": 10.0, "a": 300.0, "alpha": 1.2, "beta": 0.01}, (-2.0, 2.0)),
    ]
    return KinematicModel.from_joints("rpr", joints, base=(1, 2, 3, 0.1, 0.2, 0.3), tool=(5, 6, 7, 0.1, -0.2, 0.3))


@pytest.mark.parametrize("which", ["kr500", "mixed"])
def test_yourdfpy_reproduces_fk_to_1e_6_mm(rng, which):
    model = kuka_kr500_paper_truth() if which == "kr500" else mixed_model()
    lo, hi = model.joint_limits.T
    q = rng.uniform(lo, hi, size=(15, model.n_joints))
    urdf = parsed(model_to_urdf(model))
    assert urdf.base_link == "base_link" and {"base_link", "tool0", "tcp"} <= set(urdf.link_map)
    assert urdf.actuated_joint_names == [f"joint_{k}" for k in range(1, model.n_joints + 1)]
    for frame, ours in (("tcp", "tcp"), ("tool0", "flange")):
        expected = chain_transform(model, "base", ours, q)
        np.testing.assert_allclose(fk_by_yourdfpy(urdf, q, frame, model)[:, :3, 3], expected[:, :3, 3], rtol=0, atol=1e-6)
        np.testing.assert_allclose(fk_by_yourdfpy(urdf, q, frame, model)[:, :3, :3], expected[:, :3, :3], rtol=0, atol=1e-12)
    # and our own evaluator agrees (it is the one the CLI tests use)
    np.testing.assert_allclose(urdf_chain_pose(model_to_urdf(model), q), chain_transform(model, "base", "tcp", q), atol=1e-8)


def test_limits_carry_the_robot_files_effort_and_velocity():
    model = mixed_model()
    motion = MotionLimits(effort=[100.0, 2000.0, 50.0], velocity=[1.5, 250.0, 2.0])
    urdf = parsed(model_to_urdf(model, motion=motion))
    for k, name in enumerate(urdf.actuated_joint_names):
        lim = urdf.joint_map[name].limit
        scale = 1e-3 if k == 1 else 1.0
        assert lim.effort == pytest.approx(motion.effort[k]) and lim.velocity == pytest.approx(motion.velocity[k] * scale)
        assert (lim.lower, lim.upper) == pytest.approx(tuple(model.joint_limits[k] * scale))
    defaults = parsed(model_to_urdf(model))
    assert all(
        defaults.joint_map[n].limit.effort > 0 and defaults.joint_map[n].limit.velocity > 0 for n in defaults.actuated_joint_names
    )
    with pytest.raises(DataError, match="motion limits for 2 joints, the robot has 3"):
        model_to_urdf(model, motion=MotionLimits([1.0, 1.0], [1.0, 1.0]))
    with pytest.raises(DataError, match="effort limits must be finite and > 0"):
        MotionLimits([1.0, 0.0, 1.0], [1.0, 1.0, 1.0])


def test_base_pose_file_round_trip_and_world_fk(rng, tmp_path):
    model = kuka_kr500_paper_truth()
    save_urdf(model, tmp_path / "arm.urdf")
    save_base_pose(model, tmp_path / "base.yaml", parent="WS1")
    T = load_base_pose(tmp_path / "base.yaml")
    np.testing.assert_allclose(T, model.T_world_base, atol=1e-9)
    q = rng.uniform(-2, 2, (5, 6))
    text = (tmp_path / "arm.urdf").read_text()
    np.testing.assert_allclose(T @ urdf_chain_pose(text, q), forward_kinematics(model, q), atol=1e-6)
    doc = base_pose_document(model.T_world_base)
    # the URDF origin form is URDF's own convention: R = Rz(yaw) Ry(pitch) Rx(roll)
    r, p, y = doc["urdf_origin"]["rpy_rad"]
    c, s = np.cos, np.sin
    Rz = np.array([[c(y), -s(y), 0], [s(y), c(y), 0], [0, 0, 1]])
    Ry = np.array([[c(p), 0, s(p)], [0, 1, 0], [-s(p), 0, c(p)]])
    Rx = np.array([[1, 0, 0], [0, c(r), -s(r)], [0, s(r), c(r)]])
    np.testing.assert_allclose(Rz @ Ry @ Rx, model.T_world_base[:3, :3], atol=1e-12)
    x, yq, z, w = doc["quaternion_xyzw"]
    assert w**2 + x**2 + yq**2 + z**2 == pytest.approx(1.0)
    bad = tmp_path / "bad.yaml"
    bad.write_text((tmp_path / "base.yaml").read_text().replace("rpy: [", "rpy: [1.0, 0.0, 0.0] #", 1))
    with pytest.raises(DataError, match="bad.yaml: matrix and xyz/rpy disagree"):
        load_base_pose(bad)
    with pytest.raises(DataError, match="arm.urdf: cannot read the base-pose file"):
        load_base_pose(tmp_path / "arm.urdf")
    (tmp_path / "robot.yaml").write_text("format: aimmcal-robot/1\n")
    with pytest.raises(DataError, match="robot.yaml: not a base-pose file"):
        load_base_pose(tmp_path / "robot.yaml")
