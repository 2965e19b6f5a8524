"""The USDE over a replayed log, the summary figures and the optional what-if run of the whole law (pure).

Per grid point (record.py) the same estimator that flies live (control/usde.py) is fed

    Omega2 = Gamma(Theta) omega                                          Euler-angle rates [rad/s], eq. (1)

and the Euler-angle acceleration u [rad/s^2] that the logged command realises:

- rate setpoint (the live client's mapping, control/rate_mapping.py (M2)): u = Gamma (omega_sp - omega) / T_r, with
  the config's nominal rate-loop time constants ``offboard.rate_loop_time_constant_s``;
- normalized torque tau (PX4 ``vehicle_torque_setpoint``, ArduPilot RATE.*Out): u = Gamma (tau * a) / J, with the
  torque authority a [N m per unit] from ``mock.torque_per_unit_nm`` and the nominal inertia ``plant.inertia``;
- none: u = 0, so Delta_hat holds the whole Euler-angle acceleration, the commanded part included.

The input is held from one grid point to the next (``USDE.hold_input``), as the vehicle held it. The estimator is
reset at every segment start (after each gap), so Delta_hat starts at 0 there and converges within a few k. A long
segment is run as one (3, N) batch of time chunks of the same USDE, each warmed up over WARMUP_K k (``usde_batched``):
about 20 times faster than sample by sample and equal to it to ~1e-12.

Summary per axis: delta_hat_rms and delta_hat_max [rad/s^2]; delta_dot_bound [rad/s^3], the ``DELTA_DOT_PERCENTILE``
percentile of |dDelta_hat/dt| after a centered moving average over ``SMOOTH_S`` (the first ``SETTLE_K`` k of each
segment left out): a robust stand-in for the bound delta on |dDelta/dt| of Theorem 3; and suggested_k [s] =
target_error / delta_dot_bound, since bound (7) gives an estimation error of about k delta. The suggestion is the
largest k meeting the target (a smaller k passes more noise), clipped to [K_MIN_S, K_MAX_S].
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from funnelpilot.control.funnel import Funnel
from funnelpilot.control.usde import USDE
from funnelpilot.replay.record import AXES, LogRecord
from funnelpilot.types import Reference, VehicleState
from funnelpilot.units import DEG
from funnelpilot.vehicle.kinematics import body_to_euler_rates, wrap_pi

#: Default target estimation error for the k suggestion [rad/s^2] (about 11.5 deg/s^2).
DEFAULT_TARGET_ERROR = 0.2
#: Percentile of |dDelta_hat/dt| taken as the bound delta.
DELTA_DOT_PERCENTILE = 99.0
#: Width of the moving average applied to Delta_hat before differentiating it [s].
SMOOTH_S = 0.05
#: Start-up left out of the delta_dot_bound after each (re)start of the estimator [multiples of k].
SETTLE_K = 5.0
#: Range the suggested k is clipped to [s].
K_MIN_S, K_MAX_S = 0.002, 1.0
#: Moving-average widths of the what-if reference: the logged attitude, a logged desired attitude [s].
REF_SMOOTH_ATTITUDE_S = 0.5
REF_SMOOTH_DESIRED_S = 0.1
#: Funnel exits listed in the summary at most.
MAX_EXITS = 20


@dataclass(frozen=True)
class Settings:
    """What the replay takes from a config: k [s], T_r, J, torque authority (3,), pitch limit, funnel, target."""

    k_s: float
    time_constant_s: np.ndarray
    inertia: np.ndarray
    torque_per_unit_nm: np.ndarray
    pitch_limit_rad: float
    alpha_rad: float
    l_per_s: float
    gamma_rad: float
    target_error_rad_s2: float = DEFAULT_TARGET_ERROR

    @classmethod
    def from_config(cls, cfg: dict[str, Any], target_error_rad_s2: float = DEFAULT_TARGET_ERROR) -> Settings:
        """From a validated config dict (``funnelpilot.config.load_config``)."""
        ctl = cfg["controller"]
        if not (target_error_rad_s2 > 0 and np.isfinite(target_error_rad_s2)):
            raise ValueError(f"--target-error must be > 0 rad/s^2, got {target_error_rad_s2!r}")
        return cls(
            k_s=float(ctl["usde"]["k"]),
            time_constant_s=np.array(cfg["offboard"]["rate_loop_time_constant_s"], dtype=float),
            inertia=np.array(cfg["plant"]["inertia"], dtype=float),
            torque_per_unit_nm=np.array(cfg["mock"]["torque_per_unit_nm"], dtype=float),
            pitch_limit_rad=float(ctl["pitch_limit_deg"]) * DEG,
            alpha_rad=float(ctl["funnel"]["alpha_deg"]) * DEG,
            l_per_s=float(ctl["funnel"]["l"]),
            gamma_rad=float(ctl["funnel"]["gamma_deg"]) * DEG,
            target_error_rad_s2=float(target_error_rad_s2),
        )


@dataclass
class Estimate:
    """The replay's result; arrays (T, 3), NaN inside gaps.

    ``omega2`` Euler-angle rates [rad/s], ``u`` the input fed to the USDE [rad/s^2], ``delta_hat`` [rad/s^2];
    ``axes`` the per-axis summary, ``suggested_k`` the smallest of the per-axis suggestions [s].
    ``reference``/``margin``/``theta_b`` (funnel margin 1 - |e|/theta_b, theta_b [rad]) where a reference exists.
    """

    omega2: np.ndarray
    u: np.ndarray
    delta_hat: np.ndarray
    axes: dict[str, dict[str, float | None]]
    suggested_k: float | None
    suggested_k_clipped: bool
    input_note: str
    settings: Settings
    reference_signal: str | None = None
    reference: np.ndarray | None = None
    margin: np.ndarray | None = None
    theta_b: np.ndarray | None = None
    funnel: dict[str, Any] | None = None
    what_if: dict[str, Any] | None = None
    law_u: np.ndarray | None = None
    law_margin: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    #: per flight segment (``segment_summaries``) and the vehicle learned from the log (identify.py)
    segments: list[dict[str, Any]] = field(default_factory=list)
    vehicle: dict[str, Any] | None = None


def segments(record: LogRecord) -> list[tuple[int, int]]:
    """Index ranges [start, stop) of the runs of valid grid points."""
    starts = np.flatnonzero(record.segment_start)
    out = []
    for s in starts:
        invalid = np.flatnonzero(~record.valid[s:])
        out.append((int(s), int(s + invalid[0]) if invalid.size else int(record.valid.size)))
    return out


def euler_input(record: LogRecord, settings: Settings) -> tuple[np.ndarray, str]:
    """u [rad/s^2] (T, 3) realised by the logged input, and a sentence saying what it is (module docstring)."""
    euler = record.euler_rad.T
    omega = record.body_rates_rad_s.T
    if record.input_kind == "rate_setpoint":
        body_accel = (record.input.T - omega) / settings.time_constant_s[:, None]
        note = "u = Gamma (omega_sp - omega) / T_r from the logged rate setpoint"
    elif record.input_kind == "torque":
        body_accel = record.input.T * (settings.torque_per_unit_nm / settings.inertia)[:, None]
        note = "u = Gamma (torque x authority) / J from the logged normalized torque"
    else:
        return np.zeros_like(record.euler_rad), (
            "no commanded input in the log: u = 0, so Delta_hat holds the whole Euler-angle acceleration, the "
            "commanded part included, not only the disturbance"
        )
    return body_to_euler_rates(euler, body_accel, settings.pitch_limit_rad).T, note


def run_usde(record: LogRecord, omega2: np.ndarray, u: np.ndarray, k_s: float) -> np.ndarray:
    """Delta_hat (T, 3) [rad/s^2] from the USDE of control/usde.py, restarted at each segment; NaN in gaps.

    Long segments are run as one batch of time chunks (``usde_batched``), short ones sample by sample
    (``usde_sequential``); both give the same Delta_hat (to ~1e-12 relative).
    """
    out = np.full_like(omega2, np.nan)
    warmup = warmup_samples(k_s, record.rate_hz)
    for start, stop in segments(record):
        sl = slice(start, stop)
        if stop - start >= BATCH_MIN_WARMUPS * warmup:
            out[sl] = usde_batched(omega2[sl], u[sl], k_s, 1.0 / record.rate_hz, warmup)
        else:
            out[sl] = usde_sequential(grid_time(record)[sl], omega2[sl], u[sl], k_s)
    return out


def grid_time(record: LogRecord) -> np.ndarray:
    """Time since the grid's first point, index / rate [s]: exact steps even when the log's clock is large (a
    ULog stamped in microseconds since 1970 has a float resolution of ~0.2 us)."""
    return np.arange(record.t_s.size) / record.rate_hz


#: Warm-up of a batched chunk: the start-up error decays as exp(-warm-up / k); e^-28 is below 1e-12.
WARMUP_K = 28.0
#: Segments shorter than this many warm-ups are run sample by sample.
BATCH_MIN_WARMUPS = 4
#: Chunks per batch.
BATCH_CHUNKS = 64


def warmup_samples(k_s: float, rate_hz: float) -> int:
    """Warm-up length of a batched chunk [samples]: WARMUP_K filter constants."""
    return int(np.ceil(WARMUP_K * k_s * rate_hz))


def usde_sequential(t_s: np.ndarray, omega2: np.ndarray, u: np.ndarray, k_s: float) -> np.ndarray:
    """One segment sample by sample: reset at the first sample, then update and hold the input (T, 3) [rad/s^2]."""
    out = np.empty_like(omega2)
    usde = USDE(k_s)
    usde.reset(t_s[0], omega2[0])
    out[0] = usde.estimate
    usde.hold_input(u[0])
    for i in range(1, t_s.size):
        out[i] = usde.update(t_s[i], omega2[i])
        usde.hold_input(u[i])
    return out


def usde_batched(omega2: np.ndarray, u: np.ndarray, k_s: float, h_s: float, warmup: int) -> np.ndarray:
    """One segment on a uniform grid of period ``h_s``, as one (3, N) batch of the same USDE (T, 3) [rad/s^2].

    The USDE is linear with state (Omega2f, uf). The first ``warmup`` samples are run as usde_sequential does; the
    rest is cut into chunks, each started ``warmup`` samples early by ``reset`` (Omega2f = Omega2, uf = 0) and run
    in lockstep with the others. A chunk's start-up error decays as exp(-warmup h / k) < 1e-12 before its first
    output, so the result equals the sample-by-sample run to rounding. The clock passed to ``update`` is the
    step index times h (the USDE only uses time differences).
    """
    n = omega2.shape[0]
    out = np.empty_like(omega2)
    head = min(n, warmup)
    out[:head] = usde_sequential(np.arange(head) * h_s, omega2[:head], u[:head], k_s)
    rest = n - head
    if rest <= 0:
        return out
    length = max(1, int(np.ceil(rest / BATCH_CHUNKS)))
    first = head + length * np.arange(int(np.ceil(rest / length)))  # each chunk's first output
    begin = first - warmup  # >= 0 since head == warmup here
    om_t, u_t = omega2.T, u.T
    usde = USDE(k_s)
    usde.reset(0.0, om_t[:, begin])
    usde.hold_input(u_t[:, begin])
    for j in range(1, warmup + length):
        idx = np.minimum(begin + j, n - 1)  # the last chunk runs past the end on repeated samples (dropped)
        est = usde.update(j * h_s, om_t[:, idx])
        usde.hold_input(u_t[:, idx])
        if j >= warmup:
            keep = begin + j < n
            out[(begin + j)[keep]] = est[:, keep].T
    return out


def moving_average(x: np.ndarray, width: int) -> np.ndarray:
    """Centered moving average of ``x`` (N, ...) along axis 0 over ``width`` samples, shrinking at the ends."""
    if width <= 1 or x.shape[0] < 2:
        return x.copy()
    kernel = np.ones(width)
    norm = np.convolve(np.ones(x.shape[0]), kernel, mode="same")
    flat = x.reshape(x.shape[0], -1)
    out = np.column_stack([np.convolve(flat[:, j], kernel, mode="same") for j in range(flat.shape[1])])
    return (out / norm[:, None]).reshape(x.shape)


def delta_dot_bound(
    record: LogRecord, delta_hat: np.ndarray, k_s: float, within: tuple[int, int] | None = None
) -> np.ndarray:
    """The DELTA_DOT_PERCENTILE percentile of |dDelta_hat/dt| per axis [rad/s^3], NaN without enough samples;
    over the grid indices [a, b) of ``within`` only, when given."""
    width = max(3, int(round(SMOOTH_S * record.rate_hz)))
    settle = int(np.ceil(SETTLE_K * k_s * record.rate_hz))
    dt = 1.0 / record.rate_hz
    pieces = []
    for start, stop in segments(record):
        first = start + settle  # the estimator's start-up, at the start of its run only
        if within is not None:
            first, stop = max(first, within[0]), min(stop, within[1])
        if stop - first < 2 * width:
            continue
        smooth = moving_average(delta_hat[first:stop], width)
        pieces.append(np.abs(np.gradient(smooth, dt, axis=0)))
    if not pieces:
        return np.full(3, np.nan)
    return np.percentile(np.concatenate(pieces), DELTA_DOT_PERCENTILE, axis=0)


def suggest_k(bound: np.ndarray, target_error: float) -> tuple[np.ndarray, float | None, bool]:
    """Per-axis k = target_error / bound (Theorem 3: error about k delta), clipped; the smallest; whether clipped."""
    with np.errstate(divide="ignore", invalid="ignore"):
        raw = np.where(bound > 0, target_error / bound, K_MAX_S)
    raw = np.where(np.isfinite(bound), raw, np.nan)
    per_axis = np.clip(raw, K_MIN_S, K_MAX_S)
    if np.all(np.isnan(per_axis)):
        return per_axis, None, False
    i = int(np.nanargmin(per_axis))
    return per_axis, float(per_axis[i]), bool(raw[i] != per_axis[i])


def _none_if_nan(x: float) -> float | None:
    return None if not np.isfinite(x) else float(x)


def smoothed_reference(
    record: LogRecord, angles_rad: np.ndarray, window_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A reference r, r_dot, r_ddot (T, 3) [rad, rad/s, rad/s^2]: ``angles_rad`` unwrapped and smoothed per segment.

    The derivatives are finite differences of the smoothed angles, each smoothed again; NaN inside gaps.
    """
    r = np.full_like(angles_rad, np.nan)
    r_dot, r_ddot = r.copy(), r.copy()
    width = max(1, int(round(window_s * record.rate_hz)))
    dt = 1.0 / record.rate_hz
    for start, stop in segments(record):
        if stop - start < 3:
            r[start:stop] = angles_rad[start:stop]
            r_dot[start:stop] = r_ddot[start:stop] = 0.0
            continue
        a = moving_average(np.unwrap(angles_rad[start:stop], axis=0), width)
        d = moving_average(np.gradient(a, dt, axis=0), width)
        r[start:stop] = wrap_pi(a)
        r_dot[start:stop] = d
        r_ddot[start:stop] = moving_average(np.gradient(d, dt, axis=0), width)
    return r, r_dot, r_ddot


