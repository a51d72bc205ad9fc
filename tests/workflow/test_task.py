"""Task poses of a workstation: in its task volume (the part's box, platform frame) or over the joint space."""

import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.kinematics.fk import tcp_position
from aimmcal.kinematics.presets import kuka_kr500
from aimmcal.kinematics.sampling import sample_configurations
from aimmcal.transforms import from_xyz_euler
from aimmcal.workflow.task import TASK_LIMIT_MARGIN_RAD, in_task_box, joint_space_configurations, task_configurations

BOX = np.array([[1300.0, -1500.0, 100.0], [2700.0, 1500.0, 1500.0]])


@pytest.fixture(scope="module")
def arm():
    return kuka_kr500().with_base(T_WORLD_BASE)


T_WORLD_BASE = from_xyz_euler(np.array([3497.934, 4302.207, 520.342]), np.array([0.0, 0.0, 35.0]), "XYZ", degrees=True)


def _platform(arm):
    T = T_WORLD_BASE.copy()  # a platform frame 400 mm behind and 520 mm below the base
    T[:3, 3] -= T[:3, :3] @ np.array([400.0, 0.0, 520.342])
    return T


def test_in_task_box_against_an_explicit_transform(rng):
    T = from_xyz_euler(np.array([100.0, -50.0, 20.0]), np.array([0.0, 0.0, 60.0]), "XYZ", degrees=True)
    local = rng.uniform(-500.0, 3000.0, (500, 3))
    world = local @ T[:3, :3].T + T[:3, 3]
    expect = np.all((local >= BOX[0]) & (local <= BOX[1]), axis=1)
    assert 0 < expect.sum() < 500
    np.testing.assert_array_equal(in_task_box(world, T, BOX), expect)


def test_task_configurations_lie_in_the_box_and_inside_the_limits(arm, rng):
    T = _platform(arm)
    q = task_configurations(arm, 40, rng, T_world_platform=T, box_platform=BOX)
    assert q.shape == (40, arm.n_joints)
    p = (tcp_position(arm, q) - T[:3, 3]) @ T[:3, :3]  # TCP in the platform frame, computed here
    assert ((p >= BOX[0]) & (p <= BOX[1])).all()
    lim = arm.joint_limits
    assert (q >= lim[:, 0] + TASK_LIMIT_MARGIN_RAD - 1e-12).all() and (q <= lim[:, 1] - TASK_LIMIT_MARGIN_RAD + 1e-12).all()
    # the box is a real restriction: most joint-space configurations leave it
    qj = joint_space_configurations(arm, 400, rng)
    assert in_task_box(tcp_position(arm, qj), T, BOX).mean() < 0.5


def test_without_a_box_the_joint_space_as_before(arm):
    a = task_configurations(arm, 25, np.random.default_rng(3), T_world_platform=np.eye(4), box_platform=None)
    lim = arm.joint_limits + TASK_LIMIT_MARGIN_RAD * np.array([1.0, -1.0])
    b = sample_configurations(arm, 25, np.random.default_rng(3), limits=lim)
    np.testing.assert_array_equal(a, b)


def test_a_box_out_of_reach_names_the_workstation(arm, rng):
    far = np.array([[20000.0, 0.0, 0.0], [21000.0, 100.0, 100.0]])
    with pytest.raises(DataError, match=r"WS7: task_volume: only 0 of 5 task poses found"):
        task_configurations(arm, 5, rng, T_world_platform=_platform(arm), box_platform=far, where="WS7: task_volume")


def test_run_refuses_an_unreachable_task_volume_before_any_work(tmp_path, capsys):
    from aimmcal.cli import main
    from aimmcal.workflow.workshop import default_workshop_dict, workshop_yaml

    d = default_workshop_dict()
    d["workstations"][1]["task_volume"] = {"min": [8000.0, 0.0, 0.0], "max": [9000.0, 500.0, 500.0]}
    ws = tmp_path / "far.yaml"
    ws.write_text(workshop_yaml(d))
    out = tmp_path / "out"
    assert main(["run", str(ws), "--no-db", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "far.yaml: workstation WS2: task_volume: only 0 of 1 task poses found" in err and "Traceback" not in err
    assert not out.exists()
