"""The offline simulator: a controller, a plant and a reference, stepped on the simulation clock.

``simulate`` runs one vehicle and returns a ``SimResult`` of time-first arrays; ``simulate_batch`` runs N vehicles
at once, with the same controller and plant code on (3, N) arrays or compiled for floats (``compiled_batch``), and
returns per-vehicle funnel ratios and final states only.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from funnelpilot import compiled_batch, metrics
from funnelpilot.control.funnel import virtual_control
from funnelpilot.scenario import (
    FunnelSpec,
    ReferenceSignal,
    build_controller,
    build_plant,
    disturbance,
    initial_state,
)
from funnelpilot.types import Reference, VehicleState
from funnelpilot.units import DEG
from funnelpilot.vehicle.kinematics import body_to_euler_rates, wrap_pi

#: Runs with fewer steps than this get no progress bar (they take under about a second).
_BAR_STEPS = 4000


@dataclass
class SimResult:
    """One run. Arrays are time-first: t (T,), the others (T, 3), SI units and radians."""

    controller: str
    t_s: np.ndarray
    euler_rad: np.ndarray
    reference_rad: np.ndarray
    error_rad: np.ndarray
    theta_b_rad: np.ndarray
    u_rad_s2: np.ndarray
    torque_nm: np.ndarray
    delta_true: np.ndarray
    delta_hat: np.ndarray | None
    status: str = "ok"  #: "ok", or why the run ended early ("non-finite state", "diverged")
    extra: dict[str, Any] = field(default_factory=dict)

    def axes(self, threshold_rad: float, window_s=None) -> dict[str, dict[str, float | None]]:
        """Per-axis metrics (metrics.axis_metrics)."""
        return metrics.axis_metrics(
            self.t_s, self.error_rad, self.theta_b_rad, self.u_rad_s2, self.torque_nm, threshold_rad, window_s
        )


def _progress(total: int, enabled: bool, desc: str):
    if not enabled or total < _BAR_STEPS:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, desc=desc, unit="step", leave=False, mininterval=0.5)


class _OnGrid:
    """A signal of t [s] evaluated once, vectorised, at t = i * step_s (i < n): the same expressions, looked up.
    Times off the grid, and a signal that is not finite on it (so that its error is raised where it occurs), are
    evaluated as asked. ``row(values, i)`` is sample i of the signal evaluated on the grid, as the signal gives it."""

    def __init__(self, signal: Callable[[Any], Any], step_s: float, n: int, row: Callable[[Any, int], Any]) -> None:
        self._signal, self._step = signal, step_s
        with np.errstate(all="ignore"):  # a domain error shows as nan here, and is raised where it occurs
            values = signal(np.arange(n) * step_s)
        parts = (
            (values.euler_rad, values.euler_rates_rad_s, values.euler_accel_rad_s2)
            if isinstance(values, Reference)
            else (values,)
        )
        finite = all(np.isfinite(np.asarray(v, dtype=float)).all() for v in parts)
        self.grid = values if finite else None  #: the signal on the grid (None: not finite there)
        self._table = [row(values, i) for i in range(n)] if finite else []

    def __call__(self, t_s: float):
        i = round(t_s / self._step)
        if 0 <= i < len(self._table) and abs(i * self._step - t_s) <= 1e-9:
            return self._table[i]
        return self._signal(t_s)


def _reference_row(r: Reference, i: int) -> Reference:
    """Sample ``i`` of a Reference evaluated on a grid."""
    return Reference(r.euler_rad[:, i], r.euler_rates_rad_s[:, i], r.euler_accel_rad_s2[:, i])


def _signal_row(values: np.ndarray, i: int) -> np.ndarray:
    """Sample ``i`` (3,) of a signal evaluated on a grid."""
    return np.ascontiguousarray(values[:, i])


def scenario_signals(cfg: dict[str, Any]) -> tuple[_OnGrid, _OnGrid]:
    """The reference r(t) on the control grid and the disturbance on the half-step grid RK4 asks for."""
    sc = cfg["scenario"]
    dt, n = sc["dt_s"], int(round(sc["duration_s"] / sc["dt_s"])) + 1
    ref = _OnGrid(ReferenceSignal(sc["reference_deg"]), dt, n, _reference_row)
    return ref, _OnGrid(disturbance(cfg), 0.5 * dt, 2 * n + 1, _signal_row)


def simulate(cfg: dict[str, Any], controller_name: str = "usde-funnel", progress: bool = False) -> SimResult:
    """Run the config's scenario with one controller and record everything."""
    sc = cfg["scenario"]
    dt, n = sc["dt_s"], int(round(sc["duration_s"] / sc["dt_s"])) + 1
    ctl = build_controller(controller_name, cfg)
    ref, dist = scenario_signals(cfg)
    plant = build_plant(cfg, dist=dist)
    funnel = FunnelSpec.from_config(cfg)
    state = initial_state(cfg)
    rec = {k: np.full((n, 3), np.nan) for k in ("euler", "ref", "u", "torque", "dtrue", "dhat")}
    t = np.arange(n) * dt
    ctl.reset(0.0, state, ref(0.0))
    status, bar, last = "ok", _progress(n, progress, controller_name), n
    for k in range(n):
        tk = float(t[k])
        r = ref(tk)
        cmd = ctl.step(tk, state, r)
        rec["euler"][k], rec["ref"][k] = state.euler_rad, r.euler_rad
        rec["u"][k], rec["torque"][k] = cmd.euler_accel_rad_s2, cmd.torque_nm
        rec["dtrue"][k] = plant.lumped_disturbance(state, cmd, tk)
        dh = ctl.status().get("delta_hat")
        if dh is not None:
            rec["dhat"][k] = dh
        state = plant.step(state, cmd, tk, dt)
        if bar is not None and (k + 1) % 500 == 0:
            bar.update(500)
        if not (np.isfinite(state.euler_rad).all() and np.isfinite(state.body_rates_rad_s).all()):
            status, last = "non-finite state", k + 1
            break
        if np.abs(state.body_rates_rad_s).max() > 1e3:
            status, last = "diverged", k + 1
            break
    if bar is not None:
        bar.update(last - bar.n)  # the steps since the last 500 (the bar ends at the steps run)
        bar.close()
    sl = slice(0, last)
    error = wrap_pi(rec["euler"][sl] - rec["ref"][sl])
    theta_b = np.repeat(funnel.bound(t[sl])[:, None], 3, axis=1)
    return SimResult(
        controller_name,
        t[sl],
        rec["euler"][sl],
        rec["ref"][sl],
        error,
        theta_b,
        rec["u"][sl],
        rec["torque"][sl],
        rec["dtrue"][sl],
        rec["dhat"][sl] if controller_name != "pid" else None,
        status,
    )