def funnel_margin(record: LogRecord, reference_rad: np.ndarray, settings: Settings) -> tuple[np.ndarray, np.ndarray]:
    """Margin 1 - |e|/theta_b and theta_b [rad] (T, 3) of the logged error e = Theta - r in the configured funnel.

    The funnel (17) starts at each segment start (alpha widened there as the law does when |e(0)| is too large)
    and is never restarted afterwards, so a negative margin shows where the logged error left it.
    """
    margin = np.full_like(reference_rad, np.nan)
    theta_b = margin.copy()
    error = wrap_pi(record.euler_rad - reference_rad)
    for start, stop in segments(record):
        f = Funnel(settings.alpha_rad, settings.l_per_s, settings.gamma_rad)
        f.start(record.t_s[start], error[start])
        tb = f.bound(record.t_s[start:stop, None])[0]
        theta_b[start:stop] = tb
        margin[start:stop] = 1.0 - np.abs(error[start:stop]) / tb
    return margin, theta_b


def funnel_exits(record: LogRecord, margin: np.ndarray) -> dict[str, Any]:
    """Where the margin went negative: intervals per axis (the first MAX_EXITS), time outside and the worst ratio."""
    exits = []
    outside_s: dict[str, float] = {}
    worst: dict[str, float | None] = {}
    dt = 1.0 / record.rate_hz
    t = record.t_s
    for i, axis in enumerate(AXES):
        m = margin[:, i]
        out = np.nan_to_num(m, nan=1.0) < 0.0
        outside_s[axis] = float(np.count_nonzero(out) * dt)
        worst[axis] = _none_if_nan(float(np.nanmax(1.0 - m))) if np.isfinite(m).any() else None
        edges = np.flatnonzero(np.diff(np.concatenate(([0], out.astype(np.int8), [0]))))
        for a, b in zip(edges[::2], edges[1::2]):
            exits.append(
                {
                    "axis": axis,
                    "t_start_s": float(t[a]),
                    "t_end_s": float(t[b - 1]),
                    "max_ratio": float(np.nanmax(1.0 - m[a:b])),
                }
            )
    exits.sort(key=lambda e: e["t_start_s"])
    return {
        "exits": exits[:MAX_EXITS],
        "exit_count": len(exits),
        "time_outside_s": outside_s,
        "max_ratio": worst,
        "first_exit_s": exits[0]["t_start_s"] if exits else None,
    }


