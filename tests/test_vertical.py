"""The height law (control/vertical.py): the paper's USDE and funnel on h_dot = v, v_dot = u_z + Delta_z, flown on a
point mass whose hover thrust the law does not know (docs/derivation.md section 8)."""

from __future__ import annotations

import math

import pytest

from funnelpilot.control.vertical import (
    G_M_S2,
    HeightLaw,
    HeightReference,
    hover_thrust_estimate,
    thrust_setpoint,
)

#: The height law's demo settings (configs/demo.yaml's ``vertical``).
SETTINGS = dict(k_s=0.1, alpha_m=1.5, l_per_s=0.5, gamma_m=0.2, k_theta=1.0, k_omega=3.0)


def fly_point_mass(
    *,
    hover_true: float,
    hover_guess: float,
    h0_m: float = 0.0,
    reference=lambda t: HeightReference(1.0),
    a_d=lambda t: 0.0,
    tilt_rad: float = 0.0,
    motor_tau_s: float = 0.05,
    duration_s: float = 20.0,
    rate_hz: float = 50.0,
    limits: tuple[float, float] = (0.05, 0.95),
):
    """(V1) integrated at 1 kHz, the law sampled at ``rate_hz`` with the thrust held between samples and lagged by
    the motors (first order, ``motor_tau_s``). Returns the samples (t, e, theta_b, thrust, hover estimate)."""
    law = HeightLaw(**SETTINGS)
    dt = 0.001
    every = round(1.0 / (rate_hz * dt))
    h, v, thrust_cmd, thrust = h0_m, 0.0, hover_true, hover_true
    c = math.cos(tilt_rad)
    law.reset(0.0, h, v, reference(0.0))
    rows = []
    for i in range(round(duration_s / dt)):
        t = i * dt
        if i % every == 0:
            u = law.step(t, h, v, reference(t))
            thrust_cmd, u_applied = thrust_setpoint(u, c, hover_guess, True, limits)
            law.hold_input(u_applied)
            rows.append(
                (t, law.status["e_m"], law.status["theta_b_m"], thrust_cmd,
                 hover_thrust_estimate(hover_guess, law.status["delta_hat_m_s2"], u_applied))
            )  # fmt: skip
        thrust += min(dt / motor_tau_s, 1.0) * (thrust_cmd - thrust)
        v += dt * (G_M_S2 * thrust / hover_true * c - G_M_S2 + a_d(t))  # (V1)
        h += dt * v
    return law, rows


@pytest.mark.parametrize("guess_ratio", [0.7, 1.0, 1.3])
def test_height_held_within_its_funnel_with_the_hover_thrust_30_percent_off(guess_ratio):
    law, rows = fly_point_mass(hover_true=0.4, hover_guess=0.4 * guess_ratio)
    assert law.restarts == 0
    assert all(abs(e) < theta_b for _, e, theta_b, _, _ in rows)
    late = [r for r in rows if r[0] >= 10.0]
    assert max(abs(r[1]) for r in late) < SETTINGS["gamma_m"]
    rms = math.sqrt(sum(r[1] ** 2 for r in late) / len(late))
    assert rms < 0.05
    # The estimated hover thrust converges to the true one, whatever the guess (V3)
    assert late[-1][4] == pytest.approx(0.4, rel=0.02)
    assert late[-1][3] == pytest.approx(0.4, rel=0.02)


def test_without_the_estimator_a_wrong_hover_guess_leaves_an_offset():
    """The figure the USDE is there for: the same law with k large (Delta_hat lags by a minute: no estimate) and a
    guess 30 % low sits below its reference; the USDE's law does not."""
    slow = dict(SETTINGS, k_s=60.0)
    law = HeightLaw(**slow)
    h, v, thrust = 0.0, 0.0, 0.4
    law.reset(0.0, h, v, HeightReference(1.0))
    for i in range(10000):
        t = i * 0.002
        u = law.step(t, h, v, HeightReference(1.0))
        thrust, u_applied = thrust_setpoint(u, 1.0, 0.28, True, (0.05, 0.95))
        law.hold_input(u_applied)
        v += 0.002 * (G_M_S2 * thrust / 0.4 - G_M_S2)
        h += 0.002 * v
    offset_without = abs(law.status["e_m"])
    _, rows = fly_point_mass(hover_true=0.4, hover_guess=0.28)
    assert offset_without > 10 * abs(rows[-1][1])


def test_a_gust_is_rejected_inside_the_funnel():
    """A 2 m/s^2 downdraft from t = 12 s to 14 s (a_d of V1)."""
    law, rows = fly_point_mass(hover_true=0.45, hover_guess=0.5, a_d=lambda t: -2.0 if 12.0 <= t < 14.0 else 0.0)
    assert law.restarts == 0
    assert all(abs(e) < theta_b for _, e, theta_b, _, _ in rows)
    assert max(abs(r[1]) for r in rows if r[0] >= 12.0) < SETTINGS["gamma_m"]


def test_a_reference_ramp_is_tracked():
    ramp = lambda t: HeightReference(1.0 + 0.5 * t, 0.5)  # noqa: E731
    law, rows = fly_point_mass(hover_true=0.4, hover_guess=0.52, reference=ramp)
    assert law.restarts == 0
    assert max(abs(r[1]) for r in rows if r[0] >= 10.0) < SETTINGS["gamma_m"]


def test_the_tilt_is_compensated_as_the_model_says():
    """At 25 deg of tilt the thrust is divided by its cosine; the height is held as level."""
    _, rows = fly_point_mass(hover_true=0.4, hover_guess=0.4, tilt_rad=math.radians(25.0))
    assert max(abs(r[1]) for r in rows if r[0] >= 10.0) < 0.05
    assert rows[-1][3] == pytest.approx(0.4 / math.cos(math.radians(25.0)), rel=0.02)


