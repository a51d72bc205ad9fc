"""The chain evaluated on merged constant elements, entry by entry, in cache-sized chunks.

Internal to :mod:`aimmcal.kinematics.fk`. A stretch of the chain is turned into a *plan*: every
run of consecutive elements whose value is the same for all configurations (no joint variable,
no per-configuration target point) is pre-multiplied into one constant 4×4 matrix, so a 6-axis
Hayati arm becomes ``C₀ · Rz(q₁+θ₁) · C₁ · … · Rz(q₆+θ₆) · C₆`` — 6 varying elements and 7
constants instead of 39 elements.

The running transform ``M`` (top 3 rows, ``(3, 4)`` per configuration) is kept as an array
``X`` of shape ``(4, 3, n)``: ``X[c, r, :]`` is entry ``M[r, c]`` of every configuration of the
chunk, each in its own contiguous row (structure of arrays). Right-multiplying by a constant
``C`` is then one small matrix product ``X ← Cᵀ X`` (a ``(4, 4) @ (4, 3n)`` BLAS call); a
varying rotation mixes two column rows with ``cos``/``sin``, a varying translation adds a
multiple of one column row to the last. Chunks of :data:`CHUNK` configurations keep ``X`` and the
Jacobian's per-element frames in cache.

The results equal the element-by-element product to rounding (the order of the floating-point
operations differs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aimmcal.kinematics.model import Element
from aimmcal.transforms import Array

#: Configurations per chunk: ``X`` is 96 kB, a Jacobian chunk's per-element frames about 7 MB.
CHUNK = 4096

# For a rotation about axis k, the two columns it mixes (see fk._ROT_COLUMNS).
_ROT_COLUMNS = {0: (1, 2), 1: (2, 0), 2: (0, 1)}


def elementary(kind: str, value: float) -> Array:
    """The 4×4 matrix of one elementary transform ``Rx … Tz`` (rad, mm)."""
    T = np.eye(4)
    axis = "xyz".index(kind[1])
    if kind[0] == "T":
        T[axis, 3] = value
        return T
    i, j = _ROT_COLUMNS[axis]
    c, s = np.cos(value), np.sin(value)
    T[i, i] = T[j, j] = c
    T[j, i] = s
    T[i, j] = -s
    return T


@dataclass(frozen=True)
class Step:
    """One step of a plan.

    ``kind`` is ``"C"`` (constant ``matrix``, 4×4, covering chain elements ``elements``; ``prefix[m]``
    is the product of the block's elements before its m-th, 4×4), ``"R"`` or ``"T"`` (a varying
    rotation / translation about / along ``axis``, chain element ``elements[0]``).
    """

    kind: str
    axis: int
    elements: tuple[int, ...]
    matrix: Array | None = None
    prefix: Array | None = None  # (m, 4, 4)
    columns: Array | None = None  # (4, m + r): each element's axis column (w = 0), then the rotations' origin columns
    rotations: tuple[int, ...] = ()  # chain positions of the block's rotation elements


#: Plans of the last few (chain, parameter values) pairs: a plan is a pure function of them, and building
#: one costs about as much as evaluating a small batch. Entries hold their chain tuple, so its id stays unique.
_PLANS: dict[tuple, tuple[tuple[Element, ...], tuple[Step, ...]]] = {}
_PLANS_MAX = 64


def make_plan(
    elements: tuple[Element, ...], params: Array, varying: set[int], start: int = 0, stop: int | None = None
) -> tuple[Step, ...]:
    """Merge runs of constant elements of ``elements[start:stop]`` (chain positions 0…K−1 of the slice).

    ``varying``: parameter indices whose element value depends on the configuration besides
    joint elements (per-configuration target points). Memoised on the chain's identity, the parameter
    values and ``varying`` (the result is immutable); the value-independent layout of the plan is
    memoised on the chain's identity and ``varying`` alone.
    """
    stop = len(elements) if stop is None else stop
    vary = frozenset(varying)
    key = (id(elements), start, stop, np.asarray(params, dtype=float).tobytes(), vary)
    hit = _PLANS.get(key)
    if hit is not None and hit[0] is elements:
        return hit[1]
    lkey = (id(elements), start, stop, vary)
    lhit = _LAYOUTS.get(lkey)
    if lhit is None or lhit[0] is not elements:
        if len(_LAYOUTS) >= _PLANS_MAX:
            _LAYOUTS.clear()
        lhit = _LAYOUTS[lkey] = (elements, _layout(elements[start:stop], vary))
    plan = _build_plan(lhit[1], np.asarray(params, dtype=float))
    if len(_PLANS) >= _PLANS_MAX:
        _PLANS.clear()
    _PLANS[key] = (elements, plan)
    return plan


#: Plan layouts (:func:`_layout`) by (chain identity, start, stop, varying); entries hold their chain.
_LAYOUTS: dict[tuple, tuple[tuple[Element, ...], tuple]] = {}
_EYE4 = np.eye(4)
_EYE4.setflags(write=False)


def _layout(elements: tuple[Element, ...], varying: frozenset[int]) -> tuple:
    """What a plan of ``elements`` is regardless of the parameter values: the parameter index of each
    constant element ``(m,)``; the rows, axes and mixed columns of its translations and rotations (for
    :func:`_elementary_stack`); and per step either the ready varying :class:`Step` or a constant block
    ``(rows, chain positions, slots 0…m−1, axis of each element, rotation slots, rotation chain positions)``."""
    const = [k for k, e in enumerate(elements) if e.joint is None and e.parameter not in varying]
    row = {k: i for i, k in enumerate(const)}
    axis = np.array([elements[k].axis for k in const], dtype=int)
    rot = np.array([elements[k].is_rotation for k in const], dtype=bool)
    t, r = np.flatnonzero(~rot), np.flatnonzero(rot)
    ij = np.array([_ROT_COLUMNS[0], _ROT_COLUMNS[1], _ROT_COLUMNS[2]], dtype=int)[axis[r]].reshape(-1, 2)
    stack = (np.array([elements[k].parameter for k in const], dtype=int), t, axis[t], r, ij[:, 0], ij[:, 1])
    segments: list = []
    block: list[int] = []

    def close() -> None:
        if block:
            rots = [i for i, k in enumerate(block) if elements[k].is_rotation]
            segments.append(
                (
                    tuple(row[k] for k in block),
                    tuple(block),
                    np.arange(len(block)),
                    np.array([elements[k].axis for k in block], dtype=int),
                    np.array(rots, dtype=int),
                    tuple(block[i] for i in rots),
                )
            )
            block.clear()

    for k, e in enumerate(elements):
        if k in row:
            block.append(k)
            continue
        close()
        segments.append(Step("R" if e.is_rotation else "T", e.axis, (k,)))
    close()
    return stack, tuple(segments)


def _build_plan(layout: tuple, params: Array) -> tuple[Step, ...]:
    (pidx, t, t_axis, r, ri, rj), segments = layout
    E = _elementary_stack(params[pidx], t, t_axis, r, ri, rj)
    steps: list[Step] = []
    for seg in segments:
        if isinstance(seg, Step):
            steps.append(seg)
            continue
        rows, block, slots, ax, rot, rotations = seg
        m = len(rows)
        pre = np.empty((m, 4, 4))
        pre[0] = _EYE4
        for i in range(1, m):
            np.matmul(pre[i - 1], E[rows[i - 1]], out=pre[i])
        T = pre[m - 1] @ E[rows[m - 1]]
        # each element's axis column (w = 0), then the origin column (w = 1) of the rotations
        U = np.concatenate([pre[slots, :, ax].T, pre[rot, :, 3].T], axis=1)
        for a in (pre, T, U):
            a.setflags(write=False)
        steps.append(Step("C", -1, block, T, pre, U, rotations))
    return tuple(steps)


def _elementary_stack(values: Array, t: Array, t_axis: Array, r: Array, ri: Array, rj: Array) -> Array:
    """The 4×4 matrices ``(m, 4, 4)`` of the constant elements at ``values`` (rad, mm), built at once:
    translations at rows ``t`` along ``t_axis``, rotations at rows ``r`` mixing columns ``ri``, ``rj``."""
    m = values.shape[0]
    E = np.zeros((m, 4, 4))
    E[:, [0, 1, 2, 3], [0, 1, 2, 3]] = 1.0
    E[t, t_axis, 3] = values[t]
    c, s = np.cos(values[r]), np.sin(values[r])
    E[r, ri, ri] = c
    E[r, rj, rj] = c
    E[r, rj, ri] = s
    E[r, ri, rj] = -s
    return E


def cos_sin(value: Array) -> tuple[Array, Array]:
    """``(cos v, sin v)`` from ``t = tan(v/2)``: ``((1 − t²)/(1 + t²), 2t/(1 + t²))``.

    numpy's ``tan`` is vectorised (SIMD) where ``sin`` and ``cos`` are not on many machines: this
    avoids ``np.cos`` and ``np.sin`` and is within 2 ulp of them (at v = ±π, ``t`` is ~1.6e16
    and the formulas still give −1 and ±1e-16).
    """
    t = np.tan(0.5 * value)
    t2 = t * t
    d = 1.0 / (1.0 + t2)
    s = t * d
    s *= 2.0
    t2 -= 1.0
    t2 *= -d
    return t2, s


def _start(n: int) -> Array:
    X = np.zeros((4, 3, n))
    X[0, 0] = X[1, 1] = X[2, 2] = 1.0
    return X


def _rotation_trig(plan: tuple[Step, ...], values: dict[int, Array]) -> dict[int, tuple[Array, Array]]:
    """``(cos, sin)`` rows of every varying rotation of ``plan`` by chain element, from one :func:`cos_sin` of
    all their values stacked (elementwise, so each row is what ``cos_sin`` of that row alone gives)."""
    ks = [step.elements[0] for step in plan if step.kind == "R"]
    if not ks:
        return {}
    c, s = cos_sin(np.stack([values[k] for k in ks]))
    return {k: (c[i], s[i]) for i, k in enumerate(ks)}


def _apply(X: Array, step: Step, value: Array | None, trig: dict[int, tuple[Array, Array]] | None = None) -> Array:
    """``M ← M · step`` on the entry rows ``X`` ``(4, 3, n)``; returns the (possibly new) array. ``trig``:
    the rotations' ``(cos, sin)`` from :func:`_rotation_trig` (else computed here)."""
    if step.kind == "C":
        n = X.shape[2]
        return (step.matrix.T @ X.reshape(4, 3 * n)).reshape(4, 3, n)
    if step.kind == "R":
        i, j = _ROT_COLUMNS[step.axis]
        c, s = cos_sin(value) if trig is None else trig[step.elements[0]]
        _rotate(X, i, j, c, s)
        return X
    X[3] += X[step.axis] * value
    return X


