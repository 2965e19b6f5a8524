"""Client behaviours an audit found no test would catch, each flown for real: the bundled mock in lockstep over
loopback UDP, the flight's .tlog decoded by pymavlink (it holds what the client sent as well as what it received),
the internals' CSV, the mock's own exit summary. Each test fails if its behaviour is taken out of the client.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import re
import select
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from funnelpilot.config import load_config
from funnelpilot.control.interface import PARAMS as INTERFACE_PARAMS
from funnelpilot.control.interface import Interface
from funnelpilot.control.usde import USDE
from funnelpilot.mavlink import codec
from funnelpilot.mavlink.client import OffboardClient
from funnelpilot.mavlink.flight import AutopilotNotFoundError, ClientError, OffboardSettings, StopReason
from funnelpilot.mavlink.height import VerticalSettings
from funnelpilot.scenario import ReferenceSignal, build_law
from funnelpilot.types import Reference
from sitl_mock import process as mock_process

from .conftest import cli_argv

ROOT = Path(__file__).resolve().parents[1]
DEG = math.pi / 180.0
CLIENT = (245, 191)  #: the client's default system and component
MAVLINK = codec.MAVLINK
#: Short timeouts, as tests/test_client.py flies the mock.
FAST = dict(heartbeat_timeout_s=5.0, command_timeout_s=0.5, prestream_s=0.3, mode_retry_delay_s=0.1)
AXES = ("roll", "pitch", "yaw")


# --------------------------------------------------------------------------------------------------- helpers


def start_mock(flavor: str, target_port: int | None, *extra: str) -> tuple[subprocess.Popen, tuple[str, int]]:
    """``python -m sitl_mock`` in lockstep on a free loopback port, sending to ``target_port`` (None: only to the
    last sender, ``--target none``); the process and the address it listens on (from its first line)."""
    target = "none" if target_port is None else f"127.0.0.1:{target_port}"
    argv = [sys.executable, "-m", "sitl_mock", "--flavor", flavor, "--lockstep", "--bind", "127.0.0.1:0"]
    proc = subprocess.Popen(
        [*argv, "--target", target, *extra], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    line = proc.stdout.readline()
    match = re.search(r"listening on ([\d.]+):(\d+)", line)
    if match is None:
        proc.kill()
        raise RuntimeError(f"the mock did not start: {line!r} {proc.communicate()!r}")
    return proc, (match.group(1), int(match.group(2)))


def constant_reference(*euler_deg: float):
    r = np.asarray(euler_deg, dtype=float) * DEG
    return lambda t: Reference(r, np.zeros(3), np.zeros(3))


@dataclass
class Flight:
    result: object  #: FlightResult (None if the flight could not start)
    error: ClientError | None
    mock: dict[str, str]  #: the mock's exit summary, key=value
    mock_line: str
    messages: list = field(default_factory=list)  #: the .tlog, decoded by pymavlink, in the client's order
    csv: dict[str, np.ndarray] = field(default_factory=dict)  #: the internals' CSV by column

    def sent(self, *kinds: str) -> list:
        return [m for m in self.messages if _from(m, CLIENT) and (not kinds or m.get_type() in kinds)]

    def received(self, *kinds: str) -> list:
        return [m for m in self.messages if _from(m, (1, 1)) and (not kinds or m.get_type() in kinds)]

    def block(self, name: str) -> np.ndarray:
        """A CSV quantity's three columns (T, 3)."""
        return np.stack([self.csv[f"{name}_{a}"] for a in AXES], axis=1)


def _from(msg, who: tuple[int, int]) -> bool:
    return (msg.get_srcSystem(), msg.get_srcComponent()) == who


