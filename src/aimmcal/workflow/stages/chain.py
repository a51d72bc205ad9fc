"""How the procedure's stages chain: each takes the previous stage's frozen result, gives its own.

A stage is a function ``stage(previous, ...)`` decorated by :func:`stage`: it refuses a
``previous`` that failed (raising the error that result holds, so the procedure ends with the
error of the stage that failed), and turns an :class:`~aimmcal.errors.AimmcalError` of its own
into a :class:`StageFailure` — a result that says so. A stage that succeeds returns a
:class:`StageResult`: a frozen dataclass whose ``message`` is the stage's one-line summary.

    >>> from dataclasses import dataclass
    >>> from aimmcal.errors import NotMeasurableError
    >>> @dataclass(frozen=True)
    ... class Counted(StageResult):
    ...     stage = "counting"
    ...     n: int
    ...     @property
    ...     def message(self):
    ...         return f"{self.n} counted"
    >>> @stage("counting")
    ... def count(previous, n):
    ...     if n < 0:
    ...         raise NotMeasurableError("nothing to count")
    ...     return Counted(n)
    >>> @stage("doubling", needs=Counted)
    ... def double(counted):
    ...     return Counted(2 * counted.n)
    >>> double(count(None, 3)).message
    '6 counted'
    >>> failed = count(None, -1)
    >>> failed.success, failed.status, failed.stage, failed.message
    (False, 'failed', 'counting', 'nothing to count')
    >>> double(failed)
    Traceback (most recent call last):
    ...
    aimmcal.errors.NotMeasurableError: nothing to count
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar, TypeVar

from aimmcal.errors import AimmcalError
from aimmcal.result import Result

__all__ = ["StageFailure", "StageResult", "accept", "stage"]

R = TypeVar("R")


class StageResult(Result):
    """Base of a stage's result that succeeded: ``success`` True, ``status`` ``"done"`` (or
    ``"skipped"``: the stage had nothing to do), ``message`` its summary; :attr:`stage` its name."""

    __slots__ = ()

    stage: ClassVar[str]

    @property
    def success(self) -> bool:
        return True

    @property
    def status(self) -> str:
        return "done"


@dataclass(frozen=True, eq=False)
class StageFailure(Result):
    """A stage that failed: its name and the error that ended it (``message``: the error's text)."""

    stage: str
    error: AimmcalError

    @property
    def success(self) -> bool:
        return False

    @property
    def status(self) -> str:
        return "failed"

    @property
    def message(self) -> str:
        return str(self.error)


def accept(previous: Result, needs: type, by: str) -> None:
    """Refuse ``previous`` for the stage ``by``: a :class:`StageFailure` re-raises its error; a result
    of another type than ``needs`` is a :class:`TypeError` naming both."""
    if isinstance(previous, StageFailure):
        raise previous.error
    if not isinstance(previous, needs):
        raise TypeError(f"{by}: needs the result of {needs.__name__}, got {type(previous).__name__}")


def stage(name: str, needs: type | None = None) -> Callable[[Callable[..., R]], Callable[..., R | StageFailure]]:
    """Decorate the stage ``name``: its first argument (the previous stage's result, an instance of
    ``needs``; None: the first stage, nothing is checked) is accepted (:func:`accept`) before it
    runs; an :class:`~aimmcal.errors.AimmcalError` it raises becomes its :class:`StageFailure`."""

    def decorate(fn: Callable[..., R]) -> Callable[..., R | StageFailure]:
        @functools.wraps(fn)
        def run(previous, *args, **kwargs):
            if needs is not None:
                accept(previous, needs, name)
            try:
                return fn(previous, *args, **kwargs)
            except AimmcalError as exc:
                return StageFailure(name, exc)

        run.stage = name
        return run

    return decorate
