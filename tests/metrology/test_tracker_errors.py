"""The laser trackers' error budget beyond the interferometer noise: scale, SMR centring, nests."""

import numpy as np
import pytest

from aimmcal.errors import DataError
from aimmcal.experiments.network import COMMON_MAX, COMMON_MIN, TRACKERS_A
from aimmcal.metrology.multilateration import gauge_transform, self_calibrate
from aimmcal.metrology.tracker import (
    AT960,
    TRACKER_ERRORS_IDEAL,
    TRACKER_ERRORS_PAPER_SPEC,
    TrackerErrors,
    air_refractive_index,
    refractive_scale_sigma_ppm,
    sample_spherical_readings,
)
from aimmcal.simulation.trackers import simulate_distance_readings
from aimmcal.transforms import apply


def test_one_ppm_scale_on_five_metres_is_five_micrometres(rng):
    S = TRACKERS_A
    P = S[0] + np.array([[5000.0, 0.0, 0.0], [0.0, 3000.0, 4000.0]])  # both 5 m from tracker 1
    clean = simulate_distance_readings(S, P, 1e-12, np.random.default_rng(1))
    scaled = simulate_distance_readings(S, P, 1e-12, np.random.default_rng(1), scale_ppm=[1.0, -2.0, 0.0, 0.0])
    d = (scaled.distance - clean.distance).reshape(4, 2)
    np.testing.assert_allclose(d[0], 0.005, atol=1e-9)
    np.testing.assert_allclose(d[1], -2e-6 * clean.distance.reshape(4, 2)[1], atol=1e-9)
    np.testing.assert_allclose(d[2:], 0.0, atol=1e-9)
    # the same scale on the spherical reading of one tracker
    L0 = sample_spherical_readings(AT960, P - S[0], np.random.default_rng(2))[0]
    L1 = sample_spherical_readings(AT960, P - S[0], np.random.default_rng(2), scale_ppm=1.0)[0]
    np.testing.assert_allclose(L1 - L0, 0.005, atol=1e-9)


def test_defaults_reproduce_the_noise_only_readings_exactly(rng):
    S, P = TRACKERS_A, rng.uniform(COMMON_MIN, COMMON_MAX, (15, 3))
    base = simulate_distance_readings(S, P, 0.005, np.random.default_rng(3))
    for kw in ({"errors": TRACKER_ERRORS_IDEAL}, {"scale_ppm": np.zeros(4), "point_offsets": np.zeros((15, 3))}):
        again = simulate_distance_readings(S, P, 0.005, np.random.default_rng(3), **kw)
        np.testing.assert_array_equal(again.distance, base.distance)
        np.testing.assert_array_equal(again.sigma, base.sigma)


def test_point_offsets_move_each_reading_by_their_projection_on_the_beam(rng):
    S, P = TRACKERS_A, rng.uniform(COMMON_MIN, COMMON_MAX, (10, 3))
    c = rng.normal(0, 0.01, (10, 3))
    a = simulate_distance_readings(S, P, 1e-12, np.random.default_rng(4))
    b = simulate_distance_readings(S, P, 1e-12, np.random.default_rng(4), point_offsets=c)
    u = (P[None] - S[:, None]) / np.linalg.norm(P[None] - S[:, None], axis=-1, keepdims=True)  # (m, n, 3)
    np.testing.assert_allclose((b.distance - a.distance).reshape(4, 10), np.einsum("tjk,jk->tj", u, c), atol=1e-7)


def test_centring_and_nest_statistics_match_their_tolerances(rng):
    e = TrackerErrors(smr_centring_mm=0.0127, nest_repeatability_mm=0.005)
    c = e.draw_point_offsets(20000, rng)
    sigma = np.hypot(0.0127, 0.005) / 2  # each axis, k = 2
    assert e.point_sigma_mm == pytest.approx(sigma)
    np.testing.assert_allclose(c.std(axis=0), sigma, rtol=0.025)  # sd of the sd: 0.5 %
    np.testing.assert_allclose(c.mean(axis=0), 0.0, atol=4 * sigma / np.sqrt(20000))
    # 3-D radius: Maxwell mean 2 sqrt(2/pi) sigma
    assert np.linalg.norm(c, axis=1).mean() == pytest.approx(2 * np.sqrt(2 / np.pi) * sigma, rel=0.02)
    np.testing.assert_allclose(e.point_covariance(), np.eye(3) * sigma**2)
    only_nest = TrackerErrors(smr_centring_mm=0.0, nest_repeatability_mm=0.005).draw_point_offsets(20000, rng)
    np.testing.assert_allclose(only_nest.std(axis=0), 0.0025, rtol=0.025)
    assert (TrackerErrors(smr_centring_mm=0, nest_repeatability_mm=0).draw_point_offsets(3, rng) == 0).all()


