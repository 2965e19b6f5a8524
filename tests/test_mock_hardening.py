"""The mock's defences: MAVLink 2 signing, whom it obeys (peers), and its receive path under fuzzing.

Most tests drive ``MockServer.receive`` in-process with frames built by pymavlink senders (the server's socket is
real, its sends are captured); the CLI tests run ``python -m sitl_mock`` over loopback UDP.
"""

from __future__ import annotations

import importlib.util
import io
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from funnelpilot.config import load_config
from sitl_mock.px4.params import HARD_RATE_LIMIT_DEG_S
from sitl_mock.server import SIGNING_EPOCH_S, MockServer, ServerOptions
from sitl_mock.settings import settings_from_config
from sitl_mock.vehicle import MockVehicle

ROOT = Path(__file__).resolve().parents[1]
PEER_A, PEER_B = ("127.0.0.1", 9), ("127.0.0.1", 10)
OFFBOARD = 6 << 16
POSCTL = 3 << 16
ARM, SET_MODE = 400, 176


def make_server(flavor: str = "px4", **options) -> tuple[MockServer, list[bytes]]:
    """A mock on a loopback port and the list its outgoing datagrams are captured in."""
    settings = settings_from_config(load_config(None), flavor)
    server = MockServer(
        MockVehicle(settings), ServerOptions(bind=("127.0.0.1", 0), target=None, **options), err=io.StringIO()
    )
    sent: list[bytes] = []
    server._raw_send = lambda data, dest: sent.append(bytes(data))
    return server, sent


@pytest.fixture
def servers():
    made = []

    def make(flavor: str = "px4", **options):
        server, sent = make_server(flavor, **options)
        made.append(server)
        return server, sent

    yield make
    for server in made:
        server.sock.close()


def sender(sysid: int, compid: int, key: bytes | None = None) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = int((time.time() - SIGNING_EPOCH_S) * 100_000)
    return mav


def command(mav, cmd: int, *params: float) -> bytes:
    p = list(params) + [0.0] * (7 - len(params))
    return mav.command_long_encode(1, 1, cmd, 0, *p).pack(mav)


def setpoint(mav, rates=(0.0, 0.0, 0.0)) -> bytes:
    return mav.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], *rates, 0.5).pack(mav)


def acks(sent: list[bytes], key: bytes | None = None) -> list:
    parser = mavlink.MAVLink(None)
    if key is not None:
        parser.signing.secret_key = key
    out = []
    for data in sent:
        out += [m for m in parser.parse_buffer(data) or [] if m.get_type() == "COMMAND_ACK"]
    sent.clear()
    return out


# ------------------------------------------------------------------------------------------------------ peers


def test_obeys_only_its_client(servers):
    """The first setpoint sender (A) owns the mock until it reboots: a second sender's (B) setpoints, arming,
    disarming and OFFBOARD requests are ignored (no ack) and counted in ``foreign``; anyone may switch it out of
    OFFBOARD (a pilot or GCS taking over)."""
    s, sent = servers()
    v = s.vehicle
    a, b = sender(245, 191), sender(66, 1)
    s.receive(setpoint(a), PEER_A)
    s.receive(setpoint(b, (1.0, 0, 0)), PEER_B)  # the spoofer's setpoint is not stored
    assert s.owner == (245, 191) and s.foreign == 1 and v.setpoints_received == 1
    s.receive(command(b, ARM, 1), PEER_B)
    assert not v.armed and acks(sent) == []
    s.receive(command(a, ARM, 1), PEER_A)
    s.receive(command(a, SET_MODE, 1, 6), PEER_A)
    assert v.armed and v.custom_mode == OFFBOARD and [m.result for m in acks(sent)] == [0, 0]
    s.receive(setpoint(b, (2.0, 0, 0)), PEER_B)
    s.receive(command(b, ARM, 0), PEER_B)
    assert v.armed and v.target.body_rates_rad_s[0] == 0.0 and acks(sent) == []
    s._step()
    assert v.rate_sp_rad_s[0] == 0.0
    s.receive(command(b, SET_MODE, 1, 3), PEER_B)  # leaving OFFBOARD: allowed from anyone
    assert v.custom_mode == POSCTL
    s.receive(command(b, SET_MODE, 1, 6), PEER_B)  # entering it: only the owner
    assert v.custom_mode == POSCTL and s.foreign == 5
    assert "foreign=5" in s.summary(0.0)


