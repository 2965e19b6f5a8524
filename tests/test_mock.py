"""Tests of sitl_mock: the pure vehicle state machine, then the real thing over loopback UDP with pymavlink.

The socket tests start ``python -m sitl_mock --lockstep --bind 127.0.0.1:0 --target 127.0.0.1:PORT`` as a
subprocess, with a pymavlink ``udpin:`` connection on PORT as the offboard client.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from funnelpilot.config import load_config
from sitl_mock.protocol import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    MSG_ATTITUDE,
    MSG_ATTITUDE_QUATERNION,
)
from sitl_mock.px4.modes import px4_custom_mode
from sitl_mock.settings import ARDUPILOT, PX4, settings_from_config
from sitl_mock.vehicle import MockVehicle

ROOT = Path(__file__).resolve().parents[1]
DT_MS = 4  # scenario.dt_s of the demo config [ms]
OFFBOARD = 6 << 16
AUTO_LOITER = (4 << 16) | (3 << 24)
POSCTL = 3 << 16
START_LINE = re.compile(r"sitl_mock: (\w+) listening on ([\d.]+):(\d+) sending to ([\d.]+):(\d+)")
RATES_ONLY = 128  # ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE


# ------------------------------------------------------------------------------------------------- pure core


@pytest.fixture(scope="module")
def demo_cfg():
    return load_config(None)


def make_vehicle(cfg, flavor: str, **overrides) -> MockVehicle:
    return MockVehicle(settings_from_config(cfg, flavor, **overrides))


def run_for(vehicle: MockVehicle, seconds: float) -> None:
    for _ in range(round(seconds / vehicle.dt_s)):
        vehicle.step()


def test_settings_from_demo_config(demo_cfg):
    px4 = settings_from_config(demo_cfg, PX4)
    ap = settings_from_config(demo_cfg, ARDUPILOT)
    assert px4.dt_s == pytest.approx(0.004)
    assert px4.rate_gains["p"] == (0.15, 0.15, 0.2)
    assert ap.rate_gains["p"][0] == 0.135 and ap.rate_gains["i"][0] == 0.135 and ap.rate_gains["d"][0] == 0.0036
    assert px4.noise_deg == 0.0 and px4.latency_s == 0.0 and px4.loss_ratio == 0.0 and ap.guid_options == 8
    assert len(px4.disturbance) == 3 and px4.disturbance[1](0.0) == pytest.approx(0.06)


def test_px4_offboard_rules_and_loss_failsafe(demo_cfg):
    v = make_vehicle(demo_cfg, PX4)
    assert v.custom_mode == POSCTL and not v.armed
    assert v.command(400, (1, 0)) == MAV_RESULT_ACCEPTED and v.armed
    assert v.command(176, (1, 6, 0)) == MAV_RESULT_TEMPORARILY_REJECTED  # armed, no setpoint yet
    assert v.base_mode & 128 and v.base_mode & 1
    assert v.set_attitude_target(RATES_ONLY, [1, 0, 0, 0], [0.5, 0, 0], 0.5) is False  # stored, not flown yet
    run_for(v, 0.2)
    assert np.all(v.rate_sp_rad_s == 0.0)  # POSCTL holds: zero rates
    assert v.command(176, (1, 6, 0)) == MAV_RESULT_ACCEPTED  # the setpoint is 0.2 s old (< COM_OF_LOSS_T)
    assert v.custom_mode == OFFBOARD
    v.set_attitude_target(RATES_ONLY, [1, 0, 0, 0], [0.5, 0, 0], 0.5)
    t_sp = v.t_s
    v.step()  # the setpoint reaches the rate loop at the end of this step, the motors in the next
    assert v.rate_sp_rad_s[0] == 0.0
    v.step()
    assert v.rate_sp_rad_s[0] == pytest.approx(0.5)
    while v.custom_mode == OFFBOARD and v.t_s < 3.0:
        v.step()
    assert v.custom_mode == POSCTL  # COM_OBL_RC_ACT 0 (PX4's default): Position mode
    assert v.t_s - t_sp == pytest.approx(1.0 + 2 * v.dt_s, abs=1e-9)  # switched in the first step beyond 1 s
    v.step()  # the rate loop took POSCTL's zero rates at the end of that step
    assert np.all(v.rate_sp_rad_s == 0.0)
    assert any("-> POSCTL (COM_OBL_RC_ACT 0)" in e for e in v.events)
    assert v.command(176, (1, 6, 0)) == MAV_RESULT_TEMPORARILY_REJECTED  # the last setpoint is stale now


def test_px4_body_rates_are_not_clipped_and_disarmed_plant_is_still(demo_cfg):
    """PX4's mc_rate_control takes an offboard body-rate setpoint as it is: MC_*RATE_MAX do not clip it (they limit
    the attitude controller's output, ``test_px4_attitude_loop_output_is_clipped_to_mc_rate_max``)."""
    v = make_vehicle(demo_cfg, PX4)
    v.set_attitude_target(RATES_ONLY, [1, 0, 0, 0], [10.0, -10.0, 10.0], 0.5)
    v.command(176, (1, 6, 0))
    run_for(v, 0.1)
    assert np.all(v.state.euler_rad == 0.0) and np.all(v.torque_nm == 0.0)  # disarmed: on the ground
    v.command(400, (1, 0))
    v.set_attitude_target(RATES_ONLY, [1, 0, 0, 0], [10.0, -10.0, 10.0], 0.5)
    v.step()
    v.step()
    assert v.rate_sp_rad_s.tolist() == [10.0, -10.0, 10.0]  # 573 deg/s, beyond MC_*RATE_MAX 220/220/200
    assert v.set_param("MC_ROLLRATE_MAX", 90.0)
    v.step()
    assert v.rate_sp_rad_s[0] == 10.0