def test_refractive_index_and_its_published_sensitivities():
    # Ciddor at 633 nm, 20 degC, 101.325 kPa, 50 % RH: n - 1 ≈ 2.714e-4; the shop-floor formula is good to 1.5e-7
    assert (air_refractive_index(20.0, 101.325, 50.0) - 1) == pytest.approx(2.7137e-4, abs=1.5e-7)
    # "about 1 ppm per K" and "0.27 ppm per hPa" (Edlen / NIST)
    assert 0.90 < refractive_scale_sigma_ppm(1.0, 0.0) < 1.0
    assert 0.26 < refractive_scale_sigma_ppm(0.0, 1.0) < 0.28
    assert refractive_scale_sigma_ppm(0.0, 0.0, 10.0) == pytest.approx(0.084, rel=0.05)
    # independent: the two combine in quadrature
    assert refractive_scale_sigma_ppm(1.0, 1.0) == pytest.approx(
        np.hypot(refractive_scale_sigma_ppm(1.0, 0.0), refractive_scale_sigma_ppm(0.0, 1.0))
    )


def test_scale_draws_have_the_weather_station_sigma(rng):
    e = TrackerErrors(air_temperature_sigma_K=0.5, air_pressure_sigma_hPa=2.0)
    s = e.draw_scale_ppm(20000, rng)
    assert s.std() == pytest.approx(e.scale_sigma_ppm, rel=0.025)
    assert e.scale_sigma_ppm == pytest.approx(np.hypot(0.5 * 0.958, 2.0 * 0.268), rel=0.01)
    assert (TRACKER_ERRORS_IDEAL.draw_scale_ppm(4, rng) == 0).all()


def test_a_common_scale_error_scales_the_self_calibrated_network(rng):
    """Distances alone cannot see a scale error common to all trackers: the network grows by it."""
    S, P = TRACKERS_A, rng.uniform(COMMON_MIN, COMMON_MAX, (40, 3))
    sol = self_calibrate(simulate_distance_readings(S, P, 1e-7, rng, scale_ppm=np.full(4, 3.0)))
    G = apply(gauge_transform(S), S)
    np.testing.assert_allclose(sol.tracker_positions, G * (1 + 3e-6), atol=2e-5)
    assert np.abs(sol.tracker_positions - G).max() > 0.015  # 3 ppm of ~8 m


def test_paper_spec_defaults_are_at_least_the_papers_figures():
    e = TRACKER_ERRORS_PAPER_SPEC
    assert e.distance_sigma_mm >= 0.005  # "< 10 um": sigma no less than half of it
    assert e.point_sigma_mm > 0 and e.scale_sigma_ppm > 0.5


def test_error_paths(rng):
    with pytest.raises(DataError, match="smr_centring_mm must be finite and >= 0, got -1"):
        TrackerErrors(smr_centring_mm=-1)
    with pytest.raises(DataError, match="coverage_factor must be > 0"):
        TrackerErrors(coverage_factor=0.0)
    S, P = TRACKERS_A, rng.uniform(COMMON_MIN, COMMON_MAX, (5, 3))
    with pytest.raises(DataError, match=r"point_offsets must be \(5, 3\), got \(4, 3\)"):
        simulate_distance_readings(S, P, 0.005, rng, point_offsets=np.zeros((4, 3)))
    with pytest.raises(DataError, match=r"scale_ppm must be \(4,\), got \(3,\)"):
        simulate_distance_readings(S, P, 0.005, rng, scale_ppm=np.zeros(3))
