"""The monitor's drift test, its update and the recursive-vs-batch identity; the check files."""

import numpy as np
import pytest
from scipy.stats import chi2

from aimmcal.errors import AimmcalError, DataError
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import identify_joint
from aimmcal.identification.recursive import RecursiveState, recursive_update
from aimmcal.io.checks import read_checks, write_checks
from aimmcal.kinematics import kuka_kr500, kuka_kr500_paper_truth, sample_configurations, tcp_position
from aimmcal.simulation.arm import expanded
from aimmcal.simulation.budget import ArmErrors
from aimmcal.workflow.monitor import DriftTest, Monitor, MonitorOptions, _stacked, batch_refit, normal_score, prior_state, with_arm


@pytest.mark.parametrize(("k", "h"), [(0.5, 5.0), (0.5, 3.5), (0.25, 6.0)])
def test_one_sided_cusum_arl_matches_siegmund(k, h):
    """The Markov chain of one side against Siegmund's approximation
    ARL₀ ≈ (e^{2kb} − 2kb − 1) / (2k²), b = h + 1.166 (accurate to ~1 %)."""
    b = h + 1.166
    siegmund = (np.exp(2 * k * b) - 2 * k * b - 1) / (2 * k**2)
    assert DriftTest(k=k, h=h).one_sided_run_length() == pytest.approx(siegmund, rel=0.02)
    # the sides are mirror images; with a negligible per-check rule the scheme's rate is their sum
    t = DriftTest(alpha=1e-15, k=k, h=h)
    assert t.one_sided_run_length(-1.0) > t.one_sided_run_length(0.0) > t.one_sided_run_length(1.0)
    assert t.false_alarm_rate() == pytest.approx(2.0 / t.one_sided_run_length(), rel=1e-9)


@pytest.mark.parametrize("shift", [0.0, 1.0])
def test_two_sided_run_length_matches_simulation(shift):
    """The stated ARL (sides combined by 1/ARL = 1/ARL⁺ + 1/ARL⁻ + α) against simulated run lengths of
    the scheme: 4000 runs side by side (the recursion written out here, vectorised over the runs),
    u ~ N(shift, 1), the per-check rule firing with probability α; within 4 standard errors of the
    simulated mean plus 1 % (the combination is an approximation)."""
    test = DriftTest()
    rng = np.random.default_rng(11)
    runs = 4000
    up, down = np.zeros(runs), np.zeros(runs)
    length = np.zeros(runs, dtype=int)
    alive = np.ones(runs, dtype=bool)
    for n in range(1, 5000):
        u = rng.normal(shift, 1.0, runs)
        up, down = np.maximum(0.0, up + u - test.k), np.maximum(0.0, down - u - test.k)
        hit = alive & ((np.maximum(up, down) > test.h) | (rng.random(runs) < test.alpha))
        length[hit] = n
        alive &= ~hit
        if not alive.any():
            break
    assert not alive.any()
    se = length.std() / np.sqrt(runs)
    assert abs(length.mean() - test.average_run_length(shift)) <= 4 * se + 0.01 * length.mean()


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_false_alarm_rate_on_no_drift_checks_matches_the_stated_rate(seed):
    test = DriftTest()
    rate = test.false_alarm_rate()
    assert 0.002 < rate < 0.02  # per-check χ² at 0.2 % plus the CUSUM, within the 2 % budget of issue 11
    rng = np.random.default_rng(seed)
    n = 40_000
    dof = rng.choice([6, 9], size=n)  # checks with a missing measurement too
    u = rng.standard_normal(n)
    rest = chi2.rvs(dof - 1, random_state=rng)
    _, alarm = test.run(u, normal_score(rest, dof - 1))
    tol = 4.0 * np.sqrt(rate * (1 - rate) / n) * 1.5  # renewal process: a little more scatter than binomial
    assert abs(alarm.mean() - rate) <= tol


