"""The MAVLink offboard client: ATTITUDE in, the USDE-funnel law, SET_ATTITUDE_TARGET (body rates + thrust) out.

One thin loop around pure parts (``codec``, ``control.rate_mapping``, the law) and the socket's I/O (``link``):

1. open any pymavlink URL (``udpin:0.0.0.0:14540``, ``udpout:``, ``tcp:``, a serial device ``/dev/ttyUSB0,57600``)
   as system 245, component 191 (onboard computer), MAVLink 2;
2. wait for the autopilot's HEARTBEAT (component 1, autopilot PX4 (12) or ArduPilot (3); GCS, companion and other
   heartbeats are ignored); send our own HEARTBEAT at 1 Hz from then on;
3. request ATTITUDE at ``attitude_rate_hz`` (MAV_CMD_SET_MESSAGE_INTERVAL) and read its COMMAND_ACK;
4. ArduPilot: read GUID_OPTIONS; unless bit 3 (8) is set the thrust field would be a climb rate: refuse
   (``unsafe-config``) unless ``allow_climb_rate_thrust``;
5. answer every ATTITUDE with a SET_ATTITUDE_TARGET at once: a neutral setpoint (zero rates, hover thrust) until
   control engages, the law's command after; stream for ``prestream_s`` of the autopilot's clock (the clock on
   which the autopilot judges the stream; the wall clock on a real vehicle, faster in a lockstep SITL) before
   asking for the mode;
6. DO_SET_MODE: PX4 OFFBOARD / ArduPilot GUIDED_NOGPS (or GUIDED); TEMPORARILY_REJECTED is retried, other refusals
   end the flight (``autopilot-refused``, with the autopilot's STATUSTEXT); optional arming (``arm=True``);
7. control engages on the first ATTITUDE after the mode change is accepted (its COMMAND_ACK, as MAVSDK's offboard
   start does; or the HEARTBEAT, when the vehicle was in the mode already): ``law.reset`` there, the reference
   and the funnel start there. A HEARTBEAT still showing the old mode after the ACK may predate the switch and is
   let pass once; a second one ends the flight (``mode-left``);
8. stop on: ``duration`` (autopilot clock), ``stale-telemetry`` (no valid ATTITUDE for ``stale_timeout_s``, wall
   clock), ``mode-left`` (the HEARTBEAT shows another mode: the pilot took over, nothing more is sent),
   ``interrupted`` (KeyboardInterrupt);
9. hand back (unless ``mode-left``): ``on_exit: hold`` -> PX4 AUTO.LOITER, ArduPilot LOITER then BRAKE;
   ``zero-rates`` -> a few zero-rate, hover-thrust setpoints, then silence (the autopilot's offboard-loss failsafe).

Time inside the law is the autopilot's ``time_boot_ms`` (unwrapped), never the wall clock; the wall clock
(``time.monotonic``) is used for timeouts and ``time.perf_counter`` for the ATTITUDE -> command latency.

The loop's hot path (ATTITUDE in -> SET_ATTITUDE_TARGET out) sends the command before any bookkeeping (log rows,
CSV, NAMED_VALUE_FLOAT); on a UDP link it decodes ATTITUDE and packs SET_ATTITUDE_TARGET with ``codec``'s fast
frames (the same bytes as pymavlink; anything else goes through pymavlink). When the autopilot answers a command
with the next ATTITUDE within ``SPIN_WINDOW_S`` (a lockstep SITL), the loop polls the socket for that long
instead of sleeping in ``select``: waking a sleeping process costs tens of microseconds per message.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import replace
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from funnelpilot.control.interface import PARAMS as INTERFACE_PARAMS
from funnelpilot.control.interface import Interface, InterfaceError
from funnelpilot.control.rate_mapping import thrust_setpoint
from funnelpilot.mavlink import codec
from funnelpilot.mavlink.flight import (
    AXES,
    CSV_STATUS_KEYS,
    AutopilotNotFoundError,
    ClientError,
    FlightResult,
    FlightTrack,
    InternalsCsv,
    LinkError,
    OffboardSettings,
    StopReason,
    Terminated,
    TlogWriter,
    attribute_unknown,
    log_paths,
)
from funnelpilot.mavlink.link import Link
from funnelpilot.mavlink.rate_watch import RATE_WINDOW_S, RESEND, STOP, StreamRateWatch
from funnelpilot.mavlink.signing import SIGNING_KEY_BYTES
from funnelpilot.types import Reference, VehicleState
from funnelpilot.vehicle.kinematics import PITCH_LIMIT_RAD

log = logging.getLogger("funnelpilot.mavlink")

#: Messages the client reads (HEARTBEAT, PARAM_VALUE, ATTITUDE, COMMAND_ACK, STATUSTEXT); on a UDP link a datagram
#: that is one valid frame of another message is logged and dropped undecoded (PX4 streams many).
USED_MESSAGES = frozenset({0, 22, 30, 77, 253})
#: Poll the link instead of sleeping when the autopilot answered our last command within this [s] (lockstep SITL);
#: never with a single CPU (the poll would take it from the autopilot).
_CPUS = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
SPIN_WINDOW_S = 0.5e-3 if _CPUS > 1 else 0.0
#: Fewest neutral setpoints streamed before the mode request, whatever the autopilot's clock says.
PRESTREAM_MIN_SETPOINTS = 5
#: The pre-stream ends after at most this many times ``prestream_s`` of wall time (a stalled autopilot clock).
PRESTREAM_WALL_FACTOR = 10.0
#: The shortest wall-clock bound of the pre-stream [s] (``prestream_s`` 0 still streams its minimum setpoints).
PRESTREAM_MIN_WALL_S = 0.5
#: The .tlog and CSV are flushed to the OS at least this often [s wall] (at most this much is lost on SIGKILL).
LOG_FLUSH_INTERVAL_S = 0.5
#: time_boot_ms going back by more than this [ms] (and less than half the uint32 range) is an autopilot reboot.
REBOOT_BACKSTEP_MS = 1000
#: The same while waiting for a rebooted autopilot after lost telemetry [ms]: a reordered frame cannot come that
#: late, and the reboot's own boot time (ArduPilot streams only when asked again) shortens the step back.
REBOOT_BACKSTEP_AFTER_LOSS_MS = 100
#: The hand-back after a reboot was seen: the client does not switch the mode of a rebooted autopilot.
REBOOTED_HANDBACK = "none (the autopilot rebooted: it is in its boot mode, not the one the client asked for)"
#: The hand-back when the HEARTBEAT shows the vehicle disarmed after it flew armed.
DISARMED_HANDBACK = "none (the vehicle is disarmed: rebooted or landed; its mode is left as it is)"
#: Slack on the duration [s]: the time since engagement is a difference of times made from whole milliseconds
#: (6.028 - 2.028 = 3.9999999999999996), and a flight of 4 s must stop at 4 s, not one step later.
DURATION_SLACK_S = 1e-9
#: Re-engagements after autopilot reboots before the flight ends (``autopilot-reboot``).
MAX_REENGAGEMENTS = 3
#: A value (3,) a law's status lacks.
NAN3 = (math.nan, math.nan, math.nan)
#: Relative slack on the rate limit in the send guard (float32 rounding on the wire is applied after the guard).
GUARD_RATE_SLACK = 1e-9


def command_is_safe(rates, thrust: float, rate_limit) -> bool:
    """True when a body-rate [rad/s] (3,) + thrust [0..1] setpoint is finite and within ``rate_limit`` [rad/s] (3,)
    (NaN fails every comparison, so the bounds checks refuse it too)."""
    r0, r1, r2 = codec.three_floats(rates)
    l0, l1, l2 = rate_limit
    slack = 1.0 + GUARD_RATE_SLACK
    return abs(r0) <= l0 * slack and abs(r1) <= l1 * slack and abs(r2) <= l2 * slack and 0.0 <= float(thrust) <= 1.0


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
PEER_CHECKED = frozenset({"ATTITUDE", "HEARTBEAT", "COMMAND_ACK", "PARAM_VALUE", "STATUSTEXT"})


class _Phase(Enum):
    WAIT_HEARTBEAT = 0
    SETUP = 1  # target known, neutral setpoints streamed
    ENGAGING = 2  # mode requested; engage on the first ATTITUDE in the offboard mode
    ENGAGED = 3
    HANDBACK = 4  # neutral setpoints while the exit mode is requested
    DONE = 5


class _LawError(Exception):
    """The law (or the reference) raised inside the loop; carries the original exception."""


class _Stop(Exception):  # noqa: N818 - internal control flow, not an error
    def __init__(self, reason: StopReason, message: str) -> None:
        super().__init__(message)
        self.reason = reason
        self.message = message


class _Reboot(_Stop):
    """The autopilot's clock restarted (a reboot): stop commanding, run the handshake again."""


