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
    )
