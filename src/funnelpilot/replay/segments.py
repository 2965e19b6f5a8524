"""Flight segments: where a log's vehicle was armed and airborne, and in which mode (pure, numpy only).

A reader returns a ``FlightLog``: per channel (armed, in the air, mode) the times [s, the log's clock] at which the
value changed, as the log's own messages said it (ULog ``vehicle_status`` / ``vehicle_land_detected``, DataFlash
``ARM`` / ``EV`` / ``MODE`` / ``STAT`` / ``CTUN``, tlog ``HEARTBEAT`` / ``EXTENDED_SYS_STATE``). ``flight_segments``
cuts the log's span into ``FlightSegment`` pieces of constant state: a new segment starts wherever one channel
changes. Before a channel's first message its first value holds; a channel the log does not have at all is
"unknown": armed is then taken as True for the whole log and in the air as armed (the reader's note says so).

A segment is *used* (its samples enter the estimate, the figures and the suggestions) when it is armed and
airborne; ``--segments all`` uses every segment, as the replay did before segments existed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: What ``--segments`` accepts.
SEGMENT_CHOICES = ("airborne", "all")


@dataclass
class FlightLog:
    """A log's flight states as change events ``(t_s, value)``, sorted by time; ``sources`` names the messages read
    per channel ("armed", "airborne", "mode"), ``missing`` one sentence per channel the log lacks (naming what was
    looked for and what is assumed), ``notes`` anything else worth saying."""

    armed: list[tuple[float, bool]] = field(default_factory=list)
    airborne: list[tuple[float, bool]] = field(default_factory=list)
    modes: list[tuple[float, str]] = field(default_factory=list)
    sources: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class FlightSegment:
    """One piece of the log of constant state: ``start_s``..``end_s`` [s, log clock], the mode's name, armed and
    airborne (armed and in the air)."""

    start_s: float
    end_s: float
    mode: str
    armed: bool
    airborne: bool

    @property
    def duration_s(self) -> float:
        """Length [s]."""
        return self.end_s - self.start_s


def changes(t_s: np.ndarray, values) -> list[tuple[float, object]]:
    """The change events of a sampled signal: its first sample and every sample whose value differs from the
    previous one, as ``(t_s, value)`` (values compared as given: bools, ints or strings)."""
    out: list[tuple[float, object]] = []
    order = np.argsort(np.asarray(t_s, dtype=float), kind="stable")
    for i in order:
        v = values[i]
        if not out or v != out[-1][1]:
            out.append((float(t_s[i]), v))
    return out


def _value_at(events: list[tuple[float, object]], t: float, default):
    """The value of a channel at time ``t``: its last event at or before ``t``, its first value before that."""
    if not events:
        return default
    value = events[0][1]
    for te, v in events:
        if te > t:
            break
        value = v
    return value


def flight_segments(flight: FlightLog | None, t0_s: float, t1_s: float) -> list[FlightSegment]:
    """The segments of constant (mode, armed, airborne) covering [t0_s, t1_s] (module docstring)."""
    flight = flight or FlightLog()
    times = sorted(
        {t for events in (flight.armed, flight.airborne, flight.modes) for t, _ in events if t0_s < t < t1_s}
    )
    bounds = [t0_s, *times, t1_s]
    out: list[FlightSegment] = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        armed = bool(_value_at(flight.armed, a, True))
        in_air = bool(_value_at(flight.airborne, a, armed))
        mode = str(_value_at(flight.modes, a, "unknown"))
        seg = FlightSegment(float(a), float(b), mode, armed, armed and in_air)
        if out and (out[-1].mode, out[-1].armed, out[-1].airborne) == (mode, seg.armed, seg.airborne):
            out[-1] = FlightSegment(out[-1].start_s, float(b), mode, seg.armed, seg.airborne)
        else:
            out.append(seg)
    return out


def segment_mask(grid_s: np.ndarray, segments: list[FlightSegment], keep: list[bool]) -> np.ndarray:
    """True at the grid points [s] that lie in a segment whose ``keep`` is True (a point on a boundary belongs to
    the segment that starts there; the last segment includes its end)."""
    mask = np.zeros(grid_s.size, dtype=bool)
    for i, (seg, k) in enumerate(zip(segments, keep)):
        if not k:
            continue
        last = i == len(segments) - 1
        mask |= (grid_s >= seg.start_s) & ((grid_s <= seg.end_s) if last else (grid_s < seg.end_s))
    return mask
