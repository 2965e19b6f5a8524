"""A mock flight's own log, replayed: the estimate matches the mock's true disturbance (issue 4's check with the
truth known). The mock records what it flew; the truth of the Delta the USDE sees over MAVLink is
d/dt(Gamma omega) - Gamma (omega_sp - omega) / T_r (docs/derivation.md, section 6)."""

from __future__ import annotations

import csv
import json
import re
import subprocess

import numpy as np

from funnelpilot.config import load_config
from funnelpilot.vehicle.kinematics import body_to_euler_rates

from .conftest import cli_argv, free_udp_port, start_mock


def _read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def test_replayed_mock_flight_estimates_the_true_disturbance(tmp_path):
    port = free_udp_port()
    mock_csv = tmp_path / "mock.csv"
    mock = start_mock("px4", port, "--log", str(mock_csv))
    try:
        fly = subprocess.run(
            cli_argv(
                "fly",
                "--url",
                f"udpin:127.0.0.1:{port}",
                "--duration",
                "4",
                "--arm",
                "--json",
                "--log",
                str(tmp_path / "flight.tlog"),
            ),
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        mock.terminate()
        summary, _ = mock.communicate(timeout=10)
    assert fly.returncode == 0, fly.stderr
    # Under heavy load the mock may step without the command (lockstep timeout): it then flies the previous
    # setpoint while the client's log holds the new one, and the replay cannot know. Count them.
    timeouts = int(re.search(r"lockstep_timeouts=(\d+)", summary).group(1))
    out = subprocess.run(
        cli_argv(
            "replay",
            str(tmp_path / "flight.tlog"),
            "--json",
            "--rate",
            "250",
            "--out",
            str(tmp_path / "replay"),
            "--no-progress",
        ),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    entry = json.loads(out.stdout)["logs"][0]
    assert "SET_ATTITUDE_TARGET" in entry["input_signal"] and entry["gaps"] == []
    rep = _read_csv(next((tmp_path / "replay").glob("*.csv")))
    truth = _read_csv(mock_csv)
    t_r = np.array(load_config(None)["offboard"]["rate_loop_time_constant_s"])[:, None]
    euler = np.stack([truth["roll_rad"], truth["pitch_rad"], truth["yaw_rad"]])
    rates = np.stack([truth["p_rad_s"], truth["q_rad_s"], truth["r_rad_s"]])
    rate_sp = np.stack([truth["p_sp_rad_s"], truth["q_sp_rad_s"], truth["r_sp_rad_s"]])
    omega2 = body_to_euler_rates(euler, rates)
    t = truth["t_s"]
    # the setpoint received at t_n acts over [t_n, t_n+1]: compare it with the rate change over the same step
    delta = np.diff(omega2, axis=1) / np.diff(t) - body_to_euler_rates(euler, (rate_sp - rates) / t_r)[:, :-1]
    engaged = np.linalg.norm(rate_sp, axis=0)[:-1] > 0
    t_mid = t[:-1]
    grid = rep["t_s"]
    inside = (grid > t_mid[engaged][0] + 0.5) & (grid < t_mid[engaged][-1] - 0.1)
    errs, scales = [], []
    for i, axis in enumerate(("roll", "pitch", "yaw")):
        true_i = np.interp(grid[inside], t_mid[engaged], delta[i, engaged])
        est = rep[f"delta_hat_{axis}_rad_s2"][inside]
        errs.append(np.sqrt(np.mean((est - true_i) ** 2)))
        scales.append(np.sqrt(np.mean(true_i**2)))
    rel = np.array(errs) / np.array(scales)
    print("replayed Delta_hat vs the mock's truth: RMS error", np.round(errs, 4), "rad/s^2; relative", np.round(rel, 3))
    # measured: 5 %, 5 %, 22 % (roll, pitch, yaw). On yaw the mock flies PX4's 2 Hz yaw torque filter and 50 ms
    # motors, which (M3) puts into Delta: a Delta that changes faster than the USDE's k resolves, and the replay
    # (which knows neither) sees the setpoint a step before the motors do (before issue 16: 5 %, 2 %, 4 %)
    bound = np.array((0.10, 0.10, 0.30)) if timeouts == 0 else 0.40
    assert np.all(rel < bound), (rel, timeouts)
