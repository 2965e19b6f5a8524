"""Fuzzing the client's receive path: hostile datagrams in, every command out checked.

``inputs(seed)`` yields datagrams (random bytes, truncated, oversized, bad-CRC, MAVLink 1 and 2 frames, unknown
message ids (the autopilot's, an unheard sender's, MAVLink 1), ATTITUDE with NaN / +-inf / out-of-range values,
time going back, jumping, wrapping, other peers).
``ReceiveHarness`` holds an ``OffboardClient`` engaged on a law over real loopback UDP: each datagram is sent to the
client's socket and drained by the client's own loop (``_drain``: the same parse and handle path as in flight);
every datagram the client sends back is parsed and each SET_ATTITUDE_TARGET checked: finite, |rate| within the
rate limit, thrust in [0, 1]. Used by ``tests/test_hardening_client.py`` and ``benchmarks/fuzz_receive.py``.
"""

from __future__ import annotations

import math
import random
import select
import socket
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from funnelpilot.mavlink import codec
from funnelpilot.mavlink.client import OffboardClient, _LawError, _Phase, _Reboot, _Stop
from funnelpilot.mavlink.flight import OffboardSettings, attribute_unknown
from funnelpilot.types import Reference

mavlink = codec.MAVLINK
#: Nominal ATTITUDE period of the fuzzed stream [ms].
PERIOD_MS = 4
#: Wait for a datagram to reach the client's socket [s] (loopback delivers at once; this is a bound).
DELIVERY_TIMEOUT_S = 0.05
#: Values that break naive code: NaN, infinities, float32 extremes, angles out of range, huge rates.
SPECIAL_VALUES = (
    math.nan,
    math.inf,
    -math.inf,
    3.4e38,
    -3.4e38,
    1e-45,
    4.0,
    -4.0,
    7.0,
    100.0,
    41.0,
    -1e6,
)

#: The harness's flight never ends on duration [s of autopilot time] (wraps of time_boot_ms add 49.7 days each).
HARNESS_DURATION_S = 1e15
#: Chance that one ATTITUDE field takes a special value.
SPECIAL_PROBABILITY = 0.08
#: MAVLink 1 message ids (0..255) the dialect does not define.
UNKNOWN_V1_IDS = tuple(i for i in range(256) if i not in mavlink.mavlink_map)


class _Sink:
    """A pymavlink ``file`` that keeps the packed bytes of the last message."""

    def __init__(self) -> None:
        self.buf = b""

    def write(self, data: bytes) -> None:
        self.buf = bytes(data)


def _packer(src_system: int, src_component: int) -> Any:
    mav = mavlink.MAVLink(_Sink(), srcSystem=src_system, srcComponent=src_component)
    mav.robust_parsing = True
    return mav


def _pack(mav: Any, msg: Any, v1: bool = False) -> bytes:
    return bytes(msg.pack(mav, force_mavlink1=v1))


def _angle(rng: random.Random) -> float:
    return rng.choice(SPECIAL_VALUES) if rng.random() < SPECIAL_PROBABILITY else rng.uniform(-0.6, 0.6)


