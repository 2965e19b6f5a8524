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
- With a plant that can move (not the rig): the motors' arming delay and spool states (``spool``), the land
  detector (``land_detector``: land_complete, EXTENDED_SYS_STATE), the modes above the attitude controller
  (``flight_modes``: GUIDED's take-off and hold, BRAKE, LOITER, POSHOLD, ALT_HOLD, LAND, STABILIZE with the SITL's
  RC at its defaults), GUIDED_NOGPS's ground rules, the hover learning (MOT_HOVER_LEARN), the auto-disarm
  (DISARM_DELAY on the ground, at once when LAND lands), the arming checks (``AP_Arming_Copter``: a mode that does
  not allow arming, "Arm: <MODE> mode not armable"; a mode that needs a position without one, "Arm: Need Position
  Estimate"; FAILED) and the position modes refused without a position estimate ("Mode change to <MODE> failed:
  requires position", FAILED). The rig keeps today's rules: every mode holds level at hover thrust.
"""

from __future__ import annotations

import math

import numpy as np

from funnelpilot.types import VehicleState
from sitl_mock.airframe import FRAMES
from sitl_mock.ardupilot import spool as sp
from sitl_mock.ardupilot.attitude_control import AttitudeControl
from sitl_mock.ardupilot.flight_modes import (
    AP_LAND,
    MANUAL_THROTTLE,
    SIMULATED,
    Demand,
    FlightModes,
    Nav,
    allows_arming,
    has_user_takeoff,
    requires_position,
)
from sitl_mock.ardupilot.land_detector import LandDetector, LandInputs
from sitl_mock.ardupilot.modes import (
    AP_GUIDED_MODES,
    AP_STABILIZE,
    ARDUPILOT_MODES,
    ardupilot_mode_flags,
    ardupilot_mode_name,
)
from sitl_mock.ardupilot.motors import boosted_throttle, mix
from sitl_mock.ardupilot.params import ardupilot_params
from sitl_mock.ardupilot.spool import Spool, SpoolParams
from sitl_mock.autopilot import Autopilot, Target
from sitl_mock.filters import lowpass_alpha
from sitl_mock.params import ParamTable
from sitl_mock.protocol import (
    FLAG_CUSTOM,
    MASK_THROTTLE_IGNORE,
    MAV_CMD_NAV_TAKEOFF,
    MAV_LANDED_STATE_IN_AIR,
    MAV_LANDED_STATE_LANDING,
    MAV_LANDED_STATE_ON_GROUND,
    MAV_LANDED_STATE_TAKEOFF,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_VTOL_STATE_MC,
    MSG_ALTITUDE,
    MSG_ATTITUDE,
    MSG_GLOBAL_POSITION_INT,
    MSG_LOCAL_POSITION_NED,
    MSG_VFR_HUD,
    SEVERITY_CRITICAL,
    SEVERITY_INFO,
    SEVERITY_WARNING,
)
from sitl_mock.quaternion import from_euler, yaw_of
from sitl_mock.settings import ARDUPILOT, MockSettings

#: GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is thrust, not a climb rate.
GUID_OPTIONS_THRUST = 8


class ArduPilotAutopilot(Autopilot):
    flavor = ARDUPILOT
    boot_mode = AP_STABILIZE
    force_arm_magic = 2989
    vtol_state = MAV_VTOL_STATE_MC  #: GCS_MAVLINK_Copter::vtol_state

    def __init__(self, settings: MockSettings) -> None:
        self.params = ParamTable(ardupilot_params(settings), settings.params, ARDUPILOT)
        self.attitude_control = AttitudeControl(self.params, settings.dt_s)
        self.columns = FRAMES[settings.frame]
        self._hold_since_t: float | None = None  #: the guided timeout's level hold started here (or None)
        self.dt_s = settings.dt_s
        self.modes = FlightModes(self.params, settings.dt_s)
        self.land = LandDetector(settings.dt_s)
        self.spool = Spool()
        self.throttle_in = 0.0  #: the last throttle asked of the attitude controller (``get_throttle_in``)
        self.throttle_f = 0.0  #: the motors' filtered throttle (``get_throttle``, after the angle boost)
        self.limits = (True, True)  #: the motors' (throttle_lower, throttle_upper) of the last output
        self._use_thrust = False  #: GUIDED_NOGPS flew thrust in the last loop
        self._disarm_since: float | None = None  #: ``auto_disarm_begin``

    @property
    def default_intervals_s(self) -> dict[int, float]:
        """The streams at boot: the SR0_* groups of the client's link (SITL's SERIAL0; 0, nothing, by default)."""
        out: dict[int, float] = {}
        for name, ids in (
            ("SR0_EXTRA1", (MSG_ATTITUDE,)),
            ("SR0_POSITION", (MSG_GLOBAL_POSITION_INT, MSG_LOCAL_POSITION_NED)),
            ("SR0_EXTRA2", (MSG_VFR_HUD,)),
        ):
            rate = self.params[name]
            if rate > 0:
                out.update({i: min(1.0 / rate, 60.0) for i in ids})
        return out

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
        """``Copter::set_mode``: an unknown mode FAILED; armed, a mode needing a position refused without one."""
        if custom_mode not in ARDUPILOT_MODES:
            return MAV_RESULT_FAILED
        if vehicle.armed and requires_position(custom_mode) and not vehicle.position_valid:
            name = ardupilot_mode_name(custom_mode)
            vehicle.statustext(SEVERITY_WARNING, f"Mode change to {name} failed: requires position")
            return MAV_RESULT_FAILED
        vehicle.switch_mode(custom_mode)
        return MAV_RESULT_ACCEPTED

    def mode_changed(self, vehicle, old: int, new: int) -> None:
        if new in AP_GUIDED_MODES:  # angle_control_start: old targets are forgotten, level hold at the target yaw
            vehicle.target = None
        if not vehicle.on_rig:  # the new mode's init
            yaw = yaw_of(tuple(self.attitude_control.attitude_target))
            self.modes.mode_started(new, self._nav(vehicle), self.throttle_in, self.params["MOT_THST_HOVER"], yaw)

    def _nav(self, vehicle) -> Nav:
        tr = vehicle.translation
        nav = vehicle.navigation
        return Nav(nav.position_ned_m, nav.velocity_ned_m_s, tr.accel_ned_m_s2, nav.valid)

    def command(self, vehicle, command_id: int, params: tuple) -> int | None:
        """MAV_CMD_NAV_TAKEOFF (``handle_MAV_CMD_NAV_TAKEOFF``, ``Mode::do_user_takeoff``): param7 the height
        above home [m]; FAILED unless armed, landed, in a mode with a user take-off (GUIDED) and above the current
        height."""
        if command_id != MAV_CMD_NAV_TAKEOFF:
            return None
        height = float(params[6])
        if vehicle.on_rig:
            return MAV_RESULT_FAILED  # the rig is never landed
        nav = self._nav(vehicle)
        ok = vehicle.armed and self.land.land_complete and has_user_takeoff(vehicle.custom_mode)
        if not ok or not math.isfinite(height) or height <= -nav.pos[2]:
            return MAV_RESULT_FAILED
        vehicle.target = None  # GUIDED leaves its angle sub-mode
        self.modes.start_takeoff(height, nav, self.throttle_in, self.params["MOT_THST_HOVER"])
        return MAV_RESULT_ACCEPTED

    def arming_refusal(self, vehicle):
        """``AP_Arming_Copter::mandatory_checks``: the mode must allow arming, a position mode needs a position."""
        mode = vehicle.custom_mode
        name = ardupilot_mode_name(mode)
        if not allows_arming(mode):
            return MAV_RESULT_FAILED, [(SEVERITY_CRITICAL, f"Arm: {name} mode not armable")]
        if requires_position(mode) and not vehicle.position_valid:
            return MAV_RESULT_FAILED, [(SEVERITY_CRITICAL, "Arm: Need Position Estimate")]
        return None

    def disarm_refusal(self, vehicle, param2: float):
        """``AP_Arming_Copter::disarm`` from a ground station: not unless land_complete, or forced (param2 21196):
        FAILED, without a STATUSTEXT. Not on the rig (it is held, never flying)."""
        if vehicle.on_rig or param2 == 21196.0 or self.land.land_complete:
            return None
        return MAV_RESULT_FAILED, []

    def armed_changed(self, vehicle, armed: bool, in_air: bool) -> None:
        """Arming ("Arming motors", and the SITL's ARMING_CHECK 0 warning): the arming delay and the spool from
        SHUT_DOWN (in the air, or on the rig: THROTTLE_UNLIMITED at once); disarming ("Disarming motors")."""
        self._disarm_since = None
        self.modes.auto_armed = False
        self.modes.takeoff_running = False
        self.limits = (True, True)
        if armed:
            if not vehicle.on_rig:
                vehicle.statustext(SEVERITY_WARNING, "Warning: Arming Checks Disabled")
                vehicle.statustext(SEVERITY_INFO, "Arming motors")
            flying = in_air or vehicle.on_rig
            self.spool.arm(vehicle.t_s, in_air=flying)
            self.land = LandDetector(self.dt_s)
            self.land.set_land_complete(not flying)
            self.modes.auto_armed = flying
            hover = self.params["MOT_THST_HOVER"]
            self.throttle_in = self.throttle_f = hover if flying else 0.0
            if not vehicle.on_rig:
                yaw = float(vehicle.state.euler_rad[2])
                self.modes.mode_started(vehicle.custom_mode, self._nav(vehicle), self.throttle_in, hover, yaw)
        else:
            if self.spool.arm_t_s is not None and not vehicle.on_rig:
                vehicle.statustext(SEVERITY_INFO, "Disarming motors")
            self.spool.disarm()
            self.land.set_land_complete(True)
            self.throttle_in = self.throttle_f = 0.0

    def landed_state(self, vehicle) -> int:
        """``GCS_MAVLINK_Copter::landed_state``: ON_GROUND while land_complete, LANDING in LAND, TAKEOFF while
        GUIDED takes off, else IN_AIR (the rig: in the air)."""
        if vehicle.on_rig:
            return super().landed_state(vehicle)
        if self.land.land_complete:
            return MAV_LANDED_STATE_ON_GROUND
        if vehicle.custom_mode == AP_LAND:
            return MAV_LANDED_STATE_LANDING
        if self.modes.taking_off:
            return MAV_LANDED_STATE_TAKEOFF
        return MAV_LANDED_STATE_IN_AIR

    def interval_refusal(self, vehicle, msg_id: int) -> int | None:
        """``set_message_interval``: a message without an ap_message (ALTITUDE) is DENIED, with a STATUSTEXT."""
        if msg_id == MSG_ALTITUDE:
            vehicle.statustext(SEVERITY_INFO, f"No ap_message for mavlink id ({msg_id})")
            return MAV_RESULT_DENIED
        return None

    def hud_throttle(self, vehicle) -> float:
        """VFR_HUD's throttle: ``motors->get_throttle()``."""
        return self.throttle_f if vehicle.armed else 0.0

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

    def failsafes(self, vehicle) -> None:
        """``auto_disarm_check``: armed on the ground with the motors at most at ground idle and the throttle
        stick at zero (the SITL's) for DISARM_DELAY."""
        if vehicle.on_rig or not vehicle.armed:
            return
        if vehicle.custom_mode == AP_LAND and self.land.land_complete and self.spool.state == sp.GROUND_IDLE:
            vehicle.disarm("LAND landed")  # ModeLand::gps_run: landed at ground idle
            return
        delay = self.params["DISARM_DELAY"]
        t = vehicle.t_s
        idle = self.spool.state in (sp.SHUT_DOWN, sp.GROUND_IDLE)
        if delay <= 0 or not idle or not self.land.land_complete:
            self._disarm_since = t
            return
        if self._disarm_since is None:
            self._disarm_since = t
        if t - self._disarm_since >= delay - 1e-9:
            vehicle.disarm(f"DISARM_DELAY {delay:g} s on the ground")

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
        if not vehicle.on_rig:
            return self._vehicle_control(vehicle, state, dt_s)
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

    # ------------------------------------------------------------------ the whole vehicle

    def _angle_demand(self, vehicle, nav: Nav, hover: float) -> Demand:
        """``ModeGuided::angle_control_run`` with the ground: GUIDED_NOGPS, and GUIDED once a setpoint came."""
        ac = self.attitude_control
        p = self.params
        target = vehicle.target
        if target is None or self._guided_hold(vehicle):
            q_sp, rates, use_thrust, thrust, climb = ac.level_at_target_yaw(), None, False, 0.0, 0.0
        else:
            q_sp, rates = target.attitude_q, target.body_rates_rad_s
            use_thrust = target.climb_rate_m_s is None
            thrust = target.thrust if use_thrust else 0.0
            climb = 0.0 if use_thrust else target.climb_rate_m_s
        modes = self.modes
        if self._use_thrust and not use_thrust:  # the thrust's timeout: the z controller takes over
            modes.z.init(-nav.pos[2], -nav.vel[2], -nav.accel[2], self.throttle_in, hover)
        self._use_thrust = use_thrust
        positive = (thrust if use_thrust else climb) > 0.0
        if vehicle.armed and positive:
            modes.auto_armed = True
        landed = self.land.land_complete
        if not vehicle.armed or not modes.auto_armed or (landed and not positive):
            return modes.ground(nav, self.throttle_in, hover)
        if landed and not use_thrust and climb > 0.0:  # landed, a climb asked: spool up, then take off
            modes.z.relax(-nav.pos[2], -nav.vel[2], -nav.accel[2], self.throttle_in, hover, 0.0)
            if self.spool.state == sp.THROTTLE_UNLIMITED:
                self.land.clear()
                modes.z.init(-nav.pos[2], -nav.vel[2], -nav.accel[2], self.throttle_in, hover)
            return Demand(from_euler(0.0, 0.0, yaw_of(tuple(ac.attitude_target))), None, 0.0, 0.0,
                          sp.THROTTLE_UNLIMITED, True)  # fmt: skip
        if use_thrust:
            return Demand(q_sp, rates, thrust, p["PILOT_THR_FILT"], sp.THROTTLE_UNLIMITED, False)
        modes.z.input_vel_accel(climb)
        throttle = modes.z.update(-nav.pos[2], -nav.vel[2], -nav.accel[2], hover, *self.limits)
        return Demand(q_sp, rates, throttle, 2.0, sp.THROTTLE_UNLIMITED, False)

    def _vehicle_control(self, vehicle, state: VehicleState, dt_s: float) -> tuple:
        """One loop with an outside plant: the mode's demand, the spool, the attitude controller, the mixer, the
        land detector, the hover learning."""
        ac = self.attitude_control
        p = self.params
        hover = p["MOT_THST_HOVER"]
        mode = vehicle.custom_mode
        nav = self._nav(vehicle)
        body = from_euler(*state.euler_rad.tolist())
        modes = self.modes
        modes.land_maybe = self.land.land_complete_maybe
        guided_angle = mode in AP_GUIDED_MODES and (mode != 4 or vehicle.target is not None)
        if guided_angle:
            demand = self._angle_demand(vehicle, nav, hover)
        elif mode in SIMULATED:
            demand = modes.run(mode, nav, vehicle.armed, self.land.land_complete, self.throttle_in, hover, self.limits,
                               self.spool.state)  # fmt: skip
            if modes.liftoff:
                modes.liftoff = False
                self.land.clear()
        else:  # not simulated: level at the target's yaw, hover thrust
            demand = Demand(ac.level_at_target_yaw(), None, hover, 0.0, sp.THROTTLE_UNLIMITED, False)
        self.throttle_in = demand.throttle
        self.spool.params = SpoolParams(p["MOT_SPOOL_TIME"], p["MOT_SPIN_ARM"], p["MOT_SPIN_MIN"], p["MOT_THST_EXPO"])
        self.spool.desired = demand.spool
        spool = self.spool.update(vehicle.t_s, dt_s, self.throttle_f)
        boosted = boosted_throttle(self.throttle_in, body, p["ATC_ANGLE_BOOST"] != 0.0)
        self.throttle_f += lowpass_alpha(dt_s, demand.cutoff_hz) * (boosted - self.throttle_f)
        self.throttle_f = min(max(self.throttle_f, 0.0), 1.0)  # update_throttle_filter: reset to its range
        idle = spool in (sp.SHUT_DOWN, sp.GROUND_IDLE)
        if demand.relaxed or idle:
            self._relax(state, dt_s)
            rpy = (0.0, 0.0, 0.0)
        else:
            rpy = ac.update(body, demand.q_sp, demand.rates, dt_s)
        ceiling = self.spool.throttle_thrust_max
        throttle = min(self.throttle_f, ceiling)
        if idle:
            u = self.spool.idle_thrust()
            motors, ac.limited = (u, u, u, u), (True, True, True)
            self.limits = (True, True)
        else:
            motors, ac.limited = mix(self.columns, rpy, throttle, hover, p["MOT_YAW_HEADROOM"])
            self.limits = (throttle <= 0.0, self.throttle_f >= ceiling)
        tr = vehicle.translation
        tilt = 2.0 * math.asin(min(1.0, math.hypot(ac.attitude_target[1], ac.attitude_target[2])))
        result = self.land.update(
            LandInputs(
                vehicle.armed, self.throttle_f, throttle, hover, spool == sp.THROTTLE_UNLIMITED,
                modes.taking_off and not guided_angle, self.limits[0], tr.accel_ned_m_s2, -tr.velocity_ned_m_s[2],
                mode in MANUAL_THROTTLE, True, tilt > math.radians(15.0), ac.thrust_error_angle,
                modes.z.vel_desired < 0.0, mode == AP_LAND,
            )
        )  # fmt: skip
        if result.internal_error:
            vehicle.statustext(SEVERITY_CRITICAL, f"Internal Errors 0x{result.internal_error:x}")
        self._learn_hover(vehicle, mode, tr, state)
        shown = ac.attitude_target_q
        return motors, ac.rate_demand_rad_s, self.throttle_in, shown

    def _relax(self, state: VehicleState, dt_s: float) -> None:
        """Landed or idle (``make_safe_ground_handling``): the attitude target is the vehicle's attitude at zero
        rate, the rate integrators relax towards 0 (AC_ATTITUDE_RATE_RELAX_TC 0.16 s)."""
        ac = self.attitude_control
        ac.attitude_target = from_euler(*state.euler_rad.tolist())
        ac.ang_vel_target = (0.0, 0.0, 0.0)
        ac.rate_demand = tuple(state.body_rates_rad_s.tolist())
        ac._desired = ac._desired_from = None
        decay = dt_s / (dt_s + 0.16)
        for pid in ac.rate.pids:
            pid.integrator -= pid.integrator * decay
            pid.reset_pending = True

    def _learn_hover(self, vehicle, mode: int, tr, state: VehicleState) -> None:
        """``Copter::update_throttle_hover`` (MOT_HOVER_LEARN): flying level and steady, not climbing by command,
        MOT_THST_HOVER follows the throttle with a 10 s time constant, within 0.125..0.6875 (the value is kept in
        the parameter table, as ArduPilot's learned value is, without counting as a parameter change)."""
        p = self.params
        if p["MOT_HOVER_LEARN"] == 0 or self.land.land_complete or mode in MANUAL_THROTTLE:
            return
        if abs(self.modes.z.vel_desired) > 1e-9 or self.throttle_f <= 0.0 or abs(tr.velocity_ned_m_s[2]) >= 0.6:
            return
        roll, pitch = state.euler_rad[0], state.euler_rad[1]
        if abs(roll) >= math.radians(5.0) or abs(pitch) >= math.radians(5.0):
            return
        hover = p["MOT_THST_HOVER"]
        dt = self.dt_s
        learned = min(max(hover + dt / (dt + 10.0) * (self.throttle_f - hover), 0.125), 0.6875)
        self.params.values["MOT_THST_HOVER"] = (learned, self.params.values["MOT_THST_HOVER"][1])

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
