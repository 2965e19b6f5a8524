"""The mock's autopilot rules an audit checked against PX4's and ArduPilot's sources (issue 3's "behave on the wire
like the real autopilots"). Each test fails on the mock as it was before: it clipped PX4's and ArduPilot's offboard
body rates to 220/220/200 deg/s, offered OFFBOARD only within 0.5 s of a setpoint, fell back to AUTO.LOITER on
offboard loss, answered a refused mode change DENIED, streamed PX4's ATTITUDE at 50 Hz and, after ArduPilot's
GUID_TIMEOUT, held whatever tilt it had.

The sources (docs/mock.md names them): PX4 ``mc_rate_control`` (the rate setpoint taken as it is),
``mc_att_control`` (MC_*RATE_MAX limits its output), ``offboardCheck.cpp`` (``data_is_recent`` within COM_OF_LOSS_T),
``failsafe.cpp`` (``fromOffboardLossActParam``: COM_OBL_RC_ACT 0 is Position mode), ``Commander.cpp``
(``handle_command`` DO_SET_MODE: refused is TEMPORARILY_REJECTED), ``mavlink_main.cpp`` (onboard mode: ATTITUDE
100 Hz) and ``px4-rc.mavlink`` (14580 -> 14540, ``-m onboard``); ArduPilot ``AC_AttitudeControl.cpp``
(ATC_RATE_*_MAX default 0, @Range 0 1080, limiting the angle correction only) and ``mode_guided.cpp``
(``angle_control_run``: the timeout levels the attitude target, keeping its yaw).

Over the wire: ``python -m sitl_mock`` on a free loopback port, pymavlink on another (``tests.test_mock.Mock``).
"""

from __future__ import annotations

import copy
import json
import math
import struct

import numpy as np
import pytest

from funnelpilot.config import load_config
from funnelpilot.vehicle.kinematics import euler_to_quaternion, quaternion_to_euler
from sitl_mock.protocol import MAV_RESULT_ACCEPTED, MAV_RESULT_TEMPORARILY_REJECTED
from sitl_mock.px4.modes import px4_custom_mode
from sitl_mock.settings import ARDUPILOT, PX4
from tests.test_mock import AUTO_LOITER, DT_MS, OFFBOARD, POSCTL, RATES_ONLY, Mock, make_vehicle, run_for

ALTCTL, STABILIZED = px4_custom_mode(2), px4_custom_mode(7)
AUTO_MISSION, AUTO_RTL, AUTO_LAND = px4_custom_mode(4, 4), px4_custom_mode(4, 5), px4_custom_mode(4, 6)
GUIDED_NOGPS = 20
PARAM_INT32, PARAM_REAL32 = 6, 9
TEMPORARILY_REJECTED, DENIED = 1, 2


@pytest.fixture(scope="module")
def demo_cfg():
    return load_config(None)


def bytewise(value: int) -> float:
    """An int32's bytes read as a float: how PX4 puts an INT32 parameter into PARAM_VALUE / PARAM_SET."""
    return struct.unpack("<f", struct.pack("<i", value))[0]


def read_param(m: Mock, name: str):
    m.conn.mav.param_request_read_send(1, 1, name.encode(), -1)
    return m.recv("PARAM_VALUE", cond=lambda p: p.param_id == name)


def set_param(m: Mock, name: str, value: float, param_type: int = PARAM_REAL32):
    """PARAM_SET; the PARAM_VALUE answering it, or None if none came within 0.3 s (refused)."""
    m.conn.mav.param_set_send(1, 1, name.encode(), value, param_type)
    try:
        return m.recv("PARAM_VALUE", timeout=0.3, cond=lambda p: p.param_id == name)
    except AssertionError:
        return None


def stream_attitude_and_target(m: Mock) -> None:
    for msg_id in (30, 83):
        assert m.command(511, msg_id, DT_MS * 1000).result == 0


def target_rates(t) -> list[float]:
    return [t.body_roll_rate, t.body_pitch_rate, t.body_yaw_rate]


# --------------------------------------------------------------------------- 1, 2: body rates are not clipped


