"""UR's factory dual-robot calibration (two UR10e bolted flange to flange, robot pairs 119+118 and
125+124): the reader, UR's own split and figures reproduced independently, and our fit against them."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from tests.conftest import dataset

from aimmcal.identification.chain import identify_chain, loop_errors
from aimmcal.io.chain_files import read_ur_chain_measurement, ur_dual_fixture, ur_verification_rows
from aimmcal.kinematics.loop import ClosedChain
from aimmcal.kinematics.presets import universal_robot
from aimmcal.transforms import rot_x, rot_y, rot_z, trans_axis

PAIRS = {"119": (0.257936, 0.600749), "125": (0.244724, 0.603107)}  # UR's verification means (mm, mrad)


def chain_file(pair: str):
    return dataset("ur_dual_robot_factory_calibration_match", f"robot_{pair}", "chainMeasurement.dat")


def ur_model_loop_errors(result, q1, q2):
    """UR's internal model, written out here independently of aimmcal's kinematics: joints 1, 4-6 DH
    ``Rz(q+θ)·Tz(d)·Tx(a)·Rx(α)``, joints 2-3 ``Rz(q+Δθ)·Ry(β)·Tx(a)·Ty(b)·Rx(α)``; fixture and connector
    ``Rz(θ1)·Tz(d1)·Tx(a)·Rx(α)·Tz(d2)·Rz(θ2)``. Position gap (mm) and orientation gap (mrad) per row."""

    def arm(J, q):
        T = np.broadcast_to(np.eye(4), (len(q), 4, 4))
        for i, j in enumerate(J):
            if "Dtheta" in j:
                M = (
                    rot_z(q[:, i] + j["Dtheta"])
                    @ rot_y(j["beta"])
                    @ trans_axis(0, j["a"])
                    @ trans_axis(1, j["b"])
                    @ rot_x(j["alpha"])
                )
            else:
                M = rot_z(q[:, i] + j["theta"]) @ trans_axis(2, j["d"]) @ trans_axis(0, j["a"]) @ rot_x(j["alpha"])
            T = T @ M
        return T

    def six(P):
        return (
            rot_z(P["theta1"])
            @ trans_axis(2, P["d1"])
            @ trans_axis(0, P["a"])
            @ rot_x(P["alpha"])
            @ trans_axis(2, P["d2"])
            @ rot_z(P["theta2"])
        )

    TA = arm(result.robot1, q1) @ six(result.tcp)
    TB = six(result.base) @ arm(result.robot2, q2)
    p = 1e3 * np.linalg.norm(TA[:, :3, 3] - TB[:, :3, 3], axis=1)
    o = 1e3 * np.linalg.norm(Rotation.from_matrix(TA[:, :3, :3] @ np.swapaxes(TB[:, :3, :3], 1, 2)).as_rotvec(), axis=1)
    return p, o


@pytest.mark.parametrize("pair", sorted(PAIRS))
def test_reader_and_urs_split_reproduce_urs_own_figures(pair):
    """Every 6th row is UR's verification set: UR's parameters (parsed from the file) in UR's model give
    the result block's calibration and verification statistics to the 6 printed digits."""
    data, ur = read_ur_chain_measurement(chain_file(pair))
    assert len(data) == 289 and data.q1.shape == (289, 6) and data.tau2.shape == (289, 6)
    assert data.rows[0] == 1 and data.rows[-1] == 289
    assert ur.n_selected == 47 and "base.alpha" in ur.selected and "tcp.a" in ur.selected
    assert len(ur.robot1) == len(ur.robot2) == 6
    ver = ur_verification_rows(len(data))
    assert ver.sum() == 48
    p, o = ur_model_loop_errors(ur, data.q1, data.q2)
    for mask, stats in ((~ver, ur.calibration), (ver, ur.verification)):
        got = (p[mask].mean(), p[mask].std(), p[mask].max(), o[mask].mean(), o[mask].std(), o[mask].max())
        want = (
            stats.position_mean_mm,
            stats.position_std_mm,
            stats.position_max_mm,
            stats.orientation_mean_mrad,
            stats.orientation_std_mrad,
            stats.orientation_max_mrad,
        )
        np.testing.assert_allclose(got, want, rtol=2e-5)


