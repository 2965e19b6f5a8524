"""Hardening of the offboard client (issue 5, client side): bad bytes and values, peers it must not obey, MAVLink 2
signing, no data lost, misuse, autopilot reboot, stream-rate drop. Real loopback UDP throughout."""

from __future__ import annotations

import contextlib
import csv
import math
import os
import re
import signal
import socket
import struct
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from funnelpilot.mavlink import codec, fuzz
from funnelpilot.mavlink.client import OffboardClient
from funnelpilot.mavlink.flight import StopReason

from .conftest import cli_argv, mock_argv
from .test_client import (
    DEG,
    FakeAutopilot,
    _assert_tracked,
    _wait_offboard_for,
    demo_config,
    demo_law,
    demo_reference,
    fast_settings,
)

ROOT = Path(__file__).resolve().parents[1]
mavlink = codec.MAVLINK
KEY = bytes(range(32))

# ------------------------------------------------------------------------------------------------ helpers


class RecordingFake(FakeAutopilot):
    """The fake autopilot, recording every SET_ATTITUDE_TARGET it receives (rates, thrust)."""

    def __init__(self, *args, signing_key: bytes | None = None, **kw) -> None:
        super().__init__(*args, **kw)
        self.received: list[tuple[float, float, float, float]] = []
        self.ignore_interval = False
        self.sent_frames: list[bytes] = []
        if signing_key is not None:
            for mav in (self.mav, self.parser):
                mav.signing.secret_key = signing_key
                mav.signing.sign_outgoing = mav is self.mav
                mav.signing.link_id = 7
                mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
            self.parser.signing.allow_unsigned_callback = lambda _mav, _id: False
        original = self.sink.write

        def write(buf: bytes) -> None:
            self.sent_frames.append(bytes(buf))
            original(buf)

        self.sink.write = write

    def _handle(self, msg) -> None:
        if msg.get_type() == "SET_ATTITUDE_TARGET":
            self.received.append((msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate, msg.thrust))
        if (
            self.ignore_interval
            and msg.get_type() == "COMMAND_LONG"
            and msg.command == codec.MAV_CMD_SET_MESSAGE_INTERVAL
            and int(msg.param1) == codec.MSG_ID_ATTITUDE
        ):
            self._ack(msg.command, codec.MAV_RESULT_ACCEPTED)
            return
        super()._handle(msg)

    def reboot(self, boot_s: float = 0.5) -> None:
        """The autopilot restarts: its clock from ``boot_s``, disarmed, in POSCTL; ATTITUDE comes back first."""
        self.t = boot_s
        self.custom_mode = codec.px4_custom_mode(codec.PX4_MAIN_MODE_POSCTL)
        self.armed = False
        self.omega_sp = np.zeros(3)
        self._next_attitude = self.t
        self._next_heartbeat = self.t + 0.05


def _fly(duration_s=3.0, *, law=None, settings=None, during=None, signing_key=None, fake_key=None, **fake_kw):
    cfg = demo_config()
    settings = settings or fast_settings(cfg)
    client = OffboardClient("udpin:127.0.0.1:0", settings, signing_key=signing_key).open()
    fake = RecordingFake("px4", client.local_address(), signing_key=fake_key, **fake_kw)
    fake.start()
    if during is not None:
        threading.Thread(target=during, args=(fake, client), daemon=True).start()
    try:
        result = client.fly(law or demo_law(cfg), demo_reference(cfg), duration_s, arm=True)
    finally:
        client.close()
        fake.stop()
    return result, fake


def _assert_commands_safe(fake: RecordingFake, limit_rad_s) -> None:
    sent = np.array(fake.received)
    assert sent.size and np.all(np.isfinite(sent))
    assert np.all(np.abs(sent[:, :3]) <= np.asarray(limit_rad_s) * (1 + 1e-6))
    assert np.all((sent[:, 3] >= 0.0) & (sent[:, 3] <= 1.0))


# ---------------------------------------------------------------------------------------- 1. bad bytes and values


