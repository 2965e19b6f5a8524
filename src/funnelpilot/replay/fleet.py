"""A fleet of logs: ``funnelpilot replay DIR_OR_GLOB... --jobs N`` or ``--dask ADDRESS`` (the shell).

- ``expand``: the logs named by the arguments: a folder gives every ``.tlog``/``.ulg``/``.bin`` below it, a glob
  pattern (``*``, ``?``, ``[``) its matches (``**`` recursive), a file itself; sorted, each once.
- ``run_pool``: the logs over ``jobs`` worker processes (``concurrent.futures``, one log per task), or in this
  process with one job; ``run_dask``: the same tasks on a Dask cluster (``dask.distributed``; a local one for
  ``local``). A worker reads the log where it is (the path travels, not the bytes), writes its CSV (and figures)
  to ``--out`` and returns the summary entry, or the error: a bad log is a row with its error, never a stop.
  ``on_done`` is called in this process as each log finishes (progress, the JSON lines).
- ``summary_rows``: the table of a fleet, a row per log (``segment`` "log": the used segments together, with the
  vehicle learned) and a row per flight segment; ``FleetFiles`` writes them as ``fleet.jsonl`` (as the logs
  finish) and ``fleet.csv`` (at the end, in the arguments' order).
"""

from __future__ import annotations

import csv
import glob
import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, TextIO

from funnelpilot import jsonout
from funnelpilot.replay.pipeline import ReplayOptions, replay_path
from funnelpilot.replay.record import AXES

#: The extensions of the logs a folder is searched for (case-insensitive).
LOG_EXTENSIONS = (".tlog", ".ulg", ".bin")
_GLOB_CHARS = "*?["

Result = dict[str, Any]
OnDone = Callable[[int, Result], None]


def is_pattern(arg: str) -> bool:
    """True for a glob pattern that is not itself an existing path."""
    return any(c in arg for c in _GLOB_CHARS) and not os.path.exists(arg)


def expand(args: Iterable[str]) -> tuple[list[str], list[Result]]:
    """(the logs the arguments name, in order and each once; an error result per pattern or folder naming none)."""
    paths: list[str] = []
    errors: list[Result] = []
    for arg in args:
        if os.path.isdir(arg):
            found = sorted(
                os.path.join(d, f)
                for d, _, files in os.walk(arg)
                for f in files
                if os.path.splitext(f)[1].lower() in LOG_EXTENSIONS
            )
            what = f"no .tlog, .ulg or .bin file in the folder {arg}"
        elif is_pattern(arg):
            found = sorted(p for p in glob.glob(arg, recursive=True) if os.path.isfile(p))
            what = f"no file matches {arg}"
        else:
            found, what = [arg], ""
        if not found:
            errors.append({"path": arg, "error": what})
        paths += found
    seen: set[str] = set()
    unique = [p for p in paths if not (p in seen or seen.add(p))]
    return unique, errors


def default_jobs() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def run_pool(paths: list[str], options: ReplayOptions, jobs: int, on_done: OnDone) -> list[Result]:
    """Every log through ``replay_path`` on ``jobs`` processes (in this one for 1); results in ``paths``' order."""
    results: list[Result | None] = [None] * len(paths)
    if jobs <= 1 or len(paths) <= 1:
        for i, path in enumerate(paths):
            results[i] = replay_path(path, options)
            on_done(i, results[i])
        return [r for r in results if r is not None]
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=min(jobs, len(paths))) as pool:
        futures = {pool.submit(replay_path, path, options): i for i, path in enumerate(paths)}
        for future in as_completed(futures):
            i = futures[future]
            try:
                results[i] = future.result()
            except Exception as exc:  # the worker died (killed, out of memory): a row, not a stop
                results[i] = {"path": paths[i], "error": f"the worker failed ({type(exc).__name__}: {exc})"}
            on_done(i, results[i])
    return [r for r in results if r is not None]


class DaskMissingError(RuntimeError):
    """``--dask`` without ``dask.distributed`` installed."""


