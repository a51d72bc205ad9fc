"""Program compensation: the library (compensation.py), the program files (io/programs.py) and ``aimmcal compensate``."""

import json

import numpy as np
import pytest

from aimmcal.cli import main
from aimmcal.compensation import compensate
from aimmcal.errors import DataError
from aimmcal.io.programs import krl_name, read_program
from aimmcal.kinematics import PRESETS, forward_kinematics, kuka_kr500, kuka_kr500_paper_truth
from aimmcal.kinematics._ik_analytic import boundary_sines, ideal_arm
from aimmcal.kinematics.controller import KR500_CONTROLLER, ControllerMapping, to_controller
from aimmcal.kinematics.ik import ik_branch, inverse_kinematics, solve_ik
from aimmcal.transforms import rot_x, rot_y, rot_z

NOMINAL, CALIBRATED = kuka_kr500(), kuka_kr500_paper_truth()


def _nominal_joints(rng, n, margin=0.1, elbow=0.05):
    """Nominal joints inside the limits, the elbow at least ``elbow`` (its sine) away from stretched
    (at the nominal arm's edge the calibrated arm, a little shorter, cannot follow)."""
    lo, hi = NOMINAL.joint_limits.T
    q = rng.uniform(lo + margin, hi - margin, size=(4 * n, 6))
    keep = np.abs(boundary_sines(ideal_arm(NOMINAL), q)[:, 0]) > elbow
    return q[keep][:n]


def test_axis_rows_reach_the_nominal_pose_on_the_calibrated_arm(rng):
    qn = _nominal_joints(rng, 200)
    c = compensate(CALIBRATED, NOMINAL, q_nominal=qn)
    want = forward_kinematics(NOMINAL, qn)  # the program's intent
    ok = c.solved
    assert ok.mean() >= 0.995
    got = forward_kinematics(CALIBRATED, c.q[ok])
    assert np.linalg.norm(got[:, :3, 3] - want[ok, :3, 3], axis=1).max() <= 1e-6
    assert c.residual_mm[ok].max() <= 1e-6 and c.residual_rad[ok].max() <= 1e-8
    # the compensated Cartesian target is the nominal model's pose at the compensated joints ...
    np.testing.assert_allclose(c.T_command[ok], forward_kinematics(NOMINAL, c.q[ok]), rtol=0, atol=1e-9)
    # ... and sent through the nominal IK it lands where the joints do
    assert np.nanmax(c.command_residual_mm[ok]) <= 1e-6
    # the program as written misses by what the calibrated model predicts at the nominal joints
    miss = np.linalg.norm(forward_kinematics(CALIBRATED, qn)[:, :3, 3] - want[:, :3, 3], axis=1)
    np.testing.assert_allclose(c.uncompensated_mm, miss, rtol=1e-12)
    assert 1.0 < miss.mean() < 50.0
    # the configuration is kept: small joint corrections (larger near a straight wrist or the wrist centre
    # near axis 1, where a small pose change needs a large joint move; see the next test)
    move = np.abs(c.q[ok] - qn[ok]).max(axis=1)
    assert np.median(move) < 0.01 and np.percentile(move, 90) < 0.05
    assert (c.branch[ok] == ik_branch(CALIBRATED, qn[ok])).mean() > 0.95


def test_axis_rows_at_a_nearly_singular_wrist_take_the_nearer_solution(rng):
    qn = _nominal_joints(rng, 40)
    qn[:, 4] = rng.uniform(-0.005, 0.005, 40)  # A5 within 0.3° of the straight wrist
    c = compensate(CALIBRATED, NOMINAL, q_nominal=qn)
    ok = c.solved
    assert ok.mean() >= 0.8
    # the arm joints barely move; q4 and q6 may turn far against each other (the nearly singular wrist
    # needs it), but their sum - the flange's turn about the straight wrist - stays
    d = c.q[ok] - qn[ok]
    assert np.abs(d[:, [0, 1, 2, 4]]).max() < 0.05
    assert np.abs(d[:, 3] + d[:, 5]).max() < 0.05
    # and it is the nearer of the two wrist branches' solutions
    other = solve_ik(CALIBRATED, c.desired[ok], q_start=qn[ok], branch=c.branch[ok] ^ 1)
    far = np.abs(other.q - qn[ok]).max(axis=1)  # 2π copies nearest the program's inside the limits
    assert other.solved.sum() > 10
    assert (np.abs(d).max(axis=1) <= far + 1e-9)[other.solved].all()


