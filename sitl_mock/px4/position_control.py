"""PX4 v1.17's multicopter position control, SI units, NED, pure:

- ``PositionControl`` (mc_pos_control/PositionControl/PositionControl.cpp): position P (MPC_XY_P, MPC_Z_P) ->
  velocity setpoint (limited to MPC_XY_VEL_MAX and the up/down limits) -> velocity PID (MPC_XY_VEL_*_ACC,
  MPC_Z_VEL_*_ACC; the z integrator within +-g, held where the thrust is saturated; the horizontal anti-windup of
  ``_velocityControl``) -> acceleration -> thrust vector (``_accelerationControl``: the body z axis from the
  horizontal acceleration and gravity (and the vertical acceleration if MPC_ACC_DECOUPLE is 0), tilt limited to
  MPC_TILTMAX_AIR (MPC_TILTMAX_LND before the take-off is over), the collective = (a_z hover / g - hover) /
  cos(tilt), at least the minimum thrust), the horizontal thrust limited to what the collective leaves under
  MPC_THR_MAX; the attitude setpoint of that thrust at the yaw setpoint (``ControlMath::thrustToAttitude``). A NaN
  setpoint component is not controlled (its feed-forward only).
- ``TakeoffHandling`` (mc_pos_control/Takeoff/Takeoff.cpp): disarmed -> spool-up (COM_SPOOLUP_TIME after arming)
  -> ready for take-off -> ramp-up (when a take-off is wanted: the upward velocity limit rises from -g /
  MPC_Z_VEL_P_ACC to the take-off speed over MPC_TKO_RAMP_T) -> flight (until landed).
- ``Trajectory``: the flight tasks' jerk-limited setpoint (FlightTaskAuto's ``PositionSmoothing``, one axis): the
  velocity towards a target at most the speed that still stops within the distance
  (``computeMaxSpeedFromDistance``), reached with the acceleration limit and the jerk MPC_JERK_AUTO.
"""

from __future__ import annotations

import math
from typing import NamedTuple

ONE_G = 9.80665  #: CONSTANTS_ONE_G [m/s^2]
XY_MARGIN = 0.3  #: MPC_THR_XY_MARG: the horizontal thrust kept before the vertical is limited


class PositionGains(NamedTuple):
    """MPC_* gains and limits in SI (mc_pos_control params)."""

    xy_p: float = 0.95  #: MPC_XY_P
    z_p: float = 1.0  #: MPC_Z_P
    xy_vel_p: float = 1.8  #: MPC_XY_VEL_P_ACC
    xy_vel_i: float = 0.4  #: MPC_XY_VEL_I_ACC
    xy_vel_d: float = 0.2  #: MPC_XY_VEL_D_ACC
    z_vel_p: float = 4.0  #: MPC_Z_VEL_P_ACC
    z_vel_i: float = 2.0  #: MPC_Z_VEL_I_ACC
    z_vel_d: float = 0.0  #: MPC_Z_VEL_D_ACC
    xy_vel_max: float = 12.0  #: MPC_XY_VEL_MAX [m/s]
    thr_max: float = 1.0  #: MPC_THR_MAX
    tilt_max_air_rad: float = math.radians(45.0)  #: MPC_TILTMAX_AIR
    tilt_max_lnd_rad: float = math.radians(12.0)  #: MPC_TILTMAX_LND
    decouple: bool = True  #: MPC_ACC_DECOUPLE: the tilt from the horizontal acceleration alone (z taken as -g)


def _nan(x: float) -> bool:
    return x != x


