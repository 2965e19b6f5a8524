"""The ``fly`` and ``demo`` commands: wiring of the config, the law, the MAVLink client and the bundled mock."""

from __future__ import annotations

import argparse
import contextlib
import copy
import csv
import gc
import json
import logging
import math
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from funnelpilot import jsonout, metrics
from funnelpilot.config import load_config
from funnelpilot.mavlink import ClientError, FlightResult, OffboardClient, OffboardSettings, StopReason
from funnelpilot.mavlink.flight import RATE_LIMIT_SETTLE_S, LinkError, Terminated, log_paths
from funnelpilot.mavlink.height import VerticalSettings
from funnelpilot.mavlink.signing import read_signing_key
from funnelpilot.plots import checked_plot_dir, write_plots
from funnelpilot.scenario import DEG, FunnelSpec, ReferenceSignal, build_law
from funnelpilot.vehicle.kinematics import body_to_euler_rates
from sitl_mock import process as mock_process
from sitl_mock.plants import PLANTS, RATE_LOOP_S, RIGID_BODY, require

#: Stop reasons that end a flight as planned (exit status 0).
CLEAN_STOPS = (StopReason.DURATION, StopReason.INTERRUPTED)


def flight_summary(result: FlightResult, cfg: dict[str, Any]) -> dict[str, Any]:
    """The ``flight`` object of ``fly --json``: per-axis figures against the configured funnel (restarted at
    each engagement, as the law's is: ``FunnelSpec.engaged_bound``), and the link."""
    out: dict[str, Any] = {
        "autopilot": result.autopilot,
        "stop_reason": str(result.stop_reason.value if hasattr(result.stop_reason, "value") else result.stop_reason),
        "message": result.message,
        "engaged": result.engaged,
        "steps": int(result.t.size),
        "widened_axes": result.widened_axes,
        "funnel_restarts": [int(x) for x in np.asarray(result.restarts).ravel()],
        "handback": result.handback,
        "warnings": list(result.warnings),
        "link": {
            "attitude_in": result.attitude_in,
            "commands_out": result.commands_out,
            "rejected": result.rejected,
            "out_of_order": result.out_of_order,
            "gaps": result.gaps,
            "rejected_by": dict(result.rejected_by),
            "ignored_peers": result.ignored_peers,
            "ignored_by": dict(result.ignored_by),
            "guarded_commands": result.guarded_commands,
            "reengaged": result.reengaged,
            "signed": result.signed,
            "unknown_messages": result.unknown_messages,
            "unknown_by_id": {str(k): v for k, v in sorted(result.unknown_by_id.items())},
            "attitude_rate_hz": round(result.attitude_rate_hz, 3),  # measured; float noise (249.99999999999997) off
            "latency_ms_median": result.latency_ms_median,
            "latency_ms_p99": result.latency_ms_p99,
        },
    }
    fraction, by_axis = result.rate_limited_fraction()  # non-finite -> null when printed (jsonout.strict)
    out["rate_limited_fraction"], out["rate_limited_by_axis"] = fraction, by_axis
    out["rate_limited_window_s"] = [RATE_LIMIT_SETTLE_S, float(result.t[-1])] if result.t.size else None
    out["interface"] = list(result.interface)
    out["vertical"] = dict(result.vertical)
    out["phases"] = list(result.phases)
    if result.t.size >= 2:
        m = cfg["metrics"]
        theta_b = FunnelSpec.from_config(cfg).engaged_bound(result.t, result.engaged_rows, result.theta_b)
        window = tuple(m["precision_window_s"]) if m["precision_window_s"] else None
        axes = metrics.axis_metrics(
            result.t, result.e, theta_b, result.u, None, m["convergence_threshold_deg"] * DEG, window
        )
        out["axes"], out["funnel_held"] = axes, metrics.funnel_held(axes)
        out["tracking_window_s"] = list(metrics.tracking_window(result.t, window))
    else:
        out["axes"], out["funnel_held"], out["tracking_window_s"] = {}, False, None
    return out


