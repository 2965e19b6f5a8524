"""The rate loop's time constant T_r of each flavour on a plant, as (M1) of docs/derivation.md section 6 means it.

(M1) sends omega_sp = omega + T_r u for the angular acceleration u the law asks: it takes the autopilot's rate loop
to answer a rate error with the acceleration (omega_sp - omega) / T_r. So T_r is read off a body-rate step flown
in the flavour's offboard mode, in the air at hover thrust: the step's size over the largest angular acceleration
the step response reaches (the slope of a first-order response at the step, 1/T; later and smaller where the
motors and filters lag). Printed with the response's 63 % time and overshoot for comparison. The demo flies a plant
with these (``sitl_mock.plants.RATE_LOOP_S``), as a user flies a vehicle with its own (docs/flying.md, "T_r").

    python benchmarks/plant_rate_loop.py [--plant jsbsim-f450] [--flavor px4|ardupilot]
"""

from __future__ import annotations

import argparse
import copy
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from funnelpilot.config import load_config, validate  # noqa: E402
from sitl_mock.settings import ARDUPILOT, PX4, settings_from_config  # noqa: E402
from sitl_mock.vehicle import MockVehicle  # noqa: E402

#: The offboard mode of each flavour (PX4 OFFBOARD, ArduPilot GUIDED).
OFFBOARD = {PX4: 6 << 16, ARDUPILOT: 4}
#: SET_ATTITUDE_TARGET's type_mask for body rates and thrust (the attitude ignored).
RATES_ONLY = 0b1000_0000
#: The rate step [rad/s], its start [s] and the window its slope is read over [s].
STEP_RAD_S = 0.5
STEP_AT_S = 0.5
WINDOW_S = 0.3


def step_response(plant: str, flavor: str, axis: int) -> tuple[np.ndarray, np.ndarray, float]:
    """(t since the step [s], the body rate on ``axis`` [rad/s], dt [s]) of a rate step flown in the air at the
    plant's hover thrust, no disturbance."""
    cfg = copy.deepcopy(load_config(None))
    cfg["scenario"]["disturbance"] = None
    cfg = validate(cfg, "demo")
    vehicle = MockVehicle(settings_from_config(cfg, flavor, plant=plant, start="air", armed_at_boot=True))
    hover = vehicle.autopilot.hover_thrust if plant == "rigid-body" else vehicle.plant.hover_command()
    t, rate = [], []
    for k in range(round((STEP_AT_S + WINDOW_S) / vehicle.dt_s)):
        rates = np.zeros(3)
        if vehicle.t_s >= STEP_AT_S:
            rates[axis] = STEP_RAD_S
        vehicle.set_attitude_target(RATES_ONLY, (1.0, 0.0, 0.0, 0.0), rates, hover)
        if k == 1:
            vehicle.set_custom_mode(OFFBOARD[flavor])
        record = vehicle.step()
        t.append(record.t_s - STEP_AT_S)
        rate.append(record.body_rates_rad_s[axis])
    t_arr, rate_arr = np.array(t), np.array(rate)
    late = t_arr >= 0.0
    return t_arr[late], rate_arr[late] - rate_arr[late][0], vehicle.dt_s


def identify(plant: str, flavor: str) -> dict[str, tuple[float, float, float]]:
    """Per axis (roll, pitch, yaw): ``t_r_s`` (the step over the largest angular acceleration), ``t63_s`` and
    ``overshoot`` of the response."""
    t_r, t63, overshoot = [], [], []
    for axis in range(3):
        t, rate, dt = step_response(plant, flavor, axis)
        y = rate / STEP_RAD_S
        t_r.append(STEP_RAD_S / float(np.max(np.diff(rate)) / dt))
        t63.append(float(t[np.argmax(y >= 0.632)]) if (y >= 0.632).any() else float("nan"))
        overshoot.append(float(y.max() - 1.0))
    return {"t_r_s": tuple(t_r), "t63_s": tuple(t63), "overshoot": tuple(overshoot)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--plant", default="jsbsim-f450", choices=("rigid-body", "jsbsim-f450"))
    parser.add_argument("--flavor", default=None, choices=(PX4, ARDUPILOT))
    args = parser.parse_args(argv)
    for flavor in (args.flavor,) if args.flavor else (PX4, ARDUPILOT):
        found = identify(args.plant, flavor)
        print(f"{args.plant}, {flavor} (roll, pitch, yaw):")
        print("  T_r [s]      " + ", ".join(f"{x:.3f}" for x in found["t_r_s"]))
        print("  t63 [s]      " + ", ".join(f"{x:.3f}" for x in found["t63_s"]))
        print("  overshoot    " + ", ".join(f"{x:.0%}" for x in found["overshoot"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
