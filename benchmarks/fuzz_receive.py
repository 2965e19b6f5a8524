"""Long fuzz of the offboard client's receive path (issue 5): at least 100,000 hostile datagrams over loopback UDP.

Each datagram (random bytes, truncated / oversized frames, bad CRCs, MAVLink 1 and 2 mixed, unknown message ids,
ATTITUDE with NaN / +-inf / out-of-range values, time going back, jumping and wrapping, other peers) is sent to an
engaged ``OffboardClient`` and drained by its own loop; every SET_ATTITUDE_TARGET it sends back is parsed and
checked (finite, |rate| within offboard.rate_limit_deg_s, thrust in [0, 1]). See ``funnelpilot.mavlink.fuzz``.

    .venv/bin/python benchmarks/fuzz_receive.py [N] [SEED]

Exit status 1 if any crash, non-finite or out-of-limit command was seen.
"""

from __future__ import annotations

import logging
import sys
import time

from funnelpilot.mavlink import fuzz

#: Inputs tried by default.
N_DEFAULT = 100_000


def main(argv: list[str]) -> int:
    n = int(argv[1]) if len(argv) > 1 else N_DEFAULT
    seed = int(argv[2]) if len(argv) > 2 else 0
    logging.disable(logging.WARNING)  # the client warns on its first refusals; the counts are the result here
    t0 = time.perf_counter()
    report = fuzz.run(n, seed=seed)
    wall = time.perf_counter() - t0
    print(f"fuzz_receive: seed {seed}, {wall:.1f} s wall, {n / wall:.0f} inputs/s")
    for line in report.lines():
        print(line)
    for example in report.crash_examples:
        print(f"crash: {example}")
    bad = report.crashes + report.non_finite_commands + report.out_of_limit_commands
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
