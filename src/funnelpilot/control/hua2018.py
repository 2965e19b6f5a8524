"""The "conventional controller [37]": TD + ESO + nonsingular fast terminal sliding mode (NFTSM).

Hua, Wang, Chen and You, "Tracking differentiator and extended state observer-based nonsingular fast terminal
sliding mode attitude control for a quadrotor", Nonlinear Dynamics 94 (2018). Here on the chain-of-integrators
form (3), per axis: Omega1_dot = Omega2, Omega2_dot = u + Delta, with Omega1 = Theta and Omega2 = Gamma omega.

Tracking differentiator (linear second-order TD, fed the reference angle r only)::

    x1' = x2,   x2' = -td_r^2 (x1 - r) - 2 td_r x2                    x1 ~ r, x2 ~ r_dot, x2' ~ r_ddot

The controller uses (x1, x2, x2') and never the reference's analytic derivatives; that is the point of the TD.

Extended state observer (third order, linear, bandwidth parametrised; measured input Omega1 only)::

    eps = Omega1 - z1
    z1' = z2 + 3 w_o eps,   z2' = z3 + u + 3 w_o^2 eps,   z3' = w_o^3 eps     z1 ~ Omega1, z2 ~ Omega2, z3 ~ Delta

with u the applied Euler-angle acceleration held over the period.

NFTSM, with e = z1 - x1 and e_dot = z2 - x2 (ESO states minus TD outputs)::

    s = e + k1 |e|^g1 sign(e) + k2 |e_dot|^g2 sign(e_dot),          1 < g2 < 2,  g1 > g2
    u = x2' - z3 - (1/(k2 g2)) |e_dot|^(2-g2) sign(e_dot) (1 + k1 g1 |e|^(g1-1)) - k3 s - k4 |s|^rho sign(s)

and the torque F = J_Theta Gamma^-1(Theta) u, saturated at +-``torque_limit_nm``; u is then recomputed from the
applied F (u = Gamma J_Theta^-1 F) and that u drives the ESO, so it does not wind up.

Discrete time. The step length h = t_s - previous t_s comes from the arguments; a step with h <= 0 leaves the TD
and the ESO unchanged (the command is recomputed from their states). Over a step both are integrated by classical
fourth-order Runge-Kutta with the sampled input (Omega1 for the ESO, r for the TD) interpolated linearly between
its two samples (causal: only the previous and current samples are used) and u held; the step is split into
sub-steps so that w_o h_sub <= 0.1 and td_r h_sub <= 0.1 (one sub-step at the defaults and h = 1 ms; RK4 would be
stable up to w h ~ 2.5, so w_o h = 0.2 is well inside). Angles are unwrapped against the filter state before
integration and the angle states wrapped to [-pi, pi) after, so yaw crossing +-180 deg is harmless.

Fractional powers. The constructor enforces 1 < g2 < 2, g1 > g2 and 0 < rho < 1, so every exponent the law
applies (g1, g2, g1 - 1, 2 - g2, rho) is strictly positive; the singular factor |e_dot|^(g2-1) of s_dot is cancelled
analytically and never formed (the law is nonsingular). Each power is evaluated as min(|x|, 1e6)^a: exactly 0 at
x = 0 (0**a = 0 for a > 0), never NaN or inf, and sign(0) = 0 in numpy. So e = 0 or e_dot = 0 gives a finite u.

Start-up: TD at x1 = r(t0), x2 = 0 (it knows no derivative); ESO at z1 = Omega1, z2 = Omega2 = Gamma omega, z3 = 0.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import numpy.typing as npt

from funnelpilot.control.contract import (
    command_from_accel,
    finite,
    per_axis,
    require_positive,
    status_with_rejected,
    zero_command,
)
from funnelpilot.types import Command, Reference, VehicleState
from funnelpilot.vehicle.kinematics import PITCH_LIMIT_RAD, body_to_euler_rates, wrap_pi

#: Largest |x| fed to a fractional power (keeps x**a finite for any finite x; far beyond any physical value).
POW_BASE_MAX = 1e6
#: Largest w h per Runge-Kutta sub-step of the TD and the ESO [-].
MAX_WH_PER_SUBSTEP = 0.1


@dataclass(frozen=True)
class Hua2018Gains:
    """Default gains of the TD-ESO-NFTSM baseline (scalars or per axis); see docs/baselines.md for the choice."""

    td_r: float = 50.0  # TD speed factor r [1/s] (both TD poles at -r)
    eso_bandwidth: float = 80.0  # ESO bandwidth w_o [rad/s] (all three ESO poles at -w_o)
    k1: float = 1.0  # weight of |e|^g1 in s [rad^(1-g1)]
    g1: float = 2.0  # exponent on e [-], g1 > g2
    k2: float = 0.5  # weight of |e_dot|^g2 in s [rad^(1-g2) s^g2]
    g2: float = 1.5  # exponent on e_dot [-], 1 < g2 < 2
    k3: float = 2.0  # linear reaching gain [1/s^2]
    k4: float = 2.0  # power reaching gain [rad^(1-rho) / s^2]
    rho: float = 0.5  # reaching-law exponent [-], 0 < rho < 1


def _spow(x: np.ndarray, a) -> np.ndarray:
    """sign(x) |x|^a for a > 0: exactly 0 at x = 0, finite for every finite x."""
    return np.sign(x) * _apow(x, a)


def _apow(x: np.ndarray, a) -> np.ndarray:
    """|x|^a for a > 0, with |x| clipped to POW_BASE_MAX: exactly 0 at x = 0, finite for every finite x."""
    return np.minimum(np.abs(x), POW_BASE_MAX) ** a


def _rk4(rhs, state: tuple, h: float, n: int) -> tuple:
    """Integrate x' = rhs(x, f) over [0, h] in ``n`` RK4 sub-steps; f in [0, 1] is the fraction of the step."""
    dt = h / n
    for j in range(n):
        f0, fm, f1 = j / n, (j + 0.5) / n, (j + 1.0) / n
        k1 = rhs(state, f0)
        k2 = rhs(tuple(x + 0.5 * dt * k for x, k in zip(state, k1)), fm)
        k3 = rhs(tuple(x + 0.5 * dt * k for x, k in zip(state, k2)), fm)
        k4 = rhs(tuple(x + dt * k for x, k in zip(state, k3)), f1)
        state = tuple(x + (dt / 6.0) * (a + 2.0 * (b + c) + d) for x, a, b, c, d in zip(state, k1, k2, k3, k4))
    return state


