"""ISO 9283 AP/RP: hand-computed values, invariances, the test cube, the measurement file and its errors."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from aimmcal.cli import main
from aimmcal.errors import DataError
from aimmcal.identification.data import Measurements
from aimmcal.io.measurements import write_measurements
from aimmcal.iso9283 import (
    POSE_NAMES,
    cube_test_positions,
    iso9283_figures,
    iso9283_from_measurements,
    iso9283_of_arm,
    iso9283_test_configurations,
    orientation_accuracy,
    orientation_repeatability,
    pose_repeatability,
)
from aimmcal.kinematics.fk import forward_kinematics
from aimmcal.kinematics.presets import kuka_kr500, kuka_kr500_paper_truth
from aimmcal.simulation.arm import AsBuiltArm
from aimmcal.simulation.budget import ErrorBudget
from aimmcal.transforms import rot_z

Q0 = np.deg2rad([0.0, 20.0, 10.0, 0.0, 60.0, 0.0])


def _task(rng, n=20, spread_deg=12.0):
    """Task configurations clustered around Q0 (a task volume, as a machining cell has)."""
    return Q0 + np.deg2rad(rng.uniform(-spread_deg, spread_deg, (n, 6)))


def test_hand_computed_example():
    # one pose, three cycles along x: barycentre (2, 0, 0); l = 2, 0, 2; l̄ = 4/3; S_l = sqrt(4/3)
    x = np.array([[[0.0, 0, 0]], [[2.0, 0, 0]], [[4.0, 0, 0]]])
    R = rot_z(np.array([1e-3, 3e-3, 5e-3]))[:, None, :3, :3]  # c = 1, 3, 5 mrad about world z
    r = iso9283_figures(x, [[1.0, 1.0, 0.0]], attained_R=R, commanded_R=np.eye(3)[None])
    p = r.poses[0]
    assert p.AP_mm == pytest.approx(np.sqrt(2.0), rel=1e-12)
    np.testing.assert_allclose(p.AP_xyz_mm, [1.0, -1.0, 0.0], atol=1e-12)
    assert p.RP_mm == pytest.approx(4.0 / 3.0 + 3.0 * np.sqrt(4.0 / 3.0), rel=1e-12)
    np.testing.assert_allclose(p.AP_abc_rad, [0.0, 0.0, 3e-3], atol=1e-12)  # c̄ − c_c
    np.testing.assert_allclose(p.RP_abc_rad, [0.0, 0.0, 6e-3], atol=1e-12)  # 3 S_c, S_c = 2 mrad
    assert (r.AP_mm, r.RP_mm, r.cycles) == (p.AP_mm, p.RP_mm, 3)
    d = r.to_dict()
    assert d["poses"] == 1 and d["cycles"] == 3 and d["per_pose"][0]["name"] == "P1"
    assert d["RP_abc_deg"][2] == pytest.approx(np.rad2deg(6e-3))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_rp_invariant_to_a_rigid_motion_of_all_points(seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(0.0, 0.05, (7, 5, 3)) + rng.uniform(-2000, 2000, (5, 3))
    R = Rotation.random(random_state=rng).as_matrix()
    t = rng.uniform(-5000, 5000, 3)
    np.testing.assert_allclose(pose_repeatability(x @ R.T + t), pose_repeatability(x), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(pose_repeatability(x + t), pose_repeatability(x), rtol=1e-9, atol=1e-12)
    # orientation RP does not depend on a common tool-side rotation of all attained orientations
    Ra = Rotation.from_rotvec(rng.normal(0, 1e-3, (7, 5, 3)).reshape(-1, 3)).as_matrix().reshape(7, 5, 3, 3)
    Ra = Rotation.random(5, random_state=rng).as_matrix() @ Ra
    np.testing.assert_allclose(orientation_repeatability(Ra @ R), orientation_repeatability(Ra), rtol=1e-7, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_ap_of_the_commanded_poses_is_zero_and_ap_is_the_offset(seed):
    rng = np.random.default_rng(seed)
    c = rng.uniform(-2000, 2000, (5, 3))
    Rc = Rotation.random(5, random_state=rng).as_matrix()
    r = iso9283_figures(np.broadcast_to(c, (4, 5, 3)), c, attained_R=np.broadcast_to(Rc, (4, 5, 3, 3)), commanded_R=Rc)
    assert r.AP_mm == pytest.approx(0.0, abs=1e-9) and r.RP_mm == pytest.approx(0.0, abs=1e-9)
    assert np.abs(r.AP_abc_rad).max() < 1e-9 and r.RP_abc_rad.max() < 1e-9
    # a constant offset d (position) and a small constant rotation w (world axes): AP = |d|, AP_abc = w
    d = rng.normal(0, 1.0, 3)
    w = rng.normal(0, 1e-3, 3)
    Rw = Rotation.from_rotvec(w).as_matrix()
    r = iso9283_figures(np.broadcast_to(c + d, (4, 5, 3)), c, attained_R=np.broadcast_to(Rw @ Rc, (4, 5, 3, 3)), commanded_R=Rc)
    np.testing.assert_allclose([p.AP_mm for p in r.poses], np.linalg.norm(d), rtol=1e-9)
    np.testing.assert_allclose(
        orientation_accuracy(np.broadcast_to(Rw @ Rc, (4, 5, 3, 3)), Rc), np.tile(w, (5, 1)), rtol=1e-9, atol=1e-15
    )


def test_cube_test_configurations_reach_the_cube(rng):
    m = kuka_kr500()
    tq = _task(rng)
    t = iso9283_test_configurations(m, tq)
    assert t.reached.all()
    p = forward_kinematics(m, tq)[:, :3, 3]
    assert t.edge_mm == pytest.approx(min(0.8 * np.ptp(p, axis=0).min(), 1000.0))
    centre = p[np.argmin(np.linalg.norm(p - p.mean(axis=0), axis=1))]  # the task TCP nearest the mean
    np.testing.assert_allclose(t.T_world_tcp[:, :3, 3], cube_test_positions(centre, t.edge_mm), atol=1e-9)
    np.testing.assert_allclose(forward_kinematics(m, t.q), t.T_world_tcp, atol=1e-6)
    # "after": another model commands the same poses
    u = iso9283_test_configurations(kuka_kr500_paper_truth(), tq, commanded=t.T_world_tcp)
    assert u.reached.all() and u.edge_mm == pytest.approx(t.edge_mm)
    np.testing.assert_allclose(forward_kinematics(kuka_kr500_paper_truth(), u.q), t.T_world_tcp, atol=1e-6)
    assert iso9283_test_configurations(m, tq, 300.0).edge_mm == 300.0
    with pytest.raises(DataError, match="cube edge must be > 0"):
        iso9283_test_configurations(m, tq, 0.0)
    with pytest.raises(DataError, match=r"commanded poses must be \(5, 4, 4\)"):
        iso9283_test_configurations(m, tq, commanded=np.eye(4))


def test_simulated_arm_ap_before_after_and_rp(rng):
    """The as-built KR500: RP in its data-sheet class; AP with the true geometry far below the nominal's."""
    nominal, truth = kuka_kr500(), kuka_kr500_paper_truth()
    arm = AsBuiltArm(truth, ErrorBudget().arm)
    tq = _task(rng)
    before_test = iso9283_test_configurations(nominal, tq)
    after_test = iso9283_test_configurations(truth, tq, commanded=before_test.T_world_tcp)
    visit = lambda q, r: arm.T_world_tcp(q, 0.0, r)  # noqa: E731
    before = iso9283_of_arm(visit, before_test, rng)
    after = iso9283_of_arm(visit, after_test, rng)
    assert 0.04 <= before.RP_mm <= 0.12 and 0.04 <= after.RP_mm <= 0.12
    assert before.AP_mm > 1.0  # the nominal model's geometric error (mm)
    assert after.AP_mm < 0.25 * before.AP_mm  # left: compliance and the barycentre's spread
    assert before.RP_abc_rad is not None and after.RP_abc_rad.max() < np.deg2rad(0.01)
    with pytest.raises(DataError, match="at least 2 cycles"):
        iso9283_of_arm(visit, before_test, rng, cycles=1)
    far = iso9283_test_configurations(nominal, tq, 20000.0)
    with pytest.raises(DataError, match="not reached by the model's IK"):
        iso9283_of_arm(visit, far, rng)


