"""The USDE-funnel attitude law of Gao, Zhen, Zhang and Liu (2022), eqs. (6), (17)-(24), as corrected.

Per axis: e = Theta - r, the virtual control tau = r_dot + g (21, funnel.py), z = Omega2 - tau (22), and

    u = -k_omega z + tau_dot - Delta_hat - w chi zeta                                 (24, corrected)

The paper's (24) writes r_dot where the closed loop (26) needs tau_dot (r_dot is not even an acceleration); with
tau_dot and w = 0, z_dot = u + Delta - tau_dot = -k_omega z + Delta_tilde, which is (26). With w > 0 [rad/s^2] the
backstepping cross term cancels chi zeta z in V = sum(w zeta^2 + z^2)/2, so (26) becomes z_dot = -k_omega z -
w chi zeta + Delta_tilde and V stays bounded, which is what keeps |e| < theta_b (docs/derivation.md). u is an
Euler-angle acceleration [rad/s^2]; the rigid body receives the torque

    F = J_Theta Gamma^-1(Theta) u                                          (from u = Gamma J_Theta^-1 F)

(the paper's u = J_Theta^-1 Gamma F after (2) has the factors swapped: Theta_ddot = Gamma omega_dot + ...).

Defined everywhere (docs/derivation.md, "Where the law is defined"):
- near theta = +-90 deg Gamma is evaluated at the pitch clipped to +-``pitch_limit_rad``;
- F is saturated at +-``torque_limit_nm`` and the USDE is fed the u that was applied, so it does not wind up;
- when |e| reaches RESTART_RATIO * theta_b on an axis, that axis's funnel restarts (and widens if it must);
- a state holding NaN or inf is refused: the previous command is returned and counted in ``status()["rejected"]``.
"""

from __future__ import annotations

import numpy as np

from funnelpilot.control.contract import (
    any_set,
    command_from_accel,
    finite,
    per_axis,
    require_positive,
    zero_command,
)
from funnelpilot.control.funnel import RESTART_RATIO, Funnel, funnel_variable, virtual_control
from funnelpilot.control.usde import USDE
from funnelpilot.types import Command, Reference, VehicleState
from funnelpilot.vehicle.kinematics import PITCH_LIMIT_RAD, body_to_euler_rates, euler_trig, wrap_pi


