"""Issue 17's "Done when", flown as a user flies them, on the mock's outside plant (JSBSim's F450, the ``plant``
extra) over real UDP: the demo takes off, holds the attitude funnel and the height with ``hover_thrust`` 30 % off
either way, lands and disarms; the client's own take-off; the shared SITL ground flight refused; the hand-back
leaves the vehicle hovering; the plant's rate-loop T_r the demo flies identified again. Short flights (8 s of
control) to keep the suite short; the mock's wall clock at 10x while the client is silent."""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import time
from collections.abc import Callable

import pytest
import yaml
from pymavlink import mavutil

from funnelpilot.config import load_config
from sitl_mock import process as mock_process
from sitl_mock.plants import JSBSIM_F450, RATE_LOOP_S
from sitl_mock.settings import settings_from_config
from sitl_mock.vehicle import MockVehicle
from tests.conftest import ROOT, cli_argv, free_udp_port, shared_path, start_mock
from tests.test_demo_interfaces import AXES

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("jsbsim") is None, reason="the 'plant' extra (jsbsim) is not installed"
)
FLAVORS = ("px4", "ardupilot")


def hover_command(flavor: str) -> float:
    """The F450's hover thrust command [0..1] (what the height law has to find)."""
    s = settings_from_config(load_config(None), flavor, plant=JSBSIM_F450, start="air", armed_at_boot=True)
    return MockVehicle(s).plant.hover_command()


def config_file(tmp_path, **offboard) -> str:
    cfg = load_config(None)
    cfg["offboard"].update(offboard)
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return str(path)


def assert_held(flight: dict) -> None:
    ratio = [flight["axes"][a]["funnel_max_ratio"] for a in AXES]
    assert flight["engaged"] and flight["funnel_held"] and max(ratio) < 1.0, ratio


def fly_f450(
    flavor: str, *fly_args: str, mock_args: tuple[str, ...] = (), after: Callable[[], None] | None = None
) -> tuple[subprocess.CompletedProcess, str]:
    """``funnelpilot fly --json`` against the mock on the F450 (lockstep; 10x on the wall clock); (the run, the
    mock's summary line). ``after()`` runs once the client has exited, the mock still running."""
    port = free_udp_port()
    extra = ["--plant", JSBSIM_F450, "--speed", "10", *mock_args]
    mock = start_mock(flavor, port, *extra)
    try:
        run = subprocess.run(
            cli_argv("fly", "--url", f"udpin:127.0.0.1:{port}", "--autopilot", flavor, "--json", *fly_args),
            capture_output=True,
            text=True,
            timeout=180,
        )
        if after is not None:
            after()
    finally:
        line = mock_process.stop(mock)
    return run, line


