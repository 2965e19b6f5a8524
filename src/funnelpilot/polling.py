"""Waiting for a datagram: poll the socket for a short window, then sleep in ``select``.

Waking a process that sleeps in ``select`` costs tens of microseconds per message here; a peer that answers
within microseconds (a lockstep SITL for the client, the client for the mock autopilot) is better polled for a
while first. The client and the mock wait this way (an I/O helper of the shells: the control core never waits).
"""

from __future__ import annotations

import os
import select
import time
from collections.abc import Sequence


def poll(fds: Sequence, spin_s: float, timeout_s: float) -> float | None:
    """Poll ``fds`` for up to min(``spin_s``, ``timeout_s``) [s]. Returns None when data is ready or the timeout
    is used up, else the time [s] still to wait (all of ``timeout_s`` when ``spin_s`` is 0: no polling)."""
    if not spin_s > 0.0:
        return timeout_s
    start = time.perf_counter()
    end = start + min(spin_s, timeout_s)
    while True:
        if select.select(fds, (), (), 0.0)[0]:
            return None
        os.sched_yield()  # a third process wanting this core gets it (else two pollers on two cores starve it)
        now = time.perf_counter()
        if now >= end:
            break
    left = timeout_s - (now - start)
    return left if left > 0.0 else None
