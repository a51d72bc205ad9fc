"""The plausibility gate of a command: a fit that is implausible is refused unless allowed.

The procedure returns its fit whatever it looks like (a library caller judges it); a command that
writes a calibrated robot file passes it through :func:`plausibility_gate` first.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from aimmcal.identification.plausibility import PlausibilityVerdict

__all__ = ["plausibility_gate", "print_warning"]


def print_warning(note: str) -> None:
    """The default ``warn`` of the session: ``warning: NOTE`` on stderr."""
    print(f"warning: {note}", file=sys.stderr, flush=True)


def plausibility_gate(
    result, data, validation, *, allow_large_changes: bool, source: str, warn: Callable[[str], None] | None = None
) -> PlausibilityVerdict:
    """Check the fit ``result`` on ``data`` (and the held-out ``validation``, or None).

    Raises :class:`~aimmcal.errors.IdentificationError` (naming ``source``) unless the fit is plausible
    or ``allow_large_changes`` accepts its problems (never a fit that did not converge). Each warning
    and each accepted problem goes to ``warn`` (default :func:`print_warning`). Returns the verdict.
    """
    from aimmcal.identification.plausibility import check_plausibility

    verdict = check_plausibility(result.nominal, result, data, validation=validation)
    verdict.require(allow_large_changes=allow_large_changes, source=source)
    warn = warn or print_warning
    for note in (*verdict.warnings, *(f"accepted (--allow-large-changes): {p.message}" for p in verdict.problems)):
        warn(note)
    return verdict
