"""aimmcal.io.ur_calibration without the real files: parsing details, the conversions' properties, the error paths."""

import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.io.ur_calibration import (
    calibration_conf_text,
    check_deltas,
    closest_ur_model,
    dh_from_lines,
    format_value,
    kinematics_hash,
    new_calibration_conf,
    nominal_ur_dh,
    parse_calibration_conf,
    polyscope_tcp,
    ur_calibration_from_model,
)
from aimmcal.kinematics.conventions import joint_axes
from aimmcal.kinematics.fk import chain_transform
from aimmcal.kinematics.presets import UR_DH_M, kuka_kr500, universal_robot, ur_dh_table

ZERO = {k: [0.0] * 6 for k in ("delta_theta", "delta_a", "delta_d", "delta_alpha")}


def test_parse_keeps_comments_unknown_keys_and_sections():
    text = (
        "# header\n[mounting]\ndelta_theta = [0, 0, 0, 0, 0, 0]  # inline\ndelta_a = [0,0,0,0,0,0]\n"
        "delta_d = [ 1e-3, 0, 0, 0, 0, 0]\ndelta_alpha = [0, 0, 0, 0, 0, 0]\nmystery = 4\n\n[other]\nx = [1]\n"
    )
    conf = parse_calibration_conf(text, "c.conf")
    assert conf.deltas["delta_d"][0] == 1e-3 and conf.calibration_status is None
    assert calibration_conf_text(conf) == text  # unchanged deltas: byte for byte
    moved = conf.with_deltas({**ZERO, "delta_d": [2e-3, 0, 0, 0, 0, 0]})
    out = calibration_conf_text(moved)
    assert "delta_d = [ 0.002, 0, 0, 0, 0, 0]" in out and "# header" in out and "[other]" in out and "mystery = 4" in out
    assert parse_calibration_conf(out).deltas == moved.deltas


def test_a_key_of_another_section_is_not_a_delta():
    text = "[other]\ndelta_d = [1, 2]\n[mounting]\n" + "".join(f"{k} = [0,0,0,0,0,0]\n" for k in ZERO)
    assert parse_calibration_conf(text).deltas["delta_d"] == (0.0,) * 6


def test_format_value_is_shortest_exact():
    rng = np.random.default_rng(0)
    for v in np.concatenate([rng.normal(0, 1, 200), rng.normal(0, 1e3, 200), [0.0, -0.0, 1e-300, 5e-324]]):
        assert float(format_value(v)) == v
    assert format_value(0.0) == "0" and format_value(-0.0) == "-0.0"


def test_new_conf_round_trip():
    rng = np.random.default_rng(1)
    d = {k: rng.normal(0, 1e-3, 6).tolist() for k in ZERO}
    conf = new_calibration_conf(d)
    back = parse_calibration_conf(calibration_conf_text(conf))
    assert back.deltas == {k: tuple(v) for k, v in d.items()} and back.calibration_status == 2


def test_nominal_export_is_zero_and_hash_is_urs():
    for ur in UR_DH_M:
        exp = ur_calibration_from_model(universal_robot(ur))
        assert exp.ur_model == ur and exp.max_fk_error_mm < 1e-9
        assert all(v == 0.0 for vals in exp.deltas.values() for v in vals)
    # ur_description's default_kinematics.yaml of the ur10e carries this hash
    assert kinematics_hash(ur_dh_table("ur10e")) == "calib_5119701370761913513"


def test_dh_from_lines_without_nominal_keeps_theta_small():
    """The |θ| ≤ 90° rule (no nominal given) on UR's own arm returns UR's table."""
    arm = universal_robot("ur5e")
    points, dirs = joint_axes(arm)
    F = chain_transform(arm, "world", "flange", np.zeros(6))
    dh = dh_from_lines(points, dirs / np.linalg.norm(dirs, axis=1)[:, None], F)
    nom = ur_dh_table("ur5e")
    for key in ("theta", "alpha"):
        np.testing.assert_allclose(np.asarray(dh[key], dtype=float), nom[key], atol=1e-12)
    for key in ("a", "d"):
        np.testing.assert_allclose(np.asarray(dh[key], dtype=float) / 1000, nom[key], atol=1e-12)


