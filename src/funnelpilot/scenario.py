"""From a validated config to the parts of a run: reference, disturbance, plant, controllers, initial state.

This is wiring, not math: every value is converted to SI and radians here, once.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from funnelpilot.config import ConfigError
from funnelpilot.control.funnel import funnel_bound
from funnelpilot.expressions import parse_expression, scalar_values
from funnelpilot.types import Reference, VehicleState
from funnelpilot.units import DEG
from funnelpilot.vehicle.rigid_body import EulerChain, RigidBody

CONTROLLERS = ("usde-funnel", "hua2018", "pid")


class ReferenceSignal:
    """r(t), r_dot(t), r_ddot(t) from three expressions in degrees; called with t [s], returns a Reference [rad]."""

    def __init__(self, texts: list[str], key: str = "scenario.reference_deg") -> None:
        exprs = [parse_expression(x, f"{key}[{i}]") for i, x in enumerate(texts)]
        self._levels = [exprs, [e.derivative() for e in exprs]]
        self._levels.append([e.derivative() for e in self._levels[1]])
        self._scalar = [[e.scalar_function() for e in level] for level in self._levels]

    def __call__(self, t_s: float | np.ndarray) -> Reference:
        """At a time [s] (through each expression's scalar function, ``scalar_values``) or at an array of times."""
        if isinstance(t_s, float):
            r, rd, rdd = [np.array(scalar_values(e, f, t_s, DEG)) for e, f in zip(self._levels, self._scalar)]
        else:
            r, rd, rdd = [np.array([f(t_s) * DEG for f in level]) for level in self._levels]
        return Reference(r, rd, rdd)


class Signal3:
    """Three expressions in t evaluated to an array (3,), times ``scale`` (a unit conversion)."""

    def __init__(self, texts: list[str], key: str, scale: float = 1.0) -> None:
        self._exprs = [parse_expression(x, f"{key}[{i}]") for i, x in enumerate(texts)]
        self._scale = scale

    def __call__(self, t_s: float) -> np.ndarray:
        return np.array([f(t_s) for f in self._exprs]) * self._scale


def disturbance(cfg: dict[str, Any]) -> Callable[[float], np.ndarray]:
    """The scenario's disturbance in SI (N m, or rad/s^2 for kind acceleration)."""
    sc = cfg["scenario"]
    if sc["disturbance_deg_s2"] is not None:
        return Signal3(sc["disturbance_deg_s2"], "scenario.disturbance_deg_s2", DEG)
    if sc["disturbance"] is not None:
        return Signal3(sc["disturbance"], "scenario.disturbance")
    return no_disturbance


def no_disturbance(t_s: float | np.ndarray) -> np.ndarray:
    """Zero, shaped as ``Signal3`` gives it: (3,) at one time, (3, N) on N times (the simulator evaluates its
    signals on the whole grid at once)."""
    return np.zeros((3, *np.shape(t_s)))


def build_plant(cfg: dict[str, Any], inertia_uncertainty=None, dist=None):
    """The plant of ``scenario.model`` with the config's inertia, uncertainty, disturbance and torque limit."""
    pl, sc = cfg["plant"], cfg["scenario"]
    j_star = pl["inertia_uncertainty"] if inertia_uncertainty is None else inertia_uncertainty
    dist = disturbance(cfg) if dist is None else dist
    if sc["model"] == "euler-chain":
        return EulerChain(np.array(pl["inertia"]), np.asarray(j_star), dist, sc["disturbance_kind"])
    limit = None if pl["torque_limit_nm"] is None else np.array(pl["torque_limit_nm"])
    return RigidBody(np.array(pl["inertia"]), np.asarray(j_star), dist, sc["disturbance_kind"], limit)


def initial_state(cfg: dict[str, Any]) -> VehicleState:
    """Theta(0) and omega(0) [rad, rad/s]."""
    sc = cfg["scenario"]
    return VehicleState(np.array(sc["initial_attitude_deg"]) * DEG, np.array(sc["initial_body_rates_deg_s"]) * DEG)


def torque_limit(cfg: dict[str, Any]) -> np.ndarray:
    """The controller's torque limit [N m]: its own, else the plant's, else none (inf)."""
    lim = cfg["controller"]["torque_limit_nm"] or cfg["plant"]["torque_limit_nm"]
    return np.full(3, np.inf) if lim is None else np.array(lim)


def build_law(cfg: dict[str, Any]):
    """The USDE-funnel law from ``controller``: usde.k, funnel, gains, limits."""
    from funnelpilot.control.law import UsdeFunnelLaw

    ctl = cfg["controller"]
    return UsdeFunnelLaw(
        k_s=ctl["usde"]["k"],
        alpha_rad=ctl["funnel"]["alpha_deg"] * DEG,
        l_per_s=ctl["funnel"]["l"],
        gamma_rad=ctl["funnel"]["gamma_deg"] * DEG,
        k_theta=np.array(ctl["gains"]["k_theta"]),
        k_omega=np.array(ctl["gains"]["k_omega"]),
        cross_weight_rad_s2=ctl["gains"]["cross_term_deg_s2"] * DEG,
        inertia_nominal=np.array(cfg["plant"]["inertia"]),
        torque_limit_nm=torque_limit(cfg),
        pitch_limit_rad=ctl["pitch_limit_deg"] * DEG,
    )


def build_controller(name: str, cfg: dict[str, Any]):
    """One of CONTROLLERS, configured from ``cfg``; a bad gain key is a ConfigError naming it."""
    if name == "usde-funnel":
        return build_law(cfg)
    ctl = cfg["controller"]
    common = {"inertia_nominal": np.array(cfg["plant"]["inertia"]), "torque_limit_nm": torque_limit(cfg)}
    if name == "hua2018":
        from funnelpilot.control.hua2018 import Hua2018, Hua2018Gains

        gains = _gains(Hua2018Gains, ctl["hua2018"], "controller.hua2018")
        return Hua2018(gains=gains, **common)
    if name == "pid":
        from funnelpilot.control.pid import PX4Cascade

        return _construct(PX4Cascade, ctl["pid"], "controller.pid", common)
    raise ConfigError(f"--controller: unknown controller {name!r} (known: {', '.join(CONTROLLERS)})")


def _gains(cls, values: dict[str, Any], key: str):
    fields = getattr(cls, "__dataclass_fields__", {})
    for name in values:
        if name not in fields:
            raise ConfigError(f"{key}.{name}: unknown key (known here: {', '.join(fields)})")
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{key}: {exc}") from None


def _construct(cls, values: dict[str, Any], key: str, common: dict[str, Any]):
    try:
        return cls(**common, **values)
    except TypeError as exc:
        raise ConfigError(f"{key}: {exc}") from None
    except ValueError as exc:
        raise ConfigError(f"{key}: {exc}") from None


@dataclass(frozen=True)
class FunnelSpec:
    """The configured funnel (17) used to judge every controller: alpha, l, gamma [rad, 1/s, rad]."""

    alpha_rad: float
    l_per_s: float
    gamma_rad: float

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> FunnelSpec:
        f = cfg["controller"]["funnel"]
        return cls(f["alpha_deg"] * DEG, f["l"], f["gamma_deg"] * DEG)

    def bound(self, t_s: float | np.ndarray) -> np.ndarray:
        """theta_b(t) [rad] at times ``t_s`` [s] (a time or an array), the funnel started at t = 0 (17)."""
        return self._bound(np.asarray(t_s, dtype=float), self.alpha_rad)

    def engaged_bound(self, t_s: np.ndarray, starts: list[int], theta_b_rad: np.ndarray) -> np.ndarray:
        """theta_b (T, 3) [rad] of a flight: this funnel started afresh at each engagement (rows ``starts`` of
        ``t_s`` [s]), its alpha widened on an axis where the law's own bound ``theta_b_rad`` (T, 3) started wider.

        A flight engages more than once when the autopilot reboots; the law's funnel restarts then, as it does at
        the first engagement. Its later restarts (|e| reaching 0.98 theta_b) are not followed: they are breaches.
        """
        t = np.asarray(t_s, dtype=float)
        out = np.empty((t.size, 3))
        edges = [*sorted(set(starts) | {0}), t.size]
        for lo, hi in zip(edges[:-1], edges[1:], strict=False):
            if lo >= hi:
                continue
            alpha = np.fmax(self.alpha_rad, np.asarray(theta_b_rad[lo], dtype=float) - self.gamma_rad)
            out[lo:hi] = self._bound(t[lo:hi, None] - t[lo], alpha)
        return out

    def _bound(self, since_s: np.ndarray, alpha_rad) -> np.ndarray:
        """theta_b [rad] ``since_s`` [s] (an array) after the start, with this alpha, through ``funnel_bound``."""
        return funnel_bound(since_s, alpha_rad, -self.l_per_s, self.l_per_s * self.l_per_s, self.gamma_rad)[0]
