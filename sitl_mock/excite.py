"""An identification flight of the mock, written as a .tlog: ``python -m sitl_mock.excite --out FILE``.

The mock's own vehicle (its flavour's autopilot and the plant, ``MockVehicle``) boots armed in the air, switches to
its offboard mode (PX4 OFFBOARD, ArduPilot GUIDED_NOGPS) and is flown, in process and in lockstep, by a body-rate
setpoint of random steps on every axis (held ``HOLD_S`` each, normal with ``--step`` rad/s standard deviation) plus
a gentle attitude hold (``ATTITUDE_GAIN``, keeping it near level). Each step is logged as a lockstep client would
log it: the vehicle's ATTITUDE (and, once a second, HEARTBEAT and EXTENDED_SYS_STATE) through the mock's own codec,
then the SET_ATTITUDE_TARGET answering it, stamped with that ATTITUDE's time_boot_ms, each frame behind an 8-byte
big-endian timestamp [us] (the sim time from ``EPOCH_US``). So the log's answer is known: the rate loop the config
gives the mock (``funnelpilot replay`` identifies it; docs/replay.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import struct
import sys

import numpy as np

from funnelpilot.config import ConfigError
from sitl_mock.__main__ import load_mock_config, parse_mock_overrides, parse_params
from sitl_mock.ardupilot.modes import AP_GUIDED_NOGPS
from sitl_mock.px4.modes import PX4_OFFBOARD, px4_custom_mode
from sitl_mock.settings import FLAVORS, PX4, MockSettings, settings_from_config
from sitl_mock.vehicle import MockVehicle, default_params
from sitl_mock.wire import Codec

#: SET_ATTITUDE_TARGET type_mask: body rates and thrust, the attitude ignored.
RATES_ONLY = 0b1000_0000
#: MAVLink message ids logged beside ATTITUDE.
MSG_EXTENDED_SYS_STATE = 245
#: The client's ids in the log (this project's client: 245/191).
CLIENT_SYSTEM, CLIENT_COMPONENT = 245, 191
#: How long each step of the setpoint is held [s] (uniform in this range).
HOLD_S = (0.15, 0.5)
#: The attitude hold added to the steps: omega_sp -= ATTITUDE_GAIN * (roll, pitch, yaw) [1/s].
ATTITUDE_GAIN = 2.0
#: The tlog's clock at boot [us] (2024-01-01).
EPOCH_US = 1_704_067_200_000_000


def offboard_mode(flavor: str) -> int:
    """The custom_mode of the flavour's offboard mode."""
    return px4_custom_mode(PX4_OFFBOARD) if flavor == PX4 else AP_GUIDED_NOGPS


def excite(settings: MockSettings, duration_s: float, step_rad_s: float, seed: int = 0) -> bytes:
    """The tlog bytes of an identification flight (module docstring) of ``duration_s`` [s] of sim time."""
    from pymavlink.dialects.v20 import common

    settings = dataclasses.replace(settings, armed_at_boot=True, start="air")
    vehicle = MockVehicle(settings)
    codec = Codec(flavor=vehicle.flavor)
    client = common.MAVLink(None, srcSystem=CLIENT_SYSTEM, srcComponent=CLIENT_COMPONENT)
    rng = np.random.default_rng(seed)
    hover = float(vehicle.autopilot.hover_thrust)
    steps = rng.normal(0.0, step_rad_s, 3)
    change = np.array([rng.uniform(*HOLD_S) for _ in range(3)])
    frames: list[bytes] = []
    beat = max(1, round(1.0 / vehicle.dt_s))

    def put(data: bytes) -> None:
        frames.append(struct.pack(">Q", EPOCH_US + round(vehicle.t_s * 1e6)) + data)

    for k in range(round(duration_s / vehicle.dt_s)):
        t = vehicle.t_s
        if k % beat == 0:
            put(codec.pack(codec.heartbeat(vehicle)))
            sys_state = codec.telemetry_frame(vehicle, MSG_EXTENDED_SYS_STATE)
            if sys_state is not None:
                put(sys_state)
        put(codec.attitude_frame(vehicle))
        for i in np.flatnonzero(t >= change):
            steps[i] = rng.normal(0.0, step_rad_s)
            change[i] = t + rng.uniform(*HOLD_S)
        euler = vehicle.measured.euler_rad
        hold = np.array([euler[0], euler[1], np.remainder(euler[2] + np.pi, 2 * np.pi) - np.pi])
        rates = steps - ATTITUDE_GAIN * hold
        q = (1.0, 0.0, 0.0, 0.0)
        vehicle.set_attitude_target(RATES_ONLY, np.array(q), rates, hover)
        msg = client.set_attitude_target_encode(vehicle.time_boot_ms, 1, 1, RATES_ONLY, q, *rates.tolist(), hover)
        put(msg.pack(client))
        if k == 1:
            vehicle.set_custom_mode(offboard_mode(vehicle.flavor))
        vehicle.step()
    return b"".join(frames)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m sitl_mock.excite", description=__doc__.split("\n\n")[0])
    p.add_argument("--flavor", default=PX4, choices=FLAVORS)
    p.add_argument("--config", default=None, help="scenario YAML (default: the bundled demo config)")
    p.add_argument("--duration", type=float, default=20.0, help="sim time flown [s] (default: %(default)s)")
    p.add_argument("--step", type=float, default=0.5, help="std of the rate steps [rad/s] (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="seed of the steps (default: %(default)s)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="a parameter at boot")
    p.add_argument("--mock", action="append", default=[], metavar="KEY=VALUE", help="override a mock: config key")
    p.add_argument("--out", required=True, metavar="FILE", help="the .tlog to write")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if not (args.duration > 0 and args.step > 0):
            raise ValueError(f"--duration and --step must be > 0, got {args.duration}, {args.step}")
        cfg = load_mock_config(args.config, parse_mock_overrides(args.mock))
        settings = settings_from_config(cfg, args.flavor)
        params = parse_params(args.param, default_params(settings), args.flavor)
        data = excite(dataclasses.replace(settings, params=params), args.duration, args.step, args.seed)
        with open(args.out, "wb") as f:
            f.write(data)
    except (ConfigError, ValueError, OSError) as exc:
        print(f"sitl_mock.excite: error: {exc}", file=sys.stderr)
        return 2
    print(f"sitl_mock.excite: wrote {args.out} ({len(data)} bytes, {args.duration:g} s of {args.flavor})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
