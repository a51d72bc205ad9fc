"""The orientation conventions stated in docs/conventions.md (KUKA ABC, ABB, FANUC WPR, URDF, aimmcal)."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from aimmcal.io.urdf import base_pose_document
from aimmcal.transforms import from_xyz_euler
from aimmcal.transforms import rot_x as _rx
from aimmcal.transforms import rot_y as _ry
from aimmcal.transforms import rot_z as _rz


def rot_x(t):
    return _rx(t)[..., :3, :3]


def rot_y(t):
    return _ry(t)[..., :3, :3]


def rot_z(t):
    return _rz(t)[..., :3, :3]


angle = st.floats(-170, 170)


@given(angle, angle, angle)
def test_table_of_conventions(a, b, c):
    A, B, C = np.deg2rad([a, b, c])
    kuka = rot_z(A) @ rot_y(B) @ rot_x(C)  # KUKA ABC: Rz(A) Ry(B) Rx(C)
    np.testing.assert_allclose(Rotation.from_euler("ZYX", [a, b, c], degrees=True).as_matrix(), kuka, atol=1e-12)
    # = URDF rpy (C, B, A) = FANUC WPR (C, B, A): fixed axes X, Y, Z
    np.testing.assert_allclose(Rotation.from_euler("xyz", [c, b, a], degrees=True).as_matrix(), kuka, atol=1e-12)
    # aimmcal's rx, ry, rz: Rx Ry Rz (intrinsic XYZ)
    ours = from_xyz_euler([0, 0, 0], [a, b, c], "XYZ", degrees=True)[:3, :3]
    np.testing.assert_allclose(ours, rot_x(A) @ rot_y(B) @ rot_z(C), atol=1e-12)
    # ABB quaternion [q1..q4] is scalar first
    w, x, y, z = np.roll(Rotation.from_matrix(kuka).as_quat(), 1)
    np.testing.assert_allclose(Rotation.from_quat([x, y, z, w]).as_matrix(), kuka, atol=1e-12)


def test_workshop_rpy_is_not_urdf_rpy():
    T = from_xyz_euler([0, 0, 0], [30, 20, 10], "XYZ", degrees=True)
    urdf_same_numbers = Rotation.from_euler("xyz", [30, 20, 10], degrees=True).as_matrix()
    assert np.abs(T[:3, :3] - urdf_same_numbers).max() > 0.1
    doc = base_pose_document(T)
    np.testing.assert_allclose(Rotation.from_euler("xyz", doc["urdf_origin"]["rpy_rad"]).as_matrix(), T[:3, :3], atol=1e-12)
    np.testing.assert_allclose(doc["rpy"], [30, 20, 10], atol=1e-12)
