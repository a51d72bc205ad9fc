"""The metrology results on aimmcal.result.Result: success, status and message."""

import numpy as np
import pytest

from aimmcal.errors import IdentificationError
from aimmcal.metrology._minpack import lm
from aimmcal.metrology.base_station import (
    SensorReadings,
    design_base_station,
    locate_target,
    measurable,
    measure_tcp,
)
from aimmcal.metrology.transfer import PointSet, UncertainPose, adjust_stations, station_transfer
from aimmcal.registration import fit_rigid
from aimmcal.result import Result
from aimmcal.simulation.stations import simulate_sensor_readings
from aimmcal.transforms import apply, from_xyz_euler, translation


def test_lm_result_reports_the_solver_code_beside_the_words():
    res = lm(lambda x: x - 1.0, np.zeros(2), lambda x: np.eye(2), xtol=1e-12, ftol=1e-12, max_nfev=None)
    assert isinstance(res, Result) and res.solver_status > 0
    assert res.success and res.status == "converged" and res.require() is res
    stuck = lm(lambda x: np.exp(x) + 1.0, np.zeros(1), lambda x: np.exp(x)[:, None], xtol=1e-15, ftol=1e-15, max_nfev=2)
    assert stuck.solver_status == 0 and not stuck.success and stuck.status == "not_converged"
    with pytest.raises(IdentificationError, match="fit: The maximum number of function evaluations is exceeded"):
        stuck.require(source="fit")


def test_transfer_and_adjustment_results(rng):
    T = from_xyz_euler([800, -300, 1200], [0.3, -0.4, 2.0])
    pb = rng.uniform(-2000, 2000, (12, 3))
    ids = tuple(f"C{i}" for i in range(12))
    C = np.broadcast_to(np.eye(3) * 1e-4, (12, 3, 3))
    a = PointSet(ids, apply(T, pb) + rng.normal(0, 0.01, (12, 3)), C, "A")
    b = PointSet(ids, pb, C, "B")
    tr = station_transfer(a, b)
    assert isinstance(tr, Result) and tr.success and tr.status == "converged" and tr.solver_status > 0
    adj = adjust_stations({"A": a, "B": b}, "A")
    assert isinstance(adj, Result) and adj.success and adj.status == "converged" and adj.message
    fit = fit_rigid(a.points, b.points)
    assert fit.success and fit.status == "fitted" and "over 12 points" in fit.message


def test_base_station_results_say_measurable_or_why_not(rng):
    station, target = design_base_station(sigma=0.002)
    T = station.T_station_target_nominal
    m = measurable(station, target, T)
    assert isinstance(m, Result) and m and m.success and m.status == "measurable" and m.message == "measurable"
    far = measurable(station, target, translation([0, 0, 40]) @ T)
    assert not far and far.status == "not_measurable" and "spheres readable" in far.message
    r = simulate_sensor_readings(station, target, T, rng)
    tp = locate_target(station, target, r)
    assert tp.success and tp.status == "measurable" and tp.spheres.status == "all_measured" and tp.spheres.message == "ok"
    v = r.valid.copy()
    v[4] = False
    lost = SensorReadings("BS1", r.sensor_ids, r.distance, v)
    part = locate_target(station, target, lost, min_spheres=3)
    assert part.success and part.spheres.status == "partly_measured" and "sphere 2" in part.spheres.message
    tcp = measure_tcp(station, target, UncertainPose(np.eye(4), np.zeros((6, 6))), lost)
    assert not tcp.success and tcp.status == "not_measurable"
    with pytest.raises(IdentificationError, match="3 of 4 spheres measured, need 4"):
        tcp.require()
    none = locate_target(station, target, simulate_sensor_readings(station, target, translation([0, 0, 40]) @ T, rng))
    assert not none.success and none.spheres.status == "not_measured"
