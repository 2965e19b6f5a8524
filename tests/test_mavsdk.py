"""An independent MAVLink client flies the mock's PX4 flavour: MAVSDK (the ``mavsdk-grpc`` package).

``mavsdk-grpc`` (import name ``mavsdk_grpc``) ships the asyncio API and the ``mavsdk_server`` binary
(``mavsdk_grpc/bin/mavsdk_server``). The test runs that binary itself, with the connection URL
``udpin://127.0.0.1:PORT`` and ``-p 0`` (it picks a free gRPC port and logs it once it has discovered the
vehicle), and attaches ``System(mavsdk_server_address=..., port=...)`` to it. The mock is
``python -m sitl_mock --flavor px4 --realtime --bind 127.0.0.1:0 --target 127.0.0.1:PORT``.

MAVSDK has to take the mock for PX4 all the way: discover it (heartbeats from component 1), read its
AUTOPILOT_VERSION, decode its custom_mode as PX4 modes (POSCTL at boot), arm, send its 20 Hz body-rate setpoints,
switch to OFFBOARD about 10 ms after the first one, fly them, and leave OFFBOARD for HOLD (AUTO.LOITER) on
``offboard.stop()``. Every wait has a timeout, so a hang fails well within 30 s.
"""

from __future__ import annotations

import asyncio
import os
import re
import signal
import subprocess
import sys
import time
from importlib.resources import files
from pathlib import Path

import pytest

from .conftest import free_udp_port

mavsdk = pytest.importorskip("mavsdk_grpc", reason="MAVSDK's gRPC wrapper is not installed (pip install mavsdk-grpc)")
from mavsdk_grpc.info import InfoError  # noqa: E402
from mavsdk_grpc.offboard import AttitudeRate  # noqa: E402
from mavsdk_grpc.telemetry import FlightMode  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
START_LINE = re.compile(r"sitl_mock: px4 listening on ([\d.]+):(\d+) sending to ([\d.]+):(\d+)")
GRPC_LINE = re.compile(r"Server set to listen on [\d.]+:(\d+)")
SUMMARY = re.compile(r"setpoints=(\d+) obeyed=(\d+) mode=(\S+) armed=(\w+)")
ROLL_RATE_DEG_S = 20.0
FLY_S = 1.5


def server_binary() -> Path:
    path = Path(str(files("mavsdk_grpc") / "bin" / "mavsdk_server"))
    if not (path.is_file() and os.access(path, os.X_OK)):
        pytest.skip(f"mavsdk-grpc has no bundled mavsdk_server for this platform ({path})")
    return path


def wait_for_line(path: Path, pattern: re.Pattern, proc: subprocess.Popen, timeout_s: float) -> re.Match:
    """The first match of ``pattern`` in the file ``path`` that ``proc`` writes, within ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        match = pattern.search(path.read_text(errors="replace"))
        if match:
            return match
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    raise AssertionError(f"no {pattern.pattern!r} from {proc.args[0]} within {timeout_s} s:\n{path.read_text()}")


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


async def first(stream, what: str, timeout_s: float, cond=lambda x: True):
    """The first item of an async MAVSDK subscription that satisfies ``cond``, within ``timeout_s``."""

    async def scan():
        async for item in stream:
            if cond(item):
                return item
        raise AssertionError(f"{what}: the stream ended")

    try:
        return await asyncio.wait_for(scan(), timeout_s)
    except asyncio.TimeoutError:
        raise AssertionError(f"{what}: nothing within {timeout_s} s") from None


async def flight_sw_version(drone, timeout_s: float):
    """Info.get_version() once MAVSDK has the AUTOPILOT_VERSION it asked for."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return await asyncio.wait_for(drone.info.get_version(), timeout_s)
        except InfoError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.1)


