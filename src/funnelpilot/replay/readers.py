"""One reader per log format, each returning a ``RawLog`` (record.py); ``read_log`` detects the format and resamples.

Signals used (docs/replay.md has the full table):

- MAVLink telemetry log (.tlog, pymavlink ``mavlogfile``, robust parsing): ``ATTITUDE`` roll/pitch/yaw [rad] and
  rollspeed/pitchspeed/yawspeed [rad/s] against ``time_boot_ms``, from the system/component that sends the most
  ATTITUDE; input: ``ATTITUDE_TARGET`` body rates of that component, else ``SET_ATTITUDE_TARGET`` body rates sent
  to it (what this project's client logs), else none (``SERVO_OUTPUT_RAW`` is motor PWM, not a rate setpoint).
  Skipped bytes = file size - sum over decoded messages of (8-byte timestamp + frame).
- PX4 ULog (.ulg, pyulog): ``vehicle_attitude`` q (w, x, y, z) -> ZYX Euler, ``vehicle_angular_velocity`` xyz
  [rad/s], input ``vehicle_rates_setpoint`` roll/pitch/yaw [rad/s] (else ``vehicle_torque_setpoint`` xyz,
  normalized), reference ``vehicle_attitude_setpoint`` q_d; time ``timestamp_sample`` (else ``timestamp``) [us].
  Skipped bytes = the bytes pyulog skipped to find a sync sequence.
- ArduPilot DataFlash (.bin, pymavlink ``DFReader_binary``): ``ATT`` Roll/Pitch/Yaw [deg], ``RATE`` R/P/Y [deg/s]
  (else ``IMU`` GyrX/GyrY/GyrZ [rad/s]), input ``RATE`` RDes/PDes/YDes [deg/s] (else ROut/POut/YOut, normalized),
  reference ``ATT`` DesRoll/DesPitch/DesYaw [deg]; time ``TimeUS`` [us]. Skipped bytes = file size - sum over the
  indexed messages of their length.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
import tempfile
from collections import Counter, defaultdict
from collections.abc import Callable
from pathlib import Path

import numpy as np

from funnelpilot import mavframe
from funnelpilot.replay.record import LogRecord, RawLog, ReplayError, Stream, resample
from funnelpilot.units import DEG
from funnelpilot.vehicle.kinematics import quaternion_to_euler

FORMATS = ("tlog", "ulog", "dataflash")
ULOG_MAGIC = b"ULog\x01\x12\x35"
DATAFLASH_MAGIC = b"\xa3\x95"
MAVLINK_MAGICS = (0xFE, 0xFD)
EXTENSIONS = {".tlog": "tlog", ".ulg": "ulog", ".bin": "dataflash"}

#: progress(fraction read, 0..1)
Progress = Callable[[float], None]

# ATTITUDE_TARGET / SET_ATTITUDE_TARGET type_mask bits: a set bit means "ignore this field".
_RATES_IGNORED = 0b111
_ATTITUDE_IGNORED = 128


def detect_format(path: str | Path) -> str:
    """The format of ``path`` from its first bytes (ULog, DataFlash, tlog); by extension when no magic matches.

    Raises ReplayError for a file that cannot be read or whose format is unknown.
    """
    p = Path(path)
    head = _head(p)
    if head.startswith(ULOG_MAGIC):
        return "ulog"
    if head.startswith(DATAFLASH_MAGIC):
        return "dataflash"
    if len(head) > 8 and head[8] in MAVLINK_MAGICS:
        return "tlog"
    if not head:
        raise ReplayError(f"{path}: empty file")
    by_ext = EXTENSIONS.get(p.suffix.lower())
    if by_ext is not None:
        return by_ext
    raise ReplayError(
        f"{path}: unknown log format (first bytes {head[:8].hex(' ')}; expected a ULog, a DataFlash .bin or a "
        "MAVLink .tlog; use --format to force one)"
    )


def _head(path: Path, n: int = 16) -> bytes:
    """The first ``n`` bytes of ``path``; ReplayError if it cannot be read."""
    try:
        with open(path, "rb") as f:
            return f.read(n)
    except FileNotFoundError:
        raise ReplayError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ReplayError(f"{path}: is a directory, not a log") from None
    except OSError as exc:
        raise ReplayError(f"{path}: cannot read ({exc.strerror or exc})") from None


def read_log(
    path: str | Path,
    fmt: str = "auto",
    rate_hz: float = 100.0,
    input_kind: str = "auto",
    progress: Progress | None = None,
) -> LogRecord:
    """Read ``path`` (format ``fmt`` or detected) and resample it onto a ``rate_hz`` grid. Raises ReplayError."""
    if fmt == "auto":
        fmt = detect_format(path)
    elif not _head(Path(path)):
        raise ReplayError(f"{path}: empty file")
    if fmt not in FORMATS:
        raise ReplayError(f"{path}: unknown format {fmt!r} (known: auto, {', '.join(FORMATS)})")
    reader = {"tlog": read_tlog, "ulog": read_ulog, "dataflash": read_dataflash}[fmt]
    return resample(reader(str(path), progress), rate_hz, input_kind)


@contextlib.contextmanager
def _captured():
    """Capture what the parsers print about corruption: Python's stdout/stderr and the C-level stderr (fd 2), where
    pymavlink's Cython DataFlash indexer writes one line per bad byte. Yields a StringIO holding the text."""
    buf = io.StringIO()
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no fd 2 to redirect
        saved = None
    with tempfile.TemporaryFile() as tmp:
        if saved is not None:
            os.dup2(tmp.fileno(), 2)
        try:
            with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
                yield buf
        finally:
            if saved is not None:
                os.dup2(saved, 2)
                os.close(saved)
                tmp.seek(0)
                buf.write(tmp.read().decode(errors="replace"))


