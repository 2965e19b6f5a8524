"""PX4's rules for an offboard client, as Commander and the MAVLink receiver apply them, and its controllers.

- SET_ATTITUDE_TARGET is stored in any mode and flown in OFFBOARD (mavlink_receiver.cpp); OFFBOARD is refused
  (TEMPORARILY_REJECTED) unless a setpoint arrived within the last COM_OF_LOSS_T (offboardCheck.cpp
  ``data_is_recent``); in OFFBOARD with no setpoint for COM_OF_LOSS_T the vehicle switches to the mode
  COM_OBL_RC_ACT names (failsafe.cpp ``fromOffboardLossActParam``; 0, the default: POSCTL), where, as in every
  non-offboard mode, the body-rate setpoint is zero. A mode change Commander refuses is TEMPORARILY_REJECTED; one
  naming no mode it handles is ACCEPTED and changes nothing (Commander.cpp ``handle_command``).
- Ignored rate axes fly 0; THROTTLE_IGNORE keeps the last thrust; thrust is clipped to [0, 1].
- Streams at boot: the onboard MAVLink instance PX4 SITL starts on 14580 -> 14540 (``-m onboard``,
  mavlink_main.cpp ``MAVLINK_MODE_ONBOARD``): ATTITUDE 100 Hz, ATTITUDE_QUATERNION 50 Hz, ATTITUDE_TARGET 10 Hz.
- Controllers: ``sitl_mock.px4.control``.
"""

from __future__ import annotations

import numpy as np

from funnelpilot.types import VehicleState
from sitl_mock.autopilot import Autopilot, Target
from sitl_mock.params import ParamTable
from sitl_mock.protocol import (
    FLAG_CUSTOM,
    MASK_THROTTLE_IGNORE,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MSG_ATTITUDE,
    MSG_ATTITUDE_QUATERNION,
    MSG_ATTITUDE_TARGET,
)
from sitl_mock.px4.control import Px4Control
from sitl_mock.px4.modes import (
    PX4_OFFBOARD,
    PX4_OFFBOARD_LOSS_MODES,
    PX4_POSCTL,
    PX4_UNSUPPORTED_MODE,
    px4_custom_mode,
    px4_mode_flags,
    px4_mode_name,
    px4_mode_of,
    px4_requested_mode,
)
from sitl_mock.px4.params import px4_params
from sitl_mock.settings import PX4, MockSettings

_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False


class Px4Autopilot(Autopilot):
    flavor = PX4
    boot_mode = px4_custom_mode(PX4_POSCTL)
    force_arm_magic = 21196
    default_intervals_s = {MSG_ATTITUDE: 0.01, MSG_ATTITUDE_QUATERNION: 0.02, MSG_ATTITUDE_TARGET: 0.1}

    def __init__(self, settings: MockSettings) -> None:
        self.params = ParamTable(px4_params(settings.rate_limit_deg_s, settings.hover_thrust), settings.params, PX4)
        self.control_loops = Px4Control(settings, self.params)

    def mode_name(self, custom_mode: int) -> str:
        return px4_mode_name(custom_mode)

    def mode_flags(self, custom_mode: int) -> int:
        return px4_mode_flags(custom_mode)

    def in_offboard(self, custom_mode: int) -> bool:
        return (int(custom_mode) >> 16) & 0xFF == PX4_OFFBOARD  # px4_mode_of's main mode, inlined

    def set_mode_command(self, vehicle, base_mode: int, main: int, sub: int) -> int:
        """PX4's DO_SET_MODE (and SET_MODE, which PX4 turns into it), as Commander's ``handle_command`` answers it:
        a mode it refuses (OFFBOARD without a recent setpoint, an AUTO sub mode it does not handle) is
        TEMPORARILY_REJECTED; one naming no mode it handles is ACCEPTED and changes nothing."""
        custom_mode = px4_requested_mode(base_mode, main, sub)
        if custom_mode is None:
            return MAV_RESULT_ACCEPTED
        if custom_mode == PX4_UNSUPPORTED_MODE:
            return MAV_RESULT_TEMPORARILY_REJECTED
        if px4_mode_of(custom_mode)[0] == PX4_OFFBOARD and not self._setpoint_fresh(vehicle):
            return MAV_RESULT_TEMPORARILY_REJECTED
        vehicle.switch_mode(custom_mode)
        return MAV_RESULT_ACCEPTED

    def set_custom_mode(self, vehicle, custom_mode: int) -> int:
        main, sub = px4_mode_of(custom_mode)
        return self.set_mode_command(vehicle, FLAG_CUSTOM, main, sub)

    def _setpoint_fresh(self, vehicle) -> bool:
        """PX4 offers OFFBOARD only while the offboard signal is recent: a setpoint within COM_OF_LOSS_T
        (offboardCheck.cpp ``data_is_recent``)."""
        last = vehicle.last_setpoint_t
        return last is not None and vehicle.t_s - last <= self.params["COM_OF_LOSS_T"] + 1e-9

    def setpoint(self, vehicle, type_mask, attitude, rates, ignored, thrust) -> Target:
        if any(ignored):
            rates = np.where(ignored, 0.0, rates)
        keep = vehicle.target.thrust if vehicle.target is not None else self.params["MPC_THR_HOVER"]
        thrust = keep if type_mask & MASK_THROTTLE_IGNORE else min(max(thrust, 0.0), 1.0)
        return Target(rates, thrust, attitude, vehicle.t_s)

    def failsafes(self, vehicle) -> None:
        if self.in_offboard(vehicle.custom_mode):
            loss_s = self.params["COM_OF_LOSS_T"]
            last = vehicle.last_setpoint_t
            if last is None or vehicle.t_s - last > loss_s + 1e-9:
                action = int(self.params["COM_OBL_RC_ACT"])
                custom_mode = px4_custom_mode(*PX4_OFFBOARD_LOSS_MODES[action])
                name = px4_mode_name(custom_mode)
                vehicle._event(f"offboard lost (no setpoint for {loss_s:g} s) -> {name} (COM_OBL_RC_ACT {action})")
                vehicle.custom_mode = custom_mode

    def control(self, vehicle, state: VehicleState, dt_s: float) -> tuple:
        target = vehicle.target
        if target is None or not self.in_offboard(vehicle.custom_mode):
            rates, q_sp, thrust = _ZERO3, None, self.params["MPC_THR_HOVER"]
        else:
            rates, q_sp, thrust = target.body_rates_rad_s, target.attitude_q, target.thrust
        command, rate_sp = self.control_loops.update(state, rates, q_sp, dt_s)
        return command, rate_sp, thrust, q_sp

    def prepare(self, state: VehicleState, dt_s: float) -> None:
        self.control_loops.prepare(state, dt_s)

    def reset(self, state: VehicleState) -> None:
        self.control_loops.reset()
