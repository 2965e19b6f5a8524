"""The paper's Section 5 under each reading of its units, with and without the backstepping cross term, for every
controller: prints the Markdown tables of docs/reproduction.md (about 2 minutes)."""

from __future__ import annotations

import copy
from pathlib import Path

from funnelpilot.config import load_config
from funnelpilot.metrics import AXES
from funnelpilot.sim import simulate, summary

ROOT = Path(__file__).resolve().parents[1]
PAPER = {  # Table 2 of the paper: proposed method, conventional controller [37]
    "convergence_time_s": ((4.536, 3.021, 2.980), (10.240, 10.238, 11.786)),
    "tracking_std_deg": ((0.0022, 0.0261, 0.0263), (0.1087, 0.1117, 0.0781)),
    "iae_u_deg_s": ((35.8, 38.95, 108.3), (29.86, 29.73, 106.4)),
}
ROWS = (
    ("convergence time [s]", "convergence_time_s", ".2f"),
    ("tracking std [deg]", "tracking_std_deg", ".4f"),
    ("IAE of u [deg/s]", "iae_u_deg_s", ".1f"),
    ("max abs(e)/theta_b", "funnel_max_ratio", ".3f"),
)


def fmt(x, spec):
    return "never" if x is None else format(x, spec)


def main() -> None:
    for reading in ("paper", "paper-rad", "paper-torque"):
        base = load_config(ROOT / "configs" / f"{reading}.yaml")
        runs = {}
        for w in (0.0, 1.0):
            cfg = copy.deepcopy(base)
            cfg["controller"]["gains"]["cross_term_deg_s2"] = w
            names = ("usde-funnel", "hua2018", "pid") if w == 0.0 else ("usde-funnel",)
            s = summary(cfg, [simulate(cfg, n) for n in names])
            for n in names:
                runs[n if w == 0.0 else "usde-funnel, w=1 deg/s^2"] = s["controllers"][n]
        cols = list(runs)
        print(f"\n### Reading `{reading}`\n")
        print("| index | axis | paper: proposed | paper: [37] | " + " | ".join(cols) + " |")
        print("|---|---|---|---|" + "---|" * len(cols))
        for title, key, spec in ROWS:
            for i, axis in enumerate(AXES):
                p = PAPER.get(key)
                pp = (format(p[0][i], spec), format(p[1][i], spec)) if p else ("", "")
                cells = " | ".join(fmt(runs[c]["axes"][axis][key], spec) for c in cols)
                print(f"| {title if i == 0 else ''} | {axis} | {pp[0]} | {pp[1]} | {cells} |")
        print("| funnel held | | yes | | " + " | ".join("yes" if runs[c]["funnel_held"] else "no" for c in cols) + " |")


if __name__ == "__main__":
    main()
