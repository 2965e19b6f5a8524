"""The mock's ArduPilot flavour against ArduCopter 4.5's GUIDED path (AC_AttitudeControl, AC_PID, the mixer), each
rule on the pure vehicle, as ``docs/mock.md`` states it. Numbers in the asserts are worked out from the source's
formulas in the comments, not read off the mock."""

from __future__ import annotations

import math

import numpy as np
import pytest

from funnelpilot.config import load_config
from funnelpilot.vehicle.kinematics import euler_to_quaternion
from sitl_mock.airframe import FRAMES
from sitl_mock.ardupilot.attitude_control import (
    ang_vel_limit,
    inv_sqrt_controller,
    shape_angle,
    shape_rate,
    sqrt_controller,
)
from sitl_mock.ardupilot.motors import boosted_throttle, mix
from sitl_mock.ardupilot.rate_control import RatePid
from sitl_mock.filters import lowpass_alpha
from sitl_mock.protocol import MAV_RESULT_ACCEPTED
from sitl_mock.settings import ARDUPILOT, settings_from_config
from sitl_mock.vehicle import MockVehicle

GUIDED_NOGPS, RATES_ONLY, DT = 20, 128, 0.004
ACCEL_R = math.radians(1100.0)  #: ATC_ACCEL_R_MAX 110000 cdeg/s^2 [rad/s^2]
ACCEL_Y = math.radians(270.0)  #: ATC_ACCEL_Y_MAX 27000 cdeg/s^2


@pytest.fixture(scope="module")
def calm_cfg():
    cfg = load_config(None)
    cfg["scenario"]["disturbance"] = None
    return cfg


def guided(cfg, **overrides) -> MockVehicle:
    v = MockVehicle(settings_from_config(cfg, ARDUPILOT, armed_at_boot=True, **overrides))
    assert v.command(176, (1, GUIDED_NOGPS, 0)) == MAV_RESULT_ACCEPTED
    return v


def fly(v: MockVehicle, steps: int, rates=(0.0, 0.0, 0.0), mask=RATES_ONLY, q=(1.0, 0.0, 0.0, 0.0), thrust=0.5):
    for _ in range(steps):
        assert v.set_attitude_target(mask, q, rates, thrust)
        v.step()


# --------------------------------------------------------------------------------- AP_Math control primitives


def test_sqrt_controller_and_its_inverse():
    # linear within a/p^2, then sqrt(2 a (|e| - a/(2 p^2))), never more than |e|/dt
    assert sqrt_controller(0.01, 4.5, 9.6, 0.0) == pytest.approx(0.045)
    assert sqrt_controller(1.0, 4.5, 9.6, 0.0) == pytest.approx(math.sqrt(2 * 9.6 * (1.0 - 9.6 / 4.5**2 / 2)))
    assert sqrt_controller(-1.0, 4.5, 9.6, 0.0) == pytest.approx(-math.sqrt(2 * 9.6 * (1.0 - 9.6 / 4.5**2 / 2)))
    assert sqrt_controller(0.5, 0.0, 2.0, 0.0) == pytest.approx(math.sqrt(2.0))
    assert sqrt_controller(1e-4, 4.5, 0.0, 0.0025) == pytest.approx(4.5e-4)
    assert sqrt_controller(1e-4, 500.0, 0.0, 0.0025) == pytest.approx(1e-4 / 0.0025)  # the one-step bound
    for e in (0.01, 0.3, 1.0, 2.0):  # inv_sqrt_controller gives back the error of an output
        assert inv_sqrt_controller(sqrt_controller(e, 4.5, 2.094, 0.0), 4.5, 2.094) == pytest.approx(e)