def fly(
    tmp_path: Path,
    flavor: str = "px4",
    duration_s: float = 1.0,
    *,
    reference=None,
    law=None,
    settings: dict | None = None,
    cfg: dict | None = None,
    autopilot: str = "auto",
    udpout: bool = False,
    on_mock=None,
) -> Flight:
    """Fly the demo law on the mock (lockstep, real UDP) with ``--log``: the result, the mock's summary, the .tlog
    and the CSV. ``on_mock(address)`` is called once the mock listens."""
    cfg = cfg or load_config(None)
    s = OffboardSettings.from_config(cfg, **{**FAST, **(settings or {})})
    log = tmp_path / "flight.tlog"
    if udpout:  # the mock answers whoever sends to it; the client sends first
        proc, address = start_mock(flavor, None)
        client = OffboardClient(f"udpout:{address[0]}:{address[1]}", s).open()
    else:
        client = OffboardClient("udpin:127.0.0.1:0", s).open()
        try:
            proc, address = start_mock(flavor, client.local_address()[1])
        except BaseException:
            client.close()
            raise
    result = error = None
    try:
        if on_mock is not None:
            on_mock(address)
        law = law or build_law(cfg)
        reference = reference or ReferenceSignal(cfg["scenario"]["reference_deg"])
        vertical = VerticalSettings.from_config(cfg)
        result = client.fly(law, reference, duration_s, autopilot=autopilot, arm=True, log_path=log, vertical=vertical)
    except ClientError as exc:
        error = exc
    finally:
        client.close()
        line = mock_process.stop(proc)
    flight = Flight(result, error, dict(re.findall(r"(\w+)=(\S+)", line)), line)
    conn = mavutil.mavlink_connection(str(log))
    while (msg := conn.recv_match()) is not None:
        flight.messages.append(msg)
    conn.close()
    if log.with_suffix(".csv").exists():
        with open(log.with_suffix(".csv"), newline="") as f:
            rows = list(csv.reader(f))
        table = np.array([[float(x) for x in row] for row in rows[1:]]).reshape(-1, len(rows[0]))
        flight.csv = {name: table[:, i] for i, name in enumerate(rows[0])}
    return flight


def attitude_by_ms(flight: Flight) -> dict[int, object]:
    return {m.time_boot_ms: m for m in flight.received("ATTITUDE")}


def gamma(roll: float, pitch: float) -> np.ndarray:
    """Gamma(Theta) of eq. (1): Euler-angle rates = Gamma body rates (written out here, not the package's)."""
    sp, cp, tt, ct = math.sin(roll), math.cos(roll), math.tan(pitch), math.cos(pitch)
    return np.array([[1.0, tt * sp, tt * cp], [0.0, cp, -sp], [0.0, sp / ct, cp / ct]])


class HeldInputSpy:
    """The law, unchanged, with a record of what its USDE holds when each step starts (the u applied over the
    period before) and of the u each step commanded."""

    def __init__(self, law) -> None:
        self._law = law
        self.held: list[np.ndarray] = []
        self.commanded: list[np.ndarray] = []

    def __getattr__(self, name):
        return getattr(self._law, name)

    def step(self, t_s, state, reference):
        self.held.append(np.array(self._law.held_input, dtype=float))
        command = self._law.step(t_s, state, reference)
        self.commanded.append(np.array(command.euler_accel_rad_s2, dtype=float))
        return command


# ------------------------------------------------------------------------------------------ 1. own heartbeat


