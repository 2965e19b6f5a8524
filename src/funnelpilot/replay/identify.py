"""The vehicle learned from a log (pure, numpy only): what a config for ``fly`` needs and a user cannot guess.

Over the grid points the replay uses (the armed and airborne segments, outside gaps; record.py):

- **The rate loop** per body axis, from the logged rate setpoint omega_sp and rate omega [rad/s]: the first order
  with a pure delay (gain 1, as (M1) of docs/flying.md takes it),

      T omega_dot(t) = omega_sp(t - d) - omega(t),

  fitted by least squares on the simulated response (output error, not the one-step equation error that the
  noise of a differentiated rate would bias). On the grid's period h the model is advanced exactly, the held
  setpoint split over the step by the fractional delay (``_inputs``); each run of valid points is simulated from
  its own first logged rate. The delay: a scan of the one-step (equation-error) fit over 0..``MAX_DELAY_S`` in
  whole periods (cheap, vectorised) gives a start, the output-error fit around it and then between the
  neighbours of the best gives the delay; T by golden section in log T for each delay. Fit quality: R^2 of the
  simulated response and NRMSE = |omega - omega_model| / |omega - mean|.
- **Shaping**: an autopilot that slews the setpoint before its rate loop (ArduPilot's ``input_shaping_ang_vel``
  at ATC_ACCEL_*_MAX) makes large steps slower than small ones, which a linear model cannot fit; so do actuators
  that saturate (a quadrotor's yaw, which gets what roll and pitch leave), and the check cannot tell the two
  apart. The same model with the acceleration clipped to +-A, fitted for A and T (``SHAPING_MAX_S`` of data; its
  delay searched again), shows it when it cuts the squared error by ``SHAPING_GAIN`` or more; then A is what gets
  through and its T the small-signal response (what the client's mapping meets, since it slews its setpoint
  itself). Judged only for a command sent to the vehicle, and not where the linear fit is poor.
- **The hover thrust**: the median of thrust x cos(roll) cos(pitch) (the vertical share; both autopilots and the
  client divide the thrust by the tilt) where the vehicle hovers: |climb rate| below ``HOVER_CLIMB_M_S``, tilt
  below ``HOVER_TILT_DEG``, ``HOVER_MARGIN_S`` away from a take-off or a landing; beside the autopilot's parameter
  (PX4 MPC_THR_HOVER, ArduPilot MOT_THST_HOVER) and its own running estimate where the log has one.
- **The attitude noise floor** per axis [rad]: the scatter of each logged attitude sample about the straight line
  through its neighbours, sigma = 1.4826 MAD(r) / sqrt(1 + w1^2 + w2^2) (white noise of sigma gives that MAD; the
  MAD ignores the rare large values of a manoeuvre). At a low log rate fast motion adds to it: an upper bound then.
  The funnel's steady bound gamma (17) must stay above the error this noise alone makes: ``NOISE_SIGMAS`` sigma.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from funnelpilot.replay.record import AXES, LogRecord, Series
from funnelpilot.units import DEG

#: Longest delay searched [s], and the step of the coarse search over it [s] (then refined between neighbours).
MAX_DELAY_S, DELAY_STEP_S = 0.5, 0.01
#: Range of T searched [s] (the lower end in grid periods); the bracket around the equation-error start [x, /].
T_MIN_PERIODS, T_MAX_S, T_BRACKET = 0.2, 3.0, 4.0
#: Runs of valid points shorter than this are left out of the fit [s].
MIN_RUN_S = 1.0
#: A fit needs at least this much data [s] and a setpoint that moves by this much (standard deviation) [rad/s].
MIN_FIT_S, MIN_EXCITATION_RAD_S = 2.0, 0.02
#: Below this rate [Hz] of the logged rate or setpoint the rate loop is not fitted: a multicopter's T (0.02-0.1 s)
#: is shorter than two of its periods.
MIN_FIT_RATE_HZ = 20.0
#: Fit quality labels by R^2.
GOOD_R2, FAIR_R2 = 0.8, 0.5
#: Shaping shows when the slew-limited model cuts the squared error by this share; the data it is fitted on [s]; the
#: slew limits tried, as shares of the linear model's ACCEL_PERCENTILE percentile of |d omega/dt|.
SHAPING_GAIN, SHAPING_MAX_S, ACCEL_PERCENTILE = 0.2, 15.0, 99.5
SLEW_SHARES = (0.1, 0.2, 0.35, 0.5, 0.7, 1.0, math.inf)  # inf: the linear model itself
#: The small-signal T tried, as shares of the linear fit's (a slewed loop fits a longer T than its own).
SLEW_T_STEP = 20.0**0.1  # x1.35
SLEW_T_SHARES = (*(0.05 * SLEW_T_STEP**i for i in range(10)), 1.0, 1.2)  # 0.05 .. 1 .. 1.2
#: Hover: |climb rate| [m/s] and tilt [deg] below these, a thrust above THRUST_MIN, at least HOVER_MIN_S [s], and
#: not within HOVER_MARGIN_S [s] of a take-off or a landing (spool-up, ground effect, a land detector's lag).
HOVER_CLIMB_M_S, HOVER_TILT_DEG, THRUST_MIN, HOVER_MIN_S, HOVER_MARGIN_S = 0.3, 15.0, 0.05, 2.0, 2.0
#: The funnel's gamma must exceed this many noise sigmas (|e| > 5 sigma: 6e-7 of Gaussian samples).
NOISE_SIGMAS = 5.0
#: The hover-thrust parameter of each autopilot.
HOVER_PARAMS = {"px4": "MPC_THR_HOVER", "ardupilot": "MOT_THST_HOVER"}
#: ArduPilot's acceleration limits of its setpoint shaping [cdeg/s^2], per axis.
ACCEL_PARAMS = ("ATC_ACCEL_R_MAX", "ATC_ACCEL_P_MAX", "ATC_ACCEL_Y_MAX")
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges [start, stop) of the runs of True in ``mask``."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(np.int8), [0]))))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def first_order(x: np.ndarray, alpha: float, y0: float) -> np.ndarray:
    """y (N+1,) of y[k+1] = alpha y[k] + x[k], y[0] = y0, for 0 < alpha < 1, in blocks of closed form
    y[k] = alpha^k (y0 + sum_{j<k} alpha^-(j+1) x[j]) short enough that alpha^-k stays finite."""
    n = x.size
    out = np.empty(n + 1)
    out[0] = y0
    lam = -math.log(alpha)
    block = n if lam <= 0 else max(1, min(n, int(500.0 / lam)))
    k = np.arange(1, block + 1, dtype=float)
    grow, decay = np.exp(lam * k), np.exp(-lam * k)
    y = y0
    for s in range(0, n, block):
        xs = x[s : s + block]
        m = xs.size
        seg = decay[:m] * (y + np.cumsum(xs * grow[:m]))
        out[s + 1 : s + 1 + m] = seg
        y = seg[-1]
    return out


@dataclass
class _Piece:
    """One run of valid points of one axis: setpoint u and rate y [rad/s]; the fit compares y[first:]."""

    u: np.ndarray
    y: np.ndarray
    first: int


def _inputs(u: np.ndarray, alpha: float, delay: float, first: int) -> np.ndarray:
    """x[k] for k = first..N-2 of the exact step of T dy/dt = u(t - d) - y over one period with u held: the held
    value that started m = floor(d) periods before, for the last 1 - frac(d) of the step, and the one before it
    for the first frac(d)."""
    m = int(math.floor(delay))
    frac = delay - m
    idx = np.arange(first, u.size - 1) - m
    new = u[idx]
    if frac <= 0.0:
        return (1.0 - alpha) * new
    old = u[np.maximum(idx - 1, 0)]
    a_part = alpha ** (1.0 - frac)
    return (1.0 - a_part) * new + (a_part - alpha) * old


def _cost(pieces: list[_Piece], t_periods: float, delay: float) -> float:
    """Sum of squared errors [rad^2/s^2] of the simulated response with T = t_periods and d = delay (periods)."""
    alpha = math.exp(-1.0 / t_periods)
    total = 0.0
    for p in pieces:
        sim = first_order(_inputs(p.u, alpha, delay, p.first), alpha, float(p.y[p.first]))
        e = p.y[p.first :] - sim
        total += float(e @ e)
    return total


def _golden(f, lo: float, hi: float, iterations: int) -> tuple[float, float]:
    """The minimiser of a unimodal ``f`` on [lo, hi] by golden section, and f there."""
    a, b = lo, hi
    c, d = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(iterations):
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - _GOLDEN * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + _GOLDEN * (b - a)
            fd = f(d)
    return (c, fc) if fc <= fd else (d, fd)


def _best_t(pieces: list[_Piece], delay: float, t_lo: float, t_hi: float, iterations: int = 28) -> tuple[float, float]:
    """The T [periods] minimising the cost at ``delay`` [periods], by golden section in log T, and the cost."""
    log_t, cost = _golden(lambda lt: _cost(pieces, math.exp(lt), delay), math.log(t_lo), math.log(t_hi), iterations)
    return math.exp(log_t), cost


def _arx(pieces: list[_Piece], max_m: int) -> tuple[int, float]:
    """The delay [periods] of the best one-step fit y[n+1] - y[n] = c (u[n-m] - y[n]) over m = 0..max_m, and its T
    = -1 / ln(1 - c) [periods] (biased low by the rate's noise: only a start for the output-error fit)."""
    best, best_m, best_c = math.inf, 0, 0.5
    for m in range(max_m + 1):
        num = den = dd = 0.0
        for p in pieces:
            n = np.arange(p.first, p.u.size - 1)
            dy = p.y[n + 1] - p.y[n]
            e = p.u[n - m] - p.y[n]
            num += float(dy @ e)
            den += float(e @ e)
            dd += float(dy @ dy)
        sse = dd - num * num / den if den > 0 else dd
        if sse < best:
            best, best_m, best_c = sse, m, (num / den if den > 0 else 0.5)
    c = min(max(best_c, 1e-6), 1.0 - 1e-9)
    return best_m, -1.0 / math.log(1.0 - c)


def fit_rate_loop(
    u: np.ndarray, y: np.ndarray, mask: np.ndarray, h_s: float, judge_shaping: bool = True
) -> dict[str, Any]:
    """The first order with delay of one axis (module docstring) from setpoint ``u`` and rate ``y`` (T,) [rad/s]
    on a grid of period ``h_s`` [s], over the points where ``mask`` holds. Keys: time_constant_s, delay_s, r2,
    nrmse, fit_s, excitation_rad_s, quality (good/fair/poor, or None when not fitted), note, shaping (``shaping``),
    and ``model`` (T,), the fitted response (NaN outside the fit)."""
    max_m = int(round(MAX_DELAY_S / h_s))
    min_run = max(int(round(MIN_RUN_S / h_s)), max_m + 2)
    spans = [(a, b) for a, b in runs(mask & np.isfinite(u) & np.isfinite(y)) if b - a >= min_run]
    pieces = [_Piece(u[a:b], y[a:b], max_m) for a, b in spans]
    fit_s = sum(b - a - max_m for a, b in spans) * h_s
    excitation = float(np.std(np.concatenate([p.u for p in pieces]))) if pieces else 0.0
    out: dict[str, Any] = {
        "time_constant_s": None,
        "delay_s": None,
        "r2": None,
        "nrmse": None,
        "fit_s": round(fit_s, 3),
        "excitation_rad_s": excitation,
        "quality": None,
        "note": "",
        "shaping": {"shows": None},
        "model": None,
    }
    if fit_s < MIN_FIT_S:
        out["note"] = f"too little flight with a rate setpoint ({fit_s:.1f} s in runs of {MIN_RUN_S:g} s or more)"
        return out
    if excitation < MIN_EXCITATION_RAD_S:
        out["note"] = f"the setpoint hardly moves (std {excitation:.3g} rad/s): nothing to fit the response to"
        return out
    t_lo, t_hi = T_MIN_PERIODS, T_MAX_S / h_s
    step = max(1, int(round(DELAY_STEP_S / h_s)))
    start, t_arx = _arx(pieces, max_m)
    b_lo, b_hi = max(t_lo, t_arx / T_BRACKET), min(t_hi, t_arx * T_BRACKET)  # around the start, widened if met
    candidates = sorted({min(max(start + k * step, 0), max_m) for k in range(-2, 3)})
    m_best = min(candidates, key=lambda m: _best_t(pieces, float(m), b_lo, b_hi, 10)[1])
    lo, hi = max(m_best - step, 0.0), min(m_best + step, float(max_m))
    delay, _ = _golden(lambda d: _best_t(pieces, d, b_lo, b_hi, 10)[1], lo, hi, 8)
    t_best, sse = _best_t(pieces, delay, b_lo, b_hi, 18)
    if t_best < 1.01 * b_lo or t_best > 0.99 * b_hi:
        t_best, sse = _best_t(pieces, delay, t_lo, t_hi)
    yy = np.concatenate([p.y[p.first :] for p in pieces])
    sst = float(np.sum((yy - yy.mean()) ** 2))
    r2 = 1.0 - sse / sst if sst > 0 else 0.0
    model = np.full(y.shape, np.nan)
    alpha = math.exp(-1.0 / t_best)
    for (a, b), p in zip(spans, pieces):
        model[a + p.first : b] = first_order(_inputs(p.u, alpha, delay, p.first), alpha, float(p.y[p.first]))
    quality = "good" if r2 >= GOOD_R2 else ("fair" if r2 >= FAIR_R2 else "poor")
    notes = []
    if t_best <= 1.0:
        notes.append("T below one grid period: not resolved at this rate")
    if delay >= max_m - 0.5:
        notes.append(f"delay at the {MAX_DELAY_S:g} s end of the search")
    if t_best >= 0.99 * t_hi:
        notes.append(f"T at the {T_MAX_S:g} s end of the search")
    out.update(
        time_constant_s=t_best * h_s,
        delay_s=delay * h_s,
        r2=r2,
        nrmse=math.sqrt(max(sse, 0.0) / sst) if sst > 0 else None,
        quality=quality,
        note="; ".join(notes),
        model=model,
    )
    if not judge_shaping:
        out["shaping"] = {"shows": None, "note": "the setpoint is the autopilot's own target, after any shaping"}
    elif quality == "poor":
        out["shaping"] = {"shows": None, "note": "the first-order fit is poor: shaping not judged"}
    else:
        out["shaping"] = shaping(pieces, model, t_best, delay, h_s, max_m, step)
    return out


def _slew_costs(pieces: list[_Piece], t_periods, delays, limits) -> np.ndarray:
    """Squared errors (P,) of the first order with its change per period clipped to +-limit [rad/s], for P sets of
    (T [periods], delay [periods], limit): one loop over time (the clip has no closed form), the sets side by
    side."""
    t_periods, delays, limits = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (t_periods, delays, limits)))
    alpha = np.exp(-1.0 / t_periods)
    gain = 1.0 - alpha
    total = np.zeros(alpha.size)
    low = -limits
    step, err = np.empty(alpha.size), np.empty(alpha.size)
    minimum, maximum, subtract, multiply = np.minimum, np.maximum, np.subtract, np.multiply
    for p in pieces:
        x = np.array([_inputs(p.u, a, d, p.first) for a, d in zip(alpha.tolist(), delays.tolist())]).T.copy()
        ys = p.y[p.first :].tolist()
        y = np.full(alpha.size, ys[0])
        for k in range(x.shape[0]):  # ufuncs into buffers: this loop is the cost of the check
            multiply(gain, y, out=step)
            subtract(x[k], step, out=step)
            minimum(step, limits, out=step)
            maximum(step, low, out=step)
            y += step
            subtract(ys[k + 1], y, out=err)
            multiply(err, err, out=err)
            total += err
    return total


