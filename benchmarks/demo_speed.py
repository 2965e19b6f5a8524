"""How fast ``funnelpilot demo`` flies the demo scenario (20 s) in lockstep: wall time and real-time factor.

Runs ``python -m funnelpilot.cli demo --json`` (PX4 flavour, the bundled scenario, no plots) ``--runs`` times
and prints, per run, the demo's own wall time (from starting the mock to its exit: start-up, handshake, 5000
control steps, hand-back) with its real-time factor (sim seconds / wall seconds; target >= 20); the real-time
factor while engaged (first to last engaged command: the flying itself, as Gazebo's or PX4 SITL's real-time
factor counts it, without the mock's process start-up); the steps flown, the client's loop latency, and the
whole command's wall time (Python start-up, imports, the offline simulation and the summary included). Then the
medians over the runs.

Run: ``.venv/bin/python benchmarks/demo_speed.py [--runs 5] [--flavor px4]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_demo(flavor: str) -> tuple[dict, float]:
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-m", "funnelpilot.cli", "demo", "--flavor", flavor, "--json"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    total = time.perf_counter() - t0
    if out.returncode != 0:
        raise RuntimeError(f"demo failed ({out.returncode}): {out.stderr.strip()[-2000:]}")
    return json.loads(out.stdout)["flight"], total


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=5)  # this VM stalls for 2-65 ms now and then: a median of 3 moves
    p.add_argument("--flavor", default="px4", choices=("px4", "ardupilot"))
    args = p.parse_args()
    walls, factors, engaged = [], [], []
    print(f"funnelpilot demo --flavor {args.flavor} (20 s scenario, lockstep), {args.runs} runs:")
    for i in range(args.runs):
        flight, total = run_demo(args.flavor)
        wall, factor = flight["wall_s"], flight["speedup_vs_realtime"]
        link = flight["link"]
        walls.append(wall)
        factors.append(factor)
        engaged.append(flight["engaged_speedup_vs_realtime"])
        print(
            f"  run {i + 1}: {flight['steps']} steps, wall {wall:.3f} s, {factor:5.1f}x real time "
            f"(target >= 20x), {engaged[-1]:5.1f}x while engaged ({flight['engaged_wall_s']:.3f} s); "
            f"loop latency median {link['latency_ms_median'] * 1e3:.0f} us, "
            f"p99 {link['latency_ms_p99'] * 1e3:.0f} us; {flight['stop_reason']}, funnel held "
            f"{flight['funnel_held']}; whole command {total:.2f} s"
        )
    print(
        f"  median: wall {statistics.median(walls):.3f} s, {statistics.median(factors):.1f}x real time, "
        f"{statistics.median(engaged):.1f}x while engaged; best {min(walls):.3f} s, {max(factors):.1f}x, "
        f"{max(engaged):.1f}x while engaged"
    )


if __name__ == "__main__":
    main()
