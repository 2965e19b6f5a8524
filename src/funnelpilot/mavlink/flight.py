"""What a flight is set up with and what it leaves: ``OffboardSettings``, ``StopReason`` and the errors,
``FlightResult``, the per-step ``FlightTrack`` behind it, the ``.tlog`` writer and the CSV of the controller's
internals.

Values only: no socket and no clock here but the wall-clock stamps of the ``.tlog`` (MAVProxy's format).
"""

from __future__ import annotations

import csv
import math
import struct
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from funnelpilot.mavlink import codec
from funnelpilot.vehicle.rate_loop import PX4_RATE_MAX_DEG_S

AXES = ("roll", "pitch", "yaw")
#: ``FlightResult.rate_limited_fraction`` counts the steps after this long since engagement [s]
RATE_LIMIT_SETTLE_S = 1.0


class StopReason(str, Enum):
    """Why the client stopped commanding."""

    DURATION = "duration"
    STALE_TELEMETRY = "stale-telemetry"
    MODE_LEFT = "mode-left"
    INTERRUPTED = "interrupted"
    AUTOPILOT_REFUSED = "autopilot-refused"
    UNSAFE_CONFIG = "unsafe-config"
    LAW_ERROR = "law-error"
    AUTOPILOT_REBOOT = "autopilot-reboot"
    STREAM_RATE = "stream-rate"
    ON_GROUND = "on-ground"  #: landed at engagement and no take-off asked: the law is not engaged on the ground
    LANDED = "landed"  #: the vehicle touched down while the law flew

    def __str__(self) -> str:
        return self.value


class ClientError(RuntimeError):
    """The client could not start a flight (no link, no autopilot, bad settings)."""


class AutopilotNotFoundError(ClientError):
    """No autopilot HEARTBEAT within ``heartbeat_timeout_s``."""


class LinkError(ClientError):
    """The link could not be opened (bad URL, port in use, connection refused, missing device, bad signing key)."""


class Terminated(KeyboardInterrupt):  # noqa: N818 - a KeyboardInterrupt like Ctrl-C, raised by a SIGTERM handler
    """Raised by the CLI's SIGTERM handler: the flight ends like Ctrl-C (hand back, summary)."""