def reference_for(record: LogRecord, what_if: bool) -> tuple[str, np.ndarray, np.ndarray, np.ndarray] | None:
    """The reference (signal, r, r_dot, r_ddot): the log's desired attitude lightly smoothed, or, for the what-if
    only, the logged attitude smoothed over REF_SMOOTH_ATTITUDE_S; None when neither applies."""
    if record.reference_euler_rad is not None:
        r = smoothed_reference(record, record.reference_euler_rad, REF_SMOOTH_DESIRED_S)
        return (f"{record.reference_signal} (smoothed over {REF_SMOOTH_DESIRED_S:g} s)", *r)
    if what_if:
        r = smoothed_reference(record, record.euler_rad, REF_SMOOTH_ATTITUDE_S)
        return (f"logged attitude smoothed over {REF_SMOOTH_ATTITUDE_S:g} s", *r)
    return None


def axis_summary(
    record: LogRecord, delta_hat: np.ndarray, settings: Settings, within: tuple[int, int] | None = None
) -> tuple[dict[str, dict[str, float | None]], float | None, bool]:
    """Per axis delta_hat_rms, delta_hat_max [rad/s^2], delta_dot_bound [rad/s^3] and suggested_k [s] over the
    valid points (of the grid indices [a, b) of ``within``); the suggested k and whether it was clipped."""
    valid = record.valid.copy()
    if within is not None:
        valid[: within[0]] = False
        valid[within[1] :] = False
    bound = delta_dot_bound(record, delta_hat, settings.k_s, within)
    per_axis_k, k, clipped = suggest_k(bound, settings.target_error_rad_s2)
    axes: dict[str, dict[str, float | None]] = {}
    for i, axis in enumerate(AXES):
        d = delta_hat[valid, i]
        axes[axis] = {
            "delta_hat_rms": _none_if_nan(float(np.sqrt(np.mean(d * d)))) if d.size else None,
            "delta_hat_max": _none_if_nan(float(np.max(np.abs(d)))) if d.size else None,
            "delta_dot_bound": _none_if_nan(float(bound[i])),
            "suggested_k": _none_if_nan(float(per_axis_k[i])),
        }
    return axes, k, clipped


