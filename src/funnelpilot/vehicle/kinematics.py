"""Euler-angle kinematics, eq. (1): Theta_dot = Gamma(Theta) omega.

Theta = (phi, theta, psi) are ZYX Euler angles [rad]; omega = (p, q, r) are body rates [rad/s]; Theta_dot are
Euler-angle rates [rad/s]. The two kinds of rate are different things and every name here says which one it holds.
Arrays are component-first, shape (3,) or (3, N).
"""

from __future__ import annotations

import math

import numpy as np

#: Pitch beyond which Gamma is evaluated at this bound instead [rad] (Gamma has sec(theta); see docs/derivation.md).
PITCH_LIMIT_RAD = np.deg2rad(85.0)


def vec3(a, b, c) -> np.ndarray:
    """Stack three components into shape (3,) or (3, N) (cheaper than np.stack for small arrays)."""
    if isinstance(a, float) and isinstance(b, float) and isinstance(c, float):
        return np.array((a, b, c))  # one vehicle's floats: a quarter of the cost of the assignments below
    out = np.empty((3,) + np.shape(a))
    out[0], out[1], out[2] = a, b, c
    return out


def components(values: np.ndarray) -> list | tuple:
    """The three components of (3,) as Python floats (their arithmetic costs a third of numpy scalars'), of (3, N)
    as rows."""
    return values.tolist() if values.ndim == 1 else (values[0], values[1], values[2])


