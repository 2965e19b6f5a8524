"""The mock's autopilots flying the jsbsim-f450 plant: a whole flight from the ground, doublets on both frames, the
log's true Delta, and both flavours over real UDP in lockstep. Short flights (JSBSim itself, no mock of it)."""

from __future__ import annotations

import copy
import csv
import math

import numpy as np
import pytest

pytest.importorskip("jsbsim", reason="the jsbsim-f450 plant needs the 'plant' extra: pip install -e '.[plant]'")

from funnelpilot.config import load_config, validate  # noqa: E402
from sitl_mock.plants.jsbsim_f450 import JsbsimF450  # noqa: E402
from sitl_mock.settings import ARDUPILOT, PX4, MockSettings, settings_from_config  # noqa: E402
from sitl_mock.vehicle import MockVehicle  # noqa: E402

from .test_mock import RATES_ONLY  # noqa: E402

OFFBOARD = {PX4: 6 << 16, ARDUPILOT: 4}  # OFFBOARD, GUIDED
F450_INERTIA = [0.019, 0.019, 0.0252]
G = 9.80665


@pytest.fixture(scope="module")
def hover() -> float:
    return JsbsimF450(MockSettings(start="air")).hover_command()


def config(**scenario):
    cfg = copy.deepcopy(load_config(None))
    cfg["scenario"].update(scenario)
    return validate(cfg, "demo")


def vehicle(cfg, flavor: str, **overrides) -> MockVehicle:
    return MockVehicle(settings_from_config(cfg, flavor, plant="jsbsim-f450", **overrides))


def offboard(v: MockVehicle, rates_of_t, thrust: float, seconds: float) -> list:
    """Fly body-rate setpoints ``rates_of_t(t)`` at ``thrust`` in the flavour's offboard mode; the records."""
    records = []
    for k in range(round(seconds / v.dt_s)):
        v.set_attitude_target(RATES_ONLY, (1.0, 0.0, 0.0, 0.0), np.array(rates_of_t(v.t_s)), thrust)
        if k == 1:
            assert v.set_custom_mode(OFFBOARD[v.flavor]) == 0 and v.in_offboard
        records.append(v.step())
    return records


#: Lift-off after arming on the ground at 1 s with thrust 0.5 in the offboard mode: PX4 flies the thrust at once
#: (its motors' and rotors' spin-up only); ArduPilot's motors wait ARMING_DELAY_SEC (2 s), spool up to
#: THROTTLE_UNLIMITED (MOT_SPOOL_TIME 0.5 s) and raise the throttle ceiling (docs/mock.md)
LIFT_OFF_S = {PX4: (1.05, 1.6), ARDUPILOT: (3.5, 4.4)}


@pytest.mark.parametrize("flavor", [PX4, ARDUPILOT])
def test_a_flight_from_the_ground_lifts_off_falls_when_disarmed_and_rests_again(flavor):
    """Resting disarmed on the ground at home; armed, the offboard mode's thrust 0.5 (above the F450's 0.416) spins
    the motors up from rest (no spin-up at arming on the ground) until it lifts off; disarmed in the air (forced:
    both refuse a disarm while flying) it falls, and it comes to rest on the ground again."""
    v = vehicle(config(disturbance=None), flavor)
    assert not v.armed and v.translation.on_ground and v.translation.position_ned_m == (0.0, 0.0, 0.0)
    for _ in range(250):
        v.step()
    assert v.translation.on_ground and np.abs(v.translation.position_ned_m).max() < 1e-6
    assert v.arm_disarm(1.0) == 0 and v.plant.motors == (0.0,) * 4  # the plant refused the spin-up
    low, high = LIFT_OFF_S[flavor]
    lift_off = None
    for k in range(round((high + 0.4 - v.t_s) / v.dt_s)):
        v.set_attitude_target(RATES_ONLY, (1.0, 0.0, 0.0, 0.0), np.zeros(3), 0.5)
        if k == 1:
            assert v.set_custom_mode(OFFBOARD[flavor]) == 0 and v.in_offboard
        v.step()
        lift_off = lift_off or (None if v.translation.on_ground else v.t_s)
    assert lift_off is not None and low < lift_off < high, lift_off
    assert v.translation.position_ned_m[2] < -0.5 and v.translation.velocity_ned_m_s[2] < -1.0
    assert v.arm_disarm(0.0) != 0 and v.armed  # not while flying
    assert v.arm_disarm(0.0, 21196.0) == 0 and not v.armed
    falling = []
    for _ in range(1500):
        v.step()
        falling.append(v.translation)
    assert max(tr.accel_ned_m_s2[2] for tr in falling[50:150]) == pytest.approx(G, abs=0.2)  # the rotors ran down
    touch_down = next(i for i, tr in enumerate(falling) if tr.on_ground)
    assert falling[touch_down].velocity_ned_m_s[2] > 2.0  # a fall, not a landing
    assert falling[-1].on_ground and np.abs(falling[-1].velocity_ned_m_s).max() < 0.01  # at rest again


