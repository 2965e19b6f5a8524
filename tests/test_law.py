"""The law's equations: USDE (4)-(7), funnel (17)-(21), the closed-loop identities (25)/(26), the defined-everywhere
behaviour, and the batch/single equivalence."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from funnelpilot.control.funnel import RESTART_RATIO, Funnel, funnel_variable, virtual_control
from funnelpilot.control.law import UsdeFunnelLaw
from funnelpilot.control.usde import USDE
from funnelpilot.types import Command, Reference, VehicleState
from funnelpilot.vehicle.kinematics import body_to_euler_rates
from funnelpilot.vehicle.rigid_body import EulerChain, RigidBody

DEG = np.pi / 180
J = np.array([0.16, 0.16, 0.32])


def make_law(**over):
    kw = dict(
        k_s=0.01, alpha_rad=5 * DEG, l_per_s=0.6, gamma_rad=0.3 * DEG, k_theta=1.0, k_omega=4.0, inertia_nominal=J
    )
    kw.update(over)
    return UsdeFunnelLaw(**kw)


def paper_ref(t):
    w = 0.25
    return Reference(
        DEG * np.array([15 * np.sin(w * t), 5 * np.cos(w * t), 5.0]),
        DEG * np.array([15 * w * np.cos(w * t), -5 * w * np.sin(w * t), 0.0]),
        DEG * np.array([-15 * w * w * np.sin(w * t), -5 * w * w * np.cos(w * t), 0.0]),
    )


def paper_delta(t):
    return DEG * np.array(
        [2 * (np.sin(t) + np.sin(1.5 * t)), 2 * (np.cos(t) + np.sin(0.5 * t) * np.cos(0.8 * t)), 2 * np.sin(t)]
    )


ZERO_REF = Reference(np.zeros(3), np.zeros(3), np.zeros(3))


def test_all_zero_gives_zero_command():
    law = make_law()
    s = VehicleState(np.zeros(3), np.zeros(3))
    law.reset(0.0, s, ZERO_REF)
    for k in range(5):
        cmd = law.step(k * 0.001, s, ZERO_REF)
        assert np.all(cmd.torque_nm == 0) and np.all(cmd.euler_accel_rad_s2 == 0)


def test_usde_starts_without_spike_and_tracks_a_constant_disturbance():
    usde = USDE(0.01)
    usde.reset(0.0, np.array([0.3, -0.2, 0.1]))
    assert np.all(usde.estimate == 0)
    # Omega2_dot = u + Delta with u = 0.5, Delta = -1.2 (exact samples of the double integrator)
    h, u, delta = 0.001, 0.5, -1.2
    omega2 = np.array([0.3, -0.2, 0.1])
    first = None
    for k in range(1, 200):
        usde.hold_input(np.full(3, u))
        omega2 = omega2 + h * (u + delta)
        est = usde.update(k * h, omega2)
        first = est if first is None else first
        assert np.all(np.abs(est) <= abs(delta) + 1e-9)  # no overshoot, no spike
    np.testing.assert_allclose(est, delta, atol=1e-6)


def test_usde_refuses_bad_k_and_ignores_time_going_backwards():
    with pytest.raises(ValueError, match="usde.k"):
        USDE(0.0)
    usde = USDE(0.05)
    usde.reset(1.0, np.zeros(3))
    usde.update(1.01, np.ones(3))
    before = usde.estimate.copy()
    assert np.array_equal(usde.update(1.0, np.full(3, 9.0)), before)
    assert np.array_equal(usde.update(1.01, np.full(3, 9.0)), before)


@settings(max_examples=25, deadline=None)
@given(
    k=st.floats(0.005, 0.1),
    amp=st.lists(st.floats(-3, 3), min_size=3, max_size=3),
    freq=st.floats(0.2, 3.0),
    u_amp=st.floats(0, 2),
)
def test_theorem3_bound_holds(k, amp, freq, u_amp):
    """(7): |Delta_tilde(t)| <= sqrt(|Delta_tilde(0)|^2 e^(-t/k) + k^2 delta^2), delta = max |Delta_dot|."""
    h = 0.0005
    a = np.array(amp)
    plant = EulerChain(J, disturbance=lambda t: a * np.sin(freq * t), disturbance_kind="acceleration")
    usde = USDE(k)
    s = VehicleState(np.zeros(3), np.zeros(3))
    usde.reset(0.0, body_to_euler_rates(s.euler_rad, s.body_rates_rad_s))
    delta_bound = np.linalg.norm(a) * freq
    err0 = np.linalg.norm(plant.delta(0.0, s.euler_rad))  # Delta_hat(0) = 0
    for n in range(int(1.0 / h)):
        t = n * h
        est = usde.update(t, body_to_euler_rates(s.euler_rad, s.body_rates_rad_s))
        err = np.linalg.norm(plant.delta(t, s.euler_rad) - est)
        bound = np.sqrt(err0**2 * np.exp(-t / k) + (k * delta_bound) ** 2)
        assert err <= bound * 1.02 + 5 * h * delta_bound + 1e-12, (t, err, bound)
        u = u_amp * np.cos(3 * t) * np.ones(3)
        usde.hold_input(u)
        s = plant.step(s, Command(J * u, u), t, h)


def test_virtual_control_matches_funnel_form():
    """tau - r_dot = -k zeta/chi - mu with the corrected chi, mu; and g_dot is the total derivative of g."""
    rng = np.random.default_rng(1)
    for _ in range(200):
        th, thd, thdd = rng.uniform(0.01, 1), rng.uniform(-1, 0), rng.uniform(0, 1)
        e, ed, k = rng.uniform(-0.99, 0.99) * th, rng.uniform(-2, 2), rng.uniform(0.1, 5)
        g, g_dot = virtual_control(e, ed, th, thd, thdd, k)
        zeta, chi = funnel_variable(e, th)
        mu = -e * thd / (2 * th - abs(e))
        assert g == pytest.approx(-k * zeta / chi - mu, rel=1e-9, abs=1e-12)
        h = 1e-6  # g_dot by finite differences along e(t), theta_b(t), theta_b_dot(t)
        gp, _ = virtual_control(e + h * ed, ed, th + h * thd, thd + h * thdd, thdd, k)
        gm, _ = virtual_control(e - h * ed, ed, th - h * thd, thd - h * thdd, thdd, k)
        if abs(e) > 1e-4:  # away from the kink of |e| (g is C^1 there, the difference quotient is not exact)
            assert g_dot == pytest.approx((gp - gm) / (2 * h), rel=1e-5, abs=1e-7)
        # chi = dzeta/de
        zp, _ = funnel_variable(e + 1e-7, th)
        zm, _ = funnel_variable(e - 1e-7, th)
        assert chi == pytest.approx((zp - zm) / 2e-7, rel=1e-4)


def _closed_loop(cross_deg_s2: float, h: float = 1e-4, duration: float = 1.5):
    law = make_law(cross_weight_rad_s2=cross_deg_s2 * DEG)
    plant = EulerChain(J, disturbance=paper_delta, disturbance_kind="acceleration")
    s = VehicleState(DEG * np.array([-2.0, 3.0, 1.0]), np.zeros(3))
    law.reset(0.0, s, paper_ref(0.0))
    rows = []
    for n in range(int(duration / h)):
        t = n * h
        cmd = law.step(t, s, paper_ref(t))
        st_ = law.status()
        rows.append((t, st_["zeta"], st_["chi"], st_["z"], plant.delta(t, s.euler_rad) - st_["delta_hat"]))
        s = plant.step(s, cmd, t, h)
    return law, rows


@pytest.mark.parametrize("cross_deg_s2", [0.0, 1.0])
def test_closed_loop_identities_25_and_26(cross_deg_s2):
    """Along a simulated trajectory: (25) zeta_dot = -k_theta zeta + chi z; (26) z_dot = -k_omega z + Delta_tilde
    (with the cross term: z_dot = -k_omega z - w chi zeta + Delta_tilde)."""
    law, rows = _closed_loop(cross_deg_s2)
    h = rows[1][0] - rows[0][0]
    w = cross_deg_s2 * DEG
    worst25 = worst26 = 0.0
    for (_t0, zeta0, chi0, z0, dt0), (_, zeta1, chi1, z1, dt1) in zip(rows[10:-1], rows[11:]):
        zeta_dot = (zeta1 - zeta0) / h
        rhs25 = 0.5 * ((-1.0 * zeta0 + chi0 * z0) + (-1.0 * zeta1 + chi1 * z1))
        z_dot = (z1 - z0) / h
        rhs26 = 0.5 * ((-4.0 * z0 - w * chi0 * zeta0 + dt0) + (-4.0 * z1 - w * chi1 * zeta1 + dt1))
        worst25 = max(worst25, np.max(np.abs(zeta_dot - rhs25) / (np.abs(rhs25) + 1e-3)))
        worst26 = max(worst26, np.max(np.abs(z_dot - rhs26) / (np.abs(rhs26) + 1e-2)))
    assert law.restarts.sum() == 0
    assert worst25 < 0.02, worst25
    assert worst26 < 0.05, worst26


def test_error_at_and_beyond_the_funnel_restarts_and_stays_finite():
    law = make_law(torque_limit_nm=2.0)
    s = VehicleState(np.zeros(3), np.zeros(3))
    law.reset(0.0, s, ZERO_REF)
    theta_b = law.bound(1.0)[0]
    for ratio in (RESTART_RATIO, 1.0, 1.5, 50.0):
        far = VehicleState(ratio * theta_b * np.array([1.0, -1.0, 1.0]), np.array([3.0, -2.0, 1.0]))
        cmd = law.step(1.0 + ratio, far, ZERO_REF)
        assert np.all(np.isfinite(cmd.torque_nm)) and np.all(np.abs(cmd.torque_nm) <= 2.0)
        status = law.status()
        assert np.all(status["margin"] > 0), status["margin"]
    assert np.all(law.restarts >= 1)


def test_initial_error_outside_funnel_widens_alpha():
    law = make_law()
    s = VehicleState(DEG * np.array([30.0, 0.0, 0.0]), np.zeros(3))
    law.reset(0.0, s, ZERO_REF)
    assert list(law.widened_at_start) == [True, False, False]
    theta_b = law.bound(0.0)[0]
    assert theta_b[0] > 30 * DEG and theta_b[1] == pytest.approx(5.3 * DEG)


@pytest.mark.parametrize("pitch_deg", [89.9, 90.0, -90.0, 95.0])
def test_pitch_singularity_gives_bounded_command(pitch_deg):
    law = make_law(torque_limit_nm=5.0)
    s = VehicleState(DEG * np.array([10.0, pitch_deg, 30.0]), np.array([0.5, 0.4, -0.3]))
    law.reset(0.0, s, ZERO_REF)
    for k in range(1, 20):
        cmd = law.step(k * 0.001, s, ZERO_REF)
        assert np.all(np.isfinite(cmd.torque_nm)) and np.all(np.abs(cmd.torque_nm) <= 5.0)
        assert np.all(np.isfinite(cmd.euler_accel_rad_s2))


def test_non_finite_state_is_refused_and_counted():
    law = make_law()
    s = VehicleState(DEG * np.array([1.0, 2.0, 3.0]), np.zeros(3))
    law.reset(0.0, s, ZERO_REF)
    good = law.step(0.001, s, ZERO_REF)
    for bad in (np.nan, np.inf, -np.inf):
        cmd = law.step(0.002, VehicleState(np.array([bad, 0.0, 0.0]), np.zeros(3)), ZERO_REF)
        assert cmd is good
    assert int(law.status()["rejected"]) == 3


def test_saturated_torque_feeds_the_usde_the_applied_input():
    law = make_law(torque_limit_nm=0.01)
    s = VehicleState(DEG * np.array([-2.0, 3.0, 1.0]), np.zeros(3))
    law.reset(0.0, s, paper_ref(0.0))
    cmd = law.step(0.0, s, paper_ref(0.0))
    assert np.all(np.abs(cmd.torque_nm) <= 0.01 + 1e-15)
    np.testing.assert_allclose(body_to_euler_rates(s.euler_rad, cmd.torque_nm / J), cmd.euler_accel_rad_s2)
    np.testing.assert_allclose(law.held_input, cmd.euler_accel_rad_s2)


def test_batch_equals_single_runs():
    rng = np.random.default_rng(3)
    n = 4
    e0 = DEG * rng.uniform(-4, 4, (3, n))
    j_star = rng.uniform(0, 0.02, (3, n))
    batch_law, batch_plant = make_law(), RigidBody(J, j_star, paper_delta, "acceleration")
    sb = VehicleState(e0.copy(), np.zeros((3, n)))

    def col(r):
        return Reference(r.euler_rad[:, None], r.euler_rates_rad_s[:, None], r.euler_accel_rad_s2[:, None])

    batch_law.reset(0.0, sb, col(paper_ref(0.0)))
    singles = [
        (
            make_law(),
            RigidBody(J, j_star[:, i], paper_delta, "acceleration"),
            VehicleState(e0[:, i].copy(), np.zeros(3)),
        )
        for i in range(n)
    ]
    states = []
    for law, _, s in singles:
        law.reset(0.0, s, paper_ref(0.0))
        states.append(s)
    h = 0.001
    for k in range(300):
        t = k * h
        cb = batch_law.step(t, sb, col(paper_ref(t)))
        sb = batch_plant.step(sb, cb, t, h)
        for i, (law, plant, _) in enumerate(singles):
            c = law.step(t, states[i], paper_ref(t))
            states[i] = plant.step(states[i], c, t, h)
    for i in range(n):
        np.testing.assert_allclose(sb.euler_rad[:, i], states[i].euler_rad, rtol=1e-10, atol=1e-13)


def test_one_vehicle_on_floats_restarts_and_widens_as_the_batch_does():
    """One vehicle runs axis by axis on floats, a batch on arrays: the same widened start, the same restarts and
    the same commands when errors leave the funnel on some axes of some vehicles."""
    start = DEG * np.array([[30.0, 0.5, -2.0], [-1.0, 40.0, 0.2], [0.3, -0.4, 55.0]])  # (3 axes, 3 vehicles)
    jumps = DEG * np.array([[0.0, 9.0, -12.0], [6.0, 0.0, 0.0], [0.0, -7.0, 0.0]])
    batch = make_law(torque_limit_nm=2.0)
    singles = [make_law(torque_limit_nm=2.0) for _ in range(3)]
    batch.reset(0.0, VehicleState(start.copy(), np.zeros((3, 3))), ZERO_REF)
    for i, law in enumerate(singles):
        law.reset(0.0, VehicleState(start[:, i].copy(), np.zeros(3)), ZERO_REF)
        np.testing.assert_array_equal(law.widened_at_start, batch.widened_at_start[:, i])
    for k, t in enumerate(np.arange(1, 40) * 0.01):
        euler = start * np.exp(-t) + (jumps if k == 20 else 0.0)
        rates = np.full((3, 3), 0.1 * k)
        cb = batch.step(t, VehicleState(euler, rates), ZERO_REF)
        for i, law in enumerate(singles):
            c = law.step(t, VehicleState(euler[:, i].copy(), rates[:, i].copy()), ZERO_REF)
            np.testing.assert_allclose(c.torque_nm, cb.torque_nm[:, i], rtol=1e-12, atol=1e-15)
    assert batch.restarts.sum() > 0
    for i, law in enumerate(singles):
        np.testing.assert_array_equal(law.restarts, batch.restarts[:, i])
        np.testing.assert_allclose(law.bound(0.5)[0], batch.bound(0.5)[0][:, i], rtol=1e-12)


def test_law_refusals_name_the_config_keys():
    with pytest.raises(ValueError, match=r"inertia_nominal \(config plant\.inertia\) must be > 0 on every axis"):
        make_law(inertia_nominal=np.array([0.16, 0.0, 0.32]))
    with pytest.raises(ValueError, match=r"k_omega must be > 0 on every axis"):
        make_law(k_omega=-1.0)
    message = (
        r"cross_weight_rad_s2 \(config controller\.gains\.cross_term_deg_s2\) must be >= 0, "
        r"got -0\.5 rad/s\^2 = -28\.64\d* deg/s\^2"
    )
    with pytest.raises(ValueError, match=message):
        make_law(cross_weight_rad_s2=-0.5)
    with pytest.raises(ValueError, match=r"cross_term_deg_s2\) must be >= 0, got nan"):
        make_law(cross_weight_rad_s2=float("nan"))


def test_funnel_refuses_bad_parameters():
    with pytest.raises(ValueError, match="alpha"):
        Funnel(0.1, 0.6, 0.2)
    with pytest.raises(ValueError, match="gamma"):
        Funnel(0.1, 0.6, 0.0)
    with pytest.raises(ValueError, match="l"):
        Funnel(0.3, -1, 0.2)


@pytest.mark.parametrize(
    "reading, cross_deg_s2",
    [("paper.yaml", 1.0), ("paper-rad.yaml", 1.0), ("paper-torque.yaml", 1.0)],
)
def test_theorem4_funnel_invariance_over_randomised_scenarios(reading, cross_deg_s2):
    """Randomised inertia uncertainty (0-2x), disturbance amplitudes (+-50 %) and initial errors (inside 80 % of
    the funnel): with the backstepping cross term the law keeps |e| < theta_b on every run, even with the
    disturbances read 57x (rad/s^2) and 330x (torques) larger than the paper's deg/s^2."""
    from funnelpilot.config import load_config
    from funnelpilot.sim import simulate_batch

    from .conftest import ROOT

    cfg = load_config(ROOT / "configs" / reading)
    cfg["scenario"]["duration_s"] = 3.0
    cfg["controller"]["gains"]["cross_term_deg_s2"] = cross_deg_s2
    res = simulate_batch(cfg, 48, seed=7)
    assert res.held == 48, res.max_ratio.max()


