"""The values that cross between the plant, the controllers and the shells.

All arrays are component-first: shape (3,) for one vehicle, (3, N) for a batch of N. SI units and radians.
Frozen dataclasses with slots: several are made every control step, and slots halve the cost (0.35 us, not 0.6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class VehicleState:
    """What the vehicle reports: ZYX Euler angles ``euler_rad`` and body rates ``body_rates_rad_s`` (p, q, r)."""

    euler_rad: np.ndarray
    body_rates_rad_s: np.ndarray


@dataclass(frozen=True, slots=True)
class Reference:
    """The attitude reference r and its first two time derivatives (Euler angles and Euler-angle rates)."""

    euler_rad: np.ndarray
    euler_rates_rad_s: np.ndarray
    euler_accel_rad_s2: np.ndarray


@dataclass(frozen=True, slots=True)
class Command:
    """A controller's output at the torque level.

    ``torque_nm`` is F of eq. (1) [N m]; ``euler_accel_rad_s2`` is u of eq. (3), u = Gamma J_Theta^-1 F
    [rad/s^2], the same command seen by the chain-of-integrators model. Both describe the applied (saturated) value.
    """

    torque_nm: np.ndarray
    euler_accel_rad_s2: np.ndarray
