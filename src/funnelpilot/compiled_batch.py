"""The batch of ``sim.simulate_batch`` for the law on the rigid body, compiled with numba (optional:
``pip install 'funnelpilot[fast]'``; without numba the batch runs on numpy arrays instead).

No equation is written again here. The kernel compiles, for Python floats, the same functions that one vehicle runs
in the live step and in ``simulate``: ``law.vehicle_start`` and ``law.vehicle_law`` (the law's reset and step:
Omega2 = Gamma omega, ``axis_law`` per axis with eqs. (4)-(6), (17)-(24), F = J_Theta Gamma^-1 u and its
saturation) with everything they call, and the plant's ``rigid_body.rk4_step``. What is here is the loop around
them: ``simulate_batch``'s loop over vehicles and steps, its funnel check, and the plant's torque clip and
(F + d) / J. ``tests/test_compiled_batch.py`` checks it against the numpy batch (which tests/test_law.py and
tests/test_plant.py check against one vehicle's runs).

One difference in what is refused: the numpy batch's law refuses a step for all vehicles when any one holds a
non-finite value; here each vehicle is judged alone (a vehicle that diverged stops no other).
"""

from __future__ import annotations

import hashlib
import importlib
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from funnelpilot.control import funnel, law, usde
from funnelpilot.control.contract import per_axis
from funnelpilot.types import VehicleState
from funnelpilot.vehicle import kinematics, rigid_body

#: Every function the kernel calls, compiled for floats where it is called (the functions stay plain Python).
_SHARED = (
    usde.filters,
    usde.estimate,
    funnel.funnel_bound,
    funnel.restart_state,
    funnel.start_state,
    funnel.virtual_control,
    funnel.funnel_variable,
    kinematics.wrap_pi,
    kinematics.sin_cos,  # only named in the batch branch of rigid_body._derivative, which numba prunes
    kinematics.attitude_trig,
    kinematics.gamma_times,
    kinematics.gamma_inv_times,
    law.usde_start,
    law.axis_law,
    law.chain_law,
    law.tuple_clip,
    law.vehicle_start,
    law.vehicle_law,
    rigid_body._omega_dot,
    rigid_body._derivative,
    rigid_body._ahead,
    rigid_body._rk4_slope,
    rigid_body.rk4_step,
)

_kernel = None
_numba_ok: bool | None = None


def available() -> bool:
    """True when numba is installed and imports (it is imported only here and when a compiled batch runs, not with
    the package: it takes 0.3 s). A numba that refuses this numpy (its ImportError) counts as absent."""
    global _numba_ok
    if _numba_ok is None:
        try:
            _numba_ok = bool(importlib.import_module("numba"))
        except ImportError:
            _numba_ok = False
    return _numba_ok


def cache_dir() -> Path:
    """Where the compiled kernel is kept between processes: the user's cache directory, under a key made of the
    sources of every module the kernel compiles and of numba's and numpy's versions. numba's own cache checks only
    the file of the function it compiles, so a change in a shared function would otherwise go unseen."""
    import numba

    digest = hashlib.sha256(f"{numba.__version__} {np.__version__} {sys.version}".encode())
    for module in (usde, funnel, law, kinematics, rigid_body, sys.modules[__name__]):
        digest.update(Path(module.__file__).read_bytes())
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "funnelpilot" / "numba" / digest.hexdigest()[:20]


