"""The streams a log reader returns and their resampling onto one uniform time grid (pure, numpy only).

A reader returns a ``RawLog``: each signal (attitude, body rates, the commanded input, a desired attitude) as a
``Stream`` of samples at the log's own timestamps [s], in SI units. ``resample`` turns it into a ``LogRecord``:

- each stream is cleaned: non-finite samples dropped; a clock that jumps back by more than ``REBOOT_S`` (a reboot)
  splits the stream and the longest run is kept; the rest is sorted by time and duplicate timestamps are dropped
  (the first sample is kept);
- the grid spans the time all the streams used (attitude, body rates, input) have in common, at ``rate_hz``;
- states (angles, rates, a desired attitude) are interpolated linearly, angles after unwrapping (and wrapped back to
  [-pi, pi)); a command (the input) is held from each sample to the next (zero-order hold), as the vehicle saw it;
- a gap is an interval between two samples of one stream longer than ``GAP_PERIODS`` times the larger of the grid
  period and that stream's median sample interval (a stream logged at 10 Hz is not one long gap on a 100 Hz grid).
  Grid points inside a gap are marked invalid, the next valid point starts a new segment and the estimator is
  restarted there: nothing is integrated across a gap;
- the flight segments (segments.py) are cut from the reader's ``FlightLog``; with ``segments="airborne"`` the grid
  points outside the armed and airborne segments (and, for a command sent to the vehicle, outside the modes that
  fly it) are marked invalid as gaps are, so the estimate, the figures and the suggestions see the flight only.
  ``segments="all"`` keeps every point, as before segments existed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from funnelpilot.replay.segments import SEGMENT_CHOICES, FlightLog, FlightSegment, flight_segments, segment_mask
from funnelpilot.vehicle.kinematics import euler_to_body_rates, wrap_pi

AXES = ("roll", "pitch", "yaw")
INPUT_KINDS = ("rate_setpoint", "torque", "none")
#: A gap is longer than this many sample periods (the larger of the grid's and the stream's median).
GAP_PERIODS = 5.0
#: A clock jumping back by more than this [s] is a restart of the logger or the autopilot.
REBOOT_S = 1.0
#: The shortest record worth estimating over [grid periods].
MIN_SAMPLES = 10


class ReplayError(Exception):
    """A log that cannot be replayed; the message says why (the CLI prints it and exits with status 2)."""


@dataclass
class Stream:
    """One 3-vector signal as logged: ``t_s`` (N,) [s], ``values`` (N, 3) in SI units.

    ``signal`` names the message and fields used (e.g. "ATTITUDE.roll/pitch/yaw"); ``angles`` means Euler angles
    [rad] (unwrapped before interpolating); ``hold`` means a command, resampled with a zero-order hold;
    ``flown_in`` names the modes in which the vehicle flies this command (a setpoint sent to it: its offboard
    modes), None for the autopilot's own setpoints, flown in every mode.
    """

    signal: str
    t_s: np.ndarray
    values: np.ndarray
    angles: bool = False
    hold: bool = False
    flown_in: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        self.t_s = np.asarray(self.t_s, dtype=float).reshape(-1)
        self.values = np.asarray(self.values, dtype=float).reshape(-1, 3)
        if self.values.shape[0] != self.t_s.shape[0]:
            raise ValueError(f"{self.signal}: {self.t_s.shape[0]} times but {self.values.shape[0]} samples")


@dataclass
class Series:
    """One scalar signal as logged: ``t_s`` (N,) [s], ``values`` (N,) in the unit its name says."""

    signal: str
    t_s: np.ndarray
    values: np.ndarray

    def __post_init__(self) -> None:
        self.t_s = np.asarray(self.t_s, dtype=float).reshape(-1)
        self.values = np.asarray(self.values, dtype=float).reshape(-1)
        if self.values.shape[0] != self.t_s.shape[0]:
            raise ValueError(f"{self.signal}: {self.t_s.shape[0]} times but {self.values.shape[0]} samples")


@dataclass
class VehicleSignals:
    """What a log holds about the vehicle beyond its attitude (identify.py reads it).

    ``thrust``: the collective thrust or throttle command, normalized 0..1; ``climb_rate``: vertical speed, up
    [m/s]; ``hover_estimate``: the autopilot's own running hover-thrust estimate (PX4 hover_thrust_estimate,
    ArduPilot CTUN.ThH), normalized; ``params``: the parameters the log holds (name -> value, the autopilot's
    units); ``autopilot``: "px4", "ardupilot" or "" when unknown; ``vehicle``: what the log says it is.
    """

    thrust: Series | None = None
    climb_rate: Series | None = None
    hover_estimate: Series | None = None
    params: dict[str, float] = field(default_factory=dict)
    autopilot: str = ""
    vehicle: str = ""


@dataclass
class RawLog:
    """What a reader found in one log, before resampling.

    ``inputs`` holds the usable commanded inputs by kind ("rate_setpoint": body rates [rad/s], "torque":
    normalized torque [-1, 1]) in the order the reader prefers them; ``no_input_reason`` says why there is none.
    ``skipped_bytes`` counts the bytes of the file that were not part of a decoded message (how, per format, is in
    the reader's note); ``messages`` the messages decoded. ``body_rates`` None: the log has none, the attitude is
    differentiated (``rates_from_attitude``). ``flight``: the armed / in-air / mode changes (segments.py), None
    when the log says nothing about them. ``missing``: one sentence per signal the log lacks, naming what was
    looked for.
    """

    path: str
    format: str
    attitude: Stream
    body_rates: Stream | None
    inputs: dict[str, Stream] = field(default_factory=dict)
    reference: Stream | None = None
    skipped_bytes: int = 0
    messages: int = 0
    notes: list[str] = field(default_factory=list)
    no_input_reason: str = "the log has no commanded input"
    flight: FlightLog | None = None
    vehicle: VehicleSignals = field(default_factory=VehicleSignals)
    missing: list[str] = field(default_factory=list)


@dataclass
class LogRecord:
    """One log on a uniform grid: every array is time-first, (T,) or (T, 3), SI units and radians.

    ``input`` is the commanded input of kind ``input_kind`` ("rate_setpoint": body-rate setpoint [rad/s],
    "torque": normalized torque, "none": None); ``valid`` is False inside gaps; ``segment_start`` is True where
    the estimator (re)starts; ``gaps`` are the (start, end) log times [s] of each gap; ``reference_euler_rad`` a
    desired attitude from the log, if it has one.
    """

    path: str
    format: str
    t_s: np.ndarray
    euler_rad: np.ndarray
    body_rates_rad_s: np.ndarray
    input_kind: str
    input: np.ndarray | None
    input_signal: str
    skipped_bytes: int
    messages: int
    notes: list[str]
    rate_hz: float
    valid: np.ndarray
    segment_start: np.ndarray
    gaps: list[tuple[float, float]]
    attitude_signal: str = ""
    rates_signal: str = ""
    reference_euler_rad: np.ndarray | None = None
    reference_signal: str | None = None
    stream_rates_hz: dict[str, float] = field(default_factory=dict)
    #: the flight segments over the grid's span, whether each is used, and the ``--segments`` choice
    segments: list[FlightSegment] = field(default_factory=list)
    segment_used: list[bool] = field(default_factory=list)
    segments_choice: str = "all"
    #: the attitude as logged (cleaned, at the log's own rate): the noise floor is read from it
    attitude_stream: Stream | None = None
    #: the rate setpoint [rad/s] (T, 3) on the grid when the log has one (whatever the input used), and its signal
    rate_setpoint: np.ndarray | None = None
    rate_setpoint_signal: str | None = None
    #: the rate setpoint is a command sent to the vehicle (flown only in its offboard modes), not its own target
    rate_setpoint_sent: bool = False
    vehicle: VehicleSignals = field(default_factory=VehicleSignals)
    missing: list[str] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        """Length of the grid [s]."""
        return float(self.t_s[-1] - self.t_s[0]) if self.t_s.size else 0.0

    @property
    def samples(self) -> int:
        """Grid points outside gaps."""
        return int(np.count_nonzero(self.valid))


def clean(stream: Stream) -> tuple[Stream, list[str]]:
    """Drop non-finite samples, keep the longest run between clock restarts, sort, drop duplicate timestamps."""
    t, v = stream.t_s, stream.values
    notes: list[str] = []
    ok = np.isfinite(t) & np.isfinite(v).all(axis=1)
    if not ok.all():
        notes.append(f"{stream.signal}: {int((~ok).sum())} samples with non-finite values dropped")
        t, v = t[ok], v[ok]
    back = np.flatnonzero(np.diff(t) < -REBOOT_S)
    if back.size:
        bounds = np.concatenate(([0], back + 1, [t.size]))
        lengths = np.diff(bounds)
        j = int(np.argmax(lengths))
        notes.append(
            f"{stream.signal}: the clock went back {back.size} time(s) (a reboot?); kept the longest run, "
            f"{lengths[j]} of {t.size} samples"
        )
        t, v = t[bounds[j] : bounds[j + 1]], v[bounds[j] : bounds[j + 1]]
    unordered = int(np.count_nonzero(np.diff(t) < 0))
    if unordered:
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
    keep = np.concatenate(([True], np.diff(t) > 0)) if t.size else np.zeros(0, dtype=bool)
    duplicates = int(np.count_nonzero(~keep))
    if duplicates or unordered:
        notes.append(f"{stream.signal}: {duplicates} duplicate timestamps dropped, {unordered} samples out of order")
        t, v = t[keep], v[keep]
    return dataclasses.replace(stream, t_s=t, values=v), notes


def median_period(t_s: np.ndarray) -> float:
    """Median interval between samples [s] (inf for fewer than two)."""
    return float(np.median(np.diff(t_s))) if t_s.size > 1 else float("inf")


def stream_gaps(t_s: np.ndarray, rate_hz: float) -> list[tuple[float, float]]:
    """Intervals (start, end) [s] between samples longer than GAP_PERIODS x max(grid period, median interval)."""
    if t_s.size < 2:
        return []
    limit = GAP_PERIODS * max(1.0 / rate_hz, median_period(t_s))
    d = np.diff(t_s)
    return [(float(t_s[i]), float(t_s[i + 1])) for i in np.flatnonzero(d > limit)]


def merge_intervals(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Union of intervals, sorted and merged where they overlap."""
    out: list[tuple[float, float]] = []
    for a, b in sorted(intervals):
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out


def interpolate(stream: Stream, grid_s: np.ndarray) -> np.ndarray:
    """``stream`` on ``grid_s`` (T, 3): linear (angles unwrapped, then wrapped), or a zero-order hold for commands.

    Outside the stream's span the first or last value is held.
    """
    t, v = stream.t_s, stream.values
    if stream.hold:
        idx = np.clip(np.searchsorted(t, grid_s, side="right") - 1, 0, t.size - 1)
        return v[idx]
    if stream.angles:
        v = np.unwrap(v, axis=0)
    out = np.empty((grid_s.size, 3))
    for i in range(3):
        out[:, i] = np.interp(grid_s, t, v[:, i])
    return wrap_pi(out) if stream.angles else out


def choose_input(raw: RawLog, wanted: str = "auto") -> tuple[str, Stream | None, str]:
    """The input to use: ``(kind, stream, signal description)``; ``wanted`` "auto" takes the reader's first choice.

    Raises ReplayError when a kind is asked for that the log does not have.
    """
    if wanted == "auto":
        for kind, stream in raw.inputs.items():
            return kind, stream, stream.signal
        return "none", None, f"none ({raw.no_input_reason})"
    if wanted == "none":
        return "none", None, "none (left out on request)"
    if wanted not in raw.inputs:
        have = ", ".join(raw.inputs) or "none"
        raise ReplayError(f"{raw.path}: no {wanted} input in this log (it has: {have}; {raw.no_input_reason})")
    return wanted, raw.inputs[wanted], raw.inputs[wanted].signal


def rates_from_attitude(attitude: Stream) -> Stream:
    """Body rates [rad/s] from a (cleaned) attitude stream: the Euler angles unwrapped and differentiated
    (central differences on the log's own times), then omega = Gamma^-1(Theta) Theta_dot. Nothing faster than half
    the attitude's own rate can show in them."""
    t = attitude.t_s
    euler = np.unwrap(attitude.values, axis=0)
    euler_rates = np.gradient(euler, t, axis=0) if t.size > 1 else np.zeros_like(euler)
    body = euler_to_body_rates(attitude.values.T, euler_rates.T).T
    return Stream(f"d/dt {attitude.signal} (attitude differentiated)", t, body)


#: The modes in which a rate setpoint sent to the vehicle over MAVLink is flown (its offboard modes).
OFFBOARD_MODES = ("OFFBOARD", "GUIDED", "GUIDED_NOGPS")


def choose_segments(
    raw: RawLog, grid: np.ndarray, rate_hz: float, input_stream: Stream | None, choice: str
) -> tuple[list[FlightSegment], list[bool], list[str]]:
    """The flight segments over the grid, whether each is used for ``choice`` ("airborne": armed and airborne,
    and in a mode that flies the input when it is a command sent to the vehicle; "all": every one), and notes."""
    if choice not in SEGMENT_CHOICES:
        raise ReplayError(f"--segments must be one of {', '.join(SEGMENT_CHOICES)}, got {choice!r}")
    segments = flight_segments(raw.flight, float(grid[0]), float(grid[-1]))
    notes = list(raw.flight.notes) if raw.flight is not None else []
    if choice == "all":
        return segments, [True] * len(segments), notes
    keep = [s.airborne for s in segments]
    flown_in = None if input_stream is None else input_stream.flown_in
    if flown_in is not None:
        flying = [k and (s.mode in flown_in or s.mode == "unknown") for s, k in zip(segments, keep)]
        if any(flying) and flying != keep:
            notes.append(
                f"the input {input_stream.signal} is a command sent to the vehicle, flown only in "
                f"{'/'.join(flown_in)}: the airborne segments in other modes are left out"
            )
            keep = flying
    enough = [k and s.duration_s * rate_hz >= MIN_SAMPLES for s, k in zip(segments, keep)]
    if not any(enough):
        notes.append(
            "no armed and airborne segment of at least "
            f"{MIN_SAMPLES} samples in the log: the whole log is replayed (as --segments all)"
        )
        return segments, [True] * len(segments), notes
    return segments, enough, notes


def resample(raw: RawLog, rate_hz: float = 100.0, input_kind: str = "auto", segments: str = "airborne") -> LogRecord:
    """Clean the streams of ``raw``, put them on one grid at ``rate_hz`` [Hz], mark the gaps and, with ``segments``
    "airborne", the points outside the flight (module docstring)."""
    if not (rate_hz > 0 and np.isfinite(rate_hz)):
        raise ReplayError(f"--rate must be a positive number of Hz, got {rate_hz!r}")
    kind, input_stream, input_signal = choose_input(raw, input_kind)
    notes = list(raw.notes)
    named = {"attitude": raw.attitude}
    if raw.body_rates is not None:
        named["body rates"] = raw.body_rates
    if input_stream is not None:
        named["input"] = input_stream
    used: dict[str, Stream] = {}
    for name, stream in named.items():
        cleaned, more = clean(stream)
        notes += more
        if cleaned.t_s.size < 2:
            raise ReplayError(
                f"{raw.path}: only {cleaned.t_s.size} usable {name} sample(s) ({stream.signal}) - truncated, or not "
                "a flight log"
            )
        used[name] = cleaned
    if raw.body_rates is None:
        used["body rates"] = rates_from_attitude(used["attitude"])
        hz = 1.0 / median_period(used["attitude"].t_s)
        notes.append(
            f"body rates: the attitude differentiated ({used['body rates'].signal}), limited by the attitude's "
            f"{hz:.1f} Hz: nothing above {hz / 2:.1f} Hz shows in them"
        )
    reference = None
    if raw.reference is not None:
        reference, more = clean(raw.reference)
        notes += more
        if reference.t_s.size < 2:
            reference = None
    setpoint = raw.inputs.get("rate_setpoint")
    if setpoint is not None:
        setpoint = used["input"] if setpoint is input_stream else clean(setpoint)[0]
        setpoint = setpoint if setpoint.t_s.size >= 2 else None
    t0 = max(s.t_s[0] for s in used.values())
    t1 = min(s.t_s[-1] for s in used.values())
    first = min(s.t_s[0] for s in used.values())
    if t1 - t0 < MIN_SAMPLES / rate_hz:
        raise ReplayError(
            f"{raw.path}: the attitude, body rates and input overlap for {1e3 * max(t1 - t0, 0.0):.1f} ms only "
            f"(at least {1e3 * MIN_SAMPLES / rate_hz:.1f} ms needed)"
        )
    if t0 - first > 0.5 / rate_hz:
        late = max(used, key=lambda n: used[n].t_s[0])
        notes.append(f"the grid starts at the first {late} sample, {t0 - first:.3f} s after the first log sample")
    n = int(np.floor((t1 - t0) * rate_hz + 1e-9)) + 1
    grid = t0 + np.arange(n) / rate_hz
    rates_hz = {name: 1.0 / median_period(s.t_s) for name, s in used.items()}
    slow = [f"{name} {hz:.1f} Hz" for name, hz in rates_hz.items() if hz < 0.9 * rate_hz]
    if slow:
        notes.append(
            f"logged below the {rate_hz:g} Hz grid ({', '.join(slow)}): interpolated, and nothing faster than "
            "the log's own rate can show in the estimate"
        )
    gaps = merge_intervals([g for s in used.values() for g in stream_gaps(s.t_s, rate_hz)])
    valid = np.ones(n, dtype=bool)
    for a, b in gaps:
        valid[(grid > a) & (grid < b)] = False
    flight, keep, flight_notes = choose_segments(raw, grid, rate_hz, input_stream, segments)
    notes += flight_notes
    if not all(keep):
        valid &= segment_mask(grid, flight, keep)
        used_s = sum(s.duration_s for s, k in zip(flight, keep) if k)
        notes.append(
            f"{sum(keep)} of {len(flight)} flight segment(s) used ({used_s:.1f} of {grid[-1] - grid[0]:.1f} s; "
            "--segments all replays everything); the estimator restarts where one starts after an unused one"
        )
    segment_start = valid & ~np.concatenate(([False], valid[:-1]))
    if gaps:
        notes.append(
            f"{len(gaps)} gap(s) in the log, {sum(b - a for a, b in gaps):.2f} s in all; the estimator restarts "
            "after each"
        )
    ref = None
    if reference is not None:
        ref = interpolate(reference, grid)
        if reference.t_s[0] > t0 + 1.0 or reference.t_s[-1] < t1 - 1.0:
            notes.append(f"{reference.signal} covers only {reference.t_s[0]:.1f}..{reference.t_s[-1]:.1f} s")
    return LogRecord(
        path=raw.path,
        format=raw.format,
        t_s=grid,
        euler_rad=interpolate(used["attitude"], grid),
        body_rates_rad_s=interpolate(used["body rates"], grid),
        input_kind=kind,
        input=None if input_stream is None else interpolate(used["input"], grid),
        input_signal=input_signal,
        skipped_bytes=int(raw.skipped_bytes),
        messages=int(raw.messages),
        notes=notes,
        rate_hz=float(rate_hz),
        valid=valid,
        segment_start=segment_start,
        gaps=gaps,
        attitude_signal=raw.attitude.signal,
        rates_signal=used["body rates"].signal,
        reference_euler_rad=ref,
        reference_signal=None if ref is None else reference.signal,
        stream_rates_hz=rates_hz,
        segments=flight,
        segment_used=keep,
        segments_choice=segments,
        attitude_stream=used["attitude"],
        rate_setpoint=None if setpoint is None else interpolate(setpoint, grid),
        rate_setpoint_signal=None if setpoint is None else setpoint.signal,
        rate_setpoint_sent=setpoint is not None and setpoint.flown_in is not None,
        vehicle=raw.vehicle,
        missing=list(raw.missing) + flight_missing(raw),
    )


def flight_missing(raw: RawLog) -> list[str]:
    """The flight-state channels the log lacks, one sentence each."""
    if raw.flight is None:
        return ["flight states: no arming, landed or mode messages in the log; taken as armed and airborne throughout"]
    return list(raw.flight.missing)