class UsdeFunnelLaw:
    """The law. Gains per axis; ``inertia_nominal`` is J_Theta [kg m^2]. ``usde`` and ``funnel`` hold the settings
    and a batch's state; one vehicle's state is per axis (``reset``): read it with ``bound``, ``held_input`` and
    ``status``, which serve both."""

    name = "usde-funnel"

    def __init__(
        self,
        *,
        k_s: float,
        alpha_rad,
        l_per_s,
        gamma_rad,
        k_theta,
        k_omega,
        inertia_nominal,
        cross_weight_rad_s2: float = 0.0,
        torque_limit_nm=np.inf,
        pitch_limit_rad: float = PITCH_LIMIT_RAD,
    ) -> None:
        self.usde = USDE(k_s)
        self.funnel = Funnel(alpha_rad, l_per_s, gamma_rad)
        require_positive(k_theta=k_theta, k_omega=k_omega, inertia=inertia_nominal)
        if not cross_weight_rad_s2 >= 0:
            raise ValueError(f"cross term weight must be >= 0, got {cross_weight_rad_s2!r}")
        self.k_theta, self.k_omega = k_theta, k_omega
        self.cross_weight_rad_s2 = float(cross_weight_rad_s2)
        self.inertia_nominal = inertia_nominal
        self.torque_limit_nm = torque_limit_nm
        self.pitch_limit_rad = float(pitch_limit_rad)
        self._status: dict[str, np.ndarray] = {}

    def reset(self, t_s: float, state: VehicleState, reference: Reference) -> None:
        """Start the USDE and the funnel at ``t_s``; axes whose |e| lies outside alpha + gamma get a wider alpha.

        One vehicle, (3,), gets an estimator and a funnel per axis on Python floats (``step`` then runs axis by
        axis: numpy costs about 0.3 us per operation on (3,), a float operation 0.05); a batch, (3, N), runs every
        axis of every vehicle at once on arrays. The same equations serve both (``_axis_law``)."""
        like = state.euler_rad
        self._k_theta = per_axis(self.k_theta, like)
        self._k_omega = per_axis(self.k_omega, like)
        self._j = per_axis(self.inertia_nominal, like)
        limit = per_axis(self.torque_limit_nm, like)
        self._limit = limit if np.isfinite(limit).any() else None  # None: no saturation to check
        omega2 = body_to_euler_rates(state.euler_rad, state.body_rates_rad_s, self.pitch_limit_rad)
        error = wrap_pi(state.euler_rad - reference.euler_rad)
        if like.ndim == 1:
            self._k_theta, self._k_omega = self._k_theta.tolist(), self._k_omega.tolist()
            alpha, l_, gamma = (
                per_axis(v, like).tolist() for v in (self.funnel.alpha_rad, self.funnel.l_per_s, self.funnel.gamma_rad)
            )
            self._axes = [(USDE(self.usde.k_s), Funnel(*p)) for p in zip(alpha, l_, gamma)]
            for (usde, _), w in zip(self._axes, omega2.tolist()):
                usde.reset(t_s, w)
            self.widened_at_start = np.array([f.start(t_s, x) for (_, f), x in zip(self._axes, error.tolist())])
        else:
            self._axes = None
            self.usde.reset(t_s, omega2)
            self.widened_at_start = self.funnel.start(t_s, error)
        self.restarts = np.asarray(self.widened_at_start, dtype=int) * 0
        self.rejected = 0
        self._last = zero_command(like)

    def step(self, t_s: float, state: VehicleState, reference: Reference) -> Command:
        """One control period at time ``t_s`` [s]: eqs. (6), (17)-(24), then F and its saturation."""
        if not finite(state):
            self.rejected += 1
            return self._last
        euler = state.euler_rad
        trig = euler_trig(euler, self.pitch_limit_rad)  # Gamma and Gamma^-1 below are at the same attitude
        omega2 = body_to_euler_rates(euler, state.body_rates_rad_s, trig=trig)  # Omega2 = Gamma omega (3)
        ref = (reference.euler_rad, reference.euler_rates_rad_s, reference.euler_accel_rad_s2)
        if self._axes is None:  # a batch: every axis of every vehicle at once
            u, e, theta_b, z, delta_hat, restarted = self._axis_law(
                t_s, self.usde, self.funnel, euler, omega2, *ref, self._k_theta, self._k_omega
            )
            if restarted is not False:
                self.restarts = self.restarts + restarted
        else:  # one vehicle: axis by axis, on floats
            per_axis_out = [
                self._axis_law(t_s, usde, funnel, *values)
                for (usde, funnel), *values in zip(
                    self._axes,
                    euler.tolist(),
                    omega2.tolist(),
                    *(np.ravel(x).tolist() for x in ref),
                    self._k_theta,
                    self._k_omega,
                )
            ]
            u, e, theta_b, z, delta_hat, restarted = zip(*per_axis_out)  # status() makes arrays of them
            if True in restarted:
                self.restarts = self.restarts + np.array(restarted)
            u = np.array(u)
        # F = J_Theta Gamma^-1 u, saturated; the USDE is fed the u that was applied
        self._last = command_from_accel(euler, u, self._j, self._limit, self.pitch_limit_rad, trig)
        self.hold_input(self._last.euler_accel_rad_s2)
        self._status = {
            "e": e,
            "theta_b": theta_b,
            "z": z,
            "omega2": omega2,
            "delta_hat": delta_hat,
            "u": self._last.euler_accel_rad_s2,
        }
        return self._last

    def _axis_law(self, t_s, usde, funnel, angle, omega2, r, r_dot, r_ddot, k_theta, k_omega) -> tuple:
        """Eqs. (6), (17)-(24) on one axis (floats) or on all axes of all vehicles (arrays): the Euler angle Omega1
        [rad] and rate Omega2 [rad/s], the reference r, r_dot, r_ddot; returns (u [rad/s^2], e [rad], theta_b
        [rad], z [rad/s], Delta_hat [rad/s^2], restarted: the axes restarted, or False for none). The funnel restarts
        where |e| reaches RESTART_RATIO * theta_b (and widens if it must)."""
        delta_hat = usde.update(t_s, omega2)  # (6)
        e = wrap_pi(angle - r)  # e = Omega1 - r
        e_dot = omega2 - r_dot
        theta_b, theta_b_dot, theta_b_ddot = funnel.bound(t_s)  # (17)
        leaving = abs(e) >= RESTART_RATIO * theta_b
        restarting = leaving if isinstance(leaving, bool) else any_set(leaving)
        if restarting:
            funnel.restart(t_s, e, leaving)
            theta_b, theta_b_dot, theta_b_ddot = funnel.bound(t_s)
        g, g_dot = virtual_control(e, e_dot, theta_b, theta_b_dot, theta_b_ddot, k_theta)
        z = e_dot - g  # (22): z = Omega2 - tau with tau = r_dot + g (21)
        tau_dot = r_ddot + g_dot
        u = tau_dot - k_omega * z - delta_hat  # (24), corrected
        if self.cross_weight_rad_s2 > 0.0:
            zeta, chi = funnel_variable(e, theta_b)  # (18), (20) corrected
            u = u - self.cross_weight_rad_s2 * chi * zeta
        return u, e, theta_b, z, delta_hat, (leaving if restarting else False)

    def hold_input(self, u_rad_s2: np.ndarray) -> None:
        """Feed the USDE the Euler-angle acceleration u [rad/s^2] applied from now until the next step (the
        controller's own command does this; a caller whose actuator applied less, e.g. a clipped rate setpoint,
        feeds what was applied)."""
        if self._axes is None:
            self.usde.hold_input(u_rad_s2)
            return
        for (usde, _), u in zip(self._axes, np.asarray(u_rad_s2, dtype=float).reshape(3).tolist()):
            usde.hold_input(u)

    @property
    def held_input(self) -> np.ndarray:
        """The u [rad/s^2] the USDE holds until the next step."""
        if self._axes is None:
            return self.usde._u
        return np.array([usde._u for usde, _ in self._axes])

    def bound(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """theta_b, theta_b_dot, theta_b_ddot (17) of the running funnel at ``t_s`` [rad, rad/s, rad/s^2]."""
        if self._axes is None:
            return self.funnel.bound(t_s)
        return tuple(np.array(v) for v in zip(*(funnel.bound(t_s) for _, funnel in self._axes)))

    def status(self) -> dict[str, np.ndarray]:
        """e, theta_b, zeta, chi, margin = 1 - |e|/theta_b, z, tau, delta_hat, u after the last step (SI units)."""
        s = {k: np.asarray(v) for k, v in self._status.items()}
        if s:
            s["tau"] = s.pop("omega2") - s["z"]  # (22)
            s["zeta"], s["chi"] = funnel_variable(s["e"], s["theta_b"])
            s["margin"] = 1.0 - np.abs(s["e"]) / s["theta_b"]
        s["restarts"] = self.restarts
        s["rejected"] = np.asarray(self.rejected)
        return s
