"""The monitor pinned on two seeds (issue 20 part 4): false alarms and the thermal score without drift,
detection delay and tracking with the 8.7 K hall change of both drift kinds, and the gradient kind's
tracking with and without the re-measured reference.

One calibration per seed, the shifts from forks of the calibrated twin (as ``bench/monitor_table.py``;
the same figures as ``aimmcal monitor --seed S --drift KIND``). Measured values (docs/monitor.md,
"Measured"; ``python bench/monitor_table.py run --seeds 0-1 --out rows.jsonl`` and the u SD printed from
the no-drift shifts' ``monitor.thermal_score``), seeds 0 and 1:

| seed | none: alarms, u SD | thermal 8.7 K: effect 2x (h), delay, ratio | thermal-gradient 8.7 K: the same | (*) |
|---|---|---|---|---|
| 0 | 0 of 32, 0.712 | 5.42, −0.92 h, 0.995 | 5.92, −1.42 h, 1.033 | (1.178) |
| 1 | 1 of 32, 0.947 | 4.67, −0.42 h, 1.050 | 4.92, −0.42 h, 1.127 | 1.500 |

(delay: the first alarm after the onset − effect 2x; (*) the thermal-gradient ratio with the checks read
against the calibration's network, ``MonitorOptions(remeasure_every=0)``: ``bench/monitor_table.py run
--remeasure-every 0``; seed 0's is not tested)

Bounds: the delay ± 0.5 h (two check intervals: a change of the test that moves the alarm by more than
two checks fails); ``effect_2x_h`` ± 0.25 h; the tracking ratio (mean task-pose error with the update over
the same seed's no-drift shift's) ± 0.05; without drift at most one alarm in 32 checks (the stated rate is
1.2 %: 0.4 expected), the thermal score's mean within 3/√n of 0 and its SD ± 0.15.
"""

import numpy as np
import pytest

from aimmcal.simulation.shift import calibrate_shift, fork_twin, run_shift
from aimmcal.simulation.workshop import load_workshop_and_simulation
from aimmcal.workflow.monitor import MonitorOptions

U_SD = {0: 0.712, 1: 0.947}  # the no-drift shift's thermal-score SD (N(0, 1) would be 1)
MEASURED = {  # seed: {kind: (effect_2x_h, delay_h, tracking ratio)}
    0: {"thermal": (5.4167, -0.9167, 0.9947), "thermal-gradient": (5.9167, -1.4167, 1.0329)},
    1: {"thermal": (4.6667, -0.4167, 1.0495), "thermal-gradient": (4.9167, -0.4167, 1.1267)},
}
FIXED_REFERENCE_RATIO = 1.5005  # seed 1, thermal-gradient 8.7 K, the checks against the calibration's network


@pytest.fixture(scope="module")
def shifts():
    ws, sim = load_workshop_and_simulation(None)
    out = {}
    for seed in MEASURED:
        twin, run = calibrate_shift(ws, sim, seed)
        for kind in ("none", "thermal", "thermal-gradient"):
            out[seed, kind] = run_shift(fork_twin(twin), run, seed, hours=8, checks_per_hour=4, drift=kind, drift_K=8.7)
        if seed == 1:
            fixed = MonitorOptions(remeasure_every=0)
            for kind in ("none", "thermal-gradient"):
                out[seed, kind, "fixed"] = run_shift(
                    fork_twin(twin), run, seed, hours=8, checks_per_hour=4, drift=kind, drift_K=8.7, options=fixed
                )
    return out


@pytest.mark.parametrize("seed", sorted(MEASURED))
def test_no_drift_false_alarms_and_the_thermal_score(shifts, seed):
    s = shifts[seed, "none"]
    assert s.monitor.time_h.size == 32 and s.effect.effect_2x_h is None and s.effect.status == "no_event"
    assert int(s.monitor.alarm.sum()) <= 1
    u = s.monitor.thermal_score[np.isfinite(s.monitor.thermal_score)]
    assert abs(u.mean()) < 3.0 / np.sqrt(u.size)
    # below 1: the held-out stations' inadequacy is larger than the misfit at the calibration's own
    # configurations the checks revisit (docs/monitor.md)
    assert u.std(ddof=1) == pytest.approx(U_SD[seed], abs=0.15)
    assert s.success and s.status in ("no_alarm", "alarm")


@pytest.mark.parametrize("kind", ["thermal", "thermal-gradient"])
@pytest.mark.parametrize("seed", sorted(MEASURED))
def test_detection_delay_and_tracking(shifts, seed, kind):
    e2x, delay, ratio = MEASURED[seed][kind]
    s = shifts[seed, kind]
    assert s.effect.effect_2x_h == pytest.approx(e2x, abs=0.25)
    after = [a for a in s.monitor.alarms_h if a >= s.hall.onset_h]
    assert after, "no alarm after the onset"
    assert after[0] - s.effect.effect_2x_h == pytest.approx(delay, abs=0.5)
    assert after[0] <= s.effect.effect_2x_h + 1.0  # the goal: within 1 h of the event
    got = s.with_update_mm.mean() / shifts[seed, "none"].with_update_mm.mean()
    assert got == pytest.approx(ratio, abs=0.05)


@pytest.mark.parametrize("seed", sorted(MEASURED))
def test_the_gradient_drift_is_tracked_within_the_goal(shifts, seed):
    ratio = shifts[seed, "thermal-gradient"].with_update_mm.mean() / shifts[seed, "none"].with_update_mm.mean()
    assert ratio <= 1.25
    s = shifts[seed, "thermal-gradient"]
    assert len(s.reference_scale_ppm) == s.monitor.time_h.size  # a re-measured reference at every check


def test_against_the_calibrations_network_the_gradient_drift_is_not_tracked(shifts):
    """The cause: the stations' stands rise with the hall; read against the calibration's network the
    checks blame the arm (seed 1)."""
    fixed = shifts[1, "thermal-gradient", "fixed"]
    ratio = fixed.with_update_mm.mean() / shifts[1, "none", "fixed"].with_update_mm.mean()
    assert ratio == pytest.approx(FIXED_REFERENCE_RATIO, abs=0.05) and ratio > 1.25
    assert fixed.reference_scale_ppm == ()
