"""MAVLink messages of the offboard client as plain values: pure, no sockets, no clocks.

- Telemetry in: ``attitude_to_state`` turns an ``ATTITUDE`` message into ``(t_s, VehicleState)`` and refuses
  values that cannot be a real attitude (``TelemetryError`` names the field).
- Commands out: ``rates_command_fields`` gives the ``SET_ATTITUDE_TARGET`` fields of a body-rate + thrust
  setpoint; ``encode_set_attitude_target`` packs them by keyword. Never pass a tenth positional argument to
  pymavlink's ``set_attitude_target_send``: the bundled dialect has no ``thrust_body`` field, so a tenth argument
  lands in ``force_mavlink1`` and silently turns the frame into MAVLink 1.
- Modes: PX4's custom_mode packs main mode << 16 | sub mode << 24; ArduPilot Copter's custom_mode is the mode
  number. Helpers decode/encode both and tell whether a HEARTBEAT shows the offboard mode.
- COMMAND_LONG payloads (``command_long_fields``) for SET_MESSAGE_INTERVAL, DO_SET_MODE and ARM_DISARM.
- Fast frames for the control loop's two messages (``parse_attitude_frame``, ``set_attitude_target_frame``): the
  same bytes and values as pymavlink's generic parser and packer, in a fraction of the time; anything else (another
  message, a signed frame, several frames in one datagram) is left to pymavlink.

All message objects come from pymavlink's MAVLink 2 ``ardupilotmega`` dialect (a superset of ``common``),
imported directly so that the wire version does not depend on the ``MAVLINK20`` environment variable.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from funnelpilot import mavframe
from funnelpilot.types import VehicleState

#: The pymavlink module (MAVLink 2, ardupilotmega dialect) used by the client and the tests.
MAVLINK = mavlink2

# SET_ATTITUDE_TARGET.type_mask bits (ATTITUDE_TARGET_TYPEMASK); a set bit means "ignore this field".
TYPEMASK_BODY_ROLL_RATE_IGNORE = mavlink2.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE  # 1
TYPEMASK_BODY_PITCH_RATE_IGNORE = mavlink2.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE  # 2
TYPEMASK_BODY_YAW_RATE_IGNORE = mavlink2.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE  # 4
#: Bit 5 (32), THRUST_BODY_SET in newer MAVLink; not in pymavlink's bundled dialect. Never set here.
TYPEMASK_THRUST_BODY_SET = 32
TYPEMASK_THROTTLE_IGNORE = mavlink2.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE  # 64
TYPEMASK_ATTITUDE_IGNORE = mavlink2.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE  # 128
#: Body rates and thrust used, attitude quaternion ignored.
RATES_THRUST_TYPE_MASK = TYPEMASK_ATTITUDE_IGNORE

MAV_AUTOPILOT_PX4 = mavlink2.MAV_AUTOPILOT_PX4  # 12
MAV_AUTOPILOT_ARDUPILOTMEGA = mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA  # 3
MAV_AUTOPILOT_INVALID = mavlink2.MAV_AUTOPILOT_INVALID  # 8
MAV_COMP_ID_AUTOPILOT1 = mavlink2.MAV_COMP_ID_AUTOPILOT1  # 1
MAV_COMP_ID_ONBOARD_COMPUTER = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
MAV_TYPE_ONBOARD_CONTROLLER = mavlink2.MAV_TYPE_ONBOARD_CONTROLLER  # 18
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED  # 1
MAV_MODE_FLAG_SAFETY_ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED  # 128

MAV_CMD_SET_MESSAGE_INTERVAL = mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL  # 511
MAV_CMD_DO_SET_MODE = mavlink2.MAV_CMD_DO_SET_MODE  # 176
MAV_CMD_COMPONENT_ARM_DISARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM  # 400
MAV_CMD_NAV_TAKEOFF = mavlink2.MAV_CMD_NAV_TAKEOFF  # 22
MSG_ID_ATTITUDE = mavlink2.MAVLINK_MSG_ID_ATTITUDE  # 30
MSG_ID_LOCAL_POSITION_NED = mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED  # 32
MSG_ID_EXTENDED_SYS_STATE = mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE  # 245

MAV_RESULT_ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED  # 0
MAV_RESULT_TEMPORARILY_REJECTED = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED  # 1
MAV_RESULT_DENIED = mavlink2.MAV_RESULT_DENIED  # 2
MAV_RESULT_UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED  # 3
MAV_RESULT_FAILED = mavlink2.MAV_RESULT_FAILED  # 4
MAV_RESULT_IN_PROGRESS = mavlink2.MAV_RESULT_IN_PROGRESS  # 5

#: Heartbeat types that are never the vehicle's autopilot.
NON_VEHICLE_TYPES = frozenset(
    {
        mavlink2.MAV_TYPE_GCS,
        mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
        mavlink2.MAV_TYPE_GIMBAL,
        mavlink2.MAV_TYPE_ADSB,
        mavlink2.MAV_TYPE_CAMERA,
    }
)

# PX4 custom_mode: px4_custom_mode union { reserved:16, main_mode:8, sub_mode:8 }.
PX4_MAIN_MODE_MANUAL = 1
PX4_MAIN_MODE_ALTCTL = 2
PX4_MAIN_MODE_POSCTL = 3
PX4_MAIN_MODE_AUTO = 4
PX4_MAIN_MODE_ACRO = 5
PX4_MAIN_MODE_OFFBOARD = 6
PX4_MAIN_MODE_STABILIZED = 7
PX4_SUB_MODE_AUTO_TAKEOFF = 2
PX4_SUB_MODE_AUTO_LOITER = 3
PX4_SUB_MODE_AUTO_LAND = 6
#: PX4's main and AUTO sub modes (px4_custom_mode.h), for messages.
PX4_MAIN_MODE_NAMES = {
    1: "MANUAL",
    2: "ALTCTL",
    3: "POSCTL",
    4: "AUTO",
    5: "ACRO",
    6: "OFFBOARD",
    7: "STABILIZED",
    8: "RATTITUDE",
}
PX4_AUTO_SUB_MODE_NAMES = {
    1: "READY",
    2: "TAKEOFF",
    3: "LOITER",
    4: "MISSION",
    5: "RTL",
    6: "LAND",
    8: "FOLLOW",
    9: "PRECLAND",
}

# ArduPilot Copter flight-mode numbers (custom_mode).
ARDUPILOT_MODE_STABILIZE = 0
ARDUPILOT_MODE_ALT_HOLD = 2
ARDUPILOT_MODE_GUIDED = 4
ARDUPILOT_MODE_LOITER = 5
ARDUPILOT_MODE_LAND = 9
ARDUPILOT_MODE_BRAKE = 17
ARDUPILOT_MODE_GUIDED_NOGPS = 20
ARDUPILOT_MODE_NUMBERS = {
    "STABILIZE": 0,
    "ACRO": 1,
    "ALT_HOLD": 2,
    "AUTO": 3,
    "GUIDED": 4,
    "LOITER": 5,
    "RTL": 6,
    "LAND": 9,
    "POSHOLD": 16,
    "BRAKE": 17,
    "GUIDED_NOGPS": 20,
}
#: ArduCopter's flight modes (ArduCopter/mode.h), for messages.
ARDUPILOT_MODE_NAMES = {v: k for k, v in ARDUPILOT_MODE_NUMBERS.items()} | {
    7: "CIRCLE",
    11: "DRIFT",
    13: "SPORT",
    14: "FLIP",
    15: "AUTOTUNE",
    18: "THROW",
    19: "AVOID_ADSB",
    21: "SMART_RTL",
    22: "FLOWHOLD",
    23: "FOLLOW",
    24: "ZIGZAG",
    25: "SYSTEMID",
    26: "AUTOROTATE",
    27: "AUTO_RTL",
    28: "TURTLE",
}
#: Modes in which ArduPilot Copter follows SET_ATTITUDE_TARGET.
ARDUPILOT_GUIDED_MODES = frozenset({ARDUPILOT_MODE_GUIDED, ARDUPILOT_MODE_GUIDED_NOGPS})

#: ArduPilot GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is thrust (otherwise a climb rate).
GUID_OPTIONS_THRUST_AS_THRUST = 8
#: COMPONENT_ARM_DISARM param2 that forces arming (skips pre-arm checks).
FORCE_ARM_MAGIC = {"px4": 21196.0, "ardupilot": 2989.0}

#: Largest |body rate| accepted from telemetry [rad/s] (a 2000 deg/s gyro range, with margin).
MAX_BODY_RATE_RAD_S = 40.0
#: Slack on the angle ranges of ATTITUDE [rad] (float32 rounding of +-pi).
ANGLE_SLACK_RAD = 1e-3

UINT32_RANGE = 1 << 32


class TelemetryError(ValueError):
    """A telemetry message was refused; ``field`` names the offending field."""

    def __init__(self, field: str, value: Any, why: str) -> None:
        super().__init__(f"ATTITUDE.{field} = {value!r}: {why}")
        self.field = field
        self.value = value


# ----------------------------------------------------------------------------------------------------- telemetry


def attitude_to_state(msg: Any) -> tuple[float, VehicleState]:
    """``ATTITUDE`` -> ``(t_s, VehicleState)``; ``t_s`` = time_boot_ms / 1000 [s] (not unwrapped).

    Refuses (``TelemetryError`` naming the field) a non-finite value, a time that is not a uint32 of ms, roll
    outside [-pi, pi], yaw outside [-2 pi, 2 pi], pitch outside [-pi/2, pi/2] (each range widened by
    ``ANGLE_SLACK_RAD``) and body rates beyond ``MAX_BODY_RATE_RAD_S``. An accepted yaw is wrapped to [-pi, pi), so
    a yaw sent in [0, 2 pi) is taken too. Works on any object with the ATTITUDE attribute names.
    """
    t_ms = getattr(msg, "time_boot_ms", None)
    if isinstance(t_ms, bool) or not isinstance(t_ms, (int, np.integer)) or not 0 <= t_ms < UINT32_RANGE:
        raise TelemetryError("time_boot_ms", t_ms, "not a uint32 millisecond count")
    values = {}
    for name in ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"):
        value = getattr(msg, name, None)
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise TelemetryError(name, value, "not a number") from None
        if not math.isfinite(value):
            raise TelemetryError(name, value, "not finite")
        values[name] = value
    limits = {"roll": math.pi, "pitch": math.pi / 2, "yaw": 2 * math.pi}
    for name, limit in limits.items():
        if abs(values[name]) > limit + ANGLE_SLACK_RAD:
            raise TelemetryError(name, values[name], f"outside +-{limit:.4f} rad")
    for name in ("rollspeed", "pitchspeed", "yawspeed"):
        if abs(values[name]) > MAX_BODY_RATE_RAD_S:
            raise TelemetryError(name, values[name], f"|rate| above {MAX_BODY_RATE_RAD_S} rad/s")
    return _state(t_ms, *values.values())


_ROLL_MAX = math.pi + ANGLE_SLACK_RAD
_PITCH_MAX = math.pi / 2 + ANGLE_SLACK_RAD
_YAW_MAX = 2 * math.pi + ANGLE_SLACK_RAD


def _state(
    t_ms: int, roll: float, pitch: float, yaw: float, p: float, q: float, r: float
) -> tuple[float, VehicleState]:
    yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
    return t_ms / 1000.0, VehicleState(np.array([roll, pitch, yaw]), np.array([p, q, r]))


def attitude_values_to_state(
    time_boot_ms: int, roll: float, pitch: float, yaw: float, rollspeed: float, pitchspeed: float, yawspeed: float
) -> tuple[float, VehicleState]:
    """``attitude_to_state`` of the ATTITUDE fields given as values (as ``parse_attitude_frame`` returns them).

    The same result and the same ``TelemetryError`` as ``attitude_to_state``; the check of valid values (all but
    never a refusal) costs a few comparisons.
    """
    if (
        abs(roll) <= _ROLL_MAX  # False for NaN: the full check below names the field
        and abs(pitch) <= _PITCH_MAX
        and abs(yaw) <= _YAW_MAX
        and abs(rollspeed) <= MAX_BODY_RATE_RAD_S
        and abs(pitchspeed) <= MAX_BODY_RATE_RAD_S
        and abs(yawspeed) <= MAX_BODY_RATE_RAD_S
        and type(time_boot_ms) is int
        and 0 <= time_boot_ms < UINT32_RANGE
    ):
        return _state(
            time_boot_ms, float(roll), float(pitch), float(yaw), float(rollspeed), float(pitchspeed), float(yawspeed)
        )
    return attitude_to_state(
        AttitudeMessage(0, 0, time_boot_ms, roll, pitch, yaw, rollspeed, pitchspeed, yawspeed, b"")
    )


class BootTimeUnwrapper:
    """Turns successive uint32 time_boot_ms values into a monotonic time [s] across the 49.7-day wrap."""

    def __init__(self) -> None:
        self._last_ms: int | None = None
        self._offset_ms = 0

    def __call__(self, time_boot_ms: int) -> float:
        """Time [s] for this sample; a jump back of more than half the range counts as a wrap."""
        t_s = self.peek(time_boot_ms)
        if self._last_ms is not None and time_boot_ms < self._last_ms - UINT32_RANGE // 2:
            self._offset_ms += UINT32_RANGE
        self._last_ms = time_boot_ms
        return t_s

    def peek(self, time_boot_ms: int) -> float:
        """The time [s] ``__call__`` would return for this sample next, without taking it."""
        offset = self._offset_ms
        if self._last_ms is not None and time_boot_ms < self._last_ms - UINT32_RANGE // 2:
            offset += UINT32_RANGE
        return (time_boot_ms + offset) / 1000.0


# ------------------------------------------------------------------------------------------------------ commands


def rates_command_fields(
    time_boot_ms: int,
    rates_rad_s,
    thrust: float,
    *,
    target_system: int = 1,
    target_component: int = MAV_COMP_ID_AUTOPILOT1,
) -> dict[str, Any]:
    """``SET_ATTITUDE_TARGET`` fields of a body-rate [rad/s] (p, q, r) + collective thrust [0..1] setpoint.

    type_mask = ATTITUDE_IGNORE (128), q = identity (ignored). Raises ``ValueError`` for non-finite rates or a
    thrust outside [0, 1]. Pass the dict by keyword (``encode_set_attitude_target``).
    """
    rates = [float(v) for v in np.asarray(rates_rad_s, dtype=float).reshape(3)]
    if not all(math.isfinite(v) for v in rates):
        raise ValueError(f"body-rate setpoint must be finite, got {rates!r}")
    thrust = float(thrust)
    if not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
        raise ValueError(f"thrust must lie in [0, 1], got {thrust!r}")
    return {
        "time_boot_ms": int(time_boot_ms) % UINT32_RANGE,
        "target_system": int(target_system),
        "target_component": int(target_component),
        "type_mask": RATES_THRUST_TYPE_MASK,
        "q": [1.0, 0.0, 0.0, 0.0],
        "body_roll_rate": rates[0],
        "body_pitch_rate": rates[1],
        "body_yaw_rate": rates[2],
        "thrust": thrust,
    }


def encode_set_attitude_target(mav: Any, fields: dict[str, Any]) -> Any:
    """The ``SET_ATTITUDE_TARGET`` message of ``fields`` built by keyword on a pymavlink ``MAVLink`` object."""
    return mav.set_attitude_target_encode(**fields)


def command_long_fields(
    command: int,
    params: tuple[float, ...] = (),
    *,
    target_system: int = 1,
    target_component: int = MAV_COMP_ID_AUTOPILOT1,
    confirmation: int = 0,
) -> dict[str, Any]:
    """``COMMAND_LONG`` fields; ``params`` are param1.. (up to 7, the rest 0)."""
    if len(params) > 7:
        raise ValueError(f"COMMAND_LONG takes at most 7 params, got {len(params)}")
    padded = [float(p) for p in params] + [0.0] * (7 - len(params))
    fields: dict[str, Any] = {
        "target_system": int(target_system),
        "target_component": int(target_component),
        "command": int(command),
        "confirmation": int(confirmation),
    }
    fields.update({f"param{i + 1}": padded[i] for i in range(7)})
    return fields


def message_interval_params(message_id: int, rate_hz: float) -> tuple[float, ...]:
    """MAV_CMD_SET_MESSAGE_INTERVAL params: message id and interval [us] for ``rate_hz`` [Hz]."""
    if not rate_hz > 0:
        raise ValueError(f"message rate must be > 0 Hz, got {rate_hz!r}")
    return (float(message_id), round(1e6 / rate_hz))


def set_mode_params(autopilot: str, custom_mode: int) -> tuple[float, ...]:
    """MAV_CMD_DO_SET_MODE params for a custom mode of ``autopilot`` ("px4" | "ardupilot").

    PX4: (CUSTOM_MODE_ENABLED, main, sub); ArduPilot: (CUSTOM_MODE_ENABLED, mode number).
    """
    if autopilot == "px4":
        main, sub = decode_px4_custom_mode(custom_mode)
        return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub))
    if autopilot == "ardupilot":
        return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(custom_mode))
    raise ValueError(f"unknown autopilot {autopilot!r}")


def arm_params(autopilot: str, arm: bool = True, force: bool = False) -> tuple[float, ...]:
    """MAV_CMD_COMPONENT_ARM_DISARM params; ``force`` adds the autopilot's magic param2 (PX4 21196, AP 2989)."""
    return (1.0 if arm else 0.0, FORCE_ARM_MAGIC[autopilot] if force else 0.0)


