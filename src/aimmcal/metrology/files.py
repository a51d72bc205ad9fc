"""File formats for real readings: tracker distances, base-station sensor readings, point sets.

All files are UTF-8 CSV with a header row; ``#`` starts a comment line; units are in the column
names (``_mm``, ``_mm2``); an unknown column is an error; lengths beyond :data:`~aimmcal.io.values.MAX_ABS_MM`
and sigmas outside :data:`~aimmcal.io.values.SIGMA_RANGE_MM` are refused, and the file size is bounded
(:mod:`aimmcal.io.text`). Every loader validates each row and raises
:class:`~aimmcal.errors.DataError` with ``source="<file>:<line>"`` naming the first bad row.
Writers are atomic (:mod:`aimmcal.io.atomic`). Formats (see ``docs/metrology.md``):

``distances.csv``  (one or more observation stations of trackers)::

    station,tracker_id,point_id,distance_mm,sigma_mm
    A,T1,P001,5234.10342,0.005

``station,`` and ``sigma_mm`` are optional (defaults: the file stem and the ``sigma_mm`` argument).

``sensor_readings.csv``  (base-station laser displacement sensors)::

    set_id,station,sensor_id,distance_mm,status
    1,BS1,U1.S1,80.0123,ok
    1,BS1,U1.S2,,out_of_range

``set_id`` is optional (default ``1``); ``status`` is ``ok`` or ``out_of_range``.

``points.csv``  (common points / SMRs in one frame)::

    point_id,x_mm,y_mm,z_mm,sigma_mm
    P001,1000.0,2000.0,300.0,0.01

with either no uncertainty columns, ``sigma_mm`` (isotropic), or the six
``cxx_mm2,cxy_mm2,cxz_mm2,cyy_mm2,cyz_mm2,czz_mm2`` (``cxx … czz`` are read as the same columns).
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from aimmcal.errors import DataError
from aimmcal.io.atomic import atomic_write_text
from aimmcal.io.formats import COVARIANCE_ALIASES, COVARIANCE_COLUMNS
from aimmcal.io.text import MAX_CSV_BYTES, csv_lines, read_text
from aimmcal.io.values import MAX_ABS_MM, SIGMA_RANGE_MM
from aimmcal.metrology.base_station import SensorReadings
from aimmcal.metrology.multilateration import DistanceReadings
from aimmcal.metrology.transfer import PointSet

__all__ = [
    "load_distance_readings",
    "load_point_set",
    "load_sensor_readings",
    "save_distance_readings",
    "save_point_set",
    "save_sensor_readings",
]

_COV = COVARIANCE_COLUMNS


def _cells(line: str, src: str) -> list[str]:
    try:
        return next(csv.reader([line]))
    except csv.Error as exc:
        raise DataError(f"malformed CSV ({exc})", source=src) from None


def _rows(
    path: str | os.PathLike[str], required: Sequence[str], optional: Sequence[str] = ()
) -> Iterator[tuple[str, dict[str, str]]]:
    """Yield ``(source, row)`` for each data row; ``source`` is ``"file:line"``.

    A column that is neither ``required`` nor ``optional`` is an error (a typo is never ignored).
    """
    p = Path(path)
    text = read_text(p, max_bytes=MAX_CSV_BYTES, what="CSV")
    lines = [(i + 1, ln) for i, ln in enumerate(csv_lines(text, str(p))) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise DataError("empty file: expected a header row and data rows", source=str(p))
    head_no, head = lines[0]
    header = [COVARIANCE_ALIASES.get(h.strip(), h.strip()) for h in _cells(head, f"{p}:{head_no}")]  # cxx: cxx_mm2
    missing = [c for c in required if c not in header]
    if missing:
        raise DataError(f"header lacks column(s) {missing}; got {header}", source=f"{p}:{head_no}")
    unknown = [c for c in header if c not in required and c not in optional]
    if unknown:
        raise DataError(f"unknown column(s) {unknown} (expected {', '.join([*required, *optional])})", source=f"{p}:{head_no}")
    if len(set(header)) != len(header):
        raise DataError(f"duplicate column names in header {header}", source=f"{p}:{head_no}")
    if len(lines) == 1:
        raise DataError("no data rows after the header", source=str(p))
    for no, ln in lines[1:]:
        cells = _cells(ln, f"{p}:{no}")
        if len(cells) != len(header):
            raise DataError(f"expected {len(header)} fields, got {len(cells)}", source=f"{p}:{no}")
        yield f"{p}:{no}", {h: c.strip() for h, c in zip(header, cells, strict=True)}


def _number(
    row: dict[str, str], col: str, src: str, *, positive: bool = False, bounds: tuple[float, float] = (-MAX_ABS_MM, MAX_ABS_MM)
) -> float:
    raw = row[col]
    try:
        v = float(raw)
    except ValueError:
        raise DataError(f"{col} {raw!r} is not a number", source=src) from None
    if not np.isfinite(v):
        raise DataError(f"{col} is {raw!r}, expected a finite number", source=src)
    if positive and v <= 0:
        raise DataError(f"{col} is {v:g}, expected > 0", source=src)
    if not bounds[0] <= v <= bounds[1]:
        raise DataError(f"{col} is {v:g}, outside the accepted range [{bounds[0]:g}, {bounds[1]:g}]", source=src)
    return v


def _text(row: dict[str, str], col: str, src: str) -> str:
    v = row[col]
    if not v:
        raise DataError(f"{col} is empty", source=src)
    return v


def load_distance_readings(path: str | os.PathLike[str], *, sigma_mm: float | None = None) -> dict[str, DistanceReadings]:
    """Tracker interferometer readings, per observation station.

    Parameters
    ----------
    path : path-like
        CSV with columns ``tracker_id, point_id, distance_mm`` and optionally ``station``,
        ``sigma_mm``.
    sigma_mm : float, optional
        Reading sigma (mm) for files without a ``sigma_mm`` column.

    Returns
    -------
    dict station -> DistanceReadings
        Trackers and points in order of first appearance.
    """
    src0 = str(path)
    groups: dict[str, dict[str, list]] = {}
    seen: dict[tuple[str, str, str], str] = {}
    for src, row in _rows(path, ("tracker_id", "point_id", "distance_mm"), ("station", "sigma_mm")):
        st = row.get("station") or Path(path).stem
        t, p = _text(row, "tracker_id", src), _text(row, "point_id", src)
        d = _number(row, "distance_mm", src, positive=True)
        if "sigma_mm" in row:
            s = _number(row, "sigma_mm", src, positive=True, bounds=SIGMA_RANGE_MM)
        elif sigma_mm is not None:
            s = float(sigma_mm)
        else:
            raise DataError("no sigma_mm column and no sigma_mm given", source=src)
        key = (st, t, p)
        if key in seen:
            raise DataError(f"tracker {t} read point {p} twice (first at {seen[key]})", source=src)
        seen[key] = src
        g = groups.setdefault(st, {"t": [], "p": [], "d": [], "s": []})
        g["t"].append(t)
        g["p"].append(p)
        g["d"].append(d)
        g["s"].append(s)
    out = {}
    for st, g in groups.items():
        tid = list(dict.fromkeys(g["t"]))
        pid = list(dict.fromkeys(g["p"]))
        ti = {v: i for i, v in enumerate(tid)}
        pi = {v: i for i, v in enumerate(pid)}
        try:
            out[st] = DistanceReadings(
                tuple(tid),
                tuple(pid),
                np.array([ti[v] for v in g["t"]]),
                np.array([pi[v] for v in g["p"]]),
                np.array(g["d"]),
                np.array(g["s"]),
            )
        except DataError as exc:
            raise DataError(str(exc), source=f"{src0} station {st}") from exc
    return out


def save_distance_readings(path: str | os.PathLike[str], readings: dict[str, DistanceReadings]) -> None:
    """Write readings in the format of :func:`load_distance_readings` (atomically)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["station", "tracker_id", "point_id", "distance_mm", "sigma_mm"])
    for st, r in readings.items():
        for t, p, d, s in zip(r.tracker_index, r.point_index, r.distance, r.sigma, strict=True):
            w.writerow([st, r.tracker_ids[t], r.point_ids[p], f"{d:.6f}", f"{s:.6g}"])
    atomic_write_text(path, buf.getvalue())