def compiled_kernel():
    """The kernel, ready to run: loaded from ``cache_dir()``, or compiled there on first use (several seconds)."""
    global _kernel
    if _kernel is None:
        if not available():
            raise RuntimeError("the compiled batch needs numba: pip install 'funnelpilot[fast]'")
        import numba
        from numba.extending import register_jitable

        for fn in (*_SHARED, _row3, _row8, _input):  # a division by zero gives inf or NaN, as numpy's does
            register_jitable(error_model="numpy")(fn)
        directory = cache_dir()
        try:  # an unwritable cache (a read-only home, say) only costs the compile each time
            directory.mkdir(parents=True, exist_ok=True)
            cache = os.access(directory, os.W_OK)
        except OSError:
            cache = False
        saved = numba.config.CACHE_DIR
        numba.config.CACHE_DIR = str(directory)  # read once, when the dispatcher makes its cache
        try:
            kernel = numba.njit(_run, error_model="numpy", cache=cache)
        finally:
            numba.config.CACHE_DIR = saved
        col, row, table = np.zeros((3, 1)), np.ones(3), np.zeros((3, 3))
        kernel(
            col,
            col,
            np.ones((3, 8)),
            row,
            row,
            1.0,
            col + 1.0,
            col,
            row,
            table,
            col,
            table,
            table,
            table,
            np.ones(3),
            1e-3,
            1,
        )  # a one-vehicle, one-step run: loads or compiles
        _kernel = kernel
    return _kernel


def run(
    ctl: law.UsdeFunnelLaw,
    euler_rad: np.ndarray,
    body_rates_rad_s: np.ndarray,
    plant: rigid_body.RigidBody,
    disturbance_grid: np.ndarray,
    disturbance_gain: np.ndarray,
    reference_grid: tuple[np.ndarray, np.ndarray, np.ndarray],
    inv_bound: np.ndarray,
    dt_s: float,
    steps: int,
) -> tuple[np.ndarray, VehicleState, float, float]:
    """N vehicles (columns of ``euler_rad``, ``body_rates_rad_s`` (3, N)) flown by ``ctl``'s settings on ``plant``
    (its inertia (3, N)) for ``steps`` steps of ``dt_s`` [s] from t = 0. The disturbance is ``disturbance_grid``
    (3, 2 steps + 1) on the half-step grid times ``disturbance_gain`` (3, N) per vehicle, in the plant's
    ``disturbance_kind``; the reference is (r, r_dot, r_ddot), each (3, steps). Returns (the worst |e| * inv_bound
    over the run per axis and vehicle (3, N), the state after the last step, the time to load or compile the
    kernel [s], the run time [s])."""
    t0 = time.perf_counter()
    kernel = compiled_kernel()
    t1 = time.perf_counter()
    like = np.zeros(3)
    params = np.array(ctl.axis_params())
    inertia = plant.inertia
    scale = (1.0 / inertia) if plant.disturbance_kind == "torque" else np.ones_like(inertia)
    plant_limit = np.full(3, np.inf) if plant.torque_limit_nm is None else per_axis(plant.torque_limit_nm, like)
    args = (
        np.ascontiguousarray(euler_rad, dtype=float),
        np.ascontiguousarray(body_rates_rad_s, dtype=float),
        params,
        per_axis(ctl.inertia_nominal, like),
        per_axis(ctl.torque_limit_nm, like),
        float(ctl.pitch_limit_rad),
        np.ascontiguousarray(1.0 / inertia),
        np.ascontiguousarray(plant._gyro_coef),
        plant_limit,
        _time_major(disturbance_grid, 2 * steps + 1),
        np.ascontiguousarray(np.asarray(disturbance_gain, dtype=float) * scale),
        *(_time_major(g, steps) for g in reference_grid),
        np.asarray(inv_bound, dtype=float),
        float(dt_s),
    )
    worst, final = kernel(*args, steps)
    return worst, VehicleState(final[:3], final[3:]), t1 - t0, time.perf_counter() - t1


def _time_major(grid: np.ndarray, samples: int) -> np.ndarray:
    """A signal on a time grid, (3, T) or a constant (3,), as (samples, 3), contiguous."""
    values = np.broadcast_to(np.asarray(grid, dtype=float).reshape(3, -1), (3, max(samples, 1)))
    return np.ascontiguousarray(values[:, :samples].T)


