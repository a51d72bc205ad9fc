"""Reading a user's text file safely: bounded size, strict UTF-8, no binary, BOM accepted.

Every file reader of the package (CSV and YAML) goes through :func:`read_text`, so a file that
is too large, endless (``/dev/zero``, a pipe), binary or not UTF-8 is refused with one line
naming the file, before anything is allocated for its content. Leaf utility: no aimmcal
imports other than the error type.
"""

from __future__ import annotations

import math
import os
import stat
from collections.abc import Callable, Iterable
from pathlib import Path

from aimmcal.errors import DataError

#: Largest CSV file read (bytes). 25 000 measurement rows take about 5 MB.
MAX_CSV_BYTES = 64 * 1024 * 1024
#: Largest YAML file read (bytes): workshop, robot and camera files are a few kB.
MAX_YAML_BYTES = 1024 * 1024
#: Longest YAML line (characters): a longer one is refused before parsing (a 3 MB name).
MAX_YAML_LINE_CHARS = 10_000
#: Largest CSV data line count (rows) of any CSV file.
MAX_CSV_LINES = 2_000_000
#: Longest CSV line (characters); a measurement row is a few hundred.
MAX_CSV_LINE_CHARS = 65536

_CHUNK = 1 << 20
_BOM = "\ufeff"


def read_text(path: str | os.PathLike[str], *, max_bytes: int, what: str = "text") -> str:
    """The content of ``path`` as a string (UTF-8, a leading BOM removed).

    Reads at most ``max_bytes + 1`` bytes in chunks, so endless inputs stop early.

    Parameters
    ----------
    path : path-like
        The file.
    max_bytes : int
        Largest accepted size in bytes.
    what : str
        What the file should be ("CSV", "YAML"), for the messages.

    Raises
    ------
    DataError
        Missing file or a folder, larger than ``max_bytes``, a NUL byte (binary data), or
        bytes that are not UTF-8 (the message gives the line and the byte).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> tmp = tempfile.TemporaryDirectory()
    >>> p = pathlib.Path(tmp.name) / "a.csv"
    >>> _ = p.write_bytes(b"\\xef\\xbb\\xbfx,y\\n1,2\\n")   # Excel's "CSV UTF-8" starts with a BOM
    >>> read_text(p, max_bytes=100)
    'x,y\\n1,2\\n'
    >>> tmp.cleanup()
    """
    p = Path(path)
    name = str(p)
    chunks: list[bytes] = []
    size = 0
    _require_regular(p, name, what)
    try:
        with open(p, "rb") as f:
            while True:
                chunk = f.read(min(_CHUNK, max_bytes + 1 - size))
                if not chunk:
                    break
                if b"\0" in chunk:
                    raise DataError(f"binary data (a NUL byte), expected a UTF-8 {what} file", source=name)
                chunks.append(chunk)
                size += len(chunk)
                if size > max_bytes:
                    raise DataError(f"larger than the limit of {max_bytes} bytes for a {what} file", source=name)
    except FileNotFoundError:
        raise DataError("file not found", source=name) from None
    except IsADirectoryError:
        raise DataError(f"is a folder, expected a {what} file", source=name) from None
    except PermissionError:
        raise DataError("permission denied", source=name) from None
    except OSError as exc:
        raise DataError(f"cannot be read: {exc.strerror or exc}", source=name) from None
    data = b"".join(chunks)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise DataError(
            f"not UTF-8 text (byte 0x{data[exc.start]:02x} at line {line}); save the file as UTF-8", source=name
        ) from None
    return text[1:] if text.startswith(_BOM) else text


def _require_regular(p: Path, name: str, what: str) -> None:
    """Refuse, before opening it, a FIFO (opening blocks until a writer comes), socket or device
    (``/dev/zero`` never ends); a missing file or a folder is left to the caller's messages."""
    try:
        st = os.stat(p)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise DataError(f"cannot be read: {exc.strerror or exc}", source=name) from None
    if not (stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode)):
        kind = "a FIFO (named pipe)" if stat.S_ISFIFO(st.st_mode) else "a socket" if stat.S_ISSOCK(st.st_mode) else "a device"
        raise DataError(f"is {kind}, expected a regular {what} file", source=name)


def check_delimiter(header: list[str], where: str) -> None:
    """Refuse a header that is one cell holding semicolons or tabs (a CSV exported with another
    separator, e.g. by a spreadsheet in a locale with a decimal comma), naming the separator."""
    if len(header) == 1:
        for sep, what in ((";", "semicolons"), ("\t", "tabs")):
            if sep in header[0]:
                raise DataError(
                    f"the header is one column holding {what}: aimmcal reads comma-separated CSV with "
                    "'.' as the decimal point (export with ',' as the separator)",
                    source=where,
                )


def csv_lines(text: str, source: str) -> list[str]:
    """``text`` split into lines, refusing more than :data:`MAX_CSV_LINES` lines or a line longer
    than :data:`MAX_CSV_LINE_CHARS` characters (a :class:`DataError` naming ``source:line``)."""
    lines = text.splitlines()
    if len(lines) > MAX_CSV_LINES:
        raise DataError(f"{len(lines)} lines, more than the limit of {MAX_CSV_LINES}", source=source)
    lengths = list(map(len, lines))
    if lengths and max(lengths) > MAX_CSV_LINE_CHARS:
        long = next(i for i, n in enumerate(lengths) if n > MAX_CSV_LINE_CHARS)
        raise DataError(
            f"line of {len(lines[long])} characters, longer than the limit of {MAX_CSV_LINE_CHARS}", source=f"{source}:{long + 1}"
        )
    return lines


