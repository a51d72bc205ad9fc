"""The cell's OPC UA address space: which object answers which device call, with which arguments.

Every device of the workshop is one OPC UA object under ``Objects/Cell`` (namespace
:data:`NAMESPACE`, string node ids ``ns=<idx>;s=<path>``, e.g. ``Arm.MoveTo``). A device call of
:class:`aimmcal.workflow.devices.Devices` is one method; every method takes ``CallId`` (UInt64,
the client's call sequence number, 1, 2, 3, … over the whole run) first, then the typed arguments
of :data:`CALLS`, and returns ``Reply`` (ByteString, :mod:`aimmcal.cell.codec`). docs/cell.md
documents the nodes, their data types, units and status codes.

Re-wiring a device call (a new call, new arguments) is one row of :data:`CALLS`; a new reply type
is one row of :data:`aimmcal.cell.codec.REGISTRY`.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

NAMESPACE = "urn:aimmcal:cell"
ROOT = "Cell"

#: Argument types a method may take besides ``CallId`` (OPC UA built-in types).
ARGUMENT_TYPES = ("String", "Int32", "DoubleArray", "ByteString")


@dataclass(frozen=True)
class CallSpec:
    """One device call as an OPC UA method.

    Attributes
    ----------
    call : str
        The :class:`~aimmcal.workflow.devices.Devices` call (or ``score`` for the truth side).
    device : str
        The device's kind, as messages name it (``tracker``, ``IR array``, ``platform``, ``arm``,
        ``base station``, ``CCD``, ``simulation``).
    path : str
        The object's node path below ``Cell``; ``{name}`` is an observation or base station.
    method : str
        The method's browse name.
    args : tuple of (name, type, unit)
        The typed input arguments after ``CallId`` (types from :data:`ARGUMENT_TYPES`).
    """

    call: str
    device: str
    path: str
    method: str
    args: tuple[tuple[str, str, str], ...] = ()


CALLS: dict[str, CallSpec] = {
    c.call: c
    for c in (
        CallSpec("tracker_distances", "tracker", "Trackers.{name}", "MeasureDistances"),
        CallSpec("ir_board_views", "IR array", "IRArray", "BoardViews", (("Camera", "Int32", ""),)),
        CallSpec("ir_detections", "IR array", "IRArray", "Detections"),
        CallSpec("drive_to", "platform", "Platform", "DriveTo", (("Workstation", "String", ""),)),
        CallSpec("move_to", "arm", "Arm", "MoveTo", (("JointPositions", "DoubleArray", "rad"),)),
        CallSpec("ccd_reading", "CCD", "CCD", "MarkerReading", (("Station", "String", ""), ("Turn", "Int32", ""))),
        CallSpec("station_readings", "base station", "BaseStations.{name}", "Readings", (("Turn", "Int32", ""),)),
        CallSpec("score", "simulation", "Simulation", "Score", (("Request", "ByteString", ""),)),
    )
}


def node_id(path: str, *parts: str) -> str:
    """String node id (without the namespace) of ``Cell.<path>[.<part>…]``."""
    return ".".join((ROOT, path, *parts)) if path else ".".join((ROOT, *parts))


def workshop_digest(text: str) -> str:
    """SHA-256 (hex) of the workshop text both sides loaded: the client refuses a cell of another workshop."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


#: Status codes of the cell's methods (names of :class:`asyncua.ua.StatusCodes`), what they mean and
#: whether the client retries the call.
STATUS = {
    "Good": ("the reply is in Reply", False),
    "BadDeviceFailure": ("the device reported a failure (e.g. a tracker's beam broken); LastError says which", True),
    "BadInvalidArgument": ("an argument is malformed or names no such station/workstation", False),
    "BadInvalidState": ("the call is out of order (e.g. a reading before any MoveTo)", False),
    "BadSequenceNumberInvalid": ("CallId is not the next one, or names an earlier call with other arguments", False),
    "BadNotSupported": ("the cell has no such function (a real cell has no Simulation.Score)", False),
    "BadInternalError": ("the device driver failed; LastError has its message", False),
}
#: How many times the client makes a call that answers BadDeviceFailure, and the pause between (s).
DEVICE_ATTEMPTS = 3
RETRY_PAUSE_S = 0.2
