"""``funnelpilot replay``: the shared real logs, a synthetic flight whose disturbance is known, and bad logs.

The synthetic flight: the rigid body (vehicle/rigid_body.py) with the demo inertia and a known torque disturbance,
under an ideal first-order body-rate loop with the demo's T_r (run at 1 kHz), an attitude P loop at 100 Hz giving
the rate setpoint; logged at 100 Hz as ATTITUDE + ATTITUDE_TARGET (body rates, q of the reference), each frame
preceded by an 8-byte big-endian microsecond timestamp as MAVProxy writes it. The true lumped disturbance is
Delta = d/dt(Gamma omega) - Gamma (omega_sp - omega) / T_r at each logged sample.

Stated error (k = 0.02 s, the demo's): RMS(Delta_hat - Delta) below 6 % of RMS(Delta) on every axis (measured:
4.5 % roll, 1.7 % pitch, 2.3 % yaw) and max |Delta_hat - Delta| below 2 k delta with delta = max |dDelta/dt|
(Theorem 3 gives about k delta; measured 1.3-1.6 k delta, the rest from holding the input over the 10 ms period).
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest

from funnelpilot.config import load_config
from funnelpilot.replay.cli import main
from funnelpilot.replay.estimate import (
    Settings,
    estimate,
    euler_input,
    grid_time,
    run_usde,
    segments,
    usde_sequential,
    warmup_samples,
)
from funnelpilot.replay.readers import detect_format, read_log
from funnelpilot.replay.record import RawLog, Stream, resample
from funnelpilot.types import Command, VehicleState
from funnelpilot.vehicle.kinematics import (
    body_to_euler_rates,
    euler_accel,
    euler_to_body_rates,
    euler_to_quaternion,
    vec3,
)
from funnelpilot.vehicle.rigid_body import RigidBody

from .conftest import shared_path

DEG = np.pi / 180.0
SHARED = {
    "ulog": ("px4-sitl-takeoff-loiter-land.ulg", 30.87, "vehicle_rates_setpoint.roll/pitch/yaw"),
    "dataflash": ("arducopter-hexa-loiter.bin", 83.84, "RATE.RDes/PDes/YDes"),
    "tlog": ("ardusub-dive.tlog", 263.63, "none ("),
}

# The synthetic flight: demo inertia and rate-loop time constants, the demo's disturbance torques [N m].
J = np.array([0.029, 0.029, 0.055])
T_R = np.array([0.07, 0.07, 0.3])
K_USDE = 0.02
LOG_HZ, INNER_HZ, DURATION_S = 100, 1000, 10.0
T0_MS = 5000


def disturbance(t: float) -> np.ndarray:
    return np.array(
        [0.05 * np.sin(1.3 * t) + 0.02 * np.sin(4.1 * t), 0.04 * np.cos(0.9 * t) + 0.02, 0.01 * np.sin(0.7 * t)]
    )


def reference(t: float) -> tuple[np.ndarray, np.ndarray]:
    r = np.array([10 * np.sin(0.5 * t), 8 * np.cos(0.4 * t) - 8, 20 * np.sin(0.2 * t)]) * DEG
    r_dot = np.array([5 * np.cos(0.5 * t), -3.2 * np.sin(0.4 * t), 4 * np.cos(0.2 * t)]) * DEG
    return r, r_dot


def rate_loop_torque(omega: np.ndarray, omega_sp: np.ndarray) -> np.ndarray:
    """An ideal first-order rate loop: F = J (omega_sp - omega) / T_r + omega x J omega [N m]."""
    gyro = vec3(
        (J[2] - J[1]) * omega[1] * omega[2], (J[0] - J[2]) * omega[0] * omega[2], (J[1] - J[0]) * omega[0] * omega[1]
    )
    return J * (omega_sp - omega) / T_R + gyro


def synthetic_flight() -> tuple[list[tuple[float, bytes]], np.ndarray, np.ndarray]:
    """Frames (t [s], tlog bytes) of the synthetic flight, the log times [s] and the true Delta (N, 3) [rad/s^2]."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    plant = RigidBody(J, disturbance=disturbance)
    state = VehicleState(np.zeros(3), np.zeros(3))
    autopilot = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    gimbal = mavlink2.MAVLink(None, srcSystem=1, srcComponent=154)
    frames: list[tuple[float, bytes]] = []
    times, truth = [], []
    h = 1.0 / INNER_HZ

    def put(mav, msg, t: float) -> None:
        frames.append((t, struct.pack(">Q", int((1.7e9 + t) * 1e6)) + msg.pack(mav)))

    for k in range(int(DURATION_S * LOG_HZ) + 1):
        t = k / LOG_HZ
        euler, omega = state.euler_rad, state.body_rates_rad_s
        r, r_dot = reference(t)
        omega_sp = euler_to_body_rates(euler, 4.0 * (r - euler) + r_dot)
        ms = T0_MS + int(round(t * 1000))
        put(autopilot, autopilot.attitude_encode(ms, *euler, *omega), t)
        put(autopilot, autopilot.attitude_target_encode(ms, 0, euler_to_quaternion(r), *omega_sp, 0.5), t)
        if k % LOG_HZ == 0:
            put(autopilot, autopilot.heartbeat_encode(2, 3, 0, 0, 0), t)
            put(gimbal, gimbal.attitude_encode(ms, *euler, *omega), t)
        omega_dot = plant.body_accel(omega, rate_loop_torque(omega, omega_sp), disturbance(t))
        times.append(ms / 1000.0)
        truth.append(euler_accel(euler, omega, omega_dot) - body_to_euler_rates(euler, (omega_sp - omega) / T_R))
        for j in range(INNER_HZ // LOG_HZ):
            torque = rate_loop_torque(state.body_rates_rad_s, omega_sp)
            state = plant.step(state, Command(torque, np.zeros(3)), t + j * h, h)
    return frames, np.array(times), np.array(truth)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    """The synthetic tlog, a copy with a 0.5 s hole, and the truth."""
    root = tmp_path_factory.mktemp("synthetic")
    frames, times, truth = synthetic_flight()
    full = root / "mock-flight.tlog"
    full.write_bytes(b"".join(f for _, f in frames))
    holed = root / "mock-flight-gap.tlog"
    holed.write_bytes(b"".join(f for t, f in frames if not 4.0 <= t < 4.5))
    return {"path": full, "gap": holed, "times": times, "truth": truth, "root": root}


def run(capfd, *argv) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv] + ["--no-progress"])
    out, err = capfd.readouterr()
    return rc, out, err


