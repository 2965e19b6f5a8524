"""What an autopilot flavour provides the vehicle (``MockVehicle``): its modes, its rules for setpoints and
failsafes, its parameters and the controllers that turn the flown setpoint into a normalized torque command for
the airframe. ``sitl_mock.px4.autopilot.Px4Autopilot`` and ``sitl_mock.ardupilot.autopilot.ArduPilotAutopilot``
implement it; the vehicle calls nothing else of theirs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from funnelpilot.types import VehicleState
from funnelpilot.vehicle.kinematics import euler_to_quaternion
from sitl_mock.params import ParamTable
from sitl_mock.protocol import (
    MASK_ATTITUDE_IGNORE,
    MAV_LANDED_STATE_IN_AIR,
    MAV_VTOL_STATE_UNDEFINED,
)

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
    body_rates_set: bool = True  #: PX4: roll and pitch rates not ignored (the rates are a rate setpoint)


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

    def command(self, vehicle: MockVehicle, command_id: int, params: tuple[float, ...]) -> int | None:
        """A COMMAND_LONG/INT the flavour handles (MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_LAND): its MAV_RESULT, or None
        when it is not one of them."""
        return None

    def arming_refusal(self, vehicle: MockVehicle) -> tuple[int, list[tuple[int, str]]] | None:
        """Why arming is refused now: (the MAV_RESULT, the STATUSTEXTs (severity, text) sent), or None to arm."""
        return None

    def disarm_refusal(self, vehicle: MockVehicle, param2: float) -> tuple[int, list[tuple[int, str]]] | None:
        """Why a disarm command (param2: the force magic) is refused now, as ``arming_refusal``; None to disarm."""
        return None

    def armed_changed(self, vehicle: MockVehicle, armed: bool, in_air: bool) -> None:
        """Called after arming (``in_air``: the plant started its motors in the air) or disarming."""

    def interval_refusal(self, vehicle: MockVehicle, msg_id: int) -> int | None:
        """The MAV_RESULT of a SET_MESSAGE_INTERVAL the flavour refuses for ``msg_id`` (None: not refused here)."""
        return None

    def landed_state(self, vehicle: MockVehicle) -> int:
        """EXTENDED_SYS_STATE.landed_state: by default (the rig) in the air, armed or not: the rig holds the vehicle
        up, and no land detector runs there (a real one says landed whenever disarmed; on the rig that would keep a
        client that checks the landed state from ever engaging there)."""
        return MAV_LANDED_STATE_IN_AIR

    #: EXTENDED_SYS_STATE.vtol_state
    vtol_state: int = MAV_VTOL_STATE_UNDEFINED

    def hud_throttle(self, vehicle: MockVehicle) -> float:
        """VFR_HUD's throttle [0..1]: the thrust flown while armed."""
        return float(vehicle.thrust) if vehicle.armed else 0.0

    def control(self, vehicle: MockVehicle, state: VehicleState, gyro: tuple, dt_s: float) -> tuple:
        """One control tick while armed, on the state just reached and the gyro sample (three floats, rad/s):
        (the four motor commands [0..1] for the next physics step, the rate loop's body-rate setpoint [rad/s]
        (3,), the thrust [-], the attitude flown (w, x, y, z) or None). ``sense`` then ``act``."""
        self.sense(gyro)
        return self.act(vehicle, state, dt_s)

    def sense(self, gyro: tuple) -> None:
        """The first part of a control tick: the gyro sample (three floats, rad/s) through the autopilot's filters
        (``reported_rates``); it does not depend on the setpoint."""
        raise NotImplementedError

    def act(self, vehicle: MockVehicle, state: VehicleState, dt_s: float) -> tuple:
        """The rest of the control tick, after ``sense``: what ``control`` returns."""
        raise NotImplementedError

    def sense_state(self) -> tuple | None:
        """What ``sense`` changes, as a value ``set_sense_state`` puts back (so that a ``sense`` can be computed
        ahead and kept or undone); None when the next ``sense`` would also re-read changed parameters, or when the
        flavour keeps no such value (nothing is computed ahead then)."""
        return None

    def set_sense_state(self, state: tuple) -> None:
        raise NotImplementedError

    def target_report(self, vehicle: MockVehicle) -> tuple[int, list[float], list[float], float]:
        """ATTITUDE_TARGET's (type_mask, q (w, x, y, z), body rates [rad/s], thrust): what the flavour reports it
        flies. By default the rate setpoint and thrust, with the attitude flown (type_mask 0) or the measured one
        (ATTITUDE_IGNORE)."""
        q_sp = vehicle.attitude_sp_q
        rates = [float(x) for x in vehicle.rate_sp_rad_s]
        if q_sp is not None:
            return 0, [float(x) for x in q_sp], rates, float(vehicle.thrust)
        q = euler_to_quaternion(vehicle.measured.euler_rad).tolist()
        return MASK_ATTITUDE_IGNORE, q, rates, float(vehicle.thrust)

    @property
    def hover_thrust(self) -> float:
        """The hover thrust parameter (PX4 MPC_THR_HOVER, ArduPilot MOT_THST_HOVER) [0..1]."""
        raise NotImplementedError

    @property
    def reported_rates(self) -> tuple:
        """The body rates ATTITUDE reports [rad/s]: the autopilot's filtered gyro of the last tick."""
        raise NotImplementedError

    def reset(self, state: VehicleState) -> None:
        """Arming, disarming or a reboot: the controllers start again from ``state``."""
