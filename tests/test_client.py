"""The offboard client over real loopback UDP.

Two autopilots stand on the other end: a tiny fake written here with pymavlink (a thread; first-order body-rate
loop plus the Euler kinematics, lockstep on the client's setpoints), and the project's mock ``sitl_mock`` (a
subprocess, both flavours) when it is present.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import select
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from funnelpilot.control.interface import PARAMS as INTERFACE_PARAMS
from funnelpilot.mavlink import codec
from funnelpilot.mavlink.client import OffboardClient, fly
from funnelpilot.mavlink.flight import CSV_COLUMNS, AutopilotNotFoundError, ClientError, OffboardSettings, StopReason
from funnelpilot.types import Reference
from funnelpilot.vehicle.kinematics import body_to_euler_rates

mavlink = codec.MAVLINK
ROOT = Path(__file__).resolve().parents[1]
MOCK_PRESENT = (ROOT / "sitl_mock" / "__main__.py").exists()

DEG = math.pi / 180.0


# --------------------------------------------------------------------------------------------------- helpers


def demo_config() -> dict:
    from funnelpilot.config import load_config

    return load_config(None)


def demo_law(cfg: dict):
    from funnelpilot.scenario import build_law

    return build_law(cfg)


def demo_reference(cfg: dict):
    from funnelpilot.scenario import ReferenceSignal

    return ReferenceSignal(cfg["scenario"]["reference_deg"])


def constant_reference(euler_deg) -> callable:
    r = np.asarray(euler_deg, dtype=float) * DEG
    return lambda t: Reference(r, np.zeros(3), np.zeros(3))


def fast_settings(cfg: dict | None = None, **overrides) -> OffboardSettings:
    base = dict(heartbeat_timeout_s=5.0, command_timeout_s=0.5, prestream_s=0.3, mode_retry_delay_s=0.1)
    base.update(overrides)
    return OffboardSettings.from_config(cfg or demo_config(), **base)


class _Sink:
    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.addr: tuple[str, int] | None = None

    def write(self, buf: bytes) -> None:
        if self.addr is not None:
            with contextlib.suppress(OSError):
                self.sock.sendto(bytes(buf), self.addr)


#: The parameters the fake answers: the interface's (their defaults) and the hover thrust the client reports.
FAKE_PARAMS = {
    "px4": {**INTERFACE_PARAMS["px4"], "MPC_THR_HOVER": 0.5},
    "ardupilot": {**INTERFACE_PARAMS["ardupilot"], "MOT_THST_HOVER": 0.39},
}


class FakeAutopilot:
    """A minimal PX4 / ArduPilot over UDP: streams ATTITUDE, answers commands, flies body-rate setpoints.

    Plant: omega_dot = (omega_sp - omega) / T + d, Theta_dot = Gamma omega; omega_sp = 0 outside the offboard
    mode. Lockstep: after each ATTITUDE it waits (up to 50 ms) for a setpoint before the next physics step.

    The fake owns its thread (``start``, ``join``, ``stop``) rather than being a ``threading.Thread``: a subclass
    of the standard library's class shares its namespace, and Python 3.13's ``Thread`` keeps its own handle in
    ``_handle``, the name of the fake's dispatch method (and its subclasses').
    """

    def __init__(
        self,
        flavor: str,
        target: tuple[str, int],
        *,
        dt_s: float = 0.004,
        time_constant_s=(0.06, 0.08, 0.25),
        disturbance=lambda t: np.array([0.5 * math.sin(1.3 * t), 0.4 * math.cos(0.9 * t), 0.1]),
        mode_reply: int = codec.MAV_RESULT_ACCEPTED,
        arm_reply: int = codec.MAV_RESULT_ACCEPTED,
        guid_options: int = 8,
        initial_euler_deg=(0.0, 0.0, 0.0),
        boot_s: float = 7.0,
        position: bool = True,
    ) -> None:
        self._thread = threading.Thread(target=self.run, name=f"fake-{flavor}", daemon=True)
        self.flavor = flavor
        #: stream LOCAL_POSITION_NED when asked: a vehicle held at 10 m (its height does not move), as on a rig
        self.position = position
        self.position_interval_s: float | None = None
        self._next_position = 0.0
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sink = _Sink(self.sock)
        self.sink.addr = target
        self.mav = mavlink.MAVLink(self.sink, srcSystem=1, srcComponent=1)
        self.gcs = mavlink.MAVLink(self.sink, srcSystem=255, srcComponent=190)
        self.parser = mavlink.MAVLink(None)
        self.dt = dt_s
        self.t_r = np.asarray(time_constant_s, dtype=float)
        self.disturbance = disturbance
        self.mode_reply = mode_reply
        self.arm_reply = arm_reply
        self.guid_options = guid_options
        self.euler = np.asarray(initial_euler_deg, dtype=float) * DEG
        self.omega = np.zeros(3)
        self.omega_sp = np.zeros(3)
        self.t = boot_s
        self.custom_mode = codec.px4_custom_mode(codec.PX4_MAIN_MODE_POSCTL) if flavor == "px4" else 0
        self.armed = False
        self.interval_s = 0.02 if flavor == "px4" else None  # PX4 streams ATTITUDE at boot, ArduPilot when asked
        self.commands: list[tuple[int, list[float]]] = []
        self.setpoints = 0
        self.stopped = threading.Event()
        #: (sim time in offboard and armed [s], action(fake)) still to run, by the fake's own loop
        self._scheduled: list[tuple[float, Callable[[FakeAutopilot], None]]] = []
        self._offboard_since: float | None = None
        self._got_setpoint = False
        self._next_attitude = self.t
        self._next_heartbeat = self.t

    # -- test hooks
    def take_mode(self, custom_mode: int) -> None:
        """The pilot switches mode; the next heartbeat shows it at once."""
        self.custom_mode = custom_mode
        self._next_heartbeat = self.t

    def after_offboard(self, sim_s: float, action: Callable[[FakeAutopilot], None]) -> None:
        """Run ``action(self)`` in the fake's loop once it has flown ``sim_s`` of sim time offboard and armed: at a
        sim time, whatever the machine's load (a test thread that waits for it may wake up late)."""
        self._scheduled.append((sim_s, action))

    def start(self) -> None:
        self._thread.start()

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)

    def stop(self) -> None:
        self.stopped.set()
        self.join(2.0)
        self.sock.close()

    @property
    def offboard(self) -> bool:
        return codec.is_offboard_mode(self.flavor, self.custom_mode)

    # -- the loop
    def run(self) -> None:
        try:
            while not self.stopped.is_set():
                self._step()
        except OSError:
            pass

    def _step(self) -> None:
        if self.offboard and self.armed:
            if self._offboard_since is None:
                self._offboard_since = self.t
            for entry in [e for e in self._scheduled if self.t >= self._offboard_since + e[0] - 1e-9]:
                self._scheduled.remove(entry)
                entry[1](self)
            if self.stopped.is_set():
                return
        sent_attitude = False
        if self.t >= self._next_heartbeat:
            self._next_heartbeat = self.t + 1.0
            base = codec.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (codec.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
            autopilot = codec.MAV_AUTOPILOT_PX4 if self.flavor == "px4" else codec.MAV_AUTOPILOT_ARDUPILOTMEGA
            self.gcs.send(self.gcs.heartbeat_encode(mavlink.MAV_TYPE_GCS, codec.MAV_AUTOPILOT_INVALID, 0, 0, 4))
            self.mav.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, autopilot, base, self.custom_mode, 4))
        if self.interval_s is not None and self.t >= self._next_attitude - 1e-9:
            self._next_attitude += self.interval_s
            e, w = self.euler, self.omega
            t_ms = int(round(self.t * 1000))
            self.mav.send(self.mav.attitude_encode(t_ms, e[0], e[1], e[2], w[0], w[1], w[2]))
            sent_attitude = True
        if self.position_interval_s is not None and self.t >= self._next_position - 1e-9:
            self._next_position += self.position_interval_s
            self.mav.send(self.mav.local_position_ned_encode(int(round(self.t * 1000)), 0.0, 0.0, -10.0, 0.0, 0.0, 0.0))
        self._got_setpoint = False
        deadline = time.monotonic() + (0.05 if sent_attitude else self.dt)
        while not self.stopped.is_set():
            remaining = deadline - time.monotonic()
            if remaining <= 0 or (sent_attitude and self._got_setpoint):
                break
            ready, _, _ = select.select([self.sock], [], [], remaining)
            if ready:
                self._receive()
        self._physics()

    def _receive(self) -> None:
        data, addr = self.sock.recvfrom(65535)
        for msg in self.parser.parse_buffer(data) or []:
            self._handle(msg)

    def _physics(self) -> None:
        n = 4
        h = self.dt / n
        if not (self.offboard and self.armed):  # on the ground or held by the autopilot: still
            self.t += self.dt
            return
        for _ in range(n):
            omega_dot = (self.omega_sp - self.omega) / self.t_r + self.disturbance(self.t)
            self.euler = self.euler + h * body_to_euler_rates(self.euler, self.omega)
            self.omega = self.omega + h * omega_dot
            self.t += h
        self.euler[2] = (self.euler[2] + math.pi) % (2 * math.pi) - math.pi

    def _ack(self, command: int, result: int) -> None:
        self.mav.send(self.mav.command_ack_encode(command, result, 0, 0, 245, 191))

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "SET_ATTITUDE_TARGET":
            self.omega_sp = np.array([msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate])
            self.setpoints += 1
            self._got_setpoint = True
        elif kind == "COMMAND_LONG":
            params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
            self.commands.append((msg.command, params))
            if msg.command == codec.MAV_CMD_SET_MESSAGE_INTERVAL:
                if int(params[0]) == codec.MSG_ID_ATTITUDE:
                    self.interval_s = params[1] * 1e-6
                    self._next_attitude = self.t
                elif int(params[0]) == codec.MSG_ID_LOCAL_POSITION_NED and self.position:
                    self.position_interval_s = params[1] * 1e-6
                    self._next_position = self.t
                self._ack(msg.command, codec.MAV_RESULT_ACCEPTED)
            elif msg.command == codec.MAV_CMD_DO_SET_MODE:
                wanted = (
                    codec.px4_custom_mode(int(params[1]), int(params[2])) if self.flavor == "px4" else int(params[1])
                )
                result = self.mode_reply if codec.is_offboard_mode(self.flavor, wanted) else codec.MAV_RESULT_ACCEPTED
                if result == codec.MAV_RESULT_ACCEPTED:
                    self.custom_mode = wanted
                    self._next_heartbeat = self.t
                else:
                    self.mav.send(self.mav.statustext_encode(4, b"offboard not allowed in this test"))
                self._ack(msg.command, result)
            elif msg.command == codec.MAV_CMD_COMPONENT_ARM_DISARM:
                if self.arm_reply == codec.MAV_RESULT_ACCEPTED:
                    self.armed = params[0] == 1.0
                self._ack(msg.command, self.arm_reply)
            else:
                self._ack(msg.command, codec.MAV_RESULT_UNSUPPORTED)
        elif kind == "PARAM_REQUEST_READ" and msg.param_id == "GUID_OPTIONS":
            self.mav.send(self.mav.param_value_encode(b"GUID_OPTIONS", float(self.guid_options), 6, 900, 123))
        elif kind == "PARAM_REQUEST_READ" and msg.param_id in FAKE_PARAMS[self.flavor]:
            value = float(FAKE_PARAMS[self.flavor][msg.param_id])  # the autopilot's defaults
            self.mav.send(self.mav.param_value_encode(msg.param_id.encode(), value, 9, 900, 124))