def named_value_fields(time_boot_ms: int, name: str, value: float) -> dict[str, Any]:
    """``NAMED_VALUE_FLOAT`` fields; ``name`` at most 10 characters."""
    if len(name) > 10:
        raise ValueError(f"NAMED_VALUE_FLOAT name is at most 10 characters, got {name!r}")
    return {"time_boot_ms": int(time_boot_ms) % UINT32_RANGE, "name": name.encode("ascii"), "value": float(value)}


def heartbeat_fields() -> dict[str, Any]:
    """The client's own ``HEARTBEAT``: an onboard controller, autopilot INVALID, active."""
    return {
        "type": MAV_TYPE_ONBOARD_CONTROLLER,
        "autopilot": MAV_AUTOPILOT_INVALID,
        "base_mode": 0,
        "custom_mode": 0,
        "system_status": mavlink2.MAV_STATE_ACTIVE,
    }


# -------------------------------------------------------------------------------------------------- fast frames

_ATTITUDE = mavlink2.MAVLink_attitude_message
_ATTITUDE_SIZE = _ATTITUDE.unpacker.size  # 28
_ATTITUDE_CRC_EXTRA = bytes((_ATTITUDE.crc_extra,))
_SET_ATTITUDE_TARGET = mavlink2.MAVLink_set_attitude_target_message
_SET_ATTITUDE_TARGET_ID = mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET  # 82
_SET_ATTITUDE_TARGET_CRC_EXTRA = bytes((_SET_ATTITUDE_TARGET.crc_extra,))
_NAMED_VALUE_FLOAT = mavlink2.MAVLink_named_value_float_message
_NAMED_VALUE_FLOAT_ID = mavlink2.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT  # 251
_NAMED_VALUE_FLOAT_CRC_EXTRA = bytes((_NAMED_VALUE_FLOAT.crc_extra,))