def test_px4_offboard_body_rates_are_not_clipped_by_mc_rate_max(mock):
    """mc_rate_control flies vehicle_rates_setpoint as it is: 4 rad/s (229 deg/s) roll with MC_ROLLRATE_MAX 30,
    -3 and 5 rad/s beyond the default MC_PITCHRATE_MAX 220 / MC_YAWRATE_MAX 200 deg/s, all echoed as flown."""
    m = mock(PX4, "--param", "MC_ROLLRATE_MAX=30")
    stream_attitude_and_target(m)
    assert m.command(400, 1).result == 0
    m.setpoint((4.0, -3.0, 5.0))
    assert m.command(176, 1, 6).result == 0
    m.fly(5, (4.0, -3.0, 5.0))
    flown = m.recv("ATTITUDE_TARGET", cond=lambda t: t.body_pitch_rate < -0.1)  # the setpoint being flown
    assert target_rates(flown) == pytest.approx([4.0, -3.0, 5.0])  # not 0.52, -3.84, 3.49


def test_px4_attitude_loop_output_is_clipped_to_mc_rate_max(demo_cfg):
    """MC_*RATE_MAX is the limit of mc_att_control's output: an attitude setpoint 1 rad away asks MC_ROLL_P x 2
    sin(0.5) = 3.8 rad/s of roll, flown at MC_ROLLRATE_MAX."""
    v = make_vehicle(demo_cfg, PX4, armed_at_boot=True, params={"MC_ROLLRATE_MAX": 30.0})
    q_sp = euler_to_quaternion(np.array((1.0, 0.0, 0.0)))
    v.set_attitude_target(7, q_sp, [0.0, 0.0, 0.0], 0.5)  # before the switch: the offboard signal, not flown
    assert v.command(176, (1, 6, 0)) == MAV_RESULT_ACCEPTED
    v.set_attitude_target(7, q_sp, [0.0, 0.0, 0.0], 0.5)  # the rates ignored: the attitude controller flies
    v.step()
    v.step()
    assert v.rate_sp_rad_s[0] == pytest.approx(math.radians(30.0))


def test_ardupilot_rate_limits_default_to_zero_range_to_1080_and_leave_rates_alone(mock):
    """ATC_RATE_R/P/Y_MAX: default 0 (disabled), @Range 0 1080 (PARAM_SET beyond is refused); the GUIDED body-rate
    input is not limited by them (``input_rate_bf_roll_pitch_yaw`` only slews it by ATC_ACCEL_*_MAX; the limit acts
    on the angle correction): ATTITUDE_TARGET's shaped rate reaches the command."""
    m = mock(ARDUPILOT)
    for name in ("ATC_RATE_R_MAX", "ATC_RATE_P_MAX", "ATC_RATE_Y_MAX"):
        assert read_param(m, name).param_value == 0.0
    assert set_param(m, "ATC_RATE_R_MAX", 1081.0) is None and read_param(m, "ATC_RATE_R_MAX").param_value == 0.0
    assert set_param(m, "ATC_RATE_R_MAX", 1080.0).param_value == 1080.0
    assert set_param(m, "ATC_RATE_R_MAX", 90.0).param_value == 90.0
    stream_attitude_and_target(m)
    assert m.command(400, 1).result == 0
    assert m.command(176, 1, GUIDED_NOGPS).result == 0
    m.fly(250, (4.0, -4.0, 4.0))  # 229 deg/s: roll and pitch reach it in 0.21 s at 1100 deg/s^2, yaw in 0.85 s
    flown = m.recv("ATTITUDE_TARGET", cond=lambda t: t.body_pitch_rate < -3.99)  # the shaped rate, target frame
    assert target_rates(flown) == pytest.approx([4.0, -4.0, 4.0])  # 229 deg/s: not 90, not 220/220/200


# ---------------------------------------------------------------------- 3: OFFBOARD within COM_OF_LOSS_T


def test_px4_offboard_is_offered_while_a_setpoint_is_within_com_of_loss_t(demo_cfg):
    v = make_vehicle(demo_cfg, PX4, armed_at_boot=True)
    v.set_attitude_target(RATES_ONLY, [1, 0, 0, 0], [0.0, 0.0, 0.0], 0.5)
    run_for(v, 0.8)
    assert v.command(176, (1, 6, 0)) == MAV_RESULT_ACCEPTED and v.custom_mode == OFFBOARD  # 0.8 s < 1 s
    assert v.command(176, (1, 3, 0)) == MAV_RESULT_ACCEPTED and v.custom_mode == POSCTL
    run_for(v, 0.3)
    assert v.command(176, (1, 6, 0)) == MAV_RESULT_TEMPORARILY_REJECTED  # 1.1 s
    assert v.set_param("COM_OF_LOSS_T", 2.0)
    assert v.command(176, (1, 6, 0)) == MAV_RESULT_ACCEPTED  # the window is the parameter's