def test_fuzz_receive_path_short():
    t0 = time.monotonic()
    report = fuzz.run(5000, seed=11)
    assert time.monotonic() - t0 < 10.0
    assert report.inputs == 5000
    assert report.crashes == 0, report.crash_examples
    assert report.law_errors == 0
    assert report.non_finite_commands == 0 and report.out_of_limit_commands == 0
    assert report.commands > 200  # valid ATTITUDE still answered
    for category in ("bad-crc", "bad-frame", "unknown-id", "attitude-non-finite", "attitude-range"):
        assert report.rejected_by.get(category, 0) > 0, report.rejected_by
    assert report.rejected_by.get("attitude-out-of-order", 0) > 0 and report.ignored_peers > 0
    assert report.unknown_messages > 0  # the autopilot's own frames of ids outside the dialect: counted apart


class _NanLaw:
    """The demo law, returning a NaN acceleration every 7th step and a huge one every 11th."""

    def __init__(self, law) -> None:
        self._law, self._n = law, 0

    def __getattr__(self, name):
        return getattr(self._law, name)

    def reset(self, *a):
        return self._law.reset(*a)

    def status(self):
        return self._law.status()

    def step(self, t, state, ref):
        from dataclasses import replace

        cmd = self._law.step(t, state, ref)
        self._n += 1
        if self._n % 7 == 0:
            return replace(cmd, euler_accel_rad_s2=np.array([math.nan, 0.0, math.inf]))
        if self._n % 11 == 0:
            return replace(cmd, euler_accel_rad_s2=np.array([1e30, -1e30, 1e30]))
        return cmd


def test_send_guard_replaces_unsafe_setpoints():
    cfg = demo_config()
    settings = fast_settings(cfg)
    result, fake = _fly(2.0, law=_NanLaw(demo_law(cfg)), settings=settings)
    assert result.stop_reason is StopReason.DURATION, result.message
    assert result.guarded_commands > 0 and result.rejected_by["command-guard"] == result.guarded_commands
    _assert_commands_safe(fake, settings.rate_limit_rad_s)
    assert "guarded" in result.summary()


# ------------------------------------------------------------------------------------------- 2. peers


def _spoof(fake: RecordingFake, client: OffboardClient, stop_after_s: float = 2.5) -> None:
    """A spoofer on the client's port: ATTITUDE and HEARTBEAT from system 2, and from system 1 component 2."""
    addr = client.local_address()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink = fuzz._Sink()
    others = [mavlink.MAVLink(sink, srcSystem=2, srcComponent=1), mavlink.MAVLink(sink, srcSystem=1, srcComponent=2)]
    posctl = codec.px4_custom_mode(codec.PX4_MAIN_MODE_POSCTL)
    _wait_offboard_for(fake, 0.2)
    end = time.monotonic() + stop_after_s
    while time.monotonic() < end:
        for mav in others:
            for msg in (
                mav.attitude_encode(int(fake.t * 1000), 0.8, -0.8, 2.0, 9.0, -9.0, 9.0),
                mav.heartbeat_encode(2, codec.MAV_AUTOPILOT_PX4, 129, posctl, 4),
                mav.command_ack_encode(codec.MAV_CMD_DO_SET_MODE, codec.MAV_RESULT_DENIED, 0, 0, 245, 191),
            ):
                with contextlib.suppress(OSError):
                    sock.sendto(bytes(msg.pack(mav)), addr)
        time.sleep(0.01)
    sock.close()


def test_spoofer_on_the_same_port_is_ignored():
    result, _ = _fly(3.0, during=_spoof)
    assert result.stop_reason is StopReason.DURATION, result.message
    _assert_tracked(result)
    assert result.ignored_by.get("2/1", 0) > 50 and result.ignored_by.get("1/2", 0) > 50
    assert result.ignored_peers >= result.ignored_by["2/1"] + result.ignored_by["1/2"]


# ------------------------------------------------------------------------------------------- 3. signing


def test_signed_flight_refuses_an_unsigned_spoofer():
    settings = fast_settings()
    result, fake = _fly(3.0, signing_key=KEY, fake_key=KEY, during=_spoof_as_autopilot, settings=settings)
    assert result.stop_reason is StopReason.DURATION, result.message
    assert result.signed
    assert np.all(result.funnel_ratio_max < 1.0)
    assert result.rejected_by.get("bad-signature", 0) > 50  # the spoofer's frames (and the fake's unsigned GCS)
    assert fake.parser.signing.goodsig_count > 100  # the client's frames were signed with the key
    assert fake.parser.signing.reject_count == 0


