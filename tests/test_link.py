"""The client's link (``mavlink/link.py``) over real loopback UDP: its fast read gives what pymavlink gives and counts
what pymavlink counts, an unused message is logged and dropped undecoded, a sent frame is counted as ``mav.send``
counts it and reaches the peer, and a bad URL is refused with the offending part named."""

from __future__ import annotations

import socket
import struct
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from funnelpilot.mavlink import codec
from funnelpilot.mavlink.flight import LinkError, TlogWriter
from funnelpilot.mavlink.link import Link, check_url, split_url

USED = frozenset({0, 22, 30, 77, 253})  # the client's USED_MESSAGES


def _frames() -> list[bytes]:
    """ATTITUDE (seq 0), HEARTBEAT (1), SYS_STATUS (2: not used), then ATTITUDE with seq 5 (two frames lost)."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    att = mav.attitude_encode(1234, 0.1, -0.2, 0.3, 0.01, -0.02, 0.03)
    hb = mav.heartbeat_encode(2, 12, 0, 0, 0)
    status = mav.sys_status_encode(0, 0, 0, 500, 12000, -1, 80, 0, 0, 0, 0, 0, 0)
    out = []
    for seq, msg in ((0, att), (1, hb), (2, status)):
        mav.seq = seq
        out.append(bytes(msg.pack(mav)))
    mav.seq = 5
    out.append(bytes(mav.attitude_encode(1238, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav)))
    return out


def _read(read, wait, n: int) -> list:
    """Up to ``n`` messages from ``read()``, waiting with ``wait(timeout_s)`` between tries (2 s at most)."""
    got = []
    deadline = time.monotonic() + 2.0
    while len(got) < n and time.monotonic() < deadline:
        msg = read()
        if msg is None:
            wait(0.05)
        else:
            got.append(msg)
    return got


def test_fast_read_matches_pymavlink_and_counts_alike(tmp_path):
    link = Link.open("udpin:127.0.0.1:0", 245, 191)
    plain = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=245, source_component=191)
    tlog = tmp_path / "in.tlog"
    link.tlog = TlogWriter(tlog)
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as peer:
            for data in _frames():
                peer.sendto(data, link.local_address())
                peer.sendto(data, plain.port.getsockname())
            ours = _read(lambda: link.recv(USED), link.wait, 3)
            theirs = _read(plain.recv_msg, plain.select, 4)
    finally:
        link.tlog.close()
        link.close()
        plain.close()
    assert [m.get_type() for m in ours] == ["ATTITUDE", "HEARTBEAT", "ATTITUDE"]  # SYS_STATUS dropped
    assert [m.get_type() for m in theirs] == ["ATTITUDE", "HEARTBEAT", "SYS_STATUS", "ATTITUDE"]
    assert type(ours[0]) is codec.AttitudeMessage  # the fast path, not pymavlink's parser
    for a, b in ((ours[0], theirs[0]), (ours[2], theirs[3])):
        for name in ("time_boot_ms", "roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"):
            assert getattr(a, name) == getattr(b, name)
    # what pymavlink counts for the four datagrams: bytes, packets, the two lost frames, the last seq per source
    lm, pm = link.mav, plain.mav
    assert (lm.total_packets_received, lm.total_bytes_received) == (4, sum(len(f) for f in _frames()))
    assert (lm.total_packets_received, lm.total_bytes_received) == (pm.total_packets_received, pm.total_bytes_received)
    assert (link.conn.mav_loss, link.conn.mav_count, link.conn.last_seq) == (2, 4, {(1, 1): 5})
    assert (link.conn.mav_loss, link.conn.mav_count) == (plain.mav_loss, plain.mav_count)
    # the unused SYS_STATUS went to the .tlog undecoded: an 8-byte time stamp, then the frame as received
    raw = tlog.read_bytes()
    status = _frames()[2]
    assert raw[8:] == status and struct.unpack(">Q", raw[:8])[0] > 0


def test_send_frame_is_counted_and_reaches_the_single_peer(tmp_path):
    link = Link.open("udpin:127.0.0.1:0", 245, 191)
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as peer:
            peer.settimeout(2.0)
            peer.sendto(_frames()[1], link.local_address())  # a HEARTBEAT makes the peer known to udpin
            for _ in range(100):
                if link.recv(USED) is not None:
                    break
            link.tlog = TlogWriter(tmp_path / "out.tlog")
            seq = link.mav.seq
            frame = codec.rates_command_frame(1000, [0.1, -0.1, 0.0], 0.5, seq, 245, 191)
            link.send_frame(frame)
            got = peer.recv(512)
            link.tlog.close()
    finally:
        link.close()
    assert got == frame
    assert link.mav.seq == (seq + 1) % 256
    assert (link.mav.total_packets_sent, link.mav.total_bytes_sent) == (1, len(frame))
    assert (tmp_path / "out.tlog").read_bytes()[8:] == frame


@pytest.mark.parametrize(
    ("url", "word"),
    [("foo:bar:1", "unknown URL scheme 'foo'"), ("udpin:0.0.0.0", "HOST:PORT"), ("udpout:host:70000", "0..65535")],
)
def test_bad_urls_are_refused_naming_the_part(url, word):
    with pytest.raises(LinkError, match=word):
        check_url(url)


def test_serial_urls_carry_their_baud_rate():
    assert split_url("/dev/ttyUSB0,921600") == ("/dev/ttyUSB0", 921600)
    assert split_url("/dev/ttyACM0") == ("/dev/ttyACM0", 57600)
    check_url("/dev/ttyUSB0,57600")  # a path: pymavlink opens it, nothing to check here
