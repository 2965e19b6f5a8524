"""``funnelpilot replay`` on logs as they come (issue 18): the flight segments of every shared log, and the log shapes
without RATE/IMU (ArduPilot: PIDR/PIDP/PIDY, or the attitude differentiated) or without vehicle_angular_velocity
(older PX4), made from the shared logs by leaving messages out by their ids (tests/logcraft.py)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from funnelpilot.replay.cli import main
from funnelpilot.replay.readers import read_log
from funnelpilot.replay.segments import FlightLog, flight_segments

from .conftest import shared_path
from .logcraft import dataflash_formats, dataflash_pack, dataflash_rewrite, dataflash_unpack, ulog_without

BIN = "arducopter-hexa-loiter.bin"
ULG = "px4-sitl-takeoff-loiter-land.ulg"


def replay_json(capfd, *argv) -> tuple[int, dict, str]:
    rc = main([str(a) for a in argv] + ["--no-progress", "--json"])
    out, err = capfd.readouterr()
    return rc, (json.loads(out) if out.strip() else {}), err


# ------------------------------------------------------------------------------------------------- segments


def test_every_sitl_tlog_replays_with_its_segments(tmp_path, capfd):
    """(The logs of ../shared/logs: test_replay.py's test_shared_log_replays_to_csv_json_and_plots, and below.)"""
    logs = sorted(shared_path("sitl").glob("*/*.tlog"))
    assert len(logs) >= 7
    rc = main([*map(str, logs), "--out", str(tmp_path), "--jobs", "2", "--no-progress"])
    out, err = capfd.readouterr()
    assert rc == 0, err
    rows = [json.loads(line) for line in (tmp_path / "fleet.jsonl").read_text().splitlines()]
    for log in logs:
        mine = [r for r in rows if r["log"] == str(log)]
        assert mine[0]["segment"] == "log" and "error" not in mine[0], mine[0]
        segs = [r for r in mine if r["segment"] != "log"]
        assert segs, log
        assert all({"start_s", "end_s", "mode", "airborne"} <= set(r) for r in segs)
        assert any(r["used"] for r in segs), log
        # the figures of the log are those of its used (airborne) segments: no more samples than they hold
        used_s = sum(r["duration_s"] for r in segs if r["used"])
        assert mine[0]["used"] <= used_s + 0.02


def test_a_log_that_sits_on_the_ground_is_estimated_over_its_airborne_segments_only(tmp_path, capfd):
    path = shared_path("logs", ULG)
    rc, doc, err = replay_json(capfd, path, "--out", tmp_path)
    assert rc == 0, err
    (e,) = doc["logs"]
    segs = e["segments"]
    assert [s["mode"] for s in segs if s["used"]] == ["AUTO_TAKEOFF", "AUTO_LOITER", "AUTO_RTL"]
    assert all(s["airborne"] and s["armed"] for s in segs if s["used"])
    assert not any(s["used"] for s in segs if not s["airborne"])
    used = [s for s in segs if s["used"]]
    assert e["used_s"] == pytest.approx(used[-1]["end_s"] - used[0]["start_s"], abs=0.02)  # 11.4 of 30.9 s
    t = np.loadtxt(e["csv"], delimiter=",", skiprows=1, usecols=0)
    assert t.min() >= used[0]["start_s"] and t.max() <= used[-1]["end_s"]
    rc, whole, _ = replay_json(capfd, path, "--out", tmp_path / "all", "--segments", "all")
    (w,) = whole["logs"]
    assert w["samples"] > 2.5 * e["samples"] and all(s["used"] for s in w["segments"])
    assert w["axes"]["roll"]["delta_hat_rms"] != e["axes"]["roll"]["delta_hat_rms"]


def test_dataflash_segments_from_arm_and_land_events():
    record = read_log(shared_path("logs", BIN))
    state = [(round(s.start_s, 1), s.mode, s.armed, s.airborne) for s in record.segments]
    # EV ARMED 64.70 s (before the first ATT), NOT_LANDED 70.49 s, LAND_COMPLETE 130.89 s, DISARMED 133.98 s
    assert [x[1:] for x in state] == [
        ("LOITER", True, False),
        ("LOITER", True, True),
        ("LOITER", True, False),
        ("LOITER", False, False),
    ]
    assert state[1][0] == pytest.approx(70.5, abs=0.1) and state[2][0] == pytest.approx(130.9, abs=0.1)
    assert record.segment_used == [False, True, False, False]


def test_segments_cut_where_a_channel_changes():
    flight = FlightLog(
        armed=[(0.0, False), (5.0, True), (9.0, False)],
        airborne=[(2.0, False), (6.0, True), (8.0, False)],  # its first value holds before 2.0
        modes=[(0.0, "A"), (7.0, "B")],
    )
    segs = [(s.start_s, s.end_s, s.mode, s.armed, s.airborne) for s in flight_segments(flight, 0.0, 10.0)]
    assert segs == [
        (0.0, 5.0, "A", False, False),
        (5.0, 6.0, "A", True, False),
        (6.0, 7.0, "A", True, True),
        (7.0, 8.0, "B", True, True),
        (8.0, 9.0, "B", True, False),
        (9.0, 10.0, "B", False, False),
    ]
    (whole,) = flight_segments(None, 0.0, 1.0)  # nothing known: one segment, used
    assert whole.armed and whole.airborne and whole.mode == "unknown"


# ---------------------------------------------------------------------------------------------- log shapes


def _pid_from_rate(data: bytes, degrees: bool):
    """``extra`` for dataflash_rewrite of ``data``: PIDR/PIDP/PIDY made from each RATE message (Tar = *Des, Act =
    the rate), in rad/s as Copter logs them or deg/s as Plane does."""
    scale = 1.0 if degrees else math.pi / 180.0
    formats = dataflash_formats(data)

    def extra(name: str, msg: bytes) -> bytes:
        if name != "RATE":
            return b""
        m = dataflash_unpack(formats, msg)
        out = b""
        for pid, (des, act) in zip(("PIDR", "PIDP", "PIDY"), (("RDes", "R"), ("PDes", "P"), ("YDes", "Y"))):
            tar, rate = m[des] * scale, m[act] * scale
            out += dataflash_pack(formats, pid, [m["TimeUS"], tar, rate, tar - rate, 0.0, 0.0, 0.0, 0.0])
        return out

    return extra


_HEXA: dict = {}


def hexa_replayed(out, capfd) -> dict:
    """The shared DataFlash log's replay entry as it comes (once per module)."""
    if "entry" not in _HEXA:
        rc, doc, err = replay_json(capfd, shared_path("logs", BIN), "--out", out)
        assert rc == 0, err
        _HEXA["entry"] = doc["logs"][0]
    return _HEXA["entry"]


@pytest.mark.parametrize("unit", ["rad/s", "deg/s"])
def test_dataflash_with_pid_messages_but_no_rate_or_imu_replays(unit, tmp_path, capfd):
    src = shared_path("logs", BIN)
    data = src.read_bytes()
    crafted = tmp_path / "att-pid-only.bin"
    crafted.write_bytes(dataflash_rewrite(data, {"RATE", "IMU"}, _pid_from_rate(data, unit == "deg/s")))
    rc, doc, err = replay_json(capfd, crafted, "--out", tmp_path)
    assert rc == 0, err
    (e,) = doc["logs"]
    assert e["rates_signal"] == "PIDR/PIDP/PIDY.Act" and e["input_signal"] == "PIDR/PIDP/PIDY.Tar"
    assert any(f"Tar and Act read as {unit}" in n for n in e["notes"])
    assert any(m.startswith("body rates: no RATE") for m in e["missing"])
    o = hexa_replayed(tmp_path / "orig", capfd)
    for axis in ("roll", "pitch", "yaw"):  # the same data as RATE's: the same figures
        assert e["axes"][axis]["delta_hat_rms"] == pytest.approx(o["axes"][axis]["delta_hat_rms"], rel=1e-5)


def test_dataflash_with_attitude_and_nothing_else_replays_the_attitude(tmp_path, capfd):
    crafted = tmp_path / "att-only.bin"
    crafted.write_bytes(dataflash_rewrite(shared_path("logs", BIN).read_bytes(), {"RATE", "IMU", "CTUN"}))
    rc, doc, err = replay_json(capfd, crafted, "--out", tmp_path)
    assert rc == 0, err
    (e,) = doc["logs"]
    assert e["rates_signal"].startswith("d/dt ATT.Roll/Pitch/Yaw") and e["input_kind"] == "none"
    assert any("limited by the attitude's 9.8 Hz" in n for n in e["notes"])
    said = " | ".join(e["missing"])
    assert "body rates: no RATE, PIDR/PIDP/PIDY or IMU" in said and "input: no RATE desired rates" in said
    assert "thrust: no CTUN.ThO" in said
    assert e["axes"]["roll"]["delta_hat_rms"] > 0


@pytest.mark.parametrize(
    ("topics", "rates"),
    [
        ({"vehicle_angular_velocity"}, "sensor_combined.gyro_rad"),
        ({"vehicle_angular_velocity", "sensor_combined"}, "d/dt vehicle_attitude.q (attitude differentiated)"),
    ],
)
def test_ulog_without_vehicle_angular_velocity_replays(topics, rates, tmp_path, capfd):
    crafted = tmp_path / "older-px4.ulg"
    crafted.write_bytes(ulog_without(shared_path("logs", ULG).read_bytes(), topics))
    rc, doc, err = replay_json(capfd, crafted, "--out", tmp_path)
    assert rc == 0, err
    (e,) = doc["logs"]
    assert e["rates_signal"] == rates
    assert any(m.startswith("body rates: no vehicle_angular_velocity") for m in e["missing"])
    assert e["input_signal"] == "vehicle_rates_setpoint.roll/pitch/yaw" and len(e["segments"]) == 7
