"""PX4's multicopter land detector (land_detector/MulticopterLandDetector.cpp, LandDetector.cpp), pure.

Three states, each behind a hysteresis that needs its condition held for LNDMC_TRIG_TIME / 3 before it turns true
and drops at once when the condition fails (``systemlib::Hysteresis``, ``_set_hysteresis_factor``; three times
as long while a range sensor is observable but has no valid reading, which the mock's simulated range sensor
never lacks below SIH_DISTSNSR_MAX):

1. **ground contact** (``_get_ground_contact_state``): low thrust (at most MPC_THR_MIN + 0.3 (MPC_THR_HOVER -
   MPC_THR_MIN)), no vertical movement (|vz| < LNDMC_Z_VEL_MAX, 2.5 times that once landed), no horizontal
   movement (|v_xy| <= LNDMC_XY_VEL_MAX), closer than 1 m to the ground where a range sensor gives the distance;
   in a climb-rate-controlled mode also a commanded descent (the trajectory's vz >= 1.1 LNDMC_Z_VEL_MAX) unless
   already maybe landed or landed; always true disarmed;
2. **maybe landed** (``_get_maybe_landed_state``): thrust at its minimum (climb-rate modes: MPC_THR_MIN + 0.1
   (MPC_THR_HOVER - MPC_THR_MIN); others, OFFBOARD attitude and rates among them: MPC_MANTHR_MIN + 0.01), not in
   free fall, not rotating (|omega_xy| <= LNDMC_ROT_MAX, 2.5 times that once landed), and ground contact (with a
   vertical velocity estimate; without one, the thrust minimum held for 8 s);
3. **landed** (``_get_landed_state``): maybe landed, held another LNDMC_TRIG_TIME / 3.

Free fall (``_get_freefall_state``): the specific force under 2 m/s^2 for 300 ms. The hover-thrust estimator
(MPC_USE_HTE) is not simulated: the thresholds use MPC_THR_HOVER (PX4 widens the low-thrust bound to 0.6 of the
range while that estimate is valid).
"""

from __future__ import annotations

import math
from typing import NamedTuple

#: FREEFALL_TRIGGER_TIME_US [s]
FREEFALL_TRIGGER_S = 0.3
#: DIST_FROM_GROUND_THRESHOLD [m]
DIST_FROM_GROUND_M = 1.0
#: the low-thrust hysteresis without a vertical estimate (``_minimum_thrust_8s_hysteresis``) [s]
MINIMUM_THRUST_8S = 8.0
#: ground contact and rotation thresholds are widened by this once landed
LANDED_WIDENING = 2.5


class Hysteresis:
    """``systemlib::Hysteresis`` with a delay from false to true only (true to false is immediate)."""

    __slots__ = ("state", "requested", "since_s", "delay_s")

    def __init__(self, initial: bool, delay_s: float = 0.0) -> None:
        self.state = initial
        self.requested = initial
        self.since_s = 0.0
        self.delay_s = delay_s

    def update(self, new_state: bool, t_s: float) -> bool:
        """``set_state_and_update``: the state at sim time ``t_s`` [s]."""
        if new_state != self.state:
            if new_state != self.requested:
                self.requested = new_state
                self.since_s = t_s
        else:
            self.requested = self.state
        if self.requested != self.state and (self.state or t_s >= self.since_s + self.delay_s - 1e-9):
            self.state = self.requested
        return self.state


class LandDetectorInputs(NamedTuple):
    """What the detector reads each cycle (SI): the thrust setpoint is the collective [0..1]."""

    armed: bool
    thrust: float  #: -vehicle_thrust_setpoint.z, the collective [0..1]
    velocity_ned_m_s: tuple[float, float, float]
    body_rates_rad_s: tuple[float, float, float]  #: vehicle_angular_velocity
    specific_force_m_s2: float  #: |vehicle_acceleration| (9.81 at rest) [m/s^2]
    dist_bottom_m: float | None  #: the range sensor's distance to the ground, None without a valid reading
    climb_rate_control: bool  #: vehicle_control_mode.flag_control_climb_rate_enabled
    trajectory_vz_m_s: float  #: trajectory_setpoint.velocity[2] (NaN when none) [m/s, down positive]
    velocity_valid: bool = True  #: a vertical velocity estimate (v_z_valid)
    hover_estimate: float | None = None  #: the hover-thrust estimate while valid (MPC_USE_HTE), else None


class LandDetected(NamedTuple):
    """vehicle_land_detected: the three states and free fall."""

    landed: bool
    maybe_landed: bool
    ground_contact: bool
    freefall: bool
    in_descend: bool


