"""Robot-file keys tools:, load:, compliance_urad_per_Nm:; the CSV target column; URDF notes; calibrate --compliance."""

import json
import re

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from aimmcal.cli import main
from aimmcal.errors import DataError
from aimmcal.identification.data import Measurements
from aimmcal.io.measurements import read_measurements, write_measurements
from aimmcal.io.robot_file import load_robot, models_equal, robot_to_dict, save_robot
from aimmcal.io.urdf import model_to_urdf, urdf_chain_pose, urdf_omissions
from aimmcal.io.yaml_io import dump_yaml
from aimmcal.kinematics import kuka_kr500, kuka_kr500_paper_truth, sample_configurations, tcp_position
from aimmcal.kinematics.compliance import LoadModel

TARGETS = {"smr1": (150.0, 120.0, 200.0), "smr2": (-80.0, 60.0, 150.0), "smr3": (20.0, -140.0, 90.0)}


def rich_model():
    load = LoadModel(
        payload_kg=250.0,
        payload_com_mm=(10.0, -5.0, 120.0),
        link_masses_kg=[0, 400, 250, 60, 30, 10],
        link_com_mm=[[0, 0, 0], [-600, 0, 50], [0, -20, 0], [0, 200, 0], [10, 0, 0], [0, 0, -40]],
        gravity_world=(0.0, 0.1, -1.0),
    )
    return kuka_kr500().with_targets(TARGETS).with_load(load).with_parameters({"joint2.c": 1.2345678e-7, "joint3.c": -3.3e-8})


def test_robot_file_round_trip_with_targets_load_and_compliance(tmp_path, rng):
    m = rich_model()
    save_robot(m, tmp_path / "r.yaml")
    text = (tmp_path / "r.yaml").read_text(encoding="utf-8")
    assert "compliances in µrad/(N·m)" in text.splitlines()[0]
    back = load_robot(tmp_path / "r.yaml")
    assert models_equal(back, m) and back.targets == m.targets
    np.testing.assert_allclose(back.compliance_vector(), m.compliance_vector(), rtol=1e-15, atol=0)
    for attr in ("payload_com_mm", "link_masses_kg", "link_com_mm", "gravity_world", "reference"):
        np.testing.assert_allclose(getattr(back.load, attr), getattr(m.load, attr), rtol=1e-15, atol=1e-12)
    q = sample_configurations(m, 20, rng)
    for t in ("", "smr2"):
        np.testing.assert_allclose(tcp_position(back, q, target=[t] * 20), tcp_position(m, q, target=[t] * 20), rtol=0, atol=1e-9)
    save_robot(back, tmp_path / "r2.yaml")
    assert (tmp_path / "r2.yaml").read_text(encoding="utf-8") == text
    # a rigid, single-tool model writes none of the new keys
    assert not {"tools", "load", "compliance_urad_per_Nm"} & set(robot_to_dict(kuka_kr500()))


def test_compliance_alone_means_the_unit_load(tmp_path):
    d = robot_to_dict(kuka_kr500())
    d["compliance_urad_per_Nm"] = {"joint2": 160.8, "joint3": 66.2}
    (tmp_path / "r.yaml").write_text(yaml.safe_dump(d))
    m = load_robot(tmp_path / "r.yaml")
    assert m.load.is_unit_load and m["joint2.c"] == pytest.approx(160.8e-6) and m["joint3.c"] == pytest.approx(66.2e-6)
    assert "load" not in robot_to_dict(m) and robot_to_dict(m)["compliance_urad_per_Nm"]["joint2"] == pytest.approx(160.8)


