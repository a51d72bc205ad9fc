"""UR ``calibration.conf`` on the six real UR10e factory files (``ur_dual_robot_factory_calibration_match``).

Independent references written here: the deltas and UR's nominal DH parsed from the files with
plain regular expressions, and UR's calibrated standard-DH chain
``Π Rz(θ+Δθ+q)·Tz(d+Δd)·Tx(a+Δa)·Rx(α+Δα)`` evaluated in ``longdouble``.
Skipped without ../shared.
"""

import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from aimmcal.errors import DataError
from aimmcal.io.importers import read_ur_joint_origins
from aimmcal.io.ur_calibration import (
    DELTA_KEYS,
    calibration_conf_from_model,
    calibration_conf_text,
    load_robot_with_calibration,
    model_from_ur_dh,
    parse_calibration_conf,
    read_calibration_conf,
    ur_dh,
    ur_ros_kinematics,
    ur_ros_kinematics_text,
    write_calibration_conf,
)
from aimmcal.kinematics.conventions import model_from_joint_origins
from aimmcal.kinematics.fk import chain_transform

DATASETS = Path(__file__).resolve().parents[3] / "shared" / "datasets"
MATCH = DATASETS / "ur_dual_robot_factory_calibration_match"
ROBOTS = ("robot_112", "robot_117", "robot_118", "robot_119", "robot_124", "robot_125")


def _conf(robot: str) -> Path:
    p = MATCH / robot / "calibration.conf"
    if not p.exists():
        pytest.skip(f"real dataset not available: {p}")
    return p


def _lists(text: str, keys) -> dict[str, np.ndarray]:
    out = {}
    for key in keys:
        m = re.search(rf"^{key}\s*=\s*\[([^\]]*)\]", text, re.M)
        out[key] = np.array([float(v) for v in m.group(1).split(",")])
    return out


def _nominal(robot: str) -> dict[str, np.ndarray]:
    """UR's nominal DH as the controller stores it (urcontrol.conf [DH]), m and rad."""
    text = (MATCH / robot / "urcontrol.conf").read_text()
    return _lists(text.split("[DH]", 1)[1], ("a", "d", "alpha"))


def ur_dh_chain(nominal, deltas, q):
    """UR's calibrated DH chain, ``(N, 4, 4)`` in mm, in longdouble (written independently of the package)."""
    ld = np.longdouble
    q = np.asarray(q).astype(ld)
    th = deltas["delta_theta"].astype(ld)
    a = (nominal["a"].astype(ld) + deltas["delta_a"].astype(ld)) * 1000
    d = (nominal["d"].astype(ld) + deltas["delta_d"].astype(ld)) * 1000
    al = nominal["alpha"].astype(ld) + deltas["delta_alpha"].astype(ld)
    T = np.broadcast_to(np.eye(4, dtype=ld), q.shape[:-1] + (4, 4))
    for i in range(6):
        t = th[i] + q[..., i]
        Rz = np.zeros(q.shape[:-1] + (4, 4), dtype=ld)
        Rz[..., 0, 0], Rz[..., 0, 1], Rz[..., 1, 0], Rz[..., 1, 1] = np.cos(t), -np.sin(t), np.sin(t), np.cos(t)
        Rz[..., 2, 2] = Rz[..., 3, 3] = 1
        A = np.eye(4, dtype=ld)
        A[2, 3], A[0, 3] = d[i], a[i]
        A[1, 1], A[1, 2], A[2, 1], A[2, 2] = np.cos(al[i]), -np.sin(al[i]), np.sin(al[i]), np.cos(al[i])
        T = T @ Rz @ A
    return T


@pytest.mark.parametrize("robot", ROBOTS)
def test_read_equals_an_independent_parse(robot):
    path = _conf(robot)
    conf = read_calibration_conf(path)
    ref = _lists(path.read_text(), DELTA_KEYS)
    for key in DELTA_KEYS:
        assert conf.deltas[key] == tuple(ref[key])
    assert conf.calibration_status == 2
    assert max(abs(conf.deltas["delta_d"][1]), abs(conf.deltas["delta_d"][2])) > 70.0  # near-parallel axes 2-4