def _client_and_fake(flavor: str, settings: OffboardSettings, cls=None, **fake_kw):
    client = OffboardClient("udpin:127.0.0.1:0", settings).open()
    fake = (cls or FakeAutopilot)(flavor, client.local_address(), **fake_kw)
    fake.start()
    return client, fake


def _fly_fake(
    flavor: str, duration_s: float = 3.0, *, settings=None, during=None, schedule=(), log_path=None, **fake_kw
):
    """Fly the fake; ``during(fake)`` runs in a thread, ``schedule``'s (sim s, action) in the fake's own loop."""
    cfg = demo_config()
    settings = settings or fast_settings(cfg)
    client, fake = _client_and_fake(flavor, settings, **fake_kw)
    for sim_s, action in schedule:
        fake.after_offboard(sim_s, action)
    if during is not None:
        threading.Thread(target=during, args=(fake,), daemon=True).start()
    try:
        result = client.fly(demo_law(cfg), demo_reference(cfg), duration_s, arm=True, log_path=log_path)
    finally:
        client.close()
        fake.stop()
    return result, fake


def _wait_offboard_for(fake: FakeAutopilot, sim_s: float) -> None:
    """Block until the fake has flown ``sim_s`` of sim time in the offboard mode and armed."""
    deadline = time.monotonic() + 20.0
    while not (fake.offboard and fake.armed) and time.monotonic() < deadline:
        time.sleep(0.002)
    start = fake.t
    while fake.t < start + sim_s and time.monotonic() < deadline:
        time.sleep(0.002)


