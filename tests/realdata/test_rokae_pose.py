"""Rokae tracker data with orientations: identification from full poses (identify_pose).

Fit on rows 11-30, validate on rows 1-10 (real measurements; skipped without ../shared).
Measured: held-out orientation error 0.040° (the nominal arm with fitted base/tool: 0.49° spread),
held-out position 0.117 mm (position-only calibration: 0.103 mm) at σ_rot = 0.05°, σ = 0.05 mm.
"""

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from aimmcal.identification.base_tool import fit_base_tool_positions
from aimmcal.identification.pose import identify_pose
from aimmcal.io.importers import read_dh_csv, rokae_measurements
from aimmcal.kinematics import KinematicModel, forward_kinematics
from aimmcal.kinematics.conventions import convert_convention, model_from_dh_table

ROKAE = Path(__file__).resolve().parents[3] / "shared" / "datasets" / "rokae_laser_tracker_dongjy"


def _path(name: str) -> Path:
    p = ROKAE / name
    if not p.exists():
        pytest.skip(f"real dataset not available: {p}")
    return p


def test_pose_identification_on_real_tracker_poses():
    data = rokae_measurements(_path("data_joint_angle.csv"), _path("data_laser_pos.csv"), orientation=True)
    mdh = model_from_dh_table(
        read_dh_csv(_path("data_dh.csv")), convention="mdh", degrees=True, name="rokae", tool=(0.0, 0.0, 240.0)
    )
    init = fit_base_tool_positions(convert_convention(mdh, "hayati"), data).model
    R_flange = Rotation.from_matrix(forward_kinematics(init, data.q, frame="flange")[:, :3, :3])
    rel = R_flange.inv() * Rotation.from_matrix(data.R_world)
    tool_rot = rel.mean()
    spread = np.degrees((rel * tool_rot.inv()).magnitude()).mean()
    six = KinematicModel.from_joints(
        "rokae-6dof-tool",
        [init.joint_spec(j) for j in range(6)],
        base=[init[n] for n in init.base_parameter_names],
        tool=[init["tool.x"], init["tool.y"], init["tool.z"], *tool_rot.as_euler("XYZ")],
    )
    cal, val = data.subset(np.arange(10, 30)), data.subset(np.arange(10))
    res = identify_pose(six, cal, orientation_sigma_rad=np.radians(0.05), sigma_mm=0.05)
    assert res.rank == 30
    T = forward_kinematics(res.model, val.q)
    pos = np.linalg.norm(T[:, :3, 3] - val.p_world, axis=1)
    ang = np.degrees(Rotation.from_matrix(val.R_world @ np.swapaxes(T[:, :3, :3], 1, 2)).magnitude())
    assert spread > 0.3  # nominal kinematics: ~0.49° orientation spread
    assert ang.mean() < 0.08  # measured 0.040°
    assert pos.mean() < 0.2  # measured 0.117 mm
