"""The mock beside the real SITLs: the client of before issue 16 (mapping (M1)/(M2), the USDE fed u_applied) flown
on the mock's flavours with the configs of the SITL flights in ``../shared/sitl/``, and the same figures read off
those flights' logs.

Each flight: 20 s, the flight's own config, the mock's airframe of that SITL (``mock.airframe``: PX4's SIH quad X,
ArduPilot's ``--model +``) and the parameters the SITL ran with (ArduPilot's copter.parm yaw gains, and
ATC_ACCEL_Y_MAX 0 for the third flight), no disturbance (the SITLs had none), the vehicle hovering level when the
client engages. Figures per axis: the tracking std over the second half [deg] (what ``fly --json`` reports), the
share of steps after the first second with the rate command at the client's limit (220/220/200 deg/s), and the
swings of the yaw command from one limit to the other per second.

Run: ``python benchmarks/mock_vs_sitl.py [--shared ../shared]`` (prints the table of docs/mock.md). The test
``tests/test_mock_vs_sitl.py`` runs the same flights.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from funnelpilot.config import load_config
from funnelpilot.control.interface import PARAMS, Interface
from funnelpilot.control.rate_mapping import body_rate_setpoint
from funnelpilot.scenario import ReferenceSignal, build_law
from funnelpilot.types import Reference
from sitl_mock.settings import settings_from_config
from sitl_mock.vehicle import MockVehicle

ROOT = Path(__file__).resolve().parents[1]
#: ArduPilot's SITL loads Tools/autotest/default_params/copter.parm over the firmware's defaults
COPTER_PARM = {"ATC_RAT_YAW_P": 0.3, "ATC_RAT_YAW_I": 0.02}
#: name -> (flavour, the mock's airframe, parameters)
FLIGHTS = {
    "arducopter-4.5-air-nogps": ("ardupilot", "ardupilot-sitl-quad", COPTER_PARM),
    "arducopter-4.5-nogps-yawaccel0": ("ardupilot", "ardupilot-sitl-quad", {**COPTER_PARM, "ATC_ACCEL_Y_MAX": 0.0}),
    "px4-1.17-sih-air": ("px4", "px4-sih-quadx", {}),
}
AXES = ("roll", "pitch", "yaw")


def mock_flight(
    cfg: dict, flavor: str, airframe: str, params: dict, duration_s: float = 20.0, client: str = "legacy"
) -> dict:
    """Fly the law on the mock, in-process, one ATTITUDE answered per step, with the pre-issue-16 client's mapping
    (``client`` "legacy": (M1)/(M2), the USDE fed u_applied) or today's (``client`` "interface": the autopilot's
    interface built from the parameters the mock serves, (M4)); the figures of ``figures``, and the largest
    |e|/theta_b per axis against the law's own funnel (``funnel_ratio``)."""
    cfg = json.loads(json.dumps(cfg))
    cfg["mock"]["airframe"] = airframe
    settings = settings_from_config(cfg, flavor, armed_at_boot=True, params=dict(params), disturbance=None)
    v = MockVehicle(settings)
    offboard = (1, 6, 0) if flavor == "px4" else (1, 20, 0)
    hover = settings.hover_thrust
    v.set_attitude_target(128, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), hover)
    v.command(176, offboard)
    for _ in range(125):  # 0.5 s of neutral setpoints, as the client's prestream
        v.set_attitude_target(128, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), hover)
        v.step()
    law = build_law(cfg)
    reference = ReferenceSignal(cfg["scenario"]["reference_deg"])
    t_r = tuple(cfg["offboard"]["rate_loop_time_constant_s"])
    limit = tuple(math.radians(x) for x in cfg["offboard"]["rate_limit_deg_s"])
    state, t0 = v.measured, v.t_s
    yaw0 = float(state.euler_rad[2])

    def ref(t: float) -> Reference:
        r = reference(t)
        return Reference(np.asarray(r.euler_rad) + (0.0, 0.0, yaw0), r.euler_rates_rad_s, r.euler_accel_rad_s2)

    law.reset(t0, state, ref(0.0))
    interface = Interface.from_params(flavor, {n: v.param(n) for n in PARAMS[flavor]}, t_r, limit, v.dt_s)
    mapping = interface.mapping()
    e, theta_b, omega_sp, t = [], [], [], []
    for _ in range(round(duration_s / v.dt_s)):
        state, now = v.measured, v.t_s
        command = law.step(now, state, ref(now - t0))
        u = command.euler_accel_rad_s2
        if client == "legacy":  # the pre-issue-16 client: u_applied, no lags (M4), no slew
            w, u_held = body_rate_setpoint(state.euler_rad, state.body_rates_rad_s, u, t_r, limit)
        else:
            w, _, u_held = mapping.setpoint(state.euler_rad, state.body_rates_rad_s, u, v.dt_s)
        law.hold_input(u_held)
        v.set_attitude_target(128, (1.0, 0.0, 0.0, 0.0), tuple(w.tolist()), hover)
        v.step()
        status = law.status()
        t.append(now - t0)
        e.append(status["e"])
        theta_b.append(status["theta_b"])
        omega_sp.append(w)
    out = figures(np.array(t), np.array(e), np.array(omega_sp), np.array(interface.rate_limit_rad_s))
    out["funnel_ratio"] = np.max(np.abs(np.array(e)) / np.array(theta_b), axis=0).tolist()
    return out


