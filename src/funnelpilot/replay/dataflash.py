"""The ArduPilot DataFlash reader (.bin, pymavlink ``DFReader_binary``). Times ``TimeUS`` [us].

- attitude ``ATT`` Roll/Pitch/Yaw [deg], reference ATT DesRoll/DesPitch/DesYaw [deg];
- body rates ``RATE`` R/P/Y [deg/s], else ``PIDR``/``PIDP``/``PIDY`` Act (the rate the rate PIDs used), else
  ``IMU`` GyrX/GyrY/GyrZ [rad/s] (the unfiltered gyro), else the attitude differentiated;
- input ``RATE`` RDes/PDes/YDes [deg/s], else ``PIDR``/``PIDP``/``PIDY`` Tar (the rate targets), else RATE
  ROut/POut/YOut [normalized]. The PID messages carry no unit (Copter logs rad/s, Plane deg/s): the unit is the
  one that makes Act agree with the differentiated attitude, and the note says which;
- flight states ``ARM`` ArmState and ``EV`` ARMED/DISARMED (10/11), in the air from ``EV`` NOT_LANDED/LAND_COMPLETE
  (28/18), else ``STAT`` isFlying (Plane), else ``CTUN`` Alt above ``AIRBORNE_ALT_M``; the mode ``MODE`` ModeNum
  (names from pymavlink's table of the vehicle in ``MSG``);
- thrust ``CTUN`` ThO, hover estimate CTUN ThH, climb rate CTUN CRt, parameters ``PARM`` (as DFReader keeps
  them while it parses them).

Skipped bytes = file size - sum over the indexed messages of their length.
"""

from __future__ import annotations

import io

import numpy as np

from funnelpilot.replay.logio import Progress, captured, said
from funnelpilot.replay.record import RawLog, ReplayError, Series, Stream, VehicleSignals, rates_from_attitude
from funnelpilot.replay.segments import FlightLog, changes
from funnelpilot.units import DEG

#: DataFlash fields read per message type.
DATAFLASH_FIELDS = {
    "ATT": ("TimeUS", "Roll", "Pitch", "Yaw", "DesRoll", "DesPitch", "DesYaw"),
    "RATE": ("TimeUS", "R", "P", "Y", "RDes", "PDes", "YDes", "ROut", "POut", "YOut"),
    "PIDR": ("TimeUS", "Tar", "Act"),
    "PIDP": ("TimeUS", "Tar", "Act"),
    "PIDY": ("TimeUS", "Tar", "Act"),
    "IMU": ("TimeUS", "GyrX", "GyrY", "GyrZ", "I"),
    "CTUN": ("TimeUS", "ThO", "ThH", "Alt", "CRt"),
    "EV": ("TimeUS", "Id"),
    "ARM": ("TimeUS", "ArmState"),
    "MODE": ("TimeUS", "Mode", "ModeNum"),
    "STAT": ("TimeUS", "isFlying"),
    "PARM": (),  # parsed for DFReader's own ``params`` (its _add_msg keeps them), not kept here
    "MSG": ("TimeUS", "Message"),
}
PID_AXES = ("PIDR", "PIDP", "PIDY")
#: LogEvent ids (AP_Logger): armed, disarmed, in the air, landed.
EV_ARMED, EV_DISARMED, EV_NOT_LANDED, EV_LAND_COMPLETE = 10, 11, 28, 18
#: Without land events, CTUN.Alt (above home) above this is taken as in the air [m].
AIRBORNE_ALT_M = 0.5
#: MAV_TYPE of each ArduPilot vehicle, from the firmware name in MSG (pymavlink's mode tables are per MAV_TYPE).
VEHICLE_TYPES = {"ArduCopter": 2, "APM:Copter": 2, "ArduPlane": 1, "APM:Plane": 1, "ArduSub": 12, "ArduRover": 10}


#: DataFlash format characters of plain numbers (no multiplier, no text): read from the message's elements as they
#: are, which is what ``DFMessage.__getattr__`` returns for them, without its per-field work.
_PLAIN = set("fdQqBbHhIi")


def _fields(msg) -> list[tuple[str, int, bool]]:
    """(field, index, plain) of the DATAFLASH_FIELDS of ``msg``'s type that its format has."""
    fmt = msg.fmt
    out = []
    for f in DATAFLASH_FIELDS[msg.get_type()]:
        i = fmt.colhash.get(f)
        if i is not None:
            out.append((f, i, fmt.msg_fmts[i] in _PLAIN and fmt.msg_mults[i] is None))
    return out


