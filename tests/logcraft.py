"""Real log files rewritten message by message, for the replay's tests: a DataFlash log without some message types
(and with others made from them), a ULog without some topics. Byte layouts: ArduPilot's AP_Logger (each message
0xA3 0x95 and its type id, the lengths in the FMT messages, type 128) and PX4's ULog (a 16-byte header, then
messages of uint16 size, uint8 type; 'A' subscribes a topic to a msg_id, 'D' carries that msg_id's data)."""

from __future__ import annotations

import struct
from collections.abc import Callable

DF_HEAD = b"\xa3\x95"
DF_FMT = 128
#: FMT's payload: Type (B), Length (B), Name (4s), Format (16s), Columns (64s).
_FMT = struct.Struct("<BB4s16s64s")
#: DataFlash format characters -> struct codes (AP_Logger's LogStructure.h).
_DF_STRUCT = {"Q": "Q", "f": "f", "B": "B", "H": "H", "I": "I", "h": "h", "i": "i", "b": "b", "e": "i", "E": "I"}


def dataflash_formats(data: bytes) -> dict[int, tuple[str, int, str, list[str]]]:
    """{type id: (name, length, format, columns)} from a DataFlash log's FMT messages."""
    out = {}
    i = 0
    while True:
        i = data.find(DF_HEAD + bytes([DF_FMT]), i)
        if i < 0 or i + 3 + _FMT.size > len(data):
            return out
        t, length, name, fmt, cols = _FMT.unpack_from(data, i + 3)
        out[t] = (
            name.rstrip(b"\0").decode(),
            length,
            fmt.rstrip(b"\0").decode(),
            cols.rstrip(b"\0").decode().split(","),
        )
        i += 3 + _FMT.size


def dataflash_rewrite(data: bytes, drop: set[str], extra: Callable[[str, bytes], bytes] | None = None) -> bytes:
    """The log without the messages named in ``drop``; ``extra(name, message)`` may add bytes after each
    message (new messages made from it)."""
    formats = dataflash_formats(data)
    out = bytearray()
    i = 0
    while i + 3 <= len(data):
        if data[i : i + 2] != DF_HEAD or data[i + 2] not in formats:
            out += data[i : i + 1]  # not a message start: kept as it is
            i += 1
            continue
        name, length = formats[data[i + 2]][:2]
        msg = data[i : i + length]
        if name not in drop:
            out += msg
        if extra is not None:
            out += extra(name, msg)
        i += length
    return bytes(out)


def dataflash_pack(formats: dict, name: str, values: list) -> bytes:
    """One DataFlash message ``name`` (a type of the log's FMTs) with its field ``values``."""
    for t, (n, _, fmt, _cols) in formats.items():
        if n == name:
            return DF_HEAD + bytes([t]) + struct.pack("<" + "".join(_DF_STRUCT[c] for c in fmt), *values)
    raise KeyError(name)


def dataflash_unpack(formats: dict, msg: bytes) -> dict[str, float]:
    """The fields of one DataFlash message (numeric formats only)."""
    _, _, fmt, cols = formats[msg[2]]
    return dict(zip(cols, struct.unpack("<" + "".join(_DF_STRUCT[c] for c in fmt), msg[3:])))


def ulog_without(data: bytes, topics: set[str]) -> bytes:
    """A ULog without the topics ``topics``: their subscriptions ('A') and their data ('D') left out."""
    out = bytearray(data[:16])
    dropped: set[int] = set()
    i = 16
    while i + 3 <= len(data):
        size, kind = struct.unpack_from("<HB", data, i)
        msg = data[i : i + 3 + size]
        if kind == ord("A"):
            msg_id = struct.unpack_from("<H", data, i + 4)[0]
            if data[i + 6 : i + 3 + size].decode(errors="replace") in topics:
                dropped.add(msg_id)
                msg = b""
        elif kind == ord("D") and struct.unpack_from("<H", data, i + 3)[0] in dropped:
            msg = b""
        out += msg
        i += 3 + size
    return bytes(out + data[i:])