def figures(t: np.ndarray, e: np.ndarray, omega_sp: np.ndarray, limit: np.ndarray) -> dict:
    """Per axis: tracking std over the second half [deg], share of steps after 1 s at the rate limit; the yaw
    command's swings from one limit to the other per second after 1 s."""
    half, after = t >= t[-1] / 2, t > 1.0
    at_limit = np.abs(omega_sp[after]) >= limit - 1e-6
    yaw = omega_sp[after, 2]
    sides = np.sign(yaw[at_limit[:, 2]])  # +1 at +limit, -1 at -limit, in time order
    return {
        "tracking_std_deg": np.degrees(e[half].std(axis=0)).tolist(),
        "at_limit": at_limit.mean(axis=0).tolist(),
        "yaw_swings_per_s": float(np.count_nonzero(np.diff(sides) != 0) / (t[after][-1] - t[after][0])),
    }


def sitl_flight(folder: Path) -> dict:
    """The same figures of a SITL flight: the tracking std from its ``fly.json``, the rest from its client.tlog's
    SET_ATTITUDE_TARGET (the engaged ones: after the first non-zero rate)."""
    from pymavlink import mavutil

    flight = json.loads((folder / "fly.json").read_text())["flight"]
    conn = mavutil.mavlink_connection(str(folder / "client.tlog"), dialect="ardupilotmega")
    rows = []
    while (msg := conn.recv_match(type="SET_ATTITUDE_TARGET")) is not None:
        rows.append((msg.time_boot_ms * 1e-3, msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate))
    r = np.array(rows)
    start = np.flatnonzero(np.any(r[:, 1:] != 0.0, axis=1))[0]
    r = r[start:]
    t = r[:, 0] - r[0, 0]
    cfg = load_config(str(folder / "config.yaml"))
    limit = np.radians(cfg["offboard"]["rate_limit_deg_s"])
    out = figures(t, np.zeros((len(t), 3)), r[:, 1:], limit)
    out["tracking_std_deg"] = [flight["axes"][a]["tracking_std_deg"] for a in AXES]
    return out


def flight_config(shared: Path | None, name: str) -> dict:
    """The config of a SITL flight: its own (``shared/sitl/NAME/config.yaml``), or, without ``shared``, the demo's
    with its hover thrust (the only key they change)."""
    folder = None if shared is None else shared / "sitl" / name
    if folder is not None and (folder / "config.yaml").exists():
        return load_config(str(folder / "config.yaml"))
    cfg = load_config(None)
    cfg["offboard"]["hover_thrust"] = 0.5 if FLIGHTS[name][0] == "px4" else 0.3386
    return cfg


def compare(shared: Path | None, client: str = "legacy") -> dict[str, dict]:
    """{flight: {"mock": figures, "sitl": figures or None}} for the three flights, the mock flying ``client``."""
    out = {}
    for name, (flavor, airframe, params) in FLIGHTS.items():
        folder = None if shared is None else shared / "sitl" / name
        sitl = sitl_flight(folder) if folder is not None and (folder / "client.tlog").exists() else None
        mock = mock_flight(flight_config(shared, name), flavor, airframe, params, client=client)
        out[name] = {"mock": mock, "sitl": sitl}
    return out


def table(results: dict[str, dict]) -> str:
    lines = [
        "| flight | | tracking std r/p/y [deg] | at rate limit r/p/y | yaw limit-to-limit swings /s |",
        "|---|---|---|---|---|",
    ]
    for name, pair in results.items():
        for who in ("sitl", "mock"):
            f = pair[who]
            if f is None:
                continue
            std = " / ".join(f"{x:.2f}" for x in f["tracking_std_deg"])
            lim = " / ".join(f"{100 * x:.0f} %" for x in f["at_limit"])
            lines.append(f"| `{name}` | {who} | {std} | {lim} | {f['yaw_swings_per_s']:.1f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--shared", default=str(ROOT.parent / "shared"), help="the folder holding sitl/ (../shared)")
    ap.add_argument("--client", choices=("legacy", "interface"), default="legacy", help="the mapping flown")
    a = ap.parse_args()
    shared = Path(a.shared)
    results = compare(shared if shared.is_dir() else None, a.client)
    print(table(results))
    for name, pair in results.items():
        ratio = " / ".join(f"{x:.2f}" for x in pair["mock"]["funnel_ratio"])
        print(f"{name}: mock, max |e|/theta_b r/p/y {ratio}")


if __name__ == "__main__":
    main()
