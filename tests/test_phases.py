"""The phases of a flight (mavlink/phases.py): landed or not, who takes off, which modes hand back."""

from __future__ import annotations

import pytest

from funnelpilot.mavlink import codec
from funnelpilot.mavlink.phases import (
    LANDED_IN_AIR,
    LANDED_LANDING,
    LANDED_ON_GROUND,
    LANDED_TAKEOFF,
    LANDED_UNDEFINED,
    handback_modes,
    is_landed,
    land_mode,
    takeoff_by,
)


@pytest.mark.parametrize(
    ("state", "landed"),
    [
        (LANDED_ON_GROUND, True),
        (LANDED_IN_AIR, False),
        (LANDED_TAKEOFF, False),
        (LANDED_LANDING, False),
        (LANDED_UNDEFINED, False),
        (None, False),
    ],
)
def test_landed_is_the_autopilots_word(state, landed):
    assert is_landed(state) is landed


def test_the_autopilot_takes_off_where_it_can():
    assert takeoff_by("auto", True) == "autopilot"
    assert takeoff_by("auto", False) == "client"
    assert takeoff_by("client", True) == "client"
    assert takeoff_by("autopilot", False) == "autopilot"


def test_the_hand_back_never_leaves_the_vehicle_to_a_missing_rc_stick():
    px4 = handback_modes("px4", codec.PX4_OFFBOARD, True)
    assert px4.modes == (codec.PX4_AUTO_LOITER,)
    assert handback_modes("px4", codec.PX4_OFFBOARD, False).modes == (codec.PX4_AUTO_LAND,)
    nogps = handback_modes("ardupilot", codec.ARDUPILOT_MODE_GUIDED_NOGPS, True).modes
    assert nogps == (codec.ARDUPILOT_MODE_GUIDED, codec.ARDUPILOT_MODE_BRAKE, codec.ARDUPILOT_MODE_LOITER)
    guided = handback_modes("ardupilot", codec.ARDUPILOT_MODE_GUIDED, True).modes
    assert guided == (codec.ARDUPILOT_MODE_BRAKE, codec.ARDUPILOT_MODE_LOITER)
    assert handback_modes("ardupilot", codec.ARDUPILOT_MODE_GUIDED, False).modes == (codec.ARDUPILOT_MODE_LAND,)
    for flown in codec.ARDUPILOT_GUIDED_MODES:  # the stick-reading modes are never asked first, ALT_HOLD never
        for has_position in (True, False):
            modes = handback_modes("ardupilot", flown, has_position).modes
            assert modes[0] not in (codec.ARDUPILOT_MODE_LOITER, codec.ARDUPILOT_MODE_ALT_HOLD)
            assert codec.ARDUPILOT_MODE_ALT_HOLD not in modes
    assert codec.mode_name("px4", land_mode("px4")) == "AUTO.LAND"
    assert codec.mode_name("ardupilot", land_mode("ardupilot")) == "LAND"
    assert codec.mode_name("px4", codec.PX4_AUTO_TAKEOFF) == "AUTO.TAKEOFF"
