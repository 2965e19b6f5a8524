"""The client's link loop: one MAVLink link to one autopilot, served until a condition holds.

``Session`` opens the link, reads what comes (``_drain``: ATTITUDE on its hot path, the rest through pymavlink),
dispatches it (``_handle``: HEARTBEAT, ATTITUDE, the height and landed-state messages, COMMAND_ACK, PARAM_VALUE,
STATUSTEXT, from the engaged autopilot only; other senders are counted), sends commands and waits for their
COMMAND_ACK (``_command``), reads parameters (``_read_params``), and sends the client's HEARTBEAT at 1 Hz. The
flight's rooms (``handshake``, ``client``'s engaged step, ``handback``) are built on it; the handlers of telemetry
are theirs (``OffboardClient``).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import time
from collections.abc import Callable, Mapping
from enum import Enum
from typing import Any

import numpy as np

from funnelpilot.mavlink import codec
from funnelpilot.mavlink.flight import LinkError, OffboardSettings, StopReason
from funnelpilot.mavlink.link import Link
from funnelpilot.mavlink.recorder import FlightRecorder
from funnelpilot.mavlink.signing import SIGNING_KEY_BYTES

log = logging.getLogger("funnelpilot.mavlink")

#: Messages the client reads (HEARTBEAT, PARAM_VALUE, ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT,
#: COMMAND_ACK, EXTENDED_SYS_STATE, STATUSTEXT); on a UDP link a datagram that is one valid frame of another message
#: is logged and dropped undecoded (PX4 streams many).
USED_MESSAGES = frozenset({0, 22, 30, 32, 33, 77, 245, 253})
#: Poll the link instead of sleeping when the autopilot answered our last command within this [s] (lockstep SITL);
#: never with a single CPU (the poll would take it from the autopilot).
_CPUS = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
SPIN_WINDOW_S = 0.5e-3 if _CPUS > 1 else 0.0
#: The .tlog and CSV are flushed to the OS at least this often [s wall] (at most this much is lost on SIGKILL).
LOG_FLUSH_INTERVAL_S = 0.5


def telemetry_category(err: codec.TelemetryError) -> str:
    """The ``rejected_by`` key of a refused ATTITUDE: attitude-time, attitude-non-finite or attitude-range."""
    if err.field == "time_boot_ms":
        return "attitude-time"
    value = err.value
    if isinstance(value, (int, float, np.floating)) and not math.isfinite(float(value)):
        return "attitude-non-finite"
    if not isinstance(value, (int, float, np.floating)):
        return "attitude-non-finite"
    return "attitude-range"


def bad_data_category(reason: str) -> str:
    """The ``rejected_by`` key of a pymavlink BAD_DATA: bad-signature, bad-crc, unknown-id or bad-frame."""
    text = reason.lower()
    if "signature" in text:
        return "bad-signature"
    if "crc" in text:
        return "bad-crc"
    if "unknown" in text:
        return "unknown-id"
    return "bad-frame"


#: Messages acted on only when they come from the engaged autopilot (system and component); others are counted.
PEER_CHECKED = frozenset(
    {"ATTITUDE", "HEARTBEAT", "COMMAND_ACK", "PARAM_VALUE", "STATUSTEXT", "LOCAL_POSITION_NED",
     "GLOBAL_POSITION_INT", "EXTENDED_SYS_STATE"}
)  # fmt: skip


class _Phase(Enum):
    WAIT_HEARTBEAT = 0
    SETUP = 1  # target known, neutral setpoints streamed
    ENGAGING = 2  # mode requested; engage on the first ATTITUDE in the offboard mode
    ENGAGED = 3
    HANDBACK = 4  # neutral setpoints while the exit mode is requested (and while the autopilot lands)
    DONE = 5
    TAKEOFF = 6  # the autopilot's own take-off: nothing is sent (ArduPilot's GUIDED would fly it instead)


#: The phases in which telemetry must flow (stale telemetry stops the flight).
LIVE_PHASES = (_Phase.SETUP, _Phase.ENGAGING, _Phase.ENGAGED, _Phase.TAKEOFF)


class _LawError(Exception):
    """The law (or the reference) raised inside the loop; carries the original exception."""


class _Stop(Exception):  # noqa: N818 - internal control flow, not an error
    def __init__(self, reason: StopReason, message: str) -> None:
        super().__init__(message)
        self.reason = reason
        self.message = message


class _Reboot(_Stop):
    """The autopilot's clock restarted (a reboot): stop commanding, run the handshake again."""


