"""ArduPilot's kinematic shaping (libraries/AP_Math/control.cpp), one axis, on floats in any consistent unit.

A jerk-limited path from the current (pos, vel, accel) to an input: ``shape_accel`` slews the acceleration by at
most jerk_max dt; ``shape_vel_accel`` asks the acceleration of a square-root controller on the velocity error
(gain jerk_max / accel limit, limit jerk_max), limited to [accel_min, accel_max]; ``shape_pos_vel_accel`` asks the
velocity of a square-root controller on the position error (gain jerk_max / (2 accel limit), limit half the
opposite acceleration limit), limited to [vel_min, vel_max]. ``update_pos_vel_accel`` integrates the path over dt,
holding position and velocity where the controller is limited in that direction (``limit`` > 0 up, < 0 down) and
the error pushes further into it.
"""

from __future__ import annotations

from sitl_mock.ardupilot.attitude_control import sqrt_controller


def update_vel_accel(vel: float, accel: float, dt: float, limit: float, vel_error: float) -> float:
    """``update_vel_accel``: the velocity after dt."""
    delta = accel * dt
    if delta * limit > 0.0 and vel_error * limit > 0.0:
        delta = min(max(delta, -abs(vel)), abs(vel)) if vel * limit < 0.0 else 0.0
    return vel + delta


def update_pos_vel_accel(
    pos: float, vel: float, accel: float, dt: float, limit: float, pos_error: float, vel_error: float
) -> tuple[float, float]:
    """``update_pos_vel_accel``: (pos, vel) after dt."""
    delta = vel * dt + accel * 0.5 * dt * dt
    if delta * limit > 0.0 and pos_error * limit > 0.0:
        delta = 0.0
    return pos + delta, update_vel_accel(vel, accel, dt, limit, vel_error)


def shape_accel(accel_input: float, accel: float, jerk_max: float, dt: float) -> float:
    """``shape_accel``: the acceleration slewed towards ``accel_input`` by at most jerk_max dt."""
    if dt <= 0.0:
        return accel
    return accel + min(max(accel_input - accel, -jerk_max * dt), jerk_max * dt)


def shape_vel_accel(
    vel_input: float,
    accel_input: float,
    vel: float,
    accel: float,
    accel_min: float,
    accel_max: float,
    jerk_max: float,
    dt: float,
    limit_total: bool,
) -> float:
    """``shape_vel_accel``: the next acceleration towards ``vel_input``."""
    if not (accel_min < 0.0 < accel_max and jerk_max > 0.0):
        raise ValueError("shape_vel_accel: accel_min < 0 < accel_max and jerk_max > 0 are required")
    vel_error = vel_input - vel
    kpa = jerk_max / accel_max if vel_error > 0.0 else jerk_max / -accel_min
    target = sqrt_controller(vel_error, kpa, jerk_max, dt)
    target = min(max(target, accel_min), accel_max) + accel_input
    if limit_total:
        target = min(max(target, accel_min), accel_max)
    return shape_accel(target, accel, jerk_max, dt)


def shape_pos_vel_accel(
    pos_input: float,
    vel_input: float,
    accel_input: float,
    pos: float,
    vel: float,
    accel: float,
    vel_min: float,
    vel_max: float,
    accel_min: float,
    accel_max: float,
    jerk_max: float,
    dt: float,
    limit_total: bool,
) -> float:
    """``shape_pos_vel_accel``: the next acceleration towards ``pos_input`` (and ``vel_input``)."""
    pos_error = pos_input - pos
    if pos_error > 0.0:
        accel_tc_max, kpv = -0.5 * accel_min, 0.5 * jerk_max / -accel_min
    else:
        accel_tc_max, kpv = 0.5 * accel_max, 0.5 * jerk_max / accel_max
    vel_target = sqrt_controller(pos_error, kpv, accel_tc_max, dt)
    if vel_min < 0.0 or vel_max > 0.0:
        vel_target = min(max(vel_target, vel_min), vel_max)
    vel_target += vel_input
    if limit_total:
        vel_target = min(max(vel_target, vel_min), vel_max)
    return shape_vel_accel(vel_target, accel_input, vel, accel, accel_min, accel_max, jerk_max, dt, limit_total)