# --------------------------------------------------------------------------------------------------------- tlog


def read_tlog(path: str, progress: Progress | None = None) -> RawLog:
    """A MAVLink telemetry log (8-byte big-endian timestamp [us] before each frame, as MAVProxy writes it)."""
    from pymavlink import mavutil

    size = os.path.getsize(path)
    with _captured() as buf:
        try:
            conn = mavutil.mavlogfile(path, robust_parsing=True)
        except Exception as exc:  # pymavlink raises various errors on unreadable files
            raise ReplayError(f"{path}: cannot open as a tlog ({exc})") from None
        per_source: Counter = Counter()
        attitude: dict[tuple[int, int], list] = defaultdict(list)
        target: dict[tuple[int, int], list] = defaultdict(list)
        set_target: dict[int, list] = defaultdict(list)
        servo: Counter = Counter()
        heartbeat_types: dict[tuple[int, int], int] = {}
        bad_frames = 0
        good_bytes = 0
        messages = 0
        try:
            while True:
                msg = conn.recv_msg()
                if msg is None:
                    break
                kind = msg.get_type()
                if kind == "BAD_DATA":
                    bad_frames += 1
                    continue
                messages += 1
                good_bytes += 8 + len(msg.get_msgbuf())
                src = (msg.get_srcSystem(), msg.get_srcComponent())
                if kind.startswith("UNKNOWN_"):  # an id outside the dialect: pymavlink leaves its header unread
                    head = mavframe.source_and_id(msg.get_msgbuf())
                    src = head[:2] if head is not None else src
                per_source[src] += 1
                if kind == "ATTITUDE":
                    attitude[src].append(
                        (msg.time_boot_ms, msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed, msg.yawspeed)
                    )
                elif kind == "ATTITUDE_TARGET":
                    target[src].append((msg.time_boot_ms, msg.type_mask, *msg.q, *_rates(msg)))
                elif kind == "SET_ATTITUDE_TARGET":
                    set_target[msg.target_system].append((msg.time_boot_ms, msg.type_mask, *msg.q, *_rates(msg)))
                elif kind == "SERVO_OUTPUT_RAW":
                    servo[src] += 1
                elif kind == "HEARTBEAT":
                    heartbeat_types[src] = msg.type
                if progress is not None and messages % 4096 == 0:
                    progress(conn.f.tell() / max(size, 1))
        except Exception as exc:  # a parser error past robust parsing: keep what was read
            buf.write(f"stopped reading: {exc}\n")
        finally:
            receive_errors = int(getattr(conn.mav, "total_receive_errors", 0))
            conn.close()
    if progress is not None:
        progress(1.0)
    skipped = max(size - good_bytes, 0)
    notes = [
        f"skipped bytes = file size - decoded frames with their 8-byte timestamps: {skipped} of {size} "
        f"({bad_frames} bad-data chunks, {receive_errors} receive errors counted by pymavlink)"
    ]
    if not attitude:
        seen = ", ".join(f"{s}/{c}: {n}" for (s, c), n in per_source.most_common(5)) or "none"
        raise ReplayError(
            f"{path}: no ATTITUDE message in {messages} decoded messages ({skipped} bytes skipped; sources "
            f"sys/comp: {seen}) - not a vehicle's telemetry log, or damaged beyond reading"
        )
    src = max(attitude, key=lambda s: len(attitude[s]))
    others = [f"{s}/{c} ({n} msgs)" for (s, c), n in per_source.most_common() if (s, c) != src]
    if others:
        notes.append(f"other MAVLink sources ignored (sys/comp): {', '.join(others[:8])}")
    others_att = [f"{s}/{c}: {len(v)}" for (s, c), v in attitude.items() if (s, c) != src]
    if others_att:
        notes.append(f"ATTITUDE also from {', '.join(others_att)}; used {src[0]}/{src[1]} ({len(attitude[src])})")
    a = np.array(attitude[src], dtype=float)
    t = a[:, 0] * 1e-3
    raw = RawLog(
        path=path,
        format="tlog",
        attitude=Stream(f"ATTITUDE.roll/pitch/yaw ({src[0]}/{src[1]})", t, a[:, 1:4], angles=True),
        body_rates=Stream("ATTITUDE.rollspeed/pitchspeed/yawspeed", t, a[:, 4:7]),
        skipped_bytes=skipped,
        messages=messages,
        notes=notes,
    )
    candidates = [("ATTITUDE_TARGET", target.get(src, []))]
    candidates.append((f"SET_ATTITUDE_TARGET (to system {src[0]})", set_target.get(src[0], [])))
    rate_inputs = []
    for name, rows in candidates:
        arr = np.array(rows, dtype=float).reshape(-1, 9)
        with_rates = arr[(arr[:, 1].astype(int) & _RATES_IGNORED) == 0]
        if len(with_rates) >= 2:
            rate_inputs.append((len(with_rates), name, with_rates))
        with_q = arr[(arr[:, 1].astype(int) & _ATTITUDE_IGNORED) == 0]
        if raw.reference is None and len(with_q) >= 2:
            euler = quaternion_to_euler(with_q[:, 2:6].T).T
            raw.reference = Stream(f"{name}.q", with_q[:, 0] * 1e-3, euler, angles=True)
    if rate_inputs:  # the densest record of the setpoint: the autopilot's echo may stream slower than commands
        count, name, with_rates = max(rate_inputs, key=lambda c: c[0])
        raw.inputs["rate_setpoint"] = Stream(
            f"{name}.body_roll/pitch/yaw_rate", with_rates[:, 0] * 1e-3, with_rates[:, 6:9], hold=True
        )
        for other_count, other, _ in rate_inputs:
            if other != name:
                notes.append(f"{other} body rates also logged ({other_count} samples); used {name} ({count})")
    if not raw.inputs:
        reason = "no ATTITUDE_TARGET or SET_ATTITUDE_TARGET with body rates"
        if servo.get(src):
            reason += f"; SERVO_OUTPUT_RAW ({servo[src]}) is motor output, not a rate setpoint, so it is not used"
        raw.no_input_reason = reason
    return raw