@pytest.mark.parametrize("robot", ROBOTS)
def test_read_write_read_is_lossless(robot, tmp_path):
    path = _conf(robot)
    conf = read_calibration_conf(path)
    out = tmp_path / "calibration.conf"
    write_calibration_conf(conf, out)
    assert out.read_text().rstrip("\n") == path.read_text().rstrip("\n")  # every line kept
    # new deltas: only the delta lines change, the values read back bit-equal, UR's own keys kept
    rng = np.random.default_rng(5)
    new = {k: tuple(np.array(v) + rng.normal(0, 1e-4, 6)) for k, v in conf.deltas.items()}
    write_calibration_conf(conf.with_deltas(new), out)
    back = read_calibration_conf(out)
    assert back.deltas == {k: tuple(float(x) for x in v) for k, v in new.items()}
    old_lines, new_lines = path.read_text().splitlines(), out.read_text().splitlines()
    assert len(old_lines) == len(new_lines)
    changed = [a.split("=")[0].strip() for a, b in zip(old_lines, new_lines, strict=True) if a != b]
    assert sorted(changed) == sorted(DELTA_KEYS)
    assert _lists(out.read_text(), DELTA_KEYS)["delta_d"].tolist() == list(back.deltas["delta_d"])


@pytest.mark.parametrize("robot", ROBOTS)
def test_model_fk_equals_ur_calibrated_dh(robot):
    path = _conf(robot)
    deltas = _lists(path.read_text(), DELTA_KEYS)
    model = load_robot_with_calibration("ur10e", path)
    q = np.random.default_rng(21).uniform(-2 * np.pi, 2 * np.pi, (1000, 6))
    T_ref = ur_dh_chain(_nominal(robot), deltas, q)
    T = chain_transform(model, "base", "tcp", q)
    err_mm = np.abs(T[:, :3, 3] - T_ref[:, :3, 3].astype(float)).max()
    err_rot = np.abs(T[:, :3, :3] - T_ref[:, :3, :3].astype(float)).max()
    assert err_mm < 1e-9
    assert err_rot < 1e-12
    # the calibration matters: the nominal arm is millimetres away (two-sided: not metres either)
    T_nom = ur_dh_chain(_nominal(robot), {k: 0 * v for k, v in deltas.items()}, q)
    off = np.linalg.norm(T[:, :3, 3] - T_nom[:, :3, 3].astype(float), axis=1)
    assert 0.3 < off.mean() < 20.0


@pytest.mark.parametrize("robot", ROBOTS)
def test_export_of_the_model_returns_the_file(robot, tmp_path):
    """conf -> model -> calibration.conf: the same deltas (Δd of hundreds of metres to ~1e-9 m)."""
    path = _conf(robot)
    conf = read_calibration_conf(path)
    model = load_robot_with_calibration("ur10e", path)
    out_conf, exp = calibration_conf_from_model(model, ur_model="ur10e")  # from the geometry alone
    assert exp.max_fk_error_mm < 1e-9
    tol = {"delta_theta": 1e-12, "delta_alpha": 1e-12, "delta_a": 1e-12, "delta_d": 1e-9}
    for key in DELTA_KEYS:
        np.testing.assert_allclose(out_conf.deltas[key], conf.deltas[key], rtol=0, atol=tol[key])
    # with the robot's own file as the template: that file, byte for byte
    same, exp_same = calibration_conf_from_model(model, template=conf)
    assert calibration_conf_text(same) == path.read_text().rstrip("\n") + "\n"
    assert exp_same.max_fk_error_mm < 1e-9
    # another robot's file as the template: its UR keys kept, this arm's deltas
    other = read_calibration_conf(_conf(ROBOTS[(ROBOTS.index(robot) + 1) % 6]))
    moved, _ = calibration_conf_from_model(model, template=other)
    assert moved.deltas == out_conf.deltas and moved.lines == other.lines
    text = calibration_conf_text(out_conf)
    back = parse_calibration_conf(text, "exported")
    assert back.deltas == out_conf.deltas
    # the exported file drives UR's chain to the model's FK
    q = np.random.default_rng(3).uniform(-np.pi, np.pi, (500, 6))
    T_ref = ur_dh_chain(_nominal(robot), {k: np.array(v) for k, v in back.deltas.items()}, q)
    T = chain_transform(model, "base", "tcp", q)
    assert np.abs(T[:, :3, 3] - T_ref[:, :3, 3].astype(float)).max() < 1e-9


# ------------------------------------------------------------------ the four published delta sets
FACTORY = DATASETS / "ur_factory_calibration"


@pytest.fixture(scope="module")
def delta_sets():
    p = FACTORY / "ur_dh_calibration_delta_sets.yaml"
    if not p.exists():
        pytest.skip(f"real dataset not available: {p}")
    return yaml.safe_load(p.read_text())


