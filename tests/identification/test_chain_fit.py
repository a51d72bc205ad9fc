"""Identification of a closed chain on the simulated twin: recovery against truth over seeds, the
prediction's agreement, what a loop cannot see."""

from __future__ import annotations

import numpy as np
import pytest

from aimmcal.errors import DataError, IdentificationError
from aimmcal.identification.chain import (
    ChainMeasurements,
    analyze_loop_identifiability,
    identify_chain,
    loop_error_statistics,
    loop_errors,
    scale_direction,
)
from aimmcal.io.chain_files import ur_dual_fixture
from aimmcal.kinematics.loop import ClosedChain, loop_jacobian, loop_residuals
from aimmcal.kinematics.presets import universal_robot
from aimmcal.simulation.closed_chain import (
    UR10E_JOINT_NOISE_URAD,
    ChainTolerances,
    as_built_chain,
    close_loop,
    simulate_chain_measurements,
    ur_pair_configurations,
)


@pytest.fixture(scope="module")
def nominal() -> ClosedChain:
    X, Y = ur_dual_fixture()
    return ClosedChain.from_arms(universal_robot("ur10e"), universal_robot("ur10e"), T_flange1_flange2=X, T_base1_base2=Y)


@pytest.fixture(scope="module")
def poses():
    return ur_pair_configurations(150, np.random.default_rng(7))


def test_a_ur_pair_loop_identifies_47_parameters_as_urs_own_fit(nominal, poses):
    """UR's factory fit of this fixture estimates 22 + 22 arm parameters, the fixture's α and the
    connector's a, α: 47 (chainMeasurement.dat's result block). The loop analysis finds 47 too, with the
    scale held on one length and named."""
    q1, q2s = poses
    data = ChainMeasurements(q1, close_loop(nominal, q1, q2s))
    rep = analyze_loop_identifiability(nominal, data)
    assert rep.rank == 47 and len(rep.free) == 47
    why = {f.name: f.reason for f in rep.fixed}
    assert "common scale" in why["arm1.joint2.a"]
    assert "reference frame" in why["base2.rz"] and "reference frame" in why["base2.z"]
    assert all("no joint torques" in why[f"arm{a}.joint{j}.c"] for a in (1, 2) for j in range(1, 7))
    # parallel joints 2-4: only the sum of their d along the common axis is seen
    assert "arm2.joint4.d" in why["arm2.joint2.d"] and "arm2.joint4.d" in why["arm2.joint3.d"]


