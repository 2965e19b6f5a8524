"""Link faults of the mock autopilot: link delay and jitter, reordering, duplicates, an outage, a reboot. Pure.

(Loss and the age of the reported attitude are ``MockVehicle``'s: ``loss_ratio``, ``latency_s``.)
``LinkFaults`` decides, for each outgoing datagram, when and how many times it leaves, and holds
the outage and reboot windows. Times: ``now_s`` is the shell's clock [s] (wall time) for the delays, ``t_s``
the sim time [s] for the outage and reboot windows. Every draw comes from generators seeded with ``seed``, so a run
is reproducible for the same sequence of calls. No sockets here.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Extra delay of a reordered datagram [s]: several 250 Hz ATTITUDE periods, so newer ones overtake it.
REORDER_DELAY_S = 0.02
#: Delay of the second copy of a duplicated datagram [s] (0: right after the first).
DUPLICATE_DELAY_S = 0.0
#: Default silence of a rebooting autopilot before its first HEARTBEAT [s].
REBOOT_BOOT_S = 1.5


@dataclass(frozen=True)
class FaultSettings:
    """The ``mock:`` link-fault keys; ratios are probabilities [-], times [s]; None = fault off."""

    link_delay_s: float = 0.0  #: constant link delay of every outgoing datagram [s, wall]
    jitter_s: float = 0.0  #: extra uniform delay in [0, jitter_s] per outgoing datagram [s, wall]
    reorder_ratio: float = 0.0  #: probability that an outgoing datagram is held back REORDER_DELAY_S
    duplicate_ratio: float = 0.0  #: probability that an outgoing datagram is sent twice
    outage_start_s: float | None = None  #: sim time the telemetry stops [s]
    outage_duration_s: float = 0.0  #: how long nothing is sent or received [s, sim]
    reboot_at_s: float | None = None  #: sim time the autopilot reboots [s]
    reboot_boot_s: float = REBOOT_BOOT_S  #: silence after the reboot, before the first HEARTBEAT [s, sim]
    seed: int = 0

    @property
    def delays(self) -> bool:
        """True when outgoing datagrams may be held back (latency, jitter, reordering, duplicates)."""
        return self.link_delay_s > 0.0 or self.jitter_s > 0.0 or self.reorder_ratio > 0.0 or self.duplicate_ratio > 0.0


@dataclass
class FaultCounts:
    """What the faults did (the exit summary shows them)."""

    delayed: int = 0
    reordered: int = 0
    duplicated: int = 0
    silenced: int = 0  #: datagrams not sent or not read during the outage or the reboot


class LinkFaults:
    """Seeded fault decisions and the queue of held-back datagrams (``release`` hands out the due ones)."""

    def __init__(self, settings: FaultSettings) -> None:
        self.settings = settings
        self._rngs: tuple[np.random.Generator, ...] | None = None  #: (delay, reorder, duplicate), lazily
        self._queue: list[tuple[float, int, Any, Any]] = []  #: (release time, order, data, destination)
        self._order = itertools.count()
        self.counts = FaultCounts()

    def _rng(self, index: int) -> np.random.Generator:
        """The seeded generator of the jitter (0), reordering (1) or duplicates (2), each its own stream of
        ``seed``. Made at the first draw: a run without these faults does not import numpy.random (6-8 ms of
        start-up)."""
        if self._rngs is None:
            seqs = np.random.SeedSequence([int(self.settings.seed), 0xFA17]).spawn(3)
            self._rngs = tuple(np.random.default_rng(seq) for seq in seqs)
        return self._rngs[index]

    # ------------------------------------------------------------------ windows on sim time

    def in_outage(self, t_s: float) -> bool:
        """True while the telemetry outage lasts (sim time [s])."""
        s = self.settings
        return s.outage_start_s is not None and s.outage_start_s <= t_s < s.outage_start_s + s.outage_duration_s

    def reboot_due(self, t_s: float, rebooted: bool) -> bool:
        """True at the first step at or after ``reboot_at_s`` (once: ``rebooted`` says it happened)."""
        at = self.settings.reboot_at_s
        return at is not None and not rebooted and t_s >= at - 1e-9

    # ------------------------------------------------------------------ decisions

    def schedule(self, data: Any, dest: Any, now_s: float) -> list[tuple[float, Any, Any]]:
        """The (release time [s], data, dest) of one outgoing datagram: latency + jitter, maybe held back further
        (reordering), maybe twice (duplicate). Releases not later than ``now_s`` may go out at once."""
        s = self.settings
        delay = s.link_delay_s
        if s.jitter_s > 0.0:
            delay += float(self._rng(0).random()) * s.jitter_s
        if s.reorder_ratio > 0.0 and self._rng(1).random() < s.reorder_ratio:
            delay += REORDER_DELAY_S
            self.counts.reordered += 1
        out = [(now_s + delay, data, dest)]
        if s.duplicate_ratio > 0.0 and self._rng(2).random() < s.duplicate_ratio:
            out.append((now_s + delay + DUPLICATE_DELAY_S, data, dest))
            self.counts.duplicated += 1
        if delay > 0.0:
            self.counts.delayed += 1
        return out

    # ------------------------------------------------------------------ the queue

    def hold(self, release_s: float, data: Any, dest: Any) -> None:
        heapq.heappush(self._queue, (release_s, next(self._order), data, dest))

    def release(self, now_s: float) -> list[tuple[Any, Any]]:
        """The held datagrams due at ``now_s`` [s], oldest release first, as (data, dest)."""
        q, out = self._queue, []
        while q and q[0][0] <= now_s:
            _, _, data, dest = heapq.heappop(q)
            out.append((data, dest))
        return out

    def next_release_s(self) -> float:
        """When the next held datagram is due [s] (inf: none held)."""
        return self._queue[0][0] if self._queue else math.inf

    def summary(self) -> str:
        c = self.counts
        return f"delayed={c.delayed} reordered={c.reordered} duplicated={c.duplicated} silenced={c.silenced}"
