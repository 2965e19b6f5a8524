"""The figures of a run, per axis, as in the paper's Table 2 (definitions in docs/reproduction.md).

- convergence_time_s: the first time after which |e| stays within ``threshold_rad`` to the end of the run
  (None if the last sample is outside);
- tracking_std_deg / tracking_rms_deg: standard deviation / root mean square of e over the precision window
  (``tracking_window``: ``metrics.precision_window_s``, or by default the second half of the run; the commands'
  JSON names it as ``tracking_window_s``); tracking_rms_whole_deg: the RMS of e over every sample of the run (for
  ``fly`` and ``demo``, every engaged step: the rows of the ``--log`` CSV);
- iae_u: integral of |u| dt over the run [rad/s] (u the Euler-angle acceleration command); iae_u_deg_s the same
  in degrees, the paper's unit; iae_torque_nms: integral of |F| dt [N m s];
- funnel_max_ratio: max |e(t)| / theta_b(t) against the configured funnel; below 1 means it held.
"""

from __future__ import annotations

import numpy as np

from funnelpilot.units import DEG

AXES = ("roll", "pitch", "yaw")


def convergence_time(t_s: np.ndarray, abs_error: np.ndarray, threshold: float) -> float | None:
    """First time after which ``abs_error`` (T,) stays <= threshold; None if it ends outside."""
    outside = np.flatnonzero(abs_error > threshold)
    if outside.size == 0:
        return float(t_s[0])
    last = outside[-1]
    return None if last + 1 >= len(t_s) else float(t_s[last + 1])


def tracking_window(t_s: np.ndarray, window_s: tuple[float, float] | None = None) -> tuple[float, float]:
    """The precision window [start, end] [s, on the clock of ``t_s``] of tracking_std_deg / tracking_rms_deg:
    ``window_s`` as given, or the second half of the run, [(t[0] + t[-1]) / 2, t[-1]]. A sample is in it when
    start <= t <= end."""
    if window_s is not None:
        return float(window_s[0]), float(window_s[1])
    return 0.5 * float(t_s[0] + t_s[-1]), float(t_s[-1])


def axis_metrics(
    t_s: np.ndarray,
    error_rad: np.ndarray,
    theta_b_rad: np.ndarray,
    u_rad_s2: np.ndarray,
    torque_nm: np.ndarray | None,
    threshold_rad: float,
    window_s: tuple[float, float] | None = None,
) -> dict[str, dict[str, float | None]]:
    """Per-axis figures from time-first arrays: t (T,), error, theta_b, u, torque (T, 3)."""
    dt = np.diff(t_s, append=t_s[-1] + (t_s[-1] - t_s[-2] if len(t_s) > 1 else 0.0))
    lo, hi = tracking_window(t_s, window_s)
    win = (t_s >= lo) & (t_s <= hi)
    out: dict[str, dict[str, float | None]] = {}
    for i, axis in enumerate(AXES):
        e = error_rad[:, i]
        ew = e[win] / DEG
        out[axis] = {
            "convergence_time_s": convergence_time(t_s, np.abs(e), threshold_rad),
            "tracking_std_deg": float(np.std(ew)) if ew.size else None,
            "tracking_rms_deg": float(np.sqrt(np.mean(ew**2))) if ew.size else None,
            "tracking_rms_whole_deg": float(np.sqrt(np.mean((e / DEG) ** 2))),
            "iae_u": float(np.sum(np.abs(u_rad_s2[:, i]) * dt)),
            "iae_u_deg_s": float(np.sum(np.abs(u_rad_s2[:, i]) * dt) / DEG),
            "iae_torque_nms": None if torque_nm is None else float(np.sum(np.abs(torque_nm[:, i]) * dt)),
            "funnel_max_ratio": float(np.max(np.abs(e) / theta_b_rad[:, i])),
        }
    return out


def funnel_held(axes: dict[str, dict[str, float | None]]) -> bool:
    """True when every axis stayed inside the funnel (max ratio < 1)."""
    return all(a["funnel_max_ratio"] < 1.0 for a in axes.values())