def load_sensor_readings(path: str | os.PathLike[str]) -> list[SensorReadings]:
    """Base-station readings, one :class:`SensorReadings` per ``(set_id, station)`` in file order.

    ``status`` ``ok`` needs a finite ``distance_mm``; ``out_of_range`` may leave it empty. A
    ``NaN`` or missing distance with status ``ok`` is an error naming the row.
    """
    groups: dict[tuple[str, str], dict[str, list]] = {}
    seen: dict[tuple[str, str, str], str] = {}
    set_station: dict[str, tuple[str, str]] = {}
    last_set = None
    for src, row in _rows(path, ("station", "sensor_id", "distance_mm", "status"), ("set_id",)):
        key = (row.get("set_id") or "1", _text(row, "station", src))
        first = set_station.setdefault(key[0], (key[1], src))
        if first[0] != key[1]:
            raise DataError(f"set_id {key[0]} is used for station {first[0]} (at {first[1]}) and {key[1]}", source=src)
        if key[0] != last_set and key in groups:
            raise DataError(f"set_id {key[0]} appears again after other sets (duplicate set_id?)", source=src)
        last_set = key[0]
        sid = _text(row, "sensor_id", src)
        status = row["status"].lower()
        if status not in ("ok", "out_of_range"):
            raise DataError(f"status {row['status']!r}, expected 'ok' or 'out_of_range'", source=src)
        if status == "ok":
            d = _number(row, "distance_mm", src, positive=True)
        else:
            d = float("nan")
        if (*key, sid) in seen:
            raise DataError(f"sensor {sid} appears twice in set {key[0]} (first at {seen[(*key, sid)]})", source=src)
        seen[(*key, sid)] = src
        g = groups.setdefault(key, {"id": [], "d": [], "v": []})
        g["id"].append(sid)
        g["d"].append(d)
        g["v"].append(status == "ok")
    return [SensorReadings(st, tuple(g["id"]), np.array(g["d"]), np.array(g["v"])) for (_, st), g in groups.items()]


