"""The pure MAVLink codec and the u -> body-rate mapping: round trips through pymavlink, no sockets."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from funnelpilot.control.rate_mapping import TILT_COS_FLOOR, body_rate_setpoint, thrust_setpoint
from funnelpilot.mavlink import codec
from funnelpilot.vehicle.kinematics import (
    PITCH_LIMIT_RAD,
    body_to_euler_rates,
    euler_accel,
    euler_to_body_rates,
    euler_trig,
)

mavlink = codec.MAVLINK


class _Capture:
    """A file-like sink for pymavlink's MAVLink object."""

    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, buf: bytes) -> None:
        self.frames.append(bytes(buf))


def _mav(system: int = 245, component: int = 191):
    sink = _Capture()
    return mavlink.MAVLink(sink, srcSystem=system, srcComponent=component), sink


def _decode(frame: bytes):
    parser = mavlink.MAVLink(None)
    msgs = parser.parse_buffer(frame)
    assert msgs is not None and len(msgs) == 1
    return msgs[0]


# ------------------------------------------------------------------------------------------------ type_mask bits


def test_type_mask_bits_match_pymavlink():
    assert codec.TYPEMASK_BODY_ROLL_RATE_IGNORE == 1
    assert codec.TYPEMASK_BODY_PITCH_RATE_IGNORE == 2
    assert codec.TYPEMASK_BODY_YAW_RATE_IGNORE == 4
    assert codec.TYPEMASK_THROTTLE_IGNORE == 64
    assert codec.TYPEMASK_ATTITUDE_IGNORE == mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE == 128
    assert codec.RATES_THRUST_TYPE_MASK == 128  # rates and thrust used, attitude ignored


# ---------------------------------------------------------------------------------------- SET_ATTITUDE_TARGET


def test_rates_command_round_trip_is_mavlink2():
    mav, _ = _mav()
    fields = codec.rates_command_fields(123456, [0.1, -0.2, 0.3], 0.55, target_system=1, target_component=1)
    assert fields["type_mask"] == 128 and fields["q"] == [1.0, 0.0, 0.0, 0.0]
    frame = codec.encode_set_attitude_target(mav, fields).pack(mav)
    assert frame[0] == 0xFD  # MAVLink 2
    msg = _decode(frame)
    assert msg.get_type() == "SET_ATTITUDE_TARGET"
    assert msg.get_srcSystem() == 245 and msg.get_srcComponent() == 191
    assert msg.time_boot_ms == 123456 and msg.type_mask == 128
    assert (msg.target_system, msg.target_component) == (1, 1)
    assert msg.q == pytest.approx([1.0, 0.0, 0.0, 0.0])
    assert [msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate] == pytest.approx([0.1, -0.2, 0.3], rel=1e-6)
    assert msg.thrust == pytest.approx(0.55, rel=1e-6)


def test_no_tenth_positional_argument():
    """A tenth positional argument is force_mavlink1: the frame would silently become MAVLink 1."""
    fields = codec.rates_command_fields(1, [0.0, 0.0, 0.0], 0.5)
    assert list(fields) == list(mavlink.MAVLink_set_attitude_target_message.fieldnames)  # nine fields, no more
    mav, sink = _mav()
    mav.set_attitude_target_send(*fields.values(), [0.0, 0.0, 0.0])  # the pitfall (a thrust_body argument)
    assert sink.frames[-1][0] == 0xFE
    mav.send(codec.encode_set_attitude_target(mav, fields))
    assert sink.frames[-1][0] == 0xFD


def test_rates_command_refuses_bad_values():
    with pytest.raises(ValueError, match="finite"):
        codec.rates_command_fields(0, [0.0, math.nan, 0.0], 0.5)
    with pytest.raises(ValueError, match="thrust"):
        codec.rates_command_fields(0, [0.0, 0.0, 0.0], 1.5)
    assert codec.rates_command_fields(2**32 + 5, [0, 0, 0], 0.0)["time_boot_ms"] == 5


# ------------------------------------------------------------------------------------------------------ ATTITUDE


def test_attitude_round_trip():
    mav, _ = _mav(1, 1)
    frame = mav.attitude_encode(4321, 0.1, -0.2, 3.0, 0.5, -0.6, 0.7).pack(mav)
    t_s, state = codec.attitude_to_state(_decode(frame))
    assert t_s == pytest.approx(4.321)
    assert state.euler_rad == pytest.approx([0.1, -0.2, 3.0], rel=1e-6)
    assert state.body_rates_rad_s == pytest.approx([0.5, -0.6, 0.7], rel=1e-6)


