"""UR presets: UR's published DH, converted exactly to Hayati (same flange pose for every q)."""

from pathlib import Path

import numpy as np
import pytest

from aimmcal.io.importers import read_ur_joint_origins
from aimmcal.kinematics import forward_kinematics
from aimmcal.kinematics.conventions import model_from_joint_origins
from aimmcal.kinematics.presets import PRESETS, UR_DH_M, ur_dh_table

NOMINAL_DIR = Path(__file__).resolve().parents[3] / "shared" / "datasets" / "ur_nominal_default_kinematics"


def dh_chain(table, q):
    """Independent standard-DH evaluation ``Π Rz(θ+q)·Tz(d)·Tx(a)·Rx(α)`` in mm, ``(N, 4, 4)``."""
    T = np.broadcast_to(np.eye(4), q.shape[:-1] + (4, 4))
    for j in range(6):
        th = table["theta"][j] + q[..., j]
        d, a, al = 1000.0 * table["d"][j], 1000.0 * table["a"][j], table["alpha"][j]
        c, s, ca, sa = np.cos(th), np.sin(th), np.cos(al), np.sin(al)
        A = np.zeros(q.shape[:-1] + (4, 4))
        A[..., 0, :] = np.stack([c, -s * ca, s * sa, a * c], -1)
        A[..., 1, :] = np.stack([s, c * ca, -c * sa, a * s], -1)
        A[..., 2, :] = np.stack([0 * c, sa + 0 * c, ca + 0 * c, d + 0 * c], -1)
        A[..., 3, 3] = 1.0
        T = T @ A
    return T


@pytest.mark.parametrize("name", sorted(UR_DH_M))
def test_ur_preset_equals_published_dh(name, rng):
    model = PRESETS[name]()
    q = rng.uniform(-2 * np.pi, 2 * np.pi, (500, 6))
    T, T_ref = forward_kinematics(model, q), dh_chain(ur_dh_table(name), q)
    assert np.abs(T[..., :3, 3] - T_ref[..., :3, 3]).max() < 1e-9
    assert np.abs(T[..., :3, :3] - T_ref[..., :3, :3]).max() < 1e-12
    assert model.conventions == ("hayati",) * 6
    np.testing.assert_allclose(model.joint_limits, [[-2 * np.pi, 2 * np.pi]] * 6)
    # a wrong published length (1 mm on a2) is seen
    table = ur_dh_table(name)
    table["a"] = (0.0, table["a"][1] + 0.001, *table["a"][2:])
    assert np.abs(dh_chain(table, q)[..., :3, 3] - T[..., :3, 3]).max() > 0.5


@pytest.mark.parametrize("name", sorted(UR_DH_M))
def test_ur_preset_equals_ur_default_kinematics(name, rng):
    path = NOMINAL_DIR / f"{name}_default_kinematics.yaml"
    if not path.exists():
        pytest.skip(f"real dataset not available: {path}")
    urdf = model_from_joint_origins(read_ur_joint_origins(path), tool=np.eye(4), name=name)
    q = rng.uniform(-2 * np.pi, 2 * np.pi, (500, 6))
    T, T_ref = forward_kinematics(PRESETS[name](), q), forward_kinematics(urdf, q)
    assert np.abs(T[..., :3, 3] - T_ref[..., :3, 3]).max() < 1e-6
    assert np.abs(T[..., :3, :3] - T_ref[..., :3, :3]).max() < 1e-9
