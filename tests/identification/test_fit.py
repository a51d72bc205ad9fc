import numpy as np
import pytest

from aimmcal.errors import DataError, IdentificationError
from aimmcal.evaluation import evaluate
from aimmcal.identification.base_tool import fit_base_tool_positions
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import identify_joint
from aimmcal.identification.identifiability import analyze_identifiability, default_keep_order
from aimmcal.identification.paper import identify_paper
from aimmcal.identification.pipeline import calibrate
from aimmcal.kinematics import (
    identification_jacobian,
    kuka_kr500,
    kuka_kr500_paper_truth,
    sample_configurations,
    tcp_position,
)
from aimmcal.simulation.tcp import measure_tcp


@pytest.fixture(scope="module")
def nominal():
    return kuka_kr500()


def identifiable_truth(nominal, q, rng, scale=1.0):
    """A truth whose errors lie only in the parameters the analysis keeps free."""
    report = analyze_identifiability(nominal, q)
    delta = {}
    for name in report.free:
        delta[name] = nominal[name] + scale * (rng.normal(0, np.deg2rad(0.05)) if nominal.is_angular(name) else rng.normal(0, 0.5))
    return nominal.with_parameters(delta), report


def test_rank_matches_independent_svd(nominal, rng):
    q = sample_configurations(nominal, 40, rng)
    report = analyze_identifiability(nominal, q)
    J = identification_jacobian(nominal, q).reshape(-1, nominal.n_parameters)
    Js = J / np.linalg.norm(J, axis=0)
    assert report.rank == np.linalg.matrix_rank(Js, tol=1e-7 * np.linalg.norm(Js, 2)) == 27
    free = nominal.index(list(report.free))
    assert np.linalg.matrix_rank(Js[:, free]) == len(report.free) == report.rank
    assert len(report.free) + len(report.fixed) == nominal.n_parameters
    reasons = {f.name: f.reason for f in report.fixed}
    assert "joint1.d" in reasons["base.z"]
    assert "joint1.theta" in reasons["base.rz"]
    assert "joint3.d" in reasons["joint2.d"]
    assert all("tool" in reasons[f"joint6.{k}"] for k in ("theta", "d", "alpha", "a", "beta"))
    assert "joint2.beta" in report.free  # Hayati's β for the parallel axes 2–3
    # pose data make the last link and base rotation (partly) identifiable: 4R + 6 = 30
    assert analyze_identifiability(nominal, q, kind="pose").rank == 30


def test_keep_order_is_deterministic_and_documented(nominal):
    order = default_keep_order(nominal)
    assert order[:3] == ["tool.x", "tool.y", "tool.z"]
    assert order.index("joint3.d") < order.index("joint2.d")
    assert order.index("joint2.beta") < order.index("base.x") < order.index("joint1.beta")
    assert sorted(order) == sorted(nominal.parameter_names)


def test_zero_column_is_reported():
    m = kuka_kr500().with_parameters({"tool.x": 0.0, "tool.y": 0.0})
    q = sample_configurations(m, 30, np.random.default_rng(1))
    report = analyze_identifiability(m, q, candidates=["joint6.theta", "joint1.d"])
    assert report.reason("joint6.theta").startswith("zero column")
    assert report.reason("base.x") == "not a candidate (fixed by the user)"


def test_noise_free_recovery_of_identifiable_parameters(nominal, rng):
    q = sample_configurations(nominal, 50, rng)
    truth, report = identifiable_truth(nominal, q, rng)
    res = identify_joint(nominal, Measurements(q, tcp_position(truth, q)))
    assert res.free == report.free
    err = res.model.parameters - truth.parameters
    k = np.where(nominal.angular_mask, np.rad2deg(1.0), 1.0)
    assert np.abs(err * k).max() < 1e-6  # mm and degrees
    assert res.rms_mm < 1e-8


def test_noise_free_paper_truth_validation_error(nominal, rng):
    truth = kuka_kr500_paper_truth()
    q = sample_configurations(nominal, 50, rng)
    qv = sample_configurations(nominal, 200, rng)
    pv = tcp_position(truth, qv)
    for result in (
        identify_joint(nominal, Measurements(q, tcp_position(truth, q))),
        identify_paper(nominal, Measurements(q, tcp_position(truth, q))),
    ):
        ev = evaluate(nominal, result.model, qv, pv)
        assert ev.after.max < 1e-6, result.method
        assert ev.before.mean > 2.0


