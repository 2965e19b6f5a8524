"""The PX4 ULog reader (.ulg, pyulog). Times ``timestamp_sample`` where a topic has it, else ``timestamp`` [us].

- attitude ``vehicle_attitude`` q (w, x, y, z) -> ZYX Euler; body rates ``vehicle_angular_velocity`` xyz [rad/s],
  else (older PX4) ``vehicle_attitude`` rollspeed/pitchspeed/yawspeed, else ``sensor_combined`` gyro_rad (the
  raw gyro), else the attitude differentiated;
- input ``vehicle_rates_setpoint`` roll/pitch/yaw [rad/s], else ``vehicle_torque_setpoint`` xyz [normalized];
  reference ``vehicle_attitude_setpoint`` q_d (else roll/pitch/yaw_body);
- flight states ``vehicle_status`` arming_state (2: armed) and nav_state (the mode), ``vehicle_land_detected``
  landed (else ``actuator_armed`` armed, and in the air taken as armed);
- thrust ``vehicle_thrust_setpoint`` |xyz| (else the rates or attitude setpoint's thrust_body), climb rate
  ``vehicle_local_position`` -vz [m/s], the autopilot's hover estimate ``hover_thrust_estimate`` (where valid),
  the parameters the log starts with.

Skipped bytes = the bytes pyulog skipped to find a sync sequence.
"""

from __future__ import annotations

import numpy as np

from funnelpilot.replay.logio import Progress, captured, said
from funnelpilot.replay.record import RawLog, ReplayError, Series, Stream, VehicleSignals
from funnelpilot.replay.segments import FlightLog, changes
from funnelpilot.vehicle.kinematics import quaternion_to_euler

ULOG_TOPICS = [
    "vehicle_attitude",
    "vehicle_angular_velocity",
    "vehicle_rates_setpoint",
    "vehicle_torque_setpoint",
    "vehicle_attitude_setpoint",
    "sensor_combined",
    "vehicle_status",
    "vehicle_land_detected",
    "actuator_armed",
    "vehicle_thrust_setpoint",
    "vehicle_local_position",
    "hover_thrust_estimate",
]
#: vehicle_status.arming_state of an armed vehicle (ARMING_STATE_ARMED).
ARMING_STATE_ARMED = 2
#: vehicle_status.nav_state -> name (PX4's NAVIGATION_STATE_*; the numbers PX4 has kept since v1.10).
NAV_STATES = {
    0: "MANUAL",
    1: "ALTCTL",
    2: "POSCTL",
    3: "AUTO_MISSION",
    4: "AUTO_LOITER",
    5: "AUTO_RTL",
    6: "POSITION_SLOW",
    10: "ACRO",
    12: "DESCEND",
    13: "TERMINATION",
    14: "OFFBOARD",
    15: "STAB",
    17: "AUTO_TAKEOFF",
    18: "AUTO_LAND",
    19: "AUTO_FOLLOW_TARGET",
    20: "AUTO_PRECLAND",
    21: "ORBIT",
    22: "AUTO_VTOL_TAKEOFF",
}
_SPEEDS = ["rollspeed", "pitchspeed", "yawspeed"]
_XYZ = ["xyz[0]", "xyz[1]", "xyz[2]"]


def _ulog_class():
    from pyulog import ULog

    class CountingULog(ULog):
        """pyulog's ULog, counting the bytes it skips while it searches for a sync sequence after corruption."""

        def __init__(self, *args, **kwargs) -> None:
            self.skipped_bytes = 0
            super().__init__(*args, **kwargs)

        def _find_sync(self, last_n_bytes=-1):
            handle = getattr(self, "_file_handle", None)
            start = handle.tell() if handle is not None else None
            found = super()._find_sync(last_n_bytes)
            if found and start is not None:
                self.skipped_bytes += max(handle.tell() - len(ULog.SYNC_BYTES) - start, 0)
            return found

    return CountingULog


def _times(d) -> np.ndarray:
    return np.asarray(d.data.get("timestamp_sample", d.data["timestamp"]), dtype=float) * 1e-6


def _vec(d, keys) -> np.ndarray:
    return np.column_stack([np.asarray(d.data[k], dtype=float) for k in keys])


def _has(d, keys) -> bool:
    return d is not None and all(k in d.data for k in keys)


