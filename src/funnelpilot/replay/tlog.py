"""The MAVLink telemetry log reader (.tlog: an 8-byte big-endian timestamp [us] before each frame, as MAVProxy and
this project's client write it), with pymavlink's ``mavlogfile`` and robust parsing.

- attitude and body rates: ``ATTITUDE`` against ``time_boot_ms``, from the system/component that sends the most;
- input: ``ATTITUDE_TARGET`` body rates of that component, else ``SET_ATTITUDE_TARGET`` body rates sent to it (what
  the client logs; flown only in the vehicle's offboard modes), the densest of the two (``SERVO_OUTPUT_RAW`` is
  motor PWM, not a rate setpoint);
- flight states: ``HEARTBEAT`` armed bit and mode (``mavutil.mode_string_v10``); in the air from
  ``EXTENDED_SYS_STATE.landed_state``, else, on ArduPilot multicopters and submarines, ``HEARTBEAT.system_status``
  (ArduCopter reports STANDBY while landed), else taken as armed. HEARTBEAT and EXTENDED_SYS_STATE carry no boot
  time: their tlog timestamps are put on the ATTITUDE clock by the nearest ATTITUDE's offset. At about 1 Hz, a
  segment's bounds are known to about 1 s;
- thrust: the input's thrust field, else ``VFR_HUD.throttle`` [%]; climb rate ``LOCAL_POSITION_NED`` -vz, else
  ``VFR_HUD.climb``; parameters ``PARAM_VALUE`` of the vehicle.

Skipped bytes = file size - sum over decoded messages of (8-byte timestamp + frame).
"""

from __future__ import annotations

import os
from collections import Counter, defaultdict

import numpy as np

from funnelpilot import mavframe
from funnelpilot.replay.logio import Progress, captured
from funnelpilot.replay.record import OFFBOARD_MODES, RawLog, ReplayError, Series, Stream, VehicleSignals
from funnelpilot.replay.segments import FlightLog, changes
from funnelpilot.vehicle.kinematics import quaternion_to_euler

# ATTITUDE_TARGET / SET_ATTITUDE_TARGET type_mask bits: a set bit means "ignore this field".
_RATES_IGNORED = 0b111
_THRUST_IGNORED = 64
_ATTITUDE_IGNORED = 128
#: HEARTBEAT.base_mode bit of an armed vehicle (MAV_MODE_FLAG_SAFETY_ARMED).
ARMED_FLAG = 128
#: MAV_AUTOPILOT ids: the two autopilots, and the id of a GCS or companion (not a vehicle).
AUTOPILOTS = {12: "px4", 3: "ardupilot"}
MAV_AUTOPILOT_INVALID = 8
#: MAV_TYPE ids of multicopters (quad, coaxial, heli, hexa, octo, tri, dodeca) and of a submarine.
MULTIROTOR_TYPES = (2, 3, 4, 13, 14, 15, 29)
MAV_TYPE_SUBMARINE = 12
#: MAV_STATE_STANDBY: what ArduCopter's HEARTBEAT says while landed (``vehicle_system_status``).
MAV_STATE_STANDBY = 3
#: MAV_LANDED_STATE values in the air: IN_AIR, TAKEOFF, LANDING (0 is UNDEFINED, 1 ON_GROUND).
IN_AIR_STATES = (2, 3, 4)
#: Columns of the target rows: time_boot_ms, type_mask, q (4), body rates (3), thrust.
_TARGET_COLUMNS = 10


def _target_row(msg) -> tuple:
    return (msg.time_boot_ms, msg.type_mask, *msg.q, msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate,
            msg.thrust)  # fmt: skip


def _param_name(msg) -> str:
    name = msg.param_id
    return (name.decode(errors="replace") if isinstance(name, bytes) else str(name)).rstrip("\x00")


