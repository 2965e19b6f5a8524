"""The ArduCopter 4.5 parameters the mock serves and reads, with ArduPilot's names, firmware defaults, ``@Range``
and ``@Units`` (AC_AttitudeControl.cpp, AC_AttitudeControl_Multi.cpp/.h, mode_guided / Parameters.cpp,
AC_WPNav.cpp, AP_MotorsMulticopter.cpp). ArduPilot's SITL loads Tools/autotest/default_params/copter.parm over them
(among others ATC_RAT_YAW_P 0.3, ATC_RAT_YAW_I 0.02, MOT_THST_HOVER 0.39): give those with ``--param`` to fly as
SITL does (docs/mock.md)."""

from __future__ import annotations

from sitl_mock.params import Param, integer, real
from sitl_mock.settings import MockSettings


def _rate_pid(axis: str, p: float, i: float, d: float, flte: float, ranges: dict) -> tuple[Param, ...]:
    """ATC_RAT_<axis>_*: AC_PID's P, I, D, FF, IMAX and its three filters (AC_AttitudeControl_Multi.h defaults)."""
    pre = f"ATC_RAT_{axis}_"
    src = "AC_AttitudeControl_Multi.cpp"
    return (
        real(pre + "P", p, *ranges["P"], "", f"{src}: rate P gain (rate error [rad/s] to output)"),
        real(pre + "I", i, *ranges["I"], "", f"{src}: rate I gain"),
        real(pre + "D", d, *ranges["D"], "", f"{src}: rate D gain"),
        real(pre + "FF", 0.0, 0.0, 0.5, "", f"{src}: rate feed-forward (target rate to output)"),
        real(pre + "IMAX", 0.5, 0.0, 1.0, "", f"{src}: integrator limit"),
        real(pre + "FLTT", 20.0, *ranges["FLTT"], "Hz", f"{src}: target filter"),
        real(pre + "FLTE", flte, *ranges["FLTE"], "Hz", f"{src}: error filter (0: none)"),
        real(pre + "FLTD", 20.0, *ranges["FLTD"], "Hz", f"{src}: derivative filter"),
    )


_RP_RANGES = {
    "P": (0.01, 0.5),
    "I": (0.01, 2.0),
    "D": (0.0, 0.05),
    "FLTT": (5, 100),
    "FLTE": (0, 100),
    "FLTD": (5, 100),
}
_YAW_RANGES = {"P": (0.1, 2.5), "I": (0.01, 1.0), "D": (0.0, 0.02), "FLTT": (1, 50), "FLTE": (0, 20), "FLTD": (5, 50)}


def ardupilot_params(settings: MockSettings) -> tuple[Param, ...]:
    """The declarations; GUID_OPTIONS starts at ``mock.guid_options``, MOT_THST_HOVER at ``offboard.hover_thrust``."""
    ac = "AC_AttitudeControl.cpp"
    return (
        integer("GUID_OPTIONS", settings.guid_options, 0, 2**31 - 1, "", "Parameters.cpp: bit 3 thrust as thrust"),
        real("GUID_TIMEOUT", 3.0, 0.1, 5.0, "s", "Parameters.cpp: guided setpoint timeout"),
        real("ATC_ACCEL_R_MAX", 110000.0, 0.0, 180000.0, "cdeg/s/s", f"{ac}: roll acceleration limit (0: none)"),
        real("ATC_ACCEL_P_MAX", 110000.0, 0.0, 180000.0, "cdeg/s/s", f"{ac}: pitch acceleration limit (0: none)"),
        real("ATC_ACCEL_Y_MAX", 27000.0, 0.0, 72000.0, "cdeg/s/s", f"{ac}: yaw acceleration limit (0: none)"),
        real("ATC_RATE_R_MAX", 0.0, 0.0, 1080.0, "deg/s", f"{ac}: roll rate limit (0: none)"),
        real("ATC_RATE_P_MAX", 0.0, 0.0, 1080.0, "deg/s", f"{ac}: pitch rate limit (0: none)"),
        real("ATC_RATE_Y_MAX", 0.0, 0.0, 1080.0, "deg/s", f"{ac}: yaw rate limit (0: none)"),
        integer("ATC_RATE_FF_ENAB", 1, 0, 1, "", f"{ac}: body-frame rate feed-forward and input shaping"),
        real("ATC_INPUT_TC", 0.15, 0.0, 1.0, "s", f"{ac}: attitude input time constant"),
        real("ATC_ANG_RLL_P", 4.5, 3.0, 12.0, "1/s", f"{ac}: roll angle P"),
        real("ATC_ANG_PIT_P", 4.5, 3.0, 12.0, "1/s", f"{ac}: pitch angle P"),
        real("ATC_ANG_YAW_P", 4.5, 3.0, 12.0, "1/s", f"{ac}: yaw angle P"),
        integer("ATC_ANGLE_BOOST", 1, 0, 1, "", f"{ac}: throttle boost with lean angle"),
        *_rate_pid("RLL", 0.135, 0.135, 0.0036, 0.0, _RP_RANGES),
        *_rate_pid("PIT", 0.135, 0.135, 0.0036, 0.0, _RP_RANGES),
        *_rate_pid("YAW", 0.18, 0.018, 0.0, 2.5, _YAW_RANGES),
        real("MOT_THST_HOVER", settings.hover_thrust, 0.2, 0.8, "", "AP_MotorsMulticopter.cpp: hover thrust"),
        real("MOT_YAW_HEADROOM", 200.0, 0.0, 500.0, "PWM", "AP_MotorsMulticopter.cpp: yaw kept at full roll/pitch"),
        real("INS_GYRO_FILTER", 20.0, 0.0, 256.0, "Hz", "AP_InertialSensor.cpp: gyro low-pass (Butterworth, 0: off)"),
        real("WPNAV_SPEED_UP", 250.0, 10.0, 1000.0, "cm/s", "AC_WPNav.cpp: climb speed"),
        real("WPNAV_SPEED_DN", 150.0, 10.0, 500.0, "cm/s", "AC_WPNav.cpp: descent speed"),
        *_vehicle_params(),
    )