@pytest.mark.parametrize("frame", ["x", "+"])
@pytest.mark.parametrize("flavor", [PX4, ARDUPILOT])
def test_the_flavours_fly_rate_doublets_on_both_frames(hover, flavor, frame):
    """Armed at boot in the air (the motors spun up at once), each axis in turn +0.6 rad/s for 0.3 s then -0.6: the
    body follows with the sign asked, the other axes stay small (the motor order is the flavours' allocation's)."""
    v = vehicle(config(disturbance=None), flavor, armed_at_boot=True, frame=frame, hover_thrust=hover)
    assert not v.translation.on_ground and v.translation.position_ned_m[2] == pytest.approx(-10.0, abs=1e-6)
    offboard(v, lambda t: (0.0, 0.0, 0.0), hover, 0.2)
    for axis in range(3):
        start = v.t_s

        def rates(t, axis=axis, start=start):
            r = [0.0, 0.0, 0.0]
            r[axis] = 0.6 if t - start < 0.3 else (-0.6 if t - start < 0.6 else 0.0)
            return r

        records = offboard(v, rates, hover, 0.6)
        w = np.array([r.body_rates_rad_s for r in records])
        up, down = w[round(0.3 / v.dt_s) - 1], w[-1]
        # (ArduPilot slews a yaw rate at ATC_ACCEL_Y_MAX, 4.7 rad/s^2: -0.6 takes it 0.25 s of the 0.3 s)
        assert up[axis] > 0.3 and down[axis] < -0.15, (axis, up, down)
        assert np.abs(np.delete(w, axis, axis=1)).max() < 0.15, (axis, np.abs(w).max(axis=0))
        offboard(v, lambda t: (0.0, 0.0, 0.0), hover, 0.3)


@pytest.mark.parametrize("flavor", [PX4, ARDUPILOT])
def test_the_logs_true_delta_is_what_the_nominal_model_leaves_unexplained(hover, flavor):
    """With the config's nominal inertia the F450's: no disturbance, a hover has Delta = 0; a torque d makes
    Delta = Gamma J^-1 d (the rotors' torque is F); and in a manoeuvre Delta matches the logged rates' finite
    differences minus u."""
    runs = {}
    for name, disturbance in (("none", None), ("torque", ["0.02", "-0.01", "0.005"])):
        cfg = copy.deepcopy(config(disturbance=disturbance))
        cfg["plant"].update(inertia=F450_INERTIA, inertia_uncertainty=[0.0, 0.0, 0.0])
        v = vehicle(validate(cfg, "demo"), flavor, armed_at_boot=True, hover_thrust=hover)
        runs[name] = v.with_truth_many(offboard(v, lambda t: (0.0, 0.0, 0.0), hover, 1.0))[25:]
    quiet = np.array([r.delta_rad_s2 for r in runs["none"]])
    pushed = np.array([r.delta_rad_s2 for r in runs["torque"]])
    expected = np.array((0.02, -0.01, 0.005)) / np.array(F450_INERTIA)
    assert np.abs(quiet).max() < 1e-3 * np.abs(expected).min()
    assert pushed.mean(axis=0) == pytest.approx(expected, rel=0.03)
    applied = np.array([r.disturbance_nm for r in runs["torque"]])
    assert applied == pytest.approx(np.tile((0.02, -0.01, 0.005), (225, 1)))


