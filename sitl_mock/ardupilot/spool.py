"""ArduCopter's motor spool logic (AP_MotorsMulticopter ``output_logic``, AP_MotorsMatrix ``output_to_motors``) and
Copter's arming delay (motors.cpp ``motors_output``: ARMING_DELAY_SEC, the motor interlock), pure.

After arming the motors stay SHUT_DOWN for ARMING_DELAY_SEC (2 s); then, as the mode asks:

- GROUND_IDLE: the spin-up ratio moves towards MOT_SPIN_ARM / MOT_SPIN_MIN at 1/MOT_SPOOL_TIME; every motor turns at
  ratio * MOT_SPIN_MIN of its range (MOT_SPIN_ARM at the end); all limit flags set (the rate PIDs' integrators and
  the z controller hold);
- THROTTLE_UNLIMITED asked from GROUND_IDLE: the ratio climbs to 1 (MOT_SPOOL_TIME from 0), then SPOOLING_UP: the
  throttle ceiling rises from 0 at 1/MOT_SPOOL_TIME until it reaches the throttle asked for, then
  THROTTLE_UNLIMITED (ceiling 1);
- back down: SPOOLING_DOWN lowers the ceiling at 1/MOT_SPOOL_TIME to 0, then GROUND_IDLE.

The motor output at ground idle, as a thrust fraction for the airframe, is what ArduPilot's SITL motor makes of
that actuator value, (1 - e) a + e a^2 with e = MOT_THST_EXPO (SIM_Motor ``calc_thrust``): 4 % at MOT_SPIN_ARM 0.1.
"""

from __future__ import annotations

from typing import NamedTuple

SHUT_DOWN, GROUND_IDLE, SPOOLING_UP, THROTTLE_UNLIMITED, SPOOLING_DOWN = 0, 1, 2, 3, 4
SPOOL_NAMES = ("SHUT_DOWN", "GROUND_IDLE", "SPOOLING_UP", "THROTTLE_UNLIMITED", "SPOOLING_DOWN")
ARMING_DELAY_S = 2.0  #: ARMING_DELAY_SEC
MINIMUM_SPOOL_TIME_S = 0.05


class SpoolParams(NamedTuple):
    spool_time_s: float = 0.5  #: MOT_SPOOL_TIME
    spin_arm: float = 0.1  #: MOT_SPIN_ARM
    spin_min: float = 0.15  #: MOT_SPIN_MIN
    thrust_expo: float = 0.65  #: MOT_THST_EXPO


class Spool:
    """The spool state machine; ``update`` once per control loop."""

    def __init__(self, params: SpoolParams | None = None) -> None:
        self.params = params or SpoolParams()
        self.state = SHUT_DOWN
        self.desired = SHUT_DOWN
        self.spin_up_ratio = 0.0
        self.throttle_thrust_max = 0.0
        self.arm_t_s: float | None = None  #: sim time of arming (None: disarmed)

    def arm(self, t_s: float, in_air: bool = False) -> None:
        """Arming at ``t_s`` [s]; ``in_air``: the mock's arming in the air (no delay, THROTTLE_UNLIMITED at once)."""
        self.arm_t_s = t_s
        if in_air:
            self.arm_t_s = t_s - ARMING_DELAY_S
            self.state = self.desired = THROTTLE_UNLIMITED
            self.spin_up_ratio = self.throttle_thrust_max = 1.0

    def disarm(self) -> None:
        self.arm_t_s = None
        self.state = self.desired = SHUT_DOWN
        self.spin_up_ratio = self.throttle_thrust_max = 0.0

    def interlock(self, t_s: float) -> bool:
        """Armed and past the arming delay."""
        return self.arm_t_s is not None and t_s - self.arm_t_s > ARMING_DELAY_S - 1e-9

    @property
    def limited(self) -> bool:
        """All limit flags set (SHUT_DOWN, GROUND_IDLE)."""
        return self.state in (SHUT_DOWN, GROUND_IDLE)

    def update(self, t_s: float, dt_s: float, throttle: float) -> int:
        """One loop at ``t_s`` with the throttle asked for [0..1]; the state reached."""
        p = self.params
        up_time = max(p.spool_time_s, MINIMUM_SPOOL_TIME_S)
        step = dt_s / up_time
        if not self.interlock(t_s):
            self.desired = self.state = SHUT_DOWN
        s = self.state
        if s == SHUT_DOWN:
            self.spin_up_ratio = self.throttle_thrust_max = 0.0
            if self.desired != SHUT_DOWN:
                self.state = GROUND_IDLE
        elif s == GROUND_IDLE:
            self.throttle_thrust_max = 0.0
            if self.desired == SHUT_DOWN:
                self.spin_up_ratio -= step
                if self.spin_up_ratio <= 0.0:
                    self.spin_up_ratio, self.state = 0.0, SHUT_DOWN
            elif self.desired == THROTTLE_UNLIMITED:
                self.spin_up_ratio += step
                if self.spin_up_ratio >= 1.0:
                    self.spin_up_ratio, self.state = 1.0, SPOOLING_UP
            else:
                target = p.spin_arm / p.spin_min if p.spin_min > 0.0 else 0.0
                self.spin_up_ratio += min(max(target - self.spin_up_ratio, -step), step)
        elif s == SPOOLING_UP:
            if self.desired != THROTTLE_UNLIMITED:
                self.state = SPOOLING_DOWN
            else:
                self.spin_up_ratio = 1.0
                self.throttle_thrust_max += step
                if self.throttle_thrust_max >= min(throttle, 1.0):
                    self.throttle_thrust_max, self.state = 1.0, THROTTLE_UNLIMITED
        elif s == THROTTLE_UNLIMITED:
            if self.desired != THROTTLE_UNLIMITED:
                self.state = SPOOLING_DOWN
            else:
                self.spin_up_ratio = self.throttle_thrust_max = 1.0
        elif s == SPOOLING_DOWN:
            if self.desired == THROTTLE_UNLIMITED:
                self.state = SPOOLING_UP
            else:
                self.spin_up_ratio = 1.0
                self.throttle_thrust_max = max(0.0, self.throttle_thrust_max - step)
                if self.throttle_thrust_max == 0.0:
                    self.state = GROUND_IDLE
        return self.state

    def idle_thrust(self) -> float:
        """Each motor's thrust fraction in SHUT_DOWN (0) and GROUND_IDLE (the SITL motor's at the spin-up ratio)."""
        if self.state != GROUND_IDLE:
            return 0.0
        a = min(max(self.spin_up_ratio, 0.0), 1.0) * self.params.spin_min
        e = self.params.thrust_expo
        return (1.0 - e) * a + e * a * a