def inputs(seed: int = 0) -> Iterator[bytes]:
    """An endless, reproducible stream of hostile datagrams (seeded)."""
    rng = random.Random(seed)
    ap, spoof, spoof_comp = _packer(1, 1), _packer(2, 1), _packer(1, 2)
    t_ms = 10_000
    offboard = codec.PX4_OFFBOARD
    while True:
        kind = rng.randrange(14)
        step = PERIOD_MS
        roll_time = rng.random()
        if roll_time < 0.05:
            step = -rng.randrange(1, 50)  # reordered
        elif roll_time < 0.07:
            step = -rng.randrange(1500, 100_000)  # reboot
        elif roll_time < 0.09:
            step = rng.randrange(1000, 10_000_000)  # jump forward
        elif roll_time < 0.095:
            step = codec.UINT32_RANGE - t_ms - rng.randrange(1, 20)  # close to the wrap
        t_ms = (t_ms + step) % codec.UINT32_RANGE
        values = [_angle(rng) for _ in range(3)] + [
            rng.choice(SPECIAL_VALUES) if rng.random() < SPECIAL_PROBABILITY else rng.uniform(-3, 3) for _ in range(3)
        ]
        attitude = ap.attitude_encode(t_ms, *values)
        if kind == 0:
            yield rng.randbytes(rng.randrange(0, 300))
        elif kind in (1, 2, 3):
            yield _pack(ap, attitude)
        elif kind == 4:
            yield _pack(ap, attitude, v1=True)
        elif kind == 5:  # truncated
            frame = _pack(ap, attitude, v1=rng.random() < 0.3)
            yield frame[: rng.randrange(0, len(frame))]
        elif kind == 6:  # oversized: trailing junk, or a frame longer than it says
            frame = _pack(ap, attitude)
            yield frame + rng.randbytes(rng.randrange(1, 400))
        elif kind == 7:  # bad CRC / a flipped byte anywhere
            frame = bytearray(_pack(ap, attitude, v1=rng.random() < 0.3))
            i = rng.randrange(len(frame))
            frame[i] ^= 1 << rng.randrange(8)
            yield bytes(frame)
        elif kind == 8:  # an unknown message id, with a CRC of some crc_extra: the autopilot's own (MAVLink 2), or
            # refused: from a sender never heard with a checked frame, or MAVLink 1 (no newer message fits in it)
            payload = rng.randbytes(rng.randrange(1, 60))
            crc_extra = bytes((rng.randrange(256),))
            variant = rng.randrange(3)
            if variant == 2:
                msg_id = rng.choice(UNKNOWN_V1_IDS)
                header = struct.pack("<BBBBBB", 0xFE, len(payload), 0, 1, 1, msg_id)
            else:
                msg_id = rng.randrange(20_000, 1 << 24)
                src = (1, 1) if variant == 0 else (rng.randrange(100, 200), rng.randrange(100, 200))
                header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, *src, msg_id & 0xFFFF, msg_id >> 16)
            crc = mavlink.x25crc(header[1:] + payload + crc_extra).crc
            yield header + payload + struct.pack("<H", crc)
        elif kind == 9:  # several frames, MAVLink 1 and 2 mixed
            parts = [_pack(ap, attitude, v1=rng.random() < 0.5) for _ in range(rng.randrange(2, 5))]
            yield b"".join(parts)
        elif kind == 10:  # other peers
            mav = spoof if rng.random() < 0.5 else spoof_comp
            if rng.random() < 0.5:
                yield _pack(mav, mav.attitude_encode(t_ms, 0.5, 0.5, 0.5, 5.0, 5.0, 5.0))
            else:
                mode = codec.px4_custom_mode(codec.PX4_MAIN_MODE_POSCTL)
                yield _pack(mav, mav.heartbeat_encode(2, codec.MAV_AUTOPILOT_PX4, 129, mode, 4))
        elif kind == 11:  # the autopilot's other messages
            choice = rng.randrange(3)
            if choice == 0:
                yield _pack(ap, ap.heartbeat_encode(2, codec.MAV_AUTOPILOT_PX4, 129, offboard, 4))
            elif choice == 1:
                yield _pack(ap, ap.command_ack_encode(rng.randrange(600), rng.randrange(10), 0, 0, 245, 191))
            else:
                yield _pack(ap, ap.param_value_encode(b"GUID_OPTIONS", rng.choice(SPECIAL_VALUES), 9, 1, 0))
        elif kind == 12:  # a known message with a random payload (and a valid CRC)
            msg_id = rng.choice(list(mavlink.mavlink_map))
            kind_type = mavlink.mavlink_map[msg_id]
            payload = rng.randbytes(rng.randrange(1, 256))
            header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, 1, 1, msg_id & 0xFFFF, msg_id >> 16)
            crc = mavlink.x25crc(header[1:] + payload + bytes((kind_type.crc_extra,))).crc
            yield header + payload + struct.pack("<H", crc)
        else:  # a MAVLink 2 frame claiming to be signed, with a random signature
            frame = bytearray(_pack(ap, attitude))
            frame[2] = 1
            yield bytes(frame) + rng.randbytes(13)


@dataclass
class FuzzReport:
    """What a fuzz run saw: inputs, what the client refused, and the commands it sent."""

    inputs: int = 0
    crashes: int = 0
    crash_examples: list[str] = field(default_factory=list)
    law_errors: int = 0
    commands: int = 0
    non_finite_commands: int = 0
    out_of_limit_commands: int = 0
    restarts: int = 0  #: flights re-engaged in the harness after a stop (reboot, mode left)
    stops: dict[str, int] = field(default_factory=dict)  #: the client's stops by reason
    rejected: int = 0
    rejected_by: dict[str, int] = field(default_factory=dict)
    ignored_peers: int = 0
    guarded_commands: int = 0
    unknown_messages: int = 0  #: the autopilot's well-formed frames of ids outside the dialect (not rejected)

    def lines(self) -> list[str]:
        by = ", ".join(f"{k} {v}" for k, v in sorted(self.rejected_by.items()))
        return [
            f"inputs tried: {self.inputs}",
            f"rejected: {self.rejected} ({by})",
            f"ignored from other peers: {self.ignored_peers}",
            f"the autopilot's messages of ids unknown to the dialect (counted apart): {self.unknown_messages}",
            f"commands sent and checked: {self.commands}; guarded at the send point: {self.guarded_commands}",
            f"crashes: {self.crashes}",
            f"law errors: {self.law_errors}",
            f"non-finite commands: {self.non_finite_commands}",
            f"out-of-limit commands: {self.out_of_limit_commands}",
            f"client stops (re-engaged by the harness): {self.restarts} ("
            + ", ".join(f"{k} {v}" for k, v in sorted(self.stops.items()))
            + ")",
        ]