def run_dask(paths: list[str], options: ReplayOptions, address: str, jobs: int, on_done: OnDone) -> list[Result]:
    """``run_pool`` on a Dask cluster at ``address`` (``local``: a local cluster of ``jobs`` single-threaded
    worker processes, started and closed here). The workers must see the logs' paths and ``--out``."""
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise DaskMissingError(
            "--dask needs dask.distributed: pip install 'funnelpilot[fleet]' (or 'dask[distributed]')"
        ) from None
    cluster = None
    if address == "local":
        cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(address)
    results: list[Result | None] = [None] * len(paths)
    try:
        futures = client.map(replay_path, paths, options=options, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        for future in as_completed(futures):
            i = index[future.key]
            try:
                results[i] = future.result()
            except Exception as exc:  # a worker lost: a row, not a stop
                results[i] = {"path": paths[i], "error": f"the Dask task failed ({type(exc).__name__}: {exc})"}
            on_done(i, results[i])
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return [r for r in results if r is not None]


#: The columns of the fleet table.
COLUMNS = (
    ["log", "format", "segment", "start_s", "end_s", "duration_s", "mode", "armed", "airborne", "used", "samples"]
    + ["input_signal"]
    + [f"delta_hat_rms_{a}_rad_s2" for a in AXES]
    + [f"delta_dot_bound_{a}_rad_s3" for a in AXES]
    + ["suggested_k_s"]
    + [f"t_r_{a}_s" for a in AXES]
    + [f"delay_{a}_s" for a in AXES]
    + [f"fit_r2_{a}" for a in AXES]
    + [f"shaping_{a}" for a in AXES]
    + ["hover_thrust", "hover_param", "noise_gamma_min_deg", "error"]
)


def _axes_cells(row: dict[str, Any], axes: dict[str, Any] | None) -> None:
    for a in AXES:
        x = (axes or {}).get(a) or {}
        row[f"delta_hat_rms_{a}_rad_s2"] = x.get("delta_hat_rms")
        row[f"delta_dot_bound_{a}_rad_s3"] = x.get("delta_dot_bound")


def summary_rows(result: Result) -> list[dict[str, Any]]:
    """The fleet-table rows of one log's result (module docstring); one row with ``error`` for a bad log."""
    if "entry" not in result:
        return [{"log": result["path"], "segment": "log", "error": result["error"]}]
    e = result["entry"]
    base = {"log": e["path"], "format": e["format"], "input_signal": e["input_signal"]}
    log_row = dict(base, segment="log", start_s=e["t_start_s"], end_s=e["t_start_s"] + e["duration_s"])
    log_row.update(duration_s=e["duration_s"], used=e["used_s"], samples=e["samples"], suggested_k_s=e["suggested_k"])
    _axes_cells(log_row, e["axes"])
    vehicle = e.get("vehicle") or {}
    fits = (vehicle.get("rate_loop") or {}).get("axes") or {}
    for a in AXES:
        fit = fits.get(a) or {}
        log_row[f"t_r_{a}_s"] = fit.get("time_constant_s")
        log_row[f"delay_{a}_s"] = fit.get("delay_s")
        log_row[f"fit_r2_{a}"] = fit.get("r2")
        log_row[f"shaping_{a}"] = (fit.get("shaping") or {}).get("shows")
    hover = vehicle.get("hover") or {}
    log_row["hover_thrust"] = hover.get("hover_thrust")
    log_row["hover_param"] = (hover.get("parameter") or {}).get("value")
    log_row["noise_gamma_min_deg"] = (vehicle.get("noise") or {}).get("gamma_min_deg")
    rows = [log_row]
    for i, s in enumerate(e.get("segments", [])):
        row = dict(base, segment=i, start_s=s["start_s"], end_s=s["end_s"], duration_s=s["duration_s"])
        row.update(mode=s["mode"], armed=s["armed"], airborne=s["airborne"], used=s["used"], samples=s.get("samples"))
        row["suggested_k_s"] = s.get("suggested_k")
        _axes_cells(row, s.get("axes"))
        rows.append(row)
    return rows


class FleetFiles:
    """``OUT/fleet.jsonl`` written row by row as the logs finish, ``OUT/fleet.csv`` at ``close``."""

    def __init__(self, out: str, count: int) -> None:
        Path(out).mkdir(parents=True, exist_ok=True)
        self.jsonl_path = os.path.join(out, "fleet.jsonl")
        self.csv_path = os.path.join(out, "fleet.csv")
        self._jsonl: TextIO = open(self.jsonl_path, "w")  # noqa: SIM115 - closed in close()
        self._rows: list[list[dict[str, Any]] | None] = [None] * count

    def add(self, index: int, result: Result) -> None:
        rows = summary_rows(result)
        self._rows[index] = rows
        for row in rows:
            self._jsonl.write(jsonout.dumps(row) + "\n")
        self._jsonl.flush()

    def close(self) -> None:
        self._jsonl.close()
        with open(self.csv_path, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
            writer.writeheader()
            for rows in self._rows:
                for row in rows or []:
                    writer.writerow({k: "" if v is None else v for k, v in row.items()})


def _cell(x: Any, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def fleet_table(results: list[Result]) -> str:
    """One line per log: segments used, Delta_hat RMS, suggested k, the identified T_r and hover thrust, or the
    error."""
    head = (
        f"{'log':<40} {'format':<9} {'dur [s]':>8} {'used [s]':>8} {'segs':>5}  {'Delta_hat RMS r/p/y':<22} "
        f"{'k [s]':>7}  {'T_r r/p/y [s]':<20} {'hover':>6}"
    )
    lines = [head, "-" * len(head)]
    for r in results:
        name = r["path"] if len(r["path"]) <= 40 else "~" + r["path"][-39:]
        if "entry" not in r:
            lines.append(f"{name:<40} error: {r['error']}")
            continue
        e = r["entry"]
        segs = e.get("segments", [])
        used = sum(1 for s in segs if s["used"])
        rms = "/".join(_cell(e["axes"][a]["delta_hat_rms"], ".3g") for a in AXES)
        fits = ((e.get("vehicle") or {}).get("rate_loop") or {}).get("axes") or {}
        t_r = "/".join(_cell((fits.get(a) or {}).get("time_constant_s"), ".3f") for a in AXES) if fits else "-"
        hover = ((e.get("vehicle") or {}).get("hover") or {}).get("hover_thrust")
        lines.append(
            f"{name:<40} {e['format']:<9} {e['duration_s']:>8.1f} {e['used_s']:>8.1f} {used:>2}/{len(segs):<2}  "
            f"{rms:<22} {_cell(e['suggested_k'], '.4f'):>7}  {t_r:<20} {_cell(hover, '.3f'):>6}"
        )
    ok = sum(1 for r in results if "entry" in r)
    lines.append(f"({ok} of {len(results)} logs replayed; a row per log and segment in fleet.csv and fleet.jsonl)")
    return "\n".join(lines)
