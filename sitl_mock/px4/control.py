"""PX4's multicopter controllers below an offboard setpoint: mc_att_control for an attitude setpoint, then
mc_rate_control (``funnelpilot.vehicle.rate_loop.RateLoop``, PX4's ``RateControl``) to a normalized torque.

- Body rates (ATTITUDE_IGNORE) go to the rate loop as they are (mc_rate_control takes ``vehicle_rates_setpoint``
  unclipped); MC_*RATE_MAX limit only the attitude loop's output.
- An attitude quaternion is flown by a proportional attitude loop, MC_ROLL_P / MC_PITCH_P / MC_YAW_P times the
  rotation vector of q^-1 q_sp, plus the given rates, clipped to MC_*RATE_MAX (0 or above 1800 read as 1800).
"""

from __future__ import annotations

import numpy as np

from funnelpilot.types import VehicleState
from funnelpilot.vehicle.kinematics import euler_to_quaternion
from funnelpilot.vehicle.rate_loop import PX4_ATT_P, RateLoop
from sitl_mock.params import ParamTable
from sitl_mock.px4.params import HARD_RATE_LIMIT_DEG_S
from sitl_mock.quaternion import attitude_error_body_rates
from sitl_mock.settings import MockSettings

RATE_LIMIT_PARAMS = ("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX")


class Px4Control:
    """mc_att_control + mc_rate_control of one vehicle."""

    def __init__(self, settings: MockSettings, params: ParamTable) -> None:
        g = settings.rate_gains
        self.rate_loop = RateLoop(p=g["p"], i=g["i"], d=g["d"], ff=g["ff"], int_limit=g["int_limit"])
        self.params = params
        self.attitude_p = np.array(PX4_ATT_P)
        self._limits: tuple | None = None

    def rate_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(+limit, -limit) [rad/s] of the attitude loop's output from MC_*RATE_MAX (0 or above the ceiling: 1800
        deg/s), recomputed only when a parameter changed."""
        version = self.params.version
        if self._limits is None or self._limits[0] != version:
            deg = np.array([self.params[n] for n in RATE_LIMIT_PARAMS])
            deg = np.where((deg > 0.0) & (deg < HARD_RATE_LIMIT_DEG_S), deg, HARD_RATE_LIMIT_DEG_S)
            lim = np.deg2rad(deg)
            self._limits = (version, lim, -lim)
        return self._limits[1], self._limits[2]

    def update(
        self, state: VehicleState, rates: np.ndarray, q_sp: np.ndarray | None, dt_s: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """(normalized torque (3,), the rate setpoint flown [rad/s]) for the body rates [rad/s] and the attitude
        (w, x, y, z) or None of the setpoint."""
        if q_sp is not None:
            q = euler_to_quaternion(state.euler_rad)
            lim, neg = self.rate_limits()
            correction = attitude_error_body_rates(q, q_sp, self.attitude_p)
            rates = np.minimum(np.maximum(rates + correction, neg), lim)  # np.clip, cheaper
        return self.rate_loop.torque(rates, state.body_rates_rad_s, dt_s), rates

    def prepare(self, state: VehicleState, dt_s: float) -> None:
        self.rate_loop.prepare(state.body_rates_rad_s, dt_s)  # the integral, the next D term

    def reset(self) -> None:
        self.rate_loop.reset()
