"""Identifiability of the kinematic parameters from a given set of configurations.

The identification Jacobian (eqs. 11–13), with each column scaled to unit norm (so that
millimetre and radian parameters compare), tells which parameters the measurements can
determine:

* a **zero column** is a parameter with no effect on the measured quantity (the paper's
  Δθ6 for a tool point on the joint-6 axis);
* **dependent columns** are combinations that move the TCP identically (for position data
  on the KR500: ``base.rz ~ joint1.theta``, ``base.z ~ joint1.d``, ``joint2.d ~ joint3.d`` for
  the parallel axes 2–3, the last link against the tool point, and each Hayati β on a
  non-parallel joint).

The numerical rank is the number of scaled singular values above ``rank_tol · s_max``.
Which parameters to fix is chosen greedily in a fixed **keep order**; a parameter is kept
when its scaled column adds a direction of length above ``rank_tol`` to the span of those
already kept, otherwise it is fixed at its current value. The default keep order is

1. the tool (``tool.x, tool.y, tool.z`` [, rotations]): the quantity the user specifies;
2. the arm's ``d, a, alpha, theta`` from the last joint to the first (the arm's own
   parameters carry over when the platform moves);
3. ``beta`` of joints whose next axis is nominally parallel (|sin α| < 0.1, Hayati's case);
4. the base (``base.x … base.rz``; re-estimated at every workstation anyway);
5. the remaining ``beta`` (redundant for non-parallel axes);
6. ``d`` of the joints whose next axis is near-parallel (Hayati's redundant ``d``, see below);
7. joint compliances ``jointJ.c`` (only when asked for: they are not default candidates),
   so a compliance that the data cannot separate from the geometry is the one fixed;
8. transmission harmonics ``jointJ.sinH``/``jointJ.cosH`` (only when asked for), last for the
   same reason: a harmonic that moves the TCP as a geometric parameter does (``cos`` of a joint
   that hardly turns against its ``theta``) is fixed, the geometry kept.

**Near-parallel axes.** When axis j+1 is within :data:`PARALLEL_SIN` (sin of the angle
between the axes) of axis j (a revolute Hayati joint j followed by a joint, e.g. a UR's
joints 2–3–4 or the KR500's 2–3), ``jointj.d`` only slides the common normal along
parallel axes: exactly redundant for exactly parallel axes, and, for a tilt ε, a column
that differs from ``joint(j+1).d``'s by O(ε) — barely independent, so a greedy choice on
the model as given keeps it and the fit or design becomes ill-conditioned (a calibrated
UR10e with ε ≈ 6e-3 rad had a condition number of 1e7–4e8 with ``d`` free). The choice
is therefore made on the **design** of the arm (:func:`parallel_design`: such axes made
exactly parallel, ``α_j`` and ``β_j`` rounded to the nearest multiple of π), where ``d``
is exactly dependent and ``β_j`` is kept — the same set whatever the small tilt, and the
same as for the nominal arm. The reported condition number is that of the chosen
parameters at the model as given.

Target points ``tool[ID].*`` (several measured points on the flange) come first, with the tool.

So on the KR500 with positions only, the tool point absorbs the whole last link (joint 6's
θ, d, a, α, β move a tool *point* exactly as a change of the point does), ``base.z`` yields
to ``joint1.d``, ``base.rz`` to ``joint1.theta`` and ``joint2.d`` to ``joint3.d``: 27 of 39
parameters are identifiable. (The paper fixes only wdz, d2, θ6 and edz and estimates a6,
α6, d6 beside the tool point, which explains its poorly recovered a6, α6 and d6 in Table 3.) The reason
for every fixed parameter is reported with the kept parameters its column depends on.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.errors import DataError
from aimmcal.kinematics.fk import identification_jacobian
from aimmcal.kinematics.model import KinematicModel
from aimmcal.result import Result
from aimmcal.transforms import Array

#: Default relative threshold on scaled singular values / new directions.
RANK_TOL = 1e-7
#: A kept column must first add a direction at least this long (scaled units): a parameter that
#: only a tiny non-nominal angle separates from the kept ones (``joint2.d`` against ``joint3.d``
#: when a calibrated ``joint2.beta`` makes axes 2 and 3 slightly non-parallel) is kept only after
#: every well-determined one, so the rank is filled with well-determined parameters.
PRACTICAL_TOL = 1e-2
#: Configurations per block of the Jacobian's QR factorisation.
R_BLOCK = 4096
#: Two consecutive joint axes are near-parallel when the sine of their angle is below this.
PARALLEL_SIN = 0.1


@dataclass(frozen=True)
class FixedParameter:
    """A parameter left at its current value, and why."""

    name: str
    reason: str
    depends_on: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True, eq=False)
class IdentifiabilityReport(Result):
    """Result of :func:`analyze_identifiability`.

    Attributes
    ----------
    parameter_names : tuple of str
        All parameters considered (candidates).
    singular_values : (p,) array
        Singular values of the column-scaled Jacobian of all candidates, descending.
    rank : int
        Numerical rank of the candidates' scaled Jacobian.
    free : tuple of str
        Parameters to estimate (``len(free) == rank``), in model order.
    fixed : tuple of FixedParameter
        The others, each with its reason.
    condition_number : float
        Of the free parameters' scaled Jacobian.
    groups : tuple of tuple of str
        Sets of mutually dependent parameters (each fixed one with what it depends on).
    rank_tol : float
    structural_rank : int
        Rank with a generic, rich set of configurations (64 drawn uniformly within the joint
        limits by a fixed local generator): what the model could identify from ideal data.
    success, status, message : bool, str, str
        Properties: always True; ``"full_rank"`` or ``"rank_deficient"``; the rank in words.
    """

    parameter_names: tuple[str, ...]
    singular_values: Array
    rank: int
    free: tuple[str, ...]
    fixed: tuple[FixedParameter, ...]
    condition_number: float
    groups: tuple[tuple[str, ...], ...]
    rank_tol: float
    structural_rank: int = -1

    @property
    def success(self) -> bool:
        """The analysis always gives a choice of free parameters (rank deficiency is a status)."""
        return True

    @property
    def status(self) -> str:
        """``"full_rank"`` (every candidate is free) or ``"rank_deficient"``."""
        return "full_rank" if not self.fixed else "rank_deficient"

    @property
    def message(self) -> str:
        return f"{self.rank} of {len(self.parameter_names)} parameters identifiable (condition number {self.condition_number:.3g})"

    @property
    def limited_by_configurations(self) -> int:
        """How many structurally identifiable parameters these configurations fail to determine."""
        return max(self.structural_rank - self.rank, 0) if self.structural_rank >= 0 else 0

    @property
    def fixed_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fixed)

    def reason(self, name: str) -> str:
        """Why ``name`` is fixed ('' if it is free)."""
        for f in self.fixed:
            if f.name == name:
                return f.reason
        return ""


def near_parallel_joints(model: KinematicModel) -> tuple[int, ...]:
    """Revolute Hayati joints j (1-based) whose next joint's axis is near-parallel to theirs.

    Axis j+1 in joint j's frame is ``Rx(α_j) Ry(β_j) e_z``, at an angle φ to axis j with
    ``cos φ = cos α_j cos β_j``; near-parallel means ``|sin φ| < PARALLEL_SIN``. The last
    joint is never listed (the flange is not a joint axis).

    Examples
    --------
    >>> from aimmcal.kinematics.presets import universal_robot
    >>> near_parallel_joints(universal_robot("ur10e"))
    (2, 3)
    """
    names = set(model.parameter_names)
    out = []
    for j in range(1, model.n_joints):
        if model.conventions[j - 1] != "hayati" or model.joint_types[j - 1] != "revolute" or f"joint{j}.beta" not in names:
            continue
        c = np.cos(model[f"joint{j}.alpha"]) * np.cos(model[f"joint{j}.beta"])
        if np.sqrt(max(1.0 - c * c, 0.0)) < PARALLEL_SIN:
            out.append(j)
    return tuple(out)


def parallel_design(model: KinematicModel) -> KinematicModel:
    """``model`` with its near-parallel consecutive axes made exactly parallel (the arm's design).

    For every joint of :func:`near_parallel_joints`, ``α_j`` and ``β_j`` are rounded to the
    nearest multiple of π; everything else is unchanged. Returns ``model`` itself when
    nothing changes (a nominal arm).
    """
    new = {}
    for j in near_parallel_joints(model):
        for key in ("alpha", "beta"):
            v = model[f"joint{j}.{key}"]
            r = float(np.pi * np.round(v / np.pi))
            if r != v:
                new[f"joint{j}.{key}"] = r
    return model.with_parameters(new) if new else model


def default_keep_order(model: KinematicModel) -> list[str]:
    """The documented keep order of the module docstring, as parameter names."""
    names = set(model.parameter_names)
    parallel = set(near_parallel_joints(model))
    arm: list[str] = []
    parallel_beta: list[str] = []
    other_beta: list[str] = []
    parallel_d: list[str] = []
    for j in range(model.n_joints, 0, -1):
        for key in ("d", "a", "alpha", "theta"):
            if f"joint{j}.{key}" in names:
                (parallel_d if key == "d" and j in parallel else arm).append(f"joint{j}.{key}")
    for j in range(1, model.n_joints + 1):
        nb = f"joint{j}.beta"
        if nb in names:
            alpha = model[f"joint{j}.alpha"] if f"joint{j}.alpha" in names else np.pi / 2
            (parallel_beta if abs(np.sin(alpha)) < 0.1 else other_beta).append(nb)
    order = (
        list(model.target_parameter_names)
        + list(model.tool_parameter_names)
        + arm
        + parallel_beta
        + list(model.base_parameter_names)
        + other_beta
        + parallel_d
    )
    rest = [n for n in model.parameter_names if n not in set(order)]
    return order + rest


def structural_rank(
    model: KinematicModel,
    *,
    kind: str = "position",
    candidates: Sequence[str] | None = None,
    rank_tol: float = RANK_TOL,
    n: int = 64,
    targets: ArrayLike | None = None,
) -> int:
    """Rank of the scaled Jacobian over ``n`` generic configurations (fixed local seed 0).

    64 configurations give 192 position rows, several times the ~30 parameters of a 6-axis arm.
    ``targets``: the target codes measured (each configuration measures them in turn); default
    the TCP alone.
    """
    lim = model.joint_limits
    q = np.random.default_rng(0).uniform(lim[:, 0], lim[:, 1], size=(n, model.n_joints))
    target = None
    if targets is not None:
        codes = np.unique(np.asarray(targets, dtype=int))
        target = codes[np.arange(n) % codes.size]
    J = identification_jacobian(model, q, kind=kind, target=target)
    if kind == "pose":
        J = np.concatenate([J[:, :3], 1000.0 * J[:, 3:]], axis=1)
    J = J.reshape(-1, model.n_parameters)
    if candidates is not None:
        J = J[:, model.index(list(candidates))]
    names = list(model.parameter_names) if candidates is None else list(candidates)
    Js, norms = scaled_columns(J)
    Js[:, zero_columns(model, names, norms, rank_tol)] = 0.0
    s = np.linalg.svd(Js, compute_uv=False)
    return int((s > rank_tol * s[0]).sum()) if s.size and s[0] > 0 else 0


def zero_columns(model: KinematicModel, names: Sequence[str], norms: Array, rank_tol: float = RANK_TOL) -> Array:
    """Mask ``(p,)`` of the columns ``names`` whose norm is below ``rank_tol`` times the largest of their unit.

    Compliance columns are mm per rad/(N·m), ~1e7 times the geometric ones, so each kind is
    judged against its own largest column. Such a column is numerically zero: scaled to unit
    norm it would be rounding noise counted as a direction (e.g. ``joint6.theta`` when the TCP
    lies 1e-13 mm off the joint-6 axis).
    """
    unit = np.array([1 if model.is_compliance(n) else 2 if model.is_payload(n) else 0 for n in names], dtype=int)
    ref = np.array([norms[unit == u].max(initial=0.0) for u in range(3)])[unit]
    return norms <= rank_tol * np.maximum(ref, 1e-300)


def scaled_columns(J: Array) -> tuple[Array, Array]:
    """Columns of ``J`` ``(m, p)`` scaled to unit norm; returns ``(J_scaled, norms)`` (zero columns stay 0)."""
    norms = np.linalg.norm(J, axis=0)
    safe = np.where(norms > 0, norms, 1.0)
    return J / safe, norms


def _numerical_rank(Js: Array, rank_tol: float) -> tuple[Array, int]:
    """Singular values (descending) of the scaled Jacobian and its rank at ``rank_tol`` of the largest."""
    s = np.linalg.svd(Js, compute_uv=False)
    smax = s[0] if s.size and s[0] > 0 else 1.0
    return s, int((s > rank_tol * smax).sum())


def _keep_ordered(model: KinematicModel, cand: list[str], keep_order: Sequence[str] | None) -> tuple[dict[str, int], list[str]]:
    """The candidates' column positions and the candidates in keep order (those not in it last)."""
    order = default_keep_order(model) if keep_order is None else list(keep_order)
    unknown = [n for n in order if n not in set(model.parameter_names)]
    if unknown:
        raise DataError(f"unknown parameter {unknown[0]!r} in keep_order", source=model.name)
    pos = {n: i for i, n in enumerate(cand)}
    return pos, [n for n in order if n in pos] + [n for n in cand if n not in set(order)]


def _kept_columns(Js: Array, ordered: list[str], pos: dict[str, int], zero: Array, rank: int, rank_tol: float) -> list[str]:
    """Greedy choice in keep order of ``rank`` columns that each add a new direction.

    Two passes: the well-determined columns (a new direction >= :data:`PRACTICAL_TOL`), then the
    weak ones up to the numerical rank (Gram–Schmidt, twice, against the kept ones).
    """
    basis = np.zeros((Js.shape[0], 0))
    kept: list[str] = []
    for tol in (PRACTICAL_TOL, max(np.sqrt(rank_tol) * 1e-3, rank_tol * 10)):
        for name in ordered:
            if zero[pos[name]] or name in kept:
                continue
            c = Js[:, pos[name]]
            r = c - basis @ (basis.T @ c)
            r = r - basis @ (basis.T @ r)
            nr = np.linalg.norm(r)
            if nr > tol and len(kept) < rank:
                basis = np.column_stack([basis, r / nr])
                kept.append(name)
    return kept


def _dependency(name: str, coef: Array, norms: Array, pos: dict[str, int], kept: list[str], hayati_d: dict[str, str]):
    """The :class:`FixedParameter` of a dependent column with least-squares coefficients ``coef`` on the kept ones.

    The coefficients in physical units: ``d(name)`` moves the TCP like ``Σ coef_k d(kept_k)``; the
    (up to) five largest are named.
    """
    phys = coef * norms[pos[name]] / norms[[pos[n] for n in kept]] if kept else coef
    strong = np.flatnonzero(np.abs(coef) > 1e-3 * max(np.abs(coef).max(initial=0), 1e-300))
    strong = strong[np.argsort(-np.abs(coef[strong]))][:5]
    dep = tuple((kept[k], float(phys[k])) for k in strong)
    text = ", ".join(f"{n} ({v:+.4g})" for n, v in dep)
    why = f"linearly dependent on {text}" if dep else "dependent"
    if name in hayati_d:
        why = f"{hayati_d[name]}; {why}"
    return FixedParameter(name, why, dep)


def _explained(
    model: KinematicModel, Js: Array, norms: Array, pos: dict[str, int], kept: list[str], fixed: list[FixedParameter]
) -> tuple[list[FixedParameter], list[tuple[str, ...]]]:
    """Each fixed column with its reason (dependencies on the kept ones for those without one), and the groups."""
    K = Js[:, [pos[n] for n in kept]]
    hayati_d = {
        f"joint{j}.d": f"axes {j} and {j + 1} are (near-)parallel: joint{j}.beta takes its place (Hayati)"
        for j in near_parallel_joints(model)
    }
    pending = [f.name for f in fixed if not f.reason]
    coefs = {}
    if kept and pending:
        # one least-squares solve for all dependent columns at once
        C, *_ = np.linalg.lstsq(K, Js[:, [pos[n] for n in pending]], rcond=None)
        coefs = {n: C[:, i] for i, n in enumerate(pending)}
    explained: list[FixedParameter] = []
    groups = []
    for f in fixed:
        if f.reason:
            explained.append(f)
            continue
        d = _dependency(f.name, coefs.get(f.name, np.zeros(0)), norms, pos, kept, hayati_d)
        explained.append(d)
        groups.append((f.name, *(n for n, _ in d.depends_on)))
    return explained, groups


def _not_candidates(model: KinematicModel, pos: dict[str, int]) -> list[FixedParameter]:
    """The parameters outside the candidates, each with why."""
    out = []
    for name in model.parameter_names:
        if name not in pos:
            why = (
                "joint compliance: not asked for (--compliance)"
                if model.is_compliance(name)
                else "payload centre of mass: not asked for (--payload)"
                if model.is_payload(name)
                else "transmission harmonic: not asked for"
                if model.is_transmission(name)
                else "not a candidate (fixed by the user)"
            )
            out.append(FixedParameter(name, why))
    return out


def _free_condition(
    model: KinematicModel, design: KinematicModel, Js: Array, pos: dict[str, int], free: tuple[str, ...], qf, cf, kind: str
) -> float:
    """Condition number of the free parameters' scaled Jacobian: at the model as given (what will be estimated)."""
    if free and design is not model:
        Jf, _ = scaled_columns(_jacobian_r(model, qf, cf, model.index(list(free)), kind))
    else:
        Jf = Js[:, [pos[n] for n in free]]
    sf = np.linalg.svd(Jf, compute_uv=False) if free else np.array([1.0])
    return float(sf[0] / sf[-1]) if sf[-1] > 0 else float("inf")


def analyze_identifiability(
    model: KinematicModel,
    q: ArrayLike,
    *,
    kind: str = "position",
    candidates: Sequence[str] | None = None,
    keep_order: Sequence[str] | None = None,
    rank_tol: float = RANK_TOL,
    target: ArrayLike | None = None,
) -> IdentifiabilityReport:
    """Which parameters the configurations ``q`` can identify, and which to fix.

    Parameters
    ----------
    model : KinematicModel
        Evaluated at its current parameters (usually the nominal or initial model).
    q : (N, n_joints) array_like
        Measurement configurations.
    kind : {"position", "pose"}
        Measured quantity.
    candidates : sequence of str, optional
        Parameters allowed to be estimated (default all but the joint compliances ``jointJ.c``);
        others are fixed as "not a candidate".
    keep_order : sequence of str, optional
        Priority for keeping parameters (default :func:`default_keep_order`).
    rank_tol : float
        Relative threshold (see module docs).
    target : (N,) array_like of str or int, optional
        Target measured at each configuration (models with targets).

    Returns
    -------
    IdentifiabilityReport
    """
    if not 0 < rank_tol < 1:
        raise DataError(f"rank_tol must be in (0, 1), got {rank_tol}", source="analyze_identifiability")
    cand = list(model.geometric_parameter_names) if candidates is None else list(candidates)
    idx = model.index(cand)
    codes = None if target is None else model.target_codes(target)
    qf = np.asarray(q, dtype=float).reshape(-1, model.n_joints)
    cf = None if codes is None else np.broadcast_to(codes, np.asarray(q).shape[:-1]).reshape(-1)
    # the choice is made on the arm's design: near-parallel axes exactly parallel (module docs)
    design = parallel_design(model)
    Js, norms = scaled_columns(_jacobian_r(design, qf, cf, idx, kind))
    zero = zero_columns(model, cand, norms, rank_tol)
    Js[:, zero] = 0.0  # numerically zero: no direction to count
    s, rank = _numerical_rank(Js, rank_tol)
    pos, ordered = _keep_ordered(model, cand, keep_order)
    kept = _kept_columns(Js, ordered, pos, zero, rank, rank_tol)
    fixed = [
        FixedParameter(n, "zero column: no effect on the measured TCP at these configurations") for n in ordered if zero[pos[n]]
    ]
    fixed.extend(FixedParameter(name, "", ()) for name in ordered if not zero[pos[name]] and name not in kept)
    explained, groups = _explained(model, Js, norms, pos, kept, fixed)
    explained += _not_candidates(model, pos)
    free = tuple(n for n in model.parameter_names if n in set(kept))
    order_index = {n: i for i, n in enumerate(model.parameter_names)}
    return IdentifiabilityReport(
        parameter_names=tuple(cand),
        singular_values=s,
        rank=rank,
        free=free,
        fixed=tuple(sorted(explained, key=lambda f: order_index[f.name])),
        condition_number=_free_condition(model, design, Js, pos, free, qf, cf, kind),
        groups=tuple(groups),
        rank_tol=rank_tol,
        structural_rank=structural_rank(design, kind=kind, candidates=cand, rank_tol=rank_tol, targets=codes),
    )


def _jacobian_r(model: KinematicModel, qf: Array, cf: Array | None, idx: Sequence[int], kind: str) -> Array:
    """R factor ``(p, p)`` of the identification Jacobian's columns ``idx`` over the configurations ``qf``.

    J = Q R: R has the same singular values, column norms and column dependencies as J and makes
    the analysis independent of the number of measurements. It is built block by block (R of
    [R_previous; J_block]), so J is never held whole; scaling R's columns scales J's.
    """
    idx = list(idx)
    R = np.zeros((0, len(idx)))
    for i in range(0, qf.shape[0], R_BLOCK):
        J = identification_jacobian(
            model, qf[i : i + R_BLOCK], kind=kind, columns=idx, target=None if cf is None else cf[i : i + R_BLOCK]
        )
        if kind == "pose":
            # orientation rows (rad) weighted like 1 m of lever arm so both row kinds count.
            J[:, 3:] *= 1000.0
        R = np.linalg.qr(np.concatenate([R, J.reshape(-1, len(idx))]), mode="r")
    return R
