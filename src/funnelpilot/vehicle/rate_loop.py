"""The autopilot's inner body-rate loop, as PX4's ``RateControl`` (src/lib/rate_control) computes it.

Per axis, with the rate error e_w = w_sp - w [rad/s] and the measured angular acceleration a = dw/dt [rad/s^2]:

    torque = P e_w + I_state - D a + FF w_sp            (normalized torque, then clipped to [-1, 1])
    I_state <- clip(I_state + i_factor I e_w dt, -int_limit, +int_limit)

as in ``RateControl::update`` / ``updateIntegral``:
- the output uses the integral *before* this sample's update (PX4 updates it after computing the torque);
- anti-windup: the integral is clipped to +-``int_limit`` (MC_RR_INT_LIM, MC_PR_INT_LIM, MC_YR_INT_LIM, default
  0.3), and while the previous output was saturated at +1 (-1) the rate error is not let to push it further
  (PX4 takes these flags from the control allocator; here the [-1, 1] clip of this loop stands in for it);
- i_factor = max(0, 1 - (e_w / 400 deg/s)^2) reduces the I gain for large rate errors, as PX4 does;
- D acts on the measured rate only (derivative on measurement, hence the minus sign), computed here as the
  difference of successive body-rate samples divided by ``dt_s`` (PX4 additionally low-passes it with
  IMU_DGYRO_CUTOFF; this loop does not filter it);
- P, I and D are multiplied by ``k`` (MC_ROLLRATE_K etc., the "ideal form" gain); FF is not.

PX4 defaults (``RateLoop()``): roll/pitch P=0.15 I=0.2 D=0.003 FF=0, yaw P=0.2 I=0.1 D=0 FF=0, K=1,
integrator limit 0.3.

Pure and array-generic: rates of shape (3,) for one vehicle or (3, N) for a batch; gains scalar, (3,) or (3, N).
One vehicle's state and arithmetic are Python floats (the array path's operations in the same order, numpy's NaN
rules for minimum and maximum: the same values to the bit, tested): numpy costs about 0.3 us an operation on (3,).
This module imports nothing from ``funnelpilot.control`` so that the mock autopilot can use it as its plant-side
rate loop.
"""

from __future__ import annotations

import math

import numpy as np

#: Rate error at which PX4's i_factor reaches zero [rad/s] (``math::radians(400.f)`` in ``updateIntegral``).
I_FACTOR_RATE_RAD_S = np.deg2rad(400.0)

#: PX4 default rate-loop gains per axis (roll, pitch, yaw): MC_*RATE_P, _I, _D, _FF and MC_*R_INT_LIM.
PX4_RATE_P = (0.15, 0.15, 0.2)
PX4_RATE_I = (0.2, 0.2, 0.1)
PX4_RATE_D = (0.003, 0.003, 0.0)
PX4_RATE_FF = (0.0, 0.0, 0.0)
PX4_RATE_INT_LIM = (0.3, 0.3, 0.3)
#: PX4 defaults of the attitude loop above it (kept here, the one place of PX4's defaults, for the pid baseline, the
#: client's rate limits and the mock): MC_ROLL_P, MC_PITCH_P, MC_YAW_P [1/s] and MC_ROLLRATE_MAX, MC_PITCHRATE_MAX,
#: MC_YAWRATE_MAX [deg/s].
PX4_ATT_P = (6.5, 6.5, 2.8)
PX4_RATE_MAX_DEG_S = (220.0, 220.0, 200.0)

#: The constants of ``RateLoop.update`` as 0-d arrays: numpy turns a Python float operand into an array at every
#: operation, which on (3,) arrays costs about as much as the operation itself.
_ZERO, _ONE, _MINUS_ONE, _INF, _MINUS_INF = (np.array(v) for v in (0.0, 1.0, -1.0, np.inf, -np.inf))
_I_FACTOR_RATE = np.array(I_FACTOR_RATE_RAD_S)


def _axis(values, like: np.ndarray) -> np.ndarray:
    """A per-axis value (scalar, (3,) or (3, N)) shaped to broadcast against ``like`` of shape (3,) or (3, N)."""
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 0:
        arr = np.full(3, float(arr))
    return arr if arr.ndim == like.ndim else arr.reshape((3,) + (1,) * (like.ndim - 1))


