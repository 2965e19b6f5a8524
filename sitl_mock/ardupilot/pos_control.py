"""ArduCopter 4.5's position controller (libraries/AC_AttitudeControl/AC_PosControl.cpp), SI units (m, m/s, m/s^2;
ArduPilot's cm are converted where the parameters are read), z up as ArduPilot's inertial nav has it. Pure.

**Vertical** (``update_z_controller``): the target path (pos_target, vel_desired, accel_desired) is shaped by the
mode's input (``input_vel_accel_z`` for a climb rate, ``input_pos_vel_accel_z`` for a height, ``shaping``), with
the speed limits of ``set_max_speed_accel_z`` and jerk PSC_JERK_Z; then

    vel_target   = sqrt_controller(pos_target - z, PSC_POSZ_P, accel limit)       (AC_P_1D, error limited to the
                   correction speeds of ``set_correction_speed_accel_z``) + vel_desired
    accel_target = PID_basic(vel_target - vz; PSC_VELZ_P/I/IMAX, error filter PSC_VELZ_FLTE) + accel_desired
    throttle     = MOT_THST_HOVER + 0.1 PID(accel_target - az; PSC_ACCZ_P/I/D/IMAX, filters PSC_ACCZ_FLT*)
                   (ArduPilot: 0.001 per cm/s^2; IMAX raised to 1000 MOT_THST_HOVER cm/s^2 when smaller)

the integrators held against the motors' throttle limits. ``init_z_controller`` starts the path at the current
height and climb rate and sets the acceleration integrator so the throttle continues from the one in use;
``relax_z_controller`` does that and decays the integrator towards a throttle (0: the throttle decays to zero)
with POSCONTROL_RELAX_TC 0.16 s.

**Horizontal** (``update_xy_controller``): the same cascade with PSC_POSXY_P, the velocity PID PSC_VELXY_P/I/D/
IMAX (filters PSC_VELXY_FLTE/FLTD) and the acceleration turned into lean angles (``accel_to_lean_angles``),
limited to ANGLE_MAX. Each axis is shaped on its own here (ArduPilot shapes the 2-D vector: the same for a stop
along one direction).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from sitl_mock.ardupilot.attitude_control import inv_sqrt_controller, sqrt_controller
from sitl_mock.ardupilot.rate_control import RatePid
from sitl_mock.ardupilot.shaping import shape_pos_vel_accel, shape_vel_accel, update_pos_vel_accel
from sitl_mock.filters import lowpass_alpha

GRAVITY = 9.80665  #: GRAVITY_MSS [m/s^2]
RELAX_TC_S = 0.16  #: POSCONTROL_RELAX_TC
OVERSPEED_GAIN_Z = 2.0  #: POSCONTROL_OVERSPEED_GAIN_Z
THROTTLE_CUTOFF_HZ = 2.0  #: POSCONTROL_THROTTLE_CUTOFF_FREQ_HZ
#: AC_PosControl's defaults before a mode sets its own: speeds down/up [m/s], acceleration [m/s^2]
SPEED_DOWN, SPEED_UP, ACCEL_Z = 1.5, 2.5, 2.5
#: the accel PID's output per m/s^2 of error (0.001 throttle per cm/s^2)
ACCEL_TO_THROTTLE = 0.1


class PosControlParams(NamedTuple):
    """PSC_* (and ANGLE_MAX) in SI."""

    posz_p: float = 1.0
    velz_p: float = 5.0
    velz_i: float = 0.0
    velz_imax: float = 10.0  #: [m/s^2]
    velz_flte_hz: float = 5.0
    accz_p: float = 0.5
    accz_i: float = 1.0
    accz_d: float = 0.0
    accz_imax: float = 8.0  #: [m/s^2]
    accz_fltt_hz: float = 0.0
    accz_flte_hz: float = 20.0
    accz_fltd_hz: float = 0.0
    jerk_z: float = 5.0  #: [m/s^3]
    posxy_p: float = 1.0
    velxy_p: float = 2.0
    velxy_i: float = 1.0
    velxy_d: float = 0.5
    velxy_imax: float = 10.0  #: [m/s^2]
    velxy_flte_hz: float = 5.0
    velxy_fltd_hz: float = 5.0
    jerk_xy: float = 5.0  #: [m/s^3]
    angle_max_rad: float = math.radians(30.0)  #: ANGLE_MAX


class BasicPid:
    """``AC_PID_Basic``: error filter, derivative filter, integrator held against the limit it would deepen."""

    __slots__ = ("p", "i", "d", "imax", "flt_e", "flt_d", "error", "derivative", "integrator", "reset_pending")

    def __init__(self, p: float, i: float, d: float, imax: float, flt_e: float, flt_d: float) -> None:
        self.p, self.i, self.d, self.imax, self.flt_e, self.flt_d = p, i, d, imax, flt_e, flt_d
        self.error = self.derivative = self.integrator = 0.0
        self.reset_pending = True

    def update(self, target: float, measurement: float, dt: float, limit_neg: bool, limit_pos: bool) -> float:
        if self.reset_pending:
            self.reset_pending = False
            self.error = target - measurement
            self.derivative = 0.0
        else:
            last = self.error
            self.error += lowpass_alpha(dt, self.flt_e) * ((target - measurement) - self.error)
            if dt > 0.0:
                self.derivative += lowpass_alpha(dt, self.flt_d) * ((self.error - last) / dt - self.derivative)
        if self.i != 0.0:
            if not ((limit_neg and self.error < 0.0) or (limit_pos and self.error > 0.0)):
                self.integrator = min(max(self.integrator + self.error * self.i * dt, -self.imax), self.imax)
        else:
            self.integrator = 0.0
        return self.error * self.p + self.derivative * self.d + self.integrator


class AccelPid(RatePid):
    """The vertical acceleration's ``AC_PID`` (the rate PIDs' class) with ``set_integrator`` and
    ``relax_integrator``."""

    __slots__ = ()

    def relax_integrator(self, target: float, dt: float, tc: float) -> None:
        """``relax_integrator``: move the integrator towards ``target`` with time constant ``tc`` [s]."""
        self.reset_pending = True
        if dt > 0.0:
            self.integrator += (target - self.integrator) * (dt / (dt + tc))


class ZController:
    """AC_PosControl's vertical axis (z up, SI)."""

    def __init__(self, params: PosControlParams, dt_s: float) -> None:
        self.dt_s = float(dt_s)
        self.pos_target = self.vel_desired = self.accel_desired = 0.0
        self.vel_target = self.accel_target = 0.0
        self.limit = 0.0  #: _limit_vector.z: +1 throttle at its top, -1 at its bottom
        self.vel_max_down, self.vel_max_up, self.accel_max = -SPEED_DOWN, SPEED_UP, ACCEL_Z
        self.jerk_max = params.jerk_z
        self.pos_error = 0.0
        self.vel_pid = BasicPid(0, 0, 0, 0, 0, 0)
        self.accel_pid = AccelPid()
        self.set_params(params)
        self.set_correction_speed_accel(SPEED_DOWN, SPEED_UP, ACCEL_Z)

    def set_params(self, p: PosControlParams) -> None:
        self.params = p
        v = self.vel_pid
        v.p, v.i, v.d, v.imax, v.flt_e, v.flt_d = p.velz_p, p.velz_i, 0.0, p.velz_imax, p.velz_flte_hz, 5.0
        a = self.accel_pid
        a.p, a.i, a.d, a.ff, a.imax = p.accz_p, p.accz_i, p.accz_d, 0.0, p.accz_imax
        a.flt_t, a.flt_e, a.flt_d = p.accz_fltt_hz, p.accz_flte_hz, p.accz_fltd_hz
        a._alphas = (-1.0, 1.0, 1.0, 1.0)
        self.set_max_speed_accel(-self.vel_max_down, self.vel_max_up, self.accel_max)

    def set_max_speed_accel(self, speed_down: float, speed_up: float, accel: float) -> None:
        """``set_max_speed_accel_z``: speeds [m/s] (down as a magnitude), acceleration [m/s^2]; jerk PSC_JERK_Z,
        at most min(g, accel) 2 pi f / 5 of the accel PID's target and error filters."""
        if speed_down != 0.0:
            self.vel_max_down = -abs(speed_down)
        if speed_up > 0.0:
            self.vel_max_up = speed_up
        if accel > 0.0:
            self.accel_max = accel
        jerk = self.params.jerk_z
        for f in (self.params.accz_fltt_hz, self.params.accz_flte_hz):
            if f > 0.0:
                jerk = min(jerk, min(GRAVITY, self.accel_max) * 2.0 * math.pi * f / 5.0)
        self.jerk_max = jerk

    def set_correction_speed_accel(self, speed_down: float, speed_up: float, accel: float) -> None:
        """``set_correction_speed_accel_z``: the position P's output limits (AC_P_1D ``set_limits``)."""
        kp = self.params.posz_p
        self.d1_max = accel if accel > 0.0 else 0.0
        self.err_min = inv_sqrt_controller(-abs(speed_down), kp, self.d1_max) if kp > 0.0 and speed_down else 0.0
        self.err_max = inv_sqrt_controller(speed_up, kp, self.d1_max) if kp > 0.0 and speed_up > 0.0 else 0.0

    def _overspeed_gain(self) -> float:
        if self.vel_desired < self.vel_max_down and self.vel_max_down != 0.0:
            return OVERSPEED_GAIN_Z * self.vel_desired / self.vel_max_down
        if self.vel_desired > self.vel_max_up and self.vel_max_up != 0.0:
            return OVERSPEED_GAIN_Z * self.vel_desired / self.vel_max_up
        return 1.0

    def init(self, z: float, vz: float, az: float, throttle_in: float, hover: float) -> None:
        """``init_z_controller`` at height ``z``, climb rate ``vz``, acceleration ``az`` (all up)."""
        self.pos_target = z
        self.vel_desired = self.vel_target = vz
        self.vel_pid.reset_pending = True
        self.vel_pid.integrator = 0.0
        self.accel_desired = self.accel_target = min(max(az, -self.accel_max), self.accel_max)
        self.accel_pid.reset_pending = True
        self.accel_pid.integrator = (throttle_in - hover) / ACCEL_TO_THROTTLE - self.params.accz_p * (
            self.accel_target - az
        )

    def relax(self, z: float, vz: float, az: float, throttle_in: float, hover: float, throttle: float = 0.0) -> None:
        """``relax_z_controller``: init, then the integrator decays towards ``throttle``."""
        self.init(z, vz, az, throttle_in, hover)
        self.accel_pid.relax_integrator((throttle - hover) / ACCEL_TO_THROTTLE, self.dt_s, RELAX_TC_S)

    def input_vel_accel(self, vel: float, accel: float = 0.0, limit_output: bool = True) -> None:
        """``input_vel_accel_z`` (``set_pos_target_z_from_climb_rate_cm``): follow a climb rate [m/s]."""
        gain = self._overspeed_gain()
        accel_max, jerk = self.accel_max * gain, self.jerk_max * gain
        dt = self.dt_s
        self.pos_target, self.vel_desired = update_pos_vel_accel(
            self.pos_target, self.vel_desired, self.accel_desired, dt, self.limit, self.pos_error, self.vel_pid.error
        )
        self.accel_desired = shape_vel_accel(
            vel, accel, self.vel_desired, self.accel_desired, -min(max(accel_max, 0.0), 7.5), accel_max, jerk, dt,
            limit_output,
        )  # fmt: skip

    def land_at_climb_rate(self, vel: float, ignore_descent_limit: bool) -> None:
        """``land_at_climb_rate_cm``: a climb rate that keeps descending against the throttle's lower limit."""
        if ignore_descent_limit:
            self.limit = max(self.limit, 0.0)
        self.input_vel_accel(vel)

    def input_pos_vel_accel(self, pos: float, vel: float = 0.0, accel: float = 0.0, limit_output: bool = True) -> None:
        """``input_pos_vel_accel_z``: head for height ``pos`` [m] (arriving with ``vel``)."""
        gain = self._overspeed_gain()
        accel_max, jerk = self.accel_max * gain, self.jerk_max * gain
        dt = self.dt_s
        self.pos_target, self.vel_desired = update_pos_vel_accel(
            self.pos_target, self.vel_desired, self.accel_desired, dt, self.limit, self.pos_error, self.vel_pid.error
        )
        self.accel_desired = shape_pos_vel_accel(
            pos, vel, accel, self.pos_target, self.vel_desired, self.accel_desired, self.vel_max_down,
            self.vel_max_up, -min(max(accel_max, 0.0), 7.5), accel_max, jerk, dt, limit_output,
        )  # fmt: skip

    def update(self, z: float, vz: float, az: float, hover: float, limit_lower: bool, limit_upper: bool) -> float:
        """``update_z_controller``: the throttle [0..1] for height ``z``, climb ``vz``, acceleration ``az`` (up)."""
        p = self.params
        error = self.pos_target - z
        if self.err_min < 0.0 and error < self.err_min:
            error = self.err_min
            self.pos_target = z + error
        elif self.err_max > 0.0 and error > self.err_max:
            error = self.err_max
            self.pos_target = z + error
        self.pos_error = error
        self.vel_target = sqrt_controller(error, p.posz_p, self.d1_max, 0.0) + self.vel_desired
        self.accel_target = self.vel_pid.update(self.vel_target, vz, self.dt_s, limit_lower, limit_upper)
        self.accel_target += self.accel_desired
        if hover / ACCEL_TO_THROTTLE > self.accel_pid.imax:
            self.accel_pid.imax = hover / ACCEL_TO_THROTTLE
        thr = self.accel_pid.update(self.accel_target, az, self.dt_s, limit_lower or limit_upper)
        throttle = thr * ACCEL_TO_THROTTLE + hover
        self.limit = 1.0 if limit_upper else (-1.0 if limit_lower else 0.0)
        return throttle