@pytest.mark.parametrize(
    ("patch", "match"),
    [
        ({"tools": {"a b": {"x": 1}}}, r"tools.a b: target id must be a non-empty word"),
        ({"tools": {"A": {"x": 1, "w": 2}}}, r"tools.A: unknown key\(s\) \['w'\]"),
        ({"tools": {"A": {"x": "one"}}}, r"tools.A.x"),
        ({"load": {"mass": 3}}, r"load: unknown key\(s\) \['mass'\]"),
        ({"load": {"payload_kg": -2}}, r"payload mass must be finite and >= 0"),
        ({"load": {"payload_com_mm": [1, 2]}}, r"load.payload_com_mm: expected \[x, y, z\]"),
        ({"load": {"links": [{"mass_kg": 1}]}}, r"load.links: 'links' must be a list of 6 entries"),
        ({"load": {"links": [{"mass_kg": 1, "size": 2}] * 6}}, r"load.links\[0\]: unknown key\(s\) \['size'\]"),
        ({"compliance_urad_per_Nm": {"joint7": 1.0}}, r"compliance_urad_per_Nm.joint7: expected joint1 … joint6"),
        ({"compliance_urad_per_Nm": {"j2": 1.0}}, r"expected joint1 … joint6, got 'j2'"),
        ({"compliance_urad_per_Nm": {"joint2": "stiff"}}, r"compliance_urad_per_Nm.joint2"),
    ],
)
def test_robot_file_errors(tmp_path, patch, match):
    d = robot_to_dict(kuka_kr500())
    d.update(patch)
    # dump_yaml: a patch sharing one list twice must not become an anchor/alias (the reader refuses those)
    (tmp_path / "r.yaml").write_text(dump_yaml(d), encoding="utf-8")
    with pytest.raises(DataError, match=match):
        load_robot(tmp_path / "r.yaml")


@pytest.mark.filterwarnings("ignore:Gimbal lock detected")  # the KR500 has 90° joint origins
def test_urdf_cannot_carry_compliance_or_targets(rng):
    m = rich_model()
    lines = urdf_omissions(m)
    assert len(lines) == 2 and "joint2.c = 1.23457e-07 rad/(N·m)" in lines[0] and "smr1, smr2, smr3" in lines[1]
    text = model_to_urdf(m)
    assert text.count("<!-- not carried by URDF:") == 2
    rigid = m.with_load(None)
    q = sample_configurations(m, 5, rng)
    # the URDF's arm starts at base_link (its world pose is the separate base-pose file)
    np.testing.assert_allclose((rigid.T_world_base @ urdf_chain_pose(text, q))[:, :3, 3], tcp_position(rigid, q), atol=1e-6)
    assert urdf_omissions(kuka_kr500().with_load(LoadModel())) == []  # zero compliance: nothing is lost


def _target_csv(tmp_path, n=60, seed=2, noise=0.01):
    rng = np.random.default_rng(seed)
    nominal = kuka_kr500().with_targets(TARGETS)
    truth = (
        kuka_kr500_paper_truth()
        .with_targets(TARGETS)
        .with_load(LoadModel(), reference=nominal)
        .with_parameters({"joint2.c": 2e-5, "joint3.c": 4e-5})
    )
    q = sample_configurations(nominal, n, rng)
    target = np.array(list(TARGETS) * n)[:n]
    p = tcp_position(truth, q, target=target) + rng.normal(0.0, noise, (n, 3))
    save_robot(nominal, tmp_path / "robot.yaml")
    write_measurements(tmp_path / "m.csv", nominal, Measurements(q, p, target=target))
    return nominal, tmp_path / "robot.yaml", tmp_path / "m.csv"


def test_csv_target_column_round_trip(tmp_path):
    nominal, _, csv = _target_csv(tmp_path, n=9)
    mf = read_measurements(csv, nominal)
    assert mf.measurements.target.tolist() == ["smr1", "smr2", "smr3"] * 3
    assert mf.measurements.subset([1, 4]).target.tolist() == ["smr2", "smr2"]
    lines = csv.read_text().splitlines()
    assert lines[1].endswith(",target")
    # an empty cell is the TCP
    lines[2] = lines[2].rsplit(",", 1)[0] + ","
    csv.write_text("\n".join(lines) + "\n")
    assert read_measurements(csv, nominal).measurements.target[0] == ""
    # without the column: no targets, as before
    plain = tmp_path / "plain.csv"
    plain.write_text("\n".join(ln.rsplit(",", 1)[0] for ln in lines[1:]) + "\n")
    assert read_measurements(plain, nominal).measurements.target is None