def summary(cfg: dict[str, Any], results: list[SimResult]) -> dict[str, Any]:
    """The JSON object of ``funnelpilot sim --json``."""
    m = cfg["metrics"]
    thr = m["convergence_threshold_deg"] * DEG
    window = tuple(m["precision_window_s"]) if m["precision_window_s"] else None
    out: dict[str, Any] = {"scenario": cfg["scenario"]["name"], "controllers": {}}
    for res in results:
        axes = res.axes(thr, window)
        out["controllers"][res.controller] = {
            "axes": axes,
            "funnel_held": metrics.funnel_held(axes),
            "status": res.status,
            "tracking_window_s": list(metrics.tracking_window(res.t_s, window)),  # a run that diverged ends early
        }
    out["definitions"] = {
        "convergence_threshold_deg": m["convergence_threshold_deg"],
        "precision_window_s": list(window)
        if window
        else [cfg["scenario"]["duration_s"] / 2, cfg["scenario"]["duration_s"]],
        "tracking_std": "standard deviation of e over the window (tracking_rms: its RMS; each controller's "
        "tracking_window_s: the window as used, shorter for a run that ended early)",
        "tracking_rms_whole": "RMS of e over every step of the run",
        "iae_u": "integral of |u| dt, u in rad/s^2 (iae_u_deg_s: in deg/s^2)",
    }
    return out


