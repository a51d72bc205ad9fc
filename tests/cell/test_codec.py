"""The cell's wire format: bit-exact round trips of every reply type, and refusals (never pickle)."""

from __future__ import annotations

import pickle
import struct

import numpy as np
import pytest

from aimmcal.cell import codec
from aimmcal.cell.codec import CodecError, decode, encode


def _same(a, b) -> None:
    assert type(a) is type(b)
    if isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    elif isinstance(a, dict):
        assert list(a) == list(b)
        for k in a:
            _same(a[k], b[k])
    elif isinstance(a, list | tuple):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _same(x, y)
    elif isinstance(a, float):
        assert struct.pack("<d", a) == struct.pack("<d", b)  # bit-exact: -0.0, NaN payloads
    else:
        assert a == b


def test_plain_values_round_trip_bit_exact(rng):
    value = {
        "none": None,
        "flags": (True, False),
        "int": -(2**63),
        "floats": [0.1, -0.0, float("inf"), float("nan")],
        "text": "Ø 5 µm",
        "bytes": b"\x00\xff",
        "arrays": [
            rng.normal(size=(3, 4)),
            np.arange(5, dtype=np.int32),
            np.zeros((0, 3)),
            np.array([[True, False]]),
            rng.integers(0, 255, (4, 5), dtype=np.uint8),
        ],
        7: "int key",
        ("t", 1): "tuple key",
    }
    _same(value, decode(encode(value)))
    nested = rng.normal(size=(2, 3))[:, ::2]  # not contiguous; big-endian input comes back native
    _same(np.ascontiguousarray(nested), decode(encode(nested)))
    big = np.arange(3, dtype=">f8")
    out = decode(encode(big))
    assert out.dtype == np.dtype("<f8") and out.tolist() == [0.0, 1.0, 2.0]


def test_reply_types_round_trip_through_their_constructors():
    """Every registered type, taken from the twin's real replies, comes back equal."""
    from aimmcal.simulation.twin import DigitalTwin
    from aimmcal.simulation.workshop import load_workshop_and_simulation

    ws, sim = load_workshop_and_simulation(None)
    devices = DigitalTwin(ws, sim, 0).devices()
    tracker = devices.tracker_distances()
    views = devices.ir_board_views(0)
    devices.drive_to(ws.workstations[0].name)
    px = devices.ir_detections()
    station = ws.stations_at(ws.workstations[0].name)[0].name
    devices.move_to(np.zeros(ws.robot.n_joints))
    reading = devices.ccd_reading(station, 0)
    sensors = devices.station_readings(station, 0)
    for reply in (tracker, views, px, reading, sensors, ws.ir_cameras, ws.robot):
        back = decode(encode(reply))
        _same(encode(reply), encode(back))  # the same bytes again: every init field went and came back
        assert type(back) is type(reply)
    assert {type(v).__name__ for v in views} == {"BoardView"}
    assert views[0].image.dtype == np.uint8 and decode(encode(views))[0].image.tobytes() == views[0].image.tobytes()


def test_refused_types_and_messages():
    class Other:
        pass

    with pytest.raises(CodecError, match=r"type .*Other is not in the cell's registry"):
        encode(Other())
    with pytest.raises(CodecError, match=r"array dtype complex128 is not one of"):
        encode(np.zeros(2, dtype=complex))
    with pytest.raises(CodecError, match=r"array dtype object is not one of"):
        encode(np.array([None, 1], dtype=object))
    with pytest.raises(CodecError, match=r"integer .* outside int64"):
        encode(2**64)
    with pytest.raises(CodecError, match="not a cell message"):
        decode(pickle.dumps({"a": 1}))  # a pickle is not even looked at
    with pytest.raises(CodecError, match="expected bytes, got str"):
        decode("AIMC")
    with pytest.raises(CodecError, match=r"unsupported message version 9 \(this side speaks 1\)"):
        decode(b"AIMC\x09N")
    with pytest.raises(CodecError, match=r"unknown tag b'P' at offset 5"):
        decode(b"AIMC\x01P")
    with pytest.raises(CodecError, match="1 trailing bytes after the value"):
        decode(encode(None) + b"N")
    with pytest.raises(CodecError, match="truncated message"):
        decode(encode(1.5)[:-1])
    with pytest.raises(CodecError, match=r"count 1000 at offset .* exceeds the message"):
        decode(b"AIMC\x01l" + struct.pack("<I", 1000))
    with pytest.raises(CodecError, match="unknown reply type 'os.system'"):
        decode(b"AIMC\x01o" + struct.pack("<I", 9) + b"os.system" + struct.pack("<I", 0))
    with pytest.raises(CodecError, match=r"nested deeper than 32"):
        decode(b"AIMC\x01" + (b"l" + struct.pack("<I", 1)) * 40 + b"N")
    with pytest.raises(CodecError, match=r"array dtype 'O' is not one of"):
        decode(b"AIMC\x01a\x01O\x01" + struct.pack("<Q", 1))
    with pytest.raises(CodecError, match=r"array of shape .* exceeds the message"):
        decode(b"AIMC\x01a\x03<f8\x01" + struct.pack("<Q", 2**40))
    with pytest.raises(CodecError, match="dict key of type list"):
        decode(b"AIMC\x01m" + struct.pack("<I", 1) + b"l" + struct.pack("<I", 0) + b"N")


def test_a_registered_type_is_validated_by_its_constructor():
    from aimmcal.vision.exterior import Chessboard

    msg = encode(Chessboard())
    bad = msg.replace(struct.pack("<q", 9), struct.pack("<q", 2), 1)  # cols 9 -> 2: the constructor refuses
    with pytest.raises(CodecError, match="Chessboard: "):
        decode(bad)
    head = b"o" + struct.pack("<I", 10) + b"Chessboard"
    extra = msg.replace(head + struct.pack("<I", 4), head + struct.pack("<I", 5))  # a fifth field: cols again
    with pytest.raises(CodecError, match="Chessboard: unexpected or repeated field 'cols'"):
        decode(extra + struct.pack("<I", 4) + b"cols" + b"i" + struct.pack("<q", 9))
    assert set(codec.REGISTRY) >= {"TrackerDistances", "BoardView", "CellReading", "SensorReadings", "KinematicModel"}