def evaluate(plan: tuple[Step, ...], values: dict[int, Array], n: int, *, position_only: bool = False) -> Array:
    """Entry rows ``X`` ``(4, 3, n)`` of the product of ``plan`` (only ``X[3]`` is valid with ``position_only``).

    ``values``: per varying chain element, its ``(n,)`` values.
    """
    X = _start(n)
    trig = _rotation_trig(plan, values)
    last = len(plan) - 1
    for s, step in enumerate(plan):
        if position_only and s == last and step.kind == "C":
            X[3] = np.tensordot(step.matrix[:, 3], X, axes=(0, 0))
        else:
            X = _apply(X, step, values.get(step.elements[0]), trig)
    return X


def frames(plan: tuple[Step, ...], values: dict[int, Array], n: int, n_elements: int) -> tuple[Array, Array, Array]:
    """World frame before each element: axis rows ``(K, 3, n)``, origin rows ``(K, 3, n)`` and the final ``X``.

    For a rotation (translation) element the axis is the world direction it rotates about (moves
    along); the origin is the world position of the frame before it, filled for rotations only.
    """
    axes = np.empty((n_elements, 3, n))
    origins = np.empty((n_elements, 3, n))
    X = _start(n)
    trig = _rotation_trig(plan, values)
    for step in plan:
        if step.kind == "C":
            k0, m = step.elements[0], len(step.elements)
            W = (step.columns.T @ X.reshape(4, 3 * n)).reshape(-1, 3, n)
            axes[k0 : k0 + m] = W[:m]
            if step.rotations:
                origins[list(step.rotations)] = W[m:]
        else:
            k = step.elements[0]
            axes[k] = X[step.axis]
            origins[k] = X[3]
        X = _apply(X, step, values.get(step.elements[0]), trig)
    return axes, origins, X


