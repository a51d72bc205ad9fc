"""The path rule: every command's files checked against each other before any work.

One call at the start of every command, :func:`check_paths`, refuses (a one-line
:class:`~aimmcal.errors.DataError` naming the path, exit 2) before anything is computed or opened:

* an **output that is an input or the store** (or another output): the same file by identity
  (``st_dev``, ``st_ino``, so a second name, a hard link or a symbolic link counts), not by name;
  for an output that does not exist yet, its resolved parent folder and name;
* an **output that is not a regular file**: a folder given for a file, a device (``/dev/null``,
  ``/dev/full``), a FIFO or a socket — an atomic write renames onto the name, so it would replace
  the device node with a file;
* an **output folder** that is a file, a device, or a dangling symbolic link;
* an **output folder that is replaced whole** (``run --out``, ``monitor --out``) and holds an input
  or the store (the replacement would delete it); an output file inside such a folder (the next run
  would delete it). Folders that commands write *into* (``calibrate --out`` and the like) may hold
  inputs: only the files of the command's own names are replaced there, and an input of such a
  name is caught as "an output that is an input" when the command names its files;
* an **input that is a FIFO, a socket or a device** (reading a FIFO blocks for ever; ``/dev/zero``
  never ends), or a store that is one (``--db /dev/null`` would leave ``/dev/null-journal``);
* a **path that cannot be looked up**: a symbolic-link loop, a name longer than 255 bytes, a path
  under a regular file (``afile/m.csv``), no permission — the message gives the errno text;
* a **store that cannot be written** by a command that records (a read-only file or folder).

Inputs that do not exist are left to their readers (a robot preset name is not a file, and the
readers say "file not found" with their own context). Leaf utility: no aimmcal imports other
than the error type and the output-folder checks of :mod:`aimmcal.io.outdir`.

Examples
--------
>>> import tempfile, pathlib
>>> tmp = tempfile.TemporaryDirectory()
>>> d = pathlib.Path(tmp.name)
>>> _ = (d / "m.csv").write_text("q1\\n")
>>> check_paths(inputs=[d / "m.csv"], outputs=[d / "r.json"])
>>> try:
...     check_paths(inputs=[d / "m.csv"], outputs=[d / "m.csv"])
... except Exception as exc:
...     print(str(exc).split(": ", 1)[1])
is also an input (--data/--robot/...): refusing to overwrite it
>>> tmp.cleanup()
"""

from __future__ import annotations

import errno
import os
import stat
import tempfile
from collections.abc import Iterable
from pathlib import Path

from aimmcal.errors import DataError

__all__ = ["check_input_file", "check_paths", "file_kind", "into"]

PathLike = str | os.PathLike[str]


def file_kind(mode: int) -> str:
    """A readable name of the file type in ``mode`` (``st_mode``)."""
    for test, name in (
        (stat.S_ISREG, "a regular file"),
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISLNK, "a symbolic link"),
    ):
        if test(mode):
            return name
    return "a special file"


def _oserror(exc: OSError, user: str) -> DataError:
    text = exc.strerror or errno.errorcode.get(exc.errno or 0, str(exc))
    return DataError(f"cannot be used: {text}", source=user)


def _stat(p: Path, user: str) -> os.stat_result | None:
    """``os.stat`` (symbolic links followed); None if the name does not exist; DataError for a loop,
    a dangling link, a too-long name, a file as a parent folder, no permission."""
    try:
        return os.stat(p)
    except FileNotFoundError:
        try:
            os.lstat(p)
        except FileNotFoundError:
            return None
        except OSError as exc:
            raise _oserror(exc, user) from None
        raise DataError(f"is a dangling symbolic link (to {os.readlink(p)!r})", source=user) from None
    except OSError as exc:
        raise _oserror(exc, user) from None


