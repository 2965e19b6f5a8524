"""The funnel, eqs. (17)-(21), with the derivative of |e| taken correctly.

Funnel function (17): theta_b(t) = alpha exp(-l t) + gamma [rad], per axis.
Funnel variable (18): zeta = e / sqrt(D), D = theta_b - |e|.

The paper's (19)-(20) differentiate |e| as |e_dot|; the right derivative is sign(e) e_dot, which makes its mu
depend on e_dot. Collecting the e_dot terms (docs/derivation.md, "The funnel") gives the same form (20),
zeta_dot = chi (e_dot + mu), with

    chi = dzeta/de = (2 theta_b - |e|) / (2 D^(3/2)),     mu = -e theta_b_dot / (2 theta_b - |e|),

and the virtual control (21), tau = r_dot - k_theta zeta / chi - mu, then reads

    tau = r_dot + g,   g = e (theta_b_dot - 2 k_theta D) / (2 theta_b - |e|),

so that with e_dot = z + tau - r_dot the closed loop is exactly (25): zeta_dot = -k_theta zeta + chi z. Unlike zeta
and chi, g stays bounded as |e| -> theta_b (it tends to e theta_b_dot / theta_b). The law needs tau_dot = r_ddot +
g_dot, computed here analytically from e, e_dot and the funnel's own derivatives (no numerical differentiation).

Outside the funnel the formulas lose their meaning; the law restarts the funnel before that (``restart_state``).
All functions are array-generic: (3,) or (3, N) arrays, or one axis's Python floats (then with ``math``'s exp and
sqrt: numpy costs about a microsecond per call on a scalar, ``math`` 0.05).
"""

from __future__ import annotations

import math

import numpy as np

#: |e| / theta_b at which the law restarts the funnel (the formulas hold up to 1; keep a margin).
RESTART_RATIO = 0.98
#: |e| / theta_b right after a restart that had to widen alpha.
RESTART_TARGET_RATIO = 0.5
#: Smallest D = theta_b - |e| used in zeta and chi [rad], so that the status stays finite.
D_FLOOR_RAD = 1e-9


