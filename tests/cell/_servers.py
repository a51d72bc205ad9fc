"""Real ``aimmcal cell serve`` processes on 127.0.0.1 for the cell tests, and a TCP link that can drop."""

from __future__ import annotations

import os
import queue
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

SRC = str(Path(__file__).resolve().parents[2] / "src")
_CLI = "from aimmcal.cli import run; run()"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def env(**extra: str) -> dict:
    e = dict(
        os.environ, PYTHONPATH=os.pathsep.join([SRC, os.environ.get("PYTHONPATH", "")]), OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg"
    )
    e.update(extra)
    return e


class Lines:
    """The lines of a process's stream, collected by a thread (``wait_for`` blocks until one matches)."""

    def __init__(self, stream) -> None:
        self.lines: list[str] = []
        self._q: queue.Queue = queue.Queue()
        threading.Thread(target=self._read, args=(stream,), daemon=True).start()

    def _read(self, stream) -> None:
        for line in stream:
            self._q.put(line)
        self._q.put(None)

    def wait_for(self, text: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while True:
            try:
                line = self._q.get(timeout=max(deadline - time.monotonic(), 0.01))
            except queue.Empty:
                raise AssertionError(f"no line with {text!r} within {timeout} s; got {self.lines}") from None
            if line is None:
                raise AssertionError(f"stream ended without {text!r}; got {self.lines}")
            self.lines.append(line)
            if text in line:
                return line

    def rest(self) -> str:
        while True:
            try:
                line = self._q.get(timeout=5)
            except queue.Empty:
                break
            if line is None:
                break
            self.lines.append(line)
        return "".join(self.lines)


class Served:
    """One ``aimmcal cell serve`` subprocess."""

    def __init__(self, *args: str, port: int | None = None) -> None:
        self.port = free_port() if port is None else port
        self.url = f"opc.tcp://127.0.0.1:{self.port}"
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _CLI, "cell", "serve", "--endpoint", self.url, *args],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            env=env(),
        )
        self.err = Lines(self.proc.stderr)

    def ready(self, timeout: float = 120.0) -> Served:
        self.err.wait_for("cell: serving", timeout)
        return self

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(10)


class Link:
    """A TCP relay 127.0.0.1:port -> target port whose connections can be cut (:meth:`drop`).

    While down it accepts and closes at once (a link that is gone); after ``seconds`` it relays again.
    ``drop_after`` cuts the link by itself once that many client->server chunks have been relayed.
    """

    def __init__(self, target_port: int, *, drop_after: int | None = None, down_s: float = 2.0) -> None:
        self.target = target_port
        self.port = free_port()
        self.url = f"opc.tcp://127.0.0.1:{self.port}"
        self.drop_after = drop_after
        self.down_s = down_s
        self.chunks = 0
        self.drops = 0
        self.refused = 0
        self.accepted = 0
        self.events: list[tuple[float, str]] = []
        self._down_until = 0.0
        self._lock = threading.Lock()
        self._socks: list[socket.socket] = []
        self._srv = socket.create_server(("127.0.0.1", self.port))
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                c, _ = self._srv.accept()
            except OSError:
                return
            self.events.append((time.monotonic(), "connect"))
            if time.monotonic() < self._down_until:
                self.refused += 1
                c.close()
                continue
            self.accepted += 1
            u = socket.create_connection(("127.0.0.1", self.target))
            with self._lock:
                self._socks += [c, u]
            threading.Thread(target=self._pipe, args=(c, u, True), daemon=True).start()
            threading.Thread(target=self._pipe, args=(u, c, False), daemon=True).start()

    def _pipe(self, a: socket.socket, b: socket.socket, upstream: bool) -> None:
        try:
            while data := a.recv(65536):
                b.sendall(data)
                if upstream:
                    self.chunks += 1
                    if self.drop_after is not None and self.chunks == self.drop_after:
                        self.drop()
        except OSError:
            pass
        for s in (a, b):
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            s.close()

    def drop(self) -> None:
        """Cut every connection; refuse new ones for ``down_s`` seconds."""
        self._down_until = time.monotonic() + self.down_s
        self.events.append((time.monotonic(), "drop"))
        self.drops += 1
        with self._lock:
            socks, self._socks = self._socks, []
        for s in socks:
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass

    def close(self) -> None:
        self._srv.close()
        with self._lock:
            socks, self._socks = self._socks, []
        for s in socks:
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
