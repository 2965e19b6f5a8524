"""``funnelpilot replay LOG [LOG ...]``: wiring only (read, estimate, write); the math is in estimate.py.

A folder or a glob pattern among the logs, ``--jobs`` or ``--dask`` make it a fleet replay (fleet.py): the logs in
parallel processes (or on a Dask cluster), one table with a row per log and segment (``fleet.csv``,
``fleet.jsonl``), progress as the logs finish.

Exit status: 0 every log replayed; 2 bad usage, a bad config or a log that cannot be replayed (missing, unknown
format, truncated or damaged beyond reading, no attitude); 1 the outputs could not be written. Each bad log gets
one line on stderr; the others are still replayed and summarised.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path
from typing import Any

import yaml

from funnelpilot import jsonout
from funnelpilot.config import ConfigError, load_config, read_config_data, validate
from funnelpilot.plots import PlotError, check_output_dir, require_matplotlib
from funnelpilot.replay.estimate import DEFAULT_TARGET_ERROR, Settings
from funnelpilot.replay.fleet import (
    DaskMissingError,
    FleetFiles,
    default_jobs,
    expand,
    fleet_table,
    is_pattern,
    run_dask,
    run_pool,
    summary_rows,
)
from funnelpilot.replay.output import UNITS, summary_table
from funnelpilot.replay.pipeline import ReplayOptions, replay_log, unique_stems
from funnelpilot.replay.readers import FORMATS
from funnelpilot.replay.record import ReplayError
from funnelpilot.replay.segments import SEGMENT_CHOICES
from funnelpilot.replay.suggest import suggested_config

PROG = "funnelpilot replay"
RATE_RANGE_HZ = (1.0, 2000.0)


def add_command(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``replay`` on the ``funnelpilot`` subparsers; returns the new parser."""
    p = subparsers.add_parser(
        "replay",
        help="replay telemetry logs (tlog, ULog, DataFlash) through the USDE",
        description="Replay telemetry logs through the unknown-system-dynamics estimator (docs/replay.md).",
    )
    p.add_argument(
        "logs",
        nargs="+",
        metavar="LOG",
        help="a .tlog, .ulg or .bin log (several give one table), a folder or a glob pattern of logs (a fleet)",
    )
    p.add_argument("--format", default="auto", choices=("auto",) + FORMATS, help="log format (default: by magic)")
    p.add_argument("--config", default=None, help="config YAML for k, T_r, J and the funnel (default: bundled demo)")
    p.add_argument(
        "--out", default="replay-out", metavar="DIR", help="where CSVs and figures go (default: %(default)s)"
    )
    p.add_argument("--plot", action="store_true", help="write PNGs of attitude, rates, input, Delta_hat into --out")
    p.add_argument("--json", action="store_true", help="print the JSON summary instead of the table")
    p.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="resampling grid rate (default: 100 Hz)")
    p.add_argument("--what-if", action="store_true", help="also run the whole law over the logged states")
    p.add_argument(
        "--input",
        default="auto",
        choices=("auto", "rate_setpoint", "torque", "none"),
        help="which logged input to use (default: the rate setpoint where there is one)",
    )
    p.add_argument(
        "--target-error",
        type=float,
        default=DEFAULT_TARGET_ERROR,
        metavar="RAD_S2",
        help="target estimation error for the suggested k [rad/s^2] (default: %(default)s)",
    )
    p.add_argument(
        "--segments",
        default="airborne",
        choices=SEGMENT_CHOICES,
        help="which flight segments the figures, plots and suggestions use: the armed and airborne ones (default) or"
        " all (the whole log)",
    )
    p.add_argument(
        "--suggest-config",
        default=None,
        metavar="OUT.yaml",
        help="write a config for fly from the vehicle learned from the log (one log; docs/replay.md)",
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=None,
        metavar="N",
        help="replay the logs on N processes, a fleet (default for a folder or a glob: the cores)",
    )
    p.add_argument(
        "--dask",
        default=None,
        metavar="ADDRESS",
        help="replay the fleet on the Dask cluster at ADDRESS (local: a local cluster of --jobs workers)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_replay)
    return p


def _fail(message: str, status: int = 2) -> int:
    print(f"{PROG}: {message}", file=sys.stderr)
    return status


def _progress_bar(name: str, disabled: bool):
    try:
        from tqdm import tqdm
    except ImportError:  # tqdm is optional
        return None
    return tqdm(total=100, desc=name, unit="%", delay=1.0, file=sys.stderr, disable=disabled, leave=False)


def replay_one(path: str, options: ReplayOptions, no_progress: bool) -> dict[str, Any]:
    """``pipeline.replay_log`` with a progress bar; raises ReplayError for a bad log, OSError for outputs."""
    bar = _progress_bar(Path(path).name, no_progress)

    def progress(fraction: float) -> None:
        if bar is not None:
            bar.update(max(int(80 * fraction) - bar.n, 0))

    try:
        entry = replay_log(path, options, progress)
        if bar is not None:
            bar.update(100 - bar.n)
        return entry
    finally:
        if bar is not None:
            bar.close()


def cmd_replay(args: argparse.Namespace) -> int:
    """The ``replay`` subcommand; returns the exit status."""
    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        return _fail(f"config error: {exc}")
    try:
        check_output_dir(args.out, "--out")
        if args.plot:
            require_matplotlib("--plot")
    except PlotError as exc:
        return _fail(str(exc))
    lo, hi = RATE_RANGE_HZ
    if not (lo <= args.rate <= hi):
        return _fail(f"--rate must lie in [{lo:g}, {hi:g}] Hz, got {args.rate:g}")
    if args.jobs is not None and args.jobs < 1:
        return _fail(f"--jobs must be at least 1, got {args.jobs}")
    try:
        Settings.from_config(cfg, args.target_error)
    except ValueError as exc:
        return _fail(str(exc))
    options = ReplayOptions(
        cfg=cfg,
        out=args.out,
        fmt=args.format,
        rate_hz=args.rate,
        input_kind=args.input,
        segments=args.segments,
        target_error_rad_s2=args.target_error,
        plot=args.plot,
        what_if=args.what_if,
    )
    fleet = args.jobs is not None or args.dask is not None
    fleet = fleet or any(os.path.isdir(a) or is_pattern(a) for a in args.logs)
    if args.suggest_config is not None and (fleet or len(args.logs) != 1):
        return _fail(f"--suggest-config learns from one log, got {'a fleet' if fleet else len(args.logs)}")
    if fleet:
        return cmd_fleet(args, options)
    options = dataclasses.replace(options, stems=unique_stems(args.logs))
    entries, errors = [], []
    for path in args.logs:
        try:
            entries.append(replay_one(path, options, args.no_progress))
        except ReplayError as exc:
            errors.append({"path": path, "error": str(exc)})
            _fail(str(exc))
        except OSError as exc:
            return _fail(f"{path}: cannot write the outputs to {args.out}: {exc.strerror or exc}", 1)
        except Exception as exc:  # a log no reader anticipated: one line, never a traceback
            errors.append({"path": path, "error": f"{type(exc).__name__}: {exc}"})
            _fail(f"{path}: cannot replay this log ({type(exc).__name__}: {exc})")
    if args.suggest_config is not None and entries:
        try:
            write_suggestion(args.suggest_config, args.config, cfg, entries[0])
        except OSError as exc:
            return _fail(f"--suggest-config {args.suggest_config}: cannot write it: {exc.strerror or exc}", 1)
        entries[0]["suggested_config"] = args.suggest_config
    if args.json:
        print(jsonout.dumps({"logs": entries, "errors": errors, "units": UNITS}))
    elif entries:
        print(summary_table(entries))
        for e in entries:
            written = [e["csv"]] + e.get("plots", [])
            print(f"wrote {', '.join(written)}")
    return 2 if errors else 0


def _fleet_progress(total: int, disabled: bool):
    """A progress bar over the logs (tqdm), or None (then a line per log unless ``disabled``)."""
    if disabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # tqdm is optional
        return None
    return tqdm(total=total, desc="logs", unit="log", file=sys.stderr, leave=False)


def cmd_fleet(args: argparse.Namespace, options: ReplayOptions) -> int:
    """A fleet replay (fleet.py): the logs on --jobs processes or a --dask cluster, a row per log and segment."""
    paths, missing = expand(args.logs)
    options = dataclasses.replace(options, stems=unique_stems(paths))
    jobs = args.jobs or default_jobs()
    try:
        files = FleetFiles(args.out, len(paths) + len(missing))
    except OSError as exc:
        return _fail(f"cannot write the fleet table to {args.out}: {exc.strerror or exc}", 1)
    bar = _fleet_progress(len(paths), args.no_progress)
    done = [0]

    def say(text: str) -> None:
        if bar is not None:
            bar.write(f"{PROG}: {text}", file=sys.stderr)
        else:
            print(f"{PROG}: {text}", file=sys.stderr)

    def on_done(index: int, result: dict[str, Any]) -> None:
        files.add(index, result)
        done[0] += 1
        if "error" in result:
            say(
                result["error"]
                if result["error"].startswith(result["path"])
                else f"{result['path']}: {result['error']}"
            )
        if bar is not None:
            bar.set_postfix_str(Path(result["path"]).name, refresh=False)
            bar.update(1)
        elif not args.no_progress:
            print(f"{PROG}: [{done[0]}/{len(paths)}] {result['path']}", file=sys.stderr)

    for k, err in enumerate(missing):
        say(f"{err['path']}: {err['error']}")
        files.add(len(paths) + k, err)
    try:
        if args.dask is not None:
            results = run_dask(paths, options, args.dask, jobs, on_done)
        else:
            results = run_pool(paths, options, jobs, on_done)
    except DaskMissingError as exc:
        return _fail(str(exc))
    finally:
        if bar is not None:
            bar.close()
        files.close()
    results += missing
    if args.json:
        for r in results:
            for row in summary_rows(r):
                print(jsonout.dumps(row))
    else:
        print(fleet_table(results))
        print(f"wrote {files.csv_path}, {files.jsonl_path} and a CSV per log in {args.out}")
    return 2 if any("error" in r for r in results) else 0


def write_suggestion(out: str, config: str | None, cfg: dict[str, Any], entry: dict[str, Any]) -> None:
    """Write ``--suggest-config``'s file (suggest.py) after checking that it validates as a config."""
    data, name, source = read_config_data(config)
    text = suggested_config(data, source, cfg, entry)
    validate(yaml.safe_load(text), Path(out).stem)  # a ConfigError here is a bug of the writer: let it show
    Path(out).write_text(text)


def main(argv: list[str] | None = None) -> int:
    """``python -m funnelpilot.replay``: the replay command on its own (same options)."""
    parser = argparse.ArgumentParser(prog="funnelpilot")
    sub = parser.add_subparsers(dest="command", required=True)
    add_command(sub)
    args = parser.parse_args(["replay", *(sys.argv[1:] if argv is None else argv)])
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return _fail("interrupted", 130)