def tracking_line(flight: dict[str, Any]) -> str:
    """The tracking RMS of ``flight_summary`` over its window and over the whole flight, for the terminal."""
    lo, hi = flight["tracking_window_s"]
    window = ", ".join(f"{a} {flight['axes'][a]['tracking_rms_deg']:.3f}" for a in metrics.AXES)
    whole = ", ".join(f"{a} {flight['axes'][a]['tracking_rms_whole_deg']:.3f}" for a in metrics.AXES)
    return (
        f"tracking RMS [deg] over t = {lo:.2f}-{hi:.2f} s after engagement (metrics.precision_window_s; "
        f"default the second half): {window}; over the whole flight: {whole}"
    )


def funnel_line(flight: dict[str, Any]) -> str:
    """The verdict of ``flight_summary`` against the configured funnel (17), for the terminal."""
    ratios = ", ".join(f"{a} {flight['axes'][a]['funnel_max_ratio']:.2f}" for a in metrics.AXES)
    held = "yes" if flight["funnel_held"] else "NO"
    return f"funnel held: {held} (max |e|/theta_b against the configured funnel, started at each engagement: {ratios})"


#: Exit status of a usage, configuration or link-opening error (nothing was sent).
EXIT_USAGE = 2
#: Exit status of a flight that did not end as planned.
EXIT_FAILED = 1
#: Exit status of a run interrupted (Ctrl-C, SIGTERM) before it flew (the shell's 128 + SIGINT).
EXIT_INTERRUPTED = 130


def seconds(text: str, *, zero: bool = False, infinite: bool = False) -> float:
    """A number of seconds from the command line: > 0 (>= 0 with ``zero``), finite unless ``infinite``;
    argparse turns the ValueError into a usage error (exit status 2) naming the option."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if math.isnan(value) or (value == math.inf and not infinite) or value < 0 or (value == 0 and not zero):
        bound = ">= 0" if zero else "> 0"
        kind = "a number" if infinite else "a finite number"
        raise argparse.ArgumentTypeError(f"must be {kind} of seconds {bound}, got {text!r}")
    return value


def duration_s(text: str) -> float:
    """``--duration``: seconds > 0, or ``inf`` (until stopped)."""
    return seconds(text, infinite=True)


def wait_s(text: str) -> float:
    """``--reboot-wait``: seconds >= 0."""
    return seconds(text, zero=True)


def _raise_terminated(signum: int, _frame: Any) -> None:
    """SIGTERM handler: end the flight like Ctrl-C (hand back, summary, exit)."""
    raise Terminated(f"signal {signum}")


@contextlib.contextmanager
def sigterm_ends_flight():
    """Within the block, SIGTERM raises ``Terminated`` (a KeyboardInterrupt) instead of killing the process."""
    try:
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def cmd_fly(args: argparse.Namespace) -> int:
    if args.debug:
        logging.basicConfig(level=logging.DEBUG, format="%(name)s: %(message)s")
    cfg = load_config(args.config)
    duration = args.duration if args.duration is not None else cfg["scenario"]["duration_s"]
    overrides = {  # the options given override the config's offboard section
        "heartbeat_timeout_s": args.heartbeat_timeout,
        "ardupilot_mode": args.ardupilot_mode,
        "reboot_wait_s": args.reboot_wait,
        "force_arm": args.force_arm or None,
    }
    try:
        if args.log is not None:
            log_paths(args.log)  # refused now, before anything is sent
        key = read_signing_key(args.signing_key) if args.signing_key is not None else None
        law = build_law(cfg)
        ref = ReferenceSignal(cfg["scenario"]["reference_deg"])
        settings = OffboardSettings.from_config(cfg, **{k: v for k, v in overrides.items() if v is not None})
        vertical = vertical_settings(cfg, args)
        client = OffboardClient(args.url, settings, signing_key=key).open()
    except (ClientError, ValueError, TypeError) as exc:
        print(f"funnelpilot fly: {exc}", file=sys.stderr)
        return EXIT_USAGE
    gc.freeze()  # what set-up built lives until the end: keep the collector's full passes off it in flight
    try:
        with sigterm_ends_flight():
            result = client.fly(
                law, ref, duration, autopilot=args.autopilot, arm=args.arm, log_path=args.log, vertical=vertical
            )
    except LinkError as exc:
        print(f"funnelpilot fly: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except ClientError as exc:
        print(f"funnelpilot fly: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except Exception as exc:
        if args.debug:
            raise
        print(f"funnelpilot fly: internal error (run with --debug for the traceback): {exc!r}", file=sys.stderr)
        return EXIT_FAILED
    finally:
        client.close()
    flight = flight_summary(result, cfg)
    if args.json:
        print(jsonout.dumps({"flight": flight}))
    else:
        print(result.summary())
        if flight["axes"]:
            print(tracking_line(flight))
            print(funnel_line(flight))
    if result.stop_reason is StopReason.LAW_ERROR:
        print(f"funnelpilot fly: stopped: {result.message}", file=sys.stderr)
    return 0 if result.stop_reason in CLEAN_STOPS else EXIT_FAILED


def vertical_settings(cfg: dict[str, Any], args: argparse.Namespace) -> VerticalSettings:
    """The config's ``vertical`` section with ``--takeoff M`` and ``--land`` over it."""
    overrides: dict[str, Any] = {}
    if args.takeoff is not None:
        overrides["takeoff_m"] = args.takeoff
    if args.land:
        overrides["land"] = True
    return VerticalSettings.from_config(cfg, **overrides)