def test_client_heartbeat_is_1_hz_of_wall_time_in_a_lockstep_flight(tmp_path):
    """The client's HEARTBEAT (245/191) goes out once a second of wall time, all flight long, although the
    lockstep autopilot's clock runs many times faster (a heartbeat on time_boot_ms would come many times a wall
    second; one sent only during the handshake would leave the flight without)."""
    cfg = load_config(None)
    base = ReferenceSignal(cfg["scenario"]["reference_deg"])
    wall_s = 2.3
    started = []

    def stop_after_wall_time(t: float) -> Reference:
        if not started:
            started.append(time.monotonic())
        if time.monotonic() - started[0] > wall_s:
            raise KeyboardInterrupt  # Ctrl-C: the client stops and hands back
        return base(t)

    # 50 Hz ATTITUDE: fewer frames to decode, and the lockstep clock runs even faster ahead of the wall clock
    flight = fly(tmp_path, "px4", 600.0, reference=stop_after_wall_time, settings=dict(attitude_rate_hz=50.0))
    result = flight.result
    assert result.stop_reason is StopReason.INTERRUPTED and result.engaged, result.message
    heartbeats = flight.sent("HEARTBEAT")
    assert all(m.type == codec.MAV_TYPE_ONBOARD_CONTROLLER for m in heartbeats)
    stamps = np.array([m._timestamp for m in heartbeats])  # the .tlog's wall-clock stamps [s]
    assert len(stamps) >= 3, stamps
    spacing = np.diff(stamps)
    assert np.all((spacing > 0.95) & (spacing < 1.5)), spacing
    # the last one is no older than a period at the end of the log (it went on while engaged)
    assert flight.messages[-1]._timestamp - stamps[-1] < 1.5
    # what makes it a wall-clock rate: the autopilot's clock ran well ahead between the first and the last
    boot_ms, sim_at = None, []  # the autopilot's time [s] when each heartbeat left
    for m in flight.messages:
        if m.get_type() == "ATTITUDE" and _from(m, (1, 1)):
            boot_ms = m.time_boot_ms
        elif m.get_type() == "HEARTBEAT" and _from(m, CLIENT) and boot_ms is not None:
            sim_at.append(boot_ms / 1000.0)
    assert len(sim_at) >= 2 and sim_at[-1] - sim_at[0] > 3.0 * (stamps[-1] - stamps[-len(sim_at)]), (sim_at, stamps)


# ------------------------------------------------------------------------------------------ 2. anti-windup


def test_clipped_rate_setpoint_feeds_the_usde_the_u_it_realises(tmp_path):
    """A rate limit of 25 deg/s against a step of the reference clips the setpoint: the CSV's u is (M2) of the
    clipped omega_sp (not the law's u), the law's USDE holds that u through PX4's filter lags (M4) over the next
    period (``hold_input``), and the flown Delta_hat is the USDE of eqs. (4)-(6) fed with it."""
    cfg = load_config(None)
    limit = 25.0 * DEG
    spy = HeldInputSpy(build_law(cfg))
    flight = fly(
        tmp_path,
        "px4",
        1.5,
        reference=constant_reference(20.0, -15.0, 30.0),
        law=spy,
        settings=dict(rate_limit_rad_s=(limit, limit, limit)),
    )
    result = flight.result
    assert result.stop_reason is StopReason.DURATION, result.message
    omega_sp, u = flight.block("omega_sp"), flight.block("u")
    n = len(u)
    assert n == result.t.size and len(spy.commanded) == n
    clipped = np.any(np.isclose(np.abs(omega_sp), limit, rtol=0, atol=1e-12), axis=1)
    assert clipped.sum() >= 20, clipped.sum()
    assert np.all(np.abs(omega_sp) <= limit * (1 + 1e-12))
    # (M2): u_applied = Gamma(Theta) T_r^-1 (omega_sp,clipped - omega), at the ATTITUDE each row answered
    att = attitude_by_ms(flight)
    t_r = np.array(OffboardSettings.from_config(cfg).rate_loop_time_constant_s)
    ms = np.rint((result.t0_s + flight.csv["t"]) * 1000.0).astype(int)
    omega = np.array([[att[k].rollspeed, att[k].pitchspeed, att[k].yawspeed] for k in ms])
    euler = np.array([[att[k].roll, att[k].pitch, att[k].yaw] for k in ms])
    m2 = np.array([gamma(e[0], e[1]) @ ((w_sp - w) / t_r) for e, w_sp, w in zip(euler, omega_sp, omega)])
    np.testing.assert_allclose(u, m2, rtol=1e-9, atol=1e-9)
    commanded = np.array(spy.commanded)
    assert np.max(np.abs(u[clipped] - commanded[clipped])) > 1.0  # [rad/s^2]: the clip made a difference
    np.testing.assert_array_equal(u[~clipped], commanded[~clipped])
    # the law's USDE holds, over each period, the u applied at the step before (not the u it commanded) through the
    # autopilot's lags (M4): PX4's gyro filter and one period on every axis, its yaw torque low-pass on yaw
    mapping = Interface.px4(INTERFACE_PARAMS["px4"], tuple(t_r), (limit,) * 3, 0.004, True).mapping()
    lagged = np.array([mapping._lag(row, 0.004) for row in u])
    held = np.array(spy.held)
    np.testing.assert_allclose(held[1:], lagged[:-1], rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(lagged - u)) > 0.5  # [rad/s^2]: the lags made a difference
    # and so the flown Delta_hat is the USDE's of Omega2 = Gamma omega and u_applied, step by step
    k_s = cfg["controller"]["usde"]["k"]
    usde = USDE(k_s)
    t_abs = ms / 1000.0
    omega2 = np.array([gamma(e[0], e[1]) @ w for e, w in zip(euler, omega)])
    usde.reset(t_abs[0], omega2[0])
    replay = [np.zeros(3)]
    for i in range(1, n):
        usde.hold_input(lagged[i - 1])
        replay.append(np.array(usde.update(t_abs[i], omega2[i])))
    np.testing.assert_allclose(flight.block("delta_hat"), np.array(replay), rtol=1e-7, atol=1e-7)


