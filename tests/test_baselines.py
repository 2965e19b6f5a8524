"""The comparison controllers: ``Hua2018`` (TD + ESO + NFTSM) and ``PX4Cascade`` (PX4's P attitude + rate PID).

The paper scenario: RigidBody with J_Theta = diag(0.16, 0.16, 0.32) kg m^2, J* = 0.012 each, the disturbance
d(t) = 0.0349 [2(sin t + sin 1.5t), 2(cos t + sin 0.5t cos 0.8t), 2 sin t] rad/s^2 applied as J d, initial attitude
(-2, 3, 1) deg, reference (15 sin 0.25t, 5 cos 0.25t, 5) deg, 1 ms steps, 8 s.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from funnelpilot.control.hua2018 import Hua2018, Hua2018Gains
from funnelpilot.control.pid import PX4Cascade
from funnelpilot.types import Command, Reference, VehicleState
from funnelpilot.vehicle.kinematics import body_to_euler_rates
from funnelpilot.vehicle.rate_loop import RateLoop
from funnelpilot.vehicle.rigid_body import RigidBody

J_NOMINAL = np.array([0.16, 0.16, 0.32])
J_UNCERTAINTY = np.full(3, 0.012)
EULER0_DEG = np.array([-2.0, 3.0, 1.0])
DT_S = 1e-3
T_END_S = 8.0


def disturbance(t_s: float) -> np.ndarray:
    """The paper's disturbance as a body angular acceleration [rad/s^2] (0.0349 rad = 2 deg)."""
    return 0.0349 * np.array(
        [
            2.0 * (np.sin(t_s) + np.sin(1.5 * t_s)),
            2.0 * (np.cos(t_s) + np.sin(0.5 * t_s) * np.cos(0.8 * t_s)),
            2.0 * np.sin(t_s),
        ]
    )


def reference(t_s: float, n: int | None = None) -> Reference:
    """(15 sin 0.25t, 5 cos 0.25t, 5) deg with its analytic derivatives; (3, n) copies when ``n`` is given."""
    w = 0.25
    angle = np.deg2rad([15.0 * np.sin(w * t_s), 5.0 * np.cos(w * t_s), 5.0])
    rate = np.deg2rad([15.0 * w * np.cos(w * t_s), -5.0 * w * np.sin(w * t_s), 0.0])
    accel = np.deg2rad([-15.0 * w * w * np.sin(w * t_s), -5.0 * w * w * np.cos(w * t_s), 0.0])
    if n is None:
        return Reference(angle, rate, accel)
    return Reference(*(np.repeat(a[:, None], n, axis=1) for a in (angle, rate, accel)))


def simulate(controller, euler0_deg: np.ndarray, t_end_s: float = T_END_S):
    """Fly ``controller`` on the paper's rigid body; returns (e [deg], F [N m]) per step, shape (steps, 3[, N])."""
    batch = euler0_deg.ndim == 2
    n = euler0_deg.shape[1] if batch else None
    # A (3,) disturbance would broadcast wrongly against (3, N) rates; give the batch a (3, 1) column.
    dist = (lambda t: disturbance(t)[:, None]) if batch else disturbance
    plant = RigidBody(J_NOMINAL, J_UNCERTAINTY, dist, "acceleration")
    state = VehicleState(np.deg2rad(euler0_deg), np.zeros_like(euler0_deg, dtype=float))
    controller.reset(0.0, state, reference(0.0, n))
    steps = int(round(t_end_s / DT_S))
    errors = np.empty((steps,) + euler0_deg.shape)
    torques = np.empty_like(errors)
    for k in range(steps):
        t = k * DT_S
        command = controller.step(t, state, reference(t, n))
        errors[k] = np.rad2deg(controller.status()["e"])
        torques[k] = command.torque_nm
        state = plant.step(state, command, t, DT_S)
    return errors, torques


def make(name: str):
    return Hua2018(inertia_nominal=J_NOMINAL) if name == "hua2018" else PX4Cascade(inertia_nominal=J_NOMINAL)


@pytest.fixture(scope="module")
def paper_runs():
    return {name: simulate(make(name), EULER0_DEG) for name in ("hua2018", "pid")}


