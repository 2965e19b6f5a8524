"""The PX4 parameters the mock serves and reads, with PX4 v1.17's names, defaults, ranges and units (from the
modules' ``params.c`` / ``module.yaml``, named per parameter)."""

from __future__ import annotations

from sitl_mock.params import Param, integer, real
from sitl_mock.px4.modes import PX4_OFFBOARD_LOSS_MODES

#: MC_ROLLRATE_MAX / MC_PITCHRATE_MAX / MC_YAWRATE_MAX maximum [deg/s]; the mock reads 0 as this too (the limit of
#: PX4's attitude loop output; body-rate setpoints are not limited by it).
HARD_RATE_LIMIT_DEG_S = 1800.0


def px4_params(rate_limit_deg_s: tuple[float, float, float], hover_thrust: float) -> tuple[Param, ...]:
    """The declarations; MC_*RATE_MAX start at ``rate_limit_deg_s`` (the config's ``offboard.rate_limit_deg_s``,
    PX4's own 220/220/200 by default) and MPC_THR_HOVER at ``hover_thrust``."""
    roll, pitch, yaw = rate_limit_deg_s
    return (
        real("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "s", "commander_params.c: offboard loss timeout"),
        integer("COM_OBL_RC_ACT", 0, 0, max(PX4_OFFBOARD_LOSS_MODES), "", "commander_params.c: offboard loss action"),
        real("MC_ROLLRATE_MAX", roll, 0.0, HARD_RATE_LIMIT_DEG_S, "deg/s", "mc_att_control_params.c"),
        real("MC_PITCHRATE_MAX", pitch, 0.0, HARD_RATE_LIMIT_DEG_S, "deg/s", "mc_att_control_params.c"),
        real("MC_YAWRATE_MAX", yaw, 0.0, HARD_RATE_LIMIT_DEG_S, "deg/s", "mc_att_control_params.c"),
        real("MPC_THR_HOVER", hover_thrust, 0.0, 1.0, "", "mc_pos_control_params.c: hover thrust"),
    )