def test_owner_is_the_sender_it_armed_for(servers):
    """With no setpoint before, the sender whose arming is accepted becomes the owner."""
    s, sent = servers("ardupilot")
    a, b = sender(245, 191), sender(66, 1)
    s.receive(command(b, ARM, 1), PEER_B)
    assert s.owner == (66, 1) and s.vehicle.armed
    s.receive(setpoint(a), PEER_A)
    s.receive(command(a, ARM, 0), PEER_A)
    assert s.vehicle.armed and s.foreign == 2


def test_accept_any_peer(servers):
    """``accept_any_peer`` (``--accept-any-peer``, ``mock.accept_any_peer``) obeys everyone, as before."""
    s, _ = servers(accept_any_peer=True)
    a, b = sender(245, 191), sender(66, 1)
    s.receive(setpoint(a), PEER_A)
    s.receive(command(a, ARM, 1), PEER_A)
    s.receive(command(b, ARM, 0), PEER_B)
    assert not s.vehicle.armed and s.foreign == 0


# ---------------------------------------------------------------------------------------------------- signing


def test_signing_in_process(servers):
    """With a key: what the mock sends is signed (telemetry included, past the ATTITUDE fast path); unsigned,
    wrongly signed and replayed frames (an old timestamp) are refused and counted in ``bad_signature``; the same
    key's frames are obeyed."""
    key, other = os.urandom(32), os.urandom(32)
    s, sent = servers(signing_key=key)
    v = s.vehicle
    client, unsigned, wrong = sender(245, 191, key), sender(245, 191), sender(245, 191, other)
    arm = command(client, ARM, 1)
    s.receive(arm, PEER_A)
    assert v.armed
    (ack,) = acks(sent, key)
    assert ack.result == 0
    s.receive(command(unsigned, ARM, 0), PEER_B)
    s.receive(command(wrong, ARM, 0), PEER_B)
    s.receive(setpoint(unsigned, (1.0, 0, 0)), PEER_B)  # the setpoint fast path must not skip the check
    assert v.armed and v.setpoints_received == 0 and s.bad_signature == 3 and acks(sent) == []
    s.receive(command(client, ARM, 0), PEER_A)
    assert not v.armed
    s.receive(arm, PEER_A)  # replayed: its timestamp is older than the last one seen
    assert not v.armed and s.bad_signature == 4
    sent.clear()
    for _ in range(5):
        s._step()  # PX4 streams ATTITUDE at 100 Hz from boot
    assert sent and all(d[0] == 0xFD and d[2] & mavlink.MAVLINK_IFLAG_SIGNED for d in sent)
    good, bad = mavlink.MAVLink(None), mavlink.MAVLink(None)
    good.signing.secret_key, bad.signing.secret_key = key, other
    bad.robust_parsing = True
    kinds = {m.get_type() for d in sent for m in good.parse_buffer(d) or []}
    assert "ATTITUDE" in kinds and "BAD_DATA" not in kinds
    assert {m.get_type() for d in sent for m in bad.parse_buffer(d) or []} == {"BAD_DATA"}


