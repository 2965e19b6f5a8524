"""PX4 v1.17's position-controlled modes for a vehicle that can move (an outside plant): what the navigator and the
flight tasks ask (navigator/takeoff.cpp, loiter.cpp, land.cpp; flight_mode_manager FlightTaskAuto) and how
mc_pos_control flies it (MulticopterPositionControl.cpp: the take-off handling, the landed thrust cut), down to an
attitude setpoint and a collective thrust for mc_att_control. The land detector (``land_detector``) and Commander's
auto-disarm live beside it (``Px4Autopilot``).

- **AUTO.TAKEOFF**: the target height is MAV_CMD_NAV_TAKEOFF's param7 (AMSL) if finite, else the current one plus
  MIS_TAKEOFF_ALT ("Using default takeoff altitude: ..."). The flight task climbs at MPC_TKO_SPEED with the
  acceleration MPC_TKO_SPEED / MPC_TKO_RAMP_T while less than MPC_LAND_ALT1 above the ground (the height setpoint
  kept at the vehicle's: a pure climb-rate command), else MPC_Z_V_AUTO_UP and MPC_ACC_UP_MAX, jerk MPC_JERK_AUTO,
  holding the horizontal position; mc_pos_control spools up (COM_SPOOLUP_TIME after arming), then ramps the
  upward velocity limit from -g / MPC_Z_VEL_P_ACC (thrust from zero) to the take-off speed over MPC_TKO_RAMP_T.
  Within NAV_MC_ALT_RAD of the target the navigator goes to AUTO.LOITER at that point.
- **AUTO.LOITER**, **POSCTL** (its sticks centred), **ALTCTL**: hold the position where entered (ALTCTL only the
  height: the horizontal speed is not controlled), smoothed with MPC_XY_CRUISE / MPC_Z_V_AUTO_*, MPC_ACC_*,
  MPC_JERK_AUTO. Landed: the idle setpoint (no thrust).
- **AUTO.LAND** (DO_SET_MODE or MAV_CMD_NAV_LAND, always accepted): hold the position, descend at a speed
  interpolated from MPC_Z_VEL_MAX_DN at MPC_LAND_ALT1 to MPC_LAND_SPEED at MPC_LAND_ALT2 above the ground, and
  MPC_LAND_CRWL below MPC_LAND_ALT3 where the range sensor sees the ground (SIH has one).
- mc_pos_control: before the take-off (and once flying with ground contact) no thrust and the integrators reset;
  the tilt limit MPC_TILTMAX_LND until the take-off is over, then MPC_TILTMAX_AIR; the thrust minimum 0 before
  flying, MPC_THR_MIN after; the velocity limits the flight task's (1.2 MPC_Z_V_AUTO_*, at most MPC_Z_VEL_MAX_*).
  The hover thrust is MPC_THR_HOVER until flying, then the hover-thrust estimate once it is valid (MPC_USE_HTE,
  ``hover_thrust``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from sitl_mock.px4.modes import PX4_ALTCTL, PX4_AUTO, PX4_POSCTL, px4_mode_of
from sitl_mock.px4.position_control import (
    FLIGHT,
    RAMPUP,
    PositionControl,
    PositionGains,
    TakeoffHandling,
    Trajectory,
    thrust_to_attitude,
)

AUTO_TAKEOFF, AUTO_LOITER, AUTO_LAND = 2, 3, 6
NAN = math.nan
#: the idle setpoint's acceleration (FlightTaskAuto, mc_pos_control): high downwards, so there is no thrust
IDLE_ACCEL = (0.0, 0.0, 100.0)


class FlightSetpoint(NamedTuple):
    """What mc_pos_control hands mc_att_control: the attitude (w, x, y, z) and the collective [0..1]; and what the
    land detector reads of it: climb-rate control on, the trajectory's vz (NaN: none), the take-off state."""

    q_sp: tuple
    thrust: float
    climb_rate_control: bool
    trajectory_vz: float
    takeoff_state: int


def task_of(custom_mode: int) -> str | None:
    """The flight task a PX4 mode runs here: "takeoff", "loiter" (AUTO.LOITER, POSCTL), "altitude" (ALTCTL),
    "land", or None (not simulated: OFFBOARD, MANUAL, STABILIZED, ACRO, AUTO.MISSION, AUTO.RTL, ...)."""
    main, sub = px4_mode_of(custom_mode)
    if main == PX4_AUTO:
        return {AUTO_TAKEOFF: "takeoff", AUTO_LOITER: "loiter", AUTO_LAND: "land"}.get(sub)
    if main == PX4_POSCTL:
        return "loiter"
    if main == PX4_ALTCTL:
        return "altitude"
    return None


def requires_position(custom_mode: int) -> bool:
    """The mode needs a (local) position estimate to run (commander ModeUtil/mode_requirements.cpp)."""
    main, sub = px4_mode_of(custom_mode)
    return main == PX4_POSCTL or (main == PX4_AUTO and sub != AUTO_LAND)


