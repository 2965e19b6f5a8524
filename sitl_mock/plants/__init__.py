"""The plants the mock's autopilots fly (``mock.plant``), and the contract every plant keeps.

- ``rigid-body`` (``sitl_mock.airframe``): the attitude-only rigid body of eq. (1), the one physics the
  offline simulator uses too, with motors and a frame around it; a vehicle on a gimbal test rig (no translation).
- ``jsbsim-f450`` (``sitl_mock.plants.jsbsim_f450``): JSBSim's F450 quadrotor, the whole vehicle (6 DoF, motors
  and propellers, drag, wind, ground contact); needs the ``plant`` extra (``pip install -e '.[plant]'``).

The vehicle (``sitl_mock.vehicle.MockVehicle``) talks to a plant only through ``Plant``. Frames and conventions:
body FRD, world NED from the home point (where the vehicle booted, on the ground), ZYX Euler angles, SI units.
"""

from __future__ import annotations

import importlib.util
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np

from funnelpilot.config import ConfigError
from funnelpilot.types import VehicleState

if TYPE_CHECKING:
    from funnelpilot.vehicle.rigid_body import Disturbance
    from sitl_mock.settings import MockSettings

RIGID_BODY = "rigid-body"
JSBSIM_F450 = "jsbsim-f450"
PLANTS = (RIGID_BODY, JSBSIM_F450)
#: Where each flavour's SITL puts its vehicle, the home point: latitude, longitude [deg] and the ground's height
#: above sea level [m] (PX4's default PX4_HOME_LAT/LON/ALT, ArduPilot's CMAC field)
HOMES: dict[str, tuple[float, float, float]] = {
    "px4": (47.397742, 8.545594, 488.0),
    "ardupilot": (-35.363262, 149.165237, 584.0),
}
#: The rate loop's first-order time constant T_r [s] (roll, pitch, yaw) of each flavour flying an outside plant, as
#: a client configures it (``offboard.rate_loop_time_constant_s``, (M1) of docs/derivation.md section 6): a body-rate
#: step's size over the largest angular acceleration it reaches, in the air at hover thrust, identified by
#: ``benchmarks/plant_rate_loop.py`` (``tests/test_plants.py`` identifies them again). ``funnelpilot demo --plant``
#: flies the vehicle with its own, as a user flies a vehicle with the T_r identified on it.
RATE_LOOP_S: dict[str, dict[str, tuple[float, float, float]]] = {
    "jsbsim-f450": {"px4": (0.047, 0.047, 0.089), "ardupilot": (0.056, 0.056, 0.150)},
}
#: What a plant needs installed beyond the project's own dependencies: (module, the extra that installs it, the
#: requirement, as pyproject.toml's extra has it)
NEEDS: dict[str, tuple[str, str, str]] = {JSBSIM_F450: ("jsbsim", "plant", "jsbsim>=1.3.3")}


class Translation(NamedTuple):
    """Where the vehicle is and how it moves, after the last physics step (SI, NED from the home point).

    ``position_ned_m`` is from the home point (where the vehicle booted): D = 0 where the vehicle rests on the
    ground at home (its CG's height there), negative above. ``accel_ned_m_s2`` is the kinematic acceleration
    d(velocity_ned_m_s)/dt (gravity not included: (0, 0, +g) in free fall, 0 at rest or in a steady hover; the
    specific force an accelerometer reads is accel - g). ``on_ground``: the plant's own contact model touches."""

    position_ned_m: tuple[float, float, float]
    velocity_ned_m_s: tuple[float, float, float]
    accel_ned_m_s2: tuple[float, float, float]
    on_ground: bool


class Step(NamedTuple):
    """What one physics step of a plant returns: the state reached, and three values at the step's start (the log's
    record of it): the torque F the motors applied [N m]; the body angular acceleration omega_dot [rad/s^2] the
    plant measured (None: the log's truth comes from the rigid body's model); the disturbance torque d [N m] that
    acted (None: the log's truth evaluates it)."""

    state: VehicleState
    torque_nm: np.ndarray
    body_accel_rad_s2: np.ndarray | None
    disturbance_nm: np.ndarray | None