class AttitudeMessage:
    """An ATTITUDE decoded by ``parse_attitude_frame``: the fields and the few methods of a pymavlink message that
    the client uses (``get_type``, ``get_srcSystem``, ``get_srcComponent``, ``get_msgbuf``)."""

    __slots__ = (
        "_src_system",
        "_src_component",
        "time_boot_ms",
        "roll",
        "pitch",
        "yaw",
        "rollspeed",
        "pitchspeed",
        "yawspeed",
        "_msgbuf",
    )

    def __init__(
        self, src_system, src_component, time_boot_ms, roll, pitch, yaw, rollspeed, pitchspeed, yawspeed, msgbuf: bytes
    ) -> None:
        self._src_system, self._src_component = src_system, src_component
        self.time_boot_ms, self.roll, self.pitch, self.yaw = time_boot_ms, roll, pitch, yaw
        self.rollspeed, self.pitchspeed, self.yawspeed = rollspeed, pitchspeed, yawspeed
        self._msgbuf = msgbuf

    def get_type(self) -> str:
        return "ATTITUDE"

    def get_srcSystem(self) -> int:
        return self._src_system

    def get_srcComponent(self) -> int:
        return self._src_component

    def get_msgbuf(self) -> bytes:
        return self._msgbuf


def parse_attitude_frame(data: bytes) -> AttitudeMessage | None:
    """The ATTITUDE of a datagram that is exactly one unsigned MAVLink 2 ATTITUDE frame with a valid checksum.

    None for anything else (another message, a signed or MAVLink 1 frame, several frames, a bad checksum): hand
    those to pymavlink's parser. The values are the ones pymavlink decodes (payload zero-padded to its full size).
    """
    n = len(data)
    # magic, incompat_flags 0 (unsigned), msgid 30 (low, mid, high bytes)
    if n < 12 or data[0] != mavframe.MAGIC or data[2] or data[7] != 30 or data[8] or data[9]:
        return None
    plen = data[1]
    if n != plen + 12 or not 0 < plen <= _ATTITUDE_SIZE:
        return None
    end = 10 + plen
    if not mavframe.crc_ok(data, end, _ATTITUDE_CRC_EXTRA):
        return None
    payload = data[10:end]
    if plen < _ATTITUDE_SIZE:
        payload += bytes(_ATTITUDE_SIZE - plen)
    t_ms, roll, pitch, yaw, p, q, r = _ATTITUDE.unpacker.unpack(payload)
    return AttitudeMessage(data[5], data[6], t_ms, roll, pitch, yaw, p, q, r, bytes(data))


