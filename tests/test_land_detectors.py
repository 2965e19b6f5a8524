"""The flavours' land detectors, spool logic and PX4's hover-thrust estimator, pure (docs/mock.md "Height, ground
and flight phases"): PX4's MulticopterLandDetector (its three hystereses of LNDMC_TRIG_TIME / 3, the thrust
thresholds of each mode, the descent a climb-rate mode needs), ArduCopter's update_land_detector
(LAND_DETECTOR_TRIGGER_SEC, the maybe trigger, the throttle-out take-off), ArduPilot's arming delay and spool states,
and ZeroOrderHoverThrustEkf on a point mass."""

from __future__ import annotations

import math

import pytest

from sitl_mock.ardupilot import spool as sp
from sitl_mock.ardupilot.land_detector import FLOW_OF_CONTROL, LandDetector, LandInputs
from sitl_mock.px4.hover_thrust import HoverThrustEstimator, HteParams
from sitl_mock.px4.land_detector import (
    Hysteresis,
    LandDetectorInputs,
    LandDetectorParams,
    MulticopterLandDetector,
)

DT = 0.004


def px4_inputs(**kw) -> LandDetectorInputs:
    base = dict(
        armed=True,
        thrust=0.5,
        velocity_ned_m_s=(0.0, 0.0, 0.0),
        body_rates_rad_s=(0.0, 0.0, 0.0),
        specific_force_m_s2=9.81,
        dist_bottom_m=0.0,
        climb_rate_control=True,
        trajectory_vz_m_s=0.3,
    )
    base.update(kw)
    return LandDetectorInputs(**base)


def run_px4(det: MulticopterLandDetector, t0: float, seconds: float, inputs: LandDetectorInputs) -> list:
    out = []
    for k in range(round(seconds / DT)):
        out.append((t0 + (k + 1) * DT, det.update(t0 + (k + 1) * DT, inputs)))
    return out


def first_t(trace: list, field: str) -> float | None:
    return next((t for t, s in trace if getattr(s, field)), None)


def test_hysteresis_delays_only_the_rise():
    h = Hysteresis(False, 0.3)
    assert not h.update(True, 0.0) and not h.update(True, 0.296) and h.update(True, 0.3)
    assert not h.update(False, 0.304)  # true -> false at once
    assert not h.update(True, 0.31) and not h.update(False, 0.5) and not h.update(True, 0.6)  # a restart
    assert h.update(True, 0.9)


def test_px4_disarmed_is_landed_and_a_thrust_above_the_offboard_minimum_ends_it_at_once():
    det = MulticopterLandDetector()
    assert det.update(0.0, px4_inputs(armed=False)).landed
    offboard = dict(climb_rate_control=False, trajectory_vz_m_s=math.nan)
    trace = run_px4(det, 0.0, 1.0, px4_inputs(thrust=0.05, **offboard))
    assert all(s.landed and s.maybe_landed for _, s in trace)  # armed, idle: still landed
    # MPC_MANTHR_MIN + 0.01 = 0.09: above it, maybe landed (and with it landed) drop in the same cycle
    state = det.update(1.004, px4_inputs(thrust=0.095, **offboard))
    assert not state.maybe_landed and not state.landed and state.ground_contact


def test_px4_touchdown_goes_through_ground_contact_maybe_landed_and_landed_a_third_of_the_trigger_time_each():
    det = MulticopterLandDetector()
    run_px4(det, 0.0, 0.1, px4_inputs(thrust=0.6))  # climbing away: nothing holds
    assert not det.state.landed and not det.state.ground_contact
    # on the ground, the descent still asked, the thrust low (below 0.12 + 0.3 (0.5 - 0.12) = 0.234, above the
    # maybe-landed 0.158): ground contact after LNDMC_TRIG_TIME / 3, nothing more
    trace = run_px4(det, 0.1, 1.0, px4_inputs(thrust=0.2))
    assert first_t(trace, "ground_contact") == pytest.approx(0.1 + 1 / 3, abs=2 * DT + 1e-9)
    assert first_t(trace, "maybe_landed") is None
    trace = run_px4(det, 1.1, 2.0, px4_inputs(thrust=0.15))  # below 0.158: maybe landed, then landed
    assert first_t(trace, "maybe_landed") == pytest.approx(1.1 + 1 / 3, abs=2 * DT + 1e-9)
    assert first_t(trace, "landed") == pytest.approx(1.1 + 2 / 3, abs=3 * DT + 1e-9)