# ------------------------------------------------------------------------------------------ 3. NAMED_VALUE_FLOAT


def test_named_values_carry_the_delta_hat_and_margin_of_their_step(tmp_path):
    """dhat_roll/pitch/yaw [rad/s^2] and fun_margin = min(1 - |e|/theta_b) sent as NAMED_VALUE_FLOAT are those of
    the step whose time_boot_ms they carry (the CSV's row at that time), at about 5 Hz of the autopilot's clock."""
    flight = fly(tmp_path, "px4", 2.0)
    result = flight.result
    assert result.stop_reason is StopReason.DURATION, result.message
    row_of = {int(k): i for i, k in enumerate(np.rint((result.t0_s + flight.csv["t"]) * 1000.0))}
    dhat = flight.block("delta_hat")
    margin = np.min(1.0 - np.abs(flight.block("e")) / flight.block("theta_b"), axis=1)
    expected = {"dhat_roll": dhat[:, 0], "dhat_pitch": dhat[:, 1], "dhat_yaw": dhat[:, 2], "fun_margin": margin}
    values = flight.sent("NAMED_VALUE_FLOAT")
    by_name: dict[str, list[int]] = {}
    for m in values:
        assert m.name in expected, m.name
        row = row_of[m.time_boot_ms]  # a step that was flown
        assert m.value == pytest.approx(expected[m.name][row], rel=1e-6, abs=1e-7), (m.name, m.time_boot_ms)
        by_name.setdefault(m.name, []).append(m.time_boot_ms)
    assert set(by_name) == set(expected)
    stamps = by_name["dhat_roll"]
    assert all(by_name[name] == stamps for name in expected)  # the four of a step carry its time
    assert 9 <= len(stamps) <= 11  # 5 Hz for 2 s of autopilot time
    assert np.all(np.abs(np.diff(stamps) - 200) <= 4)  # [ms]
    assert max(abs(v.value) for v in values if v.name.startswith("dhat")) > 0.05  # Delta_hat is not all zero


# ------------------------------------------------------------------------------------------ 4. thrust


