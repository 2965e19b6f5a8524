"""The law against the stock cascade on the mock's flavours: the same reference flown by the autopilot's own
attitude controller (the reference sent as an attitude setpoint with its rates as feed-forward, as a user of
PX4 or ArduPilot would send it) and by the law (today's client mapping), with the demo's disturbances times 0, 1
and 3.

- ArduPilot stock: SET_ATTITUDE_TARGET type_mask 0, q = the reference, body rates = its rates (input_quaternion
  with feed-forward: the anchor of issue 16, 0.03/0.02/0.11 deg on the real SITL without disturbance).
- PX4 stock: type_mask 3 (roll and pitch rates ignored: mc_att_control flies the attitude), the reference's yaw
  rate as the yaw feed-forward.

In-process (the mock's vehicle, the law, one ATTITUDE answered per step), 20 s each, the mock's airframes of the
SITLs (``mock.airframe``) with the SITLs' parameters, and the client's T_r for each airframe (``--tr``). Prints
the tracking RMS per axis over the whole flight and the second half, and the largest |e| [deg].

Run: ``python benchmarks/stock_vs_law.py``.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from funnelpilot.config import load_config
from funnelpilot.control.interface import PARAMS, Interface
from funnelpilot.scenario import ReferenceSignal, build_law
from funnelpilot.types import Reference
from funnelpilot.vehicle.kinematics import euler_to_body_rates, euler_to_quaternion, wrap_pi
from sitl_mock.settings import settings_from_config
from sitl_mock.vehicle import MockVehicle

#: flavour -> (airframe, parameters, T_r of that airframe's rate loop [s])
SETUPS = {
    "ardupilot": ("ardupilot-sitl-quad", {"ATC_RAT_YAW_P": 0.3, "ATC_RAT_YAW_I": 0.02}, (0.025, 0.025, 0.3)),
    "px4": ("px4-sih-quadx", {}, (0.07, 0.07, 0.3)),
}


def fly(flavor: str, who: str, scale: float, duration_s: float = 20.0) -> np.ndarray:
    """The tracking error (T, 3) [rad] of ``who`` ("stock" | "law") with the demo's disturbance times ``scale``."""
    airframe, params, t_r = SETUPS[flavor]
    cfg = load_config(None)
    cfg["mock"]["airframe"] = airframe
    cfg["offboard"]["rate_loop_time_constant_s"] = list(t_r)
    cfg["scenario"]["disturbance"] = [f"{scale}*({d})" for d in cfg["scenario"]["disturbance"]]
    cfg = json.loads(json.dumps(cfg))
    s = settings_from_config(cfg, flavor, armed_at_boot=True, params=dict(params))
    v = MockVehicle(s)
    hover = s.hover_thrust
    v.set_attitude_target(128, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), hover)
    v.command(176, (1, 6, 0) if flavor == "px4" else (1, 20, 0))
    for _ in range(125):
        v.set_attitude_target(128, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), hover)
        v.step()
    reference = ReferenceSignal(cfg["scenario"]["reference_deg"])
    state, t0 = v.measured, v.t_s
    yaw0 = float(state.euler_rad[2])

    def ref(t: float) -> Reference:
        r = reference(t)
        return Reference(np.asarray(r.euler_rad) + (0.0, 0.0, yaw0), r.euler_rates_rad_s, r.euler_accel_rad_s2)

    law = build_law(cfg)
    law.reset(t0, state, ref(0.0))
    limit = tuple(math.radians(x) for x in cfg["offboard"]["rate_limit_deg_s"])
    interface = Interface.from_params(flavor, {n: v.param(n) for n in PARAMS[flavor]}, t_r, limit, v.dt_s)
    mapping = interface.mapping()
    errors = []
    for _ in range(round(duration_s / v.dt_s)):
        state, now = v.measured, v.t_s
        r = ref(now - t0)
        errors.append(wrap_pi(state.euler_rad - np.asarray(r.euler_rad)))
        if who == "law":
            u = law.step(now, state, r).euler_accel_rad_s2
            w, _, u_held = mapping.setpoint(state.euler_rad, state.body_rates_rad_s, u, v.dt_s)
            law.hold_input(u_held)
            v.set_attitude_target(128, (1.0, 0.0, 0.0, 0.0), tuple(w.tolist()), hover)
        else:
            q = tuple(euler_to_quaternion(np.asarray(r.euler_rad)).tolist())
            rates = euler_to_body_rates(np.asarray(r.euler_rad), np.asarray(r.euler_rates_rad_s))
            if flavor == "px4":  # mc_att_control, the yaw rate (about the world z axis) as feed-forward
                v.set_attitude_target(3, q, (0.0, 0.0, float(r.euler_rates_rad_s[2])), hover)
            else:
                v.set_attitude_target(0, q, tuple(rates.tolist()), hover)
        v.step()
    return np.array(errors)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=20.0)
    a = ap.parse_args()
    print("| flavour | disturbance | flown by | RMS whole r/p/y [deg] | RMS 2nd half r/p/y | max abs e r/p/y |")
    print("|---|---|---|---|---|---|")
    for flavor in SETUPS:
        for scale in (0.0, 1.0, 3.0):
            for who in ("stock", "law"):
                e = np.degrees(fly(flavor, who, scale, a.duration))
                half = e[len(e) // 2 :]
                whole = " / ".join(f"{x:.3f}" for x in np.sqrt((e**2).mean(axis=0)))
                second = " / ".join(f"{x:.3f}" for x in np.sqrt((half**2).mean(axis=0)))
                peak = " / ".join(f"{x:.2f}" for x in np.abs(e).max(axis=0))
                print(f"| {flavor} | x{scale:g} | {who} | {whole} | {second} | {peak} |")


if __name__ == "__main__":
    main()