@pytest.mark.parametrize("flavor", FLAVORS)
@pytest.mark.parametrize("factor", [1.3, 0.7])
def test_demo_on_the_f450_takes_off_holds_the_funnel_and_the_height_lands_and_disarms(flavor, factor, tmp_path):
    hover = hover_command(flavor)
    config = config_file(tmp_path, hover_thrust=round(factor * hover, 3))
    plots = ["--plot", str(tmp_path / "figs")] if (flavor, factor) == ("px4", 1.3) else []  # once: the figures
    out = subprocess.run(
        cli_argv("demo", "--json", "--duration", "8", "--plant", JSBSIM_F450, "--flavor", flavor, "--config", config)
        + plots,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert out.returncode == 0, out.stderr
    flight = json.loads(out.stdout)["flight"]
    assert_held(flight)
    assert flight["plant"] == JSBSIM_F450
    assert flight["rate_loop_time_constant_s"] == list(RATE_LOOP_S[JSBSIM_F450][flavor])
    vertical = flight["vertical"]
    assert vertical["takeoff"] == "autopilot" and vertical["mode"] == "hold"
    assert vertical["height_rms_m"] <= 0.3 and vertical["height_max_error_m"] < 1.0, vertical
    assert vertical["hover_thrust_guess"] == round(factor * hover, 3)
    assert abs(vertical["hover_thrust_estimate"] - hover) < 0.03, (vertical["hover_thrust_estimate"], hover)
    assert vertical["thrust_min"] < vertical["thrust_max"]
    assert flight["stop_reason"] == "duration"
    assert flight["handback"].startswith("land:") and "disarmed" in flight["handback"], flight["handback"]
    phases = flight["phases"]
    assert "on the ground" in phases[0] and "by the autopilot" in phases[0]
    assert any("engaged in" in p for p in phases) and phases[-1].endswith("on the ground, disarmed"), phases
    if plots:
        assert {p.name for p in (tmp_path / "figs").glob("*.png")} == {
            "demo_attitude.png", "demo_funnel.png", "demo_disturbance.png", "demo_rate_commands.png", "demo_height.png"
        }  # fmt: skip


@pytest.mark.parametrize("flavor", FLAVORS)
def test_the_clients_own_take_off_engages_the_law_at_lift_off_and_lands(flavor, tmp_path):
    cfg = load_config(None)
    cfg["offboard"]["rate_loop_time_constant_s"] = list(RATE_LOOP_S[JSBSIM_F450][flavor])
    cfg["vertical"]["takeoff_by"] = "client"
    path = tmp_path / "client-takeoff.yaml"
    path.write_text(yaml.safe_dump(cfg))
    run, line = fly_f450(flavor, "--config", str(path), "--arm", "--takeoff", "2", "--land", "--duration", "6")
    assert run.returncode == 0, run.stderr
    flight = json.loads(run.stdout)["flight"]
    assert_held(flight)
    phases = " | ".join(flight["phases"])
    assert "take-off to 2 m by the client" in phases and "lift-off at thrust" in phases, phases
    assert flight["vertical"]["takeoff"] == "client" and flight["vertical"]["height_rms_m"] < 0.3
    assert phases.endswith("on the ground, disarmed") and "armed=no" in line, (phases, line)


def test_the_take_off_waits_for_the_autopilots_first_position():
    """ArduPilot 4.5 SITL streams no LOCAL_POSITION_NED until its EKF has a position (30-40 s after boot): with
    --takeoff the client waits for it (``vertical.height_wait_s``) rather than refuse, then takes off. The mock's
    estimator comes up 60 s (of its time) after boot here: well after the client connected, which may take a few
    seconds of wall time on a busy machine (the mock runs at 10x until then)."""
    run, line = fly_f450(
        "ardupilot",
        "--arm",
        "--takeoff",
        "2",
        "--land",
        "--duration",
        "2",
        mock_args=("--mock", "position_estimate_after_s=60"),
    )
    assert run.returncode == 0, run.stderr
    phases = " | ".join(json.loads(run.stdout)["flight"]["phases"])
    assert "no LOCAL_POSITION_NED yet" in phases and "LOCAL_POSITION_NED heard" in phases, phases
    assert "by the autopilot" in phases and phases.endswith("on the ground, disarmed"), phases


def test_the_shared_ground_flight_cannot_happen_on_the_mock():
    """``../shared/sitl/arducopter-4.5-ground``: ``fly --arm`` engaged on the ground, the estimator wound the
    commands up against the ground and the vehicle flipped at lift-off. Flown so on the mock's F450 (ArduPilot,
    on the ground): the client does not engage, does not arm, and says why."""
    config = shared_path("sitl", "arducopter-4.5-ground", "config.yaml")
    run, line = fly_f450("ardupilot", "--config", str(config), "--arm", "--duration", "20")
    assert run.returncode != 0
    flight = json.loads(run.stdout)["flight"]
    assert flight["stop_reason"] == "on-ground" and not flight["engaged"], flight
    assert "--takeoff" in flight["message"], flight["message"]
    assert "armed=no" in line and "obeyed=0" in line, line


def watch_heights(port: int, span_ms: int, wall_s: float = 3.0) -> list[tuple[int, float, float]]:
    """(time_boot_ms, height [m], climb rate [m/s]) of the mock's LOCAL_POSITION_NED at ``port`` over ``span_ms`` of
    its time (at most ``wall_s`` of wall time), heard as a GCS: the mock streams to the last sender."""
    watch = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
    heights: list[tuple[int, float, float]] = []
    try:
        deadline = time.monotonic() + wall_s
        while time.monotonic() < deadline and not (heights and heights[-1][0] - heights[0][0] >= span_ms):
            watch.mav.heartbeat_send(6, 8, 0, 0, 0)
            msg = watch.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.05)
            if msg is not None:
                heights.append((msg.time_boot_ms, -msg.z, -msg.vz))
    finally:
        watch.close()
    return heights


@pytest.mark.parametrize("flavor", FLAVORS)
def test_the_hand_back_leaves_the_vehicle_hovering(flavor):
    """After a flight in the air (the autopilot's take-off, no --land), the hand-back's mode holds the vehicle where
    it is: no descent on a stick at its bottom (there is no RC). Watched over the mock's own stream, 4 s of its
    time after the client left."""
    bind = free_udp_port()
    heights: list[tuple[int, float, float]] = []
    run, line = fly_f450(
        flavor,
        *("--arm", "--takeoff", "4", "--duration", "2"),
        mock_args=("--bind", f"127.0.0.1:{bind}"),
        after=lambda: heights.extend(watch_heights(bind, 4000)),
    )
    assert run.returncode == 0, run.stderr
    flight = json.loads(run.stdout)["flight"]
    assert flight["handback"].startswith("hold:") and "accepted" in flight["handback"], flight["handback"]
    assert heights and heights[-1][0] - heights[0][0] >= 4000, (len(heights), line)
    h = [x[1] for x in heights]
    assert min(h) > 3.0 and max(h) - min(h) < 0.5, (min(h), max(h))  # held near the 4 m flown, not descending
    assert max(abs(x[2]) for x in heights[len(heights) // 2 :]) < 0.3
    assert "armed=yes" in line


@pytest.mark.parametrize("flavor", FLAVORS)
def test_the_rate_loop_time_constants_the_demo_flies_are_the_plants(flavor):
    """``sitl_mock.plants.RATE_LOOP_S`` identified again (``benchmarks/plant_rate_loop.py``: a body-rate step's
    size over the largest angular acceleration it reaches) within 15 %."""
    spec = importlib.util.spec_from_file_location("plant_rate_loop", ROOT / "benchmarks" / "plant_rate_loop.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    found = module.identify(JSBSIM_F450, flavor)["t_r_s"]
    for axis, (got, flown) in enumerate(zip(found, RATE_LOOP_S[JSBSIM_F450][flavor])):
        assert math.isclose(got, flown, rel_tol=0.15), (AXES[axis], got, flown)
