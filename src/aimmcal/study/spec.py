"""The study file (YAML) and the built-in presets: what to vary, what to hold, how many seeds.

A study is a grid of simulated calibrations (the paper's experiment,
:func:`aimmcal.experiments.paper.run_paper_experiment`) over measurement noise, pose counts,
pose designs and robots (the paper's Table-3 arm, or a fleet of as-built arms drawn from
tolerances), each grid cell repeated ``replicates`` times with a different seed. The file
format is in ``docs/study.md``; every problem is one :class:`~aimmcal.errors.DataError` naming
the file and the key (``study.yaml: grid.noise_mm[2]: expected a number from 0 to 100, got 'x'``).
Units: mm and degrees in the file, as everywhere on the command line. A file with
``experiment: online`` is an on-line study instead (:mod:`aimmcal.study.online`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

from aimmcal.design.criteria import CRITERIA
from aimmcal.errors import DataError
from aimmcal.experiments.paper import DESIGNS, METHODS
from aimmcal.io.formats import STUDY
from aimmcal.io.text import MAX_YAML_BYTES, read_text
from aimmcal.io.yaml_io import dump_yaml, parse_yaml

if TYPE_CHECKING:
    from aimmcal.study.online import OnlineStudySpec

__all__ = ["AXES", "EXPERIMENTS", "FORMAT", "LIMITS", "PRESETS", "FleetSpec", "StudySpec", "load_study", "parse_study", "preset"]

#: Value of the optional ``format`` key.
FORMAT = STUDY.format

#: The grid axes, in the order the grid is expanded (the last varies fastest).
AXES = tuple(f.name for f in STUDY.children("grid"))

#: Documented bounds (inclusive) of the sizes in a study file.
LIMITS: dict[str, tuple[float, float]] = {
    "seed": (0, 2**63 - 1),
    "replicates": (1, 10_000),
    "runs": (1, 1_000_000),
    "axis_values": (1, 1_000),
    "noise_mm": (0.0, 100.0),
    "poses": (1, 10_000),
    "validation": (1, 100_000),
    "candidates": (1, 1_000_000),
    "orientation_noise_deg": (0.0, 10.0),
    "fleet.size": (1, 10_000),
    "tolerance": (0.0, 1_000.0),
    "budget": (1, 10_000),
}

#: The values of ``experiment``: the paper's simulated calibration, or ``aimmcal run``'s on-line procedure.
EXPERIMENTS = ("paper", "online")

#: The keys of a study file, of ``fixed`` and of ``fleet.tolerance`` (declared in :data:`aimmcal.io.formats.STUDY`).
_TOP = tuple(f.name for f in STUDY.children(""))
_FIXED = tuple(f.name for f in STUDY.children("fixed"))
_TOLERANCES = tuple(f.name for f in STUDY.children("fleet.tolerance"))
_ROBOTS = ("paper", "fleet")


@dataclass(frozen=True)
class FleetSpec:
    """A fleet of as-built KR500 arms, drawn from the nominal model and these tolerances.

    Each tolerance is a ± bound read at coverage factor 2 (σ = tolerance / 2, as the workshop
    file reads its certificate tolerances). Lengths in mm, angles in degrees (as in the file).
    Only the parameters that the paper's Table-3 truth moves from nominal are perturbed (base,
    tool, every joint's θ, d, a, α, and β of joint 2), see :func:`aimmcal.study.fleet.fleet_robot`.
    """

    size: int = 8
    base_mm: float = 5.0
    base_deg: float = 0.05
    length_mm: float = 0.2
    angle_deg: float = 0.1
    tool_mm: float = 2.0

    def to_dict(self) -> dict:
        return {"size": self.size, "tolerance": {k: getattr(self, k) for k in _TOLERANCES}}


@dataclass(frozen=True)
class StudySpec:
    """A validated study: the grid axes, the fixed settings, the seed (see ``docs/study.md``).

    Attributes
    ----------
    name : str
    seed : int
        Study seed; run ``i`` is seeded from ``(seed, i)`` (:func:`aimmcal.study.grid.run_seed`).
    replicates : int
        Runs per grid cell (different seeds).
    grid : mapping of axis name to tuple
        ``noise_mm`` (σ per world axis, mm), ``poses``, ``design`` (``random`` or a criterion),
        ``robot`` (``paper`` or ``fleet``, which stands for every fleet member).
    validation, candidates : int
        Held-out configurations per run; candidate pool of a designed run.
    orientation_noise_deg : float
        σ of the orientations reported to the paper method's AX=YB stage (deg).
    methods : tuple of str
        Identification methods run in every run; the first fills the run's top-level numbers.
    fleet : FleetSpec or None
        Required when ``robot`` holds ``fleet``.
    text : str
        The study as YAML (the file's text, or the preset written out): stored in the run store.
    """

    name: str
    seed: int = 0
    replicates: int = 1
    grid: Mapping[str, tuple] = field(default_factory=lambda: MappingProxyType({}))
    validation: int = 200
    candidates: int = 1000
    orientation_noise_deg: float = 0.005
    methods: tuple[str, ...] = ("joint",)
    fleet: FleetSpec | None = None
    description: str = ""
    text: str = ""
    source: str = "study"

    @property
    def cells(self) -> int:
        """Number of grid cells (runs per replicate)."""
        return math.prod(len(self.axis_values(a)) for a in AXES)

    @property
    def n_runs(self) -> int:
        return self.cells * self.replicates

    def axis_values(self, axis: str) -> tuple:
        """The values of ``axis``, with ``robot: fleet`` expanded to ``fleet-0`` … ``fleet-(size-1)``."""
        values = tuple(self.grid[axis])
        if axis == "robot" and "fleet" in values:
            size = self.fleet.size if self.fleet is not None else 0
            values = tuple(x for v in values for x in ((f"fleet-{k}" for k in range(size)) if v == "fleet" else (v,)))
        return values

    def to_dict(self) -> dict:
        """The study as a mapping in the file's form (what :attr:`text` holds for a preset)."""
        doc: dict[str, Any] = {"format": FORMAT, "name": self.name}
        if self.description:
            doc["description"] = self.description
        doc.update(
            {
                "seed": self.seed,
                "experiment": "paper",
                "replicates": self.replicates,
                "grid": {a: list(self.grid[a]) for a in reversed(AXES)},
                "fixed": {
                    "validation": self.validation,
                    "candidates": self.candidates,
                    "orientation_noise_deg": self.orientation_noise_deg,
                    "methods": list(self.methods),
                },
            }
        )
        if self.fleet is not None:
            doc["fleet"] = self.fleet.to_dict()
        return doc


def _where(source: str, key: str) -> str:
    return f"{source}: {key}"


def study_header(doc: Mapping, source: str) -> tuple[str, str, int, int]:
    """The keys every study file has, validated: ``name``, ``description``, ``seed``, ``replicates``."""
    name = doc.get("name", Path(source).stem if source.endswith((".yaml", ".yml")) else "study")
    if not isinstance(name, str) or not name.strip() or len(name) > 64 or not name.isprintable():
        raise DataError(f"expected a name of 1 to 64 printable characters, got {name!r}", source=_where(source, "name"))
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise DataError(f"expected text, got {type(description).__name__}", source=_where(source, "description"))
    return (
        name,
        description,
        _int(doc.get("seed", 0), "seed", source, "seed"),
        _int(doc.get("replicates", 1), "replicates", source, "replicates"),
    )


def _keys(d: Any, allowed: tuple[str, ...], source: str, key: str) -> dict:
    where = source if not key else _where(source, key)
    if not isinstance(d, dict):
        raise DataError(f"expected a mapping, got {type(d).__name__}", source=where)
    for k in d:
        if k not in allowed:
            raise DataError(f"unknown key {k!r} (expected one of {', '.join(allowed)})", source=where)
    return d


def _int(v: Any, key: str, source: str, limit: str) -> int:
    lo, hi = LIMITS[limit]
    ok = not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v) and float(v).is_integer()
    if not ok or not lo <= v <= hi:
        raise DataError(f"expected an integer from {lo:g} to {hi:g}, got {v!r}", source=_where(source, key))
    return int(v)