def prevents_arming(custom_mode: int) -> bool:
    """``mode_req_prevent_arming``: AUTO.LAND, AUTO.RTL (and DESCEND, TERMINATION, FOLLOW, PRECLAND, ORBIT)."""
    main, sub = px4_mode_of(custom_mode)
    return main == PX4_AUTO and sub in (AUTO_LAND, 5, 8, 9)


class Px4Flight:
    """The navigator's targets, the flight tasks' trajectories and mc_pos_control of one vehicle."""

    def __init__(self, params, dt_s: float) -> None:
        self.params = params
        self.dt_s = dt_s
        self._version = -1
        self.traj = (Trajectory(), Trajectory(), Trajectory())
        self.target: list[float] | None = None  #: the hold point (NED) of the task
        self.takeoff_alt_amsl: float | None = None  #: MAV_CMD_NAV_TAKEOFF's param7 (None: MIS_TAKEOFF_ALT)
        self.takeoff_target_d: float | None = None  #: the take-off's target D [m]
        self.task: str | None = None
        self.yaw_sp = 0.0
        self.takeoff_done = False
        self._read()

    def _read(self) -> None:
        p = self.params
        gains = PositionGains(
            xy_p=p["MPC_XY_P"],
            z_p=p["MPC_Z_P"],
            xy_vel_p=p["MPC_XY_VEL_P_ACC"],
            xy_vel_i=p["MPC_XY_VEL_I_ACC"],
            xy_vel_d=p["MPC_XY_VEL_D_ACC"],
            z_vel_p=p["MPC_Z_VEL_P_ACC"],
            z_vel_i=p["MPC_Z_VEL_I_ACC"],
            z_vel_d=p["MPC_Z_VEL_D_ACC"],
            xy_vel_max=p["MPC_XY_VEL_MAX"],
            thr_max=p["MPC_THR_MAX"],
            tilt_max_air_rad=math.radians(p["MPC_TILTMAX_AIR"]),
            tilt_max_lnd_rad=math.radians(p["MPC_TILTMAX_LND"]),
            decouple=p["MPC_ACC_DECOUPLE"] != 0,
        )
        if self._version < 0:
            self.pc = PositionControl(gains, p["MPC_THR_HOVER"])
            self.takeoff = TakeoffHandling(p["COM_SPOOLUP_TIME"], p["MPC_TKO_RAMP_T"], p["MPC_Z_VEL_P_ACC"])
        else:
            self.pc.gains = gains
            self.takeoff.spoolup_time_s = p["COM_SPOOLUP_TIME"]
            self.takeoff.ramp_time_s = p["MPC_TKO_RAMP_T"]
            self.takeoff.ramp_vz_init = -9.80665 / max(p["MPC_Z_VEL_P_ACC"], 0.01)
        self._version = p.version

    def reset(self) -> None:
        """Arming, disarming: the controllers and the trajectory start again."""
        self.pc.reset_integral()
        self.task = None
        self.target = None
        self.takeoff_done = False

    def start(self, task: str | None, pos: tuple, vel: tuple, yaw: float) -> None:
        """A mode (re)entered: its target from the vehicle's state."""
        self.task = task
        self.yaw_sp = yaw
        self.target = list(pos)
        self.takeoff_done = False
        self.takeoff_target_d = None
        for k in range(3):
            self.traj[k].reset(pos[k], vel[k])

    def _z_limits(self, up: bool, takeoff_low: bool) -> tuple[float, float]:
        p = self.params
        if takeoff_low:
            return p["MPC_TKO_SPEED"], min(p["MPC_ACC_UP_MAX"], p["MPC_TKO_SPEED"] / max(p["MPC_TKO_RAMP_T"], 1e-3))
        if up:
            return p["MPC_Z_V_AUTO_UP"], p["MPC_ACC_UP_MAX"]
        return p["MPC_Z_V_AUTO_DN"], p["MPC_ACC_DOWN_MAX"]

    def update(
        self,
        t_s: float,
        armed: bool,
        landed: bool,
        ground_contact: bool,
        pos: tuple,
        vel: tuple,
        accel: tuple,
        alt_amsl: float,
        dist_bottom: float | None,
        hover_estimate: float | None = None,
    ) -> FlightSetpoint:
        """One cycle of the task and the position controller at the estimate (NED [m, m/s, m/s^2])."""
        if self._version != self.params.version:
            self._read()
        p = self.params
        dt = self.dt_s
        jerk = p["MPC_JERK_AUTO"]
        height = -pos[2]
        traj = self.traj
        pos_sp, vel_sp, acc_sp = [NAN, NAN, NAN], [NAN, NAN, NAN], [NAN, NAN, NAN]
        want_takeoff = False
        idle = False
        task = self.task
        if task == "takeoff" and self.takeoff_target_d is None:
            if self.takeoff_alt_amsl is not None and math.isfinite(self.takeoff_alt_amsl):
                target_amsl = self.takeoff_alt_amsl
            else:
                target_amsl = alt_amsl + p["MIS_TAKEOFF_ALT"]
            self.takeoff_target_d = pos[2] - (max(target_amsl, alt_amsl) - alt_amsl)
            self.target = [pos[0], pos[1], self.takeoff_target_d]
        if task in ("loiter", "altitude") and landed:
            idle = True
        if task in ("takeoff", "loiter", "altitude") and not idle:
            tgt = self.target
            if task != "altitude":
                for k in (0, 1):
                    traj[k].toward(tgt[k], p["MPC_XY_CRUISE"], p["MPC_ACC_HOR"], jerk, dt)
                pos_sp[0], pos_sp[1] = traj[0].pos, traj[1].pos
                vel_sp[0], vel_sp[1] = traj[0].vel, traj[1].vel
                acc_sp[0], acc_sp[1] = traj[0].accel, traj[1].accel
            up = tgt[2] < traj[2].pos
            low = task == "takeoff" and height < p["MPC_LAND_ALT1"] and up
            vmax, amax = self._z_limits(up, low)
            if low:  # the height setpoint kept at the vehicle's: the climb is the velocity feed-forward alone
                traj[2].pos = pos[2]
            traj[2].toward(tgt[2], vmax, amax, jerk, dt)
            pos_sp[2], vel_sp[2], acc_sp[2] = traj[2].pos, traj[2].vel, traj[2].accel
            want_takeoff = tgt[2] < pos[2] - 0.2 or traj[2].vel < -0.3
        elif task == "land":
            speed = _interpolate(
                height, p["MPC_LAND_ALT2"], p["MPC_LAND_ALT1"], p["MPC_LAND_SPEED"], p["MPC_Z_VEL_MAX_DN"]
            )
            if dist_bottom is not None and dist_bottom <= p["MPC_LAND_ALT3"]:
                speed = p["MPC_LAND_CRWL"]
            for k in (0, 1):
                traj[k].toward(self.target[k], p["MPC_XY_CRUISE"], p["MPC_ACC_HOR"], jerk, dt)
                pos_sp[k], vel_sp[k], acc_sp[k] = traj[k].pos, traj[k].vel, traj[k].accel
            traj[2].update(speed, p["MPC_ACC_DOWN_MAX"], jerk, dt)
            traj[2].pos = pos[2]
            vel_sp[2], acc_sp[2] = traj[2].vel, traj[2].accel
        else:
            idle = True
        if idle:
            pos_sp, vel_sp, acc_sp = [NAN, NAN, NAN], [NAN, NAN, NAN], list(IDLE_ACCEL)
        trajectory_vz = vel_sp[2]
        # mc_pos_control
        state = self.takeoff.update_state(t_s, armed, landed, want_takeoff)
        not_taken_off = state < RAMPUP
        flying = state >= FLIGHT
        pc = self.pc
        if hover_estimate is not None and p["MPC_USE_HTE"] != 0:
            pc.update_hover_thrust(hover_estimate)
        if not flying:
            pc.hover = p["MPC_THR_HOVER"]
        if state == RAMPUP and not math.isnan(vel_sp[2]):
            acc_sp[2] = NAN
        if not_taken_off or (flying and ground_contact):
            pos_sp, vel_sp, acc_sp = [NAN, NAN, NAN], [NAN, NAN, NAN], list(IDLE_ACCEL)
            pc.reset_integral()
        tilt = p["MPC_TILTMAX_LND"] if state < FLIGHT else p["MPC_TILTMAX_AIR"]
        speed_up = min(p["MPC_Z_VEL_MAX_UP"], max(p["MPC_Z_VEL_MAX_UP"], 1.2 * p["MPC_Z_V_AUTO_UP"]))
        speed_up = self.takeoff.update_ramp(dt, speed_up)
        speed_down = max(p["MPC_Z_VEL_MAX_DN"], 1.2 * p["MPC_Z_V_AUTO_DN"])
        pc.set_limits(p["MPC_THR_MIN"] if flying else 0.0, min(speed_up, p["MPC_Z_VEL_MAX_UP"]), speed_down,
                      math.radians(tilt))  # fmt: skip
        if math.isnan(vel_sp[0]) and math.isnan(pos_sp[0]):
            pc.reset_integral_xy()
        thr = pc.update(pos, vel, accel, tuple(pos_sp), tuple(vel_sp), tuple(acc_sp), dt)
        q_sp, collective = thrust_to_attitude(thr, self.yaw_sp)
        if task == "takeoff" and self.target is not None and abs(pos[2] - self.target[2]) < p["NAV_MC_ALT_RAD"]:
            self.takeoff_done = True
        climb_rate_control = task is not None
        return FlightSetpoint(q_sp, collective, climb_rate_control, trajectory_vz, state)


def _interpolate(x: float, x0: float, x1: float, y0: float, y1: float) -> float:
    """``math::interpolate``: y0 below x0, y1 above x1, linear between."""
    if x <= x0:
        return y0
    if x >= x1:
        return y1
    return y0 + (x - x0) * (y1 - y0) / (x1 - x0)
