"""The autopilots' interfaces for the law's u (control/interface.py, docs/derivation.md section 7): built from the
parameters each autopilot serves, refusing what (M1) cannot fly, and the mapping's (M1), slew, (M2) and (M4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from funnelpilot.control.interface import (
    ARDUPILOT_PARAMS,
    PX4_PARAMS,
    SLEW_MARGIN,
    Interface,
    InterfaceError,
    butterworth2_delay_s,
    lowpass_s,
)
from funnelpilot.control.rate_mapping import body_rate_setpoint

T_R = (0.07, 0.07, 0.3)
LIMIT = tuple(math.radians(x) for x in (220.0, 220.0, 200.0))
H = 0.004


def px4(**params) -> Interface:
    return Interface.px4({**PX4_PARAMS, **params}, T_R, LIMIT, H, True)


def ardupilot(**params) -> Interface:
    return Interface.ardupilot({**ARDUPILOT_PARAMS, **params}, T_R, LIMIT, H, True)


def test_px4_lags_come_from_its_gyro_filter_and_yaw_torque_filter():
    i = px4()
    gyro = math.sqrt(2.0) / (2 * math.pi * 40.0)  # IMU_GYRO_CUTOFF's Butterworth: 5.6 ms
    yaw = 1.0 / (2 * math.pi * 2.0)  # MC_YAW_TQ_CUTOFF: 79.6 ms
    assert i.lags_s == ((gyro + H,) * 3, (0.0, 0.0, yaw))
    assert i.lag_total_s == pytest.approx((gyro + H, gyro + H, gyro + H + yaw))
    assert i.slew_rad_s2 is None and i.tilt_compensation and i.rate_limit_rad_s == LIMIT
    assert px4(MC_YAW_TQ_CUTOFF=0.0).lags_s[1] == (0.0, 0.0, 0.0)  # the filter off: no lag
    assert px4(IMU_GYRO_CUTOFF=80.0).lags_s[0][0] == pytest.approx(gyro / 2 + H)
    assert any("MC_YAW_TQ_CUTOFF 2 Hz" in s for s in i.sources)


def test_ardupilot_lags_slew_rate_limits_and_angle_boost_come_from_its_parameters():
    i = ardupilot()
    common = butterworth2_delay_s(20.0) + H + lowpass_s(20.0)  # INS_GYRO_FILTER, one period, FLTT
    assert i.lags_s == ((common,) * 3, (0.0, 0.0, lowpass_s(2.5)))  # FLTE: 0 on roll and pitch, 2.5 Hz on yaw
    assert i.slew_rad_s2 == pytest.approx(tuple(SLEW_MARGIN * math.radians(x) for x in (1100.0, 1100.0, 270.0)))
    assert not i.tilt_compensation  # ATC_ANGLE_BOOST 1: ArduPilot divides by the tilt
    assert ardupilot(ATC_ANGLE_BOOST=0.0).tilt_compensation
    assert ardupilot(ATC_ACCEL_Y_MAX=0.0).slew_rad_s2[2] == math.inf  # 0: no limit
    assert ardupilot(ATC_RATE_Y_MAX=90.0).rate_limit_rad_s == pytest.approx((*LIMIT[:2], math.radians(90.0)))
    assert ardupilot(ATC_RATE_R_MAX=500.0).rate_limit_rad_s == LIMIT  # above the client's own: the client's
    assert ardupilot(ATC_RAT_YAW_FLTE=0.0).lags_s[1] == (0.0, 0.0, 0.0)


def test_combinations_the_mapping_cannot_fly_are_refused_naming_the_parameter():
    with pytest.raises(InterfaceError, match=r"ATC_RATE_FF_ENAB = 0: .*set ATC_RATE_FF_ENAB to 1"):
        ardupilot(ATC_RATE_FF_ENAB=0.0)
    with pytest.raises(InterfaceError, match=r"INS_GYRO_FILTER = -1\.0: the mapping needs a finite value >= 0"):
        ardupilot(INS_GYRO_FILTER=-1.0)
    with pytest.raises(InterfaceError, match=r"MC_YAW_TQ_CUTOFF = nan"):
        px4(MC_YAW_TQ_CUTOFF=math.nan)
    with pytest.raises(InterfaceError, match="no interface for autopilot 'apm'"):
        Interface.from_params("apm", {}, T_R, LIMIT, H)


def test_px4_mapping_is_m1_and_m2_with_the_usde_fed_the_lagged_u():
    """No slew on PX4: the setpoint and u_applied are body_rate_setpoint's; the USDE's u is u_applied through the
    first-order lags in series, advanced exactly: its step response is the cascade's."""
    m = px4().mapping()
    euler, rates = np.array((0.1, -0.05, 0.3)), np.array((0.2, -0.1, 0.05))
    u = np.array((3.0, -2.0, 1.0))
    w_sp, u_applied, u_l = m.setpoint(euler, rates, u, H)
    w_ref, u_ref = body_rate_setpoint(euler, rates, u, T_R, LIMIT)
    np.testing.assert_array_equal(w_sp, w_ref)
    np.testing.assert_array_equal(u_applied, u_ref)
    # one step of the cascade from rest: stage 1 takes (1 - a1) u, stage 2 (1 - a2) of that
    tau1 = px4().lags_s[0]
    tau2 = px4().lags_s[1]
    a1 = np.exp(-H / np.array(tau1))
    a2 = np.array([math.exp(-H / t) if t > 0 else 0.0 for t in tau2])
    np.testing.assert_allclose(u_l, (1 - a2) * (1 - a1) * u_applied, rtol=1e-12)
    for _ in range(3000):  # 12 s: settled (DC gain 1)
        _, u_applied, u_l = m.setpoint(euler, rates, u, H)
    np.testing.assert_allclose(u_l, u_applied, rtol=1e-9)
    m.reset()
    assert m.setpoint(euler, rates, np.zeros(3), H)[2].tolist() == [0.0, 0.0, 0.0]


def test_ardupilot_mapping_slews_its_setpoint_so_that_arducopters_shaper_passes_it():
    """A setpoint jump larger than SLEW_MARGIN ATC_ACCEL_*_MAX h is slewed (from zero, the neutral setpoint sent
    before engaging); u_applied is then (M2) of the slewed setpoint, with T_r."""
    i = ardupilot()
    m = i.mapping()
    euler, rates = np.zeros(3), np.zeros(3)
    u = np.array((200.0, -200.0, 100.0))  # rad/s^2: far beyond the shaper's slew
    w_sp, u_applied, _ = m.setpoint(euler, rates, u, H)
    step = np.array(i.slew_rad_s2) * H
    np.testing.assert_allclose(w_sp, step * np.sign(u), rtol=1e-12)
    np.testing.assert_allclose(u_applied, w_sp / np.array(T_R), rtol=1e-12)  # level: Gamma = I
    w_next, _, _ = m.setpoint(euler, rates, u, H)
    np.testing.assert_allclose(w_next - w_sp, step * np.sign(u), rtol=1e-12)
    small = np.array((0.1, 0.1, 0.05))  # within the slew (yaw: 0.3 x 0.05 < 0.9 x 4.71 x 0.004): (M1) as it is
    m2 = i.mapping()
    w_small, u_small, _ = m2.setpoint(euler, rates, small, H)
    np.testing.assert_allclose(w_small, np.array(T_R) * small, rtol=1e-12)
    np.testing.assert_array_equal(u_small, small)
