"""Converters of aimmcal.io.importers: exactness on synthetic arms and error paths (no shared data needed)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from aimmcal.errors import DataError
from aimmcal.io.importers import (
    check_joint_origins,
    frame_from_three_points,
    read_dh_csv,
    read_joint_position_tables,
    read_rokae_joint_targets,
    read_rokae_tracker_poses,
    read_smr_point_measurements,
    read_ur_joint_origins,
    rokae_measurements,
)
from aimmcal.kinematics import JointSpec, KinematicModel, forward_kinematics, tcp_position
from aimmcal.kinematics.conventions import (
    convert_convention,
    joint_axes,
    model_from_dh_table,
    model_from_joint_axes,
    model_from_joint_origins,
    ur_dh_rows,
)


def random_arm(rng, convention, *, parallel_pairs=(1, 2), tool6=True):
    """A 6R arm with random geometry; the listed joint pairs (0-based i, i+1) nearly parallel."""
    joints = []
    for j in range(6):
        alpha = rng.normal(0, 2e-3) if j in parallel_pairs else rng.choice([-1, 1]) * np.pi / 2 + rng.normal(0, 2e-3)
        v = {"theta": rng.normal(0, 0.2), "d": rng.normal(0, 200), "a": rng.normal(0, 300), "alpha": alpha}
        if convention == "hayati":
            v["beta"] = rng.normal(0, 2e-3) if j in parallel_pairs else 0.0
        joints.append(JointSpec(convention, "revolute", v, (-np.pi, np.pi)))
    base = (*rng.normal(0, 500, 3), *rng.normal(0, 0.3, 3))
    tool = (*rng.normal(0, 100, 3), *rng.normal(0, 0.5, 3)) if tool6 else tuple(rng.normal(0, 100, 3))
    return KinematicModel.from_joints(f"random-{convention}", joints, base=base, tool=tool)


@pytest.mark.parametrize("source", ["dh", "mdh", "hayati"])
@pytest.mark.parametrize("target", ["dh", "mdh", "hayati"])
def test_convert_convention_keeps_the_tcp_pose(source, target, rng):
    model = random_arm(rng, source)
    out = convert_convention(model, target)
    assert out.conventions == (target,) * 6
    q = rng.uniform(-np.pi, np.pi, (300, 6))
    T0, T1 = forward_kinematics(model, q), forward_kinematics(out, q)
    # DH/MDH need long common normals for the nearly parallel pairs: lengths grow to ~1e5 mm
    tol = 1e-9 if target == "hayati" else 1e-6
    assert np.abs(T0[..., :3, 3] - T1[..., :3, 3]).max() < tol
    assert np.abs(T0[..., :3, :3] - T1[..., :3, :3]).max() < 1e-10


def test_hayati_conversion_keeps_parameters_small_on_parallel_axes(rng):
    # a tilt of a nearly parallel axis about y (Hayati's beta) needs a far-away common normal in DH
    model = random_arm(rng, "hayati", parallel_pairs=(1, 2))
    dh = convert_convention(model, "dh")
    assert max(abs(dh[f"joint{j}.d"]) for j in (2, 3, 4)) > 1e4
    back = convert_convention(dh, "hayati")
    lengths = [abs(v) for n, v in back.as_dict().items() if n.split(".")[1] in ("d", "a") and n.startswith("joint")]
    assert max(lengths) < 2000.0
    q = rng.uniform(-np.pi, np.pi, (100, 6))
    assert np.abs(tcp_position(back, q) - tcp_position(model, q)).max() < 1e-6


def test_joint_axes_of_a_planar_arm():
    m = model_from_joint_axes([[0, 0, 0], [300, 0, 0]], [[0, 0, 1], [0, 0, 2]], tool=[200.0, 0, 0])
    points, dirs = joint_axes(m)
    np.testing.assert_allclose(dirs, [[0, 0, 1], [0, 0, 1]], atol=1e-15)
    np.testing.assert_allclose(points[1], [300, 0, 0], atol=1e-12)
    np.testing.assert_allclose(tcp_position(m, [np.pi / 2, -np.pi / 2]), [200.0, 300.0, 0.0], atol=1e-9)


def test_joint_origins_chain_equals_urdf_product(rng):
    origins = np.array([np.eye(4)] * 6)
    for k in range(6):
        origins[k, :3, :3] = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
        origins[k, :3, 3] = rng.normal(0, 200, 3)
    model = model_from_joint_origins(origins, tool=np.eye(4))
    q = rng.uniform(-np.pi, np.pi, (50, 6))
    T = np.broadcast_to(np.eye(4), (50, 4, 4))
    for k in range(6):
        Rz = np.zeros((50, 4, 4))
        Rz[:, :3, :3] = Rotation.from_euler("z", q[:, k, None]).as_matrix()
        Rz[:, 3, 3] = 1.0
        T = T @ origins[k] @ Rz
    assert np.abs(forward_kinematics(model, q) - T).max() < 1e-9


def test_model_from_dh_table_units_and_errors():
    rows = [{"theta": 0, "d": 0.1, "a": 0.2, "alpha": 90}]
    m = model_from_dh_table(rows, convention="mdh", degrees=True, length_scale=1000.0)
    assert (m["joint1.d"], m["joint1.a"]) == pytest.approx((100.0, 200.0))
    assert m["joint1.alpha"] == pytest.approx(np.pi / 2)
    with pytest.raises(DataError, match=r"DH table: row 2: missing \['alpha'\]"):
        model_from_dh_table(rows + [{"theta": 0, "d": 0, "a": 0}], convention="dh")
    with pytest.raises(DataError, match=r"row 1: missing \[\] / unknown \['beta'\]"):
        model_from_dh_table([{"theta": 0, "d": 0, "a": 0, "alpha": 0, "beta": 0}], convention="dh")
    with pytest.raises(DataError, match="row 1: d: not finite"):
        model_from_dh_table([{"theta": 0, "d": float("nan"), "a": 0, "alpha": 0}], convention="dh")
    with pytest.raises(DataError, match="unknown convention 'sdh'"):
        model_from_dh_table(rows, convention="sdh")


def test_ur_dh_rows_adds_deltas_and_checks_lengths():
    rows = ur_dh_rows([0, -0.6], [0.1, 0], [np.pi / 2, 0], delta={"delta_d": [0.001, 300.0]})
    assert rows[1]["d"] == pytest.approx(300000.0) and rows[0]["d"] == pytest.approx(101.0)
    with pytest.raises(DataError, match="delta_a has 1 values, expected 2"):
        ur_dh_rows([0, 0], [0, 0], [0, 0], delta={"delta_a": [0.0]})
    with pytest.raises(DataError, match=r"unknown delta keys \['id'\]"):
        ur_dh_rows([0, 0], [0, 0], [0, 0], delta={"id": "x"})


def test_read_dh_csv(tmp_path):
    f = tmp_path / "dh.csv"
    f.write_text(",alpha,a,d,theta_offset\nJoint_1,0,0,487,0\nJoint_2,-90,85,0,-90\n")
    assert read_dh_csv(f)[1] == {"theta": -90.0, "d": 0.0, "a": 85.0, "alpha": -90.0}
    f.write_text("alpha, a, d, theta\n0, 0, 487\n")
    with pytest.raises(DataError, match=r"dh.csv:2: 3 cells, header has 4"):
        read_dh_csv(f)
    f.write_text("alpha, a, d, theta\n0, 0, x, 0\n")
    with pytest.raises(DataError, match=r"dh.csv:2: d: not a number: 'x'"):
        read_dh_csv(f)
    f.write_text("alpha, a, length, theta\n")
    with pytest.raises(DataError, match=r"dh.csv:1: header must name"):
        read_dh_csv(f)
    with pytest.raises(DataError, match="file not found"):
        read_dh_csv(tmp_path / "missing.csv")


def test_read_ur_joint_origins_errors(tmp_path):
    f = tmp_path / "k.yaml"
    f.write_text("kinematics:\n  shoulder: {x: 0, y: 0, z: 0.1, roll: 0, pitch: 0}\n")
    with pytest.raises(DataError, match=r"kinematics.shoulder: missing key\(s\) \['yaw'\]"):
        read_ur_joint_origins(f)
    f.write_text("other: 1\n")
    with pytest.raises(DataError, match="no 'kinematics' mapping"):
        read_ur_joint_origins(f)
    f.write_text("kinematics: [\n")
    with pytest.raises(DataError, match="malformed YAML"):
        read_ur_joint_origins(f)


def test_check_joint_origins_flags_a_pi_flip():
    nominal = np.array([np.eye(4)] * 3)
    bad = nominal.copy()
    bad[1, :3, :3] = Rotation.from_euler("z", np.pi).as_matrix()
    check_joint_origins(nominal, nominal, names=("a", "b", "c"))
    with pytest.raises(DataError, match=r"x: b: origin rotation differs from nominal by 180.0 deg \(a π flip\)"):
        check_joint_origins(bad, nominal, names=("a", "b", "c"), source="x")
    far = nominal.copy()
    far[2, 0, 3] = 80.0
    with pytest.raises(DataError, match="c: origin translation differs from nominal by 80.0 mm"):
        check_joint_origins(far, nominal, names=("a", "b", "c"))


def test_rokae_readers(tmp_path):
    j = tmp_path / "joints.csv"
    j.write_text(
        "LOCAL VAR jointtarget j1 = j:{1,2,3,4,5,6\t\t ,0\t}\t{EJ 0,0,0,0,0,0}\n"
        "LOCAL VAR jointtarget j2 = j:{-1,-2,-3,-4,-5,-6,0}\n"
    )
    names, q = read_rokae_joint_targets(j)
    assert names == ["j1", "j2"]
    np.testing.assert_allclose(np.degrees(q[0]), [1, 2, 3, 4, 5, 6])
    t = tmp_path / "laser.csv"
    row = " 1 2 3 10 20 30 1.1 2.1 3.1 10 20 30 0.1 0.01"
    t.write_text(f"Motion1{row}\nMotion2{row}\n")
    data = rokae_measurements(j, t, orientation=True)
    np.testing.assert_allclose(data.p_world[1], [1.1, 2.1, 3.1])
    R = (
        Rotation.from_euler("z", 30, degrees=True)
        * Rotation.from_euler("y", 20, degrees=True)
        * Rotation.from_euler("x", 10, degrees=True)
    )
    np.testing.assert_allclose(data.R_world[0], R.as_matrix(), atol=1e-15)
    t.write_text(f"Motion1{row}\nMotion3{row}\n")
    with pytest.raises(DataError, match=r"laser.csv:2: row Motion3 is paired with joint target j2"):
        rokae_measurements(j, t)
    t.write_text(f"Motion1{row}\nMotion2 1 2\n")
    with pytest.raises(DataError, match=r"laser.csv:2: 3 cells, expected 15"):
        read_rokae_tracker_poses(t)
    j.write_text("LOCAL VAR jointtarget j1 = j:{1,2,3,4,5}\n")
    with pytest.raises(DataError, match=r"joints.csv:1: 5 joint values, expected at least 6"):
        read_rokae_joint_targets(j)
    j.write_text("VAR robtarget p1 = ...\n")
    with pytest.raises(DataError, match=r"joints.csv:1: expected 'LOCAL VAR jointtarget"):
        read_rokae_joint_targets(j)


def test_joint_position_tables(tmp_path):
    a, p = tmp_path / "a.txt", tmp_path / "p.txt"
    a.write_text("j1,j2\n10,20\n30,40\n")
    p.write_text("x,y,z,rx\n1,2,3,9\n4,5,6,9\n")
    data = read_joint_position_tables(a, p, n_joints=2)
    np.testing.assert_allclose(np.degrees(data.q[1]), [30, 40])
    p.write_text("x,y,z\n1,2,3\n")
    with pytest.raises(DataError, match="2 joint rows but 1 position rows"):
        read_joint_position_tables(a, p, n_joints=2)


def test_smr_point_measurements(tmp_path):
    a, p = tmp_path / "angles.txt", tmp_path / "poses.txt"
    a.write_text("0\t0\t90\t0\t0\t0\t3\n1, 2, 3, 4, 5, 6,1\n")
    p.write_text("1 2 3\n4,5,6\n")
    data, target = read_smr_point_measurements(a, p, joint_offset_deg=(0, 0, -90, 0, 0, 0))
    np.testing.assert_array_equal(target, [2, 0])
    np.testing.assert_allclose(data.q[0], 0.0, atol=1e-15)
    a.write_text("0 0 90 0 0 0 4\n1 2 3 4 5 6 1\n")
    with pytest.raises(DataError, match=r"angles.txt:1: SMR index must be an integer 1..3, got 4"):
        read_smr_point_measurements(a, p)


def test_frame_from_three_points():
    T = frame_from_three_points([1, 1, 0], [1, 3, 0], [-1, 1, 0])
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-15)
    np.testing.assert_allclose(T[:3, 3], [1, 1, 0])
    with pytest.raises(DataError, match="collinear"):
        frame_from_three_points([0, 0, 0], [1, 0, 0], [2, 0, 0])


def test_model_from_joint_axes_errors():
    with pytest.raises(DataError, match="joint axes: joint2: zero axis direction"):
        model_from_joint_axes([[0, 0, 0], [1, 0, 0]], [[0, 0, 1], [0, 0, 0]])
    with pytest.raises(DataError, match="must both be"):
        model_from_joint_axes([[0, 0, 0]], [[0, 0, 1], [0, 0, 1]])
    with pytest.raises(DataError, match="tool must be a point"):
        model_from_joint_axes([[0, 0, 0]], [[0, 0, 1]], tool=[1.0, 2.0])
