import numpy as np
import pytest

from aimmcal.errors import IdentificationError
from aimmcal.identification.data import Measurements
from aimmcal.identification.pose import identify_pose
from aimmcal.kinematics import JointSpec, KinematicModel, forward_kinematics, kuka_kr500, sample_configurations, tcp_position


def _six_dof(model, tool):
    joints = [model.joint_spec(j) for j in range(model.n_joints)]
    return KinematicModel.from_joints(model.name, joints, base=[model[n] for n in model.base_parameter_names], tool=tool)


@pytest.fixture(scope="module")
def models():
    nominal = _six_dof(kuka_kr500(), (150.0, 120.0, 200.0, 0.0, 0.0, 0.0))
    rng = np.random.default_rng(3)
    delta = {
        n: nominal[n] + (rng.normal(0, 0.002) if nominal.is_angular(n) else rng.normal(0, 0.5)) for n in nominal.parameter_names
    }
    return nominal, nominal.with_parameters(delta)


def test_pose_identification_recovers_pose_accuracy(models, rng):
    nominal, truth = models
    q = sample_configurations(nominal, 40, rng)
    T = forward_kinematics(truth, q)
    noise = 1e-4
    from scipy.spatial.transform import Rotation

    R = (Rotation.from_rotvec(rng.normal(0, noise, (40, 3))) * Rotation.from_matrix(T[:, :3, :3])).as_matrix()
    data = Measurements(q, T[:, :3, 3] + rng.normal(0, 0.02, (40, 3)), R_world=R, sigma_mm=np.full(40, 0.02))
    res = identify_pose(nominal, data, orientation_sigma_rad=noise)
    assert res.rank == 30  # 4R + 2P + 6 (Everett): the tool orientation trades with the last link
    qv = sample_configurations(nominal, 50, rng)
    Tv, Tc = forward_kinematics(truth, qv), forward_kinematics(res.model, qv)
    assert np.linalg.norm(Tv[:, :3, 3] - Tc[:, :3, 3], axis=1).mean() < 0.05
    ang = Rotation.from_matrix(Tv[:, :3, :3] @ np.swapaxes(Tc[:, :3, :3], 1, 2)).magnitude()
    assert ang.mean() < 5 * noise
    assert 0.5 < res.variance_factor < 1.6


def test_pose_identification_errors(models, rng):
    nominal, truth = models
    q = sample_configurations(nominal, 10, rng)
    with pytest.raises(IdentificationError, match="needs measured orientations"):
        identify_pose(nominal, Measurements(q, tcp_position(truth, q)), orientation_sigma_rad=1e-4)
    T = forward_kinematics(truth, q)
    with pytest.raises(IdentificationError, match="needs a 6-DoF tool"):
        identify_pose(kuka_kr500(), Measurements(q, T[:, :3, 3], R_world=T[:, :3, :3]), orientation_sigma_rad=1e-4)
    with pytest.raises(IdentificationError, match="orientation_sigma_rad must be finite"):
        identify_pose(nominal, Measurements(q, T[:, :3, 3], R_world=T[:, :3, :3]), orientation_sigma_rad=0.0)
    with pytest.raises(IdentificationError, match="usable poses"):
        identify_pose(nominal, Measurements(q[:4], T[:4, :3, 3], R_world=T[:4, :3, :3]), orientation_sigma_rad=1e-4)


def test_six_dof_tool_model_matches_the_point_tool_model(models, rng):
    """Rebuilding the arm from its joint specs with a zero tool rotation keeps its TCP positions."""
    nominal, _ = models
    point_tool = kuka_kr500()
    q = rng.uniform(-2, 2, (20, 6))
    np.testing.assert_allclose(tcp_position(nominal, q), tcp_position(point_tool, q), atol=1e-9)
    assert isinstance(nominal.joint_spec(0), JointSpec) and nominal.n_tool_elements == 6
