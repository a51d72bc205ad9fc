"""The plausibility gate as a pure function: passes good fits, names each kind of wrong data."""

import dataclasses

import numpy as np
import pytest

from aimmcal.errors import IdentificationError
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import identify_joint
from aimmcal.identification.plausibility import (
    PlausibilityLimits,
    arm_reach_mm,
    check_plausibility,
    likely_cause,
    whitened_ratio,
)
from aimmcal.kinematics import kuka_kr500, kuka_kr500_paper_truth
from aimmcal.kinematics.compliance import LoadModel, effective_joints
from aimmcal.kinematics.fk import tcp_position
from aimmcal.kinematics.sampling import sample_configurations


def simulated(n, rng, noise=0.02):
    nominal = kuka_kr500()
    q = sample_configurations(nominal, n, rng)
    p = tcp_position(kuka_kr500_paper_truth(), q) + rng.normal(0, noise, (n, 3))
    return nominal, Measurements(q, p, sigma_mm=np.full(n, noise), source="m.csv")


@pytest.fixture(scope="module")
def good():
    nominal, data = simulated(60, np.random.default_rng(7))
    return nominal, data, identify_joint(nominal, data)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_good_fits_pass_with_a_ratio_near_one(seed):
    nominal, data = simulated(50, np.random.default_rng(seed))
    v = check_plausibility(nominal, identify_joint(nominal, data), data)
    assert v.success and v.status == "plausible" and v.problems == () and v.warnings == ()
    assert 0.7 < v.residual_ratio < 1.3  # stated σ is the true σ
    assert v.require() is v


def test_whitened_ratio_matches_an_independent_computation(good, rng):
    nominal, data, result = good
    r = rng.normal(0, 1, (len(data), 3))
    C = np.diag(np.repeat(data.sigma_mm**2, 3))
    with_cov = Measurements(data.q, data.p_world, covariance_mm2=C, source="c")
    expected = np.sqrt(((r / data.sigma_mm[:, None]) ** 2).sum() / (r.size - 5))
    assert whitened_ratio(data, r, 5, assumed_sigma_mm=1.0) == pytest.approx(expected, rel=1e-12)
    assert whitened_ratio(with_cov, r, 5, assumed_sigma_mm=1.0) == pytest.approx(expected, rel=1e-9)
    bare = Measurements(data.q, data.p_world, source="b")
    assert whitened_ratio(bare, r, 5, assumed_sigma_mm=2.0) == pytest.approx(np.sqrt((r**2).sum() / (r.size - 5)) / 2)


def test_not_converged_is_an_error_even_when_large_changes_are_allowed(good):
    nominal, data, result = good
    v = check_plausibility(nominal, dataclasses.replace(result, solver_status=0, message="The maximum number ..."), data)
    assert v.status == "not_converged" and not v.success
    with pytest.raises(IdentificationError, match="^m.csv: the joint fit did not converge after"):
        v.require(allow_large_changes=True, source="m.csv")


@pytest.mark.parametrize(
    ("name", "change", "ok"),
    [
        ("joint2.a", 64.0, True),
        ("joint2.a", 66.0, False),  # 5 % of 1300 mm = 65 mm
        ("joint2.d", 19.0, True),
        ("joint2.d", -21.0, False),  # nominal 0: 20 mm
        ("joint3.alpha", np.deg2rad(4.9), True),
        ("joint3.alpha", np.deg2rad(-5.1), False),
        ("tool.z", 499.0, True),
        ("tool.z", 501.0, False),
    ],
)
def test_parameter_bounds_on_both_sides(good, name, change, ok):
    nominal, data, result = good
    model = result.model.with_parameters({name: nominal[name] + change})
    p = tcp_position(model, data.q) + (data.p_world - tcp_position(result.model, data.q))
    moved = Measurements(data.q, p, sigma_mm=data.sigma_mm, source="m.csv")
    r = dataclasses.replace(result, model=model, residuals=moved.p_world - tcp_position(model, data.q))
    v = check_plausibility(nominal, r, moved)
    assert v.success is ok, v.message
    if not ok:
        assert v.problems[0].name == name and v.status == "implausible"
        with pytest.raises(IdentificationError, match=f"implausible calibration: {name} changed by .*--allow-large"):
            v.require()
        assert v.require(allow_large_changes=True) is v


