"""The shift's hall: lagged steps, per-link growth, the steady hall after the calibration and the
``thermal-gradient`` drift's stands, platform and trackers (simulation/shift.py, thermal_state.py)."""

import numpy as np
import pytest

from aimmcal.errors import AimmcalError
from aimmcal.kinematics import kuka_kr500_paper_truth
from aimmcal.metrology.station_model import EXPANSION_PER_K
from aimmcal.simulation.arm import AsBuiltArm, joint_axes_and_points
from aimmcal.simulation.budget import ErrorBudget
from aimmcal.simulation.shift import (
    AIR_TAU_MIN,
    DRIFTS,
    LINK_TAU_FACTORS,
    PLATFORM_TAU_FACTOR,
    STAND_TAU_FACTOR,
    HallProfile,
    ShiftArm,
    gradient_drift_motion,
    hall_profile,
)
from aimmcal.simulation.thermal_state import PPM_PER_K_AIR, lagged_step, link_growth


def test_lagged_step_before_and_after_the_onset_per_body():
    t = np.array([0.0, 10.0, 40.0, 1e6])
    out = lagged_step(3.0, 10.0, [30.0, 60.0], t)
    assert out.shape == (4, 2)
    np.testing.assert_allclose(out[:2], 0.0)
    np.testing.assert_allclose(out[2], 3.0 * (1 - np.exp(-30.0 / np.array([30.0, 60.0]))), rtol=1e-14)
    np.testing.assert_allclose(out[3], 3.0)
    assert np.all(lagged_step(3.0, None, [30.0, 60.0], t) == 0.0)


def test_link_growth_is_alpha_dT_L():
    L = np.array([[100.0, 200.0]])
    np.testing.assert_allclose(link_growth(L, [1.0, 2.0], 1e-5), [[1e-3, 4e-3]], rtol=1e-14)


def _hall(kind, onset_h=1.0, K=8.7):
    return HallProfile(100.0, 45.0, onset_h, K, (0.0,) * 3, (60.0,) * 3, (0.0,) * 3, kind)


def test_hall_profile_kinds_and_errors():
    rng = np.random.default_rng(0)
    assert DRIFTS == ("none", "thermal", "thermal-gradient")
    assert hall_profile("none", 8, 100.0, 45.0, rng).onset_h is None
    h = hall_profile("thermal-gradient", 8, 100.0, 45.0, np.random.default_rng(1))
    assert h.kind == "thermal-gradient" and 1.0 <= h.onset_h <= 6.0
    with pytest.raises(AimmcalError, match="unknown kind 'cold'"):
        hall_profile("cold", 8, 100.0, 45.0, rng)
    with pytest.raises(AimmcalError, match="--onset-h: must be in"):
        hall_profile("thermal", 8, 100.0, 45.0, rng, onset_h=9.0)
    # the uniform structure temperature: the step for thermal only
    assert _hall("thermal")(100.0 + 60.0 + 45.0) == pytest.approx(8.7 * (1 - np.exp(-1.0)), rel=1e-12)
    assert _hall("thermal-gradient")(100.0 + 60.0 + 45.0) == 0.0
    assert _hall("thermal").frozen(500.0) == 100.0 and _hall("thermal").frozen(50.0) == 50.0


def _arm(hall):
    b = ErrorBudget.named("paper-spec")
    return ShiftArm(kuka_kr500_paper_truth(), b.arm, hall)


def test_the_shift_arm_without_a_hall_is_the_twins_arm():
    b = ErrorBudget.named("paper-spec")
    m = kuka_kr500_paper_truth()
    q = np.deg2rad([[10.0, 20.0, 5.0, 30.0, 40.0, 50.0], [-20.0, 10.0, 15.0, -30.0, 60.0, 10.0]])
    ref = AsBuiltArm(m, b.arm).T_world_tcp(q, 150.0, None)
    np.testing.assert_allclose(ShiftArm(m, b.arm, None).T_world_tcp(q, 150.0, None), ref, atol=1e-12)


