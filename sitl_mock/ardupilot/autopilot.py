"""ArduCopter 4.5's rules for a GUIDED / GUIDED_NOGPS client, and its controllers.

- SET_ATTITUDE_TARGET (GCS_Mavlink.cpp ``handle_message`` case 82) is obeyed only in a guided mode; with
  THROTTLE_IGNORE it is dropped; an ignored rate axis is 0; an attitude that is not a unit quaternion (1e-3) is
  dropped; ATTITUDE_IGNORE sets the attitude to zero, which ``angle_control_run`` reads as "rates only".
- Thrust is thrust, clipped to [-1, 1], if GUID_OPTIONS has bit 3 (8, ``SetAttitudeTarget_ThrustAsThrust``), else
  a climb rate: 0.5 hold, up to WPNAV_SPEED_UP above and WPNAV_SPEED_DN below (the mock has no vertical model: a
  climb-rate controller holds the hover thrust).
- ``ModeGuided::angle_control_run``: with no setpoint for GUID_TIMEOUT the attitude becomes level at the attitude
  target's yaw, the rates zero, the climb rate zero (thrust no longer used); entering a guided mode
  (``angle_control_start``) starts from the same level hold. Rates only go to
  ``input_rate_bf_roll_pitch_yaw``, an attitude to ``input_quaternion``.
- Outside the guided modes the mock holds the attitude target level, yaw held, at hover thrust (the angle modes'
  stick-centred behaviour, without RC).
- Controllers: ``sitl_mock.ardupilot.attitude_control`` (AC_AttitudeControl) and ``rate_control`` (its PIDs).
"""

from __future__ import annotations

import numpy as np

from funnelpilot.types import VehicleState
from sitl_mock.airframe import FRAMES
from sitl_mock.ardupilot.attitude_control import AttitudeControl
from sitl_mock.ardupilot.modes import (
    AP_GUIDED_MODES,
    AP_STABILIZE,
    ARDUPILOT_MODES,
    ardupilot_mode_flags,
    ardupilot_mode_name,
)
from sitl_mock.ardupilot.motors import boosted_throttle, mix
from sitl_mock.ardupilot.params import ardupilot_params
from sitl_mock.autopilot import Autopilot, Target
from sitl_mock.params import ParamTable
from sitl_mock.protocol import (
    FLAG_CUSTOM,
    MASK_THROTTLE_IGNORE,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
)
from sitl_mock.quaternion import from_euler
from sitl_mock.settings import ARDUPILOT, MockSettings

#: GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is thrust, not a climb rate.
GUID_OPTIONS_THRUST = 8


