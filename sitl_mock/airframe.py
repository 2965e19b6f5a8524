"""The airframe the autopilot flies: its actuators and the rigid body of eq. (1) (``funnelpilot.vehicle``, the one
physics the offline simulator uses too).

The autopilot's controllers hand it a normalized torque command per body axis (PX4's torque setpoint, ArduPilot's
roll/pitch/yaw outputs), each in [-1, 1]; the actuators turn it into a torque [N m] (``torque_per_unit_nm`` at 1),
saturated at ``plant.torque_limit_nm``; the rigid body integrates it with the disturbance over one step.
"""

from __future__ import annotations

import numpy as np

from funnelpilot.types import VehicleState
from funnelpilot.vehicle.rigid_body import Disturbance, RigidBody
from sitl_mock.settings import MockSettings


class Airframe:
    """Actuators and rigid body. ``body`` is the ``RigidBody`` (the log's truth reads it)."""

    def __init__(self, settings: MockSettings, disturbance: Disturbance) -> None:
        self.body = RigidBody(
            inertia_nominal=np.array(settings.inertia),
            inertia_uncertainty=np.array(settings.inertia_uncertainty),
            disturbance=disturbance,
            disturbance_kind=settings.disturbance_kind,
            torque_limit_nm=None if settings.torque_limit_nm is None else np.array(settings.torque_limit_nm),
        )
        self.torque_per_unit_nm = np.array(settings.torque_per_unit_nm, dtype=float)

    def step(
        self, state: VehicleState, command: np.ndarray, t_s: float, dt_s: float
    ) -> tuple[VehicleState, np.ndarray]:
        """The state after one step of ``dt_s`` [s] from ``t_s`` under the normalized torque ``command`` (3,), and
        the torque applied [N m]."""
        torque = self.body.saturate(command * self.torque_per_unit_nm)
        return self.body.step_applied(state, torque, t_s, dt_s), torque

    def rest(self) -> None:
        """Disarmed: the actuators are off."""
