"""Issue 20 part 4: the headline pinned. Two-sided per-seed bounds on the figures the README and
docs/workshop.md state for ``aimmcal run --seed 0..2`` (paper-spec, the built-in workshop).

Measured at main f8056d4 (= /work/notes/issue-20b.md, reproduced to the digit): after 0.0930,
0.0573, 0.0565 mm; predicted 0.0849, 0.0612, 0.0496 mm; variance factor stated 2.829, 2.249, 2.328
→ after VCE 1.074, 1.050, 1.024. Margin: half the seed-to-seed standard deviation over seeds 0–9
(SD: after 0.0110 mm, predicted 0.0121 mm, stated VF 0.316, VF after VCE 0.0195), so a change of a seed's
figure by less than half the typical difference between two seeds passes and a larger one fails;
the figures are deterministic for a seed (the spread is not a run-to-run noise). A change that
reorders the random draws moves every seed by about one standard deviation and must re-measure.
"""

import numpy as np
import pytest

#: seed: (after, predicted, stated variance factor, variance factor after VCE), measured
MEASURED = {0: (0.0930, 0.0849, 2.829, 1.074), 1: (0.0573, 0.0612, 2.249, 1.050), 2: (0.0565, 0.0496, 2.328, 1.024)}
#: half the standard deviation over seeds 0–9 of each figure (issue-20b notes' per-seed table). Each of the
#: five mutations of issue 20 part 4 fails a test here or in tests/simulation/test_twin_errors_pinned.py
#: (checked by hand; /work/notes/issue-20-pin.md)
MARGIN = (0.0055, 0.0061, 0.16, 0.010)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_after_predicted_and_variance_factor_per_seed(paper_spec_seeds, seed):
    run, _, scores, _ = paper_spec_seeds[seed]
    got = (
        scores.after.mean,
        float(run.predicted_after_mm.mean()),
        run.variance.initial_variance_factor,
        run.variance.variance_factor,
    )
    for name, g, m, d in zip(("after", "predicted", "stated VF", "VF after VCE"), got, MEASURED[seed], MARGIN, strict=True):
        assert m - d <= g <= m + d, f"seed {seed} {name}: {g:.4f} not in {m} ± {d}"
    assert run.variance.reweighted and run.variance.passed


#: seed: mean task-pose error along tool.x, tool.y, tool.z (µm), measured (the fixture's visits)
TOOL_BIAS_UM = {0: (-3.0, 2.6, -29.6), 1: (-2.0, -2.4, -1.9), 2: (-1.1, -6.9, 5.7)}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_tool_frame_bias_at_the_task_poses_per_seed(paper_spec_seeds, seed):
    # the mean error along each tool axis at the task poses, pinned per seed within 3 of its
    # standard errors (the visits' scatter: 3.7-9.3 µm). Seed 0 keeps a real -29.6 µm (6 se) along
    # tool z (the worst seed, after 0.093 mm); +30 µm on the calibrated tool.z moves every seed's
    # tool.z figure by -30 µm (> 3 se)
    bias = paper_spec_seeds[seed][3]
    for n, m in zip(("tool.x", "tool.y", "tool.z"), TOOL_BIAS_UM[seed], strict=True):
        mean, se = bias[n]
        assert 0.002 < se < 0.012, (n, se)  # the visits scatter (not a noise-free arm)
        assert abs(mean * 1000 - m) <= 3 * se * 1000, f"seed {seed} {n}: {mean * 1000:.1f} µm, measured {m} ± {3 * se * 1000:.1f}"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_tracker_network_fits_to_the_stated_noise(paper_spec_seeds, seed):
    # the trackers' self-calibration of each observation station, pooled: σ0 of unit weight with the
    # stated 5 µm is a χ² figure, 1 ± 1/sqrt(2 dof) (0.072 for dof = 97): bound 1 ± 4 of those.
    # Measured 1.129, 1.010, 1.118 (seeds 0-2); noise-free trackers: 0.51, 0.12, 0.31; twice the
    # noise: 2.08, 1.99, 2.15 (the centring and scale errors, not in the stated σ, keep it above 1)
    run = paper_spec_seeds[seed][0]
    sols = run.network.solutions.values()
    dof = sum(s.dof for s in sols)
    s0 = np.sqrt(sum(s.sigma0**2 * s.dof for s in sols) / dof)
    half = 4.0 / np.sqrt(2.0 * dof)
    assert dof >= 90 and 1 - half <= s0 <= 1 + half, (s0, dof)
