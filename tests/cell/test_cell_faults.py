"""Faults of an OPC UA cell, each with a real ``aimmcal cell serve`` on 127.0.0.1: a server killed
mid-run, a device answering an error status (retried, then a clear error), injected latency, bad
arguments and calls out of sequence. (A link that drops and comes back: tests/cell/test_cell_run.py.)
"""

from __future__ import annotations

import sqlite3
import subprocess
import sys

import numpy as np
import pytest
from tests.cell._servers import Lines, Served, env

from aimmcal.cell.address_space import DEVICE_ATTEMPTS
from aimmcal.cell.client import CellError, connect
from aimmcal.cli import main
from aimmcal.workflow.workshop import load_workshop

TIMEOUT_S = 3


@pytest.fixture(scope="module")
def servers():
    """Started together (their start-up overlaps); each test waits for its own."""
    s = {
        "kill": Served("--seed", "0", "--latency-ms", "600"),  # every call slow: the client says what it waits for
        "faults": Served("--seed", "2", "--latency-ms", "600", "--fault", "tracker_distances:1:2", "--fault", "drive_to:1:3"),
        "broken": Served("--seed", "0", "--fault", f"tracker_distances:1:{DEVICE_ATTEMPTS}"),
        "plain": Served("--seed", "0"),
    }
    yield s
    for v in s.values():
        v.stop()


def _runs(db):
    with sqlite3.connect(db) as con:
        return con.execute("SELECT status, message FROM runs ORDER BY id").fetchall()


def test_a_server_killed_mid_run(servers, tmp_path):
    srv = servers["kill"].ready()
    cmd = [
        sys.executable,
        "-c",
        "from aimmcal.cli import run; run()",
        "run",
        "--cell",
        srv.url,
        "--out",
        str(tmp_path / "out"),
        "--db",
        str(tmp_path / "runs.sqlite"),
    ]
    client = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env(AIMMCAL_CELL_TIMEOUT=str(TIMEOUT_S))
    )
    try:
        err = Lines(client.stderr)
        # past the network's calibration, the client asks for the first IR camera's board images ...
        err.wait_for("cell: waiting for the IR array: BoardViews (call 3)", 120)
        srv.proc.kill()  # ... and the cell dies under it
        code = client.wait(TIMEOUT_S + 60)
    finally:
        if client.poll() is None:
            client.kill()
    text = err.rest()
    assert code == 2, text
    line = next(x for x in text.splitlines() if x.startswith("aimmcal: error:"))
    assert f"IR array: BoardViews (call 3): no answer from {srv.url} within {TIMEOUT_S} s" in line, line
    ((status, message),) = _runs(tmp_path / "runs.sqlite")
    assert status == "failed" and "IR array: BoardViews (call 3)" in message
    # no output folder, no staging folder beside it
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith("runs.sqlite")) == []


def test_a_device_error_is_retried_then_reported(servers):
    from aimmcal.simulation.twin import DigitalTwin
    from aimmcal.simulation.workshop import load_workshop_and_simulation

    srv = servers["faults"].ready()
    ws, sim = load_workshop_and_simulation(None)
    waits: list[str] = []
    with connect(srv.url, ws, timeout_s=30, on_wait=waits.append) as conn:
        dev = conn.devices()
        got = dev.tracker_distances()  # the first sweep: beam broken twice, then the readings
        inproc = DigitalTwin(ws, sim, 2).devices()  # kept: the twin serves its device object while it lives
        want = inproc.tracker_distances()
        assert got.keys() == want.keys()
        for k in want:
            assert got[k].point_ids == want[k].point_ids
            np.testing.assert_array_equal(got[k].distance, want[k].distance)
        assert conn.stats["Trackers.*.MeasureDistances"].retries == 2
        # latency: the progress names what the run waits for
        first = next(iter(ws.trackers))
        assert f"waiting for the tracker {first}: MeasureDistances (call 1)" in waits
        with pytest.raises(
            CellError,
            match=rf"platform: DriveTo \(call 3\) failed {DEVICE_ATTEMPTS} times: "
            r"BadDeviceFailure: device fault: injected fault drive_to:1",
        ):
            dev.drive_to(ws.workstations[0].name)


def test_the_run_reports_a_broken_beam(servers, tmp_path, capsys):
    srv = servers["broken"].ready()
    db = tmp_path / "runs.sqlite"
    code = main(["run", "--cell", srv.url, "--out", str(tmp_path / "out"), "--db", str(db)])
    err = capsys.readouterr().err
    assert code == 2
    line = next(x for x in err.splitlines() if x.startswith("aimmcal: error:"))
    assert f"MeasureDistances (call 1) failed {DEVICE_ATTEMPTS} times: BadDeviceFailure: beam broken" in line
    assert f"{DEVICE_ATTEMPTS - 1} repeated device calls" in err  # the call statistics
    ((status, message),) = _runs(db)
    assert status == "failed" and "beam broken" in message
    assert not (tmp_path / "out").exists()


