r"""Robot–world / tool–flange calibration: solve ``A_i X = Y B_i`` for ``X`` and ``Y``.

The paper (Jian et al. 2021, sec. V, after eq. (11)) identifies the world–base and the
tool–flange transforms together by solving the equation group ``A_i X = Y B_i`` of Zhuang,
Roth and Sudhakar (1994). This module gives

* :func:`solve_axyb` — a closed form (Zhuang–Roth–Sudhakar quaternion solution, or Shah's
  Kronecker solution) for the rotations, linear least squares for the translations, then by
  default :func:`refine_axyb`;
* :func:`refine_axyb` — nonlinear least squares on a minimal 6 + 6 parametrisation with an
  analytic Jacobian, returning the covariance of the 12 parameters;
* :func:`axyb_residuals` — the per-pose residuals of any candidate ``(X, Y)``.

Frames. The equation only cancels when ``A_i X`` and ``Y B_i`` map the same frame into the
same frame: ``A_i = T_p_q``, ``X = T_q_r``, ``Y = T_p_s``, ``B_i = T_s_r``. In the paper's
calibration, eq. (9) reads ``T_world_tcp = T_world_base · T_base_flange · T_flange_tcp``,
so with ``A_i = T_world_tcp`` (measured) and ``B_i = T_base_flange`` (nominal model) the
unknowns are ``Y = T_world_base`` and ``X = T_tcp_flange`` — the *inverse* of the tool
``T_flange_tcp``. See ``docs/axyb.md`` for this and for OpenCV's
``calibrateRobotWorldHandEye`` (``A = world2cam``, ``B = base2gripper``, ``X = base2world``,
``Y = gripper2cam``).

Residuals. For pose ``i`` the rotation residual (rad) and translation residual (mm) are

``r_R,i = Log(R_Ai R_X R_Biᵀ R_Yᵀ)``  and  ``r_t,i = R_Ai t_X + t_Ai - R_Y t_Bi - t_Y``,

both 3-vectors in frame ``p`` (the output frame of ``A_i`` and ``Y``; the world frame in
the paper's use). ``Log`` is the rotation vector of a rotation matrix.

Closed forms (:func:`solve_axyb`). ``method="zhuang"`` — Zhuang, Roth & Sudhakar (1994) write the rotation part
``R_Ai R_X = R_Y R_Bi`` with unit quaternions ``a_i, x, y, b_i`` (scalar first) as
``a_i ∘ x = y ∘ b_i``, which is linear in ``(x, y)``. With the quaternion product
matrices ``q ∘ p = L(q) p = R(p) q``,

.. math::

    L(q) = \begin{bmatrix} q_0 & -\mathbf q^T \\ \mathbf q & q_0 I + [\mathbf q]_\times
    \end{bmatrix}, \qquad
    R(q) = \begin{bmatrix} q_0 & -\mathbf q^T \\ \mathbf q & q_0 I - [\mathbf q]_\times
    \end{bmatrix},

the system built here is the homogeneous ``4N × 8`` system

.. math::

    \begin{bmatrix} L(a_1) & -R(b_1) \\ \vdots & \vdots \\ L(a_N) & -R(b_N)
    \end{bmatrix} \begin{bmatrix} x \\ y \end{bmatrix} = 0,

solved in the least-squares sense with ``|x|² + |y|² = 2`` by the right singular vector
of the smallest singular value ``s_8``; ``x`` and ``y`` are then normalised. (The 1994
paper derives its linear solution from the same quaternion equation; this
implementation solves it in the homogeneous form by SVD, which needs no division by a
quaternion component.) Quaternion signs: ``a_i ∘ x = y ∘ b_i`` holds only for one of
``±b_i``. Because ``a_i · a_j = s_i s_j (b_i · b_j)`` for the consistent signs ``s_i``,
the matrix ``S_ij = (a_i · a_j)(b_i · b_j) = s_i s_j (b_i · b_j)²`` has the signs ``s``
in its leading eigenvector (Perron–Frobenius); ``S = K Kᵀ`` with rows
``K_i = a_i ⊗ b_i``, so ``s = sign(K u)`` with ``u`` the leading right singular vector
of the ``N × 16`` matrix ``K``, and ``b_i ← s_i b_i`` before the system is built.

``method="shah"`` — Shah (2013): with row-major ``vec``, ``R_A R_X = R_Y R_B`` gives
``vec(R_Y) = (R_A ⊗ R_B) vec(R_X)``; ``vec(R_X)`` and ``vec(R_Y)`` are the leading right
and left singular vectors of ``K = Σ_i R_Ai ⊗ R_Bi`` (``9 × 9``), rescaled to
determinant +1 and projected onto SO(3).

Translations (both methods): ``R_Ai t_X - t_Y = R_Y t_Bi - t_Ai``, stacked into a
``3N × 6`` linear least-squares problem for ``(t_X, t_Y)``.

Refinement (:func:`refine_axyb`). Minimises ``Σ_i |r_R,i|² / σ_R² + |r_t,i|² / σ_t²`` (residuals as in
:func:`axyb_residuals`) with :func:`scipy.optimize.least_squares` (Levenberg–Marquardt,
``x_scale="jac"``) and the analytic Jacobian, over the minimal parametrisation
``p = (φ_X, δt_X, φ_Y, δt_Y)`` (12 values, rad and mm):

``R_X = Exp(φ_X) R_X0``, ``t_X = t_X0 + δt_X`` and likewise for ``Y``.

With ``E_i = R_Ai R_X R_Biᵀ R_Yᵀ``, ``r_R,i = Log(E_i)`` and ``J_l`` the left Jacobian
of SO(3), the Jacobian blocks are

* ``∂r_R/∂φ_X = J_l⁻¹(r_R) R_Ai J_l(φ_X)``,  ``∂r_R/∂φ_Y = -J_l⁻¹(r_R) E_i J_l(φ_Y)``,
* ``∂r_t/∂δt_X = R_Ai``,  ``∂r_t/∂φ_Y = [R_Y t_Bi]_× J_l(φ_Y)``,  ``∂r_t/∂δt_Y = -I``,

the others zero. Weighting: each residual component is divided by its scale, so the
cost is dimensionless; the ratio ``σ_t / σ_R`` (mm per rad) is what trades a radian of
rotation residual against millimetres. When a scale is not given it is estimated as the
rms residual component of the start, and once more from the refined solution (a
two-pass reweighting, so that ``variance_factor ≈ 1``); scales are floored at
``1e-12`` (rad, and mm times the rms ``|t_B|``) for noise-free data.

The covariance ``s² (JᵀJ)⁻¹`` uses the whitened Jacobian re-evaluated at the solution
(``φ = 0``), so it describes the perturbations :data:`PARAMETER_NAMES` about the
returned ``X`` and ``Y``; ``s²`` is the a-posteriori variance factor.

References
----------
H. Zhuang, Z. S. Roth, R. Sudhakar, "Simultaneous robot/world and tool/flange calibration by
solving homogeneous transformation equations of the form AX = YB", IEEE Trans. Robot. Autom.
10(4):549–554, 1994.

M. Shah, "Solving the robot-world/hand-eye calibration problem using the Kronecker product",
ASME J. Mechanisms Robotics 5(3):031007, 2013.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from aimmcal._threads import single_blas_thread
from aimmcal.errors import DataError, IdentificationError
from aimmcal.result import Result
from aimmcal.transforms import Array, check_transform, homogeneous, orthonormalize, skew

#: Names of the 12 refined parameters, in the order of :attr:`AXYBResult.covariance`.
#: ``*.rx, *.ry, *.rz`` (rad) are a left rotation perturbation ``R = Exp(r) R̂`` (so ``r`` is
#: expressed in the output frame of the transform); ``*.x, *.y, *.z`` (mm) its translation.
PARAMETER_NAMES: tuple[str, ...] = tuple(f"{T}.{c}" for T in ("X", "Y") for c in ("rx", "ry", "rz", "x", "y", "z"))

#: Closed-form methods accepted by :func:`solve_axyb`.
METHODS: tuple[str, ...] = ("zhuang", "shah")

#: Default of ``degeneracy_ratio``: largest accepted ``s_8 / s_7`` of the quaternion system.
DEGENERACY_RATIO = 0.25

#: Relative floor for estimated residual scales (noise-free data has residuals ~1e-13).
_SIGMA_FLOOR = 1e-12

#: Below this angle (rad) the SO(3) Jacobians use their Taylor series.
_SMALL_ANGLE = 1e-4


@dataclass(frozen=True)
class AXYBResult(Result):
    """Solution of ``A_i X = Y B_i`` returned by :func:`solve_axyb` and :func:`refine_axyb`.

    Attributes
    ----------
    X, Y : (4, 4) array
        The estimated transforms (mm). With ``A_i = T_p_q`` and ``B_i = T_s_r``:
        ``X = T_q_r``, ``Y = T_p_s``.
    residual_rotation : (N, 3) array
        ``Log(R_Ai R_X R_Biᵀ R_Yᵀ)`` per pose (rad), in frame ``p``.
    residual_translation : (N, 3) array
        ``R_Ai t_X + t_Ai - R_Y t_Bi - t_Y`` per pose (mm), in frame ``p``.
    rms_rotation : float
        ``sqrt(mean_i |r_R,i|²)`` (rad).
    rms_translation : float
        ``sqrt(mean_i |r_t,i|²)`` (mm).
    method : str
        Closed form used for the start (``"zhuang"``, ``"shah"``) or ``"given"`` when
        :func:`refine_axyb` was called directly.
    refined : bool
        Whether the nonlinear refinement ran (``X``, ``Y`` are then its result).
    parameter_names : tuple of str
        :data:`PARAMETER_NAMES`.
    covariance : (12, 12) array
        ``s² (JᵀJ)⁻¹`` of the parameters :data:`PARAMETER_NAMES` at the returned solution
        (rad and mm), with ``J`` the whitened Jacobian and ``s²`` :attr:`variance_factor`.
    jacobian : (6N, 12) array
        Jacobian of the whitened residuals (rows: pose ``i`` gives rows ``6i .. 6i+2``
        rotation / ``sigma_rotation`` and ``6i+3 .. 6i+5`` translation / ``sigma_translation``)
        with respect to the parameters, at the returned solution.
    sigma_rotation : float
        Rotation residual scale used for whitening (rad per component).
    sigma_translation : float
        Translation residual scale used for whitening (mm per component).
    variance_factor : float
        A-posteriori variance factor ``s² = |r_w|² / (6N - 12)`` of the whitened residuals;
        ≈ 1 when the sigmas are the true noise levels.
    condition_number : float
        Ratio of the extreme singular values of :attr:`jacobian` (depends on the units).
    degeneracy_ratio : float
        ``s_8 / s_7`` of the quaternion system (see :func:`solve_axyb`); ``nan`` when the
        closed form was not run.
    nfev : int
        Residual evaluations of the refinement (0 if not refined).
    solver_status : int
        :func:`scipy.optimize.least_squares` status (``0`` if not refined).
    message : str
        Human-readable outcome.
    success : bool
        A solution was found (property: always, unless the refinement ran and did not converge —
        which :func:`refine_axyb` raises on).
    status : str
        ``"converged"`` (refined) or ``"closed_form"`` (property).
    """

    X: Array
    Y: Array
    residual_rotation: Array
    residual_translation: Array
    rms_rotation: float
    rms_translation: float
    method: str
    refined: bool
    parameter_names: tuple[str, ...]
    covariance: Array
    jacobian: Array
    sigma_rotation: float
    sigma_translation: float
    variance_factor: float
    condition_number: float
    degeneracy_ratio: float
    nfev: int
    solver_status: int
    message: str

    @property
    def success(self) -> bool:
        return not self.refined or self.solver_status > 0

    @property
    def status(self) -> str:
        return "converged" if self.refined else "closed_form"

    @property
    def rotation_angle(self) -> Array:
        """Per-pose rotation residual angle ``|r_R,i|`` (rad), shape ``(N,)``."""
        return np.linalg.norm(self.residual_rotation, axis=-1)

    @property
    def translation_distance(self) -> Array:
        """Per-pose translation residual length ``|r_t,i|`` (mm), shape ``(N,)``."""
        return np.linalg.norm(self.residual_translation, axis=-1)

    @property
    def standard_errors(self) -> Array:
        """Standard deviations of the 12 parameters (rad, mm), ``sqrt(diag(covariance))``."""
        return np.sqrt(np.diag(self.covariance))


# --------------------------------------------------------------------------------------
# Public API


def axyb_residuals(A: ArrayLike, B: ArrayLike, X: ArrayLike, Y: ArrayLike) -> tuple[Array, Array]:
    """Per-pose residuals of ``A_i X = Y B_i`` for a candidate ``(X, Y)``.

    Parameters
    ----------
    A, B : (N, 4, 4) array_like
        ``A_i = T_p_q`` and ``B_i = T_s_r`` (mm).
    X, Y : (4, 4) array_like
        ``X = T_q_r`` and ``Y = T_p_s`` (mm).

    Returns
    -------
    rotation : (N, 3) array
        ``Log(R_Ai R_X R_Biᵀ R_Yᵀ)`` (rad), in frame ``p``.
    translation : (N, 3) array
        ``R_Ai t_X + t_Ai - R_Y t_Bi - t_Y`` (mm), in frame ``p``.

    Examples
    --------
    >>> from aimmcal.transforms import rot_z, translation
    >>> X, Y = translation([0, 0, 100.0]), rot_z(0.5)
    >>> B = np.stack([rot_z(0.1), rot_z(0.2), rot_z(0.3)])
    >>> A = Y @ B @ np.linalg.inv(X)
    >>> r, t = axyb_residuals(A, B, X, Y)
    >>> float(abs(r).max() + abs(t).max()) < 1e-12
    True
    """
    A, B = _check_pair(A, B, min_poses=1)
    X = _check_single(X, "X")
    Y = _check_single(Y, "Y")
    return _residuals(A, B, X, Y)


def solve_axyb(
    A: ArrayLike,
    B: ArrayLike,
    *,
    method: str = "zhuang",
    refine: bool = True,
    sigma_rotation: float | None = None,
    sigma_translation: float | None = None,
    degeneracy_ratio: float = DEGENERACY_RATIO,
) -> AXYBResult:
    """Solve ``A_i X = Y B_i`` (robot–world / tool–flange calibration).

    The rotations come from a linear closed form, the translations from linear least
    squares given the rotations (both as the module docs write them), then (``refine=True``)
    :func:`refine_axyb` minimises the whitened rotation and translation residuals together.

    Parameters
    ----------
    A : (N, 4, 4) array_like
        ``A_i = T_p_q`` (mm), e.g. the measured ``T_world_tcp`` or OpenCV's ``world2cam``.
    B : (N, 4, 4) array_like
        ``B_i = T_s_r`` (mm), e.g. the nominal ``T_base_flange`` or OpenCV's
        ``base2gripper``. ``N >= 3``.
    method : {"zhuang", "shah"}
        Closed form for the rotations.
    refine : bool
        Run :func:`refine_axyb` from the closed form (default). Without it the returned
        covariance is still evaluated (at the closed form).
    sigma_rotation, sigma_translation : float, optional
        Residual scales (rad, mm per component) for whitening; see :func:`refine_axyb`.
    degeneracy_ratio : float
        Largest accepted ratio ``s_8 / s_7`` of the two smallest singular values of the
        quaternion system (built for both methods). It approximates the error (rad) of the
        rotation about its least excited axis: noise-free data give ``~1e-15``, data whose
        rotations all share one axis give ``~1``.

    Returns
    -------
    AXYBResult

    Raises
    ------
    DataError
        Wrong shapes, non-finite entries, non-rigid transforms, unknown ``method``.
    IdentificationError
        Fewer than 3 poses; all rotations about one axis (the rotation about it is
        undetermined); a rank-deficient translation system.

    Examples
    --------
    >>> from aimmcal.transforms import from_xyz_euler
    >>> rng = np.random.default_rng(0)
    >>> X = from_xyz_euler([10.0, -5.0, 120.0], [0.1, -0.2, 0.3])
    >>> Y = from_xyz_euler([1500.0, 200.0, 0.0], [0.0, 0.0, 1.2])
    >>> B = from_xyz_euler(rng.uniform(-800, 800, (6, 3)), rng.uniform(-2, 2, (6, 3)))
    >>> A = Y @ B @ np.linalg.inv(X)
    >>> res = solve_axyb(A, B)
    >>> bool(np.allclose(res.X, X) and np.allclose(res.Y, Y))
    True
    """
    if method not in METHODS:
        raise DataError(f"unknown method {method!r}, expected one of {METHODS}", source="solve_axyb")
    A, B = _check_pair(A, B, min_poses=3)
    if not (np.isfinite(degeneracy_ratio) and degeneracy_ratio > 0):
        raise DataError(f"expected a finite positive number, got {degeneracy_ratio!r}", source="degeneracy_ratio")
    X0, Y0, ratio = _closed_form(A, B, method, degeneracy_ratio)
    if refine:
        res = refine_axyb(A, B, X0, Y0, sigma_rotation=sigma_rotation, sigma_translation=sigma_translation)
    else:
        sr, st = _sigmas(
            A, B, X0, Y0, _check_sigma(sigma_rotation, "sigma_rotation"), _check_sigma(sigma_translation, "sigma_translation")
        )
        res = _evaluate(A, B, X0, Y0, sr, st, refined=False)
    return replace(res, method=method, degeneracy_ratio=ratio)


def _closed_form(A: Array, B: Array, method: str, degeneracy_ratio: float) -> tuple[Array, Array, float]:
    """``X``, ``Y`` of the closed form ``method`` (module docs) and the ratio ``s_8 / s_7`` of the quaternion system."""
    RA, tA = A[:, :3, :3], A[:, :3, 3]
    RB, tB = B[:, :3, :3], B[:, :3, 3]
    with single_blas_thread():
        qx, qy, ratio = _zhuang_quaternions(RA, RB, degeneracy_ratio)
        if method == "zhuang":
            RX = Rotation.from_quat(_to_xyzw(qx)).as_matrix()
            RY = Rotation.from_quat(_to_xyzw(qy)).as_matrix()
        else:
            RX, RY = _shah_rotations(RA, RB)
        tX, tY = _translations(RA, tA, RB, tB, RY)
    return homogeneous(RX, tX), homogeneous(RY, tY), ratio


def _refine_pass(A: Array, B: Array, X: Array, Y: Array, sr: float, st: float, **controls):
    """One Levenberg–Marquardt solve of the whitened residuals about ``(X, Y)`` (step ``p`` from 0).

    Raises :class:`IdentificationError` when it does not converge.
    """
    with single_blas_thread():
        sol = least_squares(
            _whitened_residuals,
            np.zeros(12),
            jac=_whitened_jacobian,
            args=(A, B, X, Y, sr, st),
            method="lm",
            x_scale="jac",
            **controls,
        )
    if sol.status <= 0:
        raise IdentificationError(f"refine_axyb did not converge: {sol.message}")
    return sol


def refine_axyb(
    A: ArrayLike,
    B: ArrayLike,
    X0: ArrayLike,
    Y0: ArrayLike,
    *,
    sigma_rotation: float | None = None,
    sigma_translation: float | None = None,
    ftol: float = 1e-12,
    xtol: float = 1e-12,
    gtol: float = 1e-12,
    max_nfev: int | None = None,
) -> AXYBResult:
    """Nonlinear least-squares refinement of ``A_i X = Y B_i`` from ``(X0, Y0)``.

    Minimises ``Σ_i |r_R,i|² / σ_R² + |r_t,i|² / σ_t²`` over the minimal parametrisation
    ``(φ_X, δt_X, φ_Y, δt_Y)`` with the analytic Jacobian (module docs, *Refinement*).

    Parameters
    ----------
    A, B : (N, 4, 4) array_like
        ``A_i = T_p_q`` and ``B_i = T_s_r`` (mm), ``N >= 3``.
    X0, Y0 : (4, 4) array_like
        Start values for ``X = T_q_r`` and ``Y = T_p_s`` (mm).
    sigma_rotation : float, optional
        Rotation residual scale (rad per component), > 0.
    sigma_translation : float, optional
        Translation residual scale (mm per component), > 0.
    ftol, xtol, gtol : float
        Tolerances passed to :func:`scipy.optimize.least_squares`.
    max_nfev : int, optional
        Maximum residual evaluations per pass (default of ``least_squares``).

    Returns
    -------
    AXYBResult
        With ``method="given"``.

    Raises
    ------
    DataError
        Wrong shapes, non-finite or non-rigid inputs, non-positive sigmas.
    IdentificationError
        Fewer than 3 poses, or no convergence.
    """
    A, B = _check_pair(A, B, min_poses=3)
    X = _check_single(X0, "X0")
    Y = _check_single(Y0, "Y0")
    given_r = _check_sigma(sigma_rotation, "sigma_rotation")
    given_t = _check_sigma(sigma_translation, "sigma_translation")
    passes = 1 if (given_r is not None and given_t is not None) else 2
    nfev = 0
    status = 0
    message = ""
    for _ in range(passes):
        sr, st = _sigmas(A, B, X, Y, given_r, given_t)
        sol = _refine_pass(A, B, X, Y, sr, st, ftol=ftol, xtol=xtol, gtol=gtol, max_nfev=max_nfev)
        X, Y = _apply_step(X, Y, sol.x)
        nfev += int(sol.nfev)
        status, message = int(sol.status), str(sol.message)
    res = _evaluate(A, B, X, Y, sr, st, refined=True)
    return replace(res, nfev=nfev, solver_status=status, message=message)


# --------------------------------------------------------------------------------------
# Input checks


def _check_pair(A: ArrayLike, B: ArrayLike, *, min_poses: int) -> tuple[Array, Array]:
    A = check_transform(A, "A")
    B = check_transform(B, "B")
    if A.ndim != 3:
        raise DataError(f"expected shape (N, 4, 4), got {A.shape}", source="A")
    if B.shape != A.shape:
        raise DataError(f"expected shape {A.shape} like A, got {B.shape}", source="B")
    if A.shape[0] < min_poses:
        raise IdentificationError(f"AX=YB needs at least {min_poses} poses, got {A.shape[0]}")
    return A, B


def _check_single(T: ArrayLike, name: str) -> Array:
    T = check_transform(T, name)
    if T.shape != (4, 4):
        raise DataError(f"expected shape (4, 4), got {T.shape}", source=name)
    return T


def _check_sigma(sigma: float | None, name: str) -> float | None:
    if sigma is None:
        return None
    s = float(sigma)
    if not np.isfinite(s) or s <= 0:
        raise DataError(f"expected a finite positive number, got {sigma!r}", source=name)
    return s


# --------------------------------------------------------------------------------------
# Closed forms


def _to_wxyz(q_xyzw: Array) -> Array:
    return np.concatenate([q_xyzw[..., 3:], q_xyzw[..., :3]], axis=-1)


def _to_xyzw(q_wxyz: Array) -> Array:
    return np.concatenate([q_wxyz[..., 1:], q_wxyz[..., :1]], axis=-1)


def _quat_matrices(q: Array) -> tuple[Array, Array]:
    """``L(q)`` and ``R(q)`` ``(N, 4, 4)`` with ``q ∘ p = L(q) p = R(p) q`` (scalar first)."""
    w, v = q[:, 0], q[:, 1:]
    S = skew(v)
    L = np.empty(q.shape[:1] + (4, 4))
    L[:, 0, 0] = w
    L[:, 0, 1:] = -v
    L[:, 1:, 0] = v
    R = L.copy()
    eyew = w[:, None, None] * np.eye(3)
    L[:, 1:, 1:] = eyew + S
    R[:, 1:, 1:] = eyew - S
    return L, R


def _consistent_signs(a: Array, b: Array) -> Array:
    """Signs ``s_i = ±1`` such that ``a_i ∘ x = y ∘ (s_i b_i)`` for one ``(x, y)``.

    ``s`` is the sign pattern of the leading eigenvector of ``S_ij = (a_i·a_j)(b_i·b_j)``,
    obtained from the leading right singular vector ``u`` of ``K_i = a_i ⊗ b_i`` as
    ``sign(K u)`` (see :func:`solve_axyb`).
    """
    K = np.einsum("ni,nj->nij", a, b).reshape(a.shape[0], 16)
    _, _, Vt = np.linalg.svd(K, full_matrices=False)
    return np.where(K @ Vt[0] < 0, -1.0, 1.0)


def _zhuang_quaternions(RA: Array, RB: Array, degeneracy_ratio: float) -> tuple[Array, Array, float]:
    """Unit quaternions ``x, y`` (scalar first) of ``R_X, R_Y`` and the ratio ``s_8 / s_7``."""
    n = RA.shape[0]
    a = _to_wxyz(Rotation.from_matrix(RA).as_quat())
    b = _to_wxyz(Rotation.from_matrix(RB).as_quat())
    b = b * _consistent_signs(a, b)[:, None]
    La, _ = _quat_matrices(a)
    _, Rb = _quat_matrices(b)
    M = np.concatenate([La, -Rb], axis=2).reshape(4 * n, 8)
    _, s, Vt = np.linalg.svd(M, full_matrices=False)
    ratio = float(s[-1] / s[-2]) if s[-2] > 0 else float("inf")
    if s[-2] <= 1e-12 * s[0] or ratio > degeneracy_ratio:
        raise IdentificationError(
            "rotation is undetermined: all poses rotate about one common axis or not at all "
            f"(s8/s7 = {ratio:.3g} > {degeneracy_ratio:g}); add rotations about a second axis"
        )
    v = Vt[-1]
    return v[:4] / np.linalg.norm(v[:4]), v[4:] / np.linalg.norm(v[4:]), ratio


def _shah_rotations(RA: Array, RB: Array) -> tuple[Array, Array]:
    """Shah (2013): ``vec(R_Y) = (R_A ⊗ R_B) vec(R_X)`` (row-major vec), summed over poses."""
    K = np.einsum("nij,nkl->ikjl", RA, RB).reshape(9, 9)
    U, _, Vt = np.linalg.svd(K)
    Xm = Vt[0].reshape(3, 3)
    Ym = U[:, 0].reshape(3, 3)
    # K v = s u with s ≈ N > 0, so X and Y share the sign; fix it by det(X).
    sign = np.sign(np.linalg.det(Xm))
    return orthonormalize(sign * Xm), orthonormalize(sign * Ym)


def _translations(RA: Array, tA: Array, RB: Array, tB: Array, RY: Array) -> tuple[Array, Array]:
    """Least squares for ``[R_Ai, -I] (t_X, t_Y) = R_Y t_Bi - t_Ai`` (``3N × 6``)."""
    n = RA.shape[0]
    G = np.concatenate([RA, np.broadcast_to(-np.eye(3), (n, 3, 3))], axis=2).reshape(3 * n, 6)
    rhs = (tB @ RY.T - tA).reshape(3 * n)
    sol, _, rank, _ = np.linalg.lstsq(G, rhs, rcond=None)
    if rank < 6:
        raise IdentificationError(f"translation system has rank {rank} < 6: the rotations of A are too similar")
    return sol[:3], sol[3:]


# --------------------------------------------------------------------------------------
# Residuals, Jacobian and refinement


def _residuals(A: Array, B: Array, X: Array, Y: Array) -> tuple[Array, Array]:
    RA, tA = A[:, :3, :3], A[:, :3, 3]
    RB, tB = B[:, :3, :3], B[:, :3, 3]
    RX, tX = X[:3, :3], X[:3, 3]
    RY, tY = Y[:3, :3], Y[:3, 3]
    E = RA @ RX @ np.swapaxes(RB, 1, 2) @ RY.T
    rot = Rotation.from_matrix(E).as_rotvec()
    trans = RA @ tX + tA - tB @ RY.T - tY
    return rot, trans


def _so3_coefficients(phi: Array) -> tuple[Array, Array, Array]:
    """``θ``, and ``(1 - cos θ)/θ²``, ``(θ - sin θ)/θ³`` with series near 0, per row."""
    th = np.linalg.norm(phi, axis=-1)
    small = th < _SMALL_ANGLE
    ts = np.where(small, 1.0, th)
    # 1 - cos θ written as 2 sin²(θ/2): no cancellation just above the series switch
    c1 = np.where(small, 0.5 - th**2 / 24.0, 2.0 * np.sin(0.5 * ts) ** 2 / ts**2)
    c2 = np.where(small, 1.0 / 6.0 - th**2 / 120.0, (ts - np.sin(ts)) / ts**3)
    return th, c1, c2


def _left_jacobian(phi: Array) -> Array:
    """``J_l(φ) = I + (1-cos θ)/θ² [φ]× + (θ-sin θ)/θ³ [φ]×²`` for ``(..., 3)``."""
    _, c1, c2 = _so3_coefficients(phi)
    S = skew(phi)
    return np.eye(3) + c1[..., None, None] * S + c2[..., None, None] * (S @ S)


def _left_jacobian_inv(phi: Array) -> Array:
    """``J_l⁻¹(φ) = I - ½[φ]× + (1/θ² - (1+cos θ)/(2θ sin θ)) [φ]×²`` for ``(..., 3)``."""
    th = np.linalg.norm(phi, axis=-1)
    small = th < _SMALL_ANGLE
    ts = np.where(small, 1.0, th)
    closed = 1.0 / ts**2 - (1.0 + np.cos(ts)) / (2.0 * ts * np.sin(ts))
    c = np.where(small, 1.0 / 12.0 + th**2 / 720.0, closed)
    S = skew(phi)
    return np.eye(3) - 0.5 * S + c[..., None, None] * (S @ S)


def _apply_step(X0: Array, Y0: Array, p: Array) -> tuple[Array, Array]:
    RX = Rotation.from_rotvec(p[0:3]).as_matrix() @ X0[:3, :3]
    RY = Rotation.from_rotvec(p[6:9]).as_matrix() @ Y0[:3, :3]
    return homogeneous(RX, X0[:3, 3] + p[3:6]), homogeneous(RY, Y0[:3, 3] + p[9:12])


def _whitened_residuals(p: Array, A: Array, B: Array, X0: Array, Y0: Array, sr: float, st: float) -> Array:
    X, Y = _apply_step(X0, Y0, p)
    rot, trans = _residuals(A, B, X, Y)
    return np.concatenate([rot / sr, trans / st], axis=1).reshape(-1)


def _whitened_jacobian(p: Array, A: Array, B: Array, X0: Array, Y0: Array, sr: float, st: float) -> Array:
    n = A.shape[0]
    X, Y = _apply_step(X0, Y0, p)
    RA = A[:, :3, :3]
    RB, tB = B[:, :3, :3], B[:, :3, 3]
    RY = Y[:3, :3]
    E = RA @ X[:3, :3] @ np.swapaxes(RB, 1, 2) @ RY.T
    Jinv = _left_jacobian_inv(Rotation.from_matrix(E).as_rotvec())
    JX = _left_jacobian(p[0:3])
    JY = _left_jacobian(p[6:9])
    J = np.zeros((n, 6, 12))
    J[:, :3, 0:3] = Jinv @ RA @ JX / sr
    J[:, :3, 6:9] = -(Jinv @ E @ JY) / sr
    J[:, 3:, 3:6] = RA / st
    J[:, 3:, 6:9] = skew(tB @ RY.T) @ JY / st
    J[:, 3:, 9:12] = -np.eye(3) / st
    return J.reshape(6 * n, 12)


def _sigmas(A: Array, B: Array, X: Array, Y: Array, given_r: float | None, given_t: float | None) -> tuple[float, float]:
    """Residual scales: given values, else rms residual component, floored (see refine_axyb)."""
    rot, trans = _residuals(A, B, X, Y)
    length = float(np.sqrt(np.mean(np.sum(B[:, :3, 3] ** 2, axis=1)))) or 1.0
    sr = given_r if given_r is not None else max(float(np.sqrt(np.mean(rot**2))), _SIGMA_FLOOR)
    st = given_t if given_t is not None else max(float(np.sqrt(np.mean(trans**2))), _SIGMA_FLOOR * length)
    return sr, st


def _evaluate(
    A: Array,
    B: Array,
    X: Array,
    Y: Array,
    sr: float,
    st: float,
    *,
    refined: bool,
) -> AXYBResult:
    """Residuals, whitened Jacobian and covariance at ``(X, Y)`` with the scales ``sr, st``."""
    n = A.shape[0]
    rot, trans = _residuals(A, B, X, Y)
    zero = np.zeros(12)
    J = _whitened_jacobian(zero, A, B, X, Y, sr, st)
    rw = _whitened_residuals(zero, A, B, X, Y, sr, st)
    dof = 6 * n - 12
    s2 = float(rw @ rw / dof)
    with single_blas_thread():
        _, sv, Vt = np.linalg.svd(J, full_matrices=False)
    if sv[-1] <= 1e-12 * sv[0]:
        raise IdentificationError(f"AX=YB Jacobian is rank deficient (condition number {sv[0] / sv[-1]:.3g})")
    cov = s2 * (Vt.T / sv**2) @ Vt
    return AXYBResult(
        X=X,
        Y=Y,
        residual_rotation=rot,
        residual_translation=trans,
        rms_rotation=float(np.sqrt(np.mean(np.sum(rot**2, axis=1)))),
        rms_translation=float(np.sqrt(np.mean(np.sum(trans**2, axis=1)))),
        method="given",
        refined=refined,
        parameter_names=PARAMETER_NAMES,
        covariance=cov,
        jacobian=J,
        sigma_rotation=sr,
        sigma_translation=st,
        variance_factor=s2,
        condition_number=float(sv[0] / sv[-1]),
        degeneracy_ratio=float("nan"),
        nfev=0,
        solver_status=0,
        message="closed form, not refined" if not refined else "",
    )
