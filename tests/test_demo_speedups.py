"""What the demo's speed-ups must not change: the streams of the lazily made generators, the CRC shortcut, the
rate loop on non-finite samples, and the rate mapping on a NaN command."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from funnelpilot.config import load_config
from funnelpilot.control.rate_mapping import body_rate_setpoint, thrust_setpoint
from funnelpilot.types import VehicleState
from funnelpilot.vehicle.rate_loop import RateLoop
from sitl_mock.faults import FaultSettings, LinkFaults
from sitl_mock.settings import PX4, settings_from_config
from sitl_mock.vehicle import MockVehicle


def test_the_lazy_generators_draw_the_streams_of_the_seed():
    """The mock's generators are made at the first draw, from the same seed sequences as before."""
    v = MockVehicle(settings_from_config(load_config(None), PX4, loss_ratio=0.3, seed=5))
    noise, out, inn = (np.random.default_rng(s) for s in np.random.SeedSequence(5).spawn(3))
    assert [v.drop_outgoing() for _ in range(40)] == [bool(out.random() < 0.3) for _ in range(40)]
    assert [v.drop_incoming() for _ in range(40)] == [bool(inn.random() < 0.3) for _ in range(40)]
    faults = LinkFaults(FaultSettings(jitter_s=0.01, duplicate_ratio=0.5, seed=7))
    jitter, _, dup = (np.random.default_rng(s) for s in np.random.SeedSequence([7, 0xFA17]).spawn(3))
    for _ in range(20):
        out_ = faults.schedule(b"x", ("127.0.0.1", 1), 0.0)
        delay = float(jitter.random()) * 0.01
        assert out_[0][0] == pytest.approx(delay, abs=0.0)
        assert len(out_) == (2 if dup.random() < 0.5 else 1)


def test_the_crc_shortcut_is_pymavlinks_x25crc():
    """``mavframe.crc`` (fastcrc's function, as pymavlink's dialects call it) and its fallback without fastcrc
    (pymavlink's generator's x25crc) both give the dialect's x25crc."""
    from pymavlink.generator.mavcrc import x25crc

    from funnelpilot import mavframe

    rng = np.random.default_rng(0)
    for n in (0, 1, 9, 38, 280):
        body = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        for extra in (b"\x27", b"\xfe"):
            want = mavlink.x25crc(body + extra).crc
            assert mavframe.crc(body, extra) == want and x25crc(body + extra).crc == want


def test_the_rate_loop_keeps_its_integral_over_a_non_finite_sample():
    for ff, inf_out in ((0.0, math.nan), (0.1, 1.0)):  # FF 0 times an infinite setpoint is NaN, as in PX4's sum
        loop = RateLoop(ff=ff)
        for _ in range(5):
            loop.update(np.array([0.5, -0.5, 0.2]), np.zeros(3), 0.004)
        integral = loop.integral.copy()
        with np.errstate(invalid="ignore"):
            out = loop.update(np.array([np.nan, -0.5, np.inf]), np.zeros(3), 0.004)
        assert math.isnan(out[0]) and (out[2] == inf_out or math.isnan(inf_out) and math.isnan(out[2]))
        assert loop.integral[0] == integral[0] and loop.integral[2] == integral[2]  # not integrated
        assert loop.integral[1] != integral[1]


def test_the_rate_loop_prepared_ahead_gives_the_same_torques():
    """The mock computes the next sample's D term while it waits for its client (``prepare``): the torques and
    integrals are those of ``update``, to the bit, with a repeated sample (dt 0) and a stale preparation among them."""
    rng = np.random.default_rng(3)
    plain, ahead = RateLoop(d=0.01, ff=0.05), RateLoop(d=0.01, ff=0.05)
    derivative, in_torque = ahead._derivative_floats, []  # one vehicle: the loop runs on floats
    rate = np.zeros(3)
    for k in range(200):
        dt = 0.0 if k % 37 == 5 else 0.004
        setpoint = rng.uniform(-3.0, 3.0, 3)
        if k % 29 == 3:
            ahead.prepare(rate + 1.0, dt)  # another sample than the one flown: not used
        else:
            ahead.prepare(rate, dt)
        a = plain.update(setpoint, rate, dt)
        ahead._derivative_floats = lambda *args, k=k: in_torque.append(k) or derivative(*args)
        b = ahead.torque(setpoint, rate, dt)
        ahead._derivative_floats = derivative
        assert np.array_equal(a, b) and np.array_equal(plain.angular_accel, ahead.angular_accel)
        ahead.settle()
        assert np.array_equal(plain.integral, ahead.integral)
        rate = rate + rng.normal(0.0, 0.2, 3)
    assert in_torque == [0] + [k for k in range(200) if k % 29 == 3]  # the first sample, the stale preparations