def test_rate_shaping_slews_by_the_acceleration_limit():
    # input_shaping_ang_vel with tc 0: a pure slew limit of a dt per step; tc > 0 first moves a first-order step
    assert shape_rate(0.0, 1.0, ACCEL_R, DT, 0.0) == pytest.approx(ACCEL_R * DT)
    assert shape_rate(0.0, 0.01, ACCEL_R, DT, 0.0) == 0.01
    assert shape_rate(0.0, 1.0, 0.0, DT, 0.0) == 1.0  # 0: no limit
    assert shape_rate(0.0, 1.0, 0.0, DT, 0.1) == pytest.approx(DT / 0.1)
    # input_shaping_angle: the desired rate plus sqrt_controller(error, 1/tc, a), clipped, then slewed
    assert shape_angle(0.001, 0.15, ACCEL_R, 0.0, 0.0, 0.0, DT) == pytest.approx(0.001 / 0.15)
    assert shape_angle(0.5, 0.15, ACCEL_R, 0.0, 0.2, 0.0, DT) == pytest.approx(ACCEL_R * DT)
    assert ang_vel_limit((5.0, -5.0, 5.0), 0.0, 0.0, 0.0) == (5.0, -5.0, 5.0)
    assert ang_vel_limit((5.0, -5.0, 5.0), 1.0, 0.0, 2.0) == (1.0, -5.0, 2.0)
    assert ang_vel_limit((3.0, -4.0, 0.0), 1.0, 1.0, 0.0) == pytest.approx((0.6, -0.8, 0.0))


# ------------------------------------------------------------------------------ input_rate_bf_roll_pitch_yaw


def test_guided_body_rates_are_slewed_then_integrated_into_the_attitude_target(calm_cfg):
    """The shaped rate omega_t climbs by ATC_ACCEL_*_MAX dt a step towards the command (ATTITUDE_TARGET reports
    it), and q_t integrates it: a rate the vehicle does not fly stays as attitude error."""
    v = guided(calm_cfg)
    fly(v, 1, (1.0, 0.0, 1.0))
    mask, q, rates, _ = v.autopilot.target_report(v)
    assert mask == 0 and rates[0] == pytest.approx(ACCEL_R * DT) and rates[2] == pytest.approx(ACCEL_Y * DT)
    fly(v, 39, (1.0, 0.0, 1.0))
    rates = v.autopilot.target_report(v)[2]
    assert rates[0] == pytest.approx(1.0) and rates[2] == pytest.approx(40 * ACCEL_Y * DT)  # yaw still slewing
    fly(v, 21, (1.0, 0.0, 1.0))
    # the target advanced by the shaped rates: roll by the ramp's area plus 1 rad/s since
    ramp = 1.0 / (ACCEL_R * DT)  # steps to reach 1 rad/s
    expected_roll = DT * (sum(min((k + 1) * ACCEL_R * DT, 1.0) for k in range(61)))
    roll_t = math.atan2(2 * (q[0] * q[1] + q[2] * q[3]), 1 - 2 * (q[1] ** 2 + q[2] ** 2))
    assert ramp < 61 and v.autopilot.target_report(v)[1] != q
    q_t = v.autopilot.target_report(v)[1]
    roll_t = math.atan2(2 * (q_t[0] * q_t[1] + q_t[2] * q_t[3]), 1 - 2 * (q_t[1] ** 2 + q_t[2] ** 2))
    assert roll_t == pytest.approx(expected_roll, rel=0.02)  # (the yaw turning meanwhile couples a little)


def test_partial_rate_mask_flies_the_ignored_axes_at_zero_and_throttle_ignore_drops(calm_cfg):
    """GCS_Mavlink.cpp: an ignored rate axis is 0 (Copter 4.5 takes the others); THROTTLE_IGNORE drops it."""
    v = guided(calm_cfg)
    assert v.set_attitude_target(RATES_ONLY | 1, (1, 0, 0, 0), (0.5, 0.3, 0.0), 0.5) is True
    assert v.target.body_rates_rad_s.tolist() == [0.0, 0.3, 0.0]
    assert v.set_attitude_target(RATES_ONLY | 64, (1, 0, 0, 0), (0.5, 0.3, 0.0), 0.5) is False
    v.custom_mode = 0  # STABILIZE: not a guided mode
    assert v.set_attitude_target(RATES_ONLY, (1, 0, 0, 0), (0.5, 0.3, 0.0), 0.5) is False


