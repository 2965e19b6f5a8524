"""The hand-back room: what the client leaves the autopilot in when it stops commanding.

``vertical.land`` (``--land``): the autopilot's LAND, waiting until it disarmed on the ground; ``on_exit: hold``: a
mode that holds the vehicle without RC sticks where it has a position estimate, LAND where it has none
(``phases.handback_modes``); ``zero-rates``: a few zero-rate, hover-thrust setpoints, then silence (the
autopilot's offboard-loss failsafe). Nothing is switched when the pilot took over (``mode-left``), or when the
autopilot rebooted or disarmed (its mode is not the client's).
"""

from __future__ import annotations

import math
import time

from funnelpilot.mavlink import codec
from funnelpilot.mavlink.flight import ClientError, StopReason
from funnelpilot.mavlink.phases import handback_modes, land_mode
from funnelpilot.mavlink.session import Session, _Phase, _Stop

#: The hand-back after a reboot was seen: the client does not switch the mode of a rebooted autopilot.
REBOOTED_HANDBACK = "none (the autopilot rebooted: it is in its boot mode, not the one the client asked for)"
#: The hand-back when the HEARTBEAT shows the vehicle disarmed after it flew armed.
DISARMED_HANDBACK = "none (the vehicle is disarmed: rebooted or landed; its mode is left as it is)"


#: ``--land`` waits for the disarm this long: the height at this descent rate [m/s], plus this [s].
LAND_MIN_RATE_M_S = 0.3
LAND_SLACK_S = 30.0


class HandBack(Session):
    """The hand-back at the end of a flight (``OffboardClient`` is one)."""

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
            if self._vertical.land:
                self._exit_land()
            elif s.on_exit == "zero-rates":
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
        """``phases.handback_modes``: the first mode accepted of those that hold without RC sticks, or LAND."""
        # a DO_SET_MODE to the mode flown changes nothing there: ``handback_modes`` leaves it out
        plan = handback_modes(self.autopilot, self._flown_mode(), self._has_position())
        name, tried = self._ask_modes(plan.modes)
        if name == "":  # left alone (``_handback`` says why)
            return
        if name is not None:
            self._handback = f"hold: {name} accepted ({plan.why})"
            return
        self._handback = "hold failed (" + "; ".join(tried) + "); the autopilot's offboard-loss failsafe applies"
        self._warn(self._handback)

    def _exit_land(self) -> None:
        """``--land``: the autopilot's landing mode (``phases.land_mode``), then wait for it to disarm on the ground
        (PX4 COM_DISARM_LAND, ArduPilot's LAND disarms once landed); a refused LAND falls back to the hold."""
        mode = land_mode(self.autopilot)
        name, tried = self._ask_modes((mode,))
        if name == "":
            return
        if name is None:
            self._warn(f"landing refused ({'; '.join(tried)}): handing back to a hold mode")
            self._exit_hold()
            return
        t_start = self._attitude_t
        self._event(t_start, f"landing: {name}")
        height = self._height.sample[1] if self._height.sample is not None else 0.0
        timeout = max(height, 0.0) / LAND_MIN_RATE_M_S + LAND_SLACK_S
        self._pump_quietly(timeout, lambda: not self._armed)
        took = self._attitude_t - t_start if self._attitude_t is not None and t_start is not None else math.nan
        if self._armed:
            self._handback = f"land: {name} accepted; not disarmed within {timeout:.0f} s"
            self._warn(self._handback)
            return
        self._event(self._attitude_t, "on the ground, disarmed")
        self._handback = f"land: {name} accepted; on the ground and disarmed {took:.1f} s later"

    def _ask_modes(self, modes: tuple[int, ...]) -> tuple[str | None, list[str]]:
        """DO_SET_MODE of each mode in turn until one is accepted: (its name, the refusals before it); (None, the
        refusals) when none was; ("", ...) when the autopilot must be left alone (``_handback`` set)."""
        tried: list[str] = []
        for mode in modes:
            name = codec.mode_name(self.autopilot, mode)
            params = codec.set_mode_params(self.autopilot, mode)
            result = self._command(
                codec.MAV_CMD_DO_SET_MODE, params, attempts=2, quiet=True, unless=lambda: self._left_alone() is not None
            )
            left_alone = self._left_alone()
            if left_alone is not None:  # e.g. the retry of a hand-back begun in a reboot's silence
                self._handback = left_alone
                return "", tried
            if result == codec.MAV_RESULT_ACCEPTED:
                return name, tried
            tried.append(f"{name}: {self._refusal(result)}")
        return None, tried

    def _left_alone(self) -> str | None:
        """Why the hand-back must leave the autopilot's mode alone, or None: a reboot was seen (``time_boot_ms``
        went back), or its HEARTBEAT shows it disarmed after it flew armed (an ArduPilot reboot streams no
        ATTITUDE to see it by; or it landed)."""
        if self._reboot_seen:
            return REBOOTED_HANDBACK
        if self._armed_in_flight and not self._armed:
            return DISARMED_HANDBACK
        return None