def _assert_tracked(result, max_error_deg: float = 3.0) -> None:
    assert result.engaged
    assert np.all(result.funnel_ratio_max < 1.0), result.funnel_ratio_max
    assert np.max(np.abs(result.e)) < max_error_deg * DEG
    assert not result.widened.any()
    assert result.rejected == 0 and result.out_of_order == 0
    assert result.latency_ms_median < 20.0


# ---------------------------------------------------------------------------------------- against the fake


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_fake_flight_engages_and_tracks(flavor, tmp_path):
    result, fake = _fly_fake(flavor, 3.0, log_path=tmp_path / "flight.tlog")
    assert result.autopilot == flavor
    assert result.stop_reason is StopReason.DURATION, result.message
    _assert_tracked(result)
    n = result.t.size
    assert 700 <= n <= 751  # 3 s at 250 Hz
    assert result.t[0] == 0.0 and result.t[-1] == pytest.approx(3.0, abs=0.01)
    for name in ("euler", "reference", "e", "theta_b", "u", "delta_hat", "omega_sp"):
        assert getattr(result, name).shape == (n, 3)
    assert result.commands_out >= n and result.attitude_in >= n
    assert result.gaps == 0
    assert "accepted" in result.handback
    # handed back to a mode that holds the position without RC sticks (ArduPilot's GUIDED holds its stopping point)
    hold = codec.PX4_AUTO_LOITER if flavor == "px4" else codec.ARDUPILOT_MODE_GUIDED
    assert fake.custom_mode == hold, codec.mode_name(flavor, fake.custom_mode)
    # the USDE sees the disturbance (0.1-0.5 rad/s^2 plus the rate-loop model error) and stays bounded
    assert np.all(np.isfinite(result.delta_hat)) and 0.05 < np.max(np.abs(result.delta_hat)) < 2.0
    commands = [c for c, _ in fake.commands]
    assert commands[0] == codec.MAV_CMD_SET_MESSAGE_INTERVAL
    assert codec.MAV_CMD_DO_SET_MODE in commands and codec.MAV_CMD_COMPONENT_ARM_DISARM in commands
    # the .tlog reads back in pymavlink with both directions; the .csv has one row per step
    log = mavutil.mavlink_connection(str(tmp_path / "flight.tlog"))
    kinds: dict[str, int] = {}
    sent: list[str] = []
    while (msg := log.recv_match()) is not None:
        kinds[msg.get_type()] = kinds.get(msg.get_type(), 0) + 1
        if msg.get_srcSystem() == 245 and msg.get_type() in ("NAMED_VALUE_FLOAT", "SET_ATTITUDE_TARGET"):
            sent.append(msg.get_type())
    assert kinds["ATTITUDE"] >= n and kinds["SET_ATTITUDE_TARGET"] >= n
    assert kinds.get("NAMED_VALUE_FLOAT", 0) >= 4 * 10  # 4 values at ~5 Hz for 3 s
    # one NAMED_VALUE_FLOAT after a command at most: the four of a telemetry step are spread over four steps
    assert not any(a == b == "NAMED_VALUE_FLOAT" for a, b in zip(sent, sent[1:]))
    assert kinds["COMMAND_ACK"] >= 2 and kinds["HEARTBEAT"] >= 2
    rows = (tmp_path / "flight.csv").read_text().splitlines()
    assert rows[0].split(",") == CSV_COLUMNS and len(rows) == n + 1
    table = np.array([[float(x) for x in r.split(",")] for r in rows[1:]])
    col = {name: i for i, name in enumerate(CSV_COLUMNS)}
    assert np.array_equal(table[:, col["t"]], result.t)  # the same values as the flight's result, to the bit
    for name in ("e", "theta_b", "delta_hat", "u", "omega_sp"):
        block = table[:, [col[f"{name}_{a}"] for a in ("roll", "pitch", "yaw")]]
        assert np.array_equal(block, getattr(result, name)), name
    # each row's time_boot_ms is its ATTITUDE's: engagement's autopilot time plus t
    assert np.array_equal(table[:, col["time_boot_ms"]], np.rint((result.t0_s + result.t) * 1000.0))