def test_csv_unknown_target_names_file_and_line(tmp_path):
    nominal, _, csv = _target_csv(tmp_path, n=5)
    lines = csv.read_text().splitlines()
    lines[4] = lines[4].rsplit(",", 1)[0] + ",smr9"
    csv.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=re.escape(f"{csv}:5: unknown target 'smr9' (targets of kuka-kr500: smr1, smr2, smr3)")):
        read_measurements(csv, nominal)
    with pytest.raises(DataError, match=re.escape(f"{csv}:3: unknown target 'smr1'") + ".*no 'tools:'"):
        read_measurements(csv, kuka_kr500())


def run(args, capsys):
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ("2,x", r"--compliance: expected joint numbers separated by commas, e.g. 2,3; got '2,x'"),
        ("", r"--compliance: expected joint numbers"),
        ("2;3", r"--compliance: expected joint numbers"),
        ("0", r"--compliance: joint 0 does not exist \(robot 'kuka-kr500' has joints 1..6\)"),
        ("2,7", r"--compliance: joint 7 does not exist"),
        ("3,3", r"--compliance: joint 3 given twice"),
    ],
)
def test_calibrate_compliance_option_errors(tmp_path, capsys, value, match):
    _, robot, csv = _target_csv(tmp_path, n=30)
    code, out, err = run(
        ["calibrate", "--robot", str(robot), "--data", str(csv), "--compliance", value, "--json", str(tmp_path / "x.json")], capsys
    )
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err and re.search(match, lines[0]), err
    assert not (tmp_path / "x.json").exists()


def test_calibrate_compliance_refuses_a_prismatic_joint(tmp_path, capsys):
    d = robot_to_dict(kuka_kr500())
    d["joints"][2] = {"type": "prismatic", "theta": 0, "d": 0, "a": 55, "alpha": -90, "limits": [0, 300]}
    (tmp_path / "p.yaml").write_text(yaml.safe_dump(d))
    _, _, csv = _target_csv(tmp_path, n=5)
    code, _, err = run(["calibrate", "--robot", str(tmp_path / "p.yaml"), "--data", str(csv), "--compliance", "3"], capsys)
    assert code == 2 and err.strip() == "aimmcal: error: --compliance: joint 3 is prismatic: only revolute joints have a compliance"


def test_calibrate_with_targets_and_compliance(tmp_path, capsys):
    _, robot, csv = _target_csv(tmp_path)
    j = tmp_path / "c.json"
    code, out, err = run(
        [
            "calibrate",
            "--robot",
            str(robot),
            "--data",
            str(csv),
            "--compliance",
            "2,3",
            "--json",
            str(j),
            "--out",
            str(tmp_path / "o"),
        ],
        capsys,
    )
    assert code == 0, err
    doc = json.loads(j.read_text())
    comp = doc["compliance"]
    assert comp["units"] == "rad/(N*m)" and comp["joints"] == [2, 3] and comp["free"] == ["joint2.c", "joint3.c"]
    assert comp["values"]["joint2.c"] == pytest.approx(2e-5, rel=0.1)
    assert comp["values"]["joint3.c"] == pytest.approx(4e-5, rel=0.1)
    assert 0 < comp["std"]["joint2.c"] < 2e-6 and comp["fixed_reasons"]["joint1.c"].startswith("joint compliance")
    assert set(doc["targets"]) == set(TARGETS)
    assert doc["after"]["mean_mm"] < 0.05 and doc["n_parameters"] == 54
    rows = {r["name"]: r for r in doc["parameters"]}
    assert rows["joint2.c"]["unit"] == "µrad/(N·m)" and rows["joint2.c"]["estimate"] == pytest.approx(20.0, rel=0.1)
    assert "calibrated_robot.urdf cannot carry the joint compliance" in out
    again = load_robot(tmp_path / "o" / "calibrated_robot.yaml")
    assert again["joint2.c"] == pytest.approx(comp["values"]["joint2.c"], rel=1e-12) and again.targets == tuple(TARGETS)
    geometric = tmp_path / "g.json"
    assert run(["calibrate", "--robot", str(robot), "--data", str(csv), "--json", str(geometric)], capsys)[0] == 0
    g = json.loads(geometric.read_text())
    assert "compliance" not in g and g["after"]["mean_mm"] > 3 * doc["after"]["mean_mm"]


