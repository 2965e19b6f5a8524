"""How fast ``funnelpilot demo`` flies the demo scenario (20 s) in lockstep: wall time and real-time factor.

Runs ``python -m funnelpilot.cli demo --json`` (PX4 flavour, the bundled scenario, no plots) ``--runs`` times
and prints, per run, the demo's own wall time (from starting the mock to its exit: start-up, handshake, 5000
control steps, hand-back) with its real-time factor (sim seconds / wall seconds; target >= 20); the real-time
factor while engaged (first to last engaged command: the flying itself, as Gazebo's or PX4 SITL's real-time
factor counts it, without the mock's process start-up); the steps flown, the client's loop latency, and the
whole command's wall time (Python start-up, imports, the offline simulation and the summary included). Then the
medians over the runs.

``--mock-start both`` alternates the demo's two ways of starting the mock (``fork``, its default on Linux, and
``exec``, a new ``python -m sitl_mock``) run by run, and prints the medians of each.

For scale, each run is followed by a bare loopback ping-pong in this process (two processes, each polling its
UDP socket and answering at once: the lockstep's round trip without MAVLink, the law or the physics), and the
demo's engaged step is printed as a multiple of it: this VM's speed swings by 1.5-2x within minutes, and the
ratio moves much less than either figure.

``--plant jsbsim-f450`` flies the mock's JSBSim plant instead of the rigid body: the whole flight, from the ground
(the autopilot's take-off and landing, on the mock's wall clock at 10x while the client is silent, are in the
whole run's wall time; the engaged factor is the lockstep's speed with the outside plant, target >= 10).

Run: ``.venv/bin/python benchmarks/demo_speed.py [--runs 5] [--flavor px4] [--mock-start fork|exec|both]
[--plant rigid-body|jsbsim-f450]``.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_demo(flavor: str, mock_start: str, plant: str) -> tuple[dict, float]:
    t0 = time.perf_counter()
    command = ["demo", "--flavor", flavor, "--mock-start", mock_start, "--plant", plant, "--json"]
    out = subprocess.run(
        [sys.executable, "-m", "funnelpilot.cli", *command],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    total = time.perf_counter() - t0
    if out.returncode != 0:
        raise RuntimeError(f"demo failed ({out.returncode}): {out.stderr.strip()[-2000:]}")
    return json.loads(out.stdout)["flight"], total


def ping_pong_us(rounds: int = 3000) -> float:
    """Median round trip [us] of a datagram between this process and a forked one, both polling (``select`` with a
    zero timeout, as the client and the mock wait in lockstep) and answering at once."""
    a, b = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    for s in (a, b):
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
    pid = os.fork()
    if pid == 0:  # the echo
        try:
            for _ in range(rounds):
                while not select.select([b], (), (), 0.0)[0]:
                    pass
                data, _ = b.recvfrom(512)
                b.sendto(data, a.getsockname())
        finally:
            os._exit(0)
    times, payload, peer = [], bytes(40), b.getsockname()
    for _ in range(rounds):
        t0 = time.perf_counter()
        a.sendto(payload, peer)
        while not select.select([a], (), (), 0.0)[0]:
            pass
        a.recvfrom(512)
        times.append(time.perf_counter() - t0)
    os.waitpid(pid, 0)
    a.close()
    b.close()
    return statistics.median(times) * 1e6


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=5)  # this VM stalls for 2-65 ms now and then: a median of 3 moves
    p.add_argument("--flavor", default="px4", choices=("px4", "ardupilot"))
    p.add_argument("--mock-start", default="fork", choices=("fork", "exec", "both"))
    p.add_argument("--plant", default="rigid-body", choices=("rigid-body", "jsbsim-f450"))
    args = p.parse_args()
    ways = ("fork", "exec") if args.mock_start == "both" else (args.mock_start,)
    target = 20 if args.plant == "rigid-body" else 10  # issue 17: the outside plant at least 10x real time
    runs: dict[str, list[dict]] = {way: [] for way in ways}
    print(f"funnelpilot demo --flavor {args.flavor} --plant {args.plant} (20 s scenario, lockstep), {args.runs} runs:")
    for i in range(args.runs):
        for way in ways if i % 2 == 0 else ways[::-1]:
            flight, total = run_demo(args.flavor, way, args.plant)
            flight["whole_command_s"] = total
            flight["ping_pong_us"] = ping_pong_us()
            step_us = flight["engaged_wall_s"] / max(flight["steps"] - 1, 1) * 1e6
            flight["step_over_ping_pong"] = step_us / flight["ping_pong_us"]
            runs[way].append(flight)
            link = flight["link"]
            print(
                f"  run {i + 1} ({way}): {flight['steps']} steps, wall {flight['wall_s']:.3f} s, "
                f"{flight['speedup_vs_realtime']:5.1f}x real time (target >= {target}x), "
                f"{flight['engaged_speedup_vs_realtime']:5.1f}x while engaged ({flight['engaged_wall_s']:.3f} s); "
                f"loop latency median {link['latency_ms_median'] * 1e3:.0f} us, "
                f"p99 {link['latency_ms_p99'] * 1e3:.0f} us; {flight['stop_reason']}, funnel held "
                f"{flight['funnel_held']}; whole command {total:.2f} s; engaged step {step_us:.0f} us = "
                f"{flight['step_over_ping_pong']:.1f}x a bare loopback round trip ({flight['ping_pong_us']:.1f} us)"
            )
    for way, flights in runs.items():
        walls = [f["wall_s"] for f in flights]
        factors = [f["speedup_vs_realtime"] for f in flights]
        engaged = [f["engaged_speedup_vs_realtime"] for f in flights]
        whole = [f["whole_command_s"] for f in flights]
        scale = [f["step_over_ping_pong"] for f in flights]
        print(
            f"  median ({way}): wall {statistics.median(walls):.3f} s, {statistics.median(factors):.1f}x real time, "
            f"{statistics.median(engaged):.1f}x while engaged, whole command {statistics.median(whole):.2f} s; "
            f"best {min(walls):.3f} s, {max(factors):.1f}x, {max(engaged):.1f}x while engaged; "
            f"engaged step {statistics.median(scale):.1f}x a bare loopback round trip"
        )


if __name__ == "__main__":
    main()