@dataclass
class BatchResult:
    """N runs: per-vehicle max |e|/theta_b (N,), how many held, and the throughput."""

    max_ratio: np.ndarray
    held: int
    steps: int
    wall_s: float  #: the runs' time [s], without the compile time
    engine: str = "numpy"  #: "numpy" ((3, N) arrays) or "compiled" (``compiled_batch``, numba)
    compile_s: float = 0.0  #: the compiled engine's time to load or compile its kernel in this call [s]
    final_state: VehicleState | None = None  #: the vehicles' state after the last step, (3, N)
    axis_max_ratio: np.ndarray | None = None  #: max |e|/theta_b per axis and vehicle (3, N)


def randomised(cfg: dict[str, Any], n: int, seed: int = 0, spread: float = 0.5):
    """N scenario variants: inertia uncertainty in [0, 2] x nominal J*, disturbance amplitudes in [1-spread,
    1+spread], initial attitudes uniform inside 80 % of the funnel around r(0). Returns (J* (3,N), amp (3,N),
    VehicleState (3,N))."""
    rng = np.random.default_rng(seed)
    j_star = np.array(cfg["plant"]["inertia_uncertainty"])[:, None] * rng.uniform(0.0, 2.0, (3, n))
    amp = rng.uniform(1.0 - spread, 1.0 + spread, (3, n))
    f = cfg["controller"]["funnel"]
    r0 = ReferenceSignal(cfg["scenario"]["reference_deg"])(0.0).euler_rad
    e0 = rng.uniform(-0.8, 0.8, (3, n)) * (f["alpha_deg"] + f["gamma_deg"]) * DEG
    return j_star, amp, VehicleState(r0[:, None] + e0, np.zeros((3, n)))


def nominal_start_condition(cfg: dict[str, Any], state: VehicleState) -> tuple[np.ndarray, np.ndarray]:
    """The sufficient condition of docs/derivation.md section 4 for the law without the cross term (w = 0) to
    keep |e| < theta_b from ``state`` at t = 0 when the model is exact (Delta_tilde = 0): |z(0)| < (k_omega - l)
    (theta_b(0) - |e(0)|). Returns (|z(0)| [rad/s], (k_omega - l)(theta_b(0) - |e(0)|) [rad/s]), shaped like
    ``state.euler_rad`` ((3,) or (3, N)); the condition holds where the first is below the second (it cannot
    where k_omega <= l)."""
    euler = state.euler_rad
    r = ReferenceSignal(cfg["scenario"]["reference_deg"])(0.0)
    f, gains = cfg["controller"]["funnel"], cfg["controller"]["gains"]
    shape = (3,) + (1,) * (euler.ndim - 1)
    k_theta, k_omega = (np.reshape(gains[k], shape) for k in ("k_theta", "k_omega"))
    alpha, gamma = f["alpha_deg"] * DEG, f["gamma_deg"] * DEG
    theta_b, theta_b_dot, theta_b_ddot = alpha + gamma, -f["l"] * alpha, f["l"] ** 2 * alpha  # (17) at t = 0
    e = wrap_pi(euler - r.euler_rad.reshape(shape))
    omega2 = body_to_euler_rates(euler, state.body_rates_rad_s, cfg["controller"]["pitch_limit_deg"] * DEG)
    e_dot = omega2 - r.euler_rates_rad_s.reshape(shape)
    g, _ = virtual_control(e, e_dot, theta_b, theta_b_dot, theta_b_ddot, k_theta)
    return np.abs(e_dot - g), (k_omega - f["l"]) * (theta_b - np.abs(e))  # z(0) = e_dot - g (22)


def simulate_batch(
    cfg: dict[str, Any], n: int, seed: int = 0, controller_name: str = "usde-funnel", engine: str = "auto"
) -> BatchResult:
    """N randomised runs of the scenario at once. ``engine``: "numpy" runs the same controller and plant code as
    one run on (3, N) arrays; "compiled" runs the law on the rigid body through ``compiled_batch`` (numba: the
    same equations compiled for floats); "auto" takes "compiled" where it applies and numba is installed."""
    return simulate_variants(cfg, *randomised(cfg, n, seed), controller_name=controller_name, engine=engine)


