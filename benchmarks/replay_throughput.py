"""Replay throughput: for each shared log present, pymavlink's (or pyulog's) bare read of the log against the whole
replay (read + resample + USDE estimate, no plots; and with the CSV written), in the same process.

Bare reads:
- tlog: ``mavutil.mavlink_connection(path)`` and ``recv_msg()`` until the end (every message decoded, as the replay
  must: a tlog has no index);
- ULog: ``pyulog.ULog(path)`` (every topic) and, stricter, ``ULog(path, message_name_filter_list=<the replay's
  topics>)``;
- DataFlash: ``mavutil.mavlink_connection(path)`` and ``recv_msg()`` until the end and, stricter,
  ``recv_match(type=<the replay's message types>)`` (only the messages the replay uses: since issue 18 also CTUN,
  EV, ARM, MODE, STAT, PARM, MSG and the PID messages, for the flight segments and the vehicle).

Each timing is the best of ``--repeat`` runs. Prints the ratio replay / bare read; target <= 2 (against the stricter
read where there is one). Run: ``.venv/bin/python benchmarks/replay_throughput.py``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import tempfile
import time
from pathlib import Path

#: ../shared beside the clone, or $FUNNELPILOT_SHARED (a git worktree elsewhere), as the tests find it
LOGS = Path(os.environ.get("FUNNELPILOT_SHARED") or Path(__file__).resolve().parents[1].parent / "shared") / "logs"
SHARED = ("px4-sitl-takeoff-loiter-land.ulg", "arducopter-hexa-loiter.bin", "ardusub-dive.tlog")


def bare_mavlink(path: Path) -> int:
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path))
    n = 0
    while conn.recv_msg() is not None:
        n += 1
    return n


def bare_dataflash_filtered(path: Path) -> int:
    from pymavlink import mavutil

    from funnelpilot.replay.readers import DATAFLASH_FIELDS

    conn = mavutil.mavlink_connection(str(path))
    n = 0
    wanted = [t for t in DATAFLASH_FIELDS if t != "IMU"]  # IMU only for a log without RATE
    while conn.recv_match(type=wanted, strict=True) is not None:
        n += 1
    return n


def bare_ulog(path: Path) -> int:
    from pyulog import ULog

    return len(ULog(str(path)).data_list)


def bare_ulog_filtered(path: Path) -> int:
    from pyulog import ULog

    from funnelpilot.replay.readers import ULOG_TOPICS

    return len(ULog(str(path), message_name_filter_list=ULOG_TOPICS).data_list)


def replay(path: Path, csv_dir: Path | None = None) -> int:
    from funnelpilot.config import load_config
    from funnelpilot.replay.estimate import Settings, estimate
    from funnelpilot.replay.output import write_csv
    from funnelpilot.replay.readers import read_log

    record = read_log(path)
    est = estimate(record, Settings.from_config(load_config(None)))
    if csv_dir is not None:
        write_csv(record, est, csv_dir / "bench.csv")
    return record.samples


def best(fn, path: Path, repeat: int, **kwargs) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            fn(path, **kwargs)
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs per timing, best taken (default: 3)")
    args = parser.parse_args()
    present = [LOGS / name for name in SHARED if (LOGS / name).exists()]
    if not present:
        print(f"no shared logs in {LOGS}; nothing to measure")
        return
    print(
        f"{'log':<36} {'bare read [s]':>14} {'strict read [s]':>16} {'replay [s]':>11} {'+ CSV [s]':>10} {'ratio':>7}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for path in present:
            strict = None
            if path.suffix == ".ulg":
                bare = best(bare_ulog, path, args.repeat)
                strict = best(bare_ulog_filtered, path, args.repeat)
            else:
                bare = best(bare_mavlink, path, args.repeat)
                if path.suffix == ".bin":
                    strict = best(bare_dataflash_filtered, path, args.repeat)
            whole = best(replay, path, args.repeat)
            with_csv = best(replay, path, args.repeat, csv_dir=Path(tmp))
            ref = strict if strict is not None else bare
            ratio = whole / ref
            strict_txt = "-" if strict is None else f"{strict:.3f}"
            flag = "ok" if ratio <= 2.0 else "OVER"
            print(
                f"{path.name:<36} {bare:>14.3f} {strict_txt:>16} {whole:>11.3f} {with_csv:>10.3f} {ratio:>7.2f} {flag}"
            )
    print("(ratio = replay / the stricter bare read where there is one, else the bare read; target <= 2)")


if __name__ == "__main__":
    main()