def _rows(log, names: list[str], size: int, progress: Progress | None, buf: io.StringIO) -> dict:
    """{name: [{field: value}]} for the message types ``names`` present in the DataFlash ``log``."""
    rows: dict[str, list] = {name: [] for name in names}
    wanted = [name for name in names if name in log.name_to_id]
    layout: dict[tuple[str, int], list] = {}
    n = 0
    try:
        while wanted:
            msg = log.recv_match(type=wanted, strict=True)
            if msg is None:
                break
            name = msg.get_type()
            if name in rows and DATAFLASH_FIELDS[name]:
                key = (name, id(msg.fmt))  # a format may be redefined part way
                fields = layout.get(key)
                if fields is None:
                    fields = layout[key] = _fields(msg)
                el = msg._elements
                rows[name].append({f: (el[i] if plain else getattr(msg, f)) for f, i, plain in fields})
            n += 1
            if progress is not None and n % 2048 == 0:
                progress(0.5 + 0.5 * log.offset / max(size, 1))
    except Exception as exc:  # a damaged message past the index: keep what was read
        buf.write(f"stopped reading: {exc}\n")
    return rows


def _times(rows: list[dict]) -> np.ndarray:
    return np.array([m["TimeUS"] for m in rows], dtype=float) * 1e-6


def _cols(rows: list[dict], keys) -> np.ndarray:
    return np.array([[m[k] for k in keys] for m in rows], dtype=float)


def _has(rows: list[dict], keys) -> bool:
    return bool(rows) and all(k in rows[0] for k in keys)


def read_dataflash(path: str, progress: Progress | None = None) -> RawLog:
    """An ArduPilot DataFlash .bin (module docstring). Raises ReplayError for a log without ATT."""
    from pymavlink import DFReader

    def indexing(percent) -> None:
        if progress is not None:
            progress(0.5 * float(percent) / 100.0)

    with captured() as buf:
        try:
            log = DFReader.DFReader_binary(path, zero_time_base=False, progress_callback=indexing)
        except Exception as exc:  # DFReader raises various errors on damaged files
            raise ReplayError(f"{path}: cannot parse as a DataFlash log ({exc})") from None
        size = int(log.data_len)
        counts = [int(c) for c in getattr(log, "counts", [])]
        indexed = sum(c * log.formats[i].len for i, c in enumerate(counts) if c and i in log.formats)
        messages = sum(counts)
        names = [n for n in DATAFLASH_FIELDS if n != "IMU"]
        rows = _rows(log, names, size, progress, buf)
        if not _has(rows["RATE"], ("R", "P", "Y")) and not all(rows[n] for n in PID_AXES):
            log.rewind()
            rows.update(_rows(log, ["IMU"], size, None, buf))
        units = {n: log.formats[log.name_to_id[n]] for n in ("CTUN",) if n in log.name_to_id}
        params = {str(k): float(v) for k, v in getattr(log, "params", {}).items()}
    if progress is not None:
        progress(1.0)
    skipped = max(size - indexed, 0)
    notes = [f"skipped bytes = file size - indexed DataFlash messages: {skipped} of {size}"]
    notes += said(buf, "pymavlink")
    if not rows["ATT"]:
        raise ReplayError(
            f"{path}: no ATT message in {messages} DataFlash messages ({skipped} bytes skipped) - truncated, "
            "damaged, or attitude logging was off (LOG_BITMASK)"
        )
    att = rows["ATT"]
    t_att = _times(att)
    attitude = Stream("ATT.Roll/Pitch/Yaw", t_att, _cols(att, ("Roll", "Pitch", "Yaw")) * DEG, angles=True)
    raw = RawLog(path, "dataflash", attitude, None, skipped_bytes=skipped, messages=messages, notes=notes)
    if _has(att, ("DesRoll", "DesPitch", "DesYaw")):
        des = _cols(att, ("DesRoll", "DesPitch", "DesYaw")) * DEG
        raw.reference = Stream("ATT.DesRoll/DesPitch/DesYaw", t_att, des, angles=True)
    pid = _pid_streams(rows, attitude, notes)
    _body_rates(raw, rows, pid)
    _inputs(raw, rows, pid)
    vehicle = _vehicle_name(rows["MSG"])
    raw.flight = _flight(rows, vehicle)
    raw.vehicle = _vehicle(rows, units.get("CTUN"), vehicle, params)
    if raw.vehicle.thrust is None:
        raw.missing.append("thrust: no CTUN.ThO in the log")
    return raw


