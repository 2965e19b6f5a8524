"""ArduCopter 4.5's attitude controller (libraries/AC_AttitudeControl/AC_AttitudeControl.cpp), as GUIDED drives it,
on floats, SI units (rad, rad/s, rad/s^2), quaternions (w, x, y, z) body -> NED.

Its state is an **attitude target** q_t and its angular velocity ω_t (body frame of the target). Each step:

1. The input shapes ω_t (ATC_RATE_FF_ENAB = 1; with 0 the target jumps to the input and ω_t = 0):
   - body rates (``input_rate_bf_roll_pitch_yaw``): per axis ω_t <- shape(ω_t, ω_cmd), where ``shape_rate``
     (``input_shaping_ang_vel``) first moves towards ω_cmd by a square-root controller of gain 1/tc (tc the rate
     time constant; 0 skips it), then clips the change to ±a_max dt (a_max = ATC_ACCEL_R/P/Y_MAX; 0: no limit);
   - an attitude q_d with rates ω_d (``input_quaternion``): ω_d limited to ATC_RATE_*_MAX, then per axis
     ω_t <- shape_rate(ω_t, ω_d + sqrt_controller(e_i, 1/ATC_INPUT_TC, a_max)), limited to ATC_RATE_*_MAX, with e
     the rotation vector of q_t^-1 q_d (``input_shaping_angle``); q_d itself advances by ω_d dt (until the next
     setpoint replaces it).
2. ``attitude_controller_run_quat``: the error of the body q from q_t, split into a thrust-vector tilt (x, y) and a
   heading (z) rotation (``thrust_vector_rotation_angles``); the heading error is clipped to what saturates the yaw
   output (``inv_sqrt_controller(1/ATC_RAT_YAW_P, ATC_ANG_YAW_P, a_yaw/2)``, at most 45 deg) by moving q_t
   (``thrust_heading_rotation_angles``); the correction rate per axis is ``sqrt_controller(e_i, ATC_ANG_*_P,
   a_max/2)`` (a_max/2 within 40..720 deg/s^2 on roll and pitch, 10..120 on yaw; linear P where a_max is 0),
   limited to ATC_RATE_*_MAX; the rate demand is that plus ω_t rotated into the body frame; above 30 deg of tilt
   error the yaw feed-forward is faded out, above 60 deg the yaw demand is the measured yaw rate; then q_t
   advances by ω_t dt (feed-forward enabled).
3. The rate PIDs (``rate_control``) turn the demand and the gyro filtered at INS_GYRO_FILTER into the normalized
   roll, pitch and yaw outputs for the mixer (``motors``).

The mock runs all of it once per physics step (4 ms) where ArduPilot's loop runs at 400 Hz; the limits and filters
are per second, so the step changes only the discretisation.
"""

from __future__ import annotations

import math

import numpy as np

from funnelpilot.types import VehicleState
from funnelpilot.vehicle.kinematics import euler_to_quaternion
from sitl_mock.ardupilot.rate_control import RateControl
from sitl_mock.filters import Butterworth2
from sitl_mock.params import ParamTable
from sitl_mock.quaternion import from_axis_angle, from_euler, qinv, qmul, qnormalize, qrotate, to_axis_angle, yaw_of

DEG = math.pi / 180.0
#: AC_ATTITUDE_THRUST_ERROR_ANGLE: tilt error above which the yaw feed-forward is faded out [rad]
THRUST_ERROR_ANGLE_RAD = 30.0 * DEG
#: AC_ATTITUDE_YAW_MAX_ERROR_ANGLE: the largest heading error kept [rad]
YAW_MAX_ERROR_RAD = 45.0 * DEG
#: AC_ATTITUDE_ACCEL_RP_CONTROLLER_MIN/MAX_RADSS and _Y_: bounds of the angle controller's a_max/2 [rad/s^2]
ACCEL_RP_CONTROLLER_RAD_S2 = (40.0 * DEG, 720.0 * DEG)
ACCEL_Y_CONTROLLER_RAD_S2 = (10.0 * DEG, 120.0 * DEG)
UP = (0.0, 0.0, -1.0)  #: the thrust direction in any body frame (NED: up is -z)


