"""Output folders and files: checked before the work, replaced only when aimmcal wrote them.

``aimmcal run --out DIR`` builds its outputs in a hidden staging folder beside ``DIR``
(``.DIR.partial-<pid>-<random>``) and moves it onto ``DIR`` at the end. Every folder aimmcal
builds carries a marker file, :data:`MARKER`, listing the files aimmcal wrote there; an existing
``DIR`` is replaced only if it is empty or its marker lists every file in it (an earlier aimmcal
output nobody added to; an empty or hand-made marker is not proof), otherwise the run is refused before any
work unless ``force`` is given. Staging folders left by killed runs (marker present, their
process gone) are removed at the next run. The published folder has the usual permissions
(``0777 & ~umask``).

The other commands write their files *into* ``--out`` (files of other names there are left
alone). They build them with :func:`files_into`: in a hidden staging folder inside ``--out``
(``.aimmcal-partial-<pid>-<random>``, with the marker), moved in one by one only once every file
is written, so a failure half-way leaves ``--out`` as it was. Leaf utility: no aimmcal imports
other than the error type.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from aimmcal.errors import DataError

__all__ = [
    "MARKER",
    "check_output_file",
    "check_output_folder",
    "check_outputs",
    "clean_stale_staging",
    "files_into",
    "marker_files",
    "publish",
    "safe_child",
    "stage_folder",
]

#: File inside every output folder aimmcal builds; only such a folder is ever replaced.
MARKER = ".aimmcal-output"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _check_creatable(target: Path, user: str) -> None:
    """``target`` can be created (or written): its first existing ancestor is a writable folder."""
    parent = target.parent
    while not parent.exists():
        if parent == parent.parent:
            break
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise DataError(f"cannot be created: {parent} is a file, not a folder", source=user)
    try:  # a real probe: os.access says yes to root even on a read-only file system
        with tempfile.NamedTemporaryFile(dir=parent, prefix=".aimmcal-probe-"):
            pass
    except OSError as exc:
        raise DataError(f"cannot be written: {parent}: {exc.strerror}", source=user) from None


def check_output_file(path: str | os.PathLike[str]) -> None:
    """Refuse, before any work, an output file that cannot be written (a folder, a file as parent, no permission)."""
    p = Path(path)
    user = os.fspath(path)
    if p.is_dir():
        raise DataError("is a folder, expected a file name", source=user)
    _check_creatable(p, user)  # files are written atomically: a temporary file in the folder, then rename


def _real(path: str | os.PathLike[str]) -> Path:
    """``path`` with a symbolic link as its last part followed (``--out`` a link to an earlier output:
    the folder it points to is replaced, the link stays)."""
    p = Path(path)
    return Path(os.path.realpath(p)) if p.is_symlink() else p


def marker_files(folder: str | os.PathLike[str]) -> list[str] | None:
    """The files (relative paths) the marker of ``folder`` says aimmcal wrote there; None when the
    marker is missing or not aimmcal's (empty, hand-made, or of an aimmcal before file lists)."""
    m = Path(folder) / MARKER
    try:
        if m.is_symlink() or not m.is_file() or m.stat().st_size > 1 << 20:
            return None
        lines = m.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return None
    if not lines or not lines[0].startswith("written by aimmcal") or "files:" not in lines:
        return None
    return [ln for ln in lines[lines.index("files:") + 1 :] if ln]


def _tree(folder: Path) -> list[str]:
    """Every file and link under ``folder`` (relative, ``/``-separated), the marker excluded; folders
    only when empty."""
    out = []
    for root, dirs, files in os.walk(folder):
        rel = Path(root).relative_to(folder)
        for name in files + [d for d in dirs if os.path.islink(os.path.join(root, d))]:
            r = (rel / name).as_posix()
            if r != MARKER:
                out.append(r)
        if not dirs and not files and rel != Path("."):
            out.append(rel.as_posix() + "/")
    return sorted(out)