def test_axis_rows_at_the_stretched_elbow_are_really_unreachable(rng):
    # the calibrated forearm is shorter: at the nominal arm's edge no joints reach the pose, which the
    # old multi-start IK confirms independently (100 starts around the program's joints per row)
    lo, hi = NOMINAL.joint_limits.T
    q = rng.uniform(lo + 0.1, hi - 0.1, size=(2000, 6))
    edge = q[np.abs(boundary_sines(ideal_arm(NOMINAL), q)[:, 0]) < 0.005][:6]
    c = compensate(CALIBRATED, NOMINAL, q_nominal=edge)
    bad = c.unreachable_rows
    assert len(edge) == 6 and bad.size >= 2 and set(c.statuses[bad]) <= {"unreachable", "not_converged"}
    starts = edge[bad, None] + rng.normal(0.0, 0.3, (bad.size, 100, 6))
    brute = inverse_kinematics(
        CALIBRATED,
        np.broadcast_to(c.desired[bad, None], (bad.size, 100, 4, 4)),
        starts,
        tol_mm=1e-6,
        tol_rad=1e-8,
        max_iterations=200,
    )
    assert not brute.solved.any()
    assert (brute.position_error_mm.min(axis=1) > 1e-3).all()


def test_cartesian_rows_in_their_branch(rng):
    q = _nominal_joints(rng, 100)
    T = forward_kinematics(CALIBRATED, q)
    b = ik_branch(CALIBRATED, q)
    c = compensate(CALIBRATED, NOMINAL, T_desired=T, branch=b)
    ok = c.solved
    assert ok.mean() >= 0.99 and (c.branch == b).all()
    assert ik_branch(CALIBRATED, c.q[ok]).tolist() == b[ok].tolist()
    np.testing.assert_allclose(forward_kinematics(CALIBRATED, c.q[ok])[:, :3, 3], T[ok, :3, 3], rtol=0, atol=1e-6)
    assert (np.abs(np.angle(np.exp(1j * (c.q[ok] - q[ok])))).max(axis=1) < 1e-5).mean() >= 0.98


def test_unreachable_rows_are_reported_not_moved(rng):
    q = _nominal_joints(rng, 3)
    T = forward_kinematics(CALIBRATED, q)
    T[1, :3, 3] += [0.0, 0.0, 5000.0]
    c = compensate(CALIBRATED, NOMINAL, T_desired=T, branch=ik_branch(CALIBRATED, q))
    assert c.solved.tolist() == [True, False, True]
    assert c.statuses[1] == "unreachable" and c.unreachable_rows.tolist() == [1]
    assert np.isnan(c.q[1]).all() and np.isnan(c.T_command[1]).all() and np.isnan(c.command_residual_mm[1])
    assert c.message == "2 of 3 rows compensated; 1 unreachable"


def test_compensate_refuses_bad_arguments():
    T = forward_kinematics(NOMINAL, np.zeros(6))[None]
    with pytest.raises(DataError, match="either T_desired"):
        compensate(CALIBRATED, NOMINAL)
    with pytest.raises(DataError, match="either T_desired"):
        compensate(CALIBRATED, NOMINAL, T_desired=T, q_nominal=np.zeros((1, 6)))
    with pytest.raises(DataError, match="need a branch"):
        compensate(CALIBRATED, NOMINAL, T_desired=T)
    with pytest.raises(DataError, match="'four' has joints"):
        compensate(CALIBRATED, _four_joint_model(), q_nominal=np.zeros((1, 4)))