def test_the_common_scale_is_exactly_unobservable(nominal, poses, rng):
    """J·v = r_p for the scale direction v: the whole pair scaled changes no angle of the loop."""
    q1, q2s = poses
    truth = as_built_chain(nominal, ChainTolerances(), rng)
    data, _, _ = simulate_chain_measurements(truth, q1[:20], q2s[:20], rng)
    r, J = loop_jacobian(nominal, data.q1, data.q2)
    v = scale_direction(nominal)
    Jv = J @ v
    np.testing.assert_allclose(Jv[:, :3], r[:, :3], atol=1e-9 * np.abs(r[:, :3]).max())
    np.testing.assert_allclose(Jv[:, 3:], 0.0, atol=1e-12)
    # and finitely: every length × 1.01 scales the position gap by 1.01, the orientation gap not at all
    big = nominal.with_parameters(nominal.parameters + 0.01 * v)
    X = big.T_flange1_flange2()
    Y = big.T_base1_base2()
    scaled = ClosedChain.from_arms(nominal.arm1, nominal.arm2, T_flange1_flange2=X, T_base1_base2=Y)
    scaled = scaled.with_parameters({n: big[n] for n in big.parameter_names if n.startswith("arm")})
    r2 = loop_residuals(scaled, data.q1, data.q2)
    np.testing.assert_allclose(r2[:, :3], 1.01 * r[:, :3], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(r2[:, 3:], r[:, 3:], atol=1e-12)


def test_recovery_against_truth_over_seeds_agrees_with_the_predicted_uncertainty(nominal, poses):
    """Truth drawn in the identifiable parameters (the rest nominal, the scale held), 6 seeds: the
    estimate errors divided by the predicted σ have an RMS near 1 (two-sided), and the loop error of
    noise-free held-out rows matches the predicted one."""
    q1, q2s = poses
    free = analyze_loop_identifiability(nominal, ChainMeasurements(q1, close_loop(nominal, q1, q2s))).free
    z_all, ratios, sig = [], [], []
    for seed in range(6):
        rng = np.random.default_rng(100 + seed)
        truth = as_built_chain(nominal, ChainTolerances(), rng, only=list(free))
        data, _, _ = simulate_chain_measurements(truth, q1[:120], q2s[:120], rng)
        res = identify_chain(nominal, data)
        assert res.success and res.free == free
        i = nominal.index(list(res.free))
        z_all.append((res.estimate - truth.parameters[i]) / res.std)
        held = ChainMeasurements(q1[120:], close_loop(truth, q1[120:], q2s[120:]))
        actual = loop_errors(res.chain, held).position_mean_mm
        predicted = res.predicted_loop_error_mm(held, include_noise=False).mean()
        ratios.append(actual / predicted)
        sig.append(res.sigma_position_mm)
    z = np.concatenate(z_all)
    rms = float(np.sqrt(np.mean(z**2)))
    assert 0.75 < rms < 1.3, rms
    assert np.mean(np.abs(z) > 3) < 0.02
    assert 0.6 < float(np.mean(ratios)) < 1.5, ratios
    # the noise level the fit sees follows from the joint-reading noise (~13 µrad): about 0.01 mm
    assert 0.005 < float(np.mean(sig)) < 0.03


def test_full_as_built_chain_closes_to_the_noise(nominal, poses, rng):
    """Every parameter of the truth drawn (dependent ones too): the fitted loop's held-out position
    error reaches the noise floor, down from the nominal error by more than 20x."""
    q1, q2s = poses
    truth = as_built_chain(nominal, ChainTolerances(), rng)
    data, _, _ = simulate_chain_measurements(truth, q1[:120], q2s[:120], rng)
    held, _, _ = simulate_chain_measurements(truth, q1[120:], q2s[120:], rng)
    res = identify_chain(nominal, data)
    before = loop_errors(nominal, held)
    after = loop_errors(res.chain, held)
    assert before.position_mean_mm > 20 * after.position_mean_mm
    assert after.position_mean_mm < 3 * res.predicted_loop_error_mm(held).mean()
    assert after.position_mean_mm > 0.3 * res.predicted_loop_error_mm(held).mean()


def test_joint_noise_default_is_the_data_sheet_figure():
    assert UR10E_JOINT_NOISE_URAD == pytest.approx(12.82, abs=0.01)


def test_bad_inputs(nominal, poses):
    q1, q2s = poses
    data = ChainMeasurements(q1[:30], close_loop(nominal, q1[:30], q2s[:30]))
    with pytest.raises(IdentificationError, match="unknown loss 'l3'"):
        identify_chain(nominal, data, loss="l3")
    with pytest.raises(IdentificationError, match="the rows determine only 6 of the 47 requested loop parameters"):
        identify_chain(nominal, data.subset([0]), free=list(analyze_loop_identifiability(nominal, data).free))
    with pytest.raises(DataError, match="rows have 6 \\+ 5 joints, the arms 6 \\+ 6"):
        identify_chain(nominal, ChainMeasurements(q1[:3], q2s[:3, :5]))
    with pytest.raises(DataError, match="non-finite q2"):
        ChainMeasurements(q1[:2], np.full((2, 6), np.nan), source="f.csv")
    with pytest.raises(DataError, match="torques of one arm only"):
        ChainMeasurements(q1[:2], q1[:2], tau1=q1[:2])
    with pytest.raises(DataError, match="rank_tol must be in"):
        analyze_loop_identifiability(nominal, data, rank_tol=2.0)
    with pytest.raises(DataError, match="scale reference 'arm9' is not a candidate"):
        analyze_loop_identifiability(nominal, data, scale_reference="arm9")
    with pytest.raises(DataError, match="no rows to evaluate"):
        loop_error_statistics(np.zeros((0, 6)))
    with pytest.raises(DataError, match="must be a finite number >= 0"):
        ChainTolerances(length_mm=-1.0)


def test_open_rows_would_make_the_reference_frame_look_identifiable(nominal, poses, rng):
    """Why the rank is decided on rows closed at the nominal chain: on rows that do not close (the
    as-built pair's, 1-20 mm open at nominal) the turn of the loop about arm 1's joint-1 axis rotates
    the error vector, so the Jacobian gains rank it does not have on closed rows."""
    from aimmcal.identification.identifiability import scaled_columns

    q1, q2s = poses
    truth = as_built_chain(nominal, ChainTolerances(), rng)
    data, _, _ = simulate_chain_measurements(truth, q1[:60], q2s[:60], rng, joint_noise_urad=0.0)
    rep = analyze_loop_identifiability(nominal, data)
    cols = [n for n in nominal.parameter_names if not nominal.is_compliance(n) and n != "arm1.joint2.a"]

    def rank(d):
        _, J = loop_jacobian(nominal, d.q1, d.q2)
        J[:, 3:] *= 1000.0
        A, _ = scaled_columns(J.reshape(-1, J.shape[-1])[:, nominal.index(cols)])
        s = np.linalg.svd(A, compute_uv=False)
        return int((s > 1e-7 * s[0]).sum())

    closed = ChainMeasurements(data.q1, close_loop(nominal, data.q1, data.q2))
    assert rank(closed) == rep.rank == 47
    assert rank(data) > 47
    # the turn about arm 1's joint-1 axis with the fixture turned along: the loop error's norm never
    # changes, its components do when the loop is open
    from aimmcal.transforms import from_xyz_euler

    step = 1e-6
    Rz = from_xyz_euler(np.zeros(3), np.array([0.0, 0.0, step]), "XYZ")
    gauge = ClosedChain.from_arms(
        nominal.arm1, nominal.arm2, T_flange1_flange2=nominal.X0, T_base1_base2=Rz @ nominal.Y0
    ).with_parameters({"arm1.joint1.theta": step})
    moved = {}
    for key, d in (("closed", closed), ("open", data)):
        r0 = loop_residuals(nominal, d.q1, d.q2)
        r1 = loop_residuals(gauge, d.q1, d.q2)
        np.testing.assert_allclose(np.linalg.norm(r1[:, :3], axis=1), np.linalg.norm(r0[:, :3], axis=1), atol=1e-9)
        moved[key] = np.abs(r1 - r0).max()
    assert moved["closed"] < 1e-9 < 1e-7 < moved["open"]


def test_robust_loss_leaves_out_corrupted_rows(nominal, poses):
    rng = np.random.default_rng(11)
    q1, q2s = poses
    truth = as_built_chain(nominal, ChainTolerances(), rng)
    data, _, _ = simulate_chain_measurements(truth, q1[:120], q2s[:120], rng)
    held, _, _ = simulate_chain_measurements(truth, q1[120:], q2s[120:], rng)
    bad = np.array(data.q2)
    bad[[5, 40, 77], 2] += 2e-3  # three rows with a 2 mrad reading error on arm 2's elbow
    corrupted = ChainMeasurements(data.q1, bad)
    plain = identify_chain(nominal, corrupted)
    robust = identify_chain(nominal, corrupted, loss="soft_l1")
    clean = identify_chain(nominal, data)
    assert set(robust.downweighted_rows) >= {5, 40, 77} and len(robust.downweighted_rows) <= 6
    e_plain, e_rob, e_clean = (loop_errors(r.chain, held).position_mean_mm for r in (plain, robust, clean))
    assert e_plain > 1.5 * e_clean
    assert e_rob < 1.1 * e_clean
