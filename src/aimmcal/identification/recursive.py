"""Recursive update of a calibration by new measurements (information form, re-linearised).

A joint fit (:func:`aimmcal.identification.fit.identify_joint`) leaves the information of its
data about the free parameters, ``Λ = JᵀWJ`` at its solution ``x₀`` (the gradient there is zero).
New measurements ``(q, p)`` with covariance ``C`` (independent of the old ones) update it by

``x₁ = argmin (x − x₀)ᵀ Λ (x − x₀) + ‖L⁻¹ (p − f(x))‖²``,   ``C = L Lᵀ``,

solved by Gauss–Newton with the exact new-row Jacobian (a few iterations: only the new rows are
re-linearised), and ``Λ₁ = Λ + J₁ᵀ W J₁``. On the same data this is the batch refit up to the
third-order terms of the old rows' misfit about ``x₀`` (tested: ≤ 1e-6 mm in predicted TCP
positions). ``process_noise`` (per free parameter, variance per update) lets slowly drifting
parameters move: ``Λ ← (Λ⁻¹ + Q)⁻¹`` before the update.

The old and new measurements must be independent: a station-correlated covariance across the old
and the new rows is not representable in this form (re-fit the batch then).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import solve_triangular

from aimmcal.errors import IdentificationError
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import CalibrationResult
from aimmcal.kinematics.fk import identification_jacobian, tcp_position
from aimmcal.kinematics.model import KinematicModel
from aimmcal.transforms import Array


@dataclass(frozen=True, eq=False)
class RecursiveState:
    """A calibration in information form: model, free parameters, information ``Λ`` (p × p)."""

    model: KinematicModel
    free: tuple[str, ...]
    information: Array
    updates: int = 0

    @classmethod
    def from_result(cls, result: CalibrationResult) -> RecursiveState:
        """The state a joint fit leaves: ``Λ = s² Σ⁻¹`` (``Σ = s² (JᵀWJ)⁻¹`` is its covariance)."""
        vf = result.variance_factor if np.isfinite(result.variance_factor) and result.variance_factor > 0 else 1.0
        info = vf * np.linalg.inv(result.covariance)
        return cls(result.model, tuple(result.free), 0.5 * (info + info.T), 0)

    @property
    def covariance(self) -> Array:
        """``Λ⁻¹`` (mm², rad², mixed): the parameters' covariance for a right stated measurement covariance."""
        return np.linalg.inv(self.information)

    def predicted_tcp_covariance(self, q: ArrayLike) -> Array:
        """``J Λ⁻¹ Jᵀ`` ``(N, 3, 3)`` at configurations ``q``."""
        J = identification_jacobian(self.model, q)[..., self.model.index(list(self.free))]
        return np.einsum("...ri,ij,...sj->...rs", J, self.covariance, J)


def _whitener(data: Measurements):
    if data.covariance_mm2 is not None:
        L = np.linalg.cholesky(data.covariance_mm2)
        return lambda a: solve_triangular(L, a, lower=True, check_finite=False)
    s = np.ones(len(data)) if data.sigma_mm is None else np.asarray(data.sigma_mm, dtype=float)
    w3 = np.repeat(1.0 / s, 3)
    return lambda a: a * (w3 if a.ndim == 1 else w3[:, None])


def recursive_update(
    state: RecursiveState, data: Measurements, *, process_noise: ArrayLike | None = None, iterations: int = 10, tol: float = 1e-13
) -> RecursiveState:
    """Update ``state`` by the measurements ``data`` (see module docs).

    Parameters
    ----------
    state : RecursiveState
    data : Measurements
        New joint values and measured TCP positions (their ``sigma_mm`` or ``covariance_mm2``
        weight them, as in the batch fit).
    process_noise : (p_free,) array_like, optional
        Variance added to each free parameter before the update (units², per update).
    iterations, tol : Gauss–Newton controls (relative step size).
    """
    model = state.model
    data.check_for(model.n_joints)
    idx = np.array(model.index(list(state.free)), dtype=int)
    info = state.information
    if process_noise is not None:
        Q = np.asarray(process_noise, dtype=float)
        if Q.shape != (idx.size,) or not np.isfinite(Q).all() or (Q < 0).any():
            raise IdentificationError(f"process_noise must be {idx.size} finite variances >= 0, got shape {Q.shape}")
        info = np.linalg.inv(np.linalg.inv(info) + np.diag(Q))
    white = _whitener(data)
    x0 = model.parameters[idx].copy()
    base = model.parameters.copy()
    x = x0.copy()
    R = np.linalg.cholesky(info).T  # Λ = RᵀR
    target = None if data.target is None else model.target_codes(data.target, source=data.source, rows=data.rows)
    for _ in range(iterations):
        p = base.copy()
        p[idx] = x
        r = white((data.p_world - tcp_position(model, data.q, parameters=p, target=target)).ravel())
        J = white(identification_jacobian(model, data.q, parameters=p, target=target)[:, :, idx].reshape(-1, idx.size))
        # minimise ‖R (x + dx − x0)‖² + ‖r − J dx‖²
        A = np.vstack([R, J])
        b = np.concatenate([R @ (x0 - x), r])
        dx = np.linalg.lstsq(A, b, rcond=None)[0]
        x = x + dx
        if np.linalg.norm(dx) <= tol * max(np.linalg.norm(x), 1.0):
            break
    p = base.copy()
    p[idx] = x
    new = model.with_parameters(p)
    J = white(identification_jacobian(new, data.q, target=target)[:, :, idx].reshape(-1, idx.size))
    info1 = info + J.T @ J
    return RecursiveState(new, state.free, 0.5 * (info1 + info1.T), state.updates + 1)