def test_uncertainty_matches_scatter(nominal):
    """Normalised parameter errors over seeds have unit variance (covariance is honest)."""
    rng = np.random.default_rng(7)
    q = sample_configurations(nominal, 60, rng)
    truth, _ = identifiable_truth(nominal, q, rng)
    z = []
    achieved, predicted = [], []
    qv = sample_configurations(nominal, 100, rng)
    for _ in range(25):
        data = measure_tcp(truth, q, rng, noise_mm=0.1)
        res = identify_joint(nominal, data)
        idx = nominal.index(list(res.free))
        z.append((res.estimate - truth.parameters[idx]) / res.std)
        achieved.append(np.linalg.norm(tcp_position(truth, qv) - tcp_position(res.model, qv), axis=1).mean())
        predicted.append(res.predicted_error_mm(qv).mean())
    z = np.array(z)
    assert 0.75 < (z**2).mean() < 1.3
    assert abs(np.mean(achieved) / np.mean(predicted) - 1) < 0.15


def test_sigma_hat_and_variance_factor(nominal, rng):
    truth = kuka_kr500_paper_truth()
    q = sample_configurations(nominal, 80, rng)
    res = identify_joint(nominal, measure_tcp(truth, q, rng, noise_mm=0.05))
    assert res.sigma_hat == pytest.approx(0.05, rel=0.2)
    assert res.variance_factor == pytest.approx(1.0, rel=0.4)


def test_robust_loss_reports_outlier(nominal, rng):
    truth = kuka_kr500_paper_truth()
    q = sample_configurations(nominal, 50, rng)
    data = measure_tcp(truth, q, rng, noise_mm=0.05)
    p = data.p_world.copy()
    p[17] += [25.0, 0.0, 0.0]
    bad = Measurements(q, p, rows=np.arange(2, 52))
    res = identify_joint(nominal, bad, loss="soft_l1")
    assert res.downweighted_rows == (19,)
    plain = identify_joint(nominal, bad)
    assert plain.downweighted_rows == ()
    # the robust fit is not dragged by the outlier: against the truth on held-out poses
    qv = sample_configurations(nominal, 100, rng)
    err = {
        name: np.linalg.norm(tcp_position(r.model, qv) - tcp_position(truth, qv), axis=1).mean()
        for name, r in (("robust", res), ("plain", plain))
    }
    assert err["robust"] < 0.1 < 0.5 < err["plain"]  # measured 0.041 and 1.27 mm


def test_too_few_poses(nominal, rng):
    q = sample_configurations(nominal, 8, rng)
    with pytest.raises(IdentificationError, match="8 usable poses give 24 equations for 27"):
        identify_joint(nominal, Measurements(q, tcp_position(nominal, q), source="f.csv"))
    with pytest.raises(IdentificationError, match="unknown loss"):
        identify_joint(nominal, Measurements(q, tcp_position(nominal, q)), loss="l0")
    with pytest.raises(DataError, match="3 joint columns but the robot has 6"):
        identify_joint(nominal, Measurements(q[:, :3], tcp_position(nominal, q)))


def test_base_tool_initialiser(nominal, rng):
    truth = kuka_kr500_paper_truth()
    q = sample_configurations(nominal, 30, rng)
    fit = fit_base_tool_positions(
        truth.with_parameters({"base.x": 0.0, "base.rz": 1.0, "tool.z": 0.0}), Measurements(q, tcp_position(truth, q))
    )
    np.testing.assert_allclose(fit.model.T_world_base, truth.T_world_base, atol=1e-8)
    np.testing.assert_allclose(fit.tool_point, [149.5, 120.3, 201.1], atol=1e-8)
    assert fit.linear_rms_mm < 1e-6
    with pytest.raises(IdentificationError, match=">= 13 poses"):
        fit_base_tool_positions(nominal, Measurements(q[:5], tcp_position(truth, q[:5])))
    same_wrist = np.repeat(q[:1], 20, axis=0)
    same_wrist[:, 0] += np.linspace(0, 1, 20)  # only joint 1 moves: flange orientation spans a 1-D family
    with pytest.raises(IdentificationError, match="do not vary enough"):
        fit_base_tool_positions(nominal, Measurements(same_wrist, tcp_position(truth, same_wrist)))


def test_measurements_validation():
    q = np.zeros((3, 6))
    with pytest.raises(DataError, match="row 1: non-finite position"):
        Measurements(q, np.array([[0, 0, 0], [np.inf, 0, 0], [0, 0, 0.0]]), rows=[0, 1, 2])
    R = np.stack([np.eye(3)] * 3)
    R[2, 0, 0] = 2.0
    with pytest.raises(DataError, match="not orthonormal.*index 2"):
        Measurements(q, np.zeros((3, 3)), R_world=R)
    with pytest.raises(DataError, match=r"p_world must be \(3, 3\)"):
        Measurements(q, np.zeros((2, 3)))