class XYController:
    """AC_PosControl's horizontal axes (north, east), SI."""

    def __init__(self, params: PosControlParams, dt_s: float) -> None:
        self.dt_s = float(dt_s)
        self.params = params
        self.pos_target = [0.0, 0.0]
        self.vel_desired = [0.0, 0.0]
        self.accel_desired = [0.0, 0.0]
        self.accel_target = [0.0, 0.0]
        self.pids = (BasicPid(0, 0, 0, 0, 0, 0), BasicPid(0, 0, 0, 0, 0, 0))
        self.set_params(params)

    def set_params(self, p: PosControlParams) -> None:
        self.params = p
        for pid in self.pids:
            pid.p, pid.i, pid.d, pid.imax = p.velxy_p, p.velxy_i, p.velxy_d, p.velxy_imax
            pid.flt_e, pid.flt_d = p.velxy_flte_hz, p.velxy_fltd_hz

    @property
    def accel_max(self) -> float:
        return GRAVITY * math.tan(self.params.angle_max_rad)

    def init(self, pos: tuple[float, float], vel: tuple[float, float]) -> None:
        """``init_xy_controller``: the target at the current position and velocity, the integrators set so the
        acceleration target continues."""
        for k in range(2):
            self.pos_target[k] = pos[k]
            self.vel_desired[k] = vel[k]
            self.accel_desired[k] = 0.0
            pid = self.pids[k]
            pid.reset_pending = True
            pid.integrator = self.accel_target[k]

    def relax(self, pos: tuple[float, float], vel: tuple[float, float]) -> None:
        """``relax_velocity_controller_xy``: the acceleration target decays, then init."""
        decay = 1.0 - self.dt_s / (self.dt_s + RELAX_TC_S)
        self.accel_target = [a * decay for a in self.accel_target]
        self.init(pos, vel)

    def input_vel_accel(self, vel: tuple[float, float], accel_max: float, jerk_max: float) -> None:
        """``input_vel_accel_xy`` towards the velocity ``vel`` [m/s] with the mode's acceleration and jerk."""
        dt = self.dt_s
        for k in range(2):
            self.pos_target[k], self.vel_desired[k] = update_pos_vel_accel(
                self.pos_target[k], self.vel_desired[k], self.accel_desired[k], dt, 0.0, 0.0, 0.0
            )
            self.accel_desired[k] = shape_vel_accel(
                vel[k], 0.0, self.vel_desired[k], self.accel_desired[k], -accel_max, accel_max, jerk_max, dt, True
            )

    def update(self, pos: tuple[float, float], vel: tuple[float, float]) -> tuple[float, float]:
        """``update_xy_controller``: the acceleration target (north, east) [m/s^2], limited to ANGLE_MAX's."""
        p = self.params
        out = []
        for k in range(2):
            vel_target = (self.pos_target[k] - pos[k]) * p.posxy_p + self.vel_desired[k]
            a = self.pids[k].update(vel_target, vel[k], self.dt_s, False, False) + self.accel_desired[k]
            out.append(a)
        norm = math.hypot(*out)
        if norm > self.accel_max:
            out = [a * self.accel_max / norm for a in out]
        self.accel_target = out
        return out[0], out[1]


def thrust_attitude(accel_ne: tuple[float, float], yaw_rad: float) -> tuple[float, float]:
    """``accel_to_lean_angles``: (roll, pitch) [rad] giving a horizontal acceleration (north, east) [m/s^2] at
    heading ``yaw_rad``."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    forward = accel_ne[0] * c + accel_ne[1] * s
    right = -accel_ne[0] * s + accel_ne[1] * c
    pitch = math.atan(-forward / GRAVITY)
    roll = math.atan(right * math.cos(pitch) / GRAVITY)
    return roll, pitch
