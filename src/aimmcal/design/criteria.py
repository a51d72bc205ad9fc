"""Optimality criteria of a set of measurement configurations, on the reduced, scaled Jacobian.

A configuration ``c`` measured with TCP covariance ``Σ_c`` (3×3, mm²) contributes the whitened
rows ``X_c = L_c⁻¹ J_c[:, free] S⁻¹`` (3 × p) to the information matrix ``M = M₀ + Σ_c X_cᵀ X_c``,
where ``L_c Lᵀ_c = Σ_c``, ``J_c`` is the identification Jacobian (eqs. 11–13) at the design model,
``free`` are the identifiable parameters (:func:`aimmcal.identification.identifiability.analyze_identifiability`
on the candidate pool) and ``S = diag(s)`` holds the **column scales**

    s_k = sqrt(mean over the pool of ‖J_c[:, k]‖²)   (mm per mm or mm per rad),

the RMS TCP displacement per unit of parameter ``k``. Scaled parameters are dimensionless
"millimetres of TCP effect", so ``M⁻¹`` is the covariance of ``S θ`` (mm²). The criteria
(all written as *minimise* ``f`` internally; :attr:`DesignProblem.value` reports the natural
form):

========  ===========================================  ==========================================
name      natural value                                 meaning, scaling
========  ===========================================  ==========================================
``D``     ``log det M`` (maximise)                      scale-invariant up to an additive constant
``A``     ``tr M⁻¹`` (mm², minimise)                    Σ_k s_k² var θ_k: summed squared TCP effect
                                                        of each parameter's uncertainty; depends on S
``E``     ``λ_min(M)`` (1/mm², maximise)                worst scaled direction; depends on S
``O1``    ``(Π σ_i)^(1/p) / √N`` (maximise)             Borm–Menq, σ_i singular values of the
                                                        stacked X; for a fixed N it ranks like D
``I``     ``tr(W M⁻¹)`` (mm², minimise)                 mean over the task configurations t of the
                                                        predicted squared TCP error ``E‖δp_t‖²``,
                                                        ``W = mean_t Jₜᵀ Jₜ`` (scaled like X):
                                                        physical, independent of S
========  ===========================================  ==========================================
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.identification.identifiability import analyze_identifiability
from aimmcal.kinematics.fk import identification_jacobian
from aimmcal.kinematics.model import KinematicModel
from aimmcal.transforms import Array

CRITERIA = ("D", "A", "E", "O1", "I")


def check_criterion(criterion: str) -> str:
    """``criterion`` upper-cased if it is one of :data:`CRITERIA`, else a :class:`DataError`."""
    c = str(criterion).upper()
    if c not in CRITERIA:
        raise DataError(f"unknown criterion {criterion!r} (expected one of {', '.join(CRITERIA)})", source="criterion")
    return c


@dataclass(frozen=True, eq=False)
class DesignProblem:
    """Whitened, reduced, column-scaled Jacobians of a candidate pool and of the task.

    Attributes
    ----------
    model : KinematicModel
        Design model (the nominal or the current estimate).
    q_pool : (K, n_joints) array
        Candidate configurations (rad).
    X : (K, 3, p) array
        Whitened scaled rows of each candidate (see module docs; 1/σ · mm per scaled unit).
    free : tuple of str
        The p identifiable parameters (model order).
    scale : (p,) array
        Column scales ``s`` (mm per parameter unit).
    task_J : (T, 3, p) array or None
        Scaled task Jacobians ``J_t[:, free] S⁻¹`` (mm per scaled unit).
    W : (p, p) array or None
        ``mean_t task_Jᵀ task_J``.
    M0 : (p, p) array
        Information of configurations already measured (zeros if none).
    """

    model: KinematicModel
    q_pool: Array
    X: Array
    free: tuple[str, ...]
    scale: Array
    task_J: Array | None
    W: Array | None
    M0: Array

    @property
    def n_candidates(self) -> int:
        return int(self.X.shape[0])

    @property
    def n_free(self) -> int:
        return int(self.X.shape[2])

    def information(self, indices: ArrayLike) -> Array:
        """``M₀ + Σ_{c ∈ indices} X_cᵀ X_c`` ``(p, p)`` (repeats count twice)."""
        idx = np.asarray(indices, dtype=int).reshape(-1)
        Xs = self.X[idx].reshape(-1, self.n_free)
        return self.M0 + Xs.T @ Xs

    def task_covariance(self, M: ArrayLike) -> Array:
        """Predicted TCP covariance ``(T, 3, 3)`` (mm²) at the task configurations for information ``M``."""
        if self.task_J is None:
            raise DataError("no task configurations given", source="design")
        Minv = information_inverse(M, self.free)
        return np.einsum("tri,ij,tsj->trs", self.task_J, Minv, self.task_J)

    def value(self, criterion: str, indices: ArrayLike) -> float:
        """Natural value of ``criterion`` for the design ``indices`` (see the module table)."""
        return criterion_value(self, criterion, self.information(indices), n=np.asarray(indices).size)


#: Largest condition number of an information matrix that is inverted (about 1 / (1e4 ε)).
MAX_INFORMATION_CONDITION = 1e12


def information_inverse(M: Array, free: tuple[str, ...] = ()) -> Array:
    """``M⁻¹`` of a symmetric information matrix, or a :class:`DataError` when it is numerically singular.

    ``M`` is of the column-scaled parameters (unit-RMS columns), so its condition number says how
    well the parameters separate; above :data:`MAX_INFORMATION_CONDITION` (or with a non-positive
    or non-finite eigenvalue) the inverse would be rounding noise, which the multiplicative
    algorithm turns into ``0/0`` weights. ``free`` names the parameters for the message: the
    one with the largest share in the weakest direction.
    """
    M = np.asarray(M, dtype=float)
    if not np.isfinite(M).all():
        raise DataError("the design's information matrix is not finite", source="design")
    lam, V = np.linalg.eigh(0.5 * (M + M.T))
    cond = lam[-1] / lam[0] if lam[0] > 0 else np.inf
    if not cond <= MAX_INFORMATION_CONDITION:
        weak = f" (weakest direction mostly {free[int(np.argmax(np.abs(V[:, 0])))]})" if len(free) == M.shape[0] else ""
        raise DataError(
            f"the information matrix of the {M.shape[0]} free parameters is numerically singular, "
            f"condition {cond:.3g} > {MAX_INFORMATION_CONDITION:.0e}{weak}: these configurations cannot "
            f"separate them",
            source="design",
        )
    return (V / lam) @ V.T


def _whiteners(K: int, sigma_mm: float | None, covariance_mm2: ArrayLike | None, where: str) -> Array:
    """``L⁻¹`` per candidate ``(K, 3, 3)`` from a scalar σ or per-candidate covariances."""
    if covariance_mm2 is None:
        if sigma_mm is None or not np.isfinite(sigma_mm) or sigma_mm <= 0:
            raise DataError(f"sigma_mm must be finite and > 0, got {sigma_mm}", source=where)
        return np.broadcast_to(np.eye(3) / sigma_mm, (K, 3, 3))
    C = np.asarray(covariance_mm2, dtype=float)
    if C.shape != (K, 3, 3):
        raise DataError(f"covariance must be ({K}, 3, 3), got {C.shape}", source=where)
    if not np.isfinite(C).all():
        raise DataError("covariance has NaN or infinite entries", source=where)
    try:
        L = np.linalg.cholesky(C)
    except np.linalg.LinAlgError:
        bad = int(np.flatnonzero(np.linalg.eigvalsh(0.5 * (C + np.swapaxes(C, 1, 2)))[:, 0] <= 0)[0])
        raise DataError(f"covariance of candidate {bad} is not positive definite", source=where) from None
    return np.linalg.inv(L)


def _check_q(model: KinematicModel, q: ArrayLike, name: str) -> Array:
    a = np.asarray(q, dtype=float)
    if a.ndim != 2 or a.shape[1] != model.n_joints or a.shape[0] < 1:
        raise DataError(f"expected a non-empty (N, {model.n_joints}) array, got shape {a.shape}", source=name)
    if not np.isfinite(a).all():
        row = int(np.flatnonzero(~np.isfinite(a).all(axis=1))[0])
        raise DataError(f"row {row} is not finite", source=name)
    return a


def design_problem(
    model: KinematicModel,
    q_pool: ArrayLike,
    *,
    task_q: ArrayLike | None = None,
    sigma_mm: float = 0.1,
    covariance_mm2: ArrayLike | None = None,
    measured_q: ArrayLike | None = None,
    measured_sigma_mm: float | None = None,
    measured_covariance_mm2: ArrayLike | None = None,
    free: Sequence[str] | None = None,
) -> DesignProblem:
    """Set up the criteria for a candidate pool.

    Parameters
    ----------
    model : KinematicModel
        Jacobians are evaluated at its parameters.
    q_pool : (K, n_joints) array_like
        Candidate configurations (rad).
    task_q : (T, n_joints) array_like, optional
        Task configurations for the I criterion and the predicted TCP errors.
    sigma_mm : float
        Measurement σ per axis (mm) of every candidate, unless ``covariance_mm2`` is given.
    covariance_mm2 : (K, 3, 3) array_like, optional
        Per-candidate TCP measurement covariance in the world (mm²).
    measured_q : (F, n_joints) array_like, optional
        Configurations already measured (their information enters as ``M₀``), with
        ``measured_sigma_mm`` (default ``sigma_mm``) or ``measured_covariance_mm2`` (F, 3, 3).
    free : sequence of str, optional
        Parameters to design for; default: those :func:`analyze_identifiability` keeps on the pool
        (together with the measured configurations).
    """
    qp = _check_q(model, q_pool, "candidate pool")
    qm = None if measured_q is None else _check_q(model, measured_q, "measured configurations")
    if free is None:
        q_all = qp if qm is None else np.concatenate([qp, qm])
        names = analyze_identifiability(model, q_all).free
    else:
        unknown = [n for n in free if n not in set(model.parameter_names)]
        if unknown:
            raise DataError(f"unknown parameter {unknown[0]!r}", source="free")
        names = tuple(n for n in model.parameter_names if n in set(free))
    if not names:
        raise DataError("no identifiable parameters at these configurations", source="design")
    idx = np.asarray(model.index(list(names)), dtype=int)
    J = identification_jacobian(model, qp)[:, :, idx]
    scale = np.sqrt((J**2).sum(axis=1).mean(axis=0))
    scale = np.where(scale > 0, scale, 1.0)
    Linv = _whiteners(qp.shape[0], sigma_mm, covariance_mm2, "candidate covariance")
    X = np.einsum("kab,kbp->kap", Linv, J / scale)
    p = len(names)
    M0 = np.zeros((p, p))
    if qm is not None:
        Jm = identification_jacobian(model, qm)[:, :, idx] / scale
        Lm = _whiteners(
            qm.shape[0],
            sigma_mm if measured_sigma_mm is None else measured_sigma_mm,
            measured_covariance_mm2,
            "measured covariance",
        )
        Xm = np.einsum("kab,kbp->kap", Lm, Jm).reshape(-1, p)
        M0 = Xm.T @ Xm
    task_J = W = None
    if task_q is not None:
        qt = _check_q(model, task_q, "task configurations")
        task_J = identification_jacobian(model, qt)[:, :, idx] / scale
        Jt = task_J.reshape(-1, p)
        W = Jt.T @ Jt / qt.shape[0]
    return DesignProblem(model=model, q_pool=qp, X=X, free=names, scale=scale, task_J=task_J, W=W, M0=M0)


def criterion_value(problem: DesignProblem, criterion: str, M: ArrayLike, *, n: int) -> float:
    """Natural value of ``criterion`` for information ``M`` of an ``n``-configuration design.

    Rank-deficient ``M``: D → −inf, A and I → inf, E → 0, O1 → 0.
    """
    c = check_criterion(criterion)
    M = np.asarray(M, dtype=float)
    lam = np.linalg.eigvalsh(M)
    singular = lam[0] <= 1e-12 * max(lam[-1], 1e-300)
    if c == "E":
        return 0.0 if singular else float(lam[0])
    if c == "D":
        return -np.inf if singular else float(np.log(lam).sum())
    if c == "O1":
        # singular values of the stacked X are sqrt(eigenvalues of XᵀX)
        return 0.0 if singular else float(np.exp(0.5 * np.log(lam).mean()) / np.sqrt(max(n, 1)))
    if singular:
        return np.inf
    Minv = np.linalg.inv(M)
    if c == "A":
        return float(np.trace(Minv))
    if problem.W is None:
        raise DataError("the I criterion needs task configurations", source="criterion I")
    return float(np.trace(problem.W @ Minv))


def expected_norm_mm(C: ArrayLike, *, samples: int = 4000, seed: int = 0) -> Array:
    """``E‖δp‖`` (mm) for ``δp ~ N(0, C)``, ``C`` of shape ``(..., 3, 3)`` (mm²).

    The same fixed-draw evaluation as :meth:`aimmcal.identification.fit.CalibrationResult.predicted_error_mm`
    (``samples`` standard normal draws of a local generator ``seed``), so design-time predictions and
    the calibration's own prediction agree to the last digit for equal covariances.
    """
    w = np.clip(np.linalg.eigvalsh(np.asarray(C, dtype=float)), 0.0, None)
    z2 = np.random.default_rng(seed).standard_normal((samples, 3)) ** 2
    return np.sqrt(np.einsum("...k,sk->...s", w, z2)).mean(axis=-1)