def _attitude(**overrides):
    values = dict(time_boot_ms=1000, roll=0.0, pitch=0.0, yaw=0.0, rollspeed=0.0, pitchspeed=0.0, yawspeed=0.0)
    values.update(overrides)
    return SimpleNamespace(**values)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("roll", math.nan),
        ("pitch", math.inf),
        ("yaw", -math.inf),
        ("rollspeed", math.nan),
        ("pitch", 1.7),
        ("roll", -3.3),
        ("yaw", 7.0),
        ("yawspeed", 100.0),
        ("pitchspeed", None),
        ("time_boot_ms", -1),
        ("time_boot_ms", 2**32),
        ("time_boot_ms", 1.5),
    ],
)
def test_attitude_validation_names_the_field(field, value):
    with pytest.raises(codec.TelemetryError) as info:
        codec.attitude_to_state(_attitude(**{field: value}))
    assert info.value.field == field
    assert field in str(info.value)
    assert isinstance(info.value, ValueError)


def test_attitude_yaw_0_to_2pi_is_wrapped():
    _, state = codec.attitude_to_state(_attitude(yaw=1.5 * math.pi))
    assert state.euler_rad[2] == pytest.approx(-0.5 * math.pi)
    _, state = codec.attitude_to_state(_attitude(yaw=math.pi))  # float32 pi is within the slack
    assert -math.pi <= state.euler_rad[2] < math.pi


def test_boot_time_unwrap():
    unwrap = codec.BootTimeUnwrapper()
    assert unwrap(2**32 - 4) == pytest.approx((2**32 - 4) / 1000)
    assert unwrap(0) == pytest.approx(2**32 / 1000)  # wrapped, still increasing
    assert unwrap(4) == pytest.approx((2**32 + 4) / 1000)


# ---------------------------------------------------------------------------------------------------- modes


def test_px4_custom_mode():
    assert codec.px4_custom_mode(6) == 6 << 16 == codec.PX4_OFFBOARD
    assert codec.PX4_AUTO_LOITER == (4 << 16) | (3 << 24)
    for main in range(1, 8):
        for sub in range(0, 10):
            assert codec.decode_px4_custom_mode(codec.px4_custom_mode(main, sub)) == (main, sub)
    assert codec.is_offboard_mode("px4", codec.PX4_OFFBOARD)
    assert not codec.is_offboard_mode("px4", codec.PX4_AUTO_LOITER)
    assert codec.mode_name("px4", codec.PX4_AUTO_LOITER) == "AUTO.LOITER"
    assert codec.mode_name("px4", codec.PX4_OFFBOARD) == "OFFBOARD"
    with pytest.raises(ValueError):
        codec.px4_custom_mode(256)


def test_ardupilot_modes_match_pymavlink():
    assert codec.ARDUPILOT_MODE_GUIDED == mavlink.COPTER_MODE_GUIDED == 4
    assert codec.ARDUPILOT_MODE_GUIDED_NOGPS == mavlink.COPTER_MODE_GUIDED_NOGPS == 20
    assert codec.ARDUPILOT_MODE_LOITER == mavlink.COPTER_MODE_LOITER == 5
    assert codec.ARDUPILOT_MODE_BRAKE == mavlink.COPTER_MODE_BRAKE == 17
    assert codec.is_offboard_mode("ardupilot", 20) and codec.is_offboard_mode("ardupilot", 4)
    assert not codec.is_offboard_mode("ardupilot", 5)
    assert codec.mode_name("ardupilot", 20) == "GUIDED_NOGPS"


def test_heartbeat_round_trip_and_flavor():
    mav, _ = _mav(1, 1)
    frame = mav.heartbeat_encode(
        mavlink.MAV_TYPE_QUADROTOR,
        mavlink.MAV_AUTOPILOT_PX4,
        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        codec.PX4_AUTO_LOITER,
        mavlink.MAV_STATE_ACTIVE,
    ).pack(mav)
    msg = _decode(frame)
    assert codec.autopilot_flavor(msg) == "px4"
    assert codec.decode_px4_custom_mode(msg.custom_mode) == (4, 3)
    ap = _decode(mav.heartbeat_encode(2, 3, 1, 20, 4).pack(mav))
    assert codec.autopilot_flavor(ap) == "ardupilot"
    gcs_mav, _ = _mav(255, 190)
    gcs = _decode(gcs_mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4).pack(gcs_mav))
    assert codec.autopilot_flavor(gcs) is None
    companion_mav, _ = _mav(1, 191)
    ours = _decode(companion_mav.heartbeat_encode(**codec.heartbeat_fields()).pack(companion_mav))
    assert codec.autopilot_flavor(ours) is None
    assert ours.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER and ours.autopilot == mavlink.MAV_AUTOPILOT_INVALID


