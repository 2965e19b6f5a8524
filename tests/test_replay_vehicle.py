"""The vehicle learned from a log (issue 18): the rate loop's first order and delay, the shaping check, the hover
thrust, the noise floor, and ``--suggest-config``, on logs whose answer is known.

The known answer: the mock's own identification flight (``sitl_mock.excite``: its vehicle flown by random rate steps
in its offboard mode, logged through its own codec) with a PX4 rate loop of P only, no gyro or yaw-torque filter
and no motor lag. Its closed rate loop is then exactly first order, T = J / (a P) per axis (J the true inertia, a
the torque per unit), with one 4 ms period of delay (a setpoint moves the motors one step after the ATTITUDE it
answers): roll/pitch 0.033 / (3 x 0.15) = 0.0733 s, yaw 0.061 / (1 x 0.2) = 0.305 s. Measured on 8 s: -3.2, -2.5,
-0.6 %, delays 3.4-3.8 ms.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math

import numpy as np
import pytest
import yaml

from funnelpilot.cli import main as funnelpilot_main
from funnelpilot.config import load_config, validate
from funnelpilot.replay.cli import main
from funnelpilot.replay.identify import first_order, fit_rate_loop, noise_floor
from funnelpilot.replay.readers import read_log
from sitl_mock.excite import excite
from sitl_mock.settings import settings_from_config

from .conftest import free_udp_port

#: The mock of the known answer: P only on every axis, filters and motor lag off; the demo's inertia and authority.
PURE = {
    "scenario": {"name": "pure", "duration_s": 2.0, "dt_s": 0.004, "reference_deg": ["0", "0", "0"]},
    "plant": {"inertia": [0.029, 0.029, 0.055], "inertia_uncertainty": [0.004, 0.004, 0.006]},
    "mock": {
        "rate_gains": {"p": [0.15, 0.15, 0.2], "i": [0, 0, 0], "d": [0, 0, 0], "ff": [0, 0, 0]},
        "motor_time_constant_s": 0.0,
        "torque_per_unit_nm": [3.0, 3.0, 1.0],
    },
}
FILTERS_OFF = {"IMU_GYRO_CUTOFF": 0.0, "MC_YAW_TQ_CUTOFF": 0.0}
AXES = ("roll", "pitch", "yaw")


def configured_time_constants(cfg: dict) -> np.ndarray:
    """T = J / (a P) per axis [s] of a P-only rate loop."""
    j = np.add(cfg["plant"]["inertia"], cfg["plant"]["inertia_uncertainty"])
    return j / (np.array(cfg["mock"]["torque_per_unit_nm"]) * np.array(cfg["mock"]["rate_gains"]["p"]))


@pytest.fixture(scope="module")
def pure_log(tmp_path_factory):
    root = tmp_path_factory.mktemp("pure")
    config = root / "pure.yaml"
    config.write_text(yaml.safe_dump(PURE))
    cfg = load_config(config)
    settings = dataclasses.replace(settings_from_config(cfg, "px4"), params=FILTERS_OFF)
    log = root / "mock-excite.tlog"
    log.write_bytes(excite(settings, duration_s=8.0, step_rad_s=0.5, seed=1))
    return {"log": log, "config": config, "cfg": cfg, "root": root}


def test_suggest_config_recovers_the_mocks_configured_rate_loop(pure_log, capfd):
    out = pure_log["root"] / "suggested.yaml"
    rc = main(
        [str(pure_log["log"]), "--config", str(pure_log["config"]), "--rate", "250", "--json", "--no-progress"]
        + ["--out", str(pure_log["root"] / "replay"), "--suggest-config", str(out)]
    )
    stdout, err = capfd.readouterr()
    assert rc == 0, err
    (entry,) = json.loads(stdout)["logs"]
    # the flight: armed in the air, POSCTL for a second, then OFFBOARD (the one mode that flies the setpoint sent)
    assert [(s["mode"], s["airborne"], s["used"]) for s in entry["segments"]] == [
        ("POSCTL", True, False),
        ("OFFBOARD", True, True),
    ]
    expected = configured_time_constants(pure_log["cfg"])
    fits = entry["vehicle"]["rate_loop"]["axes"]
    found = np.array([fits[a]["time_constant_s"] for a in AXES])
    print("T_r identified", found.round(4), "configured", expected.round(4))
    assert np.all(np.abs(found / expected - 1.0) < 0.15), (found, expected)
    for a in AXES:
        assert fits[a]["quality"] == "good" and fits[a]["r2"] > 0.99
        assert 0.0 <= fits[a]["delay_s"] <= 3 * 0.004  # one period, seen through the held setpoint
        assert fits[a]["shaping"]["shows"] is False  # PX4 flies offboard rates without shaping
    suggested = load_config(out)  # what sim and fly load
    assert np.allclose(suggested["offboard"]["rate_loop_time_constant_s"], found, rtol=1e-3)
    text = out.read_text()
    assert all("#" in line for line in text.splitlines() if ":" in line and not line.rstrip().endswith(":"))
    assert "rate_loop_time_constant_s" in text and "mock-excite.tlog: identified" in text
    assert funnelpilot_main(["sim", "--config", str(out), "--json", "--no-progress"]) == 0
    capfd.readouterr()
    port = free_udp_port()  # fly takes the config and waits for a vehicle: no HEARTBEAT here, status 1, not 2
    fly = ["fly", "--url", f"udpin:127.0.0.1:{port}", "--config", str(out), "--heartbeat-timeout", "0.2"]
    rc = funnelpilot_main(fly)
    err = capfd.readouterr().err
    assert rc == 1 and "config error" not in err and "HEARTBEAT" in err, err


def test_ardupilot_shaping_shows_where_the_steps_exceed_its_acceleration_limits(tmp_path):
    cfg = load_config(None)
    cfg = validate(dict(copy.deepcopy(cfg), scenario=dict(cfg["scenario"], disturbance=None)), "demo")
    log = tmp_path / "ardupilot-excite.tlog"
    log.write_bytes(excite(settings_from_config(cfg, "ardupilot"), duration_s=6.0, step_rad_s=1.0, seed=3))
    record = read_log(log, rate_hz=250.0)
    assert [s.mode for s, used in zip(record.segments, record.segment_used) if used] == ["GUIDED_NOGPS"]
    from funnelpilot.replay.identify import rate_loop

    fits = rate_loop(record)["axes"]
    yaw = fits["yaw"]["shaping"]  # ATC_ACCEL_Y_MAX 27000 cdeg/s^2 = 4.7 rad/s^2, met by 1 rad/s steps at once
    assert yaw["shows"] is True and yaw["sse_ratio"] < 0.8
    assert 0.5 * 4.71 < yaw["accel_limit_rad_s2"] < 3 * 4.71


# ------------------------------------------------------------------------------------------------ pure parts


@pytest.mark.parametrize("alpha", [0.999, 0.2])  # one block, and many (alpha^-k would overflow in one)
def test_first_order_blocks_equal_the_recursion(alpha):
    x = np.random.default_rng(0).normal(size=5000)
    y = [0.3]
    for v in x:
        y.append(alpha * y[-1] + v)
    assert np.allclose(first_order(x, alpha, 0.3), y, rtol=1e-10, atol=1e-9)


@pytest.mark.parametrize(("t_s", "delay_s", "hz"), [(0.07, 0.02, 100.0), (0.3, 0.05, 250.0)])
def test_fit_recovers_a_first_order_with_delay(t_s, delay_s, hz):
    """A first order with delay at 1 kHz, its setpoint random steps, sampled at ``hz`` with 0.01 rad/s of noise:
    T within 5 %, the delay within one period less half a period (the held setpoint lags by half a period)."""
    rng = np.random.default_rng(3)
    fine = 1e-3
    n = int(20 / fine)
    sp = np.repeat(rng.normal(0, 0.5, n // 300 + 1), 300)[:n]
    y = first_order((1 - math.exp(-fine / t_s)) * np.roll(sp, int(delay_s / fine)), math.exp(-fine / t_s), 0.0)[1:]
    step = int(round(1 / hz / fine))
    u, yy = sp[::step], y[::step] + rng.normal(0, 0.01, y[::step].size)
    fit = fit_rate_loop(u, yy, np.ones(u.size, dtype=bool), 1 / hz)
    assert fit["quality"] == "good"
    assert fit["time_constant_s"] == pytest.approx(t_s, rel=0.05)
    assert abs(fit["delay_s"] - (delay_s - 0.5 / hz)) < 1.0 / hz


def test_noise_floor_of_white_noise_is_its_sigma(pure_log):
    record = read_log(pure_log["log"])
    rng = np.random.default_rng(4)
    s = record.attitude_stream
    sigma = 0.002  # rad
    noisy = dataclasses.replace(s, values=s.values + rng.normal(0, sigma, s.values.shape))
    out = noise_floor(dataclasses.replace(record, attitude_stream=noisy))
    for a in AXES:
        assert out["sigma_rad"][a] == pytest.approx(sigma, rel=0.15)
    assert out["gamma_min_deg"] == pytest.approx(5 * math.degrees(max(out["sigma_rad"].values())))