def test_px4_rate_setpoint_is_tracked(demo_cfg):
    v = make_vehicle(demo_cfg, PX4, armed_at_boot=True, disturbance=None)
    v.set_attitude_target(RATES_ONLY, [1, 0, 0, 0], [0.5, -0.3, 0.4], 0.5)
    v.command(176, (1, 6, 0))
    for _ in range(750):  # 3 s: PX4's yaw (its 2 Hz torque filter, the weak yaw torque) takes about 1 s
        v.set_attitude_target(RATES_ONLY, [1, 0, 0, 0], [0.5, -0.3, 0.4], 0.5)
        v.step()
    assert v.state.body_rates_rad_s == pytest.approx([0.5, -0.3, 0.4], abs=0.03)


def test_px4_attitude_setpoint_is_flown_when_its_roll_and_pitch_rates_are_ignored(demo_cfg):
    """mc_att_control flies the attitude (type_mask bits 0 and 1 set); with the rates given too, the receiver's
    body-rate setpoint, published on every message, is what the rate loop flies (mavlink_receiver.cpp)."""
    q_sp = [np.cos(0.1), np.sin(0.1), 0.0, 0.0]  # roll 0.2 rad
    for mask, roll in ((7, 0.2), (3, 0.2), (0, 0.0)):
        v = make_vehicle(demo_cfg, PX4, armed_at_boot=True, disturbance=None)
        v.set_attitude_target(mask, q_sp, [0, 0, 0], 0.5)
        v.command(176, (1, 6, 0))
        for _ in range(500):
            v.set_attitude_target(mask, q_sp, [0, 0, 0], 0.5)
            v.step()
        assert v.state.euler_rad[0] == pytest.approx(roll, abs=0.01), mask


def test_streams_per_flavor(demo_cfg):
    px4, ap = make_vehicle(demo_cfg, PX4), make_vehicle(demo_cfg, ARDUPILOT)
    assert MSG_ATTITUDE in px4.due_messages() and px4.attitude_streaming
    assert ap.due_messages() == [0, 1] and not ap.attitude_streaming  # heartbeat + SYS_STATUS only
    due, quaternion = [], []
    for _ in range(10):
        px4.step()
        due.append(MSG_ATTITUDE in px4.due_messages())
        quaternion.append(MSG_ATTITUDE_QUATERNION in px4.due_messages())
    assert due == [False, False, True, False, True] * 2  # 100 Hz at dt = 4 ms: every 12, 8, 12, 8 ms
    assert quaternion == [False, False, False, False, True] * 2  # 50 Hz
    assert (
        px4.message_interval_us(MSG_ATTITUDE) == 10_000 and px4.message_interval_us(MSG_ATTITUDE_QUATERNION) == 20_000
    )
    assert ap.set_message_interval(MSG_ATTITUDE, 4000) == MAV_RESULT_ACCEPTED
    ap.step()
    assert MSG_ATTITUDE in ap.due_messages() and MSG_ATTITUDE_QUATERNION not in ap.due_messages()
    assert ap.lockstep_message == MSG_ATTITUDE
    assert ap.set_message_interval(MSG_ATTITUDE_QUATERNION, 20000) == MAV_RESULT_ACCEPTED
    assert ap.set_message_interval(MSG_ATTITUDE, -1) == MAV_RESULT_ACCEPTED
    assert ap.lockstep_message == MSG_ATTITUDE_QUATERNION  # MAVSDK-style clients read the quaternion
    assert ap.set_message_interval(MSG_ATTITUDE_QUATERNION, -1) == MAV_RESULT_ACCEPTED and not ap.attitude_streaming
    assert ap.set_message_interval(141, 100_000) == MAV_RESULT_DENIED  # ALTITUDE: no ap_message (ArduPilot)
    assert ap.set_message_interval(147, 1000) == MAV_RESULT_UNSUPPORTED  # BATTERY_STATUS: not simulated