def _run_mock(*args: str, **kw) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "src")]))
    return subprocess.Popen(
        [sys.executable, "-m", "sitl_mock", "--flavor", "px4", "--bind", "127.0.0.1:0", *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


@pytest.mark.parametrize("size", [0, 31, 33, 64])
def test_signing_key_of_wrong_length(tmp_path, size):
    """A key file that is not exactly 32 bytes: one line ``sitl_mock: error: ...``, exit 2, the key not shown."""
    path = tmp_path / "key.bin"
    path.write_bytes(b"\x5a" * size)
    proc = _run_mock("--signing-key", str(path))
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and err.startswith("sitl_mock: error: --signing-key:")
    assert "32 bytes" in err and "ZZZZ" not in err


def test_signing_over_the_wire(tmp_path):
    """A pymavlink client with the key arms the mock; a spoofer without it (or with another key) gets no answer and
    is counted in the exit summary; the key appears neither on the command line nor in the output."""
    key = os.urandom(32)
    path = tmp_path / "key.bin"
    path.write_bytes(key)
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=245, source_component=191)
    port = conn.port.getsockname()[1]
    proc = _run_mock("--signing-key", str(path), "--target", f"127.0.0.1:{port}", "--duration", "30")
    try:
        line = proc.stdout.readline()
        mock_port = int(line.split("listening on 127.0.0.1:")[1].split()[0])
        assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5) is not None
        conn.setup_signing(key, sign_outgoing=True)  # after the first frame: mavutil may swap conn.mav for MAVLink 2
        spoofers = []
        for spoof_key in (None, os.urandom(32)):
            spoof = mavutil.mavlink_connection(f"udpout:127.0.0.1:{mock_port}", source_system=245, source_component=191)
            if spoof_key is not None:
                spoof.setup_signing(spoof_key, sign_outgoing=True)
            spoof.mav.command_long_send(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)
            spoofers.append(spoof)
        for spoof in spoofers:
            assert spoof.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5) is None
        # the second of telemetry sent meanwhile (PX4's onboard streams, ~265 datagrams) fills a default UDP receive
        # buffer: read it first, or the ACK would find the buffer full
        while conn.recv_match(blocking=False) is not None:
            pass
        conn.mav.command_long_send(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
        assert ack is not None and ack.result == 0
        assert conn.mav.signing.goodsig_count > 0 and conn.mav.signing.badsig_count == 0
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
        conn.close()
    assert "bad_signature=2" in out and "armed=yes" in out
    text = line + out + err
    assert key.hex() not in text and repr(key) not in text
    assert key.hex() not in " ".join(proc.args)


# ----------------------------------------------------------------------------------------------------- values


def test_parameters_are_range_checked(servers):
    """PARAM_SET with NaN / inf / out-of-range values is refused and counted. PX4: a MC_*RATE_MAX of 0 means the
    hard ceiling (1800 deg/s) of the attitude loop's output. ArduPilot: ATC_RATE_*_MAX in 0..1080 (its @Range),
    0 (its default) is no limit."""
    s, _ = servers()
    v = s.vehicle
    for value in (math.nan, math.inf, -1.0, 5000.0):
        assert not v.set_param("MC_ROLLRATE_MAX", value)
    assert not v.set_param("MPC_THR_HOVER", 2.0) and v.params_rejected == 5
    assert not v.set_param("COM_OBL_RC_ACT", 6.0) and v.params_rejected == 6  # Terminate: not simulated
    assert v.set_param("MC_ROLLRATE_MAX", 0.0)
    v.arm_disarm(1.0)  # armed, the controllers run and read their parameters in SI when one changed
    v.step()
    assert v.autopilot.control_loops.rate_max[0] == pytest.approx(math.radians(HARD_RATE_LIMIT_DEG_S))
    ap, _ = servers("ardupilot")
    w = ap.vehicle
    assert w.param("ATC_RATE_R_MAX") == 0.0
    assert not w.set_param("ATC_RATE_R_MAX", 1081.0) and w.set_param("ATC_RATE_R_MAX", 1080.0)
    w.arm_disarm(1.0)
    w.step()  # the attitude controller reads its parameters in SI when one changed
    assert w.autopilot.attitude_control.rate_max == pytest.approx((math.radians(1080.0), 0.0, 0.0))


def _fuzz_module():
    spec = importlib.util.spec_from_file_location("fuzz_mock", ROOT / "benchmarks" / "fuzz_mock.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_fuzz_short(flavor):
    """A short run of benchmarks/fuzz_mock.py: random bytes, truncated / oversized frames, bad CRCs, MAVLink 1 and
    2, unknown ids, NaN / inf / huge values: no exception, the flown setpoint always finite and within the limits,
    the bad inputs counted."""
    counts = _fuzz_module().run_fuzz(4000, seed=1, flavor=flavor)
    assert counts["crashes"] == 0 and counts["nonfinite"] == 0, counts
    assert counts["rejected"] > 1000 and counts["obeyed"] > 0 and counts["foreign"] > 0, counts