def segment_summaries(record: LogRecord, delta_hat: np.ndarray, settings: Settings) -> list[dict[str, Any]]:
    """The JSON's ``segments``: each flight segment's start_s, end_s, mode, armed, airborne, whether it was used,
    and for a used one its samples and per-axis summary (``axis_summary``)."""
    out = []
    t = record.t_s
    for seg, used in zip(record.segments, record.segment_used):
        entry: dict[str, Any] = {
            "start_s": round(seg.start_s, 6),
            "end_s": round(seg.end_s, 6),
            "duration_s": round(seg.duration_s, 6),
            "mode": seg.mode,
            "armed": seg.armed,
            "airborne": seg.airborne,
            "used": bool(used),
        }
        if used:
            a, b = int(np.searchsorted(t, seg.start_s)), int(np.searchsorted(t, seg.end_s, side="right"))
            entry["samples"] = int(np.count_nonzero(record.valid[a:b]))
            entry["axes"], entry["suggested_k"], entry["suggested_k_clipped"] = axis_summary(
                record, delta_hat, settings, (a, b)
            )
        out.append(entry)
    return out


def estimate(record: LogRecord, settings: Settings, what_if_law: Any = None, learn: bool = True) -> Estimate:
    """Run the USDE over ``record``; with ``what_if_law`` (a fresh ``UsdeFunnelLaw``) also the whole law; with
    ``learn`` also the vehicle's rate loop, hover thrust and noise floor (identify.py)."""
    omega2 = body_to_euler_rates(record.euler_rad.T, record.body_rates_rad_s.T, settings.pitch_limit_rad).T
    u, note = euler_input(record, settings)
    delta_hat = run_usde(record, omega2, u, settings.k_s)
    axes, k, clipped = axis_summary(record, delta_hat, settings)
    valid = record.valid
    nan = ~valid
    omega2[nan] = np.nan
    u[nan] = np.nan
    est = Estimate(omega2, u, delta_hat, axes, k, clipped, note, settings)
    est.segments = segment_summaries(record, delta_hat, settings)
    if learn:
        from funnelpilot.replay.identify import learn as learn_vehicle

        est.vehicle = learn_vehicle(record)
    ref = reference_for(record, what_if_law is not None)
    if ref is not None:
        est.reference_signal, est.reference = ref[0], ref[1]
        est.margin, est.theta_b = funnel_margin(record, ref[1], settings)
        est.funnel = funnel_exits(record, est.margin)
        if what_if_law is not None:
            run_what_if(record, est, what_if_law, ref[1:], u)
    return est