def _four_joint_model():
    from aimmcal.kinematics.model import JointSpec, KinematicModel

    spec = JointSpec("hayati", "revolute", {"a": 100.0}, (-np.pi, np.pi))
    return KinematicModel.from_joints("four", [spec] * 4)


# --- program files ----------------------------------------------------------------------------------------------


def _abc_matrix(a, b, c):
    """KUKA A-B-C, independently: R = Rz(A)·Ry(B)·Rx(C) (degrees)."""
    return rot_z(np.deg2rad(a))[:3, :3] @ rot_y(np.deg2rad(b))[:3, :3] @ rot_x(np.deg2rad(c))[:3, :3]


def test_read_cartesian_program(tmp_path, rng):
    rows = np.column_stack(
        [
            rng.uniform(-2000, 2000, (20, 3)),
            rng.uniform(-170, 170, (20, 1)),
            rng.uniform(-80, 80, (20, 1)),
            rng.uniform(-170, 170, (20, 1)),
        ]
    )
    p = tmp_path / "p.csv"
    text = (
        "# a program\nx_mm,y_mm,z_mm,a_deg,b_deg,c_deg,branch\n"
        + "\n".join(",".join(repr(float(v)) for v in r) + f",{i % 8}" for i, r in enumerate(rows))
        + "\n"
    )
    p.write_text(text)
    prog = read_program(p, NOMINAL, KR500_CONTROLLER)
    assert prog.kind == "pose" and prog.lines.tolist() == list(range(3, 23))
    assert prog.branch.tolist() == [i % 8 for i in range(20)]
    for i, r in enumerate(rows):
        np.testing.assert_allclose(prog.T_world_tcp[i, :3, :3], _abc_matrix(*r[3:]), rtol=0, atol=1e-12)
        np.testing.assert_allclose(prog.T_world_tcp[i, :3, 3], r[:3], rtol=0, atol=1e-9)


def test_read_axis_program_uses_the_controller_mapping(tmp_path):
    p = tmp_path / "a.csv"
    p.write_text("a1_deg,a2_deg,a3_deg,a4_deg,a5_deg,a6_deg\n0,-90,90,0,0,0\n\n10,-80,95,1,2,3\n")
    prog = read_program(p, NOMINAL, KR500_CONTROLLER)
    assert prog.kind == "axes" and prog.lines.tolist() == [2, 4]
    np.testing.assert_allclose(prog.q_nominal[0], 0.0, atol=1e-15)  # KUKA's home is q = 0 of the preset
    np.testing.assert_allclose(np.rad2deg(prog.q_nominal[1]), [10, 10, 5, 1, 2, 3], atol=1e-12)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", r"p\.csv: no header line"),
        ("x_mm,y_mm,z_mm,a_deg,b_deg\n1,2,3,4,5\n", r"p\.csv:1: header must be x_mm,y_mm,z_mm,a_deg,b_deg,c_deg\[,branch\]"),
        ("x_mm,y_mm,z_mm,a_deg,b_deg,c_deg\n1,2,3,4,5,6\n", r"p\.csv:1: Cartesian targets need a branch"),
        ("x_mm,y_mm,z_mm,a_deg,b_deg,c_deg,branch\n1,2,3,4,5,6,8\n", r"p\.csv:2: branch: expected an integer 0 … 7"),
        ("x_mm,y_mm,z_mm,a_deg,b_deg,c_deg,branch\n1,2,3,4,5,6,1.5\n", r"p\.csv:2: branch: expected an integer"),
        ("x_mm,y_mm,z_mm,a_deg,b_deg,c_deg,branch\n1,2,x,4,5,6,1\n", r"p\.csv:2: z_mm: expected a number, got 'x'"),
        ("x_mm,y_mm,z_mm,a_deg,b_deg,c_deg,branch\n1,2,3,4,5,6,1\n1,2,inf,4,5,6,1\n", r"p\.csv:3: z_mm: expected a finite"),
        ("a1_deg,a2_deg,a3_deg,a4_deg,a5_deg,a6_deg\n1,2,3\n", r"p\.csv:2: 3 cells, header has 6"),
        ("a1_deg,a2_deg,a3_deg,a4_deg,a5_deg,a6_deg\n1,2,3,4,5,4000\n", r"p\.csv:2: a6_deg: 4000 is out of range"),
        ("x_mm,y_mm,z_mm,a_deg,b_deg,c_deg,branch\n1e9,2,3,4,5,6,1\n", r"p\.csv:2: x_mm: 1e9 is out of range"),
        ("# only a comment\na1_deg,a2_deg,a3_deg,a4_deg,a5_deg,a6_deg\n", r"p\.csv: no data rows"),
    ],
)
def test_read_program_errors_name_file_and_line(tmp_path, text, match):
    p = tmp_path / "p.csv"
    p.write_text(text)
    with pytest.raises(DataError, match=match):
        read_program(p, NOMINAL, KR500_CONTROLLER)