def test_noise_latency_and_loss_are_seeded(demo_cfg):
    def trace(**kw):
        v = make_vehicle(demo_cfg, PX4, armed_at_boot=True, **kw)
        v.set_attitude_target(RATES_ONLY, [1, 0, 0, 0], [0.5, 0, 0], 0.5)
        v.set_custom_mode(OFFBOARD)
        rows = []
        for _ in range(50):
            v.set_attitude_target(RATES_ONLY, [1, 0, 0, 0], [0.5, 0, 0], 0.5)
            v.step()
            rows.append((v.measured.euler_rad[0], v.state.euler_rad[0], v.drop_outgoing()))
        return np.array(rows)

    a, b, c = trace(noise_deg=1.0, seed=3), trace(noise_deg=1.0, seed=3), trace(noise_deg=1.0, seed=4)
    assert np.array_equal(a, b) and not np.array_equal(a[:, 0], c[:, 0])
    assert 0.005 < np.std(a[:, 0] - a[:, 1]) < 0.04  # ~1 deg of noise
    lag = trace(latency_s=0.02)
    assert np.allclose(lag[5:, 0], lag[:-5, 1], atol=1e-12) and not np.allclose(lag[:, 0], lag[:, 1])  # 5 steps
    lossy = trace(loss_ratio=0.5, seed=1)
    assert 10 < lossy[:, 2].sum() < 40 and np.array_equal(lossy, trace(loss_ratio=0.5, seed=1))


def test_mock_never_imports_the_controller():
    code = (
        "import sys, sitl_mock, sitl_mock.__main__, sitl_mock.server, sitl_mock.wire\n"
        "bad = [m for m in sys.modules if m.startswith('funnelpilot.control')]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, timeout=30)


# --------------------------------------------------------------------------------------------- over the wire


class Mock:
    """A mock subprocess and a pymavlink client (udpin on a free loopback port) talking to it."""

    def __init__(self, flavor: str, *extra: str, clock: str = "--lockstep") -> None:
        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
        port = self.conn.port.getsockname()[1]
        args = ["--flavor", flavor, clock, "--bind", "127.0.0.1:0", "--target", f"127.0.0.1:{port}"]
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "sitl_mock", *args, "--duration", "120", *extra],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        self.start_line = self.proc.stdout.readline()
        match = START_LINE.match(self.start_line)
        assert match, self.start_line
        assert match.group(1) == flavor and int(match.group(5)) == port
        self.mock_port = int(match.group(3))
        self.first_heartbeat = self.recv("HEARTBEAT")  # udpin learns where to send from the first datagram

    def recv(self, kind: str, timeout: float = 2.0, cond=None):
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            msg = self.conn.recv_match(type=kind, blocking=True, timeout=left)
            if msg is not None and (cond is None or cond(msg)):
                return msg
        raise AssertionError(f"no {kind} within {timeout} s")

    def command(self, command: int, *params: float):
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(1, 1, command, 0, *p)
        return self.recv("COMMAND_ACK", cond=lambda m: m.command == command)

    def setpoint(self, rates=(0.0, 0.0, 0.0), thrust: float = 0.5, time_boot_ms: int = 0, mask: int = RATES_ONLY):
        self.conn.mav.set_attitude_target_send(time_boot_ms, 1, 1, mask, [1, 0, 0, 0], *rates, thrust)

    def fly(self, n: int, rates=(0.0, 0.0, 0.0), thrust: float = 0.5) -> list:
        """Answer the newest ATTITUDE with a setpoint, ``n`` times; the ATTITUDE messages answered."""
        seen = []
        for _ in range(n):
            msg = self.recv("ATTITUDE")
            while (newer := self.conn.recv_match(type="ATTITUDE", blocking=False)) is not None:
                msg = newer
            seen.append(msg)
            self.setpoint(rates, thrust, msg.time_boot_ms)
        return seen

    def close(self) -> str:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            out, _ = self.proc.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
        self.conn.close()
        return out