class _Messages:
    """What the reader keeps of a tlog, per source (system, component) or per target system."""

    def __init__(self) -> None:
        self.per_source: Counter = Counter()
        self.attitude: dict[tuple[int, int], list] = defaultdict(list)
        self.attitude_wall: dict[tuple[int, int], list] = defaultdict(list)
        self.target: dict[tuple[int, int], list] = defaultdict(list)
        self.set_target: dict[int, list] = defaultdict(list)
        self.servo: Counter = Counter()
        self.heartbeat: dict[tuple[int, int], list] = defaultdict(list)
        self.ess: dict[tuple[int, int], list] = defaultdict(list)
        self.vfr: dict[tuple[int, int], list] = defaultdict(list)
        self.lpos: dict[tuple[int, int], list] = defaultdict(list)
        self.params: dict[int, dict[str, float]] = defaultdict(dict)
        self.bad_frames = 0
        self.good_bytes = 0
        self.messages = 0

    def add(self, msg) -> None:
        from pymavlink import mavutil

        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.bad_frames += 1
            return
        self.messages += 1
        self.good_bytes += 8 + len(msg.get_msgbuf())
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind.startswith("UNKNOWN_"):  # an id outside the dialect: pymavlink leaves its header unread
            head = mavframe.source_and_id(msg.get_msgbuf())
            src = head[:2] if head is not None else src
        self.per_source[src] += 1
        wall = float(getattr(msg, "_timestamp", 0.0) or 0.0)
        if kind == "ATTITUDE":
            self.attitude[src].append(
                (msg.time_boot_ms, msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed, msg.yawspeed)
            )
            self.attitude_wall[src].append(wall)
        elif kind == "ATTITUDE_TARGET":
            self.target[src].append(_target_row(msg))
        elif kind == "SET_ATTITUDE_TARGET":
            self.set_target[msg.target_system].append(_target_row(msg))
        elif kind == "SERVO_OUTPUT_RAW":
            self.servo[src] += 1
        elif kind == "HEARTBEAT":
            self.heartbeat[src].append(
                (wall, msg.base_mode, msg.system_status, msg.type, msg.autopilot, mavutil.mode_string_v10(msg))
            )
        elif kind == "EXTENDED_SYS_STATE":
            self.ess[src].append((wall, msg.landed_state))
        elif kind == "VFR_HUD":
            self.vfr[src].append((wall, msg.throttle, msg.climb))
        elif kind == "LOCAL_POSITION_NED":
            self.lpos[src].append((msg.time_boot_ms, msg.vz))
        elif kind == "PARAM_VALUE":
            self.params[src[0]][_param_name(msg)] = float(msg.param_value)


def read_tlog(path: str, progress: Progress | None = None) -> RawLog:
    """A MAVLink telemetry log (module docstring). Raises ReplayError for a log without ATTITUDE."""
    from pymavlink import mavutil

    size = os.path.getsize(path)
    seen = _Messages()
    with captured() as buf:
        try:
            conn = mavutil.mavlogfile(path, robust_parsing=True)
        except Exception as exc:  # pymavlink raises various errors on unreadable files
            raise ReplayError(f"{path}: cannot open as a tlog ({exc})") from None
        try:
            while True:
                msg = conn.recv_msg()
                if msg is None:
                    break
                seen.add(msg)
                if progress is not None and seen.messages % 4096 == 0:
                    progress(conn.f.tell() / max(size, 1))
        except Exception as exc:  # a parser error past robust parsing: keep what was read
            buf.write(f"stopped reading: {exc}\n")
        finally:
            receive_errors = int(getattr(conn.mav, "total_receive_errors", 0))
            conn.close()
    if progress is not None:
        progress(1.0)
    skipped = max(size - seen.good_bytes, 0)
    notes = [
        f"skipped bytes = file size - decoded frames with their 8-byte timestamps: {skipped} of {size} "
        f"({seen.bad_frames} bad-data chunks, {receive_errors} receive errors counted by pymavlink)"
    ]
    if not seen.attitude:
        found = ", ".join(f"{s}/{c}: {n}" for (s, c), n in seen.per_source.most_common(5)) or "none"
        raise ReplayError(
            f"{path}: no ATTITUDE message in {seen.messages} decoded messages ({skipped} bytes skipped; sources "
            f"sys/comp: {found}) - not a vehicle's telemetry log, or damaged beyond reading"
        )
    src = max(seen.attitude, key=lambda s: len(seen.attitude[s]))
    others = [f"{s}/{c} ({n} msgs)" for (s, c), n in seen.per_source.most_common() if (s, c) != src]
    if others:
        notes.append(f"other MAVLink sources ignored (sys/comp): {', '.join(others[:8])}")
    others_att = [f"{s}/{c}: {len(v)}" for (s, c), v in seen.attitude.items() if (s, c) != src]
    if others_att:
        notes.append(f"ATTITUDE also from {', '.join(others_att)}; used {src[0]}/{src[1]} ({len(seen.attitude[src])})")
    a = np.array(seen.attitude[src], dtype=float)
    t = a[:, 0] * 1e-3
    raw = RawLog(
        path=path,
        format="tlog",
        attitude=Stream(f"ATTITUDE.roll/pitch/yaw ({src[0]}/{src[1]})", t, a[:, 1:4], angles=True),
        body_rates=Stream("ATTITUDE.rollspeed/pitchspeed/yawspeed", t, a[:, 4:7]),
        skipped_bytes=skipped,
        messages=seen.messages,
        notes=notes,
    )
    thrust = _inputs(raw, seen, src)
    clock = _Clock(np.array(seen.attitude_wall[src]), t)
    raw.flight, autopilot = _flight(seen, src, clock)
    raw.vehicle = VehicleSignals(
        thrust=thrust if thrust is not None else _vfr_throttle(seen, src, clock),
        climb_rate=_climb(seen, src, clock),
        params=dict(seen.params.get(src[0], {})),
        autopilot=autopilot,
        vehicle=f"MAVLink system {src[0]}",
    )
    for name, value in (("thrust", raw.vehicle.thrust), ("climb rate", raw.vehicle.climb_rate)):
        if value is None:
            looked = {
                "thrust": "ATTITUDE_TARGET / SET_ATTITUDE_TARGET thrust or VFR_HUD.throttle",
                "climb rate": "LOCAL_POSITION_NED.vz or VFR_HUD.climb",
            }[name]
            raw.missing.append(f"{name}: no {looked} in the log")
    return raw


