"""The simulated vehicle: plant, inner rate loop, flight modes and failsafes of PX4 or ArduPilot. Pure, no sockets.

``MockVehicle`` is a state machine stepping on sim time (``t_s = step_index * dt_s`` since boot). The shell feeds it
decoded inputs (``set_attitude_target``, ``command``, ``set_mode``, ``set_param``) and calls ``step()`` once per
physics step; after each step ``due_messages()`` says which telemetry is due and ``measured`` holds the attitude to
report (delayed by ``latency_s`` and noisy by ``noise_deg``). Random draws (noise, loss) come from generators seeded
with ``seed``, so a run is reproducible for the same inputs.

Rules simulated (the sources they follow are named in docs/mock.md):

- PX4: SET_ATTITUDE_TARGET is stored in any mode and flown in OFFBOARD; OFFBOARD is refused (TEMPORARILY_REJECTED)
  unless a setpoint arrived within the last COM_OF_LOSS_T (1 s); in OFFBOARD with no setpoint for COM_OF_LOSS_T the
  vehicle switches to the mode COM_OBL_RC_ACT names (0, the default: POSCTL), where (as in every non-offboard mode)
  the body-rate setpoint is zero. A mode change Commander refuses is TEMPORARILY_REJECTED; one naming no mode it
  handles is ACCEPTED and changes nothing. Body-rate setpoints are flown as sent (mc_rate_control takes them as
  they are); MC_*RATE_MAX limits only the attitude loop's output (attitude setpoints).
- ArduPilot: SET_ATTITUDE_TARGET is obeyed only in GUIDED / GUIDED_NOGPS, needs all three rates or none and a
  thrust; thrust is thrust if GUID_OPTIONS has bit 3 (8), else a climb rate (0.5 = hold altitude); with no setpoint
  for GUID_TIMEOUT (3 s) the attitude target becomes level at the yaw it had, with zero rates and zero climb
  (mode_guided.cpp angle_control_run), flown by the attitude loop below. Body rates are flown as sent;
  ATC_RATE_*_MAX (0, the default: no limit) limits only the attitude loop's correction.
- Both: disarmed, the vehicle sits still (no torque, attitude held, rate loop reset). An attitude quaternion
  (type_mask without ATTITUDE_IGNORE) is flown by a proportional attitude loop (MC_ROLL_P / ATC_ANG_*_P-like gains)
  plus the given rates.
"""

from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

import numpy as np
from pymavlink.dialects.v20 import common as mavlink  # the constants; wire.Codec speaks the flavour's dialect

from funnelpilot.expressions import scalar_values
from funnelpilot.types import Command, VehicleState
from funnelpilot.vehicle.kinematics import euler_to_quaternion, quaternion_to_euler
from funnelpilot.vehicle.rate_loop import PX4_ATT_P, RateLoop
from funnelpilot.vehicle.rigid_body import RigidBody, no_disturbance
from sitl_mock.settings import ARDUPILOT, PX4, MockSettings

# --------------------------------------------------------------------------------------------------- constants

MSG_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT  # 0
MSG_SYS_STATUS = mavlink.MAVLINK_MSG_ID_SYS_STATUS  # 1
MSG_ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE  # 30
MSG_ATTITUDE_QUATERNION = mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION  # 31
MSG_ATTITUDE_TARGET = mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET  # 83
#: Messages whose rate MAV_CMD_SET_MESSAGE_INTERVAL can change.
STREAMABLE = (MSG_ATTITUDE, MSG_ATTITUDE_QUATERNION, MSG_ATTITUDE_TARGET)
#: Messages the lockstep waits on, by preference: after one is sent, the next step waits for a setpoint.
ATTITUDE_MESSAGES = (MSG_ATTITUDE, MSG_ATTITUDE_QUATERNION)
#: Streams at boot [s] (absent: not streamed). PX4: the rates of its onboard MAVLink instance (the one PX4 SITL
#: starts on 14580 -> 14540, ``-m onboard``: mavlink_main.cpp ``MAVLINK_MODE_ONBOARD``): ATTITUDE 100 Hz,
#: ATTITUDE_QUATERNION 50 Hz, ATTITUDE_TARGET 10 Hz. ArduPilot streams nothing until asked.
DEFAULT_INTERVALS_S: dict[str, dict[int, float]] = {
    PX4: {MSG_ATTITUDE: 0.01, MSG_ATTITUDE_QUATERNION: 0.02, MSG_ATTITUDE_TARGET: 0.1},
    ARDUPILOT: {},
}

MAV_RESULT_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_DENIED = mavlink.MAV_RESULT_DENIED
MAV_RESULT_UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
MAV_RESULT_FAILED = mavlink.MAV_RESULT_FAILED

MAV_CMD_COMPONENT_ARM_DISARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM  # 400
MAV_CMD_DO_SET_MODE = mavlink.MAV_CMD_DO_SET_MODE  # 176
MAV_CMD_SET_MESSAGE_INTERVAL = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL  # 511

FLAG_CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED  # 1
FLAG_AUTO = mavlink.MAV_MODE_FLAG_AUTO_ENABLED  # 4
FLAG_GUIDED = mavlink.MAV_MODE_FLAG_GUIDED_ENABLED  # 8
FLAG_STABILIZE = mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED  # 16
FLAG_MANUAL = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED  # 64
FLAG_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # 128

MASK_ROLL_RATE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE  # 1
MASK_PITCH_RATE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE  # 2
MASK_YAW_RATE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE  # 4
MASK_THROTTLE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE  # 64
MASK_ATTITUDE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE  # 128
RATE_IGNORE_BITS = (MASK_ROLL_RATE_IGNORE, MASK_PITCH_RATE_IGNORE, MASK_YAW_RATE_IGNORE)
RATE_IGNORE_MASK = MASK_ROLL_RATE_IGNORE | MASK_PITCH_RATE_IGNORE | MASK_YAW_RATE_IGNORE
#: (roll, pitch, yaw) rate ignored, per value of ``type_mask & RATE_IGNORE_MASK`` (the bits are 1, 2 and 4)
RATE_IGNORED = tuple(tuple(bool(m & bit) for bit in RATE_IGNORE_BITS) for m in range(RATE_IGNORE_MASK + 1))