def test_the_rate_mapping_on_a_nan_command_and_the_thrust_clip():
    euler, omega = np.array([0.1, -0.2, 0.3]), np.zeros(3)
    limit = np.deg2rad([220.0, 220.0, 200.0])
    omega_sp, u_applied = body_rate_setpoint(euler, omega, np.array([np.nan, 1.0, 0.0]), [0.07, 0.07, 0.3], limit)
    assert np.isnan(omega_sp[0]) and np.isnan(u_applied).any()  # NaN is not "nothing clipped"
    with pytest.raises(ValueError, match="rate limit"):
        body_rate_setpoint(euler, omega, np.zeros(3), [0.07, 0.07, 0.3], [1.0, np.nan, 1.0])
    assert thrust_setpoint(np.array([0.0, 0.0, 0.0]), 0.5) == 0.5
    assert thrust_setpoint(np.array([1.4, 0.0, 0.0]), 0.9) == 1.0  # floored cosine, then clipped
    assert type(thrust_setpoint(np.zeros(3), 0.5)) is float


def test_rate_loop_torque_then_settle_later_equals_update():
    """The mock settles the integral while it waits for its client: the same torques, bit for bit, as ``update``
    on a sequence with saturation (anti-windup), a duplicate sample (dt 0) and a reset."""
    rng = np.random.default_rng(11)
    a, b = RateLoop(ff=0.05), RateLoop(ff=0.05)
    for k in range(400):
        sp, rate = rng.normal(0.0, 3.0, 3), rng.normal(0.0, 1.0, 3)
        dt = 0.0 if k % 37 == 5 else 0.004
        if k == 200:
            a.reset()
            b.reset()
        out_a = a.update(sp, rate, dt)
        out_b = b.torque(sp, rate, dt).copy()
        if k % 3:  # settle now (while "waiting") or leave it to the next torque
            b.settle()
        np.testing.assert_array_equal(out_a, out_b)
    b.settle()
    np.testing.assert_array_equal(a.integral, b.integral)


def test_one_vehicles_kinematics_on_floats_agree_with_the_batch_columns():
    """(3,) states take math's sin and cos and float arithmetic; (3, N) batches the half-angle tangent
    (``sin_cos``): the same values within a few units in the last place, the same clipping of the pitch."""
    from funnelpilot.vehicle.kinematics import body_to_euler_rates, euler_to_body_rates, euler_trig

    rng = np.random.default_rng(4)
    euler, vec = rng.uniform(-3.0, 3.0, (3, 8)), rng.normal(size=(3, 8))
    euler[1, :2] = (1.55, -1.6)  # beyond the pitch limit: clipped alike
    for fn in (body_to_euler_rates, euler_to_body_rates):
        batch = fn(euler, vec, 1.48)
        for i in range(8):
            one = fn(euler[:, i].copy(), vec[:, i].copy(), 1.48)
            assert one.shape == (3,)
            np.testing.assert_allclose(one, batch[:, i], rtol=1e-14, atol=1e-14)
    trig = euler_trig(euler, 1.48)
    for i in range(8):
        np.testing.assert_allclose(euler_trig(euler[:, i].copy(), 1.48), [t[i] for t in trig], rtol=0, atol=5e-16)
    assert all(math.isnan(x) for x in euler_trig(np.array([np.nan, np.nan, 0.0]), 1.48))