@pytest.mark.parametrize(
    ("flavor", "autopilot", "custom_mode", "force", "params"),
    [
        (
            PX4,
            12,
            POSCTL,
            21196,
            {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0.0, "MC_ROLLRATE_MAX": 220.0, "MC_YAWRATE_MAX": 200.0},
        ),
        (
            ARDUPILOT,
            3,
            0,
            2989,
            {"GUID_OPTIONS": 8.0, "GUID_TIMEOUT": 3.0, "ATC_RATE_R_MAX": 0.0, "ATC_RATE_Y_MAX": 0.0},
        ),
    ],
)
def test_heartbeat_arming_and_params(mock, flavor, autopilot, custom_mode, force, params):
    m = mock(flavor)
    hb = m.first_heartbeat
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert (hb.type, hb.autopilot, hb.custom_mode, hb.mavlink_version) == (2, autopilot, custom_mode, 3)
    assert hb.base_mode & 1 and not hb.base_mode & 128
    ack = m.command(400, 1, force)
    assert ack.result == 0 and (ack.target_system, ack.target_component) == (255, 190)
    assert ack.get_srcComponent() == 1
    assert m.recv("HEARTBEAT", cond=lambda h: h.base_mode & 128).custom_mode == custom_mode
    m.conn.mav.param_request_list_send(1, 1)
    got = {}
    while len(got) < len(params) or not set(params) <= set(got):
        pv = m.recv("PARAM_VALUE")
        got[pv.param_id] = pv.param_value
    assert {k: got[k] for k in params} == pytest.approx(params)
    hover = "MPC_THR_HOVER" if flavor == PX4 else "MOT_THST_HOVER"
    m.conn.mav.param_request_read_send(1, 1, hover.encode(), -1)
    assert m.recv("PARAM_VALUE", cond=lambda p: p.param_id == hover).param_value == pytest.approx(0.5)


def test_px4_offboard_needs_one_setpoint(mock):
    m = mock(PX4, "--armed")  # armed: disarmed, PX4 takes OFFBOARD as the intention (docs/mock.md)
    assert m.command(176, 1, 6).result == 1  # MAV_RESULT_TEMPORARILY_REJECTED
    m.setpoint((0.0, 0.0, 0.0))
    time.sleep(0.01)  # as MAVSDK: the mode change ~10 ms after the first setpoint
    assert m.command(176, 1, 6).result == 0
    assert m.recv("HEARTBEAT", cond=lambda h: h.custom_mode == OFFBOARD).autopilot == 12


def test_message_interval_changes_attitude_rate(mock):
    m = mock(PX4)

    def spacing_ms() -> set:
        t0 = m.recv("ATTITUDE").time_boot_ms
        times = [m.recv("ATTITUDE", cond=lambda a, t0=t0: a.time_boot_ms > t0).time_boot_ms for _ in range(4)]
        return set(np.diff(times))

    assert spacing_ms() <= {8, 12}  # PX4's onboard link streams 100 Hz by default: 12, 8, 12, ... ms at 4 ms steps
    assert m.command(511, 30, 100_000).result == 0
    time.sleep(0.15)
    m.conn.recv_match(type="ATTITUDE", blocking=False)  # drop what was already on the way
    assert spacing_ms() == {100}
    assert m.command(511, 30, 4000).result == 0
    assert 4 in spacing_ms()
    ap = mock(ARDUPILOT)
    assert ap.conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.3) is None  # ArduPilot: nothing unasked
    assert ap.command(511, 30, 4000).result == 0
    assert ap.recv("ATTITUDE", timeout=1.0) is not None