def test_fake_widened_funnel_is_reported():
    cfg = demo_config()
    client, fake = _client_and_fake("px4", fast_settings(cfg), initial_euler_deg=(0.0, 0.0, 0.0))
    try:
        result = client.fly(demo_law(cfg), constant_reference([25.0, 0.0, 0.0]), 2.0, arm=True)
    finally:
        client.close()
        fake.stop()
    assert result.stop_reason is StopReason.DURATION
    assert result.widened_axes == ["roll"]
    assert abs(result.e[-1, 0]) < 5 * DEG  # converging towards the step


class SlowHeartbeatAutopilot(FakeAutopilot):
    """Accepts DO_SET_MODE into offboard, and then, as a real autopilot may, sends one HEARTBEAT that still shows
    the old mode (it was built before the switch); the new mode shows only at the next 1 Hz HEARTBEAT, or never
    (``switches=False``: an autopilot whose ACK said more than it did)."""

    def __init__(self, *args, switches: bool = True, **kw) -> None:
        super().__init__(*args, **kw)
        self.switches = switches
        self.first_offboard_heartbeat_t: float | None = None

    def _handle(self, msg) -> None:
        if msg.get_type() == "COMMAND_LONG" and msg.command == codec.MAV_CMD_DO_SET_MODE and msg.param2 == 6:
            self.commands.append((msg.command, [msg.param1, msg.param2, msg.param3]))
            self._ack(msg.command, codec.MAV_RESULT_ACCEPTED)
            base, px4 = codec.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, codec.MAV_AUTOPILOT_PX4
            self.mav.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, px4, base, self.custom_mode, 4))
            if self.switches:
                self.custom_mode = codec.px4_custom_mode(int(msg.param2), int(msg.param3))
            return
        super()._handle(msg)

    def _step(self) -> None:
        if self.t >= self._next_heartbeat and self.offboard and self.first_offboard_heartbeat_t is None:
            self.first_offboard_heartbeat_t = self.t
        super()._step()