def test_without_cross_term_a_start_behind_the_moving_reference_leaves_the_funnel():
    """The control case for the test above: the paper's (24) without the cross term leaves the funnel from some
    of the same randomised starts, even with the paper's own small disturbance. What breaks it is the start, not
    the disturbance: the one run of these 48 that leaves starts with its roll error at -0.747 (alpha + gamma),
    behind the reference moving away at 3.75 deg/s (docs/derivation.md section 4, (F1)-(F2); docs/reproduction.md,
    "The funnel over the randomised batch"; tests/test_batch_envelope.py)."""
    from funnelpilot.config import load_config
    from funnelpilot.sim import simulate_batch

    from .conftest import ROOT

    cfg = load_config(ROOT / "configs" / "paper.yaml")
    cfg["scenario"]["duration_s"] = 3.0
    res = simulate_batch(cfg, 48, seed=7)
    assert res.held < 48


def test_scenario_signals_on_the_grid_equal_direct_evaluation():
    """The simulator evaluates r(t) and d(t) once on their grids (vectorised); a lookup equals the scalar
    evaluation, and a time off the grid is evaluated as asked."""
    from funnelpilot.config import load_config
    from funnelpilot.scenario import ReferenceSignal, disturbance
    from funnelpilot.sim import scenario_signals

    cfg = load_config("paper")
    cfg["scenario"]["duration_s"] = 2.0
    ref, dist = scenario_signals(cfg)
    direct_ref, direct_dist = ReferenceSignal(cfg["scenario"]["reference_deg"]), disturbance(cfg)
    for t in (0.0, 0.001, 0.0015, 1.234, 2.0, 2.5, 0.00123):
        np.testing.assert_allclose(dist(t), direct_dist(t), rtol=1e-14, atol=1e-15)
        for a, b in zip(
            (ref(t).euler_rad, ref(t).euler_rates_rad_s, ref(t).euler_accel_rad_s2),
            (direct_ref(t).euler_rad, direct_ref(t).euler_rates_rad_s, direct_ref(t).euler_accel_rad_s2),
            strict=True,
        ):
            np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-15)