def test_base_beyond_the_measured_volume(good):
    nominal, data, result = good
    far = result.model.with_parameters({"base.x": result.model["base.x"] + 2 * arm_reach_mm(nominal)})
    v = check_plausibility(nominal, dataclasses.replace(result, model=far), data)
    assert [p.kind for p in v.problems] == ["base"] and "beyond the arm's reach" in v.message


def test_residual_far_above_sigma(good):
    nominal, data, result = good
    lim = PlausibilityLimits()
    v = check_plausibility(nominal, dataclasses.replace(result, residuals=result.residuals * 12), data)
    assert v.problems[0].kind == "residual" and v.problems[0].value > lim.residual_ratio
    assert check_plausibility(nominal, dataclasses.replace(result, residuals=result.residuals * 8), data).success
    # no stated σ: 0.5 mm is assumed
    bare = Measurements(data.q, data.p_world, source="b")
    assert check_plausibility(nominal, dataclasses.replace(result, residuals=np.full((60, 3), 4.0)), bare).success
    assert not check_plausibility(nominal, dataclasses.replace(result, residuals=np.full((60, 3), 6.0)), bare).success


def test_few_poses_warn(rng):
    nominal, data = simulated(10, rng)
    v = check_plausibility(nominal, identify_joint(nominal, data), data)
    assert v.success and "27 parameters from 10 poses (30 equations)" in v.warnings[0]


def test_likely_causes(rng):
    nominal, data = simulated(40, rng)
    assert "positions in metres" in likely_cause(nominal, Measurements(data.q, data.p_world / 1000))
    big = nominal.with_parameters(nominal.parameters * np.where(nominal.angular_mask, 1.0, 1000.0))
    assert "declares units: {length: m}" in likely_cause(big, data)
    assert "look like radians" in likely_cause(nominal, Measurements(np.deg2rad(data.q), data.p_world))
    assert "columns are swapped" in likely_cause(nominal, Measurements(data.q, data.p_world[:, [1, 0, 2]]))
    q = data.q.copy()
    q[3, 0] = 1e300
    assert "q1 is outside its limits [-185, 185]° on 1 row(s) (first: row 3, 5.72958e+301°)" in likely_cause(
        nominal, Measurements(q, data.p_world)
    )
    assert likely_cause(nominal, data).startswith("check the units")


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_any_measurement_frame_is_plausible_but_metres_are_not(seed):
    """A tracker's frame anywhere (base fitted from the data) passes; the same data in metres fail."""
    from scipy.spatial.transform import Rotation

    from aimmcal.identification.pipeline import calibrate

    rng = np.random.default_rng(seed)
    nominal, data = simulated(60, rng)
    R = Rotation.random(random_state=seed).as_matrix()
    t = rng.uniform(-20_000, 20_000, 3)
    p = data.p_world @ R.T + t
    run = calibrate(nominal, Measurements(data.q, p, sigma_mm=data.sigma_mm, source="t.csv"), rng=rng)
    assert run.plausibility.success and 0.6 < run.plausibility.residual_ratio < 1.5
    assert run.after.mean < 0.05
    with pytest.raises(IdentificationError, match="^t.csv: implausible calibration: .*positions in metres"):
        calibrate(nominal, Measurements(data.q, p / 1000, source="t.csv"), rng=rng)


# --- compliance and targets ------------------------------------------------------------------

LOAD = LoadModel(payload_kg=300.0, payload_com_mm=(0.0, 0.0, 150.0), link_masses_kg=[0, 400, 250, 60, 30, 10])
TARGETS = {"A": (150.0, 120.0, 200.0), "B": (-80.0, 60.0, 150.0)}


def compliant_data(n, rng, nominal, noise=0.02):
    truth = (
        kuka_kr500_paper_truth()
        .with_targets(TARGETS)
        .with_load(LOAD, reference=nominal)
        .with_parameters({"joint2.c": 3e-7, "joint3.c": 5e-7})
    )
    q = sample_configurations(nominal, n, rng)
    target = rng.choice(["", "A", "B"], n)
    p = tcp_position(truth, q, target=target) + rng.normal(0, noise, (n, 3))
    return Measurements(q, p, sigma_mm=np.full(n, noise), target=target, source="m.csv")


@pytest.fixture(scope="module")
def compliant():
    rng = np.random.default_rng(11)
    nominal = kuka_kr500().with_targets(TARGETS).with_load(LOAD)
    data, val = compliant_data(60, rng, nominal), compliant_data(20, rng, nominal)
    return nominal, data, val, identify_joint(nominal, data, compliance=(2, 3))


