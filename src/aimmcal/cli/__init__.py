"""Command line: a thin layer over the library.

``main(argv) -> int`` runs one command and returns its exit code: 0 on success, 2 on bad
input (one line on stderr naming the file, row or parameter; no traceback), 1 on an
interrupted run (Ctrl-C, or SIGTERM, which is handled like Ctrl-C: the run is recorded as
failed and its staging folders removed). Every :class:`OSError` (a full disk, a symbolic-link
loop, a name too long, a read-only folder) is one line naming the path and the errno text,
exit 2. Output goes through with any locale encoding (characters the console cannot show are
replaced, never an error). Commands live in the ``cmd_*`` modules of this package, each mapping onto
one library call; they are discovered here so that adding a command touches one file.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import pkgutil
import re
import signal
import sys
import threading
from collections.abc import Sequence

import click

from aimmcal.cli._app import cli, experiment
from aimmcal.errors import AimmcalError

__all__ = ["cli", "experiment", "main", "run"]

_loaded = False


def _load_commands() -> None:
    global _loaded
    if _loaded:
        return
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("cmd_"):
            importlib.import_module(f"{__name__}.{info.name}")
    _loaded = True


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like Ctrl-C's KeyboardInterrupt (every cleanup path runs)."""


def _on_sigterm(signum, frame) -> None:
    raise Terminated("terminated (SIGTERM)")


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """While a command runs: SIGTERM raises :class:`Terminated` (only when nothing else handles it)."""
    installed = False
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _on_sigterm)
        installed = True
    try:
        yield
    finally:
        if installed:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _tolerant_streams() -> None:
    """Console streams that replace what their encoding cannot show (``PYTHONIOENCODING=ascii``)."""
    for stream in (sys.stdout, sys.stderr):
        reconfigure = getattr(stream, "reconfigure", None)
        enc = (getattr(stream, "encoding", None) or "").lower().replace("-", "")
        if reconfigure is not None and enc not in ("utf8", "utf16", "utf32"):
            with contextlib.suppress(Exception):
                reconfigure(errors="backslashreplace")


def _os_error_line(exc: OSError) -> str:
    """``path: errno text`` (both paths of a rename)."""
    cause = exc.strerror or str(exc) or type(exc).__name__
    names = [_user_path(os.fsdecode(n)) for n in (exc.filename, exc.filename2) if n is not None]
    return f"{' -> '.join(names)}: {cause}" if names else cause


_STAGING_INSIDE = re.compile(r"/\.aimmcal-partial-\d+-[^/]*")
_STAGING_BESIDE = re.compile(r"(^|/)\.([^/]+)\.(?:partial-\d+-[^/]*|old-\d+)(?=/|$)")


def _user_path(name: str) -> str:
    """The path the user gave for a staging path (``o/.aimmcal-partial-1-x/a.png`` -> ``o/a.png``,
    ``.o.partial-1-x/r.html`` -> ``o/r.html``)."""
    return _STAGING_BESIDE.sub(r"\1\2", _STAGING_INSIDE.sub("", name))


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line with ``argv`` (default ``sys.argv[1:]``); return the exit code."""
    if "matplotlib" not in sys.modules:  # only the command line chooses a backend: files, no windows
        os.environ.setdefault("MPLBACKEND", "Agg")
    _tolerant_streams()
    _load_commands()
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        with _sigterm_as_interrupt():
            result = cli.main(args=args, prog_name="aimmcal", standalone_mode=False)
    except click.exceptions.Exit as exc:
        return int(exc.exit_code)
    except click.ClickException as exc:
        exc.show()
        return int(exc.exit_code)
    except click.Abort as exc:
        click.echo("aimmcal: terminated (SIGTERM)" if isinstance(exc.__cause__, Terminated) else "aimmcal: aborted", err=True)
        return 1
    except AimmcalError as exc:
        click.echo(f"aimmcal: error: {exc}", err=True)
        return 2
    except FileNotFoundError as exc:
        click.echo(f"aimmcal: error: {exc.filename}: file not found", err=True)
        return 2
    except OSError as exc:  # a full disk, a loop, a read-only folder ...: the path and the cause
        click.echo(f"aimmcal: error: {_os_error_line(exc)}", err=True)
        return 2
    except OverflowError as exc:
        click.echo(f"aimmcal: error: a number too large to compute with ({exc})", err=True)
        return 2
    return int(result) if isinstance(result, int) else 0


def run() -> None:
    """Console-script entry point."""
    sys.exit(main())
