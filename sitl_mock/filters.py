"""The low-pass filters the autopilots run on their gyro and inside their controllers, on one axis's floats."""

from __future__ import annotations

import math


def lowpass_alpha(dt_s: float, cutoff_hz: float) -> float:
    """The factor of a first-order low-pass y += a (x - y): dt / (dt + 1/(2 pi f)) (PX4 ``AlphaFilter``, ArduPilot
    ``calc_lowpass_alpha_dt``); 1 (no filter) for f <= 0 or dt <= 0."""
    if cutoff_hz <= 0.0 or dt_s <= 0.0:
        return 1.0
    return dt_s / (dt_s + 1.0 / (2.0 * math.pi * cutoff_hz))


class Butterworth2:
    """Second-order Butterworth low-pass in direct form II (PX4 ``math::LowPassFilter2p``, ArduPilot
    ``LowPassFilter2p``) at ``cutoff_hz`` for samples at ``sample_hz``: with W = tan(pi f/fs), c = 1 + sqrt2 W + W^2,
    b0 = W^2/c, b1 = 2 b0, b2 = b0, a1 = 2(W^2 - 1)/c, a2 = (1 - sqrt2 W + W^2)/c. A cutoff of 0 (or at or above
    the Nyquist frequency) passes the samples through. The first sample starts it in its steady state."""

    __slots__ = ("b0", "a1", "a2", "d1", "d2", "on", "started")

    def __init__(self, sample_hz: float, cutoff_hz: float) -> None:
        self.on = 0.0 < cutoff_hz < 0.5 * sample_hz
        self.b0 = self.a1 = self.a2 = 0.0
        if self.on:
            w = math.tan(math.pi * cutoff_hz / sample_hz)
            c = 1.0 + math.sqrt(2.0) * w + w * w
            self.b0 = w * w / c
            self.a1 = 2.0 * (w * w - 1.0) / c
            self.a2 = (1.0 - math.sqrt(2.0) * w + w * w) / c
        self.reset()

    def reset(self) -> None:
        self.d1 = self.d2 = 0.0
        self.started = False

    def state(self) -> tuple[float, float, bool]:
        """What ``apply`` changes, for ``set_state``."""
        return self.d1, self.d2, self.started

    def set_state(self, state: tuple[float, float, bool]) -> None:
        self.d1, self.d2, self.started = state

    def apply(self, x: float) -> float:
        """The filtered value of the next sample ``x``."""
        if not self.on:
            return x
        if not self.started:  # steady state at x: d = x / (1 + a1 + a2)
            self.started = True
            self.d1 = self.d2 = x / (1.0 + self.a1 + self.a2)
        d0 = x - self.d1 * self.a1 - self.d2 * self.a2
        y = self.b0 * (d0 + 2.0 * self.d1 + self.d2)
        self.d2 = self.d1
        self.d1 = d0
        return y