def test_fake_control_engages_on_the_mode_ack_before_the_heartbeat_shows_it():
    """MAVSDK's offboard start returns on the ACK; so does the client's: it engages on the next ATTITUDE, not up to
    1 s later at the next HEARTBEAT, and lets pass the one HEARTBEAT built before the switch."""
    result, fake = _fly_fake("px4", 3.0, cls=SlowHeartbeatAutopilot)
    assert result.stop_reason is StopReason.DURATION, result.message
    assert fake.first_offboard_heartbeat_t is not None
    assert result.t0_s < fake.first_offboard_heartbeat_t - 0.2, (result.t0_s, fake.first_offboard_heartbeat_t)


def test_fake_mode_accepted_but_never_shown_ends_the_flight():
    """An ACK that the HEARTBEATs never confirm: the first old-mode HEARTBEAT passes (it may predate the switch),
    the second ends the flight as mode-left, and nothing is fought for."""
    result, fake = _fly_fake("px4", 30.0, cls=SlowHeartbeatAutopilot, switches=False)
    assert result.stop_reason is StopReason.MODE_LEFT, result.message
    assert "accepted, but the autopilot is in POSCTL" in result.message
    assert result.engaged and result.t[-1] < 2.5
    assert not fake.offboard


class SlowIntervalAutopilot(FakeAutopilot):
    """Streams ATTITUDE at its default 50 Hz for 0.2 s of its clock after SET_MESSAGE_INTERVAL arrives, then at the
    requested rate, and only then acknowledges (an autopilot busy at boot)."""

    def __init__(self, *args, **kw) -> None:
        super().__init__(*args, **kw)
        self._interval_due: tuple[float, float, int] | None = None

    def _handle(self, msg) -> None:
        if (
            msg.get_type() == "COMMAND_LONG"
            and msg.command == codec.MAV_CMD_SET_MESSAGE_INTERVAL
            and int(msg.param1) == codec.MSG_ID_ATTITUDE
        ):
            self._interval_due = (self.t + 0.2, msg.param2 * 1e-6, msg.command)
            return
        super()._handle(msg)

    def _step(self) -> None:
        if self._interval_due is not None and self.t >= self._interval_due[0]:
            _, self.interval_s, command = self._interval_due
            self._interval_due = None
            self._next_attitude = self.t
            self._ack(command, codec.MAV_RESULT_ACCEPTED)
        super()._step()