def _rates(msg) -> tuple[float, float, float]:
    return msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate


# --------------------------------------------------------------------------------------------------------- ULog

ULOG_TOPICS = [
    "vehicle_attitude",
    "vehicle_angular_velocity",
    "vehicle_rates_setpoint",
    "vehicle_torque_setpoint",
    "vehicle_attitude_setpoint",
]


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


def read_ulog(path: str, progress: Progress | None = None) -> RawLog:
    """A PX4 ULog: attitude quaternion, angular velocity, rate (or torque) setpoint, attitude setpoint."""
    ulog_class = _ulog_class()
    with _captured() as buf:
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
    said = [line for line in buf.getvalue().splitlines() if line.strip()]
    if said:
        notes.append(f"pyulog said ({len(said)} lines): {said[0][:120]}")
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
    if att is None or not all(f"q[{i}]" in att.data for i in range(4)):
        raise ReplayError(
            f"{path}: no vehicle_attitude data in this ULog ({messages} samples of {', '.join(topics) or 'nothing'}"
            " read) - truncated, or not a vehicle log"
        )

    def times(d) -> np.ndarray:
        return np.asarray(d.data.get("timestamp_sample", d.data["timestamp"]), dtype=float) * 1e-6

    def vec(d, keys) -> np.ndarray:
        return np.column_stack([np.asarray(d.data[k], dtype=float) for k in keys])

    q = vec(att, [f"q[{i}]" for i in range(4)])
    attitude = Stream("vehicle_attitude.q", times(att), quaternion_to_euler(q.T).T, angles=True)
    rates = topics.get("vehicle_angular_velocity")
    if rates is not None and "xyz[0]" in rates.data:
        body_rates = Stream("vehicle_angular_velocity.xyz", times(rates), vec(rates, ["xyz[0]", "xyz[1]", "xyz[2]"]))
    elif "rollspeed" in att.data:
        body_rates = Stream("vehicle_attitude.rollspeed/pitchspeed/yawspeed", times(att), vec(att, _SPEEDS))
    else:
        raise ReplayError(f"{path}: no body rates (vehicle_angular_velocity) in this ULog")
    raw = RawLog(path, "ulog", attitude, body_rates, skipped_bytes=ulog.skipped_bytes, messages=messages, notes=notes)
    sp = topics.get("vehicle_rates_setpoint")
    if sp is not None and all(k in sp.data for k in ("roll", "pitch", "yaw")):
        raw.inputs["rate_setpoint"] = Stream(
            "vehicle_rates_setpoint.roll/pitch/yaw",
            np.asarray(sp.data["timestamp"], dtype=float) * 1e-6,
            vec(sp, ["roll", "pitch", "yaw"]),
            hold=True,
        )
    tq = topics.get("vehicle_torque_setpoint")
    if tq is not None and "xyz[0]" in tq.data:
        raw.inputs["torque"] = Stream(
            "vehicle_torque_setpoint.xyz", times(tq), vec(tq, ["xyz[0]", "xyz[1]", "xyz[2]"]), hold=True
        )
        if "rate_setpoint" in raw.inputs:
            notes.append("vehicle_torque_setpoint present; the rate setpoint is used (the live client's mapping)")
    if not raw.inputs:
        raw.no_input_reason = "no vehicle_rates_setpoint or vehicle_torque_setpoint"
    ref = topics.get("vehicle_attitude_setpoint")
    if ref is not None:
        t_ref = np.asarray(ref.data["timestamp"], dtype=float) * 1e-6
        if all(f"q_d[{i}]" in ref.data for i in range(4)):
            euler = quaternion_to_euler(vec(ref, [f"q_d[{i}]" for i in range(4)]).T).T
            raw.reference = Stream("vehicle_attitude_setpoint.q_d", t_ref, euler, angles=True)
        elif all(k in ref.data for k in ("roll_body", "pitch_body", "yaw_body")):
            euler = vec(ref, ["roll_body", "pitch_body", "yaw_body"])
            raw.reference = Stream("vehicle_attitude_setpoint.roll/pitch/yaw_body", t_ref, euler, angles=True)
    return raw


