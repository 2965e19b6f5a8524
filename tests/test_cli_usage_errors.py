"""Mistakes a user makes on the command line, and settings a user gives in a config: refused before anything is
sent (exit status 2, the option or key named), or flown as asked; and strict JSON whatever the flight did."""

from __future__ import annotations

import dataclasses
import json
import math
import signal
import subprocess
import time

import pytest
import yaml
from pymavlink import mavutil

from funnelpilot import jsonout
from funnelpilot.config import SCHEMA, ConfigError, load_config
from funnelpilot.mavlink import OffboardSettings

from .conftest import cli_argv, free_udp_port, start_mock


def run(*args: str, timeout: float = 60, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(cli_argv(*args), capture_output=True, text=True, timeout=timeout, **kwargs)


def strict_json(text: str):
    """``json.loads`` that refuses NaN and Infinity, as JSON parsers outside Python do."""

    def refuse(name: str):
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("flight.csv", "the internals' CSV would overwrite it"),
        ("nodir/flight.tlog", "no such directory"),
        (".", "is a directory"),
    ],
)
def test_fly_refuses_a_log_path_it_cannot_use_before_sending(tmp_path, name, message):
    port = free_udp_port()
    out = run("fly", "--url", f"udpin:127.0.0.1:{port}", "--log", str(tmp_path / name), cwd=tmp_path, timeout=20)
    assert out.returncode == 2, out.stderr
    assert f"--log {tmp_path / name}" in out.stderr and message in out.stderr
    assert "internal error" not in out.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing created


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("--duration", "-1"),
        ("--duration", "nan"),
        ("--duration", "0"),
        ("--reboot-wait", "-1"),
        ("--reboot-wait", "inf"),
        ("--heartbeat-timeout", "0"),
        ("--heartbeat-timeout", "soon"),
    ],
)
def test_fly_refuses_bad_seconds_as_usage_errors(option, value):
    out = run("fly", "--url", "udpin:127.0.0.1:0", option, value, timeout=20)
    assert out.returncode == 2
    assert f"argument {option}" in out.stderr and repr(value) in out.stderr


def test_an_unresolvable_udpout_host_is_named():
    out = run("fly", "--url", "udpout:nonexistent.invalid:14543", "--heartbeat-timeout", "1", timeout=20)
    assert out.returncode == 2
    assert "cannot resolve host 'nonexistent.invalid'" in out.stderr


@pytest.mark.parametrize("command", [["demo"], ["sim", "--config", "demo"]])
def test_plot_onto_a_file_is_refused_before_the_run(tmp_path, command):
    target = tmp_path / "figures.csv"
    target.write_text("keep me\n")
    started = time.monotonic()
    out = run(*command, "--plot", str(target), "--json", timeout=60)
    assert out.returncode == 2 and f"--plot {target}: is a file, not a directory" in out.stderr
    assert out.stdout == "" and target.read_text() == "keep me\n"
    assert time.monotonic() - started < 30  # refused, not flown (a hang guard, not a speed claim)


def test_plot_that_fails_while_writing_still_prints_the_figures(tmp_path, monkeypatch, capsys):
    from funnelpilot import cli, plots

    def unwritable(*_args, **_kwargs):
        raise PermissionError(13, "Permission denied", str(tmp_path / "figs" / "fig2.png"))

    monkeypatch.setattr(plots, "sim_figures", unwritable)
    status = cli.main(["sim", "--config", "demo", "--plot", str(tmp_path / "figs"), "--json", "--no-progress"])
    captured = capsys.readouterr()
    assert status == 1
    assert "usde-funnel" in strict_json(captured.out)["controllers"]
    assert f"--plot {tmp_path / 'figs'}: cannot write the figures: Permission denied" in captured.err


def test_json_output_is_strict():
    obj = {"a": math.nan, "b": [1.0, math.inf, (-math.inf, 2)], "c": {"d": float("nan")}, "e": "nan", "f": 3}
    assert strict_json(jsonout.dumps(obj)) == {
        "a": None,
        "b": [1.0, None, [None, 2]],
        "c": {"d": None},
        "e": "nan",
        "f": 3,
    }


