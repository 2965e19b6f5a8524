"""The flight's records: the engaged steps' track behind ``FlightResult``, the ``.tlog`` and the CSV of the
controller's internals (``--log FILE``), and the NAMED_VALUE_FLOAT queue. Files and values only: the client sends
what ``next_named_value`` gives and writes the frames it receives to ``tlog``.
"""

from __future__ import annotations

import math
from collections import deque
from pathlib import Path

import numpy as np

from funnelpilot.mavlink.flight import (
    AXES,
    CSV_STATUS_KEYS,
    ClientError,
    FlightTrack,
    InternalsCsv,
    TlogWriter,
    log_paths,
)

#: A value (3,) a law's status lacks.
NAN3 = (math.nan, math.nan, math.nan)


class FlightRecorder:
    """One flight's records. ``capacity``: rows to reserve (the track grows past it); ``telemetry_rate_hz``: the
    NAMED_VALUE_FLOAT rate; ``log_path``: write FILE (.tlog) and FILE.csv (``flight.log_paths``), or None.
    ``ClientError`` naming the file when one cannot be written (nothing is left open)."""

    def __init__(self, capacity: int, telemetry_rate_hz: float, log_path: str | Path | None = None) -> None:
        self.track = FlightTrack(int(capacity))
        self.tlog: TlogWriter | None = None
        self.csv: InternalsCsv | None = None
        self._telemetry_period_s = 1.0 / telemetry_rate_hz
        self._telemetry_due = -math.inf
        self._named_values: deque[tuple[int, str, float]] = deque()  #: NAMED_VALUE_FLOAT to send, one a step
        if log_path is not None:
            tlog, csv_path = log_paths(log_path)
            try:
                self.tlog = TlogWriter(tlog)
                self.csv = InternalsCsv(csv_path)
            except OSError as exc:
                if self.tlog is not None:
                    self.tlog.close()
                    self.tlog = None
                raise ClientError(f"--log {log_path}: cannot write {exc.filename} ({exc.strerror})") from None

    def step(self, t_rel: float, euler, ref_euler, e, theta_b, u_applied, delta_hat, omega_sp, thrust: float) -> None:
        """One engaged step's row of the track (``FlightTrack.LAYOUT``): t since engagement [s], Theta, r, e,
        theta_b [rad], u, Delta_hat [rad/s^2], omega_sp [rad/s], thrust."""
        self.track.append(
            [t_rel, *euler, *np.asarray(ref_euler, dtype=float).tolist(), *e]
            + [*theta_b, *np.asarray(u_applied, dtype=float).tolist(), *delta_hat]
            + [*np.asarray(omega_sp, dtype=float).tolist(), float(thrust)]
        )

    def internals(self, t_rel: float, status: dict, u_applied, omega_sp, time_boot_ms: int) -> None:
        """One step's row of the CSV (when logging), from the law's ``status()``."""
        if self.csv is not None:
            row = {k: np.asarray(status.get(k, NAN3), dtype=float) for k in CSV_STATUS_KEYS}
            self.csv.write(t_rel, row, u_applied, omega_sp, time_boot_ms)

    def telemetry(self, t_s: float, e, theta_b, delta_hat) -> None:
        """Queue Delta_hat per axis [rad/s^2] and the funnel margin, min over the axes of 1 - |e|/theta_b, of the
        step at ``t_s`` [s] as NAMED_VALUE_FLOAT when they are due (a non-finite value is left out)."""
        if t_s < self._telemetry_due:
            return
        self._telemetry_due = t_s + self._telemetry_period_s
        t_ms = int(round(t_s * 1000.0))
        values = {f"dhat_{a}": float(v) for a, v in zip(AXES, delta_hat, strict=True)}
        values["fun_margin"] = float(np.min(1.0 - np.abs(np.asarray(e, dtype=float)) / np.asarray(theta_b)))
        self._named_values.extend((t_ms, name, value) for name, value in values.items() if math.isfinite(value))

    def next_named_value(self) -> tuple[int, str, float] | None:
        """The next NAMED_VALUE_FLOAT to send (time_boot_ms, name, value), or None: one a step (four at once
        took the next ATTITUDE's answer into the p99 latency)."""
        return self._named_values.popleft() if self._named_values else None

    def forget_telemetry(self) -> None:
        """Drop the queued values (stamped with an autopilot clock that restarted)."""
        self._named_values.clear()

    def flush(self) -> None:
        """Hand what was written to the OS."""
        if self.tlog is not None:
            self.tlog.flush()
        if self.csv is not None:
            self.csv.flush()

    def close(self) -> None:
        if self.tlog is not None:
            self.tlog.close()
            self.tlog = None
        if self.csv is not None:
            self.csv.close()
            self.csv = None
