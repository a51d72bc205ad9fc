"""One result shape for every estimator, solver and check of the package.

Every result class derives from :class:`Result` and is a frozen dataclass that carries

- ``success`` — ``bool``: the step did what it was asked to do;
- ``status`` — ``str``: one lower-case word or snake_case phrase saying how it ended
  (``"ok"``, ``"converged"``, ``"not_converged"``, ``"implausible"``, ``"not_measurable"``, …);
- ``message`` — ``str``: one line for a person (why it failed, or what it achieved).

They may be dataclass fields or properties computed from the result's own data. A batch result
(one entry per pose or per camera) keeps its per-entry arrays under other names (``solved``,
``statuses``) and reports the batch as a whole in the three attributes.

:meth:`Result.require` is the one way to turn an unsuccessful result into an exception::

    >>> from dataclasses import dataclass
    >>> @dataclass(frozen=True)
    ... class Fit(Result):
    ...     success: bool
    ...     status: str
    ...     message: str
    >>> Fit(True, "converged", "3 iterations").require().status
    'converged'
    >>> Fit(False, "not_converged", "the cost still fell").require()
    Traceback (most recent call last):
    ...
    aimmcal.errors.IdentificationError: the cost still fell
"""

from __future__ import annotations

from typing import Self

from .errors import AimmcalError, IdentificationError

__all__ = ["Completed", "Result", "Solved"]


class Result:
    """Base of every frozen result: ``success``, ``status`` and ``message`` (see the module)."""

    __slots__ = ()

    success: bool
    status: str
    message: str

    def require(self, error: type[AimmcalError] = IdentificationError, *, source: str | None = None) -> Self:
        """Return ``self`` when :attr:`success`, else raise ``error`` with :attr:`message`.

        Parameters
        ----------
        error : subclass of :class:`~aimmcal.errors.AimmcalError`
            The exception to raise (default :class:`~aimmcal.errors.IdentificationError`).
        source : str, optional
            Prefixed to the message (``"source: message"``): the file or step it concerns.
        """
        if self.success:
            return self
        text = self.message or self.status
        raise error(f"{source}: {text}" if source else text)


class Completed(Result):
    """Base of the result of a step that raises when it fails: ``success`` is always True, ``status`` ``"ok"``.

    Subclasses give :attr:`message` (a field or a property).
    """

    __slots__ = ()

    @property
    def success(self) -> bool:
        return True

    @property
    def status(self) -> str:
        return "ok"


class Solved(Result):
    """Base of the result of an iterative solver with an integer ``solver_status`` (MINPACK / scipy's
    ``least_squares`` convention: > 0 converged): ``success`` and ``status`` follow from it.

    Subclasses give the ``solver_status`` field and :attr:`message`.
    """

    __slots__ = ()

    solver_status: int

    @property
    def success(self) -> bool:
        return self.solver_status > 0

    @property
    def status(self) -> str:
        return "converged" if self.success else "not_converged"