@pytest.mark.parametrize(
    ("reference_deg", "hover", "tilt"),
    [
        ((30.0, -20.0, 0.0), 0.9, True),  # hover / cos product goes past 1: clipped to 1
        ((70.0, 0.0, 0.0), 0.3, True),  # past 60 deg of tilt: the cosine product floored at 0.5
        ((30.0, -20.0, 0.0), 0.9, False),
    ],
    ids=["clipped-at-1", "floored-past-60-deg", "off"],
)
def test_thrust_is_tilt_compensated_per_attitude(tmp_path, reference_deg, hover, tilt):
    """Every SET_ATTITUDE_TARGET's thrust is hover / max(cos(roll) cos(pitch), 0.5), clipped to [0, 1], of the
    ATTITUDE it answers (the same time_boot_ms); hover thrust itself without tilt compensation. (The thrust of
    ``vertical.mode: fixed-thrust``; the mock's rig streams LOCAL_POSITION_NED, where the height law would fly.)"""
    cfg = load_config(None)
    cfg["vertical"]["mode"] = "fixed-thrust"
    flight = fly(
        tmp_path,
        "px4",
        1.5,
        reference=constant_reference(*reference_deg),
        settings=dict(hover_thrust=hover, tilt_compensation=tilt),
        cfg=cfg,
    )
    assert flight.result.stop_reason is StopReason.DURATION, flight.result.message
    att = attitude_by_ms(flight)
    commands = flight.sent("SET_ATTITUDE_TARGET")
    assert len(commands) > flight.result.t.size  # the neutral ones before engagement and at the hand-back too
    cos_product = np.array([math.cos(att[c.time_boot_ms].roll) * math.cos(att[c.time_boot_ms].pitch) for c in commands])
    thrust = np.array([c.thrust for c in commands])
    assert np.max(np.abs(np.arccos(np.clip(cos_product, -1, 1)))) > 25 * DEG  # it did tilt
    if not tilt:
        np.testing.assert_allclose(thrust, hover, rtol=0, atol=1e-7)
        return
    expected = np.clip(hover / np.maximum(cos_product, 0.5), 0.0, 1.0)
    np.testing.assert_allclose(thrust, expected, rtol=0, atol=1e-6)
    raw = hover / cos_product
    assert np.any((raw > hover + 0.01) & (raw < 0.99))  # compensated, unclipped
    if hover == 0.9:
        assert np.sum(thrust == 1.0) >= 10  # clipped at 1
    else:
        assert np.sum(cos_product < 0.45) >= 10  # floored


# ------------------------------------------------------------------------------------------ 5. --autopilot


@pytest.mark.parametrize(("flavor", "wanted"), [("px4", "ardupilot"), ("ardupilot", "px4")])
def test_the_other_autopilot_is_never_commanded(tmp_path, flavor, wanted):
    """With ``autopilot`` naming the other flavour the client hears the mock's HEARTBEATs and commands nothing:
    no COMMAND_LONG, PARAM_REQUEST_READ or SET_ATTITUDE_TARGET leaves it (.tlog), and the mock saw no setpoint, is
    still disarmed in its boot mode and (ArduPilot, which streams only when asked) never streamed ATTITUDE."""
    flight = fly(tmp_path, flavor, 1.0, autopilot=wanted, settings=dict(heartbeat_timeout_s=1.2))
    assert isinstance(flight.error, AutopilotNotFoundError), flight.error
    assert flight.received("HEARTBEAT")  # it did hear the autopilot
    assert {m.get_type() for m in flight.sent()} == {"HEARTBEAT"}
    boot_mode = {"px4": "POSCTL", "ardupilot": "STABILIZE"}[flavor]
    assert flight.mock["setpoints"] == "0" and flight.mock["foreign"] == "0", flight.mock_line
    assert flight.mock["mode"] == boot_mode and flight.mock["armed"] == "no", flight.mock_line
    if flavor == "ardupilot":
        assert not flight.received("ATTITUDE")


# ------------------------------------------------------------------------------------------ 6. ArduPilot GUIDED


