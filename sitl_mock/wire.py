"""MAVLink 2 encode/decode helpers of the mock autopilot, in the dialect of its flavour (``DIALECTS``: PX4 speaks
``common``, ArduPilot ``ardupilotmega``, a superset of it), imported directly so that the wire version does not
depend on the ``MAVLINK20`` variable. Every message the mock sends or obeys is in ``common``, so the constants and
the fast frames below come from it.

Every outgoing message is built from a ``MockVehicle``'s state as the flavour fills it; times are sim time
(time_boot_ms [ms]), angles [rad], rates [rad/s]. No sockets here.

The lockstep's two messages have fast frames: ``Codec.attitude_frame`` packs ATTITUDE and ``Codec.setpoint``
decodes a datagram holding one SET_ATTITUDE_TARGET, with the same bytes and values as pymavlink's generic packer
and parser (which handle everything else: other messages, signed frames, several frames in one datagram). The
other streams (ATTITUDE_QUATERNION, ATTITUDE_TARGET) are packed the same way by ``telemetry_frame``: through
pymavlink they cost about 60 us each, which, sent after the ATTITUDE at PX4's 50 Hz, kept the mock busy while its
client's answer waited.
"""

from __future__ import annotations

import importlib
import math
import struct
from typing import Any, NamedTuple

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from funnelpilot import mavframe
from funnelpilot.vehicle.kinematics import euler_to_quaternion
from sitl_mock.navigation import Home
from sitl_mock.protocol import (
    MSG_ALTITUDE,
    MSG_ATTITUDE,
    MSG_ATTITUDE_QUATERNION,
    MSG_ATTITUDE_TARGET,
    MSG_EXTENDED_SYS_STATE,
    MSG_GLOBAL_POSITION_INT,
    MSG_HEARTBEAT,
    MSG_LOCAL_POSITION_NED,
    MSG_SYS_STATUS,
    MSG_VFR_HUD,
    PARAM_INT32,
    POSITION_STREAMS,
)
from sitl_mock.settings import ARDUPILOT, PX4
from sitl_mock.vehicle import MockVehicle

MAV_COMP_ID_AUTOPILOT1 = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1
MAV_TYPE_QUADROTOR = mavlink.MAV_TYPE_QUADROTOR  # 2
AUTOPILOT = {PX4: mavlink.MAV_AUTOPILOT_PX4, "ardupilot": mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA}  # 12, 3

MSG_AUTOPILOT_VERSION = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION  # 148
MAV_CMD_REQUEST_MESSAGE = mavlink.MAV_CMD_REQUEST_MESSAGE  # 512
MAV_CMD_GET_MESSAGE_INTERVAL = mavlink.MAV_CMD_GET_MESSAGE_INTERVAL  # 510
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES  # 520

#: AUTOPILOT_VERSION.capabilities announced (both flavours).
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
)
#: ... per flavour: PX4 also announces PARAM_ENCODE_BYTEWISE (its AUTOPILOT_VERSION stream does), and encodes so.
FLAVOR_CAPABILITIES = {
    PX4: CAPABILITIES | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
    ARDUPILOT: CAPABILITIES,
}
#: flight_sw_version (major << 24 | minor << 16 | patch << 8 | FIRMWARE_VERSION_TYPE_OFFICIAL).
FLIGHT_SW_VERSION = {PX4: (1 << 24) | (14 << 16) | 255, "ardupilot": (4 << 24) | (5 << 16) | 255}
#: Sensors announced (present, enabled and healthy) in SYS_STATUS.
SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
)


