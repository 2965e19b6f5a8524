"""The ``funnelpilot`` command: ``sim``, ``fly``, ``demo`` and ``replay``. Wiring only; no math here.

Exit status: 0 success, 1 a run that failed (the funnel did not hold is not a failure), 2 bad usage or config.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from funnelpilot import jsonout
from funnelpilot.config import ConfigError, load_config
from funnelpilot.metrics import AXES
from funnelpilot.plots import PlotError, checked_plot_dir, write_plots
from funnelpilot.scenario import CONTROLLERS, build_controller


def _fmt(x: Any, spec: str) -> str:
    return "-" if x is None else format(x, spec)


ROWS = (
    ("Convergence time [s]", "convergence_time_s", ".3f"),
    ("Tracking precision, std [deg]", "tracking_std_deg", ".4f"),
    ("Tracking RMS [deg]", "tracking_rms_deg", ".4f"),
    ("IAE of u [deg/s]", "iae_u_deg_s", ".2f"),
    ("Funnel max |e|/theta_b", "funnel_max_ratio", ".3f"),
)


def comparison_table(summary: dict[str, Any]) -> str:
    """A Table-2-style table: one column per controller, rows per index and axis."""
    names = list(summary["controllers"])
    width = max(12, *(len(n) + 2 for n in names))
    head = f"{'Index':<32}{'axis':<7}" + "".join(f"{n:>{width}}" for n in names)
    lines = [f"scenario: {summary['scenario']}", head, "-" * len(head)]
    for title, key, spec in ROWS:
        for i, axis in enumerate(AXES):
            label = title if i == 0 else ""
            cells = "".join(f"{_fmt(summary['controllers'][n]['axes'][axis][key], spec):>{width}}" for n in names)
            lines.append(f"{label:<32}{axis:<7}{cells}")
    held = "".join(f"{('yes' if summary['controllers'][n]['funnel_held'] else 'NO'):>{width}}" for n in names)
    lines.append(f"{'Funnel held':<39}{held}")
    d = summary["definitions"]
    lines.append(
        f"(convergence: |e| stays below {d['convergence_threshold_deg']:g} deg; precision: std over "
        f"t in [{d['precision_window_s'][0]:g}, {d['precision_window_s'][1]:g}] s)"
    )
    return "\n".join(lines)


def cmd_sim(args: argparse.Namespace) -> int:
    from funnelpilot import sim

    cfg = load_config(args.config)
    checked_plot_dir(args.plot)
    names = list(CONTROLLERS) if args.compare else [args.controller]
    for name in names:  # refuse bad gains of any controller before anything runs
        build_controller(name, cfg)
    results = [sim.simulate(cfg, n, progress=not args.no_progress) for n in names]
    summary = sim.summary(cfg, results)

    def figures() -> list[Path]:
        from funnelpilot.plots import sim_figures

        return sim_figures(results, Path(args.plot))

    paths, plot_error = write_plots(figures, args.plot)
    if paths and not args.json:
        print(f"wrote {len(paths)} figures to {args.plot}")
    if args.json:
        print(jsonout.dumps(summary))
    else:
        print(comparison_table(summary))
    if plot_error:
        print(f"funnelpilot sim: {plot_error}", file=sys.stderr)
        return 1
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="funnelpilot",
        description="USDE-funnel attitude control (Gao et al. 2022): simulate it, fly a PX4 or ArduPilot vehicle "
        "with it over MAVLink, fly the bundled mock autopilot, replay telemetry logs through the estimator.",
        epilog="Exit status: 0 success, 1 a run that failed (a funnel that did not hold is not a failure), "
        "2 bad usage or config.",
    )
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser(
        "sim",
        help="run the offline simulator on a scenario config",
        description="Simulate a scenario config (the paper's Section 5 by default) with one controller or all "
        "(--compare: a Table-2-style table); --plot writes the paper's Figures 2-6 (docs/reproduction.md).",
    )
    s.add_argument("--config", default="paper", help="scenario YAML (default: the bundled paper scenario)")
    s.add_argument("--controller", default="usde-funnel", choices=CONTROLLERS)
    s.add_argument("--compare", action="store_true", help="run every controller and print a Table-2-style table")
    s.add_argument("--plot", metavar="DIR", help="write the paper's Figures 2-6 as PNG into DIR")
    s.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_sim)
    from funnelpilot import flycli
    from funnelpilot.replay.cli import add_command as add_replay_command

    flycli.add_commands(sub)
    add_replay_command(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"funnelpilot: config error: {exc}", file=sys.stderr)
        return 2
    except PlotError as exc:
        print(f"funnelpilot {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("funnelpilot: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
