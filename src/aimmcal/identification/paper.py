"""The paper's two-stage identification (section V), iterated.

Stage 1 estimates the world–base transform and the tool with the linkage fixed: in the
first loop by ``A_i X = Y B_i`` (Zhuang–Roth–Sudhakar, :mod:`aimmcal.identification.axyb`)
when the measurements include orientations, otherwise (and in later loops, since stage 2
uses positions only and may turn the flange frame) by the position-only base/tool fit
(:mod:`aimmcal.identification.base_tool`). Stage 2 estimates the linkage parameters with
base and tool fixed, by Gauss–Newton steps on the identification Jacobian (eqs. 11–13):
``ΔK = argmin ‖Δp − J ΔK‖`` then ``K ← K + ΔK``. The two stages alternate until the RMS
residual stops improving. Stage 1 moves all base and tool parameters (as AX=YB does), so
base parameters that are dependent on linkage ones (``base.z ~ joint1.d``) change too;
the uncertainty reported is that of the identifiable set of the nominal analysis at the
final model (same definition as the joint fit), so both methods are comparable.
"""

from __future__ import annotations

import numpy as np

from aimmcal._threads import one_blas_thread, single_blas_thread
from aimmcal.errors import IdentificationError
from aimmcal.identification.base_tool import fit_base_tool_positions
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import CalibrationResult, _check_enough, covariance_from_jacobian
from aimmcal.identification.identifiability import analyze_identifiability
from aimmcal.kinematics.fk import chain_transform, identification_jacobian, tcp_position
from aimmcal.kinematics.model import KinematicModel
from aimmcal.transforms import homogeneous, invert


def _rms(r: np.ndarray) -> float:
    return float(np.sqrt((r**2).sum(axis=1).mean()))


def _stage1(model: KinematicModel, data: Measurements, first: bool) -> KinematicModel:
    if first and data.has_orientation:
        from aimmcal.identification.axyb import solve_axyb

        # A_i X = Y B_i with A_i = T_world_tcp (measured), B_i = T_base_flange (current model):
        # then X = T_tcp_flange and Y = T_world_base.
        A = homogeneous(data.R_world, data.p_world)
        B = chain_transform(model, "base", "flange", data.q)
        sol = solve_axyb(A, B, method="zhuang", refine=True)
        new = model.with_base(sol.Y)
        T_flange_tcp = invert(sol.X)
        if model.n_tool_elements == 6:
            return new.with_tool(T_flange_tcp)
        return new.with_tool(T_flange_tcp[:3, 3])
    return fit_base_tool_positions(model, data).model


@one_blas_thread
def identify_paper(
    nominal: KinematicModel,
    data: Measurements,
    *,
    loops: int = 30,
    inner_steps: int = 3,
    tol_mm: float = 1e-10,
) -> CalibrationResult:
    """Two-stage identification of the paper, iterated ``loops`` times at most.

    Parameters
    ----------
    nominal : KinematicModel
    data : Measurements
        Positions (and, for the AX=YB stage, orientations) of the TCP in the world.
    loops : int
        Maximum number of stage-1/stage-2 alternations.
    inner_steps : int
        Gauss–Newton steps of stage 2 per loop.
    tol_mm : float
        Stop when the RMS residual improves by less than this.
    """
    data.check_for(nominal.n_joints)
    if data.target is not None:
        raise IdentificationError(f"{data.source}: identify_paper fits one tool point; rows with targets need identify_joint")
    base_tool = set(nominal.base_parameter_names) | set(nominal.tool_parameter_names)
    report = analyze_identifiability(nominal, data.q)
    # stage 2 estimates the identifiable linkage parameters; those dependent on base or tool
    # (base.z ~ joint1.d, the last link ~ tool point) are left to stage 1.
    linkage = [n for n in report.free if n not in base_tool]
    idx = np.array(nominal.index(linkage), dtype=int)
    _check_enough(3 * len(data), max(len(report.free), report.structural_rank), data.source)
    best, history, it, message = _alternate(nominal, data, idx, loops, inner_steps, tol_mm)
    return _paper_result(nominal, best, data, report, history, it, message)


def _stage2(model: KinematicModel, data: Measurements, idx, inner_steps: int) -> KinematicModel:
    """Gauss–Newton steps ``ΔK = argmin ‖Δp − J ΔK‖`` (eqs. 11–13) on the linkage columns ``idx``."""
    for _ in range(inner_steps):
        J = identification_jacobian(model, data.q)[:, :, idx].reshape(-1, len(idx))
        dp = (data.p_world - tcp_position(model, data.q)).ravel()
        norms = np.linalg.norm(J, axis=0)
        with single_blas_thread():
            step, *_ = np.linalg.lstsq(J / norms, dp, rcond=None)
        p = model.parameters.copy()
        p[idx] += step / norms
        model = model.with_parameters(p)
    return model


def _alternate(
    nominal: KinematicModel, data: Measurements, idx, loops: int, inner_steps: int, tol_mm: float
) -> tuple[KinematicModel, list[float], int, str]:
    """Stage 1 and stage 2 in turn until the RMS stops improving; the best model, the RMS history,
    the loops run and how it ended."""
    model = nominal
    history = [_rms(data.p_world - tcp_position(model, data.q))]
    best, best_rms = model, np.inf
    it = 0
    message = f"reached {loops} loops"
    for it in range(1, loops + 1):
        model = _stage2(_stage1(model, data, it == 1), data, idx, inner_steps)
        history.append(_rms(data.p_world - tcp_position(model, data.q)))
        improved = best_rms - history[-1]
        if history[-1] < best_rms:
            best, best_rms = model, history[-1]
        if it > 1 and improved < tol_mm:
            message = f"converged: RMS change below {tol_mm:g} mm after {it} loops"
            break
    return best, history, it, message


def _paper_result(
    nominal: KinematicModel,
    model: KinematicModel,
    data: Measurements,
    report,
    history: list[float],
    it: int,
    message: str,
) -> CalibrationResult:
    """The result at ``model``: the covariance of the nominal analysis' identifiable set (as the joint fit's)."""
    fidx = np.array(model.index(list(report.free)), dtype=int)
    res = data.p_world - tcp_position(model, data.q)
    J = identification_jacobian(model, data.q)[:, :, fidx].reshape(-1, len(fidx))
    cov, sig = covariance_from_jacobian(J, res.ravel(), len(fidx))
    w = 1.0 if data.sigma_mm is None else 1.0 / data.sigma_mm
    return CalibrationResult(
        method="paper",
        nominal=nominal,
        model=model,
        free=report.free,
        estimate=model.parameters[fidx].copy(),
        std=np.sqrt(np.diag(cov)),
        covariance=cov,
        residuals=res,
        sigma_hat=sig,
        variance_factor=float(np.mean((res * np.asarray(w).reshape(-1, 1)) ** 2) * res.size / max(res.size - len(fidx), 1))
        if data.sigma_mm is not None
        else 1.0,
        identifiability=report,
        jacobian=J,
        iterations=it,
        solver_status=1 if message.startswith("converged") else 0,
        message=message,
        success=bool(np.isfinite(history[-1])),
        history=tuple(history),
    )
