"""The attitude plants: the rigid body of eq. (1) and the chain of integrators of eq. (3).

Both offer ``step(state, command, t_s, dt_s) -> VehicleState`` with the command held over the step (zero-order
hold, as a digital controller applies it), and ``lumped_disturbance(state, command, t_s)``, the true Delta of eq.
(3) that the USDE estimates. They integrate differently:

- ``RigidBody``: one classical fourth-order Runge-Kutta step of x = [Theta; omega] per call (``rk4_step``), F held
  and d sampled at the step's start, middle and end;
- ``EulerChain``: the exact solution of the double integrator Omega1_dot = Omega2, Omega2_dot = u + Delta with u
  held, Delta's integrals over the step taken by Simpson's rule (Delta at the step's start, middle and end).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from funnelpilot.types import Command, VehicleState
from funnelpilot.vehicle.kinematics import (
    body_to_euler_rates,
    components,
    euler_accel,
    euler_to_body_rates,
    gamma_times,
    sin_cos,
    vec3,
)

#: A disturbance as a function of time [s] returning an array broadcastable to (3,) or (3, N).
Disturbance = Callable[[float], np.ndarray]


def no_disturbance(t_s: float) -> np.ndarray:
    """The null disturbance."""
    return np.zeros(3)


def column(values: np.ndarray, like: np.ndarray) -> np.ndarray:
    """Per-axis ``values`` of shape (3,) or (3, N) made to broadcast against ``like`` of shape (3,) or (3, N)."""
    return values if values.ndim == like.ndim else values.reshape((3,) + (1,) * (like.ndim - 1))


def _derivative(x, accel_in, gyro_coef) -> tuple | np.ndarray:
    """dx/dt of x = (phi, theta, psi, p, q, r): Theta_dot = Gamma(Theta) omega and omega_dot = gyro_coef * (q r, r p,
    p q) + accel_in, eq. (1) with J diagonal and accel_in = (F + d) / J [rad/s^2]. A component of x is a float (one
    vehicle, or compiled for a batch: ``compiled_batch``) or a row of N vehicles (x a (6, N) array; one numpy call
    serves all N)."""
    phi, theta = x[0], x[1]
    if isinstance(phi, float):
        trig = (math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta))
    else:
        s, c = sin_cos(x[:2])
        trig = (s[0], c[0], s[1], c[1])
    p, q, r = x[3], x[4], x[5]
    e0, e1, e2 = gamma_times(trig, p, q, r)
    w0, w1, w2 = _omega_dot((p, q, r), accel_in, gyro_coef)
    if isinstance(p, float):
        return (e0, e1, e2, w0, w1, w2)
    return np.array((e0, e1, e2, w0, w1, w2))


def _ahead(x0, h: float, slope):
    """x0 + h slope: six floats, or a (6, N) array (in one new array)."""
    if isinstance(x0[0], float):
        return (
            x0[0] + h * slope[0],
            x0[1] + h * slope[1],
            x0[2] + h * slope[2],
            x0[3] + h * slope[3],
            x0[4] + h * slope[4],
            x0[5] + h * slope[5],
        )
    x = slope * h
    x += x0
    return x


def _rk4_slope(k1, k2, k3, k4):
    """k1 + 2 (k2 + k3) + k4: six floats, or (6, N) arrays (in k2's array)."""
    if isinstance(k1[0], float):
        return (
            k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0],
            k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1],
            k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2],
            k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3],
            k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4],
            k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5],
        )
    k2 += k3
    k2 *= 2.0
    k2 += k1
    k2 += k4
    return k2


def rk4_step(
    x0: tuple | np.ndarray,
    accel_start: Sequence[float | np.ndarray],
    accel_mid: Sequence[float | np.ndarray],
    accel_end: Sequence[float | np.ndarray],
    gyro_coef: Sequence[float | np.ndarray],
    h_s: float,
) -> tuple | np.ndarray:
    """One classical RK4 step of ``_derivative`` over ``h_s`` [s], the input (F + d)/J [rad/s^2] taken at the
    step's start, middle and end: x0 + h/6 (k1 + 2 k2 + 2 k3 + k4). Six floats (a tuple) or a (6, N) array."""
    k1 = _derivative(x0, accel_start, gyro_coef)
    k2 = _derivative(_ahead(x0, 0.5 * h_s, k1), accel_mid, gyro_coef)
    k3 = _derivative(_ahead(x0, 0.5 * h_s, k2), accel_mid, gyro_coef)
    k4 = _derivative(_ahead(x0, h_s, k3), accel_end, gyro_coef)
    return _ahead(x0, h_s / 6.0, _rk4_slope(k1, k2, k3, k4))


