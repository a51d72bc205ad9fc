"""The checks the tests repeat, written once (as :mod:`numpy.testing` and pytransform3d's ``_testing``).

Each ``assert_*`` raises :class:`AssertionError` with a message that says what was compared, the
worst difference and where (the batch index), and returns ``None`` when the check holds:

- :func:`assert_jacobian_matches` — an analytic Jacobian equals central differences
  (:func:`numerical_jacobian`, with :func:`pose_difference` for functions that return poses);
- :func:`assert_rotation`, :func:`assert_transform` — rotations ``(..., 3, 3)`` and rigid
  transforms ``(..., 4, 4)`` are proper (orthonormal, det +1, last row ``[0, 0, 0, 1]``);
- :func:`assert_poses_close` — two stacks of poses agree within a distance (mm) and an angle (rad);
- :func:`assert_batch_equals_loop` — a function applied to a stack equals it applied item by item.

The checks use numpy and scipy only, never the code of :mod:`aimmcal` they are there to test,
and import nothing from pytest (this module is part of the installed package).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

Array = NDArray[np.float64]

__all__ = [
    "assert_batch_equals_loop",
    "assert_jacobian_matches",
    "assert_poses_close",
    "assert_rotation",
    "assert_transform",
    "numerical_jacobian",
    "pose_difference",
]


def _fail(what: str, err_msg: str) -> None:
    raise AssertionError(f"{what}\n{err_msg}" if err_msg else what)


def _worst(values: Array) -> tuple[tuple[int, ...], float]:
    """Batch index and value of the largest entry of ``values`` (any shape, at least one entry)."""
    i = int(np.argmax(values))
    return tuple(int(k) for k in np.unravel_index(i, values.shape)), float(values.flat[i])


# --------------------------------------------------------------------------------------
# Jacobians


def pose_difference(T_plus: ArrayLike, T_minus: ArrayLike) -> Array:
    """The difference of two stacks of poses ``(..., 4, 4)`` as ``(..., 6)``: ``[Δt (mm), φ (rad)]``.

    ``Δt = t₊ − t₋`` and ``φ`` is the rotation vector of ``R₊ R₋ᵀ`` (world frame): the
    ``difference`` of :func:`numerical_jacobian` for a function that returns poses, whose
    Jacobian has rows ``[∂t, ∂φ]``.

    >>> from scipy.spatial.transform import Rotation
    >>> T = np.eye(4)
    >>> T[:3, :3] = Rotation.from_rotvec([0.0, 0.0, 0.1]).as_matrix()
    >>> T[:3, 3] = [1.0, 2.0, 3.0]
    >>> np.round(pose_difference(T, np.eye(4)), 12)
    array([1. , 2. , 3. , 0. , 0. , 0.1])
    """
    T_plus, T_minus = np.asarray(T_plus, dtype=float), np.asarray(T_minus, dtype=float)
    dR = T_plus[..., :3, :3] @ np.swapaxes(T_minus[..., :3, :3], -1, -2)
    shape = dR.shape[:-2]
    phi = Rotation.from_matrix(dR.reshape(-1, 3, 3)).as_rotvec().reshape(shape + (3,))
    return np.concatenate([T_plus[..., :3, 3] - T_minus[..., :3, 3], phi], axis=-1)


def numerical_jacobian(
    fun: Callable[[Array], ArrayLike],
    x: ArrayLike,
    *,
    step: ArrayLike = 1e-6,
    difference: Callable[[Array, Array], ArrayLike] | None = None,
) -> Array:
    """Central differences ``(f(x + h eₖ) − f(x − h eₖ)) / 2h`` of ``fun`` at ``x`` (n,), column ``k`` last.

    Parameters
    ----------
    fun
        ``f(x)`` for ``x`` of shape (n,); returns an array of any shape ``S``.
    x
        The point (n,).
    step
        ``h``: one step for every coordinate, or one per coordinate (n,) (e.g. mm and rad apart).
    difference
        ``d(f₊, f₋)`` in place of ``f₊ − f₋`` (e.g. :func:`pose_difference`).

    Returns
    -------
    Array
        ``S + (n,)`` (with a ``difference``, the shape it returns ``+ (n,)``).

    >>> numerical_jacobian(lambda x: np.array([x[0] * x[1], x[1] ** 2]), [2.0, 3.0])
    array([[3., 2.],
           [0., 6.]])
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"x must be a vector (n,), got shape {x.shape}")
    h = np.broadcast_to(np.asarray(step, dtype=float), x.shape)
    if not (np.isfinite(h).all() and (h > 0).all()):
        raise ValueError(f"step must be positive and finite, got {step!r}")
    diff = difference or (lambda a, b: a - b)
    cols = []
    for k in range(x.size):
        e = np.zeros_like(x)
        e[k] = h[k]
        plus, minus = np.asarray(fun(x + e), dtype=float), np.asarray(fun(x - e), dtype=float)
        cols.append(np.asarray(diff(plus, minus), dtype=float) / (2.0 * h[k]))
    return np.stack(cols, axis=-1)