def _not_written_by_aimmcal(folder: Path) -> str | None:
    """Why ``folder`` may not be replaced whole (None: it is empty, or an aimmcal output unchanged)."""
    have = _tree(folder)
    listed = marker_files(folder)
    if listed is None:
        if not have and not (folder / MARKER).exists():
            return None
        if (folder / MARKER).exists():
            return (
                f"its {MARKER} marker is not aimmcal's (empty, hand-made or from an aimmcal before file lists); "
                "refusing to replace it"
            )
        return "holds files that aimmcal did not write; refusing to replace it"
    extra = sorted(set(have) - set(listed))
    if extra:
        more = f" and {len(extra) - 1} more" if len(extra) > 1 else ""
        return f"holds {extra[0]!r}{more}, which aimmcal did not write; refusing to replace it"
    return None


def check_output_folder(path: str | os.PathLike[str], *, replace: bool = False, force: bool = False) -> None:
    """Refuse, before any work, an output folder that cannot be created or (``replace``) may not be replaced.

    Parameters
    ----------
    path : path-like
        The folder.
    replace : bool
        The folder will be replaced whole (``aimmcal run``): it must be absent, empty, or an
        earlier aimmcal output whose :data:`MARKER` lists every file in it (a file added by hand
        since, or a marker without aimmcal's file list, is not proof), unless ``force``.
    force : bool
        Replace a folder that aimmcal did not write.

    Raises
    ------
    DataError
        Naming the user's path.
    """
    user = os.fspath(path)
    if Path(path).is_symlink() and not Path(path).exists():
        raise DataError(f"is a dangling symbolic link (to {os.readlink(path)!r})", source=user)
    p = _real(path)
    if p.exists() and not p.is_dir():
        raise DataError("exists and is not a folder", source=user)
    if p.is_dir():
        if replace and not force:
            why = _not_written_by_aimmcal(p)
            if why is not None:
                raise DataError(f"{why} (choose another --out, empty it, or pass --force)", source=user)
        _check_creatable(p / MARKER, user)  # files are written into it
    if replace or not p.is_dir():
        _check_creatable(p, user)  # it is created (or staged) in its parent


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale_staging(path: str | os.PathLike[str], *, max_age_s: float = 7 * 24 * 3600.0) -> list[Path]:
    """Remove staging folders of ``path`` left by killed runs; return what was removed.

    Only folders named ``.NAME.partial-<pid>-*`` or ``.NAME.old-<pid>`` beside ``path`` that hold
    :data:`MARKER`, whose process is gone or which are older than ``max_age_s``, are removed.
    """
    p = Path(path)
    return _clean_stale(p.parent, re.compile(rf"^\.{re.escape(p.name)}\.(?:partial|old)-(\d+)(?:-.*)?$"), max_age_s)


_INSIDE = re.compile(r"^\.aimmcal-partial-(\d+)-.*$")


def _clean_stale(folder: Path, pattern: re.Pattern, max_age_s: float) -> list[Path]:
    """Remove the staging folders in ``folder`` named by ``pattern`` (group 1: the pid) of gone or old processes."""
    if not folder.is_dir():
        return []
    removed = []
    for entry in folder.iterdir():
        m = pattern.match(entry.name)
        if not m or not entry.is_dir() or entry.is_symlink() or not (entry / MARKER).is_file():
            continue
        with contextlib.suppress(OSError):
            old = time.time() - entry.stat().st_mtime > max_age_s
            if int(m.group(1)) != os.getpid() and (old or not _pid_alive(int(m.group(1)))):
                shutil.rmtree(entry)
                removed.append(entry)
    return removed


