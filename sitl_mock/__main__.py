"""``python -m sitl_mock --flavor px4|ardupilot ...``: run the mock autopilot (see docs/mock.md)."""

from __future__ import annotations

import argparse
import copy
import dataclasses
import gc
import signal
import sys

from funnelpilot.config import ConfigError, load_config, parse_yaml, validate
from funnelpilot.expressions import ExpressionError
from sitl_mock.params import ParamTable, problem, unknown
from sitl_mock.plants import PLANTS, require
from sitl_mock.server import Address, MockServer, ServerOptions, parse_address, read_signing_key
from sitl_mock.settings import ARDUPILOT, FLAVORS, PX4, settings_from_config
from sitl_mock.vehicle import MockVehicle, default_params

#: Default (bind, target) per flavour: PX4 SITL's offboard/API link; ArduPilot SITL's usual GCS output.
DEFAULT_ADDRESSES = {
    PX4: ("0.0.0.0:14580", "127.0.0.1:14540"),
    ARDUPILOT: ("127.0.0.1:14555", "127.0.0.1:14550"),
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sitl_mock",
        description="A pure-Python mock PX4 / ArduPilot autopilot: attitude dynamics over MAVLink 2 on UDP.",
    )
    p.add_argument("--flavor", choices=FLAVORS, default=PX4, help="autopilot to imitate (default px4)")
    p.add_argument("--config", default=None, help="scenario YAML (default: the bundled demo config)")
    p.add_argument(
        "--plant",
        choices=PLANTS,
        default=None,
        help="the plant flown (default: the config's mock.plant, rigid-body); jsbsim-f450 needs the 'plant' extra",
    )
    clock = p.add_mutually_exclusive_group()
    clock.add_argument("--lockstep", action="store_true", help="step only when the client answers each ATTITUDE")
    clock.add_argument("--realtime", action="store_true", help="step on the wall clock (the default)")
    p.add_argument("--speed", type=float, default=1.0, help="sim seconds per wall second on the wall clock")
    p.add_argument("--bind", default=None, help="HOST:PORT to listen on (port 0: any free port)")
    p.add_argument("--target", default=None, help="HOST:PORT to send telemetry to ('none': only the last sender)")
    p.add_argument("--duration", type=float, default=None, help="stop after this much sim time [s]")
    p.add_argument("--log", default=None, help="CSV file of what was flown, one row per physics step")
    p.add_argument(
        "--latency-log",
        default=None,
        metavar="FILE",
        help="CSV of the client's loop latency: each ATTITUDE sent -> the SET_ATTITUDE_TARGET carrying its time",
    )
    p.add_argument("--sysid", type=int, default=1, help="MAVLink system id (default 1)")
    p.add_argument(
        "--param", action="append", default=[], metavar="NAME=VALUE", help="set a parameter at boot (repeatable)"
    )
    p.add_argument("--armed", action="store_true", help="boot armed (for clients that never arm)")
    p.add_argument(
        "--mock",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a mock: config key, e.g. loss_ratio=0.1, outage_start_s=3 (repeatable; see docs/mock.md)",
    )
    p.add_argument(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing: FILE holds the 32-byte secret; sign what is sent, reject unsigned/badly signed input",
    )
    p.add_argument(
        "--accept-any-peer",
        action="store_true",
        help="obey setpoints, arming and mode changes from any sender (default: only the client it armed for)",
    )
    return p


def parse_params(items: list[str], known: ParamTable | None = None, flavor: str = "") -> dict[str, float]:
    """["NAME=VALUE", ...] -> {NAME: VALUE} (names upper-cased, the last of a name kept); with ``known`` (the
    flavour's table, ``default_params``) the names and values are checked against their declarations. ValueError
    naming the item."""
    out = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip().upper()
        if not sep or not name:
            raise ValueError(f"--param expects NAME=VALUE, got {item!r}")
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"--param {item}: {text.strip()!r} is not a number") from None
        if known is not None:
            spec = known.specs.get(name)
            if spec is None:
                raise ValueError(f"--param {item}: {unknown(flavor, name, known.specs)}")
            why = problem(spec, value)
            if why is not None:
                raise ValueError(f"--param {item}: {why}")
        out[name] = value
    return out


def parse_cli_address(option: str, text: str) -> Address:
    """``parse_address`` of an option's HOST:PORT; ValueError naming the option."""
    try:
        return parse_address(text)
    except ValueError:
        raise ValueError(f"{option}: expected HOST:PORT, got {text!r}") from None


def parse_mock_overrides(items: list[str]) -> dict[str, object]:
    """["KEY=VALUE", ...] -> {KEY: VALUE} with VALUE read as YAML (0.1, null, true); raises ValueError."""
    out: dict[str, object] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--mock expects KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = parse_yaml(value, f"--mock {key.strip()}")
        except ConfigError:
            raise ValueError(f"--mock {key.strip()}: cannot read the value {value!r}") from None
    return out


def load_mock_config(path: str | None, overrides: dict[str, object]) -> dict:
    """The validated config at ``path`` with ``mock:`` keys replaced by ``overrides`` (validated again)."""
    cfg = load_config(path)
    if overrides:
        cfg = copy.deepcopy(cfg)
        cfg["mock"].update(overrides)
        cfg = validate(cfg, cfg["scenario"]["name"])
    return cfg


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    bind_text, target_text = DEFAULT_ADDRESSES[args.flavor]
    try:
        if not args.speed > 0:
            raise ValueError(f"--speed must be > 0, got {args.speed}")
        if args.duration is not None and not args.duration > 0:
            raise ValueError(f"--duration must be > 0, got {args.duration}")
        if not 1 <= args.sysid <= 255:
            raise ValueError(f"--sysid must be 1..255, got {args.sysid}")
        bind = parse_cli_address("--bind", args.bind or bind_text)
        target_text = args.target or target_text
        target = None if target_text.lower() == "none" else parse_cli_address("--target", target_text)
        overrides = parse_mock_overrides(args.mock)
        if args.plant is not None:
            overrides["plant"] = args.plant
        cfg = load_mock_config(args.config, overrides)
        settings = settings_from_config(cfg, args.flavor, armed_at_boot=args.armed)
        require(settings.plant, "--plant" if args.plant is not None else "mock.plant")
        params = parse_params(args.param, default_params(settings), args.flavor)
        settings = dataclasses.replace(settings, params=params)
        key = read_signing_key(args.signing_key) if args.signing_key else None
        vehicle = MockVehicle(settings)
        options = ServerOptions(
            bind=bind,
            target=target,
            lockstep=args.lockstep,
            speed=args.speed,
            duration_s=args.duration,
            log_path=args.log,
            sysid=args.sysid,
            latency_log=args.latency_log,
            signing_key=key,
            accept_any_peer=True if args.accept_any_peer else None,
        )
        server = MockServer(vehicle, options)
    except (ConfigError, ValueError, OSError) as exc:
        print(f"sitl_mock: error: {exc}", file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: server.request_stop(signal.Signals(signum).name))
    gc.freeze()  # what start-up built lives until the end: keep the collector off it while the loop runs
    print(server.start_line(), flush=True)
    try:
        print(server.run(), flush=True)  # the log is complete either way: run() writes it out before it returns
    except ExpressionError as exc:  # a disturbance that cannot be evaluated at some time, e.g. sqrt(t - 5) at t < 5
        print(f"sitl_mock: error at t={vehicle.t_s:.3f} s: {exc}", file=sys.stderr)
        return 2
    gc.freeze()  # and at exit (a final collection over everything costs ~25 ms; the OS frees it anyway)
    return 0


if __name__ == "__main__":
    sys.exit(main())