class OffboardClient:
    """One MAVLink link to one autopilot; ``open()`` then ``fly()`` (possibly several times), ``close()``."""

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

    # ------------------------------------------------------------------------------------------------- link

    def open(self) -> OffboardClient:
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

    def __enter__(self) -> OffboardClient:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------------------------------------ flight

    def fly(
        self,
        law: Any,
        reference_fn: Callable[[float], Reference],
        duration_s: float,
        autopilot: str = "auto",
        arm: bool = False,
        log_path: str | Path | None = None,
    ) -> FlightResult:
        """Fly ``law`` on ``reference_fn(t_since_engage [s])`` for ``duration_s`` [s] of autopilot time.

        ``autopilot``: "auto" | "px4" | "ardupilot" (heartbeats of another autopilot are ignored).
        ``log_path``: write a .tlog there and the controller internals to the same name with suffix .csv.
        ``reference_fn`` is a function of time: it is evaluated for the next ATTITUDE expected (one period ahead)
        while the autopilot computes, so that the command goes out sooner; never beyond ``duration_s``.
        Raises ``AutopilotNotFoundError`` / ``ClientError`` when no flight could start; every other end is a
        ``FlightResult`` with its ``stop_reason``.
        """
        if autopilot not in ("auto", "px4", "ardupilot"):
            raise ClientError(f"autopilot must be 'auto', 'px4' or 'ardupilot', got {autopilot!r}")
        if not duration_s > 0:
            raise ClientError(f"duration must be > 0 s, got {duration_s!r}")
        self.open()
        self._start_run(law, reference_fn, duration_s, autopilot, log_path)
        try:
            try:
                self._fly_engagements(arm)
            except _Stop as stop:
                self._stop_reason, self._stop_message = stop.reason, stop.message
            except Terminated:
                self._stop_reason, self._stop_message = StopReason.INTERRUPTED, "terminated (SIGTERM)"
            except KeyboardInterrupt:
                self._stop_reason, self._stop_message = StopReason.INTERRUPTED, "interrupted by the user"
            except _LawError as err:
                cause = err.args[0]
                self._stop_reason = StopReason.LAW_ERROR
                self._stop_message = f"the law raised {type(cause).__name__}: {cause}"
                log.debug("law error", exc_info=cause)
            except ClientError:
                raise
            except Exception as err:  # a bug or a bad law/reference: hand back first, then let it surface
                self._stop_reason, self._stop_message = StopReason.INTERRUPTED, f"internal error: {err!r}"
                log.error("stopping on an internal error: %r", err)
                self._safe_hand_back()
                raise
            log.info("stopping: %s: %s", self._stop_reason, self._stop_message)
            self._safe_hand_back()
        finally:
            self._close_logs()
        return self._result()

    def _fly_engagements(self, arm: bool) -> None:
        """Handshake and fly; after an autopilot reboot, stop commanding and run the handshake again."""
        while True:
            try:
                self._handshake(arm)
                self._pump_until(lambda: False)
                return
            except _Stop as stop:
                if not isinstance(stop, _Reboot):
                    stop = self._await_reboot(stop)
                reboot = stop
                if self._reengaged >= MAX_REENGAGEMENTS:
                    raise _Stop(
                        StopReason.AUTOPILOT_REBOOT, f"{reboot.message}; {self._reengaged} re-engagements"
                    ) from None
                self._reengaged += 1
                self._warn(f"{reboot.message}: commanding stopped, engaging again ({self._reengaged})")
                self._after_reboot()

    def _await_reboot(self, stop: _Stop) -> _Reboot:
        """On stale telemetry with ``reboot_wait_s`` > 0: send nothing and wait that long for the autopilot to come
        back with a restarted clock; return that reboot, or raise ``stop`` (also when telemetry resumes without
        a reboot: the link came back but the offboard-loss failsafe has acted)."""
        wait_s = self.settings.reboot_wait_s
        if (
            stop.reason is not StopReason.STALE_TELEMETRY
            or not wait_s > 0
            or self._reengaged >= MAX_REENGAGEMENTS
            or self._phase not in (_Phase.SETUP, _Phase.ENGAGING, _Phase.ENGAGED)
        ):
            raise stop
        if self._phase is _Phase.ENGAGED and self._attitude_t is not None:
            self._flown_s = self._attitude_t - self._t0 + max(self._period_ms, 1) / 1000.0
        self._phase = _Phase.DONE  # silent: no setpoint answers telemetry while waiting
        last_wall = self._attitude_wall
        log.info("telemetry lost: waiting %.1f s for the autopilot to come back", wait_s)
        deadline = time.monotonic() + wait_s
        asked = -math.inf
        self._awaiting_reboot = True
        try:
            while (left := deadline - time.monotonic()) > 0:
                heard = self._target_heartbeats
                if self._pump_until(
                    lambda heard=heard: self._attitude_wall != last_wall or self._target_heartbeats != heard, left
                ):
                    if self._attitude_wall != last_wall:
                        break  # telemetry came back without a reboot
                    if time.monotonic() - asked >= 1.0:  # its HEARTBEAT is back but no ATTITUDE: ArduPilot
                        asked = time.monotonic()  # streams nothing after a reboot until asked again
                        self._request_attitude_stream()
        except _Reboot as reboot:
            return reboot
        finally:
            self._awaiting_reboot = False
        raise stop

    def _request_attitude_stream(self) -> None:
        """SET_MESSAGE_INTERVAL(ATTITUDE, attitude_rate_hz), sent once without waiting for its COMMAND_ACK."""
        params = codec.message_interval_params(codec.MSG_ID_ATTITUDE, self.settings.attitude_rate_hz)
        fields_ = codec.command_long_fields(
            codec.MAV_CMD_SET_MESSAGE_INTERVAL,
            params,
            target_system=self.target_system,
            target_component=self.target_component,
        )
        self._link.send(self._link.mav.command_long_encode(**fields_))

    def _after_reboot(self) -> None:
        """Forget the autopilot's clock and mode; keep the target, the counters and the flown time."""
        if self._phase is _Phase.ENGAGED and self._attitude_t is not None:
            self._flown_s = self._attitude_t - self._t0 + max(self._period_ms, 1) / 1000.0  # the next step
        self._phase = _Phase.SETUP
        self._reboot_seen = False  # engaging again: the hand-back is due again
        self._unwrap = codec.BootTimeUnwrapper()
        self._attitude_t = self._attitude_first_t = self._attitude_wall = None
        self._attitude_in_run = 0
        self._attitude_ms = self._period_ms = 0
        self._ref_ahead = None
        self._named_values.clear()  # stamped with the old clock
        self._mode_requested = self._seen_offboard = False
        self._offboard_now = False
        self._mode_acked, self._heartbeats_against_ack = False, 0
        self._gaps_from_t = math.inf
        self._rate_watch.reset()

    # ------------------------------------------------------------------------------------------- handshake

    def _handshake(self, arm: bool) -> None:
        s = self.settings
        self._wait_heartbeat()
        self._phase = _Phase.SETUP
        interval = codec.message_interval_params(codec.MSG_ID_ATTITUDE, s.attitude_rate_hz)
        result = self._command(codec.MAV_CMD_SET_MESSAGE_INTERVAL, interval)
        self._gaps_from_t = None  # gaps count from the next ATTITUDE on: before it, the stream ran at its old rate
        if result != codec.MAV_RESULT_ACCEPTED:
            self._warn(
                f"SET_MESSAGE_INTERVAL(ATTITUDE, {s.attitude_rate_hz:g} Hz): "
                f"{'no COMMAND_ACK' if result is None else codec.result_name(result)}; using the default stream"
            )
        if not self._pump_until(lambda: self._attitude_t is not None, s.first_attitude_timeout_s):
            raise _Stop(StopReason.STALE_TELEMETRY, f"no ATTITUDE within {s.first_attitude_timeout_s:g} s")
        if self.autopilot == "ardupilot":
            self._check_guid_options()
        self._build_interface()
        self._prestream()
        if not codec.is_offboard_mode(self.autopilot, self._custom_mode):
            self._mode_before = self._custom_mode  # the one mode a HEARTBEAT built before the switch can show
            self._set_mode(self._offboard_mode(), "offboard")
            # accepted: the autopilot is in the mode now (its next HEARTBEAT, up to 1 s away, will say so)
            self._mode_acked = self._offboard_now = True
        self._mode_requested = True
        if arm:  # before engaging, so that the funnel starts when the vehicle can move
            params = codec.arm_params(self.autopilot, True, s.force_arm)
            result = self._command(codec.MAV_CMD_COMPONENT_ARM_DISARM, params)
            if result != codec.MAV_RESULT_ACCEPTED:
                raise _Stop(StopReason.AUTOPILOT_REFUSED, "arming refused: " + self._refusal(result))
            self._armed = True  # accepted; the next heartbeat will say so
        self._phase = _Phase.ENGAGING
        if not self._pump_until(lambda: self._phase is _Phase.ENGAGED, s.engage_timeout_s):
            raise _Stop(
                StopReason.AUTOPILOT_REFUSED,
                f"mode change accepted but control did not engage within {s.engage_timeout_s:g} s (no ATTITUDE "
                f"in {self._offboard_mode_name()}; the heartbeat shows {self._mode_name()})"
                + self._statustext_suffix(),
            )

    def _prestream(self) -> None:
        """Stream neutral setpoints (every ATTITUDE is answered) for ``prestream_s`` of the autopilot's clock.

        PX4 refuses OFFBOARD unless setpoints stream; it judges the stream on its own clock, so the stream is timed
        on the ATTITUDE time: on a real vehicle that is the wall clock, in a lockstep SITL it runs faster. At least
        ``PRESTREAM_MIN_SETPOINTS`` are sent, even with ``prestream_s`` 0 (a mode request before any setpoint is
        refused), and the wall clock bounds the wait (``PRESTREAM_WALL_FACTOR``, at least ``PRESTREAM_MIN_WALL_S``)
        should the autopilot's clock stall while its telemetry still flows.
        """
        s = self.settings
        t_start, sent = self._attitude_t, self._neutral_sent

        def streamed() -> bool:
            return (
                self._attitude_t - t_start >= s.prestream_s - 1e-9
                and self._neutral_sent - sent >= PRESTREAM_MIN_SETPOINTS
            )

        self._pump_until(streamed, max(PRESTREAM_WALL_FACTOR * s.prestream_s, PRESTREAM_MIN_WALL_S))

    def _offboard_mode_name(self) -> str:
        return codec.mode_name(self.autopilot, self._offboard_mode())

    def _offboard_mode(self) -> int:
        if self.autopilot == "px4":
            return codec.PX4_OFFBOARD
        return codec.ARDUPILOT_MODE_NUMBERS[self.settings.ardupilot_mode]

    def _wait_heartbeat(self) -> None:
        s = self.settings
        if not self._pump_until(lambda: self.autopilot is not None, s.heartbeat_timeout_s):
            seen = ", ".join(sorted(self._other_heartbeats)) or "none"
            hint = "check the URL and that the autopilot streams to this port"
            if self._other_flavors:  # e.g. --autopilot px4 against an ArduPilot
                found = sorted(self._other_flavors)
                names = " and ".join({"px4": "a PX4", "ardupilot": "an ArduPilot"}[f] for f in found)
                hint = f"{names} autopilot answered: fly it with --autopilot {' or '.join(found)}, or auto"
            raise AutopilotNotFoundError(
                f"no {'autopilot' if self._want == 'auto' else self._want} HEARTBEAT on {self.url} within "
                f"{s.heartbeat_timeout_s:g} s (other heartbeats seen: {seen}); {hint}"
            )
        log.info("autopilot %s, system %d, mode %s", self.autopilot, self.target_system, self._mode_name())

    def _check_guid_options(self) -> None:
        s = self.settings
        value = self._read_param("GUID_OPTIONS")
        if value is not None and int(round(value)) & codec.GUID_OPTIONS_THRUST_AS_THRUST:
            return
        what = "could not read GUID_OPTIONS" if value is None else f"GUID_OPTIONS = {int(round(value))}"
        text = (
            f"{what}: without bit 3 (value 8, 'SetAttitudeTarget interprets Thrust As Thrust') ArduPilot takes the "
            "thrust field as a climb rate; set GUID_OPTIONS bit 3, or offboard.allow_climb_rate_thrust: true in the "
            "config to fly anyway"
        )
        if not s.allow_climb_rate_thrust:
            raise _Stop(StopReason.UNSAFE_CONFIG, text)
        self._warn(text + " (allowed: flying with thrust read as a climb rate)")

    def _build_interface(self) -> None:
        """Read the parameters the mapping is built from (``interface.PARAMS``) and build it; a parameter the
        autopilot does not answer takes its default, with a warning; a value the mapping cannot fly stops the flight
        (UNSAFE_CONFIG) naming it."""
        s = self.settings
        defaults = INTERFACE_PARAMS[self.autopilot]
        values = self._read_params(list(defaults))
        missing = [n for n in defaults if n not in values]
        if missing:
            self._warn(
                "parameters not answered, their defaults used: " + ", ".join(f"{n} {defaults[n]:g}" for n in missing)
            )
        period = 1.0 / s.attitude_rate_hz
        try:
            self._interface = Interface.from_params(
                self.autopilot,
                {**defaults, **values},
                s.rate_loop_time_constant_s,
                s.rate_limit_rad_s,
                period,
                s.tilt_compensation,
            )
        except InterfaceError as err:
            raise _Stop(StopReason.UNSAFE_CONFIG, f"the {self.autopilot} interface: {err}") from None
        self._rate_limit = self._interface.rate_limit_rad_s
        log.info("interface: %s", "; ".join(self._interface.sources))

    def _set_mode(self, custom_mode: int, purpose: str) -> None:
        """DO_SET_MODE with retries on TEMPORARILY_REJECTED; raises _Stop(AUTOPILOT_REFUSED) on refusal."""
        s = self.settings
        params = codec.set_mode_params(self.autopilot, custom_mode)
        name = codec.mode_name(self.autopilot, custom_mode)
        for attempt in range(s.mode_retries + 1):
            result = self._command(codec.MAV_CMD_DO_SET_MODE, params)
            if result == codec.MAV_RESULT_ACCEPTED:
                log.info("%s mode %s accepted", purpose, name)
                return
            if result != codec.MAV_RESULT_TEMPORARILY_REJECTED or attempt == s.mode_retries:
                break
            log.info("mode %s temporarily rejected, retrying", name)
            self._pump_until(lambda: False, s.mode_retry_delay_s)
        tries = f" after {attempt + 1} attempts" if attempt else ""
        raise _Stop(
            StopReason.AUTOPILOT_REFUSED, f"{self.autopilot} refused mode {name}{tries}: {self._refusal(result)}"
        )

    def _refusal(self, result: int | None) -> str:
        text = "no COMMAND_ACK" if result is None else codec.result_name(result)
        return text + self._statustext_suffix()

    def _statustext_suffix(self) -> str:
        return f" (autopilot says: {' | '.join(self._statustext)})" if self._statustext else ""

    # ---------------------------------------------------------------------------------------------- commands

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

    # --------------------------------------------------------------------------------------------- the loop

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
            self._flush_logs()
        if self._phase in (_Phase.SETUP, _Phase.ENGAGING, _Phase.ENGAGED) and self._attitude_wall is not None:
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
        elif kind == "COMMAND_ACK":
            if getattr(msg, "target_system", 0) in (0, self.settings.source_system):
                self._acks[msg.command] = msg.result
        elif kind == "PARAM_VALUE":
            self._params[msg.param_id] = float(msg.param_value)
        elif kind == "STATUSTEXT":
            self._statustext.append(msg.text)

    def _on_heartbeat(self, msg: Any) -> None:
        flavor = codec.autopilot_flavor(msg)
        src = msg.get_srcSystem()
        wanted = self.settings.target_system
        if flavor is None or (wanted is not None and src != wanted) or self._want not in ("auto", flavor):
            if src != self.settings.source_system:
                name = f" ({flavor})" if flavor is not None else ""
                self._other_heartbeats.add(
                    f"sys {src} comp {msg.get_srcComponent()} type {msg.type} autopilot {msg.autopilot}{name}"
                )
                if flavor is not None and (wanted is None or src == wanted):
                    self._other_flavors.add(flavor)
                if self.target_system is not None:
                    self._ignore(msg)
            return
        if self.target_system is None:
            self.autopilot, self.target_system = flavor, src
        elif src != self.target_system or msg.get_srcComponent() != self.target_component:
            self._ignore(msg)
            return
        self._target_heartbeats += 1
        self._custom_mode = int(msg.custom_mode)
        self._armed = bool(msg.base_mode & codec.MAV_MODE_FLAG_SAFETY_ARMED)
        self._armed_in_flight = self._armed_in_flight or (self._armed and self._phase is _Phase.ENGAGED)
        offboard = codec.is_offboard_mode(self.autopilot, self._custom_mode)
        flying = self._phase in (_Phase.SETUP, _Phase.ENGAGING, _Phase.ENGAGED)
        if offboard:
            self._offboard_now = True
            self._seen_offboard = self._seen_offboard or flying  # possibly while the DO_SET_MODE ack is on its way
        elif self._seen_offboard and self._phase in (_Phase.ENGAGING, _Phase.ENGAGED):
            self._mode_left(f"the autopilot switched to {self._mode_name()}")
        elif self._mode_acked and flying:
            # the mode change was accepted, but no HEARTBEAT has shown it yet: the first one may have been sent
            # before the switch, showing the mode from before the request; a second, or any other mode, is a mode
            # the pilot or the autopilot chose since
            self._heartbeats_against_ack += 1
            if self._heartbeats_against_ack > 1 or self._custom_mode != self._mode_before:
                self._mode_left(f"the mode change was accepted, but the autopilot is in {self._mode_name()}")
        else:
            self._offboard_now = False

    def _mode_left(self, message: str) -> None:
        self._phase = _Phase.DONE  # do not fight the pilot: nothing more is sent
        self._pending_stop = _Stop(StopReason.MODE_LEFT, message)

    def _on_attitude(self, msg: Any, arrival: float) -> None:
        # poll for the next ATTITUDE when this one answered our last command at once (lockstep)
        self._link.spin_s = SPIN_WINDOW_S if arrival - self._command_sent_at < SPIN_WINDOW_S else 0.0
        try:
            if type(msg) is codec.AttitudeMessage:
                _, state = codec.attitude_values_to_state(
                    msg.time_boot_ms, msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed, msg.yawspeed
                )
            else:
                _, state = codec.attitude_to_state(msg)
        except codec.TelemetryError as err:
            self._rejected += 1
            self._reject(telemetry_category(err))
            if self._rejected <= 3:
                self._warn(f"telemetry refused: {err}")
            return
        if self._attitude_t is not None:
            back_ms = self._attitude_ms - msg.time_boot_ms
            least = REBOOT_BACKSTEP_AFTER_LOSS_MS if self._awaiting_reboot else REBOOT_BACKSTEP_MS
            if least < back_ms < codec.UINT32_RANGE // 2:
                self._reboot_seen = True
                self._reject("attitude-reboot")
                self._pending_stop = _Reboot(
                    StopReason.AUTOPILOT_REBOOT,
                    f"autopilot reboot: time_boot_ms went back from {self._attitude_ms} to {msg.time_boot_ms} ms",
                )
                return
        t_s = self._unwrap.peek(msg.time_boot_ms)
        if self._attitude_t is not None:
            if t_s <= self._attitude_t:
                self._out_of_order += 1
                self._reject("attitude-out-of-order")
                return
            if self._gaps_from_t is None:  # the first ATTITUDE since the rate request was answered
                self._gaps_from_t = t_s
            if t_s - self._attitude_t > self._gap_s and self._attitude_t >= self._gaps_from_t:
                self._gaps += 1
        self._unwrap(msg.time_boot_ms)
        if self._attitude_first_t is None:
            self._attitude_first_t = t_s
        else:
            self._period_ms = msg.time_boot_ms - self._attitude_ms
        self._attitude_ms = msg.time_boot_ms
        self._attitude_t = t_s
        self._attitude_wall = time.monotonic()
        self._attitude_in += 1
        self._attitude_in_run += 1
        phase = self._phase
        if phase is _Phase.ENGAGED:
            verdict = self._rate_watch.update(t_s, self._attitude_in)
            if verdict is not None:
                self._on_low_rate(verdict)
        if phase is _Phase.ENGAGING and self._offboard_now:
            self._engage(t_s, state)
            phase = _Phase.ENGAGED
        if phase is _Phase.ENGAGED:
            if t_s - self._t0 >= self._duration - DURATION_SLACK_S:
                self._phase = _Phase.HANDBACK
                self._pending_stop = _Stop(StopReason.DURATION, f"{self._duration:g} s flown")
                self._send_neutral(msg.time_boot_ms, state)
                return
            ref, omega_sp, u_applied, thrust = self._control(t_s, state)
            self._send_rates(msg.time_boot_ms, omega_sp, thrust)
            self._command_sent_at = self._last_command_wall = sent = time.perf_counter()
            self._latency.append(sent - arrival)
            if len(self._latency) == 1:
                self._first_command_wall = sent
            self._record(t_s, state, ref, omega_sp, u_applied, thrust)  # after the command: off the hot path
        elif phase in (_Phase.SETUP, _Phase.ENGAGING, _Phase.HANDBACK):
            self._send_neutral(msg.time_boot_ms, state)
            self._command_sent_at = time.perf_counter()

    # ------------------------------------------------------------------------------------------------ control

    def _engage(self, t_s: float, state: VehicleState) -> None:
        self._t0 = t_s - self._flown_s
        try:
            self._yaw0 = self._heading_offset(float(state.euler_rad[2])) if self.settings.relative_yaw else 0.0
            self._law.reset(t_s, state, self._reference(self._flown_s))
        except Exception as err:  # noqa: BLE001 - any law failure ends the flight as law-error
            raise _LawError(err) from err
        self._widened = np.asarray(getattr(self._law, "widened_at_start", np.zeros(3, bool)), dtype=bool)
        self._mapping = self._interface.mapping()  # the slew from the neutral setpoint, the lags from rest
        self._engaged_rows.append(self._track.n)
        self._phase = _Phase.ENGAGED
        if not self._armed:
            self._warn(f"engaged in {self._mode_name()} but the heartbeat shows the vehicle disarmed")
        log.info("engaged at t = %.3f s (%s); widened at start: %s", t_s, self._mode_name(), self._widened)

    def _heading_offset(self, heading_rad: float) -> float:
        """The yaw [rad] added to the reference (``relative_yaw``): the heading at engagement, so that the reference
        yaw starts there; re-engaging after a reboot at ``_flown_s``, the heading less the reference yaw's change
        since the start, so that the reference goes on from the present heading as it began (not counting the
        yaw it has turned twice)."""
        if self._flown_s <= 0.0:
            return heading_rad
        turned = self._reference_fn(self._flown_s).euler_rad[2] - self._reference_fn(0.0).euler_rad[2]
        return heading_rad - float(turned)

    def _reference(self, t_since_engage: float) -> Reference:
        ref = self._reference_fn(t_since_engage)
        if self._yaw0 == 0.0:
            return ref
        euler = np.asarray(ref.euler_rad, dtype=float) + np.array([0.0, 0.0, self._yaw0])
        if type(ref) is Reference:
            return Reference(euler, ref.euler_rates_rad_s, ref.euler_accel_rad_s2)
        return replace(ref, euler_rad=euler)

    def _control(self, t_s: float, state: VehicleState) -> tuple[Reference, np.ndarray, np.ndarray, float]:
        """The law's step and its setpoint: (reference, omega_sp [rad/s], u applied [rad/s^2], thrust [0..1])."""
        s = self.settings
        t_rel = t_s - self._t0
        ahead, self._ref_ahead = self._ref_ahead, None
        try:
            ref = ahead[1] if ahead is not None and ahead[0] == t_rel else self._reference(t_rel)
            command = self._law.step(t_s, state, ref)
        except Exception as err:  # noqa: BLE001 - any law failure ends the flight as law-error
            raise _LawError(err) from err
        period = self._period_ms * 1e-3 if self._period_ms > 0 else 1.0 / s.attitude_rate_hz
        omega_sp, u_applied = self._mapping.setpoint_values(  # floats where it made floats; (M4) after the send
            state.euler_rad, state.body_rates_rad_s, command.euler_accel_rad_s2, period
        )
        self._u_period = period
        thrust = thrust_setpoint(state.euler_rad, s.hover_thrust, self._interface.tilt_compensation)
        return ref, omega_sp, u_applied, thrust

    def _record(
        self, t_s: float, state: VehicleState, ref: Reference, omega_sp: np.ndarray, u_applied: np.ndarray, thrust
    ) -> None:
        """After the command went out: feed the USDE the applied u, log the step, send the telemetry when due.

        The flight's row takes e, theta_b and delta_hat from the law's ``step_values`` (floats, as the step made
        them); the law's ``status`` (arrays, with zeta) is made only for the CSV, or when the law has no
        ``step_values``."""
        s = self.settings
        law = self._law
        self._u_estimator = self._mapping.lagged(u_applied, self._u_period)  # (M4) of this step's setpoint
        hold_input = getattr(law, "hold_input", None)  # the law's USDE (baselines have none)
        if hold_input is not None:
            hold_input(self._u_estimator)  # (M2) the u the setpoint realises, through the autopilot's lags (M4)
        status = None if self._step_values is not None and self._csv is None else law.status()
        values = status if self._step_values is None else self._step_values()
        e, theta_b, delta_hat = values.get("e", NAN3), values.get("theta_b", NAN3), values.get("delta_hat", NAN3)
        self._track.append(
            [t_s - self._t0, *state.euler_rad.tolist(), *np.asarray(ref.euler_rad, dtype=float).tolist(), *e]
            + [*theta_b, *np.asarray(u_applied, dtype=float).tolist(), *delta_hat]
            + [*np.asarray(omega_sp, dtype=float).tolist(), float(thrust)]
        )
        if self._csv is not None:
            row = {k: np.asarray(status.get(k, NAN3), dtype=float) for k in CSV_STATUS_KEYS}
            self._csv.write(t_s - self._t0, row, u_applied, omega_sp, self._attitude_ms)
        if t_s >= self._telemetry_due:
            self._telemetry_due = t_s + 1.0 / s.telemetry_rate_hz
            self._send_named_values(t_s, e, theta_b, delta_hat)
        if self._named_values:  # one a step: four at once took the next ATTITUDE's answer into the p99 latency
            self._send_named_value(*self._named_values.popleft())
        self._reference_ahead()

    def _reference_ahead(self) -> None:
        """Evaluate the reference for the next ATTITUDE expected (one more period of time_boot_ms) while the
        autopilot computes; ``_control`` uses it if that ATTITUDE comes, and evaluates afresh otherwise."""
        ms, period = self._attitude_ms, self._period_ms
        if period <= 0 or ms + period >= codec.UINT32_RANGE:
            return
        t_rel = self._unwrap.peek(ms + period) - self._t0
        if t_rel < self._duration - DURATION_SLACK_S:  # the step after the last is never flown: do not ask for it
            try:
                self._ref_ahead = (t_rel, self._reference(t_rel))
            except Exception as err:  # noqa: BLE001 - a failing reference is a law error
                raise _LawError(err) from err

    def _send_named_values(self, t_s: float, e, theta_b, delta_hat) -> None:
        """Queue delta_hat per axis [rad/s^2] and the funnel margin, min over the axes of 1 - |e|/theta_b, of the
        step at ``t_s`` [s] as NAMED_VALUE_FLOAT (a non-finite value is left out); ``_record`` sends one a step."""
        t_ms = int(round(t_s * 1000.0))
        values = {f"dhat_{a}": float(v) for a, v in zip(AXES, delta_hat, strict=True)}
        values["fun_margin"] = float(np.min(1.0 - np.abs(np.asarray(e, dtype=float)) / np.asarray(theta_b)))
        self._named_values.extend((t_ms, name, value) for name, value in values.items() if math.isfinite(value))

    def _send_named_value(self, t_ms: int, name: str, value: float) -> None:
        link = self._link
        mav = link.mav
        if self._fast_frames():
            link.send_frame(codec.named_value_frame(t_ms, name, value, mav.seq, mav.srcSystem, mav.srcComponent))
        else:
            link.send(mav.named_value_float_encode(**codec.named_value_fields(t_ms, name, value)))

    def _fast_frames(self) -> bool:
        """True when ``codec``'s frames may stand in for pymavlink's encoding: no signing, no send callback."""
        mav = self._link.mav
        return not mav.signing.sign_outgoing and mav.send_callback is None

    def _send_rates(self, time_boot_ms: int, rates: np.ndarray, thrust: float) -> None:
        """The one send point of SET_ATTITUDE_TARGET: an unsafe setpoint (non-finite, beyond the rate limit, thrust
        outside [0, 1]) is replaced by zero rates at hover thrust and counted (``guarded_commands``)."""
        rates = codec.three_floats(rates)  # once, for the guard and the frame
        if not command_is_safe(rates, thrust, self._rate_limit):
            self._guarded += 1
            self._reject("command-guard")
            if self._guarded <= 3:
                self._warn(f"unsafe setpoint replaced by zero rates at hover thrust: {rates!r}, thrust {thrust!r}")
            rates, thrust = np.zeros(3), self.settings.hover_thrust
        link = self._link
        mav = link.mav
        if not self._fast_frames():
            fields_ = codec.rates_command_fields(
                time_boot_ms, rates, thrust, target_system=self.target_system, target_component=self.target_component
            )
            link.send(codec.encode_set_attitude_target(mav, fields_))
        else:  # MAVLink.send with codec's packer: the same frame, the same counters
            frame = codec.rates_command_frame(
                time_boot_ms,
                rates,
                thrust,
                mav.seq,
                mav.srcSystem,
                mav.srcComponent,
                target_system=self.target_system,
                target_component=self.target_component,
            )
            link.send_frame(frame)
        self._commands_out += 1

    def _send_neutral(self, time_boot_ms: int, state: VehicleState | None) -> None:
        s = self.settings
        thrust = s.hover_thrust
        if state is not None:
            thrust = thrust_setpoint(state.euler_rad, s.hover_thrust, self._interface.tilt_compensation)
        self._send_rates(time_boot_ms, np.zeros(3), thrust)
        self._neutral_sent += 1

    # ---------------------------------------------------------------------------------------------- hand back

    def _safe_hand_back(self) -> None:
        try:
            self._hand_back()
        except KeyboardInterrupt:
            self._handback = "skipped (interrupted again)"
        except OSError as err:
            self._handback = f"failed: {err}"

    def _hand_back(self) -> None:
        s = self.settings
        left_alone = self._left_alone()
        if left_alone is not None:  # a rebooted or disarmed autopilot: its mode is not the client's
            self._handback = left_alone
            self._phase = _Phase.DONE
            return
        if not self._mode_requested or self._stop_reason is StopReason.MODE_LEFT or self.autopilot is None:
            self._handback = "none" if self._stop_reason is not StopReason.MODE_LEFT else "none (pilot has control)"
            self._phase = _Phase.DONE
            return
        self._phase = _Phase.HANDBACK
        try:
            if s.on_exit == "zero-rates":
                self._exit_zero_rates()
            else:
                self._exit_hold()
        except (_Stop, ClientError) as err:
            self._handback += f" (interrupted: {err})"
        finally:
            self._phase = _Phase.DONE

    def _exit_zero_rates(self) -> None:
        s = self.settings
        start = self._neutral_sent
        target = start + s.exit_setpoints
        period = 1.0 / s.attitude_rate_hz
        deadline = time.monotonic() + 1.0
        while self._neutral_sent < target and time.monotonic() < deadline:
            before = self._neutral_sent
            self._pump_quietly(max(3.0 * period, 0.01), lambda: self._neutral_sent >= target)
            if self._neutral_sent == before:  # telemetry silent: send on a timer
                t_ms = 0 if self._attitude_t is None else int(round(self._attitude_t * 1000.0))
                self._send_neutral(t_ms, None)
        thrust = "hover thrust, tilt-compensated" if s.tilt_compensation else f"hover thrust {s.hover_thrust:g}"
        self._handback = f"zero rates at {thrust} ({self._neutral_sent - start} setpoints)"

    def _exit_hold(self) -> None:
        if self.autopilot == "px4":
            modes = [codec.PX4_AUTO_LOITER]
        else:
            modes = [codec.ARDUPILOT_MODE_LOITER, codec.ARDUPILOT_MODE_BRAKE]
        tried = []
        for mode in modes:
            name = codec.mode_name(self.autopilot, mode)
            params = codec.set_mode_params(self.autopilot, mode)
            result = self._command(
                codec.MAV_CMD_DO_SET_MODE, params, attempts=2, quiet=True, unless=lambda: self._left_alone() is not None
            )
            left_alone = self._left_alone()
            if left_alone is not None:  # e.g. the retry of a hand-back begun in a reboot's silence
                self._handback = left_alone
                return
            if result == codec.MAV_RESULT_ACCEPTED:
                self._handback = f"hold: {name} accepted"
                return
            tried.append(f"{name}: {self._refusal(result)}")
        self._handback = "hold failed (" + "; ".join(tried) + "); the autopilot's offboard-loss failsafe applies"
        self._warn(self._handback)

    def _left_alone(self) -> str | None:
        """Why the hand-back must leave the autopilot's mode alone, or None: a reboot was seen (``time_boot_ms``
        went back), or its HEARTBEAT shows it disarmed after it flew armed (an ArduPilot reboot streams no
        ATTITUDE to see it by; or it landed)."""
        if self._reboot_seen:
            return REBOOTED_HANDBACK
        if self._armed_in_flight and not self._armed:
            return DISARMED_HANDBACK
        return None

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

    # ----------------------------------------------------------------------------------------------- run state

    def _start_run(self, law: Any, reference_fn: Callable, duration_s: float, autopilot: str, log_path) -> None:
        self._law, self._reference_fn, self._duration, self._want = law, reference_fn, float(duration_s), autopilot
        s = self.settings
        #: T_r [s] and omega_max [rad/s], three floats each (the settings' tuples, read as they are by the rate
        #: mapping and by the send guard)
        self._rate_limit = s.rate_limit_rad_s  #: the send guard's limits [rad/s] (the interface's, once built)
        #: the autopilot's interface (``_build_interface``); until then PX4's, with its defaults
        self._interface = Interface.px4(
            INTERFACE_PARAMS["px4"], s.rate_loop_time_constant_s, s.rate_limit_rad_s, 1.0 / s.attitude_rate_hz, True
        )
        self._interface = replace(self._interface, tilt_compensation=s.tilt_compensation)
        self._mapping = self._interface.mapping()
        self._u_estimator = np.zeros(3)  #: the u of (M4) the USDE holds after the last command [rad/s^2]
        self._u_period = 1.0 / s.attitude_rate_hz  #: the period [s] the last setpoint was mapped for
        #: a longer step between two ATTITUDE is a gap [s]; 1 us over 3 periods, so that a step of exactly 3 periods
        #: in whole milliseconds (12 ms at 250 Hz) is none, whatever the rounding of its seconds
        self._gap_s = 3.0 / s.attitude_rate_hz + 1e-6
        #: autopilot time [s] of the first ATTITUDE at the requested rate (None: the next one; inf: not asked yet)
        self._gaps_from_t: float | None = math.inf
        self._pitch_limit = getattr(law, "pitch_limit_rad", PITCH_LIMIT_RAD)
        self._link.spin_s, self._command_sent_at = 0.0, -math.inf
        self._ref_ahead: tuple[float, Reference] | None = None  #: (t since engagement [s], reference) looked ahead
        self._attitude_ms = self._period_ms = 0  #: time_boot_ms of the last ATTITUDE and its step from the one before
        self._phase = _Phase.WAIT_HEARTBEAT if self.autopilot is None else _Phase.SETUP
        if self.autopilot is not None and autopilot not in ("auto", self.autopilot):
            self.autopilot = self.target_system = None
            self._phase = _Phase.WAIT_HEARTBEAT
        self._mode_requested = self._seen_offboard = False
        self._offboard_now = self.autopilot is not None and codec.is_offboard_mode(self.autopilot, self._custom_mode)
        self._mode_acked, self._heartbeats_against_ack = False, 0  #: DO_SET_MODE accepted; HEARTBEATs since not in it
        self._mode_before: int | None = None  #: custom_mode when the offboard mode was asked for
        self._pending_stop: _Stop | None = None
        self._stop_reason, self._stop_message = StopReason.INTERRUPTED, ""
        self._acks: dict[int, int] = {}
        self._params: dict[str, float] = {}
        self._statustext: deque[str] = deque(maxlen=5)
        self._other_heartbeats: set[str] = set()
        self._other_flavors: set[str] = set()  #: autopilots heard that ``autopilot`` ruled out
        self._target_heartbeats = 0  #: HEARTBEATs heard from the autopilot flown
        self._awaiting_reboot = False  #: in ``_await_reboot``: a shorter step back of time_boot_ms is a reboot
        self._reboot_seen = False  #: time_boot_ms went back since the last engagement (the hand-back is skipped)
        self._armed_in_flight = False  #: a HEARTBEAT showed the vehicle armed while engaged
        self._heartbeat_sent = -math.inf
        self._unwrap = codec.BootTimeUnwrapper()
        self._attitude_t: float | None = None
        self._attitude_first_t: float | None = None
        self._attitude_wall: float | None = None
        self._attitude_in = self._rejected = self._out_of_order = self._gaps = 0
        self._attitude_in_run = 0  #: valid ATTITUDE since the last (re-)start of the autopilot's clock
        self._rejected_by: dict[str, int] = {}
        self._ignored_by: dict[str, int] = {}
        self._unknown_from: dict[tuple[int, int, int], int] = {}  #: frames of unknown ids by (sys, comp, msgid)
        self._guarded = self._reengaged = 0
        self._flown_s = 0.0  #: engaged time flown before the last autopilot reboot [s]
        self._flush_due = -math.inf
        self._rate_watch = StreamRateWatch(s.attitude_rate_hz)
        self._commands_out = self._neutral_sent = 0
        self._latency: list[float] = []
        self._first_command_wall = self._last_command_wall = math.nan  #: perf_counter of engaged commands [s]
        capacity = min(duration_s * self.settings.attitude_rate_hz + 64, 1 << 16)  # duration inf: until stopped
        self._track = FlightTrack(int(capacity))  # grows if need be
        self._named_values: deque[tuple[int, str, float]] = deque()  #: NAMED_VALUE_FLOAT to send, one a step
        self._step_values = getattr(law, "step_values", None)  #: the law's own values of its last step (optional)
        self._t0 = math.nan
        self._yaw0 = 0.0
        self._widened = np.zeros(3, dtype=bool)
        self._engaged_rows: list[int] = []
        self._telemetry_due = -math.inf
        self._handback = "none"
        self._warnings: list[str] = []
        self._csv: InternalsCsv | None = None
        if log_path is not None:
            tlog, csv_path = log_paths(log_path)
            try:
                self._link.tlog = TlogWriter(tlog)
                self._csv = InternalsCsv(csv_path)
            except OSError as exc:
                if self._link.tlog is not None:
                    self._link.tlog.close()
                    self._link.tlog = None
                raise ClientError(f"--log {log_path}: cannot write {exc.filename} ({exc.strerror})") from None

    def _flush_logs(self) -> None:
        if self._link.tlog is not None:
            self._link.tlog.flush()
        if self._csv is not None:
            self._csv.flush()

    def _on_low_rate(self, verdict: str) -> None:
        """The stream-rate watch's verdict: ``RESEND`` SET_MESSAGE_INTERVAL (and warn), or ``STOP`` the flight."""
        s, watch = self.settings, self._rate_watch
        if verdict == RESEND:
            self._warn(
                f"ATTITUDE rate dropped to {watch.rate_hz:.1f} Hz (requested {s.attitude_rate_hz:g} Hz); "
                "SET_MESSAGE_INTERVAL sent again"
            )
            self._request_attitude_stream()
        elif verdict == STOP:
            dropped = self._out_of_order + self._rejected  # arrived, but not counted in the rate
            hint = (
                f"{self._out_of_order} arrived out of order and {self._rejected} were refused: the link reorders "
                "or corrupts them"
                if dropped > 0.05 * self._attitude_in
                else "MAVProxy --streamrate? SR*_EXTRA1?"
            )
            self._pending_stop = _Stop(
                StopReason.STREAM_RATE,
                f"valid ATTITUDE at {watch.rate_hz:.1f} Hz for {watch.low_windows:d} windows of {RATE_WINDOW_S:g} s, "
                f"requested {s.attitude_rate_hz:g} Hz ({hint})",
            )

    def _close_logs(self) -> None:
        if self._link.tlog is not None:
            self._link.tlog.close()
            self._link.tlog = None
        if self._csv is not None:
            self._csv.close()
            self._csv = None

    def _warn(self, text: str) -> None:
        log.warning(text)
        self._warnings.append(text)

    def _mode_name(self) -> str:
        return codec.mode_name(self.autopilot, self._custom_mode) if self.autopilot else "unknown"

    def _measured_rate(self) -> float:
        n = self._attitude_in_run  # since the last start of the autopilot's clock
        if n < 2 or self._attitude_t is None or self._attitude_t <= self._attitude_first_t:
            return math.nan
        return (n - 1) / (self._attitude_t - self._attitude_first_t)

    def _result(self) -> FlightResult:
        n = self._track.n
        track = self._track.columns()
        latency_s = sorted(self._latency)
        restarts = self._law.status().get("restarts", np.zeros(3)) if n else np.zeros(3)
        autopilot = (self.target_system, self.target_component)
        unknown_by_id, ignored_by = attribute_unknown(self._unknown_from, autopilot, self._ignored_by)
        return FlightResult(
            autopilot=self.autopilot or "unknown",
            stop_reason=self._stop_reason,
            message=self._stop_message,
            **track,
            engaged=n > 0,
            t0_s=self._t0,
            widened=self._widened,
            restarts=np.asarray(restarts),
            attitude_in=self._attitude_in,
            commands_out=self._commands_out,
            rejected=sum(self._rejected_by.values()),
            out_of_order=self._out_of_order,
            gaps=self._gaps,
            attitude_rate_hz=self._measured_rate(),
            latency_ms_median=_median(latency_s) * 1e3,
            latency_ms_p99=_percentile(latency_s, 99.0) * 1e3,
            engaged_wall_s=self._last_command_wall - self._first_command_wall if n > 1 else math.nan,
            handback=self._handback,
            warnings=list(self._warnings),
            rejected_by=dict(self._rejected_by),
            ignored_peers=sum(ignored_by.values()),
            ignored_by=ignored_by,
            guarded_commands=self._guarded,
            reengaged=self._reengaged,
            engaged_rows=list(self._engaged_rows),
            signed=self._signing_key is not None,
            unknown_messages=sum(unknown_by_id.values()),
            unknown_by_id=unknown_by_id,
        )