def read_ulog(path: str, progress: Progress | None = None) -> RawLog:
    """A PX4 ULog (module docstring). Raises ReplayError for a log without vehicle_attitude."""
    ulog_class = _ulog_class()
    with captured() as buf:
        try:
            ulog = ulog_class(path, message_name_filter_list=ULOG_TOPICS)
        except Exception as exc:  # pyulog raises ULogException, struct.error, ... on damaged headers
            raise ReplayError(f"{path}: cannot parse as a ULog ({exc})") from None
    if progress is not None:
        progress(1.0)
    topics = {}
    for d in ulog.data_list:
        if d.name not in topics or len(d.data["timestamp"]) > len(topics[d.name].data["timestamp"]):
            topics[d.name] = d
    messages = sum(len(d.data["timestamp"]) for d in ulog.data_list)
    notes = [f"ULog topics read: {', '.join(sorted(topics)) or 'none'} ({messages} samples)"]
    notes += said(buf, "pyulog")
    if ulog.file_corruption:
        notes.append(
            f"pyulog detected corruption; {ulog.skipped_bytes} bytes skipped while searching for sync "
            "(bytes it steps over one at a time are not counted)"
        )
    if ulog.dropouts:
        notes.append(
            f"the logger recorded {len(ulog.dropouts)} dropouts, {sum(d.duration for d in ulog.dropouts)} ms in all"
        )
    att = topics.get("vehicle_attitude")
    if not _has(att, [f"q[{i}]" for i in range(4)]):
        raise ReplayError(
            f"{path}: no vehicle_attitude data in this ULog ({messages} samples of {', '.join(topics) or 'nothing'}"
            " read) - truncated, or not a vehicle log"
        )
    q = _vec(att, [f"q[{i}]" for i in range(4)])
    attitude = Stream("vehicle_attitude.q", _times(att), quaternion_to_euler(q.T).T, angles=True)
    raw = RawLog(path, "ulog", attitude, None, skipped_bytes=ulog.skipped_bytes, messages=messages, notes=notes)
    _body_rates(raw, topics)
    _inputs(raw, topics)
    raw.flight = _flight(topics)
    raw.vehicle = _vehicle(topics, dict(ulog.initial_parameters))
    for name, value, looked in (
        ("thrust", raw.vehicle.thrust, "vehicle_thrust_setpoint or a setpoint's thrust_body"),
        ("climb rate", raw.vehicle.climb_rate, "vehicle_local_position.vz"),
    ):
        if value is None:
            raw.missing.append(f"{name}: no {looked} in the log")
    return raw


def _body_rates(raw: RawLog, topics: dict) -> None:
    """The first of the body-rate sources the log has (module docstring); None (differentiate) without any."""
    att = topics["vehicle_attitude"]
    rates = topics.get("vehicle_angular_velocity")
    gyro = topics.get("sensor_combined")
    if _has(rates, _XYZ):
        raw.body_rates = Stream("vehicle_angular_velocity.xyz", _times(rates), _vec(rates, _XYZ))
        return
    if _has(att, _SPEEDS):
        raw.body_rates = Stream("vehicle_attitude.rollspeed/pitchspeed/yawspeed", _times(att), _vec(att, _SPEEDS))
        found = "vehicle_attitude.rollspeed/pitchspeed/yawspeed (older PX4)"
    elif _has(gyro, [f"gyro_rad[{i}]" for i in range(3)]):
        raw.body_rates = Stream(
            "sensor_combined.gyro_rad", _times(gyro), _vec(gyro, [f"gyro_rad[{i}]" for i in range(3)])
        )
        found = "sensor_combined.gyro_rad (the raw gyro, not filtered as the rate loop filters it)"
    else:
        found = "the attitude differentiated"
    raw.missing.append(f"body rates: no vehicle_angular_velocity in the log; used {found}")


