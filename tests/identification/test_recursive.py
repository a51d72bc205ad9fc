"""The recursive update equals the batch refit; process noise lets parameters move; error paths."""

import numpy as np
import pytest

from aimmcal.errors import IdentificationError
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import identify_joint
from aimmcal.identification.recursive import RecursiveState, recursive_update
from aimmcal.kinematics import kuka_kr500, kuka_kr500_paper_truth, sample_configurations, tcp_position
from aimmcal.kinematics.fk import identification_jacobian


def _data(truth, n, rng, sigma=0.01):
    q = sample_configurations(truth, n, rng)
    return Measurements(q=q, p_world=tcp_position(truth, q) + rng.normal(0, sigma, (n, 3)), sigma_mm=np.full(n, sigma))


def _joined(a: Measurements, b: Measurements) -> Measurements:
    return Measurements(
        q=np.vstack([a.q, b.q]), p_world=np.vstack([a.p_world, b.p_world]), sigma_mm=np.concatenate([a.sigma_mm, b.sigma_mm])
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recursive_update_equals_the_batch_refit(seed):
    rng = np.random.default_rng(seed)
    truth, nominal = kuka_kr500_paper_truth(), kuka_kr500()
    a, b = _data(truth, 60, rng), _data(truth, 12, rng)
    first = identify_joint(nominal, a)
    batch = identify_joint(nominal, _joined(a, b), free=list(first.free), initial=first.model)
    one = recursive_update(RecursiveState.from_result(first), b)
    # measurement by measurement: the same
    seq = RecursiveState.from_result(first)
    for i in range(len(b)):
        seq = recursive_update(seq, b.subset([i]))
    q = sample_configurations(truth, 100, rng)
    for s in (one, seq):
        assert np.abs(tcp_position(s.model, q) - tcp_position(batch.model, q)).max() <= 1e-6
    # the information: old rows linearised at the first fit, new rows at the update; the batch at its
    # solution — the same predicted TCP uncertainty to first order (1e-3 relative)
    C_batch = np.linalg.inv(batch.variance_factor * np.linalg.inv(batch.covariance))
    J = identification_jacobian(batch.model, q[:20])[..., batch.model.index(list(batch.free))]
    tr = lambda C: np.einsum("nri,ij,nrj->n", J, C, J)  # noqa: E731
    np.testing.assert_allclose(tr(one.covariance), tr(C_batch), rtol=1e-3)
    assert seq.updates == len(b) and one.updates == 1
    # the predicted TCP covariance shrinks with the new data
    assert (
        np.trace(one.predicted_tcp_covariance(q[:5]), axis1=1, axis2=2).sum()
        < np.trace(RecursiveState.from_result(first).predicted_tcp_covariance(q[:5]), axis1=1, axis2=2).sum()
    )


def test_process_noise_lets_a_drifting_parameter_follow(rng):
    truth, nominal = kuka_kr500_paper_truth(), kuka_kr500()
    first = identify_joint(nominal, _data(truth, 60, rng))
    drifted = truth.with_parameters({"joint2.a": truth["joint2.a"] + 0.05})  # 50 µm of thermal growth
    new = _data(drifted, 10, rng)
    k = first.free.index("joint2.a")
    q_noise = np.zeros(len(first.free))
    q_noise[k] = 0.05**2
    stiff = recursive_update(RecursiveState.from_result(first), new)
    loose = recursive_update(RecursiveState.from_result(first), new, process_noise=q_noise)
    err = lambda s: abs(s.model["joint2.a"] - drifted["joint2.a"])  # noqa: E731
    assert err(loose) < 0.5 * err(stiff)
    with pytest.raises(IdentificationError, match="process_noise must be"):
        recursive_update(RecursiveState.from_result(first), new, process_noise=[1.0])
