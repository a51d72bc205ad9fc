"""The on-line study (``experiment: online``): many simulated ``aimmcal run`` calibrations.

Each run is the on-line procedure of ``aimmcal run`` in the digital twin of one workshop layout
(a workshop file, or the built-in paper workshop), under one error profile (``ideal``,
``paper-spec``, or the workshop file's own ``errors:`` section) and one procedure plan (``all``
configurations, or the ``designed`` I-optimal order cut at a ``budget``), each grid cell repeated
``replicates`` times with a different seed. The file format is in ``docs/study.md`` ("On-line
studies"); every problem is one :class:`~aimmcal.errors.DataError` naming the study file and the
key (``layouts.yaml: grid.workshop[1]: no such workshop file 'b.yaml' (relative to /data)``).

Workshop files are read once here, when the study is read (every problem refused before any
run), and again by each run (:mod:`aimmcal.study.online_task`) through the function
``aimmcal run`` uses, after checking that the file still has the SHA-256 seen here.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from aimmcal.errors import AimmcalError, DataError
from aimmcal.io.yaml_io import dump_yaml
from aimmcal.study.spec import FORMAT, LIMITS, _int, _keys, _list, _unique, _where, _word, study_header

__all__ = [
    "BUILTIN",
    "ERRORS",
    "ONLINE_AXES",
    "PLANS",
    "WEIGHTINGS",
    "OnlineRunSpec",
    "OnlineStudySpec",
    "WorkshopRef",
    "expand_online",
    "fewer_stations_workshop",
    "online_from_mapping",
]

#: The grid axes of an on-line study, in the order the grid is expanded (the last varies fastest).
ONLINE_AXES = ("workshop", "errors", "plan", "budget")

#: ``grid.workshop`` value that stands for the built-in paper workshop (``aimmcal run`` without a file).
BUILTIN = "builtin"

#: ``grid.errors`` values: the two profiles, or the workshop file's ``errors:`` section (else paper-spec).
ERRORS = ("ideal", "paper-spec", "workshop")

#: ``grid.plan`` values (``aimmcal run --plan``).
PLANS = ("all", "designed")

#: ``fixed.weighting`` values (``aimmcal run --weighting``).
WEIGHTINGS = ("full", "station", "diagonal")

_TOP = ("format", "name", "description", "seed", "experiment", "replicates", "grid", "fixed")
_FIXED = ("weighting", "vce")
_BUILTIN_NAME = "paper-default"


@dataclass(frozen=True)
class WorkshopRef:
    """One value of ``grid.workshop``: where the file is and what it held when the study was read.

    ``label`` is the value as written in the study file (``builtin`` or a path relative to the
    study file); ``path`` the absolute path (None for the built-in workshop); ``sha256`` of the
    file's bytes ("" for the built-in); ``name`` and ``stations`` (base stations) of the workshop.
    """

    label: str
    path: str | None
    sha256: str
    name: str
    stations: int

    def to_dict(self) -> dict:
        return {"path": self.path, "sha256": self.sha256 or None, "name": self.name, "stations": self.stations}


@dataclass(frozen=True)
class OnlineStudySpec:
    """A validated on-line study (see module docs and ``docs/study.md``).

    Attributes
    ----------
    grid : mapping of axis name to tuple
        ``workshop`` (labels, see :class:`WorkshopRef`), ``errors`` (:data:`ERRORS`), ``plan``
        (:data:`PLANS`), ``budget`` (configurations of a designed plan, int, or None for the
        workshop file's ``procedure.budget``).
    workshops : mapping of label to WorkshopRef
    weighting : str
        ``aimmcal run --weighting``.
    vce : bool
        Variance-component estimation when the χ² test fails (``aimmcal run`` without ``--no-vce``).
    """

    name: str
    seed: int = 0
    replicates: int = 1
    grid: Mapping[str, tuple] = field(default_factory=lambda: MappingProxyType({}))
    workshops: Mapping[str, WorkshopRef] = field(default_factory=lambda: MappingProxyType({}))
    weighting: str = "full"
    vce: bool = True
    description: str = ""
    text: str = ""
    source: str = "study"
    experiment: str = "online"

    def axis_values(self, axis: str) -> tuple:
        return tuple(self.grid[axis])

    def cell_list(self) -> list[dict]:
        """The grid cells in expansion order: the product of :data:`ONLINE_AXES`, except that the
        ``all`` plan takes no budget (one cell with ``budget`` None per workshop × errors)."""
        cells, seen = [], set()
        for values in itertools.product(*(self.grid[a] for a in ONLINE_AXES)):
            cell = dict(zip(ONLINE_AXES, values, strict=True))
            if cell["plan"] == "all":
                cell["budget"] = None
            key = tuple(cell.values())
            if key not in seen:
                seen.add(key)
                cells.append(cell)
        return cells

    @property
    def cells(self) -> int:
        return len(self.cell_list())

    @property
    def n_runs(self) -> int:
        return self.cells * self.replicates

    def to_dict(self) -> dict:
        """The study as a mapping in the file's form."""
        doc: dict[str, Any] = {"format": FORMAT, "name": self.name}
        if self.description:
            doc["description"] = self.description
        doc.update(
            {
                "seed": self.seed,
                "experiment": "online",
                "replicates": self.replicates,
                "grid": {a: list(self.grid[a]) for a in ONLINE_AXES},
                "fixed": {"weighting": self.weighting, "vce": self.vce},
            }
        )
        return doc


@dataclass(frozen=True)
class OnlineRunSpec:
    """One simulated on-line calibration: everything a worker needs (see :class:`WorkshopRef`).

    ``budget`` is the study's value (None: the workshop file's ``procedure.budget``; always None
    for the ``all`` plan).
    """

    index: int
    seed: int
    replicate: int
    workshop: str
    workshop_path: str | None
    workshop_sha256: str
    errors: str
    plan: str
    budget: int | None
    weighting: str
    vce: bool
    study_seed: int

    @property
    def params(self) -> dict:
        """The grid values of this run (and its replicate): the JSON ``params`` object."""
        return {
            "workshop": self.workshop,
            "errors": self.errors,
            "plan": self.plan,
            "budget": self.budget,
            "replicate": self.replicate,
        }


def file_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 (hex) of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _workshop(v: Any, key: str, source: str, folder: Path, errors: tuple[str, ...]) -> WorkshopRef:
    from aimmcal.simulation.workshop import load_workshop_and_simulation

    if not isinstance(v, str) or not v.strip() or not v.isprintable():
        raise DataError(f"expected {BUILTIN!r} or a workshop file path, got {v!r}", source=_where(source, key))
    path = None if v == BUILTIN else (folder / v).resolve()
    if path is not None and not path.is_file():
        raise DataError(f"no such workshop file {v!r} (relative to {folder})", source=_where(source, key))
    for profile in errors:  # each profile the grid asks for: the file's errors: section is read with "workshop"
        try:
            ws, sim = load_workshop_and_simulation(path, errors=None if profile == "workshop" else profile)
        except AimmcalError as exc:
            raise DataError(" ".join(str(exc).split()), source=_where(source, key)) from None
        if sim is None:
            raise DataError(
                f"{v}: no 'simulation.truth' (a study simulates the workshop, see docs/workshop.md)", source=_where(source, key)
            )
    return WorkshopRef(
        label=v,
        path=None if path is None else str(path),
        sha256="" if path is None else file_sha256(path),
        name=ws.name,
        stations=len(ws.stations),
    )


def _budget(v: Any, key: str, source: str) -> int | None:
    return None if v is None else _int(v, key, source, "budget")


def online_from_mapping(
    doc: Any, *, source: str = "study", text: str | None = None, folder: str | os.PathLike[str] | None = None
) -> OnlineStudySpec:
    """An :class:`OnlineStudySpec` from the content of a study file with ``experiment: online``.

    ``folder`` is where relative workshop paths are resolved (default: the folder of ``source``
    when it names a YAML file, else the working directory).
    """
    doc = _keys(doc, _TOP, source, "")
    if "format" in doc and doc["format"] != FORMAT:
        raise DataError(f"expected {FORMAT!r}, got {doc['format']!r}", source=_where(source, "format"))
    if folder is None:
        folder = Path(source).parent if source.endswith((".yaml", ".yml")) else Path.cwd()
    folder = Path(folder).resolve()
    name, description, seed, replicates = study_header(doc, source)
    grid_raw = _keys(doc.get("grid", {}), ONLINE_AXES, source, "grid")

    def axis(a: str, default: list, parse) -> tuple:
        raw = _list(grid_raw.get(a, default), f"grid.{a}", source)
        return _unique(tuple(parse(v, f"grid.{a}[{i}]") for i, v in enumerate(raw)), f"grid.{a}", source)

    errors = axis("errors", ["paper-spec"], lambda v, k: _word(v, k, source, ERRORS))
    plan = axis("plan", ["all"], lambda v, k: _word(v, k, source, PLANS))
    budget = axis("budget", [None], lambda v, k: _budget(v, k, source))
    if "designed" not in plan and any(b is not None for b in budget):
        raise DataError("a budget limits the designed plan: grid.plan has no 'designed'", source=_where(source, "grid.budget"))
    labels = axis("workshop", [BUILTIN], lambda v, k: v)
    refs = {lab: _workshop(lab, f"grid.workshop[{i}]", source, folder, errors) for i, lab in enumerate(labels)}
    fixed = _keys(doc.get("fixed", {}), _FIXED, source, "fixed")
    weighting = _word(fixed.get("weighting", "full"), "fixed.weighting", source, WEIGHTINGS)
    vce = fixed.get("vce", True)
    if not isinstance(vce, bool):
        raise DataError(f"expected true or false, got {vce!r}", source=_where(source, "fixed.vce"))
    grid = {"workshop": labels, "errors": errors, "plan": plan, "budget": budget}
    spec = OnlineStudySpec(
        name=name,
        seed=seed,
        replicates=replicates,
        grid=MappingProxyType(grid),
        workshops=MappingProxyType(refs),
        weighting=weighting,
        vce=vce,
        description=description,
        source=source,
    )
    if spec.n_runs > LIMITS["runs"][1]:
        raise DataError(f"{spec.n_runs} runs, more than the limit of {LIMITS['runs'][1]:g}", source=_where(source, "grid"))
    from dataclasses import replace

    return replace(spec, text=dump_yaml(spec.to_dict(), sort_keys=False) if text is None else text)


def expand_online(spec: OnlineStudySpec, total: int) -> tuple[OnlineRunSpec, ...]:
    """The first ``total`` runs of ``spec`` (replicates the outer loop, as :func:`aimmcal.study.grid.expand`)."""
    from aimmcal.study.grid import run_seed

    cells = spec.cell_list()
    out = []
    for index in range(total):
        replicate, c = divmod(index, len(cells))
        cell = cells[c]
        ref = spec.workshops[cell["workshop"]]
        out.append(
            OnlineRunSpec(
                index=index,
                seed=run_seed(spec.seed, index),
                replicate=replicate,
                workshop=ref.label,
                workshop_path=ref.path,
                workshop_sha256=ref.sha256,
                errors=cell["errors"],
                plan=cell["plan"],
                budget=cell["budget"],
                weighting=spec.weighting,
                vce=spec.vce,
                study_seed=spec.seed,
            )
        )
    return tuple(out)


def fewer_stations_workshop(keep: Sequence[str], *, name: str, description: str = "") -> str:
    """The built-in workshop file with only the base stations ``keep`` (names), as YAML text.

    What ``aimmcal workshop --write FILE`` writes, with its ``stations:`` list cut.
    """
    from aimmcal.workflow.workshop import default_workshop_dict, workshop_yaml

    d = copy.deepcopy(default_workshop_dict())
    names = [s["name"] for s in d["stations"]]
    missing = [k for k in keep if k not in names]
    if missing:
        raise DataError(f"no station(s) {missing} in the built-in workshop (it has {', '.join(names)})", source="keep")
    d["stations"] = [s for s in d["stations"] if s["name"] in keep]
    d["name"] = name
    if description:
        d["description"] = description
    return workshop_yaml(d)


#: The stations of the ``layouts`` preset's second layout: 6 of workstation 1's 12, and workstation 2's 3.
FEWER_STATIONS = ("BS1", "BS2", "BS3", "BS4", "BS5", "BS6", "BS7", "BS8", "BS9")

#: Workshop files the on-line presets write beside their study (file name → YAML text factory).
PRESET_FILES: dict[str, dict[str, Any]] = {
    "layouts": {
        "workshops/fewer-stations.yaml": lambda: fewer_stations_workshop(
            FEWER_STATIONS,
            name="paper-default-6-stations",
            description="The built-in paper workshop with 6 base stations at workstation 1 instead of 12 (BS1-BS6), "
            "workstation 2 unchanged",
        ),
    },
}


def write_preset_files(name: str, folder: str | os.PathLike[str]) -> list[Path]:
    """Write the workshop files of preset ``name`` under ``folder``; return their paths."""
    from aimmcal.io.atomic import atomic_write_text

    out = []
    for rel, make in PRESET_FILES.get(name, {}).items():
        p = Path(folder) / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(p, make())
        out.append(p)
    return out