def test_simulate_from_a_compliant_truth_then_calibrate(tmp_path, capsys):
    """simulate --truth FILE with compliance_urad_per_Nm; calibrate --compliance recovers what the rigid fit cannot."""
    d = robot_to_dict(kuka_kr500_paper_truth())
    d["compliance_urad_per_Nm"] = {"joint2": 40.0, "joint3": 60.0}  # unit load at the TCP: ~1 mm
    (tmp_path / "truth.yaml").write_text(yaml.safe_dump(d))
    csv = tmp_path / "s.csv"
    assert (
        run(
            [
                "simulate",
                "--robot",
                "kuka-kr500",
                "--truth",
                str(tmp_path / "truth.yaml"),
                "--poses",
                "60",
                "--validation",
                "40",
                "--noise-mm",
                "0.005",
                "--seed",
                "4",
                "--out",
                str(csv),
            ],
            capsys,
        )[0]
        == 0
    )
    docs = {}
    for name, extra in (("rigid", []), ("compliant", ["--compliance", "2,3"])):
        j = tmp_path / f"{name}.json"
        code, _, err = run(["calibrate", "--robot", "kuka-kr500", "--data", str(csv), "--json", str(j), *extra], capsys)
        assert code == 0, err
        docs[name] = json.loads(j.read_text())
    comp = docs["compliant"]["compliance"]["values"]
    # the truth's τ comes from its own (paper-truth) geometry, the fit's from the nominal: close, not equal
    assert comp["joint2.c"] == pytest.approx(40e-6, rel=0.02) and comp["joint3.c"] == pytest.approx(60e-6, rel=0.02)
    # measured: rigid 1.13 mm, compliant 0.0093 mm (noise 0.005 mm); c = 40.07, 59.79 µrad/(N·m)
    assert docs["compliant"]["after"]["mean_mm"] < 0.02 < 0.5 < docs["rigid"]["after"]["mean_mm"]


finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@settings(max_examples=15, deadline=None)
@given(
    payload=st.floats(0, 500),
    com=st.tuples(finite, finite, finite),
    links=st.none() | st.lists(st.floats(0, 300), min_size=6, max_size=6),
    c=st.lists(st.floats(-1e-3, 1e-3), min_size=6, max_size=6),
    ids=st.lists(st.text("abcXYZ019_-", min_size=1, max_size=6), max_size=3, unique=True),
)
def test_robot_file_round_trip_property(tmp_path_factory, payload, com, links, c, ids):
    """save_robot then load_robot gives the same parameters, targets and load (any masses, compliances, ids)."""
    load = LoadModel(payload_kg=payload, payload_com_mm=com, link_masses_kg=links)
    m = kuka_kr500().with_targets({t: (k, -k, 2.0 * k) for k, t in enumerate(ids)}).with_load(load)
    m = m.with_parameters({f"joint{j + 1}.c": v for j, v in enumerate(c)})
    path = tmp_path_factory.mktemp("rt") / "r.yaml"
    save_robot(m, path)
    back = load_robot(path)
    assert back.parameter_names == m.parameter_names and back.targets == m.targets
    np.testing.assert_allclose(back.parameters, m.parameters, rtol=1e-14, atol=1e-14)
    assert back.load.payload_kg == m.load.payload_kg and back.load.is_unit_load == m.load.is_unit_load
    np.testing.assert_array_equal(back.load.reference, m.load.reference)


