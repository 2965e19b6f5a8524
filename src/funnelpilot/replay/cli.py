"""``funnelpilot replay LOG [LOG ...]``: wiring only (read, estimate, write); the math is in estimate.py.

Exit status: 0 every log replayed; 2 bad usage, a bad config or a log that cannot be replayed (missing, unknown
format, truncated or damaged beyond reading, no attitude); 1 the outputs could not be written. Each bad log gets
one line on stderr; the others are still replayed and summarised.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import yaml

from funnelpilot import jsonout
from funnelpilot.config import ConfigError, load_config, read_config_data, validate
from funnelpilot.plots import PlotError, check_output_dir, require_matplotlib
from funnelpilot.replay.estimate import DEFAULT_TARGET_ERROR, Settings, estimate
from funnelpilot.replay.output import UNITS, out_stem, summary_entry, summary_table, write_csv, write_figures
from funnelpilot.replay.readers import FORMATS, read_log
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
    p.add_argument("logs", nargs="+", metavar="LOG", help="a .tlog, .ulg or .bin log (several give one table)")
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


def replay_one(path: str, args: argparse.Namespace, cfg: dict[str, Any], settings: Settings) -> dict[str, Any]:
    """Read, estimate and write one log; returns its summary entry. Raises ReplayError for a bad log."""
    bar = _progress_bar(Path(path).name, args.no_progress)

    def progress(fraction: float) -> None:
        if bar is not None:
            bar.update(max(int(80 * fraction) - bar.n, 0))

    try:
        record = read_log(path, args.format, args.rate, args.input, progress, args.segments)
        law = None
        if args.what_if:
            from funnelpilot.scenario import build_law

            law = build_law(cfg)
        est = estimate(record, settings, law)
        progress(1.0)
        entry = summary_entry(record, est)
        out = Path(args.out)
        entry["csv"] = str(write_csv(record, est, out / f"{out_stem(record)}.csv"))
        if args.plot:
            entry["plots"] = [str(p) for p in write_figures(record, est, out)]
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
    try:
        settings = Settings.from_config(cfg, args.target_error)
    except ValueError as exc:
        return _fail(str(exc))
    if args.suggest_config is not None and len(args.logs) != 1:
        return _fail(f"--suggest-config learns from one log, got {len(args.logs)}")
    entries, errors = [], []
    for path in args.logs:
        try:
            entries.append(replay_one(path, args, cfg, settings))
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
