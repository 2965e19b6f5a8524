"""sitl_mock: a pure-Python mock PX4 / ArduPilot autopilot, THE PLANT of the CI.

It simulates a multicopter (``mock.plant``: the attitude-only ``funnelpilot.vehicle.RigidBody`` under the scenario's
disturbance, or JSBSim's F450 with its translation and the ground; ``sitl_mock.plants``) flown by an autopilot's
rate loop, and speaks MAVLink 2 over UDP like PX4 SITL or ArduPilot SITL, closely enough that an offboard client
(pymavlink, MAVSDK) flies it. It never imports ``funnelpilot.control``.

Layout (functional core, imperative shell): ``settings`` (config -> MockSettings), ``vehicle`` (the pure state
machine), ``wire`` (MAVLink encode/decode), ``server`` (the UDP loop), ``__main__`` (the CLI). See docs/mock.md.
"""

from sitl_mock.settings import ARDUPILOT, FLAVORS, PX4, MockSettings, load_settings, settings_from_config
from sitl_mock.vehicle import MockVehicle, StepRecord

__all__ = [
    "ARDUPILOT",
    "FLAVORS",
    "PX4",
    "MockSettings",
    "MockVehicle",
    "StepRecord",
    "load_settings",
    "settings_from_config",
]