def _inputs(raw: RawLog, topics: dict) -> None:
    sp = topics.get("vehicle_rates_setpoint")
    if _has(sp, ("roll", "pitch", "yaw")):
        raw.inputs["rate_setpoint"] = Stream(
            "vehicle_rates_setpoint.roll/pitch/yaw",
            np.asarray(sp.data["timestamp"], dtype=float) * 1e-6,
            _vec(sp, ["roll", "pitch", "yaw"]),
            hold=True,
        )
    tq = topics.get("vehicle_torque_setpoint")
    if _has(tq, ["xyz[0]"]):
        raw.inputs["torque"] = Stream("vehicle_torque_setpoint.xyz", _times(tq), _vec(tq, _XYZ), hold=True)
        if "rate_setpoint" in raw.inputs:
            raw.notes.append("vehicle_torque_setpoint present; the rate setpoint is used (the live client's mapping)")
    if not raw.inputs:
        raw.no_input_reason = "no vehicle_rates_setpoint or vehicle_torque_setpoint"
        raw.missing.append(f"input: {raw.no_input_reason} in the log; u = 0")
    ref = topics.get("vehicle_attitude_setpoint")
    if ref is not None:
        t_ref = np.asarray(ref.data["timestamp"], dtype=float) * 1e-6
        if _has(ref, [f"q_d[{i}]" for i in range(4)]):
            euler = quaternion_to_euler(_vec(ref, [f"q_d[{i}]" for i in range(4)]).T).T
            raw.reference = Stream("vehicle_attitude_setpoint.q_d", t_ref, euler, angles=True)
        elif _has(ref, ("roll_body", "pitch_body", "yaw_body")):
            euler = _vec(ref, ["roll_body", "pitch_body", "yaw_body"])
            raw.reference = Stream("vehicle_attitude_setpoint.roll/pitch/yaw_body", t_ref, euler, angles=True)


def _stamp(d) -> np.ndarray:
    return np.asarray(d.data["timestamp"], dtype=float) * 1e-6


def _flight(topics: dict) -> FlightLog | None:
    status, land = topics.get("vehicle_status"), topics.get("vehicle_land_detected")
    armed = topics.get("actuator_armed")
    flight = FlightLog()
    if _has(status, ("arming_state",)):
        flight.armed = changes(_stamp(status), [int(x) == ARMING_STATE_ARMED for x in status.data["arming_state"]])
        flight.sources["armed"] = "vehicle_status.arming_state"
    elif _has(armed, ("armed",)):
        flight.armed = changes(_stamp(armed), [bool(x) for x in armed.data["armed"]])
        flight.sources["armed"] = "actuator_armed.armed"
    if _has(status, ("nav_state",)):
        names = [NAV_STATES.get(int(x), f"nav_state {int(x)}") for x in status.data["nav_state"]]
        flight.modes = changes(_stamp(status), names)
        flight.sources["mode"] = "vehicle_status.nav_state"
    if _has(land, ("landed",)):
        flight.airborne = changes(_stamp(land), [not bool(x) for x in land.data["landed"]])
        flight.sources["airborne"] = "vehicle_land_detected.landed"
    elif flight.armed:
        flight.missing.append("in-air state: no vehicle_land_detected in the log; airborne taken as armed")
    if not (flight.armed or flight.modes or flight.airborne):
        return None
    if not flight.armed:
        flight.missing.append("arming: no vehicle_status or actuator_armed in the log; taken as armed throughout")
    return flight


def _vehicle(topics: dict, params: dict) -> VehicleSignals:
    thrust = None
    th = topics.get("vehicle_thrust_setpoint")
    if _has(th, _XYZ):
        thrust = Series("|vehicle_thrust_setpoint.xyz|", _times(th), np.linalg.norm(_vec(th, _XYZ), axis=1))
    else:
        for name in ("vehicle_rates_setpoint", "vehicle_attitude_setpoint"):
            d = topics.get(name)
            keys = [f"thrust_body[{i}]" for i in range(3)]
            if _has(d, keys):
                thrust = Series(f"|{name}.thrust_body|", _stamp(d), np.linalg.norm(_vec(d, keys), axis=1))
                break
    climb = None
    lp = topics.get("vehicle_local_position")
    if _has(lp, ("vz",)):
        climb = Series("-vehicle_local_position.vz", _times(lp), -np.asarray(lp.data["vz"], dtype=float))
    hover = None
    hte = topics.get("hover_thrust_estimate")
    if _has(hte, ("hover_thrust",)):
        ok = np.asarray(hte.data.get("valid", np.ones(len(hte.data["timestamp"]))), dtype=bool)
        if ok.sum() >= 2:
            values = np.asarray(hte.data["hover_thrust"], dtype=float)[ok]
            hover = Series("hover_thrust_estimate.hover_thrust (valid)", _times(hte)[ok], values)
    return VehicleSignals(
        thrust=thrust,
        climb_rate=climb,
        hover_estimate=hover,
        params={k: float(v) for k, v in params.items()},
        autopilot="px4",
        vehicle="PX4",
    )