def run_what_if(record: LogRecord, est: Estimate, law: Any, reference: tuple, u_logged: np.ndarray) -> None:
    """The whole law over the logged states: what it would have commanded (``law_u`` [rad/s^2]) and its own margin.

    The law's USDE is fed the logged input after each step (``law.hold_input``), not the law's command: the vehicle
    received the logged one, so Delta_hat stays an estimate of what the vehicle met.
    """
    r, r_dot, r_ddot = reference
    law_u = np.full_like(u_logged, np.nan)
    law_margin = law_u.copy()
    restarts = np.zeros(3, dtype=int)
    t = grid_time(record)
    for start, stop in segments(record):
        for i in range(start, stop):
            state = VehicleState(record.euler_rad[i], record.body_rates_rad_s[i])
            ref = Reference(r[i], r_dot[i], r_ddot[i])
            if i == start:
                law.reset(t[i], state, ref)
            law_u[i] = law.step(t[i], state, ref).euler_accel_rad_s2
            law.hold_input(u_logged[i])
            law_margin[i] = law.status().get("margin", np.nan)
        restarts += np.asarray(law.status()["restarts"], dtype=int)
    est.law_u, est.law_margin = law_u, law_margin
    valid = record.valid
    est.what_if = {
        "reference": est.reference_signal,
        "law_u_rms": {a: _none_if_nan(float(np.sqrt(np.mean(law_u[valid, i] ** 2)))) for i, a in enumerate(AXES)},
        "law_funnel_restarts": {a: int(restarts[i]) for i, a in enumerate(AXES)},
        "note": "the law's USDE is fed the logged input; its funnel restarts when |e| nears theta_b",
    }
