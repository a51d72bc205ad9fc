"""Package faces: every package of aimmcal names its public API in ``__all__`` and every name resolves."""

from __future__ import annotations

import importlib
import pkgutil
import subprocess
import sys

import pytest

import aimmcal

PACKAGES = sorted(
    info.name for info in pkgutil.iter_modules(aimmcal.__path__, "aimmcal.") if info.ispkg and info.name != "aimmcal.cli"
)


def test_the_packages_are_found():
    assert {"aimmcal.identification", "aimmcal.kinematics", "aimmcal.workflow", "aimmcal.simulation"} <= set(PACKAGES)


@pytest.mark.parametrize("package", PACKAGES)
def test_face_names_resolve(package):
    mod = importlib.import_module(package)
    assert getattr(mod, "__all__", None), f"{package} has no __all__"
    assert len(set(mod.__all__)) == len(mod.__all__), f"{package}.__all__ names a name twice"
    for name in mod.__all__:
        obj = getattr(mod, name)
        home = getattr(obj, "__module__", None)
        if callable(obj) and home is not None:
            # a face shows its own package's API, not another package's names passed through
            assert home.startswith(f"{package}."), f"{package}.{name} comes from {home}"


def test_unknown_name_is_an_attribute_error():
    from aimmcal import identification

    with pytest.raises(AttributeError, match=r"'aimmcal.identification' has no attribute 'identify_everything'"):
        identification.identify_everything  # noqa: B018


def test_a_lazy_face_imports_nothing_until_used():
    code = (
        "import sys, aimmcal.identification as i, aimmcal.workflow as w, aimmcal.simulation as s;"
        "loaded = sorted(m for m in sys.modules if m.startswith(('aimmcal.identification.', 'aimmcal.workflow.',"
        " 'aimmcal.simulation.')));"
        "print(loaded); i.identify_joint; print('aimmcal.identification.fit' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[0] == "[]"
    assert out[1] == "True"
