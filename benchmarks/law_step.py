"""One control step of the law (USDE + funnel + law, three axes) against decoding one MAVLink ATTITUDE message
with pymavlink, in the same process. Target: the law costs at most 4x the decode.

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

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from funnelpilot.config import load_config
from funnelpilot.scenario import ReferenceSignal, build_law, initial_state

N = 20_000


def time_law() -> float:
    cfg = load_config("paper")
    law = build_law(cfg)
    ref = ReferenceSignal(cfg["scenario"]["reference_deg"])
    state = initial_state(cfg)
    r = ref(0.0)
    law.reset(0.0, state, r)
    clock = iter(np.arange(1, 10_000_000) * 1e-3)
    return min(timeit.repeat(lambda: law.step(next(clock), state, r), number=N, repeat=5)) / N


def frame() -> bytes:
    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return bytes(sender.attitude_encode(1234, 0.1, -0.2, 0.3, 0.01, 0.02, -0.03).pack(sender))


def time_recv_match(tmp: Path) -> float:
    path = tmp / "attitude.tlog"
    f = frame()
    path.write_bytes(b"".join(struct.pack(">Q", i * 1000) + f for i in range(N)))
    best = float("inf")
    for _ in range(5):
        conn = mavutil.mavlink_connection(str(path))
        t0 = time.perf_counter()
        n = 0
        while conn.recv_match(type="ATTITUDE") is not None:
            n += 1
        best = min(best, (time.perf_counter() - t0) / n)
        conn.close()
    return best


def time_parse_char() -> float:
    f = frame()
    rx = mavlink.MAVLink(None)
    return min(timeit.repeat(lambda: rx.parse_char(f), number=N, repeat=5)) / N


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        t_recv = time_recv_match(Path(tmp))
    t_parse = time_parse_char()
    t_law = time_law()
    print(f"law step (3 axes):                     {t_law * 1e6:7.2f} us")
    print(
        f"pymavlink recv_match ATTITUDE:         {t_recv * 1e6:7.2f} us   ratio law/decode {t_law / t_recv:5.2f} "
        "(target <= 4)"
    )
    print(f"pymavlink parse_char (bare parser):    {t_parse * 1e6:7.2f} us   ratio {t_law / t_parse:5.2f}")


if __name__ == "__main__":
    main()