def sin_cos(angles_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(sin x, cos x) of an array [rad] from t = tan(x/2): sin x = 2t/(1 + t^2), cos x = (1 - t^2)/(1 + t^2).

    numpy's float64 tan is SIMD-vectorised on x86-64 and its sin and cos are not (numpy 2.4): on (2, 500) this
    costs 6.5 us where np.sin and np.cos cost 9.3, and it agrees with them within 4e-16 (tests). At x = +-pi, t is
    about 1.6e16 and the formulas still give 1.2e-16 and -1; NaN and inf give NaN, as np.sin does."""
    t = np.tan(angles_rad * 0.5)
    w = t * t
    w += 1.0
    np.divide(2.0, w, out=w)  # w = 2 / (1 + t^2)
    s = t * w
    w -= 1.0  # cos x = (1 - t^2) / (1 + t^2) = w - 1
    return s, w


def euler_trig(euler_rad: np.ndarray, pitch_limit_rad: float | None = None) -> tuple:
    """(sin phi, cos phi, sin theta, cos theta), pitch clipped to +-``pitch_limit_rad``: pass it as ``trig`` to the
    functions below to evaluate Gamma and Gamma^-1 at the same attitude without recomputing it. For one vehicle,
    (3,), four Python floats from ``math`` (a quarter of numpy's cost on (2,)); for a batch, rows from ``sin_cos``
    (within 4e-16 of ``math``'s values)."""
    if euler_rad.ndim == 1:
        phi, pitch = euler_rad.tolist()[:2]
        return attitude_trig(phi, pitch, math.inf if pitch_limit_rad is None else pitch_limit_rad)
    angles = euler_rad[:2]
    pitch = euler_rad[1]
    if pitch_limit_rad is not None and (
        abs(pitch) > pitch_limit_rad if pitch.ndim == 0 else np.abs(pitch).max() > pitch_limit_rad
    ):
        angles = vec3(euler_rad[0], np.clip(euler_rad[1], -pitch_limit_rad, pitch_limit_rad), 0.0)[:2]
    s, c = sin_cos(angles)
    return s[0], c[0], s[1], c[1]


def body_to_euler_rates(
    euler_rad: np.ndarray, body_rates_rad_s: np.ndarray, pitch_limit_rad: float | None = None, trig=None
) -> np.ndarray:
    """Euler-angle rates Theta_dot = Gamma(Theta) omega, eq. (1) [rad/s].

    Gamma = [1, tan(theta) sin(phi), tan(theta) cos(phi); 0, cos(phi), -sin(phi); 0, sin(phi)/cos(theta),
    cos(phi)/cos(theta)]. With ``pitch_limit_rad`` the pitch is clipped to +-limit first, so the result stays
    bounded near theta = +-90 deg.
    """
    trig = euler_trig(euler_rad, pitch_limit_rad) if trig is None else trig
    return vec3(*gamma_times(trig, *components(body_rates_rad_s)))


def euler_to_body_rates(
    euler_rad: np.ndarray, euler_rates_rad_s: np.ndarray, pitch_limit_rad: float | None = None, trig=None
) -> np.ndarray:
    """Body rates omega = Gamma^-1(Theta) Theta_dot [rad/s].

    Gamma^-1 = [1, 0, -sin(theta); 0, cos(phi), sin(phi) cos(theta); 0, -sin(phi), cos(phi) cos(theta)] is
    finite everywhere (it only loses rank at theta = +-90 deg).
    """
    trig = euler_trig(euler_rad, pitch_limit_rad) if trig is None else trig
    return vec3(*gamma_inv_times(trig, *components(euler_rates_rad_s)))


def attitude_trig(phi_rad: float, pitch_rad: float, pitch_limit_rad: float) -> tuple:
    """(sin phi, cos phi, sin theta, cos theta) of one attitude's floats, the pitch clipped to +-limit first (pass
    ``math.inf`` for none). What ``euler_trig`` gives one vehicle; compiled for a batch (``compiled_batch``)."""
    pitch = min(max(pitch_rad, -pitch_limit_rad), pitch_limit_rad)
    return math.sin(phi_rad), math.cos(phi_rad), math.sin(pitch), math.cos(pitch)


def gamma_times(trig: tuple, p, q, r) -> tuple:
    """Theta_dot = Gamma(Theta) omega (1), per component [rad/s], from ``trig`` = (sin phi, cos phi, sin theta,
    cos theta): phi_dot = p + tan(theta) a = p + sin(theta) psi_dot, theta_dot = cos(phi) q - sin(phi) r,
    psi_dot = a / cos(theta), with a = sin(phi) q + cos(phi) r. Floats or rows (operators only)."""
    sphi, cphi, sth, cth = trig
    a = sphi * q + cphi * r
    psi_dot = a / cth
    return p + sth * psi_dot, cphi * q - sphi * r, psi_dot


def gamma_inv_times(trig: tuple, dphi, dth, dpsi) -> tuple:
    """omega = Gamma^-1(Theta) Theta_dot, per component [rad/s] (``euler_to_body_rates``). Floats or rows."""
    sphi, cphi, sth, cth = trig
    return dphi - sth * dpsi, cphi * dth + sphi * cth * dpsi, -sphi * dth + cphi * cth * dpsi


def euler_accel(euler_rad: np.ndarray, body_rates_rad_s: np.ndarray, body_accel_rad_s2: np.ndarray) -> np.ndarray:
    """Euler-angle acceleration d/dt(Gamma omega) = Gamma omega_dot + Gamma_dot omega [rad/s^2] (the left of eq. 3).
    One vehicle's on floats (the mock's log computes it every step), a batch's on rows."""
    trig = euler_trig(euler_rad)
    sphi, cphi, sth, cth = trig
    _, q, r = components(body_rates_rad_s)
    dphi, dth, _ = components(body_to_euler_rates(euler_rad, body_rates_rad_s, trig=trig))
    g0, g1, g2 = components(body_to_euler_rates(euler_rad, body_accel_rad_s2, trig=trig))  # Gamma omega_dot
    a = sphi * q + cphi * r
    da_dangles = (cphi * q - sphi * r) * dphi  # d(a)/dt from the angles only
    return vec3(
        g0 + (dth / cth**2 * a + sth / cth * da_dangles),
        g1 + (-sphi * q - cphi * r) * dphi,
        g2 + (da_dangles / cth + a * sth / cth**2 * dth),
    )


def wrap_pi(angle_rad: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to [-pi, pi) [rad]: an array, or a float (with ``math.floor``, 20x cheaper than numpy's)."""
    a, floor = (angle_rad, math.floor) if isinstance(angle_rad, float) else (np.asarray(angle_rad), np.floor)
    return a - _TWO_PI * floor((a + np.pi) * _INV_TWO_PI)


_TWO_PI = 2.0 * np.pi
_INV_TWO_PI = 1.0 / _TWO_PI


def euler_to_quaternion(euler_rad: np.ndarray) -> np.ndarray:
    """ZYX Euler angles [rad] to the unit quaternion (w, x, y, z), body to NED: shape (3,) -> (4,), (3, N) ->
    (4, N). One attitude's trig is ``math``'s (a sixth of numpy's cost on scalars; the same values)."""
    hr, hp, hy = 0.5 * euler_rad[0], 0.5 * euler_rad[1], 0.5 * euler_rad[2]
    cos, sin, stack = (math.cos, math.sin, np.array) if euler_rad.ndim == 1 else (np.cos, np.sin, np.stack)
    cr, sr, cp, sp, cy, sy = cos(hr), sin(hr), cos(hp), sin(hp), cos(hy), sin(hy)
    return stack(
        (
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        )
    )


def quaternion_to_euler(quat_wxyz: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) to ZYX Euler angles [rad]; pitch is clipped to +-90 deg at the singularity."""
    w, x, y, z = quat_wxyz[0], quat_wxyz[1], quat_wxyz[2], quat_wxyz[3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack((roll, pitch, yaw))