def test_ardupilot_guided_from_the_config_is_asked_for_and_flown(tmp_path):
    """``offboard.ardupilot_mode: guided`` (the config's spelling): DO_SET_MODE asks for GUIDED (4), not
    GUIDED_NOGPS (20); the mock accepts it, its HEARTBEATs show it, and it obeys the setpoints there."""
    cfg = load_config(None)
    cfg["offboard"]["ardupilot_mode"] = "guided"
    flight = fly(tmp_path, "ardupilot", 1.0, cfg=cfg)
    result = flight.result
    assert result.stop_reason is StopReason.DURATION and result.engaged, result.message
    modes = [m for m in flight.sent("COMMAND_LONG") if m.command == codec.MAV_CMD_DO_SET_MODE]
    assert modes[0].param1 == 1 and modes[0].param2 == codec.ARDUPILOT_MODE_GUIDED
    assert all(m.param2 != codec.ARDUPILOT_MODE_GUIDED_NOGPS for m in modes)
    acks = [m for m in flight.received("COMMAND_ACK") if m.command == codec.MAV_CMD_DO_SET_MODE]
    assert acks[0].result == codec.MAV_RESULT_ACCEPTED
    shown = {m.custom_mode for m in flight.received("HEARTBEAT")}
    assert codec.ARDUPILOT_MODE_GUIDED in shown and codec.ARDUPILOT_MODE_GUIDED_NOGPS not in shown
    assert int(flight.mock["obeyed"]) >= result.t.size  # ArduPilot obeys setpoints only in a guided mode


# ------------------------------------------------------------------------------------------ 7. mode taken away


def fly_with_gcs_takeover(tmp_path: Path, at_s: float) -> tuple[Flight, int]:
    """Fly the ArduPilot mock; a GCS (255/190) switches it to LOITER ``at_s`` into the flight (sent from the
    client's thread, at that step). The flight and the index in its .tlog of the first HEARTBEAT showing LOITER."""
    cfg = load_config(None)
    base = ReferenceSignal(cfg["scenario"]["reference_deg"])
    where: dict = {}
    gcs = MAVLINK.MAVLink(None, srcSystem=255, srcComponent=190)
    loiter = gcs.command_long_encode(1, 1, codec.MAV_CMD_DO_SET_MODE, 0, 1, codec.ARDUPILOT_MODE_LOITER, 0, 0, 0, 0, 0)

    def reference(t: float) -> Reference:
        if t >= at_s and "sent" not in where:
            where["sent"] = True
            sock.sendto(loiter.pack(gcs), where["mock"])
        return base(t)

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        flight = fly(tmp_path, "ardupilot", 30.0, reference=reference, on_mock=lambda a: where.update(mock=a))
    shown = next(
        i
        for i, m in enumerate(flight.messages)
        if m.get_type() == "HEARTBEAT" and _from(m, (1, 1)) and m.custom_mode == codec.ARDUPILOT_MODE_LOITER
    )
    return flight, shown


def assert_stopped_at(flight: Flight, shown: int) -> None:
    """mode-left at the HEARTBEAT ``shown``, and nothing sent after it (no setpoint, no mode request, no hand-back:
    the pilot has the vehicle); the mock stays in LOITER."""
    result = flight.result
    assert result.stop_reason is StopReason.MODE_LEFT, result.message
    assert "LOITER" in result.message and result.handback == "none (pilot has control)"
    after = [m.get_type() for m in flight.messages[shown + 1 :] if _from(m, CLIENT)]
    assert after == [], f"{len(after)} frames sent after the HEARTBEAT showing LOITER: {sorted(set(after))}"
    requests = [m for m in flight.sent("COMMAND_LONG") if m.command == codec.MAV_CMD_DO_SET_MODE]
    assert len(requests) == 1  # the one that started the flight
    assert flight.mock["mode"] == "LOITER", flight.mock_line


