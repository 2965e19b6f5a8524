"""ArduCopter 4.5's land detector (ArduCopter/land_detector.cpp ``update_land_detector``, ``set_land_complete``,
``update_throttle_mix``), pure.

- Disarmed: land_complete.
- land_complete and armed: cleared when the throttle out exceeds the non-take-off throttle (MOT_THST_HOVER / 2,
  ``get_non_takeoff_throttle``) with the motors at THROTTLE_UNLIMITED and the mode not taking off. ArduPilot calls
  that "a bug or missing take-off detection" and raises INTERNAL_ERROR flow_of_control (0x100000): GUIDED_NOGPS's
  thrust path takes off this way (the shared SITL ground flight showed "Internal Errors 0x100000"). Take-offs the
  modes detect themselves clear it through ``clear`` (``set_land_complete(false)``).
- In the air: landed once, for LAND_DETECTOR_TRIGGER_SEC (1 s) of loops in a row, the motors sit at their lower
  throttle limit (``limit.throttle_lower``), the throttle-attitude mix is at its minimum
  (``is_throttle_mix_min``: below 1.25 ATC_THR_MIX_MIN), the earth-frame acceleration (gravity removed, low-passed
  at 1 Hz) is at most LAND_DETECTOR_ACCEL_MAX (1 m/s^2) and |vz| < 1 m/s; land_complete_maybe after
  LAND_DETECTOR_MAYBE_TRIGGER_SEC (0.2 s) of it.

The throttle mix (``update_throttle_mix``, ``AC_AttitudeControl_Multi::update_throttle_rpy_mix``): disarmed or
landed, or a manual-throttle mode at zero stick: the minimum; an autopilot-throttle mode keeps the maximum while a
large angle is asked (> 15 deg, not landing), the angle error exceeds 30 deg, the filtered acceleration exceeds
3 m/s^2 or no descent is demanded (the position controller's desired vz >= 0), else the minimum. The mix rises at
2/s and falls at 0.5/s, at once to the mix the mixer uses when that is lower (below hover: (out - in) / (hover -
in), so 0 while the throttle out is the throttle asked for).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from sitl_mock.filters import lowpass_alpha

LAND_DETECTOR_TRIGGER_S = 1.0  #: LAND_DETECTOR_TRIGGER_SEC
LAND_DETECTOR_MAYBE_TRIGGER_S = 0.2  #: LAND_DETECTOR_MAYBE_TRIGGER_SEC
LAND_DETECTOR_ACCEL_LPF_HZ = 1.0  #: LAND_DETECTOR_ACCEL_LPF_CUTOFF
LAND_DETECTOR_ACCEL_MAX = 1.0  #: [m/s^2]
LAND_CHECK_ANGLE_ERROR_RAD = math.radians(30.0)  #: LAND_CHECK_ANGLE_ERROR_DEG
LAND_CHECK_LARGE_ANGLE_RAD = math.radians(15.0)  #: LAND_CHECK_LARGE_ANGLE_CD
LAND_CHECK_ACCEL_MOVING = 3.0  #: [m/s^2]
THR_MIX_MIN = 0.1  #: ATC_THR_MIX_MIN
THR_MIX_MAX = 0.5  #: ATC_THR_MIX_MAX
FLOW_OF_CONTROL = 0x100000  #: AP_InternalError::error_t::flow_of_control


class LandInputs(NamedTuple):
    """One loop's inputs (SI)."""

    armed: bool
    throttle_in: float  #: motors->get_throttle(), the throttle asked for [0..1]
    throttle_out: float  #: motors->get_throttle_out(), the mixer's collective [0..1]
    throttle_hover: float  #: MOT_THST_HOVER
    spool_unlimited: bool  #: spool state THROTTLE_UNLIMITED
    taking_off: bool  #: flightmode->is_taking_off()
    throttle_lower: bool  #: motors->limit.throttle_lower
    accel_ef_m_s2: tuple[float, float, float]  #: earth-frame acceleration, gravity removed [m/s^2]
    vz_up_m_s: float  #: inertial nav climb rate [m/s]
    manual_throttle: bool  #: the mode has manual throttle
    throttle_zero: bool  #: the pilot's throttle stick at zero
    large_angle_request: bool  #: attitude target tilt above 15 deg
    angle_error_rad: float  #: attitude error angle [rad]
    descent_demanded: bool  #: the position controller's desired vz < 0
    landing: bool  #: flightmode->is_landing()


