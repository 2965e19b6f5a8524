"""The batch of ``sim.simulate_batch`` for the law on the rigid body, compiled with numba (optional:
``pip install 'funnelpilot[fast]'``; without numba the batch runs on numpy arrays instead).

No equation is written again here. The kernel compiles, for Python floats, the same functions that one vehicle runs
in the live step and in ``simulate``: ``law.axis_law`` (eqs. (4)-(6), (17)-(24)) with the funnel's and the USDE's
functions it calls, ``kinematics.attitude_trig``, ``gamma_times`` and ``gamma_inv_times`` (eq. (1)), and the
plant's ``rigid_body.rk4_step``. What is here is the loop around them: ``simulate_batch``'s loop over vehicles and
steps, and the law's ``step`` (Omega2 = Gamma omega, ``axis_law`` per axis, F = J_Theta Gamma^-1 u with its
saturation, the held input). ``tests/test_compiled_batch.py`` checks it against the numpy batch (which
tests/test_law.py and tests/test_plant.py check against one vehicle's runs).

One difference in what is refused: the numpy batch's law refuses a step for all vehicles when any one holds a
non-finite value; here each vehicle is judged alone (a vehicle that diverged stops no other).
"""

from __future__ import annotations

import hashlib
import importlib.util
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
    rigid_body._omega_dot,
    rigid_body._derivative,
    rigid_body._ahead,
    rigid_body._rk4_slope,
    rigid_body.rk4_step,
)

_kernel = None


def available() -> bool:
    """True when numba is installed (it is imported only when a compiled batch runs: it takes 0.3 s)."""
    return importlib.util.find_spec("numba") is not None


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

        for fn in _SHARED:  # a division by zero gives inf or NaN, as Python floats' numpy counterparts do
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
    usde_s = np.empty((3, 5))  # per axis: (t, Omega2, lag, uf, held u)
    funnel_s = np.empty((3, 2))  # per axis: (t0, alpha_eff)
    u = np.empty(3)
    for i in range(n):
        x = (euler0[0, i], euler0[1, i], euler0[2, i], rates0[0, i], rates0[1, i], rates0[2, i])
        gyro_i = (gyro[0, i], gyro[1, i], gyro[2, i])
        # the law's reset at t = 0
        omega2 = kinematics.gamma_times(kinematics.attitude_trig(x[0], x[1], pitch_limit), x[3], x[4], x[5])
        for a in range(3):
            start = law.usde_start(0.0, omega2[a])
            for j in range(5):
                usde_s[a, j] = start[j]
            started = funnel.start_state(0.0, kinematics.wrap_pi(x[a] - ref_r[0, a]), params[a, 1], params[a, 4])
            funnel_s[a, 0], funnel_s[a, 1] = started[0], started[1]
        torque = (0.0, 0.0, 0.0)
        for k in range(steps):
            t = k * dt
            for a in range(3):  # simulate_batch's funnel check, against the configured funnel
                ratio = abs(kinematics.wrap_pi(x[a] - ref_r[k, a])) * inv_bound[k]
                if ratio > worst[a, i] or ratio != ratio:  # a NaN stays, as in np.maximum
                    worst[a, i] = ratio
            if math.isfinite(x[0] + x[1] + x[2] + x[3] + x[4] + x[5]):  # the law's step (else: its last command)
                trig = kinematics.attitude_trig(x[0], x[1], pitch_limit)
                omega2 = kinematics.gamma_times(trig, x[3], x[4], x[5])
                for a in range(3):
                    out = law.axis_law(
                        t,
                        x[a],
                        omega2[a],
                        ref_r[k, a],
                        ref_rd[k, a],
                        ref_rdd[k, a],
                        (usde_s[a, 0], usde_s[a, 1], usde_s[a, 2], usde_s[a, 3], usde_s[a, 4]),
                        (funnel_s[a, 0], funnel_s[a, 1]),
                        (params[a, 0], params[a, 1], params[a, 2], params[a, 3])
                        + (params[a, 4], params[a, 5], params[a, 6], params[a, 7]),
                    )
                    u[a] = out[0]
                    for j in range(5):
                        usde_s[a, j] = out[6][j]
                    funnel_s[a, 0], funnel_s[a, 1] = out[7][0], out[7][1]
                body = kinematics.gamma_inv_times(trig, u[0], u[1], u[2])  # F = J_Theta Gamma^-1 u
                f0, f1, f2 = j_nominal[0] * body[0], j_nominal[1] * body[1], j_nominal[2] * body[2]
                if abs(f0) > ctl_limit[0] or abs(f1) > ctl_limit[1] or abs(f2) > ctl_limit[2]:
                    f0 = min(max(f0, -ctl_limit[0]), ctl_limit[0])
                    f1 = min(max(f1, -ctl_limit[1]), ctl_limit[1])
                    f2 = min(max(f2, -ctl_limit[2]), ctl_limit[2])
                    applied = kinematics.gamma_times(trig, f0 / j_nominal[0], f1 / j_nominal[1], f2 / j_nominal[2])
                    u[0], u[1], u[2] = applied[0], applied[1], applied[2]
                for a in range(3):
                    usde_s[a, 4] = u[a]  # the USDE is fed the u that was applied
                torque = (f0, f1, f2)
            # the plant: RK4 with F held over the step, (F + d) / J at the step's start, middle and end
            force = (
                min(max(torque[0], -plant_limit[0]), plant_limit[0]) * inv_inertia[0, i],
                min(max(torque[1], -plant_limit[1]), plant_limit[1]) * inv_inertia[1, i],
                min(max(torque[2], -plant_limit[2]), plant_limit[2]) * inv_inertia[2, i],
            )
            m = 2 * k
            accel_start = (
                force[0] + dist[m, 0] * dist_gain[0, i],
                force[1] + dist[m, 1] * dist_gain[1, i],
                force[2] + dist[m, 2] * dist_gain[2, i],
            )
            accel_mid = (
                force[0] + dist[m + 1, 0] * dist_gain[0, i],
                force[1] + dist[m + 1, 1] * dist_gain[1, i],
                force[2] + dist[m + 1, 2] * dist_gain[2, i],
            )
            accel_end = (
                force[0] + dist[m + 2, 0] * dist_gain[0, i],
                force[1] + dist[m + 2, 1] * dist_gain[1, i],
                force[2] + dist[m + 2, 2] * dist_gain[2, i],
            )
            x = rigid_body.rk4_step(x, accel_start, accel_mid, accel_end, gyro_i, dt)
        for j in range(6):
            final[j, i] = x[j]
    return worst, final
