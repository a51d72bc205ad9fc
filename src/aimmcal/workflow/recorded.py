"""The on-line calibration from recorded device files instead of live devices.

``aimmcal run --record`` writes, beside its outputs, a ``devices/`` folder with exactly what the
devices reported; a real cell produces the same files. :func:`process_recorded` runs every
non-interactive stage from them — the same library calls as the live procedure:

| file | device | format |
|---|---|---|
| ``tracker_distances.csv`` | laser trackers (interferometer distances) | ``docs/metrology.md`` |
| ``ir_cameras.yaml`` | IR cameras with their calibrated exterior poses | ``docs/vision.md`` |
| ``ir_detections_<WS>.csv`` | IR ball centroids at workstation WS | ``docs/vision.md`` (points ``ball1``…) |
| ``station_readings.csv`` | base-station laser-displacement readings, one set per measurement | ``docs/metrology.md`` |
| ``station_poses.csv`` | joint angles at each reading set | ``set_id, workstation, station, turn, q1_deg … qn_deg`` |

:func:`recorded_devices` turns the folder into a :class:`~aimmcal.workflow.devices.Devices`
object and :func:`process_recorded` runs the same procedure function as the live run
(:func:`aimmcal.workflow.online.run_procedure`) on it: a recording cannot be steered, so it
answers ``recorded_visits`` with its reading sets instead of ``move_to``/``ccd_reading``.

There is no truth here: the accuracy is evaluated on held-out measurements (``validation_fraction``
of the first workstation's measurements, seeded; 0 uses them all, as the live run does), which
include the measurement error.
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from aimmcal.errors import DataError
from aimmcal.evaluation import ErrorStats
from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import CalibrationResult
from aimmcal.io.atomic import atomic_write_text
from aimmcal.io.outdir import safe_child
from aimmcal.io.text import MAX_CSV_BYTES, csv_lines, read_text
from aimmcal.io.values import MAX_ABS_DEG
from aimmcal.metrology.files import load_distance_readings, load_sensor_readings, save_distance_readings, save_sensor_readings
from aimmcal.metrology.multilateration import TrackerDistances
from aimmcal.transforms import Array
from aimmcal.vision.files import Detections, load_cameras, load_detections, save_cameras, save_detections
from aimmcal.workflow.devices import Devices, device_interface
from aimmcal.workflow.online import OnlineRun, ProcedureOptions, run_procedure
from aimmcal.workflow.workshop import Workshop, station_designs

POSES_HEADER_START = ("set_id", "workstation", "station", "turn")


def ball_ids(ws: Workshop) -> tuple[str, ...]:
    return tuple(f"ball{i + 1}" for i in range(len(ws.balls_platform)))


class DeviceLog(Protocol):
    """What a device session kept of its replies: its workshop and ``log`` — ``tracker`` (the
    distances, :class:`~aimmcal.metrology.multilateration.TrackerDistances`),
    ``ir`` (workstation -> pixels) and ``station`` (list of (workstation, station, turn,
    q, readings)), e.g. :class:`aimmcal.simulation.twin.DigitalTwin`."""

    workshop: Workshop
    log: dict


def write_device_files(twin: DeviceLog, ir_cameras, folder: str | os.PathLike[str]) -> dict[str, str]:
    """Write what ``twin``'s devices reported during a run (see module docs); return the paths."""
    d = Path(folder)
    ws = twin.workshop
    files = {}
    if twin.log["tracker"] is not None:
        # the distances with the σ the procedure weighted them by (the workshop's published figure)
        save_distance_readings(
            d / "tracker_distances.csv", {k: r.with_sigma(ws.distance_noise_mm) for k, r in twin.log["tracker"].items()}
        )
        files["tracker distances"] = str(d / "tracker_distances.csv")
    save_cameras(d / "ir_cameras.yaml", ir_cameras)
    files["IR cameras"] = str(d / "ir_cameras.yaml")
    for name, px in twin.log["ir"].items():
        p = safe_child(d, f"ir_detections_{name}.csv")  # workstation names are checked at load; this is the guard
        save_detections(p, Detections(tuple(c.name for c in ir_cameras), ball_ids(ws), px))
        files[f"IR detections {name}"] = str(p)
    log = twin.log["station"]
    save_sensor_readings(d / "station_readings.csv", [r for *_, r in log])
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    n = ws.robot.n_joints
    w.writerow([*POSES_HEADER_START, *[f"q{j}_deg" for j in range(1, n + 1)]])
    for i, (wsn, st, k, q, _) in enumerate(log, start=1):
        w.writerow([i, wsn, st, k, *[repr(float(v)) for v in np.rad2deg(q)]])
    atomic_write_text(d / "station_poses.csv", out.getvalue())
    files["station readings"] = str(d / "station_readings.csv")
    files["station poses"] = str(d / "station_poses.csv")
    return files


