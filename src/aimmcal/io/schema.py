"""File formats declared once: a :class:`Schema` of :class:`Field` s (key, type, unit, range, default, doc).

A schema is the one place a format's keys (YAML) or columns (CSV) are written down. It drives

* :func:`validate`, the one validator of a YAML document: unknown keys, missing required keys,
  types, sizes and ranges, each refused with a one-line :class:`~aimmcal.errors.DataError`
  naming the file, the line (from the YAML text, when given) and the key path;
* :meth:`Schema.value`, which a parser uses to read a checked value (or its default);
* :func:`markdown_table`, the format's table in ``docs/formats.md`` (a test keeps the two equal).

Key paths are dotted; ``[]`` stands for every item of a list (``stations[].xyz``) and ``<name>``
for every key of a mapping whose keys are names (``network.observation_stations.<name>``).
A field's ``range`` bounds the value of a number and the entry count of a list, a mapping, a
vector or a text (``None`` for an open side); ``range_open`` excludes the lower bound.

Examples
--------
>>> s = Schema("demo", (Field("size", "int", range=(1, 10), default=3, doc="how many"),))
>>> s.value({}, "size", "f.yaml")
3
>>> validate(s, {"size": 0}, "f.yaml", text="size: 0\\n")
Traceback (most recent call last):
...
aimmcal.errors.DataError: f.yaml:1: size: expected an integer from 1 to 10, got 0
"""

from __future__ import annotations

import contextlib
import math
import re
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import yaml

from aimmcal.errors import DataError

__all__ = [
    "REQUIRED",
    "TYPES",
    "Field",
    "Schema",
    "located",
    "markdown_table",
    "render_tables",
    "validate",
    "yaml_line",
]


class _Required:
    """The default of a field that must be given."""

    def __repr__(self) -> str:
        return "REQUIRED"


#: Default of a required field.
REQUIRED: Any = _Required()

#: The value types a field may have, and how the docs name them.
TYPES = {
    "number": "number",
    "int": "integer",
    "str": "text",
    "text": "text",
    "name": "name",
    "bool": "true/false",
    "choice": "one of",
    "vector": "list of numbers",
    "points": "list of [x, y, z]",
    "list": "list",
    "mapping": "mapping",
    "pose": "{xyz, rpy}",
    "any": "see meaning",
}


@dataclass(frozen=True)
class Field:
    """One key of a YAML format or one column of a CSV format.

    Attributes
    ----------
    key : str
        Dotted key path (module docs); for a CSV format the column name (``q1 … qn`` for a family).
    type : str
        One of :data:`TYPES`.
    unit : str
        The unit in the file (``mm``, ``deg``, ``µm``, ``px``, ``h``); empty when none.
    range : (low, high), optional
        Inclusive bounds of a number, or of the entry count of a list, mapping, vector or text.
    default : Any
        The value when the key is absent; :data:`REQUIRED` when it must be given, ``None`` when
        it is optional without a default.
    doc : str
        One line for the docs table.
    choices : tuple
        The accepted values of a ``choice``.
    size : int, optional
        The exact length of a ``vector``.
    range_open : bool
        The lower bound of ``range`` is excluded (``(0, 1e6]``).
    nullable : bool
        ``null`` stands for the default (``budget: null``).
    check : callable, optional
        ``check(value, where) -> value``: a further check (names, file references), run after the type.
    """

    key: str
    type: str
    unit: str = ""
    range: tuple[float | None, float | None] | None = None
    default: Any = None
    doc: str = ""
    choices: tuple[Any, ...] = ()
    size: int | None = None
    range_open: bool = False
    nullable: bool = False
    check: Callable[[Any, str], Any] | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.type not in TYPES:
            raise ValueError(f"unknown field type {self.type!r} of {self.key!r}")

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    @property
    def name(self) -> str:
        """The last part of the key (``branches`` of ``procedure.branches``)."""
        return re.split(r"\.|\[\]", self.key)[-1] or self.key

    def range_text(self) -> str:
        """The range as the docs write it: ``1 … 16``, ``(0, 1e+06]``, ``≥ 0``."""
        if self.range is None:
            return ""
        lo, hi = self.range
        if self.range_open:
            return f"({_g(lo)}, {_g(hi)}]" if hi is not None else f"> {_g(lo)}"
        if lo is None:
            return f"≤ {_g(hi)}"
        if hi is None:
            return f"≥ {_g(lo)}"
        return f"{_g(lo)} … {_g(hi)}"