def unused_frame(data: bytes, used: frozenset[int] | set[int]) -> bool:
    """True when ``data`` is exactly one unsigned MAVLink 2 frame of a known message whose id is not in ``used``,
    with a valid checksum: a frame the caller may log and drop without decoding it (pymavlink would decode it to a
    message the caller ignores)."""
    n = len(data)
    if n < 12 or data[0] != mavframe.MAGIC or data[2] or n != data[1] + 12:
        return False
    msg_id = data[7] | data[8] << 8 | data[9] << 16
    if msg_id in used:
        return False
    msg_type = mavlink2.mavlink_map.get(msg_id)
    if msg_type is None:
        return False
    return mavframe.crc_ok(data, n - 2, bytes((msg_type.crc_extra,)))


def unknown_frame(data: bytes) -> tuple[int, int, int] | None:
    """(system, component, message id) when ``data`` is one whole MAVLink 2 frame of an id the dialect does not
    know: its length byte matches its size (with the signature when it is flagged signed), no incompat flag but
    signing, at least one payload byte (MAVLink 2 never truncates the first); None for anything else (a known id,
    MAVLink 1, a frame cut short or too long). Its checksum cannot be tested: that takes the message's CRC_EXTRA,
    which only a dialect that defines the message has."""
    head = mavframe.source_and_id(data)
    if head is None or data[0] != mavframe.MAGIC or head[2] in mavlink2.mavlink_map:
        return None
    flags, plen = data[2], data[1]
    if flags & ~mavframe.IFLAG_SIGNED or plen == 0:
        return None
    size = plen + 12 + (mavframe.SIGNATURE_LEN if flags & mavframe.IFLAG_SIGNED else 0)
    return head if len(data) == size else None