def test_reference_at_a_float_equals_its_expressions_and_names_a_domain_error():
    """The reference at a float time runs each expression's scalar function: the values of the expressions
    themselves, to the bit, and a domain error is the expression's ExpressionError, naming its text."""
    from funnelpilot.expressions import ExpressionError, parse_expression
    from funnelpilot.scenario import ReferenceSignal

    texts = ["10*sin(0.5*t) + sqrt(t)", "8*cos(0.4*t)**3 - 8", "20*sin(0.2*t)/(1 + t)"]
    ref = ReferenceSignal(texts)
    exprs = [parse_expression(x) for x in texts]
    for t in (0.25, 1.234, 7.5):
        r = ref(t)
        levels = (exprs, [e.derivative() for e in exprs], [e.derivative().derivative() for e in exprs])
        for got, level in zip((r.euler_rad, r.euler_rates_rad_s, r.euler_accel_rad_s2), levels, strict=True):
            assert got.tolist() == [e(t) * (np.pi / 180) for e in level]
        on_array = ref(np.array([t]))
        assert np.allclose(on_array.euler_rad[:, 0], r.euler_rad, rtol=1e-14, atol=0)
    with pytest.raises(
        ExpressionError,
        match=r"^scenario\.reference_deg\[0\]: cannot evaluate '10\*sin\(0\.5\*t\) \+ sqrt\(t\)' at t=-1\.0",
    ):
        ref(-1.0)  # sqrt of a negative time: the config key, the text and the time


