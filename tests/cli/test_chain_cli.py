"""``aimmcal calibrate-chain``: outputs that load back, the split, bad input (exit 2 naming file/row)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from tests.conftest import dataset

from aimmcal.cli import main
from aimmcal.identification.chain import ChainMeasurements, loop_errors
from aimmcal.io.chain_files import load_connector, read_chain_csv, save_connector, ur_dual_fixture, write_chain_csv
from aimmcal.io.robot_file import load_robot
from aimmcal.kinematics.loop import ClosedChain
from aimmcal.kinematics.presets import universal_robot
from aimmcal.simulation.closed_chain import (
    ChainTolerances,
    as_built_chain,
    simulate_chain_measurements,
    ur_pair_configurations,
)


def run(args, capsys):
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def chain_files(tmp_path_factory):
    """A simulated UR pair: chain CSV (120 rows) and the nominal connector YAML."""
    d = tmp_path_factory.mktemp("chain")
    X, Y = ur_dual_fixture()
    nominal = ClosedChain.from_arms(universal_robot("ur10e"), universal_robot("ur10e"), T_flange1_flange2=X, T_base1_base2=Y)
    rng = np.random.default_rng(3)
    truth = as_built_chain(nominal, ChainTolerances(), rng)
    q1, q2s = ur_pair_configurations(120, rng)
    data, _, _ = simulate_chain_measurements(truth, q1, q2s, rng)
    write_chain_csv(d / "chain.csv", data)
    save_connector(d / "fixture.yaml", X, Y, description="UR dual fixture (nominal)")
    return d


def test_calibrate_chain_csv_outputs_load_back(chain_files, tmp_path, capsys):
    out, j = tmp_path / "out", tmp_path / "r.json"
    code, text, err = run(
        [
            "calibrate-chain",
            "--robots",
            "ur10e",
            "ur10e",
            "--data",
            chain_files / "chain.csv",
            "--connector",
            chain_files / "fixture.yaml",
            "--validation-fraction",
            "0.25",
            "--seed",
            "1",
            "--out",
            out,
            "--json",
            j,
        ],
        capsys,
    )
    assert code == 0, err
    doc = json.loads(j.read_text())
    for key in ("before", "after", "calibration"):
        assert {"position_mean_mm", "position_max_mm", "orientation_mean_mrad"} <= set(doc[key])
    assert doc["rank"] == 47 and len(doc["validation_rows"]) == 30 and len(doc["calibration_rows"]) == 90
    assert doc["scale_reference"] == "arm1.joint2.a" and "measures no length): arm1.joint2.a = -612.7000 mm" in text
    assert not set(doc["validation_rows"]) & set(doc["calibration_rows"])
    assert doc["before"]["position_mean_mm"] > 20 * doc["after"]["position_mean_mm"]
    assert 0.5 < doc["after"]["position_mean_mm"] / doc["predicted_after_mean_mm"] < 2.0
    free = [p for p in doc["parameters"] if p["fixed"] is None]
    assert len(free) == 47 and all(p["std"] > 0 for p in free)
    # the written arms and connector reproduce the held-out figures
    a1, a2 = load_robot(out / "arm1_calibrated.yaml"), load_robot(out / "arm2_calibrated.yaml")
    X, Y = load_connector(out / "connector_calibrated.yaml")
    chain = ClosedChain.from_arms(a1, a2, T_flange1_flange2=X, T_base1_base2=Y)
    data = read_chain_csv(chain_files / "chain.csv", joints=(6, 6))
    held = data.subset(np.array(doc["validation_rows"]) - 1)
    e = loop_errors(chain, held)
    assert e.position_mean_mm == pytest.approx(doc["after"]["position_mean_mm"], rel=1e-6)
    assert e.orientation_mean_mrad == pytest.approx(doc["after"]["orientation_mean_mrad"], rel=1e-6)
    np.testing.assert_allclose(a2.T_world_base, a1.T_world_base @ np.array(doc["T_base1_base2"]), atol=1e-9)
    assert (out / "arm1_calibrated.urdf").read_text().startswith("<")


def test_validation_rows_file(chain_files, tmp_path, capsys):
    rows = tmp_path / "rows.txt"
    rows.write_text("# held out\n" + ", ".join(str(i) for i in range(1, 121, 4)) + "\n")
    j = tmp_path / "r.json"
    code, _, err = run(
        [
            "calibrate-chain",
            "--robots",
            "ur10e",
            "ur10e",
            "--data",
            chain_files / "chain.csv",
            "--connector",
            chain_files / "fixture.yaml",
            "--validation-rows",
            rows,
            "--json",
            j,
        ],
        capsys,
    )
    assert code == 0, err
    assert json.loads(j.read_text())["validation_rows"] == list(range(1, 121, 4))


def test_ur_file_uses_urs_split_and_fixture(tmp_path, capsys):
    f = dataset("ur_dual_robot_factory_calibration_match", "robot_125", "chainMeasurement.dat")
    j = tmp_path / "r.json"
    code, text, err = run(["calibrate-chain", "--robots", "ur10e", "ur10e", "--data", f, "--json", j], capsys)
    assert code == 0, err
    doc = json.loads(j.read_text())
    assert doc["validation_rows"] == list(range(6, 290, 6))
    assert doc["ur_result"]["verification"]["position_mean_mm"] == pytest.approx(0.244724)
    assert doc["after"]["position_mean_mm"] < doc["ur_result"]["verification"]["position_mean_mm"]
    assert doc["after"]["orientation_mean_mrad"] < doc["ur_result"]["verification"]["orientation_mean_mrad"]
    assert "UR's own result" in text


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--connector", "FIX", "--validation-fraction", "1.5"], "--validation-fraction: must be <= 0.9, got 1.5"),
        (["--connector", "FIX", "--validation-fraction", "0.2", "--validation-rows", "ROWS"], "not both"),
        ([], "--connector: a chain CSV needs --connector"),
        (["--connector", "FIX", "--compliance"], "--compliance needs joint torques"),
        (["--connector", "FIX", "--validation-rows", "BADROWS"], "bad_rows.txt:2: expected a row number in 1..120, got '999'"),
    ],
)
def test_bad_options_exit_2(chain_files, tmp_path, capsys, extra, match):
    import re

    (tmp_path / "rows.txt").write_text("1 2 3\n")
    (tmp_path / "bad_rows.txt").write_text("1\n999\n")
    subst = {"FIX": chain_files / "fixture.yaml", "ROWS": tmp_path / "rows.txt", "BADROWS": tmp_path / "bad_rows.txt"}
    out = tmp_path / "out"
    code, _, err = run(
        [
            "calibrate-chain",
            "--robots",
            "ur10e",
            "ur10e",
            "--data",
            chain_files / "chain.csv",
            *[subst.get(e, e) for e in extra],
            "--out",
            out,
        ],
        capsys,
    )
    assert code == 2
    assert re.search(match, err), err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_bad_data_row_exit_2_names_file_and_row(chain_files, tmp_path, capsys):
    lines = (chain_files / "chain.csv").read_text().splitlines()
    lines[3] = lines[3].replace(",", ",x", 1)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    code, _, err = run(
        [
            "calibrate-chain",
            "--robots",
            "ur10e",
            "ur10e",
            "--data",
            bad,
            "--connector",
            chain_files / "fixture.yaml",
            "--out",
            tmp_path / "out",
        ],
        capsys,
    )
    assert code == 2 and "bad.csv:3:" in err and "not a number" in err
    assert not (tmp_path / "out").exists()
    ur = tmp_path / "chainMeasurement.dat"
    ur.write_text("p[" + ",".join(["0.1"] * 12) + "] f[" + ",".join(["1"] * 12) + "]\np[0.1,0.2] f[1]\n")
    code, _, err = run(["calibrate-chain", "--robots", "ur10e", "ur10e", "--data", ur], capsys)
    assert code == 2 and "chainMeasurement.dat:2: expected 12 joint angles" in err
    code, _, err = run(["calibrate-chain", "--robots", "ur10e", "nosuchrobot", "--data", ur], capsys)
    assert code == 2 and "nosuchrobot" in err


def test_chain_measurements_from_the_csv_match_what_was_written(chain_files):
    d = read_chain_csv(chain_files / "chain.csv", joints=(6, 6))
    assert isinstance(d, ChainMeasurements) and len(d) == 120 and not d.has_torques


def test_robot_files_and_a_rail_through_the_csv(tmp_path, capsys):
    """Robot files (not presets) for both arms, arm 1 on a rail: the CSV's rail column in mm."""
    from aimmcal.experiments.closed_chain import ur_pair_chain
    from aimmcal.io.robot_file import save_robot
    from aimmcal.simulation.closed_chain import closed_configurations

    nominal = ur_pair_chain(rail=True)
    save_robot(nominal.arm1, tmp_path / "rail_ur10e.yaml")
    save_robot(nominal.arm2, tmp_path / "ur10e.yaml")
    save_connector(tmp_path / "fixture.yaml", nominal.X0, nominal.Y0)
    rng = np.random.default_rng(4)
    truth = as_built_chain(nominal, ChainTolerances(), rng)
    q1, q2s = closed_configurations(truth, 100, rng, rail_stroke_mm=100.0)
    data, _, _ = simulate_chain_measurements(truth, q1, q2s, rng)
    write_chain_csv(tmp_path / "rail.csv", data, prismatic=((True,) + (False,) * 6, (False,) * 6))
    assert (tmp_path / "rail.csv").read_text().startswith("q1_1 [mm],")
    j = tmp_path / "r.json"
    code, _, err = run(
        [
            "calibrate-chain",
            "--robots",
            tmp_path / "rail_ur10e.yaml",
            tmp_path / "ur10e.yaml",
            "--data",
            tmp_path / "rail.csv",
            "--connector",
            tmp_path / "fixture.yaml",
            "--json",
            j,
            "--out",
            tmp_path / "out",
        ],
        capsys,
    )
    assert code == 0, err
    doc = json.loads(j.read_text())
    assert doc["rank"] == 50
    assert doc["before"]["position_mean_mm"] > 100 * doc["after"]["position_mean_mm"]
    assert 0.6 < doc["after"]["position_mean_mm"] / doc["predicted_after_mean_mm"] < 1.6
    rail = load_robot(tmp_path / "out" / "arm1_calibrated.yaml")
    assert rail.joint_types[0] == "prismatic" and rail.n_joints == 7


def test_endless_or_binary_inputs_exit_2(chain_files, tmp_path, capsys):
    """/dev/zero as data or row file is refused with one line, without reading it whole."""
    code, _, err = run(
        ["calibrate-chain", "--robots", "ur10e", "ur10e", "--data", "/dev/zero", "--connector", chain_files / "fixture.yaml"],
        capsys,
    )
    assert code == 2 and "/dev/zero" in err and len(err.strip().splitlines()) == 1
    code, _, err = run(
        [
            "calibrate-chain",
            "--robots",
            "ur10e",
            "ur10e",
            "--data",
            chain_files / "chain.csv",
            "--connector",
            chain_files / "fixture.yaml",
            "--validation-rows",
            "/dev/zero",
        ],
        capsys,
    )
    assert code == 2 and "/dev/zero" in err