def test_the_calibrations_linear_hall_drift_stops_at_its_end():
    """Platform: α h r t up to the calibration's end (100 min), then held; thermal-gradient adds α h ΔT_p."""
    arm = _arm(_hall("none", None))
    e = arm.errors
    held = e.expansion_per_K * e.platform_height_mm * e.hall_drift_K_per_h * 100.0 / 60.0
    assert arm.platform_rise_mm(400.0) == pytest.approx(held, rel=1e-12)
    assert arm.platform_rise_mm(50.0) == pytest.approx(held / 2, rel=1e-12)
    g = _arm(_hall("thermal-gradient"))
    t = 100.0 + 60.0 + 90.0  # 90 min after the onset
    step = 8.7 * (1 - np.exp(-90.0 / (45.0 * PLATFORM_TAU_FACTOR)))
    assert g.platform_rise_mm(t) == pytest.approx(held + e.expansion_per_K * e.platform_height_mm * step, rel=1e-12)


def test_the_gradient_drift_grows_each_link_with_its_lag():
    """Only the per-link growth (no gradient: a straight vertical arm has no bow, each link's growth
    along itself): the TCP rises by Σ α ΔT_j L_j for the vertical links."""
    m = kuka_kr500_paper_truth()
    hall = _hall("thermal-gradient")
    q = np.deg2rad([[0.0, 10.0, 20.0, 0.0, 30.0, 0.0]])
    t = 100.0 + 60.0 + 30.0
    dp, dth = gradient_drift_motion(m, q, 11.5e-6, hall, t)
    assert dp.shape == (1, 3) and np.linalg.norm(dp) > 0
    _, _, ends = joint_axes_and_points(m, q)
    L = np.linalg.norm(np.diff(ends, axis=1), axis=-1)
    dT = lagged_step(8.7, hall.onset_min, 45.0 * np.array(LINK_TAU_FACTORS), t)
    # the displacement is at least the growth of the links along the TCP's lever (bounded by the sum)
    assert np.linalg.norm(dp) <= np.sum(link_growth(L, dT, 11.5e-6)) * 1.5 + 1e-9
    none = gradient_drift_motion(m, q, 11.5e-6, _hall("thermal"), t)
    assert np.all(none[0] == 0) and np.all(none[1] == 0)


def test_the_twins_stands_and_trackers_follow_the_gradient_drift():
    from aimmcal.simulation.shift import ShiftTwin
    from aimmcal.simulation.workshop import load_workshop_and_simulation

    ws, sim = load_workshop_and_simulation(None)
    twin = ShiftTwin(ws, sim, 0)
    name = next(iter(twin.world.T_world_station))
    base = twin.world.T_world_station[name][2, 3]
    st, tr = twin.budget.stations, twin.budget.trackers
    a = EXPANSION_PER_K["steel"]
    twin.hall = _hall("thermal-gradient")
    twin.minutes = 100.0 + 60.0 + 45.0
    held = a * st.stand_height_mm * st.stand_drift_K_per_h * 100.0 / 60.0
    step = 8.7 * (1 - np.exp(-45.0 / (45.0 * STAND_TAU_FACTOR)))
    assert twin.T_world_station(name)[2, 3] - base == pytest.approx(held + a * st.stand_height_mm * step, rel=1e-9)
    twin.rng = np.random.default_rng(5)
    scale = twin.tracker_scale_ppm(2)
    drawn = twin.world.tracker_errors.draw_scale_ppm(2, np.random.default_rng(5))
    air = PPM_PER_K_AIR * (tr.air_drift_K_per_h * 100.0 / 60.0 + 8.7 * (1 - np.exp(-45.0 / AIR_TAU_MIN)))
    np.testing.assert_allclose(scale, drawn + air, rtol=1e-12)
    twin.hall = _hall("none", None)
    assert twin.T_world_station(name)[2, 3] - base == pytest.approx(held, rel=1e-9)
