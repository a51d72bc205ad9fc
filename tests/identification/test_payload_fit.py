"""The payload's centre of mass ``payload.x/y/z``: model parameters, robot files, identification."""

import dataclasses

import numpy as np
import pytest

from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import identify_joint
from aimmcal.identification.identifiability import analyze_identifiability
from aimmcal.identification.plausibility import check_plausibility
from aimmcal.io.robot_file import load_robot, save_robot
from aimmcal.kinematics import kuka_kr500, kuka_kr500_paper_truth, sample_configurations, tcp_position
from aimmcal.kinematics.compliance import GRAVITY, LoadModel, gravity_torques, payload_torque_gradient

DOCUMENTED = LoadModel(payload_kg=130.0, payload_com_mm=(0.0, 0.0, 250.0), link_masses_kg=[0, 420, 310, 60, 40, 15])
COM_TRUE = {"payload.x": 40.0, "payload.y": -25.0}
# no joint-6 term: its moment is zero at the documented centre of mass on the flange axis, so the trial cannot
# start it (the procedure leaves it out likewise)
C_TRUE = {"joint2.c": 4e-8, "joint3.c": 7e-8, "joint4.c": 2.5e-7, "joint5.c": 3.3e-7}


def truth_model(nominal):
    """The paper's truth with compliances and a payload off the flange axis (τ from the nominal geometry)."""
    return kuka_kr500_paper_truth().with_load(DOCUMENTED, reference=nominal).with_parameters({**C_TRUE, **COM_TRUE})


def test_parameters_exist_only_with_a_payload_mass():
    assert kuka_kr500().payload_parameter_names == ()
    assert kuka_kr500().with_load(LoadModel()).payload_parameter_names == ()  # the unit load has none
    m = kuka_kr500().with_load(DOCUMENTED)
    assert m.payload_parameter_names == ("payload.x", "payload.y", "payload.z")
    np.testing.assert_array_equal(m.payload_com(), [0.0, 0.0, 250.0])
    assert not set(m.payload_parameter_names) & set(m.geometric_parameter_names)
    assert m.non_geometric_parameter_names[-3:] == m.payload_parameter_names


def test_torques_are_linear_in_the_centre_of_mass_with_the_stated_gradient(rng):
    m = kuka_kr500().with_load(DOCUMENTED)
    q = sample_configurations(m, 30, rng)
    D = payload_torque_gradient(m, q)
    dc = rng.normal(0.0, 50.0, 3)
    moved = m.with_parameters(dict(zip(m.payload_parameter_names, m.payload_com() + dc, strict=True)))
    # exactly linear: the change of every moment is the gradient times the shift
    np.testing.assert_allclose(gravity_torques(moved, q) - gravity_torques(m, q), D @ dc, rtol=0, atol=1e-9)
    # independent check of the size: a lateral shift of 1 mm of 130 kg changes no moment by more than m g · 1 mm
    assert np.abs(D).max() <= 130.0 * GRAVITY / 1000.0 + 1e-12
    assert np.abs(D[..., 0, :]).max() < 1e-12  # a vertical joint 1 feels no gravity moment


def test_robot_file_keeps_the_identified_centre_of_mass(tmp_path):
    m = kuka_kr500().with_load(DOCUMENTED).with_parameters({**C_TRUE, **COM_TRUE})
    save_robot(m, tmp_path / "r.yaml")
    back = load_robot(tmp_path / "r.yaml")
    np.testing.assert_allclose(back.payload_com(), [40.0, -25.0, 250.0], rtol=0, atol=1e-12)
    q = sample_configurations(m, 20, np.random.default_rng(4))
    np.testing.assert_allclose(tcp_position(back, q), tcp_position(m, q), rtol=0, atol=1e-6)
    # with_targets keeps it too (the model is rebuilt)
    np.testing.assert_array_equal(m.with_targets({"A": (1.0, 2.0, 3.0)}).payload_com(), m.payload_com())


def test_columns_vanish_without_compliance_and_are_identifiable_with_it(rng):
    m = kuka_kr500().with_load(DOCUMENTED)
    q = sample_configurations(m, 60, rng)
    cands = [*m.geometric_parameter_names, "payload.x", "payload.y"]
    rep = analyze_identifiability(m, q, candidates=cands)
    assert rep.reason("payload.x").startswith("zero column")
    rep = analyze_identifiability(m.with_parameters(C_TRUE), q, candidates=cands)
    assert {"payload.x", "payload.y"} <= set(rep.free)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noise_free_recovery_of_the_payload_is_exact(seed):
    """Compliances first (their trial), then the centre of mass across the flange axis with them."""
    nominal = kuka_kr500().with_load(DOCUMENTED)
    truth = truth_model(nominal)
    q = sample_configurations(nominal, 80, np.random.default_rng(seed))
    data = Measurements(q, tcp_position(truth, q))
    first = identify_joint(nominal, data, compliance=(2, 3, 4, 5, 6))
    assert first.rms_mm > 1e-4  # the documented centre of mass cannot explain the wrist's moments
    # start from the trial's compliances on the nominal placement (the load's reference geometry is then the
    # one the truth's moments were computed from, so the fit's model family holds the truth exactly)
    start = nominal.with_parameters({n: first.model[n] for n in nominal.compliance_parameter_names})
    r = identify_joint(
        nominal,
        data,
        initial=start,
        compliance=(2, 3, 4, 5, 6),
        candidates=[*nominal.geometric_parameter_names, "payload.x", "payload.y"],
    )
    assert {"payload.x", "payload.y"} <= set(r.free)
    for name, v in COM_TRUE.items():
        assert r.model[name] == pytest.approx(v, abs=1e-6)
    for name, v in C_TRUE.items():
        assert r.model[name] == pytest.approx(v, rel=1e-7)
    assert r.rms_mm < 1e-8


def test_noisy_centre_of_mass_is_within_its_predicted_std():
    nominal = kuka_kr500().with_load(DOCUMENTED)
    truth = truth_model(nominal)
    z = []
    for seed in range(6):
        rng = np.random.default_rng(seed)
        q = sample_configurations(nominal, 80, rng)
        data = Measurements(q, tcp_position(truth, q) + rng.normal(0.0, 0.02, (80, 3)), sigma_mm=np.full(80, 0.02))
        first = identify_joint(nominal, data, compliance=(2, 3, 4, 5, 6))
        r = identify_joint(
            nominal,
            data,
            initial=first.model,
            compliance=(2, 3, 4, 5, 6),
            candidates=[*nominal.geometric_parameter_names, "payload.x", "payload.y"],
        )
        z += [(r.model[n] - v) / r.std_of(n) for n, v in COM_TRUE.items()]
    z = np.array(z)
    assert np.all(np.abs(z) < 4.0)
    assert 0.3 < np.sqrt(np.mean(z**2)) < 2.0  # two-sided: the stated std is neither far too small nor too large


def test_plausibility_bounds_the_centre_of_mass(rng):
    nominal = kuka_kr500().with_load(DOCUMENTED)
    q = sample_configurations(nominal, 40, rng)
    data = Measurements(q, tcp_position(nominal, q), sigma_mm=np.full(40, 0.02))
    r = identify_joint(nominal, data, free=["base.x"])
    far = dataclasses.replace(r, model=r.model.with_parameters({"payload.y": 260.0}))
    problems = check_plausibility(nominal, far, data).problems
    assert any(p.name == "payload.y" and "payload centre of mass" in p.message for p in problems)
