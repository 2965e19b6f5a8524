"""The jsbsim-f450 plant on its own (JSBSim itself, no mock of it): hover, the ground, falling, the disturbance torque,
wind, and the motor order of both frames. Short flights: each test is well under a second."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("jsbsim", reason="the jsbsim-f450 plant needs the 'plant' extra: pip install -e '.[plant]'")

from funnelpilot.expressions import parse_expression  # noqa: E402
from sitl_mock.airframe import FRAMES  # noqa: E402
from sitl_mock.plants.jsbsim_f450 import JsbsimF450  # noqa: E402
from sitl_mock.settings import MockSettings  # noqa: E402

DT = 0.004
G = 9.80665


@pytest.fixture(scope="module")
def hover() -> float:
    return JsbsimF450(MockSettings(start="air")).hover_command()


def fly(plant: JsbsimF450, command, seconds: float, t0: float = 0.0) -> list:
    """``command(t)`` -> four motor commands (None: disarmed) for ``seconds``; the translations after each step."""
    out = []
    for k in range(round(seconds / DT)):
        t = t0 + k * DT
        u = command(t)
        plant.rest(plant.state, t, DT) if u is None else plant.step(plant.state, u, t, DT)
        out.append(plant.translation)
    return out


def in_air(hover: float, **settings) -> JsbsimF450:
    plant = JsbsimF450(MockSettings(start="air", **settings))
    assert plant.spin_at(hover)
    return plant


def test_the_f450_is_what_jsbsim_ships(hover):
    plant = JsbsimF450(MockSettings())
    assert plant.mass_kg == pytest.approx(1.4, abs=1e-6)
    assert plant.inertia_kg_m2 == pytest.approx((0.019, 0.019, 0.0252), abs=1e-5)
    assert 0.40 < hover < 0.43  # the F450's hover command, measured (0.4159)


def test_hover_at_the_hover_command_holds_the_height(hover):
    plant = in_air(hover)
    assert plant.translation.position_ned_m[2] == pytest.approx(-10.0, abs=1e-6)
    track = fly(plant, lambda t: (hover,) * 4, 5.0)
    heights = np.array([-tr.position_ned_m[2] for tr in track])
    assert np.abs(heights - 10.0).max() < 0.005 and not any(tr.on_ground for tr in track)
    assert abs(track[-1].velocity_ned_m_s[2]) < 0.002 and np.abs(plant.state.euler_rad).max() < 1e-5


def test_the_ground_holds_a_disarmed_vehicle_still():
    plant = JsbsimF450(MockSettings())  # starts resting on the ground at home, where D = 0
    first = plant.translation
    assert first.on_ground and first.position_ned_m == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    attitude = plant.state.euler_rad.copy()
    track = fly(plant, lambda t: None, 3.0)
    assert all(tr.on_ground for tr in track)
    drift = max(np.abs(np.array(tr.position_ned_m)).max() for tr in track)
    assert drift < 1e-6, drift  # metres: held by the ground, not integrated through it
    assert np.abs(plant.state.euler_rad - attitude).max() < 1e-6 and plant.motors == (0.0,) * 4
    assert max(abs(plant.fdm[f"propulsion/engine[{i}]/propeller-rpm"]) for i in range(4)) < 1e-6  # stopped


def test_a_thrust_below_the_weight_does_not_lift_it_and_above_does(hover):
    plant = JsbsimF450(MockSettings())
    below = fly(plant, lambda t: (hover - 0.02,) * 4, 2.0)
    assert all(tr.on_ground for tr in below)
    assert min(tr.position_ned_m[2] for tr in below) > -0.003  # the legs' springs unload, nothing more
    above = fly(plant, lambda t: (hover + 0.03,) * 4, 2.0, t0=2.0)
    assert not above[-1].on_ground and above[-1].position_ned_m[2] < -0.3 and above[-1].velocity_ned_m_s[2] < -0.3


def test_arming_on_the_ground_is_refused_in_the_air_the_motors_spin_up_at_once(hover):
    ground = JsbsimF450(MockSettings())
    assert ground.spin_at(hover) is False and ground.motors == (0.0,) * 4
    air = JsbsimF450(MockSettings(start="air"))
    assert air.spin_at(hover) and air.motors == (hover,) * 4
    assert abs(air.translation.accel_ned_m_s2[2]) < 0.01  # the rotors hold it: no fall, no jump


def test_a_disarmed_vehicle_in_the_air_falls_at_g():
    plant = JsbsimF450(MockSettings(start="air"))
    track = fly(plant, lambda t: None, 0.5)
    assert not track[-1].on_ground
    fall = track[-1].position_ned_m[2] + 10.0
    assert fall == pytest.approx(0.5 * G * 0.5**2, rel=0.02)
    assert track[0].accel_ned_m_s2[2] == pytest.approx(G, abs=0.01)  # the frame's drag is small at first


def _disturbed(hover, exprs, kind="torque"):
    d = tuple(parse_expression(x, "scenario.disturbance") for x in exprs)
    plant = JsbsimF450(MockSettings(start="air", disturbance_kind=kind), lambda t: np.array([e(t) for e in d]))
    assert plant.spin_at(hover)
    return plant


def test_a_disturbance_torque_turns_the_body_with_the_sign_and_size_of_d_over_j(hover):
    plant = _disturbed(hover, ("0.02", "-0.01", "0.005"))
    fly(plant, lambda t: (hover,) * 4, 0.2)
    j = np.array(plant.inertia_kg_m2)
    expected = np.array((0.02, -0.01, 0.005)) / j * 0.2  # omega = d t / J, the rotors barely react in 0.2 s
    rates = plant.state.body_rates_rad_s
    assert np.all(np.sign(rates) == np.sign(expected)) and rates == pytest.approx(expected, rel=0.1)


def test_an_acceleration_disturbance_is_scaled_by_the_f450s_inertia(hover):
    plant = _disturbed(hover, ("1.0", "0", "0"), kind="acceleration")  # 1 rad/s^2 on roll
    fly(plant, lambda t: (hover,) * 4, 0.2)
    assert plant.state.body_rates_rad_s[0] == pytest.approx(0.2, rel=0.1)


def test_a_steady_wind_and_a_gust_carry_the_vehicle_downwind(hover):
    gust = tuple(parse_expression(x, "mock.gust_ned_m_s") for x in ("0", "3*sin(0.5*t)", "0"))
    plant = in_air(hover, wind_ned_m_s=(5.0, 0.0, 0.0), gust_ned_m_s=gust)
    track = fly(plant, lambda t: (hover,) * 4, 3.0)
    v_north, v_east, _ = track[-1].velocity_ned_m_s
    # the frame's drag 1/2 rho v^2 C_D S (0.24 N at 5 m/s) on 1.4 kg: about 0.15 m/s^2 at first
    assert 0.2 < v_north < 0.6 and 0.02 < v_east < v_north
    assert np.abs(plant.state.body_rates_rad_s).max() < 1e-6  # no aerodynamic moments in the F450


def test_turbulence_moves_it_and_is_the_same_for_the_same_seed(hover):
    runs, gusts = [], []
    for seed in (3, 3, 4):
        turbulence = {"turbulence_severity": 4, "turbulence_wind_20ft_m_s": 8.0, "seed": seed}
        plant = in_air(hover, wind_ned_m_s=(8.0, 0.0, 0.0), **turbulence)  # Dryden needs an airspeed
        track = fly(plant, lambda t: (hover,) * 4, 1.0)
        runs.append(np.array(track[-1].velocity_ned_m_s))
        gusts.append(max(abs(plant.fdm[f"atmosphere/turb-{a}-fps"]) * 0.3048 for a in ("north", "east", "down")))
    assert 0.3 < gusts[0] < 10.0  # [m/s] the Dryden gust at severity 4, 8 m/s at 20 ft
    assert np.abs(runs[0]).max() > 1e-4 and np.array_equal(runs[0], runs[1]) and not np.array_equal(runs[0], runs[2])


@pytest.mark.parametrize("frame", ["x", "+"])
@pytest.mark.parametrize("axis", [0, 1, 2], ids=["roll", "pitch", "yaw"])
def test_the_motor_order_is_the_autopilots_on_both_frames(hover, frame, axis):
    """A doublet on the frame's mix column (``airframe.FRAMES``, the flavours' allocation) turns the body on that axis
    only, positive first, then back."""
    column = FRAMES[frame][axis]
    plant = in_air(hover, frame=frame)
    amplitude = 0.04 if axis < 2 else 0.08
    rates = []
    for k in range(round(0.6 / DT)):
        t = k * DT
        c = amplitude if t < 0.2 else (-amplitude if t < 0.4 else 0.0)
        plant.step(plant.state, tuple(hover + c * m for m in column), t, DT)
        rates.append(plant.state.body_rates_rad_s.copy())
    rates = np.array(rates)
    peak = rates[:, axis].max()
    assert peak > math.radians(10.0) and rates[:, axis].argmax() < round(0.3 / DT)  # up while the column is +
    assert abs(rates[-1, axis]) < 0.2 * peak  # and back while it is -
    assert np.abs(np.delete(rates, axis, axis=1)).max() < 0.02 * peak  # that axis only


def test_a_step_computed_ahead_is_the_step(hover):
    """``prepare`` flies the next step while the mock waits for its client: ``step`` then takes it, the same to the
    bit as a step computed then; until it does, the state and the translation are those of now."""
    plants = [in_air(hover), in_air(hover)]
    for k in range(50):
        t, u = k * DT, (hover + 0.01 * math.sin(k), hover, hover, hover)
        before = plants[1].translation
        plants[1].prepare(t, DT, plants[1].state, u)
        assert plants[1].translation is before
        a, b = (p.step(p.state, u, t, DT) for p in plants)
        assert np.array_equal(a.state.euler_rad, b.state.euler_rad) and np.array_equal(a.torque_nm, b.torque_nm)
        assert plants[0].translation == plants[1].translation