def takeoff_m(text: str) -> float:
    """``--takeoff M``: a height above the ground, 0 < M <= 500 [m]."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a height in metres, got {text!r}") from None
    if not (0.0 < value <= 500.0):
        raise argparse.ArgumentTypeError(f"must be a height in (0, 500] m, got {text}")
    return value


#: The demo on an outside plant: the take-off height [m] where the config's ``vertical.takeoff_m`` is unset, and the
#: mock's sim seconds per wall second while the client sends nothing (the autopilot's own take-off and landing;
#: lockstep paces the rest)
DEMO_TAKEOFF_M = 5.0
DEMO_WALL_SPEED = 10.0


def whole_vehicle(cfg: dict[str, Any], flavor: str, plant: str) -> tuple[dict[str, Any], VerticalSettings]:
    """The demo's config and flight phases on the outside plant ``plant``: the vehicle's own rate-loop time
    constant (``sitl_mock.plants.RATE_LOOP_S``, as a user configures the T_r identified on a vehicle), a take-off
    from the ground to ``vertical.takeoff_m`` (``DEMO_TAKEOFF_M`` if unset) and a landing at the end."""
    cfg = copy.deepcopy(cfg)
    cfg["offboard"]["rate_loop_time_constant_s"] = list(RATE_LOOP_S[plant][flavor])
    takeoff = cfg["vertical"]["takeoff_m"] or DEMO_TAKEOFF_M
    return cfg, VerticalSettings.from_config(cfg, takeoff_m=takeoff, land=True)


def _start_mock(
    flavor: str, port: int, cfg: dict[str, Any], tmp: Path, how: str = "exec", plant: str | None = None
) -> subprocess.Popen | mock_process.ForkedMock:
    """The mock flying ``cfg``, handed over as JSON (the config the client validated, read without PyYAML), its
    CSV log at ``tmp``/mock.csv; ``how``: "exec" (``python -m sitl_mock``) or "fork" (this process forked, if it
    runs a single thread; else as "exec"); ``plant``: the mock's ``--plant`` (None: the config's ``mock.plant``);
    on an outside plant the mock's wall clock runs at ``DEMO_WALL_SPEED`` while the client is silent."""
    scenario = tmp / "scenario.json"
    scenario.write_text(json.dumps(cfg))
    extra = ["--log", str(tmp / "mock.csv"), "--config", str(scenario)]
    if plant is not None:
        extra += ["--plant", plant]
    if (cfg["mock"]["plant"] if plant is None else plant) != RIGID_BODY:
        extra += ["--speed", f"{DEMO_WALL_SPEED:g}"]
    try:
        if how == "fork" and mock_process.can_fork():  # else (threads running) a new interpreter, as "exec"
            return mock_process.start_forked(flavor, port, *extra)
        return mock_process.start(flavor, port, *extra)
    except RuntimeError as exc:
        raise ClientError(str(exc)) from None


