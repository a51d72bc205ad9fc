"""single_blas_thread: one BLAS thread inside the block, one reused ThreadpoolController."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest
import scipy.linalg  # noqa: F401  (loads scipy's BLAS too, so both libraries are checked)
from threadpoolctl import threadpool_info, threadpool_limits

import aimmcal._threads as threads
from aimmcal._threads import one_blas_thread, single_blas_thread


def blas_threads() -> list[int]:
    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


def test_one_thread_inside_and_limits_restored_after():
    assert blas_threads(), "no BLAS library found"
    with threadpool_limits(limits=2, user_api="blas"):
        assert set(blas_threads()) == {2}
        with single_blas_thread():
            assert set(blas_threads()) == {1}
            with single_blas_thread():  # nesting is harmless
                assert set(blas_threads()) == {1}
            assert set(blas_threads()) == {1}
        assert set(blas_threads()) == {2}


def test_decorator_limits_inside_only():
    @one_blas_thread
    def inside(x: float) -> tuple[float, list[int]]:
        return x * 2, blas_threads()

    with threadpool_limits(limits=2, user_api="blas"):
        value, seen = inside(3.0)
        assert value == 6.0 and set(seen) == {1}
        assert set(blas_threads()) == {2}


def test_controller_built_once_and_rebuilt_after_an_import(monkeypatch):
    built = []
    real = threads.ThreadpoolController

    def counting() -> object:
        built.append(1)
        return real()

    monkeypatch.setattr(threads, "ThreadpoolController", counting)
    monkeypatch.setattr(threads, "_CONTROLLER", [])
    for _ in range(50):
        with single_blas_thread():
            np.linalg.solve(np.eye(3), np.ones(3))
    assert len(built) == 1
    first = threads._controller()
    monkeypatch.setitem(sys.modules, "aimmcal_fake_native_module", types.ModuleType("aimmcal_fake_native_module"))
    second = threads._controller()
    assert len(built) == 2 and second is not first
    assert threads._controller() is second


def test_exception_inside_restores_limits():
    with threadpool_limits(limits=2, user_api="blas"):
        with pytest.raises(ZeroDivisionError, match="division by zero"), single_blas_thread():
            assert set(blas_threads()) == {1}
            1 / 0  # noqa: B018
        assert set(blas_threads()) == {2}


def test_cpu_count_from_the_environment(monkeypatch):
    monkeypatch.delenv(threads.ENV_CPUS, raising=False)
    every = threads.cpu_count()
    assert every >= 1
    monkeypatch.setenv(threads.ENV_CPUS, "1")
    assert threads.cpu_count() == 1
    monkeypatch.setenv(threads.ENV_CPUS, "64")
    assert threads.cpu_count() == every  # never more than the process may use
    for bad in ("0", "two", "-3"):
        monkeypatch.setenv(threads.ENV_CPUS, bad)
        with pytest.raises(ValueError, match=rf"AIMMCAL_CPUS='{bad}': expected a whole number of CPUs >= 1"):
            threads.cpu_count()