def set_attitude_target_frame(fields: dict[str, Any], seq: int, src_system: int, src_component: int) -> bytes:
    """The wire bytes of the ``SET_ATTITUDE_TARGET`` of ``fields`` (``rates_command_fields``): unsigned MAVLink 2
    from ``src_system``/``src_component`` with sequence number ``seq``, byte for byte what pymavlink packs
    (``encode_set_attitude_target(mav, fields).pack(mav)``; trailing zero bytes of the payload stripped)."""
    q = fields["q"]
    payload = _SET_ATTITUDE_TARGET.unpacker.pack(
        fields["time_boot_ms"],
        q[0],
        q[1],
        q[2],
        q[3],
        fields["body_roll_rate"],
        fields["body_pitch_rate"],
        fields["body_yaw_rate"],
        fields["thrust"],
        fields["target_system"],
        fields["target_component"],
        fields["type_mask"],
    )
    return mavframe.frame(
        _SET_ATTITUDE_TARGET_ID, payload, seq, src_system, src_component, _SET_ATTITUDE_TARGET_CRC_EXTRA
    )


def three_floats(values) -> list | tuple:
    """Three body-rate components as Python floats: a list or tuple of three as given, else through numpy (an
    array (3,), anything ``np.asarray(...).reshape(3)`` takes; ValueError otherwise)."""
    if type(values) in (list, tuple) and len(values) == 3:
        return values
    return np.asarray(values, dtype=float).reshape(3).tolist()