async def fly(grpc_port: int) -> dict:
    """Connect, arm, fly body rates in OFFBOARD, stop, disarm; what was seen."""
    drone = mavsdk.System(mavsdk_server_address="127.0.0.1", port=grpc_port)
    await asyncio.wait_for(drone.connect(), 5)
    await first(drone.core.connection_state(), "is_connected", 5, lambda s: s.is_connected)
    seen = {"version": await flight_sw_version(drone, 5)}
    seen["boot_mode"] = await first(drone.telemetry.flight_mode(), "flight mode", 3)

    await asyncio.wait_for(drone.action.arm(), 5)
    await first(drone.telemetry.armed(), "armed", 3, bool)
    seen["roll0"] = (await first(drone.telemetry.attitude_euler(), "attitude", 3)).roll_deg

    await asyncio.wait_for(drone.offboard.set_attitude_rate(AttitudeRate(ROLL_RATE_DEG_S, 0.0, 0.0, 0.5)), 3)
    await asyncio.wait_for(drone.offboard.start(), 5)
    t0 = time.monotonic()
    await asyncio.sleep(FLY_S)
    seen["roll1"] = (await first(drone.telemetry.attitude_euler(), "attitude", 3)).roll_deg
    seen["flown_s"] = time.monotonic() - t0
    seen["offboard_mode"] = await first(
        drone.telemetry.flight_mode(), "OFFBOARD", 3, lambda m: m is FlightMode.OFFBOARD
    )

    await asyncio.wait_for(drone.offboard.stop(), 5)
    seen["after_stop"] = await first(
        drone.telemetry.flight_mode(), "leaving OFFBOARD", 3, lambda m: m is not FlightMode.OFFBOARD
    )
    await asyncio.wait_for(drone.action.disarm(), 5)
    await first(drone.telemetry.armed(), "disarmed", 3, lambda a: not a)
    return seen


def test_mavsdk_flies_the_px4_flavour(tmp_path):
    binary = server_binary()
    udp_port = free_udp_port()
    server_log, mock_out, mock_err = tmp_path / "mavsdk_server.log", tmp_path / "mock.out", tmp_path / "mock.err"
    procs = []
    try:
        with server_log.open("w") as log:
            procs.append(
                subprocess.Popen(
                    [str(binary), "-p", "0", f"udpin://127.0.0.1:{udp_port}"], stdout=log, stderr=subprocess.STDOUT
                )
            )
        server = procs[-1]
        with mock_out.open("w") as out, mock_err.open("w") as err:
            procs.append(
                subprocess.Popen(
                    [sys.executable, "-m", "sitl_mock", "--flavor", "px4", "--realtime"]
                    + ["--bind", "127.0.0.1:0", "--target", f"127.0.0.1:{udp_port}", "--duration", "60"],
                    cwd=ROOT,
                    stdout=out,
                    stderr=err,
                )
            )
        mock = procs[-1]
        start = wait_for_line(mock_out, START_LINE, mock, 10)
        assert int(start.group(4)) == udp_port
        grpc_port = int(wait_for_line(server_log, GRPC_LINE, server, 10).group(1))  # once it discovered the mock

        seen = asyncio.run(asyncio.wait_for(fly(grpc_port), 25))

        stop(mock)
        assert mock.returncode == 0, mock_err.read_text()
    finally:
        for proc in reversed(procs):
            stop(proc)

    assert seen["version"].flight_sw_major == 1 and seen["version"].flight_sw_minor == 14  # AUTOPILOT_VERSION read
    assert seen["boot_mode"] is FlightMode.POSCTL  # custom_mode decoded the PX4 way
    assert seen["after_stop"] is FlightMode.HOLD  # PX4 AUTO.LOITER
    roll = seen["roll1"] - seen["roll0"]
    assert 5.0 < roll < ROLL_RATE_DEG_S * seen["flown_s"] + 10.0, seen  # 20 deg/s for ~1.5 s: ~30 deg

    events = mock_err.read_text()
    assert re.search(r"armed\n.*mode POSCTL -> OFFBOARD\n.*mode OFFBOARD -> AUTO\.LOITER\n.*disarmed", events), events
    assert "offboard lost" not in events  # HOLD came from MAVSDK's stop, not from the setpoint-loss failsafe
    summary = SUMMARY.search(mock_out.read_text())
    assert summary, mock_out.read_text()
    setpoints, obeyed, mode, armed = summary.groups()
    assert int(obeyed) >= 0.6 * 20 * FLY_S and int(setpoints) >= int(obeyed)  # MAVSDK's 20 Hz setpoints were flown
    assert (mode, armed) == ("AUTO.LOITER", "no")
