"""MAVLink 2 signing: the key file, the timestamp, and a MAVLink that verifies the signature before it believes
the timestamp (pymavlink records a forged frame's timestamp first). The key itself never appears in a message."""

from __future__ import annotations

import hashlib
import hmac
import time
from pathlib import Path
from typing import Any

from funnelpilot.mavlink import codec
from funnelpilot.mavlink.flight import LinkError

#: A MAVLink 2 signing key is exactly this many bytes.
SIGNING_KEY_BYTES = 32
#: Signing timestamps count 10 us units since 2015-01-01 00:00:00 UTC.
SIGNING_EPOCH_S = 1420070400
SIGNING_TICKS_PER_S = 100_000


def read_signing_key(path: str | Path) -> bytes:
    """The MAVLink 2 signing key in ``path``: exactly ``SIGNING_KEY_BYTES`` bytes; ``LinkError`` otherwise.

    The key itself never appears in a message."""
    try:
        key = Path(path).read_bytes()
    except OSError as err:
        raise LinkError(f"cannot read the signing key file {str(path)!r}: {err.strerror or err}") from None
    if len(key) != SIGNING_KEY_BYTES:
        raise LinkError(
            f"the signing key file {str(path)!r} holds {len(key)} bytes; a MAVLink 2 key is exactly "
            f"{SIGNING_KEY_BYTES} bytes"
        )
    return key


def signing_timestamp(wall_time_s: float | None = None) -> int:
    """MAVLink 2 signing timestamp: 10 us units since 2015-01-01 UTC, of ``wall_time_s`` (default now)."""
    now = time.time() if wall_time_s is None else wall_time_s
    return int(max(now - SIGNING_EPOCH_S, 0.0) * SIGNING_TICKS_PER_S)


#: A signed stream first heard may lag our signing clock by at most this [10 us units] (one minute, as pymavlink).
SIGNING_NEW_STREAM_LAG = 60 * SIGNING_TICKS_PER_S


class SigningMAVLink(codec.MAVLINK.MAVLink):
    """pymavlink's MAVLink with the signature checked before the timestamp is believed.

    pymavlink's ``check_signature`` records a frame's timestamp for its (link id, system, component) stream before
    it verifies the signature: one forged frame with a future timestamp would make every genuine frame after it
    look like a replay. Here the HMAC is verified first; then a timestamp at or before the stream's last one (a
    replay) is refused, as is a new stream more than a minute behind our clock."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:  # noqa: N803
        signing = self.signing
        digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
            return False
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        stream = (msgbuf[-13], srcSystem, srcComponent)
        last = signing.stream_timestamps.get(stream)
        if last is not None and timestamp <= last:
            return False  # a replay (or a reordered frame)
        if last is None and timestamp + SIGNING_NEW_STREAM_LAG < signing.timestamp:
            return False  # a new stream with an old timestamp
        signing.stream_timestamps[stream] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True


def refuse_unsigned(_mav: Any, _msg_id: int) -> bool:
    """pymavlink's allow_unsigned_callback with signing on: no unsigned (or wrongly signed) frame is accepted."""
    return False
