"""PX4 v1.17's multicopter controllers below an offboard setpoint, per 250 Hz tick, on floats, SI units.

Gyro (``sensors/vehicle_angular_velocity``): a 2nd-order Butterworth at IMU_GYRO_CUTOFF gives the rate omega_f
that the rate loop uses and ATTITUDE reports; the angular acceleration is the backward difference of omega_f,
low-passed (first order) at IMU_DGYRO_CUTOFF.

Attitude (``mc_att_control``, ``AttitudeControl::update``; only for an attitude setpoint whose roll and pitch rates
are ignored: with them, the MAVLink receiver's body rates, published on every message, are what the rate loop
flies): the thrust axis is tilted onto the setpoint's first (the reduced attitude), then a share MC_YAW_WEIGHT of
the remaining heading error is added; the rate setpoint is (MC_ROLL_P, MC_PITCH_P, MC_YAW_P / weight) times twice
the vector part of the error quaternion, plus the setpoint's yaw rate about the world z axis, clipped to
MC_*RATE_MAX.

Rates (``mc_rate_control``, ``RateControl::update``), per axis with K the MC_*RATE_K ideal-form factor:

    tau = K P e + I - K D a + FF omega_sp,        e = omega_sp - omega_f

I is taken before this tick's update: I += max(0, 1 - (e / 400 deg/s)^2) K I e dt, clipped to +-MC_*R_INT_LIM,
with e not let past 0 in the direction the allocator reported saturated (its status is read every second tick,
as the allocator publishes it every 5 ms). A non-finite setpoint axis flies omega_f (``Px4Autopilot.control`` puts
an ignored yaw rate there itself: omega_f of the tick its setpoint arrived, held). The yaw torque is low-passed at
MC_YAW_TQ_CUTOFF (the largest lag on yaw). Then the allocation (``allocation``).
"""

from __future__ import annotations

import math

from sitl_mock.filters import Butterworth2, lowpass_alpha
from sitl_mock.params import ParamTable
from sitl_mock.px4.allocation import allocate, allocated, quantized
from sitl_mock.px4.params import HARD_RATE_LIMIT_DEG_S
from sitl_mock.quaternion import qinv, qmul, qnormalize, qrotate

DEG = math.pi / 180.0
#: Rate error at which the integrator's i-factor reaches 0 [rad/s] (``updateIntegral``)
I_FACTOR_RATE_RAD_S = 400.0 * DEG
AXES = ("ROLL", "PITCH", "YAW")
INT_LIMITS = ("MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM")
RATE_LIMITS = ("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX")
E_Z = (0.0, 0.0, 1.0)  #: the body z axis (down)


def quat_between(src: tuple, dst: tuple) -> tuple:
    """The shortest rotation taking the unit vector ``src`` to ``dst`` (matrix::Quaternion(src, dst))."""
    cx = src[1] * dst[2] - src[2] * dst[1]
    cy = src[2] * dst[0] - src[0] * dst[2]
    cz = src[0] * dst[1] - src[1] * dst[0]
    dot = src[0] * dst[0] + src[1] * dst[1] + src[2] * dst[2]
    if math.sqrt(cx * cx + cy * cy + cz * cz) < 1e-5 and dot < 0.0:  # opposite: about the least aligned axis
        a = (abs(src[0]), abs(src[1]), abs(src[2]))
        axis = (1.0, 0.0, 0.0) if a[0] < a[1] and a[0] < a[2] else ((0.0, 1.0, 0.0) if a[1] < a[2] else E_Z)
        cx = src[1] * axis[2] - src[2] * axis[1]
        cy = src[2] * axis[0] - src[0] * axis[2]
        cz = src[0] * axis[1] - src[1] * axis[0]
        return qnormalize((0.0, cx, cy, cz))
    return qnormalize((dot + 1.0, cx, cy, cz))


def canonical(q: tuple) -> tuple:
    """q with a non-negative scalar part."""
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


