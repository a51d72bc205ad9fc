"""The one YAML reader of the package: safe, bounded, strict.

Every YAML file aimmcal reads (workshop, robot, camera files, UR calibration files) goes
through :func:`load_yaml` / :func:`parse_yaml`, which use :class:`StrictLoader`, a
``yaml.SafeLoader`` that

* refuses anchors and aliases (``&a`` / ``*a``) up front, so an alias bomb ("billion laughs")
  never expands;
* refuses a key given twice in one mapping, naming the key and both lines (PyYAML keeps the
  last one silently);
* reads ``1e3`` and ``1e-3`` as numbers (the YAML 1.2 float rule; PyYAML's YAML 1.1 rule
  needs a dot: ``1.0e3``);
* refuses nesting deeper than :data:`MAX_DEPTH` and lines longer than
  :data:`~aimmcal.io.text.MAX_YAML_LINE_CHARS`;

and files are read with :func:`aimmcal.io.text.read_text`: at most
:data:`~aimmcal.io.text.MAX_YAML_BYTES`, strict UTF-8 (a BOM is accepted), no binary. Every
problem is one :class:`~aimmcal.errors.DataError` naming the file and the line.
"""

from __future__ import annotations

import os
import re
from typing import Any

import yaml

from aimmcal.errors import DataError
from aimmcal.io.text import MAX_YAML_BYTES, MAX_YAML_LINE_CHARS, read_text

__all__ = ["MAX_DEPTH", "StrictLoader", "dump_yaml", "load_yaml", "parse_yaml"]

#: Deepest nesting of lists and mappings accepted (a workshop file needs 5).
MAX_DEPTH = 32

_FLOAT_12 = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |[-+]?\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
    re.X,
)


class _Refused(yaml.YAMLError):
    def __init__(self, problem: str, mark: Any) -> None:
        super().__init__(problem)
        self.problem = problem
        self.problem_mark = mark


class _NoDuplicateKeys:
    """Constructor mix-in: a key given twice in one mapping is an error naming the key and both lines."""

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            seen: dict[Any, int] = {}
            for key_node, _ in node.value:
                if not isinstance(key_node, yaml.ScalarNode):
                    continue  # an unhashable key: the base class reports it
                key = self.construct_object(key_node, deep=False)
                if key in seen:
                    raise _Refused(f"duplicate key {key!r} (first at line {seen[key]})", key_node.start_mark)
                seen[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)


class StrictLoader(_NoDuplicateKeys, yaml.SafeLoader):
    """``yaml.SafeLoader`` without anchors/aliases or duplicate keys, bounded depth, YAML 1.2 floats."""

    _depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        event = self.peek_event()
        _check_event(event, self._depth + 1)
        self._depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


#: Explicit tags accepted (``!!str 12`` and the like); ``!!binary``, ``!!set``, ``!!timestamp``,
#: ``!!omap``, ``!!python/...`` and local ``!tags`` are refused: no aimmcal file holds them, and
#: the safe loader would turn them into bytes, sets or dates that no reader expects.
ALLOWED_TAGS = frozenset(f"tag:yaml.org,2002:{t}" for t in ("str", "int", "float", "bool", "null", "seq", "map")) | {"!"}


def _check_event(event: Any, depth: int) -> None:
    tag = getattr(event, "tag", None)
    if tag is not None and tag not in ALLOWED_TAGS:
        shown = tag.replace("tag:yaml.org,2002:", "!!")
        raise _Refused(f"the tag {shown} is not allowed (plain values, lists and mappings only)", event.start_mark)
    if isinstance(event, yaml.AliasEvent):
        raise _Refused(f"aliases (*{event.anchor}) are not allowed", event.start_mark)
    anchor = getattr(event, "anchor", None)
    if anchor is not None:
        raise _Refused(f"anchors (&{anchor}) are not allowed", event.start_mark)
    if depth > MAX_DEPTH:
        raise _Refused(f"nested deeper than {MAX_DEPTH} levels", event.start_mark)


def _resolvers() -> dict:
    table = {
        ch: [(tag, rx) for tag, rx in resolvers if tag != "tag:yaml.org,2002:float"]
        for ch, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
    }
    for ch in "-+0123456789.":
        table.setdefault(ch, []).append(("tag:yaml.org,2002:float", _FLOAT_12))
    return table


StrictLoader.yaml_implicit_resolvers = _resolvers()

if getattr(yaml, "__with_libyaml__", False):

    class _FastLoader(_NoDuplicateKeys, yaml.CSafeLoader):
        """The same rules with libyaml's parser; anchors, aliases and depth are checked on its events first."""

    _FastLoader.yaml_implicit_resolvers = StrictLoader.yaml_implicit_resolvers

    def _load(text: str) -> Any:
        depth = 0
        for event in yaml.parse(text, Loader=yaml.CSafeLoader):
            if isinstance(event, yaml.CollectionEndEvent):
                depth -= 1
                continue
            _check_event(event, depth + 1)
            if isinstance(event, yaml.CollectionStartEvent):
                depth += 1
        return yaml.load(text, Loader=_FastLoader)  # noqa: S506 - a SafeLoader

else:  # pragma: no cover - PyYAML built without libyaml

    def _load(text: str) -> Any:
        return yaml.load(text, Loader=StrictLoader)  # noqa: S506 - a SafeLoader


def parse_yaml(text: str, source: str) -> Any:
    """The content of YAML ``text`` (see module docs); errors name ``source`` and the line.

    Examples
    --------
    >>> parse_yaml("a: 1e3\\nb: [1e-3, 2]", "example")
    {'a': 1000.0, 'b': [0.001, 2]}
    >>> parse_yaml("a: 1\\na: 2", "example")
    Traceback (most recent call last):
    ...
    aimmcal.errors.DataError: example:2: malformed YAML (duplicate key 'a' (first at line 1))
    """
    lengths = list(map(len, text.splitlines()))
    if lengths and max(lengths) > MAX_YAML_LINE_CHARS:
        line = next(i for i, n in enumerate(lengths) if n > MAX_YAML_LINE_CHARS) + 1
        raise DataError(
            f"line of {lengths[line - 1]} characters, longer than the limit of {MAX_YAML_LINE_CHARS}", source=f"{source}:{line}"
        )
    try:
        return _load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{source}:{mark.line + 1}" if mark is not None else source
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise DataError(f"malformed YAML ({problem})", source=where) from None
    except (ValueError, RecursionError, MemoryError) as exc:  # e.g. an int of more than 4300 digits
        raise DataError(f"malformed YAML ({type(exc).__name__}: {str(exc)[:100]})", source=source) from None


def load_yaml(path: str | os.PathLike[str], *, max_bytes: int = MAX_YAML_BYTES) -> Any:
    """The content of the YAML file ``path`` (see module docs)."""
    return parse_yaml(read_text(path, max_bytes=max_bytes, what="YAML"), str(path))


class _NoAliasDumper(yaml.SafeDumper):
    def ignore_aliases(self, data: Any) -> bool:
        return True


def dump_yaml(data: Any, **kwargs: Any) -> str:
    """YAML text of ``data`` without anchors/aliases (a shared list is written twice), so that
    :func:`parse_yaml` reads it back; ``kwargs`` go to ``yaml.dump`` (``sort_keys``, ``width`` …)."""
    return yaml.dump(data, Dumper=_NoAliasDumper, allow_unicode=True, **kwargs)