def test_sin_cos_from_the_half_angle_tangent_matches_numpy():
    """The batch's sine and cosine from tan(x/2) agree with np.sin and np.cos within 4e-16 on the circle and far
    beyond it, at 0, +-pi/2 and +-pi exactly, and give NaN where they do (NaN, +-inf)."""
    from funnelpilot.vehicle.kinematics import sin_cos

    rng = np.random.default_rng(12)
    special = [0.0, -0.0, np.pi, -np.pi, np.pi / 2, -np.pi / 2, 1e-300, 5e-324]
    x = np.concatenate((rng.uniform(-np.pi, np.pi, 200_000), rng.uniform(-1e6, 1e6, 20_000), special))
    s, c = sin_cos(x.reshape(4, -1))  # any shape; the law and the plant pass (2, N)
    assert np.abs(s.ravel() - np.sin(x)).max() <= 4e-16
    assert np.abs(c.ravel() - np.cos(x)).max() <= 4e-16
    with np.errstate(invalid="ignore"):  # inf warns as np.sin(inf) does
        s, c = sin_cos(np.array([np.nan, np.inf, -np.inf]))
    assert np.isnan(s).all() and np.isnan(c).all()


def test_the_px4_mock_imports_neither_yaml_nor_ardupilots_dialect(tmp_path):
    """The demo hands the mock its config as JSON and PX4 speaks pymavlink's common dialect: the mock's start-up
    imports neither PyYAML nor ardupilotmega (10-25 ms each); the ArduPilot flavour speaks ardupilotmega."""
    import json
    import subprocess
    import sys

    cfg_path = tmp_path / "demo.json"
    cfg_path.write_text(json.dumps(load_config(None)))
    probe = (
        "import sys; from sitl_mock.__main__ import load_mock_config; from sitl_mock.server import MockServer, "
        "ServerOptions; from sitl_mock.settings import settings_from_config; from sitl_mock.vehicle import "
        f"MockVehicle; cfg = load_mock_config({str(cfg_path)!r}, {{}}); "
        "v = MockVehicle(settings_from_config(cfg, sys.argv[1])); "
        "s = MockServer(v, ServerOptions(bind=('127.0.0.1', 0), target=('127.0.0.1', 14540))); s.sock.close(); "
        "print(s.codec.dialect.__name__, 'yaml' in sys.modules, 'pymavlink.dialects.v20.ardupilotmega' in sys.modules, "
        "'encodings.idna' in sys.modules)"
    )
    out = {
        f: subprocess.run([sys.executable, "-c", probe, f], capture_output=True, text=True, check=True).stdout.split()
        for f in ("px4", "ardupilot")
    }
    # a numeric target is not resolved: no gethostbyname, whose first call imports the IDNA codec (4-9 ms)
    assert out["px4"] == ["pymavlink.dialects.v20.common", "False", "False", "False"]
    assert out["ardupilot"] == ["pymavlink.dialects.v20.ardupilotmega", "False", "True", "False"]


def test_a_numeric_host_is_not_resolved_and_a_name_is(monkeypatch):
    import socket

    from sitl_mock.server import resolve_host

    asked = []
    monkeypatch.setattr(socket, "gethostbyname", lambda host: asked.append(host) or "10.1.2.3")
    assert resolve_host("127.0.0.1") == "127.0.0.1" and resolve_host("192.168.1.20") == "192.168.1.20"
    assert asked == []
    assert resolve_host("sitl.local") == "10.1.2.3" and asked == ["sitl.local"]


def test_the_flight_tracks_columns_are_its_rows_unchanged_by_later_steps():
    from funnelpilot.mavlink.flight import FlightTrack

    track = FlightTrack(capacity=16)
    rows = [[float(k * 100 + j) for j in range(FlightTrack.WIDTH)] for k in range(40)]
    for row in rows[:20]:
        track.append(row)
    first = {name: col.copy() for name, col in track.columns().items()}
    views = track.columns()
    for row in rows[20:]:  # grows the buffer twice
        track.append(row)
    for name, col in views.items():
        assert np.array_equal(col, first[name])
    cols = track.columns()
    assert cols["t"].shape == (40,) and cols["euler"].shape == (40, 3) and cols["thrust"].shape == (40,)
    assert np.array_equal(np.column_stack([cols[n] for n, _ in FlightTrack.LAYOUT]), np.array(rows))


def test_the_plants_saturation_is_a_clip_per_axis():
    from funnelpilot.types import Command
    from funnelpilot.vehicle.rigid_body import RigidBody

    limit = np.array([0.5, 0.4, 0.1])
    plant = RigidBody(np.array([0.01, 0.012, 0.02]), torque_limit_nm=limit)
    rng = np.random.default_rng(5)
    one, batch = rng.uniform(-1.0, 1.0, 3), rng.uniform(-1.0, 1.0, (3, 7))
    assert np.array_equal(plant.saturate(one), np.clip(one, -limit, limit))
    assert np.array_equal(plant.saturate(batch), np.clip(batch, -limit[:, None], limit[:, None]))
    assert np.array_equal(plant.applied_torque(Command(one, one)), plant.saturate(one))
    assert RigidBody(np.ones(3)).saturate(one) is one


