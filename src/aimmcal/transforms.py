"""Rigid transforms on batched arrays.

All transforms are homogeneous ``(..., 4, 4)`` arrays with any leading batch shape; points
are ``(..., 3)``. ``T_a_b`` is the pose of frame ``b`` in frame ``a``: ``p_a = T_a_b @ p_b``.
Lengths in millimetres, angles in radians. Rotation sequences follow
:class:`scipy.spatial.transform.Rotation`: upper-case letters are intrinsic (rotations about
the moving axes, composed left to right), lower-case extrinsic.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from aimmcal.errors import DataError

Array = NDArray[np.float64]

#: Default tolerance on ``|R^T R - I|`` (max abs entry) and ``|det R - 1|`` at the boundary.
ORTHONORMAL_TOL = 1e-6


def rot_x(angle: ArrayLike) -> Array:
    """Homogeneous rotation about x by ``angle`` (rad), shape ``(*angle.shape, 4, 4)``.

    >>> np.round(rot_x(np.pi / 2) @ [0, 1, 0, 1], 12)
    array([0., 0., 1., 1.])
    """
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    T = np.zeros(a.shape + (4, 4))
    T[..., 0, 0] = 1.0
    T[..., 1, 1] = c
    T[..., 1, 2] = -s
    T[..., 2, 1] = s
    T[..., 2, 2] = c
    T[..., 3, 3] = 1.0
    return T


def rot_y(angle: ArrayLike) -> Array:
    """Homogeneous rotation about y by ``angle`` (rad)."""
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    T = np.zeros(a.shape + (4, 4))
    T[..., 0, 0] = c
    T[..., 0, 2] = s
    T[..., 1, 1] = 1.0
    T[..., 2, 0] = -s
    T[..., 2, 2] = c
    T[..., 3, 3] = 1.0
    return T


def rot_z(angle: ArrayLike) -> Array:
    """Homogeneous rotation about z by ``angle`` (rad)."""
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    T = np.zeros(a.shape + (4, 4))
    T[..., 0, 0] = c
    T[..., 0, 1] = -s
    T[..., 1, 0] = s
    T[..., 1, 1] = c
    T[..., 2, 2] = 1.0
    T[..., 3, 3] = 1.0
    return T


def translation(xyz: ArrayLike) -> Array:
    """Homogeneous pure translation, ``xyz`` of shape ``(..., 3)`` (mm)."""
    t = np.asarray(xyz, dtype=float)
    T = np.zeros(t.shape[:-1] + (4, 4))
    T[..., :3, :3] = np.eye(3)
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def trans_axis(axis: int, distance: ArrayLike) -> Array:
    """Homogeneous translation by ``distance`` (mm) along axis 0 (x), 1 (y) or 2 (z)."""
    d = np.asarray(distance, dtype=float)
    T = np.zeros(d.shape + (4, 4))
    T[..., 0, 0] = T[..., 1, 1] = T[..., 2, 2] = T[..., 3, 3] = 1.0
    T[..., axis, 3] = d
    return T


def homogeneous(R: ArrayLike, t: ArrayLike) -> Array:
    """Assemble ``(..., 4, 4)`` from rotations ``(..., 3, 3)`` and translations ``(..., 3)``."""
    R = np.asarray(R, dtype=float)
    t = np.asarray(t, dtype=float)
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert(T: ArrayLike) -> Array:
    """Inverse of rigid transforms: ``T_b_a`` from ``T_a_b``, any batch shape."""
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    Rt = np.swapaxes(R, -1, -2)
    return homogeneous(Rt, -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3]))


def apply(T: ArrayLike, points: ArrayLike) -> Array:
    """Map points ``(..., 3)`` of frame b into frame a with ``T_a_b`` ``(..., 4, 4)``."""
    T = np.asarray(T, dtype=float)
    p = np.asarray(points, dtype=float)
    return np.einsum("...ij,...j->...i", T[..., :3, :3], p) + T[..., :3, 3]


def from_xyz_euler(xyz: ArrayLike, angles: ArrayLike, seq: str = "XYZ", *, degrees: bool = False) -> Array:
    """``Trans(xyz) · Rot(seq, angles)``; ``seq`` as in :meth:`scipy.spatial.transform.Rotation.from_euler`.

    With the default ``"XYZ"`` (intrinsic) the rotation is ``Rx(a0) · Ry(a1) · Rz(a2)``: this is
    the convention of the world–base transform of :mod:`aimmcal.kinematics`.
    """
    ang = np.asarray(angles, dtype=float)
    R = Rotation.from_euler(seq, ang.reshape(-1, 3), degrees=degrees).as_matrix()
    return homogeneous(R.reshape(ang.shape[:-1] + (3, 3)), xyz)


def as_xyz_euler(T: ArrayLike, seq: str = "XYZ", *, degrees: bool = False) -> tuple[Array, Array]:
    """Inverse of :func:`from_xyz_euler`: ``(xyz, angles)`` each ``(..., 3)``."""
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    ang = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_euler(seq, degrees=degrees)
    return T[..., :3, 3].copy(), ang.reshape(T.shape[:-2] + (3,))


def rotation_angle(R: ArrayLike) -> Array:
    """Rotation angle (rad, in [0, π]) of rotation matrices ``(..., 3, 3)``; robust near 0 and π."""
    R = np.asarray(R, dtype=float)
    return Rotation.from_matrix(R.reshape(-1, 3, 3)).magnitude().reshape(R.shape[:-2])


def skew(v: ArrayLike) -> Array:
    """Cross-product matrices ``(..., 3, 3)`` with ``skew(v) @ w == cross(v, w)``."""
    v = np.asarray(v, dtype=float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1] = -v[..., 2]
    S[..., 0, 2] = v[..., 1]
    S[..., 1, 0] = v[..., 2]
    S[..., 1, 2] = -v[..., 0]
    S[..., 2, 0] = -v[..., 1]
    S[..., 2, 1] = v[..., 0]
    return S


def rotation_defects(R: ArrayLike) -> tuple[Array, Array]:
    """``(max |RᵀR − I|, det R)`` for each rotation ``(..., 3, 3)`` — the quantities the boundary checks bound."""
    R = np.asarray(R, dtype=float)
    ortho = np.abs(np.einsum("...ji,...jk->...ik", R, R) - np.eye(3)).max(axis=(-2, -1))
    return ortho, np.linalg.det(R)


_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_EYE3 = np.eye(3)
_LAST_ROW.setflags(write=False)
_EYE3.setflags(write=False)


def check_transform(T: ArrayLike, name: str = "transform", *, tol: float = ORTHONORMAL_TOL) -> Array:
    """Validate rigid transforms at a boundary; return them as a float array.

    Raises
    ------
    DataError
        If the shape is not ``(..., 4, 4)``, an entry is not finite, the last row is not
        ``[0, 0, 0, 1]``, or the rotation block is not orthonormal with determinant +1
        (within ``tol``). The message names the first offending batch index.
    """
    T = np.asarray(T, dtype=float)
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        raise DataError(f"expected shape (..., 4, 4), got {T.shape}", source=name)
    flat = T.reshape(-1, 4, 4)
    R = flat[:, :3, :3]
    # the tests below, all at once without locating a failure: accepts exactly what they accept
    if (
        np.isfinite(flat).all()
        and (np.abs(flat[:, 3, :] - _LAST_ROW) <= tol).all()
        and (np.abs(np.einsum("...ji,...jk->...ik", R, R) - _EYE3) <= tol).all()
        and (np.abs(np.linalg.det(R) - 1.0) <= tol).all()
    ):
        return T
    bad = ~np.isfinite(flat).all(axis=(1, 2))
    if bad.any():
        raise DataError(f"non-finite entry at index {int(np.argmax(bad))}", source=name)
    last = np.abs(flat[:, 3, :] - [0, 0, 0, 1]).max(axis=1)
    if (last > tol).any():
        raise DataError(f"last row is not [0, 0, 0, 1] at index {int(np.argmax(last > tol))}", source=name)
    ortho, det = rotation_defects(flat[:, :3, :3])
    bad = (ortho > tol) | (np.abs(det - 1.0) > tol)
    if bad.any():
        i = int(np.argmax(bad))
        raise DataError(
            f"rotation is not orthonormal with det +1 at index {i} "
            f"(|RᵀR - I| = {ortho[i]:.2e}, det = {det[i]:.6f}, tolerance {tol:g})",
            source=name,
        )
    return T


def check_points(p: ArrayLike, name: str = "points") -> Array:
    """Validate a point array ``(..., 3)`` of finite values; return it as float."""
    p = np.asarray(p, dtype=float)
    if p.ndim < 1 or p.shape[-1] != 3:
        raise DataError(f"expected shape (..., 3), got {p.shape}", source=name)
    flat = p.reshape(-1, 3)
    bad = ~np.isfinite(flat).all(axis=1)
    if bad.any():
        raise DataError(f"non-finite coordinate at index {int(np.argmax(bad))}", source=name)
    return p


def orthonormalize(R: ArrayLike) -> Array:
    """Nearest rotation matrix (polar decomposition by SVD) to each ``(..., 3, 3)``.

    Used for printed rotations such as the paper's eq. (14), which are rounded to 4 digits.
    """
    R = np.asarray(R, dtype=float)
    U, _, Vt = np.linalg.svd(R)
    D = np.ones(R.shape[:-1])
    D[..., -1] = np.sign(np.linalg.det(U @ Vt))
    return (U * D[..., None, :]) @ Vt
