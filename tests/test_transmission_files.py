"""Transmission harmonics through everything that reads or writes a model: robot files, parameter table,
plausibility gate, URDF and UR exports; and the identification stage's choice of the terms."""

import numpy as np
import pytest
import yaml

from aimmcal.errors import DataError, IdentificationError
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import identify_joint
from aimmcal.identification.parameter_table import parameter_rows
from aimmcal.identification.plausibility import check_plausibility
from aimmcal.io.robot_file import load_robot, models_equal, robot_to_dict, save_robot
from aimmcal.io.urdf import model_to_urdf, urdf_omissions
from aimmcal.kinematics import JointSpec, KinematicModel, LoadModel, kuka_kr500, sample_configurations, tcp_position
from aimmcal.workflow.stages.identification import ModelFit, term_kept, term_significant, transmission_terms
from aimmcal.workflow.stages.options import ProcedureOptions

VALUES = {"joint2.sin1": 1.25e-4, "joint2.cos1": -4.5e-5, "joint5.sin2": 3.0e-5, "joint5.cos2": 0.0}


def geared():
    m = kuka_kr500().with_load(LoadModel(payload_kg=100.0)).with_parameters({"joint2.c": 2e-7})
    return m.with_transmission([(2, 1), (5, 2)]).with_parameters(VALUES)


def test_robot_file_round_trip(tmp_path, rng):
    m = geared()
    save_robot(m, tmp_path / "r.yaml")
    text = (tmp_path / "r.yaml").read_text(encoding="utf-8")
    assert "transmission harmonics in µrad" in text.splitlines()[0]
    d = yaml.safe_load(text)
    t = d["transmission_urad"]
    assert t.keys() == {"joint2", "joint5"} and t["joint2"] == pytest.approx({"sin1": 125.0, "cos1": -45.0}, rel=1e-14)
    assert t["joint5"] == pytest.approx({"sin2": 30.0, "cos2": 0.0}, rel=1e-14)
    back = load_robot(tmp_path / "r.yaml")
    assert models_equal(back, m, atol=1e-15) and back.transmission_terms == ((2, 1), (5, 2))
    q = sample_configurations(m, 10, rng)
    np.testing.assert_allclose(tcp_position(back, q), tcp_position(m, q), rtol=0, atol=1e-9)
    save_robot(back, tmp_path / "r2.yaml")
    assert (tmp_path / "r2.yaml").read_text(encoding="utf-8") == text
    assert "transmission_urad" not in robot_to_dict(kuka_kr500())


@pytest.mark.parametrize(
    ("patch", "match"),
    [
        ({"joint7": {"sin1": 1.0}}, r"transmission_urad.joint7: expected joint1 … joint6"),
        ({"joint2": {"sin1": "big"}}, r"transmission_urad.joint2.sin1"),
        ({"joint2": {"tan1": 1.0}}, r"transmission_urad: .*a transmission parameter is named jointJ.sinH"),
        ({"joint2": {"sin9": 1.0}}, r"transmission_urad: .*joint2.sin9: harmonic order 9 above 8"),
        ({"joint2": [1.0]}, r"transmission_urad.joint2"),
    ],
)
def test_robot_file_errors(tmp_path, patch, match):
    d = robot_to_dict(kuka_kr500())
    d["transmission_urad"] = patch
    (tmp_path / "r.yaml").write_text(yaml.safe_dump(d))
    with pytest.raises(DataError, match=match):
        load_robot(tmp_path / "r.yaml")


def test_parameter_rows_show_the_harmonics_in_microradians(rng):
    m = geared()
    q = sample_configurations(m, 40, rng)
    data = Measurements(q=q, p_world=tcp_position(m, q))
    # joint 5's term stays at its (true) value: not asked for
    r = identify_joint(m.with_parameters({"joint2.sin1": 0.0, "joint2.cos1": 0.0}), data, transmission=[(2, 1)], compliance=[2])
    rows = {row["name"]: row for row in parameter_rows(r)}
    assert rows["joint2.sin1"]["unit"] == "µrad" and rows["joint2.sin1"]["estimate"] == pytest.approx(125.0, abs=1e-3)
    assert rows["joint5.sin2"]["fixed"] is not None and rows["joint5.sin2"]["estimate"] == pytest.approx(30.0)
    assert "transmission harmonic: not asked for" in rows["joint5.sin2"]["fixed"]


def test_plausibility_bounds_the_amplitude(rng):
    m = geared()
    q = sample_configurations(m, 30, rng)
    data = Measurements(q=q, p_world=tcp_position(m, q), sigma_mm=np.full(30, 0.01))
    nominal = m.with_parameters({"joint2.sin1": 0.0, "joint2.cos1": 0.0})
    ok = identify_joint(nominal, data, transmission=[(2, 1)])
    assert check_plausibility(nominal, ok, data).success  # 0.46′: inside the 10′ bound
    big = m.with_parameters({"joint2.sin1": 3.0e-3})  # 10.3′
    data_big = Measurements(q=q, p_world=tcp_position(big, q), sigma_mm=np.full(30, 0.01))
    bad = identify_joint(nominal, data_big, transmission=[(2, 1)])
    verdict = check_plausibility(nominal, bad, data_big)
    assert not verdict.success and "joint 2's transmission harmonic of order 1 has an amplitude of 10.3" in verdict.message


