"""Identification of joint compliances and of several targets per pose (identify_joint, calibrate)."""

import numpy as np
import pytest

from aimmcal.errors import DataError, IdentificationError
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import identify_joint
from aimmcal.identification.identifiability import analyze_identifiability
from aimmcal.identification.pipeline import calibrate
from aimmcal.kinematics import (
    JointSpec,
    KinematicModel,
    kuka_kr500,
    kuka_kr500_paper_truth,
    sample_configurations,
    tcp_position,
)
from aimmcal.kinematics.compliance import LoadModel

LOAD = LoadModel(payload_kg=300.0, payload_com_mm=(0.0, 0.0, 150.0), link_masses_kg=[0, 400, 250, 60, 30, 10])
C_TRUE = {"joint2.c": 3e-7, "joint3.c": 5e-7}
TARGETS = {"A": (150.0, 120.0, 200.0), "B": (-80.0, 60.0, 150.0), "C": (20.0, -140.0, 90.0)}


def truth_model(nominal):
    """The paper's truth with compliances; τ from the nominal geometry (what the fit freezes)."""
    return kuka_kr500_paper_truth().with_load(LOAD, reference=nominal).with_parameters(C_TRUE)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noise_free_compliance_recovery_is_exact(seed):
    nominal = kuka_kr500().with_load(LOAD)
    truth = truth_model(nominal)
    q = sample_configurations(nominal, 50, np.random.default_rng(seed))
    r = identify_joint(nominal, Measurements(q, tcp_position(truth, q)), compliance=(2, 3))
    assert {"joint2.c", "joint3.c"} <= set(r.free) and len(r.free) == 29
    for name, v in C_TRUE.items():
        assert r.model[name] == pytest.approx(v, rel=1e-9)
    assert r.rms_mm < 1e-9
    q_val = sample_configurations(nominal, 100, np.random.default_rng(seed + 100))
    assert np.abs(tcp_position(r.model, q_val) - tcp_position(truth, q_val)).max() < 1e-8
    rigid = identify_joint(kuka_kr500(), Measurements(q, tcp_position(truth, q)))
    assert rigid.rms_mm > 0.1  # the geometry alone cannot absorb 300 kg of deflection


def test_noisy_compliance_estimates_are_within_their_predicted_std():
    nominal = kuka_kr500().with_load(LOAD)
    truth = truth_model(nominal)
    z = []
    for seed in range(6):
        rng = np.random.default_rng(seed)
        q = sample_configurations(nominal, 60, rng)
        p = tcp_position(truth, q) + rng.normal(0.0, 0.02, (60, 3))
        r = identify_joint(nominal, Measurements(q, p), compliance=(2, 3))
        for name, v in C_TRUE.items():
            assert 0 < r.std_of(name) < 0.2 * v  # well determined: a 300 kg payload moves the TCP by mm
            z.append((r.model[name] - v) / r.std_of(name))
        assert r.sigma_hat == pytest.approx(0.02, rel=0.25)
    z = np.array(z)
    assert 0.2 < np.mean(z**2) < 3.0  # 12 standardised errors: chi² / dof near 1
    assert np.abs(z).max() < 4.0


def test_compliance_without_a_load_uses_the_unit_load(rng):
    nominal = kuka_kr500()
    q = sample_configurations(nominal, 40, rng)
    truth = kuka_kr500_paper_truth().with_load(LoadModel(), reference=nominal).with_parameters({"joint2.c": 2e-4})
    r = identify_joint(nominal, Measurements(q, tcp_position(truth, q)), compliance=[2])
    assert r.model.load.is_unit_load and r.nominal.compliance_parameter_names == tuple(f"joint{j}.c" for j in range(1, 7))
    assert r.model["joint2.c"] == pytest.approx(2e-4, rel=1e-9)
    assert r.model["joint3.c"] == 0.0 and "joint3.c" not in r.free
    assert r.identifiability.reason("joint3.c").startswith("joint compliance: not asked for")


def test_compliances_are_not_default_candidates_and_stay_fixed(rng):
    nominal = kuka_kr500().with_load(LOAD).with_parameters({"joint2.c": 1e-7})
    q = sample_configurations(nominal, 40, rng)
    report = analyze_identifiability(nominal, q)
    assert not set(report.free) & set(nominal.compliance_parameter_names)
    r = identify_joint(nominal, Measurements(q, tcp_position(nominal, q)))
    assert r.model["joint2.c"] == 1e-7 and r.rms_mm < 1e-9
    both = analyze_identifiability(nominal, q, candidates=[*nominal.geometric_parameter_names, "joint2.c", "joint1.c"])
    assert "joint2.c" in both.free
    assert both.reason("joint1.c").startswith("zero column")  # no gravity moment about the vertical axis 1


def test_compliance_errors(rng):
    nominal = kuka_kr500()
    q = sample_configurations(nominal, 30, rng)
    data = Measurements(q, tcp_position(nominal, q))
    for bad in ((0,), (7,), ("2",), (True,)):
        with pytest.raises(IdentificationError, match="compliance joints are 1-based joint numbers 1..6"):
            identify_joint(nominal, data, compliance=bad)
    slide = JointSpec("hayati", "prismatic", {"theta": 0.0, "d": 0.0, "alpha": 0.0, "a": 100.0}, (0.0, 500.0))
    arm = KinematicModel.from_joints("slide-arm", [nominal.joint_spec(0), slide, nominal.joint_spec(1)], tool=(0.0, 0.0, 100.0))
    qa = np.random.default_rng(0).uniform(arm.joint_limits[:, 0], arm.joint_limits[:, 1], (30, 3))
    with pytest.raises(IdentificationError, match="joint 2 is prismatic: only revolute joints have a compliance"):
        identify_joint(arm, Measurements(qa, tcp_position(arm, qa)), compliance=(2,))