def attitudes_within(m, seconds: float) -> list[int]:
    """time_boot_ms of the ATTITUDEs that come within ``seconds`` of wall time (less than the 0.2 s lockstep
    timeout: a waiting sim sends nothing more)."""
    seen = []
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        msg = m.conn.recv_match(type="ATTITUDE", blocking=True, timeout=left)
        if msg is not None:
            seen.append(msg.time_boot_ms)
    return seen


def test_lockstep_advances_only_with_commands(mock):
    m = mock(PX4)
    assert m.command(511, 30, DT_MS * 1000).result == 0
    seen = m.fly(120)
    steps = np.diff([a.time_boot_ms for a in seen[20:]])
    assert set(steps) == {DT_MS}  # one physics step per command
    last = seen[-1].time_boot_ms
    assert attitudes_within(m, 0.1) == [last + DT_MS]  # the answer to our last command, then nothing: the sim waits
    m.setpoint()
    more = m.fly(20)
    assert more[0].time_boot_ms == last + 2 * DT_MS
    assert set(np.diff([a.time_boot_ms for a in more])) == {DT_MS}


def test_lockstep_drains_a_backlog_of_answers_to_earlier_attitude_messages(mock):
    """A client that answers every ATTITUDE in the order it reads them, echoing their time_boot_ms, with a backlog
    unread (a burst on the wall clock before the lockstep took over, a busy machine): its answers to earlier
    ATTITUDEs are flown but do not step the sim, so the backlog drains and then each answer is to the latest one.
    (Before, each late answer stepped the sim and the backlog stayed: a whole flight measured flew every setpoint
    9 steps late.)"""
    m = mock(PX4, "--speed", "5")
    assert m.command(511, 30, DT_MS * 1000).result == 0
    time.sleep(0.1)  # the wall clock at 5x: about 125 ATTITUDEs queue up unread
    answered = []
    for _ in range(400):
        msg = m.recv("ATTITUDE")
        m.setpoint(time_boot_ms=msg.time_boot_ms)
        answered.append(msg.time_boot_ms)
    assert set(np.diff(answered[-100:])) == {DT_MS}  # in step: each answer brought the next ATTITUDE only
    assert attitudes_within(m, 0.1) == [answered[-1] + DT_MS]  # no backlog left: the answer to the last, then a wait
    summary = m.close()
    late = int(re.search(r"late_answers=(\d+)", summary).group(1))
    assert late > 0


def test_constant_rate_setpoint_moves_the_attitude(mock):
    m = mock(PX4)
    for msg_id in (30, 83):
        assert m.command(511, msg_id, DT_MS * 1000).result == 0
    assert m.command(400, 1).result == 0
    m.setpoint((0.5, -0.3, 0.4))
    assert m.command(176, 1, 6).result == 0
    seen = m.fly(250, (0.5, -0.3, 0.4))  # 1 s of sim time
    end = seen[-1]
    assert end.roll > 0.3 and end.pitch < -0.15 and end.yaw > 0.2
    assert [end.rollspeed, end.pitchspeed, end.yawspeed] == pytest.approx([0.5, -0.3, 0.4], abs=0.1)
    target = m.recv("ATTITUDE_TARGET")
    assert target.type_mask == RATES_ONLY and target.thrust == pytest.approx(0.5)
    assert [target.body_roll_rate, target.body_pitch_rate, target.body_yaw_rate] == pytest.approx([0.5, -0.3, 0.4])
    m.fly(3, (10.0, 0.0, 0.0))
    fast = m.recv("ATTITUDE_TARGET", cond=lambda t: t.body_roll_rate > 1.0)
    assert fast.body_roll_rate == pytest.approx(10.0)  # flown as sent: MC_ROLLRATE_MAX (220 deg/s) does not clip it


def test_px4_offboard_loss_failsafe(mock):
    m = mock(PX4, "--speed", "5")
    for msg_id in (30, 83):
        assert m.command(511, msg_id, DT_MS * 1000).result == 0
    m.command(400, 1)
    m.setpoint((0.3, 0.0, 0.0))
    assert m.command(176, 1, 6).result == 0
    seen = m.fly(50, (0.3, 0.0, 0.0))
    t_last = seen[-1].time_boot_ms  # the sim time at which our last setpoint arrived
    zero = m.recv("ATTITUDE_TARGET", timeout=5.0, cond=lambda t: t.time_boot_ms > t_last and t.body_roll_rate == 0)
    assert 1000 <= zero.time_boot_ms - t_last <= 1000 + 3 * DT_MS  # COM_OF_LOSS_T = 1 s of sim time
    # COM_OBL_RC_ACT 0, PX4's default: Position mode
    assert m.recv("HEARTBEAT", timeout=3.0, cond=lambda h: h.custom_mode != OFFBOARD).custom_mode == POSCTL


