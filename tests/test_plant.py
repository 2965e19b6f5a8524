"""The one physics: eq. (1) and (3), RK4 accuracy at the paper's step, and the true lumped disturbance."""

from __future__ import annotations

import numpy as np

from funnelpilot.types import Command, VehicleState
from funnelpilot.vehicle.kinematics import (
    body_to_euler_rates,
    euler_accel,
    euler_to_body_rates,
    euler_to_quaternion,
    quaternion_to_euler,
)
from funnelpilot.vehicle.rigid_body import EulerChain, RigidBody

J = np.array([0.16, 0.16, 0.32])


def _dist(t):
    return np.array(
        [2 * (np.sin(t) + np.sin(1.5 * t)), 2 * (np.cos(t) + np.sin(0.5 * t) * np.cos(0.8 * t)), 2 * np.sin(t)]
    )


def _run(plant, h, duration=3.0, hold=0.001):
    s = VehicleState(np.array([0.3, -0.2, 0.5]), np.array([1.0, -0.5, 0.8]))
    for k in range(int(round(duration / h))):
        t = k * h
        tz = np.floor(t / hold + 1e-9) * hold  # the command changes on the 1 ms grid in both runs
        tq = np.array([0.3 * np.sin(3 * tz), 0.2 * np.cos(2 * tz), 0.1])
        s = plant.step(s, Command(tq, tq / J), t, h)
    return s


def test_rk4_at_1ms_matches_a_10x_finer_step():
    """With the command held on the 1 ms grid, RK4 at 1 ms agrees with 0.1 ms to 1e-8 rad over 3 s of tumbling
    (body rates near 1 rad/s): the integrator is not what limits accuracy at k = 0.01 s."""
    plant = RigidBody(J, np.full(3, 0.012), _dist, "acceleration")
    coarse, fine = _run(plant, 0.001), _run(plant, 0.0001)
    assert np.abs(coarse.euler_rad - fine.euler_rad).max() < 1e-8
    assert np.abs(coarse.body_rates_rad_s - fine.body_rates_rad_s).max() < 1e-8


def test_gamma_and_its_inverse_and_quaternions_round_trip():
    rng = np.random.default_rng(2)
    euler = rng.uniform([-3, -1.4, -3], [3, 1.4, 3], (200, 3)).T
    w = rng.normal(size=(3, 200))
    np.testing.assert_allclose(euler_to_body_rates(euler, body_to_euler_rates(euler, w)), w, atol=1e-9)
    np.testing.assert_allclose(quaternion_to_euler(euler_to_quaternion(euler)), euler, atol=1e-9)


def test_euler_accel_is_the_derivative_of_gamma_omega():
    rng = np.random.default_rng(4)
    for _ in range(50):
        e, w, wd = rng.uniform(-1, 1, 3), rng.normal(size=3), rng.normal(size=3)
        h = 1e-6
        ed = body_to_euler_rates(e, w)
        num = (body_to_euler_rates(e + h * ed, w + h * wd) - body_to_euler_rates(e - h * ed, w - h * wd)) / (2 * h)
        np.testing.assert_allclose(euler_accel(e, w, wd), num, rtol=1e-6, atol=1e-8)


def test_lumped_disturbance_is_omega2_dot_minus_u():
    """Delta of eq. (3) from the plant equals the numerical d/dt(Gamma omega) minus u = Gamma J_Theta^-1 F."""
    plant = RigidBody(J, np.array([0.012, 0.02, -0.01]), _dist, "torque")
    s = VehicleState(np.array([0.2, -0.3, 0.1]), np.array([0.5, -0.2, 0.3]))
    tq = np.array([0.4, -0.1, 0.2])
    cmd = Command(tq, body_to_euler_rates(s.euler_rad, tq / J))
    delta = plant.lumped_disturbance(s, cmd, 1.0)
    h = 1e-5
    a, b = plant.step(s, cmd, 1.0, h), s
    num = (
        body_to_euler_rates(a.euler_rad, a.body_rates_rad_s) - body_to_euler_rates(b.euler_rad, b.body_rates_rad_s)
    ) / h
    np.testing.assert_allclose(delta, num - cmd.euler_accel_rad_s2, rtol=1e-3, atol=1e-4)