_ATTITUDE = mavlink.MAVLink_attitude_message
_QUATERNION = mavlink.MAVLink_attitude_quaternion_message
_TARGET = mavlink.MAVLink_attitude_target_message
_POSITION_CLASSES = (
    mavlink.MAVLink_local_position_ned_message,
    mavlink.MAVLink_global_position_int_message,
    mavlink.MAVLink_altitude_message,
    mavlink.MAVLink_extended_sys_state_message,
    mavlink.MAVLink_vfr_hud_message,
)
#: message id -> its pymavlink class (the height and flight-phase streams)
_POSITION_CLASS = {cls.id: cls for cls in _POSITION_CLASSES}
#: message id -> (payload struct in wire order, crc_extra) of the frames ``Codec._frame`` packs
_FRAMES = {
    cls.id: (cls.unpacker, bytes((cls.crc_extra,))) for cls in (_ATTITUDE, _QUATERNION, _TARGET, *_POSITION_CLASSES)
}
_STATUSTEXT = mavlink.MAVLink_statustext_message
STATUSTEXT_CHARS = 50  #: STATUSTEXT.text: char[50]
_SETPOINT = mavlink.MAVLink_set_attitude_target_message
_SETPOINT_ID = mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET  # 82
_SETPOINT_SIZE = _SETPOINT.unpacker.size  # 39
_SETPOINT_CRC_EXTRA = bytes((_SETPOINT.crc_extra,))


_ZERO4 = (0.0, 0.0, 0.0, 0.0)


class Setpoint(NamedTuple):
    """The fields of a SET_ATTITUDE_TARGET decoded by ``Codec.setpoint`` and its sender's ids."""

    src_system: int
    src_component: int
    time_boot_ms: int
    target_system: int
    target_component: int
    type_mask: int
    q: tuple[float, float, float, float]
    body_roll_rate: float
    body_pitch_rate: float
    body_yaw_rate: float
    thrust: float


#: pymavlink's MAVLink 2 dialect per flavour. ``common`` alone imports in about half the time of ``ardupilotmega``
#: (10-25 ms less at every start of the mock).
DIALECTS = {PX4: "pymavlink.dialects.v20.common", ARDUPILOT: "pymavlink.dialects.v20.ardupilotmega"}


def _int(x: float, bits: int, signed: bool = True) -> int:
    """A float converted to a C integer of ``bits`` bits as the autopilots' C++ does it: truncated towards zero,
    then held in the type's range (NaN: 0)."""
    if x != x:
        return 0
    lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
    return min(max(int(x), lo), hi)