def stage_folder(path: str | os.PathLike[str]) -> Path:
    """A new staging folder beside ``path`` (marker inside, usual permissions); see :func:`publish`."""
    p = _real(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_staging(p)
    try:
        return _new_staging(p.parent, f".{p.name}.partial-{os.getpid()}-", "replaced whole by the next run")
    except OSError as exc:  # a full disk names the user's folder
        from aimmcal.io.atomic import with_path

        raise with_path(exc, path) from None


def _new_staging(parent: Path, prefix: str, note: str) -> Path:
    """A new folder ``parent/prefix<random>`` with the usual permissions and :data:`MARKER` (saying ``note``)."""
    staging = Path(tempfile.mkdtemp(prefix=prefix, dir=parent))
    try:
        os.chmod(staging, 0o777 & ~_umask())  # mkdtemp makes 0700
        (staging / MARKER).write_text(f"written by aimmcal (pid {os.getpid()}); {note}\n", encoding="utf-8")
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return staging


def publish(staging: Path, path: str | os.PathLike[str], *, force: bool = False) -> None:
    """Move the finished ``staging`` folder onto ``path``; an existing ``path`` is replaced whole.

    The marker of ``staging`` gets the list of the files in it (what aimmcal wrote: the next run
    replaces the folder only while it holds nothing else). The replacement rule of
    :func:`check_output_folder` is checked again here (the folder may have changed during the
    run). A symbolic link ``path`` stays: the folder it points to is replaced.
    """
    out = _real(path)
    check_output_folder(path, replace=True, force=force)
    marker = staging / MARKER
    head = marker.read_text(encoding="utf-8").splitlines()[:1] if marker.is_file() else []
    head = head or [f"written by aimmcal (pid {os.getpid()}); replaced whole by the next run"]
    marker.write_text("\n".join([*head, "files:", *_tree(staging)]) + "\n", encoding="utf-8")
    old = None
    if out.exists():
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        if old.is_symlink() or old.is_file():
            old.unlink()
        elif old.exists():
            shutil.rmtree(old)
        os.replace(out, old)
    os.replace(staging, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def files_into(folder: str | os.PathLike[str], *, max_age_s: float = 7 * 24 * 3600.0) -> Iterator[Path]:
    """A staging folder for a command's files in ``folder``; they are moved in only if the block succeeds.

    Yields ``folder/.aimmcal-partial-<pid>-<random>`` (with :data:`MARKER`; ``folder`` is created
    if needed). On a normal exit every file written there is moved into ``folder``
    (:func:`os.replace`: a file of the same name is replaced, nothing else is touched); on an
    exception the staging folder is removed, and ``folder`` too if this call created it and it is
    still empty. Staging folders of killed commands are removed by the next call. Files only: a
    subfolder whose name already exists in ``folder`` is refused (its content is not aimmcal's to
    merge or delete).
    """
    target = Path(folder)
    created = not target.exists()
    target.mkdir(parents=True, exist_ok=True)
    staging = None
    try:
        _clean_stale(target, _INSIDE, max_age_s)
        staging = _new_staging(target, f".aimmcal-partial-{os.getpid()}-", "moved into its folder when complete")
        yield staging
        entries = [e for e in sorted(staging.iterdir()) if e.name != MARKER]
        # every clash found before the first file moves in: all files, or none
        clash = [e.name for e in entries if e.is_dir() and (target / e.name).exists()]
        if clash:
            raise DataError(f"{clash[0]!r} exists already; refusing to merge a folder into it", source=os.fspath(folder))
        for e in entries:
            there = target / e.name
            if there.is_symlink() or (there.exists() and not there.is_file()):
                what = "a symbolic link" if there.is_symlink() else "a folder" if there.is_dir() else "not a regular file"
                raise DataError(
                    f"is {what}; refusing to replace it with aimmcal's file (nothing was written)",
                    source=os.fspath(Path(folder) / e.name),
                )
        for entry in entries:
            os.replace(entry, target / entry.name)
    except BaseException as exc:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
        if created:
            with contextlib.suppress(OSError):
                target.rmdir()  # only if nothing else came in meanwhile
        from aimmcal.io.atomic import with_path

        raise with_path(exc, folder) from exc.__cause__  # a full disk names the user's folder
    shutil.rmtree(staging, ignore_errors=True)


def safe_child(folder: str | os.PathLike[str], name: str) -> Path:
    """``folder / name``, refusing a ``name`` that would leave ``folder`` (separator, ``..``, control character)."""
    if not name or "/" in name or "\\" in name or name in (".", "..") or ".." in name or not name.isprintable():
        raise DataError(f"file name {name!r} would leave the output folder", source=os.fspath(folder))
    return Path(folder) / name


def check_outputs(folder: str | os.PathLike[str] | None, *files: str | os.PathLike[str] | None) -> None:
    """:func:`check_output_folder` for ``folder`` and :func:`check_output_file` for each of ``files``
    that is given (commands call it with their ``--out`` and ``--json`` before the work starts)."""
    if folder:
        check_output_folder(folder)
    for f in files:
        if f:
            check_output_file(f)