def test_chain_model_is_a_double_integrator():
    plant = EulerChain(J, disturbance=lambda t: np.array([1.0, -2.0, 0.5]), disturbance_kind="acceleration")
    s = VehicleState(np.zeros(3), np.zeros(3))
    u = np.array([0.5, 0.5, 0.5])
    for k in range(1000):
        s = plant.step(s, Command(J * u, u), k * 1e-3, 1e-3)
    np.testing.assert_allclose(s.euler_rad, 0.5 * (u + np.array([1.0, -2.0, 0.5])), rtol=1e-9)


def test_batch_step_equals_single_steps_and_the_unfused_equations():
    """One RK4 step on (3, N) arrays gives, column by column, the (3,) step; and its first stage is eq. (1) as
    written in kinematics.body_to_euler_rates and RigidBody.body_accel."""
    from funnelpilot.vehicle.rigid_body import _derivative

    rng = np.random.default_rng(5)
    j_star = rng.uniform(0.0, 0.05, (3, 6))
    plant = RigidBody(J, j_star, lambda t: np.array([np.sin(t), 0.2, -0.1])[:, None] * np.ones((1, 6)), "torque")
    s = VehicleState(rng.uniform(-1, 1, (3, 6)), rng.normal(size=(3, 6)))
    tq = rng.normal(size=(3, 6))
    batch = plant.step(s, Command(tq, tq), 0.3, 0.001)
    for i in range(6):
        one = RigidBody(J, j_star[:, i], lambda t: np.array([np.sin(t), 0.2, -0.1]), "torque")
        si = one.step(
            VehicleState(s.euler_rad[:, i], s.body_rates_rad_s[:, i]), Command(tq[:, i], tq[:, i]), 0.3, 0.001
        )
        np.testing.assert_allclose(batch.euler_rad[:, i], si.euler_rad, rtol=0, atol=1e-15)
        np.testing.assert_allclose(batch.body_rates_rad_s[:, i], si.body_rates_rad_s, rtol=0, atol=1e-15)
    d = plant.disturbance_torque(0.3, s.body_rates_rad_s)
    x = np.concatenate((s.euler_rad, s.body_rates_rad_s))
    fused = _derivative(x, (tq + d) / plant.inertia, plant._gyro_coef)
    np.testing.assert_allclose(fused[:3], body_to_euler_rates(s.euler_rad, s.body_rates_rad_s), atol=1e-14)
    np.testing.assert_allclose(fused[3:], plant.body_accel(s.body_rates_rad_s, tq, d), atol=1e-13)
    w, j = s.body_rates_rad_s, plant.inertia
    by_hand = (tq + d - np.cross(w.T, (j * w).T).T) / j  # J omega_dot = -omega x J omega + F + d
    np.testing.assert_allclose(fused[3:], by_hand, atol=1e-12)


def test_disturbance_prepared_ahead_gives_the_same_steps():
    """The mock computes d/J of the next step while it waits for its client (``prepare_disturbance``): the states
    are those of a plant that computes it in the step, to the bit; a preparation for other times changes nothing."""

    calls = [0]

    def d(t):
        calls[0] += 1
        return np.array([0.05 * np.sin(1.3 * t), 0.04 * np.cos(0.9 * t) + 0.02, 0.01 * np.sin(0.7 * t)])

    plain, ahead = (RigidBody(J, 0.1 * J, d, torque_limit_nm=np.array([3.0, 3.0, 1.0])) for _ in range(2))
    a = b = VehicleState(np.array([0.1, -0.2, 0.3]), np.array([0.5, -0.4, 0.2]))
    dt = 0.004
    in_steps = 0
    for k in range(300):
        t = k * dt
        cmd = Command(np.array([0.2 * np.sin(t), -0.1, 0.05]), np.zeros(3))
        ahead.prepare_disturbance(t + (7.0 if k % 50 == 0 else 0.0), dt, b.body_rates_rad_s)  # sometimes stale
        a = plain.step(a, cmd, t, dt)
        before = calls[0]
        b = ahead.step(b, cmd, t, dt)
        in_steps += calls[0] - before
        assert np.array_equal(a.euler_rad, b.euler_rad) and np.array_equal(a.body_rates_rad_s, b.body_rates_rad_s)
    assert in_steps == 2 * 6 + 1  # only the six stale preparations (and the first step's d(0)) left work to the step