def _median(ordered: list[float]) -> float:
    """``np.median`` of values sorted ascending; nan if there are none."""
    n = len(ordered)
    if n == 0:
        return math.nan
    mid = n // 2
    return float(ordered[mid] if n % 2 else (ordered[mid - 1] + ordered[mid]) / 2.0)


def _percentile(ordered: list[float], q: float) -> float:
    """``np.percentile(values, q)`` (linear interpolation) of values sorted ascending; nan if there are none.

    These two are written out because numpy's median/percentile import ``numpy.ma`` on first use (several ms at
    the end of a flight, inside the demo's wall time)."""
    n = len(ordered)
    if n == 0:
        return math.nan
    pos = (n - 1) * (q / 100.0)
    lo = math.floor(pos)
    hi = min(lo + 1, n - 1)
    a, b, frac = ordered[lo], ordered[hi], pos - lo
    return float(b - (b - a) * (1.0 - frac) if frac >= 0.5 else a + (b - a) * frac)


def fly(
    url: str,
    law: Any,
    reference_fn: Callable[[float], Reference],
    settings: OffboardSettings | Mapping[str, Any] | None,
    duration_s: float,
    autopilot: str = "auto",
    arm: bool = False,
    log_path: str | Path | None = None,
    signing_key: bytes | None = None,
) -> FlightResult:
    """Open ``url``, fly ``law`` on ``reference_fn`` for ``duration_s`` [s], close. See ``OffboardClient.fly``.

    ``settings``: ``OffboardSettings``, a config dict (whole config or its ``offboard`` section), or None.
    ``signing_key``: a 32-byte MAVLink 2 signing key (``read_signing_key``), or None.
    """
    with OffboardClient(url, settings, signing_key=signing_key) as client:
        return client.fly(law, reference_fn, duration_s, autopilot=autopilot, arm=arm, log_path=log_path)
