"""The ``rigid-body`` plant (``sitl_mock.plants``): four motors on a quadrotor frame, and the rigid body of eq. (1)
(``funnelpilot.vehicle.RigidBody``, the one physics the offline simulator uses too). Attitude only: a vehicle on a
gimbal test rig, its ``translation`` a fixed point ``mock.rig_height_m`` above home; disarmed, it is held still.

The autopilot's mixer (its own rules, in the flavour's room) commands each motor a thrust fraction u_i in [0, 1].
Each motor follows its command with a first-order lag of ``motor_time_constant_s`` (stepped as PX4's SIH steps it,
u_i += min(dt/tau, 1) (u_sp,i - u_i); 0: no lag, as ArduPilot's SITL motors, whose 150/s slew is not felt at a 4 ms
step). The torques are linear in the motor outputs, per body axis

    torque_a = torque_per_unit_nm[a] * (m_a . u) / (m_a . m_a)                         [N m]

with m_a the frame's mix column of axis a (``FRAMES``): a mixer that adds c m_a to the collective (PX4's
allocation, ArduPilot's ``output_armed_stabilizing``) gets c * torque_per_unit_nm[a], and a motor at 0 or 1 limits
the torque it can give, which is what leaves a quadrotor its weak yaw (the yaw column asks all four motors for
a share; roll and pitch go first). A viscous damper -angular_damping_nm_s * omega (SIH_KDW) acts too, then the
disturbance and ``plant.torque_limit_nm``. The gyro the autopilot reads is the true body rate plus seeded Gaussian
noise (``gyro_noise_deg_s``, SIH_* noise, 0 by default).
"""

from __future__ import annotations

import math

import numpy as np

from funnelpilot.types import Command, VehicleState
from funnelpilot.vehicle.rigid_body import Disturbance, RigidBody
from sitl_mock.plants import HOMES, RIGID_BODY, Step, rig_translation
from sitl_mock.settings import MockSettings

_R2 = 1.0 / math.sqrt(2.0)

#: Mix columns (roll, pitch, yaw) per frame, one entry per motor, in the autopilot's own motor order:
#: "x": PX4's quad X as SIH and ActuatorEffectivenessRotors build it (sihsim_quadx: front right, rear left, front
#: left, rear right; roll (-1, 1, 1, -1)/sqrt 2, pitch (1, -1, 1, -1)/sqrt 2, yaw (1, 1, -1, -1));
#: "+": ArduCopter's quad '+' (AP_MotorsMatrix ``setup_quad_matrix``, ``normalise_rpy_factors``: right, left,
#: front, back; factors at most 0.5), the frame of ``sim_vehicle.py --model +``.
FRAMES: dict[str, tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]] = {
    "x": ((-_R2, _R2, _R2, -_R2), (_R2, -_R2, _R2, -_R2), (1.0, 1.0, -1.0, -1.0)),
    "+": ((-0.5, 0.5, 0.0, 0.0), (0.0, 0.0, 0.5, -0.5), (0.5, 0.5, -0.5, -0.5)),
}