@pytest.mark.parametrize("ratio", [0.5, 2.0])
def test_a_wrong_rate_loop_time_constant_scales_the_usde_rate(ratio):
    """docs/derivation.md, section 6: with a real first-order rate loop of time constant T and the nominal T_r in
    (M1), Delta = K u with K = T_r/T - 1 (at level attitude, Gamma = I), and the estimation error decays as
    exp(-(T_r/T) t/k) instead of exp(-t/k). Simulated with the real USDE and the real (M1)/(M2)."""
    from funnelpilot.control.rate_mapping import body_rate_setpoint
    from funnelpilot.control.usde import USDE

    k, t_r, dt = 0.02, 0.07, 1e-4
    t_true = t_r / ratio
    v = np.array([0.0, 0.0, 2.0])  # the rest of (24): constant, so v_dot = 0 and Delta_ext = 0 (yaw axis only)
    level = np.zeros(3)
    omega = np.zeros(3)
    usde = USDE(k)
    usde.reset(0.0, omega.copy())
    errors, times = [], []
    for i in range(int(6 * k / ratio / dt)):
        t = i * dt
        delta_hat = usde.update(t, omega.copy())
        u = v - delta_hat
        omega_sp, u_applied = body_rate_setpoint(level, omega, u, t_r, 100.0)
        omega_next = omega_sp + (omega - omega_sp) * np.exp(-dt / t_true)  # the real loop, exact over dt
        delta = (omega_next - omega) / dt - u_applied  # Delta := Omega2_dot - u_applied (Gamma = I)
        usde.hold_input(u_applied)
        errors.append(delta[2] - delta_hat[2])
        times.append(t)
        omega = omega_next
    errors, times = np.abs(np.array(errors)), np.array(times)
    window = (times > 0.5 * k / ratio) & (times < 4 * k / ratio)
    rate = -np.polyfit(times[window], np.log(errors[window]), 1)[0]
    assert rate == pytest.approx(ratio / k, rel=0.03)  # T_r/(k T), not 1/k
    u_final = v[2] - delta_hat[2]
    assert u_final == pytest.approx(v[2] / ratio, rel=0.02)  # u -> v/(1 + K): the loop's gain error compensated
