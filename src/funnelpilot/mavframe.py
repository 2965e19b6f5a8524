"""MAVLink 2 frames without pymavlink's message objects: the bytes pymavlink packs, and its checksum test.

The hot paths of both ends pack and check frames this way: the client's ``mavlink.codec`` (SET_ATTITUDE_TARGET
out, ATTITUDE in) and the mock's ``sitl_mock.wire`` (ATTITUDE and its other streams out, SET_ATTITUDE_TARGET in).
Unsigned frames only; anything else goes through pymavlink. ``source_and_id`` reads any frame's sender and
message id from its header (the client's frames of unknown ids, the replay's sources). No dialect is imported
here: the callers pass each message's payload struct and crc_extra from their own.
"""

from __future__ import annotations

import struct

try:  # what pymavlink's generated dialects call when fastcrc is installed (its x25crc wraps it, at 3x the cost)
    from fastcrc.crc16 import mcrf4xx as _mcrf4xx
except ImportError:  # pragma: no cover - fastcrc comes with pymavlink's wheels
    _mcrf4xx = None
    from pymavlink.generator.mavcrc import x25crc as _x25crc

MAGIC = 0xFD  # 253
MAGIC_V1 = 0xFE  # 254
#: MAVLink 2 header: magic, len, incompat_flags, compat_flags, seq, sysid, compid, msgid (24 bit: 16 + 8).
_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
#: incompat_flags bit of a signed MAVLink 2 frame, and the bytes its signature adds (link id, timestamp, hash).
IFLAG_SIGNED = 1
SIGNATURE_LEN = 13


def source_and_id(data: bytes) -> tuple[int, int, int] | None:
    """(system, component, message id) from the header of a MAVLink 2 (magic 0xFD) or MAVLink 1 (0xFE) frame;
    None when ``data`` is too short to hold the header or starts with another byte. Nothing else is checked."""
    if len(data) >= 10 and data[0] == MAGIC:
        return data[5], data[6], data[7] | data[8] << 8 | data[9] << 16
    if len(data) >= 6 and data[0] == MAGIC_V1:
        return data[3], data[4], data[5]
    return None


def crc(body: bytes, crc_extra: bytes) -> int:
    """MAVLink's checksum: CRC-16/MCRF4XX of the header without its magic byte, the payload and ``crc_extra``."""
    if _mcrf4xx is not None:
        return _mcrf4xx(body + crc_extra, 0xFFFF)
    return _x25crc(body + crc_extra).crc


def crc_ok(data: bytes, end: int, crc_extra: bytes) -> bool:
    """True when the checksum stored at ``data[end:end + 2]`` is that of ``data[1:end]`` (one frame's header and
    payload)."""
    return _CRC.unpack_from(data, end)[0] == crc(data[1:end], crc_extra)


def frame(msg_id: int, payload: bytes, seq: int, src_system: int, src_component: int, crc_extra: bytes) -> bytes:
    """The unsigned MAVLink 2 frame of ``payload`` (the message's fields packed in wire order), with its trailing
    zero bytes dropped as MAVLink 2 does: byte for byte what pymavlink's ``pack`` gives."""
    plen = len(payload)
    while plen > 1 and payload[plen - 1] == 0:
        plen -= 1
    header = _HEADER.pack(MAGIC, plen, 0, 0, seq, src_system, src_component, msg_id & 0xFFFF, msg_id >> 16)
    body = header[1:] + payload[:plen]
    return header[:1] + body + _CRC.pack(crc(body, crc_extra))
