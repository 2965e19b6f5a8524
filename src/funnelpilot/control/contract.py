"""The contract every controller honours (the law, ``hua2018`` and ``pid``).

- ``reset(t_s, state, reference)``: start (or restart) at time ``t_s`` [s] from ``state``; the funnel and the
  reference both start here.
- ``step(t_s, state, reference) -> Command``: one control period. ``t_s`` comes from the caller (the simulation
  clock or the autopilot's ``time_boot_ms``), never from a wall clock. A step whose state holds a non-finite value
  is refused as a measurement: the previous command is returned and ``status()["rejected"]`` counts it.
- ``status() -> dict``: the controller's internals after the last step, as arrays (3,) or (3, N), for logging.
- optionally ``step_values() -> Mapping``: the last step's own values that ``status`` starts from (e, theta_b,
  delta_hat, ... per axis), as the step made them, at no cost. The offboard client reads e, theta_b and delta_hat
  there after each command (a controller without it: from ``status()``).

Arrays are component-first, shape (3,) for one vehicle or (3, N) for a batch; the same code serves both.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
import numpy.typing as npt

from funnelpilot.types import Command, Reference, VehicleState
from funnelpilot.vehicle.kinematics import body_to_euler_rates, euler_to_body_rates


class Controller(Protocol):
    """See the module docstring."""

    name: str

    def reset(self, t_s: float, state: VehicleState, reference: Reference) -> None: ...

    def step(self, t_s: float, state: VehicleState, reference: Reference) -> Command: ...

    def status(self) -> dict[str, np.ndarray]: ...


def per_axis(values: npt.ArrayLike, like: np.ndarray) -> np.ndarray:
    """A gain or limit given per axis (scalar, (3,) or (3, N)) as an array of the shape of ``like``, (3,) or
    (3, N). Full-size, not a (3, 1) column: numpy's broadcasting arithmetic is about twice as slow per call."""
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 0:
        arr = np.full(3, float(arr))
    if arr.ndim != like.ndim:
        arr = arr.reshape((3,) + (1,) * (like.ndim - 1))
    return arr if arr.shape == like.shape else np.broadcast_to(arr, like.shape).copy()


def require_positive(**values: npt.ArrayLike) -> None:
    """Raise ValueError naming the first setting that is not > 0 on every axis (scalar, (3,) or (3, N))."""
    for key, value in values.items():
        if np.any(~(np.asarray(value, dtype=float) > 0)):
            raise ValueError(f"{key} must be > 0 on every axis, got {value!r}")


def finite(state: VehicleState) -> bool:
    """True when every value of the state is finite (a sum is NaN or inf as soon as one term is). One vehicle's
    six values are summed as floats: numpy's reductions cost about 1 us each on (3,), the list 0.1 us."""
    euler, rates = state.euler_rad, state.body_rates_rad_s
    if euler.ndim == 1:
        return math.isfinite(sum(euler.tolist()) + sum(rates.tolist()))
    return bool(np.isfinite(euler.sum() + rates.sum()))


def any_set(mask: np.ndarray) -> bool:
    """``mask.any()`` of a boolean (3,) or (3, N) array; on (3,) as a list (0.1 us instead of 0.7)."""
    return True in mask.tolist() if mask.ndim == 1 else bool(mask.any())


def all_set(mask: np.ndarray) -> bool:
    """``mask.all()`` of a boolean (3,) or (3, N) array; on (3,) as a list (0.1 us instead of 0.7)."""
    return False not in mask.tolist() if mask.ndim == 1 else bool(mask.all())


def status_with_rejected(status: dict[str, np.ndarray], rejected: int) -> dict[str, np.ndarray]:
    """A controller's ``status()``: a copy of its internals after the last step, with the count of refused states."""
    s = dict(status)
    s["rejected"] = np.asarray(rejected)
    return s


def zero_command(like: np.ndarray) -> Command:
    """The all-zero command shaped like ``like``."""
    return Command(np.zeros_like(like, dtype=float), np.zeros_like(like, dtype=float))


def command_from_torque(
    euler_rad: np.ndarray,
    torque_nm: np.ndarray,
    inertia: float | np.ndarray,
    limit_nm: float | np.ndarray,
    pitch_limit_rad: float,
    trig: tuple | None = None,
) -> Command:
    """F clipped to +-limit [N m] and the u it applies, u = Gamma J_Theta^-1 F [rad/s^2] (eq. 3)."""
    torque = np.clip(torque_nm, -limit_nm, limit_nm)
    return Command(torque, body_to_euler_rates(euler_rad, torque / inertia, pitch_limit_rad, trig))


def command_from_accel(
    euler_rad: np.ndarray,
    u_rad_s2: np.ndarray,
    inertia: float | np.ndarray,
    limit_nm: float | np.ndarray | None,
    pitch_limit_rad: float,
    trig: tuple | None = None,
) -> Command:
    """F = J_Theta Gamma^-1 u [N m]; where F exceeds +-limit it is clipped and u recomputed from the applied F
    (``limit_nm`` None: no limit). ``trig``: ``euler_trig(euler_rad, pitch_limit_rad)`` if the caller has it."""
    torque = inertia * euler_to_body_rates(euler_rad, u_rad_s2, pitch_limit_rad, trig)
    if limit_nm is not None and any_set(np.abs(torque) > limit_nm):
        return command_from_torque(euler_rad, torque, inertia, limit_nm, pitch_limit_rad, trig)
    return Command(torque, u_rad_s2)
