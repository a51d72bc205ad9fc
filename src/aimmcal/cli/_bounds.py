"""The counts rule: every count and duration option of the command line has an upper bound.

One table, :data:`BOUNDS`, holds each option's range and why (memory and time per unit, measured
on the 2-core reference machine, see docs/safety.md); one click type, :func:`bounded`, checks a
value against it when the command line is parsed, before any work, with a message naming the
option and its limit (a :class:`~aimmcal.errors.DataError`: exit 2, one line). docs/safety.md's table is
generated from :data:`BOUNDS` (:func:`bounds_markdown`; a test keeps the two equal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import click

__all__ = ["BOUNDS", "SEED_MAX", "Bound", "bounded", "bounds_markdown"]

#: Largest seed (numpy's SeedSequence takes any integer >= 0; a 64-bit signed one is stored).
SEED_MAX = 2**63 - 1


@dataclass(frozen=True)
class Bound:
    """The accepted range of one option: ``low <= value <= high`` (finite), integers or floats.

    Attributes
    ----------
    low, high : float
        Inclusive limits (``low_open``: ``low`` itself is refused).
    integer : bool
        An integer option.
    unit : str
        Unit of the value ("" for counts).
    why : str
        Where the upper limit comes from (memory and time per unit).
    """

    low: float
    high: float
    integer: bool = True
    unit: str = ""
    why: str = ""
    low_open: bool = False


_SEED = Bound(0, SEED_MAX, why="numpy seeds are integers >= 0; stored as a 64-bit integer in the run database")

#: ``"command --option"`` -> its bound. Commands use ``type=bounded("command --option")``.
BOUNDS: dict[str, Bound] = {
    "simulate --poses": Bound(1, 1_000_000, why="≈2.4 kB and ≈20 µs per pose; the CSV readers take 2 000 000 rows"),
    "simulate --validation": Bound(0, 1_000_000, why="as --poses"),
    "simulate --noise-mm": Bound(0, 100, integer=False, unit="mm", why="σ beyond 100 mm is no measurement"),
    "simulate --orientation-noise-deg": Bound(
        0, 10, integer=False, unit="deg", low_open=True, why="σ of a rotation component; 10° is no measurement"
    ),
    "calibrate --validation-fraction": Bound(0, 0.9, integer=False, why="share of the rows held out; 0.9 keeps 10 %"),
    "calibrate --orientation-sigma-deg": Bound(
        0, 10, integer=False, unit="deg", low_open=True, why="σ of a rotation component; 10° is no measurement"
    ),
    "design --poses": Bound(1, 10_000, why="the exchange step is quadratic in the poses (≈5 ms per pose at 30)"),
    "design --candidates": Bound(1, 200_000, why="≈1 kB (one 3×39 Jacobian) and ≈50 µs per candidate"),
    "design --task-count": Bound(1, 100_000, why="≈1 kB per task configuration (its Jacobian)"),
    "design --noise-mm": Bound(0, 100, integer=False, unit="mm", low_open=True, why="σ beyond 100 mm is no measurement"),
    "design --margin-deg": Bound(0, 180, integer=False, unit="deg", why="a margin beyond 180° leaves no joint range"),
    "design --min-wrist-deg": Bound(0, 180, integer=False, unit="deg", why="|q5| beyond 180° is no wrist"),
    "design --floor-mm": Bound(-100_000, 100_000, integer=False, unit="mm", why="±100 m: beyond any robot's reach"),
    "experiment paper --poses": Bound(1, 100_000, why="≈1 kB of Jacobian per pose in every iteration of the fit"),
    "experiment paper --validation": Bound(1, 1_000_000, why="≈0.2 kB and ≈10 µs per validation pose"),
    "experiment paper --candidates": Bound(1, 200_000, why="as design --candidates"),
    "experiment paper --noise-mm": Bound(0, 100, integer=False, unit="mm", why="σ beyond 100 mm is no measurement"),
    "experiment network --points": Bound(10, 2_000, why="the network adjustment is dense: memory ∝ points²"),
    "experiment network --distance-noise-um": Bound(
        0, 10_000, integer=False, unit="µm", low_open=True, why="σ beyond 10 mm is no interferometer"
    ),
    "experiment base-station --trials": Bound(2, 100_000, why="≈1 ms per trial: 100 000 trials ≈ 2 min"),
    "experiment base-station --distance-noise-um": Bound(
        0, 10_000, integer=False, unit="µm", low_open=True, why="σ beyond 10 mm is no interferometer"
    ),
    "experiment base-station --sensor-noise-um": Bound(
        0, 10_000, integer=False, unit="µm", low_open=True, why="σ beyond 10 mm is no displacement sensor"
    ),
    "experiment guidance --trials": Bound(1, 20_000, why="≈10 ms per trial: 20 000 trials ≈ 3 min"),
    "experiment guidance --render-trials": Bound(0, 1_000, why="a rendered CCD image ≈ 0.3 s and 5 MB each"),
    "study --runs": Bound(1, 1_000_000, why="the study file's own limit (a paper run ≈ 0.2 s and 10 kB of results)"),
    "study --workers": Bound(1, 256, why="local processes: each ≈ 150 MB"),
    "monitor --hours": Bound(
        0, 168, integer=False, unit="h", low_open=True, why="one week; hours × checks per hour ≤ 10 080 checks of ≈ 20 ms each"
    ),
    "monitor --checks-per-hour": Bound(1, 60, why="one check a minute at most"),
    "monitor --per-check": Bound(1, 100, why="station configurations per check; a check ≈ 4 ms per configuration"),
    "monitor --onset-h": Bound(0, 168, integer=False, unit="h", why="within the longest shift (and ≤ --hours)"),
    "monitor --drift-k": Bound(-50, 50, integer=False, unit="K", why="a hall temperature change beyond ±50 K is no hall"),
    "monitor --repeatability-urad": Bound(0, 10_000, integer=False, unit="µrad", why="10 mrad per joint is no industrial arm"),
    "monitor --prior-mm": Bound(0, 100, integer=False, unit="mm", low_open=True, why="σ of a calibrated length"),
    "monitor --prior-urad": Bound(0, 100_000, integer=False, unit="µrad", low_open=True, why="σ of a calibrated angle"),
    "monitor --budget": Bound(1, 100_000, why="as run --budget"),
    "monitor --remeasure-every": Bound(0, 10_000, why="checks between two re-measurements of the network; 0: never"),
    "run --uncertainty-map": Bound(0, 10_000, why="each Monte Carlo refit costs a fit (≈0.1 s): as uncertainty-map --draws"),
    "run --budget": Bound(1, 100_000, why="configurations measured; each ≈ 50 ms in the twin"),
    "run --target-mm": Bound(0, 1_000, integer=False, unit="mm", low_open=True, why="a predicted RMS task error"),
    "uncertainty-map --draws": Bound(0, 10_000, why="each Monte Carlo refit costs a fit (≈0.1 s)"),
    "uncertainty-map --repeatability-urad": Bound(
        0, 10_000, integer=False, unit="µrad", why="10 mrad per joint is no industrial arm"
    ),
    "process --validation-fraction": Bound(
        0, 0.9, integer=False, why="share of the first workstation's measurements held out; 0.9 keeps 10 %"
    ),
    "history --limit": Bound(0, SEED_MAX, why="a 64-bit run count"),
    "show RUN": Bound(1, SEED_MAX, why="run ids are 64-bit integers"),
    "calibrate-chain --validation-fraction": Bound(
        0, 0.9, integer=False, low_open=True, why="share of the rows held out; 0.9 keeps 10 %"
    ),
    "experiment closed-chain --seeds": Bound(1, 1_000, why="one closed-chain calibration per seed (≈2 s each)"),
    "experiment closed-chain --rows": Bound(10, 100_000, why="≈0.5 kB of loop Jacobian per row and iteration"),
    "experiment closed-chain --held-out": Bound(1, 1_000_000, why="≈0.2 kB and ≈10 µs per held-out row"),
    "--seed": _SEED,
}


class _Bounded(click.ParamType):
    """Raises :class:`~aimmcal.errors.DataError` (not click's usage error): one line, exit 2,
    ``--option: must be <= limit, got value (limit: why)``."""

    def __init__(self, key: str, bound: Bound) -> None:
        self.key, self.bound = key, bound
        self.name = "integer" if bound.integer else "float"
        self.option = key.split()[-1]

    def _fail(self, message: str) -> None:
        from aimmcal.errors import DataError

        raise DataError(message, source=self.option)

    def convert(self, value, param, ctx):
        b = self.bound
        if isinstance(value, bool):
            self._fail(f"expected a number, got {value!r}")
        if b.integer:
            try:
                v = value if isinstance(value, int) else int(str(value).strip())
            except ValueError:
                self._fail(f"must be an integer, got {value!r}")
        else:
            try:
                v = float(value)
            except (TypeError, ValueError):
                self._fail(f"must be a number, got {value!r}")
            if not math.isfinite(v):
                self._fail(f"must be a finite number, got {value!r}")
        unit = f" {b.unit}" if b.unit else ""
        if v < b.low or (b.low_open and v == b.low):
            self._fail(f"must be {'>' if b.low_open else '>='} {_fmt(b.low)}{unit}, got {value}")
        if v > b.high:
            self._fail(f"must be <= {_fmt(b.high)}{unit}, got {value} (limit: {b.why})")
        return v

    def get_metavar(self, param, ctx=None):  # click >= 8.2 passes ctx
        return "INTEGER" if self.bound.integer else "FLOAT"


def _fmt(v: float) -> str:
    if isinstance(v, int) or float(v).is_integer() and abs(v) < 1e15:
        return f"{int(v):,}".replace(",", " ")
    return f"{v:g}"


def bounded(key: str) -> click.ParamType:
    """The click type of option ``key`` (``"simulate --poses"``, or ``"--seed"`` for every seed) from :data:`BOUNDS`."""
    return _Bounded(key, BOUNDS[key])


def bounds_markdown() -> str:
    """The table of :data:`BOUNDS` as Markdown (docs/safety.md holds it verbatim)."""
    lines = ["| option | range | unit | why this limit |", "|---|---|---|---|"]
    for key, b in BOUNDS.items():
        lo = f"> {_fmt(b.low)}" if b.low_open else f"≥ {_fmt(b.low)}"
        what = "integer" if b.integer else "finite"
        lines.append(f"| `{key}` | {lo}, ≤ {_fmt(b.high)} ({what}) | {b.unit or '—'} | {b.why} |")
    return "\n".join(lines) + "\n"
