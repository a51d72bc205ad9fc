"""The χ² test of the variance factor and variance-component estimation recover what was simulated."""

import numpy as np
import pytest

from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import identify_joint
from aimmcal.kinematics import kuka_kr500, kuka_kr500_paper_truth, sample_configurations, tcp_position
from aimmcal.workflow.stages.weighting import block_diag as _block_diag
from aimmcal.workflow.variance import weighted_fit


def _components(n: int, rng) -> dict:
    """A shared-per-group component (6 groups of correlated rows) and a diagonal one."""
    group = np.arange(n) % 6
    shared = np.zeros((3 * n, 3 * n))
    for g in range(6):
        rows = (3 * np.flatnonzero(group == g)[:, None] + np.arange(3)).ravel()
        shared[np.ix_(rows, rows)] = np.kron(np.ones((rows.size // 3,) * 2), np.eye(3) * 0.02**2)
    diag = _block_diag(np.broadcast_to(np.eye(3) * 0.03**2, (n, 3, 3)).copy())
    return {"shared": shared, "sensor": diag}


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_vce_recovers_known_component_scales(seed):
    rng = np.random.default_rng(seed)
    truth, nominal = kuka_kr500_paper_truth(), kuka_kr500()
    n = 120
    q = sample_configurations(truth, n, rng)
    comps = _components(n, rng)
    theta_true = {"shared": 4.0, "sensor": 0.36}
    C = sum(theta_true[k] * Q for k, Q in comps.items())
    p = tcp_position(truth, q) + (np.linalg.cholesky(C) @ rng.standard_normal(3 * n)).reshape(n, 3)
    stated = sum(comps.values())
    data = Measurements(q=q, p_world=p, sigma_mm=np.sqrt(np.diagonal(stated).reshape(-1, 3).mean(1)), covariance_mm2=stated)
    result, test = weighted_fit(lambda d: identify_joint(nominal, d), data, comps)
    assert test.reweighted and test.initial_p_value < 0.05  # the stated covariance was wrong, and it was seen
    assert test.passed and 0.7 < test.variance_factor < 1.3
    # the diagonal component is well determined; the shared one from 6 groups only (two-sided, wide)
    assert 0.36 * 0.7 < test.components["sensor"] < 0.36 * 1.4
    assert 4.0 / 2.5 < test.components["shared"] < 4.0 * 2


def test_vce_leaves_a_right_covariance_alone():
    rng = np.random.default_rng(11)
    truth, nominal = kuka_kr500_paper_truth(), kuka_kr500()
    n = 80
    q = sample_configurations(truth, n, rng)
    comps = _components(n, rng)
    C = sum(comps.values())
    p = tcp_position(truth, q) + (np.linalg.cholesky(C) @ rng.standard_normal(3 * n)).reshape(n, 3)
    data = Measurements(q=q, p_world=p, sigma_mm=np.sqrt(np.diagonal(C).reshape(-1, 3).mean(1)), covariance_mm2=C)
    _, test = weighted_fit(lambda d: identify_joint(nominal, d), data, comps)
    assert test.passed and not test.reweighted and test.components == {"shared": 1.0, "sensor": 1.0}