def test_px4_offboard_accepted_0_7_s_after_a_setpoint_then_lost_after_1_s(mock):
    """Realtime at 4x: OFFBOARD 0.7-0.8 s after the one setpoint is accepted; with no more setpoints the offboard
    failsafe leaves it 1 s after that setpoint, and OFFBOARD is refused from then on."""
    m = mock(PX4, "--speed", "4", "--armed", clock="--realtime")  # armed: disarmed, no failsafe acts
    m.setpoint()
    t0 = m.recv("ATTITUDE").time_boot_ms  # within a few ms of the setpoint's arrival
    m.recv("ATTITUDE", timeout=3.0, cond=lambda a: a.time_boot_ms >= t0 + 700)
    assert m.command(176, 1, 6).result == 0
    assert m.recv("ATTITUDE").time_boot_ms < t0 + 950  # so the setpoint was well over 0.5 s and under 1 s old
    left = m.recv("HEARTBEAT", timeout=3.0, cond=lambda h: h.custom_mode != OFFBOARD)
    assert left.custom_mode == POSCTL
    m.recv("ATTITUDE", timeout=3.0, cond=lambda a: a.time_boot_ms >= t0 + 1100)
    assert m.command(176, 1, 6).result == TEMPORARILY_REJECTED


# ------------------------------------------------------------------------------- 4: COM_OBL_RC_ACT


@pytest.mark.parametrize(
    ("action", "mode"),
    [(0, POSCTL), (1, ALTCTL), (2, STABILIZED), (3, AUTO_RTL), (4, AUTO_LAND), (5, AUTO_LOITER)],
    ids=["position", "altitude", "stabilized", "return", "land", "hold"],
)
def test_px4_offboard_loss_goes_to_the_com_obl_rc_act_mode(demo_cfg, action, mode):
    params = {} if action == 0 else {"COM_OBL_RC_ACT": action}
    v = make_vehicle(demo_cfg, PX4, armed_at_boot=True, params=params)
    assert v.param("COM_OBL_RC_ACT") == action
    v.set_attitude_target(RATES_ONLY, [1, 0, 0, 0], [0.3, 0.0, 0.0], 0.5)
    assert v.command(176, (1, 6, 0)) == MAV_RESULT_ACCEPTED
    run_for(v, 1.1)
    assert v.custom_mode == mode and np.all(v.rate_sp_rad_s == 0.0)
    assert not v.set_param("COM_OBL_RC_ACT", 6.0) and not v.set_param("COM_OBL_RC_ACT", -1.0)


def test_px4_com_obl_rc_act_over_the_wire(mock):
    """COM_OBL_RC_ACT: INT32, default 0, read and set as PX4 encodes integers (bytewise, announced in
    AUTOPILOT_VERSION); set to 5 (Hold) the offboard loss goes to AUTO.LOITER."""
    m = mock(PX4, "--speed", "5")
    m.conn.mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)  # REQUEST_MESSAGE AUTOPILOT_VERSION
    assert m.recv("AUTOPILOT_VERSION").capabilities & 16  # MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    value = read_param(m, "COM_OBL_RC_ACT")
    assert value.param_type == PARAM_INT32 and value.param_value == bytewise(0)
    assert set_param(m, "COM_OBL_RC_ACT", 5.0, PARAM_INT32) is None  # 5.0 as a float is not 5 bytewise: refused
    answer = set_param(m, "COM_OBL_RC_ACT", bytewise(5), PARAM_INT32)
    assert struct.unpack("<i", struct.pack("<f", answer.param_value))[0] == 5
    stream_attitude_and_target(m)
    assert m.command(400, 1).result == 0
    m.setpoint((0.3, 0.0, 0.0))
    assert m.command(176, 1, 6).result == 0
    m.fly(20, (0.3, 0.0, 0.0))
    assert m.recv("HEARTBEAT", timeout=3.0, cond=lambda h: h.custom_mode != OFFBOARD).custom_mode == AUTO_LOITER


# ---------------------------------------------------------------------------- 5: mode change answers