def sqrt_controller(error: float, p: float, second_ord_lim: float, dt_s: float) -> float:
    """AP_Math ``sqrt_controller``: p error near 0, sqrt(2 lim (|error| - lim/(2 p^2))) beyond lim/p^2 (a
    constant-deceleration approach), sqrt(2 lim |error|) for p = 0, p error for lim <= 0; then at most |error|/dt
    (no overshoot within one step)."""
    if second_ord_lim <= 0.0:
        rate = error * p
    elif p == 0.0:
        rate = math.copysign(math.sqrt(2.0 * second_ord_lim * abs(error)), error) if error != 0.0 else 0.0
    else:
        linear_dist = second_ord_lim / (p * p)
        if error > linear_dist:
            rate = math.sqrt(2.0 * second_ord_lim * (error - 0.5 * linear_dist))
        elif error < -linear_dist:
            rate = -math.sqrt(2.0 * second_ord_lim * (-error - 0.5 * linear_dist))
        else:
            rate = error * p
    if dt_s > 0.0:
        bound = abs(error) / dt_s
        return min(max(rate, -bound), bound)
    return rate


def inv_sqrt_controller(output: float, p: float, d_max: float) -> float:
    """AP_Math ``inv_sqrt_controller``: the error at which ``sqrt_controller`` (no dt bound) gives ``output``."""
    if d_max > 0.0 and p == 0.0:
        return output * output / (2.0 * d_max)
    if d_max <= 0.0:
        return output / p if p != 0.0 else 0.0
    linear_velocity = d_max / p
    if abs(output) < linear_velocity:
        return output / p
    stopping = 0.5 * d_max / (p * p) + output * output / (2.0 * d_max)
    return stopping if output > 0.0 else -stopping


def shape_rate(target: float, desired: float, accel_max: float, dt_s: float, tc_s: float) -> float:
    """``input_shaping_ang_vel``: the next target rate [rad/s] from ``target`` towards ``desired``."""
    if tc_s > 0.0:
        desired = target + sqrt_controller(desired - target, 1.0 / max(tc_s, 0.01), 0.0, dt_s) * dt_s
    if accel_max > 0.0:
        step = accel_max * dt_s
        return min(max(desired, target - step), target + step)
    return desired


def shape_angle(
    error: float, tc_s: float, accel_max: float, target: float, desired: float, rate_max: float, dt_s: float
) -> float:
    """``input_shaping_angle``: the next target rate [rad/s] that brings the angle ``error`` [rad] to zero with
    deceleration ``accel_max`` and time constant ``tc_s``, on top of the ``desired`` rate."""
    desired += sqrt_controller(error, 1.0 / max(tc_s, 0.01), accel_max, dt_s)
    if rate_max > 0.0:
        desired = min(max(desired, -rate_max), rate_max)
    return shape_rate(target, desired, accel_max, dt_s, 0.0)


def ang_vel_limit(w: tuple, roll_max: float, pitch_max: float, yaw_max: float) -> tuple:
    """``ang_vel_limit``: a limit of 0 is no limit; roll and pitch both set are scaled together onto their
    ellipse; yaw on its own."""
    x, y, z = w
    if roll_max == 0.0 or pitch_max == 0.0:
        if roll_max != 0.0:
            x = min(max(x, -roll_max), roll_max)
        if pitch_max != 0.0:
            y = min(max(y, -pitch_max), pitch_max)
    else:
        length = math.hypot(x / roll_max, y / pitch_max)
        if length > 1.0:
            x, y = x / length, y / length
    if yaw_max != 0.0:
        z = min(max(z, -yaw_max), yaw_max)
    return (x, y, z)


