"""The flavours' position controllers, pure, on a point mass in these tests (the package has one physics; these
tests integrate z'' = g (T cos(tilt) / h_true - 1) themselves): PX4's PositionControl, TakeoffHandling and the
flight task's trajectory; ArduPilot's AC_PosControl shaping and z controller, and the pilot's climb rate the SITL's
RC gives. docs/mock.md "Height, ground and flight phases"."""

from __future__ import annotations

import math

import pytest

from sitl_mock.ardupilot.flight_modes import pilot_climb_rate
from sitl_mock.ardupilot.pos_control import PosControlParams, XYController, ZController, thrust_attitude
from sitl_mock.ardupilot.shaping import shape_pos_vel_accel, shape_vel_accel, update_pos_vel_accel
from sitl_mock.px4.position_control import (
    FLIGHT,
    RAMPUP,
    READY_FOR_TAKEOFF,
    SPOOLUP,
    PositionControl,
    PositionGains,
    TakeoffHandling,
    Trajectory,
    max_speed_from_distance,
    thrust_to_attitude,
)
from sitl_mock.quaternion import qrotate

G = 9.80665
NAN = math.nan


@pytest.mark.parametrize("true_hover", [0.35, 0.65])  # 30 % below and above MPC_THR_HOVER 0.5
def test_px4_position_control_holds_a_height_with_the_hover_thrust_30_percent_off(true_hover):
    """PositionControl (MPC_* defaults) from 0 to 10 m up along the flight task's trajectory (1.5 m/s, 0.5 m/s^2,
    jerk 4): the velocity integrator takes up the hover thrust's error; the height within 5 cm after 15 s."""
    pc = PositionControl(PositionGains(), 0.5)
    pc.set_limits(0.12, 3.0, 1.5, math.radians(45.0))
    traj = Trajectory()
    z = vz = 0.0
    dt = 0.004
    for _ in range(round(20.0 / dt)):
        traj.toward(-10.0, 1.5, 0.5, 4.0, dt)
        thr = pc.update((0.0, 0.0, z), (0.0, 0.0, vz), (0.0, 0.0, 0.0), (NAN, NAN, traj.pos), (NAN, NAN, traj.vel),
                        (NAN, NAN, traj.accel), dt)  # fmt: skip
        _, collective = thrust_to_attitude(thr, 0.0)
        vz += (G - collective * G / true_hover) * dt
        z += vz * dt
    assert z == pytest.approx(-10.0, abs=0.05) and abs(vz) < 0.01
    assert collective == pytest.approx(true_hover, abs=0.01)


def test_px4_thrust_vector_attitude_and_tilt_limit():
    pc = PositionControl(PositionGains(), 0.5)
    pc.set_limits(0.12, 3.0, 1.5, math.radians(45.0))
    # a large northward acceleration: the tilt is held at MPC_TILTMAX_AIR, the body z axis leans to the north
    thr = pc.update((0, 0, 0), (0, 0, 0), (0, 0, 0), (NAN, NAN, NAN), (NAN, NAN, NAN), (20.0, 0.0, 0.0), 0.004)
    q, collective = thrust_to_attitude(thr, 0.3)
    body_z = qrotate(q, (0.0, 0.0, 1.0))  # the body z axis in NED: opposite the thrust
    assert math.degrees(math.acos(body_z[2])) == pytest.approx(45.0, abs=1e-6)
    assert body_z[0] < 0.0 and abs(body_z[1]) < 1e-9 and collective == pytest.approx(0.5 / math.cos(math.pi / 4))
    nose = qrotate(q, (1.0, 0.0, 0.0))
    assert math.atan2(nose[1], nose[0]) == pytest.approx(0.3, abs=1e-6)  # the yaw setpoint kept


@pytest.mark.parametrize("decouple", [True, False])
def test_px4_the_idle_acceleration_on_the_ground_is_level_at_minimum_thrust_unless_coupled(decouple):
    """mc_pos_control's "no thrust" setpoint on the ground (acceleration (0, 0, 100)): with MPC_ACC_DECOUPLE 1 (the
    default) the body z axis is vertical and the collective MPC_THR_MIN; coupled, the specific force points down
    and ``limitTilt``'s corner case leans it to MPC_TILTMAX to the north, as PX4 would."""
    pc = PositionControl(PositionGains(decouple=decouple), 0.5)
    pc.set_limits(0.12, 3.0, 1.5, math.radians(45.0))
    thr = pc.update((0, 0, 0), (0, 0, 0), (0, 0, 0), (NAN, NAN, NAN), (NAN, NAN, NAN), (0.0, 0.0, 100.0), 0.004)
    q, collective = thrust_to_attitude(thr, 0.0)
    tilt = math.degrees(math.acos(qrotate(q, (0.0, 0.0, 1.0))[2]))
    assert collective == pytest.approx(0.12)
    assert tilt == pytest.approx(0.0 if decouple else 45.0, abs=1e-6)


def test_px4_takeoff_handling_spools_up_then_ramps_the_climb_limit():
    tk = TakeoffHandling(spoolup_time_s=1.0, ramp_time_s=3.0, z_vel_p=4.0)
    assert tk.update_state(0.0, True, True, False) == SPOOLUP
    assert tk.update_ramp(0.004, 1.5) == pytest.approx(-G / 4.0)  # from -g / MPC_Z_VEL_P_ACC: no thrust
    assert tk.update_state(1.0, True, True, True) == RAMPUP  # after COM_SPOOLUP_TIME, wanted
    limits = [tk.update_ramp(0.1, 1.5) for _ in range(30)]
    assert limits[14] == pytest.approx(-G / 4.0 + 0.5 * (1.5 + G / 4.0), abs=1e-6)  # half way
    assert tk.update_state(4.0, True, False, True) == FLIGHT and tk.update_ramp(0.1, 1.5) == 1.5
    assert tk.update_state(5.0, True, True, False) == READY_FOR_TAKEOFF  # landed again


