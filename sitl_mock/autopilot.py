"""What an autopilot flavour provides the vehicle (``MockVehicle``): its modes, its rules for setpoints and
failsafes, its parameters and the controllers that turn the flown setpoint into a normalized torque command for
the airframe. ``sitl_mock.px4.autopilot.Px4Autopilot`` and ``sitl_mock.ardupilot.autopilot.ArduPilotAutopilot``
implement it; the vehicle calls nothing else of theirs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from funnelpilot.types import VehicleState
from sitl_mock.params import ParamTable

if TYPE_CHECKING:
    from sitl_mock.vehicle import MockVehicle


class Target(NamedTuple):
    """An accepted SET_ATTITUDE_TARGET: body rates [rad/s], thrust [-1..1], attitude (w, x, y, z) or None.

    (A NamedTuple rather than a frozen dataclass: one is built per setpoint, at a fifth of the cost.)"""

    body_rates_rad_s: np.ndarray
    thrust: float
    attitude_q: np.ndarray | None
    t_s: float  #: sim time it arrived [s]
    climb_rate_m_s: float | None = None  #: ArduPilot, thrust read as a climb rate


class Autopilot:
    """The interface of a flavour. Subclasses set the class attributes and implement the methods."""

    flavor: str
    boot_mode: int  #: custom_mode at boot
    force_arm_magic: int  #: COMPONENT_ARM_DISARM param2 that forces arming
    default_intervals_s: dict[int, float]  #: streams at boot: message id -> interval [s]
    params: ParamTable

    def mode_name(self, custom_mode: int) -> str:
        raise NotImplementedError

    def mode_flags(self, custom_mode: int) -> int:
        """HEARTBEAT.base_mode's class flags of a mode."""
        raise NotImplementedError

    def in_offboard(self, custom_mode: int) -> bool:
        """True in the mode that flies SET_ATTITUDE_TARGET."""
        raise NotImplementedError

    def set_mode_command(self, vehicle: MockVehicle, base_mode: int, main: int, sub: int) -> int:
        """MAV_CMD_DO_SET_MODE (param1 base mode, param2, param3 as integers); the MAV_RESULT."""
        raise NotImplementedError

    def set_custom_mode(self, vehicle: MockVehicle, custom_mode: int) -> int:
        """SET_MODE's custom_mode; the MAV_RESULT."""
        raise NotImplementedError

    def mode_changed(self, vehicle: MockVehicle, old: int, new: int) -> None:
        """Called after the vehicle entered ``new`` from ``old``."""

    def setpoint(
        self,
        vehicle: MockVehicle,
        type_mask: int,
        attitude: np.ndarray | None,
        rates: np.ndarray,
        ignored: tuple[bool, bool, bool],
        thrust: float,
    ) -> Target | None:
        """A well-formed SET_ATTITUDE_TARGET (finite, unit quaternion or None): the Target to store, or None when
        the flavour drops it."""
        raise NotImplementedError

    def failsafes(self, vehicle: MockVehicle) -> None:
        """Run before each step: the flavour's timeouts (may switch mode or change what is flown)."""

    def control(self, vehicle: MockVehicle, state: VehicleState, dt_s: float) -> tuple:
        """One control step while armed: (normalized torque command (3,) for the airframe, the body-rate setpoint
        of the rate loop [rad/s] (3,), thrust [-], the attitude flown (w, x, y, z) or None)."""
        raise NotImplementedError

    def prepare(self, state: VehicleState, dt_s: float) -> None:
        """Work of the next ``control`` that needs no setpoint (optional)."""

    def reset(self, state: VehicleState) -> None:
        """Arming, disarming or a reboot: the controllers start again from ``state``."""