def test_one_vehicles_rate_loop_on_floats_is_the_batch_loop_to_the_bit():
    """A (3,) loop runs on floats, a (3, N) batch on arrays: the same torques, integrals and derivatives, to the
    bit, through saturation, the anti-windup, repeated samples (dt 0), prepared D terms, NaN and inf."""
    rng = np.random.default_rng(11)
    gains = dict(p=(0.15, 0.2, 0.3), i=(0.2, 0.4, 0.1), d=(0.003, 0.01, 0.0), ff=(0.0, 0.05, 0.1), int_limit=0.3)
    one, batch = RateLoop(**gains), RateLoop(**gains)
    rate, most = np.zeros(3), 0.0
    for k in range(400):
        dt = 0.0 if k % 41 == 7 else 0.004
        setpoint = rng.uniform(-40.0, 40.0, 3) if k % 13 == 0 else rng.uniform(-2.0, 2.0, 3)
        if k in (100, 250):
            setpoint[k % 3] = np.nan if k == 100 else np.inf
        if k >= 150:
            setpoint[1] = 3.0  # a lasting pitch error: the integral runs into its limit
        if k % 3 == 0:
            one.prepare(rate, dt)
        with np.errstate(invalid="ignore"):
            a = one.update(setpoint, rate, dt)
            b = batch.update(setpoint[:, None], rate[:, None], dt)
        for x, y in ((a, b), (one.integral, batch.integral), (one.angular_accel, batch.angular_accel)):
            assert x.shape == (3,) and np.array_equal(x, y[:, 0], equal_nan=True)
        assert np.array_equal(one.output, a, equal_nan=True) and one.output is not one.output  # a copy each time
        most = max(most, float(np.nanmax(np.abs(one.integral))))
        rate = 0.8 * rate + rng.normal(0.0, 0.3, 3)
    assert most == 0.3  # the integrator limit was reached


def _same_vehicle(a: MockVehicle, b: MockVehicle) -> None:
    """Two vehicles in the same state, to the bit: the true and the reported state, what they fly next, the
    motors and the plant's memo of d/J."""
    for x, y in (
        (a.state.euler_rad, b.state.euler_rad),
        (a.state.body_rates_rad_s, b.state.body_rates_rad_s),
        (a.measured.euler_rad, b.measured.euler_rad),
        (a.measured.body_rates_rad_s, b.measured.body_rates_rad_s),
        (a.rate_sp_rad_s, b.rate_sp_rad_s),
        (a.torque_nm, b.torque_nm),
        (a._held[1], b._held[1]),
    ):
        assert np.array_equal(x, y, equal_nan=True)
    assert a._held[0] == b._held[0] and a._held[2] == b._held[2] and a.plant.motors == b.plant.motors
    assert (a.armed, a.custom_mode, a.step_index, a.thrust) == (b.armed, b.custom_mode, b.step_index, b.thrust)
    kept_a, kept_b = (v.plant.__dict__.get("_last_disturbance") for v in (a, b))  # (t, array, floats)
    assert (kept_a is None) == (kept_b is None)
    if kept_a is not None:  # the same values, kept as an array or as floats
        values_a, values_b = (k[1].tolist() if k[2] is None else list(k[2]) for k in (kept_a, kept_b))
        assert kept_a[0] == kept_b[0] and values_a == values_b