# --- the measurement file ---------------------------------------------------------------------


def _iso_csv(path, rng, *, cycles=5, noise=0.03, orientation=False, drop=None, edit=None):
    """An ISO 9283 measurement file of the as-built KR500 commanded by the nominal model."""
    nominal, truth = kuka_kr500(), kuka_kr500_paper_truth()
    test = iso9283_test_configurations(nominal, _task(rng))
    q = np.tile(test.q, (cycles, 1))
    T = forward_kinematics(truth, q)
    p = T[:, :3, 3] + rng.normal(0, noise, (len(q), 3))
    m = Measurements(q=q, p_world=p, R_world=T[:, :3, :3] if orientation else None)
    write_measurements(path, nominal, m)
    lines = path.read_text().splitlines()
    header = next(i for i, s in enumerate(lines) if not s.startswith("#"))
    lines[header] += ",pose,cycle"
    for k in range(len(q)):
        lines[header + 1 + k] += f",{POSE_NAMES[k % 5]},{k // 5 + 1}"
    if edit:
        lines = edit(lines, header)
    if drop is not None:
        del lines[header + 1 + drop]
    path.write_text("\n".join(lines) + "\n")
    return test, p.reshape(cycles, 5, 3), (T[:, :3, :3].reshape(cycles, 5, 3, 3) if orientation else None)