@pytest.mark.filterwarnings("ignore:Gimbal lock detected")  # the KR500's joint frames at q = 0 (as for any URDF of it)
def test_urdf_and_ur_exports_say_they_cannot_carry_it():
    lines = urdf_omissions(geared())
    assert any(line.startswith("transmission error joint2.sin1 = 125 µrad, joint2.cos1 = -45 µrad") for line in lines)
    assert "not carried by URDF: transmission error" in model_to_urdf(geared())
    assert urdf_omissions(kuka_kr500().with_transmission([(2, 1)])) == []  # zero amplitudes: nothing lost


def test_ur_export_notes_the_transmission_error(tmp_path):
    from aimmcal.kinematics.presets import PRESETS
    from aimmcal.session.export import ExportRequest, export

    ur = PRESETS["ur10e"]().with_transmission([(3, 1)]).with_parameters({"joint3.sin1": 5e-5})
    save_robot(ur, tmp_path / "ur.yaml")
    out = export(ExportRequest(robot=str(tmp_path / "ur.yaml"), fmt="ur-calibration-conf", out_path=str(tmp_path / "c.conf")))
    assert any("cannot carry the transmission error joint3.sin1 = 50 µrad" in n for n in out.notes)


def test_identify_joint_transmission_errors():
    m = kuka_kr500()
    data = Measurements(q=np.zeros((20, 6)), p_world=np.zeros((20, 3)))
    with pytest.raises(IdentificationError, match=r"a transmission term is \(joint, order\)"):
        identify_joint(m, data, transmission=["j2"])
    with pytest.raises(IdentificationError, match="joints are revolute joints 1..6"):
        identify_joint(m, data, transmission=[(7, 1)])
    with pytest.raises(IdentificationError, match="orders are 1..8"):
        identify_joint(m, data, transmission=[(2, 0)])


# --- the identification stage's choice, on data of an independent planar forward model --------------

L = (800.0, 600.0)


def _planar(q, s, c, h=(1, 1)):
    """Two joints about y carrying ``s_j sin(h_j q_j) + c_j cos(h_j q_j)``: plain numpy, not the package's chain."""
    a1 = q[:, 0] + s[0] * np.sin(h[0] * q[:, 0]) + c[0] * np.cos(h[0] * q[:, 0])
    a2 = q[:, 1] + s[1] * np.sin(h[1] * q[:, 1]) + c[1] * np.cos(h[1] * q[:, 1])
    x = L[0] * np.cos(a1) + L[1] * np.cos(a1 + a2)
    z = L[0] * np.sin(a1) + L[1] * np.sin(a1 + a2)
    return np.stack([x, np.zeros_like(x), -z], axis=1)


def _planar_fit():
    joints = [
        JointSpec("mdh", "revolute", {"alpha": -np.pi / 2}, (-3.0, 3.0)),
        JointSpec("mdh", "revolute", {"a": L[0]}, (-3.0, 3.0)),
    ]
    model = KinematicModel.from_joints("planar", joints, tool=(L[1], 0.0, 0.0))
    return ModelFit(model, model, "WS")


@pytest.mark.parametrize(
    ("s", "c", "kept"),
    [
        ((0.0, 1.0e-4), (0.0, -6.0e-5), ((2, 1),)),  # 117 µrad on joint 2: found, joint 1's terms not
        ((0.0, 0.0), (0.0, 0.0), ()),  # no transmission error: no term
    ],
)
def test_the_stage_keeps_the_terms_the_data_carry(rng, s, c, kept):
    fit = _planar_fit()
    q = rng.uniform(-2.0, 2.0, (80, 2))
    data = Measurements(q=q, p_world=_planar(q, s, c) + rng.normal(0.0, 0.002, (80, 3)), sigma_mm=np.full(80, 0.002))
    assert transmission_terms(ProcedureOptions(transmission=True), fit, data) == kept
    assert transmission_terms(ProcedureOptions(transmission=False), fit, data) == ()


def test_an_implausible_amplitude_is_not_kept(rng):
    # 1 mrad = 3.4′ on joint 2, beyond the 2′ a reducer's data sheet allows: not kept (the order-2 term may
    # take up part of it, the order-1 term of that size is refused); with a 5′ bound it is kept
    fit = _planar_fit()
    q = rng.uniform(-2.0, 2.0, (80, 2))
    data = Measurements(
        q=q, p_world=_planar(q, (0.0, 1e-3), (0.0, 0.0)) + rng.normal(0.0, 0.002, (80, 3)), sigma_mm=np.full(80, 0.002)
    )
    assert (2, 1) not in transmission_terms(ProcedureOptions(transmission=True), fit, data)
    assert transmission_terms(ProcedureOptions(transmission=True, transmission_max_arcmin=5.0), fit, data) == ((2, 1),)


