"""The client's vertical channel (mavlink/height.py): the thrust of each command, the client's take-off from the
ground and the figures of flight.vertical, on a point mass with a ground (docs/derivation.md section 8)."""

from __future__ import annotations

import math

import pytest

from funnelpilot.control.vertical import G_M_S2
from funnelpilot.mavlink.height import HeightChannel, VerticalSettings


def fly(
    channel: HeightChannel,
    *,
    hover_true: float,
    seconds: float,
    h0: float = 0.0,
    takeoff: bool = False,
    a_d=lambda t: 0.0,
    vz_bias_m_s: float = 0.0,
    attitude_hz: float = 250.0,
    position_hz: float = 50.0,
    motor_tau_s: float = 0.03,
):
    """A point mass on a ground at h = 0 (held there while the thrust is below the weight), the channel asked for
    the thrust at ``attitude_hz`` and fed the height at ``position_hz`` (its climb rate ``vz_bias_m_s`` off, as an
    estimator's may be). Returns the (t, h, thrust) trace."""
    dt = 0.001
    h, v, thrust, command = h0, 0.0, 0.0, 0.0
    every_att, every_pos = round(1 / (attitude_hz * dt)), round(1 / (position_hz * dt))
    channel.on_height(0.0, h, v)
    if takeoff:
        channel.start_takeoff(0.0)
    else:
        assert channel.engage(0.0)
    trace = []
    for i in range(1, round(seconds / dt)):
        t = i * dt
        if i % every_pos == 0:
            channel.on_height(t, h, v + vz_bias_m_s)
        if i % every_att == 0:
            command = channel.thrust(t, 1.0, 1.0, neutral=0.5)
            trace.append((t, h, command))
        thrust += min(dt / motor_tau_s, 1.0) * (command - thrust)
        accel = G_M_S2 * thrust / hover_true - G_M_S2 + a_d(t)  # (V1)
        v += dt * accel
        h += dt * v
        if h <= 0.0 and v < 0.0:  # the ground holds it
            h, v = 0.0, 0.0
    return trace


@pytest.mark.parametrize("guess_ratio", [0.7, 1.3])
def test_the_client_takes_off_from_the_ground_and_holds_the_height_with_the_hover_thrust_30_percent_off(guess_ratio):
    settings = VerticalSettings(takeoff_m=5.0)
    channel = HeightChannel(settings, hover_guess=0.42 * guess_ratio, compensate_tilt=True)
    trace = fly(channel, hover_true=0.42, seconds=20.0, takeoff=True)
    assert channel.phase == "flying"
    climbed = channel.climbed_at
    assert climbed is not None and climbed < 12.0
    figures = channel.figures()
    assert figures["height_rms_m"] < 0.05
    assert figures["height_max_error_m"] < settings.gamma_m
    assert figures["hover_thrust_estimate"] == pytest.approx(0.42, rel=0.02)
    assert figures["restarts"] == 0
    assert trace[-1][1] == pytest.approx(5.0, abs=0.05)
    # never far above the take-off height, never back on the ground once off it
    liftoff = next(i for i, (_, h, _) in enumerate(trace) if h > 0.15)
    assert max(h for _, h, _ in trace) < 5.0 + settings.alpha_m
    assert min(h for _, h, _ in trace[liftoff + 50 :]) > 0.05
    assert figures["thrust_min"] >= 0.08 and figures["thrust_max"] <= 0.92


def test_on_the_ground_the_ramp_does_not_wind_up_an_estimate():
    """Held by the ground, the thrust only ramps (no law integrates against the ground) until the weight is lifted:
    the first thrust that lifts is within a ramp step of the true hover thrust."""
    channel = HeightChannel(VerticalSettings(takeoff_m=3.0), hover_guess=0.3, compensate_tilt=True)
    trace = fly(channel, hover_true=0.5, seconds=3.0, takeoff=True)
    on_ground = [thrust for _, h, thrust in trace if h == 0.0]
    assert on_ground == sorted(on_ground)  # a ramp, nothing else
    assert max(on_ground) < 0.5 + 0.1
    assert not math.isnan(channel.hover_estimate())


def test_hold_at_engagement_in_the_air_rejects_a_downdraft():
    channel = HeightChannel(VerticalSettings(), hover_guess=0.35, compensate_tilt=True)
    fly(channel, hover_true=0.45, seconds=15.0, h0=10.0, a_d=lambda t: -1.5 if 8.0 <= t < 10.0 else 0.0)
    figures = channel.figures(after_s=5.0)
    assert figures["height_max_error_m"] < 0.2
    assert figures["hover_thrust_estimate"] == pytest.approx(0.45, rel=0.03)


@pytest.mark.parametrize("bias", [0.0, 0.2, -0.25])
def test_a_climb_rate_biased_against_the_heights_own_derivative_does_not_move_the_height_held(bias):
    """PX4 1.17 SITL's EKF2 reported +0.15-0.29 m/s of climb while its height fell: the channel learns the bias
    against the height's derivative (complementary filter, CLIMB_BIAS_TAU_S) and the law holds the height as with
    an exact climb rate (without it, it settled about bias / k_theta low)."""
    channel = HeightChannel(VerticalSettings(), hover_guess=0.5, compensate_tilt=True)
    fly(channel, hover_true=0.42, seconds=15.0, h0=5.0, vz_bias_m_s=bias)
    assert channel.climb_bias_m_s == pytest.approx(bias, abs=0.01)
    figures = channel.figures(after_s=8.0)
    assert figures["climb_rate_bias_m_s"] == channel.climb_bias_m_s
    assert figures["height_max_error_m"] < 0.03, figures


