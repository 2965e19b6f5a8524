"""The phases of a flight, pure: where the vehicle is (landed or in the air), who takes off, how it is handed back.

Nothing here sends or waits; the client (``client.OffboardClient``) asks and acts. The landed state is the
autopilot's own (EXTENDED_SYS_STATE.landed_state, MAV_LANDED_STATE), read as the autopilots' land detectors
mean it; where the autopilot sends none the vehicle is taken to fly (what the client did before issue 17).
"""

from __future__ import annotations

from typing import NamedTuple

from funnelpilot.mavlink import codec

#: MAV_LANDED_STATE
LANDED_UNDEFINED, LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 0, 1, 2, 3, 4
LANDED_NAMES = {0: "UNDEFINED", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKEOFF", 4: "LANDING"}
#: A LOCAL_POSITION_NED older than this [s, autopilot clock] is no position estimate.
POSITION_FRESH_S = 1.0


def is_landed(landed_state: int | None) -> bool:
    """True when the autopilot says the vehicle is on the ground (EXTENDED_SYS_STATE ON_GROUND). An autopilot that
    says nothing (None, or UNDEFINED) is taken to fly, as before issue 17: PX4 and ArduPilot both send it (the
    client asks for it at 5 Hz), and a disarmed vehicle on a test rig or in a bench test is not on the ground."""
    return landed_state == LANDED_ON_GROUND


def takeoff_by(choice: str, has_position: bool) -> str:
    """Who flies the take-off: "autopilot" (PX4 AUTO.TAKEOFF, ArduPilot GUIDED with NAV_TAKEOFF, both need a
    position estimate) or "client" (its height law, in the offboard mode). ``choice`` is
    ``vertical.takeoff_by``: "auto" picks the autopilot's where the vehicle has a position estimate."""
    if choice == "auto":
        return "autopilot" if has_position else "client"
    return choice


class HandBack(NamedTuple):
    """The modes to ask for, in order, and why."""

    modes: tuple[int, ...]
    why: str


def handback_modes(autopilot: str, flown_mode: int, has_position: bool) -> HandBack:
    """The hand-back of ``on_exit: hold``: modes that hold the vehicle without RC sticks where it has a position
    estimate (PX4 AUTO.LOITER; ArduPilot GUIDED, which holds the stopping point, unless GUIDED was the mode flown,
    then BRAKE, then LOITER), and LAND where it has none (PX4 AUTO.LAND, ArduPilot LAND): ArduPilot's LOITER and
    ALT_HOLD read a missing RC's throttle as the stick at the bottom and descend (the real SITL went into the
    ground at 2.4 m/s), and PX4 refuses its position modes without one."""
    if autopilot == "px4":
        if has_position:
            return HandBack((codec.PX4_AUTO_LOITER,), "a position estimate: hold it")
        return HandBack((codec.PX4_AUTO_LAND,), "no position estimate: land")
    if not has_position:
        return HandBack((codec.ARDUPILOT_MODE_LAND,), "no position estimate: land")
    modes = (codec.ARDUPILOT_MODE_BRAKE, codec.ARDUPILOT_MODE_LOITER)
    if flown_mode != codec.ARDUPILOT_MODE_GUIDED:
        modes = (codec.ARDUPILOT_MODE_GUIDED, *modes)
    return HandBack(modes, "a position estimate: hold it without RC")


def land_mode(autopilot: str) -> int:
    """The autopilot's landing mode (``--land``): PX4 AUTO.LAND, ArduPilot LAND; both disarm once landed."""
    return codec.PX4_AUTO_LAND if autopilot == "px4" else codec.ARDUPILOT_MODE_LAND
