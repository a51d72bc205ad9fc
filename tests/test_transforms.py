import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from aimmcal.errors import DataError
from aimmcal.registration import fit_rigid
from aimmcal.testing import assert_batch_equals_loop, assert_poses_close, assert_rotation, assert_transform
from aimmcal.transforms import (
    apply,
    as_xyz_euler,
    check_transform,
    from_xyz_euler,
    homogeneous,
    invert,
    orthonormalize,
    rot_x,
    rot_y,
    rot_z,
)

angles = st.floats(-np.pi, np.pi, allow_nan=False)


@given(angles)
def test_elementary_rotations_match_scipy(a):
    for f, axis in ((rot_x, "x"), (rot_y, "y"), (rot_z, "z")):
        np.testing.assert_allclose(f(a)[:3, :3], Rotation.from_euler(axis, a).as_matrix(), atol=1e-15)


def test_batch_equals_loop(rng):
    a = rng.uniform(-3, 3, size=(5, 7))
    assert_batch_equals_loop(lambda a: rot_x(a) @ rot_z(2 * a), a, core_ndim=0, atol=1e-15)


@settings(max_examples=50)
@given(st.lists(angles, min_size=3, max_size=3), st.lists(st.floats(-1e4, 1e4), min_size=3, max_size=3))
def test_invert_and_euler_round_trip(ang, xyz):
    T = from_xyz_euler(xyz, ang)
    assert_transform(T)
    assert_poses_close(T @ invert(T), np.eye(4), mm=1e-9, rad=1e-9)
    assert_poses_close(from_xyz_euler(*as_xyz_euler(T)), T, mm=1e-9, rad=1e-9)


def test_xyz_euler_is_rx_ry_rz():
    T = from_xyz_euler([1, 2, 3], [0.1, 0.2, 0.3])
    ref = rot_x(0.1) @ rot_y(0.2) @ rot_z(0.3)
    np.testing.assert_allclose(T[:3, :3], ref[:3, :3], atol=1e-15)
    np.testing.assert_allclose(T[:3, 3], [1, 2, 3])


def test_check_transform_errors():
    with pytest.raises(DataError, match=r"shape \(\.\.\., 4, 4\)"):
        check_transform(np.eye(3))
    bad = np.stack([np.eye(4), np.eye(4)])
    bad[1, 0, 0] = 1.1
    with pytest.raises(DataError, match="not orthonormal.*index 1"):
        check_transform(bad, "poses")
    nan = np.eye(4)
    nan[0, 3] = np.nan
    with pytest.raises(DataError, match="non-finite"):
        check_transform(nan)
    refl = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(DataError, match="det"):
        check_transform(refl)


def test_orthonormalize_paper_eq14():
    R = np.array([[-0.4005, -0.234, -0.8859], [-0.8850, 0.3491, 0.3079], [0.2372, 0.9074, -0.3469]])
    Q = orthonormalize(R)
    assert_rotation(Q, atol=1e-12)
    assert np.abs(Q - R).max() < 2e-3


def test_fit_rigid_recovers_transform(rng):
    R = Rotation.random(random_state=rng).as_matrix()
    T = homogeneous(R, rng.normal(0, 1000, 3))
    pb = rng.normal(0, 500, (20, 3))
    fit = fit_rigid(apply(T, pb), pb)
    assert_poses_close(fit.T_a_b, T, mm=1e-9, rad=1e-9)
    assert fit.rms < 1e-9


def test_fit_rigid_errors():
    with pytest.raises(DataError, match="at least 3"):
        fit_rigid(np.zeros((2, 3)), np.zeros((2, 3)))
    line = np.outer(np.arange(5.0), [1, 2, 3])
    with pytest.raises(DataError, match="collinear"):
        fit_rigid(line, line)
    with pytest.raises(DataError, match="must both be"):
        fit_rigid(np.zeros((4, 3)), np.zeros((5, 3)))


def test_atomic_write_permissions_and_no_partial_file(tmp_path):
    import os
    import stat

    from aimmcal.io.atomic import atomic_write, atomic_write_text

    atomic_write_text(tmp_path / "a.txt", "x")
    mode = stat.S_IMODE(os.stat(tmp_path / "a.txt").st_mode)
    mask = os.umask(0)
    os.umask(mask)
    assert mode == 0o666 & ~mask
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_write(tmp_path / "b.txt") as f:
            f.write("half")
            raise RuntimeError("boom")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
