"""The χ² test by residual group (identification.residual_groups) and its labels (workflow.variance)."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.identification.data import Measurements
from aimmcal.identification.residual_groups import (
    holm_adjusted,
    residual_group_test,
    two_sided_p,
    whitened_residuals,
)
from aimmcal.identification.variance import variance_factor_test
from aimmcal.kinematics import kuka_kr500, sample_configurations
from aimmcal.kinematics.compliance import LoadModel
from aimmcal.workflow.variance import acquisition_groupings, residual_groupings

STATIONS = 6
PER = 30  # points per station, 3 rows each


def station_problem(rng: np.random.Generator, p: int = 8):
    """``J (m, p)``, the covariance (a shared 3-D offset per station + per-row noise) and the labels."""
    n = STATIONS * PER
    m = 3 * n
    J = rng.normal(size=(m, p))
    lab = np.repeat([f"S{k}" for k in range(STATIONS)], 3 * PER)
    rows = np.arange(m)
    time = np.repeat([f"{k + 1}/3" for k in range(3)], m // 3)
    shared = 0.3**2 * ((lab[:, None] == lab[None, :]) & (rows[:, None] % 3 == rows[None, :] % 3))
    sig = rng.uniform(0.5, 1.5, size=m)
    return J, shared, sig, {"station": lab, "time": time}


def draw(rng, shared, sig, inflate=None):
    """Residuals of the model ``shared + diag(sig²)``; rows in ``inflate`` with their σ doubled."""
    L = np.linalg.cholesky(shared + np.diag(sig**2))
    e = L @ rng.normal(size=sig.size)
    if inflate is not None:
        e = e + inflate * sig * np.sqrt(3.0) * rng.normal(size=sig.size)  # σ² × 4 on those rows
    return e


def test_an_inflated_station_is_named_and_rarely_another():
    # measured over these 20 seeds: S2 named in every one, another station in 1 (seed 3: S5, p 0.0074,
    # Holm 0.037 once S2 is out; a family-wise α of 0.05 over the consistent stations allows ~1 in 20)
    others = 0
    for seed in range(20):
        rng = np.random.default_rng([seed, 71])
        J, shared, sig, groups = station_problem(rng)
        bad = groups["station"] == "S2"
        t = residual_group_test(J, draw(rng, shared, sig, inflate=bad), shared + np.diag(sig**2), {"station": groups["station"]})
        fails = [g.group for g in t.groups if not g.success]
        assert "S2" in fails
        assert not t.success and t.status == "groups_fail" and "station S2" in t.message
        s2 = next(g for g in t.groups if g.group == "S2")
        assert 2.5 < s2.variance_factor < 6.0  # σ² × 4 on S2's own noise, its shared offset as stated
        assert t.failing[0].group == "S2" and s2.status == "too_large" and s2.message.startswith("station S2")
        others += len(fails) > 1
    assert others <= 4


def test_consistent_data_rarely_fails_and_the_raw_tests_hold_their_level():
    # measured: 50 seeds of station_problem (6 stations + 3 time slices = 9 groups each): 1 seed with a
    # Holm-rejected group (family-wise α = 0.05: 2.5 expected at most); 26 of the 450 raw two-sided
    # p-values below 0.05 (22.5 expected): the two-moment approximation holds its level
    family, raw = 0, 0
    for seed in range(50):
        rng = np.random.default_rng([seed, 72])
        J, shared, sig, groups = station_problem(rng)
        t = residual_group_test(J, draw(rng, shared, sig), shared + np.diag(sig**2), groups)
        family += not t.success
        raw += sum(g.p_value < 0.05 for g in t.groups)
    assert 0 <= family <= 6
    assert 10 <= raw <= 37  # binomial(450, 0.05): mean 22.5, sd 4.6, ~±3 sd


def test_redundancies_add_up_to_m_minus_rank_and_statistics_to_the_global_chi2(rng):
    J, shared, sig, groups = station_problem(rng)
    J[:, 3] = J[:, 1] - 2 * J[:, 2]  # rank deficient: rank 7 of 8
    C = shared + np.diag(sig**2)
    r = draw(rng, shared, sig) + J @ rng.normal(size=8)  # not at the solution: the step is taken out
    t = residual_group_test(J, r, C, groups)
    glob = variance_factor_test(J, r, C)
    assert t.dof == glob.dof == J.shape[0] - 7
    for name in groups:
        mine = [g for g in t.groups if g.grouping == name]
        assert sum(g.redundancy for g in mine) == pytest.approx(J.shape[0] - 7, rel=1e-10)
        assert sum(g.statistic for g in mine) == pytest.approx(glob.statistic, rel=1e-10)
    assert t.statistic == pytest.approx(glob.statistic, rel=1e-10)


def test_a_zero_column_and_a_nearly_dependent_one_do_not_count_in_the_rank(rng):
    # a parameter without effect (zero column) and one dependent on two others to 1e-9 of their size
    # (far below the rank cut, singular values under 1e-6 of the largest): rank 6 of 8
    J, shared, sig, groups = station_problem(rng)
    J[:, 0] = 0.0
    J[:, 3] = J[:, 1] - 2 * J[:, 2] + 1e-9 * rng.normal(size=J.shape[0])
    C = shared + np.diag(sig**2)
    t = residual_group_test(J, draw(rng, shared, sig), C, groups)
    assert t.dof == J.shape[0] - 6 and np.isfinite(t.statistic)
    assert sum(g.redundancy for g in t.groups if g.grouping == "station") == pytest.approx(J.shape[0] - 6, rel=1e-10)
    # dependent only to 1e-3 of their size: a column of its own (rank 7)
    J[:, 3] = J[:, 1] - 2 * J[:, 2] + 1e-3 * rng.normal(size=J.shape[0])
    assert residual_group_test(J, draw(rng, shared, sig), C, groups).dof == J.shape[0] - 7


def test_hat_diagonal_and_residuals_equal_a_dense_brute_force(rng):
    m, p = 60, 5
    J = rng.normal(size=(m, p))
    B = rng.normal(size=(m, m))
    C = B @ B.T / m + np.eye(m)
    r = rng.normal(size=m)
    L = np.linalg.cholesky(C)
    A = np.linalg.solve(L, J)
    H = A @ np.linalg.inv(A.T @ A) @ A.T
    w_ref = (np.eye(m) - H) @ np.linalg.solve(L, r)
    w, U = whitened_residuals(J, r, C)
    np.testing.assert_allclose(np.sum(U**2, axis=1), np.diag(H), atol=1e-12)
    np.testing.assert_allclose(w, w_ref, atol=1e-10)
    # every row its own group: r_i = 1 − H_ii, T_i = w_i², and the moments of P = (I − H)_ii
    t = residual_group_test(J, r, C, {"row": np.arange(m)})
    np.testing.assert_allclose([g.redundancy for g in t.groups], 1 - np.diag(H), atol=1e-12)
    np.testing.assert_allclose([g.statistic for g in t.groups], w_ref**2, rtol=1e-9)
    np.testing.assert_allclose([g.scale for g in t.groups], 1 - np.diag(H), atol=1e-12)
    np.testing.assert_allclose([g.dof for g in t.groups], 1.0, atol=1e-12)


def test_group_moments_equal_the_eigenvalues_of_the_groups_block(rng):
    m, p = 80, 6
    J = rng.normal(size=(m, p))
    C = np.diag(rng.uniform(0.5, 2.0, size=m))
    lab = np.where(np.arange(m) < 25, "a", "b")
    t = residual_group_test(J, rng.normal(size=m), C, {"g": lab})
    A = J / np.sqrt(np.diag(C))[:, None]
    P = np.eye(m) - A @ np.linalg.pinv(A)
    for g in t.groups:
        lam = np.linalg.eigvalsh(P[np.ix_(lab == g.group, lab == g.group)])
        assert g.scale * g.dof == pytest.approx(lam.sum(), rel=1e-10)  # mean r_g
        assert g.scale**2 * g.dof == pytest.approx(np.sum(lam**2), rel=1e-10)  # variance / 2


def test_two_sided_p_and_holm_against_direct_computations(rng):
    from scipy import stats

    assert two_sided_p(3.0, 1.0, 4.0) == pytest.approx(2 * min(stats.chi2.cdf(3.0, 4), stats.chi2.sf(3.0, 4)))
    assert two_sided_p(30.0, 2.0, 7.5) == pytest.approx(2 * stats.chi2.sf(15.0, 7.5))
    p = rng.uniform(0, 0.2, size=12)
    order = np.argsort(p)
    ref = np.empty(12)
    running = 0.0
    for i, k in enumerate(order):  # Holm (1979), step by step
        running = max(running, min(1.0, (12 - i) * p[k]))
        ref[k] = running
    np.testing.assert_allclose(holm_adjusted(p), ref)


def test_a_grouping_with_one_group_is_noted_not_tested(rng):
    J, shared, sig, groups = station_problem(rng)
    one = np.full(J.shape[0], "up")
    t = residual_group_test(J, draw(rng, shared, sig), shared + np.diag(sig**2), {**groups, "direction j1": one})
    assert {g.grouping for g in t.groups} == {"station", "time"}
    assert t.notes == ("direction j1: every row in one group ('up'), not tested apart from the global test",)
    assert t.as_list()[0].keys() >= {"grouping", "group", "n_rows", "redundancy", "variance_factor", "p_value", "success"}


def test_errors(rng):
    J = rng.normal(size=(20, 3))
    r = rng.normal(size=20)
    lab = {"g": np.repeat(["a", "b"], 10)}
    with pytest.raises(DataError, match=r"alpha must be in \(0, 1\)"):
        residual_group_test(J, r, np.eye(20), lab, alpha=1.5)
    with pytest.raises(DataError, match=r"expected J \(m, p\), r \(m,\) and C \(m, m\)"):
        residual_group_test(J, r[:-1], np.eye(20), lab)
    with pytest.raises(DataError, match="must be finite"):
        residual_group_test(J, np.full(20, np.nan), np.eye(20), lab)
    with pytest.raises(DataError, match="not positive definite"):
        residual_group_test(J, r, -np.eye(20), lab)
    with pytest.raises(DataError, match="need at least one grouping"):
        residual_group_test(J, r, np.eye(20), {})
    with pytest.raises(DataError, match="grouping 'g' has"):
        residual_group_test(J, r, np.eye(20), {"g": ["a"] * 19})
    with pytest.raises(DataError, match="no redundancy"):
        residual_group_test(rng.normal(size=(3, 3)), r[:3], np.eye(3), {"g": ["a", "b", "b"]})
    with pytest.raises(DataError, match=r"p-values must be a \(n,\) array in \[0, 1\]"):
        holm_adjusted([0.5, 1.5])


def test_groupings_of_visits_time_slices_sides_gravity_and_range():
    q = np.array([[0.0, 0.1], [0.2, 0.0], [0.1, 0.3], [0.4, 0.2], [0.3, 0.1], [0.5, 0.0], [0.6, 0.4], [0.7, 0.5]])
    st = ["A", "A", "A", "B", "B", "B", "C", "C"]
    measured = np.array([0, 2, 3, 5, 6, 7])  # visits 1 and 4 not measured
    tau = np.array([[1.0, -2.0], [1.0, 3.0], [-1.0, 4.0], [1.0, 5.0], [1.0, -6.0], [1.0, 7.0]])
    pr = np.repeat(np.arange(6), 3)
    g = residual_groupings(st, q, measured, pr, tau, approach_rad=0.0, slices=3)
    assert g["station"][::3].tolist() == ["A", "A", "B", "B", "C", "C"]
    assert g["time"][::3].tolist() == ["1/3", "1/3", "2/3", "2/3", "3/3", "3/3"]
    # joint 1 of visits 0, 2, 3, 5, 6, 7: first visit "still", then the sign of q − q_previous visit
    assert g["direction j1"][::3].tolist() == ["still", "down", "up", "up", "up", "up"]
    assert g["gravity j2"][::3].tolist() == ["τ<0", "τ>0", "τ>0", "τ>0", "τ<0", "τ>0"]
    assert g["range j1"][::3].tolist() == ["low", "low", "low", "high", "high", "high"]
    assert g["load j2"][::3].tolist() == ["light", "light", "light", "heavy", "heavy", "heavy"]  # |τ| > its median 4.5
    assert set(g["load j1"]) == {"light"}  # every |τ| at the median: one group
    up = residual_groupings(st, q, measured, pr, tau, approach_rad=np.deg2rad(0.5))
    assert set(up["direction j1"]) == set(up["direction j2"]) == {"up"}  # every joint from its pre-pose below
    assert all(len(v) == 18 for v in up.values())


@pytest.mark.parametrize("per", [1, 3])
def test_acquisition_groupings_follow_the_data_rows_through_a_hold_out(rng, per):
    load = LoadModel(payload_kg=300.0, payload_com_mm=(0.0, 0.0, 150.0), link_masses_kg=[0, 400, 250, 60, 30, 10])
    model = kuka_kr500().with_load(load)
    q = sample_configurations(model, 6, rng)
    ms = [SimpleNamespace(station=f"S{i}", q=q[i], p_world=None if i == 2 else np.zeros(3)) for i in range(6)]
    n = 5 * per  # five measured visits, ``per`` points each
    rows = np.array([0, 2, 3]) * per  # a hold-out kept the first point of measurements 0, 2 and 3
    qd = np.repeat(q[[0, 1, 3, 4, 5]], per, axis=0)
    data = Measurements(q=qd[rows], p_world=np.zeros((3, 3)), rows=rows)
    g = acquisition_groupings(ms, data, n, model, approach_rad=0.0)
    assert g["station"][::3].tolist() == ["S0", "S3", "S4"]  # measured visits 0, 1, 3, 4, 5 → rows 0, 2, 3
    assert g["time"].shape == (9,)


@pytest.fixture(scope="module")
def paper_max_seed0(tmp_path_factory):
    """``aimmcal run --seed 0 --no-db --errors paper-max`` (~10 s), its results JSON."""
    from aimmcal.cli import main

    d = tmp_path_factory.mktemp("pm0")
    code = main(["run", "--seed", "0", "--no-db", "--errors", "paper-max", "--out", str(d / "out"), "--json", str(d / "r.json")])
    assert code == 0
    return json.loads((d / "r.json").read_text())


def test_paper_max_seed0_names_the_failing_groups(paper_max_seed0):
    # measured: aimmcal run --seed 0 --no-db --errors paper-max --json s0.json (variance_test.groups):
    # the global test fails after re-weighting (p 0.0029); 13 of the 60 tests fail (Holm)
    vt = paper_max_seed0["variance_test"]
    assert not vt["passed"] and vt["reweighted"]
    groups = vt["groups"]
    assert len(groups) == 60 and vt["group_correction"] == "holm"
    assert sum(g["redundancy"] for g in groups if g["grouping"] == "station") == pytest.approx(vt["dof"], rel=1e-9)
    assert sum(g["variance_factor"] * g["redundancy"] for g in groups if g["grouping"] == "time") == pytest.approx(
        vt["chi2"], rel=1e-9
    )
    fails = {(g["grouping"], g["group"]) for g in groups if not g["success"]}
    offsets = {"BS4", "BS5", "BS6", "BS10", "BS11", "BS12", "BS14"}
    assert fails == {
        ("station", "BS6"),
        ("time", "2/4"),
        ("gravity j4", "τ<0"),
        ("load j3", "light"),
        ("range j5", "low"),
        ("range j6", "low"),
        *(("station offset", b) for b in offsets),
    }
    bs6 = next(g for g in groups if g["group"] == "BS6" and g["grouping"] == "station")
    assert 1.7 < bs6["variance_factor"] < 2.0  # measured 1.841
    assert 1e-5 < bs6["p_value"] < 2e-4  # measured 4.4e-5
    others = [g["variance_factor"] for g in groups if g["grouping"] == "station" and g["group"] != "BS6"]
    assert 0.6 < min(others) and max(others) < 1.7  # measured 0.742 (BS2) … 1.600 (BS11)
    off6 = next(g for g in groups if g["group"] == "BS6" and g["grouping"] == "station offset")
    np.testing.assert_allclose(off6["offset_mm"], [-0.118, -0.219, 0.003], atol=0.03)  # measured -0.118, -0.219, +0.003
    assert off6["redundancy"] == 3 and 1e-24 < off6["p_value"] < 1e-16  # measured 1.9e-20
    assert all(g["offset_mm"] is None for g in groups if g["grouping"] != "station offset")
    assert any("direction j1: every row in one group ('up')" in n for n in vt["groups_not_tested"])


def test_paper_spec_seeds_groups(paper_spec_seeds):
    # measured: aimmcal run --seed 0|1|2 --no-db: no group of rows fails; the largest group variance
    # factor is a station's, 1.358 (BS6), 1.313 (BS15), 1.344 (BS11), the smallest 0.809, 0.785, 0.831;
    # common station offsets fail in seeds 0 (BS5, BS6, BS10, BS11, BS12) and 1 (BS1), none in seed 2
    offsets = {0: {"BS5", "BS6", "BS10", "BS11", "BS12"}, 1: {"BS1"}, 2: set()}
    for seed, (run, *_) in paper_spec_seeds.items():
        g = run.variance.groups
        assert len(g.groups) == 60, seed
        rows = [t for t in g.groups if t.grouping != "station offset"]
        assert all(t.success for t in rows), seed
        worst = max(rows, key=lambda t: t.variance_factor)
        assert worst.grouping == "station" and 1.2 < worst.variance_factor < 1.5, seed
        assert 0.7 < min(t.variance_factor for t in rows) < 0.9, seed
        assert {t.group for t in g.groups if not t.success} == offsets[seed], seed
        assert g.success == (not offsets[seed])


def test_the_run_prints_one_line_per_failing_group_only_after_a_failed_reweighting(paper_max_seed0):
    from aimmcal.cli.cmd_run import _failing_groups

    lines = _failing_groups(paper_max_seed0)
    assert len(lines) == 14 and lines[0].startswith("  fails: station offset BS6: common offset (-0.118, -0.219, +0.003) mm")
    assert any(x.startswith("  fails: range j6 low: variance factor 1.36") for x in lines)
    assert lines[-1] == "  not tested (a single group each): " + ", ".join(
        [f"direction j{j}" for j in range(1, 7)] + ["gravity j2"]
    )
    passed = {**paper_max_seed0, "variance_test": {**paper_max_seed0["variance_test"], "passed": True}}
    assert _failing_groups(passed) == []


def test_a_group_sharing_no_covariance_with_the_others_has_its_own_quadratic_form(rng):
    # rows of the stations interleaved: the Cholesky whitening in data order still gives T_g = ê_gᵀ C_gg⁻¹ ê_g
    J, shared, sig, groups = station_problem(rng)
    perm = rng.permutation(J.shape[0])
    J, lab = J[perm], groups["station"][perm]
    C = (shared + np.diag(sig**2))[np.ix_(perm, perm)]
    r = np.linalg.cholesky(C) @ rng.normal(size=J.shape[0])
    W = np.linalg.inv(C)
    e = r - J @ np.linalg.solve(J.T @ W @ J, J.T @ W @ r)
    t = residual_group_test(J, r, C, {"station": lab})
    for g in t.groups:
        k = lab == g.group
        assert g.statistic == pytest.approx(e[k] @ np.linalg.solve(C[np.ix_(k, k)], e[k]), rel=1e-9)


def test_a_station_offset_is_found_and_equals_the_augmented_fit(rng):
    # independent computation: the GLS fit with the offset's columns beside J; δ is its estimate and
    # T the fall of the χ² it brings
    J, shared, sig, groups = station_problem(rng)
    C = shared + np.diag(sig**2)
    axes = np.tile(np.arange(3), J.shape[0] // 3)
    bad = groups["station"] == "S4"
    shift = np.array([0.9, -1.2, 0.4])
    r = draw(rng, shared, sig) + bad * shift[axes]
    t = residual_group_test(J, r, C, {"station": groups["station"]}, offsets=("station",), axes=axes)
    off = {g.group: g for g in t.groups if g.grouping == "station offset"}
    assert len(off) == STATIONS and [g for g, v in off.items() if not v.success] == ["S4"]
    assert off["S4"].status == "offset" and off["S4"].dof == 3 and "common offset" in off["S4"].line
    W = np.linalg.inv(C)

    def chi2(X):
        e = r - X @ np.linalg.solve(X.T @ W @ X, X.T @ W @ r)
        return e @ W @ e, np.linalg.solve(X.T @ W @ X, X.T @ W @ r)

    B = np.stack([bad & (axes == a) for a in range(3)], axis=1).astype(float)
    c0, _ = chi2(J)
    c1, x1 = chi2(np.hstack([J, B]))
    np.testing.assert_allclose(off["S4"].offset, x1[-3:], rtol=1e-8)
    assert off["S4"].statistic == pytest.approx(c0 - c1, rel=1e-8)
    assert np.all(np.abs(np.array(off["S4"].offset) - shift) < 4 * 0.3)  # the shared 0.3 σ per axis and the noise


def test_offset_tests_hold_their_level_on_consistent_data():
    # measured: 50 seeds × 6 stations, 17 of 300 offset p-values below 0.05 (15 expected): χ²(3) exact
    below = 0
    for seed in range(50):
        rng = np.random.default_rng([seed, 73])
        J, shared, sig, groups = station_problem(rng)
        axes = np.tile(np.arange(3), J.shape[0] // 3)
        t = residual_group_test(J, draw(rng, shared, sig), shared + np.diag(sig**2), groups, offsets=("station",), axes=axes)
        below += sum(g.p_value < 0.05 for g in t.groups if g.grouping == "station offset")
    assert 4 <= below <= 27  # binomial(300, 0.05): mean 15, sd 3.8


def test_offset_errors(rng):
    J = rng.normal(size=(20, 3))
    r = rng.normal(size=20)
    lab = {"g": np.repeat(["a", "b"], 10)}
    with pytest.raises(DataError, match=r"offsets \['h'\] are not groupings"):
        residual_group_test(J, r, np.eye(20), lab, offsets=("h",))
    with pytest.raises(DataError, match=r"axes must be \(20,\) labels"):
        residual_group_test(J, r, np.eye(20), lab, offsets=("g",), axes=np.zeros(19))
    # an offset the parameters already carry (a constant column in J) is not testable
    Jc = np.hstack([J, np.ones((20, 1))])
    t = residual_group_test(Jc, r, np.eye(20), {"all": np.repeat("x", 20), **lab}, offsets=("all",))
    assert [g.status for g in t.groups if g.grouping == "all offset"] == ["untested"]