@pytest.mark.parametrize("name", ["hua2018", "pid"])
def test_paper_scenario_bounded_and_converged(paper_runs, name):
    errors, torques = paper_runs[name]
    assert np.isfinite(errors).all() and np.isfinite(torques).all()
    assert np.abs(errors).max() < 4.5  # the initial yaw error is 4 deg; nothing grows beyond it
    assert np.abs(errors[-1]).max() < 1.0  # final |e| below 1 deg on every axis
    assert np.abs(errors[-2000:]).max() < 1.0  # and over the whole last 2 s
    late = np.abs(errors[-2000:]).max(0).round(4)
    print(f"\n{name}: final e = {errors[-1].round(4)} deg, max |e| over 6-8 s = {late}")


@pytest.mark.parametrize("name", ["hua2018", "pid"])
def test_batch_matches_single_runs(name):
    euler0 = np.array([[-2.0, 3.0, 1.0], [4.0, -1.0, 0.0], [0.0, 0.0, 0.0], [10.0, 8.0, -20.0]]).T  # (3, 4)
    batch_e, batch_f = simulate(make(name), euler0, t_end_s=0.5)
    for i in range(euler0.shape[1]):
        single_e, single_f = simulate(make(name), euler0[:, i], t_end_s=0.5)
        np.testing.assert_allclose(batch_e[:, :, i], single_e, rtol=0, atol=1e-12)
        np.testing.assert_allclose(batch_f[:, :, i], single_f, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["hua2018", "pid"])
@pytest.mark.parametrize("shape", [(3,), (3, 4)])
def test_zero_state_and_reference_give_zero_command(name, shape):
    zero = np.zeros(shape)
    state, ref = VehicleState(zero, zero), Reference(zero, zero, zero)
    controller = make(name)
    controller.reset(0.0, state, ref)
    for t in (0.0, 0.001, 0.002):
        command = controller.step(t, state, ref)
        assert command.torque_nm.shape == shape
        assert np.array_equal(command.torque_nm, zero) and np.array_equal(command.euler_accel_rad_s2, zero)


