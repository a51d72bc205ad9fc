"""The uncertainty map: prediction vs a Monte Carlo of the whole fit, the grid, the figure, the command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from aimmcal.cli import main
from aimmcal.errors import DataError
from aimmcal.identification.fit import identify_joint
from aimmcal.kinematics.fk import forward_kinematics, identification_jacobian, joint_jacobian
from aimmcal.kinematics.presets import kuka_kr500, kuka_kr500_paper_truth
from aimmcal.kinematics.sampling import sample_configurations
from aimmcal.simulation.tcp import measure_tcp
from aimmcal.uncertainty_map import QLO, expected_norm_mm, predicted_covariance, uncertainty_map, workspace_grid

Q0 = np.deg2rad([0.0, 20.0, 10.0, 0.0, 60.0, 0.0])


def _fit(rng, poses=40, noise=0.05):
    nominal = kuka_kr500()
    m = measure_tcp(kuka_kr500_paper_truth(), sample_configurations(nominal, poses, rng), rng, noise_mm=noise)
    return identify_joint(nominal, m), m


def _task(rng, n=20):
    return Q0 + np.deg2rad(rng.uniform(-12.0, 12.0, (n, 6)))


@pytest.mark.parametrize("joint_sigma_rad", [0.0, 20e-6])
def test_monte_carlo_mean_matches_the_prediction(joint_sigma_rad):
    """The paper KR500, 40 poses, 50 refits, three seeds: Monte Carlo mean / predicted mean in [0.8, 1.25]."""
    for seed in (1, 2, 3):
        rng = np.random.default_rng(seed)
        result, data = _fit(rng)
        u = uncertainty_map(result, data, _task(rng), rng, shape=(4, 4, 2), joint_sigma_rad=joint_sigma_rad, draws=50)
        assert u.failed_draws == 0 and len(u.points_mm) == 32
        assert 0.8 <= u.ratio <= 1.25, (seed, u.ratio)
        assert u.predicted_max_mm >= u.predicted_mean_mm > 0
        if joint_sigma_rad > 0:
            assert (u.predicted_mm > u.parameter_mm).all()
        else:
            np.testing.assert_array_equal(u.predicted_mm, u.parameter_mm)


def test_prediction_is_the_covariance_formula(rng):
    """C = J Σ Jᵀ + σ_q² J_q J_qᵀ by explicit loops; E‖δp‖ of an isotropic C = σ·E‖χ₃‖ = σ·2√(2/π)."""
    result, _ = _fit(rng)
    q = _task(rng, 4)
    C = predicted_covariance(result, q, 1e-5)
    for i in range(len(q)):
        J = identification_jacobian(result.model, q[i])[:, result.model.index(list(result.free))]
        _, Jq = joint_jacobian(result.model, q[i])
        np.testing.assert_allclose(C[i], J @ result.covariance @ J.T + 1e-10 * Jq[:3] @ Jq[:3].T, rtol=1e-9, atol=1e-15)
    e = expected_norm_mm(0.01**2 * np.eye(3), samples=200000)
    assert e == pytest.approx(0.01 * 2.0 * np.sqrt(2.0 / np.pi), rel=5e-3)


def test_grid_reaches_its_points_with_one_orientation(rng):
    m = kuka_kr500()
    tq = _task(rng)
    g = workspace_grid(m, tq, (3, 2, 1))
    assert g.T_world_tcp.shape == (6, 4, 4) and g.reached.all()
    T = forward_kinematics(m, g.q)
    np.testing.assert_allclose(T, g.T_world_tcp, atol=1e-6)
    np.testing.assert_allclose(g.T_world_tcp[:, :3, :3], np.broadcast_to(g.T_world_tcp[0, :3, :3], (6, 3, 3)))
    p = forward_kinematics(m, tq)[:, :3, 3]
    np.testing.assert_allclose(g.T_world_tcp[:, 2, 3], np.quantile(p[:, 2], [QLO, 1 - QLO]).mean())  # nz = 1: centre
    np.testing.assert_allclose(g.T_world_tcp[[0, 2], 0, 3], np.quantile(p[:, 0], [QLO, 1 - QLO]))  # x fastest, box
    with pytest.raises(DataError, match="grid shape must be three integers >= 1"):
        workspace_grid(m, tq, (3, 0, 1))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_grid_over_poses_spread_over_the_joint_space_is_mostly_reachable(seed):
    """40 poses over the whole joint space (the command's default task): before, the min-max box with one
    orientation reached 20-24 of 75 points and no point of the top slice; now >= 70 % (measured 56-69 of 75,
    every slice >= 12), each reached point's IK solution reaching it."""
    m = kuka_kr500()
    tq = sample_configurations(m, 40, np.random.default_rng(seed))
    g = workspace_grid(m, tq, (5, 5, 3))
    assert 0.7 <= g.reached.mean() <= 1.0, g.reached.sum()
    z = np.round(g.T_world_tcp[:, 2, 3], 6)
    assert len(np.unique(z)) == 3
    assert all(g.reached[z == v].sum() >= 5 for v in np.unique(z))  # no empty slice
    np.testing.assert_allclose(forward_kinematics(m, g.q[g.reached]), g.T_world_tcp[g.reached], atol=1e-6)
    p = forward_kinematics(m, tq)[:, :3, 3]
    np.testing.assert_allclose([g.lower_mm, g.upper_mm], np.quantile(p, [QLO, 1 - QLO], axis=0))


def test_the_figure_draws_no_empty_height():
    """A grid whose top slice is out of reach: its panel is left out and the title says how many points."""
    from types import SimpleNamespace

    from aimmcal.report.maps import uncertainty_map_figure

    x, y, z = np.meshgrid([0.0, 100.0], [0.0, 100.0], [500.0, 800.0, 1100.0], indexing="ij")
    T = np.broadcast_to(np.eye(4), (12, 4, 4)).copy()
    T[:, :3, 3] = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    reached = T[:, 2, 3] < 1000.0
    pred = np.linspace(0.02, 0.05, int(reached.sum()))
    umap = SimpleNamespace(
        grid=SimpleNamespace(T_world_tcp=T, reached=reached),
        points_mm=T[reached, :3, 3],
        predicted_mm=pred,
        predicted_mean_mm=pred.mean(),
        predicted_max_mm=pred.max(),
        monte_carlo_mean_mm=np.nan,
        draws=0,
        failed_draws=0,
    )
    fig = uncertainty_map_figure(umap)
    panels = [a for a in fig.axes if a.get_title().startswith("z = ")]
    assert [a.get_title() for a in panels] == ["z = 500 mm", "z = 800 mm"]
    assert all(len(a.collections[0].get_offsets()) == 4 for a in panels)
    assert "8 of 12 grid points reachable (1 height(s) without one left out)" in fig._suptitle.get_text()


def test_errors_and_prediction_only(rng):
    result, data = _fit(rng)
    u = uncertainty_map(result, data, _task(rng), rng, shape=(2, 2, 1), draws=0)
    assert np.isnan(u.monte_carlo_mean_mm) and u.predicted_mean_mm > 0
    with pytest.raises(DataError, match="joint_sigma_rad must be finite and >= 0"):
        uncertainty_map(result, data, _task(rng), rng, joint_sigma_rad=-1.0)
    with pytest.raises(DataError, match="draws must be >= 0"):
        uncertainty_map(result, data, _task(rng), rng, draws=-1)


def test_uncertainty_map_command(tmp_path, capsys):
    csv = tmp_path / "sim.csv"
    assert (
        main(
            [
                "simulate",
                "--robot",
                "kuka-kr500",
                "--truth",
                "paper",
                "--poses",
                "40",
                "--validation",
                "10",
                "--noise-mm",
                "0.05",
                "--seed",
                "3",
                "--out",
                str(csv),
            ]
        )
        == 0
    )
    j, out = tmp_path / "u.json", tmp_path / "out"
    assert (
        main(
            [
                "uncertainty-map",
                "--robot",
                "kuka-kr500",
                "--data",
                str(csv),
                "--grid",
                "3,3,2",
                "--draws",
                "20",
                "--repeatability-urad",
                "20",
                "--out",
                str(out),
                "--json",
                str(j),
            ]
        )
        == 0
    )
    d = json.loads(j.read_text())["uncertainty_map"]
    assert d["grid"] == [3, 3, 2] and d["monte_carlo_draws"] == 20 and 0 < d["points"] <= 18
    assert 0.7 <= d["monte_carlo_over_predicted"] <= 1.4  # 20 draws only
    assert (out / "uncertainty_map.png").stat().st_size > 10000
    capsys.readouterr()
    for args, match in [
        (["--grid", "5,5"], "--grid: expected three integers"),
        (["--repeatability-urad", "-3"], "--repeatability-urad: must be >= 0 µrad, got -3"),
    ]:
        assert main(["uncertainty-map", "--robot", "kuka-kr500", "--data", str(csv), *args]) == 2
        err = capsys.readouterr().err
        assert match in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("stated", ["sigma_mm", "covariance_mm2"])
def test_monte_carlo_with_stated_uncertainties(stated):
    """Weighted fits: rows of two accuracies (0.03 and 0.08 mm), stated per row or as a covariance."""
    rng = np.random.default_rng(11)
    nominal = kuka_kr500()
    q = sample_configurations(nominal, 40, rng)
    sigma = np.where(np.arange(40) % 2 == 0, 0.03, 0.08)
    p = measure_tcp(kuka_kr500_paper_truth(), q, rng, noise_mm=0.0).p_world + rng.normal(0, 1, (40, 3)) * sigma[:, None]
    from aimmcal.identification.data import Measurements

    kw = {"sigma_mm": sigma} if stated == "sigma_mm" else {"covariance_mm2": np.diag(np.repeat(sigma**2, 3))}
    data = Measurements(q=q, p_world=p, **kw)
    result = identify_joint(nominal, data)
    assert 0.5 < result.variance_factor < 2.0
    u = uncertainty_map(result, data, _task(rng), rng, shape=(3, 3, 2), draws=50)
    assert 0.8 <= u.ratio <= 1.25