def _omega_dot(w, accel_in, gyro_coef) -> tuple:
    """omega_dot = gyro_coef * (q r, r p, p q) + accel_in [rad/s^2], per component: eq. (1) for a diagonal J, with
    gyro_coef = ((J_y - J_z)/J_x, (J_z - J_x)/J_y, (J_x - J_y)/J_z) and accel_in = (F + d) / J."""
    p, q, r = w
    c0, c1, c2 = gyro_coef
    a0, a1, a2 = accel_in
    return c0 * q * r + a0, c1 * r * p + a1, c2 * p * q + a2


@dataclass
class RigidBody:
    """J omega_dot = -omega x J omega + F + d, Theta_dot = Gamma(Theta) omega (eq. 1).

    ``inertia_nominal`` is J_Theta and ``inertia_uncertainty`` J* [kg m^2], each shape (3,) or (3, N); the true
    inertia is J = J_Theta + J*. ``disturbance`` gives d [N m] when ``disturbance_kind`` is "torque", or a body
    angular acceleration a [rad/s^2] (applied as d = J a) when it is "acceleration". ``torque_limit_nm`` saturates F
    per axis (None: no limit).
    """

    inertia_nominal: np.ndarray
    inertia_uncertainty: np.ndarray = field(default_factory=lambda: np.zeros(3))
    disturbance: Disturbance = no_disturbance
    disturbance_kind: str = "torque"
    torque_limit_nm: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.inertia_nominal = np.asarray(self.inertia_nominal, dtype=float)
        self.inertia_uncertainty = np.asarray(self.inertia_uncertainty, dtype=float)
        self.inertia = column(self.inertia_nominal, self.inertia_uncertainty) + self.inertia_uncertainty
        if self.inertia.shape[0] != 3 or np.any(self.inertia <= 0):
            raise ValueError(f"inertia must be three positive values per vehicle, got {self.inertia!r}")
        if self.disturbance_kind not in ("torque", "acceleration"):
            raise ValueError(f"disturbance_kind must be 'torque' or 'acceleration', got {self.disturbance_kind!r}")
        if self.torque_limit_nm is not None:
            self.torque_limit_nm = np.asarray(self.torque_limit_nm, dtype=float)
        j = self.inertia
        #: omega_dot = gyro_coef * (q r, r p, p q) + (F + d) / J is eq. (1) for a diagonal J
        self._gyro_coef = vec3((j[1] - j[2]) / j[0], (j[2] - j[0]) / j[1], (j[0] - j[1]) / j[2])
        self._inv_inertia = 1.0 / j
        #: one vehicle's constants as floats, for ``step_applied`` (None for a batch)
        self._floats = (tuple(self._gyro_coef.tolist()), tuple(self._inv_inertia.tolist())) if j.ndim == 1 else None
        self._limits = None
        #: one vehicle's (+F_max, -F_max) as floats (None without a limit, or for a batch)
        self.limit_floats: tuple[tuple[float, ...], tuple[float, ...]] | None = None
        if self.torque_limit_nm is not None:
            self._limits = (self.torque_limit_nm, -self.torque_limit_nm)  #: (+F_max, -F_max), ``saturate``'s
            if self._limits[0].ndim == 1 and j.ndim == 1:
                self.limit_floats = (tuple(self._limits[0].tolist()), tuple(self._limits[1].tolist()))

    def disturbance_torque(self, t_s: float, like: np.ndarray) -> np.ndarray:
        """d(t) [N m], broadcast like ``like``."""
        d = column(np.asarray(self.disturbance(t_s), dtype=float), like)
        return d if self.disturbance_kind == "torque" else column(self.inertia, like) * d

    def disturbance_accel(self, t_s: float, like: np.ndarray) -> np.ndarray:
        """d(t) / J [rad/s^2], broadcast like ``like``; the last value is kept: RK4's d(t + h) is the next step's
        d(t). Values computed ahead by ``prepare_disturbance`` are looked up.

        Kept and prepared values are (array, floats) pairs: one vehicle's are computed as floats, and their array
        is made when it is first asked for (``np.array`` of the same floats)."""
        prepared = self.__dict__.get("_prepared_accel")
        entry = None if prepared is None else prepared.get(t_s)
        if entry is not None:
            a = entry[0]
            if a is None and like.ndim == 1:
                a = np.array(entry[1])
                prepared[t_s] = (a, entry[1])
            if a is not None and a.ndim == like.ndim:
                self._last_disturbance = (t_s, a, entry[1])
                return a
        a = self._kept_accel(t_s, like)
        if a is not None:
            return a
        a = self._accel_of_disturbance(t_s, like)
        self._last_disturbance = (t_s, a, None)
        return a

    def _kept_accel(self, t_s: float, like: np.ndarray) -> np.ndarray | None:
        """The last d / J kept, if it is that of ``t_s`` and shaped like ``like``; else None."""
        kept = self.__dict__.get("_last_disturbance")
        if kept is None or not abs(kept[0] - t_s) < 1e-12:
            return None
        a = kept[1]
        if a is None:  # kept as floats only (one vehicle)
            if like.ndim != 1:
                return None
            a = np.array(kept[2])
            self._last_disturbance = (kept[0], a, kept[2])
        return a if a.ndim == like.ndim else None

    def _kept_entry(self, t_s: float) -> tuple | None:
        """The last d / J kept of one vehicle, as (array or None, floats), if it is that of ``t_s``; else None."""
        kept = self.__dict__.get("_last_disturbance")
        if kept is None or not abs(kept[0] - t_s) < 1e-12:
            return None
        if kept[2] is not None:
            return kept[1], kept[2]
        return (kept[1], kept[1].tolist()) if kept[1].ndim == 1 else None

    def _accel_of_disturbance(self, t_s: float, like: np.ndarray) -> np.ndarray:
        """d(t) / J [rad/s^2]; an acceleration disturbance is used as given (no J a / J round trip)."""
        a = column(np.asarray(self.disturbance(t_s), dtype=float), like)
        return a if self.disturbance_kind == "acceleration" else a * column(self._inv_inertia, like)

    def _accel_floats(self, t_s: float, like: np.ndarray) -> tuple | list:
        """``_accel_of_disturbance`` of one vehicle as three floats: from the disturbance's ``floats(t)`` if it has
        one (d(t) as three floats, the values its call gives: ``sitl_mock``'s), times 1/J on floats (the products
        numpy's would give)."""
        floats = getattr(self.disturbance, "floats", None)
        if floats is None:
            return self._accel_of_disturbance(t_s, like).tolist()
        d0, d1, d2 = floats(t_s)
        if self.disturbance_kind == "acceleration":
            return (d0, d1, d2)
        i0, i1, i2 = self._floats[1]
        return (d0 * i0, d1 * i1, d2 * i2)

    def prepare_disturbance(self, t_s: float, dt_s: float, like: np.ndarray) -> None:
        """d / J at t + dt/2 and t + dt of the step from ``t_s`` [s] (the floats ``step`` computes), computed ahead,
        e.g. while the mock autopilot waits for its client: ``step`` then looks them up. d depends on time alone,
        so a value computed ahead is the value ``step`` would compute. Each is kept as (array, floats or None): one
        vehicle's step reads the floats (its arrays are made if asked for), and its start's value (the last step's
        d(t + h)) is among them."""
        if like.ndim == 1 and self._floats is not None:  # one vehicle: on floats
            times = (t_s + 0.5 * dt_s, t_s + dt_s)
            accel = {t: (None, self._accel_floats(t, like)) for t in times}
            start = self._kept_entry(t_s)
            if start is not None:
                accel[t_s] = start
            self._prepared_accel = accel
            return
        accel = {t: self._accel_of_disturbance(t, like) for t in (t_s + 0.5 * dt_s, t_s + dt_s)}
        start = self._kept_accel(t_s, like)
        if start is not None:
            accel[t_s] = start
        self._prepared_accel = {t: (a, a.tolist() if like.ndim == 1 else None) for t, a in accel.items()}

    def _disturbance_floats(self, t_s: float, like: np.ndarray) -> list[float]:
        """``disturbance_accel`` of one vehicle as three floats, prepared ones looked up (and kept for the next
        step's start, as ``disturbance_accel`` keeps its last value)."""
        prepared = self.__dict__.get("_prepared_accel")
        entry = None if prepared is None else prepared.get(t_s)
        if entry is None or entry[1] is None:
            return self.disturbance_accel(t_s, like).tolist()
        self._last_disturbance = (t_s, entry[0], entry[1])
        return entry[1]

    def applied_torque(self, command: Command) -> np.ndarray:
        """F after the plant's own saturation [N m]."""
        return self.saturate(command.torque_nm)

    def saturate(self, torque_nm: np.ndarray) -> np.ndarray:
        """``torque_nm`` clipped to the plant's +-torque_limit_nm per axis [N m] (as given without a limit)."""
        if self._limits is None:
            return torque_nm
        lim, neg = self._limits
        if lim.ndim != torque_nm.ndim:
            lim = column(lim, torque_nm)
            neg = -lim
        return np.minimum(np.maximum(torque_nm, neg), lim)  # np.clip, without its overhead on small arrays

    def body_accel(self, body_rates: np.ndarray, torque_nm: np.ndarray, dist_nm: np.ndarray) -> np.ndarray:
        """omega_dot = J^-1 (-omega x J omega + F + d) [rad/s^2] (eq. 1), J diagonal."""
        accel_in = (torque_nm + dist_nm) * column(self._inv_inertia, body_rates)
        gyro = column(self._gyro_coef, body_rates)
        return vec3(*_omega_dot(components(body_rates), components(accel_in), components(gyro)))  # (3,): on floats

    def step(self, state: VehicleState, command: Command, t_s: float, dt_s: float) -> VehicleState:
        """Advance by ``dt_s`` [s] with F held over the step (RK4 on x = [Theta; omega]): on floats for one vehicle,
        on (6, N) rows for a batch (the same ``_derivative``, the same arithmetic in the same order)."""
        return self.step_applied(state, self.applied_torque(command), t_s, dt_s)

    def step_applied(self, state: VehicleState, applied_nm: np.ndarray, t_s: float, dt_s: float) -> VehicleState:
        """``step`` with F already through the plant's saturation (``applied_torque``) [N m]: for a caller that
        keeps the applied torque too (the mock autopilot's log)."""
        like = state.body_rates_rad_s
        if like.ndim == 1 and self._floats is not None:  # one vehicle: on floats (numpy costs 0.3 us an operation)
            f0, f1, f2 = applied_nm.tolist()
            return self.step_floats(state, f0, f1, f2, t_s, dt_s)
        h = dt_s
        times = (t_s, t_s + 0.5 * h, t_s + h)
        force = applied_nm * column(self._inv_inertia, like)  # F / J [rad/s^2]
        gyro = components(column(self._gyro_coef, like))
        x0 = np.concatenate((state.euler_rad, like))
        accel = [components(force + self.disturbance_accel(t, like)) for t in times]
        x1 = rk4_step(x0, *accel, gyro, h)
        return VehicleState(np.asarray(x1[:3]), np.asarray(x1[3:]))

    def step_floats(
        self, state: VehicleState, f0: float, f1: float, f2: float, t_s: float, dt_s: float
    ) -> VehicleState:
        """``step_applied`` of one vehicle with F (already through the saturation) as three floats [N m]."""
        like = state.body_rates_rad_s
        h = dt_s
        gyro, (i0, i1, i2) = self._floats
        f0, f1, f2 = f0 * i0, f1 * i1, f2 * i2  # F / J [rad/s^2]
        d0, d1, d2 = self._disturbance_floats(t_s, like)
        start = (f0 + d0, f1 + d1, f2 + d2)
        d0, d1, d2 = self._disturbance_floats(t_s + 0.5 * h, like)
        mid = (f0 + d0, f1 + d1, f2 + d2)
        d0, d1, d2 = self._disturbance_floats(t_s + h, like)
        end = (f0 + d0, f1 + d1, f2 + d2)
        x1 = rk4_step((*state.euler_rad.tolist(), *like.tolist()), start, mid, end, gyro, h)
        return VehicleState(np.array(x1[:3]), np.array(x1[3:]))

    def lumped_disturbance(
        self, state: VehicleState, command: Command, t_s: float, disturbance_nm: np.ndarray | None = None
    ) -> np.ndarray:
        """The true Delta of eq. (3): d/dt(Gamma omega) - u, with u = Gamma J_Theta^-1 F [rad/s^2].
        ``disturbance_nm``: d(t_s) if the caller has it (else ``disturbance_torque``)."""
        torque = self.applied_torque(command)
        w = state.body_rates_rad_s
        d = self.disturbance_torque(t_s, w) if disturbance_nm is None else disturbance_nm
        wdot = self.body_accel(w, torque, d)
        u = body_to_euler_rates(state.euler_rad, torque / column(self.inertia_nominal, w))
        return euler_accel(state.euler_rad, w, wdot) - u


