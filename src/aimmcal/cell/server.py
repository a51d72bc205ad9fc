"""An OPC UA server in front of a set of device calls (the digital twin's, or a real cell's drivers).

:class:`CellServer` builds the address space of :mod:`aimmcal.cell.address_space` for a workshop
and answers each method by calling the matching device call, one at a time, in a worker thread
(the server keeps answering keep-alives while a device works). Every call carries the client's
``CallId``: the next id executes, an id already answered returns the recorded reply (a client
that lost its connection repeats its last call and gets the same reading, not a new random
draw), any other id is refused. Faults and latency can be injected for testing a client
(:class:`Fault`, ``latency_s``).
"""

from __future__ import annotations

import asyncio
import ipaddress
import logging
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import numpy as np

from aimmcal.cell import codec
from aimmcal.cell.address_space import CALLS, NAMESPACE, CallSpec, node_id, workshop_digest
from aimmcal.errors import AimmcalError

#: The server's application URI (a server certificate names it as its subjectAltName URI).
APPLICATION_URI = "urn:aimmcal:cell"
#: Largest number of replies kept for repeated calls (a run makes about 2000 calls).
MAX_KEPT_REPLIES = 100_000
_UNITS_NS = "http://www.opcfoundation.org/UA/units/un/cefact"
_UNITS = {"mm": (5066068, "mm", "millimetre"), "rad": (4405297, "rad", "radian")}  # UNECE MMT, C81


@dataclass(frozen=True)
class Fault:
    """An injected device failure: the ``nth`` execution of ``call`` answers BadDeviceFailure ``times`` times.

    Written ``CALL:N:TIMES`` on the command line (``tracker_distances:1:2``: the first tracker
    sweep fails twice, then succeeds).
    """

    call: str
    nth: int
    times: int

    @classmethod
    def parse(cls, text: str) -> Fault:
        parts = text.split(":")
        if len(parts) != 3 or parts[0] not in CALLS or not all(p.isdigit() for p in parts[1:]) or int(parts[1]) < 1:
            raise AimmcalError(f"--fault: expected CALL:N:TIMES with CALL one of {', '.join(CALLS)} and N >= 1, got {text!r}")
        return cls(parts[0], int(parts[1]), int(parts[2]))


@dataclass(frozen=True)
class ServerSecurity:
    """Basic256Sha256 with SignAndEncrypt, and only clients presenting one of ``trusted`` certificates."""

    certificate: Path
    private_key: Path
    trusted: tuple[Path, ...]


def is_loopback(endpoint: str) -> bool:
    """Whether an ``opc.tcp://HOST:PORT`` endpoint binds the loopback interface only."""
    host = urlparse(endpoint).hostname or ""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_endpoint(endpoint: str) -> tuple[str, int]:
    """``(host, port)`` of an ``opc.tcp://HOST:PORT`` URL; :class:`AimmcalError` otherwise."""
    u = urlparse(endpoint)
    try:
        port = u.port
    except ValueError:
        port = None
    if u.scheme != "opc.tcp" or not u.hostname or port is None:
        raise AimmcalError(f"endpoint: expected opc.tcp://HOST:PORT, got {endpoint!r}")
    return u.hostname, port


#: OPC UA chunk size both ways (bytes; asyncua's server default is 64 kB): an IR camera's board images (a few MB)
#: in one or two chunks. asyncua's client offers 2**31 - 1 in its Hello, so the server's Acknowledge sets it.
TRANSPORT_BUFFER_BYTES = 4 * 1024 * 1024
_UNSET = object()