class _ZeroReference:
    def __call__(self, t: float) -> Reference:
        return Reference(np.zeros(3), np.zeros(3), np.zeros(3))


class ReceiveHarness:
    """An ``OffboardClient`` engaged on ``law`` (PX4, system 1 component 1, OFFBOARD), fed over loopback UDP."""

    def __init__(self, law: Any, settings: OffboardSettings | None = None) -> None:
        self.client = OffboardClient("udpin:127.0.0.1:0", settings or OffboardSettings()).open()
        self.addr = self.client.local_address()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.report = FuzzReport()
        self._limit = np.asarray(self.client.settings.rate_limit_rad_s, dtype=float)
        self.client._start_run(law, _ZeroReference(), HARNESS_DURATION_S, "px4", None)
        mav = _packer(1, 1)
        heartbeat = mav.heartbeat_encode(2, codec.MAV_AUTOPILOT_PX4, 129, codec.PX4_OFFBOARD, 4)
        self._heartbeat = _pack(mav, heartbeat)
        self.feed(self._heartbeat, count=False)
        self._engage()

    def _engage(self) -> None:
        c = self.client
        c._phase = _Phase.ENGAGING
        c._mode_requested = c._seen_offboard = c._offboard_now = True

    def feed(self, data: bytes, count: bool = True) -> None:
        """Send one datagram to the client, let it drain its socket, check what it sent back."""
        c = self.client
        if count:
            self.report.inputs += 1
        self.sock.sendto(data, self.addr)
        select.select([c._link.fd], [], [], DELIVERY_TIMEOUT_S)
        try:
            c._drain()
        except _Reboot:
            c._after_reboot()
            self._count_stop("autopilot-reboot")
            self._engage()
        except _Stop as stop:
            self._count_stop(str(stop.reason))
            self._engage()
        except _LawError as err:
            self.report.law_errors += 1
            self._note_crash(f"law error: {err.args[0]!r} on {data.hex()}")
            self._engage()
        except Exception as err:  # noqa: BLE001 - this is what the fuzz looks for
            self._note_crash(f"{err!r} on {data.hex()}")
            self._engage()
        self._check_output()

    def _count_stop(self, reason: str) -> None:
        self.report.restarts += 1
        self.report.stops[reason] = self.report.stops.get(reason, 0) + 1

    def _note_crash(self, text: str) -> None:
        self.report.crashes += 1
        if len(self.report.crash_examples) < 5:
            self.report.crash_examples.append(text)

    def _check_output(self) -> None:
        while True:
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                return
            for msg in self.parser.parse_buffer(data) or []:
                if msg.get_type() != "SET_ATTITUDE_TARGET":
                    continue
                self.report.commands += 1
                rates = np.array([msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate])
                if not (np.all(np.isfinite(rates)) and math.isfinite(msg.thrust)):
                    self.report.non_finite_commands += 1
                elif np.any(np.abs(rates) > self._limit * (1 + 1e-6)) or not 0.0 <= msg.thrust <= 1.0:
                    self.report.out_of_limit_commands += 1

    def finish(self) -> FuzzReport:
        """Close the link; the report with the client's counters."""
        c = self.client
        r = self.report
        r.rejected_by = dict(c._rejected_by)
        r.rejected = sum(r.rejected_by.values())
        autopilot = (c.target_system, c.target_component)
        unknown_by_id, ignored_by = attribute_unknown(c._unknown_from, autopilot, c._ignored_by)
        r.unknown_messages = sum(unknown_by_id.values())
        r.ignored_peers = sum(ignored_by.values())
        r.guarded_commands = c._guarded
        c.close()
        self.sock.close()
        return r


def run(n: int, seed: int = 0, law: Any = None) -> FuzzReport:
    """Feed ``n`` inputs of ``inputs(seed)`` to a ``ReceiveHarness`` on ``law`` (default: the demo's law)."""
    if law is None:
        from funnelpilot.config import load_config
        from funnelpilot.scenario import build_law

        cfg = load_config(None)
        law = build_law(cfg)
        settings = OffboardSettings.from_config(cfg)
    else:
        settings = None
    harness = ReceiveHarness(law, settings)
    stream = inputs(seed)
    for _ in range(n):
        harness.feed(next(stream))
    return harness.finish()