class Funnel:
    """theta_b(t) = alpha exp(-l (t - t0)) + gamma (17), per axis, with its own start time t0."""

    def __init__(self, alpha_rad, l_per_s, gamma_rad) -> None:
        alpha, l_, gamma = (np.asarray(v, dtype=float) for v in (alpha_rad, l_per_s, gamma_rad))
        if np.any(~(gamma > 0)):
            raise ValueError(f"funnel.gamma must be > 0, got {gamma!r}")
        if np.any(~(alpha >= gamma)):
            raise ValueError(f"funnel.alpha must be >= funnel.gamma (17), got alpha={alpha!r}, gamma={gamma!r}")
        if np.any(~(l_ > 0)):
            raise ValueError(f"funnel.l must be > 0, got {l_!r}")
        self.alpha_rad, self.l_per_s, self.gamma_rad = alpha, l_, gamma

    def start(self, t_s: float, error_rad: np.ndarray) -> np.ndarray:
        """Start the funnel at ``t_s`` for this initial error; returns a mask of axes whose alpha had to be widened.

        The paper requires |e(0)| < alpha + gamma; where it does not hold, alpha is widened so that
        |e| = RESTART_TARGET_RATIO * theta_b(t0) instead of dividing by zero.
        """
        if isinstance(error_rad, float):  # one axis: its parameters as floats
            self.alpha_eff, self._l, self._gamma = (float(v) for v in (self.alpha_rad, self.l_per_s, self.gamma_rad))
        else:
            shape = np.shape(error_rad)
            self.alpha_eff = np.broadcast_to(_col(self.alpha_rad, error_rad), shape).copy()
            # full-size (not (3, 1)) for the same reason as contract.per_axis: broadcasting arithmetic is slower
            self._l, self._gamma = (
                np.broadcast_to(_col(v, error_rad), shape).copy() for v in (self.l_per_s, self.gamma_rad)
            )
        self._neg_l, self._l2 = -self._l, self._l * self._l
        self.t0_s, self.alpha_eff, widened = start_state(float(t_s), error_rad, self.alpha_eff, self._gamma)
        return widened

    def bound(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """theta_b, theta_b_dot, theta_b_ddot at ``t_s`` (17) [rad, rad/s, rad/s^2]."""
        return funnel_bound(t_s - self.t0_s, self.alpha_eff, self._neg_l, self._l2, self._gamma)


def funnel_bound(since_s, alpha_eff, neg_l, l2, gamma) -> tuple:
    """theta_b = alpha exp(-l t) + gamma (17) and its first two derivatives, ``since_s`` [s] after the funnel's
    start (clamped at 0), from the effective alpha, -l, l^2 and gamma: floats (``math``), arrays (numpy), or
    compiled for a batch (``compiled_batch``)."""
    if isinstance(since_s, float):
        decay = alpha_eff * math.exp(neg_l * max(since_s, 0.0))
    else:
        decay = alpha_eff * np.exp(neg_l * np.maximum(since_s, 0.0))
    return decay + gamma, neg_l * decay, l2 * decay


def restart_state(t_s: float, e, leaving, t0_s, alpha_eff, alpha, gamma) -> tuple:
    """(t0, alpha_eff) with the axes in ``leaving`` restarted at ``t_s``: t0 = t_s and alpha_eff = max(alpha,
    |e| / RESTART_TARGET_RATIO - gamma), so that |e| sits at RESTART_TARGET_RATIO * theta_b or below. One axis's
    floats and a bool, or arrays and a mask."""
    if isinstance(leaving, bool):
        if leaving:
            return t_s, max(alpha, abs(e) / RESTART_TARGET_RATIO - gamma)
        return t0_s, alpha_eff
    widened = np.maximum(alpha, np.abs(e) / RESTART_TARGET_RATIO - gamma)
    return np.where(leaving, t_s, t0_s), np.where(leaving, widened, alpha_eff)


def start_state(t_s: float, e, alpha, gamma) -> tuple:
    """(t0, alpha_eff, widened) of a funnel started at ``t_s`` for the initial error e: where |e| reaches
    RESTART_RATIO * theta_b(t0) = RESTART_RATIO (alpha + gamma), the paper's |e(0)| < alpha + gamma fails (or
    nearly) and alpha is widened (``restart_state``); ``widened`` says where."""
    leaving = abs(e) >= RESTART_RATIO * (alpha + gamma)  # (17) at t = t0
    t0_s, alpha_eff = restart_state(t_s, e, leaving, t_s, alpha, alpha, gamma)
    return t0_s, alpha_eff, leaving


def virtual_control(e, e_dot, theta_b, theta_b_dot, theta_b_ddot, k_theta):
    """g = tau - r_dot of (21) and its time derivative g_dot [rad/s, rad/s^2].

    g = e rho with D = theta_b - |e|, M = 2 theta_b - |e| = theta_b + D, I = theta_b_dot - 2 k_theta D and
    rho = I / M. Differentiating with d|e|/dt = sign(e) e_dot, and using sign(e) g = |e| rho (docs/derivation.md):

        g_dot = (e_dot (I + 2 k |e| + |e| rho) + e (theta_b_ddot - theta_b_dot (2 k + 2 rho))) / M,

    which is dg/de e_dot + dg/dtheta_b theta_b_dot + (e / M) theta_b_ddot, grouped to take fewer operations
    (20 on arrays; each costs about 0.8 us on (3, 500)).
    """
    a = abs(e)
    d = theta_b - a
    m_inv = 1.0 / (theta_b + d)
    k2 = k_theta + k_theta
    inner = theta_b_dot - k2 * d
    rho = inner * m_inv
    rate_part = e_dot * (inner + k2 * a + a * rho)
    funnel_part = e * (theta_b_ddot - theta_b_dot * (k2 + (rho + rho)))
    return e * rho, (rate_part + funnel_part) * m_inv


def funnel_variable(e, theta_b):
    """zeta (18) and chi = dzeta/de of the corrected (20); D is floored at D_FLOOR_RAD so both stay finite."""
    a = abs(e)
    sqrt, maximum = (math.sqrt, max) if isinstance(a, float) else (np.sqrt, np.maximum)
    d = maximum(theta_b - a, D_FLOOR_RAD)
    sqrt_d = sqrt(d)
    return e / sqrt_d, (2.0 * theta_b - a) / (2.0 * d * sqrt_d)


def _col(values: np.ndarray, like) -> np.ndarray:
    like_ndim = np.ndim(like)
    return values if values.ndim == like_ndim or values.ndim == 0 else values.reshape((3,) + (1,) * (like_ndim - 1))
