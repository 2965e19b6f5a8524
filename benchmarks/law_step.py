"""One control step of the law (USDE + funnel + law, three axes) against decoding one MAVLink ATTITUDE message
with pymavlink, in the same process. Prints the ratio (target: at most 4)."""

from __future__ import annotations

import timeit

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from funnelpilot.config import load_config
from funnelpilot.scenario import ReferenceSignal, build_law, initial_state


def main() -> None:
    cfg = load_config("paper")
    law = build_law(cfg)
    ref = ReferenceSignal(cfg["scenario"]["reference_deg"])
    state = initial_state(cfg)
    r = ref(0.0)
    law.reset(0.0, state, r)
    clock = iter(np.arange(1, 10_000_000) * 1e-3)

    def law_step() -> None:
        law.step(next(clock), state, r)

    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = sender.attitude_encode(1234, 0.1, -0.2, 0.3, 0.01, 0.02, -0.03).pack(sender)
    receiver = mavlink.MAVLink(None)

    def decode() -> None:
        receiver.parse_char(frame)

    n = 20_000
    for _ in range(3):  # warm up, then take the best of 5 for both
        law_step(), decode()
    t_law = min(timeit.repeat(law_step, number=n, repeat=5)) / n
    t_dec = min(timeit.repeat(decode, number=n, repeat=5)) / n
    print(f"law step (3 axes):        {t_law * 1e6:8.2f} us")
    print(f"pymavlink ATTITUDE decode: {t_dec * 1e6:8.2f} us")
    print(f"ratio law/decode:          {t_law / t_dec:8.2f}  (target <= 4)")


if __name__ == "__main__":
    main()