@pytest.mark.parametrize("flavor", [PX4, "ardupilot"])
def test_the_physics_step_prepared_ahead_and_the_split_step_fly_as_the_step_alone(flavor):
    """``prepare_step`` computes the physics step ahead (it flies the commands held since the last control tick)
    and the gyro's filters and the measured state of the state it reaches, and the server runs ``advance``, sends
    the ATTITUDE, then ``finish_step``: the same states, records, commands and plant memo as ``step`` alone, to the
    bit, through arming and disarming, a reboot and a parameter change between the preparation and the step, a
    preparation done twice and steps flown without one; on the demo's airframe, on one with damping, gyro noise,
    attitude noise and latency (nothing sensed ahead), on one with latency alone, and under a disturbance that
    tells t + dt from the next step's t (they differ in the last bit now and then: the step's start takes the d/J
    its last step kept for t + dt, and a preparation must not change which it takes)."""
    cfg = load_config(None)
    noisy = dict(angular_damping_nm_s=0.02, gyro_noise_deg_s=(3.0, 2.0, 1.0), noise_deg=0.2, latency_s=0.008)
    for extra in ({}, noisy, dict(latency_s=0.012, angular_damping_nm_s=0.02), {"fine": True}):
        if extra.pop("fine", False):
            cfg = load_config(None)
            cfg["scenario"]["disturbance"] = ["0.05*sin(1000000000*t)", "0.04*cos(3000000000*t)", "0.01*sin(t)"]
        settings = settings_from_config(cfg, flavor, armed_at_boot=True, seed=3, **extra)
        plain, ahead = MockVehicle(settings), MockVehicle(settings)
        rng = np.random.default_rng(7)
        offboard = (1, 6, 0) if flavor == PX4 else (1, 20, 0)
        gain = "MC_ROLLRATE_P" if flavor == PX4 else "ATC_RAT_RLL_P"
        taken = 0
        for k in range(700):
            rates = tuple(rng.uniform(-2.0, 2.0, 3).tolist())
            for v in (plain, ahead):
                v.set_attitude_target(128, (1.0, 0.0, 0.0, 0.0), rates, 0.5)
                if k in (3, 303):
                    v.command(176, offboard)
            if k % 11 != 4:  # and some steps without one
                ahead.prepare_step()
                if k % 3 == 1:
                    ahead.prepare_step()  # again: from the memo the last step left
            for v in (plain, ahead):  # between the preparation and the step
                if k in (150, 175):  # 176: t + dt of step 175 is not step 176's t, to the bit
                    v.arm_disarm(0.0)
                elif k in (170, 176):
                    v.arm_disarm(1.0)
                elif k == 300:
                    v.reboot()
                    v.arm_disarm(1.0)
                elif k == 401:
                    assert v.set_param(gain, 0.2)
            before = ahead._ahead
            a = plain.step()
            if k % 2:
                b = ahead.step()
            else:
                b = ahead.advance()
                ahead.finish_step()
            taken += before is not None and ahead._ahead is None and k not in (150, 170, 175, 176, 300)
            for x, y in zip(a, b):
                assert type(x) is type(y)
                if isinstance(x, np.ndarray):
                    assert np.array_equal(x, y, equal_nan=True)
                else:
                    assert x == y
            _same_vehicle(plain, ahead)
        assert plain.armed and plain.in_offboard and taken > 500


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_the_interface_mappings_setpoint_on_floats_is_the_array_path_to_the_bit(autopilot):
    """``InterfaceMapping.setpoint`` on floats (float (3,) arrays in, as the client gives them) against its path
    through ``body_rate_setpoint`` (``_setpoint_arrays``) and the lags written as loops, as they were: the same
    setpoint, applied u and lagged u, to the bit, through the rate clip, ArduPilot's slew, the pitch limit, NaN and
    a period that changes; u itself comes back when nothing was clipped or slewed."""
    from funnelpilot.control.interface import PARAMS, Interface

    interface = Interface.from_params(autopilot, PARAMS[autopilot], (0.07, 0.07, 0.3), (3.8, 3.8, 3.5), 0.004)
    fast, slow, values = interface.mapping(), interface.mapping(), interface.mapping()
    lagged = [[0.0, 0.0, 0.0] for _ in interface.lags_s]
    rng = np.random.default_rng(17)
    kinds = {"clipped": 0, "slewed": 0, "as is": 0}
    for k in range(600):
        euler = rng.uniform(-0.5, 0.5, 3)
        if k % 50 == 7:
            euler[1] = 1.55  # beyond the pitch limit
        calm = 200 <= k < 300  # a setpoint that moves slowly: not slewed
        rates = np.full(3, 0.1) if calm else rng.uniform(-1.0, 1.0, 3)
        u = rng.uniform(-0.01, 0.01, 3) if calm else rng.uniform(-5.0, 5.0, 3) if k % 3 else rng.uniform(-200, 200, 3)
        if k in (100, 400):
            u[k % 3] = np.nan
        period = 0.004 if k % 97 else 0.008
        a = fast.setpoint(euler, rates, u, period)
        b = slow._setpoint_arrays(euler, rates, u, period)
        b = (*b, slow._lag(b[1], period))
        assert all(np.array_equal(x, y, equal_nan=True) for x, y in zip(a, b)), k
        c = values.setpoint_values(euler, rates, u, period)  # the client's: floats where it made floats, then (M4)
        c = (*c, values.lagged(c[1], period))
        assert all(np.array_equal(x, np.asarray(y), equal_nan=True) for x, y in zip(a, c)), k
        assert (c[1] is u) == (a[1] is u) and type(c[2]) is np.ndarray
        assert all(type(x) is np.ndarray and x.shape == (3,) for x in a)
        x = b[1].tolist()  # the lags as they were written: a loop per stage
        factors = [[math.exp(-period / tau) if tau > 0.0 else 0.0 for tau in stage] for stage in interface.lags_s]
        for state, f in zip(lagged, factors):
            for i in range(3):
                state[i] = f[i] * state[i] + (1.0 - f[i]) * x[i]
            x = state
        assert np.array_equal(a[2], np.array(x), equal_nan=True)
        omega_sp, applied = body_rate_setpoint(euler, rates, u, (0.07, 0.07, 0.3), (3.8, 3.8, 3.5))
        kinds["slewed"] += not np.array_equal(a[0], omega_sp, equal_nan=True)
        kinds["clipped"] += applied is not u
        if a[1] is u:
            kinds["as is"] += 1
    assert kinds["clipped"] > 20 and kinds["as is"] > 20 and (kinds["slewed"] > 20) == (autopilot == "ardupilot")
    # anything else than float (3,) arrays takes the array path
    fast.reset()
    slow.reset()
    euler, rates, u = np.array([0.1, 0.2, 0.3]), np.zeros(3, dtype=np.float32), np.array([1.0, 2.0, 3.0])
    a, b = fast.setpoint(euler, rates, u, 0.004), slow._setpoint_arrays(euler, rates, u, 0.004)
    assert all(np.array_equal(x, y) for x, y in zip(a, b)) and np.array_equal(a[2], slow._lag(b[1], 0.004))


