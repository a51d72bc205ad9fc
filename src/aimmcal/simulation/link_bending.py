"""Euler–Bernoulli bending of the twin's links under their own weight and what they carry.

Each link ``j`` is a straight cantilever from joint ``j``'s origin (root, held by the joint) to
the next joint's origin (tip; the flange for the last link), unit direction ``e``, length ``L``,
bending stiffness ``EI`` (N·mm²). Its loads: its own weight spread evenly along it (``w``, N/mm)
and, at the tip, the weight ``F`` (N) and moment ``M`` (N·mm, about the tip) of everything
outboard (the later links, each at its midpoint, and the payload at its centre of mass).
The internal moment at ``s`` from the root is ``M(s) = M + (L − s) e × F + (L − s)²/2 e × w`` and
the curvature ``κ(s) = M⊥(s) / EI`` (the part of the moment perpendicular to the link; torsion and
shear are not modelled). Integrated along the link, the tip turns and moves by

``θ = [L M⊥ + L²/2 e × F + L³/6 e × w] / EI``
``δ = [L²/2 M⊥ × e + L³/3 F⊥ + L⁴/8 w⊥] / EI``

(for a horizontal link under a tip load: the textbook ``F L³ / 3EI`` and ``F L² / 2EI``). The TCP
moves by ``Σ_j δ_j + θ_j × (p_tcp − p_tip,j)`` and turns by ``Σ_j θ_j`` (first order: the tip
motions are µm, their products are below 1e-6 mm).

This is not a joint spring: the deflection of a link depends on the direction of the loads
relative to that link, not only on the moment about a joint axis, so one stiffness per joint
(the estimator's compliance model) cannot represent it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from aimmcal.transforms import Array

G = 9.80665  # m/s²
DOWN = np.array([0.0, 0.0, -1.0])  # gravity: −z of the world


def _perp(v: Array, e: Array) -> Array:
    return v - np.einsum("...k,...k->...", v, e)[..., None] * e


def cantilever_tip(e: Array, L: Array, EI: float, F: Array, M: Array, w: Array) -> tuple[Array, Array]:
    """Tip rotation ``θ`` and displacement ``δ`` ``(N, 3)`` of a cantilever (see module docs).

    ``e`` ``(N, 3)`` unit direction root → tip, ``L`` ``(N,)`` mm, ``EI`` N·mm², ``F`` tip force (N),
    ``M`` tip moment (N·mm), ``w`` distributed force (N/mm), all ``(N, 3)`` in one frame.
    """
    Lc = L[:, None]
    Mp = _perp(M, e)
    eF = np.cross(e, F)
    ew = np.cross(e, w)
    theta = (Lc * Mp + Lc**2 / 2.0 * eF + Lc**3 / 6.0 * ew) / EI
    delta = (Lc**2 / 2.0 * np.cross(Mp, e) + Lc**3 / 3.0 * _perp(F, e) + Lc**4 / 8.0 * _perp(w, e)) / EI
    return theta, delta


def link_loads(ends: Array, link_masses_kg: ArrayLike, payload_mm: Array, payload_kg: float) -> tuple[Array, Array, Array]:
    """Per link ``j``: tip force ``F`` ``(N, n, 3)`` (N), tip moment ``M`` ``(N, n, 3)`` (N·mm) of
    everything outboard, and own weight per length ``w`` ``(N, n, 3)`` (N/mm).

    ``ends`` ``(N, n + 1, 3)`` (mm): joint origins then the flange; ``payload_mm`` ``(N, 3)``.
    """
    m = np.asarray(link_masses_kg, dtype=float)
    n = ends.shape[1] - 1
    m = m[:n]
    mid = 0.5 * (ends[:, :-1] + ends[:, 1:])  # (N, n, 3) centres of the uniform links
    seg = ends[:, 1:] - ends[:, :-1]
    L = np.linalg.norm(seg, axis=-1)
    Wl = m[None, :, None] * G * DOWN  # (1, n, 3) N
    Wp = payload_kg * G * DOWN
    F = np.zeros(ends[:, :-1].shape)
    M = np.zeros_like(F)
    for j in range(n):  # loop over the links, not configurations
        tip = ends[:, j + 1]
        out = slice(j + 1, n)
        F[:, j] = Wl[:, out].sum(axis=1) + Wp
        M[:, j] = np.cross(mid[:, out] - tip[:, None], Wl[:, out]).sum(axis=1) + np.cross(payload_mm - tip, Wp)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(L[..., None] > 0, Wl / np.where(L > 0, L, 1.0)[..., None], 0.0)
    return F, M, w


def link_bending(
    ends: Array,
    p_tcp: Array,
    EI_Nmm2: ArrayLike,
    link_masses_kg: ArrayLike,
    payload_mm: Array,
    payload_kg: float,
    min_length_mm: float = 1.0,
) -> tuple[Array, Array]:
    """TCP displacement and rotation ``(N, 3)`` each (mm, rad; world) from the bending of every link.

    Links shorter than ``min_length_mm`` (coincident wrist axes) are rigid.
    """
    F, M, w = link_loads(ends, link_masses_kg, payload_mm, payload_kg)
    EI = np.asarray(EI_Nmm2, dtype=float)
    dp = np.zeros(p_tcp.shape)
    dth = np.zeros(p_tcp.shape)
    for j in range(ends.shape[1] - 1):
        seg = ends[:, j + 1] - ends[:, j]
        L = np.linalg.norm(seg, axis=-1)
        if not np.all(L > min_length_mm) or not np.isfinite(EI[j]) or EI[j] <= 0:
            continue
        e = seg / L[:, None]
        th, de = cantilever_tip(e, L, float(EI[j]), F[:, j], M[:, j], w[:, j])
        dp += de + np.cross(th, p_tcp - ends[:, j + 1])
        dth += th
    return dp, dth


def segment_motion(ends: Array, p_tcp: Array, growth_mm: Array, curvature_per_mm: Array) -> tuple[Array, Array]:
    """TCP displacement and rotation ``(N, 3)`` from each link's own change: an elongation
    ``growth_mm`` ``(N, n)`` along the link and a constant curvature ``κ`` ``(N, n, 3)`` (rad/mm,
    a vector perpendicular to the link; a thermal bow). A bow turns the tip by ``κ L`` and moves it
    by ``κ × e L² / 2``."""
    seg = ends[:, 1:] - ends[:, :-1]
    L = np.linalg.norm(seg, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.where(L[..., None] > 0, seg / np.where(L > 0, L, 1.0)[..., None], 0.0)
    th = curvature_per_mm * L[..., None]
    de = growth_mm[..., None] * e + np.cross(curvature_per_mm, e) * (L[..., None] ** 2 / 2.0)
    dp = (de + np.cross(th, p_tcp[:, None] - ends[:, 1:])).sum(axis=1)
    return dp, th.sum(axis=1)
