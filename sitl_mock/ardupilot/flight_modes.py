"""ArduCopter 4.5's flight modes above the attitude controller, for a vehicle that can move (an outside plant):
each mode's ``run`` turned into what the attitude controller and the motors get. The rules:

- **Ground handling** (``Mode::make_safe_ground_handling``): spool to GROUND_IDLE, the attitude target level at the
  vehicle's heading, the rate integrators relaxed, the z controller relaxed so the throttle decays to 0.
- **GUIDED** (mode_guided.cpp): with no command, ``velaccel_control_run`` with zero velocity: brake to a stop and
  hold (WPNAV_ACCEL, jerk PSC_JERK_XY; height held); MAV_CMD_NAV_TAKEOFF (``do_user_takeoff``: armed, landed, above
  the current height) starts ``_AutoTakeoff::run``: the motors spool up, the throttle slews up from 0 over
  TKOFF_SLEW_TIME until the vehicle accelerates upward at half the z acceleration limit, the desired climb
  reaches a tenth of the climb limit or the throttle TKOFF_THR_MAX (0.9); then the z controller climbs to the
  height (WPNAV_SPEED_UP, WPNAV_ACCEL_Z, PSC_JERK_Z) and holds it; disarmed or landed (not taking off): ground
  handling. SET_ATTITUDE_TARGET switches to the angle sub-mode (``angle_control_run``, the flavour's
  ``autopilot``).
- **GUIDED_NOGPS** (``angle_control_run``): with thrust: landed and no positive thrust -> ground handling; else
  full attitude control at the thrust (the motors spool up; the land detector sees the throttle and ends the
  landing, with INTERNAL_ERROR flow_of_control).
- **BRAKE** (mode_brake.cpp): stop at BRAKE_MODE_DECEL_RATE (7.5 m/s^2) and hold, z at zero climb
  (BRAKE_MODE_SPEED_Z 2.5 m/s); landed: ground handling.
- **LOITER**, **POSHOLD**, **ALT_HOLD** (mode_loiter.cpp, mode_poshold.cpp, mode_althold.cpp): the climb rate from
  the pilot's throttle stick (``get_pilot_desired_climb_rate``), the alt-hold state machine
  (``get_alt_hold_state``); LOITER and POSHOLD stop and hold the position (LOIT_BRK_ACCEL, LOIT_BRK_JERK),
  ALT_HOLD holds the attitude level. **The RC as ArduPilot's SITL has it with no RC connected**
  (AP_HAL_SITL/SITL_State.cpp: the throttle channel at 1000 us, the others centred; a receiver present, so no RC
  failsafe): the throttle stick is at its bottom, below the deadband (THR_DZ) -> descend at PILOT_SPEED_DN (0:
  PILOT_SPEED_UP, 2.5 m/s), which is what sent the shared SITL flight into the ground at 2.4 m/s. On the ground
  with the stick at the bottom the motors idle and the vehicle stays there.
- **LAND** (mode_land.cpp, ``Mode::land_run_vertical_control``): descend at sqrt_controller(LAND_ALT_LOW - height)
  limited to [LAND_SPEED_HIGH (0: WPNAV_SPEED_DN), LAND_SPEED], LAND_SPEED below LAND_ALT_LOW; hold the position
  where a position estimate exists; landed with the motors at ground idle: disarm.
- **STABILIZE**, **ACRO** (mode_stabilize.cpp): the throttle is the pilot's (0 at the SITL stick): the motors idle,
  a vehicle in the air falls.

Other modes (AUTO, RTL, CIRCLE, SMART_RTL, DRIFT, SPORT, AUTOTUNE) are not simulated: they hold the attitude level
at the target's yaw at MOT_THST_HOVER, as before.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from sitl_mock.ardupilot import spool as sp
from sitl_mock.ardupilot.attitude_control import sqrt_controller
from sitl_mock.ardupilot.modes import AP_GUIDED
from sitl_mock.ardupilot.pos_control import (
    THROTTLE_CUTOFF_HZ,
    PosControlParams,
    XYController,
    ZController,
    thrust_attitude,
)
from sitl_mock.quaternion import from_euler

AP_STABILIZE, AP_ACRO, AP_ALT_HOLD, AP_LOITER, AP_LAND, AP_POSHOLD, AP_BRAKE = 0, 1, 2, 5, 9, 16, 17
#: The modes run here (with an outside plant); the others hold level at hover thrust.
SIMULATED = frozenset({AP_STABILIZE, AP_ACRO, AP_ALT_HOLD, AP_GUIDED, AP_LOITER, AP_LAND, AP_POSHOLD, AP_BRAKE})
MANUAL_THROTTLE = frozenset({AP_STABILIZE, AP_ACRO})
ALT_HOLD_MODES = frozenset({AP_ALT_HOLD, AP_LOITER, AP_POSHOLD})
BRAKE_DECEL = 7.5  #: BRAKE_MODE_DECEL_RATE [m/s^2]
BRAKE_SPEED_Z = 2.5  #: BRAKE_MODE_SPEED_Z [m/s]
#: The SITL's RC throttle input with no RC connected [us] (SITL_State::init: pwm_input[2] = 1000)
SITL_THROTTLE_PWM = 1000.0


class Nav(NamedTuple):
    """The estimate the modes fly on: NED position, velocity, kinematic acceleration (SI), position valid."""

    pos: tuple[float, float, float]
    vel: tuple[float, float, float]
    accel: tuple[float, float, float]
    valid: bool


class Demand(NamedTuple):
    """What a mode asks this loop: an attitude (w, x, y, z) or None with body rates or None, the throttle, its
    filter cutoff [Hz] (0: none), the spool state it wants, and whether the attitude controller is relaxed."""

    q_sp: tuple | None
    rates: tuple | None
    throttle: float
    cutoff_hz: float
    spool: int
    relaxed: bool


def pilot_climb_rate(params, pwm: float = SITL_THROTTLE_PWM) -> float:
    """``get_pilot_desired_climb_rate`` [m/s] of the throttle channel at ``pwm`` (RC3_MIN 1000 .. RC3_MAX 2000 as
    SITL has them; the stick's control_in 0..1000, mid 500, deadband THR_DZ)."""
    control = min(max((pwm - 1000.0) / 1000.0 * 1000.0, 0.0), 1000.0)
    dz = min(max(params["THR_DZ"], 0.0), 400.0)
    mid = 500.0
    top, bottom = mid + dz, mid - dz
    speed_dn = params["PILOT_SPEED_DN"] or params["PILOT_SPEED_UP"]
    if control < bottom:
        rate = speed_dn * (control - bottom) / bottom
    elif control > top:
        rate = params["PILOT_SPEED_UP"] * (control - top) / (1000.0 - top)
    else:
        rate = 0.0
    return rate * 0.01


def pos_params(p) -> PosControlParams:
    """PSC_* and ANGLE_MAX of the parameter table, in SI."""
    return PosControlParams(
        posz_p=p["PSC_POSZ_P"],
        velz_p=p["PSC_VELZ_P"],
        velz_i=p["PSC_VELZ_I"],
        velz_imax=p["PSC_VELZ_IMAX"] * 0.01,
        velz_flte_hz=p["PSC_VELZ_FLTE"],
        accz_p=p["PSC_ACCZ_P"],
        accz_i=p["PSC_ACCZ_I"],
        accz_d=p["PSC_ACCZ_D"],
        accz_imax=p["PSC_ACCZ_IMAX"] * 0.01,
        accz_fltt_hz=p["PSC_ACCZ_FLTT"],
        accz_flte_hz=p["PSC_ACCZ_FLTE"],
        accz_fltd_hz=p["PSC_ACCZ_FLTD"],
        jerk_z=p["PSC_JERK_Z"],
        posxy_p=p["PSC_POSXY_P"],
        velxy_p=p["PSC_VELXY_P"],
        velxy_i=p["PSC_VELXY_I"],
        velxy_d=p["PSC_VELXY_D"],
        velxy_imax=p["PSC_VELXY_IMAX"] * 0.01,
        velxy_flte_hz=p["PSC_VELXY_FLTE"],
        velxy_fltd_hz=p["PSC_VELXY_FLTD"],
        jerk_xy=p["PSC_JERK_XY"],
        angle_max_rad=math.radians(p["ANGLE_MAX"] * 0.01),
    )


class FlightModes:
    """The modes' state: the position controller, the take-off, auto_armed."""

    def __init__(self, params, dt_s: float) -> None:
        self.params = params
        self.dt_s = dt_s
        pp = pos_params(params)
        self.z = ZController(pp, dt_s)
        self.xy = XYController(pp, dt_s)
        self._version = params.version
        self.auto_armed = False
        self.takeoff_running = False  #: GUIDED's take-off sub-mode (until complete)
        self.takeoff_alt_m = 0.0  #: its height (up, from home) [m]
        self.takeoff_complete = False
        self.guided_angle = False  #: GUIDED flies SET_ATTITUDE_TARGET (the angle sub-mode)
        self.yaw_hold = 0.0
        self.land_maybe = False  #: land_complete_maybe of the last loop (LAND ignores the descent limit then)
        self.liftoff = False  #: the take-off detected its lift-off this loop (the autopilot clears land_complete)

    def refresh(self) -> None:
        if self._version != self.params.version:
            pp = pos_params(self.params)
            self.z.set_params(pp)
            self.xy.set_params(pp)
            self._version = self.params.version

    def mode_started(self, mode: int, nav: Nav, throttle_in: float, hover: float, yaw: float) -> None:
        """A mode's ``init``: its speed limits, the controllers started from the vehicle's state."""
        p = self.params
        z, vz, az = -nav.pos[2], -nav.vel[2], -nav.accel[2]
        self.yaw_hold = yaw
        self.takeoff_running = False
        self.guided_angle = False
        zc = self.z
        if mode == AP_BRAKE:
            zc.set_max_speed_accel(BRAKE_SPEED_Z, BRAKE_SPEED_Z, BRAKE_DECEL)
            zc.set_correction_speed_accel(BRAKE_SPEED_Z, BRAKE_SPEED_Z, BRAKE_DECEL)
        elif mode in ALT_HOLD_MODES:
            down = p["PILOT_SPEED_DN"] or p["PILOT_SPEED_UP"]
            zc.set_max_speed_accel(down * 0.01, p["PILOT_SPEED_UP"] * 0.01, p["PILOT_ACCEL_Z"] * 0.01)
            zc.set_correction_speed_accel(down * 0.01, p["PILOT_SPEED_UP"] * 0.01, p["PILOT_ACCEL_Z"] * 0.01)
        else:  # GUIDED, LAND and the others: the waypoint controller's defaults
            down, up, acc = p["WPNAV_SPEED_DN"] * 0.01, p["WPNAV_SPEED_UP"] * 0.01, p["WPNAV_ACCEL_Z"] * 0.01
            zc.set_max_speed_accel(down, up, acc)
            zc.set_correction_speed_accel(down, up, acc)
        zc.init(z, vz, az, throttle_in, hover)
        self.xy.init(nav.pos[:2], nav.vel[:2])

    # ------------------------------------------------------------------ the modes

    def ground(self, nav: Nav, throttle_in: float, hover: float) -> Demand:
        """``make_safe_ground_handling``."""
        self.z.relax(-nav.pos[2], -nav.vel[2], -nav.accel[2], throttle_in, hover, 0.0)
        self.xy.relax(nav.pos[:2], nav.vel[:2])
        return Demand(from_euler(0.0, 0.0, self.yaw_hold), None, 0.0, THROTTLE_CUTOFF_HZ, sp.GROUND_IDLE, True)

    def _hold_xy(self, nav: Nav, accel_max: float, jerk_max: float, yaw: float) -> tuple:
        """Brake to zero velocity and hold the position reached: the attitude of the xy controller's output."""
        if nav.valid:
            self.xy.input_vel_accel((0.0, 0.0), accel_max, jerk_max)
            a = self.xy.update(nav.pos[:2], nav.vel[:2])
        else:
            a = (0.0, 0.0)
        roll, pitch = thrust_attitude(a, yaw)
        return from_euler(roll, pitch, yaw)

    def _z_throttle(self, nav: Nav, hover: float, lower: bool, upper: bool) -> float:
        return self.z.update(-nav.pos[2], -nav.vel[2], -nav.accel[2], hover, lower, upper)

    def _flying(self, q_sp: tuple, nav: Nav, hover: float, limits: tuple[bool, bool]) -> Demand:
        """A flying mode's demand: the attitude, the z controller's throttle (filtered at 2 Hz), full spool."""
        throttle = self._z_throttle(nav, hover, *limits)
        return Demand(q_sp, None, throttle, THROTTLE_CUTOFF_HZ, sp.THROTTLE_UNLIMITED, False)

    def run(
        self,
        mode: int,
        nav: Nav,
        armed: bool,
        landed: bool,
        throttle_in: float,
        hover: float,
        limits: tuple[bool, bool],
        spool_state: int,
    ) -> Demand:
        """One loop of ``mode`` (one of SIMULATED; GUIDED without an angle target): the demand. ``limits``: the
        motors' (throttle_lower, throttle_upper) at the last output."""
        self.refresh()
        p = self.params
        yaw = self.yaw_hold
        if mode in MANUAL_THROTTLE:
            spool = sp.SHUT_DOWN if not armed else sp.GROUND_IDLE  # the SITL stick: throttle_zero
            q = from_euler(0.0, 0.0, yaw)
            self.z.relax(-nav.pos[2], -nav.vel[2], -nav.accel[2], throttle_in, hover, 0.0)
            return Demand(q, None, 0.0, p["PILOT_THR_FILT"], spool, landed)
        if mode == AP_LAND:
            if not armed or landed:
                return self.ground(nav, throttle_in, hover)
            q = self._hold_xy(nav, p["WPNAV_ACCEL"] * 0.01, self.xy.params.jerk_xy, yaw)
            alt_low = max(p["LAND_ALT_LOW"], 100.0) * 0.01
            height = -nav.pos[2]
            fast = -(p["LAND_SPEED_HIGH"] * 0.01 if p["LAND_SPEED_HIGH"] > 0 else -self.z.vel_max_down)
            slow = -abs(p["LAND_SPEED"]) * 0.01
            rate = sqrt_controller(alt_low - height, self.z.params.posz_p, self.z.accel_max, self.dt_s)
            rate = min(max(rate, min(fast, slow)), slow)
            self.z.land_at_climb_rate(rate, alt_low > height or self.land_maybe)
            return self._flying(q, nav, hover, limits)
        if mode == AP_BRAKE:
            if not armed or landed:
                return self.ground(nav, throttle_in, hover)
            q = self._hold_xy(nav, BRAKE_DECEL, self.xy.params.jerk_xy, yaw)
            self.z.input_vel_accel(0.0)
            return self._flying(q, nav, hover, limits)
        if mode in ALT_HOLD_MODES:
            climb = pilot_climb_rate(p)
            down = p["PILOT_SPEED_DN"] or p["PILOT_SPEED_UP"]
            climb = min(max(climb, -down * 0.01), p["PILOT_SPEED_UP"] * 0.01)
            if not armed:
                return self.ground(nav, throttle_in, hover)._replace(spool=sp.SHUT_DOWN)
            if not self.auto_armed or landed:  # Landed_Ground_Idle / Landed_Pre_Takeoff (no pilot take-off)
                spool = sp.GROUND_IDLE if climb < 0.0 else sp.THROTTLE_UNLIMITED
                return self.ground(nav, throttle_in, hover)._replace(spool=spool)
            if mode == AP_ALT_HOLD:
                q = from_euler(0.0, 0.0, yaw)
            else:
                q = self._hold_xy(nav, p["LOIT_BRK_ACCEL"] * 0.01, p["LOIT_BRK_JERK"] * 0.01, yaw)
            self.z.input_vel_accel(climb)
            return self._flying(q, nav, hover, limits)
        # GUIDED (position / velocity control, the take-off)
        if self.takeoff_running:
            return self._takeoff(nav, armed, landed, throttle_in, hover, limits, spool_state)
        if not armed or not self.auto_armed or landed:
            return self.ground(nav, throttle_in, hover)
        q = self._hold_xy(nav, p["WPNAV_ACCEL"] * 0.01, self.xy.params.jerk_xy, yaw)
        self.z.input_vel_accel(0.0)
        return self._flying(q, nav, hover, limits)

    # ------------------------------------------------------------------ take-off

    def start_takeoff(self, height_m: float, nav: Nav, throttle_in: float, hover: float) -> None:
        """``ModeGuided::do_user_takeoff_start``: climb to ``height_m`` above home."""
        self.takeoff_running = True
        self.takeoff_complete = False
        self.takeoff_alt_m = height_m
        self.guided_angle = False
        self.auto_armed = True
        self.z.init(-nav.pos[2], -nav.vel[2], -nav.accel[2], throttle_in, hover)

    @property
    def taking_off(self) -> bool:
        """``ModeGuided::is_taking_off``."""
        return self.takeoff_running and not self.takeoff_complete

    def _takeoff(self, nav, armed, landed, throttle_in, hover, limits, spool_state) -> Demand:
        """``_AutoTakeoff::run``; ``self.liftoff`` is set when the landing ends."""
        p = self.params
        yaw = self.yaw_hold
        z, vz, az = -nav.pos[2], -nav.vel[2], -nav.accel[2]
        if not armed or not self.auto_armed:
            return self.ground(nav, throttle_in, hover)
        level = from_euler(0.0, 0.0, yaw)
        if spool_state != sp.THROTTLE_UNLIMITED:
            self.z.relax(z, vz, az, throttle_in, hover, 0.0)
            self.xy.relax(nav.pos[:2], nav.vel[:2])
            return Demand(level, None, 0.0, THROTTLE_CUTOFF_HZ, sp.THROTTLE_UNLIMITED, True)
        if landed:
            throttle = min(max(throttle_in + self.dt_s / p["TKOFF_SLEW_TIME"], 0.0), 1.0)
            self.z.init(z, vz, az, throttle, hover)
            self.xy.relax(nav.pos[:2], nav.vel[:2])
            if (
                throttle >= min(p["TKOFF_THR_MAX"], 0.9)
                or self.z.accel_desired >= 0.5 * self.z.accel_max
                or self.z.vel_desired >= 0.1 * self.z.vel_max_up
            ):
                self.liftoff = True
            return Demand(level, None, throttle, 0.0, sp.THROTTLE_UNLIMITED, False)
        q = self._hold_xy(nav, p["WPNAV_ACCEL"] * 0.01, self.xy.params.jerk_xy, yaw)
        self.z.input_pos_vel_accel(self.takeoff_alt_m, 0.0, 0.0)
        throttle = self._z_throttle(nav, hover, *limits)
        stop_distance = 0.5 * (0.1 * self.z.vel_max_up) ** 2 / self.z.accel_max
        reached = self.z.pos_target >= self.takeoff_alt_m - stop_distance
        if reached and self.z.vel_desired < self.z.vel_max_up * 0.1:
            self.takeoff_complete = True
        return Demand(q, None, throttle, THROTTLE_CUTOFF_HZ, sp.THROTTLE_UNLIMITED, False)


def requires_position(mode: int) -> bool:
    """``Mode::requires_GPS`` (mode.h) of the mock's ArduCopter modes."""
    return mode in (AP_GUIDED, AP_LOITER, AP_POSHOLD, AP_BRAKE, 3, 6, 7, 11, 21)


def allows_arming(mode: int) -> bool:
    """``Mode::allows_arming`` from a ground station (mode.h): not in AUTO (AUTO_OPTIONS 0), RTL, CIRCLE, LAND,
    AUTOTUNE, BRAKE, SMART_RTL."""
    return mode not in (3, 6, 7, AP_LAND, 15, AP_BRAKE, 21)


def has_user_takeoff(mode: int) -> bool:
    """``Mode::has_user_takeoff`` (MAV_CMD_NAV_TAKEOFF from a ground station: the mode must navigate): GUIDED."""
    return mode == AP_GUIDED
