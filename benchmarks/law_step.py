"""One control step of the law (USDE + funnel + law, three axes) against decoding one MAVLink ATTITUDE message
with pymavlink, in the same process. Target: the law costs at most 4x the decode.

The law is timed over a real closed-loop trajectory (the paper scenario's first 2 s, recorded with the plant
and replayed through a fresh law), so it takes the branches a flight takes: a fixed state under a narrowing
funnel would instead restart the funnel over and over. The law and the decode are timed in alternating rounds
and each keeps its best round, so that a slow spell of this shared machine does not land on one side only.

The decode baseline is what a client pays per message: ``mavutil``'s ``recv_match(type="ATTITUDE")`` on a
connection backed by a file of frames (no socket, so no system call is timed). The bare parser
(``MAVLink.parse_char`` on one frame, no message bookkeeping) is printed too, for full disclosure.
"""

from __future__ import annotations

import struct
import tempfile
import time
import timeit
from pathlib import Path

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from funnelpilot.config import load_config
from funnelpilot.scenario import build_law, build_plant, initial_state
from funnelpilot.sim import scenario_signals

N = 20_000
ROUNDS = 5  #: alternating rounds of the law and the decode; each keeps its best


def recorded_flight(seconds: float = 2.0) -> tuple[dict, list[tuple[float, object, object]]]:
    """The paper config and the (t [s], state, reference) of each control step of ``seconds`` of its scenario."""
    cfg = load_config("paper")
    dt = cfg["scenario"]["dt_s"]
    ref, dist = scenario_signals(cfg)
    plant, law, state = build_plant(cfg, dist=dist), build_law(cfg), initial_state(cfg)
    law.reset(0.0, state, ref(0.0))
    steps = []
    for k in range(int(round(seconds / dt))):
        t = k * dt
        r = ref(t)
        steps.append((t, state, r))
        state = plant.step(state, law.step(t, state, r), t, dt)
    return cfg, steps


def time_law(cfg: dict, steps: list) -> float:
    """Mean cost of one law.step over the recorded steps [s] (the reset before them is not timed)."""
    law = build_law(cfg)
    t0, state0, r0 = steps[0]
    law.reset(t0, state0, r0)
    step = law.step
    start = time.perf_counter()
    for t, state, r in steps:
        step(t, state, r)
    return (time.perf_counter() - start) / len(steps)


def frame() -> bytes:
    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return bytes(sender.attitude_encode(1234, 0.1, -0.2, 0.3, 0.01, 0.02, -0.03).pack(sender))


def tlog_of_attitudes(tmp: Path) -> Path:
    path = tmp / "attitude.tlog"
    f = frame()
    path.write_bytes(b"".join(struct.pack(">Q", i * 1000) + f for i in range(N)))
    return path


def time_recv_match(path: Path) -> float:
    """Mean cost of ``recv_match(type="ATTITUDE")`` over a file of N frames [s]."""
    conn = mavutil.mavlink_connection(str(path))
    t0 = time.perf_counter()
    n = 0
    while conn.recv_match(type="ATTITUDE") is not None:
        n += 1
    wall = time.perf_counter() - t0
    conn.close()
    return wall / n


def time_parse_char() -> float:
    f = frame()
    rx = mavlink.MAVLink(None)
    return min(timeit.repeat(lambda: rx.parse_char(f), number=N, repeat=5)) / N


def main() -> None:
    cfg, steps = recorded_flight()
    t_law = t_recv = float("inf")
    with tempfile.TemporaryDirectory() as tmp:
        path = tlog_of_attitudes(Path(tmp))
        for _ in range(ROUNDS):
            t_recv = min(t_recv, time_recv_match(path))
            t_law = min(t_law, *(time_law(cfg, steps) for _ in range(N // len(steps))))
    t_parse = time_parse_char()
    print(f"law step (3 axes, {len(steps)} steps of a closed-loop flight): {t_law * 1e6:7.2f} us")
    print(
        f"pymavlink recv_match ATTITUDE:         {t_recv * 1e6:7.2f} us   ratio law/decode {t_law / t_recv:5.2f} "
        "(target <= 4)"
    )
    print(f"pymavlink parse_char (bare parser):    {t_parse * 1e6:7.2f} us   ratio {t_law / t_parse:5.2f}")


if __name__ == "__main__":
    main()
