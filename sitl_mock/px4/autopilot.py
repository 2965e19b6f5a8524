"""PX4's rules for an offboard client, as Commander and the MAVLink receiver apply them, and its controllers.

- SET_ATTITUDE_TARGET counts as the offboard signal in any mode, and is flown only if it arrived in OFFBOARD
  (mavlink_receiver.cpp publishes the setpoints only while nav_state is OFFBOARD: spec 1.1, 1.4); right after
  the switch the rate loop holds the previous mode's setpoint (zero rates at MPC_THR_HOVER) until the first
  setpoint sent in OFFBOARD. OFFBOARD is refused
  (TEMPORARILY_REJECTED) unless a setpoint arrived within the last COM_OF_LOSS_T (offboardCheck.cpp
  ``data_is_recent``); in OFFBOARD with no setpoint for COM_OF_LOSS_T the vehicle switches to the mode
  COM_OBL_RC_ACT names (failsafe.cpp ``fromOffboardLossActParam``; 0, the default: POSCTL), where, as in every
  non-offboard mode, the body-rate setpoint is zero. A mode change Commander refuses is TEMPORARILY_REJECTED; one
  naming no mode it handles is ACCEPTED and changes nothing (Commander.cpp ``handle_command``).
- Rates are a rate setpoint only with the roll and pitch rates given; an ignored yaw rate becomes the filtered
  yaw rate of the tick the setpoint arrives, held until the next one (MulticopterRateControl.cpp, spec 1.4);
  THROTTLE_IGNORE commands zero thrust; thrust is clipped to [0, 1].
- Streams at boot: the onboard MAVLink instance PX4 SITL starts on 14580 -> 14540 (``-m onboard``,
  mavlink_main.cpp ``MAVLINK_MODE_ONBOARD``): ATTITUDE 100 Hz, ATTITUDE_QUATERNION 50 Hz, ATTITUDE_TARGET 10 Hz.
- Controllers: ``sitl_mock.px4.control``.
"""

from __future__ import annotations

import math

import numpy as np

from funnelpilot.types import VehicleState
from funnelpilot.vehicle.kinematics import euler_to_quaternion
from sitl_mock.airframe import FRAMES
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

_ZERO_RATES = (0.0, 0.0, 0.0)


class Px4Autopilot(Autopilot):
    flavor = PX4
    boot_mode = px4_custom_mode(PX4_POSCTL)
    force_arm_magic = 21196
    default_intervals_s = {MSG_ATTITUDE: 0.01, MSG_ATTITUDE_QUATERNION: 0.02, MSG_ATTITUDE_TARGET: 0.1}

    def __init__(self, settings: MockSettings) -> None:
        self.params = ParamTable(px4_params(settings), settings.params, PX4)
        self.control_loops = Px4Control(self.params, settings.dt_s, FRAMES[settings.frame])
        self._last_seen_t = -math.inf  #: arrival time of the last setpoint the controllers saw [s]
        self._flown: Target | None = None  #: the last setpoint that arrived in OFFBOARD (what the controllers see)
        self._yaw_hold = 0.0  #: an ignored yaw rate's setpoint: the filtered yaw rate when its setpoint arrived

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

    def setpoint(self, vehicle, type_mask, attitude, rates, ignored, thrust) -> Target | None:
        """``handle_message_set_attitude_target``: an attitude (bit 7 clear) and/or body rates (bits 0 and 1 clear;
        an ignored yaw rate is NaN) count as the offboard signal, and are flown if they arrived in OFFBOARD; a
        message with neither does nothing. THROTTLE_IGNORE commands zero thrust (``fill_thrust`` is not
        called); thrust is clipped to [0, 1]."""
        body_rates = not (ignored[0] or ignored[1])
        if attitude is None and not body_rates:
            return None
        if ignored[2]:
            rates = np.array((rates[0], rates[1], math.nan))
        thrust = 0.0 if type_mask & MASK_THROTTLE_IGNORE else min(max(thrust, 0.0), 1.0)
        target = Target(rates, thrust, attitude, vehicle.t_s, None, body_rates)
        if self.in_offboard(vehicle.custom_mode):  # published only in OFFBOARD (spec 1.1); else only the signal
            self._flown = target
        return target

    def mode_changed(self, vehicle, old: int, new: int) -> None:
        """Entering OFFBOARD: what arrived before is not flown; the rate loop holds the previous mode's setpoint
        until the first setpoint sent in OFFBOARD (spec 1.4)."""
        if self.in_offboard(new) and not self.in_offboard(old):
            self._flown = None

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

    def sense(self, gyro: tuple) -> None:
        self.control_loops.filter_gyro(gyro)

    def sense_state(self) -> tuple | None:
        return self.control_loops.sense_state()

    def set_sense_state(self, state: tuple) -> None:
        self.control_loops.set_sense_state(state)

    def act(self, vehicle, state: VehicleState, dt_s: float) -> tuple:
        """The rate setpoint of the tick: outside OFFBOARD (or before a setpoint sent in OFFBOARD) zero rates at
        MPC_THR_HOVER; body rates as sent (an ignored yaw rate: the filtered yaw rate of the tick the setpoint
        arrived, held); an attitude through ``attitude_rates``, unless body rates came with it and a message
        arrived since the last tick (both publish the rate setpoint: the receiver's is the newer; so PX4 v1.17
        SITL flies it, ``tests/test_mock_px4.py``)."""
        loops = self.control_loops
        w = loops.rate_f  # the gyro filtered by ``sense`` this tick
        target = self._flown
        q_sp = None
        if target is None or not self.in_offboard(vehicle.custom_mode):
            rate_sp, thrust = _ZERO_RATES, self.params["MPC_THR_HOVER"]
        else:
            fresh = target.t_s > self._last_seen_t
            self._last_seen_t = target.t_s
            rate_sp, thrust, q_sp = tuple(target.body_rates_rad_s.tolist()), target.thrust, target.attitude_q
            if q_sp is not None and not (target.body_rates_set and fresh):
                q = tuple(euler_to_quaternion(state.euler_rad).tolist())
                rate_sp = loops.attitude_rates(q, tuple(q_sp.tolist()), rate_sp[2])  # yaw rate: NaN if ignored
            elif rate_sp[2] != rate_sp[2]:  # yaw ignored: the rate of the arrival tick, held (spec 1.4)
                if fresh:
                    self._yaw_hold = w[2]
                rate_sp = (rate_sp[0], rate_sp[1], self._yaw_hold)
        motors = loops.rates_to_motors(rate_sp, thrust)
        return motors, np.array(loops.rate_sp), thrust, q_sp

    @property
    def hover_thrust(self) -> float:
        return self.params["MPC_THR_HOVER"]

    @property
    def reported_rates(self) -> tuple:
        """ATTITUDE's body rates: ``vehicle_angular_velocity``, the filtered gyro [rad/s]."""
        return self.control_loops.rate_f

    def reset(self, state: VehicleState) -> None:
        self.control_loops.reset()
        self._last_seen_t = -math.inf