def thrust_vector_rotation_angles(target: tuple, body: tuple) -> tuple:
    """(the thrust-vector correction quaternion, the error rotation vector (x, y tilt; z heading) [rad], the tilt
    angle [rad], the tilt error angle [rad]) of moving the attitude ``body`` to ``target``."""
    t_vec = qrotate(target, UP)
    b_vec = qrotate(body, UP)
    thrust_angle = math.acos(min(max(-b_vec[2], -1.0), 1.0))  # UP . b_vec
    cx = b_vec[1] * t_vec[2] - b_vec[2] * t_vec[1]
    cy = b_vec[2] * t_vec[0] - b_vec[0] * t_vec[2]
    cz = b_vec[0] * t_vec[1] - b_vec[1] * t_vec[0]
    dot = b_vec[0] * t_vec[0] + b_vec[1] * t_vec[1] + b_vec[2] * t_vec[2]
    error_angle = math.acos(min(max(dot, -1.0), 1.0))
    length = math.sqrt(cx * cx + cy * cy + cz * cz)
    axis = UP if length == 0.0 or error_angle == 0.0 else (cx / length, cy / length, cz / length)
    axis = qrotate(qinv(body), axis)
    correction = from_axis_angle((axis[0] * error_angle, axis[1] * error_angle, axis[2] * error_angle))
    tilt = to_axis_angle(correction)
    heading = to_axis_angle(qmul(qmul(qinv(correction), qinv(body)), target))
    return correction, (tilt[0], tilt[1], heading[2]), thrust_angle, error_angle


