"""The height held by the paper's law on the vertical axis: the USDE and the funnel of eqs. (4)-(6), (17)-(24) on a
chain of integrators h_dot = v, v_dot = u_z + Delta_z (docs/derivation.md section 8). No hover thrust to know.

Height h = -z (NED) [m], climb rate v [m/s], vertical acceleration u_z [m/s^2]. With a normalized collective
thrust tau whose true hover value is tau_h (unknown), the vertical dynamics are

    v_dot = g (tau / tau_h) c_v - g + a_d                                                            (V1)

with c_v the share of the thrust that points up (cos(roll) cos(pitch); 1 where the autopilot divides by it itself,
ArduPilot's ATC_ANGLE_BOOST) and a_d [m/s^2] the rest: drag, ground effect, gusts. The client sends

    tau = tau_0 (g + u_z) / (g c_c)                                                                   (V2)

with tau_0 its guess of the hover thrust (the config's ``offboard.hover_thrust``, or the autopilot's MPC_THR_HOVER
/ MOT_THST_HOVER) and c_c = cos(roll) cos(pitch) when it compensates the tilt (c_c = c_v). Then v_dot = u_z +
Delta_z exactly, with

    Delta_z = (tau_0 / tau_h - 1)(g + u_z) + a_d                                                      (V3)

the weight the thrust model gets wrong, plus the rest: what the USDE estimates. The hover thrust it implies is
tau_h = tau_0 / (1 + (Delta_z - a_d)/(g + u_z)), reported with a_d taken as 0 (``hover_thrust_estimate``). The law
is ``law.chain_law`` with e = h - h_ref (no wrap): the same equations as on the attitude's axes, in metres.
Pure: time is the caller's (the autopilot's clock), no I/O.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from funnelpilot.control.funnel import Funnel, start_state
from funnelpilot.control.law import chain_law, law_params, usde_start
from funnelpilot.control.usde import USDE

#: Standard gravity [m/s^2]
G_M_S2 = 9.80665
#: Smallest c_c used in (V2) (at most 2 x the thrust of level flight), as the attitude's tilt compensation.
TILT_COS_FLOOR = 0.5


class HeightReference(NamedTuple):
    """h_ref [m], its rate [m/s] and acceleration [m/s^2]."""

    height_m: float
    rate_m_s: float = 0.0
    accel_m_s2: float = 0.0


class HeightLaw:
    """The paper's law on the height: ``k_s`` [s] the USDE's filter, ``alpha_m``, ``l_per_s``, ``gamma_m`` the
    funnel (17) of the height error [m], ``k_theta`` [1/s], ``k_omega`` [1/s] the gains, ``cross_weight_m_s2``
    the backstepping cross term's w [m/s^2] (docs/derivation.md section 4)."""

    def __init__(
        self,
        *,
        k_s: float,
        alpha_m: float,
        l_per_s: float,
        gamma_m: float,
        k_theta: float,
        k_omega: float,
        cross_weight_m_s2: float = 0.0,
    ) -> None:
        USDE(k_s)  # validates k
        Funnel(alpha_m, l_per_s, gamma_m)  # validates the funnel
        for name, value in (("k_theta", k_theta), ("k_omega", k_omega)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"vertical.gains.{name} must be a finite number > 0, got {value!r}")
        if not (math.isfinite(cross_weight_m_s2) and cross_weight_m_s2 >= 0):
            raise ValueError(f"vertical.gains.cross_term_m_s2 must be >= 0, got {cross_weight_m_s2!r}")
        self.alpha_m, self.gamma_m = float(alpha_m), float(gamma_m)
        self._params = law_params(
            float(k_s),
            float(alpha_m),
            float(l_per_s),
            float(gamma_m),
            float(k_theta),
            float(k_omega),
            float(cross_weight_m_s2),
        )
        self._usde: tuple | None = None
        self._funnel: tuple | None = None
        self.restarts = 0
        self.status: dict[str, float] = {}

    def reset(
        self,
        t_s: float,
        height_m: float,
        rate_m_s: float,
        reference: HeightReference,
        delta_hat_m_s2: float = 0.0,
    ) -> None:
        """Start the USDE and the funnel at ``t_s`` [s], alpha widened if |e(0)| needs it. The USDE starts at
        Delta_hat = ``delta_hat_m_s2`` (0: the paper's start, no prior knowledge; the client's take-off primes it
        with what the lift-off showed): lag = 0 and uf = -Delta_hat in (6)."""
        prior = float(delta_hat_m_s2)
        if not math.isfinite(prior):
            raise ValueError(f"HeightLaw.reset: delta_hat_m_s2 must be finite, got {delta_hat_m_s2!r}")
        t0, v0, lag, _, _ = usde_start(float(t_s), float(rate_m_s))
        self._usde = (t0, v0, lag, -prior, -prior)
        t0, alpha_eff, widened = start_state(
            float(t_s), float(height_m) - reference.height_m, self._params[1], self._params[4]
        )
        self._funnel = (t0, alpha_eff)
        self.widened_at_start = bool(widened)
        self.restarts = 0
        self.status = {}

    @property
    def running(self) -> bool:
        return self._usde is not None

    def step(self, t_s: float, height_m: float, rate_m_s: float, reference: HeightReference) -> float:
        """u_z [m/s^2] (24) for the measured height [m] and climb rate [m/s] at ``t_s`` [s]."""
        if self._usde is None:
            raise RuntimeError("HeightLaw.step before reset")
        e = float(height_m) - reference.height_m
        out = chain_law(
            float(t_s),
            e,
            float(rate_m_s),
            reference.rate_m_s,
            reference.accel_m_s2,
            self._usde,
            self._funnel,
            self._params,
        )
        u, e, theta_b, z, delta_hat, restarted, usde, self._funnel = out
        self._usde = usde[:4] + (u,)
        if restarted is not False and restarted:
            self.restarts += 1
        self.status = {"e_m": e, "theta_b_m": theta_b, "z_m_s": z, "delta_hat_m_s2": delta_hat, "u_m_s2": u}
        return u

    def hold_input(self, u_m_s2: float) -> None:
        """The vertical acceleration the thrust sent realises (``thrust_setpoint``'s, after its clip), held by the
        USDE until the next step."""
        if self._usde is not None:
            self._usde = self._usde[:4] + (float(u_m_s2),)

    def stop(self) -> None:
        """Landed, or not engaged: the estimator and the funnel are dropped; ``reset`` starts them again."""
        self._usde = self._funnel = None