_PSC = "AC_PosControl.cpp"
_COP = "ArduCopter/Parameters.cpp"
_MOT = "AP_MotorsMulticopter.cpp"


def _vehicle_params() -> tuple[Param, ...]:
    """The position controller's, the modes', the take-off's, the spool's and the auto-disarm's parameters, with
    the SITL streams of the client's link (SERIAL0: SR0_*) (ArduCopter 4.5 firmware defaults, ``@Range``; a
    default outside ArduPilot's advisory range widens it, noted "mock")."""
    return (
        real("PSC_POSZ_P", 1.0, 1.0, 3.0, "", f"{_PSC}: vertical position P"),
        real("PSC_VELZ_P", 5.0, 1.0, 8.0, "", f"{_PSC}: vertical velocity P"),
        real("PSC_VELZ_I", 0.0, 0.0, 1.0, "", f"{_PSC}: vertical velocity I (min: mock)"),
        real("PSC_VELZ_IMAX", 1000.0, 0.0, 8000.0, "cm/s/s", f"{_PSC}: vertical velocity I limit (range: mock)"),
        real("PSC_VELZ_FLTE", 5.0, 0.0, 100.0, "Hz", f"{_PSC}: vertical velocity error filter"),
        real("PSC_ACCZ_P", 0.5, 0.2, 1.5, "", f"{_PSC}: vertical acceleration P"),
        real("PSC_ACCZ_I", 1.0, 0.0, 3.0, "", f"{_PSC}: vertical acceleration I"),
        real("PSC_ACCZ_D", 0.0, 0.0, 0.4, "", f"{_PSC}: vertical acceleration D"),
        real("PSC_ACCZ_IMAX", 800.0, 0.0, 1000.0, "d%", f"{_PSC}: vertical acceleration I limit"),
        real("PSC_ACCZ_FLTT", 0.0, 0.0, 50.0, "Hz", f"{_PSC}: vertical acceleration target filter (min: mock)"),
        real("PSC_ACCZ_FLTE", 20.0, 0.0, 100.0, "Hz", f"{_PSC}: vertical acceleration error filter (min: mock)"),
        real("PSC_ACCZ_FLTD", 0.0, 0.0, 100.0, "Hz", f"{_PSC}: vertical acceleration D filter (min: mock)"),
        real("PSC_JERK_Z", 5.0, 5.0, 50.0, "m/s/s/s", f"{_PSC}: vertical jerk"),
        real("PSC_POSXY_P", 1.0, 0.5, 2.0, "", f"{_PSC}: horizontal position P"),
        real("PSC_VELXY_P", 2.0, 0.1, 6.0, "", f"{_PSC}: horizontal velocity P"),
        real("PSC_VELXY_I", 1.0, 0.02, 1.0, "", f"{_PSC}: horizontal velocity I"),
        real("PSC_VELXY_D", 0.5, 0.0, 1.0, "", f"{_PSC}: horizontal velocity D"),
        real("PSC_VELXY_IMAX", 1000.0, 0.0, 4500.0, "cm/s/s", f"{_PSC}: horizontal velocity I limit"),
        real("PSC_VELXY_FLTE", 5.0, 0.0, 100.0, "Hz", f"{_PSC}: horizontal velocity error filter"),
        real("PSC_VELXY_FLTD", 5.0, 0.0, 100.0, "Hz", f"{_PSC}: horizontal velocity D filter"),
        real("PSC_JERK_XY", 5.0, 1.0, 20.0, "m/s/s/s", f"{_PSC}: horizontal jerk"),
        real("ANGLE_MAX", 3000.0, 1000.0, 8000.0, "cdeg", f"{_COP}: lean angle limit"),
        real("WPNAV_ACCEL", 250.0, 50.0, 500.0, "cm/s/s", "AC_WPNav.cpp: horizontal acceleration"),
        real("WPNAV_ACCEL_Z", 100.0, 50.0, 500.0, "cm/s/s", "AC_WPNav.cpp: vertical acceleration"),
        real("LOIT_BRK_ACCEL", 250.0, 25.0, 250.0, "cm/s/s", "AC_Loiter.cpp: braking acceleration"),
        real("LOIT_BRK_JERK", 500.0, 500.0, 5000.0, "cm/s/s/s", "AC_Loiter.cpp: braking jerk"),
        real("PILOT_SPEED_UP", 250.0, 50.0, 500.0, "cm/s", f"{_COP}: pilot climb rate at full stick"),
        real("PILOT_SPEED_DN", 0.0, 0.0, 500.0, "cm/s", f"{_COP}: pilot descent rate (0: PILOT_SPEED_UP)"),
        real("PILOT_ACCEL_Z", 250.0, 50.0, 500.0, "cm/s/s", f"{_COP}: pilot vertical acceleration"),
        real("PILOT_THR_FILT", 0.0, 0.0, 10.0, "Hz", f"{_COP}: throttle filter of the manual and guided thrust"),
        real("THR_DZ", 100.0, 0.0, 300.0, "PWM", f"{_COP}: throttle deadband around mid stick"),
        real("LAND_SPEED", 50.0, 30.0, 200.0, "cm/s", f"{_COP}: final descent rate"),
        real(
            "LAND_SPEED_HIGH", 0.0, 0.0, 500.0, "cm/s", f"{_COP}: descent rate above LAND_ALT_LOW (0: WPNAV_SPEED_DN)"
        ),
        real("LAND_ALT_LOW", 1000.0, 100.0, 10000.0, "cm", f"{_COP}: height to slow to LAND_SPEED"),
        integer("DISARM_DELAY", 10, 0, 127, "s", f"{_COP}: auto-disarm delay on the ground (0: off)"),
        real("TKOFF_SLEW_TIME", 2.0, 0.25, 5.0, "s", f"{_COP}: take-off throttle slew time"),
        real("TKOFF_THR_MAX", 0.9, 0.0, 0.9, "", f"{_COP}: take-off throttle maximum"),
        real("MOT_SPIN_ARM", 0.1, 0.0, 0.2, "", f"{_MOT}: motor output when armed, idle"),
        real("MOT_SPIN_MIN", 0.15, 0.0, 0.3, "", f"{_MOT}: motor output at zero thrust in flight"),
        real("MOT_SPIN_MAX", 0.95, 0.9, 1.0, "", f"{_MOT}: motor output at full thrust"),
        real("MOT_SPOOL_TIME", 0.5, 0.05, 2.0, "s", f"{_MOT}: spool-up time"),
        real("MOT_THST_EXPO", 0.65, -1.0, 1.0, "", f"{_MOT}: thrust curve (here: the idle thrust of SITL's motor)"),
        integer("MOT_HOVER_LEARN", 2, 0, 2, "", f"{_MOT}: learn MOT_THST_HOVER in flight (2: and save)"),
        integer("SR0_EXTRA1", 0, 0, 50, "Hz", "GCS_Mavlink.cpp: SERIAL0 stream rate of ATTITUDE"),
        integer("SR0_EXTRA2", 0, 0, 50, "Hz", "GCS_Mavlink.cpp: SERIAL0 stream rate of VFR_HUD"),
        integer("SR0_POSITION", 0, 0, 50, "Hz", "GCS_Mavlink.cpp: SERIAL0 stream rate of the position messages"),
    )