def flown_delta(result: FlightResult, mock_csv: Path) -> np.ndarray | None:
    """The Delta the USDE saw in flight, from the mock's own record: d/dt(Gamma omega) - u_applied (T, 3)."""
    try:
        with open(mock_csv, newline="") as f:
            rows = list(csv.reader(f))
    except OSError:
        return None
    if len(rows) < 3 or result.t.size < 3:
        return None
    head = rows[0]
    data = np.array([[float(x) for x in r[: len(head)]] for r in rows[1:]])
    col = {name: i for i, name in enumerate(head)}
    t = data[:, col["t_s"]]
    euler = data[:, [col["roll_rad"], col["pitch_rad"], col["yaw_rad"]]].T
    rates = data[:, [col["p_rad_s"], col["q_rad_s"], col["r_rad_s"]]].T
    omega2 = body_to_euler_rates(euler, rates).T
    t_abs = result.t + result.t0_s
    dt = np.median(np.diff(result.t))
    before = np.stack([np.interp(t_abs, t, omega2[:, i]) for i in range(3)], axis=1)
    after = np.stack([np.interp(t_abs + dt, t, omega2[:, i]) for i in range(3)], axis=1)
    return (after - before) / dt - result.u


def demo_figures(result: FlightResult, delta: np.ndarray | None, cfg: dict[str, Any], out: Path) -> list[Path]:
    """Attitude vs reference, error inside the funnel, Delta vs Delta_hat, rate commands (PNG, degrees)."""
    from funnelpilot.plots import _plt, _save, _three, funnel_figure

    plt = _plt()
    out.mkdir(parents=True, exist_ok=True)
    t = result.t
    paths = []
    fig, axs = _three(plt, "demo - attitude vs reference (flown over MAVLink)")
    for i, ax in enumerate(axs):
        ax.plot(t, result.reference[:, i] / DEG, "k--", lw=1, label="reference")
        ax.plot(t, result.euler[:, i] / DEG, lw=1.2, label=metrics.AXES[i])
        ax.set_ylabel(f"{metrics.AXES[i]} [deg]")
        ax.legend(loc="upper right", fontsize=8)
    paths.append(_save(fig, out / "demo_attitude.png"))
    plt.close(fig)
    theta_b = np.repeat(FunnelSpec.from_config(cfg).bound(t)[:, None], 3, axis=1)
    paths.append(funnel_figure(t, result.e, theta_b, out / "demo_funnel.png", "demo - errors inside the funnel"))
    fig, axs = _three(plt, "demo - Delta (flown: d/dt(Gamma omega) - u) vs USDE Delta_hat")
    for i, ax in enumerate(axs):
        if delta is not None:
            ax.plot(t, delta[:, i] / DEG, "k", lw=0.8, label="Delta (from the mock's record)")
        ax.plot(t, result.delta_hat[:, i] / DEG, "r--", lw=1, label="Delta_hat")
        ax.set_ylabel(f"{metrics.AXES[i]} [deg/s^2]")
        ax.legend(loc="upper right", fontsize=8)
    paths.append(_save(fig, out / "demo_disturbance.png"))
    plt.close(fig)
    fig, axs = _three(plt, "demo - body-rate commands sent (SET_ATTITUDE_TARGET)")
    for i, ax in enumerate(axs):
        ax.plot(t, result.omega_sp[:, i] / DEG, lw=1)
        ax.set_ylabel(f"{'pqr'[i]}_sp [deg/s]")
    paths.append(_save(fig, out / "demo_rate_commands.png"))
    plt.close(fig)
    if result.height.shape[0] > 1 and np.ptp(result.height[:, 1]) > 0:  # the height law flew a plant that moves
        paths.append(height_figure(result, out / "demo_height.png"))
    return paths


def height_figure(result: FlightResult, path: Path) -> Path:
    """The height law's flight: height and reference [m], the error inside its funnel [m], the thrust sent;
    against the time since engagement [s]."""
    from funnelpilot.plots import _plt, _save, _three

    plt = _plt()
    rows = result.height
    t = rows[:, 0] - result.t0_s
    fig, axs = _three(plt, "demo - the height held by the client (LOCAL_POSITION_NED)")
    axs[0].plot(t, rows[:, 2], "k--", lw=1, label="reference")
    axs[0].plot(t, rows[:, 1], lw=1.2, label="height")
    axs[0].set_ylabel("height [m]")
    axs[0].legend(loc="upper right", fontsize=8)
    axs[1].fill_between(t, -rows[:, 4], rows[:, 4], color="0.9", label="funnel")
    axs[1].plot(t, rows[:, 3], lw=1.2, label="e")
    axs[1].set_ylabel("e [m]")
    axs[1].legend(loc="upper right", fontsize=8)
    axs[2].plot(t, rows[:, 7], lw=1)
    axs[2].set_ylabel("thrust [0..1]")
    axs[2].set_xlabel("t since engagement [s]")
    saved = _save(fig, path)
    plt.close(fig)
    return saved


