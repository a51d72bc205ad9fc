"""Every result of identification is an aimmcal.result.Result: success (bool), status (str), message (str)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aimmcal.errors import DataError, IdentificationError
from aimmcal.identification.axyb import solve_axyb
from aimmcal.identification.base_tool import fit_base_tool_positions
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import identify_joint
from aimmcal.identification.plausibility import check_plausibility
from aimmcal.identification.variance import BlockDiagonal, variance_factor_test
from aimmcal.kinematics import kuka_kr500, kuka_kr500_paper_truth, sample_configurations
from aimmcal.result import Result
from aimmcal.simulation.tcp import measure_tcp
from aimmcal.transforms import from_xyz_euler
from aimmcal.workflow.variance import VarianceTest, weighted_fit


def _vocabulary(r: Result) -> None:
    assert isinstance(r, Result)
    assert isinstance(r.success, bool) and isinstance(r.status, str) and isinstance(r.message, str)


@pytest.fixture(scope="module")
def fitted():
    nominal, truth = kuka_kr500(), kuka_kr500_paper_truth()
    rng = np.random.default_rng(4)
    q = sample_configurations(nominal, 40, rng)
    data = measure_tcp(truth, q, rng, noise_mm=0.05)
    data = Measurements(q, data.p_world, sigma_mm=np.full(40, 0.05))
    return nominal, data, identify_joint(nominal, data)


def test_calibration_result_keeps_the_solver_code_beside_the_status(fitted):
    nominal, data, res = fitted
    _vocabulary(res)
    _vocabulary(res.identifiability)
    assert res.success and res.solver_status > 0 and res.status == "converged"
    assert res.identifiability.status == "rank_deficient" and "parameters identifiable" in res.identifiability.message
    stalled = dataclasses.replace(res, solver_status=0, success=False)
    assert stalled.status == "not_converged"
    with pytest.raises(IdentificationError, match="^fit: "):
        stalled.require(source="fit")


def test_plausibility_require_is_result_require_with_the_large_change_option(fitted):
    nominal, data, res = fitted
    v = check_plausibility(nominal, res, data)
    _vocabulary(v)
    assert v.require() is v
    bad = dataclasses.replace(v, success=False, status="implausible", message="implausible calibration: x")
    with pytest.raises(IdentificationError, match=r"^m\.csv: implausible calibration: x; --allow-large-changes accepts it$"):
        bad.require(source="m.csv")
    with pytest.raises(DataError, match="accepts it"):
        bad.require(DataError)
    assert bad.require(allow_large_changes=True) is bad


def test_the_one_variance_test_carries_the_reweighting(fitted):
    nominal, data, res = fitted
    assert VarianceTest is type(variance_factor_test(res.jacobian, res.residuals.ravel(), np.eye(120) * 0.0025))
    C = BlockDiagonal.diagonal(np.full(120, 0.0025))
    fit, t = weighted_fit(lambda d: identify_joint(nominal, d), data, {"all": np.eye(120) * 0.0025})
    _vocabulary(t)
    assert t.chi2 == t.statistic and t.significance == t.alpha and t.passed == t.success
    assert set(t.components) == {"all"} and t.verdict.startswith("χ² test")
    assert t.verdict.endswith("re-weighting") == t.reweighted and np.isfinite(t.initial_p_value)
    plain = variance_factor_test(res.jacobian, res.residuals.ravel(), C)
    assert plain.reweighted is False and np.isnan(plain.initial_p_value)
    _, untested = weighted_fit(lambda d: identify_joint(nominal, d), data, {})
    assert untested.success and untested.status == "untested" and np.isnan(untested.statistic)


def test_base_tool_and_axyb_results(fitted):
    nominal, data, _ = fitted
    _vocabulary(fit_base_tool_positions(nominal, data))
    rng = np.random.default_rng(0)
    X = from_xyz_euler([10.0, -5.0, 120.0], [0.1, -0.2, 0.3])
    Y = from_xyz_euler([1500.0, 200.0, 0.0], [0.0, 0.0, 1.2])
    B = from_xyz_euler(rng.uniform(-800, 800, (6, 3)), rng.uniform(-2, 2, (6, 3)))
    A = Y @ B @ np.linalg.inv(X)
    refined, closed = solve_axyb(A, B), solve_axyb(A, B, refine=False)
    _vocabulary(refined)
    assert refined.success and refined.status == "converged" and refined.solver_status > 0
    assert closed.success and closed.status == "closed_form" and closed.solver_status == 0