@pytest.mark.parametrize("sign", [1.0, -1.0])  # a warming and a cooling
def test_a_step_of_three_sigma_in_the_thermal_score_is_found_within_a_few_checks(rng, sign):
    test = DriftTest()
    delays = []
    for _ in range(40):
        u = np.concatenate([rng.standard_normal(60), rng.normal(3.0 * sign, 1.0, 40)])
        g, alarm = test.run(u, normal_score(chi2.rvs(8, size=100, random_state=rng), 8))
        after = np.flatnonzero(alarm[60:])
        delays.append(after[0] if after.size else 99)
        assert np.sign(g[60 + after[0]]) == sign  # the side that raised it
    assert np.median(delays) <= 2 and max(delays) <= 8
    # the Markov chain's ARL at a shift of the score: shorter with a larger shift
    assert test.average_run_length(3.0) < test.average_run_length(1.0) < 0.1 * test.average_run_length(0.0)


def test_normal_score_is_standard_normal():
    rng = np.random.default_rng(5)
    z = normal_score(chi2.rvs(9, size=20000, random_state=rng), 9)
    assert abs(z.mean()) < 0.05 and abs(z.std() - 1) < 0.05


def test_drift_test_rejects_bad_settings():
    with pytest.raises(AimmcalError, match="alpha must be in"):
        DriftTest(alpha=0.0)
    with pytest.raises(AimmcalError, match="need k >= 0 and h > 0"):
        DriftTest(h=0.0)
    with pytest.raises(AimmcalError, match="per_check must be"):
        MonitorOptions(per_check=0)


def _calibrated(truth, rng, n=80, sigma=0.02):
    q = sample_configurations(truth, n, rng)
    C = np.eye(3 * n) * sigma**2
    data = Measurements(
        q=q, p_world=tcp_position(truth, q) + rng.normal(0, sigma, (n, 3)), sigma_mm=np.full(n, sigma), covariance_mm2=C
    )
    return identify_joint(kuka_kr500(), data), data


def _check(truth, q, rng, sigma=0.02):
    n = len(q)
    return Measurements(
        q=q,
        p_world=tcp_position(truth, q) + rng.normal(0, sigma, (n, 3)),
        sigma_mm=np.full(n, sigma),
        covariance_mm2=np.eye(3 * n) * sigma**2,
    )


@pytest.mark.parametrize("kelvin", [4.0, -4.0])  # a warming and a cooling
def test_monitor_finds_a_thermal_step_and_the_update_follows_it(rng, kelvin):
    truth = kuka_kr500_paper_truth()
    fit, _ = _calibrated(truth, rng)
    mon = Monitor(RecursiveState.from_result(fit), MonitorOptions())
    q_task = sample_configurations(truth, 50, rng)
    warm = expanded(truth, ArmErrors(), kelvin)  # ±4 K: every length grows or shrinks by 46 ppm
    q_checks = sample_configurations(truth, 60, rng)
    for k in range(20):
        world = truth if k < 10 else warm
        mon.step(0.25 * (k + 1), _check(world, q_checks[3 * k : 3 * k + 3], rng))
    r = mon.result()
    assert not r.alarm[:10].any()
    assert r.alarm[10:13].any()  # within three checks of the step
    first = np.flatnonzero(r.alarm)[0]
    assert r.updated[first] and np.sign(r.cusum[first]) == np.sign(kelvin)  # by the side of the drift's sign
    err = lambda m: np.linalg.norm(tcp_position(m, q_task) - tcp_position(warm, q_task), axis=1).mean()  # noqa: E731
    assert err(r.state.model) < 0.5 * err(fit.model)
    assert r.models[0] is fit.model and len(r.models) == 21