def _run(
    euler0,
    rates0,
    params,
    j_nominal,
    ctl_limit,
    pitch_limit,
    inv_inertia,
    gyro,
    plant_limit,
    dist,
    dist_gain,
    ref_r,
    ref_rd,
    ref_rdd,
    inv_bound,
    dt,
    steps,
):
    """The compiled loop (see the module docstring). ``params`` (3, 8): ``law.law_params`` per axis; ``dist``
    (2 steps + 1, 3) and ``ref_*`` (steps, 3) time-major; per-vehicle arrays (3, N). Returns (worst (3, N), the
    final state (6, N))."""
    n = euler0.shape[1]
    worst = np.zeros((3, n))
    final = np.empty((6, n))
    axis_params = (_row8(params, 0), _row8(params, 1), _row8(params, 2))
    inertia = (j_nominal[0], j_nominal[1], j_nominal[2])
    limit = (ctl_limit[0], ctl_limit[1], ctl_limit[2])
    plant_lim = (plant_limit[0], plant_limit[1], plant_limit[2])
    for i in range(n):
        x = (euler0[0, i], euler0[1, i], euler0[2, i], rates0[0, i], rates0[1, i], rates0[2, i])
        gyro_i = (gyro[0, i], gyro[1, i], gyro[2, i])
        usde_s, funnel_s, _ = law.vehicle_start(  # the law's reset at t = 0
            0.0, (x[0], x[1], x[2]), (x[3], x[4], x[5]), _row3(ref_r, 0), axis_params, pitch_limit
        )
        torque = (0.0, 0.0, 0.0)
        for k in range(steps):
            t = k * dt
            error = (math.nan, math.nan, math.nan)  # a state holding NaN or inf: the law keeps its last command
            if math.isfinite(x[0] + x[1] + x[2] + x[3] + x[4] + x[5]):  # the law's step
                out = law.vehicle_law(
                    t,
                    (x[0], x[1], x[2]),
                    (x[3], x[4], x[5]),
                    _row3(ref_r, k),
                    _row3(ref_rd, k),
                    _row3(ref_rdd, k),
                    usde_s,
                    funnel_s,
                    axis_params,
                    inertia,
                    limit,
                    pitch_limit,
                )
                torque, error, usde_s, funnel_s = out[1], out[3], out[8], out[9]
            # simulate_batch's funnel check: the law's e = wrap(Theta - r), against the configured funnel
            for a in range(3):
                ratio = abs(error[a]) * inv_bound[k]
                if ratio > worst[a, i] or ratio != ratio:  # a NaN stays, as in np.maximum
                    worst[a, i] = ratio
            # the plant (RigidBody.step): F clipped at its limit and held, (F + d) / J at the start, middle and end
            f = law.tuple_clip(torque, plant_lim)
            force = (f[0] * inv_inertia[0, i], f[1] * inv_inertia[1, i], f[2] * inv_inertia[2, i])
            m = 2 * k
            start = _input(force, dist, m, dist_gain, i)
            mid = _input(force, dist, m + 1, dist_gain, i)
            end = _input(force, dist, m + 2, dist_gain, i)
            x = rigid_body.rk4_step(x, start, mid, end, gyro_i, dt)
        for j in range(6):
            final[j, i] = x[j]
    return worst, final


def _row3(table, k):
    """Row k of a (T, 3) table as three floats."""
    return (table[k, 0], table[k, 1], table[k, 2])


def _input(force, dist, row, gain, i):
    """(F + d) / J of vehicle i [rad/s^2], d from row ``row`` of the (2 steps + 1, 3) disturbance table."""
    return (
        force[0] + dist[row, 0] * gain[0, i],
        force[1] + dist[row, 1] * gain[1, i],
        force[2] + dist[row, 2] * gain[2, i],
    )


def _row8(table, a):
    """Row a of a (3, 8) table as eight floats."""
    return (table[a, 0], table[a, 1], table[a, 2], table[a, 3], table[a, 4], table[a, 5], table[a, 6], table[a, 7])