class RateLoop:
    """PX4's body-rate PID with feed-forward; output a normalized torque in [-1, 1] per axis.

    ``p`` [1/(rad/s)], ``i`` [1/rad], ``d`` [1/(rad/s^2)], ``ff`` [1/(rad/s)] and ``int_limit`` [-] are per axis
    (scalar, (3,) or (3, N)); ``k`` [-] multiplies p, i and d as MC_*RATE_K does.
    """

    def __init__(self, p=PX4_RATE_P, i=PX4_RATE_I, d=PX4_RATE_D, ff=PX4_RATE_FF, int_limit=PX4_RATE_INT_LIM, k=1.0):
        for key, value in (("p", p), ("i", i), ("d", d), ("ff", ff), ("int_limit", int_limit), ("k", k)):
            arr = np.asarray(value, dtype=float)
            if not np.all(np.isfinite(arr)) or np.any(arr < 0):
                raise ValueError(f"rate loop {key} must be finite and >= 0 on every axis, got {value!r}")
            if arr.ndim > 0 and arr.shape[0] != 3:
                raise ValueError(f"rate loop {key} must be a scalar or have 3 rows (roll, pitch, yaw), got {value!r}")
        self.p, self.i, self.d, self.ff, self.int_limit, self.k = p, i, d, ff, int_limit, k
        self.reset()

    def reset(self) -> None:
        """Forget the integral, the previous rate sample and the saturation flags; shapes are set by the next update."""
        self._integral: np.ndarray | tuple | None = None  #: I state [normalized torque]
        self._angular_accel: np.ndarray | tuple | None = None  #: the last measured dw/dt of the D term [rad/s^2]
        self._output: np.ndarray | tuple | None = None  #: the last (clipped) normalized torque
        self._rate_prev: np.ndarray | tuple | None = None
        #: bounds of the rate error fed to the integral: 0 above (below) while the last output was saturated at +1
        #: (-1), unbounded otherwise (the anti-windup)
        self._error_max: np.ndarray | tuple | None = None
        self._error_min: np.ndarray | tuple | None = None
        #: (rate error, unclipped torque, rate sample or None, dt) of a ``torque`` not yet settled
        self._pending: tuple | None = None
        #: (rate sample, dt, angular acceleration, D term, copy of the sample) of the next sample, computed ahead by
        #: ``prepare``
        self._prepared: tuple | None = None
        #: one vehicle, (3,): the state and the gains are tuples of three floats and the arithmetic runs on them,
        #: the same operations in the same order as on arrays (numpy costs about 0.3 us an operation on (3,))
        self._one = False

    @property
    def integral(self) -> np.ndarray | None:
        """The I state [normalized torque], (3,) or (3, N); None before the first sample."""
        return _as_array(self._integral)

    @property
    def angular_accel(self) -> np.ndarray | None:
        """The last measured dw/dt used by the D term [rad/s^2]; None before the first sample."""
        return _as_array(self._angular_accel)

    @property
    def output(self) -> np.ndarray | None:
        """The last (clipped) normalized torque; None before the first sample."""
        return _as_array(self._output)

    def _start(self, like: np.ndarray) -> None:
        k = _axis(self.k, like)
        self._p, self._i, self._d = k * _axis(self.p, like), k * _axis(self.i, like), k * _axis(self.d, like)
        self._ff = _axis(self.ff, like)
        self._lim = _axis(self.int_limit, like)
        self._neg_lim = -self._lim
        self._integral = np.zeros_like(like, dtype=float)
        self._angular_accel = np.zeros_like(like, dtype=float)
        self._error_max = np.full(like.shape, np.inf)
        self._error_min = np.full(like.shape, -np.inf)
        self._one = like.ndim == 1
        if self._one:
            arrays = (self._p, self._i, self._d, self._ff, self._lim, self._neg_lim)
            self._p, self._i, self._d, self._ff, self._lim, self._neg_lim = (tuple(a.tolist()) for a in arrays)
            self._integral, self._angular_accel = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
            self._error_max, self._error_min = (_INF_F,) * 3, (-_INF_F,) * 3

    def update(self, rate_sp_rad_s: np.ndarray, rate_rad_s: np.ndarray, dt_s: float) -> np.ndarray:
        """One sample: body-rate setpoint and measurement [rad/s], time since the previous sample [s].

        Returns the normalized torque (3,) or (3, N) clipped to [-1, 1]. With ``dt_s <= 0`` (a duplicate sample) the
        integral, the derivative and the stored rate sample are left unchanged; the output is recomputed from them.
        ``torque`` then ``settle``: a caller that waits for its next sample can call the two apart.
        """
        output = self.torque(rate_sp_rad_s, rate_rad_s, dt_s)
        self.settle()
        return output

    def torque(self, rate_sp_rad_s: np.ndarray, rate_rad_s: np.ndarray, dt_s: float) -> np.ndarray:
        """The torque of ``update`` for this sample, leaving the integral and the anti-windup bounds to ``settle``
        (which the next sample runs first if the caller has not). The torque uses the integral from before this
        sample, as PX4 does, so ``settle`` may run later, e.g. while the mock autopilot waits for its client.
        (``np.minimum(np.maximum(...))`` is ``np.clip`` without its overhead on small arrays: this runs every step.)
        """
        if self._pending is not None:
            self.settle()
        prepared, self._prepared = self._prepared, None
        rate_sp = np.asarray(rate_sp_rad_s, dtype=float)
        rate = np.asarray(rate_rad_s, dtype=float)
        if self._integral is None:
            self._start(rate)
        advance = dt_s > 0.0
        if prepared is None or prepared[0] is not rate_rad_s or prepared[1] != dt_s:
            prepared = None
        if self._one:
            return np.array(self._torque_floats(rate_sp.tolist(), rate, dt_s, advance, prepared))
        if prepared is not None:
            self._angular_accel, d_term = prepared[2], prepared[3]
        else:
            self._angular_accel, d_term = self._derivative(rate, dt_s)
        error = rate_sp - rate
        raw = self._p * error + self._integral - d_term + self._ff * rate_sp
        self._output = np.minimum(np.maximum(raw, _MINUS_ONE), _ONE)
        keep = None  #: the rate sample the next D term uses
        if advance or self._rate_prev is None:
            keep = rate.copy() if prepared is None else prepared[4]
        self._pending = (error, raw, keep, dt_s)
        return self._output

    def _torque_floats(self, sp: list, rate: np.ndarray, dt_s: float, advance: bool, prepared: tuple | None) -> tuple:
        """``torque`` of one vehicle on floats: the arithmetic of the array path, axis by axis."""
        w = rate.tolist() if prepared is None else prepared[4]
        if prepared is not None:
            self._angular_accel, d_term = prepared[2], prepared[3]
        else:
            self._angular_accel, d_term = self._derivative_floats(w, dt_s)
        p, ff, i_state = self._p, self._ff, self._integral
        e0, e1, e2 = sp[0] - w[0], sp[1] - w[1], sp[2] - w[2]
        r0 = p[0] * e0 + i_state[0] - d_term[0] + ff[0] * sp[0]
        r1 = p[1] * e1 + i_state[1] - d_term[1] + ff[1] * sp[1]
        r2 = p[2] * e2 + i_state[2] - d_term[2] + ff[2] * sp[2]
        self._output = out = (_clip_unit(r0), _clip_unit(r1), _clip_unit(r2))
        keep = tuple(w) if advance or self._rate_prev is None else None
        self._pending = ((e0, e1, e2), (r0, r1, r2), keep, dt_s)
        return out

    def _derivative(self, rate: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(a, D a) of a sample: a = (w - w_prev) / dt [rad/s^2], the last a when the sample does not advance."""
        accel = self._angular_accel
        if dt_s > 0.0 and self._rate_prev is not None:
            accel = (rate - self._rate_prev) / dt_s
        return accel, self._d * accel

    def _derivative_floats(self, w: list | tuple, dt_s: float) -> tuple[tuple, tuple]:
        """``_derivative`` of one vehicle on floats."""
        accel, prev = self._angular_accel, self._rate_prev
        if dt_s > 0.0 and prev is not None:
            accel = ((w[0] - prev[0]) / dt_s, (w[1] - prev[1]) / dt_s, (w[2] - prev[2]) / dt_s)
        d = self._d
        return accel, (d[0] * accel[0], d[1] * accel[1], d[2] * accel[2])

    def prepare(self, rate_rad_s: np.ndarray, dt_s: float) -> None:
        """``settle``, then the D term of the next sample, whose measurement ``rate_rad_s`` [rad/s] and step
        ``dt_s`` [s] are known before its setpoint (the mock autopilot calls this while it waits for its client):
        ``torque`` on that very array and step uses it. Optional: ``torque`` gives the same without it."""
        self.settle()
        if self._integral is not None:
            rate = np.asarray(rate_rad_s, dtype=float)
            if self._one:
                w = tuple(rate.tolist())
                self._prepared = (rate_rad_s, dt_s, *self._derivative_floats(w, dt_s), w)
            else:
                self._prepared = (rate_rad_s, dt_s, *self._derivative(rate, dt_s), rate.copy())

    def settle(self) -> None:
        """Advance the integral with the last ``torque``'s sample (anti-windup, i_factor, the +-int_limit clip), keep
        its rate sample for the next derivative and its saturation for the next anti-windup; nothing to do twice."""
        pending, self._pending = self._pending, None
        if pending is None:
            return
        if self._one:
            self._settle_floats(*pending)
            return
        error, raw, rate, dt_s = pending
        if dt_s > 0.0:
            e_i = np.maximum(np.minimum(error, self._error_max), self._error_min)  # anti-windup
            i_factor = np.maximum(_ZERO, _ONE - np.square(e_i / _I_FACTOR_RATE))
            candidate = self._integral + i_factor * self._i * e_i * dt_s
            clipped = np.minimum(np.maximum(candidate, self._neg_lim), self._lim)
            self._integral = np.where(np.isfinite(candidate), clipped, self._integral)
        if rate is not None:
            self._rate_prev = rate
        self._error_max = np.where(raw >= _ONE, _ZERO, _INF)
        self._error_min = np.where(raw <= _MINUS_ONE, _ZERO, _MINUS_INF)

    def _settle_floats(self, error: tuple, raw: tuple, rate: tuple | None, dt_s: float) -> None:
        """``settle`` of one vehicle on floats (``_minimum``/``_maximum`` are numpy's, NaN included)."""
        if dt_s > 0.0:
            integral, gain, lim, neg = self._integral, self._i, self._lim, self._neg_lim
            err_max, err_min = self._error_max, self._error_min
            self._integral = (
                _integrate(integral[0], error[0], err_max[0], err_min[0], gain[0], lim[0], neg[0], dt_s),
                _integrate(integral[1], error[1], err_max[1], err_min[1], gain[1], lim[1], neg[1], dt_s),
                _integrate(integral[2], error[2], err_max[2], err_min[2], gain[2], lim[2], neg[2], dt_s),
            )
        if rate is not None:
            self._rate_prev = rate
        r0, r1, r2 = raw
        self._error_max = (0.0 if r0 >= 1.0 else _INF_F, 0.0 if r1 >= 1.0 else _INF_F, 0.0 if r2 >= 1.0 else _INF_F)
        self._error_min = (
            0.0 if r0 <= -1.0 else -_INF_F,
            0.0 if r1 <= -1.0 else -_INF_F,
            0.0 if r2 <= -1.0 else -_INF_F,
        )


_INF_F = math.inf


def _integrate(integral, error, err_max, err_min, gain, lim, neg_lim, dt_s) -> float:
    """One axis of ``settle``'s integral update on floats: the anti-windup bounds, i_factor, the +-limit clip; a
    non-finite candidate leaves the integral as it was (``np.where(np.isfinite(...))``)."""
    e_i = _maximum(_minimum(error, err_max), err_min)
    q = e_i / I_FACTOR_RATE_RAD_S
    candidate = integral + _maximum(0.0, 1.0 - q * q) * gain * e_i * dt_s
    return _minimum(_maximum(candidate, neg_lim), lim) if math.isfinite(candidate) else integral


def _clip_unit(x: float) -> float:
    """``np.minimum(np.maximum(x, -1), 1)`` of a float (NaN stays NaN)."""
    return x if x != x else (1.0 if x > 1.0 else (-1.0 if x < -1.0 else x))


def _maximum(a: float, b: float) -> float:
    """``np.maximum`` of two floats: NaN if either is NaN, else a if a >= b else b."""
    return a if a >= b or a != a else b


def _minimum(a: float, b: float) -> float:
    """``np.minimum`` of two floats: NaN if either is NaN, else a if a <= b else b."""
    return a if a <= b or a != a else b


def _as_array(values: np.ndarray | tuple | None) -> np.ndarray | None:
    """One vehicle's tuple of floats as an array (a new one); an array or None as it is."""
    return np.array(values) if type(values) is tuple else values