def test_fake_stream_at_its_old_rate_before_the_request_is_answered_is_no_gap():
    """``gaps`` counts steps longer than 3 periods of the requested rate: the default 50 Hz stream before the
    autopilot has answered SET_MESSAGE_INTERVAL (20 ms steps, 12 ms at 250 Hz) is not a gap."""
    settings = fast_settings(demo_config(), command_timeout_s=2.0)
    result, fake = _fly_fake("px4", 2.0, settings=settings, cls=SlowIntervalAutopilot)
    assert result.stop_reason is StopReason.DURATION, result.message
    assert fake.interval_s == pytest.approx(0.004)  # the request took effect, 0.2 s late
    assert result.gaps == 0


def test_fake_mode_taken_away():
    taken_at = []

    def pilot(fake):
        taken_at.append(fake.t)
        fake.take_mode(codec.px4_custom_mode(codec.PX4_MAIN_MODE_POSCTL))

    result, fake = _fly_fake("px4", 30.0, schedule=[(1.0, pilot)])
    assert result.stop_reason is StopReason.MODE_LEFT
    assert "POSCTL" in result.message
    # the HEARTBEAT that shows POSCTL goes out at once: nothing is flown after it
    assert result.engaged and result.t[-1] > 0.5
    assert taken_at[0] - 0.02 < result.t0_s + result.t[-1] < taken_at[0] + 1e-9
    assert "pilot" in result.handback
    assert fake.custom_mode == codec.px4_custom_mode(codec.PX4_MAIN_MODE_POSCTL)  # not fought back


def test_fake_stale_telemetry():
    silent_at = []

    def fall_silent(fake):
        silent_at.append(fake.t)
        fake.stopped.set()

    result, _ = _fly_fake("ardupilot", 30.0, schedule=[(1.0, fall_silent)])
    assert result.stop_reason is StopReason.STALE_TELEMETRY
    assert "ATTITUDE" in result.message
    # flown up to the last ATTITUDE the autopilot sent (at 250 Hz), then stopped
    assert result.engaged and result.t[-1] > 0.5
    assert silent_at[0] - 0.02 < result.t0_s + result.t[-1] < silent_at[0] + 1e-9
    assert "failed" in result.handback  # nobody answered the hold request


@pytest.mark.parametrize(
    ("reply", "word"),
    [(codec.MAV_RESULT_DENIED, "DENIED"), (codec.MAV_RESULT_TEMPORARILY_REJECTED, "TEMPORARILY_REJECTED")],
)
def test_fake_px4_refuses_offboard(reply, word):
    settings = fast_settings(mode_retries=2)
    result, fake = _fly_fake("px4", 3.0, settings=settings, mode_reply=reply)
    assert result.stop_reason is StopReason.AUTOPILOT_REFUSED
    assert "OFFBOARD" in result.message and word in result.message
    assert "offboard not allowed in this test" in result.message  # the autopilot's STATUSTEXT
    assert not result.engaged and result.t.shape == (0,) and result.euler.shape == (0, 3)
    attempts = sum(1 for c, _ in fake.commands if c == codec.MAV_CMD_DO_SET_MODE)
    assert attempts == (3 if reply == codec.MAV_RESULT_TEMPORARILY_REJECTED else 1)
    assert result.handback == "none"


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_fake_arming_refused_is_a_clear_stop(flavor):
    """The autopilot refuses to arm: the client never engages, stops with autopilot-refused and says why."""
    result, fake = _fly_fake(flavor, 3.0, arm_reply=codec.MAV_RESULT_DENIED)
    assert result.stop_reason is StopReason.AUTOPILOT_REFUSED
    assert "arming refused" in result.message and "DENIED" in result.message
    assert not result.engaged and not fake.armed and result.t.shape == (0,)


