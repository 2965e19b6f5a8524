"""The height and flight-phase streams (LOCAL_POSITION_NED, GLOBAL_POSITION_INT, ALTITUDE, EXTENDED_SYS_STATE,
VFR_HUD): each flavour's rates on the client's link, SET_MESSAGE_INTERVAL for each, ArduPilot's stream groups and
refusals, and the field encodings of common.xml, decoded by pymavlink over real UDP and from the mock's own frames.
docs/mock.md "Height, ground and flight phases"."""

from __future__ import annotations

import collections
import math
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as apm

from funnelpilot.config import load_config
from funnelpilot.types import VehicleState
from sitl_mock.navigation import Home, ardupilot_offset, px4_reproject
from sitl_mock.plants import HOMES as PLANT_HOMES
from sitl_mock.plants import Translation
from sitl_mock.protocol import POSITION_STREAMS
from sitl_mock.settings import ARDUPILOT, PX4, settings_from_config
from sitl_mock.vehicle import MockVehicle
from sitl_mock.wire import Codec, position_fields

LPN, GPI, VFR, ALT, ESS = 32, 33, 74, 141, 245
HOMES = {flavor: Home(*home) for flavor, home in PLANT_HOMES.items()}  #: the plants' homes, as navigation has them
#: PX4's onboard link (mavlink_main.cpp MAVLINK_MODE_ONBOARD), as PX4 v1.17 SITL streams them on 14540 [Hz]
PX4_ONBOARD_HZ = {"LOCAL_POSITION_NED": 30, "GLOBAL_POSITION_INT": 50, "ALTITUDE": 10, "EXTENDED_SYS_STATE": 5,
                  "VFR_HUD": 10, "ATTITUDE": 100}  # fmt: skip


def sim_rates(m, wall_s: float, kinds: set) -> tuple[dict, dict]:
    """Messages of ``kinds`` received for ``wall_s`` of wall time, each at the sim time of the last ATTITUDE (or its
    own); the rate of each over the sim time spanned [Hz], and the first of each."""
    times, first = collections.defaultdict(list), {}
    now_ms = None
    deadline = time.monotonic() + wall_s
    while time.monotonic() < deadline:
        msg = m.conn.recv_match(blocking=True, timeout=0.2)
        if msg is None or msg.get_type() == "BAD_DATA":
            continue
        kind = msg.get_type()
        if kind == "ATTITUDE":
            now_ms = msg.time_boot_ms
        if kind in kinds and now_ms is not None:
            times[kind].append(now_ms)
            first.setdefault(kind, msg)
    span = {k: (v[-1] - v[0]) / 1000.0 for k, v in times.items() if len(v) > 1}
    return {k: (len(times[k]) - 1) / span[k] for k in span}, first


def test_px4_streams_the_height_and_phase_messages_at_its_onboard_rates(mock):
    m = mock(PX4, "--speed", "8", clock="--realtime")
    rates, first = sim_rates(m, 0.8, set(PX4_ONBOARD_HZ))
    for kind, hz in PX4_ONBOARD_HZ.items():
        assert rates[kind] == pytest.approx(hz, rel=0.06), (kind, rates)
    # the rig: 10 m above home, disarmed, in the air (the rig holds it; no land detector runs there)
    lpn, gpi, alt, ess, vfr = (first[k] for k in ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ALTITUDE",
                                                   "EXTENDED_SYS_STATE", "VFR_HUD"))  # fmt: skip
    assert (lpn.x, lpn.y, lpn.z, lpn.vz) == (0.0, 0.0, -10.0, 0.0)
    home = HOMES[PX4]
    assert (gpi.lat, gpi.lon) == (int(home.lat_deg * 1e7), int(home.lon_deg * 1e7))  # degE7, truncated as in C
    assert gpi.alt == round((home.alt_m + 10.0) * 1000) and gpi.relative_alt == 10_000  # mm
    assert (gpi.vx, gpi.vy, gpi.vz) == (0, 0, 0) and 0 <= gpi.hdg < 36000  # cm/s, cdeg
    assert alt.altitude_local == 10.0 and alt.altitude_relative == 10.0 and alt.bottom_clearance == 10.0
    assert alt.altitude_amsl == pytest.approx(home.alt_m + 10.0) and alt.altitude_terrain == 0.0
    assert (ess.vtol_state, ess.landed_state) == (0, 2)  # MAV_VTOL_STATE_UNDEFINED, MAV_LANDED_STATE_IN_AIR
    assert math.isnan(vfr.airspeed) and vfr.throttle == 0 and vfr.alt == pytest.approx(home.alt_m + 10.0)
    # SET_MESSAGE_INTERVAL for each; GET answers the interval; 0 is the default again
    assert m.command(511, LPN, 20_000).result == 0 and m.command(511, ESS, 100_000).result == 0
    m.conn.mav.command_long_send(1, 1, 510, 0, LPN, 0, 0, 0, 0, 0, 0)
    assert m.recv("MESSAGE_INTERVAL", cond=lambda x: x.message_id == LPN).interval_us == 20_000
    time.sleep(0.1)
    rates, _ = sim_rates(m, 0.6, {"LOCAL_POSITION_NED", "EXTENDED_SYS_STATE"})
    assert rates["LOCAL_POSITION_NED"] == pytest.approx(50, rel=0.06)
    assert rates["EXTENDED_SYS_STATE"] == pytest.approx(10, rel=0.1)
    assert m.command(511, ALT, -1).result == 0 and m.command(511, LPN, 0).result == 0
    m.conn.mav.command_long_send(1, 1, 510, 0, LPN, 0, 0, 0, 0, 0, 0)
    assert m.recv("MESSAGE_INTERVAL", cond=lambda x: x.message_id == LPN).interval_us == 33_333
    m.conn.mav.command_long_send(1, 1, 510, 0, ALT, 0, 0, 0, 0, 0, 0)
    assert m.recv("MESSAGE_INTERVAL", cond=lambda x: x.message_id == ALT).interval_us == -1