_SPEEDS = ["rollspeed", "pitchspeed", "yawspeed"]


# ---------------------------------------------------------------------------------------------------- DataFlash


#: DataFlash fields read per message type.
DATAFLASH_FIELDS = {
    "ATT": ("TimeUS", "Roll", "Pitch", "Yaw", "DesRoll", "DesPitch", "DesYaw"),
    "RATE": ("TimeUS", "R", "P", "Y", "RDes", "PDes", "YDes", "ROut", "POut", "YOut"),
    "IMU": ("TimeUS", "GyrX", "GyrY", "GyrZ", "I"),
}


def _dataflash_rows(log, names: list[str], size: int, progress: Progress | None, buf: io.StringIO) -> dict:
    """{name: [{field: value}]} for the message types ``names`` present in the DataFlash ``log``."""
    rows: dict[str, list] = {name: [] for name in names}
    wanted = [name for name in names if name in log.name_to_id]
    n = 0
    try:
        while wanted:
            msg = log.recv_match(type=wanted, strict=True)
            if msg is None:
                break
            name = msg.get_type()
            if name in rows:
                columns = msg.fmt.columns
                rows[name].append({f: getattr(msg, f) for f in DATAFLASH_FIELDS[name] if f in columns})
            n += 1
            if progress is not None and n % 2048 == 0:
                progress(0.5 + 0.5 * log.offset / max(size, 1))
    except Exception as exc:  # a damaged message past the index: keep what was read
        buf.write(f"stopped reading: {exc}\n")
    return rows


