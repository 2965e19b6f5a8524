"""ArduCopter's flight modes as MAVLink carries them (custom_mode = the mode number of ArduCopter/mode.h)."""

from __future__ import annotations

from sitl_mock.protocol import FLAG_GUIDED, FLAG_MANUAL, FLAG_STABILIZE

ARDUPILOT_MODES = {
    0: "STABILIZE",
    1: "ACRO",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    7: "CIRCLE",
    9: "LAND",
    11: "DRIFT",
    13: "SPORT",
    15: "AUTOTUNE",
    16: "POSHOLD",
    17: "BRAKE",
    20: "GUIDED_NOGPS",
    21: "SMART_RTL",
}
AP_STABILIZE, AP_ACRO, AP_AUTO, AP_GUIDED, AP_LOITER, AP_GUIDED_NOGPS = 0, 1, 3, 4, 5, 20
AP_GUIDED_MODES = frozenset({AP_GUIDED, AP_GUIDED_NOGPS})
#: Modes flown from the pilot's sticks (HEARTBEAT's MANUAL_INPUT flag).
AP_MANUAL_MODES = frozenset({0, 1, 2, 13, 16})


def ardupilot_mode_name(custom_mode: int) -> str:
    """Readable mode name, e.g. "GUIDED" ("mode 42" for an unknown number)."""
    return ARDUPILOT_MODES.get(int(custom_mode), f"mode {int(custom_mode)}")


def ardupilot_mode_flags(custom_mode: int) -> int:
    """HEARTBEAT.base_mode's class flags of an ArduCopter mode (besides CUSTOM_MODE_ENABLED and SAFETY_ARMED)."""
    flags = FLAG_STABILIZE if custom_mode != AP_ACRO else 0  # every Copter mode but ACRO stabilizes
    if custom_mode in AP_GUIDED_MODES or custom_mode == AP_AUTO:
        flags |= FLAG_GUIDED
    if custom_mode in AP_MANUAL_MODES:
        flags |= FLAG_MANUAL
    return flags