def test_px4_trajectory_stops_at_its_target_within_its_limits():
    assert max_speed_from_distance(4.0, 0.5, 10.0, 0.0) == pytest.approx(3.0, abs=0.1)
    traj = Trajectory()
    vmax = amax = 0.0
    for _ in range(round(15.0 / 0.004)):
        traj.toward(-10.0, 1.5, 0.5, 4.0, 0.004)
        vmax, amax = max(vmax, abs(traj.vel)), max(amax, abs(traj.accel))
    assert traj.pos == pytest.approx(-10.0, abs=0.02) and abs(traj.vel) < 0.01
    assert vmax == pytest.approx(1.5, abs=1e-6) and amax <= 0.5 + 1e-9


def test_ardupilot_shaping_is_jerk_and_acceleration_limited():
    pos = vel = accel = 0.0
    dt = 0.0025
    worst_jerk = 0.0
    for _ in range(round(10.0 / dt)):
        pos, vel = update_pos_vel_accel(pos, vel, accel, dt, 0.0, 0.0, 0.0)
        new = shape_pos_vel_accel(10.0, 0.0, 0.0, pos, vel, accel, -1.5, 2.5, -1.0, 1.0, 5.0, dt, True)
        worst_jerk = max(worst_jerk, abs(new - accel) / dt)
        accel = new
        assert -1.5 - 1e-6 <= vel <= 2.5 + 1e-6 and abs(accel) <= 1.0 + 1e-9
    assert pos == pytest.approx(10.0, abs=0.01) and worst_jerk <= 5.0 + 1e-6
    assert shape_vel_accel(1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 5.0, dt, True) == pytest.approx(5.0 * dt)


@pytest.mark.parametrize("true_hover", [0.27, 0.51])  # 30 % off MOT_THST_HOVER 0.39
def test_ardupilot_z_controller_climbs_at_wpnav_speed_up_and_holds(true_hover):
    """AC_PosControl z (PSC_* defaults) with GUIDED's limits (WPNAV_SPEED_UP 2.5 m/s, WPNAV_ACCEL_Z 1 m/s^2): the
    climb peaks at 2.5 m/s and the height settles at 10 m; the throttle filtered at 2 Hz as set_throttle_out does."""
    dt = 0.0025
    zc = ZController(PosControlParams(), dt)
    zc.set_max_speed_accel(1.5, 2.5, 1.0)
    zc.set_correction_speed_accel(1.5, 2.5, 1.0)
    hover = 0.39
    z = vz = az = 0.0
    zc.init(z, vz, az, hover, hover)
    throttle = hover
    alpha = dt / (dt + 1.0 / (2.0 * math.pi * 2.0))
    peak = 0.0
    for _ in range(round(25.0 / dt)):
        zc.input_pos_vel_accel(10.0)
        out = zc.update(z, vz, az, hover, throttle <= 0.0, throttle >= 1.0)
        throttle = min(max(throttle + alpha * (out - throttle), 0.0), 1.0)
        az = G * (throttle / true_hover - 1.0)
        vz += az * dt
        z += vz * dt
        peak = max(peak, vz)
    assert peak == pytest.approx(2.5, abs=0.15)
    assert z == pytest.approx(10.0, abs=0.05) and throttle == pytest.approx(true_hover, abs=0.005)


def test_ardupilot_xy_controller_brakes_and_holds():
    dt = 0.0025
    xy = XYController(PosControlParams(), dt)
    pos, vel = [0.0, 0.0], [3.0, -1.0]
    xy.init(tuple(pos), tuple(vel))
    for _ in range(round(15.0 / dt)):
        xy.input_vel_accel((0.0, 0.0), 2.5, 5.0)
        a = xy.update(tuple(pos), tuple(vel))
        for k in range(2):
            vel[k] += a[k] * dt
            pos[k] += vel[k] * dt
    assert math.hypot(*vel) < 0.01 and 0.5 < pos[0] < 4.0 and -1.5 < pos[1] < 0.0
    roll, pitch = thrust_attitude((1.0, 0.0), 0.0)  # north at heading north: nose down
    assert pitch == pytest.approx(-math.atan(1.0 / G)) and roll == pytest.approx(0.0)


def test_ardupilot_the_sitls_rc_throttle_at_1000_us_asks_the_pilot_descent_speed():
    """With no RC connected ArduPilot's SITL reads its throttle channel at 1000 us (SITL_State::init): the stick at
    the bottom, so LOITER, POSHOLD and ALT_HOLD descend at PILOT_SPEED_DN (0: PILOT_SPEED_UP)."""
    params = {"THR_DZ": 100.0, "PILOT_SPEED_UP": 250.0, "PILOT_SPEED_DN": 0.0}
    assert pilot_climb_rate(params) == pytest.approx(-2.5)
    assert pilot_climb_rate({**params, "PILOT_SPEED_DN": 100.0}) == pytest.approx(-1.0)
    assert pilot_climb_rate(params, 1500.0) == 0.0 and pilot_climb_rate(params, 2000.0) == pytest.approx(2.5)