def test_offboard_defaults_in_the_config_are_the_clients():
    """Every field of OffboardSettings is a config key, with the same default (rate_limit in degrees there)."""
    schema = SCHEMA["offboard"]
    defaults = {f.name: f.default for f in dataclasses.fields(OffboardSettings)}
    settings = OffboardSettings.from_config(load_config("demo") | {"offboard": {}})
    for name, default in defaults.items():
        key = "rate_limit_deg_s" if name == "rate_limit_rad_s" else name
        assert key in schema, f"offboard.{key} is not a config key"
        spec_default = schema[key].default
        if name == "rate_limit_rad_s":
            assert spec_default == pytest.approx([math.degrees(x) for x in default])
        elif name == "ardupilot_mode":
            assert spec_default.upper().replace("-", "_") == default
        elif isinstance(default, tuple):
            assert tuple(spec_default) == default
        else:
            assert spec_default == default, name
        assert getattr(settings, name) == default or name == "rate_limit_rad_s"


def test_offboard_keys_from_a_config_reach_the_client(tmp_path):
    c = config_with(
        tmp_path / "c.yaml",
        heartbeat_timeout_s=1.2,
        prestream_s=0.2,
        reboot_wait_s=2.0,
        allow_climb_rate_thrust=True,
        ardupilot_mode="guided",
        mode_retries=2,
    )
    s = OffboardSettings.from_config(load_config(c))
    assert (s.heartbeat_timeout_s, s.prestream_s, s.reboot_wait_s) == (1.2, 0.2, 2.0)
    assert s.allow_climb_rate_thrust is True and s.ardupilot_mode == "GUIDED" and s.mode_retries == 2
    with pytest.raises(ConfigError, match=r"offboard\.mode_retries: must be >= 0, got -1"):
        load_config(config_with(tmp_path / "bad.yaml", mode_retries=-1))
    # the config's timeout is used without --heartbeat-timeout, and the option wins over it
    port = free_udp_port()
    out = run("fly", "--url", f"udpin:127.0.0.1:{port}", "--config", c, timeout=20)
    assert out.returncode == 1 and "within 1.2 s" in out.stderr
    out = run("fly", "--url", f"udpin:127.0.0.1:{port}", "--config", c, "--heartbeat-timeout", "0.8")
    assert out.returncode == 1 and "within 0.8 s" in out.stderr


def config_with(path, **offboard) -> str:
    """The bundled demo config with ``offboard`` keys set, written to ``path`` (YAML); returns its path."""
    from importlib import resources

    cfg = yaml.safe_load(resources.files("funnelpilot").joinpath("data", "demo.yaml").read_text())
    cfg["offboard"].update(offboard)
    path.write_text(yaml.safe_dump(cfg))
    return str(path)


def test_ardupilot_climb_rate_thrust_refused_with_strict_json_then_allowed_by_config(tmp_path):
    port = free_udp_port()
    mock = start_mock("ardupilot", port, "--param", "GUID_OPTIONS=0")
    try:
        out = run("fly", "--url", f"udpin:127.0.0.1:{port}", "--arm", "--duration", "0.5", "--json")
        allow = config_with(tmp_path / "allow.yaml", allow_climb_rate_thrust=True)
        allowed = run(
            "fly", "--url", f"udpin:127.0.0.1:{port}", "--arm", "--duration", "0.5", "--json", "--config", allow
        )
    finally:
        mock.terminate()
        mock.wait(timeout=10)
    flight = strict_json(out.stdout)["flight"]  # nothing engaged: NaN figures are null, not NaN
    assert out.returncode == 1 and flight["stop_reason"] == "unsafe-config" and flight["axes"] == {}
    assert flight["link"]["latency_ms_median"] is None
    assert "offboard.allow_climb_rate_thrust: true" in flight["message"]
    flown = strict_json(allowed.stdout)["flight"]
    assert allowed.returncode == 0, allowed.stderr
    assert flown["engaged"] and flown["stop_reason"] == "duration"
    assert any("thrust read as a climb rate" in w for w in flown["warnings"])


def test_the_wrong_autopilot_is_named(tmp_path):
    port = free_udp_port()
    mock = start_mock("px4", port)
    try:
        out = run(
            "fly", "--url", f"udpin:127.0.0.1:{port}", "--autopilot", "ardupilot", "--heartbeat-timeout", "1.5",
            timeout=30,
        )  # fmt: skip
    finally:
        mock.terminate()
        mock.wait(timeout=10)
    assert out.returncode == 1
    assert "no ardupilot HEARTBEAT" in out.stderr and "autopilot 12 (px4)" in out.stderr
    assert "a PX4 autopilot answered: fly it with --autopilot px4, or auto" in out.stderr