def rates_command_frame(
    time_boot_ms: int,
    rates_rad_s,
    thrust: float,
    seq: int,
    src_system: int,
    src_component: int,
    *,
    target_system: int = 1,
    target_component: int = MAV_COMP_ID_AUTOPILOT1,
) -> bytes:
    """``set_attitude_target_frame(rates_command_fields(...), seq, src_system, src_component)`` in one go: the
    same checks (``ValueError``), the same bytes. ``rates_rad_s``: anything ``three_floats`` takes."""
    r0, r1, r2 = three_floats(rates_rad_s)
    if not (math.isfinite(r0) and math.isfinite(r1) and math.isfinite(r2)):
        raise ValueError(f"body-rate setpoint must be finite, got {[r0, r1, r2]!r}")
    thrust = float(thrust)
    if not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
        raise ValueError(f"thrust must lie in [0, 1], got {thrust!r}")
    payload = _SET_ATTITUDE_TARGET.unpacker.pack(
        int(time_boot_ms) % UINT32_RANGE,
        1.0,
        0.0,
        0.0,
        0.0,
        r0,
        r1,
        r2,
        thrust,
        int(target_system),
        int(target_component),
        RATES_THRUST_TYPE_MASK,  # the last payload byte, never 0: nothing to strip
    )
    return mavframe.frame(
        _SET_ATTITUDE_TARGET_ID, payload, seq, src_system, src_component, _SET_ATTITUDE_TARGET_CRC_EXTRA
    )


