"""How many JSBSim frames per mock step the ``jsbsim-f450`` plant needs: accuracy against cost.

Open loop from a hover at the rig height (no autopilot): a roll doublet (+-0.05 on the frame's roll column, 0.1 s
each way), a yaw doublet (+-0.05 on the yaw column, 0.5 s each way) and a roll disturbance torque 0.01 + 0.005
sin(6 t) N m, flown at 1, 2, 4 and 8 JSBSim frames per 4 ms step and with JSBSim's rotational-rate integrators
(rectangular Euler, its default; Adams-Bashforth 2 and 3), each against the same flight at 64 frames per step
(rectangular Euler). Prints the largest angle and rate errors over 1.6 s beside the peaks, and the cost of a step
(the minimum over repeats of 2,000 steps: the two cores here are shared).

Run: ``.venv/bin/python benchmarks/plant_substeps.py [--frame x|+]``.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from funnelpilot.expressions import parse_expression
from funnelpilot.vehicle.kinematics import wrap_pi
from sitl_mock.airframe import FRAMES
from sitl_mock.plants.jsbsim_f450 import JsbsimF450
from sitl_mock.settings import MockSettings

DT = 0.004
INTEGRATORS = {"rect. Euler": 1, "AB2": 3, "AB3": 4}


def fly(frame: str, substeps: int, integrator: int, case: str, hover: float) -> np.ndarray:
    """(K, 6) Euler angles and body rates of one open-loop flight."""
    settings = MockSettings(frame=frame, start="air")
    plant = JsbsimF450(settings, substeps=substeps)
    if case == "disturbance":
        exprs = tuple(parse_expression(x, "d") for x in ("0.01 + 0.005*sin(6*t)", "0", "0"))
        plant = JsbsimF450(settings, lambda t: np.array([e(t) for e in exprs]), substeps=substeps)
    plant.fdm["simulation/integrator/rate/rotational"] = integrator
    plant.spin_at(hover)
    axis, amplitude, width = {"roll": (0, 0.05, 0.1), "yaw": (2, 0.05, 0.5), "disturbance": (0, 0.0, 0.0)}[case]
    column = FRAMES[frame][axis]
    out = []
    for k in range(round(1.6 / DT)):
        t = k * DT
        c = amplitude if 0.2 <= t < 0.2 + width else (-amplitude if 0.2 + width <= t < 0.2 + 2 * width else 0.0)
        s = plant.step(plant.state, tuple(hover + c * m for m in column), t, DT).state
        out.append(np.r_[s.euler_rad, s.body_rates_rad_s])
    return np.array(out)


def cost_us(frame: str, substeps: int, hover: float) -> float:
    plant = JsbsimF450(MockSettings(frame=frame, start="air", rig_height_m=500.0), substeps=substeps)
    plant.spin_at(hover)
    best, t = math.inf, 0.0
    command = (hover, hover + 1e-3, hover, hover - 1e-3)
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(2000):
            plant.step(plant.state, command, t, DT)
            t += DT
        best = min(best, (time.perf_counter() - t0) / 2000)
    return best * 1e6


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frame", default="x", choices=("x", "+"))
    args = p.parse_args()
    hover = JsbsimF450(MockSettings(frame=args.frame, start="air")).hover_command()
    print(f"jsbsim-f450 ({args.frame} frame), hover command {hover:.4f}; errors against 64 frames per step:")
    for case in ("roll", "yaw", "disturbance"):
        ref = fly(args.frame, 64, 1, case, hover)
        axis = 2 if case == "yaw" else 0
        print(
            f"  {case}: peak angle {np.degrees(np.abs(ref[:, axis]).max()):.2f} deg, "
            f"peak rate {np.degrees(np.abs(ref[:, 3 + axis]).max()):.1f} deg/s"
        )
        for name, integrator in INTEGRATORS.items():
            for n in (1, 2, 4, 8):
                x = fly(args.frame, n, integrator, case, hover)
                angle = np.degrees(np.abs(wrap_pi(x[:, axis] - ref[:, axis])).max())
                rate = np.degrees(np.abs(x[:, 3 + axis] - ref[:, 3 + axis]).max())
                print(f"    {name:11s} {n} frame(s): max |angle error| {angle:.4f} deg, |rate error| {rate:.3f} deg/s")
    for n in (1, 2, 4, 8):
        print(f"  cost of a step at {n} frame(s): {cost_us(args.frame, n, hover):.1f} us")


if __name__ == "__main__":
    main()