def test_ardupilot_obeys_setpoints_only_in_guided(mock):
    m = mock(ARDUPILOT)
    for msg_id in (30, 83):
        assert m.command(511, msg_id, DT_MS * 1000).result == 0
    assert m.command(400, 1).result == 0
    seen = m.fly(60, (0.5, 0.0, 0.0))  # STABILIZE: ignored
    target = m.recv("ATTITUDE_TARGET")
    assert target.body_roll_rate == 0.0 and abs(seen[-1].roll) < 0.02
    assert m.command(176, 1, 4).result == 0  # GUIDED
    assert m.recv("HEARTBEAT", cond=lambda h: h.custom_mode == 4).autopilot == 3
    seen = m.fly(150, (0.5, 0.0, 0.0))
    assert seen[-1].rollspeed == pytest.approx(0.5, abs=0.1) and seen[-1].roll > 0.15
    assert m.recv("ATTITUDE_TARGET").body_roll_rate == pytest.approx(0.5)


def test_sigterm_and_duration_exit_cleanly(mock, tmp_path):
    m = mock(PX4)
    m.proc.send_signal(signal.SIGTERM)
    m.proc.wait(timeout=5)  # one signal only: close() would send a second one to a mock still shutting down
    out = m.close()
    assert m.proc.returncode == 0 and "stopped (SIGTERM)" in out
    log = tmp_path / "flown.csv"
    done = subprocess.run(
        [sys.executable, "-m", "sitl_mock", "--flavor", ARDUPILOT, "--bind", "127.0.0.1:0", "--target", "none"]
        + ["--duration", "0.4", "--speed", "8", "--armed", "--log", str(log)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=20,
    )
    assert done.returncode == 0, done.stderr
    assert "stopped (duration) t=0.400 s steps=100" in done.stdout.splitlines()[-1]
    rows = log.read_text().splitlines()
    header = rows[0].split(",")
    assert len(rows) == 101 and header[0] == "t_s" and "delta_roll_rad_s2" in header and "d_x_nm" in header
    last = dict(zip(header, rows[-1].split(",")))
    assert float(last["t_s"]) == pytest.approx(0.396) and float(last["d_y_nm"]) != 0.0


def test_settings_overrides_are_validated(demo_cfg):
    with pytest.raises(ValueError, match="unknown px4 parameter"):
        make_vehicle(demo_cfg, PX4, params={"GUID_OPTIONS": 0})
    v = make_vehicle(demo_cfg, ARDUPILOT, params={"GUID_TIMEOUT": 0.5})
    assert v.param("GUID_TIMEOUT") == 0.5
    assert replace(v.settings, seed=2).seed == 2
    assert px4_custom_mode(4, 3) == AUTO_LOITER


def test_unused_command_params_may_be_nan(demo_cfg):
    """MAVSDK fills the params it does not use with NaN (MAVLink's "unused"): no crash, NaN reads as 0."""
    nan = float("nan")
    denied, unsupported = 2, 3  # MAV_RESULT_DENIED, MAV_RESULT_UNSUPPORTED
    v = make_vehicle(demo_cfg, PX4)
    assert v.command(400, (1, nan, nan, nan, nan, nan, nan)) == MAV_RESULT_ACCEPTED and v.armed
    assert v.set_attitude_target(RATES_ONLY, [1, 0, 0, 0], [0.3, 0, 0], 0.5) is False
    assert v.command(176, (1, 6, 0, nan, nan, nan, nan)) == MAV_RESULT_ACCEPTED and v.custom_mode == OFFBOARD
    assert v.command(176, (129, 4, 3, nan, nan, nan, nan)) == MAV_RESULT_ACCEPTED and v.custom_mode == AUTO_LOITER
    # no CUSTOM_MODE_ENABLED and no base-mode flag: PX4's Commander picks no mode, ACCEPTED, nothing changes
    assert v.command(176, (nan, 6, 0)) == MAV_RESULT_ACCEPTED and v.custom_mode == AUTO_LOITER
    assert v.command(511, (30, nan, nan)) == denied  # an interval must be given
    assert v.command(511, (nan, 1e6, nan)) == unsupported  # id 0 (HEARTBEAT) is not a stream
    assert v.command(400, (nan, nan)) == denied and v.armed  # arming needs param1 0 or 1
    assert v.command(400, (0, nan, nan, nan, nan, nan, nan)) == MAV_RESULT_ACCEPTED and not v.armed


def test_mavsdk_style_commands_over_the_wire(mock):
    m = mock(PX4)
    nan = float("nan")
    m.conn.mav.command_long_send(1, 1, 512, 0, 148, nan, nan, nan, nan, nan, nan)  # REQUEST_MESSAGE
    assert m.recv("COMMAND_ACK", cond=lambda a: a.command == 512).result == 0
    assert m.recv("AUTOPILOT_VERSION").capabilities & 64  # MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    assert m.command(400, 1, nan, nan, nan, nan, nan, nan).result == 0
    assert m.command(512, nan, nan, nan, nan, nan, nan, nan).result == 0  # id "0": a HEARTBEAT
    assert m.command(511, 30, nan, nan, nan, nan, nan, nan).result == 2  # DENIED, and the mock lives on
    assert m.recv("HEARTBEAT", cond=lambda h: h.base_mode & 128).autopilot == 12


def test_fast_telemetry_frames_are_pymavlinks_bytes(demo_cfg):
    """ATTITUDE, ATTITUDE_QUATERNION and ATTITUDE_TARGET (rates flown, and an attitude flown) packed by
    ``Codec.telemetry_frame``: byte for byte pymavlink's frames, sequence numbers included, over random states."""
    from sitl_mock.protocol import MSG_ATTITUDE, MSG_ATTITUDE_QUATERNION, MSG_ATTITUDE_TARGET
    from sitl_mock.wire import Codec

    rng = np.random.default_rng(5)
    v = make_vehicle(demo_cfg, PX4, armed_at_boot=True)
    fast, slow = Codec(1, PX4), Codec(1, PX4)
    fast.mav.seq = slow.mav.seq = 250  # through the wrap at 255
    for k in range(60):
        if k == 30:  # fly an attitude: ATTITUDE_TARGET carries its q and type_mask 0
            v.command(176, (1, 6, 0))
        q = rng.normal(size=4)
        v.set_attitude_target(0 if k >= 30 else 128, q / np.linalg.norm(q), rng.normal(size=3), rng.uniform())
        v.step()
        v.measured = type(v.measured)(rng.uniform(-3.0, 3.0, 3), rng.normal(0.0, 2.0, 3) * (k % 7 != 0))
        for msg_id in (MSG_ATTITUDE, MSG_ATTITUDE_QUATERNION, MSG_ATTITUDE_TARGET):
            assert fast.telemetry_frame(v, msg_id) == slow.pack(slow.telemetry(v, msg_id)), (k, msg_id)
    assert fast.mav.seq == slow.mav.seq
    assert v.in_offboard and v.target.attitude_q is not None


@pytest.mark.parametrize("kind", ["torque", "acceleration"])
def test_log_truth_of_many_rows_at_once_equals_row_by_row(demo_cfg, kind):
    """The mock computes its log's true d and Delta 32 rows at a time on (3, K) arrays while the client computes:
    the same values as ``with_truth`` row by row (1e-12), for torque and acceleration disturbances, over steps
    with rate setpoints up to the rate limits."""
    import copy

    cfg = copy.deepcopy(demo_cfg)
    cfg["scenario"]["disturbance_kind"] = kind
    v = make_vehicle(cfg, PX4, armed_at_boot=True)
    v.set_attitude_target(128, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5)
    v.command(176, (1, 6, 0))  # OFFBOARD, with a setpoint streaming
    assert v.in_offboard
    rng = np.random.default_rng(3)
    records = []
    for k in range(40):
        v.set_attitude_target(128, (1.0, 0.0, 0.0, 0.0), rng.normal(0.0, 1.0 if k % 5 else 30.0, 3), 0.5)
        records.append(v.step())
    one_by_one = [v.with_truth(r) for r in records]
    together = v.with_truth_many(records)
    assert len(together) == len(records)
    for a, b in zip(one_by_one, together):
        assert (a.t_s, a.armed, a.custom_mode) == (b.t_s, b.armed, b.custom_mode)
        np.testing.assert_allclose(b.disturbance_nm, a.disturbance_nm, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(b.delta_rad_s2, a.delta_rad_s2, rtol=1e-12, atol=1e-12)
    deltas = np.array([r.delta_rad_s2 for r in together])
    assert np.ptp(deltas, axis=0).min() > 0.0 and np.abs(np.array([r.torque_nm for r in records])).max() > 0.1


def test_lockstep_log_rows_wait_for_a_batch_with_a_fast_client_and_trickle_out_for_a_slow_one(demo_cfg, tmp_path):
    """With a client answering within the poll the CSV rows are written ``LOCKSTEP_LOG_ROWS`` at a time (between
    steps, a row each cost every step 8-16 us); a slow client's waits write them as they go; the exit writes the
    rest. Every row reaches the file, in order, with its truth."""
    import io

    from sitl_mock import server as mock_server

    def server_with_rows(n: int, path: Path) -> mock_server.MockServer:
        v = make_vehicle(demo_cfg, PX4, armed_at_boot=True)
        options = mock_server.ServerOptions(bind=("127.0.0.1", 0), target=None, lockstep=True, log_path=str(path))
        srv = mock_server.MockServer(v, options, err=io.StringIO())
        srv._pending.extend(v.step() for _ in range(n))
        return srv

    def rows_in(path: Path) -> int:
        srv_log._log._file.flush()
        return len(path.read_text().splitlines()) - 1

    batch = mock_server.LOCKSTEP_LOG_ROWS
    path = tmp_path / "fast.csv"
    srv_log = server_with_rows(batch - 1, path)
    srv_log._wait(0.0, spin_s=1e-3)  # a fast client: not yet a batch
    assert rows_in(path) == 0
    srv_log._pending.append(srv_log.vehicle.step())
    srv_log._wait(0.0, spin_s=1e-3)
    assert rows_in(path) == batch and not srv_log._pending
    path = tmp_path / "slow.csv"
    srv_log = server_with_rows(mock_server.TRUTH_CHUNK - 1, path)
    srv_log._wait(0.0, spin_s=0.0)  # a slow client: rows go out a chunk at a time while it computes
    assert rows_in(path) == 0
    srv_log._pending.extend(srv_log.vehicle.step() for _ in range(2))
    srv_log._wait(0.0, spin_s=0.0)
    assert rows_in(path) == mock_server.TRUTH_CHUNK + 1
    srv_log._pending.extend(srv_log.vehicle.step() for _ in range(3))
    srv_log._flush_log()  # what the exit does
    srv_log._log.close()
    lines = path.read_text().splitlines()
    assert len(lines) == 1 + mock_server.TRUTH_CHUNK + 4
    t = [float(line.split(",")[0]) for line in lines[1:]]
    assert t == sorted(t) and all("nan" not in line for line in lines[1:])


def test_a_disturbance_that_fails_in_flight_stops_the_mock_naming_its_key(demo_cfg, tmp_path):
    """A disturbance valid at t = 0 that cannot be evaluated later (sqrt of a negative number from t = 0.5 s) ends
    the mock with status 2 and a message naming the config key, the text and the time; the log holds every step
    flown before it. Armed at boot, so that every step flies the disturbance (a disarmed mock evaluates it only for
    the log's truth and ahead of a step, which in real time depends on when it waits: the stop came at 0.500 or 0.508
    under load)."""
    import copy
    import json

    cfg = copy.deepcopy(demo_cfg)
    cfg["scenario"]["disturbance"] = ["0.05*sqrt(0.5 - t)", "0.0", "0.0"]
    (tmp_path / "c.json").write_text(json.dumps(cfg))
    log = tmp_path / "m.csv"
    out = subprocess.run(
        [sys.executable, "-m", "sitl_mock", "--config", str(tmp_path / "c.json"), "--duration", "2"]
        + ["--speed", "20", "--armed", "--bind", "127.0.0.1:0", "--target", "none", "--log", str(log)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert out.returncode == 2
    assert re.search(
        r"sitl_mock: error at t=0\.50\d s: scenario\.disturbance\[0\]: cannot evaluate '0\.05\*sqrt\(0\.5 - t\)'",
        out.stderr,
    ), out.stderr
    times = [float(line.split(",")[0]) for line in log.read_text().splitlines()[1:]]
    assert times[0] == 0.0 and 0.49 <= times[-1] < 0.5 and len(times) == round(times[-1] / 0.004) + 1
