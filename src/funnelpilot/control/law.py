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

import math
from collections.abc import Mapping, Sequence

import numpy as np
import numpy.typing as npt

from funnelpilot.control.contract import (
    command_from_accel,
    finite,
    per_axis,
    require_positive,
    zero_command,
)
from funnelpilot.control.funnel import (
    RESTART_RATIO,
    Funnel,
    funnel_bound,
    funnel_variable,
    restart_state,
    start_state,
    virtual_control,
)
from funnelpilot.control.usde import USDE, estimate, filters
from funnelpilot.types import Command, Reference, VehicleState
from funnelpilot.vehicle.kinematics import (
    PITCH_LIMIT_RAD,
    attitude_trig,
    body_to_euler_rates,
    euler_trig,
    gamma_inv_times,
    gamma_times,
    wrap_pi,
)


class UsdeFunnelLaw:
    """The law. Gains per axis; ``inertia_nominal`` is J_Theta [kg m^2]. ``k_s`` [s] and ``alpha_rad``,
    ``l_per_s``, ``gamma_rad`` are the USDE's and the funnel's settings (validated by ``USDE`` and ``Funnel``); the
    state is the USDE's and the funnel's tuples of ``axis_law``, per axis for one vehicle and as arrays for a batch
    (``reset``): read it with ``bound``, ``held_input`` and ``status``."""

    name = "usde-funnel"

    def __init__(
        self,
        *,
        k_s: float,
        alpha_rad: npt.ArrayLike,
        l_per_s: npt.ArrayLike,
        gamma_rad: npt.ArrayLike,
        k_theta: npt.ArrayLike,
        k_omega: npt.ArrayLike,
        inertia_nominal: npt.ArrayLike,
        cross_weight_rad_s2: float = 0.0,
        torque_limit_nm: npt.ArrayLike = np.inf,
        pitch_limit_rad: float = PITCH_LIMIT_RAD,
    ) -> None:
        self.k_s = USDE(k_s).k_s  #: the USDE's filter constant k (4) [s]
        funnel = Funnel(alpha_rad, l_per_s, gamma_rad)  # the funnel's settings (17), validated
        self.alpha_rad, self.l_per_s, self.gamma_rad = funnel.alpha_rad, funnel.l_per_s, funnel.gamma_rad
        require_positive(
            k_theta=k_theta, k_omega=k_omega, **{"inertia_nominal (config plant.inertia)": inertia_nominal}
        )
        if not cross_weight_rad_s2 >= 0:
            raise ValueError(
                "cross_weight_rad_s2 (config controller.gains.cross_term_deg_s2) must be >= 0, got "
                f"{cross_weight_rad_s2!r} rad/s^2 = {float(np.rad2deg(cross_weight_rad_s2))!r} deg/s^2"
            )
        self.k_theta, self.k_omega = k_theta, k_omega
        self.cross_weight_rad_s2 = float(cross_weight_rad_s2)
        self.inertia_nominal = inertia_nominal
        self.torque_limit_nm = torque_limit_nm
        self.pitch_limit_rad = float(pitch_limit_rad)
        self._status: dict[str, np.ndarray] = {}

    def reset(self, t_s: float, state: VehicleState, reference: Reference) -> None:
        """Start the USDE and the funnel at ``t_s``; axes whose |e| >= RESTART_RATIO (alpha + gamma) get a wider alpha.

        One vehicle, (3,), keeps its state per axis on Python floats (``step`` then runs axis by axis: numpy
        costs about 0.3 us per operation on (3,), a float operation 0.05); a batch, (3, N), runs every axis of
        every vehicle at once on arrays. The same equations serve both (``axis_law``), and a compiled batch
        (``compiled_batch``)."""
        like = state.euler_rad
        self._j = per_axis(self.inertia_nominal, like)
        limit = per_axis(self.torque_limit_nm, like)
        self._limit = limit if np.isfinite(limit).any() else None  # None: no saturation to check
        self._one = like.ndim == 1
        if self._one:  # per axis, on floats
            self._params = tuple(self.axis_params())
            self._j, self._limit = tuple(self._j.tolist()), tuple(limit.tolist())
            floats = (tuple(v.tolist()) for v in (state.euler_rad, state.body_rates_rad_s, reference.euler_rad))
            self._usde, self._funnel, widened = vehicle_start(float(t_s), *floats, self._params, self.pitch_limit_rad)
            self.widened_at_start = np.array(widened)
        else:
            omega2 = body_to_euler_rates(state.euler_rad, state.body_rates_rad_s, self.pitch_limit_rad)
            error = wrap_pi(state.euler_rad - reference.euler_rad)
            self._params = law_params(self.k_s, *self._settings(like), self.cross_weight_rad_s2)
            self._usde = usde_start(float(t_s), omega2)
            t0, alpha_eff, self.widened_at_start = start_state(float(t_s), error, self._params[1], self._params[4])
            self._funnel = (t0, alpha_eff)
        self.restarts = np.asarray(self.widened_at_start, dtype=int) * 0
        self.rejected = 0
        self._last = zero_command(like)

    def axis_params(self) -> list[tuple]:
        """``law_params`` of each axis as floats: what ``axis_law`` reads for one vehicle."""
        settings = [v.tolist() for v in self._settings(np.zeros(3))]
        return [law_params(self.k_s, *v, self.cross_weight_rad_s2) for v in zip(*settings)]

    def _settings(self, like: np.ndarray) -> list[np.ndarray]:
        """alpha [rad], l [1/s], gamma [rad], k_theta, k_omega, each shaped like ``like``."""
        settings = (self.alpha_rad, self.l_per_s, self.gamma_rad, self.k_theta, self.k_omega)
        return [per_axis(v, like) for v in settings]

    def step(self, t_s: float, state: VehicleState, reference: Reference) -> Command:
        """One control period at time ``t_s`` [s]: eqs. (6), (17)-(24), then F and its saturation."""
        euler = state.euler_rad
        ref = (reference.euler_rad, reference.euler_rates_rad_s, reference.euler_accel_rad_s2)
        if self._one:  # one vehicle: axis by axis, on floats
            angles, rates = euler.tolist(), state.body_rates_rad_s.tolist()
            if not math.isfinite(sum(angles) + sum(rates)):  # contract.finite, on the lists made here anyway
                self.rejected += 1
                return self._last
            out = vehicle_law(
                float(t_s),
                angles,
                rates,
                _floats(ref[0]),
                _floats(ref[1]),
                _floats(ref[2]),
                self._usde,
                self._funnel,
                self._params,
                self._j,
                self._limit,
                self.pitch_limit_rad,
            )
            u, torque, omega2, e, theta_b, z, delta_hat, restarted, self._usde, self._funnel = out
            if True in restarted:
                self.restarts = self.restarts + np.array(restarted)
            self._last = Command(np.array(torque), np.array(u))
        else:  # a batch: every axis of every vehicle at once
            if not finite(state):
                self.rejected += 1
                return self._last
            trig = euler_trig(euler, self.pitch_limit_rad)  # Gamma and Gamma^-1 below are at the same attitude
            omega2 = body_to_euler_rates(euler, state.body_rates_rad_s, trig=trig)  # Omega2 = Gamma omega (3)
            u, e, theta_b, z, delta_hat, restarted, self._usde, self._funnel = axis_law(
                float(t_s), euler, omega2, *ref, self._usde, self._funnel, self._params
            )
            if restarted is not False:
                self.restarts = self.restarts + restarted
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

    def hold_input(self, u_rad_s2: np.ndarray) -> None:
        """Feed the USDE the Euler-angle acceleration u [rad/s^2] applied from now until the next step (the
        controller's own command does this; a caller whose actuator applied less, e.g. a clipped rate setpoint,
        feeds what was applied)."""
        if not self._one:
            self._usde = self._usde[:4] + (u_rad_s2,)
            return
        u0, u1, u2 = np.asarray(u_rad_s2, dtype=float).reshape(3).tolist()
        s0, s1, s2 = self._usde  # no generator expression: this runs every step
        self._usde = (s0[:4] + (u0,), s1[:4] + (u1,), s2[:4] + (u2,))

    @property
    def held_input(self) -> np.ndarray:
        """The u [rad/s^2] the USDE holds until the next step."""
        if not self._one:
            return self._usde[4]
        return np.array([s[4] for s in self._usde])

    def bound(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """theta_b, theta_b_dot, theta_b_ddot (17) of the running funnel at ``t_s`` [rad, rad/s, rad/s^2]."""
        if not self._one:
            return _running_bound(float(t_s), self._funnel, self._params)
        per_axis_bounds = (_running_bound(float(t_s), f, p) for f, p in zip(self._funnel, self._params))
        return tuple(np.array(v) for v in zip(*per_axis_bounds))

    def step_values(self) -> Mapping[str, Sequence]:
        """The last step's own values as it made them, per axis (floats for one vehicle, arrays for a batch):
        e, theta_b [rad], z, omega2 (Omega2) [rad/s], delta_hat, u [rad/s^2]. Nothing is computed: ``status``
        adds zeta, chi, margin and tau. Do not change them."""
        return self._status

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


def _floats(values) -> list:
    """A reference's (3,) values as floats (an array's ``tolist``; anything else through ``np.ravel``)."""
    return values.tolist() if type(values) is np.ndarray and values.ndim == 1 else np.ravel(values).tolist()


def law_params(
    k_s: float,
    alpha: float | np.ndarray,
    l_per_s: float | np.ndarray,
    gamma: float | np.ndarray,
    k_theta: float | np.ndarray,
    k_omega: float | np.ndarray,
    cross_weight: float,
) -> tuple[float | np.ndarray, ...]:
    """The settings ``axis_law`` reads, in its order: (k [s], alpha [rad], -l, l^2, gamma [rad], k_theta, k_omega,
    w [rad/s^2]), for one axis (floats) or a batch (arrays, full-size)."""
    return (k_s, alpha, -l_per_s, l_per_s * l_per_s, gamma, k_theta, k_omega, cross_weight)


def usde_start(t_s: float, omega2: float | np.ndarray) -> tuple[float | np.ndarray, ...]:
    """The USDE's state at its start (usde.py): (t, Omega2, lag = 0, uf = 0, held u = 0), so Delta_hat(t) = 0."""
    return (t_s, omega2, 0.0 * omega2, 0.0 * omega2, 0.0 * omega2)


def vehicle_start(
    t_s: float, euler: tuple, body_rates: tuple, r: tuple, params: tuple, pitch_limit_rad: float
) -> tuple[tuple[tuple, tuple, tuple], tuple[tuple, tuple, tuple], tuple[bool, bool, bool]]:
    """The law's state at its start for one vehicle's floats (three of each): (the USDE's per axis, the funnel's
    per axis, widened per axis), with Omega2 = Gamma omega (1), e = Omega1 - r and ``funnel.start_state``."""
    trig = attitude_trig(euler[0], euler[1], pitch_limit_rad)
    omega2 = gamma_times(trig, body_rates[0], body_rates[1], body_rates[2])
    f0 = start_state(t_s, wrap_pi(euler[0] - r[0]), params[0][1], params[0][4])
    f1 = start_state(t_s, wrap_pi(euler[1] - r[1]), params[1][1], params[1][4])
    f2 = start_state(t_s, wrap_pi(euler[2] - r[2]), params[2][1], params[2][4])
    usde = (usde_start(t_s, omega2[0]), usde_start(t_s, omega2[1]), usde_start(t_s, omega2[2]))
    return usde, ((f0[0], f0[1]), (f1[0], f1[1]), (f2[0], f2[1])), (f0[2], f1[2], f2[2])


def vehicle_law(
    t_s: float,
    euler: Sequence[float],
    body_rates: Sequence[float],
    r: Sequence[float],
    r_dot: Sequence[float],
    r_ddot: Sequence[float],
    usde: tuple,
    funnel: tuple,
    params: tuple,
    inertia: Sequence[float],
    limit: Sequence[float],
    pitch_limit_rad: float,
) -> tuple:
    """The law's step for one vehicle, pure, on floats (three of each input; the states and ``law_params`` per
    axis): Omega2 = Gamma omega (1, the pitch clipped to +-``pitch_limit_rad``), ``axis_law`` on each axis, then
    F = J_Theta Gamma^-1 u [N m]; where F exceeds +-limit it is clipped and u recomputed from the applied F, and
    the USDE holds the u that was applied. Returns (u [rad/s^2], F [N m], Omega2 [rad/s], e, theta_b, z,
    Delta_hat, restarted, the USDE's states, the funnel's), each per axis. Run by ``UsdeFunnelLaw.step`` and
    compiled for a batch (``compiled_batch``)."""
    trig = attitude_trig(euler[0], euler[1], pitch_limit_rad)  # Gamma and Gamma^-1 at the same attitude
    omega2 = gamma_times(trig, body_rates[0], body_rates[1], body_rates[2])
    o0 = axis_law(t_s, euler[0], omega2[0], r[0], r_dot[0], r_ddot[0], usde[0], funnel[0], params[0])
    o1 = axis_law(t_s, euler[1], omega2[1], r[1], r_dot[1], r_ddot[1], usde[1], funnel[1], params[1])
    o2 = axis_law(t_s, euler[2], omega2[2], r[2], r_dot[2], r_ddot[2], usde[2], funnel[2], params[2])
    u = (o0[0], o1[0], o2[0])
    body = gamma_inv_times(trig, u[0], u[1], u[2])
    f = (inertia[0] * body[0], inertia[1] * body[1], inertia[2] * body[2])
    if abs(f[0]) > limit[0] or abs(f[1]) > limit[1] or abs(f[2]) > limit[2]:
        f = tuple_clip(f, limit)
        u = gamma_times(trig, f[0] / inertia[0], f[1] / inertia[1], f[2] / inertia[2])
    states = (o0[6][:4] + (u[0],), o1[6][:4] + (u[1],), o2[6][:4] + (u[2],))  # the USDE holds the applied u
    return (
        u,
        f,
        omega2,
        (o0[1], o1[1], o2[1]),
        (o0[2], o1[2], o2[2]),
        (o0[3], o1[3], o2[3]),
        (o0[4], o1[4], o2[4]),
        (o0[5], o1[5], o2[5]),
        states,
        (o0[7], o1[7], o2[7]),
    )


def tuple_clip(values: tuple, limit: tuple) -> tuple:
    """Three floats clipped to +-limit."""
    return (
        min(max(values[0], -limit[0]), limit[0]),
        min(max(values[1], -limit[1]), limit[1]),
        min(max(values[2], -limit[2]), limit[2]),
    )


def axis_law(
    t_s: float,
    angle: float | np.ndarray,
    omega2: float | np.ndarray,
    r: float | np.ndarray,
    r_dot: float | np.ndarray,
    r_ddot: float | np.ndarray,
    usde: tuple,
    funnel: tuple,
    params: tuple,
) -> tuple:
    """Eqs. (4)-(6), (17)-(24) on one axis (floats) or on all axes of all vehicles (arrays), pure: the Euler angle
    Omega1 [rad] and rate Omega2 [rad/s], the reference r, r_dot, r_ddot, the USDE's state (t, Omega2, lag, uf,
    held u; ``usde_start``), the funnel's (t0, alpha_eff; ``funnel.start_state``) and ``law_params``. Returns (u
    [rad/s^2], e [rad], theta_b [rad], z [rad/s], Delta_hat [rad/s^2], restarted: the axes restarted or False for
    none, the USDE's new state, the funnel's). The funnel restarts where |e| reaches RESTART_RATIO * theta_b (and
    widens if it must). A sample at or before the USDE's last time leaves its filters as they are."""
    return chain_law(t_s, wrap_pi(angle - r), omega2, r_dot, r_ddot, usde, funnel, params)  # e = Omega1 - r


def chain_law(
    t_s: float,
    e: float | np.ndarray,
    omega2: float | np.ndarray,
    r_dot: float | np.ndarray,
    r_ddot: float | np.ndarray,
    usde: tuple,
    funnel: tuple,
    params: tuple,
) -> tuple:
    """``axis_law`` on a chain of integrators of eq. (3) whose error e = Omega1 - r is given (an angle's wrapped,
    a height's as it is: ``vertical.HeightLaw``), in its units; the same returns."""
    k_s, alpha, neg_l, l2, gamma, k_theta, k_omega, cross_weight = params
    t_prev, omega2_prev, lag, u_f, u_held = usde
    h = t_s - t_prev
    if h > 0.0:
        lag, u_f = filters(lag, u_f, u_held, omega2_prev, omega2, h, k_s)  # (4)
        t_prev, omega2_prev = t_s, omega2
    delta_hat = estimate(lag, u_f, k_s)  # (6)
    e_dot = omega2 - r_dot
    t0, alpha_eff = funnel
    theta_b, theta_b_dot, theta_b_ddot = funnel_bound(t_s - t0, alpha_eff, neg_l, l2, gamma)  # (17)
    leaving = abs(e) >= RESTART_RATIO * theta_b
    restarting = leaving if isinstance(leaving, bool) else bool(leaving.any())
    if restarting:
        t0, alpha_eff = restart_state(t_s, e, leaving, t0, alpha_eff, alpha, gamma)
        theta_b, theta_b_dot, theta_b_ddot = funnel_bound(t_s - t0, alpha_eff, neg_l, l2, gamma)
    g, g_dot = virtual_control(e, e_dot, theta_b, theta_b_dot, theta_b_ddot, k_theta)
    z = e_dot - g  # (22): z = Omega2 - tau with tau = r_dot + g (21)
    tau_dot = r_ddot + g_dot
    u = tau_dot - k_omega * z - delta_hat  # (24), corrected
    if cross_weight > 0.0:
        zeta, chi = funnel_variable(e, theta_b)  # (18), (20) corrected
        u = u - cross_weight * chi * zeta
    restarted = leaving if restarting else False
    return u, e, theta_b, z, delta_hat, restarted, (t_prev, omega2_prev, lag, u_f, u_held), (t0, alpha_eff)


def _running_bound(t_s: float, funnel: tuple, params: tuple) -> tuple:
    """(17) of a funnel state (t0, alpha_eff) at ``t_s``."""
    return funnel_bound(t_s - funnel[0], funnel[1], params[2], params[3], params[4])
