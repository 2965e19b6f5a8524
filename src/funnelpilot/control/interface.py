"""The autopilot's real interface for the law's u: what the mapping (M1) must respect on PX4 and on ArduPilot, built
from the autopilot's own parameters (docs/derivation.md section 7).

Both autopilots take the body-rate setpoint of (M1), omega_sp = omega + T_r Gamma^-1 u (``rate_mapping``), and
both put their own filters between the setpoint and the acceleration the vehicle makes. Those filters are known
from their parameters, so the mapping models them instead of leaving them to Delta:

    u_L = L(s) u_applied,        L(s) = prod_j 1 / (tau_j s + 1)                                       (M4)

is what the USDE is fed (``law.hold_input``): its Delta is then Omega2_dot - u_L, and the USDE no longer sees the
filters' lag as a disturbance that its 1/k-fast feedback would cancel (that loop, closed around the lag, is the
limit cycle both SITLs showed on yaw). The lags tau_j per axis:

- PX4 (``mc_rate_control`` flies the setpoint as it is): the gyro's 2nd-order Butterworth at IMU_GYRO_CUTOFF
  (its low-frequency delay sqrt2/(2 pi f)) on every axis, the yaw torque low-pass MC_YAW_TQ_CUTOFF on yaw (80 ms by
  default: the largest lag on yaw), and one control period (the setpoint moves the motors one tick later).
- ArduPilot (GUIDED's ``input_rate_bf_roll_pitch_yaw``): the gyro's Butterworth at INS_GYRO_FILTER, the rate
  PIDs' target filter ATC_RAT_*_FLTT and error filter ATC_RAT_*_FLTE (2.5 Hz on yaw by default), one period.
  ArduPilot also slews the rate setpoint by at most ATC_ACCEL_R/P/Y_MAX (``input_shaping_ang_vel``) before it
  integrates it into its attitude target: the mapping slews its setpoint itself by ``SLEW_MARGIN`` of that, so
  that ArduPilot's shaper passes it as sent, and (M2) gives the u the slewed setpoint realises. ATC_RATE_*_MAX,
  when set, lower the rate limit. With ATC_ANGLE_BOOST ArduPilot divides the thrust by the tilt itself: the
  client does not (it would count it twice).

Pure: parameters in, an ``Interface`` out; ``InterfaceMapping`` keeps the slew's and the lags' state.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from funnelpilot.control.rate_mapping import _refuse, body_rate_setpoint, setpoint_floats
from funnelpilot.vehicle.kinematics import PITCH_LIMIT_RAD, attitude_trig, gamma_times

#: Share of ArduPilot's ATC_ACCEL_*_MAX the mapping slews its setpoint by (ArduPilot's own shaper then passes it).
SLEW_MARGIN = 0.9

#: The parameters read at connection, per autopilot, with the autopilot's default (used, with a warning, when the
#: autopilot does not answer). Units as the autopilot's: Hz, cdeg/s^2, deg/s.
PX4_PARAMS: dict[str, float] = {"IMU_GYRO_CUTOFF": 40.0, "MC_YAW_TQ_CUTOFF": 2.0}
ARDUPILOT_PARAMS: dict[str, float] = {
    "INS_GYRO_FILTER": 20.0,
    "ATC_RAT_RLL_FLTT": 20.0,
    "ATC_RAT_PIT_FLTT": 20.0,
    "ATC_RAT_YAW_FLTT": 20.0,
    "ATC_RAT_RLL_FLTE": 0.0,
    "ATC_RAT_PIT_FLTE": 0.0,
    "ATC_RAT_YAW_FLTE": 2.5,
    "ATC_ACCEL_R_MAX": 110000.0,
    "ATC_ACCEL_P_MAX": 110000.0,
    "ATC_ACCEL_Y_MAX": 27000.0,
    "ATC_RATE_R_MAX": 0.0,
    "ATC_RATE_P_MAX": 0.0,
    "ATC_RATE_Y_MAX": 0.0,
    "ATC_ANGLE_BOOST": 1.0,
    "ATC_RATE_FF_ENAB": 1.0,
}
PARAMS = {"px4": PX4_PARAMS, "ardupilot": ARDUPILOT_PARAMS}


class InterfaceError(ValueError):
    """A parameter combination the mapping cannot fly; the message names the parameter."""


def lowpass_s(cutoff_hz: float) -> float:
    """The time constant of a first-order low-pass at ``cutoff_hz`` [s]; 0 for a filter that is off (<= 0)."""
    return 1.0 / (2.0 * math.pi * cutoff_hz) if cutoff_hz > 0.0 else 0.0


def butterworth2_delay_s(cutoff_hz: float) -> float:
    """The low-frequency delay of a 2nd-order Butterworth low-pass at ``cutoff_hz``: sqrt2/(2 pi f) [s]."""
    return math.sqrt(2.0) / (2.0 * math.pi * cutoff_hz) if cutoff_hz > 0.0 else 0.0


def _finite(params: Mapping[str, float], name: str, low: float = 0.0) -> float:
    value = float(params[name])
    if not (math.isfinite(value) and value >= low):
        raise InterfaceError(f"{name} = {value!r}: the mapping needs a finite value >= {low:g}")
    return value


@dataclass(frozen=True)
class Interface:
    """One autopilot's interface for (M1): T_r [s] and the rate limits [rad/s] per body axis, the lags of (M4)
    [s] (stages in series, each (roll, pitch, yaw)), ArduPilot's slew limits [rad/s^2] (None on PX4), and whether
    the client divides the thrust by the tilt. ``sources`` says where each figure came from."""

    autopilot: str
    time_constant_s: tuple[float, float, float]
    rate_limit_rad_s: tuple[float, float, float]
    lags_s: tuple[tuple[float, float, float], ...]
    slew_rad_s2: tuple[float, float, float] | None
    tilt_compensation: bool
    sources: tuple[str, ...] = field(default=())

    @classmethod
    def px4(
        cls,
        params: Mapping[str, float],
        time_constant_s: tuple,
        rate_limit_rad_s: tuple,
        period_s: float,
        tilt_compensation: bool,
    ) -> Interface:
        """PX4's offboard body-rate interface from IMU_GYRO_CUTOFF and MC_YAW_TQ_CUTOFF [Hz]."""
        gyro = butterworth2_delay_s(_finite(params, "IMU_GYRO_CUTOFF"))
        yaw = lowpass_s(_finite(params, "MC_YAW_TQ_CUTOFF"))
        common = gyro + period_s
        return cls(
            "px4",
            tuple(time_constant_s),
            tuple(rate_limit_rad_s),
            ((common, common, common), (0.0, 0.0, yaw)),
            None,
            tilt_compensation,
            (
                f"IMU_GYRO_CUTOFF {params['IMU_GYRO_CUTOFF']:g} Hz: {1e3 * gyro:.1f} ms on every axis",
                f"MC_YAW_TQ_CUTOFF {params['MC_YAW_TQ_CUTOFF']:g} Hz: {1e3 * yaw:.1f} ms on yaw",
                f"one control period: {1e3 * period_s:.1f} ms",
            ),
        )

    @classmethod
    def ardupilot(
        cls,
        params: Mapping[str, float],
        time_constant_s: tuple,
        rate_limit_rad_s: tuple,
        period_s: float,
        tilt_compensation: bool,
    ) -> Interface:
        """ArduPilot's GUIDED body-rate interface from INS_GYRO_FILTER, ATC_RAT_*_FLTT/FLTE [Hz],
        ATC_ACCEL_*_MAX [cdeg/s^2], ATC_RATE_*_MAX [deg/s] and ATC_ANGLE_BOOST."""
        if _finite(params, "ATC_RATE_FF_ENAB") == 0.0:
            raise InterfaceError(
                "ATC_RATE_FF_ENAB = 0: ArduPilot then integrates the body rates into its attitude target with no "
                "rate feed-forward, so a rate setpoint reaches the rate loop only through the angle controller "
                "(a lag of 1/ATC_ANG_*_P), which (M1) does not model; set ATC_RATE_FF_ENAB to 1 (its default)"
            )
        gyro = butterworth2_delay_s(_finite(params, "INS_GYRO_FILTER"))
        axes = ("RLL", "PIT", "YAW")
        target = tuple(lowpass_s(_finite(params, f"ATC_RAT_{a}_FLTT")) for a in axes)
        error = tuple(lowpass_s(_finite(params, f"ATC_RAT_{a}_FLTE")) for a in axes)
        common = tuple(gyro + period_s + t for t in target)
        slew = []
        for name in ("ATC_ACCEL_R_MAX", "ATC_ACCEL_P_MAX", "ATC_ACCEL_Y_MAX"):
            cdeg = _finite(params, name)
            slew.append(math.inf if cdeg == 0.0 else SLEW_MARGIN * math.radians(cdeg * 0.01))
        limits = []
        for name, client in zip(("ATC_RATE_R_MAX", "ATC_RATE_P_MAX", "ATC_RATE_Y_MAX"), rate_limit_rad_s):
            deg = _finite(params, name)
            limits.append(client if deg == 0.0 else min(client, math.radians(deg)))
        boost = _finite(params, "ATC_ANGLE_BOOST") != 0.0
        return cls(
            "ardupilot",
            tuple(time_constant_s),
            tuple(limits),
            (common, error),
            tuple(slew),
            tilt_compensation and not boost,
            (
                f"INS_GYRO_FILTER {params['INS_GYRO_FILTER']:g} Hz: {1e3 * gyro:.1f} ms on every axis",
                "ATC_RAT_RLL/PIT/YAW_FLTT "
                + "/".join(f"{params[f'ATC_RAT_{a}_FLTT']:g}" for a in axes)
                + " Hz, FLTE "
                + "/".join(f"{params[f'ATC_RAT_{a}_FLTE']:g}" for a in axes)
                + " Hz",
                "ATC_ACCEL_R/P/Y_MAX "
                + "/".join(f"{params[n]:g}" for n in ("ATC_ACCEL_R_MAX", "ATC_ACCEL_P_MAX", "ATC_ACCEL_Y_MAX"))
                + f" cdeg/s^2: the setpoint slewed at {SLEW_MARGIN:g} of them",
                f"ATC_ANGLE_BOOST {params['ATC_ANGLE_BOOST']:g}: "
                + ("ArduPilot divides the thrust by the tilt, the client does not" if boost else "the client does"),
            ),
        )

    @classmethod
    def from_params(
        cls,
        autopilot: str,
        params: Mapping[str, float],
        time_constant_s: tuple,
        rate_limit_rad_s: tuple,
        period_s: float,
        tilt_compensation: bool = True,
    ) -> Interface:
        """``px4`` or ``ardupilot`` by name."""
        build = {"px4": cls.px4, "ardupilot": cls.ardupilot}.get(autopilot)
        if build is None:
            raise InterfaceError(f"no interface for autopilot {autopilot!r} (px4 or ardupilot)")
        return build(params, time_constant_s, rate_limit_rad_s, period_s, tilt_compensation)

    @property
    def lag_total_s(self) -> tuple[float, float, float]:
        """The sum of the lags of (M4) per axis [s]."""
        return tuple(sum(stage[i] for stage in self.lags_s) for i in range(3))

    def mapping(self) -> InterfaceMapping:
        return InterfaceMapping(self)