def _g(v: float | None) -> str:
    if v is None:
        return ""
    if float(v).is_integer() and abs(v) < 1e5:
        return str(int(v))
    return f"{v:g}"


@dataclass(frozen=True)
class Schema:
    """A file format: its name, its fields in docs order, and (YAML) the ``format`` word it carries.

    ``kind``: ``"yaml"`` (keys) or ``"csv"`` (columns; a field is a column or a family of them).
    """

    name: str
    fields: tuple[Field, ...]
    format: str | None = None
    kind: str = "yaml"

    def __post_init__(self) -> None:
        keys = [f.key for f in self.fields]
        if len(set(keys)) != len(keys):
            raise ValueError(f"schema {self.name}: a key is declared twice")

    def field(self, key: str) -> Field:
        """The field of ``key`` (a key path with ``[]`` / ``<name>``)."""
        for f in self.fields:
            if f.key == key:
                return f
        raise KeyError(f"{self.name} has no key {key!r}")

    def children(self, parent: str) -> tuple[Field, ...]:
        """The fields directly below ``parent`` (``""`` for the top level, ``stations[]`` for a list item)."""
        prefix = f"{parent}." if parent else ""
        return tuple(f for f in self.fields if f.key.startswith(prefix) and _is_child(f.key[len(prefix) :]))

    def keys(self, parent: str = "") -> frozenset[str]:
        """The keys allowed in the mapping at ``parent``."""
        return frozenset(f.name for f in self.children(parent))

    def value(self, mapping: Mapping[str, Any], key: str, where: str) -> Any:
        """``mapping``'s entry for field ``key`` (its last part), checked; the default when absent."""
        f = self.field(key)
        if f.name not in mapping:
            if f.required:
                raise DataError(f"missing key {f.name!r}", source=where)
            return f.default
        return check_value(f, mapping[f.name], f"{where}.{f.name}" if where else f.name)


def _is_child(rest: str) -> bool:
    """``rest`` is one key part: no further ``.`` (outside ``<...>``) and no ``[]``."""
    return bool(rest) and "." not in re.sub(r"<[^>]*>", "", rest) and "[]" not in rest


def _number(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)


def _count_ok(n: int, f: Field) -> bool:
    lo, hi = f.range if f.range is not None else (None, None)
    return (lo is None or n >= lo) and (hi is None or n <= hi)


def _count_error(n: int, f: Field, where: str, what: str) -> DataError:
    lo, hi = f.range or (None, None)
    if hi is not None and n > hi:
        return DataError(f"{n} {what}, more than the limit of {_g(hi)}", source=where)
    noun = {"entries": "entry", "points": "point", "numbers": "number"}.get(what, what) if lo == 1 else what
    return DataError(f"expected at least {_g(lo)} {noun}, got {n}", source=where)


def check_value(f: Field, v: Any, where: str) -> Any:
    """``v`` checked against field ``f`` (type, size, range, choices, ``check``); an ``int`` field gives an int."""
    if v is None and f.nullable:
        return f.default
    v = _CHECKS[f.type](f, v, where)
    return f.check(v, where) if f.check is not None else v


def _check_number(f: Field, v: Any, where: str) -> Any:
    if not _number(v):
        raise DataError(f"expected a finite number, got {v!r}", source=where)
    lo, hi = f.range or (None, None)
    low_ok = lo is None or (v > lo if f.range_open else v >= lo)
    if not (low_ok and (hi is None or v <= hi)):
        bound = f.range_text()
        bound = f"in {bound}" if bound.startswith("(") or "…" in bound else bound
        raise DataError(f"expected a value {bound}{' ' + f.unit if f.unit else ''}, got {v!r}", source=where)
    return v


def _check_int(f: Field, v: Any, where: str) -> int:
    lo, hi = f.range or (None, None)
    if not (_number(v) and float(v).is_integer()) or not _count_ok(int(v), f):
        span = f"from {_g(lo)} to {_g(hi)}" if lo is not None and hi is not None else f.range_text()
        raise DataError(f"expected an integer {span}, got {v!r}".rstrip(), source=where)
    return int(v)


def _check_str(f: Field, v: Any, where: str) -> str:
    if not isinstance(v, str):
        raise DataError(f"expected text, got {type(v).__name__}", source=where)
    if f.range is not None and not _count_ok(len(v), f):
        raise DataError(f"expected a text of at most {_g(f.range[1])} characters, got {len(v)}", source=where)
    return v


