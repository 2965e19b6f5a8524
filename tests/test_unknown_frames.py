"""Frames of message ids the dialect does not know (issue 16, part 5): the autopilot's own traffic is counted apart
(``unknown_messages``, ``unknown_by_id``), not in ``rejected``; malformed or unattributable bytes stay rejected.
Real loopback UDP throughout; the last test replays the real PX4 1.17 SITL flight's received frames."""

from __future__ import annotations

import hashlib
import json
import select
import socket
import struct
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from funnelpilot.flycli import flight_summary
from funnelpilot.mavlink import codec, fuzz
from funnelpilot.mavlink.client import OffboardClient
from funnelpilot.mavlink.flight import OffboardSettings, StopReason
from funnelpilot.replay.readers import read_tlog

from .conftest import shared_path
from .test_client import _assert_tracked, demo_config, demo_law, demo_reference, fast_settings
from .test_hardening_client import KEY, RecordingFake

mavlink = codec.MAVLINK
#: An id no dialect defines, a plausible payload (a float, a uint32, a few bytes), and some crc_extra for its CRC.
UNKNOWN_ID = 12345
PAYLOAD = struct.pack("<fI4B", 1.5, 123456, 1, 2, 3, 4)
CRC_EXTRA = 77
PX4_FLIGHT = ("sitl", "px4-1.17-sih-air")


def unknown_frame(
    msg_id: int = UNKNOWN_ID,
    src: tuple[int, int] = (1, 1),
    payload: bytes = PAYLOAD,
    *,
    seq: int = 0,
    flags: int = 0,
    signing: tuple[bytes, int, int] | None = None,
) -> bytes:
    """A MAVLink 2 frame of ``msg_id`` from ``src``, its CRC with ``CRC_EXTRA``; ``signing`` = (key, link id,
    timestamp [10 us]): signed as MAVLink 2 signs (SHA-256 of key, frame and link id + timestamp, first 6 bytes)."""
    flags |= 1 if signing is not None else 0
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), flags, 0, seq, *src, msg_id & 0xFFFF, msg_id >> 16)
    body = header + payload
    frame = body + struct.pack("<H", mavlink.x25crc(body[1:] + bytes((CRC_EXTRA,))).crc)
    if signing is None:
        return frame
    key, link_id, timestamp = signing
    stamp = bytes((link_id,)) + struct.pack("<Q", timestamp)[:6]
    return frame + stamp + hashlib.sha256(key + frame + stamp).digest()[:6]


def _fly_sending(frames_at: list[tuple[float, list[bytes]]], tmp_path: Path | None = None, **kw):
    """Fly the fake PX4 for 2 s; at each (sim s offboard, frames) the fake sends the frames from its own socket
    (where its ATTITUDE comes from). Returns (result, the .tlog or None)."""
    cfg = demo_config()
    client = OffboardClient("udpin:127.0.0.1:0", fast_settings(cfg), signing_key=kw.get("signing_key")).open()
    fake = RecordingFake("px4", client.local_address(), signing_key=kw.get("fake_key"))
    for at_s, frames in frames_at:
        fake.after_offboard(at_s, lambda f, frames=frames: [f.sink.write(x) for x in frames])
    fake.start()
    tlog = None if tmp_path is None else tmp_path / "flight.tlog"
    try:
        result = client.fly(demo_law(cfg), demo_reference(cfg), 2.0, arm=True, log_path=tlog)
    finally:
        client.close()
        fake.stop()
    assert result.stop_reason is StopReason.DURATION, result.message
    return result, tlog


