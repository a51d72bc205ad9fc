import json

import numpy as np

from aimmcal.cli import main
from aimmcal.experiments.network import run_network_experiment
from aimmcal.metrology.files import load_distance_readings, load_point_set
from aimmcal.metrology.multilateration import self_calibrate

KEYS = (
    "validation_mean_mm_ref_a",
    "validation_mean_mm_ref_b",
    "transform_error_mm",
    "transform_error_deg",
    "single_tracker_mean_mm",
    "igps_mean_mm",
)


def test_experiment_network_json_and_out(tmp_path, capsys):
    p = tmp_path / "n.json"
    assert main(["experiment", "network", "--seed", "1", "--json", str(p), "--out", str(tmp_path / "o")]) == 0
    doc = json.loads(p.read_text())
    for k in KEYS:
        assert k in doc and np.isfinite(doc[k])
    assert doc["validation_mean_mm_ref_a"] <= 0.0377 and doc["validation_mean_mm_ref_b"] <= 0.0377
    assert doc["tracker_error_a_mm"] <= 0.02 and doc["tracker_error_b_mm"] <= 0.02  # the default experiment
    assert doc["points"] == "planned"
    assert doc["transform_error_mm"] < doc["validation_mean_mm_ref_a"]
    assert doc["single_tracker_mean_mm"] < doc["igps_mean_mm"]
    out = capsys.readouterr().out
    assert "validation mean, A reference" in out and "0.0377" in out
    assert (tmp_path / "o" / "fig12_common_point_errors.png").stat().st_size > 10_000
    # the written files are valid inputs of the real-data path
    readings = load_distance_readings(tmp_path / "o" / "distances.csv")
    assert set(readings) == {"A", "B"}
    sol = self_calibrate(readings["A"])
    pts = load_point_set(tmp_path / "o" / "common_points_A.csv")
    np.testing.assert_allclose(sol.point_positions, pts.points, atol=1e-5)


def test_experiment_network_over_seeds():
    # The claim holds beyond one lucky seed: validation mean <= 0.0377 mm with 5 um noise.
    s = [run_network_experiment(seed=k).summary() for k in range(8)]
    assert max(max(d["validation_mean_mm_ref_a"], d["validation_mean_mm_ref_b"]) for d in s) <= 0.0377
    assert np.mean([d["transform_error_mm"] / d["validation_mean_mm_ref_a"] for d in s]) < 1.0


def test_experiment_network_uniform_layout(tmp_path):
    p = tmp_path / "u.json"
    assert main(["experiment", "network", "--seed", "3", "--layout", "uniform", "--json", str(p)]) == 0
    doc = json.loads(p.read_text())
    assert doc["points"] == "uniform" and doc["validation_mean_mm_ref_a"] <= 0.0377


def test_experiment_network_bad_input(capsys):
    assert main(["experiment", "network", "--distance-noise-um", "-1"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "aimmcal: error: --distance-noise-um: must be > 0 µm, got -1"


def test_experiment_base_station(tmp_path, capsys):
    p = tmp_path / "b.json"
    assert main(["experiment", "base-station", "--seed", "2", "--trials", "6", "--json", str(p), "--out", str(tmp_path)]) == 0
    doc = json.loads(p.read_text())
    assert doc["tcp_error_max_mm"] < 0.1 and doc["tcp_predicted_sigma3d_mm"] < 0.1
    assert doc["dominant_term"] in ("station_pose", "sensor_readings")
    # Free 3-sensor fits are exactly determined (3D sigma ~3.7 um): about 1 in 1000 exceeds 10 um, and
    # one of these 24 does (10.4 um); the centres adjusted to the target layout (2.5 um) stay inside.
    assert doc["adjusted_centre_error_max_mm"] <= 0.010 and doc["sphere_centre_error_p99_mm"] <= 0.010
    assert doc["adjusted_centre_predicted_sigma3d_mm"] < doc["sphere_centre_predicted_sigma3d_mm"] < 0.004
    assert (tmp_path / "base_station_tcp_errors.png").exists()
    assert main(["experiment", "base-station", "--sensor-noise-um", "0"]) == 2
    assert "--sensor-noise-um: must be > 0 µm, got 0" in capsys.readouterr().err