def check_input_file(path: PathLike, *, folder_ok: bool = False) -> os.stat_result | None:
    """Refuse an input that is a FIFO, socket or device, or that cannot be looked up; None if absent.

    Parameters
    ----------
    path : path-like
        The input.
    folder_ok : bool
        A folder is an accepted input (``process DEVICES``).
    """
    user = os.fspath(path)
    st = _stat(Path(path), user)
    if st is None:
        return None
    if stat.S_ISDIR(st.st_mode) and folder_ok:
        return st
    if not stat.S_ISREG(st.st_mode):
        expected = "a file or a folder" if folder_ok else "a regular file"
        raise DataError(f"is {file_kind(st.st_mode)}, expected {expected}", source=user)
    return st


def _identity(p: Path, user: str) -> tuple:
    """What makes two names one file: (dev, ino) of an existing file, else the resolved parent and name."""
    st = _stat(p, user)
    if st is not None:
        return ("inode", st.st_dev, st.st_ino)
    parent = p.parent
    pst = _stat(parent, user) if parent != p else None
    if pst is not None:
        return ("new", pst.st_dev, pst.st_ino, p.name)
    return ("name", os.path.realpath(p))


def _inside(child: Path, folder: Path) -> bool:
    try:
        return Path(os.path.realpath(child)).is_relative_to(os.path.realpath(folder))
    except OSError:
        return False


def into(folder: PathLike | None, *names: str) -> list[Path]:
    """The files ``names`` a command writes into ``folder`` (none without a folder), for ``outputs=``:
    so an input of such a name, or a folder in the way (``mkdir cal/errors.png``), is refused up front."""
    return [] if folder is None else [Path(folder) / n for n in names]


def _check_output_file(p: Path, user: str) -> None:
    from aimmcal.io.outdir import check_output_file

    if not p.name or user.endswith(os.sep):
        raise DataError("is a folder name, expected a file name", source=user)
    st = _stat(p, user)
    if st is not None and not stat.S_ISREG(st.st_mode):
        if stat.S_ISDIR(st.st_mode):
            raise DataError("is a folder, expected a file name", source=user)
        raise DataError(f"is {file_kind(st.st_mode)}, not a regular file: refusing to replace it", source=user)
    check_output_file(p)  # creatable: a writable folder (a real probe)


def _check_output_folder(p: Path, user: str, replace: bool, force: bool = False) -> None:
    from aimmcal.io.outdir import check_output_folder

    if user in ("", ".", "..") or os.path.realpath(p) in (os.path.realpath(os.getcwd()), os.path.realpath(Path.home()), "/"):
        if replace:
            raise DataError(
                "is the current, home or root folder: refusing to replace it whole; name a new folder", source=user or "''"
            )
        if user == "":
            raise DataError("empty folder name", source="''")
    st = _stat(p, user)
    if st is not None and not stat.S_ISDIR(st.st_mode):
        raise DataError(f"is {file_kind(st.st_mode)}, expected a folder", source=user)
    check_output_folder(p, replace=replace, force=force)  # the marker rule and a real write probe


def _check_store(p: Path, user: str, *, write: bool) -> None:
    st = _stat(p, user)
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise DataError(f"is {file_kind(st.st_mode)}, expected an aimmcal run database file", source=user)
    if not write:
        return
    if st is not None:
        try:  # a real probe (root passes os.access on a read-only file system); "ab" changes nothing
            with open(p, "ab"):
                pass
        except OSError as exc:
            raise DataError(f"run database cannot be written: {exc.strerror}", source=user) from None
    folder = p.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if folder.exists() and not folder.is_dir():
        raise DataError(f"cannot be created: {folder} is a file, not a folder", source=user)
    try:  # SQLite writes its journal beside the file
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".aimmcal-probe-"):
            pass
    except OSError as exc:
        raise DataError(f"run database cannot be written: {folder}: {exc.strerror}", source=user) from None


def _given(paths: Iterable[PathLike | None] | None) -> list[tuple[Path, str]]:
    return [(Path(p), os.fspath(p)) for p in (paths or ()) if p is not None]