class Px4Control:
    """mc_att_control + mc_rate_control + control_allocator of one vehicle, and the gyro filters before them."""

    def __init__(self, params: ParamTable, dt_s: float, columns: tuple) -> None:
        self.params = params
        self.dt_s = dt_s
        self.columns = columns
        self._version = -1
        self._read_params()
        self.reset()

    def _read_params(self) -> None:
        p = self.params
        k = [p[f"MC_{a}RATE_K"] for a in AXES]
        self.kp = tuple(k[i] * p[f"MC_{a}RATE_P"] for i, a in enumerate(AXES))
        self.ki = tuple(k[i] * p[f"MC_{a}RATE_I"] for i, a in enumerate(AXES))
        self.kd = tuple(k[i] * p[f"MC_{a}RATE_D"] for i, a in enumerate(AXES))
        self.kff = tuple(p[f"MC_{a}RATE_FF"] for a in AXES)
        self.int_limit = tuple(p[n] for n in INT_LIMITS)
        self.yaw_alpha = lowpass_alpha(self.dt_s, p["MC_YAW_TQ_CUTOFF"])
        self.accel_alpha = lowpass_alpha(self.dt_s, p["IMU_DGYRO_CUTOFF"])
        weight = min(max(p["MC_YAW_WEIGHT"], 0.0), 1.0)
        yaw_p = p["MC_YAW_P"] / weight if weight > 1e-4 else p["MC_YAW_P"]
        self.yaw_weight = weight
        self.att_p = (p["MC_ROLL_P"], p["MC_PITCH_P"], yaw_p)
        deg = [p[n] for n in RATE_LIMITS]
        self.rate_max = tuple((d if 0.0 < d < HARD_RATE_LIMIT_DEG_S else HARD_RATE_LIMIT_DEG_S) * DEG for d in deg)
        cutoff, sample_hz = p["IMU_GYRO_CUTOFF"], 1.0 / self.dt_s
        if self._version < 0 or cutoff != self._gyro_cutoff:
            self._gyro_cutoff = cutoff
            self.gyro_filters = tuple(Butterworth2(sample_hz, cutoff) for _ in range(3))
        self._version = p.version

    def reset(self) -> None:
        """Disarmed (PX4 resets the integrator every tick while disarmed) or a reboot: everything from zero."""
        self.integral = [0.0, 0.0, 0.0]
        self.yaw_torque = 0.0  #: the yaw torque after the low-pass
        self.accel = (0.0, 0.0, 0.0)  #: the filtered angular acceleration [rad/s^2]
        self.rate_f: tuple | None = None  #: omega_f of the last tick [rad/s]
        self.sat_pos = [False, False, False]
        self.sat_neg = [False, False, False]
        self.tick = 0
        self.landed = False  #: the land detector's landed or maybe landed: the integrators hold (``update(landed)``)
        self.rate_sp = (0.0, 0.0, 0.0)  #: the rate setpoint flown [rad/s]
        self.torque_sp = (0.0, 0.0, 0.0)
        for f in self.gyro_filters:
            f.reset()

    def filter_gyro(self, gyro: tuple) -> tuple:
        """omega_f and the filtered acceleration of this tick's gyro sample [rad/s]; returns omega_f."""
        if self._version != self.params.version:
            self._read_params()
        f0, f1, f2 = self.gyro_filters
        w = (f0.apply(gyro[0]), f1.apply(gyro[1]), f2.apply(gyro[2]))
        prev = self.rate_f
        if prev is not None:
            b, a, h = self.accel_alpha, self.accel, self.dt_s
            self.accel = (
                a[0] + b * ((w[0] - prev[0]) / h - a[0]),
                a[1] + b * ((w[1] - prev[1]) / h - a[1]),
                a[2] + b * ((w[2] - prev[2]) / h - a[2]),
            )
        self.rate_f = w
        return w

    def sense_state(self) -> tuple | None:
        """What ``filter_gyro`` changes, for ``set_sense_state``; None when its next call would re-read changed
        parameters first."""
        if self._version != self.params.version:
            return None
        f0, f1, f2 = self.gyro_filters
        return f0.state(), f1.state(), f2.state(), self.rate_f, self.accel

    def set_sense_state(self, state: tuple) -> None:
        f0, f1, f2 = self.gyro_filters
        f0.set_state(state[0])
        f1.set_state(state[1])
        f2.set_state(state[2])
        self.rate_f, self.accel = state[3], state[4]

    def attitude_rates(self, q: tuple, q_sp: tuple, yaw_rate_ff: float) -> tuple:
        """``AttitudeControl::update``: the rate setpoint [rad/s] for the attitude ``q`` and its setpoint (unit
        quaternions), plus ``yaw_rate_ff`` [rad/s] about the world z axis (NaN: none)."""
        z = qrotate(q, E_Z)
        z_d = qrotate(q_sp, E_Z)
        tilt = quat_between(z, z_d)
        q_red = q_sp if abs(tilt[1]) > 1.0 - 1e-5 or abs(tilt[2]) > 1.0 - 1e-5 else qmul(tilt, q)
        q_mix = canonical(qmul(qinv(q_red), q_sp))
        w = self.yaw_weight
        mw = min(max(q_mix[0], -1.0), 1.0)
        mz = min(max(q_mix[3], -1.0), 1.0)
        q_sp = qmul(q_red, (math.cos(w * math.acos(mw)), 0.0, 0.0, math.sin(w * math.asin(mz))))
        q_e = canonical(qmul(qinv(q), q_sp))
        k = self.att_p
        rates = [2.0 * k[0] * q_e[1], 2.0 * k[1] * q_e[2], 2.0 * k[2] * q_e[3]]
        if math.isfinite(yaw_rate_ff):
            down = qrotate(qinv(q), E_Z)  # the world z axis in the body frame
            rates = [r + yaw_rate_ff * d for r, d in zip(rates, down)]
        m = self.rate_max
        return tuple(min(max(r, -mi), mi) for r, mi in zip(rates, m))

    def _axis(self, i: int, e: float, sp: float, accel: float) -> float:
        """One axis of ``RateControl::update``: the torque from the integrator before this tick, then the
        integrator's update (anti-windup, i-factor, clip; a non-finite candidate is not taken; none while landed
        or maybe landed)."""
        integ = self.integral[i]
        t = self.kp[i] * e + integ - self.kd[i] * accel + self.kff[i] * sp
        if self.landed:
            return t if t - t == 0.0 else 0.0
        if self.sat_pos[i] and e > 0.0 or self.sat_neg[i] and e < 0.0:
            e = 0.0
        q = e / I_FACTOR_RATE_RAD_S
        candidate = integ + max(0.0, 1.0 - q * q) * self.ki[i] * e * self.dt_s
        if candidate == candidate and abs(candidate) != math.inf:
            lim = self.int_limit[i]
            self.integral[i] = -lim if candidate < -lim else (lim if candidate > lim else candidate)
        return t if t - t == 0.0 else 0.0  # a non-finite torque is zeroed

    def rates_to_motors(self, rate_sp: tuple, thrust: float) -> tuple:
        """One tick of the rate loop and the allocation: the motor commands (four floats) for the rate setpoint
        [rad/s] (a NaN axis flies omega_f) and the collective thrust [0..1]; call ``filter_gyro`` first."""
        w0, w1, w2 = self.rate_f
        a0, a1, a2 = self.accel
        sp = rate_sp if rate_sp[2] == rate_sp[2] else (rate_sp[0], rate_sp[1], w2)  # NaN yaw: hold the rate
        s0, s1, s2 = sp
        t0 = self._axis(0, s0 - w0, s0, a0)  # one call per axis: no generator expression on this path
        t1 = self._axis(1, s1 - w1, s1, a1)
        t2 = self._axis(2, s2 - w2, s2, a2)
        self.yaw_torque += self.yaw_alpha * (t2 - self.yaw_torque)
        torque = (t0, t1, self.yaw_torque)
        self.rate_sp, self.torque_sp = sp, torque
        motors = allocate(self.columns, torque, thrust)
        if self.tick % 2 == 0:  # the allocator's status, every 5 ms: every second 4 ms tick
            g0, g1, g2 = allocated(self.columns, motors)
            m0, m1, m2 = t0 - g0, t1 - g1, torque[2] - g2
            achieved = sum((m0 * m0, m1 * m1, m2 * m2)) < 1e-6
            eps = 1.1920929e-07
            if achieved:
                self.sat_pos = [False, False, False]
                self.sat_neg = [False, False, False]
            else:
                self.sat_pos = [m0 > eps, m1 > eps, m2 > eps]
                self.sat_neg = [m0 < -eps, m1 < -eps, m2 < -eps]
        self.tick += 1
        return quantized(motors)