def test_the_true_delta_agrees_with_the_rates_flown(hover):
    """In a manoeuvre with a varying disturbance: (Gamma omega(t + dt) - Gamma omega(t)) / dt - u(t) against the
    mean of the logged Delta at t and t + dt."""
    from funnelpilot.vehicle.kinematics import body_to_euler_rates

    v = vehicle(config(disturbance=["0.02*sin(3*t)", "0.01*cos(2*t)", "0"]), PX4, armed_at_boot=True)
    records = v.with_truth_many(offboard(v, lambda t: (0.4 * math.sin(4 * t), -0.4 * math.sin(4 * t), 0.0), hover, 2))
    records = records[50:]
    euler = np.array([r.euler_rad for r in records]).T
    rates = np.array([r.body_rates_rad_s for r in records]).T
    torque = np.array([r.torque_nm for r in records]).T
    u = body_to_euler_rates(euler, torque / np.array(v.settings.inertia)[:, None])
    flown = np.diff(body_to_euler_rates(euler, rates), axis=1) / v.dt_s - u[:, :-1]
    delta = np.array([r.delta_rad_s2 for r in records]).T
    mid = 0.5 * (delta[:, :-1] + delta[:, 1:])
    error = np.sqrt(np.mean((flown - mid) ** 2, axis=1))
    scale = np.sqrt(np.mean(mid**2, axis=1))
    assert np.all(error[:2] < 0.05 * scale[:2]), (error, scale)


@pytest.mark.parametrize("flavor", [PX4, ARDUPILOT])
def test_both_flavours_fly_the_jsbsim_plant_over_udp_in_lockstep(mock, flavor, tmp_path):
    log = tmp_path / "flown.csv"
    m = mock(flavor, "--plant", "jsbsim-f450", "--armed", "--log", str(log))
    for msg_id in (30, 83):
        assert m.command(511, msg_id, 4000).result == 0
    m.setpoint(thrust=0.42)
    assert m.command(176, 1, OFFBOARD[flavor] >> 16 if flavor == PX4 else OFFBOARD[flavor]).result == 0
    seen = m.fly(500, (0.4, 0.0, 0.0), thrust=0.42)  # 2 s of sim time
    assert set(np.diff([a.time_boot_ms for a in seen[20:]])) == {4}  # one physics step per setpoint
    assert seen[-1].rollspeed == pytest.approx(0.4, abs=0.1) and seen[-1].roll > 0.3
    out = m.close()
    assert m.proc.returncode == 0 and "errors=0" in out
    with open(log, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) >= 500
    delta = np.array([[float(r[f"delta_{a}_rad_s2"]) for a in ("roll", "pitch", "yaw")] for r in rows])
    d = np.array([[float(r[f"d_{a}_nm"]) for a in "xyz"] for r in rows])
    assert np.isfinite(delta).all() and np.isfinite(d).all() and np.abs(d[:, 1]).max() > 0.05  # the demo's d_y


def test_arming_while_the_step_is_computed_ahead_acts_from_the_step_after(hover):
    """JSBSim's step cannot be undone: prepared while the mock waits (disarmed: the ESCs at 0), it is the step
    flown even when an arming comes before it; the motors spin up from the next step on."""
    cfg = config(disturbance=None)
    v, w = (vehicle(cfg, PX4, start="air", hover_thrust=hover) for _ in range(2))
    v.prepare_step()
    for x in (v, w):
        assert x.arm_disarm(1.0) == 0
    v.step(), w.step()
    assert v.translation.velocity_ned_m_s[2] == pytest.approx(G * v.dt_s, rel=0.01)  # it fell for that step
    assert abs(w.translation.velocity_ned_m_s[2]) < 1e-4
    v.step(), w.step()
    # both at hover (v's POSCTL height controller already answering the step it fell)
    assert v.plant.motors == pytest.approx((hover,) * 4, abs=0.02)
    assert w.plant.motors == pytest.approx((hover,) * 4, abs=0.02)