def shaping(
    pieces: list[_Piece], model: np.ndarray, t_periods: float, delay: float, h_s: float, max_m: int, step: int
) -> dict[str, Any]:
    """Whether the slew-limited first order (module docstring) fits clearly better than the linear one: shows,
    sse_ratio (slew-limited over linear, on the same data), the slew limit A [rad/s^2], and the small-signal
    time_constant_s and delay_s [s] of the slew-limited model (its delay searched again: a slew the linear model
    cannot follow shows there as a longer delay). A grid of A (shares of the linear model's largest
    accelerations) and T (shares of the linear T), then the delay, then the grid again at that delay."""
    keep, total = [], 0
    for p in pieces:  # the first SHAPING_MAX_S of the fit's data
        room = int(SHAPING_MAX_S / h_s) - total
        if room <= p.first + 2:
            break
        n = min(p.u.size, room + p.first)
        keep.append(_Piece(p.u[:n], p.y[:n], p.first))
        total += n - p.first
    ok = np.isfinite(model)
    ok = ok[1:] & ok[:-1]
    peak = float(np.percentile(np.abs(np.diff(model))[ok], ACCEL_PERCENTILE)) / h_s if ok.any() else 0.0
    linear = _cost(keep, t_periods, delay)
    if not keep or peak <= 0 or linear <= 0:
        return {"shows": None}
    shares, scales = np.meshgrid(np.array(SLEW_SHARES) * peak * h_s, t_periods * np.array(SLEW_T_SHARES))
    limits, ts = shares.ravel(), np.maximum(scales.ravel(), T_MIN_PERIODS)

    def best_at(d: float) -> tuple[float, float, float]:
        costs = _slew_costs(keep, ts, d, limits)
        j = int(np.argmin(costs))
        return float(costs[j]), float(limits[j]), float(ts[j])

    cost, limit, t_slew = best_at(delay)
    delays = np.arange(0, max_m + 1, step, dtype=float)
    d_slew = float(delays[int(np.argmin(_slew_costs(keep, t_slew, delays, limit)))])
    if d_slew != delay:
        cost, limit, t_slew = min((cost, limit, t_slew), best_at(d_slew))
    else:
        d_slew = delay
    fine = t_slew * SLEW_T_STEP ** np.linspace(-1.0, 1.0, 9)  # T between the grid's neighbours of the best
    costs = _slew_costs(keep, np.maximum(fine, T_MIN_PERIODS), d_slew, limit)
    if costs.min() < cost:
        cost, t_slew = float(costs.min()), float(max(fine[int(np.argmin(costs))], T_MIN_PERIODS))
    ratio = cost / linear
    return {
        "shows": bool(ratio <= 1.0 - SHAPING_GAIN),
        "sse_ratio": ratio,
        "accel_limit_rad_s2": limit / h_s,
        "time_constant_s": t_slew * h_s,
        "delay_s": d_slew * h_s,
    }