def assert_jacobian_matches(
    jacobian: ArrayLike,
    fun: Callable[[Array], ArrayLike],
    x: ArrayLike,
    *,
    step: ArrayLike = 1e-6,
    difference: Callable[[Array, Array], ArrayLike] | None = None,
    rtol: float = 0.0,
    atol: float = 1e-6,
    err_msg: str = "",
) -> None:
    """Assert that the analytic ``jacobian`` of ``fun`` at ``x`` equals central differences.

    ``jacobian`` (a dense array or anything with ``toarray()``, e.g. a sparse matrix) must have
    the shape of :func:`numerical_jacobian` ``(fun, x, step=step, difference=difference)`` and
    agree with it entry by entry: ``|J − Jₙ| ≤ atol + rtol |Jₙ|``. Pass ``atol`` scaled to the
    Jacobian's size (``1e-6 * np.abs(J).max()``) where its entries are large.

    >>> x = np.array([2.0, 3.0])
    >>> assert_jacobian_matches([[3.0, 2.0], [0.0, 6.0]], lambda x: np.array([x[0] * x[1], x[1] ** 2]), x)
    >>> assert_jacobian_matches([[3.0, 2.0], [0.0, 5.0]], lambda x: np.array([x[0] * x[1], x[1] ** 2]), x)
    Traceback (most recent call last):
    ...
    AssertionError: analytic Jacobian differs from central differences ...
    """
    J = jacobian.toarray() if hasattr(jacobian, "toarray") else jacobian
    J = np.asarray(J, dtype=float)
    Jn = numerical_jacobian(fun, x, step=step, difference=difference)
    if J.shape != Jn.shape:
        _fail(f"analytic Jacobian has shape {J.shape}, central differences {Jn.shape}", err_msg)
    excess = np.abs(J - Jn) - (atol + rtol * np.abs(Jn))
    if J.size and not (excess <= 0).all():
        idx, _ = _worst(np.where(np.isnan(excess), np.inf, excess))
        _fail(
            f"analytic Jacobian differs from central differences at {idx}: {float(J[idx]):.6g} vs {float(Jn[idx]):.6g} "
            f"(max |J - Jn| = {np.nanmax(np.abs(J - Jn)):.3g}, atol {atol:g}, rtol {rtol:g})",
            err_msg,
        )


# --------------------------------------------------------------------------------------
# Rotations and transforms


def _check_rotations(R: Array, atol: float, err_msg: str, what: str) -> None:
    """The orthonormality and det +1 of ``R`` (..., 3, 3), finite; ``what`` names the array."""
    ortho = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-2, -1))
    if ortho.size and not (ortho <= atol).all():
        idx, value = _worst(np.where(np.isnan(ortho), np.inf, ortho))
        _fail(f"{what} is not orthonormal at {idx}: max |RᵀR - I| = {value:.3g} > {atol:g}", err_msg)
    det = np.linalg.det(R)
    if det.size and not (det > 0).all():
        idx, _ = _worst(-det)
        _fail(f"{what} is a reflection at {idx}: det R = {det[idx]:.6f}", err_msg)