def _spoof_as_autopilot(fake: RecordingFake, client: OffboardClient) -> None:
    """Without the key, as system 1 component 1: wild ATTITUDE, a POSCTL heartbeat, a wrongly signed frame."""
    addr = client.local_address()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink = fuzz._Sink()
    mav = mavlink.MAVLink(sink, srcSystem=1, srcComponent=1)
    wrong = mavlink.MAVLink(sink, srcSystem=1, srcComponent=1)
    wrong.signing.secret_key, wrong.signing.sign_outgoing, wrong.signing.link_id = bytes(32), True, 7
    wrong.signing.timestamp = int((time.time() - 1420070400) * 100_000) + 10_000_000
    posctl = codec.px4_custom_mode(codec.PX4_MAIN_MODE_POSCTL)
    _wait_offboard_for(fake, 0.2)
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        for m in (mav, wrong):
            for msg in (
                m.attitude_encode(int(fake.t * 1000) + 1, 0.8, -0.8, 2.0, 9.0, -9.0, 9.0),
                m.heartbeat_encode(2, codec.MAV_AUTOPILOT_PX4, 129, posctl, 4),
            ):
                with contextlib.suppress(OSError):
                    sock.sendto(bytes(msg.pack(m)), addr)
        time.sleep(0.01)
    sock.close()


def test_signed_replay_of_an_old_frame_is_rejected():
    replayed = []

    def replay(fake: RecordingFake, client: OffboardClient) -> None:
        _wait_offboard_for(fake, 0.3)
        old: list[bytes] = []
        deadline = time.monotonic() + 5.0
        while len(old) < 20 and time.monotonic() < deadline:
            old = [f for f in list(fake.sent_frames) if f[0] == 0xFD and f[7] == 30 and f[2] & 1][:20]
            time.sleep(0.01)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for frame in old * 5:  # one burst: paced sends could outlast the flight on a loaded machine
            sock.sendto(frame, client.local_address())
            replayed.append(frame)
        sock.close()

    result, _ = _fly(2.5, signing_key=KEY, fake_key=KEY, during=replay)
    assert result.stop_reason is StopReason.DURATION, result.message
    assert len(replayed) == 100
    assert result.rejected_by.get("bad-signature", 0) >= 100  # every replay (plus the fake's unsigned GCS beats)
    assert result.rejected_by.get("attitude-out-of-order", 0) == 0  # refused by the signature, not by time


def test_signing_key_must_be_32_bytes():
    from funnelpilot.mavlink.flight import ClientError

    with pytest.raises(ClientError, match="32 bytes"):
        OffboardClient("udpin:127.0.0.1:0", None, signing_key=b"short")
    assert "signing" not in repr(fast_settings())


# --------------------------------------------------------------------------------------- 4. law error


class _FailingLaw(_NanLaw):
    def step(self, t, state, ref):
        self._n += 1
        if self._n > 100:
            raise ZeroDivisionError("gain schedule divided by zero")
        return self._law.step(t, state, ref)


def test_law_exception_stops_and_hands_back(tmp_path):
    cfg = demo_config()
    result, fake = _fly(5.0, law=_FailingLaw(demo_law(cfg)))
    assert result.stop_reason is StopReason.LAW_ERROR
    assert "ZeroDivisionError" in result.message and "divided by zero" in result.message
    assert "accepted" in result.handback
    assert not fake.offboard
    assert result.t.size == 100


# --------------------------------------------------------------------------------------- 6. reboot


def test_autopilot_reboot_mid_flight_reengages():
    def reboot(fake: RecordingFake, client: OffboardClient) -> None:
        _wait_offboard_for(fake, 1.0)
        fake.reboot()

    result, fake = _fly(3.0, during=reboot, settings=fast_settings(stale_timeout_s=2.0))
    assert result.stop_reason is StopReason.DURATION, result.message
    assert result.reengaged == 1
    assert any("reboot" in w for w in result.warnings)
    assert result.rejected_by.get("attitude-reboot", 0) >= 1
    assert fake.armed or "accepted" in result.handback
    assert result.t[-1] == pytest.approx(3.0, abs=0.05)
    assert np.all(np.diff(result.t) > 0)  # time since engagement continues across the re-engagement
    commands = [c for c, _ in fake.commands]
    assert attitude_interval_requests(fake) >= 2
    assert commands.count(codec.MAV_CMD_COMPONENT_ARM_DISARM) >= 2