def _number(v: Any, key: str, source: str, limit: str) -> float:
    lo, hi = LIMITS[limit]
    ok = not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)
    if not ok or not lo <= v <= hi:
        raise DataError(f"expected a number from {lo:g} to {hi:g}, got {v!r}", source=_where(source, key))
    return float(v)


def _word(v: Any, key: str, source: str, allowed: tuple[str, ...]) -> str:
    if not isinstance(v, str) or v not in allowed:
        raise DataError(f"expected one of {', '.join(allowed)}, got {v!r}", source=_where(source, key))
    return v


def _design(v: Any, key: str, source: str) -> str:
    word = v.upper() if isinstance(v, str) and v.upper() in CRITERIA else v
    return _word(word, key, source, DESIGNS)


def _list(v: Any, key: str, source: str) -> list:
    values = v if isinstance(v, list) else [v]
    lo, hi = LIMITS["axis_values"]
    if not lo <= len(values) <= hi:
        raise DataError(f"expected {lo:g} to {hi:g} values, got {len(values)}", source=_where(source, key))
    return values


def _unique(values: tuple, key: str, source: str) -> tuple:
    for i, v in enumerate(values):
        if v in values[:i]:
            raise DataError(f"value {v!r} given twice", source=_where(source, f"{key}[{i}]"))
    return values


