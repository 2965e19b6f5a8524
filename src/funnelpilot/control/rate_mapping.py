"""From the law's Euler-angle acceleration u to the autopilot's body-rate setpoint and collective thrust.

The law (``law.py``) works on the chain of integrators of eq. (3), Omega2_dot = u + Delta, with Omega2 =
Theta_dot = Gamma(Theta) omega the Euler-angle rates [rad/s] and u [rad/s^2]. Over MAVLink the autopilot does not
take a torque; it takes a body-rate setpoint omega_sp [rad/s] (``SET_ATTITUDE_TARGET``) and closes its own rate
loop. This module turns u into omega_sp.

Rate-loop model. Per body axis i the closed rate loop is taken as first order with time constant T_r,i [s]:

    omega_dot ≈ T_r^-1 (omega_sp - omega)                          (T_r = diag(T_r,i), nominal values)

Mapping. Differentiating Omega2 = Gamma omega,

    Omega2_dot = Gamma omega_dot + Gamma_dot omega.

To realise Omega2_dot = u exactly one would need omega_dot = Gamma^-1 (u - Gamma_dot omega). The law, however,
expects the form Omega2_dot = u + Delta with *everything* it does not model folded into Delta, which the USDE
estimates and cancels. So the mapping inverts only the part of the dynamics that carries u:

    omega_sp = omega + T_r Gamma^-1(Theta) u.                                                     (M1)

Substituting (M1) into the rate-loop model gives Gamma omega_dot ≈ u, hence

    Omega2_dot = u + Delta,   Delta = Gamma_dot omega + Gamma (omega_dot - T_r^-1 (omega_sp - omega)) + ...,

i.e. the Gamma_dot omega term, the error of the first-order rate-loop model (its true dynamics, delay, the
vehicle's inertia and disturbances) all land in Delta, where the USDE of eqs. (4)-(6) expects them.

Limits. omega_sp is clipped to the rate limits +-omega_max,i (the client's ``offboard.rate_limit_deg_s``, by
default PX4's default MC_ROLLRATE_MAX / MC_PITCHRATE_MAX / MC_YAWRATE_MAX, 220/220/200 deg/s). That is the only
clip: PX4 flies offboard body rates unclipped (mc_rate_control takes them as they are; MC_*RATE_MAX limit its
attitude controller's output), and ArduPilot's ATC_RATE_*_MAX are 0, no limit, by default (and limit its attitude
correction, not the GUIDED rate input). The Euler-angle acceleration that the clipped setpoint realises under the
same model is

    u_applied = Gamma(Theta) T_r^-1 (omega_sp,clipped - omega),                                   (M2)

which equals u when nothing was clipped. The caller feeds u_applied to the USDE (``law.hold_input``) so that
the estimate does not wind up while a rate limit is active (the same reason the law feeds it the torque-saturated
u in simulation). Gamma is evaluated with the pitch clipped to +-``pitch_limit_rad`` as the law does, so (M1) and
(M2) are consistent with the Omega2 the law computes; Gamma^-1 is finite everywhere.

Thrust. The collective thrust setpoint is the hover thrust T_h (normalized, 0..1), optionally divided by
cos(phi) cos(theta) so that the vertical component stays T_h while tilted (tilt compensation); the product of
cosines is floored at ``TILT_COS_FLOOR`` (tilt beyond 60 deg, or inverted) and the result clipped to [0, 1].

Pure and array-generic: (3,) for one vehicle, (3, N) for a batch.
"""

from __future__ import annotations

import math
from typing import NoReturn

import numpy as np
import numpy.typing as npt

from funnelpilot.control.contract import all_set, per_axis
from funnelpilot.vehicle.kinematics import (
    PITCH_LIMIT_RAD,
    attitude_trig,
    body_to_euler_rates,
    euler_to_body_rates,
    euler_trig,
    gamma_inv_times,
    gamma_times,
)

#: Smallest cos(phi) cos(theta) used by the tilt compensation (at most 2 x hover thrust).
TILT_COS_FLOOR = 0.5


def body_rate_setpoint(
    euler_rad: np.ndarray,
    body_rates_rad_s: np.ndarray,
    u_rad_s2: np.ndarray,
    time_constant_s: npt.ArrayLike,
    rate_limit_rad_s: npt.ArrayLike,
    pitch_limit_rad: float = PITCH_LIMIT_RAD,
) -> tuple[np.ndarray, np.ndarray]:
    """Body-rate setpoint (M1), clipped, and the Euler-angle acceleration it realises (M2).

    ``euler_rad`` Theta [rad], ``body_rates_rad_s`` omega [rad/s], ``u_rad_s2`` the law's u [rad/s^2];
    ``time_constant_s`` T_r [s] and ``rate_limit_rad_s`` omega_max [rad/s] per body axis (scalar, (3,) or (3, N)).
    Returns ``(omega_sp [rad/s], u_applied [rad/s^2])``, both shaped like ``u_rad_s2``.
    """
    ndim = u_rad_s2.ndim if type(u_rad_s2) is np.ndarray else np.ndim(u_rad_s2)  # np.ndim costs 0.3 us
    if ndim == 1:  # one vehicle: on floats (numpy costs about 0.3 us per operation on (3,))
        return _setpoint_floats(
            euler_rad, body_rates_rad_s, u_rad_s2, time_constant_s, rate_limit_rad_s, pitch_limit_rad
        )
    euler = np.asarray(euler_rad, dtype=float)
    omega = np.asarray(body_rates_rad_s, dtype=float)
    u = np.asarray(u_rad_s2, dtype=float)
    t_r = per_axis(time_constant_s, u)
    limit = per_axis(rate_limit_rad_s, u)
    if not all_set((t_r > 0) & (limit > 0)):  # one check of both on the hot path (NaN fails it too)
        _refuse(bool((t_r > 0).all()), time_constant_s, rate_limit_rad_s)
    trig = euler_trig(euler, pitch_limit_rad)  # Gamma^-1 of (M1) and Gamma of (M2) at the same attitude
    omega_sp = omega + t_r * euler_to_body_rates(euler, u, trig=trig)  # (M1)
    clipped = np.minimum(np.maximum(omega_sp, -limit), limit)  # np.clip, without its overhead on small arrays
    if all_set(clipped == omega_sp):  # nothing clipped (a NaN compares unequal: it takes the (M2) path, as before)
        return omega_sp, u
    u_applied = body_to_euler_rates(euler, (clipped - omega) / t_r, trig=trig)  # (M2)
    return clipped, u_applied