def rate_loop(record: LogRecord) -> dict[str, Any]:
    """Per axis the fit of ``fit_rate_loop`` (with its shaping check) over the record's valid points."""
    if record.rate_setpoint is None:
        return {"fitted": False, "note": "no rate setpoint in the log: the rate loop cannot be identified"}
    h = 1.0 / record.rate_hz
    params = record.vehicle.params
    out: dict[str, Any] = {
        "fitted": True,
        "setpoint_signal": record.rate_setpoint_signal,
        "rates_signal": record.rates_signal,
        "model": "T omega_dot = omega_sp(t - delay) - omega (first order with a delay, gain 1)",
        "axes": {},
    }
    slowest = min((hz for name, hz in record.stream_rates_hz.items() if name in ("body rates", "input")), default=0)
    if slowest and slowest < 0.9 * record.rate_hz:
        out["note"] = (
            f"the rate or the setpoint is logged at {slowest:.1f} Hz: a T or delay below ~{1 / slowest:.3f} s is "
            "not resolved"
        )
    if slowest and slowest < MIN_FIT_RATE_HZ:
        out.update(
            fitted=False,
            note=f"the rate or the setpoint is logged at {slowest:.1f} Hz, below {MIN_FIT_RATE_HZ:g} Hz: "
            "too slow to resolve a rate loop (a multicopter's T is 0.02-0.1 s): not fitted",
        )
        return out
    k = max(1, int(record.rate_hz / slowest + 1e-6)) if slowest else 1  # the fit at the log's own rate
    if k > 1:
        out["fit_rate_hz"] = record.rate_hz / k
    sent = record.rate_setpoint_sent
    for i, axis in enumerate(AXES):
        u, w = record.rate_setpoint[::k, i], record.body_rates_rad_s[::k, i]
        fit = fit_rate_loop(u, w, record.valid[::k], h * k, judge_shaping=sent)
        fit.pop("model")
        limit = params.get(ACCEL_PARAMS[i])
        if limit is not None and fit["shaping"].get("shows") is not None:
            fit["shaping"]["autopilot_param"] = {"name": ACCEL_PARAMS[i], "value_rad_s2": float(limit) * 0.01 * DEG}
        out["axes"][axis] = fit
    return out