class Hua2018:
    """TD + ESO + NFTSM attitude baseline; ``inertia_nominal`` is J_Theta [kg m^2] (see the module docstring)."""

    name = "hua2018"

    def __init__(
        self,
        *,
        inertia_nominal: npt.ArrayLike,
        gains: Hua2018Gains | None = None,
        torque_limit_nm: npt.ArrayLike = np.inf,
        pitch_limit_rad: float = PITCH_LIMIT_RAD,
    ) -> None:
        self.gains = Hua2018Gains() if gains is None else gains
        g = {key: np.asarray(value, dtype=float) for key, value in asdict(self.gains).items()}
        for key in ("td_r", "eso_bandwidth", "k1", "k2", "k3", "k4"):
            if np.any(~(g[key] > 0)) or not np.all(np.isfinite(g[key])):
                raise ValueError(f"{key} must be finite and > 0 on every axis, got {g[key]!r}")
        if np.any(~((g["g2"] > 1.0) & (g["g2"] < 2.0))):
            raise ValueError(f"g2 must lie in (1, 2) on every axis, got {g['g2']!r}")
        if np.any(~(g["g1"] > g["g2"])) or not np.all(np.isfinite(g["g1"])):
            raise ValueError(f"g1 must be finite and > g2 on every axis, got g1={g['g1']!r}, g2={g['g2']!r}")
        if np.any(~((g["rho"] > 0.0) & (g["rho"] < 1.0))):
            raise ValueError(f"rho must lie in (0, 1) on every axis, got {g['rho']!r}")
        require_positive(inertia_nominal=inertia_nominal, torque_limit_nm=torque_limit_nm)
        self.inertia_nominal = inertia_nominal
        self.torque_limit_nm = torque_limit_nm
        self.pitch_limit_rad = float(pitch_limit_rad)
        self._status: dict[str, np.ndarray] = {}

    def reset(self, t_s: float, state: VehicleState, reference: Reference) -> None:
        """Start at ``t_s``: TD at (r, 0), ESO at (Omega1, Gamma omega, 0), no previous command."""
        like = state.euler_rad
        g = self.gains
        self._g = {key: per_axis(value, like) for key, value in asdict(g).items()}
        self._j = per_axis(self.inertia_nominal, like)
        self._limit = per_axis(self.torque_limit_nm, like)
        wo, r = self._g["eso_bandwidth"], self._g["td_r"]
        self._b1, self._b2, self._b3 = 3.0 * wo, 3.0 * wo**2, wo**3
        self._wh_max = float(max(np.max(wo), np.max(r)))
        self._t = float(t_s)
        euler = np.array(state.euler_rad, dtype=float)
        omega2 = body_to_euler_rates(euler, state.body_rates_rad_s, self.pitch_limit_rad)
        self._z = (wrap_pi(euler), np.array(omega2, dtype=float), np.zeros_like(euler))  # ESO (z1, z2, z3)
        self._y_prev = wrap_pi(euler)
        ref = np.array(reference.euler_rad, dtype=float) + np.zeros_like(euler)
        self._x = (wrap_pi(ref), np.zeros_like(euler))  # TD (x1, x2)
        self._v_prev = wrap_pi(ref)
        self._u = np.zeros_like(euler)
        self.rejected = 0
        self._last = zero_command(like)
        self._status = {}

    def _advance(self, h: float, euler: np.ndarray, ref: np.ndarray) -> None:
        """Integrate the ESO and the TD over the step of length ``h`` > 0 (see the module docstring)."""
        n = max(1, math.ceil(self._wh_max * h / MAX_WH_PER_SUBSTEP))
        b1, b2, b3, u = self._b1, self._b2, self._b3, self._u
        z1 = self._z[0]
        y0 = z1 + wrap_pi(self._y_prev - z1)
        dy = wrap_pi(euler - self._y_prev)

        def eso(x: tuple, f: float) -> tuple:
            eps = y0 + f * dy - x[0]
            return x[1] + b1 * eps, x[2] + u + b2 * eps, b3 * eps

        z = _rk4(eso, self._z, h, n)
        self._z = (wrap_pi(z[0]), z[1], z[2])

        r = self._g["td_r"]
        r2, two_r = r * r, 2.0 * r
        x1 = self._x[0]
        v0 = x1 + wrap_pi(self._v_prev - x1)
        dv = wrap_pi(ref - self._v_prev)

        def td(x: tuple, f: float) -> tuple:
            return x[1], -r2 * (x[0] - (v0 + f * dv)) - two_r * x[1]

        x = _rk4(td, self._x, h, n)
        self._x = (wrap_pi(x[0]), x[1])
        self._y_prev, self._v_prev = wrap_pi(euler), ref

    def step(self, t_s: float, state: VehicleState, reference: Reference) -> Command:
        """One control period at time ``t_s`` [s]: TD, ESO, NFTSM, then F and its saturation."""
        if not finite(state):
            self.rejected += 1
            return self._last
        euler = state.euler_rad
        ref = wrap_pi(np.asarray(reference.euler_rad, dtype=float) + np.zeros_like(euler))
        h = t_s - self._t
        if h > 0.0:
            self._advance(h, euler, ref)
            self._t = float(t_s)
        g = self._g
        r = g["td_r"]
        z1, z2, z3 = self._z
        x1, x2 = self._x
        ref_accel = -(r * r) * wrap_pi(x1 - self._v_prev) - 2.0 * r * x2  # TD's x2' at the current sample
        e = wrap_pi(z1 - x1)
        e_dot = z2 - x2
        k1, g1, k2, g2 = g["k1"], g["g1"], g["k2"], g["g2"]
        s = e + k1 * _spow(e, g1) + k2 * _spow(e_dot, g2)
        u_eq = -(1.0 / (k2 * g2)) * _spow(e_dot, 2.0 - g2) * (1.0 + k1 * g1 * _apow(e, g1 - 1.0))
        u = ref_accel - z3 + u_eq - g["k3"] * s - g["k4"] * _spow(s, g["rho"])
        self._last = command_from_accel(euler, u, self._j, self._limit, self.pitch_limit_rad)  # F = J Gamma^-1 u
        self._u = u = self._last.euler_accel_rad_s2
        self._status = {
            "e": wrap_pi(euler - reference.euler_rad),
            "e_td": e,
            "e_dot_td": e_dot,
            "s": s,
            "td_angle": x1,
            "td_rate": x2,
            "td_accel": ref_accel,
            "eso_rate": z2,
            "delta_hat": z3,
            "u": u,
        }
        return self._last

    def status(self) -> dict[str, np.ndarray]:
        """e = wrap(Theta - r) [rad], the controller's e_td/e_dot_td/s, TD and ESO outputs, u, rejected."""
        return status_with_rejected(self._status, self.rejected)