#: COMPONENT_ARM_DISARM param2 that forces arming.
FORCE_ARM_MAGIC = {PX4: 21196, ARDUPILOT: 2989}

# PX4 custom_mode = main << 16 | sub << 24 (px4_custom_mode union).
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
#: COM_OBL_RC_ACT -> the custom_mode PX4 falls back to when offboard is lost (failsafe.cpp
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

# ArduCopter flight-mode numbers.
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
AP_STABILIZE, AP_GUIDED, AP_LOITER, AP_GUIDED_NOGPS = 0, 4, 5, 20
AP_GUIDED_MODES = frozenset({AP_GUIDED, AP_GUIDED_NOGPS})
#: GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is thrust, not a climb rate.
GUID_OPTIONS_THRUST = 8
#: WPNAV_SPEED_UP / WPNAV_SPEED_DN defaults [m/s] used to turn thrust into a climb rate.
AP_SPEED_UP_M_S, AP_SPEED_DN_M_S = 2.5, 1.5

#: Attitude loop gains [1/s] for attitude setpoints: PX4 MC_ROLL_P/MC_PITCH_P/MC_YAW_P, ArduPilot ATC_ANG_*_P.
ATTITUDE_P = {PX4: PX4_ATT_P, ARDUPILOT: (4.5, 4.5, 4.5)}

#: PX4's MC_ROLLRATE_MAX / MC_PITCHRATE_MAX / MC_YAWRATE_MAX maximum [deg/s]; the mock reads 0 as this too (the
#: limit of PX4's attitude loop output; body-rate setpoints are not limited by it).
HARD_RATE_LIMIT_DEG_S = 1800.0
#: ArduPilot's ATC_RATE_R_MAX / ATC_RATE_P_MAX / ATC_RATE_Y_MAX maximum [deg/s] (@Range 0 1080; 0, the default,
#: disables the limit).
ARDUPILOT_RATE_LIMIT_MAX_DEG_S = 1080.0

#: The rate-limit parameters of each flavour (roll, pitch, yaw) [deg/s]: the limit of the attitude loop's output.
RATE_LIMIT_PARAMS = {
    PX4: ("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX"),
    ARDUPILOT: ("ATC_RATE_R_MAX", "ATC_RATE_P_MAX", "ATC_RATE_Y_MAX"),
}

#: Accepted range of each parameter (PARAM_SET outside it is refused); units as the parameter's.
PARAM_RANGES: dict[str, tuple[float, float]] = {
    "COM_OF_LOSS_T": (0.0, 60.0),  # [s]
    "COM_OBL_RC_ACT": (0.0, float(max(PX4_OFFBOARD_LOSS_MODES))),  # the simulated actions
    "GUID_TIMEOUT": (0.0, 60.0),  # [s]
    "MPC_THR_HOVER": (0.0, 1.0),
    "MOT_THST_HOVER": (0.0, 1.0),
    "GUID_OPTIONS": (0.0, 2.0**31 - 1.0),
    **{n: (0.0, HARD_RATE_LIMIT_DEG_S) for n in ("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX")},
    **{n: (0.0, ARDUPILOT_RATE_LIMIT_MAX_DEG_S) for n in ("ATC_RATE_R_MAX", "ATC_RATE_P_MAX", "ATC_RATE_Y_MAX")},
}
#: Longest message interval accepted [us] (MESSAGE_INTERVAL.interval_us is an int32).
MAX_INTERVAL_US = 2**31 - 1

HALF_PI = 0.5 * math.pi
TWO_PI = 2.0 * math.pi

PARAM_REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
PARAM_INT32 = mavlink.MAV_PARAM_TYPE_INT32


def param_int(value: float) -> int:
    """A COMMAND_LONG/INT param as an integer; NaN or inf (MAVLink's "unused": MAVSDK sends NaN) -> 0."""
    return int(value) if np.isfinite(value) else 0


def _number(x: float) -> str:
    """``x`` as written on a command line: 1800, 0.5, 2147483647."""
    return str(int(x)) if math.isfinite(x) and x == int(x) else f"{x:g}"