def _on_grid(series: Series | None, grid: np.ndarray, hold: bool) -> np.ndarray | None:
    """A Series on the grid (linear, or held from each sample); NaN outside its span; None without one."""
    if series is None or series.t_s.size < 2:
        return None
    order = np.argsort(series.t_s, kind="stable")
    t, v = series.t_s[order], series.values[order]
    if hold:
        idx = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, t.size - 1)
        out = v[idx].astype(float)
    else:
        out = np.interp(grid, t, v)
    out[(grid < t[0]) | (grid > t[-1])] = np.nan
    return out


def hover_thrust(record: LogRecord) -> dict[str, Any]:
    """The hover thrust found in the log (module docstring), with the autopilot's parameter and estimate."""
    v = record.vehicle
    param_name = HOVER_PARAMS.get(v.autopilot)
    out: dict[str, Any] = {
        "hover_thrust": None,
        "thrust_signal": None if v.thrust is None else v.thrust.signal,
        "hover_s": 0.0,
        "parameter": None if param_name is None else {"name": param_name, "value": v.params.get(param_name)},
        "autopilot_estimate": None,
        "note": "",
    }
    thrust = _on_grid(v.thrust, record.t_s, hold=True)
    if thrust is None:
        out["note"] = "no thrust or throttle in the log"
        return out
    tilt = np.arccos(np.clip(np.cos(record.euler_rad[:, 0]) * np.cos(record.euler_rad[:, 1]), -1.0, 1.0))
    hover = record.valid & np.isfinite(thrust) & (thrust > THRUST_MIN) & (tilt < HOVER_TILT_DEG * DEG)
    segs = record.segments
    for i, seg in enumerate(segs):  # take-offs and landings: an airborne segment beside one that is not
        if not seg.airborne:
            continue
        if i > 0 and not segs[i - 1].airborne:
            hover &= ~((record.t_s >= seg.start_s) & (record.t_s < seg.start_s + HOVER_MARGIN_S))
        if i + 1 < len(segs) and not segs[i + 1].airborne:
            hover &= ~((record.t_s > seg.end_s - HOVER_MARGIN_S) & (record.t_s <= seg.end_s))
    climb = _on_grid(v.climb_rate, record.t_s, hold=False)
    if climb is not None:
        hover &= np.isfinite(climb) & (np.abs(np.nan_to_num(climb, nan=np.inf)) < HOVER_CLIMB_M_S)
        out["climb_signal"] = v.climb_rate.signal
    else:
        out["note"] = "no climb rate in the log: every level, airborne sample taken as hovering"
    out["hover_s"] = round(float(hover.sum()) / record.rate_hz, 3)
    estimate = _on_grid(v.hover_estimate, record.t_s, hold=True)
    if estimate is not None and np.isfinite(estimate[hover]).any():
        out["autopilot_estimate"] = {
            "signal": v.hover_estimate.signal,
            "median": float(np.nanmedian(estimate[hover])),
        }
    if out["hover_s"] < HOVER_MIN_S:
        out["note"] = (out["note"] + "; " if out["note"] else "") + (
            f"only {out['hover_s']:.1f} s of hover (at least {HOVER_MIN_S:g} s needed)"
        )
        return out
    vertical = thrust[hover] * np.cos(tilt[hover])
    q25, q50, q75 = np.percentile(vertical, [25, 50, 75])
    out.update(hover_thrust=float(q50), spread=float((q75 - q25) / 2.0))
    return out


