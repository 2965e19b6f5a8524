"""The client's vertical channel: what the thrust of each SET_ATTITUDE_TARGET is (docs/derivation.md section 8).

``VerticalSettings`` is the config's ``vertical`` section. ``HeightChannel`` flies it, pure (the caller's clock, no
I/O): it is fed the height samples (LOCAL_POSITION_NED's z and vz, time_boot_ms) and asked, with each attitude
command, for the thrust. In ``hold``, ``reference`` and ``climb-rate`` the height law (``control.vertical``) steps
on each new height sample and its u_z [m/s^2] is held until the next; the thrust of (V2) is computed from it at
each command with that command's tilt. In ``fixed-thrust`` the thrust is ``offboard.hover_thrust`` (tilt
compensated), as before issue 17.

The client's own take-off (``start_takeoff``) ramps the thrust up from its neutral value until the vehicle lifts
off (the ground holds it: a height law integrating against it would wind its estimate up, which is what flipped
the real ArduPilot SITL), then starts the height law there with its estimate primed by the lift-off's evidence
(the thrust that lifted the vehicle is at least its hover thrust), on a reference that climbs to the take-off
height at ``phase_rate_m_s``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from funnelpilot.control.vertical import G_M_S2, HeightLaw, HeightReference, hover_thrust_estimate, thrust_setpoint
from funnelpilot.expressions import parse_expression

MODES = ("hold", "reference", "climb-rate", "fixed-thrust")
#: The client's take-off: the thrust ramps up at this rate [1/s] from the neutral thrust until lift-off.
TAKEOFF_THRUST_RAMP_PER_S = 0.25
#: Lift-off: the height has risen this much [m] above the ground's, or the climb rate exceeds LIFTOFF_CLIMB_M_S.
LIFTOFF_RISE_M = 0.15
LIFTOFF_CLIMB_M_S = 0.3
#: The take-off's climb accelerates and brakes at this [m/s^2] (a trapezoid of climb rate: r_ddot is bounded).
CLIMB_ACCEL_M_S2 = 0.5
#: The take-off's climb is done when the reference has reached the take-off height and |e| is below this share of
#: the funnel's gamma.
CLIMB_DONE_GAMMA_SHARE = 1.0
#: The time constant [s] over which the climb rate's bias against the height's own derivative is learned (the
#: complementary filter of ``on_height``): PX4 1.17 SITL's EKF2 reported a climb of +0.15-0.29 m/s for 12 s while
#: its height fell 0.33 m, and the height law, flying that vz, settled 0.3-0.4 m low.
CLIMB_BIAS_TAU_S = 1.0


@dataclass(frozen=True)
class VerticalSettings:
    """The config's ``vertical`` section (docs/parameters.md); heights up [m], rates [m/s]."""

    mode: str = "hold"
    height_m: str | None = None  #: mode reference: height above the engagement height, an expression in t [s]
    climb_rate_m_s: str | None = None  #: mode climb-rate: an expression in t [s]
    k_s: float = 0.1
    alpha_m: float = 1.5
    l_per_s: float = 0.5
    gamma_m: float = 0.2
    k_theta: float = 1.0
    k_omega: float = 3.0
    cross_term_m_s2: float = 0.0
    thrust_limits: tuple[float, float] = (0.08, 0.92)
    position_rate_hz: float = 50.0
    position_timeout_s: float = 0.5
    takeoff_m: float | None = None
    takeoff_by: str = "auto"  #: "auto" | "autopilot" | "client"
    land: bool = False
    phase_rate_m_s: float = 0.7
    height_wait_s: float = 60.0  #: with a take-off: how long to wait for the first LOCAL_POSITION_NED [s]

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"vertical.mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.takeoff_by not in ("auto", "autopilot", "client"):
            raise ValueError(f"vertical.takeoff_by must be auto, autopilot or client, got {self.takeoff_by!r}")
        for key in ("height_m", "climb_rate_m_s"):
            text = getattr(self, key)
            if text is not None:
                parse_expression(text, f"vertical.{key}")
        needs = {"reference": "height_m", "climb-rate": "climb_rate_m_s"}.get(self.mode)
        if needs is not None and getattr(self, needs) is None:
            raise ValueError(f"vertical.{needs}: missing: vertical.mode {self.mode} needs it")
        low, high = self.thrust_limits
        if not 0.0 <= low < high <= 1.0:
            raise ValueError(f"vertical.thrust_limits must be 0 <= min < max <= 1, got {self.thrust_limits!r}")
        if self.takeoff_m is not None and not 0.0 < self.takeoff_m < math.inf:
            raise ValueError(f"vertical.takeoff_m must be > 0, got {self.takeoff_m!r}")
        for key in ("position_rate_hz", "position_timeout_s", "phase_rate_m_s"):
            if not 0.0 < getattr(self, key) < math.inf:
                raise ValueError(f"vertical.{key} must be a finite number > 0, got {getattr(self, key)!r}")
        if not 0.0 <= self.height_wait_s < math.inf:
            raise ValueError(f"vertical.height_wait_s must be a finite number >= 0, got {self.height_wait_s!r}")
        HeightLaw(**self.law_settings())  # validates the law's settings

    def law_settings(self) -> dict[str, float]:
        """``HeightLaw``'s keyword arguments."""
        return dict(
            k_s=self.k_s,
            alpha_m=self.alpha_m,
            l_per_s=self.l_per_s,
            gamma_m=self.gamma_m,
            k_theta=self.k_theta,
            k_omega=self.k_omega,
            cross_weight_m_s2=self.cross_term_m_s2,
        )

    @property
    def flies_height(self) -> bool:
        """True when the height law computes the thrust (not ``fixed-thrust``)."""
        return self.mode != "fixed-thrust"

    @classmethod
    def from_config(cls, config: Mapping[str, Any], **overrides: Any) -> VerticalSettings:
        """From a config dict's ``vertical`` section (``config.load_config``'s keys) plus keyword overrides."""
        section = config.get("vertical") or {}
        fun, gains, usde = section.get("funnel", {}), section.get("gains", {}), section.get("usde", {})
        values: dict[str, Any] = {k: section[k] for k in _FLAT_KEYS if k in section}
        if "thrust_limits" in section:
            values["thrust_limits"] = tuple(float(x) for x in section["thrust_limits"])
        if "k" in usde:
            values["k_s"] = usde["k"]
        values.update({field: fun[key] for field, key in _FUNNEL_KEYS if key in fun})
        values.update({k: gains[k] for k in ("k_theta", "k_omega", "cross_term_m_s2") if k in gains})
        values.update(overrides)
        return cls(**values)