def transport_limits():
    """asyncua's transport limits with :data:`TRANSPORT_BUFFER_BYTES` chunks, messages up to 100 MB."""
    from asyncua.common.connection import TransportLimits

    max_msg = 100 * 1024 * 1024
    return TransportLimits(
        max_recv_buffer=TRANSPORT_BUFFER_BYTES,
        max_send_buffer=TRANSPORT_BUFFER_BYTES,
        max_chunk_count=-(-max_msg // TRANSPORT_BUFFER_BYTES),
        max_message_size=max_msg,
    )


class _BadStatus(Exception):
    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


class CellServer:
    """The OPC UA server of one cell (module docs).

    Parameters
    ----------
    workshop_name, workshop_text : str
        Published as ``Cell.WorkshopName`` and (hashed) ``Cell.WorkshopDigest``.
    observation_stations, base_stations : sequence of str
        One ``Trackers.<name>`` object per observation station, one ``BaseStations.<name>`` per station.
    devices : Devices
        The device calls (:class:`aimmcal.workflow.devices.Devices`).
    scorer : callable(request dict) -> dict, optional
        ``Simulation.Score`` (a simulated cell); None: the method answers BadNotSupported.
    endpoint : str
    latency_s : float
        Added before every device call (testing).
    faults : sequence of Fault
    security : ServerSecurity, optional
    seed : int, optional
        A simulated cell's seed, published as ``Simulation.Seed`` (the client's default planning seed).
    inline_calls : set of str
        Calls known to return within milliseconds: executed in the server's event loop instead of the
        worker thread (saves two thread hand-overs per call); the others run in the worker.
    """

    def __init__(
        self,
        *,
        workshop_name: str,
        workshop_text: str,
        observation_stations,
        base_stations,
        devices,
        scorer: Callable[[dict], dict] | None,
        endpoint: str,
        latency_s: float = 0.0,
        faults=(),
        security: ServerSecurity | None = None,
        seed: int | None = None,
        inline_calls: frozenset[str] = frozenset(),
    ) -> None:
        check_endpoint(endpoint)
        self.seed = seed
        self.inline_calls = frozenset(inline_calls)
        self.workshop_name = workshop_name
        self.digest = workshop_digest(workshop_text)
        self.observation_stations = tuple(observation_stations)
        self.base_stations = tuple(base_stations)
        self.devices = devices
        self.scorer = scorer
        self.endpoint = endpoint
        self.latency_s = float(latency_s)
        self.faults = {(f.call, f.nth): f.times for f in faults}
        self.security = security
        self._executions: dict[str, int] = {}
        self._failed: dict[tuple[str, int], int] = {}
        self._replies: dict[int, tuple[bytes, bytes]] = {}
        self._last = 0
        self._run_id = ""
        self._sweep: dict = {}
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="cell-device")
        self._server = None
        self._nodes: dict[str, Any] = {}
        self._written: dict[str, Any] = {}  # the last value written to each state variable

    # ------------------------------------------------------------------ set-up
    async def start(self) -> None:
        """Build the address space (``Cell``, one object per device and its methods, its state) and serve."""
        self._lock = asyncio.Lock()  # one device call at a time, in CallId order
        server = await self._configured_server()
        self._idx = await server.register_namespace(NAMESPACE)
        self._root = await self._add_cell(server)
        self._objects: dict[str, Any] = {}
        await self._add_calls()
        await self._add_device_state()
        self._server = server
        await server.start()

    async def _configured_server(self):
        """An initialised asyncua server on the endpoint, signed and encrypted with ``security``, else open."""
        from asyncua import Server, ua

        logging.getLogger("asyncua").setLevel(logging.ERROR)
        if self.security is not None:
            from asyncua.crypto.permission_rules import UserRole
            from asyncua.server.user_managers import CertificateUserManager

            users = CertificateUserManager()
            for i, p in enumerate(self.security.trusted):
                await users.add_role(p, UserRole.User, name=f"client{i + 1}")
            server = Server(user_manager=users)
        else:
            server = Server()
        server.limits = transport_limits()
        await server.init()
        server.set_endpoint(self.endpoint)
        server.set_server_name("aimmcal cell")
        await server.set_application_uri(APPLICATION_URI)
        if self.security is not None:
            server.set_security_policy([ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt])
            server.set_identity_tokens([ua.X509IdentityToken])
            await server.load_certificate(str(self.security.certificate))
            await server.load_private_key(str(self.security.private_key))
        else:
            server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
        return server

    async def _add_cell(self, server):
        """The ``Cell`` object: its variables and ``BeginRun``."""
        from asyncua import ua

        idx = self._idx
        root = await server.nodes.objects.add_object(ua.NodeId(node_id(""), idx), ua.QualifiedName("Cell", idx))
        await self._var(root, "", "WorkshopName", self.workshop_name)
        await self._var(root, "", "WorkshopDigest", self.digest)
        await self._var(root, "", "LastCallId", 0, ua.VariantType.UInt64)
        await self._var(root, "", "Simulated", self.scorer is not None)
        await self._var(root, "", "RunId", "")
        await root.add_method(
            ua.NodeId(node_id("", "BeginRun"), idx),
            ua.QualifiedName("BeginRun", idx),
            self._begin_run,
            [_argument("RunId", "String", "")],
            [_argument("LastCallId", "UInt64", "")],
        )
        return root

    async def _object(self, path: str):
        """The object at ``path`` (dotted, below ``Cell``), made with its parents when first asked for."""
        from asyncua import ua

        if path in self._objects:
            return self._objects[path]
        head, _, leaf = path.rpartition(".")
        parent = await self._object(head) if head else self._root
        o = await parent.add_object(ua.NodeId(node_id(path), self._idx), ua.QualifiedName(leaf, self._idx))
        self._objects[path] = o
        if head or path in ("IRArray", "Platform", "Arm", "CCD", "Simulation"):  # a device: its state
            await self._var(o, path, "Busy", False)
            await self._var(o, path, "LastError", "")
        return o

    async def _add_calls(self) -> None:
        """One method per call of :data:`CALLS` (per station for the per-station calls; ``score`` only when simulated)."""
        from asyncua import ua

        for spec in CALLS.values():
            if spec.call == "score" and self.scorer is None:  # a real cell: no Simulation object
                continue
            names = (
                (None,)
                if "{name}" not in spec.path
                else self.observation_stations
                if spec.call == "tracker_distances"
                else self.base_stations
            )
            for name in names:
                path = spec.path.format(name=name)
                o = await self._object(path)
                await o.add_method(
                    ua.NodeId(node_id(path, spec.method), self._idx),
                    ua.QualifiedName(spec.method, self._idx),
                    self._handler(spec, name, path),
                    self._arguments(spec),
                    [_argument("Reply", "ByteString", "")],
                )

    async def _add_device_state(self) -> None:
        """The devices' state variables (arm, platform, CCD, stations, trackers; a simulated cell's seed)."""
        from asyncua import ua

        objects = self._objects
        if self.scorer is not None and self.seed is not None:
            await self._var(objects["Simulation"], "Simulation", "Seed", int(self.seed), ua.VariantType.Int64)
        await self._var(objects["Arm"], "Arm", "AtRest", True)
        await self._var(objects["Arm"], "Arm", "JointPositions", [0.0], ua.VariantType.Double, unit="rad")
        await self._var(objects["Platform"], "Platform", "Workstation", "")
        await self._var(objects["Platform"], "Platform", "AtRest", True)
        await self._var(objects["CCD"], "CCD", "MarkerStatus", "")
        for name in self.base_stations:
            await self._var(objects[f"BaseStations.{name}"], f"BaseStations.{name}", "InRange", False)
            await self._object(f"BaseStations.{name}.Sensors")
        for name in self.observation_stations:
            await self._var(objects[f"Trackers.{name}"], f"Trackers.{name}", "Readings", 0, ua.VariantType.UInt32)

    async def _var(self, parent, path: str, name: str, value, vtype=None, *, unit: str = ""):
        from asyncua import ua

        nid = ua.NodeId(node_id(path, name), self._idx)
        v = await parent.add_variable(nid, ua.QualifiedName(name, self._idx), ua.Variant(value, vtype) if vtype else value)
        if unit:
            code, short, long = _UNITS[unit]
            eu = ua.EUInformation(
                NamespaceUri=_UNITS_NS, UnitId=code, DisplayName=ua.LocalizedText(short), Description=ua.LocalizedText(long)
            )
            await v.add_property(self._idx, "EngineeringUnits", eu)
        self._nodes[node_id(path, name)] = v
        self._written[node_id(path, name)] = value
        return v

    def _arguments(self, spec: CallSpec) -> list:
        return [_argument("CallId", "UInt64", ""), *(_argument(n, t, u) for n, t, u in spec.args)]

    async def _set(self, path: str, name: str, value, vtype=None) -> None:
        from asyncua import ua

        key = node_id(path, name)
        node = self._nodes.get(key)
        if node is not None and self._written.get(key, _UNSET) != value:  # an unchanged value is not written again
            await node.write_value(ua.Variant(value, vtype) if vtype else value)
            self._written[key] = value

    async def stop(self) -> None:
        if self._server is not None:
            await self._server.stop()
            self._server = None
        self._pool.shutdown(wait=False, cancel_futures=True)

    # ------------------------------------------------------------------ calls
    async def _begin_run(self, _parent, *variants):
        """``BeginRun(RunId)``: a new RunId starts the call sequence at 1; the current one continues it."""
        from asyncua import ua

        values = [v.Value for v in variants]
        if len(values) != 1 or not isinstance(values[0], str) or not 0 < len(values[0]) <= 64:
            return ua.StatusCode(ua.StatusCodes.BadInvalidArgument)
        async with self._lock:
            if values[0] != self._run_id:
                self._run_id, self._last, self._replies, self._sweep = values[0], 0, {}, {}
                await self._set("", "RunId", self._run_id)
                await self._set("", "LastCallId", 0, ua.VariantType.UInt64)
            return [ua.Variant(self._last, ua.VariantType.UInt64)]

    def _handler(self, spec: CallSpec, name: str | None, path: str):
        from asyncua import ua

        async def handle(_parent, *variants):
            try:
                values = [v.Value for v in variants]
                if len(values) != 1 + len(spec.args) or not isinstance(values[0], int) or values[0] < 1:
                    raise _BadStatus(
                        "BadInvalidArgument",
                        f"{spec.method} takes CallId (UInt64 >= 1) and {', '.join(a[0] for a in spec.args) or 'nothing else'}",
                    )
                seq, args = values[0], _check_args(spec, values[1:])
                if not self._run_id:
                    raise _BadStatus("BadInvalidState", "no run: call Cell.BeginRun(RunId) first")
                key = codec.encode((spec.call, name, args))
                async with self._lock:
                    kept = self._replies.get(seq)
                    if kept is not None:
                        if kept[0] != key:
                            raise _BadStatus("BadSequenceNumberInvalid", f"call {seq} was another call")
                        return [ua.Variant(kept[1], ua.VariantType.ByteString)]
                    if seq != self._last + 1:
                        raise _BadStatus(
                            "BadSequenceNumberInvalid", f"call {seq} out of sequence: the next call is {self._last + 1}"
                        )
                    if self.latency_s > 0:
                        await asyncio.sleep(self.latency_s)
                    nth = self._executions.get(spec.call, 0) + 1
                    if self._failed.get((spec.call, nth), 0) < self.faults.get((spec.call, nth), 0):
                        self._failed[(spec.call, nth)] = self._failed.get((spec.call, nth), 0) + 1
                        what = "beam broken (an SMR lost)" if spec.call == "tracker_distances" else "device fault"
                        raise _BadStatus("BadDeviceFailure", f"{what}: injected fault {spec.call}:{nth}")
                    if spec.call in self.inline_calls:
                        # answered without yielding the event loop: no client could read Busy or AtRest
                        # in between, so they are not toggled (two writes fewer per call)
                        reply = self._execute(spec, name, args)
                    else:
                        await self._set(path, "Busy", True)
                        if spec.call == "move_to":
                            await self._set("Arm", "AtRest", False)
                        try:
                            reply = await asyncio.get_running_loop().run_in_executor(self._pool, self._execute, spec, name, args)
                        finally:
                            await self._set(path, "Busy", False)
                    data = codec.encode(reply)
                    if len(self._replies) < MAX_KEPT_REPLIES:
                        self._replies[seq] = (key, data)
                    self._last = seq
                    self._executions[spec.call] = nth
                    await self._after(spec, name, path, seq, args, reply)
                    return [ua.Variant(data, ua.VariantType.ByteString)]
            except _BadStatus as exc:
                await self._set(path, "LastError", f"{exc.code}: {exc}")
                return ua.StatusCode(getattr(ua.StatusCodes, exc.code))
            except (codec.CodecError, ValueError, KeyError, TypeError, AimmcalError) as exc:
                await self._set(path, "LastError", f"BadInvalidArgument: {exc}")
                return ua.StatusCode(ua.StatusCodes.BadInvalidArgument)
            except RuntimeError as exc:
                await self._set(path, "LastError", f"BadInvalidState: {exc}")
                return ua.StatusCode(ua.StatusCodes.BadInvalidState)
            except Exception as exc:  # a driver's bug: the client gets a status, the server keeps serving
                await self._set(path, "LastError", f"BadInternalError: {type(exc).__name__}: {exc}")
                return ua.StatusCode(ua.StatusCodes.BadInternalError)

        return handle

    def _execute(self, spec: CallSpec, name: str | None, args: tuple):
        d = self.devices
        if spec.call == "tracker_distances":  # one sweep of all trackers serves every observation station once
            if name not in self._sweep:
                self._sweep = dict(d.tracker_distances())
            return self._sweep.pop(name)
        if spec.call == "station_readings":
            return d.station_readings(name, *args)
        if spec.call == "score":
            if self.scorer is None:
                raise _BadStatus("BadNotSupported", "a real cell has no truth to score against")
            return self.scorer(codec.decode(args[0]))
        return getattr(d, spec.call)(*args)

    async def _after(self, spec: CallSpec, name, path: str, seq: int, args: tuple, reply) -> None:
        from asyncua import ua

        await self._set("", "LastCallId", seq, ua.VariantType.UInt64)
        await self._set(path, "LastError", "")
        if spec.call == "move_to":
            await self._set("Arm", "JointPositions", [float(x) for x in np.asarray(reply).ravel()], ua.VariantType.Double)
            await self._set("Arm", "AtRest", True)
        elif spec.call == "drive_to":
            await self._set("Platform", "Workstation", args[0])
        elif spec.call == "ccd_reading":
            await self._set("CCD", "MarkerStatus", str(reply.marker.status))
            await self._set(f"BaseStations.{args[0]}", "InRange", bool(reply.station_in_range))
        elif spec.call == "tracker_distances":
            await self._set(path, "Readings", len(reply.distance), ua.VariantType.UInt32)
        elif spec.call == "station_readings":
            await self._sensor_values(name, reply)

    async def _sensor_values(self, station: str, r) -> None:
        from asyncua import ua

        base = f"BaseStations.{station}.Sensors"
        parent = self._objects[base]
        for sid, dist, ok in zip(r.sensor_ids, np.asarray(r.distance, float), np.asarray(r.valid, bool), strict=True):
            p = f"{base}.{sid}"
            if node_id(p, "Distance") not in self._nodes:
                o = await parent.add_object(ua.NodeId(node_id(p), self._idx), ua.QualifiedName(str(sid), self._idx))
                await self._var(o, p, "Distance", float(dist), ua.VariantType.Double, unit="mm")
                await self._var(o, p, "Valid", bool(ok))
            else:
                await self._set(p, "Distance", float(dist), ua.VariantType.Double)
                await self._set(p, "Valid", bool(ok))