def read_dataflash(path: str, progress: Progress | None = None) -> RawLog:
    """An ArduPilot DataFlash .bin: ATT, RATE (or IMU) and the RATE desired rates."""
    from pymavlink import DFReader

    def indexing(percent) -> None:
        if progress is not None:
            progress(0.5 * float(percent) / 100.0)

    with _captured() as buf:
        try:
            log = DFReader.DFReader_binary(path, zero_time_base=False, progress_callback=indexing)
        except Exception as exc:  # DFReader raises various errors on damaged files
            raise ReplayError(f"{path}: cannot parse as a DataFlash log ({exc})") from None
        size = int(log.data_len)
        counts = [int(c) for c in getattr(log, "counts", [])]
        indexed = sum(c * log.formats[i].len for i, c in enumerate(counts) if c and i in log.formats)
        messages = sum(counts)
        rows = _dataflash_rows(log, ["ATT", "RATE"], size, progress, buf)
        if not rows["RATE"]:
            log.rewind()
            rows.update(_dataflash_rows(log, ["IMU"], size, None, buf))
    if progress is not None:
        progress(1.0)
    skipped = max(size - indexed, 0)
    notes = [f"skipped bytes = file size - indexed DataFlash messages: {skipped} of {size}"]
    said = [line for line in buf.getvalue().splitlines() if line.strip()]
    if said:
        notes.append(f"pymavlink said ({len(said)} lines): {said[0][:120]}")
    if not rows["ATT"]:
        raise ReplayError(
            f"{path}: no ATT message in {messages} DataFlash messages ({skipped} bytes skipped) - truncated, "
            "damaged, or attitude logging was off (LOG_BITMASK)"
        )
    att = rows["ATT"]
    t_att = np.array([m["TimeUS"] for m in att], dtype=float) * 1e-6
    euler = np.array([[m["Roll"], m["Pitch"], m["Yaw"]] for m in att], dtype=float) * DEG
    attitude = Stream("ATT.Roll/Pitch/Yaw", t_att, euler, angles=True)
    reference = None
    if all(k in att[0] for k in ("DesRoll", "DesPitch", "DesYaw")):
        des = np.array([[m["DesRoll"], m["DesPitch"], m["DesYaw"]] for m in att], dtype=float) * DEG
        reference = Stream("ATT.DesRoll/DesPitch/DesYaw", t_att, des, angles=True)
    rate = rows["RATE"]
    if rate and all(k in rate[0] for k in ("R", "P", "Y")):
        t_rate = np.array([m["TimeUS"] for m in rate], dtype=float) * 1e-6
        body_rates = Stream("RATE.R/P/Y", t_rate, np.array([[m["R"], m["P"], m["Y"]] for m in rate]) * DEG)
    else:
        imu = [m for m in rows["IMU"] if m.get("I", 0) == 0]
        if not imu:
            raise ReplayError(f"{path}: no body rates (RATE or IMU) in this DataFlash log")
        t_imu = np.array([m["TimeUS"] for m in imu], dtype=float) * 1e-6
        gyro = np.array([[m["GyrX"], m["GyrY"], m["GyrZ"]] for m in imu], dtype=float)
        body_rates = Stream("IMU.GyrX/GyrY/GyrZ", t_imu, gyro)
        notes.append("no RATE messages: body rates from IMU (unfiltered gyro)")
    raw = RawLog(path, "dataflash", attitude, body_rates, reference=reference, skipped_bytes=skipped)
    raw.messages, raw.notes = messages, notes
    if rate and all(k in rate[0] for k in ("RDes", "PDes", "YDes")):
        t_rate = np.array([m["TimeUS"] for m in rate], dtype=float) * 1e-6
        des = np.array([[m["RDes"], m["PDes"], m["YDes"]] for m in rate], dtype=float) * DEG
        raw.inputs["rate_setpoint"] = Stream("RATE.RDes/PDes/YDes", t_rate, des, hold=True)
    if rate and all(k in rate[0] for k in ("ROut", "POut", "YOut")):
        t_rate = np.array([m["TimeUS"] for m in rate], dtype=float) * 1e-6
        out = np.array([[m["ROut"], m["POut"], m["YOut"]] for m in rate], dtype=float)
        raw.inputs["torque"] = Stream("RATE.ROut/POut/YOut", t_rate, out, hold=True)
    if not raw.inputs:
        raw.no_input_reason = "no RATE desired rates (RCOU is motor output, not a rate setpoint)"
    return raw
