"""Package faces that load lazily (PEP 562): ``from aimmcal.identification import identify_joint``.

A package's ``__init__`` names its public API in one table, name → defining module; the module is
imported on first use, so importing a package does not import every module it holds (the truth
boundary and the command line's start-up depend on that) and no package face can close an import cycle.

    >>> from aimmcal import identification
    >>> identification.identify_joint.__module__
    'aimmcal.identification.fit'
    >>> "identify_joint" in identification.__all__
    True
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping


def lazy_face(package: str, exports: Mapping[str, str]) -> tuple[list[str], Callable[[str], object], Callable[[], list[str]]]:
    """``(__all__, __getattr__, __dir__)`` for ``package`` from ``{public name: module in the package}``."""
    table = dict(exports)

    def __getattr__(name: str) -> object:
        module = table.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(f"{package}.{module}"), name)

    def __dir__() -> list[str]:
        return sorted(table)

    return sorted(table), __getattr__, __dir__
