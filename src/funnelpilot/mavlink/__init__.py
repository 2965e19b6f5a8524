"""The MAVLink side: ``codec`` (pure message values) and ``client`` (the offboard socket loop)."""

from funnelpilot.mavlink.client import (
    AutopilotNotFoundError,
    ClientError,
    FlightResult,
    OffboardClient,
    OffboardSettings,
    StopReason,
    fly,
)
from funnelpilot.mavlink.codec import TelemetryError

__all__ = [
    "AutopilotNotFoundError",
    "ClientError",
    "FlightResult",
    "OffboardClient",
    "OffboardSettings",
    "StopReason",
    "TelemetryError",
    "fly",
]