class Airframe:
    """Motors and rigid body of one vehicle (``sitl_mock.plants.Plant``). ``body`` is the ``RigidBody`` (the log's
    truth reads it); ``motors`` the motor outputs u_i [0..1] after their lag; ``columns`` the frame's mix columns
    (roll, pitch, yaw)."""

    name = RIGID_BODY

    def __init__(self, settings: MockSettings, disturbance: Disturbance) -> None:
        self.body = RigidBody(
            inertia_nominal=np.array(settings.inertia),
            inertia_uncertainty=np.array(settings.inertia_uncertainty),
            disturbance=disturbance,
            disturbance_kind=settings.disturbance_kind,
            torque_limit_nm=None if settings.torque_limit_nm is None else np.array(settings.torque_limit_nm),
        )
        if settings.frame not in FRAMES:
            raise ValueError(f"mock.frame: must be one of {', '.join(FRAMES)}, got {settings.frame!r}")
        self.frame = settings.frame
        self.columns = FRAMES[settings.frame]
        per_unit = settings.torque_per_unit_nm
        #: torque per unit of m_a . u on each axis [N m]
        self._gain = tuple(g / sum(m * m for m in col) for g, col in zip(per_unit, self.columns))
        self.tau_s = float(settings.motor_time_constant_s)
        self.damping = float(settings.angular_damping_nm_s)
        self.gyro_noise_rad_s = tuple(math.radians(x) for x in settings.gyro_noise_deg_s)
        self._noise = None
        if any(self.gyro_noise_rad_s):
            self._noise = np.random.default_rng(np.random.SeedSequence(int(settings.seed)).spawn(4)[3])
        self.motors = (0.0, 0.0, 0.0, 0.0)
        self.state = VehicleState(
            np.array(settings.initial_attitude_rad, dtype=float), np.array(settings.initial_body_rates_rad_s, float)
        )
        self.translation = rig_translation(settings.rig_height_m)  #: on the rig: never moves
        self.home = HOMES[settings.flavor]  #: the rig's foot: latitude, longitude [deg], ground above sea level [m]
        #: the step ``prepare`` computed ahead: (its state, motor commands and motors; the body's memo before it;
        #: the state, applied torque and motors after it), or None
        self._ahead: tuple | None = None

    @property
    def noisy(self) -> bool:
        """``gyro`` draws random numbers (gyro noise is set)."""
        return self._noise is not None

    def rest(self, state: VehicleState, t_s: float, dt_s: float) -> Step:
        """Disarmed: the motors stop and the body is held still (at its attitude, no rates, no torque); a step
        computed ahead is dropped."""
        self._drop_ahead()
        self.motors = (0.0, 0.0, 0.0, 0.0)
        self.state = VehicleState(state.euler_rad, np.zeros(3))
        return Step(self.state, np.zeros(3), None, None)

    def spin_at(self, collective: float) -> bool:
        """Start the motors at ``collective`` (arming on the rig: no vertical model or spool-up); always True."""
        self.motors = (collective,) * 4
        return True

    def torque(self, motors: tuple) -> tuple[float, float, float]:
        """The motors' torque (roll, pitch, yaw) [N m]."""
        r, p, y = self.columns
        g = self._gain
        return (
            g[0] * (r[0] * motors[0] + r[1] * motors[1] + r[2] * motors[2] + r[3] * motors[3]),
            g[1] * (p[0] * motors[0] + p[1] * motors[1] + p[2] * motors[2] + p[3] * motors[3]),
            g[2] * (y[0] * motors[0] + y[1] * motors[1] + y[2] * motors[2] + y[3] * motors[3]),
        )

    def step(self, state: VehicleState, motor_sp: tuple, t_s: float, dt_s: float) -> Step:
        """The state after one step of ``dt_s`` [s] from ``state`` at ``t_s`` with the motor commands ``motor_sp``
        (four floats in [0, 1]), and the torque applied [N m] (after the damper and the plant's saturation): the
        step ``prepare`` computed, unless the state, the commands or the motors changed since (arming, a reboot;
        then the body's memo of its last d/J is restored first, so that nothing done ahead shows)."""
        ahead, self._ahead = self._ahead, None
        if ahead is not None:
            if ahead[0] is state and ahead[1] is motor_sp and ahead[2] is self.motors:
                self.state, torque, self.motors = ahead[4], ahead[5], ahead[6]
                return Step(self.state, torque, None, None)
            self.body.__dict__.update(ahead[3])
        self.state, torque, self.motors = self.advance(state, motor_sp, t_s, dt_s)
        return Step(self.state, torque, None, None)

    def prepare(
        self, t_s: float, dt_s: float, state: VehicleState, motor_sp: tuple | None = None
    ) -> VehicleState | None:
        """The next step's work that does not depend on the client, done ahead: d/J within it
        (``RigidBody.prepare_disturbance``) and, armed (``motor_sp``: the commands held), the step itself, which
        ``step`` takes if nothing it depends on changed; the state it reaches (None: disarmed). ``step`` gives the
        same result without it, to the bit."""
        self._drop_ahead()  # prepared again: from the body's memo as the step before left it
        body = self.body
        body.prepare_disturbance(t_s, dt_s, state.body_rates_rad_s)
        if motor_sp is None:
            return None
        memo = {"_last_disturbance": body.__dict__.get("_last_disturbance")}
        motors = self.motors
        new_state, torque, new_motors = self.advance(state, motor_sp, t_s, dt_s)
        self._ahead = (state, motor_sp, motors, memo, new_state, torque, new_motors)
        return new_state

    def _drop_ahead(self) -> None:
        """Forget the step computed ahead, the body's memo of its last d/J as it was before it."""
        ahead, self._ahead = self._ahead, None
        if ahead is not None:
            self.body.__dict__.update(ahead[3])

    def advance(
        self, state: VehicleState, motor_sp: tuple, t_s: float, dt_s: float
    ) -> tuple[VehicleState, np.ndarray, tuple]:
        """``step`` without keeping the motors' outputs: (the state, the torque applied, the motor outputs after
        their lag), for a step computed ahead (``prepare``). The body's memo of d/J changes as in ``step``."""
        k = 1.0 if self.tau_s <= 0.0 else min(dt_s / self.tau_s, 1.0)
        m = self.motors
        m = (
            m[0] + k * (motor_sp[0] - m[0]),
            m[1] + k * (motor_sp[1] - m[1]),
            m[2] + k * (motor_sp[2] - m[2]),
            m[3] + k * (motor_sp[3] - m[3]),
        )
        r, p, y = self.columns
        g = self._gain
        m0, m1, m2, m3 = m
        tx = g[0] * (r[0] * m0 + r[1] * m1 + r[2] * m2 + r[3] * m3)  # ``torque``, inlined
        ty = g[1] * (p[0] * m0 + p[1] * m1 + p[2] * m2 + p[3] * m3)
        tz = g[2] * (y[0] * m0 + y[1] * m1 + y[2] * m2 + y[3] * m3)
        if self.damping:
            w0, w1, w2 = state.body_rates_rad_s.tolist()
            c = self.damping
            tx, ty, tz = tx - c * w0, ty - c * w1, tz - c * w2
        body = self.body
        limits = body.limit_floats
        if limits is not None:  # ``body.saturate`` on floats: numpy's maximum, then minimum, NaN kept
            (l0, l1, l2), (n0, n1, n2) = limits
            tx, ty, tz = min(max(tx, n0), l0), min(max(ty, n1), l1), min(max(tz, n2), l2)
        return body.step_floats(state, tx, ty, tz, t_s, dt_s), np.array((tx, ty, tz)), m

    def gyro(self, state: VehicleState) -> tuple[float, float, float]:
        """What the autopilot's gyro reads: the body rates [rad/s], plus noise when ``gyro_noise_deg_s`` is set."""
        w0, w1, w2 = state.body_rates_rad_s.tolist()
        if self._noise is None:
            return (w0, w1, w2)
        n0, n1, n2 = self._noise.standard_normal(3).tolist()
        s = self.gyro_noise_rad_s
        return (w0 + s[0] * n0, w1 + s[1] * n1, w2 + s[2] * n2)

    def truth(self, t_s, euler_rad, body_rates_rad_s, torque_nm, body_accel_rad_s2, disturbance_nm) -> tuple:
        """The true d [N m] and Delta [rad/s^2] of eq. (3) (``RigidBody.lumped_disturbance``) at ``t_s`` (a time, or
        K times) of states and applied torques, (3,) or (3, K); the model's omega_dot, so ``body_accel_rad_s2`` and
        ``disturbance_nm`` (None) are not used. The body is left as the step left it: it may memoize its last d(t)
        for the next step."""
        w = body_rates_rad_s
        body = vars(self.body)
        memo = dict(body)
        try:
            dist = self.body.disturbance_torque(t_s, w) + np.zeros_like(w)
            command = Command(torque_nm, np.zeros_like(w))  # applied torque: the plant's saturation changes nothing
            delta = self.body.lumped_disturbance(VehicleState(euler_rad, w), command, t_s, dist)
        finally:
            body.clear()
            body.update(memo)
        return dist, delta
