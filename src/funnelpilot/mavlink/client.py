"""The MAVLink offboard client: ATTITUDE in, the USDE-funnel law, SET_ATTITUDE_TARGET (body rates + thrust) out.

``OffboardClient`` flies one flight in rooms: the link loop (``session.Session``), the handshake up to control
engaged (``handshake.Handshake``), the engaged step (``engaged.EngagedStep``, pure: the law, the reference, the
autopilot interface's mapping, the vertical channel of ``height``), the hand-back (``handback.HandBack``) and the
records (``recorder.FlightRecorder``). This module is the flight itself: engage on the first ATTITUDE in the
offboard mode (the mode change's COMMAND_ACK, as MAVSDK's offboard start does; or the HEARTBEAT, when the vehicle
was in the mode already), answer every ATTITUDE at once, and stop on:

- ``duration`` (autopilot clock), ``stale-telemetry`` (no valid ATTITUDE for ``stale_timeout_s``, wall clock),
  ``mode-left`` (the HEARTBEAT shows another mode: the pilot took over, nothing more is sent), ``interrupted``
  (KeyboardInterrupt), ``autopilot-reboot`` (the clock restarted more than ``MAX_REENGAGEMENTS`` times; fewer are
  flown through: stop commanding, handshake again), ``stream-rate``, ``law-error``.

A HEARTBEAT still showing the old mode after the mode change's ACK may predate the switch and is let pass once; a
second one ends the flight (``mode-left``).

Time inside the law is the autopilot's ``time_boot_ms`` (unwrapped), never the wall clock; the wall clock
(``time.monotonic``) is used for timeouts and ``time.perf_counter`` for the ATTITUDE -> command latency.

The loop's hot path (ATTITUDE in -> SET_ATTITUDE_TARGET out) sends the command before any bookkeeping (log rows,
CSV, NAMED_VALUE_FLOAT); on a UDP link it decodes ATTITUDE and packs SET_ATTITUDE_TARGET with ``codec``'s fast
frames (the same bytes as pymavlink; anything else goes through pymavlink). When the autopilot answers a command
with the next ATTITUDE within ``SPIN_WINDOW_S`` (a lockstep SITL), the loop polls the socket for that long
instead of sleeping in ``select``: waking a sleeping process costs tens of microseconds per message.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from funnelpilot.control.interface import PARAMS as INTERFACE_PARAMS
from funnelpilot.control.interface import Interface
from funnelpilot.control.rate_mapping import thrust_setpoint
from funnelpilot.mavlink import codec
from funnelpilot.mavlink.engaged import EngagedStep, heading_offset
from funnelpilot.mavlink.flight import (
    ClientError,
    FlightResult,
    OffboardSettings,
    StopReason,
    Terminated,
    attribute_unknown,
)
from funnelpilot.mavlink.handback import HandBack
from funnelpilot.mavlink.handshake import Handshake
from funnelpilot.mavlink.height import HeightChannel, VerticalSettings
from funnelpilot.mavlink.phases import LANDED_IN_AIR, LANDED_ON_GROUND, POSITION_FRESH_S
from funnelpilot.mavlink.rate_watch import RATE_WINDOW_S, RESEND, STOP, StreamRateWatch
from funnelpilot.mavlink.recorder import NAN3, FlightRecorder
from funnelpilot.mavlink.session import (
    LOG_FLUSH_INTERVAL_S,
    SPIN_WINDOW_S,
    _LawError,
    _Phase,
    _Reboot,
    _Stop,
    telemetry_category,
)
from funnelpilot.types import Reference, VehicleState
from funnelpilot.vehicle.kinematics import PITCH_LIMIT_RAD

__all__ = [
    "LOG_FLUSH_INTERVAL_S",
    "OffboardClient",
    "_LawError",
    "_Phase",
    "_Reboot",
    "_Stop",
    "command_is_safe",
    "fly",
]

log = logging.getLogger("funnelpilot.mavlink")

#: time_boot_ms going back by more than this [ms] (and less than half the uint32 range) is an autopilot reboot.
REBOOT_BACKSTEP_MS = 1000
#: The same while waiting for a rebooted autopilot after lost telemetry [ms]: a reordered frame cannot come that
#: late, and the reboot's own boot time (ArduPilot streams only when asked again) shortens the step back.
REBOOT_BACKSTEP_AFTER_LOSS_MS = 100
#: Slack on the duration [s]: the time since engagement is a difference of times made from whole milliseconds
#: (6.028 - 2.028 = 3.9999999999999996), and a flight of 4 s must stop at 4 s, not one step later.
DURATION_SLACK_S = 1e-9
#: Re-engagements after autopilot reboots before the flight ends (``autopilot-reboot``).
MAX_REENGAGEMENTS = 3
#: The body rates of a neutral setpoint [rad/s].
ZERO_RATES = (0.0, 0.0, 0.0)
#: Relative slack on the rate limit in the send guard (float32 rounding on the wire is applied after the guard).
GUARD_RATE_SLACK = 1e-9


def command_is_safe(rates, thrust: float, rate_limit) -> bool:
    """True when a body-rate [rad/s] (3,) + thrust [0..1] setpoint is finite and within ``rate_limit`` [rad/s] (3,)
    (NaN fails every comparison, so the bounds checks refuse it too)."""
    r0, r1, r2 = codec.three_floats(rates)
    l0, l1, l2 = rate_limit
    slack = 1.0 + GUARD_RATE_SLACK
    return abs(r0) <= l0 * slack and abs(r1) <= l1 * slack and abs(r2) <= l2 * slack and 0.0 <= float(thrust) <= 1.0


class OffboardClient(Handshake, HandBack):
    """One MAVLink link to one autopilot; ``open()`` then ``fly()`` (possibly several times), ``close()``."""

    def fly(
        self,
        law: Any,
        reference_fn: Callable[[float], Reference],
        duration_s: float,
        autopilot: str = "auto",
        arm: bool = False,
        log_path: str | Path | None = None,
        vertical: VerticalSettings | None = None,
    ) -> FlightResult:
        """Fly ``law`` on ``reference_fn(t_since_engage [s])`` for ``duration_s`` [s] of autopilot time.

        ``autopilot``: "auto" | "px4" | "ardupilot" (heartbeats of another autopilot are ignored).
        ``log_path``: write a .tlog there and the controller internals to the same name with suffix .csv.
        ``vertical``: the thrust (``height.VerticalSettings``: the height law holding the height at engagement by
        default, a reference, a climb rate, or the fixed ``hover_thrust``), the take-off from the ground and the
        landing at the end; None: ``VerticalSettings()``.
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
        self._start_run(law, reference_fn, duration_s, autopilot, log_path, vertical)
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
            self._height.stop()  # the height law's record ends with the flight, not with the landing after it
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
        if self._step is not None:
            self._step.forget_ahead()
        self._recorder.forget_telemetry()  # stamped with the old clock
        self._mode_requested = self._seen_offboard = False
        self._offboard_now = False
        self._mode_acked, self._heartbeats_against_ack = False, 0
        self._gaps_from_t = math.inf
        self._rate_watch.reset()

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

    def _on_local_position(self, msg: Any) -> None:
        """LOCAL_POSITION_NED: the height (up, -z) and climb rate (-vz) for the vertical channel, on the clock of
        the ATTITUDE stream (before its first sample the clock is not known: the sample is dropped)."""
        if self._attitude_t is None:
            return
        height, climb = -float(msg.z), -float(msg.vz)
        if not (math.isfinite(height) and math.isfinite(climb)):
            self._reject("position-non-finite")
            return
        t_s = self._unwrap.peek(msg.time_boot_ms)
        if abs(t_s - self._attitude_t) > 1.0:  # not this clock: a reordered frame from before a reboot
            self._reject("position-time")
            return
        self._position_t = t_s
        self._height.on_height(t_s, height, climb)

    def _has_position(self) -> bool:
        """A position estimate: a LOCAL_POSITION_NED within ``phases.POSITION_FRESH_S`` of the last ATTITUDE."""
        return (
            self._position_t is not None
            and self._attitude_t is not None
            and self._attitude_t - self._position_t <= POSITION_FRESH_S
        )

    def _event(self, t_s: float | None, text: str) -> None:
        """Note a phase of the flight (``FlightResult.phases``) on the autopilot's clock."""
        self._events.append(f"t={t_s:.2f} s {text}" if t_s is not None else text)
        log.info("%s", self._events[-1])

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
            if not self._airborne:  # the client's take-off: the ground ramp until lift-off
                if not self._lift_off(t_s, state):
                    self._send_rates(msg.time_boot_ms, ZERO_RATES, self._step.thrust(t_s, state))
                    self._command_sent_at = time.perf_counter()
                    return
            elif self._ground_or_stale(t_s):
                self._send_neutral(msg.time_boot_ms, state)
                return
            if t_s - self._t0 >= self._duration - DURATION_SLACK_S:
                self._phase = _Phase.HANDBACK
                self._pending_stop = _Stop(StopReason.DURATION, f"{self._duration:g} s flown")
                self._send_neutral(msg.time_boot_ms, state)
                return
            period = self._period_ms * 1e-3 if self._period_ms > 0 else 1.0 / self.settings.attitude_rate_hz
            try:
                ref, omega_sp, u_applied, thrust = self._step.command(t_s, state, period)
            except Exception as err:  # noqa: BLE001 - any law failure ends the flight as law-error
                raise _LawError(err) from err
            self._send_rates(msg.time_boot_ms, omega_sp, thrust)
            self._command_sent_at = self._last_command_wall = sent = time.perf_counter()
            self._latency.append(sent - arrival)
            if len(self._latency) == 1:
                self._first_command_wall = sent
            self._record(t_s, state, ref, omega_sp, u_applied, thrust)  # after the command: off the hot path
        elif phase in (_Phase.SETUP, _Phase.ENGAGING, _Phase.HANDBACK):
            self._send_neutral(msg.time_boot_ms, state)
            self._command_sent_at = time.perf_counter()

    def _lift_off(self, t_s: float, state: VehicleState) -> bool:
        """The client's take-off: True once the vehicle lifted off (the height channel saw it), the attitude law
        started there (its reference time, the duration and the funnel from then)."""
        if self._height.phase not in ("climb", "flying"):  # still on the ground ramp
            return False
        self._t0 = t_s - self._flown_s
        self._step.t0_s = self._t0
        try:
            self._step.start(t_s, state)
        except Exception as err:  # noqa: BLE001 - any law failure ends the flight as law-error
            raise _LawError(err) from err
        self._widened = np.asarray(getattr(self._law, "widened_at_start", np.zeros(3, bool)), dtype=bool)
        self._airborne = True
        thrust = self._height.ramp_thrust(t_s)
        self._event(t_s, f"lift-off at thrust {thrust:.3f}: the attitude law engaged, the height law climbs")
        return True

    def _ground_or_stale(self, t_s: float) -> bool:
        """While the law flies: a touch-down (the autopilot's landed state back to ON_GROUND after IN_AIR) stops the
        flight (``landed``); so does a height stream gone quiet while the height law flies (stale-telemetry).
        True when the step must not be flown."""
        state = self._landed_state
        if state == LANDED_IN_AIR:
            self._was_in_air = True
        elif state == LANDED_ON_GROUND and self._was_in_air:
            self._phase = _Phase.HANDBACK
            self._pending_stop = _Stop(
                StopReason.LANDED,
                f"the vehicle touched down (EXTENDED_SYS_STATE ON_GROUND) at t = {t_s - self._t0:.2f} s: the law "
                "is not flown on the ground",
            )
            return True
        if self._height.law.running and t_s - self._position_t > self._vertical.position_timeout_s:
            self._phase = _Phase.HANDBACK
            self._pending_stop = _Stop(
                StopReason.STALE_TELEMETRY,
                f"no LOCAL_POSITION_NED for {t_s - self._position_t:.2f} s (autopilot clock) while the height law "
                "flies",
            )
            return True
        return False

    def _engage(self, t_s: float, state: VehicleState) -> None:
        s = self.settings
        self._t0 = t_s - self._flown_s
        try:
            yaw0 = (
                heading_offset(self._reference_fn, float(state.euler_rad[2]), self._flown_s) if s.relative_yaw else 0.0
            )
            self._step = EngagedStep(
                self._law,
                self._reference_fn,
                self._interface.mapping(),  # the slew from the neutral setpoint, the lags from rest
                self._height,
                self._t0,
                yaw0,
                self._hover_sent,
                self._tilt_sent,
            )
            if self._takeoff != "client":
                self._step.start(t_s, state)
        except Exception as err:  # noqa: BLE001 - any law failure ends the flight as law-error
            raise _LawError(err) from err
        self._widened = np.asarray(getattr(self._law, "widened_at_start", np.zeros(3, bool)), dtype=bool)
        self._engaged_rows.append(self._recorder.track.n)
        if self._takeoff == "client":  # on the ground in the offboard mode: the law waits for the lift-off
            self._height.start_takeoff(t_s)
            self._airborne = False
            self._event(t_s, f"{self._offboard_mode_name()}: the client's take-off, the thrust ramped until lift-off")
        else:
            self._airborne = True
            if self._vertical.flies_height and not self._height_why and not self._height.engage(t_s):
                self._height_why = "no LOCAL_POSITION_NED at engagement"
                self._warn(f"the height law does not fly ({self._height_why}): the thrust is offboard.hover_thrust")
            self._event(t_s, f"engaged in {codec.mode_name(self.autopilot, self._flown_mode())}")
        self._phase = _Phase.ENGAGED
        if not self._armed:
            self._warn(f"engaged in {self._mode_name()} but the heartbeat shows the vehicle disarmed")
        log.info("engaged at t = %.3f s (%s); widened at start: %s", t_s, self._mode_name(), self._widened)

    def _record(
        self, t_s: float, state: VehicleState, ref: Reference, omega_sp: np.ndarray, u_applied: np.ndarray, thrust
    ) -> None:
        """After the command went out: feed the USDE the applied u, log the step, send the telemetry when due, look
        the next step's reference up.

        The flight's row takes e, theta_b and delta_hat from the law's ``step_values`` (floats, as the step made
        them); the law's ``status`` (arrays, with zeta) is made only for the CSV, or when the law has no
        ``step_values``."""
        step, recorder = self._step, self._recorder
        step.hold_input()  # (M2) the u the setpoint realises, through the autopilot's lags (M4)
        status = None if self._step_values is not None and recorder.csv is None else self._law.status()
        values = status if self._step_values is None else self._step_values()
        e, theta_b, delta_hat = values.get("e", NAN3), values.get("theta_b", NAN3), values.get("delta_hat", NAN3)
        t_rel = t_s - self._t0
        recorder.step(
            t_rel, state.euler_rad.tolist(), ref.euler_rad, e, theta_b, u_applied, delta_hat, omega_sp, thrust
        )
        if status is not None:
            recorder.internals(t_rel, status, u_applied, omega_sp, self._attitude_ms)
        recorder.telemetry(t_s, e, theta_b, delta_hat)
        named = recorder.next_named_value()
        if named is not None:
            self._send_named_value(*named)
        self._reference_ahead()

    def _reference_ahead(self) -> None:
        """Look up the reference of the next ATTITUDE expected (one more period of time_boot_ms) while the
        autopilot computes (``EngagedStep.look_ahead``); never beyond the duration."""
        ms, period = self._attitude_ms, self._period_ms
        if period <= 0 or ms + period >= codec.UINT32_RANGE:
            return
        t_rel = self._unwrap.peek(ms + period) - self._t0
        if t_rel < self._duration - DURATION_SLACK_S:  # the step after the last is never flown: do not ask for it
            try:
                self._step.look_ahead(t_rel)
            except Exception as err:  # noqa: BLE001 - a failing reference is a law error
                raise _LawError(err) from err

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
            rates, thrust = np.zeros(3), self._hover_sent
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
        """Zero rates at the hover thrust: the height law's estimate once it has one (an autopilot flies the last
        thrust until its timeout, ArduPilot's GUIDED for GUID_TIMEOUT: a guess 20 % high climbs all that while),
        else the configured (or the autopilot's) one; tilt compensated as configured."""
        thrust = self._hover_sent
        estimate = self._height.hover_estimate()
        low, high = self._vertical.thrust_limits
        if math.isfinite(estimate) and low <= estimate <= high:
            thrust = estimate
        if state is not None:
            thrust = thrust_setpoint(state.euler_rad, thrust, self._tilt_sent)
        self._send_rates(time_boot_ms, np.zeros(3), thrust)
        self._neutral_sent += 1

    def _start_run(
        self,
        law: Any,
        reference_fn: Callable,
        duration_s: float,
        autopilot: str,
        log_path,
        vertical: VerticalSettings | None = None,
    ) -> None:
        self._law, self._reference_fn, self._duration, self._want = law, reference_fn, float(duration_s), autopilot
        self._vertical = vertical = vertical or VerticalSettings()
        s = self.settings
        #: T_r [s] and omega_max [rad/s], three floats each (the settings' tuples, read as they are by the rate
        #: mapping and by the send guard)
        self._rate_limit = s.rate_limit_rad_s  #: the send guard's limits [rad/s] (the interface's, once built)
        #: the autopilot's interface (``_build_interface``); until then PX4's, with its defaults
        self._interface = Interface.px4(
            INTERFACE_PARAMS["px4"], s.rate_loop_time_constant_s, s.rate_limit_rad_s, 1.0 / s.attitude_rate_hz, True
        )
        self._interface = replace(self._interface, tilt_compensation=s.tilt_compensation)
        self._hover_sent, self._tilt_sent = s.hover_thrust, s.tilt_compensation  #: the neutral thrust's rule
        self._climb_rate_thrust = False  #: ArduPilot reads the thrust as a climb rate (GUID_OPTIONS bit 3 clear)
        self._height = HeightChannel(vertical, s.hover_thrust, s.tilt_compensation)  #: remade by the handshake
        self._height_why = ""  #: why the height law does not fly, where it does not
        self._hover_param: float | None = None  #: the autopilot's own hover thrust (MPC_THR_HOVER, MOT_THST_HOVER)
        self._landed_state: int | None = None  #: EXTENDED_SYS_STATE.landed_state (MAV_LANDED_STATE), None: none yet
        self._amsl_m: tuple[float, float] | None = None  #: GLOBAL_POSITION_INT (alt AMSL, relative alt) [m]
        self._position_t: float | None = None  #: autopilot time of the last LOCAL_POSITION_NED [s]
        self._takeoff: str | None = None  #: who took off from the ground ("autopilot", "client"), None: no take-off
        self._airborne = False  #: the attitude law flies (the client's take-off: from its lift-off)
        self._was_in_air = False  #: EXTENDED_SYS_STATE said IN_AIR while the law flew (a touch-down is a change)
        self._events: list[str] = []  #: ``FlightResult.phases``
        #: a longer step between two ATTITUDE is a gap [s]; 1 us over 3 periods, so that a step of exactly 3 periods
        #: in whole milliseconds (12 ms at 250 Hz) is none, whatever the rounding of its seconds
        self._gap_s = 3.0 / s.attitude_rate_hz + 1e-6
        #: autopilot time [s] of the first ATTITUDE at the requested rate (None: the next one; inf: not asked yet)
        self._gaps_from_t: float | None = math.inf
        self._pitch_limit = getattr(law, "pitch_limit_rad", PITCH_LIMIT_RAD)
        self._link.spin_s, self._command_sent_at = 0.0, -math.inf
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
        self._recorder = FlightRecorder(int(capacity), s.telemetry_rate_hz, log_path)  # ClientError: nothing sent
        self._link.tlog = self._recorder.tlog
        self._step: EngagedStep | None = None  #: the engagement's control (``_engage``)
        self._step_values = getattr(law, "step_values", None)  #: the law's own values of its last step (optional)
        self._t0 = math.nan
        self._widened = np.zeros(3, dtype=bool)
        self._engaged_rows: list[int] = []
        self._handback = "none"
        self._warnings: list[str] = []

    def _close_logs(self) -> None:
        self._link.tlog = None
        self._recorder.close()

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

    def _measured_rate(self) -> float:
        n = self._attitude_in_run  # since the last start of the autopilot's clock
        if n < 2 or self._attitude_t is None or self._attitude_t <= self._attitude_first_t:
            return math.nan
        return (n - 1) / (self._attitude_t - self._attitude_first_t)

    def _result(self) -> FlightResult:
        n = self._recorder.track.n
        track = self._recorder.track.columns()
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
            rate_limit_rad_s=tuple(self._rate_limit),
            interface=list(self._interface.sources),
            vertical=self._vertical_figures(),
            height=np.array(self._height.rows, dtype=float).reshape(-1, 8),
            phases=list(self._events),
        )

    def _vertical_figures(self) -> dict[str, Any]:
        """``FlightResult.vertical``: the height channel's figures where its law ran, else why it did not."""
        height = self._height
        if height.rows:
            out = height.figures()
            out["source"] = "LOCAL_POSITION_NED"
        else:
            why = self._height_why or ("vertical.mode fixed-thrust" if not self._vertical.flies_height else "not run")
            out = {"mode": "fixed-thrust", "why": why, "hover_thrust_guess": self.settings.hover_thrust}
        out["hover_thrust_param"] = self._hover_param
        out["takeoff"] = self._takeoff
        out["compensates_tilt"] = height.compensate_tilt
        return out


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