def varying_frames(plan: tuple[Step, ...], values: dict[int, Array], n: int) -> tuple[Array, Array, Array]:
    """World frame before each *varying* step of ``plan`` (in plan order): axis rows ``(m, 3, n)``, origin
    rows ``(m, 3, n)``, and the final ``X``: what :func:`frames` gives for those elements, without the
    constant blocks' per-element frames (all a joint Jacobian needs)."""
    m = sum(step.kind != "C" for step in plan)
    axes = np.empty((m, 3, n))
    origins = np.empty((m, 3, n))
    X = _start(n)
    trig = _rotation_trig(plan, values)
    i = 0
    for step in plan:
        if step.kind != "C":
            axes[i] = X[step.axis]
            origins[i] = X[3]
            i += 1
        X = _apply(X, step, values.get(step.elements[0]), trig)
    return axes, origins, X


# ------------------------------------------------------------------------------------------------------
# Element-by-element evaluation. The load's moment arms (compliance) and the twin's as-built arm are
# defined on the chain multiplied element by element (fk._right_multiply); these run the same operations
# in the same order, on entry rows X (4, 3, N), with the per-call work compiled out.

#: Programs (:func:`element_program`) of the last few (chain, element values) pairs; entries hold their
#: chain tuple, so its id stays unique.
_PROGRAMS: dict[tuple, tuple[tuple[Element, ...], tuple[Array, tuple]]] = {}


