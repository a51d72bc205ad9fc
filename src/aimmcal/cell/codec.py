"""The cell's wire format: device replies and call arguments as bytes, bit-exact, without pickle.

A message is ``b"AIMC"``, a format version byte, then one *value*. A value is a one-byte tag
followed by its body (all integers little-endian):

| tag | value | body |
|---|---|---|
| ``N`` | None | — |
| ``T`` / ``F`` | True / False | — |
| ``i`` | int (and numpy integers) | int64 |
| ``d`` | float (and numpy floats) | IEEE-754 float64, bit-exact (NaN payloads, ±0, ±inf kept) |
| ``s`` | str | uint32 byte length, UTF-8 |
| ``b`` | bytes | uint32 length, the bytes |
| ``t`` / ``l`` | tuple / list | uint32 count, values |
| ``m`` | dict | uint32 count, (key value, value) pairs in insertion order |
| ``a`` | numpy array | uint8 length + dtype code (one of :data:`DTYPES`), uint8 ndim, uint64 per axis, C-order LE bytes |
| ``o`` | registered reply type | its registry name (as ``s``), uint32 field count, (name as ``s``, value) per field |

Only the types of :data:`REGISTRY` travel as objects: frozen dataclasses, rebuilt by their own
constructor (which validates them, as when they are read from a file) from their ``init`` fields;
fields whose name starts with ``_`` are derived by the constructor and are not sent. Adding a
reply type is one line in :data:`REGISTRY`. Anything else — an unknown tag or type name, a
dtype outside the list, a message larger than :data:`MAX_MESSAGE_BYTES` or nested deeper than
:data:`MAX_DEPTH`, an array whose bytes do not fit its shape, trailing bytes — raises
:class:`CodecError`. Nothing is ever unpickled.
"""

from __future__ import annotations

import dataclasses
import struct
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import numpy as np

from aimmcal.errors import DataError
from aimmcal.evaluation import ErrorStats
from aimmcal.kinematics.compliance import LoadModel
from aimmcal.kinematics.model import Element, KinematicModel
from aimmcal.metrology.multilateration import TrackerDistances
from aimmcal.metrology.station_model import SensorReadings
from aimmcal.vision.camera import Camera
from aimmcal.vision.exterior import BoardView, Chessboard
from aimmcal.vision.guidance import CellReading
from aimmcal.vision.marker import MarkerObservation

MAGIC = b"AIMC"
VERSION = 1
#: Largest message accepted or produced (bytes): a tracker sweep is ~20 kB, an IR camera's board images a few MB, a score ~100 kB.
MAX_MESSAGE_BYTES = 16 * 1024 * 1024
#: Deepest nesting of containers and objects accepted.
MAX_DEPTH = 32

#: The types that travel as objects, by wire name. One line per reply type.
REGISTRY: Mapping[str, type] = MappingProxyType(
    {
        "TrackerDistances": TrackerDistances,  # tracker_distances (per observation station; no sigma)
        "BoardView": BoardView,  # ir_board_views (an IR camera's image of a calibration board)
        "Chessboard": Chessboard,  # inside BoardView
        "Camera": Camera,  # (a recorded cell's ir_cameras)
        "CellReading": CellReading,  # ccd_reading
        "MarkerObservation": MarkerObservation,  # inside CellReading
        "SensorReadings": SensorReadings,  # station_readings
        "ErrorStats": ErrorStats,  # Simulation.Score
        "KinematicModel": KinematicModel,  # Simulation.Score arguments and truth_at_first
        "Element": Element,  # inside KinematicModel
        "LoadModel": LoadModel,  # inside KinematicModel
    }
)

DTYPES = ("<f8", "<f4", "<i8", "<i4", "<i2", "|i1", "<u8", "<u4", "<u2", "|u1", "|b1")

_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_I64 = struct.Struct("<q")
_F64 = struct.Struct("<d")


class CodecError(DataError):
    """A message the codec cannot encode or refuses to decode."""

    def __init__(self, message: str) -> None:
        super().__init__(message, source="cell message")


def _names(registry: Mapping[str, type]) -> dict[type, str]:
    return {cls: name for name, cls in registry.items()}


_BY_TYPE = _names(REGISTRY)


def _fields(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls) if f.init and not f.name.startswith("_"))


def encode(value: Any) -> bytes:
    """``value`` as a message (module docs); :class:`CodecError` for a type outside the format."""
    out = bytearray(MAGIC)
    out.append(VERSION)
    _enc(value, out, 0)
    if len(out) > MAX_MESSAGE_BYTES:
        raise CodecError(f"message of {len(out)} bytes exceeds the limit of {MAX_MESSAGE_BYTES}")
    return bytes(out)


def _str(s: str, out: bytearray) -> None:
    b = s.encode("utf-8")
    out += _U32.pack(len(b))
    out += b