def _payload_csv(tmp_path, n=80, noise=0.01, seed=3):
    """A robot file documenting a 130 kg payload on the flange axis, data from a truth with it 47 mm off."""
    rng = np.random.default_rng(seed)
    load = LoadModel(payload_kg=130.0, payload_com_mm=(0.0, 0.0, 250.0), link_masses_kg=[0, 420, 310, 60, 40, 15])
    nominal = kuka_kr500().with_load(load)
    truth = (
        kuka_kr500_paper_truth()
        .with_load(load, reference=nominal)
        .with_parameters(
            {"joint2.c": 4e-8, "joint3.c": 7e-8, "joint4.c": 2.5e-7, "joint5.c": 3.3e-7, "payload.x": 40.0, "payload.y": -25.0}
        )
    )
    q = sample_configurations(nominal, n, rng)
    p = tcp_position(truth, q) + rng.normal(0.0, noise, (n, 3))
    save_robot(nominal, tmp_path / "robot.yaml")
    write_measurements(tmp_path / "m.csv", nominal, Measurements(q, p, sigma_mm=np.full(n, noise)))
    return tmp_path / "robot.yaml", tmp_path / "m.csv"


def test_calibrate_payload_identifies_the_centre_of_mass(tmp_path, capsys):
    robot, csv = _payload_csv(tmp_path, noise=0.001)  # well below what the documented centre of mass leaves
    runs = {}
    for tag, extra in (("plain", []), ("payload", ["--payload"])):
        j = tmp_path / f"{tag}.json"
        code, _, err = run(
            [
                "calibrate",
                "--robot",
                str(robot),
                "--data",
                str(csv),
                "--compliance",
                "2,3,4,5",
                *extra,
                "--json",
                str(j),
                "--out",
                str(tmp_path / tag),
            ],
            capsys,
        )
        assert code == 0, err
        runs[tag] = json.loads(j.read_text())
    doc = runs["payload"]
    com, std = doc["payload_com_mm"], doc["payload_com_std_mm"]
    assert set(std) == {"payload.x", "payload.y"} and com["payload.z"] == 250.0
    for name, v in (("payload.x", 40.0), ("payload.y", -25.0)):
        assert abs(com[name] - v) < 4 * std[name] + 1e-9 and 0 < std[name] < 2.0
    assert doc["after"]["mean_mm"] < 0.5 * runs["plain"]["after"]["mean_mm"]
    back = load_robot(tmp_path / "payload" / "calibrated_robot.yaml")  # the calibrated file carries it
    assert back.payload_com()[0] == pytest.approx(com["payload.x"], abs=1e-9)


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ([], r"--payload: --payload needs --compliance"),
        (["--compliance", "2,3", "--method", "paper"], r"--compliance needs --method joint"),
    ],
)
def test_calibrate_payload_errors(tmp_path, capsys, extra, match):
    robot, csv = _payload_csv(tmp_path, n=30)
    code, _, err = run(["calibrate", "--robot", str(robot), "--data", str(csv), "--payload", *extra], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and re.search(match, err), err


def test_calibrate_payload_needs_a_payload_mass(tmp_path, capsys):
    _, robot, csv = _target_csv(tmp_path, n=30)  # compliance on the unit load: no payload parameters
    code, _, err = run(["calibrate", "--robot", str(robot), "--data", str(csv), "--compliance", "2,3", "--payload"], capsys)
    assert code == 2 and re.search(r"--payload needs a robot file whose load: gives a payload mass", err), err