def test_ardupilot_mode_taken_by_a_gcs_stops_commanding(tmp_path):
    """A GCS switches the ArduPilot mock to LOITER 1.2 s into the flight (a HEARTBEAT has shown GUIDED_NOGPS by
    then): the client stops (mode-left) at the HEARTBEAT that shows LOITER and sends nothing more."""
    flight, shown = fly_with_gcs_takeover(tmp_path, 1.2)
    assert_stopped_at(flight, shown)
    assert flight.result.engaged and 1.2 <= flight.result.t[-1] < 1.2 + 1.05  # the next 1 Hz HEARTBEAT


def test_ardupilot_mode_taken_before_a_heartbeat_showed_guided_stops_at_once(tmp_path):
    """The GCS takes the mode at the engagement, before any HEARTBEAT has shown GUIDED_NOGPS: the first HEARTBEAT
    after the ACK shows LOITER, a mode the vehicle was never in before the request. It must end the flight."""
    flight, shown = fly_with_gcs_takeover(tmp_path, 0.0)
    ack = next(
        i
        for i, m in enumerate(flight.messages)
        if m.get_type() == "COMMAND_ACK" and m.command == codec.MAV_CMD_DO_SET_MODE and _from(m, (1, 1))
    )
    between = [m for m in flight.messages[ack:shown] if m.get_type() == "HEARTBEAT" and _from(m, (1, 1))]
    if between:  # a HEARTBEAT showed GUIDED_NOGPS first: not the case this test is about
        pytest.skip(f"a HEARTBEAT (mode {between[0].custom_mode}) came between the ACK and the takeover")
    assert_stopped_at(flight, shown)


# ------------------------------------------------------------------------------------------ 8. TEMPORARILY_REJECTED


class SetpointGate:
    """A UDP relay between the client and the mock that holds back the client's SET_ATTITUDE_TARGET until its
    first DO_SET_MODE has passed: the PX4 mock, armed (``--armed``: disarmed, PX4 v1.17 takes any mode change as
    the pilot's intention), then refuses OFFBOARD by its own rule (no setpoint within COM_OF_LOSS_T:
    TEMPORARILY_REJECTED), and the setpoints that follow make the retry acceptable. (The mock has no option to
    refuse the first N mode changes.)

    The relay owns its thread (``start``, ``stop``) rather than being a ``threading.Thread``, whose namespace a
    newer Python may extend with a name of the relay's (3.13's ``Thread._handle``)."""

    def __init__(self, client_port: int) -> None:
        self._thread = threading.Thread(target=self.run, name="setpoint-gate", daemon=True)
        self.client = ("127.0.0.1", client_port)
        self.to_client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_mock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for s in (self.to_client, self.to_mock):
            s.bind(("127.0.0.1", 0))
        self.mock: tuple[str, int] | None = None
        self.parser = MAVLINK.MAVLink(None)
        self.held = 0
        self.open = False
        self.stopped = threading.Event()

    @property
    def mock_side_port(self) -> int:
        return self.to_mock.getsockname()[1]

    def run(self) -> None:
        with contextlib.suppress(OSError):
            while not self.stopped.is_set():
                for sock in select.select([self.to_client, self.to_mock], [], [], 0.05)[0]:
                    data, addr = sock.recvfrom(65535)
                    if sock is self.to_mock:
                        self.mock = addr
                        self.to_client.sendto(data, self.client)
                    elif self._passes(data) and self.mock is not None:
                        self.to_mock.sendto(data, self.mock)

    def _passes(self, data: bytes) -> bool:
        for msg in self.parser.parse_buffer(data) or []:
            if msg.get_type() == "SET_ATTITUDE_TARGET" and not self.open:
                self.held += 1
                return False
            if msg.get_type() == "COMMAND_LONG" and msg.command == codec.MAV_CMD_DO_SET_MODE:
                self.open = True  # the datagrams after it: the mock reads this one first
        return True

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self.stopped.set()
        self._thread.join(2.0)
        self.to_client.close()
        self.to_mock.close()