def test_px4_mode_changes_are_answered_as_commander_does(mock):
    m = mock(PX4, "--armed")  # armed: disarmed, every mode is taken as the pilot's intention (UserModeIntention)

    def mode_now() -> int:
        return m.recv("HEARTBEAT").custom_mode

    assert m.command(176, 1, 4, 7).result == TEMPORARILY_REJECTED  # an AUTO sub mode Commander does not handle
    assert m.command(176, 1, 4, 1).result == TEMPORARILY_REJECTED  # AUTO.READY: not a mode to switch to
    assert m.command(176, 1, 6).result == TEMPORARILY_REJECTED  # OFFBOARD without a setpoint (armed)
    assert mode_now() == POSCTL
    assert m.command(176, 1, 9).result == 0 and mode_now() == POSCTL  # a main mode it does not handle: ignored
    assert m.command(176, 1, 4).result == 0 and mode_now() == AUTO_MISSION  # AUTO, sub 0: MISSION
    assert m.command(176, 64 | 16).result == 0 and mode_now() == STABILIZED  # no custom mode: the base-mode flags
    m.conn.mav.set_mode_send(1, 1, px4_custom_mode(4, 7))  # SET_MODE: PX4 turns it into DO_SET_MODE
    assert m.recv("COMMAND_ACK", cond=lambda a: a.command == 176).result == TEMPORARILY_REJECTED
    m.conn.mav.set_mode_send(1, 1, ALTCTL)
    assert m.recv("COMMAND_ACK", cond=lambda a: a.command == 176).result == 0 and mode_now() == ALTCTL


# ---------------------------------------------------------------------------------- 6: ATTITUDE 100 Hz


def test_px4_streams_attitude_at_100_hz_from_boot(mock):
    """The onboard link's default: ATTITUDE 100 Hz (every 12, 8, 12, 8 ms at 4 ms steps), ATTITUDE_QUATERNION
    50 Hz, ATTITUDE_TARGET 10 Hz; GET_MESSAGE_INTERVAL says so."""
    m = mock(PX4)
    times = [m.recv("ATTITUDE").time_boot_ms]
    times += [m.recv("ATTITUDE", cond=lambda a: a.time_boot_ms > times[0]).time_boot_ms]
    while len(times) < 21:
        times.append(m.recv("ATTITUDE").time_boot_ms)
    steps = np.diff(times)
    assert set(steps) <= {8, 12} and times[-1] - times[1] == pytest.approx(190, abs=4)  # 10 ms on average
    for msg_id, interval_us in ((30, 10_000), (31, 20_000), (83, 100_000)):
        m.conn.mav.command_long_send(1, 1, 510, 0, msg_id, 0, 0, 0, 0, 0, 0)
        assert m.recv("MESSAGE_INTERVAL", cond=lambda i, msg_id=msg_id: i.message_id == msg_id).interval_us == (
            interval_us
        )


# ------------------------------------------------------------------------ 7: GUID_TIMEOUT levels the vehicle


def test_ardupilot_guided_timeout_levels_the_vehicle_over_the_wire(mock, demo_cfg, tmp_path):
    """Tilted by 0.6 s of rates, then no setpoint: after GUID_TIMEOUT (0.5 s here) the vehicle comes back level at
    the yaw of ArduPilot's attitude target (ahead of the vehicle's: the commanded yaw rate, slewed, is integrated
    into it), ATTITUDE_TARGET reporting that level attitude (type_mask 0) and no rates left. (The demo config
    without its disturbance.)"""
    cfg = copy.deepcopy(demo_cfg)
    cfg["scenario"]["disturbance"] = ["0", "0", "0"]
    (tmp_path / "calm.json").write_text(json.dumps(cfg))
    m = mock(ARDUPILOT, "--param", "GUID_TIMEOUT=0.5", "--speed", "4", "--config", str(tmp_path / "calm.json"))
    stream_attitude_and_target(m)
    assert m.command(400, 1).result == 0
    assert m.command(176, 1, GUIDED_NOGPS).result == 0
    t_last = m.fly(150, (0.6, -0.4, 0.5))[-1].time_boot_ms
    at_timeout = m.recv("ATTITUDE", timeout=3.0, cond=lambda a: a.time_boot_ms >= t_last + 500 + 2 * DT_MS)
    assert at_timeout.roll > 0.5 and at_timeout.pitch < -0.3  # the tilt the old mock would have kept
    end = m.recv("ATTITUDE", timeout=8.0, cond=lambda a: a.time_boot_ms >= t_last + 6000)
    # level at the attitude target's yaw, which led the vehicle's (the yaw commanded, slewed, integrated)
    assert abs(end.roll) < 0.01 and abs(end.pitch) < 0.01 and end.yaw > at_timeout.yaw
    assert max(abs(end.rollspeed), abs(end.pitchspeed), abs(end.yawspeed)) < 0.02
    target = m.recv("ATTITUDE_TARGET", cond=lambda t: t.time_boot_ms >= end.time_boot_ms)
    assert target.type_mask == 0
    roll, pitch, yaw = quaternion_to_euler(np.array(target.q))
    assert abs(roll) < 1e-3 and abs(pitch) < 1e-3 and yaw == pytest.approx(end.yaw, abs=0.01)
    assert max(abs(r) for r in target_rates(target)) < 0.02