def test_iso9283_command_equals_the_library(tmp_path, rng, capsys):
    csv = tmp_path / "iso.csv"
    test, att, R = _iso_csv(csv, rng, orientation=True)
    j = tmp_path / "iso.json"
    assert main(["iso9283", "--robot", "kuka-kr500", "--data", str(csv), "--json", str(j)]) == 0
    out, err = capsys.readouterr()
    assert "worst" in out and "the standard asks for 30" in err
    doc = json.loads(j.read_text())["iso9283"]
    ref = iso9283_figures(att, test.T_world_tcp[:, :3, 3], attained_R=R, commanded_R=test.T_world_tcp[:, :3, :3])
    assert doc["poses"] == 5 and doc["cycles"] == 5
    # the file holds joint values to repr precision: the commanded positions agree to well below a µm
    assert doc["AP_mm"] == pytest.approx(ref.AP_mm, abs=1e-6) and doc["RP_mm"] == pytest.approx(ref.RP_mm, abs=1e-9)
    np.testing.assert_allclose(doc["RP_abc_deg"], np.rad2deg(ref.RP_abc_rad), atol=1e-9)
    assert doc["AP_mm"] > 1.0  # the nominal model vs the paper's truth


def _swap_pose(lines, header, k, value):
    cells = lines[header + 1 + k].split(",")
    cells[-2] = value
    lines[header + 1 + k] = ",".join(cells)
    return lines


def _set_q1(lines, header, k, delta):
    cells = lines[header + 1 + k].split(",")
    cells[0] = repr(float(cells[0]) + delta)
    lines[header + 1 + k] = ",".join(cells)
    return lines