def test_command_long_round_trips():
    mav, _ = _mav()
    cases = [
        (codec.MAV_CMD_DO_SET_MODE, codec.set_mode_params("px4", codec.PX4_OFFBOARD), [1, 6, 0]),
        (codec.MAV_CMD_DO_SET_MODE, codec.set_mode_params("px4", codec.PX4_AUTO_LOITER), [1, 4, 3]),
        (codec.MAV_CMD_DO_SET_MODE, codec.set_mode_params("ardupilot", 20), [1, 20]),
        (codec.MAV_CMD_COMPONENT_ARM_DISARM, codec.arm_params("px4", force=True), [1, 21196]),
        (codec.MAV_CMD_COMPONENT_ARM_DISARM, codec.arm_params("ardupilot", force=True), [1, 2989]),
        (codec.MAV_CMD_COMPONENT_ARM_DISARM, codec.arm_params("px4"), [1, 0]),
        (codec.MAV_CMD_SET_MESSAGE_INTERVAL, codec.message_interval_params(30, 250.0), [30, 4000]),
    ]
    for command, params, expected in cases:
        fields = codec.command_long_fields(command, params, target_system=1, target_component=1)
        frame = mav.command_long_encode(**fields).pack(mav)
        assert frame[0] == 0xFD
        msg = _decode(frame)
        got = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        assert msg.command == command
        assert got == pytest.approx(expected + [0.0] * (7 - len(expected)))
    assert codec.MAV_CMD_SET_MESSAGE_INTERVAL == 511 and codec.MAV_CMD_DO_SET_MODE == 176


def test_named_value_round_trip():
    mav, _ = _mav()
    msg = _decode(mav.named_value_float_encode(**codec.named_value_fields(77, "fun_margin", 0.25)).pack(mav))
    assert (msg.name, msg.value, msg.time_boot_ms) == ("fun_margin", 0.25, 77)
    with pytest.raises(ValueError):
        codec.named_value_fields(0, "much_too_long", 1.0)


@pytest.mark.parametrize(
    ("t_ms", "name", "value"),
    [(77, "fun_margin", 0.25), (0, "dhat_roll", -1.5e-3), (2**32 + 5, "x", 0.0), (4000, "dhat_yaw", -0.0)],
)
def test_named_value_frame_is_pymavlinks_bytes(t_ms, name, value):
    """The client's fast NAMED_VALUE_FLOAT frame: pymavlink's bytes, sequence number and ids included."""
    mav, _ = _mav()
    for seq in (0, 17, 255):
        mav.seq = seq
        expected = mav.named_value_float_encode(**codec.named_value_fields(t_ms, name, value)).pack(mav)
        assert codec.named_value_frame(t_ms, name, value, seq, mav.srcSystem, mav.srcComponent) == expected
    with pytest.raises(ValueError, match="at most 10"):
        codec.named_value_frame(0, "much_too_long", 1.0, 0, 245, 191)


def test_result_names():
    assert codec.result_name(codec.MAV_RESULT_TEMPORARILY_REJECTED) == "TEMPORARILY_REJECTED"
    assert codec.result_name(codec.MAV_RESULT_DENIED) == "DENIED"


# ------------------------------------------------------------------------------------------------- rate mapping

T_R = np.array([0.07, 0.07, 0.3])
BIG = np.full(3, 100.0)


def test_mapping_inverts_the_rate_loop_model():
    rng = np.random.default_rng(1)
    for _ in range(50):
        euler = rng.uniform([-1.0, -1.2, -3.0], [1.0, 1.2, 3.0])
        omega = rng.uniform(-2.0, 2.0, 3)
        u = rng.uniform(-20.0, 20.0, 3)
        omega_sp, u_applied = body_rate_setpoint(euler, omega, u, T_R, BIG)
        assert np.array_equal(u_applied, u)  # nothing clipped
        # under omega_dot = (omega_sp - omega)/T_r the Euler-angle acceleration is u + Gamma_dot omega:
        omega_dot = (omega_sp - omega) / T_R
        assert body_to_euler_rates(euler, omega_dot) == pytest.approx(u, abs=1e-9)
        delta = euler_accel(euler, omega, omega_dot) - u
        assert delta == pytest.approx(euler_accel(euler, omega, np.zeros(3)), abs=1e-9)  # Gamma_dot omega -> Delta


def test_mapping_clips_and_reports_the_applied_u():
    euler = np.array([0.2, -0.1, 0.5])
    omega = np.array([0.5, 0.0, -0.2])
    limit = np.deg2rad([220.0, 220.0, 200.0])
    u = np.array([500.0, -300.0, 50.0])
    omega_sp, u_applied = body_rate_setpoint(euler, omega, u, T_R, limit)
    assert np.all(np.abs(omega_sp) <= limit + 1e-12)
    assert body_to_euler_rates(euler, (omega_sp - omega) / T_R) == pytest.approx(u_applied)
    assert not np.allclose(u_applied, u)
    with pytest.raises(ValueError, match="time constant"):
        body_rate_setpoint(euler, omega, u, [0.07, 0.0, 0.3], limit)
    with pytest.raises(ValueError, match="time constant"):
        body_rate_setpoint(euler, omega, u, (0.07, math.nan, 0.3), tuple(limit.tolist()))
    with pytest.raises(ValueError, match="rate limit"):
        body_rate_setpoint(euler, omega, u, tuple(T_R.tolist()), (1.0, 1.0, -1.0))