class IrregularText(Exception):
    """Raised by :func:`iter_line_blocks` when the file needs the whole-file reader (not an error by itself)."""


# bytes that str.splitlines() treats as line ends besides \n and \r\n (\r alone is checked separately),
# and the quote character (a quoted CSV cell may span lines)
_IRREGULAR = (b"\x0b", b"\x0c", b"\x1c", b"\x1d", b"\x1e", b"\xc2\x85", b"\xe2\x80\xa8", b"\xe2\x80\xa9", b'"', b"\0")


def iter_line_blocks(
    path: str | os.PathLike[str],
    *,
    max_bytes: int,
    max_lines: int = MAX_CSV_LINES,
    max_line_chars: int = MAX_CSV_LINE_CHARS,
    block_bytes: int = _CHUNK,
):
    """Lines of a plain CSV file in blocks, reading ``block_bytes`` at a time: yields ``(first_line, lines)``.

    ``first_line`` is the 1-based number of the block's first line; the lines are those of
    ``read_text(...).splitlines()`` (a leading BOM removed). Only plain files stream: one without
    quotes, NUL bytes or line ends other than ``\\n`` / ``\\r\\n``, valid UTF-8, within ``max_bytes``,
    ``max_lines`` and ``max_line_chars``. For anything else it raises :class:`IrregularText` (possibly after
    some blocks), and the caller reads the file whole with :func:`read_text` and :func:`csv_lines`,
    which give the exact error message, or handle the quoting. Memory: one block.

    Raises
    ------
    IrregularText
        See above. A missing file, a folder and the like raise it too (``read_text`` names them).
    """
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            raise IrregularText  # a FIFO would block the open: read_text names it
        f = open(path, "rb")  # noqa: SIM115 (closed in the finally below; a generator)
    except OSError:
        raise IrregularText from None
    try:
        size = 0
        line = 1
        carry = b""
        first = True
        while True:
            chunk = f.read(block_bytes)
            size += len(chunk)
            if size > max_bytes:
                raise IrregularText
            data = carry + chunk
            if not chunk:
                if not data:
                    return
                body, carry = data, b""
            else:
                cut = data.rfind(b"\n")
                if cut < 0:
                    if len(data) > 4 * max_line_chars + 4:
                        raise IrregularText  # a line longer than the limit: read_text/csv_lines name it
                    carry = data
                    continue
                body, carry = data[: cut + 1], data[cut + 1 :]
            if any(b in body for b in _IRREGULAR) or body.count(b"\r") != body.count(b"\r\n"):
                raise IrregularText
            try:
                text = body.decode("utf-8")
            except UnicodeDecodeError:
                raise IrregularText from None
            if first:
                text = text[1:] if text.startswith(_BOM) else text
                first = False
            lines = text.replace("\r\n", "\n").split("\n")
            if lines and lines[-1] == "":
                lines.pop()
            if lines and max(map(len, lines)) > max_line_chars:
                raise IrregularText
            if line - 1 + len(lines) > max_lines:
                raise IrregularText
            yield line, lines
            line += len(lines)
            if not chunk:
                return
    finally:
        f.close()


def numeric_cells(
    row: list[str],
    col: dict[str, int],
    numeric: list[str],
    limit: dict[str, float],
    where: str,
    scale: dict[str, float] | None = None,
) -> list[float]:
    """The cells ``numeric`` of one CSV row as floats: each a number, finite, and (times ``scale[c]``, the
    column's unit conversion) within ``±limit[c]``; otherwise DataError naming the column at ``where``."""
    out = []
    for c in numeric:
        cell = row[col[c]].strip()
        try:
            v = float(cell)
        except ValueError:
            raise DataError(f"column {c!r}: not a number: {cell!r}", source=where) from None
        if not math.isfinite(v):
            raise DataError(f"column {c!r}: not finite: {cell!r}", source=where)
        if scale:
            v *= scale.get(c, 1.0)
        if abs(v) > limit[c]:
            raise DataError(f"column {c!r}: {cell} is beyond the limit of {limit[c]:g} (units: deg, mm)", source=where)
        out.append(v)
    return out


def number_rows(
    reader: Iterable[list[str]],
    header: list[str],
    name: str,
    first_line: int,
    check: Callable[[str, float, str, str], None] | None = None,
) -> tuple[list[list[float]], list[int]]:
    """The data rows of a CSV whose every column is a number: ``(rows, line numbers)``.

    ``reader`` yields the rows after the header, the first of them on line ``first_line`` of file
    ``name``; blank rows and rows starting with ``#`` are skipped. Each cell must be a finite
    number; ``check(column, value, cell, where)`` may refuse more (a range). Raises DataError naming
    ``name:line`` and the column: a row with another cell count than ``header``, a cell that is not
    a (finite) number.
    """
    rows, line_nos = [], []
    for k, row in enumerate(reader):
        line_no = first_line + k
        if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
            continue
        where = f"{name}:{line_no}"
        if len(row) != len(header):
            raise DataError(f"{len(row)} cells, header has {len(header)}", source=where)
        vals = []
        for col, cell in zip(header, row, strict=True):
            try:
                v = float(cell)
            except ValueError:
                raise DataError(f"{col}: expected a number, got {cell.strip()!r}", source=where) from None
            if not math.isfinite(v):
                raise DataError(f"{col}: expected a finite number, got {cell.strip()!r}", source=where)
            if check is not None:
                check(col, v, cell, where)
            vals.append(v)
        rows.append(vals)
        line_nos.append(line_no)
    return rows, line_nos