def side_by_side(flight: dict[str, Any], offline: dict[str, Any]) -> str:
    """Per-axis figures of the flight beside the offline simulation's."""
    keys = (
        ("tracking RMS [deg]", "tracking_rms_deg", ".4f"),
        ("RMS, whole run [deg]", "tracking_rms_whole_deg", ".4f"),
        ("tracking std [deg]", "tracking_std_deg", ".4f"),
        ("convergence time [s]", "convergence_time_s", ".2f"),
        ("max |e|/theta_b", "funnel_max_ratio", ".3f"),
    )
    lines = [f"{'':24}{'axis':<7}{'flown (MAVLink)':>17}{'offline (torque)':>18}"]
    for title, key, spec in keys:
        for i, axis in enumerate(metrics.AXES):
            a, b = flight["axes"].get(axis, {}).get(key), offline["axes"][axis][key]
            fa = "-" if a is None else format(a, spec)
            fb = "-" if b is None else format(b, spec)
            lines.append(f"{title if i == 0 else '':<24}{axis:<7}{fa:>17}{fb:>18}")
    lines.append(f"{'funnel held':<31}{str(flight['funnel_held']):>17}{str(offline['funnel_held']):>18}")
    flown, sim = (_span(x.get("tracking_window_s")) for x in (flight, offline))
    lines.append(
        f"(tracking RMS and std over t = {flown} flown, {sim} offline, from the start of control; whole: every step)"
    )
    return "\n".join(lines)


def _span(window: list[float] | None) -> str:
    return "-" if window is None else f"{window[0]:.2f}-{window[1]:.2f} s"


def _factor(value: float | None) -> str:
    return "-" if value is None else f"{value:.0f}x"


def cmd_demo(args: argparse.Namespace) -> int:
    if args.mock_start == "fork" and not mock_process.FORK_START:
        print(f"funnelpilot demo: --mock-start fork works on Linux only, not on {sys.platform}", file=sys.stderr)
        return 2
    cfg = load_config(args.config)
    plant = cfg["mock"]["plant"] if args.plant is None else args.plant
    require(plant, "mock.plant" if args.plant is None else "--plant")
    cfg["mock"]["plant"] = plant  # the one plant: the mock reads it from the config it is handed
    vertical = None  # the rigid body: a vehicle on a test rig, armed in the air, no height to hold
    if plant != RIGID_BODY:
        cfg, vertical = whole_vehicle(cfg, args.flavor, plant)
    duration = args.duration if args.duration is not None else cfg["scenario"]["duration_s"]
    checked_plot_dir(args.plot)  # PlotError: refused by main, status 2
    try:
        if args.log is not None:
            log_paths(args.log)
    except ClientError as exc:
        print(f"funnelpilot demo: {exc}", file=sys.stderr)
        return EXIT_USAGE
    with sigterm_ends_flight():
        return _demo(args, cfg, duration, vertical)