def check_paths(
    *,
    inputs: Iterable[PathLike | None] = (),
    input_folders: Iterable[PathLike | None] = (),
    outputs: Iterable[PathLike | None] = (),
    folders: Iterable[PathLike | None] = (),
    replaced_folders: Iterable[PathLike | None] = (),
    db: PathLike | None = None,
    no_db: bool = True,
    db_write: bool = True,
    force: bool = False,
) -> None:
    """The path rule (module docstring), for one command, before any work. ``None`` entries are skipped.

    Parameters
    ----------
    inputs : paths
        Files read (robot, measurement, workshop, task, check, study files). Absent ones are skipped.
    input_folders : paths
        Folders read (``process DEVICES``).
    outputs : paths
        Files written (``--json``, ``simulate --out``, ``design --out``, ``show --html``...).
    folders : paths
        Output folders files are written *into* (``calibrate --out``).
    replaced_folders : paths
        Output folders replaced whole (``run --out``, ``monitor --out``).
    db : path, optional
        The run store; default :func:`aimmcal.io.store.default_db_path` when ``no_db`` is False.
    no_db : bool
        The command does not use the store (default True: pass ``no_db=False`` to check it).
    db_write : bool
        The command records into the store (it must be writable); False for ``show``/``history``.
    force : bool
        ``--force``: a replaced folder may hold files aimmcal did not write (the identity checks stay).

    Raises
    ------
    DataError
        The first problem found, naming the user's path.
    """
    ins, in_dirs, outs = _given(inputs), _given(input_folders), _given(outputs)
    dirs, replaced = _given(folders), _given(replaced_folders)
    store = None if no_db else _store_path(db)
    for p, _ in ins:
        check_input_file(p)
    for p, _ in in_dirs:
        check_input_file(p, folder_ok=True)
    if store is not None:
        _check_store(store[0], store[1], write=db_write)
    for p, user in outs:
        _check_output_file(p, user)
    for p, user in dirs:
        _check_output_folder(p, user, replace=False)
    for p, user in replaced:
        _check_output_folder(p, user, replace=True, force=force)
    _check_output_identities(ins, store, outs)
    _check_folders(in_dirs + ins + ([store] if store is not None else []), outs, dirs, replaced)


Named = list[tuple[Path, str]]


def _store_path(db: PathLike | None) -> tuple[Path, str]:
    """The run store's path (the default one when ``db`` is None) with its spelling for messages."""
    if db is None:
        from aimmcal.io.store import default_db_path

        db = default_db_path()
    return Path(db), os.fspath(db)


def _check_output_identities(ins: Named, store: tuple[Path, str] | None, outs: Named) -> None:
    """An output is none of the inputs, the store or another output (same file, by identity)."""
    named: list[tuple[tuple, str, str]] = []
    for p, user in ins:
        if _stat(p, user) is not None:
            named.append((_identity(p, user), user, "an input (--data/--robot/...)"))
    if store is not None:
        named.append((_identity(*store), store[1], "the run database (--db)"))
    for p, user in outs:
        ident = _identity(p, user)
        for other, other_user, what in named:
            if ident == other:
                same = "" if other_user == user else f" ({other_user})"
                raise DataError(f"is also {what}{same}: refusing to overwrite it", source=user)
        named.append((ident, user, "another output of this command"))


def _check_folders(read: Named, outs: Named, dirs: Named, replaced: Named) -> None:
    """No output file is an output folder; a folder replaced whole holds no input, store or output."""
    for p, user in dirs + replaced:
        for q, quser in outs:
            if os.path.realpath(q) == os.path.realpath(p):
                raise DataError(f"is also the output folder {user}", source=quser)
    for p, user in replaced:
        for q, quser in read:
            if _stat(q, quser) is not None and _inside(q, p):
                raise DataError(
                    f"holds {quser}, an input or the run database: replacing the folder whole would delete it", source=user
                )
        for q, quser in outs:
            if _inside(q, p):
                raise DataError(f"is inside the output folder {user}, which is replaced whole: write it elsewhere", source=quser)