@pytest.mark.parametrize("name", ["hua2018", "pid"])
def test_command_is_consistent_and_saturated(name):
    limit = 0.01
    controller = (
        Hua2018(inertia_nominal=J_NOMINAL, torque_limit_nm=limit)
        if name == "hua2018"
        else PX4Cascade(inertia_nominal=J_NOMINAL, torque_limit_nm=limit)
    )
    state = VehicleState(np.deg2rad([20.0, -10.0, 30.0]), np.array([0.3, -0.2, 0.1]))
    controller.reset(0.0, state, reference(0.0))
    command = None
    for t in (0.0, 0.001, 0.002):
        command = controller.step(t, state, reference(t))
    assert np.abs(command.torque_nm).max() <= limit
    expected_u = body_to_euler_rates(state.euler_rad, command.torque_nm / J_NOMINAL, np.deg2rad(85.0))
    np.testing.assert_allclose(command.euler_accel_rad_s2, expected_u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(controller.status()["u"], expected_u, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["hua2018", "pid"])
def test_nan_state_returns_previous_command_and_is_counted(name):
    controller = make(name)
    state = VehicleState(np.deg2rad(EULER0_DEG), np.array([0.1, -0.1, 0.05]))
    controller.reset(0.0, state, reference(0.0))
    controller.step(0.0, state, reference(0.0))
    previous = controller.step(0.001, state, reference(0.001))
    for bad in (np.array([np.nan, 0.0, 0.0]), np.array([0.0, np.inf, 0.0])):
        command = controller.step(0.002, VehicleState(bad, state.body_rates_rad_s), reference(0.002))
        assert isinstance(command, Command)
        assert np.array_equal(command.torque_nm, previous.torque_nm)
        assert np.array_equal(command.euler_accel_rad_s2, previous.euler_accel_rad_s2)
    command = controller.step(0.002, VehicleState(state.euler_rad, np.array([0.0, np.nan, 0.0])), reference(0.002))
    assert np.array_equal(command.torque_nm, previous.torque_nm)
    assert int(controller.status()["rejected"]) == 3
    assert np.isfinite(controller.step(0.002, state, reference(0.002)).torque_nm).all()


INTERNALS = {"hua2018": ("td_angle", "td_rate", "eso_rate", "delta_hat"), "pid": ("rate_integral",)}


@pytest.mark.parametrize("name", ["hua2018", "pid"])
def test_equal_time_steps_do_not_change_integrators(name):
    controller = make(name)
    state = VehicleState(np.deg2rad(EULER0_DEG), np.array([0.1, -0.1, 0.05]))
    controller.reset(0.0, state, reference(0.0))
    for t in (0.0, 0.001, 0.002):
        controller.step(t, state, reference(t))
    before = {key: np.array(controller.status()[key]) for key in INTERNALS[name]}
    if name == "pid":
        accel = controller.rate_loop.angular_accel.copy()
    other = VehicleState(state.euler_rad + 0.05, state.body_rates_rad_s + 0.3)
    for t in (0.002, 0.002, 0.0015):  # a duplicate sample, then time running backwards
        controller.step(t, other, reference(0.5))
        for key in INTERNALS[name]:
            assert np.array_equal(controller.status()[key], before[key]), key
    if name == "pid":
        assert np.array_equal(controller.rate_loop.angular_accel, accel)


def test_fractional_powers_are_finite_at_zero_error():
    """e = 0 with e_dot != 0, e_dot = 0 with e != 0, and both zero: u finite, no warnings."""
    controller = Hua2018(inertia_nominal=J_NOMINAL)
    zero = np.zeros(3)
    with np.errstate(all="raise"):
        for euler, rates in ((zero, np.array([0.2, -0.1, 0.0])), (np.array([0.1, 0.0, -0.1]), zero), (zero, zero)):
            controller.reset(0.0, VehicleState(euler, rates), Reference(zero, zero, zero))
            command = controller.step(0.0, VehicleState(euler, rates), Reference(zero, zero, zero))
            assert np.isfinite(command.torque_nm).all()


def test_hua2018_rejects_bad_exponents():
    for bad in ({"g2": 1.0}, {"g2": 2.0}, {"g1": 1.5, "g2": 1.5}, {"rho": 1.0}, {"k3": 0.0}, {"eso_bandwidth": -1}):
        with pytest.raises(ValueError):
            Hua2018(inertia_nominal=J_NOMINAL, gains=dataclasses.replace(Hua2018Gains(), **bad))


def test_pid_rate_setpoint_is_clipped_to_px4_limits():
    controller = PX4Cascade(inertia_nominal=J_NOMINAL)
    zero = np.zeros(3)
    controller.reset(0.0, VehicleState(zero, zero), Reference(zero, zero, zero))
    controller.step(0.0, VehicleState(np.deg2rad([60.0, -60.0, 170.0]), zero), Reference(zero, zero, zero))
    np.testing.assert_allclose(np.abs(controller.status()["rate_sp"]), np.deg2rad([220.0, 220.0, 200.0]))


# --- the rate loop -------------------------------------------------------------------------------------------------


def test_rate_loop_px4_form():
    loop = RateLoop(p=0.15, i=0.2, d=0.003, ff=0.1, int_limit=0.3)
    sp, rate = np.array([1.0, -0.5, 0.2]), np.array([0.2, 0.0, 0.0])
    out = loop.update(sp, rate, 0.004)
    np.testing.assert_allclose(out, 0.15 * (sp - rate) + 0.1 * sp)  # no integral and no derivative yet
    rate2 = rate + np.array([0.004, -0.008, 0.0])  # angular acceleration (1, -2, 0) rad/s^2
    out2 = loop.update(sp, rate2, 0.004)
    err = sp - rate
    i_factor = 1.0 - (err / np.deg2rad(400.0)) ** 2
    integral = i_factor * 0.2 * err * 0.004
    expected = 0.15 * (sp - rate2) + integral - 0.003 * np.array([1.0, -2.0, 0.0]) + 0.1 * sp
    np.testing.assert_allclose(out2, expected, rtol=1e-12)


def test_rate_loop_integral_limit_output_clip_and_anti_windup():
    loop = RateLoop(p=0.0, i=10.0, d=0.0, ff=0.0, int_limit=0.3)
    for _ in range(100):
        out = loop.update(np.full(3, 1.0), np.zeros(3), 0.01)
    np.testing.assert_allclose(loop.integral, 0.3)
    np.testing.assert_allclose(out, 0.3)
    big = RateLoop(p=5.0, i=1.0, d=0.0, ff=0.0, int_limit=0.3)
    out = big.update(np.full(3, 1.0), np.zeros(3), 0.01)
    assert np.array_equal(out, np.ones(3))
    before = big.integral.copy()
    big.update(np.full(3, 1.0), np.zeros(3), 0.01)  # saturated positive: no further positive integration
    assert np.array_equal(big.integral, before)
    big.update(np.full(3, -1.0), np.zeros(3), 0.01)  # unwinding is allowed
    assert (big.integral < before).all()


def test_rate_loop_batch_and_duplicate_samples():
    rng = np.random.default_rng(1)
    sp, rate = rng.normal(size=(3, 5)), rng.normal(size=(3, 5))
    batch = RateLoop()
    singles = [RateLoop() for _ in range(5)]
    for k in range(3):
        out = batch.update(sp + 0.1 * k, rate - 0.05 * k, 0.001)
        for i, loop in enumerate(singles):
            np.testing.assert_allclose(out[:, i], loop.update(sp[:, i] + 0.1 * k, rate[:, i] - 0.05 * k, 0.001))
    integral, accel = batch.integral.copy(), batch.angular_accel.copy()
    batch.update(sp, rate + 1.0, 0.0)
    assert np.array_equal(batch.integral, integral) and np.array_equal(batch.angular_accel, accel)
    batch.reset()
    assert batch.integral is None


# --- how the Hua2018 defaults were chosen (docs/baselines.md) ------------------------------------------------------

GRID = {"k3": (2.0, 5.0, 10.0, 20.0), "k4": (0.5, 2.0, 5.0), "eso_bandwidth": (20.0, 40.0, 80.0)}


def hua2018_gain_grid(grid=GRID, t_end_s: float = T_END_S):
    """Fly every grid point at once (a (3, N) batch of gains) in the paper scenario.

    Returns rows (k3, k4, eso_bandwidth, cost, peak_torque_sum): cost is the sum over axes of the RMS error [deg]
    over 2-8 s (tracking after the initial transient), peak_torque_sum the sum over axes of max |F| [N m].
    """
    combos = list(itertools.product(*grid.values()))
    n = len(combos)
    per_point = {key: np.tile(np.array([c[j] for c in combos]), (3, 1)) for j, key in enumerate(grid)}
    controller = Hua2018(inertia_nominal=J_NOMINAL, gains=dataclasses.replace(Hua2018Gains(), **per_point))
    errors, torques = simulate(controller, np.repeat(EULER0_DEG[:, None], n, axis=1), t_end_s)
    settled = errors[int(round(2.0 / DT_S)) :]
    cost = np.sqrt((settled**2).mean(axis=0)).sum(axis=0)
    peak = np.abs(torques).max(axis=0).sum(axis=0)
    return [(*c, float(cost[i]), float(peak[i])) for i, c in enumerate(combos)]


def pick(rows, slack: float = 0.05):
    """The criterion: among points whose cost is within ``slack`` of the best, the one with the least peak torque."""
    best = min(row[3] for row in rows)
    return min((row for row in rows if row[3] <= (1.0 + slack) * best), key=lambda row: row[4])


def test_hua2018_defaults_are_the_grid_pick():
    rows = hua2018_gain_grid()
    print("\n   k3    k4   w_o   cost[deg]  peak|F|sum[Nm]")
    for row in sorted(rows, key=lambda r: r[3]):
        print(f"{row[0]:5.1f} {row[1]:5.1f} {row[2]:5.0f} {row[3]:10.4f} {row[4]:10.3f}")
    chosen = pick(rows)
    print("pick:", chosen)
    defaults = Hua2018Gains()
    assert chosen[:3] == (defaults.k3, defaults.k4, defaults.eso_bandwidth)


@pytest.mark.parametrize("name", ["hua2018", "pid"])
def test_yaw_across_180_deg_takes_the_short_way(name):
    """Reference yaw 179 deg, vehicle at -179 deg: a 2 deg error, flown through +-180 deg without a 358 deg turn."""
    controller = make(name)
    plant = RigidBody(J_NOMINAL, J_UNCERTAINTY)
    ref = Reference(np.deg2rad([0.0, 0.0, 179.0]), np.zeros(3), np.zeros(3))
    state = VehicleState(np.deg2rad([0.0, 0.0, -179.0]), np.zeros(3))
    controller.reset(0.0, state, ref)
    worst = 0.0
    for k in range(3000):
        command = controller.step(k * DT_S, state, ref)
        worst = max(worst, float(np.abs(controller.status()["e"]).max()))
        state = plant.step(state, command, k * DT_S, DT_S)
    assert np.rad2deg(worst) < 2.5
    assert np.rad2deg(np.abs(controller.status()["e"]).max()) < 0.2
