"""1,000 randomised runs of the paper scenario (20 s at 1 kHz) at once, with the same law and plant code as a
single run: compiled with numba where it is installed (``compiled_batch``), else on (3, N) numpy arrays
(``--engine numpy`` forces it). Prints wall time, vehicle-steps per second and how many held the funnel, beside the
one-run figure. Split over the machine's cores with one process per core (the runs are independent); the compiled
kernel is loaded (or compiled) once, before the processes fork, and that time is printed apart.

Run i is column i % 500 of ``sim.randomised(cfg, 500, seed=1000 + i // 500)``, whatever the number of processes
(so the figures do not depend on the machine's core count). ``--why`` names the runs that did not hold and runs
each again with one cause removed at a time (docs/reproduction.md, "The funnel over the randomised batch")."""

from __future__ import annotations

import argparse
import copy
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from funnelpilot import compiled_batch
from funnelpilot.config import load_config
from funnelpilot.scenario import ReferenceSignal
from funnelpilot.sim import nominal_start_condition, randomised, simulate, simulate_variants
from funnelpilot.types import VehicleState
from funnelpilot.units import DEG
from funnelpilot.vehicle.kinematics import wrap_pi

#: Run i is column i % BLOCK of ``randomised(cfg, BLOCK, SEED + i // BLOCK)``.
SEED, BLOCK = 1000, 500
AXES = ("roll", "pitch", "yaw")


def _config(duration: float, cross: float) -> dict:
    cfg = load_config("paper")
    cfg["scenario"]["duration_s"] = duration
    cfg["controller"]["gains"]["cross_term_deg_s2"] = cross
    return cfg