class ArduPilotAutopilot(Autopilot):
    flavor = ARDUPILOT
    boot_mode = AP_STABILIZE
    force_arm_magic = 2989
    default_intervals_s: dict[int, float] = {}  # ArduPilot streams nothing until asked

    def __init__(self, settings: MockSettings) -> None:
        self.params = ParamTable(ardupilot_params(settings), settings.params, ARDUPILOT)
        self.attitude_control = AttitudeControl(self.params, settings.dt_s)
        self.columns = FRAMES[settings.frame]
        self._hold_since_t: float | None = None  #: the guided timeout's level hold started here (or None)

    def mode_name(self, custom_mode: int) -> str:
        return ardupilot_mode_name(custom_mode)

    def mode_flags(self, custom_mode: int) -> int:
        return ardupilot_mode_flags(custom_mode)

    def in_offboard(self, custom_mode: int) -> bool:
        return custom_mode in AP_GUIDED_MODES

    def set_mode_command(self, vehicle, base_mode: int, main: int, sub: int) -> int:
        """DO_SET_MODE: param1 must have CUSTOM_MODE_ENABLED (else DENIED), param2 the mode number."""
        if not base_mode & FLAG_CUSTOM:
            return MAV_RESULT_DENIED
        return self.set_custom_mode(vehicle, main)

    def set_custom_mode(self, vehicle, custom_mode: int) -> int:
        if custom_mode not in ARDUPILOT_MODES:
            return MAV_RESULT_FAILED
        vehicle.switch_mode(custom_mode)
        return MAV_RESULT_ACCEPTED

    def mode_changed(self, vehicle, old: int, new: int) -> None:
        if new in AP_GUIDED_MODES:  # angle_control_start: old targets are forgotten, level hold at the target yaw
            vehicle.target = None

    def setpoint(self, vehicle, type_mask, attitude, rates, ignored, thrust) -> Target | None:
        if not self.in_offboard(vehicle.custom_mode) or type_mask & MASK_THROTTLE_IGNORE:
            return None
        if any(ignored):
            rates = np.where(ignored, 0.0, rates)
        climb = None
        if int(self.params["GUID_OPTIONS"]) & GUID_OPTIONS_THRUST:
            thrust = min(max(thrust, -1.0), 1.0)  # finite (checked by the vehicle); np.clip costs 4 us on a float
        else:
            x = min(max(thrust, 0.0), 1.0)
            speed_cm_s = self.params["WPNAV_SPEED_UP"] if x > 0.5 else self.params["WPNAV_SPEED_DN"]
            climb = (x - 0.5) * 2.0 * speed_cm_s * 0.01
            thrust = self.params["MOT_THST_HOVER"]  # no vertical model: the climb-rate loop holds hover thrust
        self._hold_since_t = None
        return Target(rates, thrust, attitude, vehicle.t_s, climb)

    def _guided_hold(self, vehicle) -> bool:
        """True when GUIDED flies its level hold: no setpoint since entering it, or none for GUID_TIMEOUT."""
        target = vehicle.target
        if target is None:
            return True
        if self._hold_since_t is None and vehicle.t_s - target.t_s > self.params["GUID_TIMEOUT"] + 1e-9:
            self._hold_since_t = vehicle.t_s
            vehicle._event(f"guided timeout (no setpoint for {self.params['GUID_TIMEOUT']:g} s) -> level, yaw held")
        return self._hold_since_t is not None

    def sense(self, gyro: tuple) -> None:
        self.attitude_control.filter_gyro(gyro)

    def sense_state(self) -> tuple | None:
        return self.attitude_control.sense_state()

    def set_sense_state(self, state: tuple) -> None:
        self.attitude_control.set_sense_state(state)

    def act(self, vehicle, state: VehicleState, dt_s: float) -> tuple:
        ac = self.attitude_control
        p = self.params
        hover = p["MOT_THST_HOVER"]
        if not self.in_offboard(vehicle.custom_mode) or self._guided_hold(vehicle):
            q_sp, rates, thrust = ac.level_at_target_yaw(), None, hover
        else:
            target = vehicle.target
            q_sp, rates, thrust = target.attitude_q, target.body_rates_rad_s, target.thrust
        body = from_euler(*state.euler_rad.tolist())  # euler_to_quaternion's arithmetic, on floats
        rpy = ac.update(body, q_sp, rates, dt_s)
        throttle = boosted_throttle(thrust, body, p["ATC_ANGLE_BOOST"] != 0.0)
        motors, ac.limited = mix(self.columns, rpy, throttle, hover, p["MOT_YAW_HEADROOM"])
        shown = ac.attitude_target_q if q_sp is not None else None
        return motors, ac.rate_demand_rad_s, thrust, shown

    def target_report(self, vehicle) -> tuple[int, list[float], list[float], float]:
        """``send_attitude_target``: type_mask 0, the attitude target q_t, its shaped rate omega_t (the target's
        frame), the thrust asked for (before the angle boost)."""
        ac = self.attitude_control
        return 0, list(ac.attitude_target), list(ac.ang_vel_target), float(vehicle.thrust)

    @property
    def hover_thrust(self) -> float:
        return self.params["MOT_THST_HOVER"]

    @property
    def reported_rates(self) -> tuple:
        """ATTITUDE's body rates: the INS-filtered gyro [rad/s]."""
        return self.attitude_control.gyro_f

    def reset(self, state: VehicleState) -> None:
        self.attitude_control.reset(state)
        self._hold_since_t = None