def test_heading_error_is_clipped_to_45_degrees(calm_cfg):
    """thrust_heading_rotation_angles: a yaw the vehicle cannot follow keeps at most 45 deg of heading error (the
    target is moved); the yaw rate demand is then the sqrt controller's of 45 deg plus the feed-forward."""
    v = guided(calm_cfg, params={"ATC_ACCEL_Y_MAX": 0.0})
    v.plant.torque_per_unit_nm = 0.0  # the vehicle cannot turn at all
    v.plant._gain = (0.0, 0.0, 0.0)
    fly(v, 400, (0.0, 0.0, 3.0))  # 1.6 s of 3 rad/s: 4.8 rad asked
    body_yaw = float(v.state.euler_rad[2])
    q_t = v.autopilot.attitude_control.attitude_target
    yaw_t = math.atan2(2 * (q_t[0] * q_t[3] + q_t[1] * q_t[2]), 1 - 2 * (q_t[2] ** 2 + q_t[3] ** 2))
    assert abs(body_yaw) < 1e-9
    # the clip holds the error at 45 deg before this step's 3 rad/s x dt is integrated
    assert yaw_t == pytest.approx(math.radians(45.0) + 3.0 * DT, abs=1e-6)


def test_yaw_feed_forward_fades_above_30_degrees_of_tilt_error(calm_cfg):
    """attitude_controller_run_quat: with more than 60 deg of thrust-vector error the yaw demand is the measured
    yaw rate (no yaw correction, no feed-forward)."""
    v = guided(calm_cfg)
    v.state = type(v.state)(np.array((1.2, 0.0, 0.0)), np.array((0.0, 0.0, 0.25)))  # rolled 69 deg, yawing
    v.autopilot.reset(type(v.state)(np.zeros(3), np.zeros(3)))  # the target level
    fly(v, 1, (0.0, 0.0, 1.0))
    ac = v.autopilot.attitude_control
    assert ac.thrust_error_angle > math.radians(60.0)
    assert ac.rate_demand[2] == pytest.approx(ac.gyro_f[2], abs=1e-12) and abs(ac.gyro_f[2]) > 0.1


# ------------------------------------------------------------------------------------------------- AC_PID


def test_ac_pid_uses_the_previous_filtered_target_and_filters_the_error():
    """update_all: error = target_f(previous) - gyro, then the target and error filters; D on the filtered
    error; I grows only towards zero while the motors report the axis limited."""
    pid = RatePid()
    pid.p, pid.i, pid.d, pid.imax, pid.flt_t, pid.flt_e, pid.flt_d = 0.135, 0.135, 0.0036, 0.5, 20.0, 0.0, 20.0
    out0 = pid.update(1.0, 0.0, DT, False)  # the first sample after a reset: target_f = 1, error_f = 1
    assert out0 == pytest.approx(0.135 * 1.0 + 0.135 * 1.0 * DT)
    a_t = lowpass_alpha(DT, 20.0)
    out1 = pid.update(0.0, 0.5, DT, False)  # error = 1 (old target) - 0.5, then target_f moves towards 0
    assert pid.target == pytest.approx(1.0 - a_t) and pid.error == pytest.approx(0.5)
    d = lowpass_alpha(DT, 20.0) * (0.5 - 1.0) / DT
    assert out1 == pytest.approx(0.135 * 0.5 + 0.0036 * d + 0.135 * DT * 1.5)
    before = pid.integrator
    pid.update(2.0, 0.0, DT, True)  # limited, error > 0 and I > 0: I does not grow
    assert pid.integrator == before
    yaw = RatePid()
    yaw.p, yaw.i, yaw.imax, yaw.flt_t, yaw.flt_e, yaw.flt_d = 0.18, 0.018, 0.5, 20.0, 2.5, 20.0
    yaw.update(0.0, 0.0, DT, False)
    yaw.update(1.0, 0.0, DT, False)
    yaw.update(1.0, 0.0, DT, False)  # the 2.5 Hz error filter: the error builds slowly
    assert yaw.error < 0.1


