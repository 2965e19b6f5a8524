"""``funnelpilot demo`` on both flavours, as a user runs it (issue 16, "Done when"): the law holds the configured
funnel on the mock's ArduPilot and PX4 flavours with the demo's disturbances and with three times them, and with the
ArduPilot SITL flight's config, with no step at a rate limit after the first second (``rate_limited_fraction``).
8 s flights (the funnel has settled to within 5 % of gamma by then) to keep the suite short."""

from __future__ import annotations

import json
import subprocess

import pytest
import yaml

from funnelpilot.config import load_config
from tests.conftest import shared_path
from tests.test_fly_cli import cli_argv

AXES = ("roll", "pitch", "yaw")


def demo(*args: str) -> dict:
    out = subprocess.run(
        cli_argv("demo", "--json", "--duration", "8", *args), capture_output=True, text=True, timeout=180
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)["flight"]


def assert_held(flight: dict) -> None:
    ratio = [flight["axes"][a]["funnel_max_ratio"] for a in AXES]
    assert flight["funnel_held"] and max(ratio) < 1.0, ratio
    assert flight["rate_limited_fraction"] is not None and flight["rate_limited_fraction"] < 0.01
    assert flight["rate_limited_window_s"][0] == 1.0 and len(flight["rate_limited_by_axis"]) == 3
    assert flight["link"]["gaps"] == 0 and flight["link"]["rejected"] == 0 and flight["interface"]


def tripled(tmp_path) -> str:
    cfg = load_config(None)
    cfg["scenario"]["disturbance"] = [f"3*({d})" for d in cfg["scenario"]["disturbance"]]
    path = tmp_path / "demo-x3.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return str(path)


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_demo_holds_the_funnel_with_the_demo_disturbances_and_three_times_them(flavor, tmp_path):
    assert_held(demo("--flavor", flavor))
    assert_held(demo("--flavor", flavor, "--config", tripled(tmp_path)))


def test_demo_holds_the_funnel_with_the_ardupilot_sitl_flights_config():
    config = shared_path("sitl", "arducopter-4.5-air-nogps", "config.yaml")
    flight = demo("--flavor", "ardupilot", "--config", str(config))
    assert_held(flight)
    assert any("ATC_ANGLE_BOOST 1" in s for s in flight["interface"])