def named_value_frame(
    time_boot_ms: int, name: str, value: float, seq: int, src_system: int, src_component: int
) -> bytes:
    """The wire bytes of the ``NAMED_VALUE_FLOAT`` of ``named_value_fields(time_boot_ms, name, value)`` (the same
    checks): unsigned MAVLink 2, byte for byte what pymavlink packs."""
    fields = named_value_fields(time_boot_ms, name, value)
    payload = _NAMED_VALUE_FLOAT.unpacker.pack(fields["time_boot_ms"], fields["value"], fields["name"])
    return mavframe.frame(_NAMED_VALUE_FLOAT_ID, payload, seq, src_system, src_component, _NAMED_VALUE_FLOAT_CRC_EXTRA)


# --------------------------------------------------------------------------------------------------------- modes


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """PX4 custom_mode = main << 16 | sub << 24."""
    if not (0 <= main_mode < 256 and 0 <= sub_mode < 256):
        raise ValueError(f"PX4 main/sub mode must be bytes, got {main_mode!r}, {sub_mode!r}")
    return (int(main_mode) << 16) | (int(sub_mode) << 24)


def decode_px4_custom_mode(custom_mode: int) -> tuple[int, int]:
    """(main mode, sub mode) of a PX4 custom_mode."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


PX4_OFFBOARD = px4_custom_mode(PX4_MAIN_MODE_OFFBOARD)
PX4_AUTO_LOITER = px4_custom_mode(PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LOITER)
PX4_AUTO_TAKEOFF = px4_custom_mode(PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_TAKEOFF)
PX4_AUTO_LAND = px4_custom_mode(PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LAND)


def autopilot_flavor(heartbeat: Any) -> str | None:
    """The flavor ("px4" or "ardupilot") of a vehicle autopilot HEARTBEAT (component 1, not a GCS), else None."""
    if heartbeat.get_srcComponent() != MAV_COMP_ID_AUTOPILOT1 or heartbeat.type in NON_VEHICLE_TYPES:
        return None
    return {MAV_AUTOPILOT_PX4: "px4", MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot"}.get(heartbeat.autopilot)


def is_offboard_mode(autopilot: str, custom_mode: int) -> bool:
    """True when ``custom_mode`` follows SET_ATTITUDE_TARGET: PX4 OFFBOARD, ArduPilot GUIDED or GUIDED_NOGPS."""
    if autopilot == "px4":
        return decode_px4_custom_mode(custom_mode)[0] == PX4_MAIN_MODE_OFFBOARD
    if autopilot == "ardupilot":
        return int(custom_mode) in ARDUPILOT_GUIDED_MODES
    raise ValueError(f"unknown autopilot {autopilot!r}")


def mode_name(autopilot: str, custom_mode: int) -> str:
    """A readable name of ``custom_mode``, e.g. "OFFBOARD", "AUTO.LOITER", "GUIDED_NOGPS", "mode 42"."""
    if autopilot == "px4":
        main, sub = decode_px4_custom_mode(custom_mode)
        name = PX4_MAIN_MODE_NAMES.get(main, f"main {main}")
        if main == PX4_MAIN_MODE_AUTO:
            name += "." + PX4_AUTO_SUB_MODE_NAMES.get(sub, str(sub))
        return name
    return ARDUPILOT_MODE_NAMES.get(int(custom_mode), f"mode {int(custom_mode)}")


def result_name(result: int) -> str:
    """MAV_RESULT name without its prefix, e.g. "TEMPORARILY_REJECTED"."""
    entry = mavlink2.enums["MAV_RESULT"].get(int(result))
    return entry.name.removeprefix("MAV_RESULT_") if entry is not None else f"result {int(result)}"
