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
import math
from dataclasses import replace

from funnelpilot.control.interface import PARAMS as INTERFACE_PARAMS
from funnelpilot.control.interface import Interface, InterfaceError
from funnelpilot.mavlink import codec
from funnelpilot.mavlink.flight import AutopilotNotFoundError, StopReason
from funnelpilot.mavlink.height import HeightChannel
from funnelpilot.mavlink.phases import is_landed, takeoff_by
from funnelpilot.mavlink.session import Session, _Phase, _Stop

log = logging.getLogger("funnelpilot.mavlink")

#: EXTENDED_SYS_STATE's rate asked [Hz] (the landed state).
LANDED_STATE_RATE_HZ = 5.0
#: The autopilot's hover thrust parameter, reported beside the height law's estimate.
HOVER_PARAMS = {"px4": "MPC_THR_HOVER", "ardupilot": "MOT_THST_HOVER"}
#: The autopilot's take-off is done within this of its height [m], climbing or sinking slower than this [m/s].
TAKEOFF_REACHED_M = 0.3
TAKEOFF_SETTLED_M_S = 0.3
#: The take-off's timeout: the height at this climb rate [m/s], plus this [s].
TAKEOFF_MIN_CLIMB_M_S = 0.3
TAKEOFF_SLACK_S = 20.0
#: The thrust field that asks ArduPilot for zero climb when it reads the thrust as a climb rate (GUID_OPTIONS bit 3
#: clear: 0.5 is zero, below descends, above climbs; ``ModeGuided::set_angle``'s caller in GCS_MAVLink_Copter).
CLIMB_RATE_HOLD = 0.5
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
        self._request_stream(codec.MSG_ID_LOCAL_POSITION_NED, self._vertical.position_rate_hz)
        self._request_stream(codec.MSG_ID_EXTENDED_SYS_STATE, LANDED_STATE_RATE_HZ)
        if not self._pump_until(lambda: self._attitude_t is not None, s.first_attitude_timeout_s):
            raise _Stop(StopReason.STALE_TELEMETRY, f"no ATTITUDE within {s.first_attitude_timeout_s:g} s")
        if self.autopilot == "ardupilot":
            self._check_guid_options()
        self._build_interface()
        self._prestream()
        self._check_height()
        self._takeoff = self._ground_check(arm)
        if self._takeoff == "autopilot":
            self._autopilot_takeoff(arm)
            arm = False  # armed for the take-off
            if not codec.is_offboard_mode(self.autopilot, self._custom_mode):
                self._prestream()  # PX4 (AUTO.LOITER): OFFBOARD needs the stream; ArduPilot's GUIDED would fly it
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

    def _request_stream(self, msg_id: int, rate_hz: float) -> None:
        """SET_MESSAGE_INTERVAL(msg_id, rate_hz), sent once without waiting for its COMMAND_ACK (the stream itself
        says whether it was heard; an autopilot that does not answer is not waited for)."""
        fields_ = codec.command_long_fields(
            codec.MAV_CMD_SET_MESSAGE_INTERVAL,
            codec.message_interval_params(msg_id, rate_hz),
            target_system=self.target_system,
            target_component=self.target_component,
        )
        self._link.send(self._link.mav.command_long_encode(**fields_))

    def _check_height(self) -> None:
        """After the pre-stream: the height channel is rebuilt for the interface's tilt rule (ArduPilot's angle boost
        divides by the tilt itself) and told whether the height law can fly (a LOCAL_POSITION_NED heard)."""
        v = self._vertical
        sample = self._height.sample
        self._height = HeightChannel(v, self._hover_sent, self._tilt_sent)
        self._height.sample = sample  # heard during the pre-stream
        self._height_why = ""
        if not v.flies_height:
            return
        if self._position_t is None and v.takeoff_m is not None and v.height_wait_s > 0.0:
            self._event(self._attitude_t, f"no LOCAL_POSITION_NED yet: up to {v.height_wait_s:g} s for the estimator")
            if self._pump_until(lambda: self._position_t is not None, v.height_wait_s):
                self._event(self._attitude_t, "LOCAL_POSITION_NED heard")
        if self._position_t is None:
            self._height_why = "no LOCAL_POSITION_NED from the autopilot (no position estimate?)"
            self._warn(f"the height law does not fly ({self._height_why}): the thrust is offboard.hover_thrust")
        if self._climb_rate_thrust:
            self._height_why = "GUID_OPTIONS bit 3 clear: ArduPilot reads the thrust as a climb rate, 0.5 = hold"
            self._warn(f"the height law does not fly ({self._height_why}): ArduPilot holds the height itself")
        if self._height_why:
            sample = self._height.sample
            self._height = HeightChannel(replace(v, mode="fixed-thrust"), self._hover_sent, self._tilt_sent)
            self._height.sample = sample

    def _ground_check(self, arm: bool) -> str | None:
        """On the ground (the autopilot's landed state): who takes off
        ("autopilot" | "client", ``phases.takeoff_by``), or stop (``on-ground``) when no take-off was asked or the
        vehicle cannot be armed for it; None in the air."""
        v = self._vertical
        if not is_landed(self._landed_state):
            return None
        where = f"the vehicle is on the ground (landed state ON_GROUND, {'armed' if self._armed else 'disarmed'})"
        if v.takeoff_m is None:
            raise _Stop(
                StopReason.ON_GROUND,
                f"{where}: the attitude law is not engaged there (its estimator would integrate against the ground "
                "and wind the command up); give --takeoff M (vertical.takeoff_m) to take off first",
            )
        if not (arm or self._armed):
            raise _Stop(StopReason.ON_GROUND, f"{where}: --takeoff needs --arm")
        if self._position_t is None:
            raise _Stop(StopReason.ON_GROUND, f"{where}: --takeoff needs the height (no LOCAL_POSITION_NED heard)")
        who = takeoff_by(v.takeoff_by, self._has_position())
        self._event(self._attitude_t, f"{where}: take-off to {v.takeoff_m:g} m by the {who}")
        return who

    def _autopilot_takeoff(self, arm: bool) -> None:
        """The autopilot's own take-off to ``vertical.takeoff_m`` above the ground: PX4 arms then
        MAV_CMD_NAV_TAKEOFF (param7 the altitude AMSL, from GLOBAL_POSITION_INT; AUTO.TAKEOFF, then AUTO.LOITER);
        ArduPilot GUIDED, arms, MAV_CMD_NAV_TAKEOFF (param7 the height above home). Nothing is sent meanwhile
        (a SET_ATTITUDE_TARGET in ArduPilot's GUIDED would replace the take-off). Waits until the height is reached
        within TAKEOFF_REACHED_M and the climb rate is below TAKEOFF_SETTLED_M_S."""
        s, v = self.settings, self._vertical
        ground = self._height.sample[1]  # a sample was heard (``_ground_check``)
        target = ground + v.takeoff_m
        if self.autopilot == "ardupilot":
            self._set_mode(codec.ARDUPILOT_MODE_GUIDED, "take-off")
            altitude = v.takeoff_m
        else:
            if self._amsl_m is None:
                raise _Stop(
                    StopReason.ON_GROUND, "PX4's take-off needs the altitude AMSL: no GLOBAL_POSITION_INT heard"
                )
            altitude = self._amsl_m[0] - self._amsl_m[1] + target  # home AMSL + the target above home [m]
        self._phase = _Phase.TAKEOFF  # silent from here: the autopilot flies
        if arm and not self._armed:
            result = self._command(
                codec.MAV_CMD_COMPONENT_ARM_DISARM, codec.arm_params(self.autopilot, True, s.force_arm)
            )
            if result != codec.MAV_RESULT_ACCEPTED:
                raise _Stop(StopReason.AUTOPILOT_REFUSED, "arming refused: " + self._refusal(result))
            self._armed = True
        nan = math.nan
        result = self._command(codec.MAV_CMD_NAV_TAKEOFF, (nan, 0.0, 0.0, nan, nan, nan, float(altitude)))
        if result != codec.MAV_RESULT_ACCEPTED:
            raise _Stop(StopReason.AUTOPILOT_REFUSED, "take-off refused: " + self._refusal(result))
        self._event(self._attitude_t, f"take-off accepted, climbing to {v.takeoff_m:g} m")
        timeout = v.takeoff_m / TAKEOFF_MIN_CLIMB_M_S + TAKEOFF_SLACK_S

        def reached() -> bool:
            sample = self._height.sample
            return (
                sample is not None
                and sample[1] >= target - TAKEOFF_REACHED_M
                and abs(sample[2]) < TAKEOFF_SETTLED_M_S
                and not is_landed(self._landed_state)
            )

        if not self._pump_until(reached, timeout):
            height = self._height.sample[1] - ground if self._height.sample is not None else math.nan
            raise _Stop(
                StopReason.AUTOPILOT_REFUSED,
                f"the autopilot's take-off did not reach {v.takeoff_m:g} m within {timeout:g} s (at {height:.2f} m, "
                f"in {self._mode_name()})" + self._statustext_suffix(),
            )
        self._event(self._attitude_t, f"at {self._height.sample[1] - ground:.2f} m ({self._mode_name()})")
        self._phase = _Phase.SETUP

    def _offboard_mode_name(self) -> str:
        return codec.mode_name(self.autopilot, self._offboard_mode())

    def _offboard_mode(self) -> int:
        if self.autopilot == "px4":
            return codec.PX4_OFFBOARD
        return codec.ARDUPILOT_MODE_NUMBERS[self.settings.ardupilot_mode]

    def _flown_mode(self) -> int:
        """The mode flown: the heartbeat's where it shows an offboard one (ArduPilot flies GUIDED after its own
        take-off; a HEARTBEAT may still show the mode from before an accepted switch), else the one asked for."""
        if codec.is_offboard_mode(self.autopilot, self._custom_mode):
            return self._custom_mode
        return self._offboard_mode()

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
        self._climb_rate_thrust = True
        self._warn(text + " (allowed: flying with thrust read as a climb rate; 0.5 is sent: zero climb)")

    def _build_interface(self) -> None:
        """Read the parameters the mapping is built from (``interface.PARAMS``) and build it; a parameter the
        autopilot does not answer takes its default, with a warning; a value the mapping cannot fly stops the flight
        (UNSAFE_CONFIG) naming it."""
        s = self.settings
        defaults = INTERFACE_PARAMS[self.autopilot]
        hover_name = HOVER_PARAMS[self.autopilot]
        values = self._read_params([*defaults, hover_name])
        self._hover_param = values.pop(hover_name, None)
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
        if self._climb_rate_thrust:  # the thrust field is a climb rate: 0.5 holds the height, the tilt is ArduPilot's
            self._hover_sent, self._tilt_sent = CLIMB_RATE_HOLD, False
        else:
            self._hover_sent, self._tilt_sent = s.hover_thrust, self._interface.tilt_compensation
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