@pytest.mark.parametrize("flavor", [PX4, "ardupilot"])
def test_the_server_sends_the_same_bytes_with_the_controllers_after_the_attitude(flavor):
    """The server runs a step's controllers after its ATTITUDE went out (``advance``, the telemetry, then
    ``finish_step``; first when a message that reports them is due, ATTITUDE_TARGET) and the physics step ahead
    while it waits: every datagram it sends is the one it sent running ``step`` whole before the telemetry, byte
    for byte, over a flight with ATTITUDE, ATTITUDE_QUATERNION, ATTITUDE_TARGET and HEARTBEAT streamed."""
    import io

    from funnelpilot.mavlink import codec
    from sitl_mock.server import MockServer, ServerOptions

    cfg = load_config(None)
    sent: dict[str, list[bytes]] = {"split": [], "whole": []}
    servers = {}
    for how in sent:
        v = MockVehicle(settings_from_config(cfg, flavor, armed_at_boot=True))
        for msg_id, interval_us in ((30, 4000), (31, 20000), (83, 100000)):
            v.set_message_interval(msg_id, interval_us)
        server = MockServer(v, ServerOptions(bind=("127.0.0.1", 0), target=("127.0.0.1", 9)), err=io.StringIO())
        server.sock.close()
        server._raw_send = lambda data, dest, out=sent[how]: out.append(data)
        if how == "whole":  # as before: the step whole, then the telemetry
            v.advance = lambda truth=False, v=v: (MockVehicle.advance(v, truth), v.finish_step())[0]
        servers[how] = server
    rng = np.random.default_rng(2)
    peer = ("127.0.0.1", 14540)
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    interval = gcs.command_long_encode(1, 1, 511, 0, 83, 100000, 0, 0, 0, 0, 0).pack(gcs)  # answered: a COMMAND_ACK
    gain = "MC_ROLLRATE_P" if flavor == PX4 else "ATC_RAT_RLL_P"
    ahead_sent = 0
    for k in range(800):
        frame = codec.rates_command_frame(k, rng.uniform(-1.5, 1.5, 3), 0.5, k % 256, 255, 190)
        for how, server in servers.items():
            if how == "split" and k % 5:
                server._prepare()  # as the wait does: the step and its ATTITUDE ahead
            assert server.receive(frame, peer)
            if k == 2:
                assert server.vehicle.command(176, (1, 6, 0) if flavor == PX4 else (1, 20, 0)) == 0
            elif k in (300, 301):  # a reply sent before the step: the ATTITUDE packed ahead has the wrong sequence
                server.receive(interval, peer)
            elif k == 502:  # a parameter changed: the gyro's filters are not taken from ahead
                assert server.vehicle.set_param(gain, 0.2)
            ahead = server._attitude_ahead
            before = len(sent[how])
            server._step()
            ahead_sent += ahead is not None and any(data is ahead[3] for data in sent[how][before:])
    assert servers["split"].vehicle.in_offboard and servers["split"].vehicle.armed
    ids = [data[7] for data in sent["split"]]
    assert {0, 30, 31, 77, 83} <= set(ids) and ids.count(30) == 2 * 800  # to the target and to the client
    assert sent["split"] == sent["whole"]
    assert ahead_sent > 500