# --------------------------------------------------------------------------------------------------- motors


def test_mixer_gives_yaw_only_the_room_roll_and_pitch_leave():
    """output_armed_stabilizing on the '+' quad: yaw is clipped to the room left at the average-throttle point
    (limit.yaw), never below MOT_YAW_HEADROOM; roll and pitch are scaled only when they do not fit."""
    cols = FRAMES["+"]
    motors, limited = mix(cols, (0.0, 0.0, 0.2), 0.4, 0.4, 200.0)
    assert limited == (False, False, False) and motors == pytest.approx((0.5, 0.5, 0.3, 0.3))
    motors, limited = mix(cols, (0.0, 0.0, 2.0), 0.4, 0.4, 200.0)
    assert limited[2] and min(motors) == pytest.approx(0.0, abs=1e-12)  # the CW pair reaches 0
    motors, limited = mix(cols, (0.6, 0.0, 2.0), 0.4, 0.4, 200.0)
    assert limited[2] and (motors[1] - motors[0]) == pytest.approx(0.6)  # roll kept whole, yaw what is left
    motors, limited = mix(cols, (3.0, 0.0, 0.0), 0.4, 0.4, 200.0)
    assert limited == (True, True, True) and max(motors) <= 1.0 + 1e-12 and min(motors) >= -1e-12
    q = tuple(euler_to_quaternion(np.array((math.radians(30.0), 0.0, 0.0))).tolist())
    assert boosted_throttle(0.4, q, True) == pytest.approx(0.4 / math.cos(math.radians(30.0)))
    assert boosted_throttle(0.4, q, False) == 0.4


def test_limited_yaw_freezes_the_yaw_integrator_growth(calm_cfg):
    """The mixer's limit.yaw reaches the yaw PID: while a yaw the motors cannot give is asked, its I term does
    not grow further in that direction."""
    v = guided(calm_cfg, params={"ATC_ACCEL_Y_MAX": 0.0})
    fly(v, 25, (0.0, 0.0, 30.0))
    ac = v.autopilot.attitude_control
    assert ac.limited[2]
    integ = ac.rate.pids[2].integrator
    fly(v, 5, (0.0, 0.0, 30.0))
    assert ac.limited[2] and ac.rate.pids[2].integrator <= integ + 1e-12


# --------------------------------------------------------------------------------------------- the timeout


def test_guided_timeout_levels_the_vehicle_at_the_target_yaw(calm_cfg):
    """angle_control_run: after GUID_TIMEOUT without a setpoint the attitude becomes level at the attitude
    target's yaw through input_quaternion, the thrust the hover thrust; a setpoint brings the rates back."""
    v = guided(calm_cfg, params={"GUID_TIMEOUT": 0.5})
    fly(v, 150, (0.6, -0.4, 0.5))
    roll, pitch, _ = v.state.euler_rad
    assert roll > 0.3 and pitch < -0.2
    for _ in range(round(0.45 / DT)):
        v.step()
    assert not any("guided timeout" in e for e in v.events)
    for _ in range(round(3.0 / DT)):
        v.step()
    assert any("guided timeout" in e for e in v.events) and v.custom_mode == GUIDED_NOGPS
    roll, pitch, yaw = v.state.euler_rad
    q_t = v.autopilot.attitude_control.attitude_target
    yaw_t = math.atan2(2 * (q_t[0] * q_t[3] + q_t[1] * q_t[2]), 1 - 2 * (q_t[2] ** 2 + q_t[3] ** 2))
    assert abs(roll) < 0.01 and abs(pitch) < 0.01 and yaw == pytest.approx(yaw_t, abs=0.03)
    assert v.thrust == pytest.approx(v.param("MOT_THST_HOVER"))
    assert v.autopilot.target_report(v)[0] == 0
    fly(v, 1, (0.2, 0.0, 0.0))
    assert v.autopilot.target_report(v)[2][0] == pytest.approx(ACCEL_R * DT)  # slewing towards 0.2 again
