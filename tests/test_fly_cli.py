"""The ``fly`` and ``demo`` commands as a user runs them: real processes, real loopback UDP, the bundled mock."""

from __future__ import annotations

import json
import subprocess

import pytest
from pymavlink import mavutil

from .conftest import cli_argv, free_udp_port, start_mock


@pytest.mark.parametrize(("flavor", "mock_start"), [("px4", []), ("ardupilot", []), ("px4", ["--mock-start", "exec"])])
def test_demo_json(flavor, mock_start, tmp_path):
    out = subprocess.run(
        cli_argv(
            "demo", "--flavor", flavor, "--duration", "3", "--json", "--plot", str(tmp_path / "figs"), *mock_start
        ),
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    obj = json.loads(out.stdout)
    flight, offline = obj["flight"], obj["offline"]
    assert flight["autopilot"] == flavor and flight["engaged"] and flight["stop_reason"] == "duration"
    assert flight["funnel_held"] is True
    for axis in ("roll", "pitch", "yaw"):
        assert set(flight["axes"][axis]) >= {
            "convergence_time_s",
            "tracking_std_deg",
            "tracking_rms_deg",
            "iae_u",
            "funnel_max_ratio",
        }
        assert flight["axes"][axis]["tracking_rms_deg"] < 1.0
        assert flight["axes"][axis]["tracking_rms_whole_deg"] >= 0.0
    assert flight["tracking_window_s"] == pytest.approx([1.5, 3.0], abs=0.01)  # the second half, since engagement
    assert offline["controllers"]["usde-funnel"]["tracking_window_s"] == pytest.approx([1.5, 3.0], abs=0.01)
    link = flight["link"]
    assert link["rejected"] == 0 and link["gaps"] == 0 and link["commands_out"] >= 700
    assert link["unknown_messages"] == 0 and link["unknown_by_id"] == {}
    assert link["latency_ms_median"] > 0 and link["latency_ms_p99"] >= link["latency_ms_median"]
    assert 0 < flight["engaged_wall_s"] < flight["wall_s"]  # the flying itself, inside the demo's wall time
    assert flight["engaged_speedup_vs_realtime"] > flight["speedup_vs_realtime"] > 0
    assert offline["controllers"]["usde-funnel"]["funnel_held"] is True
    assert max(flight["delta_estimation_rms_deg_s2"]) < 10.0  # Delta is up to ~100 deg/s^2 in this scenario
    names = {p.name for p in (tmp_path / "figs").glob("*.png")}
    assert names == {"demo_attitude.png", "demo_funnel.png", "demo_disturbance.png", "demo_rate_commands.png"}


def fly_the_mock(*fly_args: str, mock_args: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    """``funnelpilot fly --url udpin:... --arm FLY_ARGS`` against a PX4 mock (lockstep) started with MOCK_ARGS."""
    port = free_udp_port()
    mock = start_mock("px4", port, *mock_args)
    try:
        return subprocess.run(
            cli_argv("fly", "--url", f"udpin:127.0.0.1:{port}", "--arm", *fly_args),
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        mock.terminate()
        mock.wait(timeout=10)


def test_fly_against_the_mock_with_log(tmp_path):
    log = tmp_path / "flight.tlog"
    out = fly_the_mock("--duration", "2", "--json", "--log", str(log))
    assert out.returncode == 0, out.stderr
    flight = json.loads(out.stdout)["flight"]
    assert flight["autopilot"] == "px4" and flight["funnel_held"] is True
    conn = mavutil.mavlink_connection(str(log))
    kinds = set()
    while (msg := conn.recv_match()) is not None:
        kinds.add(msg.get_type())
    assert {"ATTITUDE", "SET_ATTITUDE_TARGET", "HEARTBEAT"} <= kinds
    assert log.with_suffix(".csv").exists()


def test_fly_json_names_the_tracking_window_and_its_whole_flight_rms_is_the_csvs(tmp_path):
    """``tracking_std_deg`` / ``tracking_rms_deg`` cover ``flight.tracking_window_s`` (by default the second half
    of the flight, in s since engagement); ``tracking_rms_whole_deg`` covers every step, which is every row of the
    ``--log`` CSV: both recomputed from the CSV's e_* here."""
    import csv

    import numpy as np

    log = tmp_path / "flight.tlog"
    out = fly_the_mock("--duration", "2", "--json", "--log", str(log))
    assert out.returncode == 0, out.stderr
    flight = json.loads(out.stdout)["flight"]
    with open(log.with_suffix(".csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == flight["steps"] > 400
    t = np.array([float(r["t"]) for r in rows])
    lo, hi = flight["tracking_window_s"]
    assert lo == pytest.approx((t[0] + t[-1]) / 2, abs=1e-9) and hi == pytest.approx(t[-1], abs=1e-9)
    window = (t >= lo) & (t <= hi)
    assert 0.4 < window.mean() < 0.6
    for axis in ("roll", "pitch", "yaw"):
        e_deg = np.degrees([float(r[f"e_{axis}"]) for r in rows])
        figures = flight["axes"][axis]
        assert figures["tracking_rms_whole_deg"] == pytest.approx(np.sqrt(np.mean(e_deg**2)), rel=1e-9)
        assert figures["tracking_rms_deg"] == pytest.approx(np.sqrt(np.mean(e_deg[window] ** 2)), rel=1e-9)
        assert figures["tracking_std_deg"] == pytest.approx(np.std(e_deg[window]), rel=1e-9)


def test_the_real_px4_flights_tracking_window_and_whole_flight_rms():
    """PX4 1.17 SITL (``../shared/sitl/px4-1.17-sih-air``): its ``fly --json`` gave a tracking RMS of 0.28 / 0.19 /
    1.48 deg, the second half of the flight; the whole 20 s from the CSV's e_* was 0.55 / 0.28 / 1.69 deg. The
    flight's e rebuilt from its .tlog (the ATTITUDE frames answered by a non-neutral command; the reference of its
    config, yaw relative to the heading at engagement) gives back the JSON's figures over the window it now names,
    and the whole-flight RMS beside them."""
    import math

    import numpy as np

    from funnelpilot import metrics
    from funnelpilot.config import load_config
    from funnelpilot.scenario import ReferenceSignal

    from .conftest import shared_path

    tlog = shared_path("sitl", "px4-1.17-sih-air", "client.tlog")
    flown = json.loads((tlog.parent / "fly.json").read_text())["flight"]
    reference = ReferenceSignal(load_config(tlog.parent / "config.yaml")["scenario"]["reference_deg"])
    conn = mavutil.mavlink_connection(str(tlog))
    attitude, commanded = {}, set()
    while (m := conn.recv_match(type=["ATTITUDE", "SET_ATTITUDE_TARGET"])) is not None:
        if m.get_type() == "ATTITUDE" and m.get_srcSystem() == 1:
            attitude[m.time_boot_ms] = (m.roll, m.pitch, m.yaw)
        elif m.get_type() == "SET_ATTITUDE_TARGET" and (m.body_roll_rate or m.body_pitch_rate or m.body_yaw_rate):
            commanded.add(m.time_boot_ms)
    steps = sorted(commanded & set(attitude))
    assert len(steps) == flown["steps"] == 4928
    t = (np.array(steps) - steps[0]) / 1000.0
    euler = np.array([attitude[ms] for ms in steps])
    ref = np.array([reference(x).euler_rad for x in t])
    ref[:, 2] += euler[0, 2]  # relative yaw (the reference yaw is 0 at t = 0)
    e = (euler - ref + math.pi) % (2 * math.pi) - math.pi
    axes = metrics.axis_metrics(t, e, np.ones_like(e), np.zeros_like(e), None, 0.25 * math.pi / 180)
    assert metrics.tracking_window(t) == pytest.approx((9.998, 19.996))
    for axis, whole in zip(("roll", "pitch", "yaw"), (0.55, 0.28, 1.69), strict=True):
        for key in ("tracking_rms_deg", "tracking_std_deg"):
            assert axes[axis][key] == pytest.approx(flown["axes"][axis][key], rel=1e-6)
        assert axes[axis]["tracking_rms_whole_deg"] == pytest.approx(whole, abs=0.005)


def test_tracking_window_is_the_configured_one_or_the_second_half():
    import numpy as np

    from funnelpilot import metrics

    t = np.arange(0.0, 10.0 + 1e-9, 0.5)
    e = np.zeros((t.size, 3))
    e[t < 5.0] = 0.01  # an error in the first half only
    assert metrics.tracking_window(t) == (5.0, 10.0)
    assert metrics.tracking_window(t, (2.0, 4.0)) == (2.0, 4.0)
    axes = metrics.axis_metrics(t, e, np.ones_like(e), np.zeros_like(e), None, 1e-3)
    assert axes["roll"]["tracking_rms_deg"] == 0.0  # t = 5 .. 10: no error
    assert axes["roll"]["tracking_rms_whole_deg"] == pytest.approx(np.degrees(0.01) * np.sqrt(10 / 21))


def test_fly_without_autopilot_fails_clearly():
    port = free_udp_port()
    out = subprocess.run(
        cli_argv("fly", "--url", f"udpin:127.0.0.1:{port}", "--duration", "1", "--heartbeat-timeout", "1.5"),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode != 0
    assert "heartbeat" in out.stderr.lower() and "Traceback" not in out.stderr


def test_engaged_bound_restarts_at_each_engagement_and_keeps_widening():
    import numpy as np

    from funnelpilot.scenario import FunnelSpec

    spec = FunnelSpec(alpha_rad=0.2, l_per_s=1.0, gamma_rad=0.01)
    t = np.arange(10) * 0.5
    law_bound = np.repeat(spec.bound(t)[:, None], 3, axis=1)
    law_bound[4:] = np.repeat(spec.bound(t[4:] - t[4])[:, None], 3, axis=1)  # re-engaged at row 4
    law_bound[4:, 2] += 0.3  # yaw widened at the re-engagement
    law_bound[7:, 0] += 1.0  # a later restart of roll: a breach, not followed
    got = spec.engaged_bound(t, [0, 4], law_bound)
    assert np.allclose(got[:4], spec.bound(t[:4])[:, None])
    assert np.allclose(got[4:, :2], spec.bound(t[4:] - t[4])[:, None])
    assert np.allclose(got[4:, 2], (0.2 + 0.3) * np.exp(-(t[4:] - t[4])) + 0.01)
    assert np.allclose(spec.engaged_bound(t, [], law_bound)[:, 0], spec.bound(t))  # no engagement list: one funnel


def test_text_summary_says_when_the_configured_funnel_was_left(tmp_path):
    """The law's own funnel restarts and widens, so its max |e|/theta_b stays below 1; the text summary must still
    say that the configured funnel was left (the verdict of --json's funnel_held), with the restarts."""
    from importlib import resources

    import yaml

    cfg = yaml.safe_load(resources.files("funnelpilot").joinpath("data", "demo.yaml").read_text())
    cfg["controller"]["funnel"].update(alpha_deg=0.3, gamma_deg=0.05)  # tighter than the mock's 0.5 deg noise
    (tmp_path / "tight.yaml").write_text(yaml.safe_dump(cfg))
    out = fly_the_mock(
        "--duration",
        "2",
        "--config",
        str(tmp_path / "tight.yaml"),
        mock_args=("--mock", "noise_deg=0.5", "--mock", "seed=5"),
    )
    assert out.returncode == 0, out.stderr
    own = next(line for line in out.stdout.splitlines() if line.startswith("max |e|/theta_b against the law's own"))
    restarts = own.split("restarts r/p/y ")[1].split(")")[0].split("/")
    assert sum(int(n) for n in restarts) > 0
    tracking = next(line for line in out.stdout.splitlines() if line.startswith("tracking RMS [deg] over t = "))
    assert "s after engagement" in tracking and "over the whole flight: roll" in tracking
    verdict = next(line for line in out.stdout.splitlines() if line.startswith("funnel held: "))
    assert verdict.startswith("funnel held: NO (max |e|/theta_b against the configured funnel")
    ratios = [float(x.split()[-1]) for x in verdict.split(": ")[-1].rstrip(")").split(", ")]
    assert max(ratios) > 1.0


def test_demo_stopped_by_a_signal_compares_the_time_flown(tmp_path):
    """Ctrl-C in flight ends the flight (interrupted); the offline run then covers the time flown, not the whole
    --duration (600 s here)."""
    import signal
    import time

    demo = subprocess.Popen(
        cli_argv("demo", "--duration", "600", "--json"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    time.sleep(3.0)  # well into the flight (the demo flies about 20 s of sim time a second)
    demo.send_signal(signal.SIGINT)
    stdout, stderr = demo.communicate(timeout=120)
    assert demo.returncode == 0, stderr
    obj = json.loads(stdout)
    flown_s = obj["flight"]["steps"] / 250.0
    # in flight: a busy machine may have flown only a few seconds by then (3.2 s once, 60 s on a quiet one)
    assert obj["flight"]["stop_reason"] == "interrupted" and 0.5 < flown_s < 590.0
    assert obj["offline"]["controllers"]["usde-funnel"]["funnel_held"] is True
    offline_end_s = obj["offline"]["definitions"]["precision_window_s"][1]  # the offline run's duration
    assert abs(offline_end_s - flown_s) < 0.05


def test_demo_shorter_than_the_usde_start_up_prints_no_nan_and_no_warnings(tmp_path):
    out = subprocess.run(
        cli_argv("demo", "--duration", "0.5"), capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert out.returncode == 0, out.stderr
    assert "RuntimeWarning" not in out.stderr and "nan" not in out.stdout
    assert "Delta - Delta_hat after 1 s" not in out.stdout


def test_demo_interrupted_during_the_offline_run_keeps_the_flight(tmp_path, monkeypatch, capsys):
    """A second Ctrl-C or SIGTERM (a KeyboardInterrupt) during the offline run skips the comparison only."""
    from funnelpilot import cli, sim

    def interrupted(*_args, **_kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sim, "simulate", interrupted)
    monkeypatch.chdir(tmp_path)
    status = cli.main(["demo", "--duration", "1", "--mock-start", "exec"])
    out = capsys.readouterr().out
    assert status == 0
    assert "stopped (duration)" in out and "offline comparison skipped (interrupted)" in out


@pytest.mark.parametrize("delay_s", [0.15, 0.3, 0.45, 0.6])
def test_demo_interrupted_while_starting_leaves_no_mock_behind(tmp_path, delay_s):
    """A Ctrl-C at any moment of the demo's start (importing, forking the mock, waiting for its first line, the
    handshake) ends the demo, and no mock outlives it (the demo runs in its own process group, which must be
    empty afterwards). Before, one landing in the fork's hooks was lost, and one before the mock's first line left
    it running, orphaned."""
    import os
    import signal
    import time

    demo = subprocess.Popen(
        cli_argv("demo", "--duration", "600"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        start_new_session=True,
    )
    time.sleep(delay_s)
    demo.send_signal(signal.SIGINT)
    try:
        _, stderr = demo.communicate(timeout=60)  # a lost Ctrl-C would fly the 600 s: about 30 s here, then more
    finally:
        if demo.poll() is None:
            os.killpg(demo.pid, signal.SIGKILL)
    assert demo.returncode in (0, 130, -signal.SIGINT), stderr
    deadline = time.monotonic() + 5.0
    while True:
        try:
            os.killpg(demo.pid, 0)  # anyone left in the demo's process group?
        except ProcessLookupError:
            break
        if time.monotonic() > deadline:
            os.killpg(demo.pid, signal.SIGKILL)
            raise AssertionError("a process of the demo outlived it (the mock, orphaned)")
        time.sleep(0.05)


@pytest.mark.parametrize("duration_s", ["2", "4"])
def test_a_flight_stops_at_its_duration_whatever_the_rounding(tmp_path, duration_s):
    """duration / period steps: the time since engagement is a difference of whole-millisecond times (6.028 -
    2.028 = 3.9999999999999996 s), which flew one step more at 2 s and 4 s before."""
    out = subprocess.run(
        cli_argv("demo", "--duration", duration_s, "--json"), capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["flight"]["steps"] == round(float(duration_s) * 250)
