"""Atomic file output: write to a temporary file in the same folder, then rename.

A crash or an error while writing (a full disk: ENOSPC) never leaves a half-written file under
the final name: the temporary file is removed and the old file, if any, stays. A final name that
exists and is not a regular file (a device such as ``/dev/null``, a FIFO, a socket, a folder) is
refused: renaming onto it would replace the node with a file.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from aimmcal.errors import DataError


def with_path(exc: BaseException, path: str | os.PathLike[str]) -> BaseException:
    """``exc``, or for an :class:`OSError` that names no file (a full disk: ENOSPC while writing, a
    failed ``fsync``) or only a hidden temporary one, the same error naming ``path`` (the output the
    user gave), so the command line can say which output failed: ``raise with_path(exc, out)``."""
    if isinstance(exc, OSError) and exc.errno is not None:
        name = os.fsdecode(exc.filename) if exc.filename is not None else None
        if name is None or Path(name).name.startswith(".") and Path(name).name.endswith(".tmp"):
            new = type(exc)(exc.errno, exc.strerror or os.strerror(exc.errno), os.fspath(path))
            new.__cause__ = exc
            return new
    return exc


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "w", **kwargs: object) -> Iterator[IO]:
    """Open a temporary file beside ``path`` and move it onto ``path`` on success.

    Parameters
    ----------
    path : path-like
        Final file name. Its folder is created if needed.
    mode : {"w", "wb"}
        Text or binary.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> tmp = tempfile.TemporaryDirectory()
    >>> d = pathlib.Path(tmp.name)
    >>> with atomic_write(d / "a.txt") as f:
    ...     _ = f.write("hello")
    >>> (d / "a.txt").read_text()
    'hello'
    >>> tmp.cleanup()
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_write mode must be 'w' or 'wb', got {mode!r}")
    final = Path(path)
    try:
        st = os.stat(final)
    except FileNotFoundError:
        st = None
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise DataError(
            "exists and is not a regular file (a device, FIFO, socket or folder): refusing to replace it", source=os.fspath(path)
        )
    final.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent)
    except OSError as exc:
        raise with_path(exc, path) from None
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file the usual permissions
        with os.fdopen(fd, mode, **kwargs) as handle:  # type: ignore[call-overload]
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, final)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise with_path(exc, path) from exc.__cause__


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` atomically (UTF-8)."""
    with atomic_write(path, "w", encoding="utf-8") as f:
        f.write(text)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_write(path, "wb") as f:
        f.write(data)