class Plant(Protocol):
    """The contract of a plant under the mock (both flavours fly it through their motor commands).

    ``state``: the attitude and body rates now; ``motors``: the motor outputs u_i [0..1] in the autopilot's own
    motor order (after the plant's motor model); ``translation``: a ``Translation``, updated after every step;
    ``home``: the home point ``translation`` is measured from (``HOMES``: latitude, longitude [deg], the ground
    above sea level [m])."""

    name: str
    home: tuple[float, float, float]
    state: VehicleState
    motors: tuple[float, float, float, float]
    translation: Translation

    def step(self, state: VehicleState, motor_sp: tuple, t_s: float, dt_s: float) -> Step:
        """One armed physics step of ``dt_s`` [s] from sim time ``t_s`` [s] flying the four motor commands
        ``motor_sp`` in [0, 1]; ``state`` is the vehicle's state at ``t_s`` (a plant with its own state ignores it)."""
        ...

    def rest(self, state: VehicleState, t_s: float, dt_s: float) -> Step:
        """One disarmed physics step: the motors stop (an outside plant still integrates: on the ground it rests,
        in the air it falls)."""
        ...

    def spin_at(self, collective: float) -> bool:
        """Arming in the air: the motors start at ``collective`` [0..1] at once (no spool-up), the body held while
        they do; False, and nothing done, where the plant refuses (on the ground)."""
        ...

    @property
    def noisy(self) -> bool:
        """``gyro`` draws random numbers (its draws belong to the step: nothing of it is computed ahead)."""
        ...

    def gyro(self, state: VehicleState) -> tuple[float, float, float]:
        """What the autopilot's gyro reads of ``state`` [rad/s] (body rates plus the plant's sensor noise)."""
        ...

    def prepare(
        self, t_s: float, dt_s: float, state: VehicleState, motor_sp: tuple | None = None
    ) -> VehicleState | None:
        """Work of the next step that does not depend on the client, done while the mock waits for it; ``motor_sp``
        the commands held for it (None: disarmed). Optional: the rigid body's step gives the same result without
        it; an outside plant may compute the step itself ahead, then a command that changes the motors before the
        step acts from the step after. The state the step will reach, if it computed it (``step`` then returns
        that very object when it takes it), else None."""
        ...

    def truth(self, t_s, euler_rad, body_rates_rad_s, torque_nm, body_accel_rad_s2, disturbance_nm) -> tuple:
        """The log's true d [N m] and Delta of eq. (3) [rad/s^2] of recorded steps (a time, or K times; (3,) or
        (3, K) values as ``Step`` gave them)."""
        ...


def rig_translation(height_m: float) -> Translation:
    """The rigid-body plant's fixed point: a gimbal test rig ``height_m`` [m] above home, nothing moving."""
    return Translation((0.0, 0.0, -float(height_m)), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), False)


def require(name: str, key: str = "mock.plant") -> None:
    """ConfigError naming ``key`` unless plant ``name`` is known and what it needs is installed."""
    if name not in PLANTS:
        raise ConfigError(f"{key}: must be one of {', '.join(PLANTS)}, got {name!r}")
    need = NEEDS.get(name)
    if need is not None and importlib.util.find_spec(need[0]) is None:
        module, extra, requirement = need
        raise ConfigError(
            f"{key}: {name} needs the {module!r} package, which is not installed: pip install -e '.[{extra}]' "
            f"(or pip install '{requirement}')"
        )


def make_plant(settings: MockSettings, disturbance: Disturbance) -> Plant:
    """The plant ``settings.plant`` names, flying ``disturbance`` (d(t), the config's ``scenario.disturbance``)."""
    require(settings.plant)
    if settings.plant == JSBSIM_F450:
        from sitl_mock.plants.jsbsim_f450 import JsbsimF450

        return JsbsimF450(settings, disturbance)
    from sitl_mock.airframe import Airframe

    return Airframe(settings, disturbance)
