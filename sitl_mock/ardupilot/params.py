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
    )