def simulate_variants(
    cfg: dict[str, Any],
    j_star: np.ndarray,
    amp: np.ndarray,
    state: VehicleState,
    controller_name: str = "usde-funnel",
    engine: str = "auto",
) -> BatchResult:
    """The runs of ``simulate_batch`` for given variants, as ``randomised`` returns them: the inertia uncertainty
    J* (3, N) [kg m^2], the disturbance amplitudes (3, N) and the initial states (3, N). A run of the batch can so
    be run again alone, or with one of its quantities changed."""
    if engine not in ("auto", "numpy", "compiled"):
        raise ValueError(f"engine must be 'auto', 'numpy' or 'compiled', got {engine!r}")
    sc = cfg["scenario"]
    dt, steps = sc["dt_s"], int(round(sc["duration_s"] / sc["dt_s"])) + 1
    n = state.euler_rad.shape[1]
    ref, base = scenario_signals(cfg)
    plant = build_plant(cfg, inertia_uncertainty=j_star, dist=lambda t_s: base(t_s)[:, None] * amp)
    ctl = build_controller(controller_name, cfg)
    inv_bound = 1.0 / FunnelSpec.from_config(cfg).bound(np.arange(steps) * dt)
    unsupported = _compiled_unsupported(cfg, controller_name, ref, base)
    if engine == "compiled" and unsupported:
        raise ValueError(f"the compiled batch cannot run this: {unsupported}")
    if engine == "compiled" or (engine == "auto" and not unsupported):
        grids = (ref.grid.euler_rad, ref.grid.euler_rates_rad_s, ref.grid.euler_accel_rad_s2)
        worst, final, compile_s, wall = compiled_batch.run(
            ctl, state.euler_rad, state.body_rates_rad_s, plant, base.grid, amp, grids, inv_bound, dt, steps
        )
        return _batch_result(worst, final, steps, wall, "compiled", compile_s)
    worst = np.zeros((3, n))
    t0 = time.perf_counter()
    ctl.reset(0.0, state, _column_ref(ref(0.0)))
    for k in range(steps):
        tk = k * dt
        r = _column_ref(ref(tk))
        cmd = ctl.step(tk, state, r)
        ratio = np.abs(wrap_pi(state.euler_rad - r.euler_rad))
        np.maximum(worst, ratio * inv_bound[k], out=worst)
        state = plant.step(state, cmd, tk, dt)
    return _batch_result(worst, state, steps, time.perf_counter() - t0, "numpy", 0.0)


def _compiled_unsupported(cfg: dict[str, Any], controller_name: str, ref: _OnGrid, dist: _OnGrid) -> str:
    """Why the compiled batch cannot run this scenario ("" if it can)."""
    if not compiled_batch.available():
        return "numba is not installed, or does not import (pip install 'funnelpilot[fast]')"
    if controller_name != "usde-funnel":
        return f"it runs the usde-funnel law only, not {controller_name!r}"
    if cfg["scenario"]["model"] != "rigid-body":
        return "it runs the rigid-body model only"
    if ref.grid is None or dist.grid is None:
        return "the reference or the disturbance is not finite on the time grid"
    return ""


def _batch_result(
    worst: np.ndarray, final: VehicleState, steps: int, wall_s: float, engine: str, compile_s: float
) -> BatchResult:
    """Per-vehicle worst ratio over the axes (a non-finite one counts as inf: not held)."""
    axes = np.where(np.isfinite(worst), worst, np.inf)
    worst = axes.max(axis=0)
    return BatchResult(worst, int(np.sum(worst < 1.0)), steps, wall_s, engine, compile_s, final, axes)


def _column_ref(r: Reference) -> Reference:
    """The reference as (3, 1) columns, to broadcast against a batch's (3, N) states."""
    return Reference(r.euler_rad[:, None], r.euler_rates_rad_s[:, None], r.euler_accel_rad_s2[:, None])
