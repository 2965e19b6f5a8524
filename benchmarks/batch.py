"""1,000 randomised runs of the paper scenario (20 s at 1 kHz) at once, with the same law and plant code as a
single run: compiled with numba where it is installed (``compiled_batch``), else on (3, N) numpy arrays
(``--engine numpy`` forces it). Prints wall time, vehicle-steps per second and how many held the funnel, beside the
one-run figure. Split over the machine's cores with one process per core (the runs are independent); the compiled
kernel is loaded (or compiled) once, before the processes fork, and that time is printed apart."""

from __future__ import annotations

import argparse
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from funnelpilot import compiled_batch
from funnelpilot.config import load_config
from funnelpilot.sim import simulate, simulate_batch


def _config(duration: float, cross: float) -> dict:
    cfg = load_config("paper")
    cfg["scenario"]["duration_s"] = duration
    cfg["controller"]["gains"]["cross_term_deg_s2"] = cross
    return cfg


def _chunk(args):
    duration, n, seed, cross, engine = args
    res = simulate_batch(_config(duration, cross), n, seed=seed, engine=engine)
    return res.max_ratio, res.engine


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--engine", choices=("auto", "numpy", "compiled"), default="auto")
    ap.add_argument("--cross-term-deg-s2", type=float, default=0.0, help="0: the paper's law (24)")
    a = ap.parse_args()
    cfg = _config(a.duration, a.cross_term_deg_s2)
    t0 = time.perf_counter()
    simulate(cfg)
    one = time.perf_counter() - t0
    steps = int(round(a.duration / cfg["scenario"]["dt_s"])) + 1
    if a.engine != "numpy" and compiled_batch.available():
        t0 = time.perf_counter()
        compiled_batch.compiled_kernel()
        print(f"compiled kernel loaded or compiled (once, before the fork): {time.perf_counter() - t0:.2f} s")
    per = [a.runs // a.workers + (i < a.runs % a.workers) for i in range(a.workers)]
    jobs = [(a.duration, n, 1000 + i, a.cross_term_deg_s2, a.engine) for i, n in enumerate(per)]
    t0 = time.perf_counter()
    fork = multiprocessing.get_context("fork") if "fork" in multiprocessing.get_all_start_methods() else None
    with ProcessPoolExecutor(a.workers, mp_context=fork) as pool:  # without fork, each loads the kernel itself
        parts = list(pool.map(_chunk, jobs))
    wall = time.perf_counter() - t0
    ratio = np.concatenate([p[0] for p in parts])
    held = int(np.sum(ratio < 1.0))
    print(f"one run ({a.duration:g} s at 1 kHz, recorded): {one:.2f} s = {steps / one / 1e3:.0f} k vehicle-steps/s")
    print(
        f"batch ({parts[0][1]}): {a.runs} runs x {steps} steps on {a.workers} processes: {wall:.2f} s = "
        f"{a.runs * steps / wall / 1e6:.2f} M vehicle-steps/s ({a.runs * steps / wall / (steps / one):.0f}x one run)"
    )
    print(f"held the funnel: {held} / {a.runs} (worst max |e|/theta_b = {ratio.max():.3f})")


if __name__ == "__main__":
    main()
