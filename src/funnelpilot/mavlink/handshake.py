"""The handshake room: from the autopilot's first HEARTBEAT to control engaged.

1. wait for the autopilot's HEARTBEAT (component 1, autopilot PX4 (12) or ArduPilot (3); GCS, companion and other
   heartbeats are ignored);
2. request ATTITUDE at ``attitude_rate_hz`` (MAV_CMD_SET_MESSAGE_INTERVAL) and read its COMMAND_ACK;
3. ArduPilot: read GUID_OPTIONS; unless bit 3 (8) is set the thrust field would be a climb rate: refuse
   (``unsafe-config``) unless ``allow_climb_rate_thrust``;
4. read the parameters the interface's mapping is built from (``interface.PARAMS``);
5. stream neutral setpoints for ``prestream_s`` of the autopilot's clock before asking for the mode;
6. DO_SET_MODE: PX4 OFFBOARD / ArduPilot GUIDED_NOGPS (or GUIDED); TEMPORARILY_REJECTED is retried, other refusals
   end the flight (``autopilot-refused``, with the autopilot's STATUSTEXT); optional arming (``arm=True``);
7. control engages on the first ATTITUDE after the mode change is accepted (``OffboardClient._on_attitude``).
"""

from __future__ import annotations

import logging

from funnelpilot.control.interface import PARAMS as INTERFACE_PARAMS
from funnelpilot.control.interface import Interface, InterfaceError
from funnelpilot.mavlink import codec
from funnelpilot.mavlink.flight import AutopilotNotFoundError, StopReason
from funnelpilot.mavlink.session import Session, _Phase, _Stop

log = logging.getLogger("funnelpilot.mavlink")

#: Fewest neutral setpoints streamed before the mode request, whatever the autopilot's clock says.
PRESTREAM_MIN_SETPOINTS = 5
#: The pre-stream ends after at most this many times ``prestream_s`` of wall time (a stalled autopilot clock).
PRESTREAM_WALL_FACTOR = 10.0
#: The shortest wall-clock bound of the pre-stream [s] (``prestream_s`` 0 still streams its minimum setpoints).
PRESTREAM_MIN_WALL_S = 0.5


class Handshake(Session):
    """The link's handshake, before control engages (``OffboardClient`` is one)."""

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