def _enc(v: Any, out: bytearray, depth: int) -> None:
    if depth > MAX_DEPTH:
        raise CodecError(f"nested deeper than {MAX_DEPTH}")
    if v is None:
        out += b"N"
    elif v is True or v is False or isinstance(v, np.bool_):
        out += b"T" if v else b"F"
    elif isinstance(v, int | np.integer):
        i = int(v)
        if not -(2**63) <= i < 2**63:
            raise CodecError(f"integer {i} outside int64")
        out += b"i"
        out += _I64.pack(i)
    elif isinstance(v, float | np.floating):
        out += b"d"
        out += _F64.pack(float(v))
    elif isinstance(v, str):
        out += b"s"
        _str(v, out)
    elif isinstance(v, bytes | bytearray):
        out += b"b"
        out += _U32.pack(len(v))
        out += v
    elif isinstance(v, tuple | list):
        out += b"t" if isinstance(v, tuple) else b"l"
        out += _U32.pack(len(v))
        for x in v:
            _enc(x, out, depth + 1)
    elif isinstance(v, Mapping):
        out += b"m"
        out += _U32.pack(len(v))
        for k, x in v.items():
            _enc(k, out, depth + 1)
            _enc(x, out, depth + 1)
    elif isinstance(v, np.ndarray):
        code = v.dtype.newbyteorder("<").str if v.dtype.byteorder not in ("|",) else v.dtype.str
        if code not in DTYPES:
            raise CodecError(f"array dtype {v.dtype} is not one of {', '.join(DTYPES)}")
        out += b"a"
        out.append(len(code))
        out += code.encode("ascii")
        out.append(v.ndim)
        for n in v.shape:
            out += _U64.pack(n)
        out += np.ascontiguousarray(v, dtype=np.dtype(code)).tobytes()
    elif type(v) in _BY_TYPE:
        out += b"o"
        _str(_BY_TYPE[type(v)], out)
        names = _fields(type(v))
        out += _U32.pack(len(names))
        for name in names:
            _str(name, out)
            _enc(getattr(v, name), out, depth + 1)
    else:
        raise CodecError(f"type {type(v).__module__}.{type(v).__qualname__} is not in the cell's registry")


def decode(message: bytes) -> Any:
    """The value of a message (module docs); :class:`CodecError` for anything outside the format."""
    if not isinstance(message, bytes | bytearray | memoryview):
        raise CodecError(f"expected bytes, got {type(message).__name__}")
    buf = memoryview(message).cast("B")
    if len(buf) > MAX_MESSAGE_BYTES:
        raise CodecError(f"message of {len(buf)} bytes exceeds the limit of {MAX_MESSAGE_BYTES}")
    if bytes(buf[:4]) != MAGIC:
        raise CodecError("not a cell message (magic bytes missing)")
    if len(buf) < 5 or buf[4] != VERSION:
        raise CodecError(f"unsupported message version {buf[4] if len(buf) > 4 else None} (this side speaks {VERSION})")
    r = _Reader(buf, 5)
    v = r.value(0)
    if r.pos != len(buf):
        raise CodecError(f"{len(buf) - r.pos} trailing bytes after the value")
    return v


class _Reader:
    def __init__(self, buf: memoryview, pos: int) -> None:
        self.buf = buf
        self.pos = pos

    def take(self, n: int) -> memoryview:
        if n < 0 or self.pos + n > len(self.buf):
            raise CodecError(f"truncated message: {n} bytes wanted at offset {self.pos} of {len(self.buf)}")
        b = self.buf[self.pos : self.pos + n]
        self.pos += n
        return b

    def u32(self) -> int:
        return _U32.unpack(self.take(4))[0]

    def str(self) -> str:
        try:
            return bytes(self.take(self.u32())).decode("utf-8")
        except UnicodeDecodeError:
            raise CodecError(f"invalid UTF-8 before offset {self.pos}") from None

    def count(self) -> int:
        n = self.u32()
        if n > len(self.buf) - self.pos:  # every item takes at least one byte
            raise CodecError(f"count {n} at offset {self.pos} exceeds the message")
        return n

    def value(self, depth: int) -> Any:
        if depth > MAX_DEPTH:
            raise CodecError(f"nested deeper than {MAX_DEPTH}")
        tag = bytes(self.take(1))
        if tag == b"N":
            return None
        if tag == b"T":
            return True
        if tag == b"F":
            return False
        if tag == b"i":
            return _I64.unpack(self.take(8))[0]
        if tag == b"d":
            return _F64.unpack(self.take(8))[0]
        if tag == b"s":
            return self.str()
        if tag == b"b":
            return bytes(self.take(self.u32()))
        if tag in (b"t", b"l"):
            items = [self.value(depth + 1) for _ in range(self.count())]
            return tuple(items) if tag == b"t" else items
        if tag == b"m":
            out = {}
            for _ in range(self.count()):
                k = self.value(depth + 1)
                if not isinstance(k, str | int | float | bool | tuple) and k is not None:
                    raise CodecError(f"dict key of type {type(k).__name__} at offset {self.pos}")
                out[k] = self.value(depth + 1)
            return out
        if tag == b"a":
            return self.array()
        if tag == b"o":
            return self.object(depth)
        raise CodecError(f"unknown tag {tag!r} at offset {self.pos - 1}")

    def array(self) -> np.ndarray:
        code = bytes(self.take(self.take(1)[0])).decode("ascii", errors="replace")
        if code not in DTYPES:
            raise CodecError(f"array dtype {code!r} is not one of {', '.join(DTYPES)}")
        ndim = self.take(1)[0]
        shape = tuple(_U64.unpack(self.take(8))[0] for _ in range(ndim))
        dt = np.dtype(code)
        n = dt.itemsize
        for s in shape:
            n *= s
            if n > len(self.buf):
                raise CodecError(f"array of shape {shape} exceeds the message")
        return np.frombuffer(self.take(n), dtype=dt).reshape(shape).astype(dt.newbyteorder("="), copy=True)

    def object(self, depth: int) -> Any:
        name = self.str()
        cls = REGISTRY.get(name)
        if cls is None:
            raise CodecError(f"unknown reply type {name!r} (registered: {', '.join(REGISTRY)})")
        allowed = set(_fields(cls))
        kw = {}
        for _ in range(self.count()):
            f = self.str()
            if f not in allowed or f in kw:
                raise CodecError(f"{name}: unexpected or repeated field {f!r}")
            kw[f] = self.value(depth + 1)
        try:
            return cls(**kw)
        except (TypeError, ValueError) as exc:
            raise CodecError(f"{name}: {exc}") from None