@dataclass(frozen=True)
class OffboardSettings:
    """How the client flies. Units in the names; per-axis values are (roll, pitch, yaw) body axes."""

    rate_loop_time_constant_s: tuple[float, float, float] = (0.07, 0.07, 0.3)
    rate_limit_rad_s: tuple[float, float, float] = tuple(float(np.deg2rad(v)) for v in PX4_RATE_MAX_DEG_S)
    hover_thrust: float = 0.5
    tilt_compensation: bool = True
    attitude_rate_hz: float = 250.0
    stale_timeout_s: float = 0.5
    on_exit: str = "hold"  #: "hold" | "zero-rates"
    source_system: int = 245
    source_component: int = codec.MAV_COMP_ID_ONBOARD_COMPUTER
    target_system: int | None = None  #: None: the first autopilot heard
    heartbeat_timeout_s: float = 10.0
    first_attitude_timeout_s: float = 3.0
    command_timeout_s: float = 1.0  #: wait for one COMMAND_ACK / PARAM_VALUE [s]
    command_retries: int = 3  #: re-sends of a command that got no answer
    mode_retries: int = 5  #: re-sends after TEMPORARILY_REJECTED
    mode_retry_delay_s: float = 0.5
    prestream_s: float = 0.5  #: setpoint streaming before the mode request [s]
    engage_timeout_s: float = 5.0  #: from the mode request to the HEARTBEAT showing it [s]
    ardupilot_mode: str = "GUIDED_NOGPS"  #: "GUIDED_NOGPS" | "GUIDED"
    allow_climb_rate_thrust: bool = False  #: fly ArduPilot even when GUID_OPTIONS bit 3 is clear (warns)
    force_arm: bool = False  #: arm with the autopilot's force magic (PX4 21196, ArduPilot 2989)
    relative_yaw: bool = True  #: reference yaw is relative to the heading at engagement
    telemetry_rate_hz: float = 5.0  #: NAMED_VALUE_FLOAT rate [Hz]
    exit_setpoints: int = 10  #: zero-rate setpoints sent on exit with on_exit "zero-rates"
    #: after stale telemetry, wait this long [s wall], silent, for the autopilot to come back with a restarted clock
    #: (a reboot) and engage again; 0: stale telemetry ends the flight at once
    reboot_wait_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("rate_loop_time_constant_s", "rate_limit_rad_s"):
            value = np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (3,))
            if not np.all(np.isfinite(value) & (value > 0)):
                if name == "rate_limit_rad_s":  # named by its config key, offboard.rate_limit_deg_s, in degrees
                    degrees = ", ".join(f"{v:g}" for v in np.rad2deg(value))
                    raise ClientError(
                        f"offboard.rate_limit_deg_s must be finite and > 0 on every axis, got ({degrees}) deg/s"
                    )
                raise ClientError(f"offboard.{name} must be > 0 on every axis, got {getattr(self, name)!r}")
            object.__setattr__(self, name, tuple(float(v) for v in value))
        if not 0.0 <= self.hover_thrust <= 1.0:
            raise ClientError(f"offboard.hover_thrust must lie in [0, 1], got {self.hover_thrust!r}")
        positive = ("attitude_rate_hz", "stale_timeout_s", "heartbeat_timeout_s", "command_timeout_s")
        for name in (*positive, "first_attitude_timeout_s", "engage_timeout_s", "telemetry_rate_hz"):
            if not 0 < getattr(self, name) < math.inf:
                raise ClientError(f"offboard.{name} must be a finite number > 0, got {getattr(self, name)!r}")
        for name in ("mode_retry_delay_s", "prestream_s", "reboot_wait_s"):
            if not 0 <= getattr(self, name) < math.inf:
                raise ClientError(f"offboard.{name} must be a finite number >= 0, got {getattr(self, name)!r}")
        for name in ("command_retries", "mode_retries", "exit_setpoints"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ClientError(f"offboard.{name} must be an integer >= 0, got {value!r}")
        if self.on_exit not in ("hold", "zero-rates"):
            raise ClientError(f"offboard.on_exit must be 'hold' or 'zero-rates', got {self.on_exit!r}")
        if self.ardupilot_mode not in ("GUIDED_NOGPS", "GUIDED"):
            raise ClientError(f"ardupilot_mode must be 'GUIDED_NOGPS' or 'GUIDED', got {self.ardupilot_mode!r}")

    @classmethod
    def from_config(cls, config: Mapping[str, Any], **overrides: Any) -> OffboardSettings:
        """Settings from a config dict (the whole config or its ``offboard`` section) plus keyword overrides.

        Reads rate_loop_time_constant_s, rate_limit_deg_s and every other field of this class by its name (the
        config's ``offboard`` keys, docs/parameters.md); ``ardupilot_mode`` as the config spells it ("guided-nogps")
        or as this class does ("GUIDED_NOGPS").
        """
        section = config.get("offboard", config)
        known = {f.name for f in fields(cls)}
        values: dict[str, Any] = {k: v for k, v in section.items() if k in known}
        if isinstance(values.get("ardupilot_mode"), str):
            values["ardupilot_mode"] = values["ardupilot_mode"].upper().replace("-", "_")
        if "rate_limit_deg_s" in section:
            values["rate_limit_rad_s"] = tuple(np.deg2rad(np.broadcast_to(section["rate_limit_deg_s"], (3,))))
        for key, value in list(values.items()):
            if isinstance(value, list):
                values[key] = tuple(value)
        values.update(overrides)
        return cls(**values)


#: Message ids named in the summary's line on the autopilot's messages unknown to the dialect (the most frequent).
UNKNOWN_IDS_SHOWN = 5


def attribute_unknown(
    counts: Mapping[tuple[int, int, int], int], autopilot: tuple[int | None, int], ignored_by: Mapping[str, int]
) -> tuple[dict[int, int], dict[str, int]]:
    """Frames of ids outside the dialect, counted by (system, component, message id) over a flight, split by
    sender: (the autopilot's by message id, ``ignored_by`` with every other sender's added under "sys/comp").
    Split when the flight ends, so that frames heard before the autopilot's first HEARTBEAT go to their sender."""
    mine: dict[int, int] = {}
    others = dict(ignored_by)
    for (system, component, msg_id), n in sorted(counts.items()):
        if (system, component) == autopilot:
            mine[msg_id] = mine.get(msg_id, 0) + n
        else:
            key = f"{system}/{component}"
            others[key] = others.get(key, 0) + n
    return mine, others


@dataclass
class FlightResult:
    """What a flight did. Arrays are time-first, one row per engaged control step; ``t`` [s] since engagement."""

    autopilot: str
    stop_reason: StopReason
    message: str
    t: np.ndarray
    euler: np.ndarray  #: measured Theta (T, 3) [rad]
    reference: np.ndarray  #: r (T, 3) [rad]
    e: np.ndarray  #: wrapped Theta - r (T, 3) [rad]
    theta_b: np.ndarray  #: funnel bound (T, 3) [rad]
    u: np.ndarray  #: applied Euler-angle acceleration (T, 3) [rad/s^2]
    delta_hat: np.ndarray  #: USDE estimate (T, 3) [rad/s^2]
    omega_sp: np.ndarray  #: body-rate setpoint sent (T, 3) [rad/s]
    thrust: np.ndarray  #: thrust sent (T,) [0..1]
    engaged: bool
    t0_s: float  #: autopilot time at engagement [s] (nan if never engaged)
    widened: np.ndarray  #: (3,) bool: axes whose funnel alpha was widened at engagement
    restarts: np.ndarray  #: (3,) funnel restarts during the flight
    attitude_in: int  #: valid ATTITUDE messages received
    commands_out: int  #: SET_ATTITUDE_TARGET sent (neutral ones included)
    rejected: int  #: inputs refused (the sum of ``rejected_by``)
    out_of_order: int  #: ATTITUDE with a time at or before the previous one (skipped)
    gaps: int  #: gaps in time_boot_ms longer than 3 periods of the requested attitude_rate_hz
    attitude_rate_hz: float  #: measured ATTITUDE rate, autopilot clock [Hz]
    latency_ms_median: float  #: ATTITUDE arrival -> its command sent, engaged steps [ms]
    latency_ms_p99: float
    #: wall time from the first engaged command to the last [s] (the real-time factor of the flying itself is
    #: (t[-1] - t[0]) / engaged_wall_s; nan below two steps). Measured by the shell, never seen by the law.
    engaged_wall_s: float
    handback: str  #: what was done on exit
    warnings: list[str] = field(default_factory=list)
    rejected_by: dict[str, int] = field(default_factory=dict)  #: refused inputs by category
    #: messages from another system/component than the engaged autopilot (ignored): those the client would act
    #: on (``client.PEER_CHECKED``) and those of ids outside the dialect
    ignored_peers: int = 0
    ignored_by: dict[str, int] = field(default_factory=dict)  #: ignored messages by "sys/comp"
    guarded_commands: int = 0  #: setpoints replaced by a safe one at the send point (non-finite / out of limit)
    reengaged: int = 0  #: re-engagements after an autopilot reboot
    engaged_rows: list[int] = field(default_factory=list)  #: first row of each engagement (one per re-engagement)
    signed: bool = False  #: MAVLink 2 signing was on
    #: the rate limits the setpoints were clipped to [rad/s] (the client's, lowered by ArduPilot's ATC_RATE_*_MAX)
    rate_limit_rad_s: tuple[float, float, float] = tuple(float(np.deg2rad(v)) for v in PX4_RATE_MAX_DEG_S)
    interface: list[str] = field(default_factory=list)  #: what the mapping was built from (``Interface.sources``)
    #: the vertical channel's figures (``HeightChannel.figures``: height_rms_m, height_max_error_m, thrust_min,
    #: thrust_max, hover_thrust_estimate, ...), its mode and the autopilot's own hover thrust parameter
    vertical: dict[str, Any] = field(default_factory=dict)
    #: the height law's samples (K, 8): autopilot time [s], height [m], its reference [m], e [m], theta_b [m],
    #: Delta_hat [m/s^2], u_z [m/s^2], the thrust sent after it [0..1] (nan before the next command); (0, 8) if it
    #: did not fly
    height: np.ndarray = field(default_factory=lambda: np.zeros((0, 8)))
    #: what the flight went through, in order, each "t=... s <event>" on the autopilot's clock (take-off, lift-off,
    #: climb done, engaged, landing, disarmed)
    phases: list[str] = field(default_factory=list)

    def rate_limited_fraction(self, after_s: float = RATE_LIMIT_SETTLE_S) -> tuple[float, list[float]]:
        """The share of engaged steps later than ``after_s`` [s] since engagement with the rate setpoint at its
        limit on some axis, and per axis (0..1; nan without such a step)."""
        late = self.t > after_s
        if not late.any():
            return math.nan, [math.nan] * 3
        at = np.abs(self.omega_sp[late]) >= np.asarray(self.rate_limit_rad_s) * (1.0 - 1e-9)
        return float(at.any(axis=1).mean()), at.mean(axis=0).tolist()

    #: the autopilot's own frames (its system and component) of message ids the dialect does not know, e.g. a newer
    #: autopilot's messages (their checksum cannot be tested without the message's CRC_EXTRA): its traffic, not bad
    #: input, so not in ``rejected``; logged, otherwise unused. ``unknown_by_id``: the same by message id
    unknown_messages: int = 0
    unknown_by_id: dict[int, int] = field(default_factory=dict)

    @property
    def widened_axes(self) -> list[str]:
        """Names of the axes whose alpha was widened at engagement."""
        return [a for a, w in zip(AXES, np.asarray(self.widened, dtype=bool), strict=True) if w]

    @property
    def funnel_ratio_max(self) -> np.ndarray:
        """max over time of |e| / theta_b per axis (3,); < 1 means the funnel held (nan if no step)."""
        if self.t.size == 0:
            return np.full(3, np.nan)
        return np.max(np.abs(self.e) / self.theta_b, axis=0)

    def summary(self) -> str:
        """A few lines for a terminal."""
        lines = [
            f"autopilot {self.autopilot}: stopped ({self.stop_reason}) {self.message}",
            f"engaged {self.engaged}, {self.t.size} steps, {self.t[-1] if self.t.size else 0.0:.2f} s; "
            f"handback: {self.handback}",
            f"link: {self.attitude_in} ATTITUDE in, {self.commands_out} commands out, {self.rejected} rejected, "
            f"{self.out_of_order} out of order, {self.gaps} gaps, {self.attitude_rate_hz:.0f} Hz; "
            f"latency median {self.latency_ms_median:.2f} ms, p99 {self.latency_ms_p99:.2f} ms",
        ]
        if self.rejected or self.ignored_peers or self.guarded_commands or self.reengaged or self.signed:
            by = ", ".join(f"{k} {v}" for k, v in sorted(self.rejected_by.items())) or "none"
            lines.append(
                f"safety: rejected by {by}; {self.ignored_peers} from other peers ignored; "
                f"{self.guarded_commands} commands guarded; {self.reengaged} re-engaged; "
                f"signing {'on' if self.signed else 'off'}"
            )
        if self.unknown_messages:
            ids = sorted(self.unknown_by_id.items(), key=lambda kv: (-kv[1], kv[0]))
            by_id = ", ".join(f"{k} x{v}" for k, v in ids[:UNKNOWN_IDS_SHOWN]) + (
                ", ..." if len(ids) > UNKNOWN_IDS_SHOWN else ""
            )
            lines.append(
                f"unknown to the dialect: {self.unknown_messages} of the autopilot's own messages (ids {by_id}); "
                "not used, not counted as rejected"
            )
        if self.t.size:
            ratio = ", ".join(f"{a} {r:.2f}" for a, r in zip(AXES, self.funnel_ratio_max, strict=True))
            restarts = "/".join(str(int(n)) for n in np.asarray(self.restarts).ravel())
            lines.append(
                f"max |e|/theta_b against the law's own funnel (restarted and widened where |e| reached 0.98 theta_b;"
                f" restarts r/p/y {restarts}): {ratio}; widened at start: {self.widened_axes or 'none'}"
            )
        v = self.vertical
        if v.get("samples"):
            lines.append(
                f"height ({v['mode']}): RMS {v['height_rms_m']:.3f} m, max |e| {v['height_max_error_m']:.3f} m after "
                f"the climb; thrust {v['thrust_min']:.3f}..{v['thrust_max']:.3f}; hover thrust estimated "
                f"{v['hover_thrust_estimate']:.3f} (guess {v['hover_thrust_guess']:.3f}, the autopilot's "
                f"{v.get('hover_thrust_param', 'unknown')})"
            )
        elif v:
            lines.append(f"height: {v.get('mode', 'fixed-thrust')} ({v.get('why', 'the thrust is fixed')})")
        if self.phases:
            lines.append("phases: " + "; ".join(self.phases))
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def log_paths(path: str | Path) -> tuple[Path, Path]:
    """(the .tlog, the CSV of the internals) of ``--log FILE``: FILE itself and FILE with the suffix .csv (f.tlog:
    f.csv). ``ClientError`` naming FILE when the two would be one file, FILE is a directory, or its directory is
    missing; nothing is created."""
    tlog = Path(path)
    if tlog.is_dir() or not tlog.name:  # "." and "/" have no name to put a suffix on
        raise ClientError(f"--log {path}: is a directory; give a file name such as {tlog / 'flight.tlog'}")
    if tlog.suffix.lower() == ".csv":
        raise ClientError(f"--log {path}: the internals' CSV would overwrite it; give the .tlog's name (f.tlog: f.csv)")
    if not tlog.parent.is_dir():
        raise ClientError(f"--log {path}: no such directory {str(tlog.parent)!r}")
    return tlog, tlog.with_suffix(".csv")


class TlogWriter:
    """A .tlog as MAVProxy writes it: each raw frame preceded by an 8-byte big-endian time [us since epoch]."""

    def __init__(self, path: str | Path) -> None:
        self._file = open(path, "wb")  # noqa: SIM115 - closed by close()

    def write(self, frame: bytes, wall_time_s: float | None = None) -> None:
        """Append one frame stamped with ``wall_time_s`` (default now)."""
        usec = int((time.time() if wall_time_s is None else wall_time_s) * 1e6)
        self._file.write(struct.pack(">Q", usec) + bytes(frame))

    def flush(self) -> None:
        """Hand what was written to the OS (survives a SIGKILL of this process)."""
        self._file.flush()

    def close(self) -> None:
        self._file.close()


#: The controller's internals written per step (``--log FILE`` -> FILE.csv): t since engagement [s], e, theta_b
#: [rad], zeta, z [rad/s], Delta_hat and u applied [rad/s^2], omega_sp [rad/s], per axis, and the time_boot_ms
#: [ms] of the ATTITUDE the step answered (to line the rows up with the .tlog or a replay of it).
CSV_STATUS_KEYS = ("e", "theta_b", "zeta", "z", "delta_hat")
CSV_COLUMNS = (
    ["t"] + [f"{name}_{axis}" for name in (*CSV_STATUS_KEYS, "u", "omega_sp") for axis in AXES] + ["time_boot_ms"]
)


class InternalsCsv:
    """The CSV of the controller's internals, one row per engaged step in ``CSV_COLUMNS`` order."""

    def __init__(self, path: str | Path) -> None:
        self._file = open(path, "w", newline="")  # noqa: SIM115 - closed by close()
        self._writer = csv.writer(self._file)
        self._writer.writerow(CSV_COLUMNS)

    def write(
        self,
        t_s: float,
        status: Mapping[str, np.ndarray],
        u_applied: npt.ArrayLike,
        omega_sp: npt.ArrayLike,
        time_boot_ms: int,
    ) -> None:
        """One step: time since engagement [s], the law's status (``CSV_STATUS_KEYS``, (3,) each), u, omega_sp,
        and the autopilot's time_boot_ms of the ATTITUDE answered [ms]."""
        values = [t_s]
        for key in CSV_STATUS_KEYS:
            values += status[key].tolist()
        values += np.asarray(u_applied, dtype=float).tolist() + np.asarray(omega_sp).tolist()
        self._writer.writerow([*values, int(time_boot_ms)])

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()


class FlightTrack:
    """The engaged steps' values as one growing float array, one row per step (a list of per-step tuples and dicts
    costs milliseconds to stack at the end of a flight, and its garbage collections pause the loop)."""

    #: (FlightResult field, width), in column order
    LAYOUT = (
        ("t", 1),
        ("euler", 3),
        ("reference", 3),
        ("e", 3),
        ("theta_b", 3),
        ("u", 3),
        ("delta_hat", 3),
        ("omega_sp", 3),
        ("thrust", 1),
    )
    WIDTH = sum(w for _, w in LAYOUT)

    def __init__(self, capacity: int = 1024) -> None:
        self.n = 0
        self._data = np.empty((max(capacity, 16), self.WIDTH))

    def append(self, values: list[float]) -> None:
        """One step's values in ``LAYOUT`` order, flattened (``WIDTH`` floats)."""
        if self.n == len(self._data):
            self._data = np.concatenate([self._data, np.empty_like(self._data)])
        self._data[self.n] = values
        self.n += 1

    def columns(self) -> dict[str, np.ndarray]:
        """Each field's array: (n,) for width 1, (n, width) otherwise; views of the rows appended so far (a row is
        written once and never changed, so no copy: copying 5000 rows cost a millisecond at the end of a flight)."""
        out, col = {}, 0
        rows = self._data[: self.n]
        for name, width in self.LAYOUT:
            out[name] = rows[:, col] if width == 1 else rows[:, col : col + width]
            col += width
        return out