def test_fake_ardupilot_guid_options_refused_then_allowed():
    result, fake = _fly_fake("ardupilot", 1.0, guid_options=0)
    assert result.stop_reason is StopReason.UNSAFE_CONFIG
    assert "GUID_OPTIONS" in result.message and "climb rate" in result.message
    assert not any(c == codec.MAV_CMD_DO_SET_MODE for c, _ in fake.commands)
    settings = fast_settings(allow_climb_rate_thrust=True, on_exit="zero-rates")
    result, _ = _fly_fake("ardupilot", 1.0, settings=settings, guid_options=0)
    assert result.stop_reason is StopReason.DURATION
    assert any("GUID_OPTIONS" in w for w in result.warnings)
    assert "zero rates" in result.handback


def test_fake_keyboard_interrupt_hands_back():
    cfg = demo_config()
    reference = demo_reference(cfg)

    def interrupted(t: float) -> Reference:
        if t > 0.5:
            raise KeyboardInterrupt
        return reference(t)

    client, fake = _client_and_fake("ardupilot", fast_settings(cfg))
    try:
        result = client.fly(demo_law(cfg), interrupted, 30.0, arm=True)
    finally:
        client.close()
        fake.stop()
    assert result.stop_reason is StopReason.INTERRUPTED
    assert result.engaged and result.t[-1] == pytest.approx(0.5, abs=0.01)
    # GUIDED holds the stopping point without RC sticks (LOITER would read a missing throttle stick as "down")
    assert result.handback == "hold: GUIDED accepted (a position estimate: hold it without RC)"
    assert fake.custom_mode == codec.ARDUPILOT_MODE_GUIDED


def test_no_autopilot_is_a_clear_error():
    settings = fast_settings(heartbeat_timeout_s=0.5)
    with pytest.raises(AutopilotNotFoundError, match="HEARTBEAT"):
        fly("udpin:127.0.0.1:0", demo_law(demo_config()), constant_reference([0, 0, 0]), settings, 1.0)


def test_settings_from_config():
    cfg = demo_config()
    s = OffboardSettings.from_config(cfg)
    assert s.rate_limit_rad_s == pytest.approx(tuple(np.deg2rad([220.0, 220.0, 200.0])))
    assert s.rate_loop_time_constant_s == (0.07, 0.07, 0.3)
    assert s.on_exit == "hold" and s.attitude_rate_hz == 250.0
    assert OffboardSettings.from_config(cfg["offboard"], on_exit="zero-rates").on_exit == "zero-rates"
    with pytest.raises(Exception, match="on_exit"):
        OffboardSettings(on_exit="land")


def test_bad_rate_limit_is_named_by_its_config_key_in_degrees():
    cfg = demo_config()
    cfg["offboard"]["rate_limit_deg_s"] = [220.0, -5.0, 200.0]
    with pytest.raises(ClientError, match=r"^offboard\.rate_limit_deg_s must be finite and > 0 on every axis, "):
        OffboardSettings.from_config(cfg)
    with pytest.raises(ClientError, match=r"got \(220, -5, 200\) deg/s$"):
        OffboardSettings.from_config(cfg)
    with pytest.raises(ClientError, match=r"offboard\.rate_limit_deg_s .* got \(nan, nan, nan\) deg/s"):
        OffboardSettings(rate_limit_rad_s=float("nan"))
    with pytest.raises(ClientError, match=r"offboard\.rate_loop_time_constant_s must be > 0 on every axis, got 0\.0"):
        OffboardSettings(rate_loop_time_constant_s=0.0)


# ------------------------------------------------------------------------------------------ against the mock

needs_mock = pytest.mark.skipif(not MOCK_PRESENT, reason="sitl_mock not present yet")