def save_sensor_readings(path: str | os.PathLike[str], readings: Sequence[SensorReadings]) -> None:
    """Write readings in the format of :func:`load_sensor_readings` (atomically); set ids 1, 2, ..."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["set_id", "station", "sensor_id", "distance_mm", "status"])
    for k, r in enumerate(readings, start=1):
        for sid, d, v in zip(r.sensor_ids, r.distance, r.valid, strict=True):
            w.writerow([k, r.station, sid, f"{d:.6f}" if v else "", "ok" if v else "out_of_range"])
    atomic_write_text(path, buf.getvalue())


def load_point_set(path: str | os.PathLike[str], *, frame: str | None = None) -> PointSet:
    """Points in one frame (common points, SMRs), with optional uncertainties (see module doc)."""
    ids, pts, covs = [], [], []
    mode = None
    for src, row in _rows(path, ("point_id", "x_mm", "y_mm", "z_mm"), ("sigma_mm", *_COV)):
        if mode is None:
            mode = "full" if all(c in row for c in _COV) else ("sigma" if "sigma_mm" in row else "none")
        ids.append(_text(row, "point_id", src))
        pts.append([_number(row, c, src) for c in ("x_mm", "y_mm", "z_mm")])
        if mode == "sigma":
            s = _number(row, "sigma_mm", src, positive=True, bounds=SIGMA_RANGE_MM)
            covs.append(np.eye(3) * s**2)
        elif mode == "full":
            var = (-(SIGMA_RANGE_MM[1] ** 2), SIGMA_RANGE_MM[1] ** 2)
            xx, xy, xz, yy, yz, zz = (_number(row, c, src, bounds=var) for c in _COV)
            C = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
            if np.linalg.eigvalsh(C)[0] < SIGMA_RANGE_MM[0] ** 2:
                raise DataError(
                    f"point {ids[-1]}: covariance is not positive definite (smallest eigenvalue below "
                    f"{SIGMA_RANGE_MM[0] ** 2:g} mm²)",
                    source=src,
                )
            covs.append(C)
    try:
        return PointSet(tuple(ids), np.array(pts), np.array(covs) if covs else None, frame or Path(path).stem)
    except DataError as exc:
        raise DataError(str(exc), source=str(path)) from exc


def save_point_set(path: str | os.PathLike[str], points: PointSet) -> None:
    """Write a point set (with full covariances if it has them), atomically."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["point_id", "x_mm", "y_mm", "z_mm", *(_COV if points.covariances is not None else ())])
    for i, pid in enumerate(points.ids):
        row = [pid, *(f"{v:.6f}" for v in points.points[i])]
        if points.covariances is not None:
            C = points.covariances[i]
            row += [f"{C[a, b]:.6e}" for a, b in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))]
        w.writerow(row)
    atomic_write_text(path, buf.getvalue())