def _read_poses(path: Path, n_joints: int) -> list[tuple[int, str, str, int, Array, int]]:
    """Rows ``(set_id, workstation, station, turn, q (rad), line)`` of ``station_poses.csv``."""
    text = read_text(path, max_bytes=MAX_CSV_BYTES, what="CSV")
    try:
        rows = list(csv.reader(io.StringIO("\n".join(csv_lines(text, str(path))))))
    except csv.Error as exc:
        raise DataError(f"malformed CSV ({exc})", source=str(path)) from None
    header = tuple(h.strip() for h in rows[0]) if rows else ()
    want = (*POSES_HEADER_START, *[f"q{j}_deg" for j in range(1, n_joints + 1)])
    if header != want:
        raise DataError(f"header must be {','.join(want)}", source=f"{path}:1")
    out = []
    first_row: dict[int, int] = {}
    for r, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        pose = _pose_row(row, len(want), f"{path}:{r}")
        if pose[0] in first_row:
            raise DataError(f"duplicate set_id {pose[0]} (first at line {first_row[pose[0]]})", source=f"{path}:{r}")
        first_row[pose[0]] = r
        out.append((*pose, r))
    _refuse_radians(out, n_joints, path)
    return out


def _pose_row(row: list[str], n_cells: int, where: str) -> tuple[int, str, str, int, Array]:
    """One row's ``(set_id, workstation, station, turn, q (rad))``; joint angles finite and within ±3600°."""
    if len(row) != n_cells:
        raise DataError(f"expected {n_cells} columns, got {len(row)}", source=where)
    try:
        sid, turn = int(row[0]), int(row[3])
        q = np.array([float(c) for c in row[4:]])
    except ValueError:
        raise DataError("set_id, turn and joint angles must be numbers", source=where) from None
    if not np.isfinite(q).all():
        raise DataError("joint angles must be finite", source=where)
    if (np.abs(q) > MAX_ABS_DEG).any():
        raise DataError(f"joint angle beyond the limit of ±{MAX_ABS_DEG:g}°", source=where)
    return sid, row[1].strip(), row[2].strip(), turn, np.deg2rad(q)


def _refuse_radians(out: list, n_joints: int, path: Path) -> None:
    """Refuse joint columns that look like radians, up front (not after the whole procedure: "only 0 of 60 task poses")."""
    q_all = np.rad2deg(np.array([o[4] for o in out])) if out else np.zeros((0, n_joints))
    if len(out) >= 5 and np.ptp(q_all, axis=0).max() > 0 and (np.abs(q_all) <= 2 * np.pi + 1e-9).all():
        raise DataError(
            f"every joint angle of the {len(out)} rows is within ±{2 * np.pi:.2f}: the q*_deg columns look like "
            "radians (degrees expected)",
            source=str(path),
        )


@dataclass(frozen=True, eq=False)
class RecordedRun:
    """Result of :func:`process_recorded` (a view of the procedure's :class:`OnlineRun`)."""

    run: OnlineRun
    result: CalibrationResult
    rough_base: dict[str, Array]
    calibration: Measurements
    validation: Measurements | None
    residual: ErrorStats
    validation_before: ErrorStats | None
    validation_after: ErrorStats | None
    second_result: CalibrationResult | None
    not_measurable: tuple[str, ...]