def param_problem(name: str, value: float, kind: int) -> str | None:
    """What is wrong with ``value`` as the boot value of parameter ``name`` of MAV_PARAM_TYPE ``kind`` (not finite,
    outside ``PARAM_RANGES``, a fraction for an INT32), or None."""
    if not math.isfinite(value):
        return "must be a finite number"
    low, high = PARAM_RANGES.get(name, (-math.inf, math.inf))
    if not low <= value <= high:
        return f"must be in {_number(low)}..{_number(high)}"
    if kind == PARAM_INT32 and value != round(value):
        return "must be an integer"
    return None


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4 custom_mode of a main and sub mode."""
    return (int(main) << 16) | (int(sub) << 24)


def px4_mode_of(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a PX4 custom_mode."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


def mode_name(flavor: str, custom_mode: int) -> str:
    """Readable mode name, e.g. "OFFBOARD", "AUTO.LOITER", "GUIDED"."""
    if flavor == PX4:
        main, sub = px4_mode_of(custom_mode)
        name = PX4_MAIN_MODES.get(main, f"main {main}")
        return f"{name}.{PX4_AUTO_SUB_MODES.get(sub, sub)}" if main == PX4_AUTO else name
    return ARDUPILOT_MODES.get(int(custom_mode), f"mode {int(custom_mode)}")


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of quaternions (w, x, y, z)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        )
    )


def attitude_error_body_rates(q_wxyz: np.ndarray, q_sp_wxyz: np.ndarray, gains: np.ndarray) -> np.ndarray:
    """Body-rate setpoint [rad/s] of a proportional attitude loop from the attitude and its setpoint (unit
    quaternions (w, x, y, z)): gains [1/s] * rotation vector of q^-1 q_sp."""
    q_err = quat_multiply(q_wxyz * np.array((1.0, -1.0, -1.0, -1.0)), q_sp_wxyz)
    if q_err[0] < 0.0:
        q_err = -q_err
    return gains * 2.0 * q_err[1:]


def ardupilot_ang_vel_limit(w: np.ndarray, max_rad_s: tuple[float, float, float]) -> np.ndarray:
    """ArduPilot's ``AC_AttitudeControl::ang_vel_limit`` of a body-rate vector [rad/s]: a limit of 0 is no limit;
    with both roll and pitch limits set, roll and pitch are scaled together onto their ellipse; yaw on its own."""
    roll_max, pitch_max, yaw_max = max_rad_s
    x, y, z = (float(c) for c in w)
    if roll_max == 0.0 or pitch_max == 0.0:
        if roll_max != 0.0:
            x = min(max(x, -roll_max), roll_max)
        if pitch_max != 0.0:
            y = min(max(y, -pitch_max), pitch_max)
    else:
        length = math.hypot(x / roll_max, y / pitch_max)
        if length > 1.0:
            x, y = x / length, y / length
    if yaw_max != 0.0:
        z = min(max(z, -yaw_max), yaw_max)
    return np.array((x, y, z))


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


def _interval_steps(interval_s: float, dt_s: float) -> int | float:
    """A stream interval in physics steps: an int when it is a whole number of steps (within 1e-9), else the exact
    fraction (at least 1). A fractional interval is sent on the step at or after each multiple of the interval,
    as PX4's stream scheduler keeps the average rate (``_last_sent += interval``): 100 Hz at 4 ms steps is every
    3, 2, 3, 2, ... steps."""
    steps = max(1.0, interval_s / dt_s)
    whole = round(steps)
    return int(whole) if abs(steps - whole) <= 1e-9 * steps else steps


def canonical_euler(euler_rad: np.ndarray) -> np.ndarray:
    """Euler angles in their canonical ranges (roll, yaw in [-pi, pi], pitch in [-pi/2, pi/2]) [rad]."""
    return quaternion_to_euler(euler_to_quaternion(euler_rad))


def default_params(settings: MockSettings) -> dict[str, tuple[float, int]]:
    """The parameters the flavour answers: name -> (value, MAV_PARAM_TYPE), ``settings.params`` applied; ValueError
    for an unknown name or a value ``param_problem`` refuses.

    PX4's MC_*RATE_MAX start at ``settings.rate_limit_deg_s`` (``offboard.rate_limit_deg_s``, by default PX4's own
    220/220/200); ArduPilot's ATC_RATE_*_MAX at ArduPilot's default 0 (no limit)."""
    rl = settings.rate_limit_deg_s
    if settings.flavor == PX4:
        params = {
            "COM_OF_LOSS_T": (1.0, PARAM_REAL32),
            "COM_OBL_RC_ACT": (0.0, PARAM_INT32),
            "MC_ROLLRATE_MAX": (rl[0], PARAM_REAL32),
            "MC_PITCHRATE_MAX": (rl[1], PARAM_REAL32),
            "MC_YAWRATE_MAX": (rl[2], PARAM_REAL32),
            "MPC_THR_HOVER": (settings.hover_thrust, PARAM_REAL32),
        }
    else:
        params = {
            "GUID_OPTIONS": (float(settings.guid_options), PARAM_INT32),
            "GUID_TIMEOUT": (3.0, PARAM_REAL32),
            "ATC_RATE_R_MAX": (0.0, PARAM_REAL32),
            "ATC_RATE_P_MAX": (0.0, PARAM_REAL32),
            "ATC_RATE_Y_MAX": (0.0, PARAM_REAL32),
            "MOT_THST_HOVER": (settings.hover_thrust, PARAM_REAL32),
        }
    for name, value in settings.params.items():
        if name not in params:
            raise ValueError(f"unknown {settings.flavor} parameter {name!r} (known: {', '.join(params)})")
        kind = params[name][1]
        problem = param_problem(name, float(value), kind)
        if problem is not None:
            raise ValueError(f"parameter {name}={_number(float(value))}: {problem}")
        params[name] = (float(value), kind)
    return params


class DisturbanceSignal:
    """d(t) of the scenario's three expressions, as the plant asks for it; the last few values are kept per time.

    ``RigidBody.step`` asks for d at t, t + dt/2 and t + dt (``RigidBody.prepare_disturbance`` asks for the next
    step's two while the vehicle waits for its client), the log's truth again at t. The arrays returned are
    read-only (shared between those callers).
    """

    def __init__(self, exprs) -> None:
        self._exprs = tuple(exprs)
        self._scalar = tuple(e.scalar_function() for e in self._exprs)
        self._values: dict[float, np.ndarray] = {}

    def __call__(self, t_s: float | np.ndarray) -> np.ndarray:
        """d(t_s), (3,), or at an array of times (K,), (3, K) (the log's truth for several steps at once)."""
        if isinstance(t_s, np.ndarray):
            return np.array([e(t_s) + np.zeros_like(t_s) for e in self._exprs])
        d = self._values.get(t_s)
        if d is None:
            d = np.array(scalar_values(self._exprs, self._scalar, float(t_s)))
            d.flags.writeable = False
            if len(self._values) >= 8:
                del self._values[next(iter(self._values))]  # the oldest
            self._values[t_s] = d
        return d


# ------------------------------------------------------------------------------------------------------ values


class Target(NamedTuple):
    """An accepted SET_ATTITUDE_TARGET: body rates [rad/s], thrust [-1..1], attitude (w, x, y, z) or None.

    (A NamedTuple rather than a frozen dataclass: one is built per setpoint, at a fifth of the cost.)"""

    body_rates_rad_s: np.ndarray
    thrust: float
    attitude_q: np.ndarray | None
    t_s: float  #: sim time it arrived [s]
    climb_rate_m_s: float | None = None  #: ArduPilot, thrust read as a climb rate


class StepRecord(NamedTuple):
    """What one physics step flew: state at ``t_s`` [s] and the inputs held over [t_s, t_s + dt].

    (A NamedTuple rather than a frozen dataclass: one is built per step, at a fifth of the cost.)"""

    t_s: float
    euler_rad: np.ndarray
    body_rates_rad_s: np.ndarray
    rate_sp_rad_s: np.ndarray
    torque_nm: np.ndarray  #: applied (saturated) torque F [N m]
    disturbance_nm: np.ndarray | None  #: true d(t) [N m] (with ``truth=True``)
    delta_rad_s2: np.ndarray | None  #: true lumped Delta of eq. (3) [rad/s^2] (with ``truth=True``)
    armed: bool
    custom_mode: int


# ----------------------------------------------------------------------------------------------------- vehicle


class MockVehicle:
    """The simulated autopilot and airframe of one flavour ("px4" | "ardupilot")."""

    def __init__(self, settings: MockSettings) -> None:
        self.settings = settings
        self.flavor = settings.flavor
        self.dt_s = float(settings.dt_s)
        dist = no_disturbance
        if settings.disturbance is not None:
            dist = DisturbanceSignal(settings.disturbance)
        self._disturbance = dist
        self.plant = RigidBody(
            inertia_nominal=np.array(settings.inertia),
            inertia_uncertainty=np.array(settings.inertia_uncertainty),
            disturbance=dist,
            disturbance_kind=settings.disturbance_kind,
            torque_limit_nm=None if settings.torque_limit_nm is None else np.array(settings.torque_limit_nm),
        )
        g = settings.rate_gains
        self.rate_loop = RateLoop(p=g["p"], i=g["i"], d=g["d"], ff=g["ff"], int_limit=g["int_limit"])
        self.torque_per_unit_nm = np.array(settings.torque_per_unit_nm, dtype=float)
        self.params = default_params(settings)
        self.step_index = 0
        self.state = VehicleState(
            np.array(settings.initial_attitude_rad, dtype=float), np.array(settings.initial_body_rates_rad_s, float)
        )
        self.armed = bool(settings.armed_at_boot)
        self.custom_mode = self.boot_mode
        self.target: Target | None = None
        #: ArduPilot after GUID_TIMEOUT: the level target flown instead of ``target`` (made at the timeout)
        self._level_target: Target | None = None
        self.attitude_sp_q: np.ndarray | None = None  #: the attitude flown in the last step (w, x, y, z), or None
        self.last_setpoint_t: float | None = None  #: sim time of the last setpoint that counts for the timeouts [s]
        self.rate_sp_rad_s = np.zeros(3)  #: the body-rate setpoint flown in the last step [rad/s]
        self.thrust = 0.0  #: the thrust flown in the last step [-]
        self.torque_nm = np.zeros(3)  #: the applied torque of the last step [N m]
        self.setpoints_received = 0
        self.setpoints_obeyed = 0
        self.setpoints_rejected = 0  #: malformed setpoints refused (non-finite values, bad quaternion)
        self.params_rejected = 0  #: PARAM_SET with a non-finite or out-of-range value
        self.reboots = 0
        self.obeyed_since_boot = 0  #: setpoints obeyed since the last (re)boot
        self._boot_step = 0  #: step_index of the last (re)boot: time_boot_ms counts from there
        self.events: list[str] = []
        self.intervals_steps: dict[int, int | float] = {}  #: stream interval in steps (``_interval_steps``)
        for msg_id, interval_s in DEFAULT_INTERVALS_S[self.flavor].items():
            self.intervals_steps[msg_id] = _interval_steps(interval_s, self.dt_s)
        self._heartbeat_steps = self._steps(1.0)
        self._rngs: tuple[np.random.Generator, ...] | None = None  #: (noise, outgoing loss, incoming loss), lazily
        latency_steps = max(0, round(settings.latency_s / self.dt_s))
        self._history: deque[VehicleState] = deque([self.state] * (latency_steps + 1), maxlen=latency_steps + 1)
        self._rate_limit: tuple[tuple[float, ...], np.ndarray, np.ndarray] | None = None
        self.measured = self._measure()

    # ------------------------------------------------------------------ clock and status

    @property
    def t_s(self) -> float:
        """Sim time since boot [s]."""
        return self.step_index * self.dt_s

    @property
    def time_boot_ms(self) -> int:
        """Time since the last (re)boot [ms], as the uint32 of MAVLink."""
        return round((self.step_index - self._boot_step) * self.dt_s * 1000.0) % (1 << 32)

    @property
    def boot_mode(self) -> int:
        """The flavour's custom_mode at boot (PX4 POSCTL, ArduPilot STABILIZE)."""
        return px4_custom_mode(PX4_POSCTL) if self.flavor == PX4 else AP_STABILIZE

    def reboot(self) -> None:
        """The autopilot restarts (the airframe's physics go on): time_boot_ms restarts at 0, disarmed, the boot
        mode, no setpoint, the streams at their defaults; parameters are kept (stored on a real autopilot)."""
        self._event("rebooting")
        self._boot_step = self.step_index
        self.reboots += 1
        self.obeyed_since_boot = 0
        self.armed = False
        self.custom_mode = self.boot_mode
        self.target = self._level_target = self.attitude_sp_q = None
        self.last_setpoint_t = None
        self.rate_loop.reset()
        self.intervals_steps = {m: _interval_steps(i, self.dt_s) for m, i in DEFAULT_INTERVALS_S[self.flavor].items()}

    @property
    def mode_name(self) -> str:
        return mode_name(self.flavor, self.custom_mode)

    @property
    def in_offboard(self) -> bool:
        """True in the mode that flies SET_ATTITUDE_TARGET (PX4 OFFBOARD, ArduPilot GUIDED / GUIDED_NOGPS)."""
        if self.flavor == PX4:
            return (int(self.custom_mode) >> 16) & 0xFF == PX4_OFFBOARD  # px4_mode_of's main mode, inlined
        return self.custom_mode in AP_GUIDED_MODES

    @property
    def base_mode(self) -> int:
        """HEARTBEAT.base_mode: CUSTOM_MODE_ENABLED, SAFETY_ARMED when armed, and the mode's class flags."""
        flags = FLAG_CUSTOM | (FLAG_ARMED if self.armed else 0)
        if self.flavor == PX4:
            main = px4_mode_of(self.custom_mode)[0]
            if main in (PX4_AUTO, PX4_OFFBOARD):
                flags |= FLAG_AUTO | FLAG_GUIDED | FLAG_STABILIZE
            elif main in (2, 3):
                flags |= FLAG_MANUAL | FLAG_STABILIZE | FLAG_GUIDED
            else:
                flags |= FLAG_MANUAL | (FLAG_STABILIZE if main != 5 else 0)
        else:
            if self.custom_mode != 1:  # every Copter mode but ACRO stabilizes
                flags |= FLAG_STABILIZE
            if self.custom_mode in AP_GUIDED_MODES or self.custom_mode == 3:
                flags |= FLAG_GUIDED
            if self.custom_mode in (0, 1, 2, 13, 16):
                flags |= FLAG_MANUAL
        return flags

    @property
    def system_status(self) -> int:
        """MAV_STATE: ACTIVE when armed, STANDBY otherwise."""
        return mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY

    @property
    def rate_limit_rad_s(self) -> np.ndarray:
        """The attitude loop's output limits from MC_*RATE_MAX / ATC_RATE_*_MAX [rad/s]: PX4 HARD_RATE_LIMIT_DEG_S
        where 0; ArduPilot inf where 0 (no limit). Body-rate setpoints are flown as sent, by neither limited."""
        lim = self._rate_limits()[1]
        return lim.copy() if self.flavor == PX4 else np.where(lim > 0.0, lim, np.inf)

    def _rate_limits(self) -> tuple[tuple[float, ...], np.ndarray, np.ndarray]:
        """(the three parameter values, +limit, -limit) [rad/s], recomputed only when a parameter changed; PX4: 0 or
        above the ceiling means HARD_RATE_LIMIT_DEG_S; ArduPilot: 0 stays 0 (``ardupilot_ang_vel_limit``'s no
        limit)."""
        roll, pitch, yaw = RATE_LIMIT_PARAMS[self.flavor]
        params = self.params
        values = (params[roll][0], params[pitch][0], params[yaw][0])
        cached = self._rate_limit
        if cached is None or cached[0] != values:
            deg = np.array(values)
            if self.flavor == PX4:
                deg = np.where((deg > 0.0) & (deg < HARD_RATE_LIMIT_DEG_S), deg, HARD_RATE_LIMIT_DEG_S)
            lim = np.deg2rad(deg)
            cached = self._rate_limit = (values, lim, -lim)
        return cached

    def param(self, name: str) -> float:
        return self.params[name][0]

    def _steps(self, interval_s: float) -> int:
        return max(1, round(interval_s / self.dt_s))

    def _event(self, text: str) -> None:
        self.events.append(f"t={self.t_s:.3f} {text}")

    # ------------------------------------------------------------------ inputs

    def set_attitude_target(self, type_mask: int, q: np.ndarray, body_rates_rad_s: np.ndarray, thrust: float) -> bool:
        """Handle a SET_ATTITUDE_TARGET addressed to us; True if it is (or will be, PX4) flown."""
        self.setpoints_received += 1
        if type(q) is tuple and type(body_rates_rad_s) is tuple:  # floats off the wire: check them as floats
            if not all(map(math.isfinite, (*q, *body_rates_rad_s, thrust))):
                self.setpoints_rejected += 1
                return False
            rates = np.array(body_rates_rad_s, dtype=float)
            if not type_mask & MASK_ATTITUDE_IGNORE:  # the quaternion as an array only when it is flown
                q = np.array(q, dtype=float)
        else:
            q = np.asarray(q, dtype=float)
            rates = np.array(body_rates_rad_s, dtype=float)  # a copy: the target keeps it
            if q.shape != (4,) or rates.shape != (3,):
                self.setpoints_rejected += 1
                return False
            if not (np.isfinite(rates).all() and np.isfinite(q).all() and math.isfinite(thrust)):
                self.setpoints_rejected += 1
                return False
        attitude = None
        if not type_mask & MASK_ATTITUDE_IGNORE:
            norm = float(np.linalg.norm(q))
            if abs(norm - 1.0) > 1e-3:
                self.setpoints_rejected += 1
                return False  # ill-defined quaternion: both autopilots drop the message
            attitude = q / norm
        ignored = RATE_IGNORED[type_mask & RATE_IGNORE_MASK]
        if self.flavor == PX4:
            return self._px4_setpoint(type_mask, attitude, rates, ignored, thrust)
        return self._ardupilot_setpoint(type_mask, attitude, rates, ignored, thrust)

    def _px4_setpoint(self, type_mask, attitude, rates, ignored, thrust) -> bool:
        if any(ignored):
            rates = np.where(ignored, 0.0, rates)
        keep = self.target.thrust if self.target is not None else self.param("MPC_THR_HOVER")
        thrust = keep if type_mask & MASK_THROTTLE_IGNORE else min(max(float(thrust), 0.0), 1.0)
        t = self.t_s
        self.target = Target(rates, thrust, attitude, t)
        self.last_setpoint_t = t
        flown = self.in_offboard
        if flown:
            self.setpoints_obeyed += 1
            self.obeyed_since_boot += 1
        return flown

    def _ardupilot_setpoint(self, type_mask, attitude, rates, ignored, thrust) -> bool:
        if not self.in_offboard or type_mask & MASK_THROTTLE_IGNORE:
            return False
        if any(ignored) and not all(ignored):  # rates ill-defined: Copter re-inits guided (hold) and drops it
            self.target = self._level_target = None
            return False
        rates = np.zeros(3) if all(ignored) else rates
        climb = None
        if int(self.param("GUID_OPTIONS")) & GUID_OPTIONS_THRUST:
            thrust = min(max(float(thrust), -1.0), 1.0)  # finite (checked above); np.clip costs 4 us on a float
        else:
            x = min(max(float(thrust), 0.0), 1.0)
            climb = (x - 0.5) * 2.0 * (AP_SPEED_UP_M_S if x > 0.5 else AP_SPEED_DN_M_S)
            thrust = self.param("MOT_THST_HOVER")  # no vertical model: the climb-rate loop holds hover thrust
        self.target = Target(rates, thrust, attitude, self.t_s, climb)
        self._level_target = None
        self.last_setpoint_t = self.t_s
        self.setpoints_obeyed += 1
        self.obeyed_since_boot += 1
        return True

    def command(self, command_id: int, params: tuple[float, ...]) -> int | None:
        """Handle a COMMAND_LONG/INT state command; the MAV_RESULT, or None if not a command handled here."""
        p = tuple(params) + (0.0,) * (7 - len(params))
        if command_id == MAV_CMD_COMPONENT_ARM_DISARM:
            return self.arm_disarm(p[0], p[1])
        if command_id == MAV_CMD_DO_SET_MODE:
            if self.flavor == PX4:
                return self.px4_set_mode(param_int(p[0]), param_int(p[1]), param_int(p[2]))
            if not param_int(p[0]) & FLAG_CUSTOM:
                return MAV_RESULT_DENIED
            return self.set_custom_mode(param_int(p[1]))
        if command_id == MAV_CMD_SET_MESSAGE_INTERVAL:
            return self.set_message_interval(param_int(p[0]), p[1])
        return None

    def arm_disarm(self, param1: float, param2: float = 0.0) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM: param1 1 arm / 0 disarm; param2 the force magic (accepted, not needed)."""
        if param1 not in (0.0, 1.0):
            return MAV_RESULT_DENIED
        arm = param1 == 1.0
        if arm != self.armed:
            self.armed = arm
            self.rate_loop.reset()
            forced = " (forced)" if param2 == FORCE_ARM_MAGIC[self.flavor] else ""
            self._event(("armed" if arm else "disarmed") + forced)
        return MAV_RESULT_ACCEPTED

    def set_custom_mode(self, custom_mode: int) -> int:
        """Switch to a flavour custom_mode (PX4 main << 16 | sub << 24, ArduPilot mode number); the MAV_RESULT."""
        if self.flavor == PX4:
            main, sub = px4_mode_of(custom_mode)
            return self.px4_set_mode(FLAG_CUSTOM, main, sub)
        if custom_mode not in ARDUPILOT_MODES:
            return MAV_RESULT_FAILED
        self._switch_mode(custom_mode)
        return MAV_RESULT_ACCEPTED

    def px4_set_mode(self, base_mode: int, main: int, sub: int) -> int:
        """PX4's DO_SET_MODE (and SET_MODE, which PX4 turns into it), as Commander's ``handle_command`` answers it:
        a mode it refuses (OFFBOARD without a recent setpoint, an AUTO sub mode it does not handle) is
        TEMPORARILY_REJECTED; one naming no mode it handles is ACCEPTED and changes nothing."""
        custom_mode = px4_requested_mode(base_mode, main, sub)
        if custom_mode is None:
            return MAV_RESULT_ACCEPTED
        if custom_mode == PX4_UNSUPPORTED_MODE:
            return MAV_RESULT_TEMPORARILY_REJECTED
        if px4_mode_of(custom_mode)[0] == PX4_OFFBOARD and not self._px4_setpoint_fresh():
            return MAV_RESULT_TEMPORARILY_REJECTED
        self._switch_mode(custom_mode)
        return MAV_RESULT_ACCEPTED

    def _switch_mode(self, custom_mode: int) -> None:
        if custom_mode != self.custom_mode:
            self._event(f"mode {self.mode_name} -> {mode_name(self.flavor, custom_mode)}")
            entering_guided = self.flavor == ARDUPILOT and custom_mode in AP_GUIDED_MODES
            self.custom_mode = custom_mode
            if entering_guided:  # ArduPilot starts guided holding attitude: old targets are forgotten
                self.target = self._level_target = None

    def _px4_setpoint_fresh(self) -> bool:
        """PX4 offers OFFBOARD only while the offboard signal is recent: a setpoint within COM_OF_LOSS_T
        (offboardCheck.cpp ``data_is_recent``)."""
        last = self.last_setpoint_t
        return last is not None and self.t_s - last <= self.param("COM_OF_LOSS_T") + 1e-9

    def set_message_interval(self, msg_id: int, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: interval [us], -1 = stop, 0 = the flavour's default; the MAV_RESULT."""
        if msg_id not in STREAMABLE:
            return MAV_RESULT_UNSUPPORTED
        if not np.isfinite(interval_us) or interval_us > MAX_INTERVAL_US:
            return MAV_RESULT_DENIED
        if interval_us < 0:
            self.intervals_steps.pop(msg_id, None)
        elif interval_us == 0:
            default = DEFAULT_INTERVALS_S[self.flavor].get(msg_id)
            if default is None:
                self.intervals_steps.pop(msg_id, None)
            else:
                self.intervals_steps[msg_id] = _interval_steps(default, self.dt_s)
        else:
            self.intervals_steps[msg_id] = _interval_steps(interval_us * 1e-6, self.dt_s)
        return MAV_RESULT_ACCEPTED

    def message_interval_us(self, msg_id: int) -> int:
        """The current interval of a stream [us] (-1: not streamed)."""
        steps = self.intervals_steps.get(msg_id)
        return -1 if steps is None else round(steps * self.dt_s * 1e6)

    def set_param(self, name: str, value: float) -> bool:
        """PARAM_SET of a known parameter (ints rounded); False if unknown or the value is non-finite or outside
        ``PARAM_RANGES`` (counted in ``params_rejected``)."""
        if name not in self.params:
            return False
        low, high = PARAM_RANGES.get(name, (-math.inf, math.inf))
        if not (math.isfinite(value) and low <= value <= high):
            self.params_rejected += 1
            return False
        kind = self.params[name][1]
        self.params[name] = (float(round(value)) if kind == PARAM_INT32 else float(value), kind)
        return True

    # ------------------------------------------------------------------ impairments

    def _rng(self, index: int) -> np.random.Generator:
        """The seeded generator of the noise (0), outgoing loss (1) or incoming loss (2), each its own stream of
        ``seed``. Made at the first draw: a run without noise or loss does not import numpy.random (6-8 ms of
        start-up)."""
        if self._rngs is None:
            seqs = np.random.SeedSequence(int(self.settings.seed)).spawn(3)
            self._rngs = tuple(np.random.default_rng(seq) for seq in seqs)
        return self._rngs[index]

    def drop_outgoing(self) -> bool:
        """Whether the next telemetry message is lost (seeded; no draw when loss_ratio is 0)."""
        return self.settings.loss_ratio > 0.0 and bool(self._rng(1).random() < self.settings.loss_ratio)

    def drop_incoming(self) -> bool:
        """Whether the next incoming setpoint is lost (seeded; no draw when loss_ratio is 0)."""
        return self.settings.loss_ratio > 0.0 and bool(self._rng(2).random() < self.settings.loss_ratio)

    def _measure(self) -> VehicleState:
        """The reported state: delayed by latency_s, noise on the angles, angles in canonical ranges."""
        old = self._history[0]
        euler = old.euler_rad
        if self.settings.noise_deg > 0.0:
            euler = euler + self._rng(0).normal(0.0, np.deg2rad(self.settings.noise_deg), 3)
        roll, pitch, yaw = euler.tolist()
        if -HALF_PI <= pitch <= HALF_PI:  # roll and yaw are 2 pi periodic: wrap them (what the quaternion gives)
            if not (-math.pi <= roll <= math.pi and -math.pi <= yaw <= math.pi):
                euler = np.array((math.remainder(roll, TWO_PI), pitch, math.remainder(yaw, TWO_PI)))
            elif euler is old.euler_rad:
                return old  # already canonical, no noise: the state itself (frozen; its arrays are never written)
        else:
            euler = canonical_euler(euler)
        return VehicleState(euler, old.body_rates_rad_s)

    # ------------------------------------------------------------------ stepping

    def _failsafes(self) -> None:
        if self.flavor == PX4 and self.in_offboard:
            loss_s = self.param("COM_OF_LOSS_T")
            if self.last_setpoint_t is None or self.t_s - self.last_setpoint_t > loss_s + 1e-9:
                action = int(self.param("COM_OBL_RC_ACT"))
                custom_mode = px4_custom_mode(*PX4_OFFBOARD_LOSS_MODES[action])
                name = mode_name(PX4, custom_mode)
                self._event(f"offboard lost (no setpoint for {loss_s:g} s) -> {name} (COM_OBL_RC_ACT {action})")
                self.custom_mode = custom_mode

    def _following(self) -> Target | None:
        """The target flown now, or None (hold: zero rates). ArduPilot past GUID_TIMEOUT: the level target."""
        target = self.target
        if target is None or not self.in_offboard:
            return None
        if self.flavor == ARDUPILOT:
            if self._level_target is not None:  # timed out: level until the next setpoint, whatever GUID_TIMEOUT is
                return self._level_target
            if self.t_s - target.t_s > self.param("GUID_TIMEOUT") + 1e-9:
                return self._make_level_target()
        return target

    def _make_level_target(self) -> Target:
        """ArduCopter's guided timeout (mode_guided.cpp ``angle_control_run``): the attitude target becomes level at
        the current yaw, the rates zero, the climb rate zero (hover thrust: the mock has no vertical model).
        ArduPilot keeps the yaw of its own attitude target; the mock, which keeps none for rate setpoints, takes the
        vehicle's."""
        self._event(f"guided timeout (no setpoint for {self.param('GUID_TIMEOUT'):g} s) -> level, yaw held")
        level = euler_to_quaternion(np.array((0.0, 0.0, float(self.state.euler_rad[2]))))
        self._level_target = Target(np.zeros(3), self.param("MOT_THST_HOVER"), level, self.t_s, 0.0)
        return self._level_target

    def flown_setpoint(self) -> tuple[np.ndarray, float]:
        """The body-rate setpoint [rad/s] and thrust [-] the autopilot flies now. Body rates are flown as sent
        (PX4's mc_rate_control and ArduPilot's rate input take them unclipped); an attitude adds the attitude
        loop's correction, which PX4 clips (with the rates) to MC_*RATE_MAX and ArduPilot (alone) to
        ATC_RATE_*_MAX (0: no limit)."""
        target = self._following()
        if target is None:
            self.attitude_sp_q = None
            hover = self.param("MPC_THR_HOVER" if self.flavor == PX4 else "MOT_THST_HOVER")
            return np.zeros(3), (hover if self.armed else 0.0)
        rates, q_sp = target.body_rates_rad_s, target.attitude_q
        self.attitude_sp_q = q_sp
        if q_sp is not None:
            q = euler_to_quaternion(self.state.euler_rad)
            correction = attitude_error_body_rates(q, q_sp, np.array(ATTITUDE_P[self.flavor]))
            _, lim, neg = self._rate_limits()
            if self.flavor == PX4:  # mc_att_control: the rate setpoint it outputs is constrained to MC_*RATE_MAX
                rates = np.minimum(np.maximum(rates + correction, neg), lim)  # np.clip, cheaper
            else:  # attitude_controller_run_quat: ang_vel_limit on the correction, then the feed-forward added
                rates = ardupilot_ang_vel_limit(correction, tuple(lim.tolist())) + rates
        return rates, (target.thrust if self.armed else 0.0)

    def step(self, truth: bool = False) -> StepRecord:
        """Advance the sim by one physics step dt_s; ``truth`` also computes the true d and Delta for the log
        (``with_truth`` does it later, from the record)."""
        self._failsafes()
        t = self.t_s
        state = self.state
        rate_sp, thrust = self.flown_setpoint()
        if self.armed:
            unit = self.rate_loop.torque(rate_sp, state.body_rates_rad_s, self.dt_s)  # settled in prepare_step
            torque = self.plant.saturate(unit * self.torque_per_unit_nm)
            self.state = self.plant.step_applied(state, torque, t, self.dt_s)
        else:
            torque = np.zeros(3)
            self.state = VehicleState(state.euler_rad, np.zeros(3))  # on the ground: nothing moves
        self.rate_sp_rad_s, self.thrust, self.torque_nm = rate_sp, thrust, torque
        self.step_index += 1
        self._history.append(self.state)
        self.measured = self._measure()
        # t_s, euler_rad, body_rates_rad_s, rate_sp_rad_s, torque_nm, disturbance_nm, delta_rad_s2, armed, custom_mode
        record = StepRecord(
            t, state.euler_rad, state.body_rates_rad_s, rate_sp, torque, None, None, self.armed, self.custom_mode
        )
        return self.with_truth(record) if truth else record

    def with_truth(self, record: StepRecord) -> StepRecord:
        """``record`` with the true d(t) [N m] and lumped Delta [rad/s^2] of its step (pure: from the record's state
        and applied torque, so it can be computed after the step, e.g. while waiting for the client)."""
        r = record
        dist, delta = self._truth(r.t_s, r.euler_rad, r.body_rates_rad_s, r.torque_nm)
        return StepRecord(*r[:5], dist, delta, *r[7:])

    def with_truth_many(self, records: list[StepRecord]) -> list[StepRecord]:
        """``with_truth`` of several records at once, on (3, K) arrays: the same equations, one numpy operation for
        all K rows; values within 1e-12 of ``with_truth``'s (tests). One record: ``with_truth``, on floats."""
        if len(records) < 2:
            return [self.with_truth(r) for r in records]
        t = np.array([r.t_s for r in records])
        euler = np.array([r.euler_rad for r in records]).T
        w = np.array([r.body_rates_rad_s for r in records]).T
        torque = np.array([r.torque_nm for r in records]).T
        dist, delta = self._truth(t, euler, w, torque)
        # StepRecord(*r[:5], d, Delta, *r[7:]): a quarter of the cost of NamedTuple._replace
        return [StepRecord(*r[:5], d, de, *r[7:]) for r, d, de in zip(records, dist.T, delta.T)]

    def _truth(self, t_s, euler_rad, body_rates_rad_s, torque_nm) -> tuple[np.ndarray, np.ndarray]:
        """The true d [N m] and Delta [rad/s^2] (``RigidBody.lumped_disturbance``) at ``t_s`` (a time, or K times)
        of states and applied torques, (3,) or (3, K). The plant is left as the step left it: it may memoize its
        last d(t) for the next step."""
        w = body_rates_rad_s
        plant = vars(self.plant)
        memo = dict(plant)
        try:
            dist = self.plant.disturbance_torque(t_s, w) + np.zeros_like(w)
            command = Command(torque_nm, np.zeros_like(w))  # applied torque: the plant's saturation changes nothing
            delta = self.plant.lumped_disturbance(VehicleState(euler_rad, w), command, t_s, dist)
        finally:
            plant.clear()
            plant.update(memo)
        return dist, delta

    def prepare_step(self) -> None:
        """Work of the next ``step`` that does not depend on the client (the rate loop's integral, the disturbance
        within the step); call it while waiting for a setpoint. Optional: ``step`` gives the same result without it."""
        self.rate_loop.prepare(self.state.body_rates_rad_s, self.dt_s)  # the integral, the next D term
        self.plant.prepare_disturbance(self.t_s, self.dt_s, self.state.body_rates_rad_s)  # d/J within the step

    def due_messages(self) -> list[int]:
        """Message ids due at the current step (HEARTBEAT and SYS_STATUS at 1 Hz sim time, then the streams)."""
        k = self.step_index - self._boot_step
        due = [MSG_HEARTBEAT, MSG_SYS_STATUS] if k % self._heartbeat_steps == 0 else []
        intervals = self.intervals_steps
        for msg_id in STREAMABLE:  # a loop, not a comprehension: this runs before every ATTITUDE
            n = intervals.get(msg_id)
            if n is None:
                continue
            if type(n) is int:
                if k % n == 0:
                    due.append(msg_id)
            elif math.floor(k / n) != math.floor((k - 1) / n):  # a fractional interval: its multiple was passed
                due.append(msg_id)
        return due

    @property
    def attitude_streaming(self) -> bool:
        """True when ATTITUDE or ATTITUDE_QUATERNION is streamed."""
        return self.lockstep_message is not None

    @property
    def lockstep_message(self) -> int | None:
        """The message the lockstep waits on: ATTITUDE if streamed, else ATTITUDE_QUATERNION if streamed, else None."""
        for msg_id in ATTITUDE_MESSAGES:
            if msg_id in self.intervals_steps:
                return msg_id
        return None