class _Clock:
    """Puts tlog timestamps [s, wall] on the ATTITUDE clock [s, boot]: the offset of the nearest ATTITUDE."""

    def __init__(self, wall_s: np.ndarray, boot_s: np.ndarray) -> None:
        order = np.argsort(wall_s, kind="stable")
        self.wall, self.offset = wall_s[order], (boot_s - wall_s)[order]

    def boot(self, wall_s: np.ndarray) -> np.ndarray:
        wall_s = np.asarray(wall_s, dtype=float)
        if self.wall.size == 0:
            return wall_s
        i = np.clip(np.searchsorted(self.wall, wall_s), 1, max(self.wall.size - 1, 1))
        left = np.clip(i - 1, 0, self.wall.size - 1)
        right = np.clip(i, 0, self.wall.size - 1)
        nearer = np.where(np.abs(self.wall[left] - wall_s) <= np.abs(self.wall[right] - wall_s), left, right)
        return wall_s + self.offset[nearer]


def _inputs(raw: RawLog, seen: _Messages, src: tuple[int, int]) -> Series | None:
    """Fill ``raw.inputs`` (the rate setpoint) and ``raw.reference`` from the target messages; the thrust of the
    chosen one, or None."""
    candidates = [("ATTITUDE_TARGET", seen.target.get(src, []), None)]
    candidates.append((f"SET_ATTITUDE_TARGET (to system {src[0]})", seen.set_target.get(src[0], []), OFFBOARD_MODES))
    rate_inputs = []
    for name, rows, flown_in in candidates:
        arr = np.array(rows, dtype=float).reshape(-1, _TARGET_COLUMNS)
        with_rates = arr[(arr[:, 1].astype(int) & _RATES_IGNORED) == 0]
        if len(with_rates) >= 2:
            rate_inputs.append((len(with_rates), name, with_rates, flown_in))
        with_q = arr[(arr[:, 1].astype(int) & _ATTITUDE_IGNORED) == 0]
        if raw.reference is None and len(with_q) >= 2:
            euler = quaternion_to_euler(with_q[:, 2:6].T).T
            raw.reference = Stream(f"{name}.q", with_q[:, 0] * 1e-3, euler, angles=True)
    if not rate_inputs:
        reason = "no ATTITUDE_TARGET or SET_ATTITUDE_TARGET with body rates"
        if seen.servo.get(src):
            reason += f"; SERVO_OUTPUT_RAW ({seen.servo[src]}) is motor output, not a rate setpoint, so it is not used"
        raw.no_input_reason = reason
        raw.missing.append(f"rate setpoint: {reason}")
        return None
    # the densest record of the setpoint: the autopilot's echo may stream slower than the commands
    count, name, with_rates, flown_in = max(rate_inputs, key=lambda c: c[0])
    raw.inputs["rate_setpoint"] = Stream(
        f"{name}.body_roll/pitch/yaw_rate", with_rates[:, 0] * 1e-3, with_rates[:, 6:9], hold=True, flown_in=flown_in
    )
    for other_count, other, _, _ in rate_inputs:
        if other != name:
            raw.notes.append(f"{other} body rates also logged ({other_count} samples); used {name} ({count})")
    with_thrust = with_rates[(with_rates[:, 1].astype(int) & _THRUST_IGNORED) == 0]
    if len(with_thrust) < 2:
        return None
    return Series(f"{name}.thrust", with_thrust[:, 0] * 1e-3, with_thrust[:, 9])


