"""Issue 20 part 4: the twin's metrology errors are the budget's, not only "some error".

Each test reads what the twin drew or reported against an independent computation of the truth
(distances from the positions; the certificate against the as-built geometry) and bounds the
scatter on both sides, so a noise-free or a doubled noise, an as-built station equal to its
certificate or a biased one fails (mutations checked by hand: /work/notes/issue-20-pin.md).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aimmcal.simulation.twin import DigitalTwin
from aimmcal.simulation.workshop import load_workshop_and_simulation
from aimmcal.transforms import apply


@pytest.fixture(scope="module")
def workshop():
    return load_workshop_and_simulation(None)


def _noise_only_twin(ws, sim, seed):
    """paper-spec with every tracker error but the reading noise (and the hall) switched off."""
    b = sim.budget.replace(
        trackers={
            "smr_centring_um": 0.0,
            "nest_repeatability_um": 0.0,
            "air_temperature_K": 0.0,
            "air_pressure_hPa": 0.0,
            "air_drift_K_per_h": 0.0,
        },
        stations={"stand_drift_K_per_h": 0.0},
    )
    return DigitalTwin(ws, dataclasses.replace(sim, budget=b), seed)


def _true_points(twin) -> dict[str, np.ndarray]:
    w = twin.workshop
    pts = {f"M{i + 1}": p for i, p in enumerate(np.asarray(w.monuments, float))}
    pts.update({f"C{i + 1}": p for i, p in enumerate(twin.common_points)})
    for s in w.stations:
        st = twin.world.stations[s.name]
        pts.update(zip(st.smr_ids, apply(twin.T_world_station(s.name), st.smr_positions), strict=True))
    return pts


def test_tracker_readings_scatter_at_the_stated_sigma(workshop):
    # the twin's interferometer readings minus the distances computed here from the true tracker
    # and point positions: mean ~0 and σ = distance_sigma_um (5 µm in paper-spec) on both sides
    ws, sim = workshop
    sigma = sim.budget.trackers.distance_sigma_um / 1000.0
    assert sigma == pytest.approx(0.005)  # paper-spec: the AT960 ADM's 10 µm read as k = 2
    resid = []
    for seed in (0, 1):
        twin = _noise_only_twin(ws, sim, seed)
        out = twin.devices().tracker_distances()
        pts = _true_points(twin)
        for name, d in out.items():
            S = np.asarray(ws.trackers[name], float)[d.tracker_index]
            P = np.array([pts[d.point_ids[j]] for j in d.point_index])
            resid.append(d.distance - np.linalg.norm(P - S, axis=1))
    r = np.concatenate(resid)
    assert r.size > 200
    se = 1.0 / np.sqrt(2 * r.size)  # relative standard error of a sample σ
    assert abs(r.mean()) < 4 * sigma / np.sqrt(r.size), r.mean()
    assert 1 - 5 * se < r.std() / sigma < 1 + 5 * se, r.std() / sigma


def test_as_built_stations_differ_from_the_certificate_by_its_tolerance(workshop):
    # every sensor origin and SMR nest of the as-built stations against the certificate the
    # estimator holds: z-scores (σ = tolerance / 2) have mean 0 and unit RMS, two-sided
    from aimmcal.workflow.workshop import station_designs

    ws, sim = workshop
    sigma = sim.budget.stations.geometry_tolerance_um / 1000.0 / 2.0
    assert sigma == pytest.approx(0.005)
    designs = station_designs(ws)
    z = []
    for seed in (0, 1, 2):
        twin = DigitalTwin(ws, sim, seed)
        for s in ws.stations:
            design, _ = designs[s.name]
            true = twin.world.stations[s.name]
            # the as-built station also grew by the stations' thermal_K (a uniform scale): take it out
            scale = 1.0 + _growth(sim)
            z.append(((true.origins / scale - design.origins) / sigma).ravel())
            z.append(((true.smr_positions / scale - design.smr_positions) / sigma).ravel())
    z = np.concatenate(z)
    assert z.size > 200
    assert abs(z.mean()) < 4.0 / np.sqrt(z.size), z.mean()  # a +10 µm bias is +2 here
    assert 0.8 < np.sqrt(np.mean(z**2)) < 1.2, np.sqrt(np.mean(z**2))  # 0 when as-built = certificate


def _growth(sim) -> float:
    from aimmcal.metrology.station_model import EXPANSION_PER_K

    return EXPANSION_PER_K["steel"] * sim.budget.stations.thermal_K


def test_the_as_built_target_differs_from_its_design_by_its_tolerance(workshop):
    # the sphere centres of the true target against the design the estimator certifies: z-scores
    # (σ = target tolerance / 2) over seeds 0-9, mean 0 and unit RMS two-sided; radii as designed
    # (the twin draws no radius error), the TCP kept
    from aimmcal.workflow.workshop import station_designs

    ws, sim = workshop
    sigma = sim.budget.stations.target_tolerance_um / 1000.0 / 2.0
    assert sigma == pytest.approx(0.0025)
    design = next(iter(station_designs(ws).values()))[1]
    z = []
    for seed in range(10):
        t = DigitalTwin(ws, sim, seed).world.target
        z.append(((t.centres - design.centres) / sigma).ravel())
        np.testing.assert_array_equal(t.radii, design.radii)
        np.testing.assert_array_equal(t.T_target_tcp, design.T_target_tcp)
    z = np.concatenate(z)
    assert z.size >= 90
    assert abs(z.mean()) < 4.0 / np.sqrt(z.size), z.mean()
    assert 1 - 5 / np.sqrt(2 * z.size) < np.sqrt(np.mean(z**2)) < 1 + 5 / np.sqrt(2 * z.size), np.sqrt(np.mean(z**2))
