"""The baseline a PX4 user flies today: PX4's proportional attitude loop into PX4's body-rate PID.

Per vehicle, with e = wrap(Theta - r) the Euler-angle error [rad] and r_dot the reference's Euler rates [rad/s]:

    w_sp = clip( P * Gamma^-1(Theta) (-e) + Gamma^-1(Theta) r_dot , +-rate_max )   (mc_att_control)
    torque_norm = RateLoop(w_sp, w, h)                                               (mc_rate_control, [-1, 1])
    F = J_nominal * authority_rad_s2 * torque_norm                                   [N m]
    u = Gamma(Theta) J_nominal^-1 F                                                  [rad/s^2]

- The attitude loop is PX4's: the body-rate setpoint is P times the attitude error (MC_ROLL_P = MC_PITCH_P = 6.5,
  MC_YAW_P = 2.8 [1/s]) plus the feed-forward of the reference's rates, clipped to the default rate limits
  MC_ROLLRATE_MAX = MC_PITCHRATE_MAX = 220 deg/s, MC_YAWRATE_MAX = 200 deg/s. PX4 takes the error from the
  attitude quaternion; here it is the Euler-angle error mapped to body rates by Gamma^-1, which agrees with PX4's
  to first order in the error.
- The rate loop is ``funnelpilot.vehicle.rate_loop.RateLoop`` with PX4's default gains.
- PX4's rate gains act on a *normalized* torque (the mixer's unit), so a torque-to-inertia ratio is needed to fly
  them on this model: ``authority_rad_s2`` is the angular acceleration produced by a unit normalized torque
  [rad/s^2] (default 200 rad/s^2, typical of a small quadrotor), i.e. F = J_nominal * authority * torque_norm.
  It scales PX4's gains to the model (P_accel = authority * P etc.) and is the one choice made here, not PX4's.
- F is saturated at +-``torque_limit_nm`` (default inf) on top of the rate loop's own [-1, 1] clip.

Contract (``contract.py``): a state holding NaN/inf is refused (previous command, ``rejected`` += 1); the step
length h = t_s - previous t_s comes from the arguments and a step with h <= 0 leaves the rate loop's integral and
derivative unchanged.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from funnelpilot.control.contract import (
    command_from_torque,
    finite,
    per_axis,
    require_positive,
    status_with_rejected,
    zero_command,
)
from funnelpilot.types import Command, Reference, VehicleState
from funnelpilot.vehicle.kinematics import PITCH_LIMIT_RAD, euler_to_body_rates, wrap_pi
from funnelpilot.vehicle.rate_loop import (
    PX4_ATT_P,
    PX4_RATE_D,
    PX4_RATE_FF,
    PX4_RATE_I,
    PX4_RATE_INT_LIM,
    PX4_RATE_MAX_DEG_S,
    PX4_RATE_P,
    RateLoop,
)

#: PX4 rate limits MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX [rad/s].
PX4_RATE_MAX_RAD_S = tuple(np.deg2rad(PX4_RATE_MAX_DEG_S))


class PX4Cascade:
    """PX4's attitude P loop and body-rate PID; ``inertia_nominal`` is J_Theta [kg m^2] (see the module docstring)."""

    name = "pid"

    def __init__(
        self,
        *,
        inertia_nominal: npt.ArrayLike,
        att_p: npt.ArrayLike = PX4_ATT_P,
        rate_max_rad_s: npt.ArrayLike = PX4_RATE_MAX_RAD_S,
        rate_p: npt.ArrayLike = PX4_RATE_P,
        rate_i: npt.ArrayLike = PX4_RATE_I,
        rate_d: npt.ArrayLike = PX4_RATE_D,
        rate_ff: npt.ArrayLike = PX4_RATE_FF,
        rate_int_limit: npt.ArrayLike = PX4_RATE_INT_LIM,
        authority_rad_s2: npt.ArrayLike = 200.0,
        torque_limit_nm: npt.ArrayLike = np.inf,
        pitch_limit_rad: float = PITCH_LIMIT_RAD,
    ) -> None:
        require_positive(
            inertia_nominal=inertia_nominal,
            att_p=att_p,
            rate_max_rad_s=rate_max_rad_s,
            authority_rad_s2=authority_rad_s2,
            torque_limit_nm=torque_limit_nm,
        )
        self.inertia_nominal = inertia_nominal
        self.att_p = att_p
        self.rate_max_rad_s = rate_max_rad_s
        self.authority_rad_s2 = authority_rad_s2
        self.torque_limit_nm = torque_limit_nm
        self.pitch_limit_rad = float(pitch_limit_rad)
        self.rate_loop = RateLoop(p=rate_p, i=rate_i, d=rate_d, ff=rate_ff, int_limit=rate_int_limit)
        self._status: dict[str, np.ndarray] = {}

    def reset(self, t_s: float, state: VehicleState, reference: Reference) -> None:
        """Start at ``t_s``: the rate loop's integral and derivative memory are cleared."""
        like = state.euler_rad
        self._att_p = per_axis(self.att_p, like)
        self._rate_max = per_axis(self.rate_max_rad_s, like)
        self._j = per_axis(self.inertia_nominal, like)
        self._authority = per_axis(self.authority_rad_s2, like)
        self._limit = per_axis(self.torque_limit_nm, like)
        self.rate_loop.reset()
        self._t = float(t_s)
        self.rejected = 0
        self._last = zero_command(like)
        self._status = {}

    def step(self, t_s: float, state: VehicleState, reference: Reference) -> Command:
        """One control period at time ``t_s`` [s]: attitude P, rate PID, normalized torque to F, saturation."""
        if not finite(state):
            self.rejected += 1
            return self._last
        h = t_s - self._t
        euler = state.euler_rad
        e = wrap_pi(euler - reference.euler_rad)
        rate_sp = self._att_p * euler_to_body_rates(euler, -e, self.pitch_limit_rad)
        rate_sp = rate_sp + euler_to_body_rates(euler, reference.euler_rates_rad_s, self.pitch_limit_rad)
        rate_sp = np.clip(rate_sp, -self._rate_max, self._rate_max)
        torque_norm = self.rate_loop.update(rate_sp, state.body_rates_rad_s, h)
        self._last = command_from_torque(
            euler, self._j * self._authority * torque_norm, self._j, self._limit, self.pitch_limit_rad
        )
        u = self._last.euler_accel_rad_s2
        if h > 0.0:
            self._t = float(t_s)
        self._status = {
            "e": e,
            "rate_sp": rate_sp,
            "torque_norm": torque_norm,
            "rate_integral": self.rate_loop.integral,
            "u": u,
        }
        return self._last

    def status(self) -> dict[str, np.ndarray]:
        """e [rad], rate_sp [rad/s], torque_norm, rate_integral, u [rad/s^2] after the last step, and rejected."""
        return status_with_rejected(self._status, self.rejected)