def test_mapping_is_array_generic():
    """A batch's columns are the one-vehicle setpoints (their trig differs by rounding: math's sin against
    kinematics.sin_cos), and one vehicle's are (M1), the clip and (M2) as written, to the bit, clipped or not."""
    rng = np.random.default_rng(2)
    n = 40
    euler, omega, u = rng.uniform(-0.5, 0.5, (3, n)), rng.uniform(-1, 1, (3, n)), rng.uniform(-30, 30, (3, n))
    euler[1, :4] = [1.55, -1.55, 1.4, -1.6]  # pitch beyond the limit: Gamma at the clipped pitch
    sp, ua = body_rate_setpoint(euler, omega, u, T_R, 3.0)
    assert sp.shape == ua.shape == (3, n)
    clipped = 0
    for j in range(n):
        e, w, uj = euler[:, j], omega[:, j], u[:, j]
        sp1, ua1 = body_rate_setpoint(e, w, uj, T_R, 3.0)
        sp2, ua2 = body_rate_setpoint(e, w, uj, tuple(T_R.tolist()), (3.0, 3.0, 3.0))  # the client's tuples
        assert np.array_equal(sp2, sp1) and np.array_equal(ua2, ua1)
        np.testing.assert_allclose(sp1, sp[:, j], rtol=0, atol=1e-14)
        np.testing.assert_allclose(ua1, ua[:, j], rtol=1e-14, atol=1e-13)
        trig = euler_trig(e, PITCH_LIMIT_RAD)
        by_arrays = w + T_R * euler_to_body_rates(e, uj, trig=trig)  # (M1)
        limited = np.minimum(np.maximum(by_arrays, -3.0), 3.0)
        assert np.array_equal(sp1, limited)
        if np.array_equal(limited, by_arrays):
            assert np.array_equal(ua1, uj)
        else:
            clipped += 1
            assert np.array_equal(ua1, body_to_euler_rates(e, (limited - w) / T_R, trig=trig))  # (M2)
    assert 5 < clipped < n - 5  # both paths taken


def test_thrust_setpoint():
    assert thrust_setpoint(np.zeros(3), 0.5) == pytest.approx(0.5)
    tilted = np.array([0.3, -0.2, 1.0])
    assert thrust_setpoint(tilted, 0.5) == pytest.approx(0.5 / (math.cos(0.3) * math.cos(0.2)))
    assert thrust_setpoint(tilted, 0.5, tilt_compensation=False) == 0.5
    assert thrust_setpoint(np.array([1.5, 0.0, 0.0]), 0.45) == pytest.approx(0.45 / TILT_COS_FLOOR)
    assert thrust_setpoint(np.array([1.5, 0.0, 0.0]), 0.8) == 1.0
    assert thrust_setpoint(np.zeros((3, 4)), 0.5).shape == (4,)
    with pytest.raises(ValueError):
        thrust_setpoint(np.zeros(3), 1.2)


def test_three_floats_passes_three_floats_through_and_converts_the_rest():
    rates = [0.1, -0.2, 0.3]
    assert codec.three_floats(rates) is rates and codec.three_floats((1.0, 2.0, 3.0)) == (1.0, 2.0, 3.0)
    assert codec.three_floats(np.array([[0.5], [0.25], [-1.0]])) == [0.5, 0.25, -1.0]
    with pytest.raises(ValueError):
        codec.three_floats([0.1, 0.2])
    frames = {codec.rates_command_frame(7, r, 0.5, 3, 245, 191) for r in (rates, tuple(rates), np.array(rates))}
    assert len(frames) == 1


def test_client_and_mock_name_the_modes_alike():
    """The client (codec) and the mock keep their own mode tables (independent implementations); every mode the
    mock flies or reports has the client's name, and an unknown one is written the same way."""
    from sitl_mock.ardupilot.modes import ardupilot_mode_name
    from sitl_mock.px4.modes import px4_mode_name

    for main in range(0, 12):
        for sub in range(0, 11):
            custom_mode = (main << 16) | (sub << 24)
            assert codec.mode_name("px4", custom_mode) == px4_mode_name(custom_mode), (main, sub)
    for number in range(0, 40):  # the client names more ArduCopter modes than the mock flies
        mock_name = ardupilot_mode_name(number)
        if mock_name != f"mode {number}":
            assert codec.mode_name("ardupilot", number) == mock_name, number
    assert codec.mode_name("ardupilot", 99) == ardupilot_mode_name(99) == "mode 99"