@dataclass
class EulerChain:
    """The chain of integrators, eq. (3): Omega1_dot = Omega2, Omega2_dot = u + Delta.

    The plant integrates Euler angles and Euler-angle rates and reports body rates omega = Gamma^-1 Omega2, so that
    controllers see the same ``VehicleState`` as on the rigid body. ``disturbance`` is Delta [rad/s^2] when
    ``disturbance_kind`` is "acceleration", or a torque d [N m] applied as Delta = d / J when it is "torque"
    (J = J_Theta + J*, per axis).
    """

    inertia_nominal: np.ndarray
    inertia_uncertainty: np.ndarray = field(default_factory=lambda: np.zeros(3))
    disturbance: Disturbance = no_disturbance
    disturbance_kind: str = "acceleration"

    def __post_init__(self) -> None:
        j_star = np.asarray(self.inertia_uncertainty, dtype=float)
        self.inertia = column(np.asarray(self.inertia_nominal, dtype=float), j_star) + j_star
        if self.disturbance_kind not in ("torque", "acceleration"):
            raise ValueError(f"disturbance_kind must be 'torque' or 'acceleration', got {self.disturbance_kind!r}")

    def delta(self, t_s: float, like: np.ndarray) -> np.ndarray:
        """Delta(t) of eq. (3) [rad/s^2]."""
        d = column(np.asarray(self.disturbance(t_s), dtype=float), like)
        return d if self.disturbance_kind == "acceleration" else d / column(self.inertia, like)

    def step(self, state: VehicleState, command: Command, t_s: float, dt_s: float) -> VehicleState:
        """Advance by ``dt_s`` [s] with u held: exact for the double integrator, Simpson's rule for Delta."""
        h = dt_s
        euler = state.euler_rad
        euler_rates_rad_s = body_to_euler_rates(euler, state.body_rates_rad_s)  # Omega2 = Gamma omega
        u = command.euler_accel_rad_s2
        d0, dm, d1 = self.delta(t_s, euler), self.delta(t_s + 0.5 * h, euler), self.delta(t_s + h, euler)
        acc_mean = u + (d0 + 4.0 * dm + d1) / 6.0  # (1/h) * integral of Omega2_dot over the step
        acc_first = u + (d0 + 2.0 * dm) / 3.0  # (2/h^2) * integral of (h - s) Omega2_dot(s) ds
        new_euler = euler + h * euler_rates_rad_s + 0.5 * h * h * acc_first
        return VehicleState(new_euler, euler_to_body_rates(new_euler, euler_rates_rad_s + h * acc_mean))

    def lumped_disturbance(self, state: VehicleState, command: Command, t_s: float) -> np.ndarray:
        """Delta(t) [rad/s^2]."""
        return self.delta(t_s, state.euler_rad) + np.zeros_like(state.euler_rad)