class LandState(NamedTuple):
    land_complete: bool
    land_complete_maybe: bool
    internal_error: int  #: an INTERNAL_ERROR raised this loop (0: none)


class LandDetector:
    """ArduCopter's detector and throttle mix, stepped once per control loop of ``dt_s`` [s]."""

    def __init__(self, dt_s: float) -> None:
        self.dt_s = float(dt_s)
        self.land_complete = True
        self.land_complete_maybe = True
        self.count_s = 0.0  #: land_detector_count, in seconds
        self.accel_f = (0.0, 0.0, 0.0)  #: land_accel_ef_filter
        self.mix = THR_MIX_MIN  #: _throttle_rpy_mix
        self.mix_desired = THR_MIX_MIN
        self._alpha = lowpass_alpha(self.dt_s, LAND_DETECTOR_ACCEL_LPF_HZ)

    def clear(self) -> None:
        """``set_land_complete(false)``: a mode detected its take-off."""
        self.set_land_complete(False)

    def set_land_complete(self, value: bool) -> None:
        if value != self.land_complete:
            self.count_s = 0.0
        self.land_complete = value

    @property
    def throttle_mix_min(self) -> bool:
        """``is_throttle_mix_min``."""
        return self.mix < 1.25 * THR_MIX_MIN

    def _update_mix(self, i: LandInputs, accel_norm: float) -> None:
        if not i.armed or self.land_complete or (i.manual_throttle and i.throttle_zero):
            desired = THR_MIX_MIN
        elif i.manual_throttle:
            desired = 0.1  # ATC_THR_MIX_MAN
        else:
            busy = (i.large_angle_request and not i.landing) or i.angle_error_rad > LAND_CHECK_ANGLE_ERROR_RAD
            busy = busy or accel_norm > LAND_CHECK_ACCEL_MOVING or not i.descent_demanded
            desired = THR_MIX_MAX if busy else THR_MIX_MIN
        self.mix_desired = desired
        if self.mix < desired:
            self.mix += min(2.0 * self.dt_s, desired - self.mix)
        elif self.mix > desired:
            self.mix -= min(0.5 * self.dt_s, self.mix - desired)
            # a mix higher than the one in use is dropped at once
            out = max(i.throttle_out, i.throttle_in)
            if out < i.throttle_hover:
                used = (out - i.throttle_in) / (i.throttle_hover - i.throttle_in)
            else:
                used = out / max(i.throttle_hover, 1e-6)
            self.mix = min(self.mix, max(used, desired))
        self.mix = min(max(self.mix, 0.1), 5.0)  # AC_ATTITUDE_CONTROL_MAX

    def update(self, i: LandInputs) -> LandState:
        """One loop: ``update_land_and_crash_detectors`` then the throttle mix of the next loop."""
        a = self._alpha
        f = self.accel_f
        self.accel_f = tuple(f[k] + a * (i.accel_ef_m_s2[k] - f[k]) for k in range(3))
        accel_norm = math.sqrt(sum(x * x for x in self.accel_f))
        error = 0
        if not i.armed:
            self.set_land_complete(True)
        elif self.land_complete:
            if not i.taking_off and i.throttle_out > max(0.0, i.throttle_hover / 2.0) and i.spool_unlimited:
                error = FLOW_OF_CONTROL
                self.set_land_complete(False)
        else:
            stationary = accel_norm <= LAND_DETECTOR_ACCEL_MAX
            slow = abs(i.vz_up_m_s) < 1.0
            if i.throttle_lower and self.throttle_mix_min and stationary and slow:
                if self.count_s < LAND_DETECTOR_TRIGGER_S - 1e-9:
                    self.count_s += self.dt_s
                else:
                    self.set_land_complete(True)
            else:
                self.count_s = 0.0
        self.land_complete_maybe = self.land_complete or self.count_s >= LAND_DETECTOR_MAYBE_TRIGGER_S - 1e-9
        self._update_mix(i, accel_norm)
        return LandState(self.land_complete, self.land_complete_maybe, error)