def _rotate(X: Array, i: int, j: int, c: Array | float, s: Array | float) -> None:
    """In place: columns ``i, j`` of ``X`` ← ``c·col_i + s·col_j, c·col_j − s·col_i`` (the arithmetic of
    ``fk._right_multiply``, operation for operation)."""
    Xi, Xj = X[i], X[j]
    t = Xi * s
    Xi *= c
    Xi += Xj * s
    Xj *= c
    Xj -= t


def element_program(elements: tuple[Element, ...], values: Array, ranges: list[tuple[int, int]]) -> tuple[Array, tuple]:
    """The chain ``elements[:ranges[-1][1]]`` at element values ``values`` (indexed by chain position; joint
    elements add the joint variable) compiled for :func:`run_program`: the entry rows ``(4, 3, 1)`` of the
    constant elements before the first joint element (the same for every configuration), and the
    operations after it. ``ranges`` are the ``[start, stop)`` chain positions of each joint's elements.

    Constant elements of value exactly 0 are identities and left out (their product changes at most the
    sign of a zero entry); constant rotations carry their ``cos``, ``sin`` (numpy's, as for an array).
    Memoised on the chain's identity, ``ranges`` and the values.
    """
    key = (id(elements), tuple(ranges), np.asarray(values, dtype=float).tobytes())
    hit = _PROGRAMS.get(key)
    if hit is not None and hit[0] is elements:
        return hit[1]
    X0 = _start(1)
    ops: list[tuple] = []
    start, prefix = 0, True
    for j, (_, b) in enumerate(ranges):
        for k in range(start, b):
            e = elements[k]
            v = float(values[k])
            prefix = prefix and e.joint is None
            if e.joint is not None:
                op: tuple = ("RJ" if e.is_rotation else "TJ", e.axis, v, e.joint, j)
            elif v == 0.0:
                continue
            elif e.is_rotation:
                a = np.full(1, v)
                op = ("R", *_ROT_COLUMNS[e.axis], float(np.cos(a)[0]), float(np.sin(a)[0]))
            else:
                op = ("T", e.axis, v)
            if prefix:
                run_program(X0, (op,), None, None, None, None)
            else:
                ops.append(op)
        start = b
        ops.append(("L", j))
    X0.setflags(write=False)
    program = (X0, tuple(ops))
    if len(_PROGRAMS) >= _PLANS_MAX:
        _PROGRAMS.clear()
    _PROGRAMS[key] = (elements, program)
    return program


def run_program(X: Array, ops: tuple, qf: Array | None, axes: Array | None, origins: Array | None, links: Array | None) -> None:
    """Apply ``ops`` (:func:`element_program`) to the entry rows ``X`` ``(4, 3, N)`` in place at joint values
    ``qf`` ``(N, n)``; record joint ``j``'s axis and origin rows into ``axes[j]``, ``origins[j]``
    (``(n, 3, N)``) before its element and, when ``links`` ``(n, 4, 3, N)`` is given, the rows after the
    last element of joint ``j`` into ``links[j]``."""
    # the joint rotations' cos and sin, all in one call each (elementwise: the same values row by row)
    rj = [op for op in ops if op[0] == "RJ"]
    if rj:
        V = np.stack([op[2] + qf[:, op[3]] for op in rj])
        trig = dict(zip((op[4] for op in rj), zip(np.cos(V), np.sin(V), strict=True), strict=True))
    for op in ops:
        kind = op[0]
        if kind == "R":
            _rotate(X, op[1], op[2], op[3], op[4])
        elif kind == "T":
            X[3] += X[op[1]] * op[2]
        elif kind == "L":
            if links is not None:
                links[op[1]] = X
        else:
            _, axis, v0, joint, j = op
            axes[j] = X[axis]
            origins[j] = X[3]
            if kind == "RJ":
                i, jj = _ROT_COLUMNS[axis]
                _rotate(X, i, jj, *trig[j])
            else:
                X[3] += X[axis] * (v0 + qf[:, joint])