def test_first_check_re_anchors_a_calibration_that_stands_for_a_cooler_arm(rng):
    """A calibration 0.7 K cooler than production: the first check takes up the offset without an alarm
    (and the ``follow_checks`` after it refine it), and no check sees a drift; without the re-anchoring the
    offset raises an alarm."""
    truth = kuka_kr500_paper_truth()
    fit, _ = _calibrated(truth, rng)
    warm = expanded(truth, ArmErrors(), 0.7)
    q_checks = sample_configurations(truth, 30, rng)
    q_task = sample_configurations(truth, 50, rng)
    err = lambda m: np.linalg.norm(tcp_position(m, q_task) - tcp_position(warm, q_task), axis=1).mean()  # noqa: E731
    results = {}
    for step in (1.0, 0.0):
        mon = Monitor(RecursiveState.from_result(fit), MonitorOptions(anchor_step_K=step))
        for k in range(10):
            mon.step(0.25 * (k + 1), _check(warm, q_checks[3 * k : 3 * k + 3], np.random.default_rng(k)))
        results[step] = mon.result()
    on, off = results[1.0], results[0.0]
    follow = MonitorOptions().follow_checks  # the anchor and the checks after it update, as after an alarm
    assert on.updated[: 1 + follow].all() and not on.alarm.any() and not on.updated[1 + follow :].any()
    assert not off.updated[0] and off.alarm.any()  # the offset looks like a drift
    assert err(on.models[1]) < 0.5 * err(fit.model)  # taken up by the first check
    with pytest.raises(AimmcalError, match="anchor_step_K must be >= 0"):
        MonitorOptions(anchor_step_K=-1.0)


def test_recursive_update_by_checks_equals_the_batch_refit(rng):
    truth = kuka_kr500_paper_truth()
    fit, cal = _calibrated(truth, rng)
    start = batch_refit(fit.model, tuple(fit.free), cal)
    checks = [_check(truth, sample_configurations(truth, 3, rng), rng) for _ in range(8)]
    rec = start
    for d in checks:
        rec = recursive_update(rec, d)
    batch = batch_refit(start.model, start.free, _stacked([cal, *checks]))
    q = sample_configurations(truth, 100, rng)
    assert np.abs(tcp_position(rec.model, q) - tcp_position(batch.model, q)).max() <= 1e-6


def test_recorded_checks_round_trip_and_monitor(tmp_path, rng):
    model = kuka_kr500_paper_truth()
    rows = []
    for k in range(3):
        q = sample_configurations(model, 2, rng)
        A = rng.normal(0, 0.01, (2, 3, 3))
        rows.append((0.5 * (k + 1), ("S1", "S2"), q, tcp_position(model, q), A @ A.transpose(0, 2, 1) + 1e-4 * np.eye(3)))
    p = tmp_path / "checks.csv"
    write_checks(p, rows, model)
    back = read_checks(p, model)
    assert [t for t, _, _ in back] == [0.5, 1.0, 1.5] and back[0][1] == ("S1", "S2")
    for (_, _, q, x, C), (_, _, m) in zip(rows, back, strict=True):
        np.testing.assert_allclose(m.q, q, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(m.p_world, x, rtol=1e-15)
        np.testing.assert_allclose(m.covariance_mm2[:3, :3], C[0], rtol=1e-15)
        assert np.all(m.covariance_mm2[:3, 3:] == 0)
    d = with_arm(back[0][2], model, 14e-6)
    assert np.all(np.diagonal(d.covariance_mm2) > np.diagonal(back[0][2].covariance_mm2))
    mon = Monitor(prior_state(model, sigma_mm=0.05, sigma_rad=20e-6))
    for t, _, m in back:
        mon.step(t, with_arm(m, mon.state.model, 14e-6))
    assert mon.result().time_h.tolist() == [0.5, 1.0, 1.5] and not mon.result().alarm.any()


HEADER = "time_h,station,q1,q2,q3,q4,q5,q6,x,y,z,sigma_mm"
ROW = "0.25,S1,10,20,-30,40,50,60,3500,4300,1500,0.02"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "no header line"),
        (HEADER.replace(",q6", "") + "\n", r"missing column\(s\) \['q6'\]"),
        (HEADER + ",colour\n", r"unknown column\(s\) \['colour'\]"),
        (HEADER + ",cxx,cxy,cxz,cyy,cyz,czz\n", "either sigma_mm or all six"),
        (HEADER.replace(",sigma_mm", "") + "\n", "either sigma_mm or all six"),
        (HEADER + "\n", "no data rows"),
        (HEADER + "\n" + ROW.replace(",3500,", ",abc,") + "\n", r"checks.csv:2: column 'x': not a number"),
        (HEADER + "\n" + ROW.replace(",3500,", ",nan,") + "\n", r"checks.csv:2: column 'x': not finite: 'nan'"),
        (HEADER + "\n" + ROW + "\n" + ROW.replace("0.25,", "0.1,", 1) + "\n", r"checks.csv:3: time_h must be >= 0 and never"),
        (HEADER + "\n" + ROW.replace(",0.02", ",0") + "\n", r"checks.csv:2: column 'sigma_mm' must be >="),
        (HEADER + "\n" + ROW.replace(",S1,", ",,") + "\n", r"checks.csv:2: column 'station': empty"),
        (HEADER + "\n" + ROW + ",1\n", r"checks.csv:2: 13 cells, header has 12"),
        (
            HEADER.replace(",sigma_mm", ",cxx,cxy,cxz,cyy,cyz,czz") + "\n" + ROW.replace(",0.02", ",1,2,0,1,0,1") + "\n",
            r"checks.csv:2: covariance cxx..czz is not positive definite",
        ),
    ],
)
def test_check_file_errors_name_file_and_line(tmp_path, text, match):
    p = tmp_path / "checks.csv"
    p.write_text(text)
    with pytest.raises(DataError, match=match):
        read_checks(p, kuka_kr500())