class LandDetectorParams(NamedTuple):
    """LNDMC_* and the MPC_* thresholds it reads (land_detector_params_mc.c, mc_pos_control params)."""

    trig_time_s: float = 1.0  #: LNDMC_TRIG_TIME
    z_vel_max_m_s: float = 0.25  #: LNDMC_Z_VEL_MAX
    xy_vel_max_m_s: float = 1.5  #: LNDMC_XY_VEL_MAX
    rot_max_rad_s: float = math.radians(20.0)  #: LNDMC_ROT_MAX
    thr_min: float = 0.12  #: MPC_THR_MIN
    thr_hover: float = 0.5  #: MPC_THR_HOVER
    manual_thr_min: float = 0.08  #: MPC_MANTHR_MIN
    land_speed_m_s: float = 0.7  #: MPC_LAND_SPEED
    land_crawl_m_s: float = 0.3  #: MPC_LAND_CRWL


class MulticopterLandDetector:
    """The detector's state; ``update`` once per cycle with the sim time [s]. Starts landed (disarmed)."""

    def __init__(self, params: LandDetectorParams | None = None) -> None:
        self.params = params or LandDetectorParams()
        self.freefall = Hysteresis(False, FREEFALL_TRIGGER_S)
        self.ground_contact = Hysteresis(True)
        self.maybe_landed = Hysteresis(True)
        self.landed = Hysteresis(True)
        self.minimum_thrust_8s = Hysteresis(False, MINIMUM_THRUST_8S)
        self.in_descend = False
        self.hover = self.params.thr_hover  #: the hover throttle the thresholds use (the estimate once valid)
        self.hte_valid = False
        self._set_times()

    def _set_times(self) -> None:
        third = self.params.trig_time_s / 3.0
        self.ground_contact.delay_s = self.maybe_landed.delay_s = self.landed.delay_s = third

    def set_params(self, params: LandDetectorParams) -> None:
        """New parameters (``_update_params``): LNDMC_Z_VEL_MAX is capped at min(MPC_LAND_CRWL, MPC_LAND_SPEED) /
        1.2, as PX4 corrects it."""
        cap = min(params.land_crawl_m_s, params.land_speed_m_s) / 1.2
        if params.z_vel_max_m_s > cap:
            params = params._replace(z_vel_max_m_s=cap)
        self.params = params
        self.hover = params.thr_hover if not self.hte_valid else self.hover
        self._set_times()

    def _ground_contact_now(self, i: LandDetectorInputs) -> bool:
        p = self.params
        if not i.armed:
            return True
        vz_max = p.z_vel_max_m_s * (LANDED_WIDENING if self.landed.state else 1.0)
        vertical_movement = not (i.velocity_valid and abs(i.velocity_ned_m_s[2]) < vz_max)
        horizontal_movement = i.velocity_valid and math.hypot(*i.velocity_ned_m_s[:2]) > p.xy_vel_max_m_s
        valid = i.hover_estimate is not None
        if valid:
            self.hover = i.hover_estimate
        if not self.in_descend or valid:  # a valid estimate is kept through a descent
            self.hte_valid = valid
        low = 0.6 if self.hte_valid else 0.3
        low_throttle = i.thrust <= p.thr_min + (self.hover - p.thr_min) * low
        contact = low_throttle
        if i.climb_rate_control:
            vz = i.trajectory_vz_m_s
            self.in_descend = math.isfinite(vz) and vz >= 1.1 * p.z_vel_max_m_s
            if not self.maybe_landed.state and not self.landed.state:
                contact = contact and self.in_descend
        else:
            self.in_descend = False
        close = i.dist_bottom_m is None or i.dist_bottom_m < DIST_FROM_GROUND_M
        return close and contact and not horizontal_movement and not vertical_movement

    def _maybe_landed_now(self, i: LandDetectorInputs, t_s: float) -> bool:
        p = self.params
        # climb-rate modes: 10 % of the range from MPC_THR_MIN to the hover thrust; others: MPC_MANTHR_MIN + 0.01
        climbing = i.climb_rate_control
        minimum = p.thr_min + (self.hover - p.thr_min) * 0.1 if climbing else p.manual_thr_min + 0.01
        minimum_now = i.thrust <= minimum
        self.minimum_thrust_8s.update(minimum_now, t_s)
        if not i.armed:
            return True
        rot_max = p.rot_max_rad_s * (LANDED_WIDENING if self.landed.state else 1.0)
        rotating = math.hypot(i.body_rates_rad_s[0], i.body_rates_rad_s[1]) > rot_max
        contact = self.ground_contact.state if i.velocity_valid else self.minimum_thrust_8s.state
        return minimum_now and not self.freefall.state and not rotating and contact

    def update(self, t_s: float, inputs: LandDetectorInputs) -> LandDetected:
        """One cycle (``LandDetector::Run``) at sim time ``t_s`` [s]."""
        self.freefall.update(inputs.specific_force_m_s2 < 2.0, t_s)
        self.ground_contact.update(self._ground_contact_now(inputs), t_s)
        self.maybe_landed.update(self._maybe_landed_now(inputs, t_s), t_s)
        self.landed.update(not inputs.armed or self.maybe_landed.state, t_s)
        return self.state

    @property
    def state(self) -> LandDetected:
        return LandDetected(
            self.landed.state, self.maybe_landed.state, self.ground_contact.state, self.freefall.state, self.in_descend
        )