def strict_json(text: str) -> dict:
    def refuse(name):
        raise ValueError(f"non-strict JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


# ------------------------------------------------------------------------------------------------ shared logs


@pytest.mark.parametrize("fmt", sorted(SHARED))
def test_shared_log_replays_to_csv_json_and_plots(fmt, tmp_path, capfd):
    name, duration, signal = SHARED[fmt]
    path = shared_path("logs", name)
    rc, out, err = run(capfd, path, "--out", tmp_path, "--plot", "--json", "--segments", "all")
    assert rc == 0, err
    assert "Traceback" not in err
    doc = strict_json(out)
    (entry,) = doc["logs"]
    assert entry["format"] == fmt and entry["path"] == str(path)
    assert entry["duration_s"] == pytest.approx(duration, abs=0.5)
    assert entry["samples"] > 0.9 * duration * entry["rate_hz"]
    assert entry["input_signal"].startswith(signal)
    assert set(entry["axes"]) == {"roll", "pitch", "yaw"}
    assert entry["segments"] and all({"start_s", "end_s", "mode", "airborne"} <= set(s) for s in entry["segments"])
    assert entry["segments_choice"] == "all" and all(s["used"] for s in entry["segments"])
    for axis in entry["axes"].values():
        assert axis["delta_hat_rms"] > 0 and axis["delta_hat_max"] >= axis["delta_hat_rms"]
        assert axis["delta_dot_bound"] > 0
    assert 0.002 <= entry["suggested_k"] <= 1.0
    header, *rows = Path(entry["csv"]).read_text().splitlines()
    assert header.startswith("t_s,segment,roll_rad,pitch_rad,yaw_rad") and "delta_hat_yaw_rad_s2" in header
    assert len(rows) == entry["samples"]
    assert len(entry["plots"]) >= 4
    for plot in entry["plots"]:
        with open(plot, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    if fmt == "tlog":  # the ArduSub log: a few corrupt bytes, one telemetry gap, several components
        assert entry["skipped_bytes"] > 0 and len(entry["gaps"]) == 1
        assert entry["input_kind"] == "none" and "SERVO_OUTPUT_RAW" in entry["input_signal"]
        assert any("255/190" in n for n in entry["notes"])
    else:
        assert entry["skipped_bytes"] == 0 and entry["reference_signal"] is not None


def test_shared_logs_give_one_table(tmp_path, capfd):
    paths = [shared_path("logs", SHARED[f][0]) for f in sorted(SHARED)]
    rc, out, err = run(capfd, *paths, "--out", tmp_path)
    assert rc == 0, err
    lines = out.splitlines()
    assert lines[0].startswith("log ") and sum(line.startswith("log ") for line in lines) == 1
    rows = lines[2:5]
    assert [r.split()[0] for r in rows] == [p.name for p in paths]


def test_ulog_torque_input(tmp_path, capfd):
    path = shared_path("logs", SHARED["ulog"][0])
    rc, out, err = run(capfd, path, "--out", tmp_path, "--json", "--input", "torque", "--segments", "all")
    assert rc == 0, err
    (entry,) = strict_json(out)["logs"]
    assert entry["input_kind"] == "torque" and entry["input_signal"] == "vehicle_torque_setpoint.xyz"


# ------------------------------------------------------------------------------------------- synthetic flight


def _errors(record, est, times, truth):
    idx = np.rint((times - record.t_s[0]) * record.rate_hz).astype(int)
    keep = (idx >= 0) & (idx < record.t_s.size) & (times > times[0] + 10 * K_USDE)
    assert np.allclose(record.t_s[idx[keep]], times[keep])
    return est.delta_hat[idx[keep]] - truth[keep], truth[keep], keep


def test_synthetic_flight_delta_hat_matches_the_truth(synthetic):
    cfg = load_config(None)
    assert cfg["controller"]["usde"]["k"] == K_USDE and cfg["offboard"]["rate_loop_time_constant_s"] == list(T_R)
    record = read_log(synthetic["path"])
    assert record.format == "tlog" and record.input_kind == "rate_setpoint"
    assert record.input_signal == "ATTITUDE_TARGET.body_roll/pitch/yaw_rate"
    assert record.reference_signal == "ATTITUDE_TARGET.q"
    assert record.skipped_bytes == 0 and record.gaps == [] and record.samples == int(DURATION_S * LOG_HZ) + 1
    assert any("1/154" in n for n in record.notes)  # the second ATTITUDE source is reported, not used
    est = estimate(record, Settings.from_config(cfg))
    err, truth, _ = _errors(record, est, synthetic["times"], synthetic["truth"])
    rel_rms = np.sqrt(np.mean(err**2, axis=0)) / np.sqrt(np.mean(truth**2, axis=0))
    assert np.all(rel_rms < 0.06), rel_rms
    delta = np.abs(np.gradient(synthetic["truth"], synthetic["times"], axis=0)).max(axis=0)
    assert np.all(np.abs(err).max(axis=0) < 2.0 * K_USDE * delta), (np.abs(err).max(axis=0), K_USDE * delta)
    bound = np.array([est.axes[a]["delta_dot_bound"] for a in ("roll", "pitch", "yaw")])
    assert np.allclose(bound, delta, rtol=0.2), (bound, delta)
    assert est.suggested_k == pytest.approx(0.2 / bound.max(), rel=1e-9)
    # the P loop leaves the steady-state error Delta T_r / 4 (about 2 deg in roll), outside gamma = 1.5 deg at times
    assert est.funnel is not None and est.margin is not None
    assert (est.funnel["exit_count"] > 0) == bool(np.nanmin(est.margin) < 0)


def test_synthetic_flight_cli_json_csv_and_what_if(synthetic, tmp_path, capfd):
    rc, out, err = run(capfd, synthetic["path"], "--out", tmp_path, "--json", "--what-if")
    assert rc == 0, err
    (entry,) = strict_json(out)["logs"]
    assert entry["input_kind"] == "rate_setpoint" and entry["skipped_bytes"] == 0
    assert entry["what_if"]["reference"].startswith("ATTITUDE_TARGET.q")
    assert entry["funnel"]["exit_count"] == len(entry["funnel"]["exits"])
    header = (tmp_path / "mock-flight_tlog.csv").read_text().splitlines()[0].split(",")
    for column in ("input_roll_rad_s", "u_pitch_rad_s2", "delta_hat_yaw_rad_s2", "margin_roll", "law_u_yaw_rad_s2"):
        assert column in header


def test_a_gap_restarts_the_estimator(synthetic, capfd, tmp_path):
    record = read_log(synthetic["gap"])
    ((a, b),) = record.gaps
    assert a == pytest.approx(T0_MS / 1000 + 3.99) and b == pytest.approx(T0_MS / 1000 + 4.5)
    assert record.segment_start.sum() == 2 and not record.valid[(record.t_s > a) & (record.t_s < b)].any()
    est = estimate(record, Settings.from_config(load_config(None)))
    restart = np.flatnonzero(record.segment_start)[1]
    assert np.all(est.delta_hat[restart] == 0.0) and np.isnan(est.delta_hat[restart - 1]).all()
    err, truth, keep = _errors(record, est, synthetic["times"], synthetic["truth"])
    times = synthetic["times"][keep]
    settled = np.isfinite(err).all(axis=1) & ~((times > b) & (times < b + 10 * K_USDE))  # past the restart
    assert np.isnan(err[(times > a) & (times < b)]).all()
    rel_rms = np.sqrt(np.mean(err[settled] ** 2, axis=0)) / np.sqrt(np.mean(truth[settled] ** 2, axis=0))
    assert np.all(rel_rms < 0.06), rel_rms
    rc, out, _ = run(capfd, synthetic["gap"], "--out", tmp_path, "--json")
    assert rc == 0 and len(strict_json(out)["logs"][0]["gaps"]) == 1


def test_several_logs_one_table_and_one_error(synthetic, tmp_path, capfd):
    other = tmp_path / "second.tlog"
    other.write_bytes(synthetic["path"].read_bytes())
    missing = tmp_path / "missing.tlog"
    rc, out, err = run(capfd, synthetic["path"], other, missing, "--out", tmp_path / "out")
    assert rc == 2
    lines = out.splitlines()
    assert sum(line.startswith("log ") for line in lines) == 1
    assert lines[2].startswith("mock-flight.tlog") and lines[3].startswith("second.tlog")
    assert err.strip() == f"funnelpilot replay: {missing}: no such file"


# ------------------------------------------------------------------------------------------------- bad logs


def _write(path, data: bytes | str):
    if isinstance(data, str):
        data = data.encode()
    path.write_bytes(data)
    return path


def _random(path, n=20000, seed=1):
    path.write_bytes(np.random.default_rng(seed).integers(0, 256, n, dtype=np.uint8).tobytes())
    return path


def _heartbeats_only(path):
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    path.write_bytes(
        b"".join(struct.pack(">Q", 10**15 + i) + mav.heartbeat_encode(2, 3, 0, 0, 0).pack(mav) for i in range(50))
    )
    return path


BAD = {
    "missing": (lambda d, s: d / "nope.ulg", [], "no such file"),
    "empty": (lambda d, s: _write(d / "empty.tlog", b""), [], "empty file"),
    "random-bytes": (lambda d, s: _random(d / "noise.dat"), [], "unknown log format"),
    "unknown-extension": (
        lambda d, s: _write(d / "notes.txt", "flight notes\n" * 50),
        [],
        "unknown log format",
    ),
    "random-as-tlog": (lambda d, s: _random(d / "noise.tlog"), [], "no ATTITUDE message"),
    "random-forced-dataflash": (lambda d, s: _random(d / "noise.dat"), ["--format", "dataflash"], "DataFlash"),
    "random-forced-ulog": (lambda d, s: _random(d / "noise.dat"), ["--format", "ulog"], "cannot parse as a ULog"),
    "no-attitude": (lambda d, s: _heartbeats_only(d / "heartbeats.tlog"), [], "no ATTITUDE message"),
    "truncated-in-the-first-frame": (
        lambda d, s: _write(d / "cut.tlog", s["path"].read_bytes()[:14]),
        [],
        "no ATTITUDE",
    ),
    "truncated-after-one-sample": (
        lambda d, s: _write(d / "cut.tlog", s["path"].read_bytes()[:30]),
        [],
        "only 1 usable attitude sample(s)",
    ),
    "torque-not-in-log": (lambda d, s: s["path"], ["--input", "torque"], "no torque input"),
    "bad-rate": (lambda d, s: s["path"], ["--rate", "0"], "--rate must lie in"),
    "bad-config": (lambda d, s: s["path"], ["--config", "/nonexistent/replay-config.yaml"], "config error"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_logs_give_one_message_and_status_2(case, synthetic, tmp_path, capfd):
    make, extra, message = BAD[case]
    path = make(tmp_path, synthetic)
    rc, out, err = run(capfd, path, "--out", tmp_path / "out", *extra)
    assert rc == 2
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("funnelpilot replay: ") and message in lines[0], err
    assert out == ""


def test_truncated_shared_ulog_and_dataflash(tmp_path, capfd):
    for fmt, message in (("ulog", "no vehicle_attitude data"), ("dataflash", "no ATT message")):
        src = shared_path("logs", SHARED[fmt][0])
        cut = tmp_path / src.name
        cut.write_bytes(src.read_bytes()[:3000])
        rc, out, err = run(capfd, cut, "--out", tmp_path)
        assert rc == 2 and len(err.strip().splitlines()) == 1 and message in err, err


def test_truncated_tlog_is_read_up_to_the_cut(synthetic, tmp_path, capfd):
    data = synthetic["path"].read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[: len(data) // 2 + 7])
    rc, out, err = run(capfd, cut, "--out", tmp_path, "--json")
    assert rc == 0, err
    (entry,) = strict_json(out)["logs"]
    assert 0 < entry["skipped_bytes"] < 60  # the partial last frame
    assert entry["duration_s"] == pytest.approx(DURATION_S / 2, abs=0.2)


def test_corrupt_bytes_in_the_middle_are_skipped_and_counted(synthetic, tmp_path, capfd):
    data = bytearray(synthetic["path"].read_bytes())
    middle = len(data) // 2
    data[middle : middle + 300] = np.random.default_rng(7).integers(0, 256, 300, dtype=np.uint8).tobytes()
    bad = tmp_path / "damaged.tlog"
    bad.write_bytes(bytes(data))
    rc, out, err = run(capfd, bad, "--out", tmp_path, "--json")
    assert rc == 0, err
    (entry,) = strict_json(out)["logs"]
    assert entry["skipped_bytes"] >= 250  # at least the damaged frames
    assert entry["duration_s"] == pytest.approx(DURATION_S, abs=0.05)  # read past the damage to the end
    assert any("skipped bytes" in n for n in entry["notes"])
    rc, out, err = run(capfd, bad, "--out", tmp_path)
    assert rc == 0 and "damaged.tlog" in out and "skipped bytes" in out


# ------------------------------------------------------------------------------------------------ pure parts


def test_detect_format_by_magic(tmp_path):
    (tmp_path / "a.bin").write_bytes(b"ULog\x01\x12\x35\x01" + bytes(8))
    (tmp_path / "b.ulg").write_bytes(b"\xa3\x95\x80" + bytes(20))
    (tmp_path / "c.bin").write_bytes(struct.pack(">Q", 1) + b"\xfd" + bytes(20))
    assert [detect_format(tmp_path / n) for n in ("a.bin", "b.ulg", "c.bin")] == ["ulog", "dataflash", "tlog"]


def test_resample_unwraps_drops_duplicates_and_holds_commands():
    t = np.array([0.0, 0.1, 0.1, 0.3, 0.2, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0])  # a duplicate, one out of order
    yaw = np.pi - 0.05 + t  # crosses +pi at t = 0.05 s
    euler = np.column_stack([np.zeros(t.size), np.zeros(t.size), (yaw + np.pi) % (2 * np.pi) - np.pi])
    raw = RawLog("x", "tlog", Stream("att", t, euler, angles=True), Stream("rates", t, np.zeros((t.size, 3))))
    raw.inputs["rate_setpoint"] = Stream("sp", t, np.column_stack([np.arange(t.size)] * 3), hold=True)
    rec = resample(raw, rate_hz=20.0)
    assert rec.t_s.size == 21 and rec.gaps == [] and rec.samples == 21
    assert any("1 duplicate timestamps dropped, 1 samples out of order" in n for n in rec.notes)
    expected = (np.pi - 0.05 + rec.t_s + np.pi) % (2 * np.pi) - np.pi
    assert np.allclose(rec.euler_rad[:, 2], expected)  # interpolated across the wrap, wrapped back
    assert rec.input[1, 0] == 0 and rec.input[2, 0] == 1 and rec.input[3, 0] == 1  # zero-order hold


def test_batched_usde_equals_the_sample_by_sample_run(synthetic):
    record = read_log(synthetic["gap"])
    settings = Settings.from_config(load_config(None))
    omega2 = body_to_euler_rates(record.euler_rad.T, record.body_rates_rad_s.T, settings.pitch_limit_rad).T
    u, _ = euler_input(record, settings)
    batched = run_usde(record, omega2, u, settings.k_s)
    sequential = np.full_like(batched, np.nan)
    t = grid_time(record)
    for a, b in segments(record):
        sequential[a:b] = usde_sequential(t[a:b], omega2[a:b], u[a:b], settings.k_s)
    assert len(segments(record)) == 2 and all(b - a >= 4 * warmup_samples(K_USDE, LOG_HZ) for a, b in segments(record))
    np.testing.assert_allclose(batched, sequential, rtol=0, atol=1e-9, equal_nan=True)


def test_a_slow_log_is_not_all_gaps():
    t = np.arange(0.0, 5.0, 0.1)
    t = np.delete(t, np.s_[20:28])  # 0.9 s without samples
    z = np.zeros((t.size, 3))
    rec = resample(RawLog("x", "dataflash", Stream("att", t, z, angles=True), Stream("rates", t, z)), rate_hz=100.0)
    assert rec.gaps == [(pytest.approx(1.9), pytest.approx(2.8))]
