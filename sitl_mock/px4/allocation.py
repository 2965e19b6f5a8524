"""PX4's control allocation for a multirotor (control_allocator: ``ControlAllocationSequentialDesaturation``,
``mixAirmodeDisabled``, MC_AIRMODE 0): the normalized torque setpoint (roll, pitch, yaw) and the collective thrust
T in [0, 1] to four motor commands in [0, 1], and the torque it could not allocate (the rate loop's anti-windup).

With the frame's normalized mix columns m_r, m_p, m_y (``sitl_mock.airframe.FRAMES``; for the quad X roll
(-1, 1, 1, -1)/sqrt2, pitch (1, -1, 1, -1)/sqrt2, yaw (1, 1, -1, -1)), in this order:

1. u = T + m_r tau_r + m_p tau_p;
2. desaturate along the thrust column (-1, -1, -1, -1), lowering only (thrust is never raised to unsaturate);
3. desaturate along m_r, then along m_p (roll and pitch scaled back);
4. add m_y tau_y and desaturate along m_y with the upper limit raised by 15 % (MINIMUM_YAW_MARGIN), then along the
   thrust column, lowering only: **yaw gets what roll and pitch left**;
5. clip to [0, 1]. (The PWM SIH reads, 1000 + 1000 u in integer microseconds, quantizes u to 0.001:
   ``quantized``; the unallocated torque is taken before that, as PX4 does.)

Desaturating along v: with g(v, u) = (the most negative of 0 and the k = (limit - u_i)/v_i of the saturated motors
with |v_i| >= 0.2) + (the most positive of 0 and those k), u += g v, then u += g(v, u)/2 v.
"""

from __future__ import annotations

#: The collective's column (thrust_z of the normalized mix: a positive gain lowers every motor).
THRUST = (-1.0, -1.0, -1.0, -1.0)
#: Share of the range by which the upper limit is raised while yaw is desaturated (MINIMUM_YAW_MARGIN).
YAW_MARGIN = 0.15
#: Entries of a desaturation vector smaller than this are not used to unsaturate.
MIN_LEVER = 0.2


def _gain(v: tuple, u: list, high: float) -> float:
    k_min = k_max = 0.0
    for vi, ui in zip(v, u):
        if abs(vi) < MIN_LEVER:
            continue
        if ui < 0.0:
            k = -ui / vi
        elif ui > high:
            k = (high - ui) / vi
        else:
            continue
        if k < k_min:
            k_min = k
        if k > k_max:
            k_max = k
    return k_min + k_max


def _desaturate(u: list, v: tuple, lower_only: bool = False, high: float = 1.0) -> None:
    g = _gain(v, u, high)
    if lower_only and g < 0.0:
        return
    for i in range(4):
        u[i] += g * v[i]
    g = 0.5 * _gain(v, u, high)
    for i in range(4):
        u[i] += g * v[i]


def allocate(columns: tuple, torque: tuple, thrust: float) -> list[float]:
    """The motor commands [0..1] (four floats) for the normalized ``torque`` (three floats) and the collective
    ``thrust``."""
    m_r, m_p, m_y = columns
    tr, tp, ty = torque
    u = [thrust + m_r[0] * tr + m_p[0] * tp, thrust + m_r[1] * tr + m_p[1] * tp]
    u += [thrust + m_r[2] * tr + m_p[2] * tp, thrust + m_r[3] * tr + m_p[3] * tp]
    # a desaturation whose motors are all within their limits moves nothing (its gains are 0): skipped
    if not (min(u) >= 0.0 and max(u) <= 1.0):
        _desaturate(u, THRUST, lower_only=True)
        _desaturate(u, m_r)
        _desaturate(u, m_p)
    u = [u[0] + m_y[0] * ty, u[1] + m_y[1] * ty, u[2] + m_y[2] * ty, u[3] + m_y[3] * ty]
    low, high = min(u), max(u)
    if low < 0.0 or high > 1.0 + YAW_MARGIN:
        _desaturate(u, m_y, high=1.0 + YAW_MARGIN)
        low, high = min(u), max(u)
    if high > 1.0:
        _desaturate(u, THRUST, lower_only=True)
        low, high = min(u), max(u)
    if low >= 0.0 and high <= 1.0:
        return u
    return [min(max(x, 0.0), 1.0) for x in u]


def quantized(motors: list) -> tuple[float, float, float, float]:
    """The motor commands as the simulator reads them from the PWM: multiples of 0.001."""
    u0, u1, u2, u3 = motors
    return (
        round(1000.0 * u0) * 0.001,
        round(1000.0 * u1) * 0.001,
        round(1000.0 * u2) * 0.001,
        round(1000.0 * u3) * 0.001,
    )


def allocated(columns: tuple, motors: list) -> tuple[float, float, float]:
    """The normalized torque four motor commands give: (m_a . u)/(m_a . m_a) per axis (``getAllocatedControl``)."""
    u0, u1, u2, u3 = motors
    r, p, y = columns
    return (
        (r[0] * u0 + r[1] * u1 + r[2] * u2 + r[3] * u3) / (r[0] * r[0] + r[1] * r[1] + r[2] * r[2] + r[3] * r[3]),
        (p[0] * u0 + p[1] * u1 + p[2] * u2 + p[3] * u3) / (p[0] * p[0] + p[1] * p[1] + p[2] * p[2] + p[3] * p[3]),
        (y[0] * u0 + y[1] * u1 + y[2] * u2 + y[3] * u3) / (y[0] * y[0] + y[1] * y[1] + y[2] * y[2] + y[3] * y[3]),
    )
