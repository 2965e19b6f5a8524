"""One engagement's control, pure: ATTITUDE's time and state in, the SET_ATTITUDE_TARGET's body rates and thrust
out. It holds what an engagement flies: the law, the reference (its time since engagement, its yaw offset, looked
up one period ahead), the autopilot interface's mapping (docs/derivation.md sections 6-7) and the vertical
channel (``height.HeightChannel``, section 8). No socket, no clock: the client's loop calls it and sends.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from funnelpilot.control.interface import InterfaceMapping
from funnelpilot.control.rate_mapping import thrust_setpoint
from funnelpilot.mavlink.height import HeightChannel
from funnelpilot.types import Reference, VehicleState


def heading_offset(reference_fn: Callable[[float], Reference], heading_rad: float, flown_s: float) -> float:
    """The yaw [rad] added to the reference (``relative_yaw``): the heading at engagement, so that the reference
    yaw starts there; re-engaging after a reboot at ``flown_s``, the heading less the reference yaw's change since
    the start, so that the reference goes on from the present heading as it began (not counting the yaw it has
    turned twice)."""
    if flown_s <= 0.0:
        return heading_rad
    turned = reference_fn(flown_s).euler_rad[2] - reference_fn(0.0).euler_rad[2]
    return heading_rad - float(turned)


class EngagedStep:
    """The control of one engagement. ``t0_s``: the autopilot time [s] its reference time starts from; ``yaw0_rad``:
    the reference's yaw offset; ``hover_thrust`` and ``tilt_compensation``: the neutral thrust of the vertical
    channel where the height law does not fly."""

    def __init__(
        self,
        law: Any,
        reference_fn: Callable[[float], Reference],
        mapping: InterfaceMapping,
        height: HeightChannel,
        t0_s: float,
        yaw0_rad: float,
        hover_thrust: float,
        tilt_compensation: bool,
    ) -> None:
        self.law, self.reference_fn, self.mapping, self.height = law, reference_fn, mapping, height
        self.t0_s, self.yaw0_rad = float(t0_s), float(yaw0_rad)
        self.hover_thrust, self.tilt_compensation = float(hover_thrust), bool(tilt_compensation)
        self.u_estimator = np.zeros(3)  #: the u of (M4) the USDE holds after the last command [rad/s^2]
        self._ahead: tuple[float, Reference] | None = None  #: (t since engagement [s], reference) looked ahead
        self._sent: tuple[Any, float] = (np.zeros(3), 0.0)  #: (u applied, period [s]) of the last setpoint

    def reference(self, t_rel: float) -> Reference:
        """r at ``t_rel`` [s] since engagement, its yaw offset added."""
        ref = self.reference_fn(t_rel)
        if self.yaw0_rad == 0.0:
            return ref
        euler = np.asarray(ref.euler_rad, dtype=float) + np.array([0.0, 0.0, self.yaw0_rad])
        if type(ref) is Reference:
            return Reference(euler, ref.euler_rates_rad_s, ref.euler_accel_rad_s2)
        return replace(ref, euler_rad=euler)

    def start(self, t_s: float, state: VehicleState) -> None:
        """``law.reset`` at the engagement's first ATTITUDE (the funnel and the USDE start there)."""
        self.law.reset(t_s, state, self.reference(t_s - self.t0_s))

    def look_ahead(self, t_rel: float) -> None:
        """Evaluate the reference at ``t_rel`` [s] (the next ATTITUDE expected) while the autopilot computes;
        ``command`` uses it if that ATTITUDE comes, and evaluates afresh otherwise."""
        self._ahead = (t_rel, self.reference(t_rel))

    def forget_ahead(self) -> None:
        self._ahead = None

    def neutral_thrust(self, state: VehicleState | None) -> float:
        """The thrust sent where nothing computes one: ``hover_thrust``, tilt compensated as configured."""
        if state is None:
            return self.hover_thrust
        return thrust_setpoint(state.euler_rad, self.hover_thrust, self.tilt_compensation)

    def command(self, t_s: float, state: VehicleState, period_s: float) -> tuple[Reference, Any, Any, float]:
        """The law's step and its setpoint: (reference, omega_sp [rad/s], u applied [rad/s^2], thrust [0..1]).
        The law's exceptions go through."""
        t_rel = t_s - self.t0_s
        ahead, self._ahead = self._ahead, None
        ref = ahead[1] if ahead is not None and ahead[0] == t_rel else self.reference(t_rel)
        command = self.law.step(t_s, state, ref)
        omega_sp, u_applied = self.mapping.setpoint_values(  # floats where it made floats; (M4) after the send
            state.euler_rad, state.body_rates_rad_s, command.euler_accel_rad_s2, period_s
        )
        self._sent = (u_applied, period_s)
        return ref, omega_sp, u_applied, self.thrust(t_s, state)

    def thrust(self, t_s: float, state: VehicleState) -> float:
        """The vertical channel's thrust for this attitude (its neutral one where the height law does not fly)."""
        roll, pitch = float(state.euler_rad[0]), float(state.euler_rad[1])
        return self.height.thrust(t_s, math.cos(roll), math.cos(pitch), self.neutral_thrust(state))

    def hold_input(self) -> None:
        """After the command went out: feed the law's USDE the u the setpoint realises through the autopilot's lags
        (M2, M4; the lags advanced once per setpoint, in order); baselines have no USDE."""
        self.u_estimator = self.mapping.lagged(*self._sent)
        hold_input = getattr(self.law, "hold_input", None)
        if hold_input is not None:
            hold_input(self.u_estimator)
