"""PX4's flight modes as MAVLink carries them: custom_mode = main << 16 | sub << 24 (``px4_custom_mode`` union),
their names, and the DO_SET_MODE Commander makes of a request (Commander.cpp ``handle_command``)."""

from __future__ import annotations

from sitl_mock.protocol import FLAG_AUTO, FLAG_CUSTOM, FLAG_GUIDED, FLAG_MANUAL, FLAG_STABILIZE

PX4_MAIN_MODES = {
    1: "MANUAL",
    2: "ALTCTL",
    3: "POSCTL",
    4: "AUTO",
    5: "ACRO",
    6: "OFFBOARD",
    7: "STABILIZED",
    8: "RATTITUDE",
}
PX4_AUTO_SUB_MODES = {
    1: "READY",
    2: "TAKEOFF",
    3: "LOITER",
    4: "MISSION",
    5: "RTL",
    6: "LAND",
    8: "FOLLOW",
    9: "PRECLAND",
}
PX4_MANUAL, PX4_ALTCTL, PX4_POSCTL, PX4_AUTO, PX4_ACRO, PX4_OFFBOARD, PX4_STABILIZED = 1, 2, 3, 4, 5, 6, 7
PX4_AUTO_MISSION, PX4_AUTO_LOITER, PX4_AUTO_RTL, PX4_AUTO_LAND = 4, 3, 5, 6
#: Main modes Commander's DO_SET_MODE switches to (handle_command); any other main mode is ACCEPTED and ignored.
PX4_SET_MODE_MAINS = frozenset({PX4_MANUAL, PX4_ALTCTL, PX4_POSCTL, PX4_AUTO, PX4_ACRO, PX4_OFFBOARD, PX4_STABILIZED})
#: AUTO sub modes DO_SET_MODE switches to: TAKEOFF, LOITER, MISSION, RTL, LAND, FOLLOW, PRECLAND (sub 0 means
#: MISSION); any other is refused (TEMPORARILY_REJECTED, "Unsupported auto mode").
PX4_SET_MODE_AUTO_SUBS = frozenset({2, 3, 4, 5, 6, 8, 9})
#: ``px4_requested_mode``'s answer for a refused AUTO sub mode.
PX4_UNSUPPORTED_MODE = -1
#: COM_OBL_RC_ACT -> the (main, sub) PX4 falls back to when offboard is lost (failsafe.cpp
#: fromOffboardLossActParam): 0 Position (the default), 1 Altitude, 2 Stabilized, 3 Return, 4 Land, 5 Hold. 6
#: (Terminate) and 7 (Disarm) exist on PX4 but are not simulated (refused as out of range).
PX4_OFFBOARD_LOSS_MODES = {
    0: (PX4_POSCTL, 0),
    1: (PX4_ALTCTL, 0),
    2: (PX4_STABILIZED, 0),
    3: (PX4_AUTO, PX4_AUTO_RTL),
    4: (PX4_AUTO, PX4_AUTO_LAND),
    5: (PX4_AUTO, PX4_AUTO_LOITER),
}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4 custom_mode of a main and sub mode."""
    return (int(main) << 16) | (int(sub) << 24)


def px4_mode_of(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a PX4 custom_mode."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


def px4_mode_name(custom_mode: int) -> str:
    """Readable mode name, e.g. "OFFBOARD", "AUTO.LOITER" ("main 9" for an unknown main mode)."""
    main, sub = px4_mode_of(custom_mode)
    name = PX4_MAIN_MODES.get(main, f"main {main}")
    return f"{name}.{PX4_AUTO_SUB_MODES.get(sub, sub)}" if main == PX4_AUTO else name


def px4_requested_mode(base_mode: int, main: int, sub: int) -> int | None:
    """The custom_mode PX4's Commander makes of DO_SET_MODE (param1 base_mode, param2 main, param3 sub mode, each
    read as a uint8, as ``handle_command`` does): ``PX4_UNSUPPORTED_MODE`` for an AUTO sub mode it refuses, None
    when it names no mode Commander handles (the command is then ACCEPTED and nothing changes)."""
    base_mode, main, sub = base_mode & 0xFF, main & 0xFF, sub & 0xFF
    if base_mode & FLAG_CUSTOM:
        if main == PX4_AUTO:
            if sub == 0:
                return px4_custom_mode(PX4_AUTO, PX4_AUTO_MISSION)
            return px4_custom_mode(PX4_AUTO, sub) if sub in PX4_SET_MODE_AUTO_SUBS else PX4_UNSUPPORTED_MODE
        return px4_custom_mode(main) if main in PX4_SET_MODE_MAINS else None
    if base_mode & FLAG_AUTO:  # no custom mode: the base mode's flags pick one
        return px4_custom_mode(PX4_AUTO, PX4_AUTO_MISSION)
    if base_mode & FLAG_MANUAL:
        if base_mode & FLAG_GUIDED:
            return px4_custom_mode(PX4_POSCTL)
        return px4_custom_mode(PX4_STABILIZED if base_mode & FLAG_STABILIZE else PX4_MANUAL)
    return None


def px4_mode_flags(custom_mode: int) -> int:
    """HEARTBEAT.base_mode's class flags of a PX4 mode (besides CUSTOM_MODE_ENABLED and SAFETY_ARMED)."""
    main = px4_mode_of(custom_mode)[0]
    if main in (PX4_AUTO, PX4_OFFBOARD):
        return FLAG_AUTO | FLAG_GUIDED | FLAG_STABILIZE
    if main in (PX4_ALTCTL, PX4_POSCTL):
        return FLAG_MANUAL | FLAG_STABILIZE | FLAG_GUIDED
    return FLAG_MANUAL | (FLAG_STABILIZE if main != PX4_ACRO else 0)