def test_krl_name():
    assert krl_name("my program-1") == "my_program_1" and krl_name("1st") == "P1st" and len(krl_name("x" * 40)) == 24


# --- the command ------------------------------------------------------------------------------------------------


def _axis_program(path, rng, n=30):
    qn = _nominal_joints(rng, n)
    a = np.rad2deg(to_controller(KR500_CONTROLLER, qn))
    path.write_text(
        "# test program\na1_deg,a2_deg,a3_deg,a4_deg,a5_deg,a6_deg\n" + "\n".join(",".join(f"{v:.9f}" for v in r) for r in a) + "\n"
    )
    return qn


def test_cli_compensate_axis_program(tmp_path, rng, capsys):
    qn = _axis_program(tmp_path / "t.csv", rng)
    calibrated = tmp_path / "cal.yaml"
    from aimmcal.io.robot_info import load_robot_info, save_robot_with_info

    save_robot_with_info(CALIBRATED, load_robot_info("kuka-kr500"), calibrated)
    code = main(
        [
            "compensate",
            "--robot",
            str(calibrated),
            "--controller",
            "kuka-kr500",
            "--targets",
            str(tmp_path / "t.csv"),
            "--out",
            str(tmp_path / "c.csv"),
            "--krl",
            str(tmp_path / "c.src"),
            "--json",
            str(tmp_path / "c.json"),
        ]
    )
    assert code == 0
    doc = json.loads((tmp_path / "c.json").read_text())
    assert {"targets", "solved", "unreachable", "residual_max_mm"} <= set(doc)
    assert doc["targets"] == 30 and doc["solved"] + len(doc["unreachable"]) == 30 and doc["solved"] >= 29
    assert doc["residual_max_mm"] <= 1e-6
    lines = [x for x in (tmp_path / "c.csv").read_text().splitlines() if not x.startswith("#")]
    header = lines[0].split(",")
    assert header[:8] == ["line", "status", "q1_deg", "q2_deg", "q3_deg", "q4_deg", "q5_deg", "q6_deg"]
    assert {"a1_deg", "x_mm", "a_deg", "c_deg", "residual_mm", "uncompensated_mm"} <= set(header)
    assert [int(r.split(",")[0]) for r in lines[1:]] == list(range(3, 33))  # every row, in order
    rows = [dict(zip(header, r.split(","), strict=True)) for r in lines[1:]]
    ref = compensate(CALIBRATED, NOMINAL, q_nominal=qn)
    for i, r in enumerate(rows):
        if r["status"] == "solved":
            assert float(r["q2_deg"]) == pytest.approx(np.rad2deg(ref.q[i, 1]), abs=1e-8)
            assert float(r["a2_deg"]) == pytest.approx(np.rad2deg(ref.q[i, 1]) - 90.0, abs=1e-8)
    krl = (tmp_path / "c.src").read_text().splitlines()
    assert krl[0] == "DEF c( )" and krl[-1] == "END"
    assert sum(x.startswith("PTP {E6AXIS: A1 ") for x in krl) == doc["solved"]