def test_bad_calls_are_refused_with_their_status(servers):
    srv = servers["plain"].ready()
    ws = load_workshop(None)
    with connect(srv.url, ws, timeout_s=30) as conn:
        with pytest.raises(CellError, match=r"platform: DriveTo \(call 1\): BadInvalidArgument: .*no workstation"):
            conn.call("drive_to", None, "no-such-workstation")
        # a refused call does not take its number
        with pytest.raises(CellError, match=r"CCD: MarkerReading \(call 1\): BadInvalidState: no arm visit"):
            conn.call("ccd_reading", None, ws.stations[0].name, 0)
        conn.seq = 10  # a client that skipped calls
        with pytest.raises(CellError, match=r"call 11 out of sequence: the next call is 1"):
            conn.call("drive_to", None, ws.workstations[0].name)
    with connect(srv.url, ws, timeout_s=30) as other:  # a new run starts its own sequence
        other.call("drive_to", None, ws.workstations[0].name)
        assert other.seq == 1
        # the server's Acknowledge gave the client large chunks (an IR camera's images in one or two, not ~50)
        from aimmcal.cell.server import TRANSPORT_BUFFER_BYTES

        limits = other._client.uaclient.protocol._connection._limits
        assert limits.max_recv_buffer == limits.max_send_buffer == TRANSPORT_BUFFER_BYTES > 65535
        # the state variables follow the calls (written only on a change; Busy/AtRest not toggled inline)
        q = np.full(ws.robot.n_joints, 0.1)
        reply = other.devices().move_to(q)
        from asyncua import ua

        from aimmcal.cell.address_space import node_id

        def read(path, name):
            return other._run(other._client.get_node(ua.NodeId(node_id(path, name), other._idx)).read_value())

        np.testing.assert_array_equal(read("Arm", "JointPositions"), np.asarray(reply, float).ravel())
        assert read("Arm", "AtRest") is True and read("Arm", "Busy") is False
        assert read("Platform", "Workstation") == ws.workstations[0].name and read("", "LastCallId") == 2
        other.call("drive_to", None, ws.workstations[-1].name)
        assert read("Platform", "Workstation") == ws.workstations[-1].name and read("", "LastCallId") == 3


def test_no_cell_at_the_address(tmp_path, capsys):
    from tests.cell._servers import free_port

    url = f"opc.tcp://127.0.0.1:{free_port()}"
    with pytest.raises(CellError, match=rf"{url}: no OPC UA cell answers within 1 s"):
        connect(url, load_workshop(None), timeout_s=1)
    assert main(["run", "--cell", "http://x:1", "--out", str(tmp_path / "o"), "--no-db"]) == 2
    assert "expected opc.tcp://HOST:PORT, got 'http://x:1'" in capsys.readouterr().err


def test_bad_options_are_refused(tmp_path, capsys, monkeypatch):
    from aimmcal.cell.client import ClientSecurity, timeout_from_environment

    assert main(["cell", "serve", "--fault", "tracker_distances:0:1"]) == 2
    assert "--fault: expected CALL:N:TIMES with CALL one of tracker_distances" in capsys.readouterr().err
    assert main(["cell", "serve", "--endpoint", "tcp://127.0.0.1:4840"]) == 2
    assert "endpoint: expected opc.tcp://HOST:PORT, got 'tcp://127.0.0.1:4840'" in capsys.readouterr().err
    assert main(["run", "--cell", "opc.tcp://127.0.0.1:1", "--errors", "ideal", "--out", str(tmp_path / "o"), "--no-db"]) == 2
    assert "--errors: the simulated cell's errors are the server's" in capsys.readouterr().err
    monkeypatch.setenv("AIMMCAL_CELL_TIMEOUT", "soon")
    with pytest.raises(CellError, match=r"AIMMCAL_CELL_TIMEOUT: expected seconds in \(0, 3600\], got 'soon'"):
        timeout_from_environment()
    monkeypatch.setenv("AIMMCAL_CELL_CERTIFICATE", str(tmp_path / "c.der"))
    with pytest.raises(CellError, match="AIMMCAL_CELL_CERTIFICATE and AIMMCAL_CELL_PRIVATE_KEY go together"):
        ClientSecurity.from_environment()
    monkeypatch.setenv("AIMMCAL_CELL_PRIVATE_KEY", str(tmp_path / "k.pem"))
    with pytest.raises(CellError, match=r"c\.der: no such certificate or key file"):
        ClientSecurity.from_environment()
