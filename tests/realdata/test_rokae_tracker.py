"""Rokae 6-axis arm measured with a laser tracker (real data, dongjy-s/LM_PyTorch).

30 joint targets with measured TCP positions in the tracker frame; nominal MDH (Craig) in
data_dh.csv (deg, mm); the author's identified MDH, TCP and tracker->base. Position-only
calibration with unknown tracker->base and TCP. Skipped without ../shared.
"""

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from aimmcal.evaluation import position_errors
from aimmcal.identification.base_tool import fit_base_tool_positions
from aimmcal.identification.fit import identify_joint
from aimmcal.identification.pipeline import calibrate
from aimmcal.io.importers import read_dh_csv, read_joint_position_tables, read_rokae_tracker_poses, rokae_measurements
from aimmcal.kinematics import forward_kinematics, tcp_position
from aimmcal.kinematics.conventions import convert_convention, model_from_dh_table

DATASETS = Path(__file__).resolve().parents[3] / "shared" / "datasets"
ROKAE = DATASETS / "rokae_laser_tracker_dongjy"


def _path(name: str) -> Path:
    path = ROKAE / name
    if not path.exists():
        pytest.skip(f"real dataset not available: {path}")
    return path


@pytest.fixture(scope="module")
def data():
    return rokae_measurements(_path("data_joint_angle.csv"), _path("data_laser_pos.csv"))


@pytest.fixture(scope="module")
def nominal_mdh():
    return model_from_dh_table(
        read_dh_csv(_path("data_dh.csv")), convention="mdh", degrees=True, name="rokae", tool=(0.0, 0.0, 240.0)
    )


@pytest.fixture(scope="module")
def nominal(nominal_mdh):
    return convert_convention(nominal_mdh, "hayati")


def _author_frames():
    def table(name):
        rows = np.genfromtxt(_path(name), delimiter=",", skip_header=1, dtype=str)
        return {k: float(v) for k, v in rows}

    base, tcp = table("results_optimized_t_laser_base_parameters.csv"), table("results_optimized_tcp_parameters.csv")
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([base["qx"], base["qy"], base["qz"], base["qw"]]).as_matrix()
    T[:3, 3] = [base["tx"], base["ty"], base["tz"]]
    return T, np.array([tcp["tx"], tcp["ty"], tcp["tz"]])


def test_files_and_test_rows(data):
    assert len(data) == 30
    np.testing.assert_array_equal(data.rows, np.arange(1, 31))
    # the "test" files are rows 1-10 of the calibration set, rounded to 3 decimals: not held out
    test = read_joint_position_tables(_path("data_test_test_joint_angles.txt"), _path("data_test_test_positions.txt"))
    assert len(test) == 10
    assert np.degrees(np.abs(test.q - data.q[:10])).max() <= 5.01e-4
    assert np.abs(test.p_world - data.p_world[:10]).max() <= 5.01e-4
    # the table's "nominal" columns are the controller model rigidly aligned to the measurements
    poses = read_rokae_tracker_poses(_path("data_laser_pos.csv"))
    assert np.linalg.norm(poses.p_nominal - poses.p_measured, axis=1).mean() == pytest.approx(0.125, abs=0.002)


def test_nominal_hayati_equals_mdh(nominal_mdh, nominal, rng):
    q = rng.uniform(-np.pi, np.pi, (1000, 6))
    assert np.abs(forward_kinematics(nominal, q) - forward_kinematics(nominal_mdh, q)).max() < 1e-9


def test_author_results_reproduced(data, nominal_mdh):
    """The author's tracker->base and TCP: 3.13 mm mean with nominal MDH, 0.84 mm with the optimised MDH."""
    T_tracker_base, tcp = _author_frames()
    e_nom = position_errors(nominal_mdh.with_base(T_tracker_base).with_tool(tcp), data.q, data.p_world)
    assert e_nom.mean() == pytest.approx(3.132, abs=0.005) and e_nom.max() == pytest.approx(6.344, abs=0.005)
    optimised = (
        model_from_dh_table(read_dh_csv(_path("results_optimized_dh_parameters.csv")), convention="mdh", degrees=True)
        .with_base(T_tracker_base)
        .with_tool(tcp)
    )
    e = position_errors(optimised, data.q, data.p_world)
    assert e.mean() == pytest.approx(0.837, abs=0.005)
    # ... fitted on rows 1-10 only: in-sample 0.17 mm there, 1.17 mm on the other 20 rows
    assert e[:10].mean() == pytest.approx(0.170, abs=0.005) and e[10:].mean() == pytest.approx(1.170, abs=0.005)


def test_calibrate_on_rows_11_30_validate_on_rows_1_10(data, nominal):
    split = np.where(np.arange(30) < 10, "validation", "calibration")
    run = calibrate(nominal, data, rng=np.random.default_rng(0), split=split)
    assert len(run.result.free) == 27
    assert np.linalg.norm(run.result.residuals, axis=1).mean() < 0.10  # in-sample, 20 poses (measured 0.074)
    assert run.before_aligned.mean > 1.5  # nominal arm, base/TCP fitted (measured 2.33)
    assert run.after.mean < 0.15  # held out (measured 0.103; the author: 1.17 on its held-out rows)
    assert run.after.max < 0.3


def test_leave_one_out(data, nominal):
    """Each pose predicted by a calibration (initialiser + 27 parameters) on the other 29."""
    errors = []
    for k in range(len(data)):
        keep = np.arange(len(data)) != k
        cal = data.subset(keep)
        init = fit_base_tool_positions(nominal, cal).model
        model = identify_joint(nominal, cal, initial=init).model
        errors.append(np.linalg.norm(tcp_position(model, data.q[k]) - data.p_world[k]))
    errors = np.array(errors)
    assert errors.mean() < 0.15  # measured 0.109 mm (max 0.21)
    assert errors.max() < 0.35


def test_full_set_in_sample_and_mdh_comparison(data, nominal, nominal_mdh):
    init = fit_base_tool_positions(nominal, data).model
    result = identify_joint(nominal, data, initial=init)
    assert np.linalg.norm(result.residuals, axis=1).mean() < 0.10  # measured 0.077 mm
    # MDH has no beta for the parallel axes 2-3: one parameter fewer, almost the same fit here
    mdh = identify_joint(nominal_mdh, data, initial=fit_base_tool_positions(nominal_mdh, data).model)
    assert len(mdh.free) == 26 and len(result.free) == 27
    assert np.linalg.norm(mdh.residuals, axis=1).mean() < 0.10


def test_orientation_convention(data, nominal):
    """R = Rz*Ry*Rx (scipy 'xyz'): flange-to-probe rotation nearly constant; other orders are not."""
    poses = read_rokae_tracker_poses(_path("data_laser_pos.csv"))
    model = fit_base_tool_positions(nominal, data).model
    R_flange = Rotation.from_matrix(forward_kinematics(model, data.q, frame="flange")[:, :3, :3])
    angles = Rotation.from_matrix(poses.R_measured).as_euler("xyz", degrees=True)
    spread = {}
    for seq in ("xyz", "XYZ", "zyx", "ZYX"):
        rel = R_flange.inv() * Rotation.from_euler(seq, angles, degrees=True)
        spread[seq] = np.degrees((rel.mean().inv() * rel).magnitude()).mean()
    assert spread["xyz"] < 1.0  # measured 0.49 deg (nominal arm: ~2 mm model error)
    assert min(spread["XYZ"], spread["zyx"], spread["ZYX"]) > 10.0