#: The ``vertical`` keys that are fields of ``VerticalSettings`` by the same name.
_FLAT_KEYS = (
    "mode", "height_m", "climb_rate_m_s", "position_rate_hz", "position_timeout_s", "takeoff_m", "takeoff_by", "land",
    "phase_rate_m_s", "height_wait_s",
)  # fmt: skip
#: (field, key of vertical.funnel)
_FUNNEL_KEYS = (("alpha_m", "alpha_m"), ("l_per_s", "l"), ("gamma_m", "gamma_m"))


class HeightChannel:
    """The thrust of the client's commands, pure. ``hover_guess`` is tau_0 of (V2) (``offboard.hover_thrust``);
    ``compensate_tilt``: divide by cos(roll) cos(pitch) (False where the autopilot does it: ArduPilot's
    ATC_ANGLE_BOOST)."""

    def __init__(self, settings: VerticalSettings, hover_guess: float, compensate_tilt: bool) -> None:
        self.settings = settings
        self.hover_guess = float(hover_guess)
        self.compensate_tilt = bool(compensate_tilt)
        self.law = HeightLaw(**settings.law_settings())
        self._height_fn = self._rate_fn = None
        if settings.height_m is not None:
            self._height_fn = _with_derivatives(settings.height_m, "vertical.height_m")
        if settings.climb_rate_m_s is not None:
            self._rate_fn = _with_derivatives(settings.climb_rate_m_s, "vertical.climb_rate_m_s")
        self.u_z = 0.0  #: the law's u_z held until the next height sample [m/s^2]
        self.sample: tuple[float, float, float] | None = None  #: the last (t [s], height [m], climb rate [m/s])
        self.phase = "idle"  #: "idle" | "ground-ramp" | "climb" | "flying"
        self._t0 = 0.0  #: time the law's reference starts [s]
        self._h0 = 0.0  #: height its reference starts from [m]
        self._climb_to: float | None = None  #: the take-off height the reference climbs to [m]
        self._ramp: tuple[float, float] | None = None  #: (t [s], thrust) the ground ramp started at
        self._ground_m = 0.0
        self._climbed_at: float | None = None
        self._rate_integral = (0.0, 0.0)  #: climb-rate mode: (t since start [s], height climbed [m])
        self._raw: tuple[float, float, float] | None = None  #: the last sample as it came (t, h, climb rate)
        self.rows: list[tuple[float, ...]] = []  #: per height sample: t, h, h_ref, e, theta_b, Delta_hat, u_z, thrust
        self.climb_bias_m_s = 0.0  #: the climb rate's bias against the height's derivative (``on_height``) [m/s]

    # ----------------------------------------------------------------------------------------- inputs

    def on_height(self, t_s: float, height_m: float, climb_m_s: float) -> None:
        """A height sample (up, from LOCAL_POSITION_NED: -z, -vz) at the autopilot's time ``t_s`` [s]; one at or
        before the last is ignored. Steps the law where it flies."""
        if not (math.isfinite(height_m) and math.isfinite(climb_m_s)):
            return
        if self.sample is not None and t_s <= self.sample[0]:
            return
        if self._raw is not None:  # the bias: the mean climb rate over the interval less the height's change rate
            t0, h0, v0 = self._raw
            dt = t_s - t0
            if dt > 0.0:
                bias = 0.5 * (v0 + climb_m_s) - (height_m - h0) / dt
                self.climb_bias_m_s += dt / (CLIMB_BIAS_TAU_S + dt) * (bias - self.climb_bias_m_s)
        self._raw = (t_s, height_m, climb_m_s)
        climb_m_s -= self.climb_bias_m_s  # the climb rate the law flies: without the bias the height disowns
        self.sample = (t_s, height_m, climb_m_s)
        if self.phase == "ground-ramp" and (
            height_m - self._ground_m >= LIFTOFF_RISE_M or climb_m_s >= LIFTOFF_CLIMB_M_S
        ):
            self._lift_off(t_s, height_m, climb_m_s)
        if self.phase in ("climb", "flying") and self.law.running:
            ref = self.reference(t_s)
            self.u_z = self.law.step(t_s, height_m, climb_m_s, ref)
            status = self.law.status
            if (
                self.phase == "climb"
                and ref.rate_m_s == 0.0
                and ref.height_m == self._climb_to  # the climb's end (its start has no rate either)
                and abs(status["e_m"]) < CLIMB_DONE_GAMMA_SHARE * (self.settings.gamma_m)
            ):
                self.phase, self._climbed_at = "flying", t_s
            self.rows.append(
                (t_s, height_m, ref.height_m, status["e_m"], status["theta_b_m"], status["delta_hat_m_s2"],
                 self.u_z, math.nan)
            )  # fmt: skip

    # ----------------------------------------------------------------------------------------- phases

    def engage(self, t_s: float) -> bool:
        """Start the height law at the last height sample (hold: the height there), its reference time at
        ``t_s``. False (and nothing started) without a height sample, or in ``fixed-thrust``."""
        if not self.settings.flies_height or self.sample is None:
            return False
        _, h, v = self.sample
        self._t0, self._h0, self._climb_to = t_s, h, None
        self._rate_integral = (0.0, 0.0)
        self.law.reset(t_s, h, v, self.reference(t_s))
        self.u_z = 0.0
        self.phase = "flying"
        self._climbed_at = t_s
        return True

    def start_takeoff(self, t_s: float) -> None:
        """The client's take-off from the ground: ramp the thrust up from its lower limit until lift-off."""
        self._ground_m = self.sample[1] if self.sample is not None else 0.0
        self._ramp = (t_s, self.settings.thrust_limits[0])
        self.law.stop()
        self.phase = "ground-ramp"

    def _lift_off(self, t_s: float, height_m: float, climb_m_s: float) -> None:
        """Lift-off: the height law starts here, its estimate primed with the hover thrust at most the thrust that
        lifted the vehicle (V3, a_d = 0), its reference climbing to ``takeoff_m`` above the ground."""
        thrust = self.ramp_thrust(t_s)
        prior = G_M_S2 * (1.0 - thrust / self.hover_guess)  # Delta_z of (V3) in hover with tau_h = thrust
        self._t0, self._h0 = t_s, height_m
        self._climb_to = self._ground_m + float(self.settings.takeoff_m or 0.0)
        self.law.reset(t_s, height_m, climb_m_s, self.reference(t_s), delta_hat_m_s2=prior)
        self.u_z = -prior
        self.phase = "climb"

    def ramp_thrust(self, t_s: float) -> float:
        """The ground ramp's thrust at ``t_s`` [s], up to the upper thrust limit."""
        t_start, thrust0 = self._ramp
        return min(thrust0 + TAKEOFF_THRUST_RAMP_PER_S * max(t_s - t_start, 0.0), self.settings.thrust_limits[1])

    def stop(self) -> None:
        """The client stopped commanding (or the vehicle landed): the law is dropped and records nothing more
        (``engage`` starts it again)."""
        self.law.stop()
        self.phase = "idle"

    @property
    def climbed_at(self) -> float | None:
        """The time [s] the take-off's climb was done (or the height law engaged in the air), None before."""
        return self._climbed_at

    # ----------------------------------------------------------------------------------------- reference

    def reference(self, t_s: float) -> HeightReference:
        """h_ref [m], its rate [m/s] and acceleration [m/s^2] at ``t_s`` [s]."""
        t = t_s - self._t0
        if self._climb_to is not None:  # the take-off's climb, then the take-off height held
            return climb_profile(t, self._h0, self._climb_to, self.settings.phase_rate_m_s, CLIMB_ACCEL_M_S2)
        mode = self.settings.mode
        if mode == "reference":
            f, df, ddf = self._height_fn
            return HeightReference(self._h0 + f(t), df(t), ddf(t))
        if mode == "climb-rate":
            f, df, _ = self._rate_fn
            return HeightReference(self._h0 + self._climbed(t, f), f(t), df(t))
        return HeightReference(self._h0)

    def _climbed(self, t: float, rate: Callable[[float], float]) -> float:
        """The integral of the climb rate from 0 to ``t`` [m] (trapezoids on the times asked, which only grow)."""
        t_prev, climbed = self._rate_integral
        if t > t_prev:
            climbed += 0.5 * (rate(t_prev) + rate(t)) * (t - t_prev)
            self._rate_integral = (t, climbed)
        return climbed

    # ----------------------------------------------------------------------------------------- output

    def thrust(self, t_s: float, cos_roll: float, cos_pitch: float, neutral: float) -> float:
        """The thrust [0..1] of a command at ``t_s`` [s] with the attitude's cosines; ``neutral`` is what the
        client sends where the height law does not fly (the fixed thrust, tilt compensated as before)."""
        if self.phase == "ground-ramp":
            return self.ramp_thrust(t_s)
        if not self.law.running or self.phase not in ("climb", "flying"):
            return neutral
        thrust, u_applied = thrust_setpoint(
            self.u_z, cos_roll * cos_pitch, self.hover_guess, self.compensate_tilt, self.settings.thrust_limits
        )
        self.law.hold_input(u_applied)
        if self.rows and math.isnan(self.rows[-1][-1]):
            self.rows[-1] = (*self.rows[-1][:-1], thrust)
        return thrust

    def hover_estimate(self) -> float:
        """tau_h of (V3) from the law's last estimate (nan before it ran)."""
        status = self.law.status
        if not status:
            return math.nan
        return hover_thrust_estimate(self.hover_guess, status["delta_hat_m_s2"], status["u_m_s2"])

    def figures(self, after_s: float | None = None) -> dict[str, Any]:
        """``flight.vertical``: height_rms_m and height_max_error_m over the samples after ``after_s`` [s]
        (default: after the climb), thrust_min/max sent, the hover thrust estimated (median of the last 2 s)."""
        rows = np.array(self.rows, dtype=float).reshape(-1, 8)
        start = self._climbed_at if after_s is None else after_s
        late = rows[rows[:, 0] >= start] if start is not None else rows[:0]
        thrust = rows[:, 7][np.isfinite(rows[:, 7])]
        out: dict[str, Any] = {
            "mode": self.settings.mode,
            "hover_thrust_guess": self.hover_guess,
            "height_rms_m": float(np.sqrt(np.mean(late[:, 3] ** 2))) if len(late) else math.nan,
            "height_max_error_m": float(np.max(np.abs(late[:, 3]))) if len(late) else math.nan,
            "thrust_min": float(thrust.min()) if thrust.size else math.nan,
            "thrust_max": float(thrust.max()) if thrust.size else math.nan,
            "funnel_ratio_max": float(np.max(np.abs(late[:, 3]) / late[:, 4])) if len(late) else math.nan,
            "restarts": int(self.law.restarts),
            "samples": len(rows),
            "climb_rate_bias_m_s": self.climb_bias_m_s,
        }
        if len(late):
            recent = late[late[:, 0] >= late[-1, 0] - 2.0]
            estimates = [
                hover_thrust_estimate(self.hover_guess, d, u) for d, u in zip(recent[:, 5], recent[:, 6], strict=True)
            ]
            out["hover_thrust_estimate"] = float(np.median(estimates))
        else:
            out["hover_thrust_estimate"] = math.nan
        return out