def position_fields(v: MockVehicle, msg_id: int) -> tuple | None:
    """The payload of a height or flight-phase message (``POSITION_STREAMS``) in wire order, as the flavour fills
    it (common.xml's units: m, m/s, degE7, mm, cm/s, cdeg, deg, %); None when the flavour sends none now.

    - LOCAL_POSITION_NED: NED from home [m, m/s]. ArduPilot sends it only with a position estimate
      (``GCS_MAVLINK::send_local_position``); PX4 always (without one x, y and their speeds are 0: the estimator's
      horizontal dead reckoning; z is the barometer's).
    - GLOBAL_POSITION_INT: PX4 only with a position estimate (the stream needs vehicle_global_position);
      ArduPilot always (stale: 0, 0 and alt 0 without one, relative_alt from the barometer). lat/lon [degE7],
      alt AMSL [mm], relative_alt above home [mm], speeds [cm/s], hdg [cdeg].
    - ALTITUDE (PX4; ArduPilot refuses the stream): monotonic and AMSL [m] (the barometer's, exact here), local and
      relative = height above home, terrain 0 (flat ground), bottom_clearance: the range sensor of SIH (0..100 m),
      else NaN.
    - EXTENDED_SYS_STATE: vtol_state (PX4 UNDEFINED for a multicopter, ArduPilot Copter MC), landed_state.
    - VFR_HUD: airspeed (PX4 NaN without an airspeed sensor; ArduPilot its estimate, |v| without wind), ground
      speed, alt AMSL, climb, heading [deg], throttle [%]."""
    nav = v.navigation
    px4 = v.flavor == PX4
    if msg_id == MSG_EXTENDED_SYS_STATE:
        return v.autopilot.vtol_state, v.landed_state
    n, e, d = nav.position_ned_m
    vn, ve, vd = nav.velocity_ned_m_s
    if msg_id == MSG_LOCAL_POSITION_NED:
        if not nav.valid and not px4:
            return None
        return v.time_boot_ms, n, e, d, vn, ve, vd
    home = Home(*v.plant.home)
    heading_deg = math.degrees(nav.heading_rad)
    yaw_sensor = _int(math.degrees(math.remainder(nav.heading_rad, 2.0 * math.pi)) * 100.0, 32)
    if yaw_sensor < 0:
        yaw_sensor += 36000
    if msg_id == MSG_GLOBAL_POSITION_INT:
        if px4:
            if not nav.valid:
                return None
            lat, lon = _int(nav.lat_deg * 1e7, 32), _int(nav.lon_deg * 1e7, 32)
            # float32, as vehicle_global_position.alt and home_position.alt are
            alt_f, home_f, k = np.float32(nav.alt_amsl_m), np.float32(home.alt_m), np.float32(1000.0)
            alt, rel = _int(float(alt_f * k), 32), _int(float((alt_f - home_f) * k), 32)
            hdg = _int(heading_deg * 100.0, 16, signed=False)
        else:
            lat = round(nav.lat_deg * 1e7) if nav.valid else 0
            lon = round(nav.lon_deg * 1e7) if nav.valid else 0
            alt = _int(nav.alt_amsl_m * 100.0, 32) * 10 if nav.valid else 0
            rel = _int(nav.height_m * 1000.0, 32)
            hdg = yaw_sensor
        vel = (_int(vn * 100.0, 16), _int(ve * 100.0, 16), _int(vd * 100.0, 16))
        return v.time_boot_ms, lat, lon, alt, rel, *vel, hdg
    if msg_id == MSG_ALTITUDE:
        h = nav.height_m
        clearance = h if 0.0 <= h <= SIH_DISTSNSR_MAX_M else math.nan
        t_us = round((v.step_index - v._boot_step) * v.dt_s * 1e6)
        return t_us, nav.alt_amsl_m, nav.alt_amsl_m, h, h, 0.0, clearance
    if msg_id == MSG_VFR_HUD:
        throttle = v.autopilot.hud_throttle(v)
        if px4:
            return (
                math.nan,
                nav.groundspeed_m_s,
                nav.alt_amsl_m,
                nav.climb_m_s,
                _int(heading_deg, 16),
                _int(100.0 * throttle, 16, signed=False),
            )
        airspeed = math.sqrt(vn * vn + ve * ve + vd * vd)
        alt = nav.alt_amsl_m if nav.valid else 0.0
        return (
            airspeed,
            nav.groundspeed_m_s,
            alt,
            nav.climb_m_s,
            (yaw_sensor // 100) % 360,
            abs(_int(throttle * 100.0, 16)),
        )
    return None


#: SIH_DISTSNSR_MAX: the range of SIH's simulated downward distance sensor [m] (sih_params.c)
SIH_DISTSNSR_MAX_M = 100.0


def statustext_chunks(text: str) -> list[str]:
    """A STATUSTEXT's text in chunks of 50 characters, as both autopilots split a longer one (the last chunk
    NUL-padded on the wire)."""
    return [text[i : i + STATUSTEXT_CHARS] for i in range(0, max(len(text), 1), STATUSTEXT_CHARS)]


def param_to_wire(flavor: str, value: float, param_type: int) -> float:
    """PARAM_VALUE's float field for a parameter: PX4 copies an INT32's bytes into it (bytewise encoding,
    mavlink_parameters.cpp), ArduPilot (and every REAL32) sends the number itself."""
    if flavor == PX4 and param_type == PARAM_INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def param_from_wire(flavor: str, value: float, param_type: int) -> float:
    """The number a PARAM_SET's float field carries for a parameter of ``param_type`` (``param_to_wire``'s
    inverse): PX4 reads an INT32's bytes from it."""
    if flavor == PX4 and param_type == PARAM_INT32:
        return float(struct.unpack("<i", struct.pack("<f", value))[0])
    return float(value)


class Codec:
    """One MAVLink 2 endpoint (system ``sysid``, component 1) speaking ``flavor``'s dialect: ``decode`` datagrams,
    ``pack`` messages."""

    def __init__(self, sysid: int = 1, flavor: str = PX4) -> None:
        self.dialect = importlib.import_module(DIALECTS[flavor])
        self.mav = self.dialect.MAVLink(None, srcSystem=int(sysid), srcComponent=MAV_COMP_ID_AUTOPILOT1)
        self.mav.robust_parsing = True
        self._pymavlink_check_signature = self.mav.check_signature
        self.mav.check_signature = self._check_signature
        self.sysid = int(sysid)
        self.flavor = flavor
        self._builders = {
            MSG_HEARTBEAT: self.heartbeat,
            MSG_SYS_STATUS: self.sys_status,
            MSG_ATTITUDE: self.attitude,
            MSG_ATTITUDE_QUATERNION: self.attitude_quaternion,
            MSG_ATTITUDE_TARGET: self.attitude_target,
            MSG_AUTOPILOT_VERSION: self.autopilot_version,
        }
        for msg_id in POSITION_STREAMS:
            self._builders[msg_id] = self._position_builder(msg_id)
        self._statustext_id = 0

    def decode(self, data: bytes) -> list[Any]:
        """The messages in one datagram (bad bytes are skipped)."""
        try:
            return [m for m in (self.mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
        except self.dialect.MAVError:
            return []

    def _check_signature(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        """pymavlink's signature check, except that a frame failing it leaves its stream's last timestamp as it was
        (pymavlink records the timestamp before comparing the hash, so one forged frame with a future timestamp
        would make the genuine sender's next frames look replayed)."""
        stamps = self.mav.signing.stream_timestamps
        key = (msgbuf[-13], src_system, src_component)
        before = stamps.get(key)
        ok = self._pymavlink_check_signature(msgbuf, src_system, src_component)
        if not ok:
            if before is None:
                stamps.pop(key, None)
            else:
                stamps[key] = before
        return ok

    def decode_counted(self, data: bytes) -> tuple[list[Any], int]:
        """The messages in one datagram and how many frames were refused for their signature (unsigned, wrong
        key or a replayed timestamp, with signing on). Bad bytes are skipped."""
        try:
            parsed = self.mav.parse_buffer(data) or []
        except self.dialect.MAVError:
            return [], 0
        good = [m for m in parsed if m.get_type() != "BAD_DATA"]
        bad_sig = sum(1 for m in parsed if m.get_type() == "BAD_DATA" and "signature" in str(m.reason))
        return good, bad_sig

    def pack(self, msg: Any) -> bytes:
        """The wire bytes of ``msg`` (advances the sequence number)."""
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return data

    def _fast_in(self) -> bool:
        """True when a datagram may bypass the parser: no signing, nothing half-parsed, no parser callback."""
        mav = self.mav
        return mav.signing.secret_key is None and not mav.buf_len() and mav.callback is None

    def attitude_frame(self, v: MockVehicle, ahead: tuple | None = None) -> bytes:
        """``pack(attitude(v))``: the same bytes (and sequence number), without building a pymavlink message;
        ``ahead``'s frame (``attitude_frame_ahead``) when it is this one's: of ``v.measured``, its time and the
        sequence number due."""
        mav = self.mav
        if mav.signing.sign_outgoing:
            return self.pack(self.attitude(v))
        if ahead is not None and ahead[2] is v.measured and ahead[0] == mav.seq and ahead[1] == v.time_boot_ms:
            mav.seq = (mav.seq + 1) % 256
            return ahead[3]
        e, w = v.measured.euler_rad, v.measured.body_rates_rad_s
        return self._frame(MSG_ATTITUDE, v.time_boot_ms, *e.tolist(), *w.tolist())

    def attitude_frame_ahead(self, v: MockVehicle) -> tuple | None:
        """The next step's ATTITUDE frame packed ahead, from ``v.measured_ahead``, with the sequence number the
        next frame takes: (sequence number, time_boot_ms, measured state, frame), or None (nothing measured
        ahead, or signing). ``attitude_frame`` sends it if the step reports that state at that time and no other
        frame went out first."""
        m = v.measured_ahead
        mav = self.mav
        if m is None or mav.signing.sign_outgoing:
            return None
        seq, t_ms = mav.seq, v.time_boot_ms_at(v.step_index + 1)
        unpacker, crc_extra = _FRAMES[MSG_ATTITUDE]
        payload = unpacker.pack(t_ms, *m.euler_rad.tolist(), *m.body_rates_rad_s.tolist())
        return seq, t_ms, m, mavframe.frame(MSG_ATTITUDE, payload, seq, mav.srcSystem, mav.srcComponent, crc_extra)

    def telemetry_frame(self, v: MockVehicle, msg_id: int) -> bytes | None:
        """``pack(telemetry(v, msg_id))``, through a fast frame for the streams (ATTITUDE, ATTITUDE_QUATERNION,
        ATTITUDE_TARGET: the same bytes and sequence numbers); None if not a message the mock can send."""
        if msg_id not in _FRAMES or self.mav.signing.sign_outgoing:
            msg = self.telemetry(v, msg_id)
            return None if msg is None else self.pack(msg)
        if msg_id == MSG_ATTITUDE:
            return self.attitude_frame(v)
        if msg_id in _POSITION_CLASS:
            fields = position_fields(v, msg_id)
            return None if fields is None else self._frame(msg_id, *fields)
        w = v.measured.body_rates_rad_s.tolist()
        if msg_id == MSG_ATTITUDE_QUATERNION:  # repr_offset_q (an extension) zero: trimmed off the wire
            return self._frame(msg_id, v.time_boot_ms, *euler_to_quaternion(v.measured.euler_rad).tolist(), *w, *_ZERO4)
        mask, q, r, thrust = v.autopilot.target_report(v)
        return self._frame(msg_id, v.time_boot_ms, *q, *r, thrust, mask)  # wire order: type_mask last

    def _frame(self, msg_id: int, *values: Any) -> bytes:
        """The MAVLink 2 frame of message ``msg_id`` (one of ``_FRAMES``) with its payload fields in wire order
        (pymavlink's ``ordered_fieldnames``, arrays flattened): pymavlink's bytes, without its message object."""
        unpacker, crc_extra = _FRAMES[msg_id]
        mav = self.mav
        data = mavframe.frame(msg_id, unpacker.pack(*values), mav.seq, mav.srcSystem, mav.srcComponent, crc_extra)
        mav.seq = (mav.seq + 1) % 256
        return data

    def ignorable(self, data: bytes, handled: frozenset[int]) -> bool:
        """True when ``data`` is exactly one unsigned MAVLink 2 frame of a message id not in ``handled``: nothing the
        mock acts on, so it need not be decoded (decoding it would give a message that is then ignored)."""
        n = len(data)
        if n < 12 or data[0] != mavframe.MAGIC or data[2] or n != data[1] + 12 or not self._fast_in():
            return False
        return (data[7] | data[8] << 8 | data[9] << 16) not in handled

    def setpoint(self, data: bytes) -> Setpoint | None:
        """The SET_ATTITUDE_TARGET of a datagram that is exactly one unsigned MAVLink 2 SET_ATTITUDE_TARGET frame
        with a valid checksum; None for anything else (give it to ``decode``). Values as pymavlink decodes them."""
        n = len(data)
        if n < 12 or data[0] != mavframe.MAGIC or data[2] or data[7] != _SETPOINT_ID or data[8] or data[9]:
            return None
        plen = data[1]
        if n != plen + 12 or not 0 < plen <= _SETPOINT_SIZE or not self._fast_in():
            return None
        end = 10 + plen
        if not mavframe.crc_ok(data, end, _SETPOINT_CRC_EXTRA):
            return None
        payload = data[10:end]
        if plen < _SETPOINT_SIZE:
            payload += bytes(_SETPOINT_SIZE - plen)
        t_ms, q0, q1, q2, q3, p, q, r, thrust, ts, tc, mask = _SETPOINT.unpacker.unpack(payload)
        self.mav.total_bytes_received += n
        self.mav.total_packets_received += 1
        return Setpoint(data[5], data[6], t_ms, ts, tc, mask, (q0, q1, q2, q3), p, q, r, thrust)

    def for_us(self, msg: Any) -> bool:
        """False when ``msg`` is addressed to another system or component."""
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.sysid) and tc in (0, MAV_COMP_ID_AUTOPILOT1)

    # ------------------------------------------------------------------ vehicle telemetry

    def heartbeat(self, v: MockVehicle) -> Any:
        return self.mav.heartbeat_encode(
            MAV_TYPE_QUADROTOR, AUTOPILOT[v.flavor], v.base_mode, v.custom_mode, v.system_status, 3
        )

    def sys_status(self, v: MockVehicle) -> Any:
        return self.mav.sys_status_encode(SENSORS, SENSORS, SENSORS, 100, 16000, -1, -1, 0, 0, 0, 0, 0, 0)

    def attitude(self, v: MockVehicle) -> Any:
        e, w = v.measured.euler_rad, v.measured.body_rates_rad_s
        return self.mav.attitude_encode(v.time_boot_ms, *(float(x) for x in e), *(float(x) for x in w))

    def attitude_quaternion(self, v: MockVehicle) -> Any:
        q = euler_to_quaternion(v.measured.euler_rad)
        w = v.measured.body_rates_rad_s
        return self.mav.attitude_quaternion_encode(v.time_boot_ms, *(float(x) for x in q), *(float(x) for x in w))

    def attitude_target(self, v: MockVehicle) -> Any:
        """What the flavour reports it flies (``Autopilot.target_report``)."""
        mask, q, r, thrust = v.autopilot.target_report(v)
        return self.mav.attitude_target_encode(v.time_boot_ms, mask, q, *r, thrust)

    def telemetry(self, v: MockVehicle, msg_id: int) -> Any | None:
        """The message ``msg_id`` of the vehicle's state, or None if not one the mock can send."""
        build = self._builders.get(msg_id)
        return None if build is None else build(v)

    def _position_builder(self, msg_id: int):
        """The pymavlink message of a height or flight-phase stream (``position_fields``), or None."""
        cls = _POSITION_CLASS[msg_id]

        def build(v: MockVehicle) -> Any:
            fields = position_fields(v, msg_id)
            if fields is None:
                return None
            return cls(**dict(zip(cls.ordered_fieldnames, fields)))

        return build

    def statustexts(self, v: MockVehicle) -> list[Any]:
        """The STATUSTEXT messages of the texts the vehicle queued (taken from it), each split in chunks of 50
        characters with one id per text and chunk_seq counting the chunks, as PX4 sends them (ArduPilot's id is 0
        for a text of one chunk)."""
        out = []
        queued, v.statustexts = v.statustexts, []
        for severity, text in queued:
            chunks = statustext_chunks(text)
            ident = self._statustext_id if (v.flavor == PX4 or len(chunks) > 1) else 0
            self._statustext_id = (self._statustext_id + 1) % 65536
            for k, chunk in enumerate(chunks):
                out.append(self.mav.statustext_encode(severity, chunk.encode("utf-8"), ident, k))
        return out

    def autopilot_version(self, v: MockVehicle) -> Any:
        caps, version, uid = FLAVOR_CAPABILITIES[v.flavor], FLIGHT_SW_VERSION[v.flavor], self.sysid
        return self.mav.autopilot_version_encode(caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid)

    # ------------------------------------------------------------------ replies

    def command_ack(self, command: int, result: int, target_system: int, target_component: int) -> Any:
        """COMMAND_ACK from component 1 to the sender's ids."""
        return self.mav.command_ack_encode(int(command), int(result), 0, 0, int(target_system), int(target_component))

    def param_value(self, name: str, value: float, param_type: int, count: int, index: int) -> Any:
        """PARAM_VALUE, the value encoded as the flavour does (``param_to_wire``)."""
        wire_value = param_to_wire(self.flavor, value, param_type)
        return self.mav.param_value_encode(name.encode("ascii"), wire_value, int(param_type), count, index)

    def message_interval(self, msg_id: int, interval_us: int) -> Any:
        return self.mav.message_interval_encode(int(msg_id), int(interval_us))

    def timesync(self, tc1_ns: int, ts1: int) -> Any:
        return self.mav.timesync_encode(int(tc1_ns), int(ts1))


def param_name(msg: Any) -> str:
    """The param_id of a PARAM_* message as text (pymavlink gives str or bytes, NUL-padded)."""
    pid = msg.param_id
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", "replace")
    return pid.rstrip("\x00")


def command_params(msg: Any) -> tuple[float, ...]:
    """param1..param7 of a COMMAND_LONG, or param1..param4, x, y, z of a COMMAND_INT."""
    if msg.get_type() == "COMMAND_INT":
        return (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
    return (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)


def setpoint_fields(msg: Any) -> tuple[int, np.ndarray, np.ndarray, float]:
    """(type_mask, q (w, x, y, z), body rates [rad/s], thrust) of a SET_ATTITUDE_TARGET."""
    rates = np.array((msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate), dtype=float)
    return int(msg.type_mask), np.array(msg.q, dtype=float), rates, float(msg.thrust)