class PositionControl:
    """``PositionControl``: state in (position, velocity, acceleration), thrust vector and attitude out."""

    def __init__(self, gains: PositionGains, hover_thrust: float) -> None:
        self.gains = gains
        self.hover = hover_thrust
        self.vel_int = [0.0, 0.0, 0.0]
        self.thr_sp = (0.0, 0.0, -hover_thrust)
        self.vel_sp = (0.0, 0.0, 0.0)
        self.acc_sp = (0.0, 0.0, 0.0)
        self.tilt_max_rad = gains.tilt_max_air_rad
        self.thr_min = 0.12
        self.vel_up = self.vel_down = 1.0

    def reset_integral(self) -> None:
        self.vel_int = [0.0, 0.0, 0.0]

    def update_hover_thrust(self, hover: float) -> None:
        """``updateHoverThrust``: a new hover thrust, the integrator moved so the thrust stays as it was."""
        previous = self.hover
        self.hover = hover
        self.vel_int[2] += (self.acc_sp[2] - ONE_G) * previous / hover + ONE_G - self.acc_sp[2]

    def reset_integral_xy(self) -> None:
        self.vel_int[0] = self.vel_int[1] = 0.0

    def set_limits(self, thr_min: float, vel_up: float, vel_down: float, tilt_max_rad: float) -> None:
        """Thrust minimum, vertical speed limits [m/s] (up, down as magnitudes), tilt limit [rad]."""
        self.thr_min = max(thr_min, 1e-3)
        self.vel_up, self.vel_down = vel_up, vel_down
        self.tilt_max_rad = tilt_max_rad

    def update(
        self,
        pos: tuple,
        vel: tuple,
        vel_dot: tuple,
        pos_sp: tuple,
        vel_sp: tuple,
        acc_sp: tuple,
        dt: float,
    ) -> tuple[float, float, float]:
        """One update; NaN setpoint components are not controlled. The thrust vector (NED, normalized)."""
        g = self.gains
        # _positionControl
        kp = (g.xy_p, g.xy_p, g.z_p)
        vel_sp_pos = [(pos_sp[i] - pos[i]) * kp[i] for i in range(3)]
        vsp = [
            (vel_sp[i] if not _nan(vel_sp[i]) else 0.0) + (vel_sp_pos[i] if not _nan(vel_sp_pos[i]) else 0.0)
            if not (_nan(vel_sp[i]) and _nan(vel_sp_pos[i]))
            else math.nan
            for i in range(3)
        ]
        vp = [0.0 if _nan(x) else x for x in vel_sp_pos]
        # constrainXY: the position part first, the feed-forward with what is left of MPC_XY_VEL_MAX
        if not (_nan(vsp[0]) or _nan(vsp[1])):
            ff = (vsp[0] - vp[0], vsp[1] - vp[1])
            vsp[0], vsp[1] = _constrain_xy((vp[0], vp[1]), ff, g.xy_vel_max)
        if not _nan(vsp[2]):
            vsp[2] = min(max(vsp[2], -self.vel_up), self.vel_down)
        self.vel_sp = tuple(vsp)
        # _velocityControl
        self.vel_int[2] = min(max(self.vel_int[2], -ONE_G), ONE_G)
        kvp = (g.xy_vel_p, g.xy_vel_p, g.z_vel_p)
        kvi = (g.xy_vel_i, g.xy_vel_i, g.z_vel_i)
        kvd = (g.xy_vel_d, g.xy_vel_d, g.z_vel_d)
        err = [vsp[i] - vel[i] for i in range(3)]
        acc_vel = [err[i] * kvp[i] + self.vel_int[i] - vel_dot[i] * kvd[i] for i in range(3)]
        acc = [
            (acc_sp[i] if not _nan(acc_sp[i]) else 0.0) + (acc_vel[i] if not _nan(acc_vel[i]) else 0.0)
            if not (_nan(acc_sp[i]) and _nan(acc_vel[i]))
            else math.nan
            for i in range(3)
        ]
        acc = [0.0 if _nan(x) else x for x in acc]
        self.acc_sp = tuple(acc)
        thr = self._acceleration_control(acc)
        if (thr[2] >= -self.thr_min and err[2] >= 0.0) or (thr[2] <= -g.thr_max and err[2] <= 0.0):
            err[2] = 0.0
        xy = math.hypot(thr[0], thr[1])
        allocated = min(xy, XY_MARGIN)
        z_max = math.sqrt(max(g.thr_max * g.thr_max - allocated * allocated, 0.0))
        tz = max(thr[2], -z_max)
        xy_max_sq = g.thr_max * g.thr_max - tz * tz
        xy_max = math.sqrt(xy_max_sq) if xy_max_sq > 0.0 else 0.0
        tx, ty = thr[0], thr[1]
        if xy > xy_max:
            tx, ty = tx / xy * xy_max, ty / xy * xy_max
        self.thr_sp = (tx, ty, tz)
        produced = (tx * ONE_G / self.hover, ty * ONE_G / self.hover)
        if acc[0] * acc[0] + acc[1] * acc[1] > produced[0] ** 2 + produced[1] ** 2:
            arw = 2.0 / g.xy_vel_p
            err[0] -= arw * (acc[0] - produced[0])
            err[1] -= arw * (acc[1] - produced[1])
        for i in range(3):
            if not _nan(err[i]):
                self.vel_int[i] += err[i] * kvi[i] * dt
        return self.thr_sp

    def _acceleration_control(self, acc: list) -> tuple[float, float, float]:
        # the body z axis against the specific force: -g in z, plus the z acceleration unless decoupled
        body_z = [-acc[0], -acc[1], ONE_G if self.gains.decouple else ONE_G - acc[2]]
        n = math.sqrt(sum(x * x for x in body_z))
        body_z = [x / n for x in body_z] if n > 0.0 else [0.0, 0.0, 1.0]
        body_z = _limit_tilt(body_z, self.tilt_max_rad)
        thrust_ned_z = acc[2] * (self.hover / ONE_G) - self.hover
        cos_tilt = body_z[2]
        collective = min(thrust_ned_z / cos_tilt, -self.thr_min) if cos_tilt > 0.0 else -self.thr_min
        return (body_z[0] * collective, body_z[1] * collective, body_z[2] * collective)


