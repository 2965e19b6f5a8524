"""The PX4 parameters the mock serves and reads, with PX4 v1.17's names, defaults, ranges and units (from the
modules' ``params.c`` / ``module.yaml``, named per parameter). Where PX4 gives no maximum, the mock takes a
generous one (noted "mock")."""

from __future__ import annotations

from sitl_mock.params import Param, integer, real
from sitl_mock.px4.modes import PX4_OFFBOARD_LOSS_MODES
from sitl_mock.settings import MockSettings

#: MC_ROLLRATE_MAX / MC_PITCHRATE_MAX / MC_YAWRATE_MAX maximum [deg/s]; the mock reads 0 as this too (the limit of
#: PX4's attitude loop output; body-rate setpoints are not limited by it).
HARD_RATE_LIMIT_DEG_S = 1800.0

_RATE_SRC = "mc_rate_control_params.c"
_ATT_SRC = "mc_att_control_params.c"


def _rate_pid(axis: str, short: str, i: int, gains: dict, p_max: float) -> tuple[Param, ...]:
    """MC_<axis>RATE_P/I/D/FF/K and MC_<short>_INT_LIM; boot values from the mock's ``rate_gains``."""
    pre = f"MC_{axis}RATE_"
    return (
        real(pre + "P", gains["p"][i], 0.0, p_max, "", f"{_RATE_SRC}: rate P (rate error [rad/s] to torque)"),
        real(pre + "I", gains["i"][i], 0.0, 10.0, "", f"{_RATE_SRC}: rate I (max: mock)"),
        real(pre + "D", gains["d"][i], 0.0, 0.1, "", f"{_RATE_SRC}: rate D on the angular acceleration (max: mock)"),
        real(pre + "FF", gains["ff"][i], 0.0, 1.0, "", f"{_RATE_SRC}: rate feed-forward (max: mock)"),
        real(pre + "K", 1.0, 0.01, 5.0, "", f"{_RATE_SRC}: ideal-form gain on P, I and D"),
        real(f"MC_{short}_INT_LIM", gains["int_limit"][i], 0.0, 1.0, "", f"{_RATE_SRC}: integrator limit"),
    )