# --------------------------------------------------------------------------------------- 7. stream rate


def attitude_interval_requests(fake) -> int:
    """SET_MESSAGE_INTERVAL requests of ATTITUDE the fake received (the client also asks for its height streams)."""
    return sum(
        1 for c, p in fake.commands if c == codec.MAV_CMD_SET_MESSAGE_INTERVAL and int(p[0]) == codec.MSG_ID_ATTITUDE
    )


def _drop_rate(ignore: bool):
    def drop(fake: RecordingFake, client: OffboardClient) -> None:
        _wait_offboard_for(fake, 0.5)
        fake.ignore_interval = ignore
        fake.interval_s = 0.25  # 4 Hz, MAVProxy's --streamrate default

    return drop


def test_stream_rate_drop_is_resent_and_recovers():
    result, fake = _fly(6.0, during=_drop_rate(False), settings=fast_settings(stale_timeout_s=2.0))
    assert result.stop_reason is StopReason.DURATION, result.message
    assert any("rate dropped" in w for w in result.warnings)
    assert attitude_interval_requests(fake) >= 2


def test_stream_rate_drop_that_persists_stops():
    result, _ = _fly(30.0, during=_drop_rate(True), settings=fast_settings(stale_timeout_s=2.0))
    assert result.stop_reason is StopReason.STREAM_RATE, result.message
    assert "Hz" in result.message and "MAVProxy --streamrate?" in result.message  # nothing arrived out of order
    assert any("rate dropped" in w for w in result.warnings)


# --------------------------------------------------------------------------------------- 5. misuse (CLI)