def _check_bool(f: Field, v: Any, where: str) -> bool:
    if not isinstance(v, bool):
        raise DataError(f"expected true or false, got {v!r}", source=where)
    return v


def _check_choice(f: Field, v: Any, where: str) -> Any:
    if isinstance(v, bool) or v not in f.choices:
        raise DataError(f"expected one of {', '.join(map(str, f.choices))}, got {v!r}", source=where)
    return v


def _check_vector(f: Field, v: Any, where: str) -> list[float]:
    n = f.size
    if not isinstance(v, list) or not all(_number(x) for x in v) or (n is not None and len(v) != n):
        raise DataError(f"expected a list of {n if n is not None else 'finite'} finite numbers, got {v!r}", source=where)
    if f.range is not None and n is None and not _count_ok(len(v), f):
        raise _count_error(len(v), f, where, "numbers")
    return v


def _check_points(f: Field, v: Any, where: str) -> list:
    if not isinstance(v, list):
        raise DataError(f"expected a list of [x, y, z], got {type(v).__name__}", source=where)
    if f.range is not None and f.range[1] is not None and len(v) > f.range[1]:
        raise _count_error(len(v), f, where, "entries")
    for i, p in enumerate(v):
        if not isinstance(p, list) or len(p) != 3 or not all(_number(x) for x in p):
            raise DataError(f"expected [x, y, z] (3 finite numbers), got {p!r}", source=f"{where}[{i}]")
    if not _count_ok(len(v), f):
        raise _count_error(len(v), f, where, "points")
    return v


def _check_list(f: Field, v: Any, where: str) -> list:
    if not isinstance(v, list):
        raise DataError(f"expected a list, got {type(v).__name__}", source=where)
    if not _count_ok(len(v), f):
        raise _count_error(len(v), f, where, "entries")
    return v


def _check_mapping(f: Field, v: Any, where: str) -> dict:
    if not isinstance(v, dict):
        raise DataError(f"expected a mapping, got {type(v).__name__}", source=where)
    if not _count_ok(len(v), f):
        raise _count_error(len(v), f, where, "entries")
    return v


def _check_pose(f: Field, v: Any, where: str) -> dict:
    if not isinstance(v, dict) or set(v) - {"xyz", "rpy"} or "xyz" not in v:
        raise DataError("expected {xyz: [x, y, z], rpy: [rx, ry, rz]}", source=where)
    for k in ("xyz", "rpy"):
        if k in v:
            _check_vector(Field(k, "vector", size=3), v[k], f"{where}.{k}")
    return v


_CHECKS: dict[str, Callable[[Field, Any, str], Any]] = {
    "number": _check_number,
    "int": _check_int,
    "str": _check_str,
    "text": _check_str,
    "name": _check_str,
    "bool": _check_bool,
    "choice": _check_choice,
    "vector": _check_vector,
    "points": _check_points,
    "list": _check_list,
    "mapping": _check_mapping,
    "pose": _check_pose,
    "any": lambda f, v, where: v,
}


# ------------------------------------------------------------------------------------ the validator
def validate(schema: Schema, data: Any, source: str, *, text: str | None = None, key: str = "") -> None:
    """Check a YAML document against ``schema``: unknown and missing keys, types, sizes, ranges.

    Errors are one line ``file:line: key.path: what was expected, what came`` (the line when
    ``text``, the document's YAML, is given; :func:`located`). ``key``: check only the part of
    the document at this (top-level) key, ``data`` being its value.
    """
    with located(source, text):
        if key:
            _walk(schema, schema.field(key), data, source, key)
            return
        if not isinstance(data, dict):
            raise DataError(f"expected a mapping of key: value, got {type(data).__name__}", source=source)
        _walk_mapping(schema, data, "", source, "")


def _walk_mapping(schema: Schema, d: dict, pattern: str, source: str, path: str) -> None:
    children = schema.children(pattern)
    wild = next((f for f in children if f.name.startswith("<")), None)
    where = f"{source}: {path}" if path else source
    if wild is None:
        allowed = sorted(f.name for f in children)
        unknown = sorted(str(k) for k in d if k not in allowed)
        if unknown:
            raise DataError(f"unknown key(s) {unknown} (expected some of {allowed})", source=where)
        missing = [f.name for f in children if f.required and f.name not in d]
        if missing:
            shown = f"key {missing[0]!r}" if len(missing) == 1 else f"keys {missing}"
            raise DataError(f"missing {shown}", source=where)
    for k, v in d.items():
        f = wild if wild is not None else schema.field(f"{pattern}.{k}" if pattern else str(k))
        _walk(schema, f, v, source, f"{path}.{k}" if path else str(k))


