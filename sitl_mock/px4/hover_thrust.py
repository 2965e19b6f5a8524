"""PX4's hover-thrust estimator (mc_hover_thrust_estimator: ``ZeroOrderHoverThrustEkf``,
``MulticopterHoverThrustEstimator::Run``), pure.

One state, the hover thrust h, and one measurement, the vertical acceleration up a = g T / h - g of the collective
T's vertical part (T cos(tilt) here: the thrust asked is all allocated). Each cycle: P += q dt^2 (q = HTE_HT_NOISE^2);
with H = -g T / h^2, S = max(H P H + R, R) (R the learned acceleration variance times the noise scale of speeds above
HTE_VZ_THR / HTE_VXY_THR), innovation y = a - (g T / h - g), K = P H / S; within the gate (y^2 / (HTE_ACC_GATE^2 S)
< 1) h += K y within MPC_THR_HOVER -+ HTE_THR_RANGE, P = (1 - K H) P; else, when the innovations stay one-sided
(the test ratio's 1 s low-pass above 0.2), P is bumped. R learns the residual's variance (2 s). The estimate is
valid once P < 0.001 (the first time also with the test passing) for 2 s. It runs in the air only (not landed,
more than 1 m above the ground), and starts again at MPC_THR_HOVER, HTE_HT_ERR_INIT when disarmed. mc_pos_control
flies the valid estimate as its hover thrust (MPC_USE_HTE), the land detector uses it too.
"""

from __future__ import annotations

from typing import NamedTuple

ONE_G = 9.80665
PERIOD_S = 0.01  #: the estimator runs on vehicle_local_position (EKF2's 100 Hz)


class HteParams(NamedTuple):
    ht_noise: float = 0.0036  #: HTE_HT_NOISE
    acc_gate: float = 3.0  #: HTE_ACC_GATE
    ht_err_init: float = 0.1  #: HTE_HT_ERR_INIT
    vxy_thr: float = 10.0  #: HTE_VXY_THR [m/s]
    vz_thr: float = 2.0  #: HTE_VZ_THR [m/s]
    thr_range: float = 0.2  #: HTE_THR_RANGE
    thr_hover: float = 0.5  #: MPC_THR_HOVER


class HoverThrustEstimator:
    """The estimate ``hover`` and its validity ``valid``; ``update`` once per mock step (it runs at 100 Hz)."""

    def __init__(self, params: HteParams | None = None) -> None:
        self.params = params or HteParams()
        self.valid = False
        self._valid_since: float | None = None
        self._next_t = 0.0
        self._last_t: float | None = None
        self.reset()

    def reset(self) -> None:
        p = self.params
        self.hover = min(max(p.thr_hover, 0.1), 0.9)
        self.var = p.ht_err_init**2
        self.acc_var = 5.0
        self.residual_lpf = 0.0
        self.ratio_lpf = 0.0
        self.test_ratio = 0.0
        self.valid = False
        self._valid_since = None
        self._last_t = None

    def update(
        self, t_s: float, armed: bool, in_air: bool, accel_up_m_s2: float, thrust_up: float, speeds: tuple
    ) -> None:
        """At sim time ``t_s``: the vertical acceleration up [m/s^2], the collective's vertical part, and the
        (horizontal, vertical) speeds [m/s]; ``in_air``: not landed, above 1 m."""
        if t_s < self._next_t - 1e-9:
            return
        self._next_t = t_s + PERIOD_S
        dt = PERIOD_S if self._last_t is None else t_s - self._last_t
        self._last_t = t_s
        if not (armed and in_air):
            self.valid, self._valid_since = False, None
            if not armed:
                self.reset()
            return
        p = self.params
        lo, hi = min(max(p.thr_hover - p.thr_range, 0.0), 0.8), min(max(p.thr_hover + p.thr_range, 0.2), 0.9)
        self.var += p.ht_noise**2 * dt * dt
        scale = max(max(abs(speeds[1]) - p.vz_thr + 1.0, 1.0), max(speeds[0] - p.vxy_thr + 1.0, 1.0))
        r = self.acc_var * scale * scale
        h = self.hover
        big_h = -ONE_G * thrust_up / (h * h)
        s = max(big_h * self.var * big_h + r, r)
        innov = accel_up_m_s2 - (ONE_G * thrust_up / h - ONE_G)
        k = self.var * big_h / s
        ratio = innov * innov / (p.acc_gate * p.acc_gate * s)
        residual = innov
        if ratio < 1.0:
            self.hover = min(max(h + k * innov, lo), hi)
            self.var = min(max((1.0 - k * big_h) * self.var, 1e-10), 1.0)
            residual = accel_up_m_s2 - (ONE_G * thrust_up / self.hover - ONE_G)
        elif abs(self.ratio_lpf) > 0.2:
            self.var += 1e3 * p.ht_noise**2 * dt * dt
        a = dt / (1.0 + dt)
        self.residual_lpf = (1.0 - a) * self.residual_lpf + a * residual
        signed = min(max(ratio if innov >= 0.0 else -ratio, -1.0), 1.0)
        self.ratio_lpf = (1.0 - a) * self.ratio_lpf + a * signed
        b = dt / (2.0 + dt)
        unbiased = residual - self.residual_lpf
        self.acc_var = min(
            max((1.0 - b) * self.acc_var + b * (unbiased * unbiased + big_h * self.var * big_h), 1.0), 400.0
        )
        self.test_ratio = ratio
        ok = self.var < 0.001 and (self.valid or ratio < 1.0)
        if not ok:
            self._valid_since = None
            self.valid = False
        else:
            if self._valid_since is None:
                self._valid_since = t_s
            self.valid = self.valid or t_s - self._valid_since >= 2.0 - 1e-9