def test_duration_inf_flies_until_stopped(tmp_path):
    port = free_udp_port()
    mock = start_mock("px4", port)
    log = tmp_path / "f.tlog"
    fly = subprocess.Popen(
        cli_argv("fly", "--url", f"udpin:127.0.0.1:{port}", "--arm", "--duration", "inf", "--json", "--log", str(log)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and (not log.with_suffix(".csv").exists() or _rows(log) < 300):
            time.sleep(0.1)
        fly.send_signal(signal.SIGINT)
        stdout, stderr = fly.communicate(timeout=30)
    finally:
        if fly.poll() is None:
            fly.kill()
        mock.terminate()
        mock.wait(timeout=10)
    assert fly.returncode == 0, stderr
    flight = strict_json(stdout)["flight"]
    assert flight["stop_reason"] == "interrupted" and flight["engaged"] and flight["steps"] >= 300
    conn = mavutil.mavlink_connection(str(log))
    assert conn.recv_match(type="SET_ATTITUDE_TARGET") is not None


def _rows(log) -> int:
    with open(log.with_suffix(".csv")) as f:
        return sum(1 for _ in f) - 1


def test_plot_without_matplotlib_is_refused_before_the_run(tmp_path, monkeypatch, capsys):
    import importlib.util

    from funnelpilot import cli

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "matplotlib" else real(name, *a))
    status = cli.main(["sim", "--config", "demo", "--plot", str(tmp_path / "figs"), "--json", "--no-progress"])
    captured = capsys.readouterr()
    assert status == 2 and captured.out == ""
    assert "the figures need matplotlib, not installed: pip install 'funnelpilot[plots]'" in captured.err
    assert not (tmp_path / "figs").exists()


def test_replay_plot_without_matplotlib_is_refused(tmp_path, monkeypatch, capsys):
    import importlib.util

    from funnelpilot.replay.cli import main as replay_main

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "matplotlib" else real(name, *a))
    status = replay_main([str(tmp_path / "any.tlog"), "--plot", "--out", str(tmp_path / "out")])
    assert status == 2
    assert "--plot: the figures need matplotlib, not installed" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("command", [["fly", "--url", "udpin:127.0.0.1:0"], ["demo"]])
def test_a_log_path_with_no_name_is_a_directory_error(tmp_path, command):
    """``--log .`` names no file (pathlib's with_suffix raised 'has an empty name': fly printed it, demo crashed)."""
    out = run(*command, "--log", ".", cwd=tmp_path, timeout=30)
    assert out.returncode == 2, out.stderr
    assert "--log .: is a directory" in out.stderr and "Traceback" not in out.stderr


def test_prestream_zero_still_streams_setpoints_before_the_mode_request(tmp_path):
    """offboard.prestream_s: 0 sends the minimum of setpoints first (PX4 refuses OFFBOARD without them); before,
    the first request was always refused and the retry's 0.5 s wall delay cost ~14 s of sim time in lockstep."""
    port = free_udp_port()
    mock = start_mock("px4", port)
    log = tmp_path / "f.tlog"
    try:
        cfg = config_with(tmp_path / "p0.yaml", prestream_s=0.0)
        out = run("fly", "--url", f"udpin:127.0.0.1:{port}", "--arm", "--duration", "1", "--json", "--config", cfg,
                  "--log", str(log))  # fmt: skip
    finally:
        mock.terminate()
        mock.wait(timeout=10)
    assert out.returncode == 0, out.stderr
    conn = mavutil.mavlink_connection(str(log))
    requests = acks = 0
    setpoints_before = None
    n_setpoints = 0
    while (msg := conn.recv_match()) is not None:
        kind = msg.get_type()
        if kind == "SET_ATTITUDE_TARGET":
            n_setpoints += 1
        elif kind == "COMMAND_LONG" and msg.command == 176 and int(msg.param2) == 6:
            requests += 1
            setpoints_before = n_setpoints if setpoints_before is None else setpoints_before
        elif kind == "COMMAND_ACK" and msg.command == 176 and requests and acks == 0:
            acks += 1
            assert msg.result == 0  # ACCEPTED the first time
    assert requests == 1 and setpoints_before >= 5


def test_replay_out_onto_a_file_is_a_usage_error(tmp_path, capsys):
    from funnelpilot.replay.cli import main as replay_main

    target = tmp_path / "out.txt"
    target.write_text("keep me\n")
    assert replay_main([str(tmp_path / "any.tlog"), "--out", str(target), "--json"]) == 2
    assert f"--out {target}: is a file, not a directory" in capsys.readouterr().err
    assert target.read_text() == "keep me\n"