def test_an_error_outside_the_funnel_widens_it_at_the_start():
    law = HeightLaw(**SETTINGS)
    law.reset(0.0, 0.0, 0.0, HeightReference(5.0))
    assert law.widened_at_start
    law.step(0.0, 0.0, 0.0, HeightReference(5.0))
    assert abs(law.status["e_m"]) < law.status["theta_b_m"]


def test_thrust_setpoint_inverts_the_model_and_reports_what_a_clip_realises():
    thrust, u = thrust_setpoint(1.0, 1.0, 0.5, True, (0.1, 0.9))
    assert thrust == pytest.approx(0.5 * (G_M_S2 + 1.0) / G_M_S2) and u == 1.0  # (V2)
    thrust, u = thrust_setpoint(20.0, 1.0, 0.5, True, (0.1, 0.9))
    assert thrust == 0.9
    assert u == pytest.approx(0.9 / 0.5 * G_M_S2 - G_M_S2)  # (V1) with tau_h = tau_0
    thrust, u = thrust_setpoint(-20.0, 1.0, 0.5, True, (0.1, 0.9))
    assert thrust == 0.1 and u == pytest.approx(0.1 / 0.5 * G_M_S2 - G_M_S2)
    # Tilted beyond the floor: the thrust is divided by the floor, the u it realises is the true cosine's
    thrust, u = thrust_setpoint(0.0, 0.3, 0.5, True, (0.0, 1.0))
    assert thrust == pytest.approx(1.0)
    assert u == pytest.approx(1.0 / 0.5 * G_M_S2 * 0.3 - G_M_S2)
    # The autopilot compensates (ArduPilot's angle boost): not divided here
    thrust, u = thrust_setpoint(0.0, 0.8, 0.5, False, (0.0, 1.0))
    assert thrust == 0.5 and u == 0.0


def test_hover_thrust_estimate_is_the_model_inverted():
    """With a_d = 0, Delta_z = (tau_0/tau_h - 1)(g + u_z) of (V3) gives tau_h back."""
    for tau_h, tau_0, u in ((0.4, 0.52, 0.0), (0.6, 0.42, 1.5), (0.5, 0.5, -2.0)):
        delta = (tau_0 / tau_h - 1.0) * (G_M_S2 + u)
        assert hover_thrust_estimate(tau_0, delta, u) == pytest.approx(tau_h)
    assert math.isnan(hover_thrust_estimate(0.5, -2 * G_M_S2, 0.0))


@pytest.mark.parametrize(
    ("key", "value", "name"),
    [("k_theta", 0.0, "k_theta"), ("k_omega", math.nan, "k_omega"), ("cross_weight_m_s2", -1.0, "cross_term_m_s2")],
)
def test_bad_settings_are_named(key, value, name):
    with pytest.raises(ValueError, match=name):
        HeightLaw(**dict(SETTINGS, **{key: value}))


def test_step_before_reset_and_after_stop_is_refused():
    law = HeightLaw(**SETTINGS)
    with pytest.raises(RuntimeError, match="before reset"):
        law.step(0.0, 0.0, 0.0, HeightReference(1.0))
    law.reset(0.0, 0.0, 0.0, HeightReference(1.0))
    assert law.running
    law.stop()
    assert not law.running
    with pytest.raises(RuntimeError, match="before reset"):
        law.step(0.1, 0.0, 0.0, HeightReference(1.0))


def _config(vertical: dict) -> dict:
    return {"scenario": {"duration_s": 1, "reference_deg": [0, 0, 0]}, "plant": {"inertia": [1, 1, 1]},
            "vertical": vertical}  # fmt: skip


@pytest.mark.parametrize(
    ("vertical", "message"),
    [
        ({"mode": "reference"}, "vertical.height_m: missing: vertical.mode reference needs it"),
        ({"mode": "climb-rate"}, "vertical.climb_rate_m_s: missing"),
        ({"mode": "level"}, "vertical.mode: must be one of hold, reference, climb-rate, fixed-thrust"),
        ({"height_m": "10 + sin(t"}, "vertical.height_m: invalid syntax"),
        ({"thrust_limits": [0.9, 0.1]}, r"vertical.thrust_limits: needs min < max"),
        ({"thrust_limits": [0.1, 1.2]}, r"vertical.thrust_limits\[1\]: must be <= 1"),
        ({"funnel": {"alpha_m": 0.1, "gamma_m": 0.3}}, "vertical.funnel.alpha_m: must be >= vertical.funnel.gamma_m"),
        ({"takeoff_m": -2}, "vertical.takeoff_m: must be > 0"),
        ({"usde": {"k": 0}}, "vertical.usde.k: must be > 0"),
        ({"gains": {"k_omega": "fast"}}, "vertical.gains.k_omega: expected a number"),
        ({"hover": 0.5}, "vertical.hover: unknown key"),
    ],
)
def test_the_vertical_section_names_what_it_refuses(vertical, message):
    from funnelpilot.config import ConfigError, validate

    with pytest.raises(ConfigError, match=message):
        validate(_config(vertical))


def test_the_vertical_section_defaults_and_constant_expressions():
    from funnelpilot.config import validate

    vertical = validate(_config({"mode": "reference", "height_m": 12}))["vertical"]
    assert vertical["height_m"] == "12.0"
    assert vertical["takeoff_m"] is None and vertical["land"] is False and vertical["takeoff_by"] == "auto"
    assert validate(_config({}))["vertical"]["mode"] == "hold"