def _vehicle_heartbeats(seen: _Messages, src: tuple[int, int]) -> list:
    """The HEARTBEATs of the vehicle ``src``: its own component's, else its autopilot's (component 1), else any
    component of its system that is not a GCS or companion."""
    for key in (src, (src[0], 1)):
        if seen.heartbeat.get(key):
            return seen.heartbeat[key]
    for (sys_id, _), rows in seen.heartbeat.items():
        vehicle = [r for r in rows if r[4] != MAV_AUTOPILOT_INVALID]
        if sys_id == src[0] and vehicle:
            return vehicle
    return []


def _flight(seen: _Messages, src: tuple[int, int], clock: _Clock) -> tuple[FlightLog | None, str]:
    """The armed / in-air / mode changes of the vehicle ``src`` and its autopilot ("px4", "ardupilot", "")."""
    beats = _vehicle_heartbeats(seen, src)
    if not beats:
        return None, ""
    t = clock.boot(np.array([b[0] for b in beats]))
    flight = FlightLog()
    flight.armed = changes(t, [bool(b[1] & ARMED_FLAG) for b in beats])
    flight.modes = changes(t, [b[5] for b in beats])
    flight.sources.update(armed="HEARTBEAT.base_mode (armed bit)", mode="HEARTBEAT.custom_mode")
    autopilot_id, vehicle_type = beats[-1][4], beats[-1][3]
    ess = [r for key in dict.fromkeys((src, (src[0], 1))) for r in seen.ess.get(key, []) if r[1] != 0]
    if ess:
        t_ess = clock.boot(np.array([r[0] for r in ess]))
        flight.airborne = changes(t_ess, [r[1] in IN_AIR_STATES for r in ess])
        flight.sources["airborne"] = "EXTENDED_SYS_STATE.landed_state"
    elif AUTOPILOTS.get(autopilot_id) == "ardupilot" and vehicle_type in (*MULTIROTOR_TYPES, MAV_TYPE_SUBMARINE):
        flight.airborne = changes(t, [b[2] != MAV_STATE_STANDBY for b in beats])
        flight.sources["airborne"] = "HEARTBEAT.system_status (ArduPilot: STANDBY while landed)"
        if vehicle_type == MAV_TYPE_SUBMARINE:
            flight.notes.append("a submarine: 'airborne' is in the water with the thrusters armed (system_status)")
    else:
        flight.missing.append("in-air state: no EXTENDED_SYS_STATE.landed_state in the log; airborne taken as armed")
    flight.notes.append("flight states from HEARTBEAT (about 1 Hz): segment bounds known to about 1 s")
    return flight, AUTOPILOTS.get(autopilot_id, "")


def _vfr_throttle(seen: _Messages, src: tuple[int, int], clock: _Clock) -> Series | None:
    rows = seen.vfr.get(src) or seen.vfr.get((src[0], 1))
    if not rows or len(rows) < 2:
        return None
    arr = np.array(rows, dtype=float)
    return Series("VFR_HUD.throttle [%] / 100 (1 % steps)", clock.boot(arr[:, 0]), arr[:, 1] / 100.0)


def _climb(seen: _Messages, src: tuple[int, int], clock: _Clock) -> Series | None:
    rows = seen.lpos.get(src) or seen.lpos.get((src[0], 1))
    if rows and len(rows) >= 2:
        arr = np.array(rows, dtype=float)
        return Series("-LOCAL_POSITION_NED.vz", arr[:, 0] * 1e-3, -arr[:, 1])
    rows = seen.vfr.get(src) or seen.vfr.get((src[0], 1))
    if rows and len(rows) >= 2:
        arr = np.array(rows, dtype=float)
        return Series("VFR_HUD.climb", clock.boot(arr[:, 0]), arr[:, 2])
    return None
