"""Joint errors of the twin's arm that are not independent draws: lost motion by approach
direction, errors correlated from one move to the next, and a periodic gear/encoder term.

These are the truth's; the estimator's prior stays ``σ² J_q J_qᵀ`` with independent visits.

* **Lost motion** (backlash plus the soft low-torque part of a reducer's hysteresis loop,
  Nabtesco RV-N: ≤ 1 arcmin at ±3 % of the rated torque). The reducer's output lags behind the
  motor (whose encoder the controller reads) by half the lost motion, on the side the joint last
  moved from: ``Δq_j = −s_j · b_j/2 · v_j`` with ``s_j = sign(q_j − q_j,prev)`` (a joint that did
  not move keeps its side) and the visible fraction ``v_j = max(0, 1 − |τ_j| / τ_p,j)``: a gravity
  moment above the preload ``τ_p`` (3 % of the rated torque) holds the gear on one flank whatever
  the approach, so the heavily loaded joints 2 and 3 show none, joint 1 (vertical axis) nearly all.
* **Correlated visit error**: the per-visit joint error is AR(1) over the visit order,
  ``e_k = φ e_(k−1) + √(1 − φ²) w_k``, ``w_k ~ N(0, σ²)``: its marginal σ is the repeatability
  (the data sheet's RP is unchanged), consecutive visits are alike. ``φ = 0`` is the iid error,
  drawn from the same random numbers.
* **Periodic gear error** (angular transmission error of the reducer, once and twice per output
  revolution): ``Δq_j = A_j (sin(q_j + φ_j1) + ½ sin(2 q_j + φ_j2))``, phases fixed per as-built arm.

Functions are vectorised over the visits (rows, in visit order); the only recursion (AR(1)) runs
through :func:`scipy.signal.lfilter`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike
from scipy.signal import lfilter

from aimmcal.transforms import Array


@dataclass(eq=False)
class JointHistory:
    """What the arm's gears remember between visits (the only mutable part of the truth, as a
    gearbox's state is): the last commanded joints, the side each backlash sits on, and the
    correlated error of the last visit. Shared by every placement of one as-built arm."""

    q_prev: Array | None = None  # (n,) rad, last commanded joints (None: not moved yet)
    side: Array | None = None  # (n,) ±1: the direction each joint last moved in
    ar_state: Array | None = None  # (n,) rad, the correlated error of the last visit
    visits: int = field(default=0)


def approach_sides(q: ArrayLike, q_prev: ArrayLike | None, side_prev: ArrayLike | None) -> Array:
    """Direction ``(N, n)`` (±1) each joint approached each visit from, visits in row order.

    ``sign(q_k − q_(k−1))`` per joint (``q_(−1) = q_prev``); a joint that did not move keeps the
    side of its previous visit (``side_prev``; +1 before any move).

    Examples
    --------
    >>> approach_sides([[1.0], [2.0], [2.0], [0.5]], [0.0], None).ravel().tolist()
    [1.0, 1.0, 1.0, -1.0]
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    N, n = q.shape
    prev = q[:1] if q_prev is None else np.asarray(q_prev, dtype=float).reshape(1, n)
    s = np.sign(np.diff(np.concatenate([prev, q]), axis=0))  # (N, n), 0 where the joint did not move
    start = np.ones(n) if side_prev is None else np.asarray(side_prev, dtype=float).reshape(n)
    # forward-fill the zeros with the last nonzero side (the start side before the first move)
    s = np.concatenate([start[None], s])
    idx = np.where(s != 0, np.arange(N + 1)[:, None], 0)
    np.maximum.accumulate(idx, axis=0, out=idx)
    return s[idx, np.arange(n)][1:]


def backlash_visibility(tau_Nm: ArrayLike, preload_Nm: ArrayLike) -> Array:
    """Fraction ``max(0, 1 − |τ| / τ_p)`` of the lost motion that shows (gravity moment ``τ``, N·m;
    preload ``τ_p`` per joint, N·m; a preload of 0 shows the full lost motion)."""
    tau = np.abs(np.asarray(tau_Nm, dtype=float))
    p = np.asarray(preload_Nm, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(p > 0, 1.0 - tau / np.where(p > 0, p, 1.0), 1.0)
    return np.clip(v, 0.0, 1.0)


def lost_motion(sides: ArrayLike, width_rad: ArrayLike, visible: ArrayLike = 1.0) -> Array:
    """Output lag ``Δq = −s · b/2 · v`` (rad): the output trails the motor by half the lost motion
    ``b`` (full width, rad) on the side it came from.

    Examples
    --------
    >>> lost_motion([[1.0, -1.0]], [2e-4, 2e-4]).ravel().tolist()
    [-0.0001, 0.0001]
    """
    return -np.asarray(sides, dtype=float) * 0.5 * np.asarray(width_rad, dtype=float) * np.asarray(visible, dtype=float)


def ar1(innovations: ArrayLike, phi: float, state: ArrayLike | None = None) -> Array:
    """AR(1) series ``(N, n)`` over rows: ``e_k = φ e_(k−1) + √(1 − φ²) w_k``; ``e_0 = w_0`` when
    there is no previous ``state`` (the stationary start: ``w ~ N(0, σ²)`` gives ``e ~ N(0, σ²)``).

    ``φ = 0`` returns the innovations themselves.
    """
    w = np.atleast_2d(np.asarray(innovations, dtype=float))
    if not 0.0 <= phi < 1.0:
        raise ValueError(f"visit correlation must be in [0, 1), got {phi}")
    if phi == 0.0:
        return w.copy()
    c = np.sqrt(1.0 - phi * phi)
    e0 = w[0] if state is None else phi * np.asarray(state, dtype=float) + c * w[0]
    if w.shape[0] == 1:
        return e0[None].copy()
    rest, _ = lfilter([c], [1.0, -phi], w[1:], axis=0, zi=(phi * e0)[None])
    return np.concatenate([e0[None], rest])


def gear_error(q: ArrayLike, amplitude_rad: ArrayLike, phases: ArrayLike) -> Array:
    """Periodic transmission error ``(..., n)`` (rad): ``A (sin(q + φ₁) + ½ sin(2q + φ₂))``.

    ``phases`` ``(n, 2)`` (rad): the two harmonics' phases of each joint.
    """
    q = np.asarray(q, dtype=float)
    ph = np.asarray(phases, dtype=float)
    A = np.asarray(amplitude_rad, dtype=float)
    return A * (np.sin(q + ph[:, 0]) + 0.5 * np.sin(2.0 * q + ph[:, 1]))


def as_built_phases(joint_parameters: ArrayLike, n: int) -> Array:
    """Phases ``(n, 2)`` of the gear errors, fixed per as-built arm: drawn from a generator seeded by
    the arm's own (as-built, seed-dependent) joint parameters, so every placement of one arm agrees
    and two seeds' arms differ. (A twin that passes its rng would draw them directly.)"""
    import hashlib

    key = hashlib.sha256(np.ascontiguousarray(joint_parameters, dtype=float).tobytes()).digest()
    rng = np.random.default_rng(int.from_bytes(key[:8], "little"))
    return rng.uniform(0.0, 2.0 * np.pi, (n, 2))