def test_cli_compensate_bad_rows_exit_2_and_write_nothing(tmp_path, capsys):
    (tmp_path / "t.csv").write_text("a1_deg,a2_deg,a3_deg,a4_deg,a5_deg,a6_deg\n0,-90,90,0,0,0\n1,2,zz,4,5,6\n")
    code = main(
        [
            "compensate",
            "--robot",
            "kuka-kr500-paper-truth",
            "--controller",
            "kuka-kr500",
            "--targets",
            str(tmp_path / "t.csv"),
            "--out",
            str(tmp_path / "c.csv"),
            "--json",
            str(tmp_path / "c.json"),
        ]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert "t.csv:3: a3_deg: expected a number, got 'zz'" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv"]


def test_cli_krl_needs_kuka_axes(tmp_path, rng, capsys):
    m = PRESETS["ur10e"]()
    q = rng.uniform(-2, 2, (3, 6))
    (tmp_path / "t.csv").write_text(
        "q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n" + "\n".join(",".join(f"{v:.6f}" for v in np.rad2deg(r)) for r in q) + "\n"
    )
    code = main(
        [
            "compensate",
            "--robot",
            "ur10e",
            "--controller",
            "ur10e",
            "--targets",
            str(tmp_path / "t.csv"),
            "--out",
            str(tmp_path / "c.csv"),
            "--krl",
            str(tmp_path / "c.src"),
        ]
    )
    assert code == 2
    assert "--krl: KRL needs a 6-axis KUKA controller" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv"]
    assert m.n_joints == 6


def test_identity_mapping_has_no_axis_columns(tmp_path, rng):
    q = rng.uniform(-2, 2, (3, 6))
    (tmp_path / "t.csv").write_text(
        "q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n" + "\n".join(",".join(f"{v:.6f}" for v in np.rad2deg(r)) for r in q) + "\n"
    )
    assert (
        main(
            [
                "compensate",
                "--robot",
                "ur10e",
                "--controller",
                "ur10e",
                "--targets",
                str(tmp_path / "t.csv"),
                "--out",
                str(tmp_path / "c.csv"),
            ]
        )
        == 0
    )
    header = [x for x in (tmp_path / "c.csv").read_text().splitlines() if not x.startswith("#")][0].split(",")
    assert "a1_deg" not in header and header[2] == "q1_deg"
    assert ControllerMapping.identity(6).names[0] == "q1"


def test_cli_compensate_cartesian_program(tmp_path, rng, capsys):
    # targets the calibrated arm reaches in branch 0 (FK of joints in it), one far away; branch from --branch
    q = _nominal_joints(rng, 200)
    q = q[ik_branch(CALIBRATED, q) == 0][:5]
    T = forward_kinematics(CALIBRATED, q)
    from aimmcal.transforms import as_xyz_euler

    xyz, abc = as_xyz_euler(T, "ZYX", degrees=True)
    rows = np.column_stack([xyz, abc])
    rows[2, 0] += 1e5
    (tmp_path / "t.csv").write_text(
        "x_mm,y_mm,z_mm,a_deg,b_deg,c_deg\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in rows) + "\n"
    )
    args = [
        "compensate",
        "--robot",
        "kuka-kr500-paper-truth",
        "--controller",
        "kuka-kr500",
        "--targets",
        str(tmp_path / "t.csv"),
        "--out",
        str(tmp_path / "c.csv"),
        "--json",
        str(tmp_path / "c.json"),
    ]
    assert main(args) == 2  # no branch column and no --branch
    assert "t.csv:1: Cartesian targets need a branch" in capsys.readouterr().err
    assert main([*args, "--branch", "0"]) == 0
    assert "not compensated (left empty in" in capsys.readouterr().err
    doc = json.loads((tmp_path / "c.json").read_text())
    assert doc["unreachable"] == [3] and doc["unreachable_lines"] == [4] and doc["solved"] == 4
    lines = [x for x in (tmp_path / "c.csv").read_text().splitlines() if not x.startswith("#")]
    header = lines[0].split(",")
    table = [dict(zip(header, r.split(","), strict=True)) for r in lines[1:]]
    assert [r["status"] for r in table] == ["solved", "solved", "unreachable", "solved", "solved"]
    assert table[2]["q1_deg"] == "" and table[2]["x_mm"] == ""
    for i in (0, 1, 3, 4):
        r = table[i]
        qc = np.deg2rad([float(r[f"q{j}_deg"]) for j in range(1, 7)])
        # the drawing joints (one solution per branch), each at its 2π copy nearest 0
        np.testing.assert_allclose(np.angle(np.exp(1j * (qc - q[i]))), 0.0, atol=1e-8)
        assert (np.abs(qc) <= np.pi + 1e-9).all()
        Tn = forward_kinematics(NOMINAL, qc)  # the nominal controller's target, recomputed
        np.testing.assert_allclose([float(r[k]) for k in ("x_mm", "y_mm", "z_mm")], Tn[:3, 3], atol=2e-6)
        R = _abc_matrix(float(r["a_deg"]), float(r["b_deg"]), float(r["c_deg"]))
        np.testing.assert_allclose(R, Tn[:3, :3], atol=1e-7)
        assert float(r["residual_mm"]) <= 1e-6


def test_cli_compensate_a_ur_with_its_factory_calibration(tmp_path, rng):
    # the arm as UR calibrated it (preset + calibration.conf) against the nominal controller: the compensated
    # joints put the calibrated flange where the nominal one would be; the correction is of the conf's size
    from tests.conftest import dataset

    conf = dataset("ur_dual_robot_factory_calibration_match", "robot_119", "calibration.conf")
    from aimmcal.io.robot_file import load_robot

    nominal, calibrated = PRESETS["ur10e"](), load_robot("ur10e", str(conf))
    q = rng.uniform(-2.5, 2.5, (20, 6))
    q[:, 4] = rng.uniform(0.4, 2.6, 20) * rng.choice([-1, 1], 20)  # keep the wrist away from straight
    (tmp_path / "t.csv").write_text(
        "q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n" + "\n".join(",".join(f"{v:.9f}" for v in np.rad2deg(r)) for r in q) + "\n"
    )
    args = ["compensate", "--robot", "ur10e", "--controller", "ur10e", "--targets", str(tmp_path / "t.csv")]
    assert (
        main([*args, "--controller-calibration", str(conf), "--out", str(tmp_path / "c.csv"), "--json", str(tmp_path / "c.json")])
        == 0
    )
    doc = json.loads((tmp_path / "c.json").read_text())
    assert doc["solved"] == 20 and doc["residual_max_mm"] <= 1e-6
    lines = [x for x in (tmp_path / "c.csv").read_text().splitlines() if not x.startswith("#")]
    header = lines[0].split(",")
    qc = np.deg2rad([[float(v) for v in r.split(",")[2:8]] for r in lines[1:]])
    assert header[2:8] == [f"q{j}_deg" for j in range(1, 7)]
    # independent check: FK of the calibrated arm at the compensated joints = FK of the nominal at the program
    d = np.linalg.norm(forward_kinematics(calibrated, qc)[:, :3, 3] - forward_kinematics(nominal, q)[:, :3, 3], axis=1)
    assert d.max() < 1e-5
    moved = np.linalg.norm(forward_kinematics(calibrated, q)[:, :3, 3] - forward_kinematics(nominal, q)[:, :3, 3], axis=1)
    assert 0.5 < moved.mean() < 5.0  # the factory calibration moves the flange by mm (1.6-2.0 mm mean measured)
    # without the conf the arm is its nominal: nothing to compensate
    assert main([*args, "--out", str(tmp_path / "n.csv")]) == 0
    rows = [x for x in (tmp_path / "n.csv").read_text().splitlines() if not x.startswith("#")][1:]
    qn = np.deg2rad([[float(v) for v in r.split(",")[2:8]] for r in rows])
    assert np.allclose(qn, q, atol=1e-8)