def test_px4_a_climb_rate_mode_needs_a_commanded_descent_and_stillness():
    det = MulticopterLandDetector()
    run_px4(det, 0.0, 0.1, px4_inputs(thrust=0.6))
    hovering = run_px4(det, 0.1, 2.0, px4_inputs(thrust=0.2, trajectory_vz_m_s=0.0))  # no descent asked
    assert first_t(hovering, "ground_contact") is None and not det.state.in_descend
    moving = run_px4(det, 2.1, 2.0, px4_inputs(thrust=0.1, velocity_ned_m_s=(0.0, 0.0, 0.3)))  # 0.3 > 0.25 m/s
    assert first_t(moving, "ground_contact") is None
    high = run_px4(det, 4.1, 2.0, px4_inputs(thrust=0.1, dist_bottom_m=1.5))  # the range sensor: 1.5 m up
    assert first_t(high, "ground_contact") is None
    rolling = run_px4(det, 6.1, 2.0, px4_inputs(thrust=0.1, body_rates_rad_s=(0.5, 0.0, 0.0)))  # 29 deg/s
    assert first_t(rolling, "ground_contact") is not None and first_t(rolling, "maybe_landed") is None


def test_px4_a_valid_hover_thrust_estimate_sets_the_thresholds():
    det = MulticopterLandDetector()
    run_px4(det, 0.0, 0.1, px4_inputs(thrust=0.6))
    # with a valid estimate of 0.4: low thrust below 0.12 + 0.6 (0.4 - 0.12) = 0.288 (0.234 without)
    with_estimate = run_px4(det, 0.1, 1.0, px4_inputs(thrust=0.27, hover_estimate=0.4))
    assert first_t(with_estimate, "ground_contact") is not None
    det = MulticopterLandDetector()
    run_px4(det, 0.0, 0.1, px4_inputs(thrust=0.6))
    assert first_t(run_px4(det, 0.1, 1.0, px4_inputs(thrust=0.27)), "ground_contact") is None


def test_px4_lndmc_z_vel_max_is_capped_as_px4_caps_it():
    det = MulticopterLandDetector()
    det.set_params(LandDetectorParams(z_vel_max_m_s=0.5, land_crawl_m_s=0.3, land_speed_m_s=0.7))
    assert det.params.z_vel_max_m_s == pytest.approx(0.25)


def ap_inputs(**kw) -> LandInputs:
    base = dict(
        armed=True,
        throttle_in=0.0,
        throttle_out=0.0,
        throttle_hover=0.4,
        spool_unlimited=True,
        taking_off=False,
        throttle_lower=True,
        accel_ef_m_s2=(0.0, 0.0, 0.0),
        vz_up_m_s=0.0,
        manual_throttle=False,
        throttle_zero=True,
        large_angle_request=False,
        angle_error_rad=0.0,
        descent_demanded=True,
        landing=True,
    )
    base.update(kw)
    return LandInputs(**base)


def test_ardupilot_lands_after_a_second_at_the_lower_throttle_limit_and_maybe_after_a_fifth():
    det = LandDetector(DT)
    det.set_land_complete(False)
    states = [det.update(ap_inputs()) for _ in range(round(1.2 / DT))]
    maybe = next(k for k, s in enumerate(states) if s.land_complete_maybe)
    landed = next(k for k, s in enumerate(states) if s.land_complete)
    assert maybe * DT == pytest.approx(0.2, abs=2 * DT) and landed * DT == pytest.approx(1.0, abs=2 * DT)
    det.set_land_complete(False)
    for _ in range(100):
        det.update(ap_inputs())
    det.update(ap_inputs(vz_up_m_s=-1.2))  # moving: the count starts again
    assert det.count_s == 0.0 and not det.land_complete_maybe
    for _ in range(round(0.6 / DT)):
        assert not det.update(ap_inputs(throttle_lower=False)).land_complete  # the throttle above its limit