def test_ardupilot_streams_them_when_asked_groups_and_refusals(mock):
    """SITL's SERIAL0 (SR0_* 0): nothing streamed until asked; SET_MESSAGE_INTERVAL streams each, ALTITUDE has no
    ap_message (DENIED, with ArduPilot's STATUSTEXT); REQUEST_DATA_STREAM POSITION gives GPI and LPN, EXTRA2
    VFR_HUD; EXTENDED_SYS_STATE reports vtol_state MC as Copter does."""
    m = mock(ARDUPILOT, "--speed", "8", clock="--realtime")
    assert m.command(511, 30, 10_000).result == 0  # ATTITUDE, for the clock of sim_rates
    rates, _ = sim_rates(m, 0.3, {"LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "VFR_HUD", "EXTENDED_SYS_STATE"})
    assert rates == {}
    for msg_id, interval_us in ((LPN, 50_000), (GPI, 100_000), (VFR, 200_000), (ESS, 250_000)):
        assert m.command(511, msg_id, interval_us).result == 0
    ack = m.command(511, ALT, 100_000)
    assert ack.result == 2  # MAV_RESULT_DENIED
    assert m.recv("STATUSTEXT").text == "No ap_message for mavlink id (141)"
    rates, first = sim_rates(m, 1.0, {"LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "VFR_HUD", "EXTENDED_SYS_STATE"})
    for kind, hz in (
        ("LOCAL_POSITION_NED", 20),
        ("GLOBAL_POSITION_INT", 10),
        ("VFR_HUD", 5),
        ("EXTENDED_SYS_STATE", 4),
    ):
        assert rates[kind] == pytest.approx(hz, rel=0.12), (kind, rates)
    ess, gpi, vfr = first["EXTENDED_SYS_STATE"], first["GLOBAL_POSITION_INT"], first["VFR_HUD"]
    assert (ess.vtol_state, ess.landed_state) == (3, 2)  # MAV_VTOL_STATE_MC; the rig: in the air
    lat_deg, lon_deg = ardupilot_offset(HOMES[ARDUPILOT], 0.0, 0.0)
    assert (gpi.lat, gpi.lon) == (round(lat_deg * 1e7), round(lon_deg * 1e7)) and gpi.relative_alt == 10_000
    assert gpi.alt == round((HOMES[ARDUPILOT].alt_m + 10.0) * 100) * 10  # the cm of a Location, in mm
    assert vfr.airspeed == 0.0 and vfr.alt == pytest.approx(HOMES[ARDUPILOT].alt_m + 10.0)
    for msg_id in (LPN, GPI, VFR, ESS):
        assert m.command(511, msg_id, -1).result == 0
    m.conn.mav.request_data_stream_send(1, 1, 6, 5, 1)  # MAV_DATA_STREAM_POSITION at 5 Hz
    time.sleep(0.05)
    rates, _ = sim_rates(m, 0.8, {"LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "VFR_HUD"})
    assert set(rates) == {"LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"}
    assert rates["GLOBAL_POSITION_INT"] == pytest.approx(5, rel=0.15)


def vehicle(flavor: str, **overrides) -> MockVehicle:
    return MockVehicle(settings_from_config(load_config(None), flavor, **overrides))


def test_ardupilot_without_a_position_estimate_sends_no_local_position_and_a_stale_global_one():
    v = vehicle(ARDUPILOT, position_estimate_after_s=None)
    assert position_fields(v, LPN) is None
    t_ms, lat, lon, alt, rel, vx, vy, vz, hdg = position_fields(v, GPI)
    assert (lat, lon, alt) == (0, 0, 0) and rel == 10_000  # the barometer still gives the height
    assert position_fields(vehicle(PX4, position_estimate_after_s=None), GPI) is None  # PX4: no global position
    assert position_fields(vehicle(PX4, position_estimate_after_s=None), LPN)[1:4] == (0.0, 0.0, -10.0)
    late = vehicle(ARDUPILOT, position_estimate_after_s=0.2)
    assert position_fields(late, LPN) is None
    for _ in range(50):
        late.step()
    assert position_fields(late, LPN) is not None  # from 0.2 s of sim time on


def test_ardupilot_sr0_streams_at_boot():
    v = vehicle(ARDUPILOT, params={"SR0_POSITION": 10, "SR0_EXTRA2": 4})
    assert v.message_interval_us(GPI) == v.message_interval_us(LPN) == 100_000
    assert v.message_interval_us(VFR) == 250_000 and v.message_interval_us(ESS) == -1


@pytest.mark.parametrize("flavor", [PX4, ARDUPILOT])
def test_the_fields_are_common_xmls_and_the_fast_frames_pymavlinks(flavor):
    """At a point 123.4 m north, 56.7 m east, 89.01 m up, moving (1.234, -2.345, -0.567) m/s, yaw -0.3 rad: each
    message decoded by pymavlink from the mock's own frame carries common.xml's units and int types, and the
    frame is the one pymavlink packs of the same fields."""
    v = vehicle(flavor, armed_at_boot=True)
    v.plant.translation = Translation((123.4, 56.7, -89.01), (1.234, -2.345, -0.567), (0.0, 0.0, 0.0), False)
    v.state = VehicleState(np.array((0.0, 0.0, -0.3)), np.zeros(3))
    home = HOMES[flavor]
    codec, parser = Codec(1, flavor), apm.MAVLink(None)
    parser.robust_parsing = True
    decoded = {}
    for msg_id in POSITION_STREAMS:
        if flavor == ARDUPILOT and msg_id == ALT:
            continue
        frame = codec.telemetry_frame(v, msg_id)
        reference = codec.telemetry(v, msg_id).pack(apm.MAVLink(None, srcSystem=1, srcComponent=1))
        assert frame[10:-2] == reference[10:-2], msg_id  # the payloads (seq and CRC aside)
        (msg,) = parser.parse_buffer(frame)
        decoded[msg.get_type()] = msg
    lpn, gpi, vfr = decoded["LOCAL_POSITION_NED"], decoded["GLOBAL_POSITION_INT"], decoded["VFR_HUD"]
    assert (lpn.x, lpn.y, lpn.z) == pytest.approx((123.4, 56.7, -89.01), abs=1e-4)  # m, float
    lat, lon = (px4_reproject if flavor == PX4 else ardupilot_offset)(home, 123.4, 56.7)
    assert gpi.lat == pytest.approx(lat * 1e7, abs=1) and gpi.lon == pytest.approx(lon * 1e7, abs=1)  # degE7
    assert abs(gpi.lat - home.lat_deg * 1e7) == pytest.approx(123.4 / 111_195 * 1e7, rel=2e-3)  # 123.4 m north
    assert gpi.relative_alt == 89_010 and (gpi.vx, gpi.vy, gpi.vz) == (123, -234, -56)  # mm; cm/s truncated
    assert gpi.alt == pytest.approx((home.alt_m + 89.01) * 1000, abs=10)
    if flavor == PX4:  # degrees(wrap_2pi(heading)) * 100 as uint16
        assert gpi.hdg == int(math.degrees(2 * math.pi - 0.3) * 100) and vfr.heading == 342
    else:  # ahrs.yaw_sensor: int32(degrees(yaw) * 100), + 36000 when negative
        assert gpi.hdg == int(math.degrees(-0.3) * 100) + 36000 and vfr.heading == 342
    assert vfr.climb == pytest.approx(0.567)
    assert vfr.groundspeed == pytest.approx(math.hypot(1.234, 2.345))
    if flavor == PX4:
        alt = decoded["ALTITUDE"]
        assert alt.altitude_local == pytest.approx(89.01) and alt.bottom_clearance == pytest.approx(89.01)
        assert alt.altitude_amsl == pytest.approx(home.alt_m + 89.01) and alt.time_usec == 0
    assert decoded["EXTENDED_SYS_STATE"].landed_state == 2  # armed on the rig: in the air