def test_the_autopilots_unknown_ids_are_counted_apart_not_rejected(tmp_path):
    """60 well-formed frames of id 12345 from the autopilot (system 1 component 1) and 5 of id 54321 from the GCS
    (255/190) the same socket forwards: the autopilot's are ``unknown_messages`` by id, the GCS's are ignored from
    a peer; nothing is rejected, the flight is unaffected, and the .tlog keeps them (named by their sender)."""
    ours = [unknown_frame(seq=i) for i in range(60)]
    peer = [unknown_frame(54321, (255, 190), seq=i) for i in range(5)]
    result, tlog = _fly_sending([(0.2, ours[:30] + peer), (0.8, ours[30:])], tmp_path)
    _assert_tracked(result)
    assert result.rejected == 0 and result.rejected_by == {}
    assert result.unknown_messages == 60 and result.unknown_by_id == {UNKNOWN_ID: 60}
    assert result.ignored_by.get("255/190", 0) >= 5  # the GCS's unknown frames (and its heartbeats)
    link = flight_summary(result, demo_config())["link"]  # what fly --json prints under flight.link
    assert link["unknown_messages"] == 60 and link["unknown_by_id"] == {str(UNKNOWN_ID): 60}
    assert link["rejected"] == 0 and link["rejected_by"] == {}
    assert json.loads(json.dumps(link)) == link
    assert "unknown to the dialect: 60 of the autopilot's own messages (ids 12345 x60)" in result.summary()
    conn = mavutil.mavlink_connection(str(tlog))
    kinds: dict[str, int] = {}
    while (msg := conn.recv_match()) is not None:
        kinds[msg.get_type()] = kinds.get(msg.get_type(), 0) + 1
    assert kinds.get(f"UNKNOWN_{UNKNOWN_ID}") == 60 and kinds.get("UNKNOWN_54321") == 5
    notes = " ".join(read_tlog(str(tlog)).notes)
    assert "0/0" not in notes and "255/190" in notes  # the replay names their senders from the frames' headers


def test_malformed_or_unattributable_frames_stay_rejected():
    """Fed one datagram at a time to an engaged client (``fuzz.ReceiveHarness``): only the whole MAVLink 2 frames
    from a sender heard before count apart; the rest are refused by category, as before."""
    cfg = demo_config()
    harness = fuzz.ReceiveHarness(demo_law(cfg), OffboardSettings.from_config(cfg))
    attitude = bytearray(fuzz._pack(fuzz._packer(1, 1), mavlink.MAVLink_attitude_message(1, 0.0, 0, 0, 0, 0, 0)))
    attitude[-1] ^= 0x40  # a flipped checksum bit
    v1_id = fuzz.UNKNOWN_V1_IDS[0]
    v1 = struct.pack("<BBBBBB", 0xFE, len(PAYLOAD), 0, 1, 1, v1_id) + PAYLOAD
    v1 += struct.pack("<H", mavlink.x25crc(v1[1:] + bytes((CRC_EXTRA,))).crc)
    cases = {
        "good": unknown_frame(),  # the autopilot's: counted apart
        "mavlink1": v1,  # no message newer than the dialect fits in MAVLink 1's 8-bit id
        "no payload": unknown_frame(payload=b""),  # MAVLink 2 never truncates the first payload byte
        "unheard sender": unknown_frame(src=(150, 151)),  # no checked frame from 150/151: cannot tell from noise
        "incompat flag": unknown_frame(flags=2),  # a flag no MAVLink 2 sender sets
        "junk": bytes(range(1, 40)),  # no magic byte at all
        "bad crc": bytes(attitude),
    }
    for data in cases.values():
        for _ in range(10):
            harness.feed(data)
    report = harness.finish()
    assert report.crashes == 0, report.crash_examples
    assert report.unknown_messages == 10
    assert report.rejected_by == {"unknown-id": 30, "bad-frame": 20, "bad-crc": 10}, report.rejected_by


def test_signing_on_an_unknown_id_counts_only_when_signed_with_the_key():
    """With signing on, pymavlink hands over a frame of an unknown id before it checks the signature: the client
    checks it. Frames signed with the key count apart; unsigned ones, or signed with another key, are refused
    (``bad-signature``) like any other."""
    now = int((time.time() - 1420070400) * 100_000)
    signed = [unknown_frame(seq=i, signing=(KEY, 3, now + i)) for i in range(20)]
    unsigned = [unknown_frame(seq=i) for i in range(20)]
    forged = [unknown_frame(seq=i, signing=(bytes(32), 4, now + i)) for i in range(20)]
    result, _ = _fly_sending([(0.3, signed + unsigned + forged)], signing_key=KEY, fake_key=KEY)
    assert result.signed
    assert result.unknown_messages == 20 and result.unknown_by_id == {UNKNOWN_ID: 20}
    assert result.rejected_by.get("bad-signature", 0) >= 40  # (plus the fake's unsigned GCS heartbeats)
    assert "unknown-id" not in result.rejected_by


