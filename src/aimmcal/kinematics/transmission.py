"""Transmission error of a joint: a Fourier series of its angle, ``Δq_j = Σ_h (s_jh sin(h q_j) + c_jh cos(h q_j))``.

A reducer does not turn its output exactly by the commanded angle: gear eccentricity, pitch errors and
the encoder's mounting leave an angular error that repeats with the joint angle, the *transmission
error*. Over one turn of the output it is a periodic function of the angle, so its generic form is a
Fourier series of ``q_j``; the low orders carry most of it (one eccentric turn of the output stage is
order 1, an oval bearing or a two-lobed pattern order 2). Calibration methods model it so (Whitney,
Lozinski & Rourke 1986, "Industrial robot forward calibration method and results", ASME J. Dyn. Syst.
Meas. Control 108(1):1–8, fit the gear transmission errors of a PUMA's joints as sinusoids of the
joint angle beside the geometry).

The arm's pose is the rigid chain at the effective joints ``q_eff = q + c ⊙ τ(q) + Δq(q)`` (the
compliance term is :mod:`aimmcal.kinematics.compliance`); ``Δq`` is a **fixed function of the
commanded q**, linear in the amplitudes, so the identification Jacobian column of ``s_jh`` is
exactly ``∂p/∂q_j(q_eff) · sin(h q_j)`` (``cos`` for ``c_jh``) and the joint Jacobian's chain rule
adds ``diag(∂Δq/∂q)``, ``∂Δq_j/∂q_j = Σ_h h (s_jh cos(h q_j) − c_jh sin(h q_j))``.

The amplitudes are parameters ``jointJ.sinH`` and ``jointJ.cosH`` (rad) of the terms a model is
built with (:meth:`~aimmcal.kinematics.model.KinematicModel.from_joints` ``transmission=``,
:meth:`~aimmcal.kinematics.model.KinematicModel.with_transmission`); a model without them is the
rigid chain, to the bit.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.transforms import Array

if TYPE_CHECKING:
    from aimmcal.kinematics.model import KinematicModel

__all__ = ["harmonic_basis", "harmonic_error", "harmonic_slope", "transmission_error", "transmission_slope"]


def harmonic_error(q: ArrayLike, s: float, c: float, order: int) -> Array:
    """One term's angular error ``s sin(h q) + c cos(h q)`` (rad).

    Examples
    --------
    >>> float(harmonic_error(np.pi / 2, 1e-4, 0.0, 1))
    0.0001
    """
    hq = order * np.asarray(q, dtype=float)
    return s * np.sin(hq) + c * np.cos(hq)


def harmonic_slope(q: ArrayLike, s: float, c: float, order: int) -> Array:
    """``d/dq`` of :func:`harmonic_error`: ``h (s cos(h q) − c sin(h q))`` (rad per rad)."""
    hq = order * np.asarray(q, dtype=float)
    return order * (s * np.cos(hq) - c * np.sin(hq))


def harmonic_basis(model: KinematicModel, qf: Array) -> Array:
    """``sin(h q_j)`` and ``cos(h q_j)`` of every term of ``model.harmonic_terms`` ``(N, terms, 2)``
    at the flat commanded joints ``qf`` ``(N, n)``: the amplitudes' identification-Jacobian factors."""
    out = np.empty((qf.shape[0], len(model.harmonic_terms), 2))
    for t, (j, h, _, _) in enumerate(model.harmonic_terms):  # the terms, not the configurations
        out[:, t, 0] = np.sin(h * qf[:, j])
        out[:, t, 1] = np.cos(h * qf[:, j])
    return out


def transmission_error(model: KinematicModel, q: ArrayLike, *, parameters: ArrayLike | None = None) -> Array:
    """``Δq`` ``(..., n_joints)`` (rad) at commanded ``q``: the sum of the model's terms per joint (zero
    for joints without one). ``parameters``: the amplitudes' values (default the model's)."""
    return _per_joint(harmonic_error, model, q, parameters)


def transmission_slope(model: KinematicModel, q: ArrayLike, *, parameters: ArrayLike | None = None) -> Array:
    """``∂Δq_j/∂q_j`` ``(..., n_joints)`` (rad per rad) at commanded ``q`` (Δq_j depends on q_j only)."""
    return _per_joint(harmonic_slope, model, q, parameters)


def _per_joint(term, model: KinematicModel, q: ArrayLike, parameters: ArrayLike | None) -> Array:
    """``Σ`` over the model's terms of ``term(q_j, s, c, h)`` into each term's joint, ``(..., n_joints)``."""
    arr = model.check_joints(q)
    p = model.parameters if parameters is None else np.asarray(parameters, dtype=float)
    out = np.zeros(arr.shape)
    for j, h, i_s, i_c in model.harmonic_terms:  # the terms, not the configurations
        out[..., j] += term(arr[..., j], p[i_s], p[i_c], h)
    return out