class Session:
    """One MAVLink link to one autopilot and the loop that serves it (``OffboardClient`` flies on it)."""

    def __init__(
        self,
        url: str,
        settings: OffboardSettings | Mapping[str, Any] | None = None,
        *,
        signing_key: bytes | None = None,
        signing_link_id: int = 0,
    ) -> None:
        """``signing_key``: a 32-byte MAVLink 2 key: outgoing frames are signed, unsigned or wrongly signed
        incoming frames are refused (counted in ``rejected_by``). Never logged."""
        if signing_key is not None and len(signing_key) != SIGNING_KEY_BYTES:
            raise LinkError(f"a MAVLink 2 signing key is exactly {SIGNING_KEY_BYTES} bytes, got {len(signing_key)}")
        self._signing_key = None if signing_key is None else bytes(signing_key)
        self._signing_link_id = int(signing_link_id) & 0xFF
        if settings is None:
            settings = OffboardSettings()
        elif isinstance(settings, Mapping):
            settings = OffboardSettings.from_config(settings)
        self.url = url
        self.settings: OffboardSettings = settings
        self._link: Link | None = None
        self.autopilot: str | None = None
        self.target_system: int | None = None
        self.target_component = codec.MAV_COMP_ID_AUTOPILOT1
        self._custom_mode = 0
        self._armed = False
        self._command_sent_at = -math.inf  #: perf_counter of the last SET_ATTITUDE_TARGET answering an ATTITUDE
        self._recorder: FlightRecorder | None = None  #: the flight's records (flushed by the loop)

    def open(self) -> Session:
        """Open the link (MAVLink 2). Returns self."""
        if self._link is None:
            s = self.settings
            self._link = Link.open(
                self.url, s.source_system, s.source_component, self._signing_key, self._signing_link_id
            )
        return self

    def local_address(self) -> tuple[str, int] | None:
        """(host, port) the link's socket is bound to, for UDP/TCP links (e.g. ``udpin:127.0.0.1:0``)."""
        return None if self._link is None else self._link.local_address()

    def close(self) -> None:
        """Close the link."""
        if self._link is not None:
            self._link.close()
            self._link = None

    def __enter__(self) -> Session:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _refusal(self, result: int | None) -> str:
        text = "no COMMAND_ACK" if result is None else codec.result_name(result)
        return text + self._statustext_suffix()

    def _statustext_suffix(self) -> str:
        return f" (autopilot says: {' | '.join(self._statustext)})" if self._statustext else ""

    def _command(
        self,
        command: int,
        params: tuple[float, ...],
        attempts: int | None = None,
        quiet: bool = False,
        unless: Callable[[], bool] | None = None,
    ) -> int | None:
        """COMMAND_LONG and its COMMAND_ACK result (None if none came after ``attempts`` sends, default
        command_retries + 1, or when ``unless()`` turned true before a send). ``quiet``: during hand-back, serve
        the link ignoring stale telemetry (no _Stop)."""
        s = self.settings
        self._statustext.clear()
        for confirmation in range(s.command_retries + 1 if attempts is None else attempts):
            if unless is not None and unless():
                return None
            self._acks.pop(command, None)
            fields_ = codec.command_long_fields(
                command,
                params,
                target_system=self.target_system,
                target_component=self.target_component,
                confirmation=confirmation,
            )
            self._link.send(self._link.mav.command_long_encode(**fields_))
            deadline = time.monotonic() + s.command_timeout_s
            while self._serve_until(lambda: command in self._acks, deadline - time.monotonic(), quiet):
                result = self._acks.pop(command)
                if result != codec.MAV_RESULT_IN_PROGRESS:
                    return result
                deadline = time.monotonic() + s.command_timeout_s
        return None

    def _serve_until(self, done: Callable[[], bool], timeout_s: float, quiet: bool) -> bool:
        """``_pump_until``, or with ``quiet`` the hand-back's ``_pump_quietly`` in 10 ms slices (each ends early once
        ``done()``: the hand-back does not wait out a slice after its COMMAND_ACK came)."""
        if not quiet:
            return self._pump_until(done, timeout_s)
        deadline = time.monotonic() + timeout_s
        while not done():
            if time.monotonic() >= deadline:
                return False
            self._pump_quietly(0.01, done)
        return True

    def _read_params(self, names: list[str]) -> dict[str, float]:
        """PARAM_REQUEST_READ of every name at once, then of those not answered again (``command_retries``
        times), each round waiting up to ``command_timeout_s``; the values answered, by name."""
        s = self.settings
        for name in names:
            self._params.pop(name, None)
        left = list(names)
        for _ in range(s.command_retries + 1):
            for name in left:
                self._link.send(
                    self._link.mav.param_request_read_encode(
                        self.target_system, self.target_component, name.encode("ascii"), -1
                    )
                )
            asked = tuple(left)
            self._pump_until(lambda asked=asked: all(n in self._params for n in asked), s.command_timeout_s)
            left = [n for n in left if n not in self._params]
            if not left:
                break
        return {n: self._params[n] for n in names if n in self._params}

    def _read_param(self, name: str) -> float | None:
        s = self.settings
        for _ in range(s.command_retries + 1):
            self._params.pop(name, None)
            self._link.send(
                self._link.mav.param_request_read_encode(
                    self.target_system, self.target_component, name.encode("ascii"), -1
                )
            )
            if self._pump_until(lambda: name in self._params, s.command_timeout_s):
                return self._params[name]
        return None

    def _pump_until(self, done: Callable[[], bool], timeout_s: float | None = None) -> bool:
        """Serve the link until ``done()`` (True) or ``timeout_s`` passes (False); raises _Stop on a stop."""
        deadline = None if timeout_s is None else time.monotonic() + max(timeout_s, 0.0)
        while True:
            self._drain()
            if done():
                return True
            now = time.monotonic()
            self._periodic(now)
            if deadline is not None and now >= deadline:
                return False
            wait = 0.02 if deadline is None else min(0.02, deadline - now)
            if wait > 0:
                self._link.wait(wait)

    def _drain(self) -> None:
        link = self._link
        while True:
            msg = link.recv(USED_MESSAGES)
            if msg is None:
                return
            arrival = time.perf_counter()
            if type(msg) is codec.AttitudeMessage:  # the hot path: one valid ATTITUDE frame (``Link.recv``)
                if link.tlog is not None:
                    link.tlog.write(msg.get_msgbuf())
                if msg.get_srcSystem() == self.target_system and msg.get_srcComponent() == self.target_component:
                    self._on_attitude(msg, arrival)
                else:
                    self._handle(msg, arrival)  # another sender's, or no autopilot yet: as any message
            else:
                kind = msg.get_type()
                if kind == "BAD_DATA":
                    self._reject(bad_data_category(str(getattr(msg, "reason", ""))))
                    continue
                if kind.startswith("UNKNOWN_"):  # pymavlink's message of an id outside the dialect
                    if self._on_unknown(msg.get_msgbuf()) and link.tlog is not None:
                        link.tlog.write(msg.get_msgbuf())
                    continue
                if link.tlog is not None:
                    link.tlog.write(msg.get_msgbuf())
                self._handle(msg, arrival)
            if self._pending_stop is not None:
                stop, self._pending_stop = self._pending_stop, None
                raise stop

    def _heartbeat_if_due(self, now: float) -> None:
        if now - self._heartbeat_sent >= 1.0:
            self._heartbeat_sent = now
            self._link.send(self._link.mav.heartbeat_encode(**codec.heartbeat_fields()))

    def _periodic(self, now: float) -> None:
        self._heartbeat_if_due(now)
        if now >= self._flush_due:
            self._flush_due = now + LOG_FLUSH_INTERVAL_S
            if self._recorder is not None:
                self._recorder.flush()
        if self._phase in LIVE_PHASES and self._attitude_wall is not None:
            silent = now - self._attitude_wall
            if silent > self.settings.stale_timeout_s:
                raise _Stop(StopReason.STALE_TELEMETRY, f"no valid ATTITUDE for {silent:.2f} s")

    def _reject(self, category: str, count: int = 1) -> None:
        self._rejected_by[category] = self._rejected_by.get(category, 0) + count

    def _on_unknown(self, frame: bytes) -> bool:
        """A frame of an id outside the dialect (its checksum cannot be checked): a sender's own traffic, counted by
        sender and id (True), when it is one whole MAVLink 2 frame (``codec.unknown_frame``) from a sender whose
        checked frames this link has heard, signed with the key when signing is on; else refused, ``unknown-id``
        or ``bad-signature`` (False). ``_result`` splits the count: the autopilot's, the peers'."""
        head = codec.unknown_frame(frame)
        if head is None or not self._link.heard_from(head[0], head[1]):
            self._reject("unknown-id")
            return False
        if not self._link.signature_ok(frame, head[0], head[1]):
            self._reject("bad-signature")
            return False
        self._unknown_from[head] = self._unknown_from.get(head, 0) + 1
        return True

    def _ignore(self, msg: Any) -> None:
        key = f"{msg.get_srcSystem()}/{msg.get_srcComponent()}"
        self._ignored_by[key] = self._ignored_by.get(key, 0) + 1

    def _handle(self, msg: Any, arrival: float) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self._on_heartbeat(msg)
            return
        if (
            self.target_system is None
            or msg.get_srcSystem() != self.target_system
            or msg.get_srcComponent() != self.target_component
        ):
            if kind in PEER_CHECKED and self.target_system is not None:  # before the first HEARTBEAT: no peer yet
                self._ignore(msg)
            return
        if kind == "ATTITUDE":
            self._on_attitude(msg, arrival)
        elif kind == "LOCAL_POSITION_NED":
            self._on_local_position(msg)
        elif kind == "EXTENDED_SYS_STATE":
            self._landed_state = int(msg.landed_state)
        elif kind == "GLOBAL_POSITION_INT":
            self._amsl_m = (msg.alt * 1e-3, msg.relative_alt * 1e-3)
        elif kind == "COMMAND_ACK":
            if getattr(msg, "target_system", 0) in (0, self.settings.source_system):
                self._acks[msg.command] = msg.result
        elif kind == "PARAM_VALUE":
            self._params[msg.param_id] = float(msg.param_value)
        elif kind == "STATUSTEXT":
            self._statustext.append(msg.text)

    def _pump_quietly(self, timeout_s: float, done: Callable[[], bool] | None = None) -> None:
        """Serve the link during hand-back for ``timeout_s`` [s], ignoring stale telemetry (the link may be gone);
        return early once ``done()``, if given."""
        deadline = time.monotonic() + timeout_s
        while True:
            self._drain_quietly()
            if done is not None and done():
                return
            now = time.monotonic()
            self._heartbeat_if_due(now)
            if now >= deadline:
                return
            self._link.conn.select(min(0.01, deadline - now))

    def _drain_quietly(self) -> None:
        with contextlib.suppress(_Stop):
            self._drain()

    def _warn(self, text: str) -> None:
        log.warning(text)
        self._warnings.append(text)

    def _mode_name(self) -> str:
        return codec.mode_name(self.autopilot, self._custom_mode) if self.autopilot else "unknown"
