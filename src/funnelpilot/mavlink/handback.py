"""The hand-back room: what the client leaves the autopilot in when it stops commanding.

``on_exit: hold``: a mode that holds the vehicle without RC sticks where it has a position estimate, LAND where it
has none (``phases.handback_modes``); ``zero-rates``: a few zero-rate, hover-thrust setpoints, then silence (the
autopilot's offboard-loss failsafe). Nothing is switched when the pilot took over (``mode-left``), or when the
autopilot rebooted or disarmed (its mode is not the client's).
"""

from __future__ import annotations

import time

from funnelpilot.mavlink import codec
from funnelpilot.mavlink.flight import ClientError, StopReason
from funnelpilot.mavlink.session import Session, _Phase, _Stop

#: The hand-back after a reboot was seen: the client does not switch the mode of a rebooted autopilot.
REBOOTED_HANDBACK = "none (the autopilot rebooted: it is in its boot mode, not the one the client asked for)"
#: The hand-back when the HEARTBEAT shows the vehicle disarmed after it flew armed.
DISARMED_HANDBACK = "none (the vehicle is disarmed: rebooted or landed; its mode is left as it is)"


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