def _run_fly(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(
        cli_argv("fly", *args),
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


def _free_port(kind=socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _assert_usage_error(out: subprocess.CompletedProcess, *words: str) -> None:
    assert out.returncode == 2, (out.returncode, out.stderr)
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert "Traceback" not in out.stderr
    for w in words:
        assert w.lower() in lines[0].lower(), lines[0]


def test_misuse_bad_scheme():
    _assert_usage_error(_run_fly("--url", "foo:bar:1"), "scheme")


def test_misuse_missing_serial_device():
    _assert_usage_error(_run_fly("--url", "/dev/ttyDOESNOTEXIST,57600"), "cannot open")


def test_misuse_connection_refused():
    _assert_usage_error(_run_fly("--url", f"tcp:127.0.0.1:{_free_port(socket.SOCK_STREAM)}"), "refused")


def test_misuse_port_in_use():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        out = _run_fly("--url", f"udpin:127.0.0.1:{s.getsockname()[1]}", "--heartbeat-timeout", "1")
    _assert_usage_error(out, "in use")


@pytest.mark.parametrize("size", [0, 16, 31, 33, 64])
def test_misuse_signing_key_wrong_length(tmp_path, size):
    key = tmp_path / "key"
    key.write_bytes(b"\x5a" * size)
    out = _run_fly("--url", f"udpin:127.0.0.1:{_free_port()}", "--signing-key", str(key))
    _assert_usage_error(out, "32 bytes")
    assert "5a5a" not in out.stderr.lower() and "ZZZZ" not in out.stderr


def test_misuse_signing_key_missing_file(tmp_path):
    out = _run_fly("--url", f"udpin:127.0.0.1:{_free_port()}", "--signing-key", str(tmp_path / "nope"))
    _assert_usage_error(out, "signing key")


@pytest.mark.parametrize(
    "text",
    ["scenario: [unclosed", "offboard:\n  hover_thrust: 2.0\n", "offboard:\n  on_exit: explode\n", "- a list\n"],
)
def test_misuse_bad_config(tmp_path, text):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text)
    out = _run_fly("--url", f"udpin:127.0.0.1:{_free_port()}", "--config", str(cfg), "--heartbeat-timeout", "1")
    assert out.returncode == 2, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr


def test_misuse_unreadable_config(tmp_path):
    out = _run_fly("--url", f"udpin:127.0.0.1:{_free_port()}", "--config", str(tmp_path / "missing.yaml"))
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


# --------------------------------------------------------------------------------------- 4. no data lost (CLI)


def _default_sigint() -> None:
    """In the client before it starts: Ctrl-C as a terminal delivers it. A shell's background job (``cmd &``)
    inherits SIGINT ignored, and Python then installs no KeyboardInterrupt handler: the test would hang."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_flight(tmp_path: Path, *extra: str) -> tuple[subprocess.Popen, subprocess.Popen, Path]:
    """``funnelpilot fly --duration 600 --log`` on a free port, then the mock streaming to it."""
    port = _free_port()
    log = tmp_path / "flight.tlog"
    client = subprocess.Popen(
        cli_argv("fly", "--url", f"udpin:127.0.0.1:{port}", "--duration", "600", "--arm", "--log", str(log), *extra),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        preexec_fn=_default_sigint,  # noqa: PLW1509 - no threads run in the test process at this point
    )
    mock = subprocess.Popen(
        mock_argv("px4", port),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    line = mock.stdout.readline()
    assert "listening on" in line, line + mock.stderr.read()
    deadline = time.monotonic() + 30
    csv_path = log.with_suffix(".csv")
    while time.monotonic() < deadline:  # engaged and logging
        if csv_path.exists() and csv_path.stat().st_size > 20_000:
            break
        assert client.poll() is None, client.communicate()
        time.sleep(0.1)
    else:
        pytest.fail("the flight did not engage")
    return client, mock, log


def _stop_mock(mock: subprocess.Popen) -> None:
    if mock.poll() is None:
        mock.terminate()
    with contextlib.suppress(subprocess.TimeoutExpired):
        mock.communicate(timeout=10)
    if mock.poll() is None:
        mock.kill()
        mock.communicate()


def _read_back(log: Path) -> tuple[dict[str, int], float, list[list[str]]]:
    """Message counts of the .tlog (pymavlink), its last record's time [s since epoch], the CSV's whole rows."""
    conn = mavutil.mavlink_connection(str(log))
    kinds: dict[str, int] = {}
    while (msg := conn.recv_match()) is not None:
        kinds[msg.get_type()] = kinds.get(msg.get_type(), 0) + 1
    conn.close()
    data = log.read_bytes()
    last_t, i = 0.0, 0
    while i + 8 + 12 <= len(data):  # walk the records: 8-byte time, then a MAVLink 2 frame
        (usec,) = struct.unpack(">Q", data[i : i + 8])
        frame_len = 12 + data[i + 9] + (13 if data[i + 10] & 1 else 0)
        if i + 8 + frame_len > len(data):
            break
        last_t, i = usec / 1e6, i + 8 + frame_len
    text = log.with_suffix(".csv").read_text()
    rows = list(csv.reader(text.splitlines()))
    if not text.endswith("\n"):
        rows = rows[:-1]  # a partial last line may be dropped
    for row in rows[1:]:
        [float(x) for x in row]
    return kinds, last_t, rows


@pytest.mark.skipif(not (ROOT / "sitl_mock" / "__main__.py").exists(), reason="no mock")
@pytest.mark.parametrize(
    ("signum", "words"), [(signal.SIGTERM, "terminated (SIGTERM)"), (signal.SIGINT, "interrupted")]
)
def test_sigterm_and_ctrl_c_end_the_flight_and_close_the_logs(tmp_path, signum, words):
    client, mock, log = _start_flight(tmp_path)
    try:
        client.send_signal(signum)
        out, err = client.communicate(timeout=30)
    finally:
        if client.poll() is None:
            client.kill()
        _stop_mock(mock)
    assert client.returncode == 0, err
    assert words in out and "handback: hold" in out, out
    kinds, _, rows = _read_back(log)
    assert kinds["ATTITUDE"] > 50 and kinds["SET_ATTITUDE_TARGET"] > 50
    assert len(rows) > 50 and rows[0][0] == "t"
    assert log.with_suffix(".csv").read_text().endswith("\n")  # closed properly


@pytest.mark.skipif(not (ROOT / "sitl_mock" / "__main__.py").exists(), reason="no mock")
def test_sigkill_loses_at_most_the_last_flush_interval(tmp_path):
    from funnelpilot.mavlink.client import LOG_FLUSH_INTERVAL_S

    client, mock, log = _start_flight(tmp_path)
    try:
        time.sleep(1.0)
        killed_at = time.time()
        os.kill(client.pid, signal.SIGKILL)
        client.communicate(timeout=10)
    finally:
        _stop_mock(mock)
    kinds, last_t, rows = _read_back(log)
    assert kinds["ATTITUDE"] > 50 and kinds["SET_ATTITUDE_TARGET"] > 50
    assert len(rows) > 50
    assert killed_at - last_t <= LOG_FLUSH_INTERVAL_S + 0.3, killed_at - last_t


def test_summary_and_json_show_the_counters():
    from funnelpilot.flycli import flight_summary

    result, _ = _fly(1.0, during=_spoof)
    link = flight_summary(result, demo_config())["link"]
    assert set(link) >= {"rejected", "rejected_by", "ignored_peers", "guarded_commands", "reengaged", "signed"}
    assert link["ignored_peers"] == result.ignored_peers > 0
    assert re.search(r"\d+ from other peers ignored", result.summary())
    assert DEG > 0


def _mock_supports_signing() -> bool:
    main = ROOT / "sitl_mock" / "__main__.py"
    return main.exists() and "--signing-key" in main.read_text()


@pytest.mark.skipif(not _mock_supports_signing(), reason="the mock has no --signing-key")
def test_signed_flight_end_to_end_with_the_mock(tmp_path):
    import json

    key = tmp_path / "key"
    key.write_bytes(KEY)
    port = _free_port()
    client = subprocess.Popen(
        cli_argv(
            "fly", "--url", f"udpin:127.0.0.1:{port}", "--duration", "3", "--arm", "--json", "--signing-key", str(key)
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    mock = subprocess.Popen(
        mock_argv("px4", port, "--signing-key", str(key)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        out, err = client.communicate(timeout=120)
    finally:
        if client.poll() is None:
            client.kill()
        _stop_mock(mock)
    assert client.returncode == 0, err
    flight = json.loads(out)["flight"]
    assert flight["stop_reason"] == "duration" and flight["engaged"] and flight["funnel_held"]
    assert flight["link"]["signed"] is True
    assert KEY.hex() not in out + err


def _assert_logs_closed(log: Path, min_rows: int) -> None:
    kinds, _, rows = _read_back(log)
    assert kinds["ATTITUDE"] >= min_rows and kinds["SET_ATTITUDE_TARGET"] >= min_rows
    assert len(rows) >= min_rows and log.with_suffix(".csv").read_text().endswith("\n")


def test_lost_link_closes_the_logs(tmp_path):
    cfg = demo_config()
    client = OffboardClient("udpin:127.0.0.1:0", fast_settings(cfg)).open()
    fake = RecordingFake("px4", client.local_address())
    fake.start()

    def cut(fake=fake):
        _wait_offboard_for(fake, 1.0)
        fake.stopped.set()  # the autopilot falls silent

    threading.Thread(target=cut, daemon=True).start()
    try:
        result = client.fly(demo_law(cfg), demo_reference(cfg), 30.0, arm=True, log_path=tmp_path / "f.tlog")
    finally:
        client.close()
        fake.stop()
    assert result.stop_reason is StopReason.STALE_TELEMETRY
    _assert_logs_closed(tmp_path / "f.tlog", 100)


def test_law_exception_closes_the_logs(tmp_path):
    cfg = demo_config()
    client = OffboardClient("udpin:127.0.0.1:0", fast_settings(cfg)).open()
    fake = RecordingFake("px4", client.local_address())
    fake.start()
    try:
        result = client.fly(
            _FailingLaw(demo_law(cfg)), demo_reference(cfg), 30.0, arm=True, log_path=tmp_path / "f.tlog"
        )
    finally:
        client.close()
        fake.stop()
    assert result.stop_reason is StopReason.LAW_ERROR
    _assert_logs_closed(tmp_path / "f.tlog", 100)


def _fly_against_mock(
    tmp_path: Path, *extra: str, mock_args: tuple[str, ...] = (), timeout: float = 120, flavor: str = "px4"
) -> tuple[int, str, str]:
    """``funnelpilot fly --arm`` on a free port with ``extra`` arguments, the mock streaming to it; its exit."""
    port = _free_port()
    client = subprocess.Popen(
        cli_argv("fly", "--url", f"udpin:127.0.0.1:{port}", "--arm", *extra),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    mock = subprocess.Popen(
        mock_argv(flavor, port, *mock_args),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        out, err = client.communicate(timeout=timeout)
    finally:
        if client.poll() is None:
            client.kill()
        _stop_mock(mock)
    return client.returncode, out, err


@pytest.mark.skipif(not (ROOT / "sitl_mock" / "__main__.py").exists(), reason="no mock")
@pytest.mark.parametrize("debug", [False, True])
def test_cli_law_error_exits_1_without_traceback(tmp_path, debug):
    text = (ROOT / "src" / "funnelpilot" / "data" / "demo.yaml").read_text()
    text = re.sub(r"reference_deg: .*", 'reference_deg: ["sqrt(1.5 - t) - sqrt(1.5)", "0", "0"]', text, count=1)
    cfg = tmp_path / "bad_reference.yaml"
    cfg.write_text(text)  # the reference cannot be evaluated after t = 1.5 s: a failure inside the loop
    code, out, err = _fly_against_mock(tmp_path, "--config", str(cfg), "--duration", "5", *(["--debug"] * debug))
    assert code == 1, err
    assert "(law-error)" in out and "handback: hold" in out
    assert "the law raised" in err
    assert ("Traceback" in err) is debug


def _mock_has_faults() -> bool:
    settings = ROOT / "sitl_mock" / "settings.py"
    return settings.exists() and "reboot_at_s" in settings.read_text()


@pytest.mark.skipif(not _mock_has_faults(), reason="the mock has no fault injection")
def test_mock_reboot_mid_flight_is_reengaged(tmp_path):
    import json

    code, out, err = _fly_against_mock(
        tmp_path, "--duration", "6", "--json", "--reboot-wait", "10", mock_args=("--mock", "reboot_at_s=3")
    )
    assert code == 0, err
    flight = json.loads(out)["flight"]
    assert flight["stop_reason"] == "duration" and flight["funnel_held"], flight
    assert flight["link"]["reengaged"] == 1 and flight["link"]["rejected_by"]["attitude-reboot"] >= 1
    assert any("reboot" in w for w in flight["warnings"])


@pytest.mark.skipif(not _mock_has_faults(), reason="the mock has no fault injection")
def test_ardupilot_reboot_mid_flight_is_reengaged(tmp_path):
    """ArduPilot streams nothing after a reboot until asked: while it waits, the client asks for ATTITUDE again
    once the rebooted autopilot's HEARTBEAT is back, and re-engages."""
    import json

    code, out, err = _fly_against_mock(
        tmp_path,
        "--duration", "6", "--json", "--reboot-wait", "10",
        mock_args=("--mock", "reboot_at_s=3"), flavor="ardupilot",
    )  # fmt: skip
    assert code == 0, err
    flight = json.loads(out)["flight"]
    assert flight["autopilot"] == "ardupilot" and flight["stop_reason"] == "duration", flight
    assert flight["link"]["reengaged"] == 1 and flight["funnel_held"]


@pytest.mark.skipif(not _mock_has_faults(), reason="the mock has no fault injection")
def test_mock_reboot_without_reboot_wait_stops_on_stale_telemetry(tmp_path):
    import json

    code, out, _ = _fly_against_mock(tmp_path, "--duration", "6", "--json", mock_args=("--mock", "reboot_at_s=3"))
    assert code == 1
    assert json.loads(out)["flight"]["stop_reason"] == "stale-telemetry"


@pytest.mark.skipif(not _mock_has_faults(), reason="the mock has no fault injection")
def test_mock_lossy_reordering_duplicating_link_keeps_the_funnel(tmp_path):
    import json

    faults = ("loss_ratio=0.3", "reorder_ratio=0.05", "duplicate_ratio=0.05", "seed=3")
    mock_args = tuple(x for f in faults for x in ("--mock", f))
    code, out, err = _fly_against_mock(tmp_path, "--duration", "6", "--json", mock_args=mock_args)
    assert code == 0, err
    flight = json.loads(out)["flight"]
    assert flight["stop_reason"] == "duration" and flight["funnel_held"], flight
    link = flight["link"]
    assert link["out_of_order"] > 0 and link["rejected_by"]["attitude-out-of-order"] == link["out_of_order"]
    assert link["guarded_commands"] == 0


@pytest.mark.skipif(not _mock_has_faults(), reason="the mock has no fault injection")
def test_gaps_count_steps_longer_than_three_periods_exactly(tmp_path):
    """With 20 % of the ATTITUDE lost, ``gaps`` is the number of time_boot_ms steps longer than 3 periods (12 ms
    at 250 Hz) in the stream the client read, counted from its .tlog; steps of exactly 12 ms are not gaps."""
    import json

    from pymavlink import mavutil

    log = tmp_path / "f.tlog"
    code, out, err = _fly_against_mock(
        tmp_path,
        "--duration",
        "3",
        "--json",
        "--log",
        str(log),
        mock_args=("--mock", "loss_ratio=0.2", "--mock", "seed=5"),
    )
    assert code == 0, err
    flight = json.loads(out)["flight"]
    conn = mavutil.mavlink_connection(str(log))
    ms, answered = [], False
    while (msg := conn.recv_match()) is not None:
        kind = msg.get_type()
        if kind == "COMMAND_ACK" and msg.command == 511 and msg.get_srcSystem() == 1:
            answered = True  # gaps count from the first ATTITUDE after the rate request was answered
        elif kind == "ATTITUDE" and answered:
            ms.append(msg.time_boot_ms)
    steps = [b - a for a, b in zip(ms, ms[1:])]
    assert steps.count(12) > 0  # the case the rule must not count
    assert flight["link"]["gaps"] == sum(step > 12 for step in steps)


@pytest.mark.skipif(not _mock_has_faults(), reason="the mock has no fault injection")
def test_no_hand_back_to_an_autopilot_seen_rebooting(tmp_path):
    """Telemetry lost to a reboot (0.8 s of boot silence), no --reboot-wait: the hand-back begun in the silence
    is not retried once the rebooted autopilot's clock is seen; the client leaves its boot mode alone."""
    import json

    code, out, err = _fly_against_mock(
        tmp_path, "--duration", "6", "--json", mock_args=("--mock", "reboot_at_s=3", "--mock", "reboot_boot_s=0.8")
    )
    assert code == 1, err
    flight = json.loads(out)["flight"]
    assert flight["stop_reason"] == "stale-telemetry"
    assert flight["link"]["rejected_by"].get("attitude-reboot", 0) >= 1
    assert flight["handback"].startswith("none (the autopilot rebooted")


@pytest.mark.skipif(not _mock_has_faults(), reason="the mock has no fault injection")
def test_no_hand_back_to_an_ardupilot_seen_disarmed_after_a_reboot(tmp_path):
    """ArduPilot streams no ATTITUDE after a reboot, so no clock is seen going back; its HEARTBEAT (0.8 s of boot
    silence: after the hand-back's first try, before its retry) shows it disarmed after it flew armed: the retry
    is not sent, its boot mode is left."""
    import json

    code, out, err = _fly_against_mock(
        tmp_path,
        "--duration", "8", "--json",
        mock_args=("--mock", "reboot_at_s=4", "--mock", "reboot_boot_s=0.8"), flavor="ardupilot",
    )  # fmt: skip
    assert code == 1, err
    flight = json.loads(out)["flight"]
    assert flight["stop_reason"] == "stale-telemetry"
    assert flight["handback"].startswith("none (the vehicle is disarmed"), flight["handback"]


@pytest.mark.skipif(not _mock_has_faults(), reason="the mock has no fault injection")
def test_reengaging_after_a_reboot_goes_on_from_the_present_heading(tmp_path):
    """Re-engaged after a reboot, the reference goes on from where it was, relative to the heading then: the yaw
    error stays as small as before the reboot. Before, the yaw the reference had turned was counted twice (a
    9.5 deg step at 2.5 s into the demo's 20 sin(0.2 t) deg yaw)."""
    import csv
    import json

    log = tmp_path / "f.tlog"
    code, out, err = _fly_against_mock(
        tmp_path,
        "--duration", "6", "--json", "--reboot-wait", "10", "--log", str(log),
        mock_args=("--mock", "reboot_at_s=4"),
    )  # fmt: skip
    assert code == 0, err
    assert json.loads(out)["flight"]["link"]["reengaged"] == 1
    with open(log.with_suffix(".csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    boot_ms = [int(r["time_boot_ms"]) for r in rows]
    first_after = next(i for i in range(1, len(rows)) if boot_ms[i] < boot_ms[i - 1])  # the rebooted clock
    yaw_before = abs(float(rows[first_after - 1]["e_yaw"]))
    yaw_after = max(abs(float(r["e_yaw"])) for r in rows[first_after : first_after + 25])
    assert yaw_before < 0.01 and yaw_after < 0.02, (yaw_before, yaw_after)  # [rad]