def moved_fit(result, data, model):
    """``result`` with ``model`` and data moved so that the residuals stay the same."""
    codes = model.target_codes(data.target)
    p = tcp_position(model, data.q, target=codes) + (data.p_world - tcp_position(result.model, data.q, target=codes))
    moved = dataclasses.replace(data, p_world=p)
    return dataclasses.replace(result, model=model), moved


def test_compliance_and_targets_pass_with_held_out_rows_on_their_targets(compliant):
    nominal, data, val, result = compliant
    assert {"joint2.c", "joint3.c", "tool[A].x"} <= set(result.free)
    v = check_plausibility(nominal, result, data, validation=val)
    assert v.success and v.problems == () and v.warnings == (), v.message
    assert 0.7 < v.residual_ratio < 1.3
    # held-out rows are judged on their own targets: read as the TCP they are ~200 mm off
    as_tcp = dataclasses.replace(val, target=None)
    assert check_plausibility(nominal, result, data, validation=as_tcp).problems[0].kind == "validation_residual"


@pytest.mark.parametrize(("deflection_deg", "ok"), [(4.9, True), (5.1, False), (-4.9, True), (-5.1, False)])
def test_compliance_bounded_by_the_joint_deflection_it_causes(compliant, deflection_deg, ok):
    nominal, data, _, result = compliant
    # the deflection of joint 2 per unit compliance at the measured poses: q_eff − q with c2 = 1
    unit = result.model.with_parameters({n: 0.0 for n in result.model.compliance_parameter_names} | {"joint2.c": 1.0})
    tau_max = np.abs(effective_joints(unit, data.q) - data.q)[:, 1].max()
    c = nominal["joint2.c"] + np.deg2rad(deflection_deg) / tau_max
    r, moved = moved_fit(result, data, result.model.with_parameters({"joint2.c": c}))
    v = check_plausibility(nominal, r, moved)
    assert v.success is ok, v.message
    if not ok:
        assert v.problems[0].kind == "compliance" and v.problems[0].name == "joint2.c"
        assert v.problems[0].value == pytest.approx(5.1, rel=1e-9)
        with pytest.raises(
            IdentificationError,
            match=r"implausible calibration: joint2.c = .* rad/\(N·m\) changes "
            r"joint 2's deflection by up to 5.1°",
        ):
            v.require()
    elif deflection_deg < 0:  # a compliance that lifts the joint against gravity: a warning
        assert "joint2.c = " in v.warnings[0] and "is negative" in v.warnings[0]


def test_small_negative_compliance_does_not_warn(compliant):
    nominal, data, _, result = compliant
    unit = result.model.with_parameters({n: 0.0 for n in result.model.compliance_parameter_names} | {"joint3.c": 1.0})
    tau_max = np.abs(effective_joints(unit, data.q) - data.q)[:, 2].max()
    for deg, warns in ((-0.009, False), (-0.011, True)):
        r, moved = moved_fit(result, data, result.model.with_parameters({"joint3.c": np.deg2rad(deg) / tau_max}))
        v = check_plausibility(nominal, r, moved)
        assert v.success and any("joint3.c" in w for w in v.warnings) is warns


@pytest.mark.parametrize(("change", "ok"), [(499.0, True), (-501.0, False)])
def test_target_points_bounded_like_the_tool(compliant, change, ok):
    nominal, data, _, result = compliant
    r, moved = moved_fit(result, data, result.model.with_parameters({"tool[B].y": nominal["tool[B].y"] + change}))
    v = check_plausibility(nominal, r, moved)
    assert v.success is ok, v.message
    if not ok:
        assert [(p.kind, p.name) for p in v.problems] == [("tool", "tool[B].y")]


def test_reach_counts_the_farthest_target():
    m = kuka_kr500().with_targets({"far": (0.0, 0.0, 3000.0)})
    d = m.as_dict()
    arm = sum(abs(d[f"joint{j}.{k}"]) for j in range(1, 7) for k in "ad")
    assert arm_reach_mm(m) == pytest.approx(arm + 3000.0, rel=1e-12)
    assert arm_reach_mm(kuka_kr500()) == pytest.approx(arm + np.linalg.norm([d[f"tool.{k}"] for k in "xyz"]), rel=1e-12)
