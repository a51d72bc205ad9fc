"""Which residuals fail the χ² test: the variance factor of groups of rows (station, time, joint side).

The global test (:func:`aimmcal.identification.variance.variance_factor_test`) says whether
``χ² = êᵀ C⁻¹ ê`` fits χ²(``m − rank J``); when it does not, this module says where. The fit
whitens with the Cholesky factor of the measurement covariance, ``C = L Lᵀ`` (lower, rows in
their data order): ``A = L⁻¹ J``, ``z = L⁻¹ r`` and, with ``H = A A⁺`` the hat matrix of the
whitened problem, the whitened GLS residuals are ``w = (I − H) z``. Row ``i`` of ``w`` is the
innovation of observation ``i`` given the observations before it (for rows that share no
covariance with other groups — the stations' blocks — a group's part is exactly
``ê_gᵀ C_gg⁻¹ ê_g``). For a group ``g`` of rows

    T_g = Σ_{i∈g} w_i²,            Σ_g T_g = wᵀ w = χ²                        (RG-1)
    r_g = Σ_{i∈g} (1 − H_ii),      Σ_g r_g = m − rank J                       (RG-2)

(``1 − H_ii`` are the redundancy numbers of the whitened rows: Förstner 1979, Baarda 1968) and
the group's variance factor is ``T_g / r_g`` (≈ 1 when the covariance is right for the group).

Distribution. Under the model ``z ~ N(0, I)``, so ``T_g = zᵀ (I − H) S_g (I − H) z`` (``S_g``
the group's selection) is a weighted sum ``Σ_j λ_j χ²_1`` whose weights are the eigenvalues of
``P_g = (I − H)_gg`` (the group's block): ``n_g − k`` of them are 1 and the others ``1 − μ_j``
with ``μ_j`` the eigenvalues of ``U_gᵀ U_g`` (``U`` an orthonormal basis of the column space of
``A``, ``k`` its rank). The test uses the two-moment (Satterthwaite/Welch) approximation
``T_g ≈ a χ²(ν)``, ``a = tr P_g² / tr P_g``, ``ν = (tr P_g)² / tr P_g²``: it has the exact mean
``r_g`` and variance ``2 tr P_g²`` (χ²(``r_g``) itself would overstate the variance, by
``2 (r_g − tr P_g²)``), and it is exact when the weights are all 0 or 1. The groups' weights
are mostly 1 (groups of tens to hundreds of rows against a few dozen parameters), where the
approximation is close; the tests check its two-sided rejection rate by simulation.

A common offset. A group may fail because its rows share one shift (a station's pose, or the
model's error in that station's part of the workspace) or because they scatter more than stated.
For the groupings named in ``offsets``, each group's offset ``δ_g`` (one per axis) is estimated
beside the parameters: with ``B_g`` the indicator columns of the group's rows per axis and
``B̃ = (I − H) L⁻¹ B_g``, ``δ_g = B̃⁺ w`` and ``T = ‖B̃ δ_g‖²``, exactly χ²(rank B̃) under the model
(``B̃`` lies in the range of ``I − H``, where ``w`` is standard normal); tested on its upper tail —
Baarda's data snooping for a shared bias instead of one outlier (W. Baarda, *A testing procedure
for use in geodetic networks*, Netherlands Geodetic Commission, 1968).

Multiple testing. Every group of every grouping is one hypothesis "σ₀² = 1 for these rows",
tested two-sided; the family is corrected by Holm's step-down procedure (S. Holm, "A simple
sequentially rejective multiple test procedure", Scand. J. Statist. 6 (1979) 65–70), which holds
the family-wise error rate at ``α`` under any dependence between the groups (they are dependent:
their statistics add up to the global χ²) and rejects at least what Bonferroni rejects.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike
from scipy import special

from aimmcal.errors import DataError
from aimmcal.result import Result
from aimmcal.transforms import Array

__all__ = [
    "GroupTest",
    "ResidualGroups",
    "holm_adjusted",
    "residual_group_test",
    "two_sided_p",
    "whitened_residuals",
]


@dataclass(frozen=True)
class GroupTest(Result):
    """The test of one group of residual rows.

    Attributes
    ----------
    grouping, group : str
        What the rows were grouped by (``"station"``, ``"time"``, …) and this group's label.
    n_rows : int
        Rows (coordinates) in the group.
    redundancy : float
        ``r_g``, the group's share of ``m − rank J`` (RG-2).
    statistic : float
        ``T_g`` (RG-1).
    variance_factor : float
        ``T_g / r_g`` (nan when ``r_g`` is 0).
    scale, dof : float
        ``a`` and ``ν`` of the approximation ``T_g ≈ a χ²(ν)``.
    p_value : float
        Two-sided p-value of ``T_g`` alone.
    p_adjusted : float
        Holm-adjusted p-value over every group tested (the family).
    success : bool
        ``p_adjusted ≥ α`` (not rejected), or untested (``r_g`` 0).
    offset : tuple of float
        For an offset test (grouping ``"<name> offset"``): the estimated common offset of the group
        per axis (units of the residuals); empty otherwise.
    status : str
        ``"consistent"``, ``"too_large"``, ``"too_small"`` (rejected, by the side of its variance
        factor), ``"offset"`` (an offset test rejected) or ``"untested"`` (property).
    message : str
        :attr:`line` (property).
    """

    grouping: str
    group: str
    n_rows: int
    redundancy: float
    statistic: float
    variance_factor: float
    scale: float
    dof: float
    p_value: float
    p_adjusted: float
    success: bool
    offset: tuple[float, ...] = ()

    def as_dict(self) -> dict:
        """The JSON row: ``grouping, group, n_rows, redundancy, variance_factor, p_value, p_adjusted, success``."""
        return {
            "grouping": self.grouping,
            "group": self.group,
            "n_rows": self.n_rows,
            "redundancy": self.redundancy,
            "variance_factor": self.variance_factor,
            "p_value": self.p_value,
            "p_adjusted": self.p_adjusted,
            "success": self.success,
            "offset_mm": list(self.offset) if self.offset else None,
        }

    @property
    def status(self) -> str:
        if not np.isfinite(self.p_adjusted):
            return "untested"
        if self.success:
            return "consistent"
        if self.offset:
            return "offset"
        return "too_large" if self.variance_factor > 1 else "too_small"

    @property
    def message(self) -> str:
        return self.line

    @property
    def line(self) -> str:
        """One line for a person."""
        if self.offset:
            d = ", ".join(f"{v:+.3f}" for v in self.offset)
            return (
                f"{self.grouping} {self.group}: common offset ({d}), χ²({self.dof:.0f}) = {self.statistic:.1f} "
                f"({self.n_rows} rows, p = {self.p_value:.2g}, Holm {self.p_adjusted:.2g})"
            )
        side = "too large" if self.variance_factor > 1 else "too small"
        return (
            f"{self.grouping} {self.group}: variance factor {self.variance_factor:.2f} ({side}; "
            f"{self.n_rows} rows, redundancy {self.redundancy:.1f}, p = {self.p_value:.2g}, Holm {self.p_adjusted:.2g})"
        )


@dataclass(frozen=True)
class ResidualGroups(Result):
    """Result of :func:`residual_group_test`.

    Attributes
    ----------
    groups : tuple of GroupTest
        Every group tested, grouping by grouping, groups in order of first appearance.
    statistic : float
        ``Σ_g T_g`` of one grouping (= the global χ²).
    dof : int
        ``m − rank J``.
    alpha : float
        Family-wise significance.
    correction : str
        ``"holm"``.
    notes : tuple of str
        Groupings not tested and why (one group only).
    success : bool
        No group rejected.
    status : str
        ``"consistent"`` or ``"groups_fail"``.
    message : str
    """

    groups: tuple[GroupTest, ...]
    statistic: float
    dof: int
    alpha: float
    success: bool
    status: str
    message: str
    correction: str = "holm"
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def failing(self) -> tuple[GroupTest, ...]:
        """The rejected groups, most significant first."""
        return tuple(sorted((g for g in self.groups if not g.success), key=lambda g: g.p_value))

    def as_list(self) -> list[dict]:
        """The JSON rows of every group (:meth:`GroupTest.as_dict`)."""
        return [g.as_dict() for g in self.groups]


# ----------------------------------------------------------------------------- equations


def whitened_residuals(J: ArrayLike, r: ArrayLike, covariance: ArrayLike) -> tuple[Array, Array]:
    """Whitened GLS residuals ``w = (I − H) L⁻¹ r`` and an orthonormal basis ``U`` of ``col(L⁻¹ J)``.

    ``C = L Lᵀ`` (Cholesky, lower); ``H = U Uᵀ``, so ``H_ii = Σ_k U_ik²``. The rank is decided as
    :func:`~aimmcal.identification.variance.variance_factor_test` decides it: after scaling the
    columns of ``A = L⁻¹ J`` to unit norm, singular values ``s`` with ``s² ≤ 10⁻¹² · p · s_max²``
    are dropped.

    Raises
    ------
    DataError
        Bad shapes, non-finite values, a covariance that is not positive definite.
    """
    w, U, _ = _whitened(J, r, covariance)
    return w, U


def _whitened(J: ArrayLike, r: ArrayLike, covariance: ArrayLike) -> tuple[Array, Array, Array]:
    """:func:`whitened_residuals` and the Cholesky factor ``L``."""
    Jm = np.asarray(J, dtype=float)
    rv = np.asarray(r, dtype=float)
    C = np.asarray(covariance, dtype=float)
    m = rv.shape[0] if rv.ndim == 1 else -1
    if Jm.ndim != 2 or rv.ndim != 1 or Jm.shape[0] != m or C.shape != (m, m):
        raise DataError(f"expected J (m, p), r (m,) and C (m, m), got {Jm.shape}, {rv.shape}, {C.shape}", source="residual_groups")
    if not (np.isfinite(Jm).all() and np.isfinite(rv).all() and np.isfinite(C).all()):
        raise DataError("J, r and C must be finite", source="residual_groups")
    try:
        L = np.linalg.cholesky(0.5 * (C + C.T))
    except np.linalg.LinAlgError:
        raise DataError("the covariance is not positive definite", source="residual_groups") from None
    A = sla.solve_triangular(L, Jm, lower=True, check_finite=False)
    z = sla.solve_triangular(L, rv, lower=True, check_finite=False)
    U = _column_basis(A)
    return z - U @ (U.T @ z), U, L


def _column_basis(A: Array) -> Array:
    """Orthonormal basis ``(m, k)`` of the column space of ``A`` (columns scaled to unit norm first)."""
    d = np.linalg.norm(A, axis=0)
    As = A[:, d > 0] / d[d > 0]
    if As.shape[1] == 0:
        return np.zeros((A.shape[0], 0))
    Uf, s, _ = np.linalg.svd(As, full_matrices=False)
    keep = s**2 > s[0] ** 2 * 1e-12 * max(As.shape[1], 1)
    return Uf[:, keep]


def _group_moments(U: Array, mask: Array) -> tuple[float, float]:
    """``tr P_g`` and ``tr P_g²`` of ``P_g = (I − U Uᵀ)_gg``: ``n − ‖U_g‖²`` and ``n − 2‖U_g‖² + ‖U_gᵀU_g‖²``."""
    Ug = U[mask]
    n = int(mask.sum())
    f2 = float(np.sum(Ug**2))
    G = Ug.T @ Ug
    return n - f2, n - 2.0 * f2 + float(np.sum(G**2))


def two_sided_p(statistic: float, scale: float, dof: float) -> float:
    """``2 min(F, 1 − F)`` of ``statistic / scale`` under χ²(``dof``) (non-integer ``dof`` allowed)."""
    x = max(statistic / scale, 0.0)
    return float(min(1.0, 2.0 * min(special.chdtr(dof, x), special.chdtrc(dof, x))))


def holm_adjusted(p: ArrayLike) -> Array:
    """Holm's step-down adjusted p-values: ``max_{j≤i} min(1, (n − j + 1) p_(j))`` in sorted order.

    >>> holm_adjusted([0.01, 0.04, 0.03]).round(3).tolist()
    [0.03, 0.06, 0.06]
    """
    pv = np.asarray(p, dtype=float)
    if pv.ndim != 1 or ((pv < 0) | (pv > 1)).any():
        raise DataError("p-values must be a (n,) array in [0, 1]", source="holm_adjusted")
    order = np.argsort(pv, kind="stable")
    adj = np.minimum(1.0, np.maximum.accumulate(pv[order] * (pv.size - np.arange(pv.size))))
    out = np.empty_like(adj)
    out[order] = adj
    return out


def _offset_columns(labels: dict[str, Array], offsets: tuple[str, ...], axes: Array) -> tuple[Array, list[tuple]]:
    """Indicator columns ``B (m, ·)`` of a common offset per group and axis, and per group
    ``(grouping, group, its columns)``, for the groupings named in ``offsets``."""
    ax = list(dict.fromkeys(axes.tolist()))
    cols, index = [], []
    for name in offsets:
        for g in dict.fromkeys(labels[name].tolist()):
            mask = labels[name] == g
            first = len(cols)
            cols += [(mask & (axes == a)).astype(float) for a in ax]
            index.append((name, g, np.arange(first, len(cols))))
    return np.stack(cols, axis=1), index


def _offset_tests(w: Array, U: Array, Bw: Array, index: list, labels: dict[str, Array]) -> list[tuple]:
    """Per group: the test of a common offset (upper tail of χ²(k), exact), with its estimate.

    ``Bt = (I − H) L⁻¹ B_g``; ``δ = Bt⁺ w`` (the offset's GLS estimate beside the parameters, units of
    ``r``); ``T = ‖Bt δ‖²`` is χ²(rank Bt) under the model (a projection inside the range of ``I − H``).
    """
    rows = []
    for name, g, cols in index:
        n = int((labels[name] == g).sum())
        Bt = Bw[:, cols] - U @ (U.T @ Bw[:, cols])
        # columns the parameters carry (left with rounding noise only) are not the group's own
        Bt[:, np.linalg.norm(Bt, axis=0) <= 1e-8 * np.linalg.norm(Bw[:, cols], axis=0)] = 0.0
        Q = _column_basis(Bt)
        k = Q.shape[1]
        if k == 0:  # the offset lies in the model's column space: not testable
            rows.append((f"{name} offset", g, n, 0.0, 0.0, 1.0, 0.0, float("nan"), ()))
            continue
        delta = np.linalg.lstsq(Bt, w, rcond=None)[0]
        T = float(np.sum((Q.T @ w) ** 2))
        rows.append((f"{name} offset", g, n, float(k), T, 1.0, float(k), float(special.chdtrc(k, T)), tuple(map(float, delta))))
    return rows


def _corrected(raw: list[tuple], alpha: float) -> tuple[GroupTest, ...]:
    """The :class:`GroupTest` of each raw test, Holm-adjusted over the tested ones (p finite)."""
    p = np.array([t[7] for t in raw])
    tested = np.isfinite(p)
    adj = np.full(p.size, np.nan)
    if tested.any():
        adj[tested] = holm_adjusted(p[tested])
    return tuple(
        GroupTest(
            g,
            lab,
            n,
            red,
            T,
            T / red if red > 0 else float("nan"),
            a,
            nu,
            float(pv),
            float(pa),
            bool(not np.isfinite(pa) or pa >= alpha),
            *rest,
        )
        for (g, lab, n, red, T, a, nu, pv, *rest), pa in zip(raw, adj, strict=True)
    )


# ----------------------------------------------------------------------------- public


def _check_groupings(groupings: Mapping[str, ArrayLike], m: int) -> dict[str, Array]:
    if not groupings:
        raise DataError("need at least one grouping", source="residual_group_test")
    out = {}
    for name, lab in groupings.items():
        a = np.asarray(lab).astype(str)
        if a.shape != (m,):
            raise DataError(f"grouping {name!r} has {a.shape} labels for {m} rows", source="residual_group_test")
        out[str(name)] = a
    return out


def _check_offsets(offsets: Sequence[str], labels: dict[str, Array], axes: ArrayLike | None, m: int) -> Array:
    """The axis label of each row (zeros: one offset per group), after checking ``offsets`` name groupings."""
    unknown = [n for n in offsets if n not in labels]
    if unknown:
        raise DataError(f"offsets {unknown} are not groupings ({list(labels)})", source="residual_group_test")
    ax = np.zeros(m, dtype=int) if axes is None else np.asarray(axes)
    if ax.shape != (m,):
        raise DataError(f"axes must be ({m},) labels, got {ax.shape}", source="residual_group_test")
    return ax


def _raw_tests(w: Array, U: Array, labels: dict[str, Array]) -> tuple[list[tuple], list[str]]:
    """Per group ``(grouping, group, n, r_g, T_g, a, ν, p)``; the groupings with one group, as notes."""
    rows, notes = [], []
    h = np.sum(U**2, axis=1)
    w2 = w**2
    for name, lab in labels.items():
        groups = list(dict.fromkeys(lab.tolist()))
        if len(groups) < 2:
            notes.append(f"{name}: every row in one group ({groups[0]!r}), not tested apart from the global test")
            continue
        for g in groups:
            mask = lab == g
            T = float(w2[mask].sum())
            red = float(mask.sum() - h[mask].sum())
            trP, trP2 = _group_moments(U, mask)
            if trP <= 1e-9 or trP2 <= 1e-12:
                rows.append((name, g, int(mask.sum()), red, T, 1.0, 0.0, float("nan")))
                continue
            a, nu = trP2 / trP, trP**2 / trP2
            rows.append((name, g, int(mask.sum()), red, T, a, nu, two_sided_p(T, a, nu)))
    return rows, notes


def residual_group_test(
    J: ArrayLike,
    r: ArrayLike,
    covariance: ArrayLike,
    groupings: Mapping[str, ArrayLike],
    *,
    alpha: float = 0.05,
    offsets: Sequence[str] = (),
    axes: ArrayLike | None = None,
) -> ResidualGroups:
    """Test the variance factor of each group of residual rows, Holm-corrected (module docs).

    Parameters
    ----------
    J : (m, p) array_like
        The fit's (unweighted) Jacobian at the solution.
    r : (m,) array_like
        Residuals (observed − model); the GLS step on ``J`` is taken out.
    covariance : (m, m) array_like
        The covariance the fit weighted with (after any re-weighting).
    groupings : mapping of str to (m,) labels
        Per grouping, the label of each row; a grouping with a single label is noted, not tested.
    alpha : float
        Family-wise significance in (0, 1).
    offsets : sequence of str
        Groupings whose groups are also tested for a common offset (per axis of ``axes``): the
        residuals of the group explained by one shift beside the parameters, ``T ~ χ²(k)`` exactly
        (upper tail; grouping ``"<name> offset"``, ``offset`` its estimate). Same family.
    axes : (m,) array_like, optional
        The coordinate each row holds (e.g. ``0, 1, 2`` for x, y, z); default one offset per group.

    Returns
    -------
    ResidualGroups

    Raises
    ------
    DataError
        Bad shapes, no grouping, ``alpha`` outside (0, 1), no redundancy, a covariance that is not
        positive definite.

    Examples
    --------
    Two groups, the second one's noise twice the stated:

    >>> rng = np.random.default_rng(3)
    >>> m = 400; J = rng.normal(size=(m, 3)); lab = np.repeat(["a", "b"], m // 2)
    >>> r = rng.normal(size=m) * np.where(lab == "a", 1.0, 2.0)
    >>> t = residual_group_test(J, r, np.eye(m), {"half": lab})
    >>> [(g.group, g.success) for g in t.groups]
    [('a', True), ('b', False)]
    """
    if not 0 < alpha < 1:
        raise DataError(f"alpha must be in (0, 1), got {alpha}", source="residual_group_test")
    w, U, L = _whitened(J, r, covariance)
    m = w.size
    labels = _check_groupings(groupings, m)
    dof = m - U.shape[1]
    if dof < 1:
        raise DataError(f"no redundancy: m = {m} rows, rank J = {U.shape[1]}", source="residual_group_test")
    raw, notes = _raw_tests(w, U, labels)
    if offsets:
        ax = _check_offsets(offsets, labels, axes, m)
        B, index = _offset_columns(labels, tuple(offsets), ax)
        raw += _offset_tests(w, U, sla.solve_triangular(L, B, lower=True, check_finite=False), index, labels)
    groups = _corrected(raw, alpha)
    fail = [t for t in groups if not t.success]
    return ResidualGroups(
        groups=groups,
        statistic=float(w @ w),
        dof=dof,
        alpha=alpha,
        success=not fail,
        status="consistent" if not fail else "groups_fail",
        message=_message(groups, fail, alpha),
        notes=tuple(notes),
    )


def _message(groups: tuple[GroupTest, ...], fail: list[GroupTest], alpha: float) -> str:
    if not fail:
        return f"every one of {len(groups)} residual groups consistent (Holm, α = {alpha:g})"
    return f"{len(fail)} of {len(groups)} residual groups fail (Holm, α = {alpha:g}): " + "; ".join(t.line for t in fail)