def _demo(args: argparse.Namespace, cfg: dict[str, Any], duration: float, vertical: VerticalSettings | None) -> int:
    """``cmd_demo`` within its SIGTERM handler: fly the mock, then the offline run, then the figures."""
    from funnelpilot import sim

    with tempfile.TemporaryDirectory(prefix="funnelpilot-demo-") as tmp:
        mock_csv = Path(tmp) / "mock.csv"
        client = OffboardClient("udpin:127.0.0.1:0", cfg).open()
        law, reference = build_law(cfg), ReferenceSignal(cfg["scenario"]["reference_deg"])  # ready before the link
        gc.freeze()  # as in cmd_fly: a full collection in flight stalled the loop for 15 ms once a demo
        wall0 = time.perf_counter()  # the demo's wall time: from starting the mock to its exit
        try:
            mock = _start_mock(args.flavor, client.local_address()[1], cfg, Path(tmp), args.mock_start)
            try:
                result = client.fly(law, reference, duration, arm=True, log_path=args.log, vertical=vertical)
            finally:
                mock_line = mock_process.stop(mock)
        finally:
            client.close()
        wall = time.perf_counter() - wall0
        delta = flown_delta(result, mock_csv)
        sim_s = float(result.t[-1]) if result.t.size else 0.0
        # the offline run of the time flown (all of it after a Ctrl-C); a second signal skips it, keeping the flight
        offline_s = duration if result.stop_reason is StopReason.DURATION else sim_s
        offline, offline_note = None, "no time flown"
        if offline_s > 0:
            offline_cfg = json.loads(json.dumps(cfg))
            offline_cfg["scenario"]["duration_s"] = offline_s
            try:
                offline = sim.summary(offline_cfg, [sim.simulate(offline_cfg, "usde-funnel")])
            except KeyboardInterrupt:  # Ctrl-C or SIGTERM (Terminated) during the offline run
                offline_note = "interrupted"
    flight = flight_summary(result, cfg)
    plant = cfg["mock"]["plant"]
    flight["plant"], flight["rate_loop_time_constant_s"] = plant, cfg["offboard"]["rate_loop_time_constant_s"]
    flight["wall_s"], flight["speedup_vs_realtime"] = wall, (sim_s / wall if wall > 0 else None)
    # the real-time factor of the flying itself: without the mock's start-up, the handshake and the hand-back
    engaged_sim_s = float(result.t[-1] - result.t[0]) if result.t.size > 1 else 0.0
    engaged_wall = result.engaged_wall_s
    flight["engaged_wall_s"] = engaged_wall if math.isfinite(engaged_wall) else None
    flight["engaged_speedup_vs_realtime"] = engaged_sim_s / engaged_wall if engaged_wall > 0 else None
    tail = result.t > 1.0
    if delta is not None and tail.any():  # after the USDE's start-up; a shorter flight has no such figure
        err = delta[tail] - result.delta_hat[tail]
        flight["delta_estimation_rms_deg_s2"] = [float(x) for x in np.sqrt(np.mean(err**2, axis=0)) / DEG]
    paths, plot_error = write_plots(lambda: demo_figures(result, delta, cfg, Path(args.plot)), args.plot)
    if args.json:
        print(jsonout.dumps({"flight": flight, "offline": offline}))
    else:
        print(f"funnelpilot demo: the USDE-funnel law flew the {args.flavor} mock over loopback UDP (lockstep)")
        if vertical is not None:
            t_r = "/".join(f"{x:g}" for x in cfg["offboard"]["rate_loop_time_constant_s"])
            print(
                f"plant {plant}: from the ground, a take-off to {vertical.takeoff_m:g} m and a landing; the vehicle's "
                f"own rate-loop T_r {t_r} s (roll/pitch/yaw, sitl_mock.plants.RATE_LOOP_S)"
            )
        print(result.summary())
        print(
            f"{sim_s:.1f} s flown in {wall:.2f} s wall, the mock's start-up included "
            f"({flight['speedup_vs_realtime']:.0f}x real time; {_factor(flight['engaged_speedup_vs_realtime'])} "
            f"while engaged); mock: {mock_line}"
        )
        if offline is not None:
            if vertical is not None:
                print("(offline: the config's rigid-body model of eq. (1), not the plant flown: for reference)")
            print(side_by_side(flight, offline["controllers"]["usde-funnel"]))
        else:
            print(f"offline comparison skipped ({offline_note})")
        if "delta_estimation_rms_deg_s2" in flight:
            rms = ", ".join(f"{x:.3f}" for x in flight["delta_estimation_rms_deg_s2"])
            print(f"USDE: RMS of Delta - Delta_hat after 1 s (roll, pitch, yaw) [deg/s^2]: {rms}")
        if paths:
            print(f"wrote {len(paths)} figures to {args.plot}")
    if plot_error:
        print(f"funnelpilot demo: {plot_error}", file=sys.stderr)
    if result.stop_reason is StopReason.INTERRUPTED and not result.engaged:
        return EXIT_INTERRUPTED  # a Ctrl-C before control engaged: nothing was flown, and nothing failed
    return 0 if result.stop_reason in CLEAN_STOPS and result.engaged and not plot_error else 1


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register ``fly`` and ``demo``."""
    f = sub.add_parser(
        "fly",
        help="fly a PX4 or ArduPilot vehicle (or SITL) over MAVLink with the law",
        description="Read ATTITUDE, run the USDE-funnel law, stream SET_ATTITUDE_TARGET body rates and thrust "
        "(PX4: OFFBOARD; ArduPilot: GUIDED_NOGPS or GUIDED); stop on stale telemetry, a mode change or Ctrl-C and "
        "hand the vehicle back (docs/flying.md).",
    )
    f.add_argument("--url", required=True, help="pymavlink URL, e.g. udpin:0.0.0.0:14540 (PX4 offboard port)")
    f.add_argument("--autopilot", default="auto", choices=("auto", "px4", "ardupilot"))
    f.add_argument("--config", default=None, help="scenario YAML (default: the bundled demo scenario)")
    f.add_argument(
        "--duration",
        type=duration_s,
        default=None,
        metavar="S",
        help="seconds of control, or inf: until stopped (default: scenario.duration_s)",
    )
    f.add_argument(
        "--log",
        default=None,
        metavar="FILE",
        help="write a .tlog of all traffic to FILE and the controller's internals beside it (f.tlog: f.csv)",
    )
    f.add_argument("--arm", action="store_true", help="arm the vehicle before engaging (props spin!)")
    f.add_argument("--force-arm", action="store_true", help="arm with the autopilot's force code (skips checks)")
    f.add_argument(
        "--ardupilot-mode",
        default=None,
        choices=("guided-nogps", "guided"),
        help="ArduPilot mode to fly in (default: offboard.ardupilot_mode, guided-nogps)",
    )
    f.add_argument(
        "--heartbeat-timeout",
        type=seconds,
        default=None,
        metavar="S",
        help="wait this long for the autopilot's HEARTBEAT (default: offboard.heartbeat_timeout_s, 10 s)",
    )
    f.add_argument("--json", action="store_true", help="print the flight's figures as one JSON object")
    f.add_argument(
        "--takeoff",
        type=takeoff_m,
        default=None,
        metavar="M",
        help="on the ground, take off to M metres first (the autopilot's own take-off where it has a position "
        "estimate, else the client's; vertical.takeoff_by); without it the client does not engage on the ground",
    )
    f.add_argument(
        "--land", action="store_true", help="at the end, land (the autopilot's LAND mode) and wait for the disarm"
    )
    f.add_argument(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing: FILE holds the 32-byte secret key (sign outgoing, refuse unsigned incoming)",
    )
    f.add_argument("--debug", action="store_true", help="debug logging; show tracebacks of internal errors")
    f.add_argument(
        "--reboot-wait",
        type=wait_s,
        default=None,
        metavar="S",
        help="after telemetry is lost, wait S seconds (silent) for the autopilot to come back rebooted and engage "
        "again (default: offboard.reboot_wait_s, 0: stop at once)",
    )
    f.set_defaults(func=cmd_fly)
    d = sub.add_parser(
        "demo",
        help="fly the bundled mock autopilot over loopback UDP in lockstep",
        description="Start the bundled mock autopilot (sitl_mock) in lockstep, fly it with the law over loopback "
        "UDP, and print the flight's figures beside the offline simulator's on the same plant.",
    )
    d.add_argument("--flavor", default="px4", choices=("px4", "ardupilot"))
    d.add_argument("--config", default=None, help="scenario YAML (default: the bundled demo scenario)")
    d.add_argument(
        "--plant",
        choices=PLANTS,
        default=None,
        help="the plant the mock flies (default: the config's mock.plant, rigid-body; jsbsim-f450: JSBSim's F450, "
        "the 'plant' extra)",
    )
    d.add_argument("--duration", type=seconds, default=None, metavar="S", help="seconds (default: scenario.duration_s)")
    d.add_argument("--plot", metavar="DIR", default=None, help="write the demo's figures as PNG into DIR")
    d.add_argument(
        "--log", default=None, metavar="FILE", help="also write the flight's .tlog to FILE and its CSV (f.tlog: f.csv)"
    )
    d.add_argument("--json", action="store_true", help="print {flight, offline} as one JSON object")
    d.add_argument(
        "--mock-start",
        choices=("fork", "exec"),
        default="fork" if mock_process.FORK_START else "exec",
        help="start the mock by forking this process (Linux; the default there) or as a new python -m sitl_mock "
        "(elsewhere)",
    )
    d.set_defaults(func=cmd_demo)
