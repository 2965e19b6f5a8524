"""Quaternion arithmetic of the mock's controllers: unit quaternions (w, x, y, z), body-to-NED (ZYX Euler)."""

from __future__ import annotations

import math

import numpy as np


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of quaternions (w, x, y, z)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        )
    )


def attitude_error_body_rates(q_wxyz: np.ndarray, q_sp_wxyz: np.ndarray, gains: np.ndarray) -> np.ndarray:
    """Body-rate setpoint [rad/s] of a proportional attitude loop from the attitude and its setpoint (unit
    quaternions (w, x, y, z)): gains [1/s] * rotation vector of q^-1 q_sp."""
    q_err = quat_multiply(q_wxyz * np.array((1.0, -1.0, -1.0, -1.0)), q_sp_wxyz)
    if q_err[0] < 0.0:
        q_err = -q_err
    return gains * 2.0 * q_err[1:]


# ---------------------------------------------------------------------------------------------- on floats
# Quaternions as 4-tuples (w, x, y, z) and vectors as 3-tuples of floats: the controllers run these every step,
# and numpy costs about 0.3 us an operation on such small arrays.


def qmul(a: tuple, b: tuple) -> tuple:
    """a * b (Hamilton)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def qinv(q: tuple) -> tuple:
    """The inverse of a unit quaternion (its conjugate)."""
    return (q[0], -q[1], -q[2], -q[3])


def qnormalize(q: tuple) -> tuple:
    """q / |q| (the identity for a zero q)."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if n == 0.0:
        return (1.0, 0.0, 0.0, 0.0)
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def qrotate(q: tuple, v: tuple) -> tuple:
    """The vector v rotated by q (q v q^-1; for an attitude q, body -> NED)."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 (q_xyz x v); v' = v + w t + q_xyz x t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


def from_axis_angle(v: tuple) -> tuple:
    """The rotation by the rotation vector v [rad] (axis v/|v|, angle |v|); the identity for v = 0."""
    theta = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if theta == 0.0:
        return (1.0, 0.0, 0.0, 0.0)
    s = math.sin(0.5 * theta) / theta
    return (math.cos(0.5 * theta), v[0] * s, v[1] * s, v[2] * s)


def to_axis_angle(q: tuple) -> tuple:
    """The rotation vector of q [rad], its angle wrapped to [-pi, pi] (ArduPilot's ``Quaternion::to_axis_angle``)."""
    w, x, y, z = q
    n = math.sqrt(x * x + y * y + z * z)
    if n == 0.0:
        return (x, y, z)
    angle = math.remainder(2.0 * math.atan2(n, w), 2.0 * math.pi)
    k = angle / n
    return (x * k, y * k, z * k)


def from_euler(roll: float, pitch: float, yaw: float) -> tuple:
    """The attitude of ZYX Euler angles [rad] (body -> NED)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def yaw_of(q: tuple) -> float:
    """The ZYX yaw of an attitude [rad]."""
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