def test_px4_temporarily_rejected_offboard_is_retried_and_flies(tmp_path):
    cfg = load_config(None)
    settings = OffboardSettings.from_config(cfg, **FAST)
    client = OffboardClient("udpin:127.0.0.1:0", settings).open()
    gate = SetpointGate(client.local_address()[1])
    gate.start()
    proc, _ = start_mock("px4", gate.mock_side_port, "--armed")
    log = tmp_path / "flight.tlog"
    try:
        result = client.fly(build_law(cfg), ReferenceSignal(cfg["scenario"]["reference_deg"]), 1.0, log_path=log)
    finally:
        client.close()
        line = mock_process.stop(proc)
        gate.stop()
    assert result.stop_reason is StopReason.DURATION and result.engaged, result.message
    assert gate.held > 0  # the refusal was the mock's own, for want of setpoints
    conn = mavutil.mavlink_connection(str(log))
    requests, acks = [], []
    while (m := conn.recv_match(type=["COMMAND_LONG", "COMMAND_ACK"])) is not None:
        if m.command == codec.MAV_CMD_DO_SET_MODE:
            (requests if m.get_type() == "COMMAND_LONG" else acks).append(m)
    conn.close()
    assert [a.result for a in acks[:2]] == [codec.MAV_RESULT_TEMPORARILY_REJECTED, codec.MAV_RESULT_ACCEPTED]
    assert [(r.param2, r.param3) for r in requests[:2]] == [(codec.PX4_MAIN_MODE_OFFBOARD, 0)] * 2
    assert int(dict(re.findall(r"(\w+)=(\S+)", line))["obeyed"]) >= result.t.size, line


# ------------------------------------------------------------------------------------------ 9. udpout


def test_flies_over_udpout_to_a_mock_that_answers_the_sender(tmp_path):
    """``udpout:HOST:PORT``: the client sends first (its HEARTBEAT) to the mock's port; the mock, with no target
    (``--target none``), answers whoever sends to it, and the flight runs as over udpin."""
    flight = fly(tmp_path, "px4", 1.0, udpout=True)
    result = flight.result
    assert result.stop_reason is StopReason.DURATION and result.engaged, result.message
    assert result.t.size >= 240 and result.gaps == 0
    assert np.all(result.funnel_ratio_max < 1.0)
    assert int(flight.mock["obeyed"]) >= result.t.size, flight.mock_line
    assert flight.sent()[0].get_type() == "HEARTBEAT"  # the first frame of the link was the client's


# ------------------------------------------------------------------------------------------ 10. the demo


#: The flown per-axis tracking RMS lies between these multiples of the offline simulation's (same scenario, same
#: 5 s; offline, the law drives the rigid body's torque directly). Measured with the mock's flavours as the SITLs
#: fly (motor lag, PX4's 2 Hz yaw torque filter, ArduPilot's shaping and angle loop): px4 0.088/0.035/0.030 deg
#: flown vs 0.103/0.039/0.015 offline (0.86/0.90/2.0 x: PX4's yaw filter and motor lag cost yaw), ardupilot
#: 0.076/0.014/0.006 (0.73/0.36/0.40 x: ArduPilot's own attitude loop adds to the law's).
DEMO_RMS_RATIO = (0.25, 3.0)


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_demo_tracking_is_close_to_the_offline_simulation(flavor):
    out = subprocess.run(
        cli_argv("demo", "--flavor", flavor, "--json", "--duration", "5"),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    obj = json.loads(out.stdout)
    flown = obj["flight"]["axes"]
    offline = obj["offline"]["controllers"]["usde-funnel"]["axes"]
    for axis in AXES:
        a, b = flown[axis]["tracking_rms_deg"], offline[axis]["tracking_rms_deg"]
        assert b > 0 and DEMO_RMS_RATIO[0] <= a / b <= DEMO_RMS_RATIO[1], (axis, a, b)
