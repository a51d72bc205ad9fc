import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from aimmcal.errors import DataError
from aimmcal.experiments.network import COMMON_MAX, COMMON_MIN, TRACKERS_A, TRACKERS_B_LOCAL, paper_T_a_b
from aimmcal.metrology.base_station import design_base_station, measure_tcp
from aimmcal.metrology.network import calibrate_network
from aimmcal.simulation.stations import simulate_sensor_readings
from aimmcal.simulation.trackers import simulate_distance_readings
from aimmcal.transforms import apply, from_xyz_euler

T_WS = from_xyz_euler([3000.0, 5000.0, -800.0], [0.0, 0.0, 0.7])


def observations(rng, station, smr_by="B", n=40, sigma=0.005):
    SB = apply(paper_T_a_b(), TRACKERS_B_LOCAL)
    P = rng.uniform(COMMON_MIN, COMMON_MAX, (n, 3))
    ids = [f"P{i}" for i in range(n)]
    smr = apply(T_WS, station.smr_positions)
    a_pts, a_ids = P, ids
    b_pts, b_ids = P, ids
    if smr_by == "B":
        b_pts, b_ids = np.vstack([P, smr]), ids + list(station.smr_ids)
    else:
        a_pts, a_ids = np.vstack([P, smr]), ids + list(station.smr_ids)
    return {
        "A": simulate_distance_readings(TRACKERS_A, a_pts, sigma, rng, point_ids=a_ids),
        "B": simulate_distance_readings(SB, b_pts, sigma, rng, point_ids=b_ids),
    }


def test_world_station_through_a_transfer_agrees_with_covariance(rng):
    station, target = design_base_station()
    z = []
    for _ in range(15):
        cal = calibrate_network(observations(rng, station), [station], reference="A")
        assert cal.smr_observer == {"BS1": "B"}
        pose = cal.T_world_station["BS1"]
        d = np.r_[Rotation.from_matrix(pose.T[:3, :3] @ T_WS[:3, :3].T).as_rotvec(), pose.T[:3, 3] - T_WS[:3, 3]]
        z.append(d @ np.linalg.solve(pose.covariance, d))
        assert np.linalg.norm(d[3:]) < 0.1
    assert 3.0 < np.mean(z) < 10.0  # chi-square 6 dof, 15 samples
    # entry point (b): one set of readings -> TCP in world with covariance
    T_st = station.T_station_target_nominal
    m = measure_tcp(station, target, pose, simulate_sensor_readings(station, target, T_st, rng))
    truth = apply(T_WS @ T_st, target.T_target_tcp[:3, 3])
    assert m.success and np.linalg.norm(m.p_world - truth) < 5 * np.sqrt(np.trace(m.covariance))
    assert np.sqrt(np.trace(m.covariance)) < 0.1


def test_single_station_and_errors(rng):
    station, _ = design_base_station()
    obs = observations(rng, station, smr_by="A")
    cal = calibrate_network({"A": obs["A"]}, [station])
    assert cal.smr_observer["BS1"] == "A"
    np.testing.assert_allclose(cal.T_world_station["BS1"].T, T_WS, atol=0.1)
    with pytest.raises(DataError, match=r"reference 'C' not among the observation stations \['A', 'B'\]"):
        calibrate_network(obs, [station], reference="C")
    other, _ = design_base_station(name="BS2")
    with pytest.raises(DataError, match=r"base station BS2: SMRs \['BS2.SMR1', 'BS2.SMR2', 'BS2.SMR3'\] are not all read"):
        calibrate_network(obs, [station, other])
    sub = {"A": obs["A"].subset_points([f"P{i}" for i in range(20)]), "B": obs["B"].subset_points([f"P{i}" for i in range(18, 40)])}
    with pytest.raises(DataError, match="stations A and B share 2 points, need >= 3"):
        calibrate_network(sub, [])
