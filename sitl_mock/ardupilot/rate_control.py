"""ArduCopter's body-rate controllers: one ``AC_PID`` per axis, as ``AC_AttitudeControl_Multi::rate_controller_run``
runs them on the rate demand and the latest gyro sample.

Per axis (AC_PID.cpp ``update_all`` and ``update_i``), with a(f) = dt / (dt + 1/(2 pi f)) the low-pass factor of
``calc_lowpass_alpha_dt`` (1 when f <= 0):

    error      = target_f - gyro                  (the target filtered at the *previous* sample, as the code has it)
    target_f  += a(FLTT) (target - target_f)
    error_f   += a(FLTE) (error - error_f)
    deriv_f   += a(FLTD) ((error_f - error_f_prev)/dt - deriv_f)
    I         += I_gain error_f dt, clipped to +-IMAX; while the motors report this axis limited, only a change
                 towards zero is taken; I_gain = 0 resets I to 0
    output     = P error_f + D deriv_f + I + FF target_f      (FF is added by the motors, ``set_roll_ff``)

The first sample after a reset (``reset_filter``) takes target_f = target, error_f = target - gyro and zero
derivatives. Gains per axis from ATC_RAT_RLL_*/PIT_*/YAW_*; output in ArduPilot's normalized units (1 = full
roll/pitch/yaw authority), clipped by the motors to [-1, 1] (the airframe). SMAX (the slew limiter), PDMX, NTF/NEF
and D_FF are at their Copter defaults 0 (off) and not simulated: the parameters are refused above 0 (docs/mock.md).
"""

from __future__ import annotations

import math

from sitl_mock.filters import lowpass_alpha
from sitl_mock.params import ParamTable

AXES = ("RLL", "PIT", "YAW")


class RatePid:
    """One axis's AC_PID: floats, SI units (rad/s in, normalized output)."""

    __slots__ = (
        "p",
        "i",
        "d",
        "ff",
        "imax",
        "flt_t",
        "flt_e",
        "flt_d",
        "target",
        "error",
        "derivative",
        "integrator",
        "reset_pending",
        "_alphas",
    )

    def __init__(self) -> None:
        self.p = self.i = self.d = self.ff = self.imax = 0.0
        self.flt_t = self.flt_e = self.flt_d = 0.0
        self._alphas: tuple[float, float, float, float] = (-1.0, 1.0, 1.0, 1.0)  #: (dt, a_T, a_E, a_D)
        self.reset()

    def reset(self) -> None:
        """``reset_filter`` and ``reset_I``: the next sample starts the filters; the integrator is 0."""
        self.target = self.error = self.derivative = self.integrator = 0.0
        self.reset_pending = True

    def update(self, target: float, measurement: float, dt_s: float, limit: bool) -> float:
        """``update_all`` plus the motors' FF: the normalized output for the rate demand ``target`` and the gyro
        ``measurement`` [rad/s]; ``limit``: the motors limited this axis at the last output."""
        if not (math.isfinite(target) and math.isfinite(measurement)):
            return 0.0
        if self.reset_pending:
            self.reset_pending = False
            self.target = target
            self.error = target - measurement
            self.derivative = 0.0
        else:
            alphas = self._alphas
            if alphas[0] != dt_s:
                alphas = self._alphas = (
                    dt_s,
                    lowpass_alpha(dt_s, self.flt_t),
                    lowpass_alpha(dt_s, self.flt_e),
                    lowpass_alpha(dt_s, self.flt_d),
                )
            error_last = self.error
            error = self.target - measurement
            self.target += alphas[1] * (target - self.target)
            self.error += alphas[2] * (error - self.error)
            if dt_s > 0.0:
                self.derivative += alphas[3] * ((self.error - error_last) / dt_s - self.derivative)
        error = self.error
        if self.i != 0.0 and dt_s > 0.0:
            integ = self.integrator
            if not limit or (integ > 0.0 and error < 0.0) or (integ < 0.0 and error > 0.0):
                integ += error * self.i * dt_s
                self.integrator = min(max(integ, -self.imax), self.imax)
        else:
            self.integrator = 0.0
        return self.p * error + self.d * self.derivative + self.integrator + self.ff * self.target


class RateControl:
    """The three rate PIDs, their gains read from the parameter table when a parameter changed."""

    def __init__(self, params: ParamTable) -> None:
        self.params = params
        self.pids = (RatePid(), RatePid(), RatePid())
        self._version = -1

    def _read_gains(self) -> None:
        p = self.params
        for axis, pid in zip(AXES, self.pids):
            pre = f"ATC_RAT_{axis}_"
            pid.p, pid.i, pid.d, pid.ff = p[pre + "P"], p[pre + "I"], p[pre + "D"], p[pre + "FF"]
            pid.imax = p[pre + "IMAX"]
            pid.flt_t, pid.flt_e, pid.flt_d = p[pre + "FLTT"], p[pre + "FLTE"], p[pre + "FLTD"]
            pid._alphas = (-1.0, 1.0, 1.0, 1.0)
        self._version = p.version

    def update(self, demand: tuple, gyro: tuple, dt_s: float, limited: tuple) -> tuple[float, float, float]:
        """Normalized (roll, pitch, yaw) outputs for the rate demand and the gyro [rad/s] (three floats each);
        ``limited``: the axes the motors limited at the last output."""
        if self._version != self.params.version:
            self._read_gains()
        r, p, y = self.pids
        return (
            r.update(demand[0], gyro[0], dt_s, limited[0]),
            p.update(demand[1], gyro[1], dt_s, limited[1]),
            y.update(demand[2], gyro[2], dt_s, limited[2]),
        )

    def reset(self) -> None:
        for pid in self.pids:
            pid.reset()
