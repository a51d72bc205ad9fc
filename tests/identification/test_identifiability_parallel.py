"""Identifiability on near-parallel consecutive axes (Hayati's β, not d) and numerically zero columns."""

from __future__ import annotations

import numpy as np
import pytest

from aimmcal.identification.identifiability import (
    analyze_identifiability,
    default_keep_order,
    near_parallel_joints,
    parallel_design,
    structural_rank,
)
from aimmcal.kinematics import kuka_kr500, sample_configurations
from aimmcal.kinematics.fk import identification_jacobian
from aimmcal.kinematics.presets import universal_robot


def _cond(model, names, q):
    """Condition number of the unit-norm-column Jacobian of ``names``: a full SVD, independent of the R path."""
    J = identification_jacobian(model, q).reshape(-1, model.n_parameters)[:, model.index(list(names))]
    s = np.linalg.svd(J / np.linalg.norm(J, axis=0), compute_uv=False)
    return s[0] / s[-1]


def _tilted(model, tilt, joints=(2, 3)):
    """Axes j+1 tilted by ``tilt`` (rad) about x and by -tilt/2 about y, as a factory-calibrated arm's are."""
    return model.with_parameters(
        {**{f"joint{j}.alpha": model[f"joint{j}.alpha"] + tilt for j in joints}, **{f"joint{j}.beta": -0.5 * tilt for j in joints}}
    )


@pytest.fixture(scope="module")
def ur():
    return universal_robot("ur10e")


@pytest.fixture(scope="module")
def q_ur(ur):
    return sample_configurations(ur, 60, np.random.default_rng(11))


@pytest.mark.parametrize("tilt", [0.0, 1e-3, -1e-3, 6e-3, -6e-3])
def test_tilted_parallel_axes_keep_beta_not_d(ur, q_ur, tilt):
    nominal = analyze_identifiability(ur, q_ur)
    model = _tilted(ur, tilt)
    rep = analyze_identifiability(model, q_ur)
    assert rep.free == nominal.free  # the same set whatever the small tilt
    assert {"joint2.beta", "joint3.beta", "joint4.d"} <= set(rep.free)
    assert {"joint2.d", "joint3.d"} <= set(rep.fixed_names)
    assert "joint2.beta takes its place" in rep.reason("joint2.d") and "joint4.d" in rep.reason("joint3.d")
    assert rep.rank == len(rep.free) == 25
    # the reported condition is that of the free set at the tilted model, checked by a full SVD
    cond = _cond(model, rep.free, q_ur)
    assert rep.condition_number == pytest.approx(cond, rel=1e-6)
    assert 1.0 < cond < 20.0
    if tilt:
        # the alternative the greedy choice used to make (d instead of β) is ill-conditioned:
        # the test would fail with it
        with_d = [n for n in rep.free if n not in ("joint2.beta", "joint3.beta")] + ["joint2.d", "joint3.d"]
        assert _cond(model, with_d, q_ur) > 1e3 * cond


def test_tilted_kr500_axes_2_3(rng):
    kr = kuka_kr500()
    q = sample_configurations(kr, 40, rng)
    nominal = analyze_identifiability(kr, q)
    for tilt in (1e-3, -1e-3):
        rep = analyze_identifiability(_tilted(kr, tilt, joints=(2,)), q)
        assert rep.free == nominal.free and "joint2.beta" in rep.free and "joint2.d" not in rep.free
        assert rep.condition_number < 2 * nominal.condition_number


def test_near_parallel_joints_and_design(ur):
    assert near_parallel_joints(ur) == (2, 3)
    assert near_parallel_joints(kuka_kr500()) == (2,)
    # a tilt below sin φ = 0.1 is near-parallel, above is not; β counts as α does
    assert near_parallel_joints(ur.with_parameters({"joint2.alpha": 0.09})) == (2, 3)
    assert near_parallel_joints(ur.with_parameters({"joint2.beta": -0.11})) == (3,)
    assert near_parallel_joints(ur.with_parameters({"joint3.alpha": np.pi - 0.05})) == (2, 3)  # anti-parallel
    assert parallel_design(ur) is ur
    d = parallel_design(_tilted(ur, 4e-3).with_parameters({"joint3.alpha": np.pi - 0.02}))
    assert d["joint2.alpha"] == 0.0 and d["joint2.beta"] == 0.0 and d["joint3.alpha"] == pytest.approx(np.pi, abs=0)
    assert d["joint4.alpha"] == ur["joint4.alpha"] and d["joint2.a"] == ur["joint2.a"]
    order = default_keep_order(ur)
    # Hayati's redundant d come after the base and the other β
    assert order.index("joint1.beta") < order.index("joint2.d") and order.index("joint3.d") > order.index("base.rz")
    assert order.index("joint2.beta") < order.index("base.x")


def test_numerically_zero_columns_are_not_counted_in_the_rank(ur, q_ur):
    # the TCP 1e-13 mm off the joint-6 axis: joint6.theta's column is rounding noise, not a direction
    model = ur.with_parameters({"joint6.a": -2e-13})
    rep = analyze_identifiability(model, q_ur)
    assert "zero column" in rep.reason("joint6.theta")
    assert rep.rank == len(rep.free) == analyze_identifiability(ur, q_ur).rank
    assert structural_rank(model, candidates=model.geometric_parameter_names) == rep.structural_rank == rep.rank
    # a real offset gives it a column again (the tool point absorbs it)
    assert "tool" in analyze_identifiability(ur.with_parameters({"tool.x": 50.0}), q_ur).reason("joint6.theta")
