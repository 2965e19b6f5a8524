"""The ATTITUDE stream-rate watch of the offboard client, on the autopilot's clock.

Pure: the autopilot time [s] and the count of ATTITUDE received so far go in, a verdict comes out; the client
sends, warns and stops on it. A stream that drops (MAVProxy's ``--streamrate``, ArduPilot's ``SR*_EXTRA1``, a
link that saturates) starves the law of samples long before telemetry goes stale.
"""

from __future__ import annotations

import math

#: A window of this much autopilot time [s]; the rate is low below this fraction of the requested rate.
RATE_WINDOW_S = 1.0
RATE_LOW_FRACTION = 0.5
#: Low-rate windows in a row before SET_MESSAGE_INTERVAL is re-sent, and before the flight stops (``stream-rate``).
RATE_LOW_RESEND_WINDOWS = 2
RATE_LOW_STOP_WINDOWS = 5
#: A window longer than this many ``RATE_WINDOW_S`` is a jump of the autopilot's clock and is not judged.
RATE_JUMP_WINDOWS = 3

RESEND = "resend"
STOP = "stop"


class StreamRateWatch:
    """Judge the stream once per ``RATE_WINDOW_S`` of autopilot time against ``requested_hz`` [Hz].

    ``update`` returns ``RESEND`` at the ``RATE_LOW_RESEND_WINDOWS``-th low window in a row, ``STOP`` from the
    ``RATE_LOW_STOP_WINDOWS``-th on, else None; a window at a good rate clears the count, and a window longer than
    ``RATE_JUMP_WINDOWS`` windows (the clock jumped) is not judged. ``rate_hz`` is the last window's rate and
    ``low_windows`` the low windows in a row."""

    def __init__(self, requested_hz: float) -> None:
        self.requested_hz = float(requested_hz)
        self.reset()

    def reset(self) -> None:
        """Forget the windows (after the autopilot's clock restarted)."""
        self._window: tuple[float, int] | None = None  #: (autopilot time [s], count) at the window's start
        self.low_windows = 0
        self.rate_hz = math.nan

    def update(self, t_s: float, count: int) -> str | None:
        """The verdict at autopilot time ``t_s`` [s] with ``count`` ATTITUDE received in all."""
        if self._window is None:
            self._window = (t_s, count)
            return None
        t_start, n_start = self._window
        if t_s - t_start < RATE_WINDOW_S:
            return None
        self._window = (t_s, count)
        if t_s - t_start > RATE_JUMP_WINDOWS * RATE_WINDOW_S:  # a time jump, not a slow stream: judge the next one
            return None
        self.rate_hz = (count - n_start) / (t_s - t_start)
        if self.rate_hz >= RATE_LOW_FRACTION * self.requested_hz:
            self.low_windows = 0
            return None
        self.low_windows += 1
        if self.low_windows == RATE_LOW_RESEND_WINDOWS:
            return RESEND
        if self.low_windows >= RATE_LOW_STOP_WINDOWS:
            return STOP
        return None