def _constrain_xy(v0: tuple, v1: tuple, vmax: float) -> tuple[float, float]:
    """``ControlMath::constrainXY``: v0 + v1 limited to vmax, v0 (the position part) first."""
    s = (v0[0] + v1[0], v0[1] + v1[1])
    if math.hypot(*s) <= vmax:
        return s
    n0 = math.hypot(*v0)
    if n0 >= vmax:
        return (v0[0] / n0 * vmax, v0[1] / n0 * vmax)
    n1 = math.hypot(*v1)
    if n1 < 1e-9:
        return v0
    u = (v1[0] / n1, v1[1] / n1)
    m = u[0] * v0[0] + u[1] * v0[1]
    c = n0 * n0 - vmax * vmax
    s1 = -m + math.sqrt(max(m * m - c, 0.0))
    return (v0[0] + s1 * u[0], v0[1] + s1 * u[1])


def _limit_tilt(body_z: list, max_angle: float) -> list:
    """``ControlMath::limitTilt`` about the world z axis."""
    dot = min(max(body_z[2], -1.0), 1.0)
    angle = min(math.acos(dot), max_angle)
    rej = [body_z[0], body_z[1], 0.0]
    n = math.hypot(rej[0], rej[1])
    if n * n < 1.1920929e-07:
        rej, n = [1.0, 0.0, 0.0], 1.0
    return [math.sin(angle) * rej[0] / n, math.sin(angle) * rej[1] / n, math.cos(angle)]


def thrust_to_attitude(thr_sp: tuple, yaw_rad: float) -> tuple[tuple, float]:
    """``ControlMath::thrustToAttitude``: (the attitude quaternion (w, x, y, z), the collective [0..1]) of a thrust
    vector (NED) at heading ``yaw_rad``."""
    bz = [-thr_sp[0], -thr_sp[1], -thr_sp[2]]
    n = math.sqrt(sum(x * x for x in bz))
    bz = [x / n for x in bz] if n > 1e-9 else [0.0, 0.0, 1.0]
    yc = (-math.sin(yaw_rad), math.cos(yaw_rad), 0.0)
    bx = [yc[1] * bz[2] - yc[2] * bz[1], yc[2] * bz[0] - yc[0] * bz[2], yc[0] * bz[1] - yc[1] * bz[0]]
    if bz[2] < 0.0:
        bx = [-x for x in bx]
    nx = math.sqrt(sum(x * x for x in bx))
    bx = [x / nx for x in bx]
    by = [bz[1] * bx[2] - bz[2] * bx[1], bz[2] * bx[0] - bz[0] * bx[2], bz[0] * bx[1] - bz[1] * bx[0]]
    return _dcm_to_quat(((bx[0], by[0], bz[0]), (bx[1], by[1], bz[1]), (bx[2], by[2], bz[2]))), n