class AttitudeControl:
    """AC_AttitudeControl_Multi of one vehicle: the attitude target, the angle controller, the rate PIDs."""

    def __init__(self, params: ParamTable, dt_s: float) -> None:
        self.params = params
        self.dt_s = dt_s
        self.gyro_f = (0.0, 0.0, 0.0)  #: the filtered gyro of the last step [rad/s]
        self.rate = RateControl(params)
        self._version = -1
        self.attitude_target = (1.0, 0.0, 0.0, 0.0)  #: q_t (w, x, y, z)
        self.ang_vel_target = (0.0, 0.0, 0.0)  #: ω_t [rad/s], body frame of the target
        self.rate_demand = (0.0, 0.0, 0.0)  #: the rate PIDs' target [rad/s] of the last step
        self.thrust_error_angle = 0.0  #: [rad]
        self.limited = (False, False, False)  #: the motors limited these axes at the last output
        self._desired: tuple | None = None  #: input_quaternion's q_d, advanced between setpoints
        self._desired_from: object = None  #: the setpoint's quaternion q_d came from
        self._read_params()

    # --------------------------------------------------------------------- parameters in SI

    def _read_params(self) -> None:
        p = self.params
        self.ff_enabled = p["ATC_RATE_FF_ENAB"] != 0.0
        self.accel_max = tuple(p[n] * 0.01 * DEG for n in ("ATC_ACCEL_R_MAX", "ATC_ACCEL_P_MAX", "ATC_ACCEL_Y_MAX"))
        self.rate_max = tuple(p[n] * DEG for n in ("ATC_RATE_R_MAX", "ATC_RATE_P_MAX", "ATC_RATE_Y_MAX"))
        self.angle_p = (p["ATC_ANG_RLL_P"], p["ATC_ANG_PIT_P"], p["ATC_ANG_YAW_P"])
        self.input_tc = p["ATC_INPUT_TC"]
        self.rate_tc = (0.0, 0.0, 0.0)  # _rate_rp_tc, _rate_y_tc: set by ACRO only, 0 in GUIDED
        a = self.accel_max
        lo, hi = ACCEL_RP_CONTROLLER_RAD_S2
        ylo, yhi = ACCEL_Y_CONTROLLER_RAD_S2
        self.angle_accel = (min(max(a[0] / 2, lo), hi), min(max(a[1] / 2, lo), hi), min(max(a[2] / 2, ylo), yhi))
        yaw_rate_p = p["ATC_RAT_YAW_P"]
        self.heading_error_max = (
            min(inv_sqrt_controller(1.0 / yaw_rate_p, self.angle_p[2], self.angle_accel[2]), YAW_MAX_ERROR_RAD)
            if yaw_rate_p != 0.0
            else math.inf
        )
        cutoff = p["INS_GYRO_FILTER"]
        if self._version < 0 or cutoff != self._gyro_cutoff:
            self._gyro_cutoff = cutoff
            self.gyro_filters = tuple(Butterworth2(1.0 / self.dt_s, cutoff) for _ in range(3))
        self._version = p.version

    # --------------------------------------------------------------------- state

    def reset(self, state: VehicleState | None) -> None:
        """``relax_attitude_controllers``: the target is the attitude, its rate the gyro, the PIDs reset."""
        if state is not None:
            self.attitude_target = tuple(euler_to_quaternion(state.euler_rad).tolist())
            self.ang_vel_target = tuple(state.body_rates_rad_s.tolist())
        self.thrust_error_angle = 0.0
        self._desired = self._desired_from = None
        self.limited = (False, False, False)
        self.rate.reset()
        for f in self.gyro_filters:
            f.reset()

    def level_at_target_yaw(self) -> tuple:
        """Level at the attitude target's yaw (the guided hold of ``angle_control_start`` and the timeout)."""
        return from_euler(0.0, 0.0, yaw_of(self.attitude_target))

    @property
    def attitude_target_q(self) -> np.ndarray:
        return np.array(self.attitude_target)

    @property
    def rate_demand_rad_s(self) -> np.ndarray:
        return np.array(self.rate_demand)

    # --------------------------------------------------------------------- one step

    def filter_gyro(self, gyro: tuple) -> tuple:
        """The INS gyro (INS_GYRO_FILTER, a 2nd-order Butterworth) of this step's sample [rad/s]: what the rate PIDs
        use and ATTITUDE reports (``ahrs.get_gyro``)."""
        if self._version != self.params.version:
            self._read_params()
        f0, f1, f2 = self.gyro_filters
        self.gyro_f = (f0.apply(gyro[0]), f1.apply(gyro[1]), f2.apply(gyro[2]))
        return self.gyro_f

    def sense_state(self) -> tuple | None:
        """What ``filter_gyro`` changes, for ``set_sense_state``; None when its next call would re-read changed
        parameters first."""
        if self._version != self.params.version:
            return None
        f0, f1, f2 = self.gyro_filters
        return f0.state(), f1.state(), f2.state(), self.gyro_f

    def set_sense_state(self, state: tuple) -> None:
        f0, f1, f2 = self.gyro_filters
        f0.set_state(state[0])
        f1.set_state(state[1])
        f2.set_state(state[2])
        self.gyro_f = state[3]

    def update(self, body: tuple, q_sp, rates, dt_s: float) -> tuple[float, float, float]:
        """The rate PIDs' (roll, pitch, yaw) outputs for this step, at the body attitude (w, x, y, z), for the
        setpoint's attitude (w, x, y, z) or None (rates only) and body rates [rad/s] or None (zero); call
        ``filter_gyro`` first."""
        gyro = self.gyro_f
        if rates is None:
            cmd = (0.0, 0.0, 0.0)
        elif type(rates) is np.ndarray and rates.ndim == 1 and rates.dtype == np.float64:
            cmd = tuple(rates.tolist())  # the same floats, without a generator expression
        else:
            cmd = tuple(float(x) for x in rates)
        if q_sp is None:
            self._input_rate_bf(cmd, dt_s)
        else:
            self._input_quaternion(q_sp, cmd, dt_s)
        self.rate_demand = self._run_quat(body, gyro, dt_s)
        return self.rate.update(self.rate_demand, gyro, dt_s, self.limited)

    def _input_rate_bf(self, cmd: tuple, dt_s: float) -> None:
        """``input_rate_bf_roll_pitch_yaw``."""
        self._desired = self._desired_from = None
        if self.ff_enabled:
            a, tc, w = self.accel_max, self.rate_tc, self.ang_vel_target
            self.ang_vel_target = (
                shape_rate(w[0], cmd[0], a[0], dt_s, tc[0]),
                shape_rate(w[1], cmd[1], a[1], dt_s, tc[1]),
                shape_rate(w[2], cmd[2], a[2], dt_s, tc[2]),
            )
        else:
            update = from_axis_angle((cmd[0] * dt_s, cmd[1] * dt_s, cmd[2] * dt_s))
            self.attitude_target = qnormalize(qmul(self.attitude_target, update))
            self.ang_vel_target = (0.0, 0.0, 0.0)

    def _input_quaternion(self, q_sp, cmd: tuple, dt_s: float) -> None:
        """``input_quaternion``: q_d is the setpoint's attitude, advanced by its rates until the next one."""
        if q_sp is not self._desired_from:
            self._desired_from = q_sp
            self._desired = tuple(float(x) for x in q_sp)
        desired = self._desired
        error = to_axis_angle(qmul(qinv(self.attitude_target), desired))
        rmax = self.rate_max
        cmd = ang_vel_limit(cmd, *rmax)
        if self.ff_enabled:
            a, tc, w = self.accel_max, self.input_tc, self.ang_vel_target
            wrap = math.remainder
            self.ang_vel_target = (
                shape_angle(wrap(error[0], 2 * math.pi), tc, a[0], w[0], cmd[0], rmax[0], dt_s),
                shape_angle(wrap(error[1], 2 * math.pi), tc, a[1], w[1], cmd[1], rmax[1], dt_s),
                shape_angle(wrap(error[2], 2 * math.pi), tc, a[2], w[2], cmd[2], rmax[2], dt_s),
            )
        else:
            self.attitude_target = desired
            self.ang_vel_target = cmd
        self._desired = qnormalize(qmul(desired, from_axis_angle((cmd[0] * dt_s, cmd[1] * dt_s, cmd[2] * dt_s))))

    def _run_quat(self, body: tuple, gyro: tuple, dt_s: float) -> tuple:
        """``attitude_controller_run_quat``: the rate demand [rad/s]; advances the target."""
        target = self.attitude_target
        correction, error, _, error_angle = thrust_vector_rotation_angles(target, body)
        self.thrust_error_angle = error_angle
        ex, ey, ez = error
        limit = self.heading_error_max
        if self.angle_p[2] != 0.0 and abs(ez) > limit:  # thrust_heading_rotation_angles: the heading error clip
            ez = min(max(math.remainder(ez, 2 * math.pi), -limit), limit)
            target = qmul(qmul(body, correction), from_axis_angle((0.0, 0.0, ez)))
        p, acc = self.angle_p, self.angle_accel
        corr = (
            sqrt_controller(ex, p[0], acc[0], dt_s) if self.accel_max[0] != 0.0 else p[0] * ex,
            sqrt_controller(ey, p[1], acc[1], dt_s) if self.accel_max[1] != 0.0 else p[1] * ey,
            sqrt_controller(ez, p[2], acc[2], dt_s) if self.accel_max[2] != 0.0 else p[2] * ez,
        )
        dx, dy, dz = ang_vel_limit(corr, *self.rate_max)
        ff = qrotate(qmul(qinv(body), target), self.ang_vel_target)  # the target's rate in the body frame
        if error_angle > 2.0 * THRUST_ERROR_ANGLE_RAD:
            demand = (dx, dy, gyro[2])
        elif error_angle > THRUST_ERROR_ANGLE_RAD:
            scale = 1.0 - (error_angle - THRUST_ERROR_ANGLE_RAD) / THRUST_ERROR_ANGLE_RAD
            z = dz + ff[2]
            demand = (dx + ff[0] * scale, dy + ff[1] * scale, gyro[2] * (1.0 - scale) + z * scale)
        else:
            demand = (dx + ff[0], dy + ff[1], dz + ff[2])
        if self.ff_enabled:
            w = self.ang_vel_target
            target = qmul(target, from_axis_angle((w[0] * dt_s, w[1] * dt_s, w[2] * dt_s)))
        self.attitude_target = qnormalize(target)
        return demand
