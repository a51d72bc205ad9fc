"""The devices of a workshop, as the on-line procedure sees them: calls, and nothing else.

:class:`Devices` is the protocol the procedure (:func:`aimmcal.workflow.procedure.run_procedure`)
talks to. The digital twin implements it (:meth:`aimmcal.simulation.twin.DigitalTwin.devices`),
recorded device files implement it (:func:`aimmcal.workflow.recorded.recorded_devices`), and a
real cell's drivers would too. :func:`device_interface` wraps a set of callables into an object
whose only attributes are those calls — it has no field that leads to the truth.
:func:`wired_devices` is the device object of a cell on the other side of a *wire*: each call
puts a request of plain values (the call's name and arguments, a reply queue) on a queue and
waits for the reply; whoever serves the queue (the twin, in its own thread) is not reachable
from the object (``docs/devices.md``).

Replies hold what the hardware gives: tracker distances without an uncertainty (the procedure
states the device's published figure, the workshop's ``network.distance_noise_um``), board
images of the IR cameras (the procedure solves their exterior poses, eq. 7), IR centroids, the
controller's joint values, the CCD's marker measurement (computed with the CCD's nominal
intrinsics, as a vision controller would) and laser-displacement readings.

Calls
-----
``tracker_distances() -> {observation station: TrackerDistances}``
    Interferometer distances of every tracker of every observation station to its SMRs (no sigma).
``ir_board_views(camera) -> list[BoardView]``
    Images of the calibration boards the IR camera of index ``camera`` (the workshop's order)
    sees, each with the board's known pose; the procedure solves the exterior pose (eq. 7).
``ir_cameras() -> tuple[Camera, ...]``
    A recording instead of board images: the IR cameras as the recorded run calibrated them.
``drive_to(workstation)``
    Park the platform at a workstation.
``ir_detections() -> (n_cameras, n_balls, 2) pixels``
    IR centroids of the platform's balls (NaN: not seen).
``move_to(q) -> q_reported``
    Command the arm (rad) and wait until it is at rest; returns the joint values the controller
    reports. A recorded cell cannot move: it has no ``move_to`` and gives ``recorded_visits``.
``ccd_reading(station, turn) -> CellReading``
    The station CCD's marker measurement and the "all sensors in range" signal, arm at rest.
``station_readings(station, turn) -> SensorReadings``
    The station's laser-displacement readings, arm at rest.
``recorded_visits(workstation) -> list[(station, turn, q, SensorReadings)] | None``
    Recorded station visits (a recording), or None for a live cell that is steered.
"""

from __future__ import annotations

import queue
import weakref
from collections.abc import Callable, Iterable
from typing import Any, Protocol

CALLS = (
    "tracker_distances",
    "ir_board_views",
    "ir_cameras",
    "drive_to",
    "ir_detections",
    "move_to",
    "ccd_reading",
    "station_readings",
    "recorded_visits",
)
#: Calls a device object may lack: a recording cannot move or read, a live cell has board images
#: instead of calibrated cameras (one of ``ir_board_views`` and ``ir_cameras`` is required).
OPTIONAL = frozenset({"move_to", "ccd_reading", "ir_board_views", "ir_cameras"})


class Devices(Protocol):
    def tracker_distances(self) -> dict: ...
    def ir_board_views(self, camera: int) -> list: ...
    def ir_cameras(self) -> tuple: ...
    def drive_to(self, workstation: str) -> None: ...
    def ir_detections(self) -> Any: ...
    def move_to(self, q: Any) -> Any: ...
    def ccd_reading(self, station: str, turn: int) -> Any: ...
    def station_readings(self, station: str, turn: int) -> Any: ...
    def recorded_visits(self, workstation: str) -> list | None: ...


def _live(_workstation: str) -> None:
    return None


def device_interface(**calls: Callable) -> Devices:
    """An object whose attributes are exactly ``calls`` (names from :data:`CALLS`), read-only.

    ``recorded_visits`` defaults to "live cell" (None). The object has no ``__dict__``: nothing
    else can be stored on it or read from it.
    """
    unknown = set(calls) - set(CALLS)
    if unknown:
        raise TypeError(f"unknown device call(s) {sorted(unknown)}")
    calls.setdefault("recorded_visits", _live)
    missing = set(CALLS) - set(calls) - OPTIONAL
    if missing:
        raise TypeError(f"missing device call(s) {sorted(missing)}")
    if ("ir_board_views" in calls) == ("ir_cameras" in calls):
        raise TypeError("give exactly one of ir_board_views (a live cell) and ir_cameras (a recording)")
    namespace = {name: staticmethod(fn) for name, fn in calls.items()}
    namespace["__slots__"] = ("__weakref__",)  # a weak reference only: whoever serves it may watch it go
    namespace["__doc__"] = "Device calls of one workshop (aimmcal.workflow.devices)."
    cls = type("DeviceCalls", (), namespace)
    return cls()


class _Line:
    """The wire's lifetime: every call of one device object holds it (and nothing else); when the
    last call is gone, ``None`` goes down the wire and whoever serves it stops."""

    __slots__ = ("__weakref__",)


def _remote(name: str, requests: queue.SimpleQueue, line: _Line) -> Callable:
    """The device call ``name`` over the wire ``requests`` (see :func:`wired_devices`)."""

    def call(*args: Any) -> Any:
        reply: queue.SimpleQueue = queue.SimpleQueue()
        requests.put((name, args, reply))
        ok, value = reply.get()
        if ok:
            return value
        raise value

    call.__name__ = call.__qualname__ = name
    call.line = line  # the call keeps the line (and so its server) alive while it is held
    return call


def wired_devices(requests: queue.SimpleQueue, calls: Iterable[str]) -> Devices:
    """A device object whose ``calls`` go over a wire: ``requests`` takes ``(name, args, reply)``.

    Each call puts its name, its positional arguments and a fresh reply queue on ``requests``
    and waits for ``(True, value)`` or ``(False, exception)`` on the reply queue. The object holds
    the calls, and the calls hold their name, ``requests`` and the line's lifetime token: nothing
    of whoever serves them. When the object and every call taken from it are gone, ``None`` is put
    on ``requests`` (a call taken from a temporary object, ``twin.devices().move_to(q)``, still
    gets its answer).
    """
    line = _Line()
    weakref.finalize(line, requests.put, None)  # the last call gone: the server ends
    return device_interface(**{name: _remote(name, requests, line) for name in calls})
