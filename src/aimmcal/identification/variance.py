"""Variance-component estimation (Förstner/Helmert) and the global test of the variance factor.

A weighted least-squares problem with residuals ``r`` (m,) and Jacobian ``J`` (m × p) whose
observation covariance is a sum of known *cofactor* matrices scaled by unknown *variance
components*

    C(θ) = Σ_k θ_k Q_k,        θ_k = σ_k² ≥ 0,                                  (VCE-1)

e.g. ``Q_1`` the station-correlated covariance of the sensors (θ_1 ≈ 1 if the sensor figures
are right), ``Q_2 = I`` the arm's own repeatability per axis (θ_2 = σ_rep²). With
``W = C⁻¹``, ``N = Jᵀ W J`` and the residual projector ``R = W − W J N⁺ Jᵀ W`` the GLS
residuals are ``ê = C R r`` (so ``W ê = R r``) and, for each component,

    r_k = θ_k tr(R Q_k)          (redundancy number; Σ_k r_k = m − rank J)      (VCE-2)
    q_k = θ_k² (W ê)ᵀ Q_k (W ê)
    θ_k ← q_k / r_k                                                             (VCE-3)

This is Förstner's (1979) iteration of Helmert's estimator: at the true θ, ``E[q_k] = r_k θ_k``;
it keeps every θ_k ≥ 0 by construction (a component whose estimate collapses is held at zero
and reported). The standard uncertainty of each estimate is Förstner's
``σ(θ̂_k) = θ̂_k sqrt(2 / r_k)`` (exact for a single component: the variance factor of
``r`` degrees of freedom). References: W. Förstner, "Ein Verfahren zur Schätzung von Varianz-
und Kovarianzkomponenten", AVN 86 (1979) 446–453; K.-R. Koch, *Parameter Estimation and
Hypothesis Testing in Linear Models*, Springer 1999, §3.6.

The global test (:func:`variance_factor_test`) compares ``χ² = êᵀ C⁻¹ ê`` with the χ²
distribution of ``m − rank J`` degrees of freedom, two-sided at significance ``α``: too large a
χ² means the covariance is too optimistic (a missing error source), too small a χ² a too
pessimistic one.

Cofactor matrices come in three forms, so ``m`` may reach a few thousand:

* a dense ``(m, m)`` array;
* :class:`BlockDiagonal` — equal square blocks on the diagonal, ``(n_blocks, b, b)``; use
  :meth:`BlockDiagonal.diagonal` for a diagonal one (``b = 1``);
* :class:`LowRank` — ``Q = U Uᵀ`` with ``U (m, k)``, e.g. one 3-D offset shared by all
  measurements of one station.

Without a dense component and with the block-diagonal part positive definite, each iteration
costs ``O(m (b² + K²) + m p²)`` (``K`` the total rank of the low-rank parts; Woodbury identity);
otherwise one dense Cholesky and inverse, ``O(m³)``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Union

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike
from scipy import special

from aimmcal._threads import single_blas_thread
from aimmcal.errors import DataError, IdentificationError
from aimmcal.result import Result
from aimmcal.transforms import Array

if TYPE_CHECKING:
    from aimmcal.identification.residual_groups import ResidualGroups

__all__ = [
    "BlockDiagonal",
    "LowRank",
    "VarianceComponents",
    "VarianceFactorTest",
    "estimate_variance_components",
    "shared_factor",
    "variance_factor_test",
]


@dataclass(frozen=True)
class BlockDiagonal:
    """A block-diagonal cofactor matrix with equal square blocks.

    Attributes
    ----------
    blocks : (n_blocks, b, b) array
        Symmetric positive semi-definite blocks; the matrix is ``m × m`` with ``m = n_blocks b``
        (units: those of the observations, squared). Zero blocks are allowed (rows the component
        does not touch).
    """

    blocks: Array

    def __post_init__(self) -> None:
        B = np.asarray(self.blocks, dtype=float)
        if B.ndim != 3 or B.shape[1] != B.shape[2] or B.shape[0] < 1 or not np.isfinite(B).all():
            raise DataError(f"blocks must be finite (n_blocks, b, b), got {B.shape}", source="BlockDiagonal")
        if not np.allclose(B, np.swapaxes(B, 1, 2), rtol=1e-10, atol=1e-12 * max(np.abs(B).max(), 1e-300)):
            i = int(np.argmax(np.abs(B - np.swapaxes(B, 1, 2)).max(axis=(1, 2))))
            raise DataError(f"block {i} is not symmetric", source="BlockDiagonal")
        B = 0.5 * (B + np.swapaxes(B, 1, 2))
        B.setflags(write=False)
        object.__setattr__(self, "blocks", B)

    @classmethod
    def diagonal(cls, d: ArrayLike) -> BlockDiagonal:
        """The diagonal matrix ``diag(d)`` (``d`` (m,) >= 0)."""
        v = np.asarray(d, dtype=float)
        if v.ndim != 1 or (v < 0).any():
            raise DataError(f"diagonal must be a (m,) array of values >= 0, got shape {v.shape}", source="BlockDiagonal")
        return cls(v[:, None, None])

    @property
    def size(self) -> int:
        return self.blocks.shape[0] * self.blocks.shape[1]

    @property
    def block_size(self) -> int:
        return self.blocks.shape[1]

    def as_block_size(self, b: int) -> BlockDiagonal:
        """The same matrix with blocks of size ``b`` (a multiple of the current size)."""
        s = self.block_size
        if b == s:
            return self
        k = b // s
        n = self.blocks.shape[0] // k
        out = np.zeros((n, b, b))
        for j in range(k):
            out[:, j * s : (j + 1) * s, j * s : (j + 1) * s] = self.blocks[j::k]
        return BlockDiagonal(out)

    def dense(self) -> Array:
        return sla.block_diag(*self.blocks)

    def matmul(self, V: Array) -> Array:
        """``Q V`` for ``V`` of shape (m,) or (m, c)."""
        n, b, _ = self.blocks.shape
        X = V.reshape(n, b, -1)
        return np.einsum("nij,njc->nic", self.blocks, X).reshape(V.shape)


@dataclass(frozen=True)
class LowRank:
    """A low-rank cofactor matrix ``Q = U Uᵀ``.

    Attributes
    ----------
    factor : (m, k) array
        ``U`` (units of the observations).
    """

    factor: Array

    def __post_init__(self) -> None:
        U = np.asarray(self.factor, dtype=float)
        if U.ndim != 2 or U.shape[1] < 1 or not np.isfinite(U).all():
            raise DataError(f"factor must be a finite (m, k >= 1) array, got {U.shape}", source="LowRank")
        U = U.copy()
        U.setflags(write=False)
        object.__setattr__(self, "factor", U)

    @property
    def size(self) -> int:
        return self.factor.shape[0]

    def dense(self) -> Array:
        return self.factor @ self.factor.T

    def matmul(self, V: Array) -> Array:
        return self.factor @ (self.factor.T @ V)


Component = Union[ArrayLike, BlockDiagonal, LowRank]  # noqa: UP007


def shared_factor(labels: Sequence[object], covariances: ArrayLike) -> LowRank:
    """A component shared within groups: rows of one label get one common error of covariance C_g.

    For ``N`` measurements of ``d``-vectors stacked as ``(d N,)`` (e.g. TCP positions, ``d = 3``)
    with ``labels[i]`` the group of measurement ``i`` (e.g. its base station) and ``covariances``
    ``(N, d, d)`` (averaged per group) or ``(G, d, d)`` in order of first appearance, the
    cofactor ``Q = U Uᵀ`` has the block ``C_g`` between every two measurements of group g and 0
    across groups: ``U = onehot(labels) ⊗ chol(C_g)``. This is the ``"station_pose"`` part of the
    station-correlated covariance of the base-station measurements.

    >>> Q = shared_factor(["a", "b", "a"], np.eye(1)[None].repeat(3, 0)).dense()
    >>> Q.astype(int).tolist()
    [[1, 0, 1], [0, 1, 0], [1, 0, 1]]
    """
    lab = [str(v) for v in labels]
    groups = list(dict.fromkeys(lab))
    C = np.asarray(covariances, dtype=float)
    N, G = len(lab), len(groups)
    if C.ndim != 3 or C.shape[1] != C.shape[2] or C.shape[0] not in (N, G):
        raise DataError(f"covariances must be ({N} or {G}, d, d), got {C.shape}", source="shared_factor")
    gi = np.array([groups.index(v) for v in lab], dtype=np.intp)
    if C.shape[0] == N and N != G:
        C = np.stack([C[gi == g].mean(axis=0) for g in range(G)])
    d = C.shape[1]
    w, V = np.linalg.eigh(0.5 * (C + np.swapaxes(C, 1, 2)))
    if (w < -1e-12 * np.abs(w).max(initial=0.0)).any():
        raise DataError("a group covariance is not positive semi-definite", source="shared_factor")
    L = V * np.sqrt(np.clip(w, 0.0, None))[:, None, :]  # (G, d, d), L Lᵀ = C_g
    U = np.zeros((N, d, G, d))
    U[np.arange(N), :, gi, :] = L[gi]
    return LowRank(U.reshape(N * d, G * d))


@dataclass(frozen=True)
class VarianceComponents(Result):
    """Result of :func:`estimate_variance_components`.

    Attributes
    ----------
    names : tuple of str
        One per component.
    variances : (K,) array
        Estimated ``θ_k = σ_k²`` (units² of the cofactor's scale: 1 for a correct a-priori
        covariance, mm² for an identity cofactor of residuals in mm).
    std : (K,) array
        Förstner's standard uncertainty ``θ̂_k sqrt(2 / r_k)`` (inf where ``r_k`` is 0).
    redundancy : (K,) array
        Redundancy numbers ``r_k`` (sum ``m − rank J``).
    at_zero : (K,) bool array
        Components that collapsed to zero (not supported by the data).
    fixed : (K,) bool array
        Components held at their initial value.
    iterations : int
    success : bool
        True when the relative change of every θ_k fell below ``tol``.
    status : str
        ``"converged"`` or ``"max_iterations"``.
    message : str
    dof : int
        ``m − rank J``.
    variance_factor : float
        ``êᵀ C(θ̂)⁻¹ ê / dof`` at the estimate (≈ 1 when converged).
    """

    names: tuple[str, ...]
    variances: Array
    std: Array
    redundancy: Array
    at_zero: np.ndarray
    fixed: np.ndarray
    iterations: int
    success: bool
    status: str
    message: str
    dof: int
    variance_factor: float

    @property
    def sigmas(self) -> Array:
        """``sqrt(θ_k)``: the components as standard deviations."""
        return np.sqrt(self.variances)

    def as_dict(self) -> dict[str, dict[str, float]]:
        """``{name: {"variance", "std", "sigma", "redundancy"}}`` for JSON results."""
        return {
            n: {"variance": float(v), "std": float(s), "sigma": float(np.sqrt(v)), "redundancy": float(r)}
            for n, v, s, r in zip(self.names, self.variances, self.std, self.redundancy, strict=True)
        }


@dataclass(frozen=True)
class VarianceFactorTest(Result):
    """Result of :func:`variance_factor_test` (two-sided χ² test of ``σ₀² = 1``).

    Attributes
    ----------
    statistic : float
        ``χ² = êᵀ C⁻¹ ê``.
    dof : int
        ``m − rank J``.
    variance_factor : float
        ``χ² / dof``.
    p_value : float
        Two-sided: ``2 min(F(χ²), 1 − F(χ²))`` with ``F`` the χ²(dof) distribution function.
    alpha : float
        Significance of the test.
    lower, upper : float
        Acceptance interval of the variance factor, ``χ²_{α/2} / dof`` and ``χ²_{1−α/2} / dof``.
    success : bool
        True when the variance factor lies in ``[lower, upper]`` (the covariance is consistent
        with the residuals).
    status : str
        ``"consistent"``, ``"too_large"`` (covariance too optimistic) or ``"too_small"``;
        ``"untested"`` when there was no stated covariance to test (``success`` is then True).
    message : str
    reweighted : bool
        The components were re-scaled by variance-component estimation before this test
        (:func:`aimmcal.workflow.variance.weighted_fit`).
    components : mapping of str to float
        The factor ``θ_k`` by which each stated component was scaled (1.0: as stated).
    initial_variance_factor, initial_p_value : float
        The test of the stated covariance, before re-weighting (nan: not given).
    groups : ResidualGroups or None
        The same residuals tested group by group (station, time, joint side;
        :func:`aimmcal.identification.residual_groups.residual_group_test`), None: not tested.

    The results documents spell three of these ``chi2`` (:attr:`statistic`), ``significance``
    (:attr:`alpha`) and ``passed`` (:attr:`success`): the properties of those names return them.
    """

    statistic: float
    dof: int
    variance_factor: float
    p_value: float
    alpha: float
    lower: float
    upper: float
    success: bool
    status: str
    message: str
    reweighted: bool = False
    components: Mapping[str, float] = field(default_factory=dict)
    initial_variance_factor: float = float("nan")
    initial_p_value: float = float("nan")
    groups: ResidualGroups | None = None

    @property
    def chi2(self) -> float:
        """:attr:`statistic` (the results documents' key ``chi2``)."""
        return self.statistic

    @property
    def significance(self) -> float:
        """:attr:`alpha` (the results documents' key ``significance``)."""
        return self.alpha

    @property
    def passed(self) -> bool:
        """:attr:`success` (the results documents' key ``passed``)."""
        return self.success

    @property
    def verdict(self) -> str:
        """One line for a person: passed or failed, and whether after re-weighting."""
        if self.success:
            return "χ² test passed" + (" after re-weighting" if self.reweighted else "")
        return "χ² test FAILED" + (" even after re-weighting" if self.reweighted else "")


# ----------------------------------------------------------------------------- internals


def _check_problem(J: ArrayLike, r: ArrayLike) -> tuple[Array, Array]:
    Jm = np.asarray(J, dtype=float)
    rv = np.asarray(r, dtype=float)
    if Jm.ndim != 2 or rv.ndim != 1 or Jm.shape[0] != rv.shape[0]:
        raise DataError(f"expected J (m, p) and r (m,), got {Jm.shape} and {rv.shape}", source="variance")
    if not (np.isfinite(Jm).all() and np.isfinite(rv).all()):
        raise DataError("J and r must be finite", source="variance")
    return Jm, rv


def _coerce(components: Sequence[Component], m: int) -> list[BlockDiagonal | LowRank | Array]:
    if len(components) < 1:
        raise DataError("need at least one covariance component", source="variance")
    out: list[BlockDiagonal | LowRank | Array] = []
    for k, c in enumerate(components):
        if isinstance(c, BlockDiagonal | LowRank):
            if c.size != m:
                raise DataError(f"component {k} is {c.size} x {c.size}, the problem has m = {m} rows", source="variance")
            out.append(c)
            continue
        Q = np.asarray(c, dtype=float)
        if Q.shape != (m, m) or not np.isfinite(Q).all():
            raise DataError(f"component {k} must be a finite ({m}, {m}) matrix, got {Q.shape}", source="variance")
        if not np.allclose(Q, Q.T, rtol=1e-10, atol=1e-12 * max(np.abs(Q).max(), 1e-300)):
            raise DataError(f"component {k} is not symmetric", source="variance")
        out.append(0.5 * (Q + Q.T))
    return out


def _matmul(Q: BlockDiagonal | LowRank | Array, V: Array) -> Array:
    return Q @ V if isinstance(Q, np.ndarray) else Q.matmul(V)


def _cholesky_blocks(comps: list, theta: Array, m: int) -> tuple[int, Array, Array] | None:
    """``(b, D, L)`` of the block-diagonal part ``D = Σ θ_k Q_k`` (blocks ``b × b``) and its Cholesky
    factors, when no component is dense, the block sizes divide ``b`` and ``m`` and ``D`` is
    positive definite; else None (the dense path)."""
    dense = any(isinstance(c, np.ndarray) for c in comps)
    blocks = [(t, c) for t, c in zip(theta, comps, strict=True) if isinstance(c, BlockDiagonal)]
    b = max((c.block_size for _, c in blocks), default=0)
    if dense or not blocks or not all(b % c.block_size == 0 for _, c in blocks) or m % b != 0:
        return None
    D = sum(t * c.as_block_size(b).blocks for t, c in blocks)
    try:
        return b, D, np.linalg.cholesky(D)
    except np.linalg.LinAlgError:
        return None


class _Weights:
    """``W = C⁻¹`` of ``C = Σ θ_k Q_k``: products ``W V`` and ``tr(W Q_k)``."""

    def __init__(self, comps: list, theta: Array, m: int) -> None:
        self.m = m
        self.Dinv = None
        blocks = _cholesky_blocks(comps, theta, m)
        if blocks is not None:
            self._init_structured(comps, theta, m, *blocks)
        else:
            self._init_dense(comps, theta, m)

    def _init_structured(self, comps: list, theta: Array, m: int, b: int, D: Array, Lb: Array) -> None:
        """``W = D⁻¹ − G S⁻¹ Gᵀ`` (Woodbury) of the block-diagonal part ``D`` and the low-rank factors."""
        eye = np.eye(b)
        Linv = np.linalg.solve(Lb, np.broadcast_to(eye, D.shape))
        self.b = b
        self.Dinv = np.einsum("nki,nkj->nij", Linv, Linv)
        Us = [np.sqrt(t) * c.factor for t, c in zip(theta, comps, strict=True) if isinstance(c, LowRank) and t > 0]
        self.U = np.concatenate(Us, axis=1) if Us else np.zeros((m, 0))
        self.G = self._dinv(self.U)
        S = np.eye(self.U.shape[1]) + self.U.T @ self.G
        self.S_cho = sla.cho_factor(S) if S.size else None

    def _init_dense(self, comps: list, theta: Array, m: int) -> None:
        """``W = C⁻¹`` as a dense ``(m, m)`` matrix (Cholesky of ``C``)."""
        C = np.zeros((m, m))
        for t, c in zip(theta, comps, strict=True):
            C += t * (c if isinstance(c, np.ndarray) else c.dense())
        try:
            cho = sla.cho_factor(C, lower=True)
        except np.linalg.LinAlgError:
            raise IdentificationError(
                "the covariance Σ θ_k Q_k is not positive definite (a component at zero leaves rows without variance)"
            ) from None
        self.W = sla.cho_solve(cho, np.eye(m))
        self.W = 0.5 * (self.W + self.W.T)

    def _dinv(self, V: Array) -> Array:
        n, b = self.Dinv.shape[:2]
        return np.einsum("nij,njc->nic", self.Dinv, V.reshape(n, b, -1)).reshape(V.shape)

    def apply(self, V: Array) -> Array:
        if self.Dinv is None:
            return self.W @ V
        out = self._dinv(V)
        if self.S_cho is not None:
            out = out - self.G @ sla.cho_solve(self.S_cho, self.G.T @ V)
        return out

    def trace_with(self, Q: BlockDiagonal | LowRank | Array) -> float:
        """``tr(W Q)``."""
        if isinstance(Q, LowRank):
            return float(np.sum(Q.factor * self.apply(Q.factor)))
        if self.Dinv is None:
            return float(np.sum(self.W * (Q if isinstance(Q, np.ndarray) else Q.dense())))
        # structured: the b-blocks of W = D⁻¹ − G S⁻¹ Gᵀ
        n, b = self.Dinv.shape[:2]
        Wb = self.Dinv
        if self.S_cho is not None:
            Gb = self.G.reshape(n, b, -1)
            Wb = Wb - np.einsum("nik,njk->nij", Gb, sla.cho_solve(self.S_cho, self.G.T).T.reshape(n, b, -1))
        return float(np.sum(Wb * Q.as_block_size(b).blocks))


def _projection(J: Array, WJ: Array) -> tuple[Array, int]:
    """``N⁺`` of ``N = Jᵀ W J`` (pseudo-inverse, column-scaled) and the rank of ``J``."""
    N = J.T @ WJ
    d = np.sqrt(np.clip(np.diag(N), 0.0, None))
    s = np.where(d > 0, 1.0 / np.where(d > 0, d, 1.0), 0.0)
    Ns = N * s[:, None] * s[None, :]
    w, V = np.linalg.eigh(0.5 * (Ns + Ns.T))
    keep = w > max(w.max(initial=0.0), 0.0) * 1e-12 * max(len(w), 1)
    Ninv = (V[:, keep] / w[keep]) @ V[:, keep].T
    return Ninv * s[:, None] * s[None, :], int(keep.sum())


def _state(J: Array, r: Array, comps: list, theta: Array) -> tuple[Array, Array, Array, int, float]:
    """Per-component ``tr(R Q_k)``, ``(W ê)ᵀ Q_k (W ê)``, and ``W ê``, rank, ``χ²``."""
    m = r.size
    Wop = _Weights(comps, theta, m)
    WJ = Wop.apply(J)
    Wr = Wop.apply(r)
    Ninv, rank = _projection(J, WJ)
    Wehat = Wr - WJ @ (Ninv @ (J.T @ Wr))  # R r = W ê
    chi = float(r @ Wehat)  # rᵀ R r = êᵀ W ê
    trRQ = np.empty(len(comps))
    quad = np.empty(len(comps))
    for k, Q in enumerate(comps):
        QWJ = _matmul(Q, WJ)
        trRQ[k] = Wop.trace_with(Q) - float(np.sum(Ninv * (WJ.T @ QWJ)))
        quad[k] = float(Wehat @ _matmul(Q, Wehat))
    return trRQ, quad, Wehat, rank, chi


def _component_names(names: Sequence[str] | None, K: int) -> tuple[str, ...]:
    nm = tuple(f"component{k + 1}" for k in range(K)) if names is None else tuple(str(n) for n in names)
    if len(nm) != K:
        raise DataError(f"{len(nm)} names for {K} components", source="variance")
    return nm


def _initial_theta(initial: ArrayLike | None, K: int) -> Array:
    theta = np.ones(K) if initial is None else np.asarray(initial, dtype=float).copy()
    if theta.shape != (K,) or not (np.isfinite(theta).all() and (theta > 0).all()):
        raise DataError(f"initial must be {K} finite values > 0, got {np.asarray(initial)!r}", source="variance")
    return theta


def _held(fixed: Sequence[str | int], nm: tuple[str, ...]) -> Array:
    """Mask ``(K,)`` of the components held at their initial θ (given by name or index)."""
    K = len(nm)
    hold = np.zeros(K, bool)
    for f in fixed:
        if isinstance(f, int | np.integer) and not isinstance(f, bool) and 0 <= int(f) < K:
            hold[int(f)] = True
        elif str(f) in nm:
            hold[nm.index(str(f))] = True
        else:
            raise DataError(f"fixed component {f!r} is not one of {list(nm)}", source="variance")
    if hold.all():
        raise DataError("every component is fixed: nothing to estimate", source="variance")
    return hold


def _scales(comps: list, nm: tuple[str, ...], m: int) -> Array:
    """``tr(Q_k) / m`` of each cofactor, to judge "zero" across components of different units."""
    scale = np.array([_trace(Q) / m for Q in comps])
    if (scale <= 0).any():
        k = int(np.argmax(scale <= 0))
        raise DataError(f"component {nm[k]} is zero", source="variance")
    return scale


def _foerstner_update(
    theta: Array, trRQ: Array, quad: Array, zero: Array, hold: Array, scale: Array, zero_threshold: float
) -> tuple[Array, Array]:
    """Förstner's step ``θ_k ← θ_k² (W ê)ᵀ Q_k (W ê) / (θ_k tr(R Q_k))``; the held ones kept, the collapsed at zero.

    Returns the new θ and the new mask of components at zero.
    """
    red = theta * trRQ
    new = np.where(zero | (red <= 0), 0.0, theta**2 * quad / np.where(red > 0, red, 1.0))
    new = np.where(hold, theta, new)
    zero = zero | (~hold & (new * scale <= zero_threshold * (new * scale).max()))
    return np.where(zero, 0.0, new), zero


def _iterate_components(
    Jm: Array,
    rv: Array,
    comps: list,
    theta: Array,
    hold: Array,
    scale: Array,
    tol: float,
    max_iterations: int,
    zero_threshold: float,
) -> tuple[Array, Array, bool, int]:
    """Förstner iterations until every change is small relative to its component or to the total
    variance per row; returns θ, the mask at zero, success and the iterations."""
    m = rv.size
    zero = np.zeros(len(comps), bool)
    it = 0
    for it in range(1, max_iterations + 1):  # noqa: B007
        trRQ, quad, _, rank, _ = _state(Jm, rv, comps, theta)
        if it == 1 and m - rank < 1:
            raise DataError(f"no redundancy: m = {m} rows, rank J = {rank}", source="variance")
        new, zero = _foerstner_update(theta, trRQ, quad, zero, hold, scale, zero_threshold)
        change = np.abs(new - theta) * scale <= tol * np.maximum(new * scale, (new * scale).sum())
        theta = new
        if (change | zero).all():
            return theta, zero, True, it
    return theta, zero, False, it


def _components_message(
    nm: tuple[str, ...], theta: Array, std: Array, red: Array, hold: Array, zero: Array, success: bool, max_iterations: int
) -> str:
    msg = ", ".join(f"{n} σ² = {t:.4g} ± {s:.2g} (r = {rr:.1f})" for n, t, s, rr in zip(nm, theta, std, red, strict=True))
    if hold.any():
        msg += "; fixed: " + ", ".join(n for n, h in zip(nm, hold, strict=True) if h)
    if zero.any():
        msg += "; at zero: " + ", ".join(n for n, z in zip(nm, zero, strict=True) if z)
    if not success:
        msg = f"no convergence in {max_iterations} iterations: " + msg
    return msg


# ----------------------------------------------------------------------------- public


def estimate_variance_components(
    J: ArrayLike,
    r: ArrayLike,
    components: Sequence[Component],
    *,
    names: Sequence[str] | None = None,
    initial: ArrayLike | None = None,
    fixed: Sequence[str | int] = (),
    tol: float = 1e-6,
    max_iterations: int = 100,
    zero_threshold: float = 1e-6,
) -> VarianceComponents:
    """Variance components ``θ_k`` of ``C = Σ θ_k Q_k`` from the residuals of a GLS problem.

    Parameters
    ----------
    J : (m, p) array_like
        Jacobian of the model at the solution (any units per column; rank deficiency allowed,
        the rank is determined after column scaling).
    r : (m,) array_like
        Residuals (observed − model) at the solution, or at any point of a linear problem: the
        GLS step on ``J`` is taken out inside.
    components : sequence of cofactor matrices
        Dense ``(m, m)`` arrays, :class:`BlockDiagonal` or :class:`LowRank`, symmetric positive
        semi-definite, their sum positive definite.
    names : sequence of str, optional
        Default ``"component1"``, ...
    initial : (K,) array_like, optional
        Starting θ (> 0); default all ones (the cofactors as given are the a-priori covariance).
    fixed : sequence of str or int
        Components (names or indices) held at their ``initial`` θ: known figures (e.g. the sensor
        noise) that the data cannot separate from a much larger component. Their ``std`` is 0.
    tol : float
        Stop when every change ``|Δθ_k|`` is at most ``tol θ_k``, or ``tol`` times the total
        variance per row ``Σ_l θ_l tr(Q_l) / m`` (scaled to component k's ``tr(Q_k) / m``).
    max_iterations : int
    zero_threshold : float
        A component whose θ falls below ``zero_threshold · max_k θ_k·scale_k`` is held at zero.

    Returns
    -------
    VarianceComponents

    Raises
    ------
    DataError
        Bad shapes, non-symmetric components, bad ``initial``, fewer rows than the rank.
    IdentificationError
        The covariance is not positive definite at the start.

    Examples
    --------
    Two groups of observations with σ = 1 and σ = 5:

    >>> rng = np.random.default_rng(0)
    >>> m = 2000; J = rng.normal(size=(m, 3)); g = np.arange(m) < m // 2
    >>> r = rng.normal(size=m) * np.where(g, 1.0, 5.0)
    >>> vc = estimate_variance_components(J, r, [BlockDiagonal.diagonal(g * 1.0), BlockDiagonal.diagonal(~g * 1.0)])
    >>> np.round(vc.sigmas, 1)
    array([1. , 5.2])
    """
    Jm, rv = _check_problem(J, r)
    m = rv.size
    comps = _coerce(components, m)
    nm = _component_names(names, len(comps))
    theta = _initial_theta(initial, len(comps))
    hold = _held(fixed, nm)
    if not (tol > 0 and max_iterations >= 1):
        raise DataError(f"tol must be > 0 and max_iterations >= 1, got {tol}, {max_iterations}", source="variance")
    scale = _scales(comps, nm, m)
    with single_blas_thread():
        theta, zero, success, it = _iterate_components(Jm, rv, comps, theta, hold, scale, tol, max_iterations, zero_threshold)
        trRQ, _, _, rank, chi = _state(Jm, rv, comps, theta)
    return _components_result(nm, theta, trRQ, m - rank, chi, zero, hold, success, it, max_iterations)


def _components_result(
    nm: tuple[str, ...],
    theta: Array,
    trRQ: Array,
    dof: int,
    chi: float,
    zero: Array,
    hold: Array,
    success: bool,
    it: int,
    max_iterations: int,
) -> VarianceComponents:
    """The result at the final θ: redundancies ``θ_k tr(R Q_k)``, Förstner's ``std``, the message."""
    red = theta * trRQ
    std = np.where(red > 0, theta * np.sqrt(2.0 / np.where(red > 0, red, 1.0)), np.inf)
    std = np.where(zero, np.inf, np.where(hold, 0.0, std))
    return VarianceComponents(
        names=nm,
        variances=theta,
        std=std,
        redundancy=red,
        at_zero=zero,
        fixed=hold,
        iterations=it,
        success=success,
        status="converged" if success else "max_iterations",
        message=_components_message(nm, theta, std, red, hold, zero, success, max_iterations),
        dof=dof,
        variance_factor=chi / dof,
    )


def _trace(Q: BlockDiagonal | LowRank | Array) -> float:
    if isinstance(Q, BlockDiagonal):
        return float(np.trace(Q.blocks, axis1=1, axis2=2).sum())
    if isinstance(Q, LowRank):
        return float(np.sum(Q.factor**2))
    return float(np.trace(Q))


def variance_factor_test(
    J: ArrayLike,
    r: ArrayLike,
    covariance: Component | Sequence[Component],
    *,
    variances: ArrayLike | None = None,
    alpha: float = 0.05,
) -> VarianceFactorTest:
    """Global two-sided χ² test of the variance factor of a GLS problem.

    ``χ² = êᵀ C⁻¹ ê`` with ``ê`` the GLS residuals (the step on ``J`` is taken out of ``r``;
    at a GLS solution ``ê = r``) is compared with χ²(``m − rank J``).

    Parameters
    ----------
    J : (m, p) array_like
    r : (m,) array_like
        Residuals (observed − model).
    covariance : cofactor matrix or sequence of them
        ``C`` itself (dense, :class:`BlockDiagonal`, :class:`LowRank`), or components summed with
        ``variances`` (e.g. the result of :func:`estimate_variance_components`).
    variances : (K,) array_like, optional
        θ_k for a sequence of components; default ones.
    alpha : float
        Significance level, in (0, 1); default 0.05.

    Returns
    -------
    VarianceFactorTest

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> J = rng.normal(size=(400, 4)); r = rng.normal(size=400) * 0.01
    >>> t = variance_factor_test(J, r, BlockDiagonal.diagonal(np.full(400, 1e-4)))
    >>> t.status, t.dof
    ('consistent', 396)
    """
    if not 0 < alpha < 1:
        raise DataError(f"alpha must be in (0, 1), got {alpha}", source="variance_factor_test")
    Jm, rv = _check_problem(J, r)
    comps_in = [covariance] if isinstance(covariance, BlockDiagonal | LowRank | np.ndarray) else list(covariance)
    comps = _coerce(comps_in, rv.size)
    theta = np.ones(len(comps)) if variances is None else np.asarray(variances, dtype=float)
    if theta.shape != (len(comps),) or not (np.isfinite(theta).all() and (theta >= 0).all()):
        raise DataError(f"variances must be {len(comps)} finite values >= 0", source="variance_factor_test")
    with single_blas_thread():
        Wop = _Weights(comps, theta, rv.size)
        WJ = Wop.apply(Jm)
        Wr = Wop.apply(rv)
        Ninv, rank = _projection(Jm, WJ)
    dof = rv.size - rank
    if dof < 1:
        raise DataError(f"no redundancy: m = {rv.size} rows, rank J = {rank}", source="variance_factor_test")
    stat = float(rv @ (Wr - WJ @ (Ninv @ (Jm.T @ Wr))))
    # the χ² distribution's cdf, sf, ppf and isf as scipy.stats.chi2 computes them (its _cdf, _sf, _ppf,
    # _isf; at x <= 0 its cdf is 0 and its sf 1), without importing scipy.stats (~0.4 s at start-up)
    F = float(special.chdtr(dof, max(stat, 0.0)))
    p = float(min(1.0, 2.0 * min(F, float(special.chdtrc(dof, max(stat, 0.0))))))
    lo = float(2.0 * special.gammaincinv(dof / 2, alpha / 2)) / dof
    hi = float(special.chdtri(dof, alpha / 2)) / dof
    vf = stat / dof
    if vf > hi:
        status, msg = (
            "too_large",
            f"variance factor {vf:.3g} > {hi:.3g} (p = {p:.2g}, α = {alpha:g}): the covariance is too optimistic",
        )
    elif vf < lo:
        status, msg = (
            "too_small",
            f"variance factor {vf:.3g} < {lo:.3g} (p = {p:.2g}, α = {alpha:g}): the covariance is too pessimistic",
        )
    else:
        status, msg = "consistent", f"variance factor {vf:.3g} within [{lo:.3g}, {hi:.3g}] (p = {p:.2g}, α = {alpha:g})"
    return VarianceFactorTest(stat, dof, vf, p, alpha, lo, hi, status == "consistent", status, msg)