@pytest.mark.parametrize("pair", sorted(PAIRS))
def test_calibrating_on_urs_rows_beats_urs_verification(pair):
    """Fit on UR's 241 calibration rows from nominal UR10e arms and UR's nominal fixture; on UR's 48
    verification rows the loop error drops from ~36-53 mm to below UR's own figure, and the predicted
    held-out error agrees with it."""
    data, ur = read_ur_chain_measurement(chain_file(pair))
    X, Y = ur_dual_fixture()
    chain = ClosedChain.from_arms(universal_robot("ur10e"), universal_robot("ur10e"), T_flange1_flange2=X, T_base1_base2=Y)
    ver = ur_verification_rows(len(data))
    cal, held = data.subset(~ver), data.subset(ver)
    before = loop_errors(chain, held)
    assert 30.0 < before.position_mean_mm < 60.0 and 60.0 < before.orientation_mean_mrad < 110.0
    geometric = [n for n in chain.parameter_names if not chain.is_compliance(n)]
    res = identify_chain(chain, cal, candidates=geometric)
    assert res.success and len(res.free) == 47  # UR's own count
    after = loop_errors(res.chain, held)
    ur_p, ur_o = PAIRS[pair]
    assert 0.12 < after.position_mean_mm < 0.9 * ur_p
    assert 0.40 < after.orientation_mean_mrad < 0.95 * ur_o
    assert before.position_mean_mm / after.position_mean_mm > 150
    predicted = res.predicted_loop_error_mm(held).mean()
    assert 0.85 < after.position_mean_mm / predicted < 1.2
    # the joint compliance under the logged torques: 12 more parameters, the held-out error no worse
    full = identify_chain(chain, cal)
    assert len(full.free) == 59
    assert loop_errors(full.chain, held).position_mean_mm < 1.02 * after.position_mean_mm


def dh_axis_angles(a, d, alpha, theta):
    """Angles between consecutive joint axes of a standard-DH arm at q = 0 (numpy by hand): joint 1's
    axis is the base z, joint i+1's the z of frame i, ``T_i = Rz(θ)·Tz(d)·Tx(a)·Rx(α)``."""
    T = np.eye(4)
    axes = [T[:3, 2].copy()]
    for i in range(5):
        T = T @ rot_z(theta[i]) @ trans_axis(2, d[i]) @ trans_axis(0, a[i]) @ rot_x(alpha[i])
        axes.append(T[:3, 2].copy())
    return np.array([np.arccos(np.clip(axes[j] @ axes[j + 1], -1.0, 1.0)) for j in range(5)])


def ur_conf_angles(robot: str):
    import re

    from aimmcal.kinematics.presets import ur_dh_table

    text = dataset("ur_dual_robot_factory_calibration_match", f"robot_{robot}", "calibration.conf").read_text()
    delta = {
        k: np.array([float(x) for x in re.search(k + r"\s*=\s*\[([^\]]*)\]", text).group(1).split(",")])
        for k in ("delta_theta", "delta_a", "delta_d", "delta_alpha")
    }
    t = {k: np.array(v, dtype=float) for k, v in ur_dh_table("ur10e").items()}
    return dh_axis_angles(
        t["a"] + delta["delta_a"], t["d"] + delta["delta_d"], t["alpha"] + delta["delta_alpha"], t["theta"] + delta["delta_theta"]
    )


@pytest.mark.parametrize(("pair", "partner"), [("119", "118"), ("125", "124")])
def test_calibrated_arms_agree_with_urs_calibration_conf(pair, partner):
    """Each robot's calibration.conf is UR's result of this very calibration. What a loop determines of
    an arm — the angles between its consecutive joint axes — agrees with it to ~0.1 mrad, where the
    nominal arm is off by up to 7 mrad."""
    from aimmcal.experiments.closed_chain import axis_angles, predicted_angle_std

    data, _ = read_ur_chain_measurement(chain_file(pair))
    X, Y = ur_dual_fixture()
    chain = ClosedChain.from_arms(universal_robot("ur10e"), universal_robot("ur10e"), T_flange1_flange2=X, T_base1_base2=Y)
    res = identify_chain(
        chain,
        data.subset(~ur_verification_rows(len(data))),
        candidates=[n for n in chain.parameter_names if not chain.is_compliance(n)],
    )
    ours = axis_angles(res.chain)[0]
    nominal = axis_angles(chain)[0]
    sigma = predicted_angle_std(res)
    for k, robot in ((0, pair), (1, partner)):
        ur = ur_conf_angles(robot)
        sl = slice(5 * k, 5 * k + 5)
        diff, nom = ours[sl] - ur, nominal[sl] - ur
        assert np.sqrt(np.mean(diff**2)) < 1.5e-4
        assert np.abs(nom).max() > 5e-3 and np.sqrt(np.mean(nom**2)) > 20 * np.sqrt(np.mean(diff**2))
        assert 1e-5 < sigma[sl].mean() < 6e-5  # ~30 µrad predicted: UR's result differs by 1-4 σ
