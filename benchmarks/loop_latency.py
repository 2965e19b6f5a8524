"""The offboard client's loop latency against a bare pymavlink echo, and the client at a 1 kHz ATTITUDE stream.

1. Loop latency, measured at the autopilot's side: the mock (``python -m sitl_mock --lockstep --latency-log``)
   stamps each ATTITUDE just before it sends it and takes the kernel's receive time (SO_TIMESTAMPNS) of the
   SET_ATTITUDE_TARGET carrying the same time_boot_ms. Two clients answer over the same loopback sockets, in
   alternating rounds (``--rounds``, each a fresh mock), so that a slow spell of this shared VM falls on both:
   - the bare echo: a minimal pymavlink process (``mavutil`` udpin, MAVLink 2, ``recv_match(type="ATTITUDE",
     blocking=True)`` then ``set_attitude_target_send``), run as ``python benchmarks/loop_latency.py --echo PORT``;
   - the real client: ``OffboardClient`` flying the demo scenario with the law (``build_law``), engaged steps only.
   Prints median and p99 of both over all rounds pooled, the ratios client / echo (target <= 1.5 for both), and
   the ratios of each round.
2. 1 kHz: the mock in ``--realtime`` with ``scenario.dt_s = 0.001`` and the client asking for ATTITUDE at 1000 Hz;
   prints ATTITUDE in vs commands out, gaps, the rate, the latency (client's own and the mock's), the median
   latency in the first and the last second (no growth = no backlog) and how many answers took longer than a period.

Run: ``.venv/bin/python benchmarks/loop_latency.py [--seconds 20] [--rounds 4] [--khz-seconds 10]``.
"""

from __future__ import annotations

import argparse
import copy
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from sitl_mock import process as mock_process

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------------------------------ the bare echo


def echo(port: int, answers: int, interval_us: int = 4000) -> None:
    """The bare pymavlink client: ATTITUDE every ``interval_us``, each answered with a SET_ATTITUDE_TARGET,
    ``answers`` times."""
    os.environ["MAVLINK20"] = "1"  # MAVLink 2, as the client speaks it
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245, source_component=191)
    if conn.wait_heartbeat(timeout=10) is None:
        sys.exit("echo: no HEARTBEAT")
    conn.mav.command_long_send(1, 1, 511, 0, 30, interval_us, 0, 0, 0, 0, 0)  # ATTITUDE at 250 Hz by default
    n = 0
    while n < answers:
        att = conn.recv_match(type="ATTITUDE", blocking=True, timeout=2.0)
        if att is None:
            break
        conn.mav.set_attitude_target_send(att.time_boot_ms, 1, 1, 128, [1, 0, 0, 0], 0.0, 0.0, 0.0, 0.5)
        n += 1
    conn.close()


# ------------------------------------------------------------------------------------------------------ the mock


def start_mock(port: int, latency_log: Path, *extra: str) -> subprocess.Popen:
    return mock_process.start(
        "px4", port, "--latency-log", str(latency_log), *extra, lockstep=False, stderr=subprocess.DEVNULL, cwd=ROOT
    )


def stop_mock(proc: subprocess.Popen) -> str:
    return mock_process.stop(proc)


def read_latency(path: Path) -> np.ndarray:
    """(time_boot_ms, latency [us], mock's share [us] or -1) rows of the mock's latency log, shape (N, 3)."""
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return data.reshape(-1, 3)


def stats(us: np.ndarray) -> tuple[float, float]:
    return float(np.median(us)), float(np.percentile(us, 99))


def free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# --------------------------------------------------------------------------------------------------- the runs


def run_echo(seconds: float, tmp: Path, *mock_args: str, period_s: float = 0.004) -> np.ndarray:
    """Mock-side latency [us] of the bare echo over ``seconds`` of sim time (the first second dropped)."""
    port = free_port()
    log = tmp / "echo-latency.csv"
    steps = int(round(seconds / period_s))
    mock = start_mock(port, log, *mock_args, "--duration", f"{seconds + 2.0:g}")
    try:
        cmd = [sys.executable, __file__, "--echo", str(port), str(steps), str(round(period_s * 1e6))]
        subprocess.run(cmd, cwd=ROOT, check=True, timeout=120)
    finally:
        stop_mock(mock)
    rows = read_latency(log)
    rows = rows[rows[:, 0] >= rows[0, 0] + 1000.0]  # warm-up
    return rows[:, 1]


def run_client(seconds: float, tmp: Path, cfg: dict, *mock_args: str):
    """The real client flies the scenario for ``seconds``; (mock-side latency [us] of engaged steps as (t_ms, us)
    rows, the FlightResult, the mock's summary line)."""
    from funnelpilot.mavlink import OffboardClient
    from funnelpilot.scenario import ReferenceSignal, build_law

    log = tmp / "client-latency.csv"
    if log.exists():
        log.unlink()
    client = OffboardClient("udpin:127.0.0.1:0", cfg).open()
    try:
        mock = start_mock(client.local_address()[1], log, *mock_args)
        try:
            result = client.fly(build_law(cfg), ReferenceSignal(cfg["scenario"]["reference_deg"]), seconds, arm=True)
        finally:
            line = stop_mock(mock)
    finally:
        client.close()
    rows = read_latency(log)
    t0_ms = result.t0_s * 1000.0
    rows = rows[(rows[:, 0] >= t0_ms) & (rows[:, 0] < t0_ms + seconds * 1000.0)]  # engaged: the law in the loop
    return rows, result, line