class Mock:
    """``python -m sitl_mock`` as a subprocess, in lockstep, sending to the client's port."""

    def __init__(self, flavor: str, target: tuple[str, int], *extra: str) -> None:
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "src")]))
        cmd = [sys.executable, "-m", "sitl_mock", "--flavor", flavor, "--lockstep", "--bind", "127.0.0.1:0"]
        cmd += ["--target", f"{target[0]}:{target[1]}", *extra]
        self.proc = subprocess.Popen(
            cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        line = self.proc.stdout.readline()
        match = re.search(r"listening on ([\d.]+):(\d+)", line)
        if not match:
            self.proc.kill()
            raise RuntimeError(f"sitl_mock did not start: {line!r} {self.proc.stdout.read()!r}")
        self.address = (match.group(1), int(match.group(2)))

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(5)
        self.proc.stdout.close()


def _fly_mock(flavor: str, duration_s: float, *, during=None, log_path=None, extra=(), **settings_kw):
    cfg = demo_config()
    client = OffboardClient("udpin:127.0.0.1:0", fast_settings(cfg, **settings_kw)).open()
    mock = Mock(flavor, client.local_address(), *extra)
    if during is not None:
        threading.Thread(target=during, args=(mock,), daemon=True).start()
    try:
        return client.fly(demo_law(cfg), demo_reference(cfg), duration_s, arm=True, log_path=log_path)
    finally:
        client.close()
        mock.stop()


def _wait_engaged_then(delay_s: float, action):
    def run(mock):
        time.sleep(delay_s)
        action(mock)

    return run


@needs_mock
@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_mock_flight(flavor, tmp_path):
    result = _fly_mock(flavor, 3.0, log_path=tmp_path / "mock.tlog")
    assert result.autopilot == flavor
    assert result.stop_reason is StopReason.DURATION, result.message
    assert result.engaged
    assert np.all(result.funnel_ratio_max < 1.0), result.funnel_ratio_max
    assert np.max(np.abs(result.e)) < 5 * DEG
    assert result.rejected == 0 and result.out_of_order == 0 and result.gaps == 0
    assert result.t.size >= 700 and result.commands_out >= result.t.size
    assert result.attitude_rate_hz == pytest.approx(250.0, rel=0.02)
    assert result.latency_ms_median < 20.0 and result.latency_ms_p99 < 100.0
    assert "accepted" in result.handback
    log = mavutil.mavlink_connection(str(tmp_path / "mock.tlog"))
    kinds = set()
    while (msg := log.recv_match()) is not None:
        kinds.add(msg.get_type())
    assert {"ATTITUDE", "SET_ATTITUDE_TARGET", "HEARTBEAT", "COMMAND_ACK"} <= kinds


@needs_mock
def test_mock_killed_is_stale_telemetry():
    result = _fly_mock("px4", 600.0, during=_wait_engaged_then(3.0, lambda m: m.proc.kill()))
    assert result.stop_reason is StopReason.STALE_TELEMETRY, result.message
    assert result.engaged


@needs_mock
def test_mock_mode_taken_by_gcs():
    def gcs(mock):
        time.sleep(3.0)
        link = mavutil.mavlink_connection(
            f"udpout:{mock.address[0]}:{mock.address[1]}", source_system=255, source_component=190
        )
        link.mav = mavlink.MAVLink(link, srcSystem=255, srcComponent=190)
        for _ in range(3):
            link.mav.command_long_send(1, 1, codec.MAV_CMD_DO_SET_MODE, 0, 1, 3, 0, 0, 0, 0, 0)  # POSCTL
            time.sleep(0.1)
        link.close()

    result = _fly_mock("px4", 600.0, during=gcs)
    assert result.stop_reason is StopReason.MODE_LEFT, result.message
    assert result.engaged and "POSCTL" in result.message


@needs_mock
def test_mock_ardupilot_thrust_as_climb_rate_is_refused():
    result = _fly_mock("ardupilot", 2.0, extra=("--param", "GUID_OPTIONS=0"))
    assert result.stop_reason is StopReason.UNSAFE_CONFIG, result.message
    assert "GUID_OPTIONS = 0" in result.message and not result.engaged


@needs_mock
def test_mock_zero_rates_exit(tmp_path):
    """The zero-rates hand-back sends about exit_setpoints zero-rate setpoints (one an ATTITUDE; in lockstep it
    used to answer every ATTITUDE of its 12 ms windows: 93 for 5) and says how many it sent."""
    from pymavlink import mavutil

    log = tmp_path / "f.tlog"
    result = _fly_mock("px4", 1.0, on_exit="zero-rates", exit_setpoints=5, log_path=log)
    assert result.stop_reason is StopReason.DURATION, result.message
    conn = mavutil.mavlink_connection(str(log))
    sent = [m for m in iter(conn.recv_match, None) if m.get_type() == "SET_ATTITUDE_TARGET"]
    tail = 0
    for m in reversed(sent):  # the zero-rate setpoints after the last command
        if (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate) != (0.0, 0.0, 0.0):
            break
        tail += 1
    n = tail - 1  # the first answered the ATTITUDE at which the duration was reached, before the hand-back
    assert 5 <= n <= 7, tail
    assert result.handback == f"zero rates at hover thrust, tilt-compensated ({n} setpoints)"
