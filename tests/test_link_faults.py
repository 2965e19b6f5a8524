"""Link faults injected by the mock (``mock:`` keys, seeded), flown by the real client over loopback UDP.

Each test runs ``python -m sitl_mock`` as a subprocess with ``--mock KEY=VALUE`` overrides and flies it with the
in-process ``OffboardClient`` (as tests/test_client.py does). Lockstep where the fault does not need wall time
(loss, reboot), realtime where it does (delays, reordering, outages: the client's stale timeout is wall time).
"""

from __future__ import annotations

import csv
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from funnelpilot.config import load_config
from funnelpilot.mavlink.client import OffboardClient
from funnelpilot.mavlink.flight import OffboardSettings, StopReason
from funnelpilot.scenario import ReferenceSignal, build_law

ROOT = Path(__file__).resolve().parents[1]
DEG = np.pi / 180.0
POSCTL_MODE = 3 << 16
SUMMARY = re.compile(r"stopped \((\S+)\) t=([\d.]+) s .* mode=(\S+) armed=(\w+) .*obeyed_since_boot=(\d+)")


class FaultyMock:
    """``python -m sitl_mock`` with link faults, sending to the client's port; ``finish`` returns its output."""

    def __init__(self, target: tuple[str, int], faults: dict[str, object], *, lockstep: bool, extra=()) -> None:
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "src")]))
        cmd = [sys.executable, "-m", "sitl_mock", "--flavor", "px4", "--bind", "127.0.0.1:0"]
        cmd += ["--lockstep" if lockstep else "--realtime", "--target", f"{target[0]}:{target[1]}", *extra]
        for key, value in faults.items():
            cmd += ["--mock", f"{key}={value}"]
        self.proc = subprocess.Popen(
            cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        line = self.proc.stdout.readline()
        if "listening on" not in line:
            self.proc.kill()
            raise RuntimeError(f"sitl_mock did not start: {line!r} {self.proc.stdout.read()!r}")

    def finish(self, after_s: float = 0.0) -> str:
        """SIGTERM after ``after_s`` [s] of wall time; the mock's whole output (events and the summary)."""
        time.sleep(after_s)
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            out, _ = self.proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
        return out


def fly_with_faults(faults: dict[str, object], duration_s: float, *, lockstep: bool, extra=(), after_s: float = 0.0):
    """(FlightResult, mock output) of one flight of the demo scenario through a faulty mock."""
    cfg = load_config(None)
    settings = OffboardSettings.from_config(
        cfg, heartbeat_timeout_s=5.0, command_timeout_s=0.5, prestream_s=0.3, mode_retry_delay_s=0.1
    )
    client = OffboardClient("udpin:127.0.0.1:0", settings).open()
    mock = FaultyMock(client.local_address(), faults, lockstep=lockstep, extra=extra)
    try:
        law, ref = build_law(cfg), ReferenceSignal(cfg["scenario"]["reference_deg"])
        result = client.fly(law, ref, duration_s, arm=True)
    finally:
        client.close()
        out = mock.finish(after_s)
    return result, out


def summary_of(out: str) -> re.Match:
    match = SUMMARY.search(out)
    assert match, out
    return match


def count(out: str, key: str) -> int:
    return int(re.search(rf"\b{key}=(\d+)", out).group(1))


@pytest.mark.parametrize("loss", [0.1, 0.3])
def test_loss(loss):
    """Loss of 10 % / 30 % of the telemetry and of the setpoints (lockstep, seeded): the client flies on, counts
    each hole of more than 3 ATTITUDE periods as a gap, and the funnel holds (max |e|/theta_b about 0.28 at 30 %: a
    lost setpoint only leaves the previous one flown one step longer)."""
    result, out = fly_with_faults({"loss_ratio": loss, "seed": 7}, 3.0, lockstep=True)
    assert result.stop_reason is StopReason.DURATION, result.message
    assert result.engaged and result.gaps > 0
    assert count(out, "lost_out") > 0 and count(out, "lost_in") > 0
    assert np.all(result.funnel_ratio_max < 1.0), result.funnel_ratio_max


def test_latency_and_jitter(tmp_path):
    """Link delay 20 ms + jitter up to 10 ms on every outgoing datagram, and the attitude 10 ms old (realtime): the
    loop latency the mock measures (ATTITUDE sent -> its setpoint back) grows by at least the delay; the client
    completes the flight with the funnel held."""
    log = tmp_path / "latency.csv"
    faults = {"link_delay_s": 0.02, "jitter_s": 0.01, "latency_s": 0.01, "seed": 3}
    result, out = fly_with_faults(faults, 3.0, lockstep=False, extra=("--latency-log", str(log)))
    assert result.stop_reason is StopReason.DURATION, result.message
    assert np.all(result.funnel_ratio_max < 1.0), result.funnel_ratio_max
    with open(log) as f:
        lat_ms = np.array([float(r["latency_us"]) / 1000.0 for r in csv.DictReader(f)])
    assert lat_ms.size > 300
    median, p99 = np.median(lat_ms), np.percentile(lat_ms, 99)
    assert 20.0 <= median < 60.0, (median, p99)  # the 20 ms delay + up to 10 ms jitter + the client's own time
    assert p99 < 250.0, (median, p99)  # generous: the 2 CPUs may be shared
    assert count(out, "delayed") > 0


def test_reordering_and_duplicates():
    """5 % of the datagrams held back 20 ms (overtaken by newer ones) and 5 % sent twice (realtime): the client
    skips each stale or repeated ATTITUDE and counts it (out_of_order); the funnel is not affected."""
    faults = {"reorder_ratio": 0.05, "duplicate_ratio": 0.05, "seed": 11}
    result, out = fly_with_faults(faults, 3.0, lockstep=False)
    assert result.stop_reason is StopReason.DURATION, result.message
    assert result.out_of_order > 10, result.out_of_order
    assert np.all(result.funnel_ratio_max < 1.0), result.funnel_ratio_max
    assert count(out, "reordered") > 0 and count(out, "duplicated") > 0


def test_outage_shorter_than_stale_timeout():
    """0.3 s without telemetry (both ways, realtime; stale_timeout_s is 0.5 s, PX4's COM_OF_LOSS_T 1 s): the client
    keeps flying, counts the gap, and finishes; the mock never leaves OFFBOARD."""
    result, out = fly_with_faults({"outage_start_s": 2.5, "outage_duration_s": 0.3}, 3.0, lockstep=False)
    assert result.stop_reason is StopReason.DURATION, result.message
    assert result.gaps >= 1
    assert "offboard lost" not in out
    assert count(out, "silenced") > 0


def test_outage_longer_than_stale_timeout():
    """3 s without telemetry (realtime): the client stops with stale-telemetry after 0.5 s; the mock, with no
    setpoint for COM_OF_LOSS_T = 1 s, falls back by itself to the mode COM_OBL_RC_ACT names (0, PX4's default:
    Position mode, POSCTL; the offboard-loss failsafe)."""
    result, out = fly_with_faults({"outage_start_s": 2.5, "outage_duration_s": 3.0}, 600.0, lockstep=False, after_s=1.0)
    assert result.stop_reason is StopReason.STALE_TELEMETRY, result.message
    assert result.engaged
    assert "offboard lost (no setpoint for 1 s) -> POSCTL (COM_OBL_RC_ACT 0)" in out
    assert summary_of(out).group(3) == "POSCTL"


def test_reboot_mid_flight():
    """The autopilot reboots at t = 3 s (lockstep): time_boot_ms restarts at 0, it comes back disarmed in POSCTL
    after 1.5 s of silence and forgets whom it obeyed. The client stops commanding (its telemetry went stale or
    time went backwards): no setpoint is obeyed with the old state and the mock ends disarmed in a non-offboard
    mode. If the client re-engages after the reboot (``reengaged``), it re-arms and flies again: then the mock
    obeys setpoints from the new engagement only."""
    result, out = fly_with_faults({"reboot_at_s": 3.0, "reboot_boot_s": 1.5}, 600.0, lockstep=True, after_s=3.0)
    assert result.engaged
    assert "rebooting" in out and count(out, "reboots") == 1
    match = summary_of(out)
    reengaged = getattr(result, "reengaged", 0)
    if reengaged:
        assert int(match.group(5)) > 0
    else:
        assert result.stop_reason is not StopReason.DURATION, result.message
        assert int(match.group(5)) == 0  # nothing obeyed after the reboot
        assert match.group(4) == "no" and match.group(3) in ("POSCTL", "AUTO.LOITER")


def test_faults_are_seeded():
    """The fault model's draws repeat for the same seed (pure, no sockets)."""
    from sitl_mock.faults import FaultSettings, LinkFaults

    def draws(seed: int) -> list[float]:
        f = LinkFaults(FaultSettings(jitter_s=0.01, reorder_ratio=0.2, duplicate_ratio=0.2, seed=seed))
        return [r for i in range(200) for r, _, _ in f.schedule(b"x", None, float(i))]

    assert draws(5) == draws(5) and draws(5) != draws(6)


def test_reboot_in_process():
    """The reboot itself (no client): at reboot_at_s the mock goes silent for reboot_boot_s, then its first
    HEARTBEAT shows the boot mode, disarmed, and time_boot_ms restarts near 0; the owner is forgotten."""
    import io

    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from sitl_mock.server import MockServer, ServerOptions
    from sitl_mock.settings import settings_from_config
    from sitl_mock.vehicle import MockVehicle

    cfg = load_config(None)
    cfg["mock"].update(reboot_at_s=1.0, reboot_boot_s=0.5)
    v = MockVehicle(settings_from_config(cfg, "px4", armed_at_boot=True))
    server = MockServer(v, ServerOptions(bind=("127.0.0.1", 0), target=("127.0.0.1", 9)), err=io.StringIO())
    sent: list[tuple[float, bytes]] = []
    server._raw_send = lambda data, dest: sent.append((v.t_s, bytes(data)))
    server.owner = (245, 191)
    try:
        while v.t_s < 2.5:
            server._step()
    finally:
        server.sock.close()
    parser = mavlink.MAVLink(None)
    msgs = [(t, m) for t, d in sent for m in parser.parse_buffer(d) or []]
    assert not [t for t, _ in msgs if 1.0 < t < 1.5 - 1e-9]  # silent while booting
    after = [(t, m) for t, m in msgs if t >= 1.5 - 1e-9]
    hb = next(m for _, m in after if m.get_type() == "HEARTBEAT")
    assert hb.custom_mode == POSCTL_MODE and not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    att = next(m for _, m in after if m.get_type() == "ATTITUDE")
    assert att.time_boot_ms <= 600
    before = [m.time_boot_ms for t, m in msgs if t <= 1.0 and m.get_type() == "ATTITUDE"]
    assert before and before[-1] >= 980 and att.time_boot_ms < before[-1]
    assert v.reboots == 1 and server.owner is None and not v.armed