def climb_profile(t_s: float, start_m: float, end_m: float, rate_m_s: float, accel_m_s2: float) -> HeightReference:
    """The height [m], climb rate [m/s] and acceleration [m/s^2] ``t_s`` [s] into a climb (or descent) from
    ``start_m`` to ``end_m`` that accelerates at ``accel_m_s2`` to ``rate_m_s``, cruises and brakes to a stop at
    ``end_m`` (a triangle where the distance is too short to reach the rate)."""
    distance = abs(end_m - start_m)
    sign = 1.0 if end_m >= start_m else -1.0
    v = min(rate_m_s, math.sqrt(distance * accel_m_s2))  # the top rate
    t_ramp = v / accel_m_s2
    t_cruise = (distance - v * t_ramp) / v if v > 0.0 else 0.0
    t = max(t_s, 0.0)
    if t < t_ramp:
        h, rate, acc = 0.5 * accel_m_s2 * t * t, accel_m_s2 * t, accel_m_s2
    elif t < t_ramp + t_cruise:
        h, rate, acc = 0.5 * v * t_ramp + v * (t - t_ramp), v, 0.0
    elif t < 2.0 * t_ramp + t_cruise:
        left = 2.0 * t_ramp + t_cruise - t
        h, rate, acc = distance - 0.5 * accel_m_s2 * left * left, accel_m_s2 * left, -accel_m_s2
    else:
        return HeightReference(end_m)
    return HeightReference(start_m + sign * h, sign * rate, sign * acc)


def _with_derivatives(text: str, name: str) -> tuple[Callable[[float], float], ...]:
    """An expression and its first two exact derivatives, as functions of t [s]."""
    expr = parse_expression(text, name)
    d1 = expr.derivative()
    return expr, d1, d1.derivative()
