"""The monitor's no-drift false alarms by cause (docs/monitor.md, "Measured"): one calibration per seed, the
no-drift shift with each fix switched off alone (checks through the pre-pose, the inadequacy in S, the steady hall).

    PYTHONPATH=src OPENBLAS_NUM_THREADS=1 python bench/monitor_diag/causes.py 0 1
"""

import sys

import numpy as np

import aimmcal.simulation.shift as sh
import aimmcal.workflow.monitor as wm
from aimmcal.simulation.workshop import load_workshop_and_simulation
from aimmcal.workflow import online

ws, sim = load_workshop_and_simulation(None)
orig_measure = wm.measure_check


def straight(devices, run, plan, rows):
    out = []
    for i in rows:
        devices.move_to(plan.q[i])
        out.append(
            online._read_station(run.workshop, run.network, devices, plan.station[i], plan.rotation[i], plan.q[i], 0, "check")
        )
    return out


orig_frozen = sh.HallProfile.frozen
for seed in [int(x) for x in sys.argv[1:]]:
    twin, run = sh.calibrate_shift(ws, sim, seed)
    for label, pre, inad, steady in [
        ("all three", 1, 1, 1),
        ("no pre-pose", 0, 1, 1),
        ("no inadequacy", 1, 0, 1),
        ("hall drifting on", 1, 1, 0),
        ("none of them (= main)", 0, 0, 0),
    ]:
        sh.measure_check = orig_measure if pre else straight
        sh.HallProfile.frozen = orig_frozen if steady else (lambda self, m: float(m))
        s = sh.run_shift(
            sh.fork_twin(twin),
            run,
            seed,
            hours=8,
            checks_per_hour=4,
            drift="none",
            options=wm.MonitorOptions(inadequacy=bool(inad)),
        )
        u = s.monitor.thermal_score
        print(
            seed,
            label,
            "alarms",
            int(s.monitor.alarm.sum()),
            "of",
            s.monitor.time_h.size,
            f"u mean {np.nanmean(u):.2f} sd {np.nanstd(u, ddof=1):.2f}",
            f"zrest mean {np.nanmean(s.monitor.z_rest):.2f}",
            f"with {s.with_update_mm.mean():.4f} without {s.without_update_mm.mean():.4f}",
            flush=True,
        )