def test_export_keeps_the_base_and_tool_out_of_the_arm():
    """A mounted UR with a TCP: the deltas are the arm's; the mounting and TCP come back beside them."""
    arm = universal_robot("ur10e")
    base = np.array([100.0, -50.0, 700.0, 0.01, -0.02, 0.3])
    tool = np.array([10.0, 20.0, 150.0, 0.1, 0.0, 0.2])
    model = arm.with_parameters(np.concatenate([base, arm.parameters[6:-6], tool]))
    exp = ur_calibration_from_model(model)
    assert all(abs(v) < 1e-12 for vals in exp.deltas.values() for v in vals)
    np.testing.assert_allclose(exp.T_world_urbase, model.T_world_base, atol=1e-12)
    np.testing.assert_allclose(exp.T_urflange_tcp, model.T_flange_tcp, atol=1e-12)
    tcp = polyscope_tcp(exp.T_urflange_tcp)
    np.testing.assert_allclose(tcp[:3], tool[:3] / 1000, atol=1e-15)


def test_closest_ur_model_two_sided():
    rng = np.random.default_rng(2)
    arm = universal_robot("ur16e")
    p = arm.parameters.copy()
    p[6:-6] += rng.normal(0, 1e-3, p.size - 12) * np.where(
        np.char.endswith(arm.parameter_names[6:-6], ".d") | np.char.endswith(arm.parameter_names[6:-6], ".a"), 1000, 1
    )
    name, err = closest_ur_model(arm.with_parameters(p))
    assert name == "ur16e" and 0.5 < err < 10


# ------------------------------------------------------------------------------------ errors
@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "c.conf: no \\[mounting\\] section"),
        ("[mounting]\ndelta_theta = [0,0,0,0,0,0]\n", "c.conf: \\[mounting\\] has no delta_a, delta_d, delta_alpha"),
        ("[mounting]\ndelta_theta = 0\n", "c.conf:2: delta_theta: expected a list"),
        ("[mounting]\ndelta_theta = [0,0,0,0,0,inf]\n", "c.conf:2: delta_theta: value 6 is not finite"),
        ("[mounting]\ndelta_theta = [0,0,0,0,0,0,0]\n", "c.conf:2: delta_theta: 7 values, expected 6"),
    ],
)
def test_parse_errors(text, match):
    with pytest.raises(DataError, match=match):
        parse_calibration_conf(text, "c.conf")


def test_delta_errors():
    with pytest.raises(DataError, match="expected a mapping"):
        check_deltas([1, 2], "x")
    with pytest.raises(DataError, match=r"missing \['delta_alpha'\] / unknown \['delta_beta'\]"):
        check_deltas({**{k: v for k, v in ZERO.items() if k != "delta_alpha"}, "delta_beta": [0] * 6}, "x")
    with pytest.raises(DataError, match="x: delta_a: expected 6 finite numbers"):
        check_deltas({**ZERO, "delta_a": [0, 0, np.nan, 0, 0, 0]}, "x")
    with pytest.raises(DataError, match="new: delta_d: expected 6 finite numbers"):
        new_calibration_conf({**ZERO, "delta_d": [0] * 5}, source="new")


def test_model_errors():
    with pytest.raises(DataError, match="not a UR model: 'ur7'"):
        nominal_ur_dh(universal_robot("ur5e"), "ur7")
    with pytest.raises(DataError, match="not a UR model: 'ur7'"):
        ur_calibration_from_model(universal_robot("ur5e"), ur_model="ur7")
    with pytest.raises(DataError, match="kuka-kr500: not a UR arm: the nearest nominal UR"):
        ur_calibration_from_model(kuka_kr500())
    with pytest.raises(DataError, match="give a UR preset"):
        nominal_ur_dh(kuka_kr500())
    from aimmcal.kinematics.model import JointSpec, KinematicModel

    spec = JointSpec(convention="dh", type="revolute", values={"theta": 0, "d": 0, "a": 100, "alpha": 0}, limits=(-1.0, 1.0))
    five = KinematicModel.from_joints("five", [spec] * 5)
    with pytest.raises(DataError, match="five: not a UR arm: 5 joints"):
        closest_ur_model(five)