def test_pipeline_duplicates_and_outliers(nominal, rng):
    truth = kuka_kr500_paper_truth()
    q = sample_configurations(nominal, 60, rng)
    data = measure_tcp(truth, q, rng, noise_mm=0.05)
    q2 = q.copy()
    q2[10] = q2[3]
    with pytest.raises(DataError, match="rows 3 and 10 have the same joint values"):
        calibrate(nominal, Measurements(q2, data.p_world, source="m.csv"), rng=rng)
    p = data.p_world.copy()
    p[5, 2] += 40.0
    with pytest.raises(DataError, match=r"m.csv:105: gross outlier"):
        calibrate(
            nominal,
            Measurements(q, p, rows=np.arange(100, 160), source="m.csv"),
            rng=np.random.default_rng(0),
            split=np.array(["calibration"] * 50 + ["validation"] * 10),
        )
    run = calibrate(
        nominal,
        Measurements(q, p, rows=np.arange(100, 160), source="m.csv"),
        rng=np.random.default_rng(0),
        split=np.array(["calibration"] * 50 + ["validation"] * 10),
        robust=True,
    )
    assert run.result.downweighted_rows == (105,)
    assert run.after.mean < 0.1 < run.before.mean


def test_correlated_errors_full_covariance(nominal):
    """Measurements sharing a per-group bias (a base station's pose error): generalised least squares
    with the full covariance gives honest uncertainties; pretending independence is overconfident."""
    rng = np.random.default_rng(11)
    groups, per, s_bias, s_ind = 8, 8, 0.05, 0.01
    q = sample_configurations(nominal, groups * per, rng)
    truth, _ = identifiable_truth(nominal, q, rng)
    g = np.repeat(np.arange(groups), per)
    C = (s_ind**2) * np.eye(3 * len(q)) + (s_bias**2) * np.kron((g[:, None] == g[None, :]).astype(float), np.eye(3))
    z_full, z_diag = [], []
    p_true = tcp_position(truth, q)
    for _ in range(20):
        p = p_true + rng.normal(0, s_bias, (groups, 3))[g] + rng.normal(0, s_ind, p_true.shape)
        full = identify_joint(nominal, Measurements(q, p, covariance_mm2=C))
        diag = identify_joint(nominal, Measurements(q, p, sigma_mm=np.full(len(q), np.hypot(s_bias, s_ind))))
        idx = nominal.index(list(full.free))
        z_full.append((full.estimate - truth.parameters[idx]) / full.std)
        z_diag.append((diag.estimate - truth.parameters[idx]) / diag.std)
    assert 0.6 < np.mean(np.square(z_full)) < 1.5
    assert np.mean(np.square(z_diag)) > 1.1 * np.mean(np.square(z_full))


def test_covariance_validation():
    q = np.zeros((2, 6))
    with pytest.raises(DataError, match=r"covariance_mm2 must be finite \(6, 6\)"):
        Measurements(q, np.zeros((2, 3)), covariance_mm2=np.eye(3))
    with pytest.raises(DataError, match="not positive definite"):
        Measurements(q, np.zeros((2, 3)), covariance_mm2=-np.eye(6))
    m = Measurements(np.zeros((3, 6)) + np.arange(3)[:, None], np.zeros((3, 3)), covariance_mm2=np.diag(np.arange(1.0, 10.0)))
    np.testing.assert_allclose(np.diag(m.subset([2, 0]).covariance_mm2), [7, 8, 9, 1, 2, 3])


@pytest.mark.parametrize("loss", ["soft_l1", "huber", "cauchy"])
def test_memory_bounded_robust_pass_reaches_scipys_robust_solution(nominal, loss, monkeypatch):
    """The IRLS robust pass on the reduced problem against scipy's robust loss on the full one.

    Seeds 0–2, 5 % of the rows moved by 5–20 mm: the same rows are left out, and the estimates agree
    to 1e-5 of their standard deviation (both stop at their own tolerances).
    """
    import aimmcal.identification.fit as fit

    truth = kuka_kr500_paper_truth()
    for seed in range(3):
        rng = np.random.default_rng(seed)
        q = sample_configurations(nominal, 80, rng)
        data = measure_tcp(truth, q, rng, noise_mm=0.05)
        p = data.p_world.copy()
        bad = rng.choice(80, 4, replace=False)
        u = rng.normal(size=(4, 3))
        p[bad] += rng.uniform(5.0, 20.0, (4, 1)) * u / np.linalg.norm(u, axis=1, keepdims=True)
        d = Measurements(q, p)
        new = identify_joint(nominal, d, loss=loss)
        with monkeypatch.context() as m:
            m.setattr(fit, "REDUCE_BLOCK", 0)  # the full-matrix path, scipy's robust loss
            old = identify_joint(nominal, d, loss=loss)
        assert new.downweighted_rows == old.downweighted_rows
        assert set(bad) <= set(new.downweighted_rows)
        assert new.free == old.free
        gap = np.abs(new.estimate - old.estimate) / old.std
        assert gap.max() < 1e-5, (seed, gap.max())  # measured ≤ 6.2e-7