def test_ardupilot_landed_a_throttle_out_above_half_the_hover_ends_the_landing_as_an_internal_error():
    det = LandDetector(DT)
    assert det.update(ap_inputs(armed=False)).land_complete
    kept = det.update(ap_inputs(throttle_out=0.19, throttle_in=0.19, throttle_lower=False))
    assert kept.land_complete and not kept.internal_error  # below MOT_THST_HOVER / 2 = 0.2
    spooling = det.update(ap_inputs(throttle_out=0.3, spool_unlimited=False, throttle_lower=False))
    assert spooling.land_complete  # not before THROTTLE_UNLIMITED
    taking_off = det.update(ap_inputs(throttle_out=0.3, taking_off=True, throttle_lower=False))
    assert taking_off.land_complete  # a mode's take-off clears it itself
    state = det.update(ap_inputs(throttle_out=0.3, throttle_lower=False))
    assert not state.land_complete and state.internal_error == FLOW_OF_CONTROL


def test_ardupilot_the_throttle_mix_stays_high_without_a_descent_and_blocks_the_landing():
    det = LandDetector(DT)
    det.set_land_complete(False)
    for _ in range(round(2.0 / DT)):
        det.update(ap_inputs(descent_demanded=False, throttle_in=0.5, throttle_out=0.5, landing=False))
    assert not det.throttle_mix_min and not det.land_complete
    det.update(ap_inputs())  # a descent asked, the throttle at 0: the mix in use is the minimum, at once
    assert det.throttle_mix_min


def test_ardupilot_motors_wait_the_arming_delay_then_idle_then_spool_up():
    s = sp.Spool()
    s.arm(0.0)
    t, seen = 0.0, {}
    for _ in range(round(4.0 / DT)):
        t += DT
        s.desired = sp.THROTTLE_UNLIMITED if t > 2.7 else sp.GROUND_IDLE  # as a mode asks, every loop
        seen.setdefault(s.update(t, DT, 0.5), t)
    assert seen[sp.SHUT_DOWN] < 0.01 and seen[sp.GROUND_IDLE] == pytest.approx(2.0, abs=2 * DT)  # ARMING_DELAY_SEC
    assert seen[sp.SPOOLING_UP] == pytest.approx(2.7 + (1 - 0.1 / 0.15) * 0.5, abs=2 * DT)  # from spin_arm/spin_min
    assert seen[sp.THROTTLE_UNLIMITED] == pytest.approx(seen[sp.SPOOLING_UP] + 0.25, abs=2 * DT)  # ceiling to 0.5
    for _ in range(round(1.0 / DT)):  # SPOOLING_DOWN 0.5 s, then the spin falls to MOT_SPIN_ARM
        t += DT
        s.desired = sp.GROUND_IDLE
        s.update(t, DT, 0.0)
    assert s.state == sp.GROUND_IDLE and s.idle_thrust() == pytest.approx(0.35 * 0.1 + 0.65 * 0.01, abs=1e-6)
    s.disarm()
    assert s.state == sp.SHUT_DOWN and s.idle_thrust() == 0.0


def test_px4_hover_thrust_estimate_converges_on_a_point_mass_and_becomes_valid():
    """A point mass of true hover thrust 0.42 flown at the thrust that holds it, plus a small vertical wobble; the
    estimate starts at MPC_THR_HOVER 0.5 and ends within 0.01 of 0.42, valid (variance < 0.001 for 2 s)."""
    hte = HoverThrustEstimator(HteParams(thr_hover=0.5))
    true_hover = 0.42
    valid_at = None
    for k in range(round(15.0 / DT)):
        t = k * DT
        thrust = true_hover * (1.0 + 0.05 * math.sin(2.0 * t))
        accel_up = 9.80665 * (thrust / true_hover - 1.0)
        hte.update(t, True, True, accel_up, thrust, (0.0, 0.1))
        if hte.valid and valid_at is None:
            valid_at = t
    assert hte.hover == pytest.approx(true_hover, abs=0.01) and hte.valid
    assert valid_at is not None and 2.0 < valid_at < 12.0
    hte.update(16.0, False, False, 0.0, 0.0, (0.0, 0.0))  # disarmed: back to MPC_THR_HOVER
    assert hte.hover == 0.5 and not hte.valid