def _check_args(spec: CallSpec, values: list) -> tuple:
    out = []
    for (name, kind, _), v in zip(spec.args, values, strict=True):
        if kind == "String" and not isinstance(v, str):
            raise _BadStatus("BadInvalidArgument", f"{name} must be a String")
        if kind == "Int32" and (not isinstance(v, int) or isinstance(v, bool)):
            raise _BadStatus("BadInvalidArgument", f"{name} must be an Int32")
        if kind == "ByteString" and not isinstance(v, bytes):
            raise _BadStatus("BadInvalidArgument", f"{name} must be a ByteString")
        if kind == "DoubleArray":
            if not isinstance(v, list) or not all(isinstance(x, float) for x in v) or not 0 < len(v) <= 64:
                raise _BadStatus("BadInvalidArgument", f"{name} must be an array of 1 to 64 Doubles")
            if not np.isfinite(v).all():
                raise _BadStatus("BadInvalidArgument", f"{name} must be finite")
            v = np.array(v, dtype=float)
        out.append(v)
    return tuple(out)


def _argument(name: str, kind: str, unit: str):
    from asyncua import ua

    a = ua.Argument()
    a.Name = name
    vt = {"DoubleArray": ua.VariantType.Double}.get(kind) or getattr(ua.VariantType, kind)
    a.DataType = ua.NodeId(vt.value)
    a.ValueRank = 1 if kind == "DoubleArray" else -1
    a.ArrayDimensions = [0] if kind == "DoubleArray" else []
    a.Description = ua.LocalizedText(f"{name} ({unit})" if unit else name)
    return a


def serve_forever(server: CellServer, *, ready: Callable[[str], None] | None = None, stop: threading.Event | None = None) -> None:
    """Run ``server`` until ``stop`` is set (or the process is interrupted); ``ready(endpoint)`` once listening."""

    async def main() -> None:
        await server.start()
        try:
            if ready:
                ready(server.endpoint)
            while stop is None or not stop.is_set():
                await asyncio.sleep(0.1)
        finally:
            await server.stop()

    try:
        asyncio.run(main())
    except KeyboardInterrupt:
        pass