def test_term_kept_needs_a_determined_amplitude(rng):
    fit = _planar_fit()
    q = rng.uniform(-2.0, 2.0, (80, 2))
    data = Measurements(q=q, p_world=_planar(q, (0.0, 1e-4), (0.0, -6e-5)) + rng.normal(0.0, 0.002, (80, 3)))
    r = fit.__class__(fit.nominal, fit.start, "WS", terms=((2, 1),))(
        Measurements(q=q, p_world=data.p_world, sigma_mm=np.full(80, 0.002))
    )
    assert term_significant(r, (2, 1), 3.0) and term_kept(r, (2, 1), ProcedureOptions())
    assert not term_kept(r, (2, 1), ProcedureOptions(transmission_std_arcmin=1e-4))  # known too loosely
    assert not term_kept(r, (2, 1), ProcedureOptions(transmission_max_arcmin=0.1))  # beyond the bound
    assert not term_significant(r, (1, 2), 3.0)  # not in the fit


def test_a_selecting_fit_chooses_its_terms_on_the_data_it_is_given(rng):
    from aimmcal.workflow.stages.identification import SelectingFit

    fit = _planar_fit()
    q = rng.uniform(-2.0, 2.0, (80, 2))
    sigma = np.full(80, 0.002)
    with_term = Measurements(q=q, p_world=_planar(q, (0.0, 1e-4), (0.0, -6e-5)) + rng.normal(0.0, 0.002, (80, 3)), sigma_mm=sigma)
    without = Measurements(q=q, p_world=_planar(q, (0.0, 0.0), (0.0, 0.0)) + rng.normal(0.0, 0.002, (80, 3)), sigma_mm=sigma)
    select = SelectingFit(fit, ProcedureOptions(transmission=True))
    r = select(with_term)
    assert r.model.transmission_terms == ((2, 1),)
    np.testing.assert_allclose([r.model["joint2.sin1"], r.model["joint2.cos1"]], [1e-4, -6e-5], atol=4 * r.std.max())
    assert select(without).model.transmission_terms == ()


def test_a_six_dof_tool_keeps_the_harmonics(rng):
    from aimmcal.identification.pose import with_six_dof_tool
    from aimmcal.kinematics import forward_kinematics

    m = geared()
    q = sample_configurations(m, 10, rng)
    T = forward_kinematics(m, q)
    six = with_six_dof_tool(m, Measurements(q=q, p_world=T[:, :3, 3], R_world=T[:, :3, :3]))
    assert six.n_tool_elements == 6 and six.transmission_values() == m.transmission_values()


def _amplitudes(free, estimate, std):
    """What term_significant / term_kept read of a fit: free names, estimates, covariance, model, std."""
    from types import SimpleNamespace

    est = np.asarray(estimate, dtype=float)
    sd = np.asarray(std, dtype=float)
    model = {f"joint{j}.{f}{h}": 0.0 for j in range(1, 7) for h in (1, 2) for f in ("sin", "cos")}  # fixed at 0
    model.update(zip(free, est, strict=True))
    return SimpleNamespace(free=list(free), estimate=est, covariance=np.diag(sd**2), std=sd, model=model)


@pytest.mark.parametrize(("z", "kept"), [(2.95, False), (3.05, True)])
def test_one_free_amplitude_is_held_to_three_sigma(z, kept):
    # one free amplitude: the χ²(1) quantile of the two-sided tail of |z| ≥ 3 is 3² — the compliances' |x| ≥ 3σ
    r = _amplitudes(["joint2.sin1"], [z * 1e-5], [1e-5])
    assert bool(term_significant(r, (2, 1), 3.0)) is kept
    assert bool(term_kept(r, (2, 1), ProcedureOptions())) is kept


def test_two_free_amplitudes_are_held_to_the_same_tail():
    from scipy.stats import chi2, norm

    # both amplitudes free: the squared length against the χ²(2) quantile of the same tail (≈ 11.83 at k = 3)
    q = chi2.isf(2.0 * norm.sf(3.0), 2)
    assert q == pytest.approx(11.829, abs=1e-3)
    for d2, kept in ((0.99 * q, False), (1.01 * q, True)):
        x = np.sqrt(d2 / 2.0) * 1e-5
        r = _amplitudes(["joint3.sin2", "joint3.cos2"], [x, x], [1e-5, 1e-5])
        assert bool(term_significant(r, (3, 2), 3.0)) is kept
    none_free = _amplitudes(["joint3.sin2"], [1.0], [1e-5])  # joint 4's order 1 has no free amplitude
    assert not term_significant(none_free, (4, 1), 3.0) and not term_kept(none_free, (4, 1), ProcedureOptions())
