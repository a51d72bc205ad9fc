"""Design on a factory-calibrated UR (tilted near-parallel axes 2-4): finite relaxation weights,
and a numerically singular information refused with a one-line DataError instead of NaN."""

from __future__ import annotations

import numpy as np
import pytest

from aimmcal.design import design_poses, design_problem, relaxation_bound, select_design
from aimmcal.design.criteria import MAX_INFORMATION_CONDITION, information_inverse
from aimmcal.errors import DataError
from aimmcal.kinematics import sample_configurations
from aimmcal.kinematics.presets import universal_robot


def _calibrated_ur(tilt):
    """A UR10e whose axes 2-3-4 are tilted by ``tilt`` rad (as the six real factory files are, 1e-4 … 8e-3)."""
    m = universal_robot("ur10e")
    return m.with_parameters(
        {
            "joint2.alpha": 0.5 * tilt,
            "joint3.alpha": tilt,
            "joint2.beta": 0.2 * tilt,
            "joint3.beta": -0.4 * tilt,
            "joint2.a": m["joint2.a"] + 0.27,
        }
    )


@pytest.fixture(scope="module")
def pools():
    g = np.random.default_rng(8)
    m = universal_robot("ur10e")
    return sample_configurations(m, 300, g), sample_configurations(m, 50, g)


@pytest.mark.parametrize("tilt", [0.0, 1e-3, -6e-3])
def test_relaxation_weights_finite_on_a_tilted_ur(pools, tilt):
    pool, task = pools
    prob = design_problem(_calibrated_ur(tilt), pool, task_q=task)
    assert "joint2.beta" in prob.free and "joint2.d" not in prob.free
    b = relaxation_bound(prob, 10)
    assert np.isfinite(b.weights).all() and b.weights.min() >= 0 and b.weights.sum() == pytest.approx(10)
    assert b.success and 0 < b.lower_bound_ms_mm2 <= b.relaxed_ms_mm2 and np.isfinite(b.relaxed_mean_mm)
    d = select_design(prob, 10, criterion="D")
    assert np.isfinite(d.value) and b.lower_bound_ms_mm2 <= prob.value("I", d.indices)
    # the tilt does not change the design problem's difficulty: the nominal's bound within 5 %
    b0 = relaxation_bound(design_problem(universal_robot("ur10e"), pool, task_q=task), 10)
    assert b.lower_bound_ms_mm2 == pytest.approx(b0.lower_bound_ms_mm2, rel=0.05)


def test_singular_information_is_a_data_error_not_nan(pools):
    pool, task = pools
    model = _calibrated_ur(6e-3)
    free = design_problem(model, pool, task_q=task).free
    # designing for d as well as β on the tilted axes: barely separable (condition² > 1e12)
    prob = design_problem(model, pool, task_q=task, free=[*free, "joint2.d", "joint3.d"])
    with pytest.raises(
        DataError,
        match=r"design: the information matrix of the 27 free parameters is numerically "
        r"singular, condition .* > 1e\+12 \(weakest direction mostly joint\d\.(d|beta)\)",
    ):
        relaxation_bound(prob, 10)


def test_information_inverse(rng):
    A = rng.normal(size=(40, 5))
    M = A.T @ A
    np.testing.assert_allclose(information_inverse(M), np.linalg.inv(M), rtol=1e-10, atol=1e-12)
    bad = np.diag([1.0, 1.0, 1.0 / (10 * MAX_INFORMATION_CONDITION)])
    with pytest.raises(
        DataError,
        match=r"numerically singular, condition 1e\+13 > 1e\+12 \(weakest direction "
        r"mostly c\)",
    ):
        information_inverse(bad, ("a", "b", "c"))
    with pytest.raises(DataError, match="condition inf"):
        information_inverse(np.diag([1.0, 0.0]))
    with pytest.raises(DataError, match="information matrix is not finite"):
        information_inverse(np.array([[1.0, np.nan], [np.nan, 1.0]]))


def test_too_few_poses_for_the_free_parameters():
    with pytest.raises(
        DataError,
        match=r"poses: 5 poses give 15 equations for the 25 free parameters; ask for at "
        r"least 9",
    ):
        design_poses(_calibrated_ur(6e-3), 5, np.random.default_rng(0), criterion="D", candidates=100, task_count=10)