def _pid_streams(rows: dict, attitude: Stream, notes: list[str]) -> tuple[Stream, Stream] | None:
    """(Act, Tar) of PIDR/PIDP/PIDY as 3-vector streams on PIDR's times [rad/s], or None without all three."""
    if not all(_has(rows[n], ("Tar", "Act")) and len(rows[n]) >= 2 for n in PID_AXES):
        return None
    t = _times(rows["PIDR"])
    act, tar = np.empty((t.size, 3)), np.empty((t.size, 3))
    for i, name in enumerate(PID_AXES):
        ti, v = _times(rows[name]), _cols(rows[name], ("Act", "Tar"))
        order = np.argsort(ti, kind="stable")
        act[:, i] = np.interp(t, ti[order], v[order, 0])
        hold = np.clip(np.searchsorted(ti[order], t, side="right") - 1, 0, ti.size - 1)
        tar[:, i] = v[order, 1][hold]
    scale, why = _pid_unit(t, act, attitude)
    notes.append(f"PIDR/PIDP/PIDY Tar and Act read as {why}")
    return Stream("PIDR/PIDP/PIDY.Act", t, act * scale), Stream("PIDR/PIDP/PIDY.Tar", t, tar * scale, hold=True)


def _pid_unit(t: np.ndarray, act: np.ndarray, attitude: Stream) -> tuple[float, str]:
    """The scale to rad/s of the PID messages' Act: 1 (rad/s, Copter) or pi/180 (deg/s, Plane), whichever brings
    its RMS closer to the RMS of the differentiated attitude over the same time."""
    ref = rates_from_attitude(attitude)
    inside = (t >= ref.t_s[0]) & (t <= ref.t_s[-1])
    if inside.sum() < 2:
        return 1.0, "rad/s (no attitude beside them to check against)"
    rms_act = float(np.sqrt(np.mean(act[inside] ** 2)))
    ref_at = np.column_stack([np.interp(t[inside], ref.t_s, ref.values[:, i]) for i in range(3)])
    rms_ref = float(np.sqrt(np.mean(ref_at**2)))
    if rms_act <= 0 or rms_ref <= 0:
        return 1.0, "rad/s (no motion to check the unit against)"
    if abs(np.log(rms_act * DEG / rms_ref)) < abs(np.log(rms_act / rms_ref)):
        return DEG, f"deg/s (their RMS {rms_act:.3g} against {rms_ref:.3g} rad/s of the differentiated ATT)"
    return 1.0, f"rad/s (their RMS {rms_act:.3g} against {rms_ref:.3g} rad/s of the differentiated ATT)"


def _body_rates(raw: RawLog, rows: dict, pid: tuple[Stream, Stream] | None) -> None:
    rate = rows["RATE"]
    if _has(rate, ("R", "P", "Y")):
        raw.body_rates = Stream("RATE.R/P/Y", _times(rate), _cols(rate, ("R", "P", "Y")) * DEG)
        return
    if pid is not None:
        raw.body_rates = pid[0]
        raw.missing.append("body rates: no RATE in the log; used PIDR/PIDP/PIDY.Act")
        return
    imu = [m for m in rows.get("IMU", []) if m.get("I", 0) == 0]
    if _has(imu, ("GyrX", "GyrY", "GyrZ")):
        raw.body_rates = Stream("IMU.GyrX/GyrY/GyrZ", _times(imu), _cols(imu, ("GyrX", "GyrY", "GyrZ")))
        raw.missing.append("body rates: no RATE or PIDR/PIDP/PIDY in the log; used IMU (the unfiltered gyro)")
        return
    raw.missing.append("body rates: no RATE, PIDR/PIDP/PIDY or IMU in the log; the attitude differentiated")


def _inputs(raw: RawLog, rows: dict, pid: tuple[Stream, Stream] | None) -> None:
    rate = rows["RATE"]
    if _has(rate, ("RDes", "PDes", "YDes")):
        des = _cols(rate, ("RDes", "PDes", "YDes")) * DEG
        raw.inputs["rate_setpoint"] = Stream("RATE.RDes/PDes/YDes", _times(rate), des, hold=True)
    elif pid is not None:
        raw.inputs["rate_setpoint"] = pid[1]
        raw.missing.append("rate setpoint: no RATE in the log; used PIDR/PIDP/PIDY.Tar")
    if _has(rate, ("ROut", "POut", "YOut")):
        out = _cols(rate, ("ROut", "POut", "YOut"))
        raw.inputs["torque"] = Stream("RATE.ROut/POut/YOut", _times(rate), out, hold=True)
    if not raw.inputs:
        raw.no_input_reason = (
            "no RATE desired rates or PIDR/PIDP/PIDY targets (RCOU is motor output, not a rate setpoint)"
        )
        raw.missing.append(f"input: {raw.no_input_reason}; u = 0")


def _vehicle_name(msgs: list[dict]) -> str:
    """The firmware's name from the MSG texts ("ArduCopter", "ArduPlane", ...), or ""."""
    for m in msgs:
        text = str(m.get("Message", ""))
        for name in VEHICLE_TYPES:
            if text.startswith(name):
                return name.replace("APM:", "Ardu")
    return ""