def _axis(grid: dict, axis: str, source: str, default: list) -> tuple:
    raw = _list(grid.get(axis, default), f"grid.{axis}", source)
    key = f"grid.{axis}"
    if axis == "noise_mm":
        vals = tuple(_number(v, f"{key}[{i}]", source, "noise_mm") for i, v in enumerate(raw))
    elif axis == "poses":
        vals = tuple(_int(v, f"{key}[{i}]", source, "poses") for i, v in enumerate(raw))
    elif axis == "design":
        vals = tuple(_design(v, f"{key}[{i}]", source) for i, v in enumerate(raw))
    else:
        vals = tuple(_word(v, f"{key}[{i}]", source, _ROBOTS) for i, v in enumerate(raw))
    return _unique(vals, key, source)


def _fleet(d: Any, source: str) -> FleetSpec:
    d = _keys(d, ("size", "tolerance"), source, "fleet")
    size = _int(d.get("size", FleetSpec.size), "fleet.size", source, "fleet.size")
    tol = _keys(d.get("tolerance", {}), _TOLERANCES, source, "fleet.tolerance")
    values = {k: _number(tol.get(k, getattr(FleetSpec, k)), f"fleet.tolerance.{k}", source, "tolerance") for k in _TOLERANCES}
    return FleetSpec(size=size, **values)


def study_from_mapping(
    doc: Any, *, source: str = "study", text: str | None = None, folder: str | os.PathLike[str] | None = None
) -> StudySpec | OnlineStudySpec:
    """A :class:`StudySpec` from the content of a study file (see ``docs/study.md``); with
    ``experiment: online`` an :class:`~aimmcal.study.online.OnlineStudySpec` (``folder``: where its
    relative workshop paths are resolved, default the folder of ``source``)."""
    if isinstance(doc, dict) and doc.get("experiment") == "online":
        from aimmcal.study.online import online_from_mapping

        return online_from_mapping(doc, source=source, text=text, folder=folder)
    doc = _keys(doc, _TOP, source, "")
    if "format" in doc and doc["format"] != FORMAT:
        raise DataError(f"expected {FORMAT!r}, got {doc['format']!r}", source=_where(source, "format"))
    if doc.get("experiment", "paper") != "paper":
        raise DataError(f"expected one of {', '.join(EXPERIMENTS)}, got {doc['experiment']!r}", source=_where(source, "experiment"))
    name, description, seed, replicates = study_header(doc, source)
    grid_raw = _keys(doc.get("grid", {}), AXES, source, "grid")
    grid = {
        a: _axis(grid_raw, a, source, d)
        for a, d in (("robot", ["paper"]), ("design", ["random"]), ("poses", [50]), ("noise_mm", [0.1]))
    }
    fixed = _keys(doc.get("fixed", {}), _FIXED, source, "fixed")
    validation = _int(fixed.get("validation", 200), "fixed.validation", source, "validation")
    candidates = _int(fixed.get("candidates", 1000), "fixed.candidates", source, "candidates")
    orient = _number(fixed.get("orientation_noise_deg", 0.005), "fixed.orientation_noise_deg", source, "orientation_noise_deg")
    raw_methods = _list(fixed.get("methods", ["joint"]), "fixed.methods", source)
    methods = _unique(
        tuple(_word(m, f"fixed.methods[{i}]", source, METHODS) for i, m in enumerate(raw_methods)), "fixed.methods", source
    )
    fleet = _fleet(doc["fleet"], source) if "fleet" in doc else None
    if "fleet" in grid["robot"] and fleet is None:
        raise DataError("robot 'fleet' needs a 'fleet' section (size and tolerances)", source=_where(source, "grid.robot"))
    if any(d != "random" for d in grid["design"]) and candidates < max(grid["poses"]):
        raise DataError(
            f"a designed run picks its poses from the pool: expected >= the largest grid.poses "
            f"({max(grid['poses'])}), got {candidates}",
            source=_where(source, "fixed.candidates"),
        )
    spec = StudySpec(
        name=name,
        seed=seed,
        replicates=replicates,
        grid=MappingProxyType(grid),
        validation=validation,
        candidates=candidates,
        orientation_noise_deg=orient,
        methods=methods,
        fleet=fleet,
        description=description,
        text="",
        source=source,
    )
    if spec.n_runs > LIMITS["runs"][1]:
        raise DataError(f"{spec.n_runs} runs, more than the limit of {LIMITS['runs'][1]:g}", source=_where(source, "grid"))
    return _with_text(spec, dump_yaml(spec.to_dict(), sort_keys=False) if text is None else text)


