"""MAVLink 2 encode/decode helpers of the mock autopilot (pymavlink's ``ardupilotmega`` dialect, a superset of
``common``, imported directly so that the wire version does not depend on the ``MAVLINK20`` variable).

Every outgoing message is built from a ``MockVehicle``'s state as the flavour fills it; times are sim time
(time_boot_ms [ms]), angles [rad], rates [rad/s]. No sockets here.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from funnelpilot.vehicle.kinematics import euler_to_quaternion
from sitl_mock.settings import PX4
from sitl_mock.vehicle import (
    MASK_ATTITUDE_IGNORE,
    MSG_ATTITUDE,
    MSG_ATTITUDE_QUATERNION,
    MSG_ATTITUDE_TARGET,
    MSG_HEARTBEAT,
    MSG_SYS_STATUS,
    MockVehicle,
)

MAV_COMP_ID_AUTOPILOT1 = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1
MAV_TYPE_QUADROTOR = mavlink.MAV_TYPE_QUADROTOR  # 2
AUTOPILOT = {PX4: mavlink.MAV_AUTOPILOT_PX4, "ardupilot": mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA}  # 12, 3

MSG_AUTOPILOT_VERSION = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION  # 148
MAV_CMD_REQUEST_MESSAGE = mavlink.MAV_CMD_REQUEST_MESSAGE  # 512
MAV_CMD_GET_MESSAGE_INTERVAL = mavlink.MAV_CMD_GET_MESSAGE_INTERVAL  # 510
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES  # 520

#: AUTOPILOT_VERSION.capabilities announced.
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
)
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


class Codec:
    """One MAVLink 2 endpoint (system ``sysid``, component 1): ``decode`` datagrams, ``pack`` messages."""

    def __init__(self, sysid: int = 1) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=int(sysid), srcComponent=MAV_COMP_ID_AUTOPILOT1)
        self.mav.robust_parsing = True
        self.sysid = int(sysid)

    def decode(self, data: bytes) -> list[Any]:
        """The messages in one datagram (bad bytes are skipped)."""
        try:
            return [m for m in (self.mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
        except mavlink.MAVError:
            return []

    def pack(self, msg: Any) -> bytes:
        """The wire bytes of ``msg`` (advances the sequence number)."""
        return msg.pack(self.mav)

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
        """The flown setpoint: body rates and thrust, type_mask ATTITUDE_IGNORE (128) unless flying an attitude."""
        target = v.target
        if target is not None and target.attitude_q is not None and v.in_offboard:
            mask, q = 0, target.attitude_q
        else:
            mask, q = MASK_ATTITUDE_IGNORE, euler_to_quaternion(v.measured.euler_rad)
        r = v.rate_sp_rad_s
        return self.mav.attitude_target_encode(
            v.time_boot_ms, mask, [float(x) for x in q], float(r[0]), float(r[1]), float(r[2]), float(v.thrust)
        )

    def telemetry(self, v: MockVehicle, msg_id: int) -> Any | None:
        """The message ``msg_id`` of the vehicle's state, or None if not one the mock can send."""
        build = {
            MSG_HEARTBEAT: self.heartbeat,
            MSG_SYS_STATUS: self.sys_status,
            MSG_ATTITUDE: self.attitude,
            MSG_ATTITUDE_QUATERNION: self.attitude_quaternion,
            MSG_ATTITUDE_TARGET: self.attitude_target,
            MSG_AUTOPILOT_VERSION: self.autopilot_version,
        }.get(msg_id)
        return None if build is None else build(v)

    def autopilot_version(self, v: MockVehicle) -> Any:
        return self.mav.autopilot_version_encode(
            CAPABILITIES, FLIGHT_SW_VERSION[v.flavor], 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.sysid
        )

    # ------------------------------------------------------------------ replies

    def command_ack(self, command: int, result: int, target_system: int, target_component: int) -> Any:
        """COMMAND_ACK from component 1 to the sender's ids."""
        return self.mav.command_ack_encode(int(command), int(result), 0, 0, int(target_system), int(target_component))

    def param_value(self, name: str, value: float, param_type: int, count: int, index: int) -> Any:
        return self.mav.param_value_encode(name.encode("ascii"), float(value), int(param_type), count, index)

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
