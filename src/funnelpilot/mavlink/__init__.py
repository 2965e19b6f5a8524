"""The MAVLink side: ``codec`` (pure message values), ``flight`` (settings, results, logs), ``signing`` and
``client`` (the offboard socket loop)."""

from funnelpilot.mavlink.client import OffboardClient, fly
from funnelpilot.mavlink.codec import TelemetryError
from funnelpilot.mavlink.flight import AutopilotNotFoundError, ClientError, FlightResult, OffboardSettings, StopReason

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
