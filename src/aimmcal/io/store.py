"""The run store: one SQLite file that records every on-line calibration run.

A run is written in **one transaction** (``BEGIN IMMEDIATE`` … ``COMMIT``): the run row, its
measurement arrays, its output-file paths and its results all appear together, or — when
anything fails midway, including ``KeyboardInterrupt`` — none of them do. A run that could not
be completed is recorded with :meth:`RunStore.record_failure` (status ``"failed"`` and the cause),
so the database never holds a half-written run and always says why a run is missing results.

Storage choices (see ``docs/report-and-store.md``)
--------------------------------------------------
* measurements: each array is stored as the bytes of a ``.npy`` file (``numpy.save`` with
  ``allow_pickle=False``), so dtype, shape and every bit of every float come back unchanged;
  string arrays (station names) are stored as fixed-width unicode. Object arrays are refused.
* results: JSON text (``allow_nan=True``: NaN and ±inf survive a round trip in Python). numpy
  scalars and arrays inside the results are converted with ``.item()`` / ``.tolist()``; any
  other object that JSON cannot hold is refused with a :class:`~aimmcal.errors.DataError`.
* times: UTC, ISO 8601 with milliseconds, e.g. ``2025-03-01T09:30:00.123+00:00``.
* the headline numbers (mean position error before / after / compensated, mm) are copied into
  the run row so that :meth:`RunStore.list_runs` does not parse every results document.

Examples
--------
>>> import tempfile, pathlib, numpy as np
>>> tmp = tempfile.TemporaryDirectory()
>>> db = pathlib.Path(tmp.name) / "runs.sqlite"
>>> with RunStore(db) as store:
...     rid = store.record_run(workshop_yaml="hall: {}", seed=1,
...                            measurements={"q": np.zeros((2, 6))},
...                            results={"before": {"mean_mm": 1.5}}, outputs={})
...     store.get_run(rid).measurements["q"].shape
(2, 6)
>>> tmp.cleanup()
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import sqlite3
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from aimmcal import __version__
from aimmcal.errors import DataError

__all__ = [
    "SCHEMA_VERSION",
    "STATUSES",
    "RunRecord",
    "RunStore",
    "RunSummary",
    "UnknownRunError",
    "default_db_path",
]

#: Version of the table layout written by this module (the ``schema_version`` table).
SCHEMA_VERSION = 1

#: The values of a run's ``status``.
STATUSES = ("ok", "failed")

#: Seconds a writer waits for another process's write transaction before giving up.
BUSY_TIMEOUT_S = 30.0

_SCHEMA = """
CREATE TABLE schema_version (
    version INTEGER NOT NULL
);
CREATE TABLE runs (
    id                  INTEGER PRIMARY KEY AUTOINCREMENT,
    created_utc         TEXT    NOT NULL,
    status              TEXT    NOT NULL CHECK (status IN ('ok', 'failed')),
    seed                INTEGER,
    workshop_yaml       TEXT    NOT NULL,
    message             TEXT    NOT NULL DEFAULT '',
    aimmcal_version     TEXT    NOT NULL,
    before_mean_mm      REAL,
    after_mean_mm       REAL,
    compensated_mean_mm REAL,
    results_json        TEXT
);
CREATE TABLE measurements (
    run_id INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    name   TEXT    NOT NULL,
    dtype  TEXT    NOT NULL,
    shape  TEXT    NOT NULL,
    npy    BLOB    NOT NULL,
    PRIMARY KEY (run_id, name)
);
CREATE TABLE outputs (
    run_id INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    name   TEXT    NOT NULL,
    path   TEXT    NOT NULL,
    PRIMARY KEY (run_id, name)
);
"""

_TABLES = ("measurements", "outputs", "runs", "schema_version")


class UnknownRunError(DataError):
    """A run id that is not in the database."""


def default_db_path() -> Path:
    """The run database used when none is named.

    ``$AIMMCAL_DB`` if set; else ``$XDG_DATA_HOME/aimmcal/runs.sqlite`` when ``XDG_DATA_HOME`` is
    an absolute path (the XDG base-directory rule); else ``~/.local/share/aimmcal/runs.sqlite``.

    Examples
    --------
    >>> import os
    >>> os.environ["AIMMCAL_DB"] = "/tmp/x.sqlite"; str(default_db_path())
    '/tmp/x.sqlite'
    >>> del os.environ["AIMMCAL_DB"]
    """
    explicit = os.environ.get("AIMMCAL_DB")
    if explicit:
        return Path(explicit).expanduser()
    xdg = os.environ.get("XDG_DATA_HOME")
    base = Path(xdg) if xdg and os.path.isabs(xdg) else Path.home() / ".local" / "share"
    return base / "aimmcal" / "runs.sqlite"


@dataclass(frozen=True)
class RunSummary:
    """One line of :meth:`RunStore.list_runs`.

    Attributes
    ----------
    id : int
    created_utc : str
        ISO 8601, UTC.
    status : {"ok", "failed"}
    seed : int or None
    before_mean_mm, after_mean_mm, compensated_mean_mm : float or None
        Mean position error (mm) on the evaluation poses with the nominal model, the identified
        model, and the compensated commands; ``None`` for failed runs or missing keys.
    message : str
        The cause of a failure; free text for an ``ok`` run (often empty).
    """

    id: int
    created_utc: str
    status: str
    seed: int | None
    before_mean_mm: float | None
    after_mean_mm: float | None
    compensated_mean_mm: float | None
    message: str


@dataclass(frozen=True)
class RunRecord:
    """Everything recorded about one run (:meth:`RunStore.get_run`).

    Attributes
    ----------
    id, created_utc, status, seed, message
        As in :class:`RunSummary`.
    aimmcal_version : str
        Version of the library that recorded the run.
    workshop_yaml : str
        The workshop description, verbatim.
    measurements : dict of str to numpy.ndarray
        The arrays as given to :meth:`RunStore.record_run` (same dtype, shape and values); empty
        for a failed run.
    results : dict or None
        The results document; ``None`` for a failed run.
    outputs : dict of str to str
        Output name to file path, as given (the files themselves are not stored).
    output_sha256 : dict of str to str
        SHA-256 (hex) of each output file as it was when the run was recorded (a later run into
        the same folder replaces the files: :meth:`unchanged_outputs` tells which are still this
        run's). Empty for runs recorded before hashes were kept.
    """

    id: int
    created_utc: str
    status: str
    seed: int | None
    message: str
    aimmcal_version: str
    workshop_yaml: str
    measurements: dict[str, np.ndarray] = field(repr=False)
    results: dict | None = field(repr=False)
    outputs: dict[str, str]
    output_sha256: dict[str, str] = field(default_factory=dict, repr=False)

    def unchanged_outputs(self) -> dict[str, str]:
        """The outputs whose file still holds what this run wrote (same SHA-256); all existing files
        when no hashes were recorded."""
        keep = {}
        for name, p in self.outputs.items():
            if not Path(p).is_file():
                continue
            want = self.output_sha256.get(name)
            if want is None and self.output_sha256:
                continue  # recorded without a hash (not a file then): not this run's
            if want is None or _sha256(p) == want:
                keep[name] = p
        return keep

    def to_dict(self, *, arrays: bool = False) -> dict:
        """A JSON-ready document; measurements as ``{dtype, shape}`` unless ``arrays`` (then also ``values``)."""
        meas = {}
        for name, a in self.measurements.items():
            entry: dict[str, Any] = {"dtype": str(a.dtype), "shape": list(a.shape)}
            if arrays:
                entry["values"] = a.tolist()
            meas[name] = entry
        return {
            "id": self.id,
            "created_utc": self.created_utc,
            "status": self.status,
            "seed": self.seed,
            "message": self.message,
            "aimmcal_version": self.aimmcal_version,
            "results": self.results,
            "outputs": dict(self.outputs),
            "measurements": meas,
            "workshop_yaml": self.workshop_yaml,
        }


def _sha256(path: str | os.PathLike[str]) -> str | None:
    """SHA-256 (hex) of a regular file of at most 256 MB, else None."""
    import hashlib

    try:
        if not Path(path).is_file() or Path(path).stat().st_size > 256 << 20:
            return None
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        return h.hexdigest()
    except OSError:
        return None


_HASH_TABLE = (
    "CREATE TABLE IF NOT EXISTS output_sha256 (run_id INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE, "
    "name TEXT NOT NULL, sha256 TEXT NOT NULL, PRIMARY KEY (run_id, name))"
)


def _now_utc() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _json_default(obj: object) -> object:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"a {type(obj).__name__} cannot be stored as JSON")


def _encode_results(results: Mapping) -> str:
    try:
        return json.dumps(results, default=_json_default, allow_nan=True)
    except (TypeError, ValueError) as exc:
        raise DataError(f"not JSON-serialisable ({exc})", source="results") from exc


def _encode_array(name: str, value: object) -> tuple[str, str, bytes]:
    """``(dtype, shape, npy bytes)`` of one measurement array."""
    a = np.asarray(value)
    if a.dtype.hasobject:
        raise DataError(
            "expected a numeric, boolean or string array, got dtype object (mixed or ragged content)",
            source=f"measurements[{name!r}]",
        )
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=False)
    return str(a.dtype), json.dumps(list(a.shape)), buf.getvalue()


def _decode_array(blob: bytes) -> np.ndarray:
    return np.load(io.BytesIO(blob), allow_pickle=False)


def _headline(results: Mapping, key: str) -> float | None:
    """``results[key]["mean_mm"]`` as a float, or ``None`` when absent or not a number."""
    block = results.get(key)
    if not isinstance(block, Mapping):
        return None
    v = block.get("mean_mm")
    if isinstance(v, bool) or not isinstance(v, (int, float, np.number)):
        return None
    return float(v)


def _check_seed(seed: int | None) -> int | None:
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise DataError(f"expected an integer or None, got {type(seed).__name__} {seed!r}", source="seed")
    seed = int(seed)
    if not -(2**63) <= seed < 2**63:
        raise DataError(f"must fit in a signed 64-bit integer, got {seed}", source="seed")
    return seed


def _check_text(value: object, name: str) -> str:
    if not isinstance(value, str):
        raise DataError(f"expected text (str), got {type(value).__name__}", source=name)
    return value


class RunStore:
    """A run database (SQLite).

    Parameters
    ----------
    path : path-like, optional
        The database file; default :func:`default_db_path`. Its folder is created if needed.
    create : bool, default True
        Create the file and the tables when the file does not exist or is empty. With
        ``create=False`` a missing file is a :class:`~aimmcal.errors.DataError` (commands that
        only read use this, so a mistyped ``--db`` does not leave an empty database behind).

    Raises
    ------
    DataError
        The file is not an SQLite database, is an SQLite database of something else, was
        written by a newer aimmcal, or cannot be opened. The message names the file.

    Notes
    -----
    Use as a context manager (``with RunStore(p) as store: ...``) or call :meth:`close`.
    Writes use ``BEGIN IMMEDIATE`` so two processes recording at once are serialised (each
    waits up to :data:`BUSY_TIMEOUT_S`); the default rollback journal is kept (no WAL).
    """

    def __init__(self, path: str | os.PathLike[str] | None = None, *, create: bool = True) -> None:
        self.path = Path(path) if path is not None else default_db_path()
        self._source = str(self.path)
        if self.path.is_dir():
            raise DataError("is a folder, expected an aimmcal run database file", source=self._source)
        if self.path.exists() and not self.path.is_file():  # /dev/null would get a /dev/null-journal
            raise DataError(
                "is not a regular file (a device, FIFO or socket), expected an aimmcal run database file", source=self._source
            )
        if not self.path.exists():
            if not create:
                raise DataError("no run database here (file not found; nothing has been recorded yet)", source=self._source)
            self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._con = sqlite3.connect(self.path, timeout=BUSY_TIMEOUT_S, isolation_level=None)
        except sqlite3.Error as exc:
            raise DataError(f"cannot open as an SQLite database ({exc})", source=self._source) from exc
        try:
            self._con.execute("PRAGMA foreign_keys = ON")
            self._open_schema(create)
        except sqlite3.DatabaseError as exc:
            self._con.close()
            raise DataError(f"not an aimmcal run database (SQLite: {exc})", source=self._source) from exc
        except BaseException:
            self._con.close()
            raise

    # -- schema -------------------------------------------------------------------------------

    def _tables(self) -> set[str]:
        rows = self._con.execute("SELECT name FROM sqlite_master WHERE type = 'table'").fetchall()
        return {r[0] for r in rows if not r[0].startswith("sqlite_")}

    def _open_schema(self, create: bool) -> None:
        tables = self._tables()
        if not tables:
            if not create:
                raise DataError("not an aimmcal run database (no tables)", source=self._source)
            with self._write():
                if not self._tables():  # another process may have created it while we waited
                    for stmt in _SCHEMA.split(";"):
                        if stmt.strip():
                            self._con.execute(stmt)
                    self._con.execute("INSERT INTO schema_version (version) VALUES (?)", (SCHEMA_VERSION,))
            tables = self._tables()
        if "schema_version" not in tables:
            raise DataError(
                f"not an aimmcal run database (an SQLite file with tables {', '.join(sorted(tables))})",
                source=self._source,
            )
        row = self._con.execute("SELECT MAX(version) FROM schema_version").fetchone()
        version = row[0] if row else None
        if version is None:
            raise DataError("not an aimmcal run database (empty schema_version table)", source=self._source)
        if version > SCHEMA_VERSION:
            raise DataError(
                f"schema version {version} was written by a newer aimmcal; this one reads up to {SCHEMA_VERSION}",
                source=self._source,
            )
        missing = set(_TABLES) - tables
        if missing:
            raise DataError(f"damaged run database (missing tables {', '.join(sorted(missing))})", source=self._source)
        self.schema_version = int(version)

    # -- transactions --------------------------------------------------------------------------

    @contextlib.contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        """A write transaction: ``BEGIN IMMEDIATE``; ``COMMIT`` on success, ``ROLLBACK`` on any exception.

        SQLite errors (a lock held longer than :data:`BUSY_TIMEOUT_S`, a full disk) become a
        :class:`~aimmcal.errors.DataError` naming the file.
        """
        con = self._con
        try:
            con.execute("BEGIN IMMEDIATE")
        except sqlite3.Error as exc:
            raise DataError(f"cannot start a write (SQLite: {exc})", source=self._source) from exc
        try:
            yield con
            con.execute("COMMIT")
        except BaseException as exc:
            if con.in_transaction:
                con.execute("ROLLBACK")
            if isinstance(exc, sqlite3.Error):
                raise DataError(f"write failed, nothing recorded (SQLite: {exc})", source=self._source) from exc
            raise

    # -- writing ------------------------------------------------------------------------------

    def record_run(
        self,
        *,
        workshop_yaml: str,
        seed: int | None,
        measurements: Mapping[str, np.ndarray],
        results: Mapping,
        outputs: Mapping[str, str | os.PathLike[str]],
        status: str = "ok",
        message: str = "",
        before_commit: Callable[[int], None] | None = None,
    ) -> int:
        """Record a completed run in one transaction; return its id.

        Parameters
        ----------
        workshop_yaml : str
            The workshop description (YAML text), stored verbatim.
        seed : int or None
            The run's random seed.
        measurements : mapping of str to array_like
            E.g. ``q`` (N, 6) rad, ``p_world`` (N, 3) mm, ``cov`` (N, 3, 3) mm², ``station``
            (N,) str. Stored as ``.npy`` bytes; read back with identical dtype, shape and values.
        results : mapping
            The results document (JSON-serialisable; numpy scalars/arrays are converted). Its
            ``before``, ``after`` and ``compensated`` ``mean_mm`` become the headline numbers.
        outputs : mapping of str to path
            Output name to file path (stored as text; the files are not copied).
        status : {"ok"}
            Failed runs are recorded with :meth:`record_failure`.
        message : str
            Free text shown by ``aimmcal history``.
        before_commit : callable(run_id), optional
            Called inside the transaction once every row is written, with the new id (e.g. to put
            the id into the run's report and publish its folder): if it raises, nothing is
            recorded and its exception propagates. Other writers wait while it runs.

        Raises
        ------
        DataError
            A value that cannot be stored (object array, non-JSON result, bad seed). Nothing is
            written: the transaction is rolled back, whatever the exception.
        """
        if status != "ok":
            raise DataError(f"record_run records status 'ok' only (use record_failure), got {status!r}", source="status")
        workshop_yaml = _check_text(workshop_yaml, "workshop_yaml")
        message = _check_text(message, "message")
        seed = _check_seed(seed)
        _check_mappings(results, measurements, outputs)
        with self._write() as con:
            cur = con.execute(
                "INSERT INTO runs (created_utc, status, seed, workshop_yaml, message, aimmcal_version,"
                " before_mean_mm, after_mean_mm, compensated_mean_mm) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    _now_utc(),
                    status,
                    seed,
                    workshop_yaml,
                    message,
                    __version__,
                    _headline(results, "before"),
                    _headline(results, "after"),
                    _headline(results, "compensated"),
                ),
            )
            run_id = int(cur.lastrowid)
            _insert_rows(con, run_id, measurements, outputs)
            # The results document is encoded last, inside the transaction: an unserialisable value
            # found here undoes the run, measurement and output rows written above.
            con.execute("UPDATE runs SET results_json = ? WHERE id = ?", (_encode_results(results), run_id))
            if before_commit is not None:
                before_commit(run_id)
            # the files as they are now (published by before_commit): show --html embeds only these
            con.execute(_HASH_TABLE)
            for name, p in outputs.items():
                digest = _sha256(p)
                if digest is not None:
                    con.execute("INSERT INTO output_sha256 (run_id, name, sha256) VALUES (?, ?, ?)", (run_id, name, digest))
        return run_id

    def record_failure(self, workshop_yaml: str, seed: int | None, error_message: str | BaseException) -> int:
        """Record a run that could not be completed: status ``"failed"`` and its cause; return its id.

        Parameters
        ----------
        workshop_yaml : str
            The workshop description as given (may itself be the bad input).
        seed : int or None
        error_message : str or BaseException
            The cause. An exception is recorded as ``"TypeName: message"``.
        """
        if isinstance(error_message, BaseException):
            text = str(error_message)
            error_message = f"{type(error_message).__name__}: {text}" if text else type(error_message).__name__
        error_message = _check_text(error_message, "error_message").strip() or "failed (no cause given)"
        workshop_yaml = _check_text(workshop_yaml, "workshop_yaml")
        seed = _check_seed(seed)
        with self._write() as con:
            cur = con.execute(
                "INSERT INTO runs (created_utc, status, seed, workshop_yaml, message, aimmcal_version)"
                " VALUES (?, 'failed', ?, ?, ?, ?)",
                (_now_utc(), seed, workshop_yaml, error_message, __version__),
            )
            return int(cur.lastrowid)

    # -- reading ------------------------------------------------------------------------------

    def list_runs(self, *, limit: int | None = None) -> list[RunSummary]:
        """All runs, oldest first; with ``limit``, only the newest ``limit`` of them (still oldest first)."""
        sql = (
            "SELECT id, created_utc, status, seed, before_mean_mm, after_mean_mm, compensated_mean_mm, message"
            " FROM runs ORDER BY id DESC"
        )
        params: tuple = ()
        if limit is not None:
            if limit < 0:
                raise DataError(f"must be >= 0, got {limit}", source="limit")
            sql += " LIMIT ?"
            params = (int(limit),)
        rows = self._read(sql, params)
        return [RunSummary(*r) for r in reversed(rows)]

    def run_ids(self) -> list[int]:
        """The ids of all recorded runs, ascending."""
        return [r[0] for r in self._read("SELECT id FROM runs ORDER BY id")]

    def get_run(self, run_id: int) -> RunRecord:
        """Everything recorded about run ``run_id``.

        Raises
        ------
        UnknownRunError
            No such run (the message says which ids exist).
        """
        rows = self._read(
            "SELECT id, created_utc, status, seed, message, aimmcal_version, workshop_yaml, results_json FROM runs WHERE id = ?",
            (int(run_id),),
        )
        if not rows:
            ids = self.run_ids()
            have = f"runs {ids[0]}–{ids[-1]} recorded" if ids else "no runs recorded"
            raise UnknownRunError(f"no run {run_id} ({have})", source=self._source)
        rid, created, status, seed, message, version, yaml_text, results_json = rows[0]
        meas = {
            name: _decode_array(blob)
            for name, blob in self._read("SELECT name, npy FROM measurements WHERE run_id = ? ORDER BY rowid", (rid,))
        }
        outs = dict(self._read("SELECT name, path FROM outputs WHERE run_id = ? ORDER BY rowid", (rid,)))
        hashes = {}
        if "output_sha256" in self._tables():
            hashes = dict(self._read("SELECT name, sha256 FROM output_sha256 WHERE run_id = ?", (rid,)))
        results = json.loads(results_json) if results_json is not None else None
        return RunRecord(
            id=rid,
            created_utc=created,
            status=status,
            seed=seed,
            message=message,
            aimmcal_version=version,
            workshop_yaml=yaml_text,
            measurements=meas,
            results=results,
            outputs=outs,
            output_sha256=hashes,
        )

    def _read(self, sql: str, params: tuple = ()) -> list[tuple]:
        try:
            return self._con.execute(sql, params).fetchall()
        except sqlite3.DatabaseError as exc:
            raise DataError(f"cannot read the run database (SQLite: {exc})", source=self._source) from exc

    # -- lifetime -----------------------------------------------------------------------------

    def close(self) -> None:
        """Close the connection (idempotent)."""
        self._con.close()

    def __enter__(self) -> RunStore:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()


def _check_mappings(results: object, measurements: object, outputs: object) -> None:
    """``results`` a mapping; ``measurements`` and ``outputs`` mappings keyed by non-empty strings."""
    if not isinstance(results, Mapping):
        raise DataError(f"expected a mapping (dict), got {type(results).__name__}", source="results")
    for kind, m in (("measurements", measurements), ("outputs", outputs)):
        if not isinstance(m, Mapping):
            raise DataError(f"expected a mapping (dict), got {type(m).__name__}", source=kind)
        for k in m:
            if not isinstance(k, str) or not k:
                raise DataError(f"names must be non-empty strings, got {k!r}", source=kind)


def _insert_rows(con: sqlite3.Connection, run_id: int, measurements: Mapping, outputs: Mapping) -> None:
    """A run's measurement arrays (``.npy`` bytes) and output paths, inside the caller's transaction."""
    for name, value in measurements.items():
        con.execute(
            "INSERT INTO measurements (run_id, name, dtype, shape, npy) VALUES (?, ?, ?, ?, ?)",
            (run_id, name, *_encode_array(name, value)),
        )
    for name, p in outputs.items():
        con.execute("INSERT INTO outputs (run_id, name, path) VALUES (?, ?, ?)", (run_id, name, os.fspath(p)))
