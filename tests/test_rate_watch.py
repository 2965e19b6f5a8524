"""The client's ATTITUDE stream-rate watch (``mavlink/rate_watch.py``), fed autopilot times and counts."""

from __future__ import annotations

import math

from funnelpilot.mavlink.rate_watch import (
    RATE_LOW_RESEND_WINDOWS,
    RATE_LOW_STOP_WINDOWS,
    RESEND,
    STOP,
    StreamRateWatch,
)


def _feed(watch: StreamRateWatch, rate_hz: float, seconds: float, t0: float = 0.0, n0: int = 0):
    """ATTITUDE at ``rate_hz`` for ``seconds`` from (t0, n0): the verdicts (t, verdict) and the last (t, n)."""
    verdicts, n, t = [], n0, t0
    step = 1.0 / rate_hz
    for _ in range(int(round(seconds * rate_hz))):
        t += step
        n += 1
        v = watch.update(t, n)
        if v is not None:
            verdicts.append((round(t, 6), v))
    return verdicts, t, n


def test_a_steady_stream_is_never_judged_low():
    watch = StreamRateWatch(250.0)
    verdicts, _, _ = _feed(watch, 250.0, 20.0)
    assert verdicts == [] and watch.low_windows == 0
    assert math.isclose(watch.rate_hz, 250.0, rel_tol=1e-3)


def test_a_dropped_stream_is_resent_then_stopped():
    watch = StreamRateWatch(250.0)
    _, t, n = _feed(watch, 250.0, 3.0)
    verdicts, _, _ = _feed(watch, 100.0, 10.0, t, n)  # below half the request
    kinds = [v for _, v in verdicts]
    assert kinds[0] == RESEND and kinds[1:] and set(kinds[1:]) == {STOP}
    assert watch.low_windows >= RATE_LOW_STOP_WINDOWS
    assert kinds.count(RESEND) == 1  # once, at the RATE_LOW_RESEND_WINDOWS-th low window
    assert math.isclose(watch.rate_hz, 100.0, rel_tol=0.02)
    # the resend comes RATE_LOW_RESEND_WINDOWS windows after the drop, the stop RATE_LOW_STOP_WINDOWS windows after
    (t_resend, _), (t_stop, _) = verdicts[0], verdicts[1]
    assert RATE_LOW_RESEND_WINDOWS - 1 < t_resend - t <= RATE_LOW_RESEND_WINDOWS + 1
    assert RATE_LOW_STOP_WINDOWS - 1 < t_stop - t <= RATE_LOW_STOP_WINDOWS + 1


def test_a_recovered_stream_clears_the_count():
    watch = StreamRateWatch(250.0)
    _, t, n = _feed(watch, 250.0, 2.0)
    verdicts, t, n = _feed(watch, 100.0, 3.5, t, n)
    assert [v for _, v in verdicts] == [RESEND]
    verdicts, t, n = _feed(watch, 250.0, 3.0, t, n)
    assert verdicts == [] and watch.low_windows == 0
    verdicts, _, _ = _feed(watch, 100.0, 3.5, t, n)
    assert [v for _, v in verdicts] == [RESEND]  # counted afresh


def test_a_clock_jump_is_not_judged_and_reset_forgets():
    watch = StreamRateWatch(250.0)
    _, t, n = _feed(watch, 250.0, 2.0)
    assert watch.update(t + 10.0, n + 1) is None  # 10 s of autopilot time with one message: a jump, not a drop
    assert watch.low_windows == 0
    watch.reset()
    assert math.isnan(watch.rate_hz) and watch.low_windows == 0
    assert watch.update(0.5, 1) is None  # the restarted clock opens a new window