def thrust_setpoint(
    u_z_m_s2: float, cos_tilt: float, hover_guess: float, compensate_tilt: bool, limits: tuple[float, float]
) -> tuple[float, float]:
    """(V2): the collective thrust [0..1] for the vertical acceleration u_z [m/s^2] with the hover-thrust guess
    tau_0, clipped to ``limits``; and the u_z that the clipped thrust realises under (V1) with tau_h = tau_0 (what
    the USDE is fed). ``cos_tilt`` is cos(roll) cos(pitch); with ``compensate_tilt`` the thrust is divided by it
    (floored at ``TILT_COS_FLOOR``)."""
    c_model = cos_tilt if compensate_tilt else 1.0  # c_v of (V1) as the client models it
    c = max(cos_tilt, TILT_COS_FLOOR) if compensate_tilt else 1.0
    thrust = hover_guess * (G_M_S2 + u_z_m_s2) / (G_M_S2 * c)
    low, high = limits
    clipped = min(max(thrust, low), high)
    if clipped == thrust and c == c_model:
        return thrust, u_z_m_s2
    return clipped, clipped * G_M_S2 * c_model / hover_guess - G_M_S2


def hover_thrust_estimate(hover_guess: float, delta_hat_m_s2: float, u_z_m_s2: float) -> float:
    """tau_h = tau_0 / (1 + Delta_hat / (g + u_z)) of (V3), the rest a_d taken as 0."""
    denominator = 1.0 + delta_hat_m_s2 / (G_M_S2 + u_z_m_s2)
    return hover_guess / denominator if denominator > 0.0 else math.nan