def test_thermal_direction_is_the_derivative_of_uniform_growth(rng):
    from aimmcal.workflow.monitor import thermal_direction

    model = kuka_kr500_paper_truth()
    q = sample_configurations(model, 5, rng)
    errors = ArmErrors()
    dT = 1e-3  # K: central differences of the growth by 1 ± α dT
    fd = (tcp_position(expanded(model, errors, dT), q) - tcp_position(expanded(model, errors, -dT), q)) / (
        2 * dT * errors.expansion_per_K
    )
    np.testing.assert_allclose(thermal_direction(model, q), fd, rtol=1e-6, atol=1e-6)


def test_drift_test_and_monitor_result_are_results():
    """DriftTest: success when the stated false-alarm rate is within the 2 % budget; MonitorResult:
    success when a check was measured, status alarm / no_alarm / nothing_measured."""
    t = DriftTest()
    assert t.success and t.status == "within_budget" and "1.20 %" in t.message
    loose = DriftTest(alpha=0.05)
    assert not loose.success and loose.status == "over_budget"
    with pytest.raises(AimmcalError, match="stated false-alarm rate"):
        loose.require(AimmcalError)
    m = kuka_kr500()
    mon = Monitor(prior_state(m, sigma_mm=0.05, sigma_rad=20e-6))
    mon.step(0.25, None)
    r = mon.result()
    assert not r.success and r.status == "nothing_measured" and "none measured" in r.message


def test_check_measurements_add_the_stated_inadequacy_and_reject_a_negative_one():
    from aimmcal.workflow.monitor import calibration_inadequacy_mm2, check_measurements
    from aimmcal.workflow.online import StationMeasurement

    m = kuka_kr500()
    q = np.deg2rad([10.0, 20.0, 5.0, 30.0, 40.0, 50.0])
    ms = [StationMeasurement("BS1", 0, q, np.zeros(3), None, 0, "ok", "")]
    with pytest.raises(AimmcalError, match="model inadequacy must be >= 0"):
        check_measurements(ms, m, 10e-6, inadequacy_mm2=-1.0)
    assert check_measurements([StationMeasurement("BS1", 0, q, None, None, 0, "x", "")], m, 10e-6) is None

    class Run:
        inadequacy = None

    assert calibration_inadequacy_mm2(Run()) == 0.0


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"checks_path": "c.csv"}, "--checks needs --robot"),
        ({"robot": "kuka-kr500"}, "--robot goes with --checks"),
        ({"checks_path": "c.csv", "robot": "r", "drift": "thermal-gradient"}, "are for a simulated shift"),
        ({"budget": 10}, "--budget needs --plan designed"),
        ({"checks_path": "c.csv", "robot": "r", "remeasure_every": 0}, "are for a simulated shift"),
        ({"onset_h": 9.0}, "--onset-h: must be in"),
    ],
)
def test_monitor_request_rejects_options_that_do_not_go_together(kw, match):
    from aimmcal.session.monitor import MonitorRequest

    with pytest.raises(AimmcalError, match=match):
        MonitorRequest(**kw).validate()