class InterfaceMapping:
    """(M1), (M2) and (M4) of one flight through an ``Interface``: ``reset`` at engagement, then one ``setpoint``
    per control step."""

    def __init__(self, interface: Interface, pitch_limit_rad: float = PITCH_LIMIT_RAD) -> None:
        self.interface = interface
        self.pitch_limit_rad = pitch_limit_rad
        #: the same as a Python float (PITCH_LIMIT_RAD is numpy's: a comparison with it costs 0.3 us)
        self._pitch_limit = math.inf if pitch_limit_rad is None else float(pitch_limit_rad)
        self._t_r = interface.time_constant_s
        self._limit = interface.rate_limit_rad_s
        self.reset()

    def reset(self) -> None:
        """Engagement: the slew starts from the neutral setpoint sent before (zero rates); the lags from rest."""
        self._previous = (0.0, 0.0, 0.0)
        self._lagged = [[0.0, 0.0, 0.0] for _ in self.interface.lags_s]
        self._factors: tuple | None = None  #: (period [s], per stage the e^(-h/tau) per axis)

    def setpoint(
        self, euler_rad: np.ndarray, body_rates_rad_s: np.ndarray, u_rad_s2: np.ndarray, period_s: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(omega_sp [rad/s] to send, u_applied [rad/s^2] it realises (M2), u_L [rad/s^2] for the USDE (M4)) for the
        law's u at the measured attitude and body rates, ``period_s`` [s] after the previous step.

        On floats (numpy costs about 0.3 us per operation on (3,)) when the three come as float (3,) arrays and T_r
        and the limits as tuples, as the client gives them; else through ``body_rate_setpoint``. The same
        arithmetic in the same order either way; u_applied is the law's u itself when nothing was clipped or
        slewed."""
        omega_sp, u_applied = self.setpoint_values(euler_rad, body_rates_rad_s, u_rad_s2, period_s)
        if type(omega_sp) is not np.ndarray:
            omega_sp = np.array(omega_sp)
        if type(u_applied) is not np.ndarray:
            u_applied = np.array(u_applied)
        return omega_sp, u_applied, self.lagged(u_applied, period_s)

    def setpoint_values(
        self, euler_rad: np.ndarray, body_rates_rad_s: np.ndarray, u_rad_s2: np.ndarray, period_s: float
    ) -> tuple:
        """``setpoint``'s (omega_sp, u_applied), as three floats each (a list or tuple) where they were computed
        on floats (u_applied stays the law's u, an array, when nothing was clipped or slewed), without (M4): for
        the client, which sends the setpoint first and then takes u_L of ``lagged`` (once per setpoint, in order)
        for the USDE."""
        t_r, limit = self._t_r, self._limit
        if not (
            type(u_rad_s2) is np.ndarray
            and type(euler_rad) is np.ndarray
            and type(body_rates_rad_s) is np.ndarray
            and u_rad_s2.shape == (3,)
            and euler_rad.shape == (3,)
            and body_rates_rad_s.shape == (3,)
            and u_rad_s2.dtype == euler_rad.dtype == body_rates_rad_s.dtype == np.float64
            and type(t_r) is tuple
            and type(limit) is tuple
        ):
            return self._setpoint_arrays(euler_rad, body_rates_rad_s, u_rad_s2, period_s)
        t0, t1, t2 = t_r
        l0, l1, l2 = limit
        if not (t0 > 0 and t1 > 0 and t2 > 0 and l0 > 0 and l1 > 0 and l2 > 0):  # NaN fails it too
            _refuse(t0 > 0 and t1 > 0 and t2 > 0, t_r, limit)
        w0, w1, w2 = body_rates_rad_s.tolist()
        phi, theta = euler_rad.tolist()[:2]
        trig = attitude_trig(phi, theta, self._pitch_limit)
        u0, u1, u2 = u_rad_s2.tolist()
        omega_sp, applied = setpoint_floats(trig, w0, w1, w2, u0, u1, u2, t_r, limit)
        slew = self.interface.slew_rad_s2
        if slew is not None:
            sent = list(omega_sp)
            prev = self._previous
            h = max(period_s, 0.0)
            slewed = [min(max(w, p - a * h), p + a * h) for w, p, a in zip(sent, prev, slew)]
            if slewed != sent:  # (M2) of the slewed setpoint
                trig = attitude_trig(phi, theta, self.pitch_limit_rad)
                applied = gamma_times(trig, (slewed[0] - w0) / t0, (slewed[1] - w1) / t1, (slewed[2] - w2) / t2)
                omega_sp = slewed
            self._previous = tuple(slewed)
        return omega_sp, (u_rad_s2 if applied is None else applied)

    def _setpoint_arrays(
        self, euler_rad: np.ndarray, body_rates_rad_s: np.ndarray, u_rad_s2: np.ndarray, period_s: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """``setpoint_values`` of other inputs than float (3,) arrays (or T_r, limits not tuples), through
        ``body_rate_setpoint``."""
        omega_sp, u_applied = body_rate_setpoint(
            euler_rad, body_rates_rad_s, u_rad_s2, self._t_r, self._limit, self.pitch_limit_rad
        )
        slew = self.interface.slew_rad_s2
        if slew is not None:
            sent = omega_sp.tolist()
            prev = self._previous
            h = max(period_s, 0.0)
            slewed = [min(max(w, p - a * h), p + a * h) for w, p, a in zip(sent, prev, slew)]
            if slewed != sent:  # (M2) of the slewed setpoint
                w0, w1, w2 = body_rates_rad_s.tolist()
                t0, t1, t2 = self._t_r
                phi, theta = euler_rad.tolist()[:2]
                trig = attitude_trig(phi, theta, self.pitch_limit_rad)
                u_applied = np.array(
                    gamma_times(trig, (slewed[0] - w0) / t0, (slewed[1] - w1) / t1, (slewed[2] - w2) / t2)
                )
                omega_sp = np.array(slewed)
            self._previous = tuple(slewed)
        return omega_sp, u_applied

    def lagged(self, u_applied, period_s: float) -> np.ndarray:
        """(M4), u_L [rad/s^2] for the USDE: ``u_applied`` [rad/s^2] (an array (3,), or three floats) through the
        first-order lags in series, each advanced exactly over ``period_s`` with its input held."""
        if type(u_applied) is np.ndarray:
            u_applied = u_applied.tolist()
        return np.array(self._lag_floats(*u_applied, period_s))

    def _lag(self, u: np.ndarray, period_s: float) -> np.ndarray:
        """``lagged`` of an array (3,)."""
        return np.array(self._lag_floats(*u.tolist(), period_s))

    def _lag_floats(self, x0: float, x1: float, x2: float, period_s: float) -> tuple[float, float, float]:
        """``_lag`` of u as three floats."""
        factors = self._factors
        if factors is None or factors[0] != period_s:
            factors = self._factors = (
                period_s,
                [[math.exp(-period_s / tau) if tau > 0.0 else 0.0 for tau in stage] for stage in self.interface.lags_s],
            )
        for state, a in zip(self._lagged, factors[1]):
            a0, a1, a2 = a
            x0 = state[0] = a0 * state[0] + (1.0 - a0) * x0
            x1 = state[1] = a1 * state[1] + (1.0 - a1) * x1
            x2 = state[2] = a2 * state[2] + (1.0 - a2) * x2
        return x0, x1, x2
