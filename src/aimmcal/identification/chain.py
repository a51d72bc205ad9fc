"""Identification of a closed chain: two arms bolted flange to flange, no external measurement.

Every row of joint readings ``(q1, q2)`` (and the measured joint torques) closes the loop of
:mod:`aimmcal.kinematics.loop`; the fit minimises the loop errors ``r = [p_A − p_B, log(R_A R_Bᵀ)]``
(mm, rad) over both arms' parameters, the connector ``X``, the fixture ``Y`` and the joint compliances,
with the analytic Jacobian :func:`~aimmcal.kinematics.loop.loop_jacobian`.

**Weighting.** The two kinds of rows (mm, rad) are weighted by ``1/σ_p`` and ``1/σ_φ``, estimated from
the fit's own residuals (variance components: ``σ_k² = SSR_k / (m_k − p·m_k/m)``, three passes from
``σ_φ = σ_p / 400 mm``). The result's covariance is ``(JᵀWJ)⁻¹`` with these estimated σ.

**Identifiability** (:func:`analyze_loop_identifiability`). A loop of joint readings cannot see

* a **common scale**: multiplying every length — both arms' ``a``, ``d``, the connector's and the
  fixture's translations — by ``1 + ε`` multiplies the position gap by ``1 + ε`` and leaves every
  joint angle and orientation gap as it is (``J·v = r_p`` exactly for the scale direction ``v``). Nothing
  measures a length, so the fit would shrink the pair to shrink the gap. One length must be held; by
  default arm 1's longest link (``arm1.joint2.a`` for a UR arm), a length every robot file has. UR
  holds the fixture's translation instead; on robot pair 119 holding ``base2.y`` gives the same
  held-out loop error to 0.1 % (0.1763 against 0.1765 mm) with all lengths 0.1 % shorter — the
  absolute lengths of a loop calibration are only as good as the length held;
* the **reference frame**: arm 1's base is the reference; a rotation of arm 1 about its joint-1 axis
  or a shift along it (``arm1.joint1.theta``, ``arm1.joint1.d``) moves the whole loop, which the fixture
  ``base2.*`` follows exactly;
* the combinations every serial arm has (arm 2's ``joint1.theta``/``joint1.d`` against ``base2.rz``/
  ``base2.z``; the last joint against the connector; Hayati ``β`` of non-parallel joints) — found, as for
  open chains, as dependent columns of the scaled Jacobian, and fixed greedily in a keep order.

Each fixed parameter is reported with its reason, as :mod:`aimmcal.identification.identifiability`
does for an open chain. The analysis runs on the rows with arm 2's joints replaced by those that
close the *nominal* loop exactly (:func:`closed_rows`): the reference-frame freedoms keep the loop
error's norm but rotate its components when the loop is open, so on the real rows (36 mm open at
the nominal chain) they would pass for identifiable, and the fit then drifts along them (on robot
pair 119, with the fixture's translation held, into a pair whose links shrink to 0 mm).

**Prediction.** The predicted loop error on rows not used in the fit is ``E‖δp‖`` with
``δp ~ N(0, J_p Σ J_pᵀ + σ_p² I)`` — the parameter uncertainty propagated to the row plus the
noise level the fit itself shows.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares

from aimmcal._threads import one_blas_thread
from aimmcal.errors import DataError, IdentificationError
from aimmcal.identification.fit import _WEIGHT
from aimmcal.identification.identifiability import (
    RANK_TOL,
    FixedParameter,
    IdentifiabilityReport,
    _numerical_rank,
    scaled_columns,
)
from aimmcal.kinematics.loop import ClosedChain, check_chain_rows, close_loop_joints, loop_jacobian, loop_residuals
from aimmcal.result import Result
from aimmcal.transforms import Array

LOSSES = ("linear", "huber", "soft_l1", "cauchy")
#: Orientation rows weigh like this lever arm (mm per rad) in the identifiability analysis.
ORIENTATION_LEVER_MM = 1000.0
#: Starting ratio σ_p / σ_φ (mm per rad) of the variance-component passes.
START_RATIO_MM_PER_RAD = 400.0
VARIANCE_PASSES = 3

SCALE_REASON = (
    "common scale: a loop of joint readings measures no length — every length of both arms, the "
    "connector and the fixture multiplied by (1 + ε) multiplies the position gap by (1 + ε) and "
    "changes no angle; this length is held to fix the scale"
)


def _ro(a: ArrayLike | None) -> Array | None:
    if a is None:
        return None
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class ChainMeasurements:
    """Rows of a closed chain: both arms' joint readings and, optionally, their joint torques.

    Attributes
    ----------
    q1 : (N, n1) array
        Arm 1's joint readings (rad; mm for prismatic joints).
    q2 : (N, n2) array
        Arm 2's joint readings.
    tau1, tau2 : (N, n1), (N, n2) arrays or None
        Measured joint torques (N·m; N for prismatic joints); None when the data carry none.
    rows : (N,) int array
        Row numbers in the source file (1-based).
    source : str
    """

    q1: Array
    q2: Array
    tau1: Array | None = None
    tau2: Array | None = None
    rows: Array | None = None
    source: str = "chain"

    def __post_init__(self) -> None:
        q1 = np.asarray(self.q1, dtype=float)
        q2 = np.asarray(self.q2, dtype=float)
        if q1.ndim != 2 or q2.ndim != 2 or q1.shape[0] != q2.shape[0]:
            raise DataError(f"q1 {q1.shape} and q2 {q2.shape} must be (N, n1) and (N, n2) with the same N", source=self.source)
        for name, a, ref in (("tau1", self.tau1, q1), ("tau2", self.tau2, q2)):
            if a is not None and np.shape(a) != ref.shape:
                raise DataError(f"{name} has shape {np.shape(a)}, expected {ref.shape}", source=self.source)
        if (self.tau1 is None) != (self.tau2 is None):
            raise DataError("torques of one arm only", source=self.source)
        for name, a in (("q1", q1), ("q2", q2), ("tau1", self.tau1), ("tau2", self.tau2)):
            if a is not None and not np.isfinite(a).all():
                i = int(np.argmax(~np.isfinite(np.asarray(a)).all(axis=1)))
                row = i + 1 if self.rows is None else int(np.asarray(self.rows)[i])
                raise DataError(f"non-finite {name}", source=f"{self.source}:{row}")
        rows = np.arange(1, q1.shape[0] + 1) if self.rows is None else np.asarray(self.rows, dtype=int)
        object.__setattr__(self, "q1", _ro(q1))
        object.__setattr__(self, "q2", _ro(q2))
        object.__setattr__(self, "tau1", _ro(self.tau1))
        object.__setattr__(self, "tau2", _ro(self.tau2))
        rows = np.array(rows)
        rows.setflags(write=False)
        object.__setattr__(self, "rows", rows)

    def __len__(self) -> int:
        return self.q1.shape[0]

    @property
    def has_torques(self) -> bool:
        return self.tau1 is not None

    def subset(self, index: ArrayLike) -> ChainMeasurements:
        """The rows ``index`` (integer indices or a boolean mask)."""
        i = np.asarray(index)
        return ChainMeasurements(
            self.q1[i],
            self.q2[i],
            None if self.tau1 is None else self.tau1[i],
            None if self.tau2 is None else self.tau2[i],
            self.rows[i],
            self.source,
        )

    def check_for(self, chain: ClosedChain) -> None:
        n1, n2 = chain.n_joints
        if self.q1.shape[1] != n1 or self.q2.shape[1] != n2:
            raise DataError(f"rows have {self.q1.shape[1]} + {self.q2.shape[1]} joints, the arms {n1} + {n2}", source=self.source)


def residuals_of(chain: ClosedChain, data: ChainMeasurements, parameters: ArrayLike | None = None) -> Array:
    """Loop errors ``(N, 6)`` of the rows (mm, rad)."""
    data.check_for(chain)
    return loop_residuals(chain, data.q1, data.q2, data.tau1, data.tau2, parameters=parameters)


@dataclass(frozen=True)
class LoopErrors:
    """Statistics of the loop errors of a set of rows (position mm, orientation mrad)."""

    n_rows: int
    position_mean_mm: float
    position_std_mm: float
    position_max_mm: float
    orientation_mean_mrad: float
    orientation_std_mrad: float
    orientation_max_mrad: float

    def as_dict(self) -> dict[str, float | int]:
        return dict(self.__dict__)


def loop_error_statistics(residuals: ArrayLike) -> LoopErrors:
    """Mean, standard deviation (divisor N, as UR's result block) and maximum of ``‖r_p‖`` (mm) and
    ``‖r_φ‖`` (mrad) over rows ``(N, 6)`` (mm, rad)."""
    r = np.asarray(residuals, dtype=float).reshape(-1, 6)
    if r.shape[0] == 0:
        raise DataError("no rows to evaluate", source="loop errors")
    p = np.linalg.norm(r[:, :3], axis=1)
    o = 1e3 * np.linalg.norm(r[:, 3:], axis=1)
    return LoopErrors(
        int(r.shape[0]), float(p.mean()), float(p.std()), float(p.max()), float(o.mean()), float(o.std()), float(o.max())
    )


def loop_errors(chain: ClosedChain, data: ChainMeasurements) -> LoopErrors:
    """:func:`loop_error_statistics` of the chain's loop errors on ``data``."""
    return loop_error_statistics(residuals_of(chain, data))


# ---------------------------------------------------------------------------------------------- identifiability
def scale_direction(chain: ClosedChain, parameters: ArrayLike | None = None) -> Array:
    """Parameter step ``(p,)`` of a common scale ``d/dε`` (every length × (1 + ε)), at ``parameters``.

    Arm lengths step by their values; the connector's and fixture's corrections step so that the whole
    of ``X`` and ``Y``'s translations scale (``X = ΔX X0``: ``δt_ΔX = t_X``; ``Y = Y0 ΔY``:
    ``δt_ΔY = R_Y0ᵀ t_Y``). Angles and compliances do not step.
    """
    p = chain.parameters if parameters is None else np.asarray(parameters, dtype=float)
    v = np.zeros(chain.n_parameters)
    for i, n in enumerate(chain.parameter_names):
        if n.startswith(("arm1.joint", "arm2.joint")) and not chain.is_angular(n) and not chain.is_compliance(n):
            v[i] = p[i]
    v[chain.index(["connector.x", "connector.y", "connector.z"])] = chain.T_flange1_flange2(p)[:3, 3]
    tY = chain.T_base1_base2(p)[:3, 3]
    v[chain.index(["base2.x", "base2.y", "base2.z"])] = chain.Y0[:3, :3].T @ tY
    return v


def default_loop_keep_order(chain: ClosedChain) -> list[str]:
    """Keep order of the greedy choice: arm 2's then arm 1's joints (last joint first: d, a, alpha,
    theta, then beta), the connector, the fixture's rotations then translations, the compliances."""
    names = set(chain.parameter_names)
    order: list[str] = []
    betas: list[str] = []
    for arm in ("arm2", "arm1"):
        n = chain.n_joints[0 if arm == "arm1" else 1]
        for j in range(n, 0, -1):
            for key in ("d", "a", "alpha", "theta"):
                if f"{arm}.joint{j}.{key}" in names:
                    order.append(f"{arm}.joint{j}.{key}")
        for j in range(1, n + 1):
            if f"{arm}.joint{j}.beta" in names:
                betas.append(f"{arm}.joint{j}.beta")
    order += [f"connector.{a}" for a in ("x", "y", "z", "rx", "ry", "rz")]
    order += [f"base2.{a}" for a in ("rx", "ry", "rz", "x", "y", "z")]
    order += betas
    order += [n for n in chain.parameter_names if chain.is_compliance(n)]
    return order + [n for n in chain.parameter_names if n not in set(order)]


def _stacked(J: Array, orientation_lever_mm: float) -> Array:
    Jw = np.array(J, dtype=float)
    Jw[:, 3:] *= orientation_lever_mm
    return Jw.reshape(-1, J.shape[-1])


def _scale_reference(
    chain: ClosedChain,
    cand: list[str],
    A: Array,
    rs: Array,
    n_rows: int,
    scale_reference: str | None,
) -> str | None:
    """The length held to fix the common scale when the rows cannot observe it (None: observable).

    The common scale direction ``v`` (:func:`scale_direction`) is unobservable when ``J v`` equals
    the position rows of the loop error and 0 on the orientation rows, exactly.
    """
    idx = chain.index(cand)
    v = scale_direction(chain)
    Jv = A @ v
    target = rs.copy()
    target[np.tile(np.arange(6) >= 3, n_rows)] = 0.0
    scale_free = np.abs(v[idx]).max(initial=0.0) > 0 and (
        np.linalg.norm(Jv - target) <= 1e-6 * max(np.linalg.norm(A, axis=0).max() * np.linalg.norm(v), 1e-300)
    )
    if not scale_free:
        return None
    if scale_reference is not None:
        if scale_reference not in cand:
            raise DataError(f"scale reference {scale_reference!r} is not a candidate", source="chain")
        return scale_reference
    options = [n for n in cand if n.startswith("arm1.joint") and not chain.is_angular(n) and not chain.is_compliance(n)]
    if not options:
        options = [n for n in cand if not chain.is_angular(n) and not chain.is_compliance(n)]
    return max(options, key=lambda n: abs(v[chain.index(n)])) if options else None


def _loop_keep_ordered(chain: ClosedChain, cols: list[str], keep_order: Sequence[str] | None) -> list[str]:
    """The columns in keep order (:func:`default_loop_keep_order` by default; those not in it last)."""
    order = default_loop_keep_order(chain) if keep_order is None else list(keep_order)
    unknown = [n for n in order if n not in set(chain.parameter_names)]
    if unknown:
        raise DataError(f"unknown parameter {unknown[0]!r} in keep_order", source="chain")
    cpos = set(cols)
    return [n for n in order if n in cpos] + [n for n in cols if n not in set(order)]


def _loop_kept(
    R: Array, ordered: list[str], cpos: dict[str, int], zero: Array, rank: int, rank_tol: float
) -> tuple[list[str], list[str], list[FixedParameter]]:
    """Greedy choice in keep order: the kept columns, the dependent ones, the zero ones (fixed)."""
    basis = np.zeros((R.shape[0], 0))
    kept: list[str] = []
    pending: list[str] = []
    zeros: list[FixedParameter] = []
    for name in ordered:
        c = R[:, cpos[name]]
        if zero[cpos[name]]:
            zeros.append(FixedParameter(name, "zero column: no effect on the loop at these rows"))
            continue
        rr = c - basis @ (basis.T @ c)
        rr = rr - basis @ (basis.T @ rr)
        nr = np.linalg.norm(rr)
        if nr > np.sqrt(rank_tol) * 1e-3 and nr > rank_tol * 10 and len(kept) < rank:
            basis = np.column_stack([basis, rr / nr])
            kept.append(name)
        else:
            pending.append(name)
    return kept, pending, zeros


def _loop_dependencies(
    R: Array, norms: Array, cpos: dict[str, int], kept: list[str], pending: list[str]
) -> tuple[list[FixedParameter], list[tuple[str, ...]]]:
    """Each dependent column with the (up to five) kept ones it depends on, in physical units, and the groups."""
    fixed: list[FixedParameter] = []
    groups = []
    if not pending:
        return fixed, groups
    K = R[:, [cpos[n] for n in kept]]
    C, *_ = np.linalg.lstsq(K, R[:, [cpos[n] for n in pending]], rcond=None)
    for i, name in enumerate(pending):
        coef = C[:, i]
        phys = coef * norms[cpos[name]] / norms[[cpos[n] for n in kept]] if kept else coef
        strong = np.flatnonzero(np.abs(coef) > 1e-3 * max(np.abs(coef).max(initial=0), 1e-300))
        strong = strong[np.argsort(-np.abs(coef[strong]))][:5]
        dep = tuple((kept[k], float(phys[k])) for k in strong)
        text = ", ".join(f"{n} ({x:+.4g})" for n, x in dep)
        why = _reference_reason(name) + (f"linearly dependent on {text}" if dep else "dependent")
        fixed.append(FixedParameter(name, why, dep))
        groups.append((name, *(n for n, _ in dep)))
    return fixed, groups


def _loop_not_candidates(chain: ClosedChain, data: ChainMeasurements, cand: list[str]) -> list[FixedParameter]:
    out = []
    for name in chain.parameter_names:
        if name not in set(cand):
            why = (
                "joint compliance: the data carry no joint torques"
                if chain.is_compliance(name) and not data.has_torques
                else "not a candidate (fixed by the user)"
            )
            out.append(FixedParameter(name, why))
    return out


def _loop_zero_columns(chain: ClosedChain, cols: list[str], norms: Array, rank_tol: float) -> Array:
    """Columns below ``rank_tol`` of the largest of their kind (compliance or geometric)."""
    comp = np.array([chain.is_compliance(n) for n in cols])
    ref = np.where(comp, norms[comp].max(initial=0.0), norms[~comp].max(initial=0.0))
    return norms <= rank_tol * np.maximum(ref, 1e-300)


def analyze_loop_identifiability(
    chain: ClosedChain,
    data: ChainMeasurements,
    *,
    candidates: Sequence[str] | None = None,
    keep_order: Sequence[str] | None = None,
    scale_reference: str | None = None,
    rank_tol: float = RANK_TOL,
    orientation_lever_mm: float = ORIENTATION_LEVER_MM,
) -> IdentifiabilityReport:
    """Which loop parameters the rows can identify, which to fix, and why.

    Parameters
    ----------
    chain : ClosedChain
        Evaluated at its current parameters (the nominal chain).
    data : ChainMeasurements
    candidates : sequence of str, optional
        Parameters allowed to be estimated (default: every joint parameter of both arms, the connector,
        the fixture, and the compliances when the data carry torques).
    keep_order : sequence of str, optional
        Priority (default :func:`default_loop_keep_order`).
    scale_reference : str, optional
        The length held to fix the common scale (default: arm 1's length with the largest step in
        :func:`scale_direction`, i.e. its longest link). Only used when the scale is unobservable, which it always is for
        joint readings alone.
    rank_tol : float
    orientation_lever_mm : float
        Orientation rows (rad) weigh like this lever arm.

    Returns
    -------
    IdentifiabilityReport
        ``structural_rank`` is the rank on these rows (the loop has no generic pose set).
    """
    if not 0 < rank_tol < 1:
        raise DataError(f"rank_tol must be in (0, 1), got {rank_tol}", source="analyze_loop_identifiability")
    data.check_for(chain)
    cand = default_candidates(chain, data) if candidates is None else list(candidates)
    closed = closed_rows(chain, data)
    r, J = loop_jacobian(chain, closed.q1, closed.q2, closed.tau1, closed.tau2)
    A = _stacked(J, orientation_lever_mm)
    rs = _stacked(r[:, :, None], orientation_lever_mm)[:, 0]
    scale_fixed = _scale_reference(chain, cand, A, rs, len(closed), scale_reference)
    fixed = [] if scale_fixed is None else [FixedParameter(scale_fixed, SCALE_REASON)]
    cols = [n for n in cand if n != scale_fixed]
    Js, norms = scaled_columns(A[:, chain.index(cols)] if cols else np.zeros((A.shape[0], 0)))
    R = np.linalg.qr(Js, mode="r") if Js.shape[0] > Js.shape[1] else Js
    s, rank = _numerical_rank(R, rank_tol)
    zero = _loop_zero_columns(chain, cols, norms, rank_tol)
    cpos = {n: i for i, n in enumerate(cols)}
    kept, pending, zeros = _loop_kept(R, _loop_keep_ordered(chain, cols, keep_order), cpos, zero, rank, rank_tol)
    dependent, groups = _loop_dependencies(R, norms, cpos, kept, pending)
    fixed += zeros + dependent + _loop_not_candidates(chain, data, cand)
    free = tuple(n for n in chain.parameter_names if n in set(kept))
    sf = np.linalg.svd(R[:, [cpos[n] for n in free]], compute_uv=False) if free else np.array([1.0])
    cond = float(sf[0] / sf[-1]) if sf[-1] > 0 else float("inf")
    order_index = {n: i for i, n in enumerate(chain.parameter_names)}
    return IdentifiabilityReport(
        parameter_names=tuple(cand),
        singular_values=s,
        rank=rank,
        free=free,
        fixed=tuple(sorted(fixed, key=lambda f: order_index[f.name])),
        condition_number=cond,
        groups=tuple(groups),
        rank_tol=rank_tol,
        structural_rank=rank,
    )


def closed_rows(chain: ClosedChain, data: ChainMeasurements) -> ChainMeasurements:
    """The rows with arm 2's joints replaced by those that close ``chain``'s loop exactly (arm 1's kept).

    The identifiability is decided on these: the loop's gauge freedoms (a turn of the whole loop about
    arm 1's joint-1 axis or a shift along it, the same at arm 2's flange) leave the loop error's
    *norm* unchanged but rotate its components when the loop is open, so on rows that do not close
    (every real row at the nominal chain: ~36 mm) they would look identifiable. Rows the inverse
    kinematics cannot close are left out (DataError when none is left).
    """
    q2, ok = close_loop_joints(chain, data.q1, data.q2, data.tau1, data.tau2)
    if not ok.any():
        raise DataError(
            "the nominal chain cannot close the loop at any row (check the arms, the connector and the fixture)", source=data.source
        )
    closed = ChainMeasurements(data.q1, q2, data.tau1, data.tau2, data.rows, data.source)
    return closed if ok.all() else closed.subset(ok)


def _reference_reason(name: str) -> str:
    if name in ("arm1.joint1.theta", "arm1.joint1.d", "base2.z", "base2.rz"):
        return (
            "reference frame: arm 1's base is the loop's reference; a turn about arm 1's joint-1 axis or a "
            "shift along it moves the whole loop and the fixture follows it; "
        )
    if name.startswith("connector."):
        return "connector: the flange frames are each arm's last-joint frames, the connector absorbs their moves; "
    return ""


def default_candidates(chain: ClosedChain, data: ChainMeasurements) -> list[str]:
    """Every loop parameter, compliances only when the data carry torques."""
    return [n for n in chain.parameter_names if data.has_torques or not chain.is_compliance(n)]


# ---------------------------------------------------------------------------------------------- the fit
@dataclass(frozen=True, eq=False)
class ChainCalibrationResult(Result):
    """Frozen result of :func:`identify_chain`.

    Attributes
    ----------
    nominal, chain : ClosedChain
        The starting and the calibrated chain (fixed parameters keep their starting values).
    free : tuple of str
    estimate, std : (k,) arrays
        Estimated values and standard uncertainties (mm, rad, rad/(N·m)).
    covariance : (k, k) array
        ``(JᵀWJ)⁻¹`` with the estimated ``σ_p``, ``σ_φ``.
    residuals : (N, 6) array
        Loop errors of the fitted rows at the solution (mm, rad).
    sigma_position_mm, sigma_orientation_rad : float
        Estimated noise per component of the loop error.
    identifiability : IdentifiabilityReport
    rows_used : (N,) bool array
        False for rows a robust loss left out of the final pass.
    iterations : int
    success : bool
    status : str
    message : str
    """

    nominal: ClosedChain
    chain: ClosedChain
    free: tuple[str, ...]
    estimate: Array
    std: Array
    covariance: Array
    residuals: Array
    sigma_position_mm: float
    sigma_orientation_rad: float
    identifiability: IdentifiabilityReport
    rows_used: Array
    iterations: int
    success: bool
    status: str
    message: str

    @property
    def rank(self) -> int:
        return self.identifiability.rank

    @property
    def downweighted_rows(self) -> tuple[int, ...]:
        return tuple(int(i) for i in np.flatnonzero(~self.rows_used))

    def std_of(self, name: str) -> float:
        return float(self.std[self.free.index(name)]) if name in self.free else float("nan")

    def predicted_position_covariance(self, data: ChainMeasurements) -> Array:
        """``J_p Σ J_pᵀ`` ``(N, 3, 3)`` (mm²): the parameter uncertainty's share of each row's position gap."""
        _, J = loop_jacobian(self.chain, data.q1, data.q2, data.tau1, data.tau2)
        Jp = J[:, :3, self.chain.index(list(self.free))]
        return Jp @ self.covariance @ np.swapaxes(Jp, -1, -2)

    def predicted_loop_error_mm(
        self, data: ChainMeasurements, *, samples: int = 4000, seed: int = 0, include_noise: bool = True
    ) -> Array:
        """Expected position gap ``E‖δp‖`` (mm) per row of ``data``: ``δp ~ N(0, J_p Σ J_pᵀ + σ_p² I)``
        (without ``σ_p² I`` when ``include_noise`` is False). Fixed draws (local generator ``seed``)."""
        C = self.predicted_position_covariance(data)
        if include_noise:
            C = C + self.sigma_position_mm**2 * np.eye(3)
        w = np.clip(np.linalg.eigvalsh(C), 0.0, None)
        z2 = np.random.default_rng(seed).standard_normal((samples, 3)) ** 2
        return np.sqrt(np.einsum("nk,sk->ns", w, z2)).mean(axis=1)


def _variance_components(r: Array, k: int) -> tuple[float, float]:
    """``σ_p`` (mm), ``σ_φ`` (rad) from residuals ``(N, 6)`` with ``k`` parameters shared by row kind."""
    m = r.size
    out = []
    for part in (r[:, :3], r[:, 3:]):
        mk = part.size
        dof = max(mk - k * mk / m, 1.0)
        out.append(float(np.sqrt((part**2).sum() / dof)))
    return out[0], max(out[1], 1e-12)


@dataclass(frozen=True, eq=False)
class _LoopProblem:
    """One pass of :func:`identify_chain`: the loop errors ``(n, 6)`` of the rows ``use``, weighted by ``w6``.

    ``x`` are the values of the free parameters (columns ``idx``; the others at ``base``).
    """

    chain: ClosedChain
    q1: Array
    q2: Array
    t1: Array
    t2: Array
    idx: Array
    base: Array
    use: Array
    w6: Array

    @classmethod
    def build(cls, chain: ClosedChain, data: ChainMeasurements, names: tuple[str, ...]) -> _LoopProblem:
        q1, q2, t1, t2 = check_chain_rows(chain, data.q1, data.q2, data.tau1, data.tau2)
        idx = np.array(chain.index(list(names)), dtype=int)
        return cls(chain, q1, q2, t1, t2, idx, chain.parameters.copy(), np.ones(len(data), dtype=bool), np.ones(6))

    def params(self, x: Array) -> Array:
        p = self.base.copy()
        p[self.idx] = x
        return p

    def residuals(self, x: Array) -> Array:
        """Unweighted loop errors ``(n, 6)`` (mm, rad) of the rows in."""
        u = self.use
        return loop_residuals(self.chain, self.q1[u], self.q2[u], self.t1[u], self.t2[u], parameters=self.params(x))

    def fun(self, x: Array) -> Array:
        return (self.residuals(x) * self.w6).ravel()

    def jac(self, x: Array) -> Array:
        u = self.use
        _, J = loop_jacobian(self.chain, self.q1[u], self.q2[u], self.t1[u], self.t2[u], parameters=self.params(x))
        return (J[:, :, self.idx] * self.w6[:, None]).reshape(-1, len(self.idx))


def _least_squares(problem: _LoopProblem, x: Array, max_nfev: int, **robust):
    """:func:`scipy.optimize.least_squares` (trust-region reflective, tolerances 1e-12) of ``problem`` from ``x``."""
    return least_squares(
        problem.fun,
        x,
        jac=problem.jac,
        x_scale="jac",
        method="trf",
        max_nfev=max_nfev,
        ftol=1e-12,
        xtol=1e-12,
        gtol=1e-12,
        **robust,
    )


def _noise_weights(problem: _LoopProblem, x: Array) -> tuple[float, float, Array]:
    """``σ_p``, ``σ_φ`` of the residuals at ``x`` and the row weights ``(1, 1, 1, σ_p/σ_φ × 3)`` they give."""
    sig_p, sig_o = _variance_components(problem.residuals(x), len(problem.idx))
    return sig_p, sig_o, np.array([1.0] * 3 + [sig_p / sig_o] * 3)


def _loop_free(
    chain: ClosedChain,
    data: ChainMeasurements,
    free: Sequence[str] | None,
    candidates: Sequence[str] | None,
    rank_tol: float,
    scale_reference: str | None,
) -> tuple[IdentifiabilityReport, tuple[str, ...]]:
    """The identifiability report and the parameters to estimate (checked against the rows)."""
    report = analyze_loop_identifiability(
        chain, data, candidates=candidates if free is None else free, rank_tol=rank_tol, scale_reference=scale_reference
    )
    names = report.free if free is None else tuple(n for n in chain.parameter_names if n in set(free))
    if free is not None and report.rank < len(names):
        lost = [f.name for f in report.fixed if f.name in set(names)]
        raise IdentificationError(
            f"{data.source}: the rows determine only {report.rank} of the {len(names)} "
            f"requested loop parameters; {', '.join(lost)} cannot be separated"
        )
    k = len(names)
    if 6 * len(data) < k:
        raise IdentificationError(
            f"{data.source}: {len(data)} rows give {6 * len(data)} equations for {k} "
            f"identifiable loop parameters; need at least {int(np.ceil(k / 6))} rows"
        )
    return report, names


def _robust_loop_pass(problem: _LoopProblem, x: Array, loss: str, f_scale_sigma: float, max_nfev: int, source: str):
    """Robust pass, then a plain pass on the rows whose robust weight is >= 0.5 in every component.

    Returns the inliers' problem, its solution and the evaluations of both passes.
    """
    rob = _least_squares(problem, x, max_nfev, loss=loss, f_scale=f_scale_sigma)
    z = (rob.fun.reshape(-1, 6) / f_scale_sigma) ** 2
    wt = _WEIGHT[loss](z).min(axis=1)
    keep = np.flatnonzero(problem.use)[wt >= 0.5]
    use = np.zeros(len(problem.use), dtype=bool)
    use[keep] = True
    if 6 * int(use.sum()) < len(problem.idx):
        raise IdentificationError(f"{source}: the robust loss left {int(use.sum())} rows, too few")
    inliers = replace(problem, use=use)
    sol = _least_squares(inliers, rob.x, max_nfev)
    return inliers, sol, rob.nfev + sol.nfev


def _loop_covariance(problem: _LoopProblem, x: Array) -> Array:
    """``(JᵀWJ)⁻¹`` of the weighted Jacobian at ``x`` (SVD of the column-scaled matrix)."""
    Jw = problem.jac(x)
    norms = np.linalg.norm(Jw, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    U, s, Vt = np.linalg.svd(Jw / norms, full_matrices=False)
    return ((Vt.T / s**2) @ Vt) / np.outer(norms, norms)


@one_blas_thread
def identify_chain(
    chain: ClosedChain,
    data: ChainMeasurements,
    *,
    free: Sequence[str] | None = None,
    candidates: Sequence[str] | None = None,
    loss: str = "linear",
    f_scale_sigma: float = 3.0,
    max_nfev: int = 100,
    rank_tol: float = RANK_TOL,
    scale_reference: str | None = None,
) -> ChainCalibrationResult:
    """Fit the identifiable loop parameters to the rows (trust-region reflective, analytic Jacobian).

    Parameters
    ----------
    chain : ClosedChain
        Starting chain (nominal arms, connector and fixture); fixed parameters keep its values.
    data : ChainMeasurements
    free : sequence of str, optional
        Parameters to estimate; default chosen by :func:`analyze_loop_identifiability`.
    candidates : sequence of str, optional
        Restrict the automatic choice.
    loss : {"linear", "huber", "soft_l1", "cauchy"}
        Robust loss (scipy ``least_squares``) on the weighted residuals with ``f_scale = f_scale_sigma``
        (the weights make them unit-variance); rows whose robust weight falls below 0.5 in any
        component are left out of a final plain pass and of the covariance.
    max_nfev : int
        Function evaluations per pass.
    rank_tol : float
    scale_reference : str, optional
        The length held for the common scale (see :func:`analyze_loop_identifiability`).

    Returns
    -------
    ChainCalibrationResult

    Raises
    ------
    IdentificationError
        An unknown loss, too few rows, or requested parameters the rows cannot separate.
    """
    data.check_for(chain)
    if loss not in LOSSES:
        raise IdentificationError(f"unknown loss {loss!r} (expected one of {LOSSES})")
    report, names = _loop_free(chain, data, free, candidates, rank_tol, scale_reference)
    problem = _LoopProblem.build(chain, data, names)
    x, nfev = problem.base[problem.idx], 0
    weights = np.array([1.0, 1.0, 1.0, START_RATIO_MM_PER_RAD, START_RATIO_MM_PER_RAD, START_RATIO_MM_PER_RAD])
    sig_p = 1.0
    for _ in range(VARIANCE_PASSES):  # re-weighted by the variance components of the last pass
        problem = replace(problem, w6=weights / sig_p)
        sol = _least_squares(problem, x, max_nfev)
        x, nfev = sol.x, nfev + sol.nfev
        sig_p, sig_o, weights = _noise_weights(problem, x)
    if loss != "linear":
        problem, sol, n = _robust_loop_pass(replace(problem, w6=weights / sig_p), x, loss, f_scale_sigma, max_nfev, data.source)
        x, nfev = sol.x, nfev + n
        sig_p, sig_o, weights = _noise_weights(problem, x)
    problem = replace(problem, w6=weights / sig_p)
    cov = _loop_covariance(problem, x)
    calibrated = chain.with_parameters(problem.params(x))
    return ChainCalibrationResult(
        nominal=chain,
        chain=calibrated,
        free=names,
        estimate=x.copy(),
        std=np.sqrt(np.diag(cov)),
        covariance=cov,
        residuals=residuals_of(calibrated, data),
        sigma_position_mm=sig_p,
        sigma_orientation_rad=sig_o,
        identifiability=report,
        rows_used=problem.use,
        iterations=nfev,
        success=bool(sol.status > 0),
        status="converged" if sol.status > 0 else "not_converged",
        message=str(sol.message),
    )