def noise_floor(record: LogRecord) -> dict[str, Any]:
    """The attitude noise floor per axis [rad] and the smallest funnel gamma it allows [deg] (module docstring)."""
    s = record.attitude_stream
    out: dict[str, Any] = {"sigma_rad": None, "gamma_min_deg": None, "signal": None, "rate_hz": None}
    if s is None or s.t_s.size < 5:
        return out
    inside = np.interp(s.t_s, record.t_s, record.valid.astype(float)) > 0.5
    inside &= (s.t_s >= record.t_s[0]) & (s.t_s <= record.t_s[-1])
    mid = inside[1:-1] & inside[:-2] & inside[2:]
    if mid.sum() < 10:
        return out
    t, v = s.t_s, np.unwrap(s.values, axis=0)
    w1 = (t[2:] - t[1:-1]) / (t[2:] - t[:-2])  # weight of the previous sample in the line at t[n]
    w2 = 1.0 - w1
    r = v[1:-1] - (w1[:, None] * v[:-2] + w2[:, None] * v[2:])
    r, factor = r[mid], np.sqrt(1.0 + w1[mid] ** 2 + w2[mid] ** 2)
    mad = np.median(np.abs(r - np.median(r, axis=0)), axis=0)
    sigma = 1.4826 * mad / float(np.median(factor))
    out.update(
        sigma_rad={a: float(sigma[i]) for i, a in enumerate(AXES)},
        gamma_min_deg=float(NOISE_SIGMAS * np.max(sigma) / DEG),
        signal=s.signal,
        rate_hz=float(1.0 / np.median(np.diff(t))),
    )
    return out


def learn(record: LogRecord) -> dict[str, Any]:
    """The rate loop, the hover thrust and the noise floor of ``record`` (the JSON's ``vehicle`` entry)."""
    return {
        "autopilot": record.vehicle.autopilot,
        "vehicle": record.vehicle.vehicle,
        "rate_loop": rate_loop(record),
        "hover": hover_thrust(record),
        "noise": noise_floor(record),
    }