def assert_rotation(R: ArrayLike, *, atol: float = 1e-9, err_msg: str = "") -> None:
    """Assert that ``R`` (..., 3, 3) are rotations: finite, ``|RᵀR − I| ≤ atol`` entry-wise, ``det R > 0``.

    >>> assert_rotation(np.eye(3))
    >>> assert_rotation(np.diag([1.0, 1.0, -1.0]))
    Traceback (most recent call last):
    ...
    AssertionError: rotation is a reflection at (): det R = -1.000000
    """
    R = np.asarray(R, dtype=float)
    if R.ndim < 2 or R.shape[-2:] != (3, 3):
        _fail(f"rotation must have shape (..., 3, 3), got {R.shape}", err_msg)
    _check_finite(R, "rotation", err_msg)
    _check_rotations(R, atol, err_msg, "rotation")


def _check_finite(A: Array, what: str, err_msg: str) -> None:
    bad = ~np.isfinite(A).all(axis=(-2, -1))
    if bad.any():
        idx, _ = _worst(bad.astype(float))
        _fail(f"{what} has a non-finite entry at {idx}", err_msg)


def assert_transform(T: ArrayLike, *, atol: float = 1e-9, err_msg: str = "") -> None:
    """Assert that ``T`` (..., 4, 4) are proper rigid transforms.

    Finite, last row ``[0, 0, 0, 1]`` and ``|RᵀR − I|`` within ``atol`` entry-wise, ``det R > 0``.

    >>> assert_transform(np.eye(4))
    >>> T = np.stack([np.eye(4), np.eye(4)])
    >>> T[1, 0, 0] = 1.1
    >>> assert_transform(T)
    Traceback (most recent call last):
    ...
    AssertionError: rotation block is not orthonormal at (1,): max |RᵀR - I| = 0.21 > 1e-09
    """
    T = np.asarray(T, dtype=float)
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        _fail(f"transform must have shape (..., 4, 4), got {T.shape}", err_msg)
    _check_finite(T, "transform", err_msg)
    last = np.abs(T[..., 3, :] - [0.0, 0.0, 0.0, 1.0]).max(axis=-1)
    if not (last <= atol).all():
        idx, value = _worst(last)
        _fail(f"transform's last row is not [0, 0, 0, 1] at {idx}: off by {value:.3g} > {atol:g}", err_msg)
    _check_rotations(T[..., :3, :3], atol, err_msg, "rotation block")


def assert_poses_close(actual: ArrayLike, desired: ArrayLike, *, mm: float = 1e-9, rad: float = 1e-9, err_msg: str = "") -> None:
    """Assert that two stacks of poses (..., 4, 4) agree within ``mm`` and ``rad``.

    For each pose: the distance of the origins ``|t_a − t_d|`` ≤ ``mm`` (mm), the angle between
    the rotations ``2 asin(‖R_a − R_d‖_F / 2√2)`` ≤ ``rad`` (rad; exact to rounding for small
    angles, unlike ``acos``) and the last rows agree within ``rad``. ``desired`` is broadcast to
    the shape of ``actual``.

    >>> from aimmcal.transforms import from_xyz_euler
    >>> T = from_xyz_euler([100.0, 0.0, 0.0], [0.0, 0.0, 0.5])
    >>> assert_poses_close(T, from_xyz_euler([100.0, 0.0, 1e-4], [0.0, 0.0, 0.5]), mm=1e-3)
    >>> assert_poses_close(T, from_xyz_euler([100.0, 0.0, 0.0], [0.0, 0.0, 0.5 + 1e-6]), rad=1e-7)
    Traceback (most recent call last):
    ...
    AssertionError: poses differ by 1e-06 rad at () (max 1e-06 rad > 1e-07; max 0 mm)
    """
    a, d = np.asarray(actual, dtype=float), np.asarray(desired, dtype=float)
    if a.ndim < 2 or a.shape[-2:] != (4, 4) or d.ndim < 2 or d.shape[-2:] != (4, 4):
        _fail(f"poses must have shape (..., 4, 4), got {a.shape} and {d.shape}", err_msg)
    try:
        d = np.broadcast_to(d, a.shape)
    except ValueError:
        _fail(f"desired poses {d.shape} do not broadcast to the actual {a.shape}", err_msg)
    dist = np.linalg.norm(a[..., :3, 3] - d[..., :3, 3], axis=-1)
    chord = np.linalg.norm(a[..., :3, :3] - d[..., :3, :3], axis=(-2, -1)) / (2.0 * np.sqrt(2.0))
    angle = 2.0 * np.arcsin(np.minimum(chord, 1.0))
    last = np.abs(a[..., 3, :] - d[..., 3, :]).max(axis=-1)
    dist, angle, last = (np.where(np.isnan(v), np.inf, v) for v in (dist, angle, last))
    for values, tol, unit, other, other_unit in ((dist, mm, "mm", angle, "rad"), (angle, rad, "rad", dist, "mm")):
        if not (values <= tol).all():
            idx, value = _worst(values)
            _fail(
                f"poses differ by {value:.3g} {unit} at {idx} (max {values.max():.3g} {unit} > {tol:g}; "
                f"max {other.max():.3g} {other_unit})",
                err_msg,
            )
    if not (last <= rad).all():
        idx, value = _worst(last)
        _fail(f"last rows differ by {value:.3g} at {idx}", err_msg)


