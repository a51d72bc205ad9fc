"""The procedure's side of an OPC UA cell: device calls that go over the wire.

:func:`connect` opens a session to a cell served by :mod:`aimmcal.cell.server` (or any server with
the address space of docs/cell.md) and returns a :class:`CellConnection`. Its :meth:`devices`
are the :class:`~aimmcal.workflow.devices.Devices` the procedure calls — synchronous, while the
OPC UA client runs its event loop in a background thread.

Every call gets the next ``CallId``. A call that fails because the connection dropped is repeated
with the same ``CallId`` on a new session until ``timeout_s`` has passed since the call began
(the server returns the reply it recorded, so the run goes on from its last completed
measurement as if nothing happened); a call answered ``BadDeviceFailure`` is made
:data:`~aimmcal.cell.address_space.DEVICE_ATTEMPTS` times in all. Anything else is a
:class:`CellError` naming the device, the method and the call.

Every reply is kept in :attr:`CellConnection.log` in the layout of the twin's log, so that
:func:`aimmcal.workflow.recorded.write_device_files` writes the recording ``aimmcal process`` reads.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from aimmcal.cell import codec
from aimmcal.cell.address_space import CALLS, DEVICE_ATTEMPTS, NAMESPACE, RETRY_PAUSE_S, node_id, workshop_digest
from aimmcal.errors import AimmcalError

#: How long a call may take, reconnections included, before the run gives up (s); AIMMCAL_CELL_TIMEOUT overrides.
DEFAULT_TIMEOUT_S = 60.0
#: A call slower than this is shown on the progress display as what the run waits for (s).
SLOW_CALL_S = 0.5
_RETRY_CONNECT_S = 0.25
#: How long one attempt to open a session may take (s); a dropped link is retried until the call's timeout.
CONNECT_TIMEOUT_S = 2.0

#: Status codes that mean "the session or its connection is gone": reconnect and repeat the call.
_CONNECTION_CODES = (
    "BadConnectionClosed",
    "BadSessionIdInvalid",
    "BadSessionClosed",
    "BadSecureChannelClosed",
    "BadSecureChannelIdInvalid",
    "BadCommunicationError",
    "BadNotConnected",
    "BadServerNotConnected",
    "BadTimeout",
    "BadRequestTimeout",
    "BadTcpInternalError",
    "BadSessionNotActivated",
)


class CellError(AimmcalError):
    """A cell that does not answer, or a device that answers with an error."""


@dataclass(frozen=True)
class ClientSecurity:
    """Basic256Sha256 with SignAndEncrypt: this client's certificate and key (PEM or DER)."""

    certificate: Path
    private_key: Path
    server_certificate: Path | None = None
    application_uri: str = "urn:aimmcal:client"

    @classmethod
    def from_environment(cls) -> ClientSecurity | None:
        """``AIMMCAL_CELL_CERTIFICATE`` and ``AIMMCAL_CELL_PRIVATE_KEY`` (both or none), ``AIMMCAL_CELL_SERVER_CERTIFICATE``."""
        cert, key = os.environ.get("AIMMCAL_CELL_CERTIFICATE"), os.environ.get("AIMMCAL_CELL_PRIVATE_KEY")
        if not cert and not key:
            return None
        if not (cert and key):
            raise CellError("AIMMCAL_CELL_CERTIFICATE and AIMMCAL_CELL_PRIVATE_KEY go together")
        for p in (cert, key):
            if not Path(p).is_file():
                raise CellError(f"{p}: no such certificate or key file")
        server = os.environ.get("AIMMCAL_CELL_SERVER_CERTIFICATE")
        return cls(
            Path(cert),
            Path(key),
            Path(server) if server else None,
            os.environ.get("AIMMCAL_CELL_APPLICATION_URI", "urn:aimmcal:client"),
        )


def timeout_from_environment() -> float:
    text = os.environ.get("AIMMCAL_CELL_TIMEOUT")
    if not text:
        return DEFAULT_TIMEOUT_S
    try:
        t = float(text)
    except ValueError:
        t = -1.0
    if not 0 < t <= 3600:
        raise CellError(f"AIMMCAL_CELL_TIMEOUT: expected seconds in (0, 3600], got {text!r}")
    return t


@dataclass
class CallStats:
    """Wall time of the calls of one method (s)."""

    calls: int = 0
    total_s: float = 0.0
    max_s: float = 0.0
    reconnects: int = 0
    retries: int = 0