def _xyz(lines, header, f):
    """x, y, z of every row through ``f`` (issue 24: positions in metres, another frame)."""
    head = lines[header].split(",")
    idx = [head.index(c) for c in ("x", "y", "z")]
    for k in range(header + 1, len(lines)):
        cells = lines[k].split(",")
        for i, j in enumerate(idx):
            cells[j] = repr(f(float(cells[j]), i))
        lines[k] = ",".join(cells)
    return lines


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"cycles": 1}, r"at least 2 cycles, got 1"),
        (
            {"edit": lambda L, h: _xyz(L, h, lambda v, i: v / 1000)},
            r"iso\.csv: P\d: the attained positions are on average \d+\.?\d* mm from the commanded TCP .*bound 100 mm.*in mm",
        ),
        (
            {"edit": lambda L, h: _xyz(L, h, lambda v, i: v + (2000.0 if i == 0 else 0.0))},
            r"iso\.csv: P\d: the attained positions are on average 200\d\.?\d* mm from the commanded TCP",
        ),
        (
            {
                "edit": lambda L, h: [
                    s.replace(",P4,", ",P2,") if i > h and s.endswith(",P4," + s.split(",")[-1]) else s for i, s in enumerate(L)
                ]
            },
            r"pose\(s\) P4 missing",
        ),
        ({"drop": 7}, r"cycle 2 has no P3"),
        ({"edit": lambda L, h: _swap_pose(L, h, 6, "P1")}, r"iso\.csv:\d+: P1 of cycle 2 given twice \(first on line"),
        ({"edit": lambda L, h: _swap_pose(L, h, 3, "P6")}, r"iso\.csv:\d+: pose must be one of P1, .*got 'P6'"),
        (
            {"edit": lambda L, h: [s + ",speed" if i == h else (s + ",1" if i > h else s) for i, s in enumerate(L)]},
            r"unknown column\(s\) \['speed'\]",
        ),
        (
            {"edit": lambda L, h: [s.rsplit(",", 1)[0] for s in L[: h + 1]] + [s.rsplit(",", 1)[0] for s in L[h + 1 :]]},
            r"missing column\(s\) \['cycle'\]",
        ),
        (
            {"edit": lambda L, h: [s[: s.rindex(",") + 1] + "two" if i == h + 4 else s for i, s in enumerate(L)]},
            r"iso\.csv:\d+: cycle must be an integer >= 1, got 'two'",
        ),
        ({"edit": lambda L, h: _set_q1(L, h, 12, 0.5)}, r"iso\.csv:\d+: commanded q1 of P3 differs by 0\.5"),
    ],
)
def test_iso9283_command_errors(tmp_path, rng, capsys, kwargs, match):
    csv = tmp_path / "iso.csv"
    _iso_csv(csv, rng, **kwargs)
    assert main(["iso9283", "--robot", "kuka-kr500", "--data", str(csv)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert re.search(match, err), err


def test_iso9283_refuses_target_rows(rng):
    m = Measurements(q=np.tile(Q0, (10, 1)), p_world=np.zeros((10, 3)), target=np.array(["smr1"] * 10), source="f.csv")
    with pytest.raises(DataError, match=r"f\.csv:\d+: ISO 9283 measures the TCP; target 'smr1'"):
        iso9283_from_measurements(kuka_kr500(), m, np.tile(POSE_NAMES, 2), np.repeat(["1", "2"], 5))


def test_figures_of_all_poses_equal_each_pose_alone(rng):
    x = rng.normal(0.0, 0.05, (6, 5, 3)) + rng.uniform(-2000, 2000, (5, 3))
    c = x.mean(axis=0) + rng.normal(0, 0.5, (5, 3))
    R = Rotation.from_rotvec(rng.normal(0, 1e-3, (30, 3))).as_matrix().reshape(6, 5, 3, 3)
    Rc = Rotation.random(5, random_state=rng).as_matrix()
    R = R @ Rc
    all_ = iso9283_figures(x, c, attained_R=R, commanded_R=Rc)
    for i in range(5):
        one = iso9283_figures(x[:, i : i + 1], c[i : i + 1], attained_R=R[:, i : i + 1], commanded_R=Rc[i : i + 1]).poses[0]
        p = all_.poses[i]
        assert (one.AP_mm, one.RP_mm) == pytest.approx((p.AP_mm, p.RP_mm), rel=1e-12)
        np.testing.assert_allclose(one.RP_abc_rad, p.RP_abc_rad, rtol=1e-9)
        np.testing.assert_allclose(one.AP_abc_rad, p.AP_abc_rad, rtol=1e-9, atol=1e-15)
    with pytest.raises(DataError, match="orientations need both attained_R and commanded_R"):
        iso9283_figures(x, c, attained_R=R)
    with pytest.raises(DataError, match="do not match positions"):
        iso9283_figures(x, c, attained_R=R[:3], commanded_R=Rc)
    with pytest.raises(DataError, match="2 names for 5 poses"):
        iso9283_figures(x, c, names=("A", "B"))
    with pytest.raises(DataError, match=r"cycles >= 2, poses, 3, 3"):
        orientation_repeatability(R[:1])
