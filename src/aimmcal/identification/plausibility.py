"""Plausibility gate: refuse a fit that "calibrates" a robot from wrong data.

A least-squares fit always returns *some* model. Positions in metres, a robot file whose
lengths are in the wrong unit, swapped columns or joint values in radians give a model that
fits the wrong data (sometimes to 0.0001 mm) or a solver that gives up; both must not be
written as a calibrated robot. :func:`check_plausibility` is a pure function of the nominal
model, the fit result and the measurements; it returns a frozen :class:`PlausibilityVerdict`
whose :meth:`~PlausibilityVerdict.require` raises a one-line
:class:`~aimmcal.errors.IdentificationError` naming the worst problem and its likely cause.

Checks (defaults in :class:`PlausibilityLimits`, documented in ``docs/identification.md``):

1. **convergence**: a solver status ≤ 0 (stopped at the evaluation limit, or the paper
   method's outer loop did not settle) is an error, never overridden;
2. **arm parameters** (``jointK.theta/d/a/alpha/beta``, estimated or not) against the nominal: a length may
   change by at most ``max(length_fraction·|nominal|, length_mm)`` (5 %, 20 mm), an angle
   by at most ``angle_deg`` (5°);
3. **tool points** against the nominal: the TCP ``tool.x/y/z`` and every target's
   ``tool[ID].x/y/z`` at most ``tool_mm`` (500 mm) per axis (a target the nominal does not
   have is compared with the nominal TCP); the payload's centre of mass ``payload.x/y/z`` at most
   ``payload_mm`` (200 mm) per axis from the documented one;
4. **joint compliances** ``jointJ.c`` (rad/(N·m)): not a length or an angle, so bounded by what
   they do: the change of the joint's gravity deflection ``|Δc_j · τ_j(q)|`` over the measured
   configurations (``τ`` from the fitted model's load, :mod:`aimmcal.kinematics.compliance`) at
   most ``angle_deg`` (5°), the bound of a joint offset. Models without a load skip it;
   **Transmission harmonics** ``jointJ.sinH/cosH`` (rad, :mod:`aimmcal.kinematics.transmission`): each
   term's amplitude ``√(s² + c²)`` at most ``transmission_arcmin`` (10′): ten times the ≈ 1′ angular
   transmission error precision robot reducers are catalogued with (cycloidal and strain-wave gears;
   docs/error-budget.md) — a fitted term beyond it absorbs something else (wrong data, a joint
   offset the configurations cannot separate);
5. **base**: every measured TCP position must lie within the arm's reach of the calibrated
   base origin (``reach·(1 + reach_margin) + length_mm``; reach = Σ|a| + Σ|d| + the largest
   ‖tool point‖ of the TCP and the targets, of the nominal), i.e. the base may not leave the
   measured volume;
6. **residuals** against the stated measurement σ: with whitened residuals ``e`` (by the
   covariance, the per-row ``sigma_mm``, or ``assumed_sigma_mm`` = 0.5 mm when the data
   state none), ``s = sqrt(‖e‖² / dof)`` must not exceed ``residual_ratio`` (10). For any
   number of redundant equations ``dof ≥ 1`` this is beyond the χ²(dof) quantile at
   1 − 10⁻⁹ (``s`` = 6.1 at dof = 1, 1.1 at dof = 1000): only gross errors trip it, while the
   model errors a geometric calibration leaves (compliance, temperature) stay below it. The
   same test runs on held-out rows (``validation``) with the calibrated model.

Checks 2–6 are *large changes*: ``require(allow_large_changes=True)`` accepts them (the CLI's
``--allow-large-changes``) and the verdict still lists them. Warnings (never failures): fewer
than ``min_equations_per_parameter`` (2) equations per estimated parameter; a negative
compliance whose deflection exceeds ``negative_compliance_deg`` (0.01°) at some measured
configuration (the joint would rise against gravity: an effective compliance absorbing
something else, or a load model that does not describe the arm).

When a check fails the verdict names a likely cause from the data: joint values outside the
joint limits (a swapped column, or a joint angle like 1e308), all joint values within ±2π
degrees (radians written as degrees), a measured spread 1000× smaller or larger than the
nominal robot predicts (positions in metres; a robot file declaring metres but holding mm),
or positions that fit the nominal robot far better mirrored (two position columns swapped).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from aimmcal.errors import AimmcalError, DataError, IdentificationError
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import CalibrationResult
from aimmcal.kinematics.compliance import gravity_torques
from aimmcal.kinematics.fk import tcp_position
from aimmcal.kinematics.model import KinematicModel
from aimmcal.result import Result
from aimmcal.transforms import Array

_ARM_LENGTHS = frozenset({"d", "a"})
_ARM_ANGLES = frozenset({"theta", "alpha", "beta"})


@dataclass(frozen=True)
class PlausibilityLimits:
    """Bounds of :func:`check_plausibility` (mm, degrees; see module docs for each check)."""

    length_fraction: float = 0.05
    length_mm: float = 20.0
    angle_deg: float = 5.0
    tool_mm: float = 500.0
    payload_mm: float = 200.0
    transmission_arcmin: float = 10.0
    negative_compliance_deg: float = 0.01
    reach_margin: float = 0.10
    residual_ratio: float = 10.0
    assumed_sigma_mm: float = 0.5
    min_equations_per_parameter: float = 2.0


DEFAULT_LIMITS = PlausibilityLimits()


@dataclass(frozen=True)
class PlausibilityProblem:
    """One failed check: ``kind`` in {"not_converged", "parameter", "compliance", "tool", "base", "residual",
    "validation_residual"}, the parameter or quantity ``name``, its ``value`` and ``limit``
    (mm, degrees — a compliance's deflection — or a ratio, as ``message`` says)."""

    kind: str
    name: str
    value: float
    limit: float
    message: str


@dataclass(frozen=True)
class PlausibilityVerdict(Result):
    """Result of :func:`check_plausibility`.

    Attributes
    ----------
    success : bool
        No check failed.
    status : str
        ``"plausible"``, ``"not_converged"`` or ``"implausible"``.
    message : str
        One line: the first problem (worst kind first) and the likely cause, or "plausible".
    problems : tuple of PlausibilityProblem
    warnings : tuple of str
        Things to know that do not fail the fit (e.g. few equations per parameter).
    likely_cause : str or None
        The cause the data point to, when a check failed.
    residual_ratio : float
        ``s`` of the calibration rows (whitened RMS residual, 1 ≈ as stated).
    """

    success: bool
    status: str
    message: str
    problems: tuple[PlausibilityProblem, ...]
    warnings: tuple[str, ...]
    likely_cause: str | None
    residual_ratio: float

    def require(
        self,
        error: type[AimmcalError] = IdentificationError,
        *,
        source: str | None = None,
        allow_large_changes: bool = False,
    ) -> PlausibilityVerdict:
        """:meth:`Result.require`, except that ``allow_large_changes`` accepts an implausible fit.

        Non-convergence always raises; the other problems only without ``allow_large_changes``
        (the message then says that option accepts it).
        """
        if self.success or (allow_large_changes and self.status != "not_converged"):
            return self
        hint = "" if self.status == "not_converged" else "; --allow-large-changes accepts it"
        return Result.require(replace(self, message=self.message + hint), error, source=source)

    def to_dict(self) -> dict:
        return {
            "success": self.success,
            "status": self.status,
            "message": self.message,
            "likely_cause": self.likely_cause,
            "residual_ratio": self.residual_ratio,
            "warnings": list(self.warnings),
            "problems": [
                {"kind": p.kind, "name": p.name, "value": p.value, "limit": p.limit, "message": p.message} for p in self.problems
            ],
        }


def arm_reach_mm(model: KinematicModel) -> float:
    """Upper bound of the distance base origin – measured point (mm): ``Σ|a| + Σ|d| + max ‖tool point‖``
    over the TCP and the targets."""
    d = model.as_dict()
    arm = sum(abs(v) for n, v in d.items() if n.startswith("joint") and n.split(".", 1)[1] in _ARM_LENGTHS)
    tool = float(np.linalg.norm(model.parameters[model.target_point_table()], axis=1).max())
    return float(arm + tool)


def _target_codes(model: KinematicModel, data: Measurements) -> Array | None:
    return None if data.target is None else model.target_codes(data.target, source=data.source, rows=data.rows)


def whitened_ratio(data: Measurements, residuals: Array, n_free: int, *, assumed_sigma_mm: float) -> float:
    """``s = sqrt(‖e‖² / max(3N − n_free, 1))`` of residuals ``(N, 3)`` (mm) whitened by the data's σ."""
    r = np.asarray(residuals, dtype=float)[:, :3]
    dof = max(r.size - n_free, 1)
    if data.covariance_mm2 is not None:
        try:
            L = np.linalg.cholesky(data.covariance_mm2)
            e = np.linalg.solve(L, r.ravel())
        except np.linalg.LinAlgError:
            e = r.ravel() / np.sqrt(np.clip(np.diag(data.covariance_mm2), 1e-300, None))
    elif data.sigma_mm is not None:
        e = (r / np.asarray(data.sigma_mm, dtype=float)[:, None]).ravel()
    else:
        e = r.ravel() / assumed_sigma_mm
    with np.errstate(over="ignore", invalid="ignore"):
        s = float(np.sqrt(np.sum(e**2) / dof))
    return s if np.isfinite(s) else math.inf


def _spread(p: Array) -> float:
    return float(np.sqrt(((p - p.mean(axis=0)) ** 2).sum(axis=1).mean()))


def _mirror_gain(a: Array, b: Array) -> float:
    """RMS of the best proper rigid fit of ``a`` onto ``b`` over that of the best improper one."""
    ac, bc = a - a.mean(axis=0), b - b.mean(axis=0)
    U, _, Vt = np.linalg.svd(ac.T @ bc)
    rms = []
    for sign in (1.0, -1.0):
        D = np.diag([1.0, 1.0, sign * np.sign(np.linalg.det(U @ Vt)) or 1.0])
        R = U @ D @ Vt
        rms.append(np.sqrt(((ac @ R - bc) ** 2).sum(axis=1).mean()))
    return float(rms[0] / max(rms[1], 1e-12))


def likely_cause(nominal: KinematicModel, data: Measurements) -> str:
    """The most likely reason why ``data`` do not fit ``nominal`` (see module docs), one phrase."""
    q = np.asarray(data.q, dtype=float)
    lo, hi = nominal.joint_limits[:, 0], nominal.joint_limits[:, 1]
    revolute = np.array([t == "revolute" for t in nominal.joint_types])
    slack = np.where(revolute, np.deg2rad(1.0), 1.0)
    outside = (q < lo - slack) | (q > hi + slack)
    rows = data.rows
    if outside.any():
        i, j = map(int, np.argwhere(outside)[0])
        unit, f = ("°", 180 / math.pi) if revolute[j] else (" mm", 1.0)
        n = int(outside[:, j].sum())
        return (
            f"q{j + 1} is outside its limits [{lo[j] * f:g}, {hi[j] * f:g}]{unit} on {n} row(s) "
            f"(first: row {int(rows[i])}, {q[i, j] * f:.6g}{unit}): a swapped column or a wrong joint unit"
        )
    if revolute.any() and len(q) >= 3:
        qr = np.abs(q[:, revolute])
        if qr.max() <= np.deg2rad(2 * math.pi) * (1 + 1e-9) and qr.max() > 0:
            return "every joint value is within ±6.3°: the joint columns look like radians (write degrees, or name them q1_rad …)"
    try:
        predicted = tcp_position(nominal, q, target=_target_codes(nominal, data))
    except DataError:  # a target the nominal does not know: its TCP instead
        predicted = tcp_position(nominal, q)
    meas = np.asarray(data.p_world, dtype=float)
    sp, sm = _spread(predicted), _spread(meas)
    reach = arm_reach_mm(nominal)
    if sp > 0 and sm / sp < 0.02:
        if reach > 50_000.0:
            return (
                f"the robot's reach is {reach / 1000:.3g} m: its file's lengths look like mm while it declares units: {{length: m}}"
            )
        return (
            f"the measured positions spread {sm:.4g} mm, {sp / max(sm, 1e-300):.3g}× less than the robot predicts "
            f"({sp:.4g} mm): positions in metres instead of mm (convert, or name the columns x_m, y_m, z_m)"
        )
    if sp > 0 and sm / sp > 50:
        if reach < 50.0:
            return f"the robot's reach is {reach:.3g} mm: its file's lengths look like metres while it declares mm"
        return (
            f"the measured positions spread {sm:.4g} mm, {sm / sp:.3g}× more than the robot predicts: "
            "a wrong length unit (positions must be mm)"
        )
    if len(q) >= 4 and _mirror_gain(predicted, meas) > 3.0:
        return "the measured positions fit the robot far better mirrored: two of the x, y, z columns are swapped"
    return "check the units (mm, degrees) and the column order of the data"


def _convergence_problems(result: CalibrationResult) -> list[PlausibilityProblem]:
    """Check 1: the fit converged."""
    if result.solver_status > 0:
        return []
    why = f"the {result.method} fit did not converge after {result.iterations} evaluations ({result.message.rstrip('.')})"
    return [PlausibilityProblem("not_converged", "solver", float(result.iterations), float("nan"), why)]


def _arm_problems(nominal: KinematicModel, model: KinematicModel, limits: PlausibilityLimits) -> list[PlausibilityProblem]:
    """Check 2: every arm length and angle moved less than its bound from the nominal."""
    problems = []
    deg = 180.0 / math.pi
    for name in model.parameter_names:
        if name not in nominal.parameter_names or not name.startswith("joint") or model.is_non_geometric(name):
            continue
        kind = name.split(".", 1)[1]
        change = model[name] - nominal[name]
        if kind in _ARM_LENGTHS:
            limit = max(limits.length_fraction * abs(nominal[name]), limits.length_mm)
            if abs(change) > limit:
                why = f"{name} changed by {change:+.6g} mm (nominal {nominal[name]:.6g} mm, bound ±{limit:.3g} mm)"
                problems.append(PlausibilityProblem("parameter", name, float(change), float(limit), why))
        elif kind in _ARM_ANGLES:
            limit = limits.angle_deg
            c = (change + math.pi) % (2 * math.pi) - math.pi
            if abs(c) * deg > limit:
                why = f"{name} changed by {c * deg:+.4g}° (bound ±{limit:g}°)"
                problems.append(PlausibilityProblem("parameter", name, float(c * deg), float(limit), why))
    return problems


def _transmission_problems(model: KinematicModel, limits: PlausibilityLimits) -> list[PlausibilityProblem]:
    """Check 4 (transmission): each term's amplitude at most ``limits.transmission_arcmin``."""
    problems = []
    arcmin = 180.0 * 60.0 / math.pi
    for j, h, i_s, i_c in model.harmonic_terms:
        amplitude = math.hypot(model.parameters[i_s], model.parameters[i_c]) * arcmin
        if amplitude > limits.transmission_arcmin:
            name = f"joint{j + 1}.sin{h}"
            why = (
                f"joint {j + 1}'s transmission harmonic of order {h} has an amplitude of {amplitude:.4g}′ "
                f"(bound {limits.transmission_arcmin:g}′)"
            )
            problems.append(PlausibilityProblem("parameter", name, float(amplitude), limits.transmission_arcmin, why))
    return problems


def _payload_problems(nominal: KinematicModel, model: KinematicModel, limits: PlausibilityLimits) -> list[PlausibilityProblem]:
    """The payload's centre of mass moved less than ``limits.payload_mm``."""
    problems = []
    for name in model.payload_parameter_names:
        change = model[name] - nominal[name] if name in nominal.parameter_names else 0.0
        if abs(change) > limits.payload_mm:
            why = f"{name} (payload centre of mass) changed by {change:+.6g} mm (bound ±{limits.payload_mm:g} mm)"
            problems.append(PlausibilityProblem("parameter", name, float(change), limits.payload_mm, why))
    return problems


def _tool_problems(nominal: KinematicModel, model: KinematicModel, limits: PlausibilityLimits) -> list[PlausibilityProblem]:
    """Check 3: the tool point and every target point moved less than ``limits.tool_mm``."""
    problems = []
    for name in (*(f"tool.{k}" for k in "xyz"), *model.target_parameter_names):
        if name not in model.parameter_names:
            continue
        ref = name if name in nominal.parameter_names else "tool." + name.rsplit(".", 1)[1]
        if ref not in nominal.parameter_names:
            continue
        change = model[name] - nominal[ref]
        if abs(change) > limits.tool_mm:
            why = f"{name} changed by {change:+.6g} mm (bound ±{limits.tool_mm:g} mm)"
            problems.append(PlausibilityProblem("tool", name, float(change), limits.tool_mm, why))
    return problems


def _base_problems(
    nominal: KinematicModel, model: KinematicModel, data: Measurements | None, limits: PlausibilityLimits
) -> list[PlausibilityProblem]:
    """Check 5: every measured TCP position within the arm's reach of the calibrated base."""
    reach = arm_reach_mm(nominal)
    bound = reach * (1 + limits.reach_margin) + limits.length_mm
    p = np.zeros((0, 3)) if data is None else np.asarray(data.p_world, dtype=float)
    if not len(p):
        return []
    far = float(np.linalg.norm(p - model.T_world_base[:3, 3], axis=1).max())
    if far <= bound:
        return []
    why = f"the calibrated base is {far:.6g} mm from a measured TCP position, beyond the arm's reach ({bound:.6g} mm)"
    return [PlausibilityProblem("base", "base", far, bound, why)]


def _residual_problems(
    result: CalibrationResult, data: Measurements | None, assumed: float, limits: PlausibilityLimits
) -> tuple[list[PlausibilityProblem], float]:
    """Check 6: the calibration rows' whitened RMS residual ``s`` within ``limits.residual_ratio``; and ``s``."""
    res = np.asarray(result.residuals, dtype=float)
    if data is None:
        keep = np.ones(len(res), dtype=bool)
        ratio = math.sqrt(result.variance_factor) if np.isfinite(result.variance_factor) else math.inf
        stated = "stated"
    else:
        keep = ~np.isin(data.rows, result.downweighted_rows)
        sub = data if keep.all() else data.subset(keep)
        ratio = whitened_ratio(sub, res[keep], len(result.free), assumed_sigma_mm=assumed)
        stated = "stated" if (data.sigma_mm is not None or data.covariance_mm2 is not None) else f"assumed {assumed:g} mm"
    if ratio <= limits.residual_ratio:
        return [], ratio
    rms = float(np.sqrt((res[keep, :3] ** 2).mean()))
    why = f"the residual RMS {rms:.4g} mm per axis is {ratio:.3g}× the {stated} measurement σ (bound {limits.residual_ratio:g}×)"
    return [PlausibilityProblem("residual", "residual", ratio, limits.residual_ratio, why)], ratio


def _validation_problems(
    model: KinematicModel, validation: Measurements | None, assumed: float, limits: PlausibilityLimits
) -> list[PlausibilityProblem]:
    """Check 7: the held-out rows' whitened RMS residual at the calibrated model within the same bound."""
    if validation is None or not len(validation):
        return []
    rv = np.asarray(validation.p_world) - tcp_position(model, validation.q, target=_target_codes(model, validation))
    vr = whitened_ratio(validation, rv, 0, assumed_sigma_mm=assumed)
    if vr <= limits.residual_ratio:
        return []
    why = (
        f"the held-out residual RMS {float(np.sqrt((rv**2).mean())):.4g} mm per axis is {vr:.3g}× the "
        f"measurement σ (bound {limits.residual_ratio:g}×)"
    )
    return [PlausibilityProblem("validation_residual", "validation", vr, limits.residual_ratio, why)]


def _equations_warning(result: CalibrationResult, limits: PlausibilityLimits) -> list[str]:
    """A warning when there are fewer than ``limits.min_equations_per_parameter`` equations per parameter."""
    n_poses, n_free = len(result.residuals), len(result.free)
    n_eq = 3 * n_poses
    if n_eq >= limits.min_equations_per_parameter * n_free:
        return []
    return [
        f"{n_free} parameters from {n_poses} poses ({n_eq} equations): fewer than "
        f"{limits.min_equations_per_parameter:g} equations per parameter, the estimate is poorly determined; "
        f"measure at least {math.ceil(limits.min_equations_per_parameter * n_free / 3)} poses"
    ]


def _verdict(
    problems: list[PlausibilityProblem],
    warnings: list[str],
    ratio: float,
    nominal: KinematicModel,
    data: Measurements | None,
    validation: Measurements | None,
) -> PlausibilityVerdict:
    """The verdict: plausible, or the worst problem (kind first, then the largest excess) and its likely cause."""
    if not problems:
        return PlausibilityVerdict(True, "plausible", "plausible", (), tuple(warnings), None, ratio)
    order = ("not_converged", "residual", "validation_residual", "parameter", "compliance", "base", "tool")
    problems = sorted(problems, key=lambda pr: (order.index(pr.kind), -abs(pr.value) / pr.limit if pr.limit > 0 else 0.0))
    check_data = data if validation is None or data is None else _joined(data, validation)
    cause = "check the device files" if check_data is None else likely_cause(nominal, check_data)
    status = "not_converged" if problems[0].kind == "not_converged" else "implausible"
    more = f" (+{len(problems) - 1} more)" if len(problems) > 1 else ""
    head = "" if status == "not_converged" else "implausible calibration: "
    message = f"{head}{problems[0].message}{more}; likely cause: {cause}"
    return PlausibilityVerdict(False, status, message, tuple(problems), tuple(warnings), cause, ratio)


def check_plausibility(
    nominal: KinematicModel,
    result: CalibrationResult,
    data: Measurements | None,
    *,
    validation: Measurements | None = None,
    sigma_mm: float | None = None,
    limits: PlausibilityLimits = DEFAULT_LIMITS,
) -> PlausibilityVerdict:
    """Judge a fit (module docs): convergence, parameter changes, base position, residuals vs σ.

    Parameters
    ----------
    nominal : KinematicModel
        The robot as designed (arm and tool values are the reference of checks 2–3).
    result : CalibrationResult
        The fit of ``data`` (its ``residuals`` rows are ``data``'s rows).
    data : Measurements or None
        The calibration rows; their ``covariance_mm2`` or ``sigma_mm`` is the stated σ. None
        when the caller does not have them: the base check is skipped and the residual check
        uses the fit's own ``variance_factor`` (its weighting was the stated σ).
    validation : Measurements, optional
        Held-out rows, checked against the calibrated model with the same residual bound.
    sigma_mm : float, optional
        Stated σ per axis (mm) when the data carry none (default ``limits.assumed_sigma_mm``).
    limits : PlausibilityLimits

    Returns
    -------
    PlausibilityVerdict
    """
    assumed = limits.assumed_sigma_mm if sigma_mm is None else float(sigma_mm)
    model = result.model
    problems = _convergence_problems(result)
    problems += _arm_problems(nominal, model, limits)
    problems += _payload_problems(nominal, model, limits)
    problems += _transmission_problems(model, limits)
    problems += _tool_problems(nominal, model, limits)
    warnings: list[str] = []
    if data is not None and len(data) and model.compliance_parameter_names:
        found, notes = _compliance_checks(nominal, model, data, limits)
        problems += found
        warnings += notes
    problems += _base_problems(nominal, model, data, limits)
    residual, ratio = _residual_problems(result, data, assumed, limits)
    problems += residual
    problems += _validation_problems(model, validation, assumed, limits)
    warnings += _equations_warning(result, limits)
    return _verdict(problems, warnings, ratio, nominal, data, validation)


def _compliance_checks(
    nominal: KinematicModel, model: KinematicModel, data: Measurements, limits: PlausibilityLimits
) -> tuple[list[PlausibilityProblem], list[str]]:
    """Check 4 and the negative-compliance warning (module docs): each ``jointJ.c`` by the joint
    deflection it causes at the measured configurations."""
    tau_max = np.abs(gravity_torques(model, data.q)).max(axis=0)  # (n_joints,) N·m
    c, c0 = model.compliance_vector(), nominal.compliance_vector()  # 0 where the nominal has none
    deg = 180.0 / math.pi
    problems, warnings = [], []
    for name in model.compliance_parameter_names:
        j = int(name[len("joint") :].split(".", 1)[0]) - 1
        change = abs(c[j] - c0[j]) * tau_max[j] * deg
        if not change <= limits.angle_deg:
            problems.append(
                PlausibilityProblem(
                    "compliance",
                    name,
                    float(change),
                    limits.angle_deg,
                    f"{name} = {c[j]:.4g} rad/(N·m) changes joint {j + 1}'s deflection by up to {change:.4g}° under the "
                    f"{tau_max[j]:.4g} N·m of gravity at the measured poses (bound {limits.angle_deg:g}°)",
                )
            )
        elif c[j] < 0 and -c[j] * tau_max[j] * deg > limits.negative_compliance_deg:
            warnings.append(
                f"{name} = {c[j]:.4g} rad/(N·m) is negative: joint {j + 1} would rise against gravity by up to "
                f"{-c[j] * tau_max[j] * deg:.4g}°; the compliance absorbs something else or the load model is wrong"
            )
    return problems, warnings


def _joined(a: Measurements, b: Measurements) -> Measurements:
    target = None
    if a.target is not None or b.target is not None:
        target = np.concatenate(
            [np.full(len(x), "", dtype=object) if x.target is None else x.target.astype(object) for x in (a, b)]
        ).astype(str)
    return Measurements(
        q=np.concatenate([a.q, b.q]),
        p_world=np.concatenate([a.p_world, b.p_world]),
        rows=np.concatenate([a.rows, b.rows]),
        source=a.source,
        target=target,
    )