@pytest.mark.parametrize("index", range(4))
def test_published_delta_sets_convert_exactly(delta_sets, index):
    entry = delta_sets["sets"][index]
    nominal = {k: np.array(v, dtype=float) for k, v in delta_sets["nominal"][entry["nominal"]].items()}
    deltas = {k: np.array(entry[k], dtype=float) for k in DELTA_KEYS}
    model = model_from_ur_dh(ur_dh(nominal, deltas), name=entry["id"])
    q = np.random.default_rng(index).uniform(-2 * np.pi, 2 * np.pi, (1000, 6))
    T_ref = ur_dh_chain(nominal, deltas, q)
    T = chain_transform(model, "base", "tcp", q)
    assert np.abs(T[:, :3, 3] - T_ref[:, :3, 3].astype(float)).max() < 1e-9
    assert np.abs(T[:, :3, :3] - T_ref[:, :3, :3].astype(float)).max() < 1e-12


def test_ursim_positions_of_the_nominal_ur10(delta_sets):
    """UR's own FK reference (URSim) for the nominal UR10: our DH chain hits it to 1e-12 m."""
    nominal = {k: np.array(v, dtype=float) for k, v in delta_sets["nominal"]["ur10"].items()}
    model = model_from_ur_dh(ur_dh(nominal, None), name="ur10")
    for case in delta_sets["fk_reference_vectors"]["cases"]:
        p = chain_transform(model, "base", "tcp", np.array(case["q"], dtype=float))[:3, 3]
        assert np.abs(p / 1000 - np.array(case["p"])).max() < 1e-12


# ------------------------------------------------------------------ URDF-form calibrations (ur_calibration YAML)
URDF_FORM = sorted((FACTORY / "urdf_form").glob("ur*e_*.yaml")) if FACTORY.exists() else []
NOT_UR_FORM = "ur5e_brenhertel_pearl.yaml"  # PROVENANCE: carries pi flips, 0.78 m from nominal


def _urdf_model(path):
    return model_from_joint_origins(read_ur_joint_origins(path), name=path.stem)


@pytest.mark.skipif(not URDF_FORM, reason="real dataset not available")
@pytest.mark.parametrize("path", [p for p in URDF_FORM if p.name != NOT_UR_FORM], ids=lambda p: p.stem)
def test_urdf_form_calibration_exports_to_conf_and_yaml(path, tmp_path):
    """A real calibrated UR (URDF form) -> calibration.conf -> preset + conf: the same arm; -> YAML: the same arm."""
    model = _urdf_model(path)
    ur = path.name.split("_", 1)[0]
    conf, exp = calibration_conf_from_model(model)
    assert exp.ur_model == ur
    # small deltas (except the near-parallel d2, d3, d4 and theta2-4): the normals' signs follow UR's table
    assert np.abs(exp.deltas["delta_alpha"]).max() < 0.02
    assert np.abs(np.array(exp.deltas["delta_theta"])[[0, 4, 5]]).max() < 1e-4
    out = tmp_path / "calibration.conf"
    write_calibration_conf(conf, out)
    back = load_robot_with_calibration(ur, out)
    q = np.random.default_rng(7).uniform(-2 * np.pi, 2 * np.pi, (1000, 6))
    T, T_back = chain_transform(model, "base", "flange", q), chain_transform(back, "base", "tcp", q)
    assert np.abs(T[:, :3, 3] - T_back[:, :3, 3]).max() < 1e-9
    assert np.abs(T[:, :3, :3] - T_back[:, :3, :3]).max() < 1e-11
    doc, _ = ur_ros_kinematics(model)
    yml = tmp_path / "kinematics.yaml"
    yml.write_text(ur_ros_kinematics_text(doc))
    T_yaml = chain_transform(_urdf_model(yml), "base", "flange", q)
    assert np.abs(T[:, :3, 3] - T_yaml[:, :3, 3]).max() < 1e-9
    assert np.abs(T[:, :3, :3] - T_yaml[:, :3, :3]).max() < 1e-12


@pytest.mark.parametrize("ur", ["ur3e", "ur5e", "ur10e", "ur16e"])
def test_hash_of_the_nominal_arm_is_urs(ur):
    """ur_description's default_kinematics.yaml carries the hash of the nominal DH: ours equals it."""
    p = DATASETS / "ur_nominal_default_kinematics" / f"{ur}_default_kinematics.yaml"
    if not p.exists():
        pytest.skip(f"real dataset not available: {p}")
    doc, _ = ur_ros_kinematics(_urdf_model(p))
    assert doc["kinematics"]["hash"] == yaml.safe_load(p.read_text())["kinematics"]["hash"]


@pytest.mark.skipif(not URDF_FORM, reason="real dataset not available")
def test_a_flipped_file_is_not_taken_for_a_ur():
    with pytest.raises(DataError, match="not a UR arm: the nearest nominal UR"):
        calibration_conf_from_model(_urdf_model(FACTORY / "urdf_form" / NOT_UR_FORM))