def px4_params(settings: MockSettings) -> tuple[Param, ...]:
    """The declarations; MC_*RATE_MAX start at ``offboard.rate_limit_deg_s`` (PX4's own 220/220/200 by default),
    MPC_THR_HOVER at ``offboard.hover_thrust``, the rate gains at ``mock.rate_gains`` (PX4's defaults by
    default)."""
    roll, pitch, yaw = settings.rate_limit_deg_s
    g = settings.rate_gains
    return (
        real("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "s", "commander_params.c: offboard loss timeout"),
        integer("COM_OBL_RC_ACT", 0, 0, max(PX4_OFFBOARD_LOSS_MODES), "", "commander_params.c: offboard loss action"),
        *_rate_pid("ROLL", "RR", 0, g, 0.5),
        *_rate_pid("PITCH", "PR", 1, g, 0.6),
        *_rate_pid("YAW", "YR", 2, g, 0.6),
        real("MC_YAW_TQ_CUTOFF", 2.0, 0.0, 10.0, "Hz", f"{_RATE_SRC}: yaw torque low-pass (0: off)"),
        real("MC_ROLL_P", 4.0, 0.0, 12.0, "1/s", f"{_ATT_SRC}: roll angle P"),
        real("MC_PITCH_P", 4.0, 0.0, 12.0, "1/s", f"{_ATT_SRC}: pitch angle P"),
        real("MC_YAW_P", 2.8, 0.0, 5.0, "1/s", f"{_ATT_SRC}: yaw angle P"),
        real("MC_YAW_WEIGHT", 0.4, 0.0, 1.0, "", f"{_ATT_SRC}: yaw weight of the attitude error"),
        real("MC_ROLLRATE_MAX", roll, 0.0, HARD_RATE_LIMIT_DEG_S, "deg/s", f"{_ATT_SRC}: attitude loop output limit"),
        real("MC_PITCHRATE_MAX", pitch, 0.0, HARD_RATE_LIMIT_DEG_S, "deg/s", f"{_ATT_SRC}: attitude loop output limit"),
        real("MC_YAWRATE_MAX", yaw, 0.0, HARD_RATE_LIMIT_DEG_S, "deg/s", f"{_ATT_SRC}: attitude loop output limit"),
        real("IMU_GYRO_CUTOFF", 40.0, 0.0, 1000.0, "Hz", "sensors: gyro low-pass, 2nd-order Butterworth (0: off)"),
        real("IMU_DGYRO_CUTOFF", 20.0, 0.0, 1000.0, "Hz", "sensors: angular acceleration low-pass (0: off)"),
        real("MPC_THR_HOVER", settings.hover_thrust, 0.0, 1.0, "", "mc_pos_control_params.c: hover thrust"),
        *_position_params(),
    )


_POS = "mc_pos_control"
_LND = "land_detector_params_mc.c"
_COM = "commander_params.c"


def _position_params() -> tuple[Param, ...]:
    """The position controller's, the flight tasks', the land detector's and Commander's take-off and auto-disarm
    parameters (PX4 v1.17 defaults and ranges; a range PX4 leaves open is the mock's, noted "mock")."""
    return (
        real("MPC_THR_MIN", 0.12, 0.05, 0.5, "", f"{_POS}: minimum collective thrust in flight"),
        real("MPC_THR_MAX", 1.0, 0.0, 1.0, "", f"{_POS}: maximum collective thrust"),
        real("MPC_MANTHR_MIN", 0.08, 0.0, 1.0, "", f"{_POS}: minimum manual thrust (land detector)"),
        real("MPC_XY_P", 0.95, 0.0, 2.0, "1/s", f"{_POS}: horizontal position P"),
        real("MPC_Z_P", 1.0, 0.1, 1.5, "1/s", f"{_POS}: vertical position P"),
        real("MPC_XY_VEL_P_ACC", 1.8, 1.2, 5.0, "1/s", f"{_POS}: horizontal velocity P"),
        real("MPC_XY_VEL_I_ACC", 0.4, 0.0, 60.0, "1/s^2", f"{_POS}: horizontal velocity I"),
        real("MPC_XY_VEL_D_ACC", 0.2, 0.1, 2.0, "", f"{_POS}: horizontal velocity D"),
        real("MPC_Z_VEL_P_ACC", 4.0, 2.0, 15.0, "1/s", f"{_POS}: vertical velocity P"),
        real("MPC_Z_VEL_I_ACC", 2.0, 0.2, 3.0, "1/s^2", f"{_POS}: vertical velocity I"),
        real("MPC_Z_VEL_D_ACC", 0.0, 0.0, 2.0, "", f"{_POS}: vertical velocity D"),
        real("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0, "m/s", f"{_POS}: horizontal velocity limit"),
        real("MPC_XY_CRUISE", 5.0, 3.0, 20.0, "m/s", f"{_POS}: horizontal speed in the auto modes"),
        real("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "m/s", f"{_POS}: climb rate limit"),
        real("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, "m/s", f"{_POS}: descent rate limit"),
        real("MPC_Z_V_AUTO_UP", 3.0, 0.5, 8.0, "m/s", f"{_POS}: climb rate in the auto modes"),
        real("MPC_Z_V_AUTO_DN", 1.5, 0.5, 4.0, "m/s", f"{_POS}: descent rate in the auto modes"),
        real("MPC_ACC_HOR", 3.0, 2.0, 15.0, "m/s^2", f"{_POS}: horizontal acceleration in the auto modes"),
        real("MPC_ACC_UP_MAX", 4.0, 2.0, 15.0, "m/s^2", f"{_POS}: upward acceleration limit"),
        real("MPC_ACC_DOWN_MAX", 3.0, 2.0, 15.0, "m/s^2", f"{_POS}: downward acceleration limit"),
        real("MPC_JERK_AUTO", 4.0, 1.0, 80.0, "m/s^3", f"{_POS}: jerk limit in the auto modes"),
        real("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, "deg", f"{_POS}: tilt limit in flight"),
        real("MPC_TILTMAX_LND", 12.0, 5.0, 89.0, "deg", f"{_POS}: tilt limit before the take-off is over"),
        integer("MPC_ACC_DECOUPLE", 1, 0, 1, "", f"{_POS}: tilt from the horizontal acceleration only"),
        real("MPC_TKO_SPEED", 1.5, 1.0, 5.0, "m/s", f"{_POS}: take-off climb rate"),
        real("MPC_TKO_RAMP_T", 3.0, 0.0, 5.0, "s", f"{_POS}: take-off ramp time"),
        real("MPC_LAND_SPEED", 0.7, 0.6, 4.0, "m/s", f"{_POS}: landing descent rate (max: mock)"),
        real("MPC_LAND_CRWL", 0.3, 0.1, 4.0, "m/s", f"{_POS}: descent rate below MPC_LAND_ALT3 (max: mock)"),
        real("MPC_LAND_ALT1", 10.0, 0.0, 122.0, "m", f"{_POS}: above it descend at MPC_Z_VEL_MAX_DN"),
        real("MPC_LAND_ALT2", 5.0, 0.0, 122.0, "m", f"{_POS}: below it descend at MPC_LAND_SPEED"),
        real("MPC_LAND_ALT3", 1.0, 0.0, 122.0, "m", f"{_POS}: below it (range sensor) descend at MPC_LAND_CRWL"),
        real("MIS_TAKEOFF_ALT", 2.5, 0.0, 1000.0, "m", "navigator: default take-off height (max: mock)"),
        real("NAV_MC_ALT_RAD", 0.8, 0.05, 200.0, "m", "navigator: height acceptance radius"),
        real("LNDMC_TRIG_TIME", 1.0, 0.1, 10.0, "s", f"{_LND}: land detector trigger time"),
        real("LNDMC_Z_VEL_MAX", 0.25, 0.0, 10.0, "m/s", f"{_LND}: vertical speed limit when landed (max: mock)"),
        real("LNDMC_XY_VEL_MAX", 1.5, 0.0, 10.0, "m/s", f"{_LND}: horizontal speed limit when landed (mock)"),
        real("LNDMC_ROT_MAX", 20.0, 0.0, 360.0, "deg/s", f"{_LND}: rotation rate limit when landed (mock)"),
        integer("MPC_USE_HTE", 1, 0, 1, "", f"{_POS}: fly the hover-thrust estimate"),
        real("HTE_HT_NOISE", 0.0036, 0.0001, 1.0, "1/s", "mc_hover_thrust_estimator: hover thrust process noise"),
        real("HTE_ACC_GATE", 3.0, 1.0, 10.0, "SD", "mc_hover_thrust_estimator: acceleration innovation gate"),
        real("HTE_HT_ERR_INIT", 0.1, 0.0, 1.0, "", "mc_hover_thrust_estimator: initial hover thrust uncertainty"),
        real("HTE_VXY_THR", 10.0, 1.0, 20.0, "m/s", "mc_hover_thrust_estimator: horizontal speed noise threshold"),
        real("HTE_VZ_THR", 2.0, 1.0, 10.0, "m/s", "mc_hover_thrust_estimator: vertical speed noise threshold"),
        real("HTE_THR_RANGE", 0.2, 0.01, 0.4, "", "mc_hover_thrust_estimator: range about MPC_THR_HOVER"),
        real("COM_SPOOLUP_TIME", 1.0, 0.0, 30.0, "s", f"{_COM}: spool-up time after arming"),
        real("COM_DISARM_LAND", 2.0, -1.0, 60.0, "s", f"{_COM}: auto-disarm after landing (<= 0: off; range: mock)"),
        real("COM_DISARM_PRFLT", 10.0, -1.0, 60.0, "s", f"{_COM}: auto-disarm before take-off (<= 0: off; mock)"),
    )