def _setpoint_floats(euler_rad, body_rates_rad_s, u_rad_s2, time_constant_s, rate_limit_rad_s, pitch_limit_rad):
    """``body_rate_setpoint`` of one vehicle, (M1), the clip and (M2) on Python floats. T_r and omega_max may come
    as tuples of three floats (the offboard client's, made once), else as anything ``per_axis`` takes."""
    u = np.asarray(u_rad_s2, dtype=float)
    t_r = time_constant_s if type(time_constant_s) is tuple else tuple(per_axis(time_constant_s, u).tolist())
    limit = rate_limit_rad_s if type(rate_limit_rad_s) is tuple else tuple(per_axis(rate_limit_rad_s, u).tolist())
    t0, t1, t2 = t_r
    l0, l1, l2 = limit
    if not (t0 > 0 and t1 > 0 and t2 > 0 and l0 > 0 and l1 > 0 and l2 > 0):  # NaN fails it too
        _refuse(t0 > 0 and t1 > 0 and t2 > 0, time_constant_s, rate_limit_rad_s)
    w0, w1, w2 = np.asarray(body_rates_rad_s, dtype=float).tolist()
    phi, pitch = np.asarray(euler_rad, dtype=float).tolist()[:2]
    limit_rad = math.inf if pitch_limit_rad is None else pitch_limit_rad
    trig = attitude_trig(phi, pitch, limit_rad)  # Gamma^-1 of (M1), Gamma of (M2) at the same attitude
    u0, u1, u2 = u.tolist()
    omega_sp, u_applied = setpoint_floats(trig, w0, w1, w2, u0, u1, u2, t_r, limit)
    return np.array(omega_sp), (u if u_applied is None else np.array(u_applied))


def setpoint_floats(trig: tuple, w0, w1, w2, u0, u1, u2, time_constant_s: tuple, rate_limit_rad_s: tuple) -> tuple:
    """(M1), the clip and (M2) of one vehicle on floats, at the attitude of ``trig`` (``attitude_trig``, the pitch
    clipped as the law clips it), for the body rates w and the law's u; T_r and omega_max as three floats each,
    already checked > 0. Returns (omega_sp, u_applied) as three floats each, u_applied None when nothing was
    clipped (it is u)."""
    t0, t1, t2 = time_constant_s
    l0, l1, l2 = rate_limit_rad_s
    b0, b1, b2 = gamma_inv_times(trig, u0, u1, u2)
    v0, v1, v2 = w0 + t0 * b0, w1 + t1 * b1, w2 + t2 * b2  # (M1)
    c0, c1, c2 = min(max(v0, -l0), l0), min(max(v1, -l1), l1), min(max(v2, -l2), l2)
    if c0 == v0 and c1 == v1 and c2 == v2:  # nothing clipped (a NaN compares unequal: the (M2) path)
        return (v0, v1, v2), None
    return (c0, c1, c2), gamma_times(trig, (c0 - w0) / t0, (c1 - w1) / t1, (c2 - w2) / t2)  # (M2)


def _refuse(time_constant_ok: bool, time_constant_s, rate_limit_rad_s) -> NoReturn:
    """Raise ValueError naming the setting that is not > 0 on every axis: the time constant, else the limit."""
    if not time_constant_ok:
        raise ValueError(f"rate-loop time constant must be > 0 s on every axis, got {time_constant_s!r}")
    raise ValueError(f"rate limit must be > 0 on every axis, got {rate_limit_rad_s!r}")


def thrust_setpoint(euler_rad: np.ndarray, hover_thrust: float, tilt_compensation: bool = True) -> np.ndarray | float:
    """Collective thrust [0..1]: ``hover_thrust``, divided by cos(phi) cos(theta) when ``tilt_compensation``.

    The cosine product is floored at ``TILT_COS_FLOOR``; the result is clipped to [0, 1]. A float for (3,) input,
    an array (N,) for (3, N).
    """
    if not (math.isfinite(hover_thrust) and 0.0 <= hover_thrust <= 1.0):
        raise ValueError(f"hover thrust must lie in [0, 1], got {hover_thrust!r}")
    euler = np.asarray(euler_rad, dtype=float)
    thrust = float(hover_thrust)
    if tilt_compensation:
        if euler.ndim == 1:  # one vehicle: euler_trig's cosines (its pitch unclipped), without its sines
            phi, pitch = euler.tolist()[:2]
            cos_phi, cos_theta = math.cos(phi), math.cos(pitch)
        else:
            _, cos_phi, _, cos_theta = euler_trig(euler)  # rows for a batch
        tilt = cos_phi * cos_theta
        thrust = thrust / (max(tilt, TILT_COS_FLOOR) if isinstance(tilt, float) else np.maximum(tilt, TILT_COS_FLOOR))
    if isinstance(thrust, float):
        return min(max(thrust, 0.0), 1.0)
    return np.minimum(np.maximum(thrust, 0.0), 1.0)  # np.clip, without its overhead on small arrays