def _events(t_s: np.ndarray, values: list[bool]) -> list[tuple[float, bool]]:
    """The change events of a channel logged only when it changes (ARM, EV): before its first event the channel
    held the opposite value (a log that starts with ARMED was disarmed before it)."""
    events = changes(t_s, values)
    return [(-np.inf, not events[0][1]), *events] if events else events


def _flight(rows: dict, vehicle: str) -> FlightLog | None:
    from pymavlink import mavutil

    flight = FlightLog()
    events = rows["EV"]
    if _has(rows["ARM"], ("ArmState",)):
        flight.armed = _events(_times(rows["ARM"]), [bool(m["ArmState"]) for m in rows["ARM"]])
        flight.sources["armed"] = "ARM.ArmState"
    else:
        arm = [m for m in events if m.get("Id") in (EV_ARMED, EV_DISARMED)]
        if arm:
            flight.armed = _events(_times(arm), [m["Id"] == EV_ARMED for m in arm])
            flight.sources["armed"] = "EV ARMED/DISARMED"
    land = [m for m in events if m.get("Id") in (EV_NOT_LANDED, EV_LAND_COMPLETE)]
    ctun = rows["CTUN"]
    if land:
        flight.airborne = _events(_times(land), [m["Id"] == EV_NOT_LANDED for m in land])
        flight.sources["airborne"] = "EV NOT_LANDED/LAND_COMPLETE"
    elif _has(rows["STAT"], ("isFlying",)):
        flight.airborne = changes(_times(rows["STAT"]), [bool(m["isFlying"]) for m in rows["STAT"]])
        flight.sources["airborne"] = "STAT.isFlying"
    elif _has(ctun, ("Alt",)):
        flight.airborne = changes(_times(ctun), [float(m["Alt"]) > AIRBORNE_ALT_M for m in ctun])
        flight.sources["airborne"] = f"CTUN.Alt above {AIRBORNE_ALT_M:g} m"
        flight.missing.append(f"in-air state: no land events (EV) in the log; CTUN.Alt above {AIRBORNE_ALT_M:g} m")
    elif flight.armed:
        flight.missing.append("in-air state: no EV, STAT or CTUN in the log; airborne taken as armed")
    modes = rows["MODE"]
    if _has(modes, ("ModeNum",)) or _has(modes, ("Mode",)):
        table = mavutil.mode_mapping_bynumber(VEHICLE_TYPES.get(vehicle, 2)) or {}
        key = "ModeNum" if _has(modes, ("ModeNum",)) else "Mode"
        names = [table.get(int(m[key]), f"mode {int(m[key])}") for m in modes]
        flight.modes = changes(_times(modes), names)
        flight.sources["mode"] = f"MODE.{key}" + (f" ({vehicle})" if vehicle else "")
    if not (flight.armed or flight.airborne or flight.modes):
        return None
    if not flight.armed:
        flight.missing.append("arming: no ARM or EV ARMED/DISARMED in the log; taken as armed throughout")
    return flight


def _vehicle(rows: dict, ctun_fmt, vehicle: str, params: dict[str, float]) -> VehicleSignals:
    ctun = rows["CTUN"]
    thrust = hover = climb = None
    multicopter = vehicle not in ("ArduPlane", "ArduRover")
    if multicopter and _has(ctun, ("ThO",)) and len(ctun) >= 2:
        thrust = Series("CTUN.ThO", _times(ctun), _cols(ctun, ("ThO",))[:, 0])
    if multicopter and _has(ctun, ("ThH",)) and len(ctun) >= 2:
        hover = Series("CTUN.ThH", _times(ctun), _cols(ctun, ("ThH",))[:, 0])
    if _has(ctun, ("CRt",)) and len(ctun) >= 2:
        unit = ctun_fmt.get_unit("CRt") if ctun_fmt is not None else ""
        if not unit:  # no FMTU: an int16 field is cm/s (Copter 3.x-4.0), a float m/s
            unit = "cm/s" if ctun_fmt is not None and ctun_fmt.format[ctun_fmt.colhash["CRt"]] == "h" else "m/s"
        scale = 0.01 if unit == "cm/s" else 1.0
        climb = Series(f"CTUN.CRt [{unit}]", _times(ctun), _cols(ctun, ("CRt",))[:, 0] * scale)
    return VehicleSignals(
        thrust=thrust,
        climb_rate=climb,
        hover_estimate=hover,
        params=params,
        autopilot="ardupilot",
        vehicle=vehicle or "ArduPilot",
    )