# --------------------------------------------------------------------------------------
# Batches


def assert_batch_equals_loop(
    fun: Callable[..., ArrayLike],
    x: ArrayLike | tuple[ArrayLike, ...],
    *,
    core_ndim: int = 1,
    rtol: float = 0.0,
    atol: float = 0.0,
    err_msg: str = "",
) -> None:
    """Assert that ``fun`` of a stack equals ``fun`` of each item: ``fun(x)[i] == fun(x[i])``.

    ``x`` is one array or a tuple of arrays (``fun(*x)``) with the same batch shape in front of
    ``core_ndim`` trailing axes (1 for joint vectors ``(..., n)``, 0 for angles, 2 for poses).
    The result of the stack must start with the batch shape; every item is compared within
    ``|a − b| ≤ atol + rtol |b|``.

    >>> assert_batch_equals_loop(lambda v: np.linalg.norm(v, axis=-1), np.arange(6.0).reshape(2, 3))
    >>> assert_batch_equals_loop(lambda v: v - v.mean(), np.arange(6.0).reshape(2, 3))
    Traceback (most recent call last):
    ...
    AssertionError: batch differs from the loop at item (0,): max |batch - item| = 1.5 (atol 0)
    """
    xs = tuple(np.asarray(v) for v in (x if isinstance(x, tuple) else (x,)))
    if core_ndim < 0 or any(v.ndim < core_ndim for v in xs):
        raise ValueError(f"core_ndim {core_ndim} does not fit the inputs' shapes {[v.shape for v in xs]}")
    batch = xs[0].shape[: xs[0].ndim - core_ndim]
    if any(v.shape[: v.ndim - core_ndim] != batch for v in xs):
        raise ValueError(f"the inputs' batch shapes differ: {[v.shape[: v.ndim - core_ndim] for v in xs]}")
    out = np.asarray(fun(*xs))
    if out.shape[: len(batch)] != batch:
        _fail(f"result of the batch has shape {out.shape}, the batch is {batch}", err_msg)
    for idx in np.ndindex(*batch):
        one = np.asarray(fun(*(v[idx] for v in xs)))
        if one.shape != out[idx].shape:
            _fail(f"item {idx}: result has shape {one.shape}, the batch's item {out[idx].shape}", err_msg)
        excess = np.abs(out[idx] - one) - (atol + rtol * np.abs(one))
        if one.size and not (excess <= 0).all():
            diff = float(np.nanmax(np.abs(out[idx] - one))) if np.isfinite(excess).any() else float("nan")
            _fail(f"batch differs from the loop at item {idx}: max |batch - item| = {diff:.3g} (atol {atol:g})", err_msg)
