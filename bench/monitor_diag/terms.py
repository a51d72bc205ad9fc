"""Which term of the thermal-gradient drift costs the tracking (docs/monitor.md, "Measured"): one seed, 8.7 K,
the platform, the stands, the gradient rise and the link lags switched off in turn (the twin patched here).
The second argument: ``MonitorOptions.remeasure_every`` (default 1; 0: the checks against the calibration's
network).

    PYTHONPATH=src OPENBLAS_NUM_THREADS=1 python bench/monitor_diag/terms.py 6 [0]
"""

import sys

import aimmcal.simulation.shift as sh
from aimmcal.simulation.workshop import load_workshop_and_simulation
from aimmcal.workflow.monitor import MonitorOptions

seed = int(sys.argv[1])
options = MonitorOptions(remeasure_every=int(sys.argv[2]) if len(sys.argv) > 2 else 1)
ws, sim = load_workshop_and_simulation(None)
twin, run = sh.calibrate_shift(ws, sim, seed)


def go(label):
    s = sh.run_shift(
        sh.fork_twin(twin), run, seed, hours=8, checks_per_hour=4, drift="thermal-gradient", drift_K=8.7, options=options
    )
    print(
        label,
        "alarms",
        s.monitor.alarms_h,
        "with",
        round(float(s.with_update_mm.mean()), 4),
        "without",
        round(float(s.without_update_mm.mean()), 4),
        "e2x",
        s.effect.effect_2x_h,
        flush=True,
    )


go("all")
orig_arm, orig_st = sh.ShiftArm.platform_rise_mm, sh.ShiftTwin.T_world_station
sh.ShiftArm.platform_rise_mm = lambda self, m: 0.0
go("no platform")
sh.ShiftTwin.T_world_station = lambda self, name: self.world.T_world_station[name]
go("no platform, no stands")
sh.ShiftArm.platform_rise_mm = orig_arm
go("platform, no stands")
sh.ShiftTwin.T_world_station = orig_st
sh.STRATIFICATION_K_PER_M_PER_K = 0.0
go("no gradient rise")
sh.STRATIFICATION_K_PER_M_PER_K = 0.1
sh.LINK_TAU_FACTORS = (1.0,) * 6
go("no link lags")
