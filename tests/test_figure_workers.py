"""FigureWorkers: figures drawn in worker processes are the files drawn in the caller; failures come back."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from aimmcal.errors import AimmcalError, DataError
from aimmcal.report.background import ENV, FigureError, FigureWorkers, default_processes
from aimmcal.report.figures import plot_error_histogram
from aimmcal.report.plots import plot_errors_per_pose


def _data(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    before = rng.uniform(1.0, 8.0, 40)
    after = rng.uniform(0.01, 0.08, 40)
    return before, after, after + rng.uniform(0.0, 0.003, 40)


def test_worker_files_equal_the_callers_byte_for_byte(tmp_path, rng):
    before, after, comp = _data(rng)
    for n in (0, 2):
        d = tmp_path / str(n)
        d.mkdir()
        with FigureWorkers(n) as w:
            w.submit(plot_error_histogram, before, after, comp, d / "hist.png")
            w.submit(plot_errors_per_pose, before, {"after": after}, d / "epp.png", title="t")
            w.submit(plot_error_histogram, before, after, None, d / "hist2.png")
            w.wait()
    for name in ("hist.png", "epp.png", "hist2.png"):
        assert (tmp_path / "0" / name).read_bytes() == (tmp_path / "2" / name).read_bytes()
        assert (tmp_path / "0" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_figures_error_comes_back_as_itself(tmp_path):
    with FigureWorkers(1) as w:
        w.submit(plot_error_histogram, [1.0, -2.0], [0.1], None, tmp_path / "bad.png")
        with pytest.raises(DataError, match=r"before: errors must be finite and >= 0 mm; pose 1 is -2.0"):
            w.wait()
    assert not (tmp_path / "bad.png").exists()


def test_an_exception_that_does_not_pickle_comes_back_as_its_text(tmp_path):
    with FigureWorkers(1) as w:
        w.submit(_raise_unpicklable, "the figure's own words")
        with pytest.raises(
            FigureError,
            match=r"figure (tests\.)?test_figure_workers._raise_unpicklable: "
            r"_Unpicklable: the figure's own words",
        ):
            w.wait()


def test_a_worker_that_dies_is_reported_with_its_exit_code():
    with FigureWorkers(1) as w:
        w.submit(os._exit, 3)
        with pytest.raises(FigureError, match=r"figure posix._exit: the figure process exited \(code 3\)$"):
            w.wait()


def test_a_worker_that_dies_is_reported_with_its_last_words():
    with FigureWorkers(1) as w:
        w.submit(_die_saying, "matplotlib: cannot load the Agg backend (test)")
        with pytest.raises(FigureError, match=r"exited \(code 5\): matplotlib: cannot load the Agg backend \(test\)$"):
            w.wait()


def test_prints_in_a_figure_do_not_break_the_replies(tmp_path, rng):
    before, after, comp = _data(rng)
    with FigureWorkers(1) as w:
        w.submit(print, "a stray line on stdout")
        w.submit(plot_error_histogram, before, after, comp, tmp_path / "h.png")
        w.wait()
    assert (tmp_path / "h.png").stat().st_size > 1000


def test_cancel_stops_the_workers_at_once():
    w = FigureWorkers(2)
    procs = list(w._procs)
    w.submit(_sleep, 30.0)
    w.close(cancel=True)
    assert [p.returncode for p in procs] == [-signal.SIGKILL] * 2  # killed, not waited for


def test_processes_from_the_environment(monkeypatch):
    monkeypatch.setenv(ENV, "0")
    assert default_processes() == 0 and FigureWorkers().processes == 0
    monkeypatch.setenv(ENV, "3")
    assert default_processes() == 3
    monkeypatch.setenv(ENV, "two")
    with pytest.raises(AimmcalError, match=r"AIMMCAL_FIGURE_PROCESSES='two': expected a whole number"):
        default_processes()
    monkeypatch.setenv(ENV, "99")
    with pytest.raises(AimmcalError, match=r"AIMMCAL_FIGURE_PROCESSES='99': expected 0 to 16 processes"):
        default_processes()
    with pytest.raises(ValueError, match=r"processes must be >= 0, got -1"):
        FigureWorkers(-1)


class _Unpicklable(Exception):
    def __init__(self, text: str) -> None:
        super().__init__(text)
        self.handle = lambda: None  # a lambda does not pickle

    def __reduce__(self):
        raise TypeError("not picklable")


def _raise_unpicklable(text: str) -> None:
    raise _Unpicklable(text)


def _die_saying(text: str) -> None:
    import sys

    sys.stderr.write(f"first line\n{text}\n")
    sys.stderr.flush()
    os._exit(5)


def _sleep(seconds: float) -> None:
    import time

    time.sleep(seconds)


def test_started_later_or_by_the_first_figure(tmp_path, rng):
    before, after, comp = _data(rng)
    w = FigureWorkers(1, start=False)
    assert w._procs == []
    w.submit(plot_error_histogram, before, after, comp, tmp_path / "h.png")  # starts them
    assert len(w._procs) == 1
    w.start()  # once only
    assert len(w._procs) == 1
    w.wait()
    w.close()
    assert (tmp_path / "h.png").exists()
