"""Grid expansion (counts, prefix, seeds) and the as-built fleet (determinism, spread = tolerance / 2)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aimmcal.errors import DataError
from aimmcal.kinematics.presets import kuka_kr500, kuka_kr500_paper_truth
from aimmcal.study import AXES, FleetSpec, expand, fleet_robot, fleet_sigma, run_seed, study_from_mapping

axis = st.lists(st.sampled_from([0.01, 0.02, 0.05, 0.1, 0.2]), min_size=1, max_size=3, unique=True)


@settings(max_examples=40, deadline=None)
@given(
    noise=axis,
    poses=st.lists(st.integers(10, 200), min_size=1, max_size=3, unique=True),
    design=st.lists(st.sampled_from(["random", "D", "I"]), min_size=1, max_size=2, unique=True),
    fleet=st.integers(0, 3),
    replicates=st.integers(1, 4),
    seed=st.integers(0, 2**40),
    cut=st.integers(1, 200),
)
def test_expansion_properties(noise, poses, design, fleet, replicates, seed, cut):
    doc = {
        "seed": seed,
        "replicates": replicates,
        "grid": {"noise_mm": noise, "poses": poses, "design": design},
        "fixed": {"candidates": 500},
    }
    if fleet:
        doc["grid"]["robot"] = ["paper", "fleet"]
        doc["fleet"] = {"size": fleet}
    spec = study_from_mapping(doc)
    runs = expand(spec)
    cells = len(noise) * len(poses) * len(design) * (1 + fleet)
    assert len(runs) == spec.n_runs == cells * replicates
    assert [r.index for r in runs] == list(range(len(runs)))
    # every replicate holds every cell exactly once, noise_mm varying fastest
    for rep in range(replicates):
        block = [r for r in runs if r.replicate == rep]
        assert [tuple(r.params[a] for a in AXES) for r in block] == list(itertools.product(*(spec.axis_values(a) for a in AXES)))
        assert block[0].index == rep * cells
    # seeds: a function of (study seed, index) alone, all different
    assert [r.seed for r in runs] == [run_seed(seed, i) for i in range(len(runs))]
    assert len({r.seed for r in runs}) == len(runs)
    assert all(0 <= r.seed < 2**53 for r in runs)
    # --runs: a prefix of the study extended by replicates, whatever the cut
    cut_runs = expand(spec, cut)
    longer = expand(study_from_mapping({**doc, "replicates": -(-cut // cells)}))
    assert len(cut_runs) == cut and cut_runs == longer[:cut]
    assert all(r.study_seed == seed and r.fleet == spec.fleet for r in runs)


def test_run_seed_reference_values():
    # independent: SeedSequence's first 64-bit word, top 53 bits
    ref = int(np.random.SeedSequence([5, 9]).generate_state(1, dtype=np.uint64)[0]) >> 11
    assert run_seed(5, 9) == ref
    assert run_seed(5, 9) != run_seed(9, 5) and run_seed(0, 1) != run_seed(1, 0)


def test_runs_argument_is_checked():
    spec = study_from_mapping({})
    with pytest.raises(DataError, match=r"^--runs: expected an integer >= 1, got 0$"):
        expand(spec, 0)


def test_fleet_members_are_deterministic_and_independent_of_size():
    a = fleet_robot(FleetSpec(size=2), 11, 1)
    b = fleet_robot(FleetSpec(size=50), 11, 1)
    c = fleet_robot(FleetSpec(size=2), 12, 1)
    assert np.array_equal(a.parameters, b.parameters) and a.name == "kuka-kr500-fleet-1"
    assert not np.array_equal(a.parameters, c.parameters)
    assert a.parameter_names == kuka_kr500().parameter_names


def test_fleet_spread_matches_half_the_tolerance():
    nominal = kuka_kr500()
    fleet = FleetSpec(size=400, base_mm=4.0, base_deg=0.2, length_mm=0.4, angle_deg=0.1, tool_mm=1.0)
    dx = np.array([fleet_robot(fleet, 0, k).parameters - nominal.parameters for k in range(fleet.size)])
    sigma = fleet_sigma(fleet, nominal)
    names = nominal.parameter_names
    moved = np.abs(kuka_kr500_paper_truth().parameters - nominal.parameters) > 0
    assert np.array_equal(sigma > 0, moved)  # the Table-3 parameters, and only those
    assert np.all(dx[:, ~moved] == 0)
    expect = {
        "base.x": 2.0,
        "base.rz": np.deg2rad(0.1),
        "joint2.a": 0.2,
        "joint3.alpha": np.deg2rad(0.05),
        "joint2.beta": np.deg2rad(0.05),
        "tool.z": 0.5,
    }
    for name, s in expect.items():
        i = names.index(name)
        assert sigma[i] == pytest.approx(s)
        # 400 draws: the sample std is within ±15 % of σ (about 4 standard errors)
        assert 0.85 * s < dx[:, i].std(ddof=1) < 1.15 * s
        assert abs(dx[:, i].mean()) < 4 * s / np.sqrt(fleet.size)