# ------------------------------------------------------------------------------- the real PX4 1.17 SITL flight


def _tlog_frames(path: Path) -> list[bytes]:
    """The raw frames of a .tlog (8-byte timestamp, frame)."""
    data, frames, i = path.read_bytes(), [], 0
    while i + 8 < len(data):
        i += 8
        n = data[i + 1] + (12 + (13 if data[i + 2] & 1 else 0) if data[i] == 0xFD else 8)
        frames.append(data[i : i + n])
        i += n
    return frames


def _replay_received(frames: list[bytes]):
    """Every frame the client received in the flight, sent over loopback UDP to a new client's receive path (its
    own ``_drain``, waiting for the autopilot's HEARTBEAT as a flight starts: nothing is sent back), in bursts
    that fit the socket's buffer; the counts it makes (a ``FlightResult``)."""
    client = OffboardClient("udpin:127.0.0.1:0", OffboardSettings()).open()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        client._start_run(None, None, 20.0, "px4", None)
        for k in range(0, len(frames), 50):
            for frame in frames[k : k + 50]:
                sock.sendto(frame, client.local_address())
            select.select([client._link.fd], [], [], 0.05)
            client._drain()
        return client._result()
    finally:
        sock.close()
        client.close()


def test_the_real_px4_flight_replayed_counts_a_newer_dialects_ids_apart(monkeypatch):
    """PX4 1.17 SITL (``../shared/sitl/px4-1.17-sih-air``): ``fly`` counted 75 of its frames as ``rejected``
    (``unknown-id``): messages newer than pymavlink's bundled dialect. The client then dropped them unlogged, so the
    .tlog cannot show which; it holds the rest of what the client received. Replayed, those frames give the flight's
    own counts (ATTITUDE in, the other client's 41 heartbeats ignored) and nothing rejected; with two messages PX4
    sent taken out of the dialect (OPEN_DRONE_ID_LOCATION 12901 and _SYSTEM 12904, as if the dialect predated
    them), PX4's real frames of those ids are counted apart by id, still nothing rejected."""
    tlog = shared_path(*PX4_FLIGHT, "client.tlog")
    flown = json.loads(shared_path(*PX4_FLIGHT, "fly.json").read_text())["flight"]["link"]
    assert flown["rejected_by"] == {"unknown-id": 75}  # what the flight reported
    frames = [f for f in _tlog_frames(tlog) if (f[5], f[6]) != (245, 191)]  # received, not sent
    assert all(codec.unknown_frame(f) is None for f in frames)  # none of the 75 was logged
    result = _replay_received(frames)
    assert result.attitude_in == flown["attitude_in"] == 5050
    assert result.ignored_by == flown["ignored_by"] == {"255/190": 41}
    assert result.rejected == 0 and result.unknown_messages == 0
    newer = (12901, 12904)
    expected = {i: sum(1 for f in frames if f[7] | f[8] << 8 | f[9] << 16 == i and f[5:7] == b"\1\1") for i in newer}
    assert min(expected.values()) > 10
    for msg_id in newer:
        monkeypatch.delitem(mavlink.mavlink_map, msg_id)
    result = _replay_received(frames)
    assert result.rejected == 0 and result.rejected_by == {}
    assert result.unknown_by_id == expected and result.unknown_messages == sum(expected.values())
    assert result.attitude_in == 5050 and result.ignored_by == {"255/190": 41}


@pytest.mark.parametrize("data", [b"", b"\xfd", unknown_frame()[:-1], unknown_frame() + b"\0", b"\xfe" + bytes(20)])
def test_unknown_frame_refuses_what_is_not_one_whole_mavlink2_frame(data):
    assert codec.unknown_frame(data) is None


def test_unknown_frame_reads_sender_and_id():
    assert codec.unknown_frame(unknown_frame(src=(7, 9))) == (7, 9, UNKNOWN_ID)
    assert codec.unknown_frame(unknown_frame(signing=(KEY, 0, 1))) == (1, 1, UNKNOWN_ID)
    assert codec.unknown_frame(unknown_frame(codec.MSG_ID_ATTITUDE)) is None  # a known id: pymavlink checks it
