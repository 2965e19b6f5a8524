"""The unknown-system-dynamics estimator (USDE), eqs. (4)-(6).

Filters (4): k dOmega2f/dt + Omega2f = Omega2 and k duf/dt + uf = u, then (6): Delta_hat = (Omega2 - Omega2f)/k - uf.
Omega2 are Euler-angle rates [rad/s], u the commanded Euler-angle acceleration [rad/s^2], k the filter constant [s].

Discretisation (docs/derivation.md, section 2 "The USDE", paragraph "Discrete time."): both filters are integrated
exactly between samples, Omega2 as a first-order hold (linear between its samples) and u as the zero-order hold the
plant really sees, so the estimate does not depend on the sample period beyond the interpolation of Omega2.

Start-up (the paragraph "Start-up (departure)." of the same section): the paper sets Omega2f(0) = 0, which makes
Delta_hat(0) = Omega2(0)/k, a spike of 100 rad/s^2 per rad/s at k = 0.01. Here Omega2f(0) = Omega2(0) and
uf(0) = 0, so Delta_hat(0) = 0 (no prior knowledge of Delta) and Theorem 3 applies from t = 0 with
Delta_tilde(0) = Delta(0).
"""

from __future__ import annotations

import math

import numpy as np


class USDE:
    """Estimate Delta of eq. (3) from Euler-angle rates and the applied u (eqs. 4-6), on arrays or on one axis's
    floats (the same arithmetic: ``update`` uses operators only)."""

    def __init__(self, k_s: float) -> None:
        if not (k_s > 0 and math.isfinite(k_s)):
            raise ValueError(f"usde.k must be a positive number of seconds, got {k_s!r}")
        self.k_s = float(k_s)
        self.estimate: np.ndarray | None = None  #: Delta_hat after the last update [rad/s^2]

    def reset(self, t_s: float, euler_rates_rad_s: np.ndarray | float) -> None:
        """Start at ``t_s`` with Omega2f = Omega2 and uf = 0, so that Delta_hat = 0 (no start-up spike). Omega2 is
        an array, (3,) or (3, N), or one axis's float: the filters then run on floats (the law's one vehicle)."""
        self._t = float(t_s)
        if isinstance(euler_rates_rad_s, float):
            self._omega2 = euler_rates_rad_s
            self._lag = self._u = self._u_f = self.estimate = 0.0
            return
        self._omega2 = np.array(euler_rates_rad_s, dtype=float)
        self._lag = np.zeros_like(self._omega2)  #: Omega2f - Omega2 [rad/s]
        self._u = np.zeros_like(self._omega2)
        self._u_f = np.zeros_like(self._omega2)
        self.estimate = np.zeros_like(self._omega2)

    def update(self, t_s: float, euler_rates_rad_s: np.ndarray | float) -> np.ndarray | float:
        """Advance the filters (4) to ``t_s`` with the new sample Omega2(t_s) and return Delta_hat (6) [rad/s^2].

        A sample at or before the previous time (a duplicate or time running backwards) leaves the filters as
        they are and returns the previous estimate.
        """
        h = t_s - self._t
        if not h > 0.0:
            return self.estimate
        self._lag, self._u_f = filters(self._lag, self._u_f, self._u, self._omega2, euler_rates_rad_s, h, self.k_s)
        self._omega2 = euler_rates_rad_s
        self._t = float(t_s)
        self.estimate = estimate(self._lag, self._u_f, self.k_s)
        return self.estimate

    def hold_input(self, u_rad_s2: np.ndarray | float) -> None:
        """Record u [rad/s^2], the Euler-angle acceleration applied from now until the next update."""
        self._u = u_rad_s2


def filters(
    lag: float | np.ndarray,
    u_f: float | np.ndarray,
    u_held: float | np.ndarray,
    omega2_prev: float | np.ndarray,
    omega2: float | np.ndarray,
    h_s: float,
    k_s: float,
) -> tuple[float | np.ndarray, float | np.ndarray]:
    """The filters (4) advanced exactly over one sample period ``h_s`` [s]: returns (lag, uf), with lag =
    Omega2f - Omega2 [rad/s] and uf [rad/s^2]. Omega2 goes linearly from ``omega2_prev`` to ``omega2`` over the
    period and u is ``u_held`` throughout. Operators only: floats, arrays, or compiled for a batch
    (``compiled_batch``)."""
    a = math.exp(-h_s / k_s)
    b = 1.0 - a
    # (4), exact for Omega2 linear over [t - h, t] (slope s = (v1 - v0)/h): Omega2f(h) = v1 - k s + a (x0 - v0 + k s),
    # so the lag Omega2f - Omega2 goes from y0 to a y0 - b k s
    lag = a * lag - (b * k_s / h_s) * (omega2 - omega2_prev)
    # (4), exact for u held over [t - h, t]
    return lag, a * u_f + b * u_held


def estimate(lag: float | np.ndarray, u_f: float | np.ndarray, k_s: float) -> float | np.ndarray:
    """(6): Delta_hat = (Omega2 - Omega2f)/k - uf = -lag/k - uf [rad/s^2]."""
    return (-1.0 / k_s) * lag - u_f
