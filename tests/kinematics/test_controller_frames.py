"""KUKA KRL FRAME (A-B-C) and ABB RAPID pose (q1..q4) against scipy's Rotation, round trips, errors."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from aimmcal.errors import DataError
from aimmcal.io.controller_frames import (
    RapidLoad,
    abc_from_matrix,
    base_and_tool,
    krl_frame,
    krl_frame_text,
    krl_frames_text,
    matrix_from_abc,
    matrix_from_quaternion,
    parse_krl_frame,
    parse_krl_frames,
    parse_rapid_frames,
    parse_rapid_pose,
    quaternion_from_matrix,
    rapid_frames_text,
    rapid_pose,
    rapid_pose_text,
    rapid_tooldata_text,
    rapid_wobjdata_text,
    transform_from_krl,
    transform_from_rapid,
)
from aimmcal.kinematics.presets import PRESETS

N = 1000


@pytest.fixture
def frames():
    rng = np.random.default_rng(2101)
    R = Rotation.random(N, random_state=rng)
    T = np.zeros((N, 4, 4))
    T[:, :3, :3] = R.as_matrix()
    T[:, :3, 3] = rng.uniform(-3000, 3000, (N, 3))
    T[:, 3, 3] = 1
    return T, R


def test_kuka_abc_is_scipy_intrinsic_zyx(frames):
    T, R = frames
    abc = abc_from_matrix(T[:, :3, :3])
    ref = R.as_euler("ZYX", degrees=True)  # intrinsic: A about Z, then B about Y', C about X''
    np.testing.assert_allclose(abc, ref, atol=1e-9)
    np.testing.assert_allclose(matrix_from_abc(abc), R.as_matrix(), atol=1e-14)
    np.testing.assert_allclose(Rotation.from_euler("ZYX", abc, degrees=True).as_matrix(), T[:, :3, :3], atol=1e-14)
    assert (np.abs(abc[:, 1]) <= 90).all() and (abc[:, [0, 2]] > -180).all() and (abc[:, [0, 2]] <= 180).all()


def test_kuka_a_is_about_z_b_about_y_c_about_x():
    # A = 90: x -> y ; B = 90: x -> -z ; C = 90: y -> z (single rotations, by hand)
    np.testing.assert_allclose(matrix_from_abc([90, 0, 0]) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(matrix_from_abc([0, 90, 0]) @ [1, 0, 0], [0, 0, -1], atol=1e-15)
    np.testing.assert_allclose(matrix_from_abc([0, 0, 90]) @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    # order: A is applied last to a vector (outermost), C first
    R = matrix_from_abc([30, 20, 10])
    Rz, Ry, Rx = (Rotation.from_euler(a, v, degrees=True).as_matrix() for a, v in (("z", 30), ("y", 20), ("x", 10)))
    np.testing.assert_allclose(R, Rz @ Ry @ Rx, atol=1e-15)


def test_krl_round_trips(frames):
    T, _ = frames
    v = krl_frame(T)
    np.testing.assert_allclose(transform_from_krl(v), T, atol=1e-11)
    np.testing.assert_allclose(krl_frame(transform_from_krl(v)), v, atol=1e-9)
    err = max(np.abs(parse_krl_frame(krl_frame_text(t)) - t).max() for t in T[:100])
    assert err < 5e-7 * 1.01 + 1e-12  # 6 decimals: half a unit of 1e-6 mm on positions, ~1e-8 on rotations


@pytest.mark.parametrize("b", [90.0, -90.0])
def test_krl_gimbal_lock_sets_c_zero(b):
    R = Rotation.from_euler("ZYX", [40, b, 25], degrees=True).as_matrix()
    abc = abc_from_matrix(R)
    assert abc[1] == pytest.approx(b, abs=1e-6) and abc[2] == 0.0
    np.testing.assert_allclose(matrix_from_abc(abc), R, atol=1e-12)


def test_abb_quaternion_is_scipy_scalar_first(frames):
    T, R = frames
    q = quaternion_from_matrix(T[:, :3, :3])
    ref = R.as_quat()[:, [3, 0, 1, 2]]  # scipy: scalar last
    ref *= np.where(ref[:, :1] < 0, -1, 1)
    np.testing.assert_allclose(q, ref, atol=1e-14)
    assert (q[:, 0] >= 0).all()
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1, atol=1e-15)
    np.testing.assert_allclose(matrix_from_quaternion(q), R.as_matrix(), atol=1e-14)


def test_abb_quaternion_of_half_turns_is_stable():
    """Traces near -1 (180° turns): the pivot keeps full precision."""
    for axis in np.eye(3):
        R = Rotation.from_rotvec(np.pi * axis).as_matrix()
        q = quaternion_from_matrix(R)
        np.testing.assert_allclose(np.abs(q[1:]), np.abs(axis), atol=1e-15)
        np.testing.assert_allclose(matrix_from_quaternion(q), R, atol=1e-15)


def test_rapid_round_trips(frames):
    T, _ = frames
    t, q = rapid_pose(T)
    np.testing.assert_allclose(transform_from_rapid(t, q), T, atol=1e-11)
    err = max(np.abs(parse_rapid_pose(rapid_pose_text(x)) - x).max() for x in T[:100])
    assert err < 5e-7 * 1.01  # positions at 6 decimals; quaternions at 9 decimals give ~1e-9 on rotations


def test_krl_file_text_and_parse():
    model = PRESETS["kuka-kr500"]()
    T_bw, T_ft = base_and_tool(model)
    text = krl_frames_text(bases={3: T_bw}, tools={1: T_ft}, comment="robot kr500\nsecond line")
    assert text.startswith("; robot kr500\n; second line\n")
    assert "BASE_DATA[3]={X " in text and "TOOL_DATA[1]={X " in text
    back = parse_krl_frames(text)
    np.testing.assert_allclose(back["BASE_DATA"][3], T_bw, atol=1e-6)
    np.testing.assert_allclose(back["TOOL_DATA"][1], T_ft, atol=1e-6)
    np.testing.assert_allclose(back["BASE_DATA"][3] @ model.T_world_base, np.eye(4), atol=1e-6)
    # at least 6 decimals on every value
    for value in text.split("BASE_DATA[3]=")[1].split("\n")[0].strip("{}").split(","):
        assert len(value.split(" ")[1].split(".")[1]) >= 6


def test_rapid_file_text_and_parse():
    rng = np.random.default_rng(4)
    T1 = transform_from_krl([100, -20, 5, 10, 20, 30])
    T2 = transform_from_rapid(rng.uniform(-500, 500, 3), Rotation.random(random_state=rng).as_quat()[[3, 0, 1, 2]])
    text = rapid_frames_text(wobjs={"wobj_cell1": T1}, tools={"tool_cal": T2})
    assert 'PERS wobjdata wobj_cell1 := [FALSE,TRUE,"",[[' in text
    assert "PERS tooldata tool_cal := [TRUE,[[" in text and "placeholder" in text
    back = parse_rapid_frames(text)
    np.testing.assert_allclose(back["wobjdata"]["wobj_cell1"], T1, atol=1e-6)
    np.testing.assert_allclose(back["tooldata"]["tool_cal"], T2, atol=1e-6)
    loaded = rapid_tooldata_text("t", T2, RapidLoad(2.5, (0, 0, 80), (1, 0, 0, 0), (0, 0, 0)))
    assert loaded.endswith(",[2.5,[0.000000,0.000000,80.000000],[1,0,0,0],0,0,0]];")


# ------------------------------------------------------------------------------------ errors
@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("X 1, Y 2", "expected a FRAME"),
        ("{X 1,Y 2,Z 3,A 0,B 0}", r"component\(s\) C missing"),
        ("{X 1,Y 2,Z 3,A 0,B 0,C 0,X 4}", "component X given twice"),
        ("{X 1,Y 2,Z 3,A 0,B zero,C 0}", "expected '<X|Y|Z|A|B|C> <number>'"),
        ("{X 1,Y 2,Z 3,A 0,B 0,S 6}", "expected '<X|Y|Z|A|B|C> <number>'"),
    ],
)
def test_krl_parse_errors(text, match):
    with pytest.raises(DataError, match=match):
        parse_krl_frame(text, "base.dat")


def test_krl_errors():
    with pytest.raises(DataError, match="base.dat:2: BASE_DATA\\[1\\] given twice"):
        parse_krl_frames("BASE_DATA[1]={X 0,Y 0,Z 0,A 0,B 0,C 0}\nBASE_DATA[1]={X 0,Y 0,Z 0,A 0,B 0,C 0}", "base.dat")
    with pytest.raises(DataError, match="base.dat:1: TOOL_DATA\\[2\\]: component"):
        parse_krl_frames("TOOL_DATA[2]={X 0,Y 0,Z 0,A 0,B 0}", "base.dat")
    with pytest.raises(DataError, match="BASE_DATA: index must be an integer 1..128"):
        krl_frames_text(bases={0: np.eye(4)}, tools={})
    with pytest.raises(DataError, match="expected finite X, Y, Z, A, B, C"):
        transform_from_krl([0, 0, 0, np.nan, 0, 0])
    with pytest.raises(DataError, match="expected one 4x4 transform"):
        krl_frame_text(np.stack([np.eye(4)] * 2))
    bad = np.eye(4)
    bad[0, 0] = 2
    with pytest.raises(DataError, match="not orthonormal"):
        krl_frame(bad)


def test_rapid_errors():
    with pytest.raises(DataError, match="r.mod: expected a pose"):
        parse_rapid_pose("[[1,2,3],[1,0,0]]", "r.mod")
    with pytest.raises(DataError, match="quaternion is not normalised"):
        parse_rapid_pose("[[1,2,3],[1,0,0,0.01]]", "r.mod")
    with pytest.raises(DataError, match="expected finite q1..q4"):
        matrix_from_quaternion([1, 0, 0])
    with pytest.raises(DataError, match="not a RAPID identifier"):
        rapid_wobjdata_text("1cell", np.eye(4))
    with pytest.raises(DataError, match="r.mod:1: w: the object frame"):
        parse_rapid_frames('PERS wobjdata w := [FALSE,TRUE,"",[[0,0,0],[1,0,0,0]],[[5,0,0],[1,0,0,0]]];', "r.mod")
    with pytest.raises(DataError, match="r.mod:2: tooldata t given twice"):
        parse_rapid_frames(
            "PERS tooldata t := [TRUE,[[0,0,1],[1,0,0,0]],[1,[0,0,1],[1,0,0,0],0,0,0]];\n"
            "PERS tooldata t := [TRUE,[[0,0,1],[1,0,0,0]],[1,[0,0,1],[1,0,0,0],0,0,0]];",
            "r.mod",
        )
    with pytest.raises(DataError, match="r.mod:1: t: expected a pose"):
        parse_rapid_frames("PERS tooldata t := [TRUE,[[0,0,1]]];", "r.mod")