def _dcm_to_quat(r: tuple) -> tuple:
    tr = r[0][0] + r[1][1] + r[2][2]
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q = (0.25 * s, (r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s)
    elif r[0][0] > r[1][1] and r[0][0] > r[2][2]:
        s = math.sqrt(1.0 + r[0][0] - r[1][1] - r[2][2]) * 2.0
        q = ((r[2][1] - r[1][2]) / s, 0.25 * s, (r[0][1] + r[1][0]) / s, (r[0][2] + r[2][0]) / s)
    elif r[1][1] > r[2][2]:
        s = math.sqrt(1.0 + r[1][1] - r[0][0] - r[2][2]) * 2.0
        q = ((r[0][2] - r[2][0]) / s, (r[0][1] + r[1][0]) / s, 0.25 * s, (r[1][2] + r[2][1]) / s)
    else:
        s = math.sqrt(1.0 + r[2][2] - r[0][0] - r[1][1]) * 2.0
        q = ((r[1][0] - r[0][1]) / s, (r[0][2] + r[2][0]) / s, (r[1][2] + r[2][1]) / s, 0.25 * s)
    return q if q[0] >= 0.0 else tuple(-x for x in q)


# ---------------------------------------------------------------------------------------------- take-off


DISARMED, SPOOLUP, READY_FOR_TAKEOFF, RAMPUP, FLIGHT = 0, 1, 2, 3, 5  #: takeoff_status_s TAKEOFF_STATE_*


class TakeoffHandling:
    """``TakeoffHandling``: the take-off state and the upward velocity limit of its ramp."""

    def __init__(self, spoolup_time_s: float, ramp_time_s: float, z_vel_p: float) -> None:
        self.state = DISARMED
        self.spoolup_time_s = spoolup_time_s
        self.ramp_time_s = ramp_time_s
        self.ramp_vz_init = -ONE_G / max(z_vel_p, 0.01)
        self.progress = 0.0
        self.armed_since_s: float | None = None

    def update_state(self, t_s: float, armed: bool, landed: bool, want_takeoff: bool) -> int:
        """``updateTakeoffState`` at sim time ``t_s``."""
        if armed and self.armed_since_s is None:
            self.armed_since_s = t_s
        if not armed:
            self.armed_since_s = None
        spooled = armed and self.armed_since_s is not None and t_s - self.armed_since_s >= self.spoolup_time_s - 1e-9
        s = self.state
        if s == DISARMED and armed:
            s = SPOOLUP
        if s == SPOOLUP and spooled:
            s = READY_FOR_TAKEOFF
        if s == READY_FOR_TAKEOFF and want_takeoff:
            s, self.progress = RAMPUP, 0.0
        if s == RAMPUP and self.progress >= 1.0 - 1e-9:
            s = FLIGHT
        if s == FLIGHT and landed:
            s = READY_FOR_TAKEOFF
        if not armed:
            s = DISARMED
        self.state = s
        return s

    def update_ramp(self, dt: float, takeoff_vz: float) -> float:
        """``updateRamp``: the upward velocity limit [m/s] (negative at the ramp's start: thrust from zero)."""
        limit = takeoff_vz
        if self.state < RAMPUP:
            limit = self.ramp_vz_init
        if self.state == RAMPUP:
            if self.ramp_time_s > dt:
                self.progress += dt / self.ramp_time_s
            else:
                self.progress = 1.0
            if self.progress < 1.0 - 1e-9:
                limit = self.ramp_vz_init + self.progress * (takeoff_vz - self.ramp_vz_init)
        return limit


# ---------------------------------------------------------------------------------------------- trajectory


def max_speed_from_distance(jerk: float, accel: float, distance: float, final_speed: float) -> float:
    """``math::trajectory::computeMaxSpeedFromDistance``: the speed from which a jerk- and acceleration-limited
    stop ends at ``final_speed`` within ``distance`` [m]."""
    b = 4.0 * accel * accel / jerk
    c = -2.0 * accel * distance - final_speed * final_speed
    return max(0.5 * (-b + math.sqrt(max(b * b - 4.0 * c, 0.0))), final_speed)


class Trajectory:
    """One axis of the flight task's smoothed setpoint: position, velocity and acceleration, jerk-limited."""

    def __init__(self) -> None:
        self.pos = self.vel = self.accel = 0.0

    def reset(self, pos: float, vel: float, accel: float = 0.0) -> None:
        self.pos, self.vel, self.accel = pos, vel, accel

    def update(self, target_vel: float, accel_max: float, jerk_max: float, dt: float) -> None:
        """Move the velocity towards ``target_vel`` with at most ``accel_max`` and ``jerk_max``."""
        err = target_vel - self.vel
        # the acceleration that still reaches the velocity without overshoot under the jerk limit
        want = math.copysign(min(math.sqrt(2.0 * jerk_max * abs(err)), accel_max), err)
        step = jerk_max * dt
        self.accel += min(max(want - self.accel, -step), step)
        if (err >= 0.0 and self.accel > 0.0 and self.accel * dt > err) or (
            err <= 0.0 and self.accel < 0.0 and self.accel * dt < err
        ):
            self.accel = err / dt  # the step that reaches the velocity, not past it
        self.pos += self.vel * dt + 0.5 * self.accel * dt * dt
        self.vel += self.accel * dt

    def toward(self, target_pos: float, vel_max: float, accel_max: float, jerk_max: float, dt: float) -> None:
        """Head for ``target_pos`` at most at ``vel_max``, stopping there."""
        dist = target_pos - self.pos
        speed = min(vel_max, max_speed_from_distance(jerk_max, accel_max, abs(dist), 0.0))
        self.update(math.copysign(speed, dist) if abs(dist) > 1e-4 else 0.0, accel_max, jerk_max, dt)