def _with_text(spec: StudySpec, text: str) -> StudySpec:
    from dataclasses import replace

    return replace(spec, text=text)


def parse_study(text: str, source: str = "study", *, folder: str | os.PathLike[str] | None = None) -> StudySpec | OnlineStudySpec:
    """A study from YAML text (the package's strict YAML reader); see :func:`study_from_mapping`."""
    return study_from_mapping(parse_yaml(text, source), source=source, text=text, folder=folder)


def load_study(path: str | os.PathLike[str]) -> StudySpec | OnlineStudySpec:
    """A study from a study file (relative workshop paths of an on-line study: from its folder)."""
    text = read_text(path, max_bytes=MAX_YAML_BYTES, what="YAML")  # what load_yaml reads; the text is kept
    return parse_study(text, os.fspath(path))


#: The built-in studies (``aimmcal study --preset NAME``), as study-file mappings.
PRESETS: dict[str, dict] = {
    "paper-noise": {
        "name": "paper-noise",
        "description": "The paper's KR500 experiment (Table 3 truth, 50 random poses, both methods) over "
        "measurement noise levels and seeds.",
        "seed": 0,
        "replicates": 10,
        "grid": {"noise_mm": [0.01, 0.02, 0.05, 0.1, 0.2, 0.5], "poses": [50], "design": ["random"], "robot": ["paper"]},
        "fixed": {"validation": 200, "methods": ["joint", "paper"]},
    },
    "fleet-poses": {
        "name": "fleet-poses",
        "description": "A fleet of 8 as-built KR500 arms (default tolerances) calibrated from 20 to 200 random "
        "poses at 0.1 mm noise.",
        "seed": 0,
        "replicates": 1,
        "grid": {"noise_mm": [0.1], "poses": [20, 50, 100, 200], "design": ["random"], "robot": ["fleet"]},
        "fleet": {"size": 8},
        "fixed": {"validation": 200, "methods": ["joint"]},
    },
    "layouts": {
        "name": "layouts",
        "description": "aimmcal run in the digital twin of two workshop layouts (the built-in paper workshop, and "
        "the same with 6 instead of 12 base stations at workstation 1) under the paper-spec error "
        "budget, every configuration measured, 3 seeds.",
        "seed": 0,
        "experiment": "online",
        "replicates": 3,
        "grid": {"workshop": ["builtin", "workshops/fewer-stations.yaml"], "errors": ["paper-spec"], "plan": ["all"]},
        "fixed": {"weighting": "full", "vce": True},
    },
}


def preset(name: str, *, folder: str | os.PathLike[str] | None = None) -> StudySpec | OnlineStudySpec:
    """The built-in study ``name`` (see :data:`PRESETS`).

    An on-line preset's workshop files (:data:`aimmcal.study.online.PRESET_FILES`) are written under
    ``folder`` first (required for those presets): its study reads them from there.
    """
    if name not in PRESETS:
        raise DataError(f"unknown preset {name!r} (expected one of {', '.join(PRESETS)})", source="--preset")
    if PRESETS[name].get("experiment") == "online":
        from aimmcal.study.online import write_preset_files

        if folder is None:
            raise DataError(f"preset {name!r} writes workshop files: give the folder for them", source="--preset")
        write_preset_files(name, folder)
    return study_from_mapping(PRESETS[name], source=f"preset {name}", folder=folder)