def test_a_reference_expression_and_a_climb_rate_are_followed_from_the_engagement_height():
    reference = VerticalSettings(mode="reference", height_m="2*sin(0.3*t)")
    channel = HeightChannel(reference, hover_guess=0.5, compensate_tilt=True)
    trace = fly(channel, hover_true=0.45, seconds=12.0, h0=10.0)
    t, h, _ = trace[-1]
    assert h == pytest.approx(10.0 + 2 * math.sin(0.3 * t), abs=0.05)
    climb = VerticalSettings(mode="climb-rate", climb_rate_m_s="0.5")
    channel = HeightChannel(climb, hover_guess=0.5, compensate_tilt=True)
    trace = fly(channel, hover_true=0.45, seconds=10.0, h0=10.0)
    t, h, _ = trace[-1]
    assert h == pytest.approx(10.0 + 0.5 * t, abs=0.1)


def test_fixed_thrust_sends_the_neutral_thrust_and_never_runs_the_law():
    channel = HeightChannel(VerticalSettings(mode="fixed-thrust"), hover_guess=0.5, compensate_tilt=True)
    channel.on_height(0.0, 10.0, 0.0)
    assert not channel.engage(0.0)
    assert channel.thrust(0.1, 1.0, 1.0, neutral=0.47) == 0.47
    assert math.isnan(channel.figures()["height_rms_m"])


def test_no_height_sample_no_engagement_and_a_stopped_channel_holds_the_law():
    channel = HeightChannel(VerticalSettings(), hover_guess=0.5, compensate_tilt=True)
    assert not channel.engage(0.0)
    channel.on_height(0.0, 10.0, 0.0)
    assert channel.engage(0.0)
    channel.stop()
    assert not channel.law.running and channel.thrust(0.1, 1.0, 1.0, neutral=0.33) == 0.33


def test_the_tilt_is_left_to_the_autopilot_where_it_compensates_itself():
    for compensate, expected in ((True, 0.5 / 0.8), (False, 0.5)):
        channel = HeightChannel(VerticalSettings(), hover_guess=0.5, compensate_tilt=compensate)
        channel.on_height(0.0, 10.0, 0.0)
        channel.engage(0.0)
        channel.on_height(0.02, 10.0, 0.0)
        assert channel.thrust(0.02, 0.8, 1.0, neutral=0.5) == pytest.approx(expected)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"mode": "reference"}, "vertical.height_m: missing"),
        ({"mode": "up"}, "vertical.mode must be one of"),
        ({"thrust_limits": (0.5, 0.2)}, "vertical.thrust_limits"),
        ({"takeoff_by": "pilot"}, "vertical.takeoff_by"),
        ({"k_omega": -1.0}, "k_omega"),
        ({"phase_rate_m_s": 0.0}, "vertical.phase_rate_m_s"),
    ],
)
def test_bad_settings_name_their_key(kwargs, message):
    with pytest.raises(ValueError, match=message):
        VerticalSettings(**kwargs)


def test_settings_from_the_config_read_every_key():
    from funnelpilot.config import validate

    config = validate(
        {
            "scenario": {"duration_s": 1, "reference_deg": [0, 0, 0]},
            "plant": {"inertia": [1, 1, 1]},
            "vertical": {"mode": "reference", "height_m": "t", "usde": {"k": 0.2}, "funnel": {"l": 0.8},
                         "gains": {"k_omega": 4.0}, "thrust_limits": [0.1, 0.8], "takeoff_m": 7, "land": True},
        }
    )  # fmt: skip
    s = VerticalSettings.from_config(config)
    assert (s.mode, s.height_m, s.k_s, s.l_per_s, s.k_omega, s.thrust_limits, s.takeoff_m, s.land) == (
        "reference", "t", 0.2, 0.8, 4.0, (0.1, 0.8), 7.0, True
    )  # fmt: skip
    assert VerticalSettings.from_config(config, takeoff_m=3.0).takeoff_m == 3.0


@pytest.mark.parametrize(("start", "end"), [(0.0, 10.0), (3.0, 3.4), (8.0, 1.0)])
def test_the_climb_profile_is_continuous_and_its_derivatives_are_its_own(start, end):
    from funnelpilot.mavlink.height import climb_profile

    dt = 1e-3
    samples = [climb_profile(i * dt, start, end, 0.7, 0.5) for i in range(40000)]
    assert samples[0].height_m == start and samples[-1] == (end, 0.0, 0.0)
    for a, b in zip(samples, samples[1:]):
        assert abs(b.height_m - a.height_m) <= 0.7 * dt + 1e-12
        assert b.height_m - a.height_m == pytest.approx(0.5 * (a.rate_m_s + b.rate_m_s) * dt, abs=1e-6)
        assert abs(b.rate_m_s - a.rate_m_s) <= 0.5 * dt + 1e-9
    assert max(abs(s.rate_m_s) for s in samples) <= 0.7
