"""ArduCopter's motor mixer for a quad (AP_MotorsMatrix ``output_armed_stabilizing``) and its throttle path
(AC_AttitudeControl_Multi ``set_throttle_out`` with the angle boost), on floats.

Inputs: the rate PIDs' roll, pitch and yaw outputs (FF included), the throttle T in [0, 1] and the average-throttle
ceiling A = max(T, (1 - mix) T + mix MOT_THST_HOVER) (mix = ATC_THR_MIX_MAX 0.5 in flight: ``update_throttle_mix``),
with R, P, Y the frame's mix factors (``sitl_mock.airframe.FRAMES``, at most 0.5):

1. b = min(0.5, A clipped to [T, 1]); s_i = r R_i + p P_i;
2. the yaw each motor can take: (1 - (b + s_i))/|Y_i| where yaw raises it, (b + s_i)/|Y_i| where it lowers it;
   y is clipped to the least of them and 1, but never below MOT_YAW_HEADROOM/1000 (limit.yaw when clipped);
3. s_i += y Y_i; with lo = min(1, min s_i) and hi = max(-1, max s_i), the scale sigma = 1/(hi - lo) if that is
   above 1, and at most -A/lo if A + lo < 0 (then limit on roll, pitch and yaw);
4. the collective b' = -sigma lo, raised towards T by what is left (never below b'), and each motor
   t_i = b' + adjust + sigma s_i.

The battery and air-density compensation (a gain of about 1.15 in SITL) is not simulated: it is part of what
``mock.torque_per_unit_nm`` stands for.
"""

from __future__ import annotations

#: ATC_THR_MIX_MAX default: the attitude's share of the throttle in flight.
THR_MIX_MAX = 0.5


def boosted_throttle(throttle: float, q: tuple, boost: bool) -> float:
    """``get_throttle_boosted``: throttle / cos(tilt), with cos(tilt) = cos(roll) cos(pitch) = R33 of the attitude q
    (w, x, y, z) floored at 0.1, faded to 0 beyond about 84 deg of tilt (10 cos(tilt) below 1); ``throttle`` itself
    without ATC_ANGLE_BOOST."""
    if not boost:
        return throttle
    c = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])
    return throttle * min(max(10.0 * c, 0.0), 1.0) / min(max(c, 0.1), 1.0)


def mix(columns: tuple, rpy: tuple, throttle: float, hover: float, yaw_headroom: float) -> tuple[tuple, tuple]:
    """(the four motor thrust demands [0..1], the limit flags (roll, pitch, yaw)) of ``output_armed_stabilizing``
    for the PID outputs ``rpy``, the boosted ``throttle`` and MOT_THST_HOVER ``hover``."""
    rf, pf, yf = columns
    r, p, y = rpy
    t = min(max(throttle, 0.0), 1.0)
    avg_max = max(t, t * (1.0 - THR_MIX_MAX) + min(max(hover, 0.125), 0.6875) * THR_MIX_MAX)
    avg_max = min(max(avg_max, t), 1.0)
    b = min(0.5, avg_max)
    s = [r * rf[0] + p * pf[0], r * rf[1] + p * pf[1], r * rf[2] + p * pf[2], r * rf[3] + p * pf[3]]
    allowed = 1.0
    for i in range(4):
        if yf[i] == 0.0:
            continue
        room = 1.0 - (b + s[i]) if y * yf[i] > 0.0 else b + s[i]
        allowed = min(allowed, abs(max(room, 0.0) / yf[i]))
    allowed = max(allowed, yaw_headroom * 0.001)
    limit_yaw = abs(y) > allowed
    if limit_yaw:
        y = min(max(y, -allowed), allowed)
    s0, s1, s2, s3 = s[0] + y * yf[0], s[1] + y * yf[1], s[2] + y * yf[2], s[3] + y * yf[3]
    lo, hi = min(1.0, s0, s1, s2, s3), max(-1.0, s0, s1, s2, s3)
    scale = 1.0 / (hi - lo) if hi - lo > 1.0 else 1.0
    if avg_max + lo < 0.0:
        scale = min(scale, -avg_max / lo)
    hi, lo = hi * scale, lo * scale
    best = -lo
    adjust = t - best
    limited = scale < 1.0
    if limited or adjust < 0.0:
        adjust = 0.0
    elif adjust > 1.0 - (best + hi):
        adjust = 1.0 - (best + hi)
    base = best + adjust
    motors = (base + scale * s0, base + scale * s1, base + scale * s2, base + scale * s3)
    return motors, (limited, limited, limited or limit_yaw)