class CellConnection:
    """A session to a cell (module docs). Use :func:`connect`."""

    def __init__(
        self, url: str, workshop: Any, *, timeout_s: float, security: ClientSecurity | None, on_wait: Callable[[str], None] | None
    ) -> None:
        from aimmcal.cell.server import check_endpoint

        check_endpoint(url)
        self.url = url
        self.workshop = workshop
        self.timeout_s = float(timeout_s)
        self.security = security
        self.on_wait = on_wait
        self.seq = 0
        #: This run's id at the cell (``Cell.BeginRun``): a reconnection continues it, another client's run resets it.
        self.run_id = uuid.uuid4().hex
        self.stats: dict[str, CallStats] = {}
        #: What the devices reported, in the twin's layout (workflow.recorded.write_device_files).
        self.log: dict = {"tracker": None, "ir": {}, "station": []}
        self._workstation: str | None = None
        self._q: np.ndarray | None = None
        self._client = None
        self._idx: int | None = None
        #: ``Simulation.Seed`` of a simulated cell, None for a cell without one (read by :meth:`open`).
        self.simulation_seed: int | None = None
        #: Whether the cell has a ``Simulation`` object (``Cell.Simulated``); a real cell has none.
        self.simulated = False
        # the OPC UA client's event loop runs in the caller's thread, during a call only: no thread
        # hand-over per call (a loaded machine makes each one cost a scheduling delay)
        self._loop = asyncio.new_event_loop()
        logging.getLogger("asyncua").setLevel(logging.CRITICAL)

    # ------------------------------------------------------------------ session
    def _run(self, coro, timeout: float | None = None):
        if timeout is not None:
            coro = asyncio.wait_for(coro, timeout)
        return self._loop.run_until_complete(coro)

    async def _connect(self) -> None:
        from asyncua import Client, ua

        c = Client(self.url, timeout=self.timeout_s, watchdog_intervall=max(1.0, self.timeout_s / 4))
        c.session_timeout = int(max(self.timeout_s * 2, 30) * 1000)
        if self.security is not None:
            from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256

            c.application_uri = self.security.application_uri
            # the certificate both opens the secure channel and is the session's identity (X509 token)
            await c.load_client_certificate(str(self.security.certificate))
            await c.load_private_key(str(self.security.private_key))
            server_cert = self.security.server_certificate
            await c.set_security(
                SecurityPolicyBasic256Sha256,
                str(self.security.certificate),
                str(self.security.private_key),
                server_certificate=None if server_cert is None else str(server_cert),
                mode=ua.MessageSecurityMode.SignAndEncrypt,
            )
        try:  # a link that accepts and closes at once makes a bare connect wait for the whole request timeout
            await asyncio.wait_for(c.connect(), min(CONNECT_TIMEOUT_S, self.timeout_s))
        except BaseException:
            try:
                await c.disconnect()
            except Exception:  # noqa: S110 - the socket may be half-open; nothing to clean
                pass
            raise
        self._client = c
        if self._idx is None:
            self._idx = await c.get_namespace_index(NAMESPACE)

    async def _drop(self) -> None:
        c, self._client = self._client, None
        if c is not None:
            try:
                await asyncio.wait_for(c.disconnect(), 1.0)
            except Exception:  # noqa: S110 - a dead connection cannot be closed politely
                try:
                    c.disconnect_socket()
                except Exception:  # noqa: S110
                    pass

    def open(self) -> None:
        """Connect and check that the cell serves this workshop (:class:`CellError` otherwise)."""
        digest = self._run(self._open())
        mine = workshop_digest(self.workshop.text)
        if digest != mine:
            raise CellError(
                f"{self.url}: the cell serves another workshop (digest {digest[:12]}…, this run's "
                f"{self.workshop.name} is {mine[:12]}…): start the server with the same workshop file"
            )

    async def _open(self) -> str:
        from asyncua import ua

        deadline = time.monotonic() + self.timeout_s
        while True:
            try:
                await self._connect()
                node = self._client.get_node(ua.NodeId(node_id("", "WorkshopDigest"), self._idx))
                digest = await node.read_value()
                self.simulated = bool(await self._client.get_node(ua.NodeId(node_id("", "Simulated"), self._idx)).read_value())
                begin = ua.NodeId(node_id("", "BeginRun"), self._idx)
                await self._client.get_node(ua.NodeId(node_id(""), self._idx)).call_method(begin, self.run_id)
                try:
                    seed = await self._client.get_node(ua.NodeId(node_id("Simulation", "Seed"), self._idx)).read_value()
                    self.simulation_seed = int(seed)
                except ua.UaStatusCodeError:  # a real cell: no simulation
                    self.simulation_seed = None
                return digest
            except (TimeoutError, OSError, ConnectionError) as exc:
                await self._drop()
                if time.monotonic() > deadline:
                    raise CellError(f"{self.url}: no OPC UA cell answers within {self.timeout_s:g} s ({_why(exc)})") from None
                await asyncio.sleep(_RETRY_CONNECT_S)
            except ua.UaError as exc:
                await self._drop()
                raise CellError(f"{self.url}: the cell refused the session ({_why(exc)})") from None

    def close(self) -> None:
        try:
            self._run(self._drop(), timeout=5.0)
        except BaseException:  # noqa: S110 - closing a dead session (or one interrupted mid-call)
            pass
        with contextlib.suppress(Exception):
            pending = asyncio.all_tasks(self._loop)  # the OPC UA client's background tasks
            for t in pending:
                t.cancel()
            self._loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
            self._loop.run_until_complete(self._loop.shutdown_asyncgens())
        self._loop.close()

    def __enter__(self) -> CellConnection:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ calls
    def call(self, call: str, name: str | None = None, *args: Any) -> Any:
        """Make the device call ``call`` (a row of :data:`~aimmcal.cell.address_space.CALLS`) and decode its reply."""
        spec = CALLS[call]
        label = spec.device if name is None else f"{spec.device} {name}"
        seq = self.seq + 1  # taken once answered: a refused call leaves the sequence where it was
        t0 = time.perf_counter()
        wait = None
        if self.on_wait is not None:
            wait = self._loop.call_later(SLOW_CALL_S, self.on_wait, f"waiting for the {label}: {spec.method} (call {seq})")
        try:
            data = self._loop.run_until_complete(self._call(spec, name, label, seq, args))
        finally:
            if wait is not None:
                wait.cancel()
        self.seq = seq
        dt = time.perf_counter() - t0
        st = self.stats.setdefault(f"{spec.path.format(name='*')}.{spec.method}", CallStats())
        st.calls += 1
        st.total_s += dt
        st.max_s = max(st.max_s, dt)
        try:
            return codec.decode(data)
        except codec.CodecError as exc:
            raise CellError(f"{label}: {spec.method} (call {seq}): unreadable reply: {exc}") from None

    async def _call(self, spec, name, label: str, seq: int, args: tuple) -> bytes:
        from asyncua import ua

        path = spec.path.format(name=name)
        request = ua.CallMethodRequest()
        request.ObjectId = ua.NodeId(node_id(path), self._idx or 0)
        request.MethodId = ua.NodeId(node_id(path, spec.method), self._idx or 0)
        request.InputArguments = [
            ua.Variant(seq, ua.VariantType.UInt64),
            *(_variant(kind, v) for (_, kind, _), v in zip(spec.args, args, strict=True)),
        ]
        deadline = time.monotonic() + self.timeout_s
        attempts = 0
        last = "no answer"
        st = self.stats.setdefault(f"{spec.path.format(name='*')}.{spec.method}", CallStats())
        while True:
            try:
                if self._client is None:
                    await self._connect()
                    st.reconnects += 1
                    request.ObjectId = ua.NodeId(node_id(path), self._idx)
                    request.MethodId = ua.NodeId(node_id(path, spec.method), self._idx)
                res = (await asyncio.wait_for(self._client.uaclient.call([request]), max(deadline - time.monotonic(), 0.1)))[0]
            except (TimeoutError, OSError, ConnectionError) as exc:
                last = _why(exc)
            except ua.UaStatusCodeError as exc:
                if type(exc).__name__ not in _CONNECTION_CODES:
                    raise CellError(f"{label}: {spec.method} (call {seq}) refused: {_why(exc)}") from None
                last = _why(exc)
            else:
                code = res.StatusCode
                if code.is_good():
                    return res.OutputArguments[0].Value
                cname = code.name
                detail = await self._last_error(path)
                if cname == "BadDeviceFailure":
                    attempts += 1
                    if attempts >= DEVICE_ATTEMPTS:
                        raise CellError(f"{label}: {spec.method} (call {seq}) failed {attempts} times: {detail or cname}")
                    st.retries += 1
                    await asyncio.sleep(RETRY_PAUSE_S)
                    continue
                raise CellError(f"{label}: {spec.method} (call {seq}): {detail or cname}")
            await self._drop()
            if time.monotonic() >= deadline:
                raise CellError(
                    f"{label}: {spec.method} (call {seq}): no answer from {self.url} within {self.timeout_s:g} s ({last})"
                )
            await asyncio.sleep(_RETRY_CONNECT_S)

    async def _last_error(self, path: str) -> str:
        from asyncua import ua

        try:
            node = self._client.get_node(ua.NodeId(node_id(path, "LastError"), self._idx))
            return str(await asyncio.wait_for(node.read_value(), 5.0))
        except Exception:  # the status code alone then
            return ""

    # ------------------------------------------------------------------ the Devices object
    def devices(self):
        """The device calls of this cell (:class:`aimmcal.workflow.devices.Devices`); live: no recorded visits."""
        from aimmcal.workflow.devices import device_interface

        ws = self.workshop

        def tracker_distances() -> dict:
            out = {name: self.call("tracker_distances", name) for name in ws.trackers}
            self.log["tracker"] = out
            return out

        def drive_to(workstation: str) -> None:
            self.call("drive_to", None, str(workstation))
            self._workstation = str(workstation)

        def ir_detections():
            px = self.call("ir_detections")
            self.log["ir"][self._workstation] = px
            return px

        def move_to(q):
            q = np.array(q, dtype=float)
            self._q = q
            return self.call("move_to", None, q)

        def ccd_reading(station: str, turn: int):
            return self.call("ccd_reading", None, str(station), int(turn))

        def station_readings(station: str, turn: int):
            r = self.call("station_readings", str(station), int(turn))
            self.log["station"].append((self._workstation, station, int(turn), np.array(self._q, dtype=float), r))
            return r

        def ir_board_views(camera: int):
            return self.call("ir_board_views", None, int(camera))

        return device_interface(
            tracker_distances=tracker_distances,
            ir_board_views=ir_board_views,
            drive_to=drive_to,
            ir_detections=ir_detections,
            move_to=move_to,
            ccd_reading=ccd_reading,
            station_readings=station_readings,
        )

    def score(self, run: Any) -> Any:
        """``Simulation.Score`` of a finished run: the scores by the simulated cell's truth."""
        from aimmcal.cell.scoring import score_request, scores_from_fields

        reply = self.call("score", None, codec.encode(score_request(run)))
        try:
            return scores_from_fields(reply)
        except ValueError as exc:
            raise CellError(f"simulation: Score: {exc}") from None

    def summary(self) -> str:
        """One line: calls, mean and slowest wall time, reconnections and repeated device calls."""
        n = sum(s.calls for s in self.stats.values())
        tot = sum(s.total_s for s in self.stats.values())
        worst = max(self.stats.items(), key=lambda kv: kv[1].max_s, default=("-", CallStats()))
        rec = sum(s.reconnects for s in self.stats.values())
        ret = sum(s.retries for s in self.stats.values())
        return (
            f"cell {self.url}: {n} calls, {1000 * tot / max(n, 1):.2f} ms mean, slowest {worst[0]} "
            f"{1000 * worst[1].max_s:.0f} ms; {rec} reconnections, {ret} repeated device calls"
        )


