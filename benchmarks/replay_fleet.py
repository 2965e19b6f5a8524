"""Fleet replay throughput: ``--copies`` copies of the shared logs (../shared/logs, cycled; made in a temporary
folder) replayed as ``funnelpilot replay DIR --jobs N`` does it (``fleet.run_pool``, the CSVs written, no plots),
with one process, with ``--jobs`` processes, and through a local Dask cluster of as many workers
(``fleet.run_dask``, ``--dask local``; its start-up counted, and also given on its own).

Prints logs per second of each and the ratios; targets: ``--jobs 2`` at least 1.7x ``--jobs 1``, Dask within 20 % of
``--jobs 2``. Beside them the CPU time the run used (this process and its reaped workers, ``os.times``) and the
cores that makes over its wall time, with the machine's load average: another process on the cores takes from the
parallel runs first, and shows as fewer cores used than jobs. Run:
``python benchmarks/replay_fleet.py [--copies 200] [--jobs 2]``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from funnelpilot.config import load_config  # noqa: E402
from funnelpilot.replay.fleet import run_dask, run_pool  # noqa: E402
from funnelpilot.replay.pipeline import ReplayOptions  # noqa: E402

#: ../shared beside the clone, or $FUNNELPILOT_SHARED (a git worktree elsewhere), as the tests find it
SHARED = Path(os.environ.get("FUNNELPILOT_SHARED") or Path(__file__).resolve().parents[1].parent / "shared")
LOGS = ("px4-sitl-takeoff-loiter-land.ulg", "arducopter-hexa-loiter.bin", "ardusub-dive.tlog")


def make_fleet(folder: Path, copies: int) -> list[str]:
    """``copies`` copies of the shared logs in ``folder`` (log_0000.ulg, log_0001.bin, ...), cycled."""
    sources = [SHARED / "logs" / name for name in LOGS if (SHARED / "logs" / name).exists()]
    if not sources:
        raise SystemExit(f"no shared logs in {SHARED / 'logs'}; nothing to measure")
    paths = []
    for i in range(copies):
        src = sources[i % len(sources)]
        dst = folder / f"log_{i:04d}{src.suffix}"
        shutil.copyfile(src, dst)
        paths.append(str(dst))
    return paths


def cpu_s() -> float:
    """CPU time [s] of this process and of its children that have ended (workers, Dask's nannies and theirs)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def timed(run, paths: list[str], out: Path) -> tuple[float, int, float]:
    """(wall time [s], logs replayed, CPU time [s]) of one fleet run writing into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    done = []
    c0, t0 = cpu_s(), time.perf_counter()
    results = run(lambda i, r: done.append(i))
    wall = time.perf_counter() - t0
    assert len(done) == len(paths)
    return wall, sum(1 for r in results if "entry" in r), cpu_s() - c0


def dask_startup(jobs: int) -> float:
    """Wall time [s] to start and close a local cluster of ``jobs`` workers, with nothing to run."""
    from dask.distributed import Client, LocalCluster

    t0 = time.perf_counter()
    cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster)
    client.wait_for_workers(jobs)
    client.close()
    cluster.close()
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--copies", type=int, default=200, help="logs in the fleet (default: %(default)s)")
    parser.add_argument("--jobs", type=int, default=2, help="processes / Dask workers (default: %(default)s)")
    args = parser.parse_args()
    cfg = load_config(None)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "logs").mkdir()
        paths = make_fleet(root / "logs", args.copies)
        size_mb = sum(os.path.getsize(p) for p in paths) / 1e6
        print(f"{len(paths)} logs ({size_mb:.0f} MB), {args.jobs} jobs; load average before: {os.getloadavg()[0]:.2f}")
        runs = {}
        for label, jobs in (("--jobs 1", 1), (f"--jobs {args.jobs}", args.jobs)):
            opts = ReplayOptions(cfg=cfg, out=str(root / f"out-{jobs}"))
            runs[label] = timed(lambda cb, o=opts, j=jobs: run_pool(paths, o, j, cb), paths, Path(opts.out))
        try:
            startup = dask_startup(args.jobs)
            opts = ReplayOptions(cfg=cfg, out=str(root / "out-dask"))
            label = f"--dask local ({args.jobs} workers)"
            runs[label] = timed(lambda cb: run_dask(paths, opts, "local", args.jobs, cb), paths, Path(opts.out))
        except ImportError:
            startup = None
            print("dask.distributed is not installed (pip install 'funnelpilot[fleet]'): no Dask run")
        print(f"{'run':<28} {'wall [s]':>9} {'logs/s':>8} {'replayed':>9} {'CPU [s]':>8} {'cores used':>11}")
        for label, (wall, ok, cpu) in runs.items():
            print(f"{label:<28} {wall:>9.2f} {len(paths) / wall:>8.2f} {ok:>9d} {cpu:>8.1f} {cpu / wall:>11.2f}")
        one, many = runs["--jobs 1"][0], runs[f"--jobs {args.jobs}"][0]
        print(f"--jobs {args.jobs} / --jobs 1: {one / many:.2f}x (target >= 1.7x)")
        if startup is not None:
            dask = runs[f"--dask local ({args.jobs} workers)"][0]
            print(
                f"Dask / --jobs {args.jobs}: {many / dask:.2f} of its logs/s (target >= 0.8); the local cluster's "
                f"start and close alone: {startup:.2f} s"
            )
        print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