def latency_section(seconds: float, tmp: Path, rounds: int) -> None:
    from funnelpilot.config import load_config

    cfg = load_config(None)
    echo_parts, client_parts, per_round = [], [], []
    for _ in range(rounds):
        echo_parts.append(run_echo(seconds / rounds, tmp, "--lockstep"))
        rows, result, line = run_client(seconds / rounds, tmp, cfg, "--lockstep")
        client_parts.append(rows[:, 1])
        (e_med, e_p99), (c_med, c_p99) = stats(echo_parts[-1]), stats(client_parts[-1])
        per_round.append(f"{c_med / e_med:.2f}/{c_p99 / e_p99:.2f}")
    echo_us, client_us = np.concatenate(echo_parts), np.concatenate(client_parts)
    e_med, e_p99 = stats(echo_us)
    c_med, c_p99 = stats(client_us)
    print(
        f"loop latency at the mock (ATTITUDE sent -> SET_ATTITUDE_TARGET received), lockstep, {seconds:g} s each "
        f"in {rounds} alternating rounds:"
    )
    print(f"  bare pymavlink echo:  n={echo_us.size:5d}  median {e_med:7.1f} us  p99 {e_p99:7.1f} us")
    print(f"  OffboardClient + law: n={client_us.size:5d}  median {c_med:7.1f} us  p99 {c_p99:7.1f} us")
    print(f"  ratio client/echo:    median {c_med / e_med:5.2f}           p99 {c_p99 / e_p99:5.2f}   (target <= 1.5)")
    print(f"  per round (median/p99): {', '.join(per_round)}")
    print(
        f"  the client's own measure in the last round (ATTITUDE read -> command sent): median "
        f"{result.latency_ms_median * 1e3:.1f} us, p99 {result.latency_ms_p99 * 1e3:.1f} us; {result.stop_reason}, "
        f"{result.t.size} steps"
    )


def khz_section(seconds: float, tmp: Path) -> None:
    import yaml

    from funnelpilot.config import load_config

    cfg = copy.deepcopy(load_config(None))
    cfg["scenario"]["dt_s"] = 0.001
    cfg["offboard"]["attitude_rate_hz"] = 1000.0
    path = tmp / "khz.yaml"
    path.write_text(yaml.safe_dump(cfg))
    cfg = load_config(path)
    wall0 = time.perf_counter()
    rows, r, line = run_client(seconds, tmp, cfg, "--realtime", "--config", str(path))
    wall = time.perf_counter() - wall0
    us = rows[:, 1]
    t_s = (rows[:, 0] - rows[0, 0]) / 1000.0
    first, last = us[t_s < 1.0], us[t_s >= t_s[-1] - 1.0]
    med, p99 = stats(us)
    print(f"1 kHz ATTITUDE, --realtime (dt 1 ms), {seconds:g} s flown in {wall:.1f} s wall:")
    print(
        f"  ATTITUDE in {r.attitude_in}, commands out {r.commands_out}, gaps {r.gaps}, out of order "
        f"{r.out_of_order}, rejected {r.rejected}; measured rate {r.attitude_rate_hz:.1f} Hz; {r.stop_reason}"
    )
    print(
        f"  client's latency (read -> sent): median {r.latency_ms_median * 1e3:.1f} us, "
        f"p99 {r.latency_ms_p99 * 1e3:.1f} us"
    )
    print(f"  at the mock (sent -> received):  median {med:.1f} us, p99 {p99:.1f} us, max {us.max():.1f} us")
    print(
        f"  median in the first second {np.median(first):.1f} us, in the last {np.median(last):.1f} us; "
        f"answers later than one period (1 ms): {int(np.sum(us > 1000.0))} of {us.size}"
    )
    echo_us = run_echo(seconds, tmp, "--realtime", "--config", str(path), period_s=0.001)
    e_med, e_p99 = stats(echo_us)
    print(
        f"  the bare echo on the same stream, for scale: median {e_med:.1f} us, p99 {e_p99:.1f} us, max "
        f"{echo_us.max():.1f} us, later than one period: {int(np.sum(echo_us > 1000.0))} of {echo_us.size}"
    )
    print(f"  mock: {line}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=20.0, help="sim time of each latency run [s]")
    p.add_argument("--rounds", type=int, default=4, help="alternating echo/client rounds of the latency run")
    p.add_argument("--khz-seconds", type=float, default=10.0, help="flight time of the 1 kHz run [s] (0: skip)")
    p.add_argument("--echo", nargs=3, type=int, metavar=("PORT", "N", "INTERVAL_US"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.echo:
        echo(*args.echo)
        return
    with tempfile.TemporaryDirectory(prefix="loop-latency-") as tmp:
        latency_section(args.seconds, Path(tmp), max(args.rounds, 1))
        if args.khz_seconds > 0:
            print()
            khz_section(args.khz_seconds, Path(tmp))


if __name__ == "__main__":
    main()