def recorded_devices(ws: Workshop, folder: str | os.PathLike[str]) -> Devices:
    """The device files in ``folder`` as device calls (see module docs); every file is checked up front."""
    d = Path(folder)
    # a tracker's reply carries no σ: the procedure states the workshop's (a sigma_mm column is not used)
    tracker = {
        k: TrackerDistances.of(r)
        for k, r in load_distance_readings(d / "tracker_distances.csv", sigma_mm=ws.distance_noise_mm).items()
    }
    cams = load_cameras(d / "ir_cameras.yaml")
    detections = {}
    for w in ws.workstations:
        p = safe_child(d, f"ir_detections_{w.name}.csv")
        if p.exists():
            detections[w.name] = load_detections(p, cams, ball_ids(ws)).pixels
    readings = load_sensor_readings(d / "station_readings.csv")
    poses = _read_poses(d / "station_poses.csv", ws.robot.n_joints)
    if len(readings) != len(poses):
        raise DataError(f"{len(readings)} reading sets but {len(poses)} pose rows", source=str(d / "station_poses.csv"))
    designs = station_designs(ws)
    known_ws = {w.name for w in ws.workstations}
    visits: dict[str, list] = {}
    for r, (sid, wsn, st, turn, q, line) in zip(readings, poses, strict=True):
        where = f"{d / 'station_poses.csv'}:{line}"
        if wsn not in known_ws:
            raise DataError(f"set {sid}: unknown workstation {wsn!r} (workshop has {', '.join(sorted(known_ws))})", source=where)
        if st not in designs:
            raise DataError(f"set {sid}: unknown station {st!r}", source=where)
        if r.station != st:
            raise DataError(f"set {sid}: readings of {r.station} but pose row says {st}", source=where)
        if not 0 <= turn < ws.rotations:
            raise DataError(f"set {sid}: turn {turn} outside 0..{ws.rotations - 1}", source=where)
        if not ws.robot.within_limits(q):
            raise DataError(f"set {sid}: joint angles outside the robot's joint limits", source=where)
        visits.setdefault(wsn, []).append((st, turn, q, r))
    first = ws.workstations[0].name
    if first not in visits or first not in detections:
        raise DataError(f"no measurements or IR detections of the first workstation {first}", source=str(d))
    state = {"workstation": None}

    def drive_to(workstation: str) -> None:
        state["workstation"] = workstation

    def ir_detections() -> Array:
        wsn = state["workstation"]
        if wsn not in detections:
            raise DataError(f"no IR detections of workstation {wsn}", source=str(d / f"ir_detections_{wsn}.csv"))
        return detections[wsn]

    def station_readings(station: str, turn: int):
        raise DataError("a recording cannot take new readings", source=str(d))

    return device_interface(
        tracker_distances=lambda: tracker,
        ir_cameras=lambda: cams,
        drive_to=drive_to,
        ir_detections=ir_detections,
        station_readings=station_readings,
        recorded_visits=lambda wsn: visits.get(wsn, []),
    )


def process_recorded(
    ws: Workshop,
    folder: str | os.PathLike[str],
    *,
    validation_fraction: float = 0.2,
    seed: int = 0,
    options: ProcedureOptions | None = None,
) -> RecordedRun:
    """Run the on-line procedure on the device files in ``folder`` (module docs)."""
    from dataclasses import replace

    opt = replace(options or ProcedureOptions(), validation_fraction=validation_fraction, seed=seed)
    run = run_procedure(ws, recorded_devices(ws, folder), np.random.default_rng([seed, 0]), options=opt)
    skipped = tuple(
        f"{m.station} turn {m.rotation}: {m.reason}" for m in (*run.measurements, *run.second_measurements) if m.p_world is None
    )
    return RecordedRun(
        run=run,
        result=run.result,
        rough_base=run.rough_base,
        calibration=run.data,
        validation=run.validation,
        residual=ErrorStats.of(np.linalg.norm(run.result.residuals, axis=1)),
        validation_before=None if run.validation is None else ErrorStats.of(run.validation_before_mm),
        validation_after=None if run.validation is None else ErrorStats.of(run.validation_after_mm),
        second_result=run.second_result,
        not_measurable=skipped,
    )