def _variant(kind: str, v: Any):
    from asyncua import ua

    if kind == "DoubleArray":
        return ua.Variant([float(x) for x in np.asarray(v, dtype=float).ravel()], ua.VariantType.Double)
    return ua.Variant(v, getattr(ua.VariantType, kind))


def _why(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def connect(
    url: str,
    workshop: Any,
    *,
    timeout_s: float | None = None,
    security: ClientSecurity | None = None,
    on_wait: Callable[[str], None] | None = None,
) -> CellConnection:
    """A checked session to the cell at ``url`` for ``workshop`` (module docs); close it when done."""
    conn = CellConnection(
        url, workshop, timeout_s=timeout_from_environment() if timeout_s is None else timeout_s, security=security, on_wait=on_wait
    )
    try:
        conn.open()
    except BaseException:
        conn.close()
        raise
    return conn


@contextlib.contextmanager
def cli_connection(url: str, workshop: Any, progress: Callable[[str, float], None] | None = None):
    """:func:`connect` for ``aimmcal run --cell``: security and timeout from the environment
    (``AIMMCAL_CELL_*``, docs/cell.md); the first slow call of each device method is shown on
    the progress stream (stderr), the call statistics when the session closes."""
    import click

    seen: set[str] = set()

    def on_wait(message: str) -> None:
        key = message.split(" (call")[0]
        if key not in seen:
            seen.add(key)
            click.echo(f"cell: {message} …", err=True)

    conn = connect(url, workshop, security=ClientSecurity.from_environment(), on_wait=on_wait)
    try:
        yield conn
    finally:
        conn.close()
        click.echo(conn.summary(), err=True)
