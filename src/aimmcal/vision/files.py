"""Camera files (YAML) and detection files (CSV) of the vision stage. See ``docs/vision.md``.

Camera file::

    units: {length: mm, pixels: px}
    cameras:
      - name: ir0
        width: 1280
        height: 1024
        fx: 1000.0
        fy: 1000.0
        cx: 639.5
        cy: 511.5
        distortion: [-0.05, 0.01, 0.0, 0.0, 0.0]   # OpenCV k1 k2 p1 p2 k3
        T_world_camera: [[r11, r12, r13, x], [r21, r22, r23, y], [r31, r32, r33, z], [0, 0, 0, 1]]

Detections file (one row per detection; a point a camera did not see has no row)::

    camera,point,u_px,v_px
    ir0,ball1,512.31,388.02

Errors are one line naming the file and the entry (``cameras[2]``) or row (``:5``).
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from aimmcal.errors import DataError
from aimmcal.io.atomic import atomic_write_text
from aimmcal.io.formats import CAMERAS
from aimmcal.io.schema import located, validate
from aimmcal.io.text import MAX_CSV_BYTES, MAX_YAML_BYTES, csv_lines, read_text
from aimmcal.io.values import finite_number
from aimmcal.io.yaml_io import dump_yaml, parse_yaml
from aimmcal.transforms import Array
from aimmcal.vision.camera import Camera

__all__ = ["Detections", "load_cameras", "load_detections", "save_cameras", "save_detections"]

_DET_HEADER = ("camera", "point", "u_px", "v_px")


_number = finite_number


def load_cameras(path: str | os.PathLike[str]) -> tuple[Camera, ...]:
    """Read a camera file: keys and types by :data:`aimmcal.io.formats.CAMERAS` (errors name the
    file's line and key), then every camera (K, distortion, pose) and unique names."""
    src = str(path)
    text = read_text(path, max_bytes=MAX_YAML_BYTES, what="YAML")
    doc = parse_yaml(text, src)
    validate(CAMERAS, doc, src, text=text)
    with located(src, text):
        cams = tuple(_camera(entry, src, f"{src}: cameras[{i}]") for i, entry in enumerate(doc["cameras"]))
    names = [c.name for c in cams]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise DataError(f"duplicate camera name(s) {', '.join(dup)}", source=src)
    return cams


def _camera(entry: dict, src: str, where: str) -> Camera:
    """One checked entry of ``cameras`` as a :class:`Camera`."""
    T = entry["T_world_camera"]
    if not all(isinstance(r, list) and len(r) == 4 for r in T):
        raise DataError("T_world_camera must be a 4x4 list of rows", source=f"{where}.T_world_camera")
    Tm = np.array([[_number(v, f"{where}.T_world_camera") for v in r] for r in T])
    fx, fy, cx, cy = (float(entry[k]) for k in ("fx", "fy", "cx", "cy"))
    try:
        return Camera.from_intrinsics(
            fx=fx,
            fy=fy,
            cx=cx,
            cy=cy,
            width=int(entry["width"]),
            height=int(entry["height"]),
            dist=[float(v) for v in entry["distortion"]],
            T_world_camera=Tm,
            name=str(entry["name"]),
        )
    except DataError as exc:
        raise DataError(str(exc), source=src) from None


def save_cameras(path: str | os.PathLike[str], cameras: Sequence[Camera]) -> None:
    """Write cameras to a camera file (atomically)."""
    entries = []
    for c in cameras:
        entries.append(
            {
                "name": c.name,
                "width": c.width,
                "height": c.height,
                "fx": float(c.K[0, 0]),
                "fy": float(c.K[1, 1]),
                "cx": float(c.K[0, 2]),
                "cy": float(c.K[1, 2]),
                "distortion": [float(v) for v in c.dist],
                "T_world_camera": [[float(v) for v in row] for row in c.T_world_camera],
            }
        )
    text = "# aimmcal camera file: OpenCV camera frame (x right, y down, z forward); mm, px\n"
    text += dump_yaml({"units": {"length": "mm", "pixels": "px"}, "cameras": entries}, sort_keys=False)
    atomic_write_text(path, text)


@dataclass(frozen=True)
class Detections:
    """Labelled 2-D detections per camera.

    Attributes
    ----------
    camera_names : tuple of str
    point_ids : tuple of str
    pixels : (n_cameras, n_points, 2) array
        ``(u, v)`` pixels, NaN where the camera has no detection of the point.
    """

    camera_names: tuple[str, ...]
    point_ids: tuple[str, ...]
    pixels: Array


def load_detections(path: str | os.PathLike[str], cameras: Sequence[Camera], point_ids: Sequence[str] | None = None) -> Detections:
    """Read a detections CSV for the given cameras.

    Parameters
    ----------
    path : path-like
    cameras : sequence of Camera
        Their names define the first axis; a row naming another camera is an error.
    point_ids : sequence of str, optional
        The expected points in order (e.g. the platform's balls); default: in order of appearance.
        A row naming another point is an error.
    """
    src = str(path)
    names = [c.name for c in cameras]
    text = read_text(path, max_bytes=MAX_CSV_BYTES, what="CSV")
    try:
        rows = list(csv.reader(io.StringIO("\n".join(csv_lines(text, src)))))
    except csv.Error as exc:
        raise DataError(f"malformed CSV ({exc})", source=src) from None
    if not rows or tuple(h.strip() for h in rows[0]) != _DET_HEADER:
        raise DataError(f"header must be {','.join(_DET_HEADER)}", source=f"{src}:1")
    ids: list[str] = list(point_ids) if point_ids is not None else []
    entries: list[tuple[int, int, float, float]] = []
    seen: set[tuple[int, str]] = set()
    for r, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        c, pid, u, v = _detection(row, cameras, f"{src}:{r}")
        if pid not in ids:
            if point_ids is not None:
                raise DataError(f"unknown point {pid!r}", source=f"{src}:{r}")
            ids.append(pid)
        if (c, pid) in seen:
            raise DataError(f"second detection of {pid} by {names[c]}", source=f"{src}:{r}")
        seen.add((c, pid))
        entries.append((c, ids.index(pid), u, v))
    px = np.full((len(names), len(ids), 2), np.nan)
    for c, p, u, v in entries:
        px[c, p] = (u, v)
    return Detections(tuple(names), tuple(ids), px)


def _detection(row: list[str], cameras: Sequence[Camera], where: str) -> tuple[int, str, float, float]:
    """One row ``camera,point,u_px,v_px``: the camera's index, the point id and the pixel (inside the image)."""
    names = [c.name for c in cameras]
    if len(row) != 4:
        raise DataError(f"expected 4 columns, got {len(row)}", source=where)
    cam, pid = row[0].strip(), row[1].strip()
    if cam not in names:
        raise DataError(f"unknown camera {cam!r} (cameras: {', '.join(names)})", source=where)
    try:
        u, v = float(row[2]), float(row[3])
    except ValueError:
        raise DataError(f"u_px, v_px must be numbers, got {row[2]!r}, {row[3]!r}", source=where) from None
    if not (math.isfinite(u) and math.isfinite(v)):
        raise DataError(f"u_px, v_px must be finite, got {row[2]!r}, {row[3]!r}", source=where)
    c = names.index(cam)
    ci = cameras[c]
    if not (-0.5 <= u < ci.width - 0.5 and -0.5 <= v < ci.height - 0.5):
        raise DataError(f"pixel ({u}, {v}) outside the {ci.width}x{ci.height} image of {cam}", source=where)
    return c, pid, u, v


def save_detections(path: str | os.PathLike[str], detections: Detections) -> None:
    """Write detections to a CSV (atomically); NaN entries are left out."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(_DET_HEADER)
    for c, cam in enumerate(detections.camera_names):
        for p, pid in enumerate(detections.point_ids):
            u, v = detections.pixels[c, p]
            if np.isfinite(u) and np.isfinite(v):
                w.writerow([cam, pid, f"{u:.4f}", f"{v:.4f}"])
    atomic_write_text(path, buf.getvalue())