def _walk(schema: Schema, f: Field, v: Any, source: str, path: str) -> None:
    where = f"{source}: {path}"
    if f.name.startswith("<") and not str(path.rsplit(".", 1)[-1]).strip():
        raise DataError("expected a non-empty name", source=where)
    check_value(f, v, where)
    if isinstance(v, dict) and schema.children(f.key):
        _walk_mapping(schema, v, f.key, source, path)
    elif isinstance(v, list) and schema.children(f"{f.key}[]"):
        for i, item in enumerate(v):
            if not isinstance(item, dict):
                raise DataError(f"expected a mapping, got {type(item).__name__}", source=f"{where}[{i}]")
            _walk_mapping(schema, item, f"{f.key}[]", source, f"{path}[{i}]")


# ------------------------------------------------------------------------------------ line numbers
_PART = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def yaml_line(text: str, path: str) -> int | None:
    """The 1-based line of key path ``path`` (``stations[2].xyz``) in YAML ``text``: of the deepest
    part found (a missing key: its mapping's line); None when the text holds none of it.

    >>> yaml_line("a:\\n  b: [1, 2]\\n  c:\\n    - {d: 1}\\n    - {d: 2}\\n", "a.c[1].d")
    5
    """
    try:
        node = yaml.compose(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError:
        return None
    line = None
    for name, index in _PART.findall(path):
        if isinstance(node, yaml.MappingNode) and name:
            hit = next(((k, v) for k, v in node.value if str(k.value) == name), None)
            if hit is None:
                break
            line, node = hit[0].start_mark.line + 1, hit[1]
        elif isinstance(node, yaml.SequenceNode) and index and int(index) < len(node.value):
            node = node.value[int(index)]
            line = node.start_mark.line + 1
        else:
            break
    return line


@contextlib.contextmanager
def located(source: str, text: str | None) -> Iterator[None]:
    """Add the YAML line to a :class:`DataError` raised inside whose source is ``"source: key.path"``.

    ``source: stations[2].xyz: message`` becomes ``source:14: stations[2].xyz: message``; other
    errors pass unchanged.
    """
    try:
        yield
    except DataError as exc:
        where = exc.source or ""
        prefix = f"{source}: "
        if not text or not where.startswith(prefix):
            raise
        path = where[len(prefix) :]
        line = yaml_line(text, path)
        if line is None:
            raise
        message = str(exc)[len(where) + 2 :]
        raise DataError(message, source=f"{source}:{line}: {path}") from None


# ------------------------------------------------------------------------------------ docs
def markdown_table(schema: Schema) -> str:
    """The docs table of ``schema``: one row per field (key, type, unit, range, default, meaning)."""
    first = "column" if schema.kind == "csv" else "key"
    rows = [f"| {first} | type | unit | range | default | meaning |", "|---|---|---|---|---|---|"]
    for f in schema.fields:
        kind = TYPES[f.type]
        if f.type == "choice":
            kind = "one of " + ", ".join(f"`{c}`" for c in f.choices)
        elif f.type == "vector" and f.size:
            kind = f"[{f.size} numbers]"
        default = "required" if f.required else ("" if f.default is None else f"`{_default_text(f.default)}`")
        cells = [f"`{f.key}`", kind, f.unit, f.range_text(), default, f.doc.replace("|", "\\|")]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def _default_text(v: Any) -> str:
    if v == "":
        return '""'
    if isinstance(v, float):
        return _g(v)
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_default_text(x)}" for k, x in v.items()) + "}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_default_text(x) for x in v) + "]"
    return str(v)


_BLOCK = re.compile(r"(<!-- schema: (\w+) -->\n)(.*?)(<!-- /schema -->)", re.S)


def render_tables(text: str, schemas: Mapping[str, Schema]) -> str:
    """``text`` (markdown) with every ``<!-- schema: NAME -->`` … ``<!-- /schema -->`` block replaced
    by :func:`markdown_table` of ``schemas[NAME]``."""

    def table(m: re.Match[str]) -> str:
        return m.group(1) + markdown_table(schemas[m.group(2)]) + m.group(4)

    return _BLOCK.sub(table, text)