def variants(cfg: dict, runs: int) -> tuple[np.ndarray, np.ndarray, VehicleState]:
    """Runs 0..runs-1 of the batch: (J* (3, runs), disturbance amplitudes (3, runs), initial states (3, runs))."""
    blocks = [randomised(cfg, BLOCK, SEED + b) for b in range(-(-runs // BLOCK))]
    j_star, amp = (np.concatenate([b[k] for b in blocks], axis=1)[:, :runs] for k in (0, 1))
    euler, rates = (
        np.concatenate([getattr(b[2], k) for b in blocks], axis=1)[:, :runs] for k in ("euler_rad", "body_rates_rad_s")
    )
    return j_star, amp, VehicleState(euler, rates)


def _columns(v: tuple, cols) -> tuple:
    j_star, amp, state = v
    return j_star[:, cols], amp[:, cols], VehicleState(state.euler_rad[:, cols], state.body_rates_rad_s[:, cols])


def _chunk(args):
    duration, cross, engine, v = args
    res = simulate_variants(_config(duration, cross), *v, engine=engine)
    return res.axis_max_ratio, res.engine


def _why(cfg: dict, v: tuple, axis_ratio: np.ndarray, engine: str) -> None:
    """The start condition over the batch; the runs that did not hold, each run again with one cause removed at a
    time (the torque limit, the step, the disturbance and the inertia error; then all three; then the law with the
    cross term), and named with what they started from."""
    ratio = axis_ratio.max(axis=0)
    failed = np.flatnonzero(ratio >= 1.0)
    z0, z_bound = nominal_start_condition(cfg, v[2])
    meets = np.all(z0 < z_bound, axis=0)
    print(
        "start inside the nominal condition |z(0)| < (k_omega - l)(theta_b(0) - |e(0)|) on every axis "
        f"(docs/derivation.md section 4): {meets.sum()} runs, of which {np.sum(meets & (ratio < 1))} held"
    )
    if failed.size == 0:
        return
    sub = _columns(v, failed)
    n = failed.size
    exact = (np.zeros((3, n)), np.zeros((3, n)), sub[2])
    unlimited, fine = copy.deepcopy(cfg), copy.deepcopy(cfg)
    unlimited["plant"]["torque_limit_nm"] = unlimited["controller"]["torque_limit_nm"] = None
    fine["scenario"]["dt_s"] = cfg["scenario"]["dt_s"] / 10
    every = copy.deepcopy(fine)
    every["plant"]["torque_limit_nm"] = every["controller"]["torque_limit_nm"] = None
    trials = {}  # tag: (what, config, variants)
    if cfg["plant"]["torque_limit_nm"] or cfg["controller"]["torque_limit_nm"]:
        trials["no-limit"] = ("no torque limit", unlimited, sub)
    trials["dt/10"] = (f"the step dt/10 ({fine['scenario']['dt_s'] * 1e3:g} ms)", fine, sub)
    trials["exact"] = ("no disturbance and J* = 0", cfg, exact)
    trials["all"] = ("all of these at once", every, exact)
    if cfg["controller"]["gains"]["cross_term_deg_s2"] == 0:
        cross = copy.deepcopy(cfg)
        cross["controller"]["gains"]["cross_term_deg_s2"] = 1.0
        trials["w=1"] = ("the law with the cross term w = 1 deg/s^2", cross, sub)
    print(f"the {n} runs that did not hold, run again with one change:")
    if "no-limit" not in trials:
        print("  no torque limit: the config has none (F is never clipped)")
    held = {}
    for tag, (what, c, args) in trials.items():
        res = simulate_variants(c, *args, engine=engine)
        held[tag] = res.max_ratio < 1.0
        print(
            f"  {tag:8s} {what:42s} {held[tag].sum():4d} / {n} held (worst max |e|/theta_b = {res.max_ratio.max():.3f})"
        )
    f = cfg["controller"]["funnel"]
    theta0 = (f["alpha_deg"] + f["gamma_deg"]) * DEG
    ref0 = ReferenceSignal(cfg["scenario"]["reference_deg"])(0.0)
    e0 = wrap_pi(sub[2].euler_rad - ref0.euler_rad[:, None])
    j_nom = np.array(cfg["plant"]["inertia_uncertainty"], dtype=float)
    j_rel = np.divide(sub[0], j_nom[:, None], out=np.full_like(sub[0], np.nan), where=j_nom[:, None] > 0)
    print(f"  each, on the axis that left (rates in deg/s; run i is column i % {BLOCK} of seed {SEED} + i // {BLOCK}):")
    print("   run  seed  col  axis   e(0)/theta_b(0)  r_dot(0)  |z(0)|  bound  J*/J*_nom   amp  worst  held with")
    for k, i in enumerate(failed):
        a = int(np.argmax(axis_ratio[:, i]))
        fixes = " ".join(tag for tag in held if held[tag][k]) or "-"
        print(
            f"  {i:4d}  {SEED + i // BLOCK}  {i % BLOCK:3d}  {AXES[a]:5s}  {e0[a, k] / theta0:+15.4f}  "
            f"{ref0.euler_rates_rad_s[a] / DEG:+8.2f}  {z0[a, i] / DEG:6.2f}  {z_bound[a, i] / DEG:5.2f}  "
            f"{j_rel[a, k]:9.2f}  {sub[1][a, k]:4.2f}  {ratio[i]:.3f}  {fixes}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--engine", choices=("auto", "numpy", "compiled"), default="auto")
    ap.add_argument("--cross-term-deg-s2", type=float, default=0.0, help="0: the paper's law (24)")
    ap.add_argument("--why", action="store_true", help="name the runs that did not hold, and run them again")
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
    v = variants(cfg, a.runs)
    edges = np.cumsum([0] + [a.runs // a.workers + (i < a.runs % a.workers) for i in range(a.workers)])
    jobs = [(a.duration, a.cross_term_deg_s2, a.engine, _columns(v, slice(lo, hi))) for lo, hi in zip(edges, edges[1:])]
    t0 = time.perf_counter()
    fork = multiprocessing.get_context("fork") if "fork" in multiprocessing.get_all_start_methods() else None
    with ProcessPoolExecutor(a.workers, mp_context=fork) as pool:  # without fork, each loads the kernel itself
        parts = list(pool.map(_chunk, jobs))
    wall = time.perf_counter() - t0
    axis_ratio = np.concatenate([p[0] for p in parts], axis=1)
    ratio = axis_ratio.max(axis=0)
    held = int(np.sum(ratio < 1.0))
    print(f"one run ({a.duration:g} s at 1 kHz, recorded): {one:.2f} s = {steps / one / 1e3:.0f} k vehicle-steps/s")
    print(
        f"batch ({parts[0][1]}): {a.runs} runs x {steps} steps on {a.workers} processes: {wall:.2f} s = "
        f"{a.runs * steps / wall / 1e6:.2f} M vehicle-steps/s ({a.runs * steps / wall / (steps / one):.0f}x one run)"
    )
    print(f"held the funnel: {held} / {a.runs} (worst max |e|/theta_b = {ratio.max():.3f})")
    if held < a.runs:
        worst_axis = np.argmax(axis_ratio[:, ratio >= 1.0], axis=0)
        by_axis = ", ".join(f"{name} {np.sum(worst_axis == k)}" for k, name in enumerate(AXES))
        print(f"not held, by the axis that left the funnel: {by_axis}" + ("" if a.why else " (--why: which and why)"))
    if a.why:
        _why(cfg, v, axis_ratio, a.engine)


if __name__ == "__main__":
    main()