def targets_data(nominal_targets, truth, n, rng, noise=0.0, with_tcp=False):
    q = sample_configurations(nominal_targets, n, rng)
    ids = ["A", "B", "C"] + ([""] if with_tcp else [])
    target = np.array(ids * (n // len(ids) + 1))[:n]
    p = tcp_position(truth, q, target=target) + rng.normal(0.0, noise, (n, 3)) if noise else tcp_position(truth, q, target=target)
    return Measurements(q, p, target=target, source="sim")


@pytest.mark.parametrize("seed", [3, 4])
def test_noise_free_multi_target_recovery_is_exact(seed):
    rng = np.random.default_rng(seed)
    nominal = kuka_kr500().with_targets(TARGETS)
    true_points = {t: np.array(p) + rng.normal(0, 2.0, 3) for t, p in TARGETS.items()}
    truth = kuka_kr500_paper_truth().with_targets(true_points)
    data = targets_data(nominal, truth, 60, rng)
    r = identify_joint(nominal, data)
    # 24 arm/base parameters + 3 points of 3 coordinates; tool.* is never measured (zero column)
    assert len(r.free) == 33 and set(r.model.target_parameter_names) <= set(r.free)
    assert r.identifiability.reason("tool.x").startswith("zero column")
    # the points absorb the last link (a rigid change of the flange frame): their distances are exact
    est = {t: np.array([r.model[f"tool[{t}].{a}"] for a in "xyz"]) for t in TARGETS}
    for s, t in (("A", "B"), ("A", "C"), ("B", "C")):
        d_true = np.linalg.norm(true_points[s] - true_points[t])
        assert np.linalg.norm(est[s] - est[t]) == pytest.approx(d_true, abs=1e-8)
    q_val = sample_configurations(nominal, 50, rng)
    for t in TARGETS:
        err = tcp_position(r.model, q_val, target=[t] * 50) - tcp_position(truth, q_val, target=[t] * 50)
        assert np.abs(err).max() < 1e-8


def test_multi_target_with_compliance_noise_free(rng):
    nominal = kuka_kr500().with_targets(TARGETS).with_load(LOAD)
    truth = kuka_kr500_paper_truth().with_targets(TARGETS).with_load(LOAD, reference=nominal).with_parameters(C_TRUE)
    data = targets_data(nominal, truth, 60, rng, with_tcp=True)
    r = identify_joint(nominal, data, compliance=(2, 3))
    assert len(r.free) == 38  # 24 arm/base, the TCP and 3 targets (3 each), 2 compliances
    for name, v in C_TRUE.items():
        assert r.model[name] == pytest.approx(v, rel=1e-9)
    sub = data.subset(data.target == "B")
    assert set(sub.target) == {"B"} and len(sub) == 15


def test_unknown_target_in_data_names_the_row(rng):
    nominal = kuka_kr500().with_targets({"A": (0.0, 0.0, 100.0)})
    q = sample_configurations(nominal, 20, rng)
    data = Measurements(q, tcp_position(nominal, q), target=["A"] * 19 + ["Z"], rows=np.arange(2, 22), source="f.csv")
    with pytest.raises(DataError, match=r"f.csv:21: unknown target 'Z'"):
        identify_joint(nominal, data)
    with pytest.raises(DataError, match=r"target must be \(20,\) ids"):
        Measurements(q, tcp_position(nominal, q), target=["A"])


def test_calibrate_pipeline_with_targets_and_compliance(rng):
    """calibrate: base initialised from the most measured target, compliance freed, validation per target."""
    nominal = kuka_kr500().with_targets(TARGETS)
    truth = (
        kuka_kr500_paper_truth()
        .with_targets(TARGETS)
        .with_load(LoadModel(), reference=nominal)
        .with_parameters({"joint2.c": 2e-5, "joint3.c": 4e-5})
    )  # unit load (as fitted): 1 kg at the TCP
    data = targets_data(nominal, truth, 90, rng, noise=0.01)
    run = calibrate(nominal.with_base(np.eye(4)), data, rng=rng, compliance=(2, 3))
    assert run.before.mean > 100 and run.after.mean < 0.05  # the nominal base was the identity
    assert run.result.model.load.is_unit_load
    assert run.result.model["joint2.c"] == pytest.approx(2e-5, rel=0.05)
    geometric = calibrate(nominal.with_base(np.eye(4)), data, rng=np.random.default_rng(0))
    assert geometric.after.mean > 2 * run.after.mean
    with pytest.raises(DataError, match="--compliance needs --method joint"):
        calibrate(nominal, data, rng=rng, compliance=(2,), method="paper")


def test_paper_and_pose_methods_refuse_targets(rng):
    from aimmcal.identification.paper import identify_paper
    from aimmcal.identification.pose import identify_pose

    nominal = kuka_kr500().with_targets({"A": (0.0, 0.0, 100.0)})
    q = sample_configurations(nominal, 20, rng)
    data = Measurements(q, tcp_position(nominal, q), target=["A"] * 20, source="sim")
    with pytest.raises(IdentificationError, match="sim: identify_paper fits one tool point"):
        identify_paper(nominal, data)
    with pytest.raises(IdentificationError, match="sim: identify_pose fits one tool point"):
        identify_pose(nominal, data, orientation_sigma_rad=1e-4)