def test_the_rigid_bodys_disturbance_prepared_on_floats_flies_as_without():
    """One vehicle's d/J computed ahead on floats (from the disturbance's ``floats``, or through its array when it
    has none), its arrays made only when asked for: the same states, to the bit, as steps without a preparation,
    for a torque and an acceleration disturbance, with the arrays asked for in between (``disturbance_accel``)."""
    from funnelpilot.expressions import parse_expression
    from funnelpilot.vehicle.rigid_body import RigidBody
    from sitl_mock.vehicle import DisturbanceSignal

    texts = ["0.05*sin(1000000000*t) + 0.02", "0.04*cos(3000000000*t)", "0.01*sin(t)"]
    signal = DisturbanceSignal(tuple(parse_expression(x, "d") for x in texts))
    plain_fn = lambda t: signal(t).copy()  # noqa: E731 - a disturbance without floats
    for kind in ("torque", "acceleration"):
        for disturbance in (signal, plain_fn):
            make = lambda d=disturbance, kind=kind: RigidBody(  # noqa: E731
                np.array([0.029, 0.029, 0.055]), np.array([0.004, 0.004, 0.006]), d, kind
            )
            plain, ahead = make(), make()
            a = b = VehicleState(np.array([0.1, -0.2, 0.3]), np.array([0.5, -0.4, 0.2]))
            torque = np.array([0.3, -0.2, 0.1])
            for k in range(300):
                t = k * 0.004
                if k % 7:
                    ahead.prepare_disturbance(t, 0.004, b.body_rates_rad_s)
                if k % 5 == 0:
                    assert np.array_equal(
                        plain.disturbance_accel(t, a.body_rates_rad_s), ahead.disturbance_accel(t, b.body_rates_rad_s)
                    )
                a = plain.step_applied(a, torque, t, 0.004)
                b = ahead.step_applied(b, torque, t, 0.004)
                assert np.array_equal(a.euler_rad, b.euler_rad) and np.array_equal(
                    a.body_rates_rad_s, b.body_rates_rad_s
                )


def test_the_thrust_setpoint_of_one_vehicle_takes_euler_trigs_cosines():
    """One vehicle's tilt compensation takes cos(phi) cos(theta) with ``math`` (the pitch unclipped, as
    ``euler_trig`` gave it without a limit), its sines no longer computed: the same thrust to the bit, tilted
    beyond the floor, inverted, and with NaN."""
    from funnelpilot.vehicle.kinematics import attitude_trig

    rng = np.random.default_rng(4)
    angles = list(rng.uniform(-3.5, 3.5, (400, 3))) + [np.array([math.nan, 0.1, 0.0]), np.array([0.2, math.nan, 0.0])]
    for euler in angles:
        _, cos_phi, _, cos_theta = attitude_trig(float(euler[0]), float(euler[1]), math.inf)
        want = min(max(0.45 / max(cos_phi * cos_theta, 0.5), 0.0), 1.0)
        got = thrust_setpoint(euler, 0.45, True)
        assert type(got) is float and (got == want or math.isnan(got) and math.isnan(want))
        assert thrust_setpoint(euler, 0.45, False) == 0.45
