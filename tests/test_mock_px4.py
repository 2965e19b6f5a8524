"""The mock's PX4 flavour against PX4 v1.17 (the spec: the SIH quad's SET_ATTITUDE_TARGET chain, sections named
"spec N.N"): the allocator's sequential desaturation, the gyro filters, mc_rate_control, mc_att_control, the
MAVLink receiver's setpoint rules, the one-tick delay of lockstep SITL and the SIH motor lag. Pure (the functions,
``Px4Control`` and ``MockVehicle`` directly, no sockets). Numbers in the asserts are worked out from PX4's formulas
in the comments, not read off the mock; the last test holds the mock to a flight of the real PX4 SITL."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_mock.airframe import FRAMES
from sitl_mock.filters import Butterworth2, lowpass_alpha
from sitl_mock.protocol import MAV_RESULT_ACCEPTED, MAV_RESULT_TEMPORARILY_REJECTED
from sitl_mock.px4.allocation import THRUST, allocate, allocated, quantized
from sitl_mock.px4.autopilot import Px4Autopilot
from sitl_mock.px4.control import Px4Control
from sitl_mock.quaternion import from_euler
from sitl_mock.settings import NAMED_AIRFRAMES, MockSettings
from sitl_mock.vehicle import MockVehicle

DT = 0.004  #: one 250 Hz tick [s]
DEG = math.pi / 180.0
R2 = math.sqrt(2.0)
X = FRAMES["x"]  #: roll (-1, 1, 1, -1)/sqrt2, pitch (1, -1, 1, -1)/sqrt2, yaw (1, 1, -1, -1) (spec 4.2)
S_R, S_P, S_Y = (-1, 1, 1, -1), (1, -1, 1, -1), (1, 1, -1, -1)
LEVEL = (1.0, 0.0, 0.0, 0.0)
OFFBOARD = 6 << 16
BOTH, ATTITUDE_ONLY, RATES_ONLY = 0, 7, 128  #: type_mask: q and rates; q (rates ignored); rates (q ignored)
YAW_RATE_IGNORE, THRUST_BODY_SET, THROTTLE_IGNORE = 4, 32, 64
I_ZERO = 400.0 * DEG  #: the rate error at which the i-factor reaches 0 (spec 2.2)


def loops(**params) -> Px4Control:
    """mc_rate_control + mc_att_control + control_allocator of a default vehicle, with parameter overrides."""
    return Px4Autopilot(MockSettings(params=params)).control_loops


def tick(c: Px4Control, gyro=(0.0, 0.0, 0.0), rate_sp=(0.0, 0.0, 0.0), thrust=0.5) -> tuple:
    """One rate-loop tick on a gyro sample: the motor commands."""
    c.filter_gyro(gyro)
    return c.rates_to_motors(rate_sp, thrust)


def offboard(**settings) -> MockVehicle:
    """An armed vehicle in OFFBOARD, level and still, no disturbance (MockSettings' defaults), rates zero."""
    v = MockVehicle(MockSettings(armed_at_boot=True, **settings))
    assert v.set_attitude_target(RATES_ONLY, LEVEL, (0.0, 0.0, 0.0), 0.5) is False  # stored; not yet OFFBOARD
    assert v.command(176, (1, 6, 0)) == MAV_RESULT_ACCEPTED and v.custom_mode == OFFBOARD
    return v


# ------------------------------------------------------------------------------- control allocation (spec 4)


def mean(u) -> float:
    return sum(u) / 4.0


@pytest.mark.parametrize(
    ("thrust", "torque", "motors", "achieved"),
    [
        # u = T + s_y tau_y = (1.49, 1.49, -0.51, -0.51); yaw desaturation (upper limit 1.15): the most negative
        # gain, (0 - (T - 1))/(-1) = T - 1 = -0.51 from the motors below 0, takes yaw back to T
        (0.49, (0.0, 0.0, 1.0), (0.98, 0.98, 0.0, 0.0), (0.0, 0.0, 0.49, 0.49)),
        (0.50, (0.0, 0.0, 1.0), (1.0, 1.0, 0.0, 0.0), (0.0, 0.0, 0.50, 0.50)),
        (0.50, (0.0, 0.0, -1.0), (0.0, 0.0, 1.0, 1.0), (0.0, 0.0, -0.50, 0.50)),
        # roll a = 0.3/sqrt2 first (fits), then yaw until the lowest motor, T - a - y, reaches 0: y = T - a
        (0.50, (0.3, 0.0, 1.0), (1 - 0.6 / R2, 1.0, 0.6 / R2, 0.0), (0.3, 0.0, 0.5 - 0.3 / R2, 0.50)),
        # roll + pitch overflow motor 2 (T + (0.6 + 0.3)/sqrt2 > 1) and motor 3 (< 0); thrust cannot help (its
        # gains cancel), roll is scaled back until u2 = 1: tau_r' = sqrt2 (1 - T) - tau_p; yaw then finds no room
        (
            0.50,
            (0.6, 0.3, 1.0),
            (0.5 - (1 / R2 - 0.6) / R2, 0.5 + (1 / R2 - 0.6) / R2, 1.0, 0.0),
            (1 / R2 - 0.3, 0.3, 0.0, 0.50),
        ),
        (0.50, (1.0, 0.0, 0.0), (0.0, 1.0, 1.0, 0.0), (1 / R2, 0.0, 0.0, 0.50)),
        # yaw desaturation stops at the raised upper limit 1.15 (gain 1.15 - 1.7 = -0.55): (1.15, 1.15, 0.25,
        # 0.25); then thrust is lowered by 0.15 to bring motors 0 and 1 to 1: yaw 1.15 - T = 0.45, thrust 0.55
        (0.70, (0.0, 0.0, 1.0), (1.0, 1.0, 0.1, 0.1), (0.0, 0.0, 0.45, 0.55)),
    ],
)
def test_allocation_gives_up_yaw_first_as_the_spec_table(thrust, torque, motors, achieved):
    """Spec 4.3's table (``mixAirmodeDisabled``: roll and pitch first, yaw in what they leave)."""
    u = allocate(X, torque, thrust)
    assert u == pytest.approx(motors, abs=1e-12)
    assert (*allocated(X, u), mean(u)) == pytest.approx(achieved, abs=1e-12)


@pytest.mark.parametrize("thrust", [0.05, 0.2, 0.3, 0.4, 0.49, 0.5])
def test_yaw_alone_is_limited_to_the_thrust_up_to_half_thrust(thrust):
    """Spec 4.3: with no roll or pitch, |tau_y| <= T for T <= 0.5 (the motors at T - y reach 0), at thrust T."""
    for ask in (0.5 * thrust, thrust, 1.5 * thrust, 0.9, 10.0):
        for sign in (1.0, -1.0):
            u = allocate(X, (0.0, 0.0, sign * ask), thrust)
            assert allocated(X, u) == pytest.approx((0.0, 0.0, sign * min(ask, thrust)), abs=1e-12)
            assert mean(u) == pytest.approx(thrust, abs=1e-12)


def test_yaw_is_never_above_half():
    """Spec 4.3: |tau_y| <= 0.5 at any thrust (motors at (1, 1, 0, 0)); above T = 0.5 thrust is cut for it."""
    for thrust in np.linspace(0.0, 1.0, 41):
        u = allocate(X, (0.0, 0.0, 5.0), float(thrust))
        assert allocated(X, u)[2] <= 0.5 + 1e-12
        assert min(u) >= 0.0 and max(u) <= 1.0
    for thrust in (0.55, 0.6, 0.8, 0.95):
        assert mean(allocate(X, (0.0, 0.0, 5.0), thrust)) < thrust  # cut


@pytest.mark.parametrize("axis", [0, 1])
def test_roll_and_pitch_limits(axis):
    """Spec 4.3: at thrust T kept, |tau_r| (and |tau_p|) <= sqrt2 min(T, 1 - T): the motors at T +- tau/sqrt2
    reach 0 or 1. Below T = 0.5 that is the limit (thrust is never raised); above it thrust is lowered to make
    room (to 1 - tau/sqrt2), up to tau = 1/sqrt2 at thrust 0.5."""

    def ask(t, value):
        torque = [0.0, 0.0, 0.0]
        torque[axis] = value
        return allocate(X, tuple(torque), t)

    for t in (0.1, 0.25, 0.4, 0.5):
        limit = R2 * t
        for value in (0.5 * limit, limit, 1.2 * limit, 2.0, -2.0):
            u = ask(t, value)
            assert allocated(X, u)[axis] == pytest.approx(math.copysign(min(abs(value), limit), value), abs=1e-12)
            assert mean(u) == pytest.approx(t, abs=1e-12)
    for t in (0.6, 0.7, 0.9):
        kept = R2 * (1.0 - t)
        u = ask(t, kept)  # fits at thrust T
        assert allocated(X, u)[axis] == pytest.approx(kept, abs=1e-12) and mean(u) == pytest.approx(t, abs=1e-12)
        value = 0.5 * (kept + 1 / R2)  # fits only with thrust lowered: the top motor T + value/sqrt2 to 1
        u = ask(t, value)
        assert allocated(X, u)[axis] == pytest.approx(value, abs=1e-12)
        assert mean(u) == pytest.approx(1.0 - value / R2, abs=1e-12)
        u = ask(t, 2.0)  # beyond: 1/sqrt2 at thrust 0.5
        assert allocated(X, u)[axis] == pytest.approx(1 / R2, abs=1e-12) and mean(u) == pytest.approx(0.5, abs=1e-12)


def test_thrust_beyond_0_1_allocates_as_its_bound():
    """Spec 1.1: PX4 passes the offboard thrust on unclipped; the allocator's thrust desaturation (lower only)
    and final clip make T > 1 fly as T = 1 and T < 0 as T = 0, so the mock's clip to [0, 1] changes no motor."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        torque = tuple(rng.uniform(-1.5, 1.5, 3).tolist())
        assert allocate(X, torque, 1.0 + rng.uniform(0, 2)) == pytest.approx(allocate(X, torque, 1.0), abs=1e-12)
        assert allocate(X, torque, -rng.uniform(0, 2)) == pytest.approx(allocate(X, torque, 0.0), abs=1e-12)


def test_mix_columns_and_allocated_follow_from_the_effectiveness_matrix():
    """Spec 4.1/4.2 from PX4's formulas: the SIH quad's effectiveness (CA_ROTOR* of 10040_sihsim_quadx, moment
    CT (p x a) - CT KM a, thrust CT a, a = (0, 0, -1)), its pseudo-inverse normalized as
    ``updateControlAllocationMatrixScale`` does, are the frame's mix columns; ``getAllocatedControl`` =
    (E u) * scale is ``allocated``."""
    ct, km = 6.5, (0.05, 0.05, -0.05, -0.05)
    positions = ((1.0, 1.0), (-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0))
    a = np.array((0.0, 0.0, -1.0))
    e = np.zeros((6, 4))
    for i, ((px, py), k) in enumerate(zip(positions, km)):
        e[:3, i] = ct * np.cross(np.array((px, py, 0.0)), a) - ct * k * a
        e[3:, i] = ct * a
    mix = np.linalg.pinv(e)  # 4 x 6
    rp = [math.sqrt(float(mix[:, j] @ mix[:, j]) / (np.count_nonzero(np.abs(mix[:, j]) > 1e-3) / 2)) for j in (0, 1)]
    scale = np.array([max(rp), max(rp), mix[:, 2].max(), 1.0, 1.0, float(np.abs(mix[:, 5]).mean())])
    mix = mix / scale
    assert mix[:, 0] == pytest.approx(X[0]) and mix[:, 1] == pytest.approx(X[1]) and mix[:, 2] == pytest.approx(X[2])
    assert mix[:, 5] == pytest.approx(THRUST)  # the collective's column: thrust_z = -T
    assert scale[0] == pytest.approx(1 / (2 * R2 * ct))  # so tau_r = s_r . u / (2 sqrt2), tau_y = s_y . u / 4
    rng = np.random.default_rng(7)
    for u in [(0.0, 1.0, 1.0, 0.0), (0.98, 0.98, 0.0, 0.0), *rng.uniform(0, 1, (5, 4)).tolist()]:
        got = (e @ np.array(u)) * scale
        assert allocated(X, u) == pytest.approx(tuple(got[:3]), abs=1e-12)
        assert -got[5] == pytest.approx(mean(u))  # the thrust reported: the mean motor command
        r, p, y = (sum(s * x for s, x in zip(col, u)) for col in (S_R, S_P, S_Y))
        assert allocated(X, u) == pytest.approx((r / (2 * R2), p / (2 * R2), y / 4), abs=1e-12)


def test_pwm_quantizes_the_motor_commands_to_a_thousandth():
    """Spec 4.4: PWM = round(1000 + 1000 u), SIH reads (PWM - 1000)/1000; the rate loop hands SIH exactly that."""
    u = (0.12345, 0.5, 0.99951, 0.00049)
    assert quantized(u) == pytest.approx((0.123, 0.5, 1.0, 0.0), abs=1e-15)
    for x in np.linspace(0.0, 1.0, 97):
        pwm = round(1000 + 1000 * float(x))
        assert quantized((float(x),) * 4)[0] == pytest.approx((pwm - 1000) / 1000, abs=1e-15)
    c = loops()
    motors = tick(c, rate_sp=(0.3, -0.2, 0.1))  # torque (0.045, -0.03, gamma 0.02): not a multiple of 1/1000
    raw = allocate(X, c.torque_sp, 0.5)
    assert motors == quantized(raw) and motors != tuple(raw)


# ------------------------------------------------------------------------------------- gyro filters (spec 2.1)


def test_gyro_butterworth_coefficients_and_its_steady_state_start():
    """LowPassFilter2p (``set_cutoff_frequency``: Omega = tan(pi fc/fs), c = 1 + 2 cos(pi/4) Omega + Omega^2,
    b0 = Omega^2/c, a1 = 2 (Omega^2 - 1)/c, a2 = (1 - 2 cos(pi/4) Omega + Omega^2)/c) at 40/250 Hz: Omega = 0.5498,
    b0 = 0.1453, a1 = -0.6710, a2 = 0.2523, white-noise std gain sqrt(sum h^2) = 0.576 (as spec 2.1.3 says).
    Spec 2.1.3 prints Omega = 0.5095, b0 = 0.1311, a1 = -0.7477, a2 = 0.2722: those are the formula's at 37.5 Hz
    (atan(0.5095) 250/pi), a slip of the spec's arithmetic; its reference model uses the formula. DC gain
    4 b0 / (1 + a1 + a2) = 1, and a first sample x starts it in its steady state (x out, for as long as x comes)."""
    f = Butterworth2(250.0, 40.0)
    w = math.tan(math.pi * 40 / 250)
    c = 1 + R2 * w + w * w
    assert w == pytest.approx(0.5498, abs=1e-4)
    assert (f.b0, f.a1, f.a2) == pytest.approx((w * w / c, 2 * (w * w - 1) / c, (1 - R2 * w + w * w) / c), abs=1e-15)
    assert (f.b0, f.a1, f.a2) == pytest.approx((0.1453, -0.6710, 0.2523), abs=5e-5)
    slip = Butterworth2(250.0, 37.5)
    assert (slip.b0, slip.a1, slip.a2) == pytest.approx((0.1311, -0.7477, 0.2722), abs=1e-4)
    assert 4 * f.b0 == pytest.approx(1 + f.a1 + f.a2)
    h = Butterworth2(250.0, 40.0)
    h.apply(0.0)
    impulse = [h.apply(1.0 if k == 0 else 0.0) for k in range(300)]
    assert math.sqrt(sum(x * x for x in impulse)) == pytest.approx(0.576, abs=5e-4)
    assert [f.apply(0.7) for _ in range(5)] == pytest.approx([0.7] * 5, abs=1e-15)
    g = Butterworth2(250.0, 40.0)
    g.apply(0.0)
    # direct form II from rest, a unit step: d0 = 1, y = b0 d0; then d0 = 1 - a1, y = b0 (d0 + 2 d1)
    assert g.apply(1.0) == pytest.approx(f.b0) and g.apply(1.0) == pytest.approx(f.b0 * (3 - f.a1))
    assert Butterworth2(250.0, 0.0).apply(3.0) == 3.0 and Butterworth2(250.0, 125.0).apply(3.0) == 3.0  # off


def test_d_term_acts_on_the_first_order_filtered_derivative_of_the_filtered_rate():
    """Spec 2.1.4: alpha_raw = (omega_f[k] - omega_f[k-1])/dt, a += beta (alpha_raw - a), beta = dt/(dt + 1/(2 pi
    20 Hz)) = 0.3345; spec 2.2: tau = Kp e + I - Kd a (no setpoint derivative)."""
    beta = DT / (DT + 1 / (2 * math.pi * 20.0))
    assert lowpass_alpha(DT, 20.0) == pytest.approx(beta) and beta == pytest.approx(0.3345, abs=1e-4)
    c = loops(IMU_GYRO_CUTOFF=0.0)  # no gyro low-pass: omega_f is the sample
    for sample, accel in ((0.0, 0.0), (0.1, beta * 0.1 / DT), (0.1, (1 - beta) * beta * 0.1 / DT)):
        c.filter_gyro((sample, 0.0, 0.0))
        assert c.accel[0] == pytest.approx(accel)
    c = loops()  # with the 40 Hz Butterworth: the derivative of its output, b0 after a unit step from rest
    b0 = c.gyro_filters[0].b0
    tick(c, gyro=(0.0, 0.0, 0.0))
    tick(c, gyro=(1.0, 0.0, 0.0), rate_sp=(0.7, 0.0, 0.0))
    a = beta * b0 / DT
    assert c.accel[0] == pytest.approx(a)
    assert c.torque_sp[0] == pytest.approx(0.15 * (0.7 - b0) - 0.003 * a)  # I was 0 before this tick


# ---------------------------------------------------------------------------------- mc_rate_control (spec 2)


@pytest.mark.parametrize(
    ("error_deg_s", "factor"),
    [(100.0, 0.9375), (200.0, 0.75), (-200.0, 0.75), (399.0, 1 - (399 / 400) ** 2), (400.0, 0.0), (600.0, 0.0)],
)
def test_i_factor_scales_the_integrator_by_the_rate_error(error_deg_s, factor):
    """Spec 2.2: I += max(0, 1 - (e / 400 deg/s)^2) Ki e dt (0.9375 at 100 deg/s, 0.75 at 200, 0 from 400); the
    torque uses I before this tick's update."""
    e = error_deg_s * DEG
    c = loops()
    tick(c, rate_sp=(e, 0.0, 0.0), thrust=0.5)
    assert c.integral[0] == pytest.approx(factor * 0.2 * e * DT, abs=1e-15)
    assert c.torque_sp[0] == pytest.approx(0.15 * e)
    if abs(error_deg_s) <= 200.0:  # unsaturated (0.15 e <= 0.52 < 1/sqrt2): the next torque carries it
        tick(c, rate_sp=(e, 0.0, 0.0))
        assert c.torque_sp[0] == pytest.approx(0.15 * e + factor * 0.2 * e * DT)


def test_integrator_is_clamped_and_k_scales_p_i_d_but_not_ff_or_the_limit():
    """Spec 2.2: Kp, Ki, Kd = K P, K I, K D; FF and MC_*R_INT_LIM are not scaled; I is clipped to +-limit."""
    step = (1 - (0.5 / I_ZERO) ** 2) * 10.0 * 0.5 * DT  # 0.0199 a tick: over 0.3 after 16 ticks
    for e in (0.5, -0.5):
        c = loops(MC_ROLLRATE_I=10.0)
        for k in range(1, 21):
            tick(c, rate_sp=(e, 0.0, 0.0))
            assert c.integral[0] == pytest.approx(math.copysign(min(k * step, 0.3), e))
        tick(c, rate_sp=(e, 0.0, 0.0))  # 0.375 of roll: unsaturated, no anti-windup involved
        assert c.torque_sp[0] == pytest.approx(0.15 * e + math.copysign(0.3, e))
    e = 0.5
    c = loops(MC_ROLLRATE_K=2.0, MC_ROLLRATE_FF=0.1, MC_RR_INT_LIM=0.001)
    tick(c, rate_sp=(e, 0.0, 0.0))
    assert c.torque_sp[0] == pytest.approx(2 * 0.15 * e + 0.1 * e)  # K P e + FF sp (I was 0)
    assert c.integral[0] == pytest.approx((1 - (e / I_ZERO) ** 2) * 2 * 0.2 * e * DT)  # 0.000797 < 0.001
    tick(c, rate_sp=(e, 0.0, 0.0))
    assert c.integral[0] == pytest.approx(0.001)  # the limit as set, not 2 x 0.001


def test_anti_windup_flags_come_from_the_unallocated_torque_every_second_tick():
    """Spec 2.3.5: the allocator's status (every 5 ms: every 2nd tick) flags axis i when the torque it could not
    give, setpoint minus allocated (before the PWM rounding), is > FLT_EPSILON, unless |missing|^2 < 1e-6
    ("achieved"); a flagged axis's integrator does not grow further that way (spec 2.2.1)."""
    big = 6.0  # 0.15 x 6 = 0.9 roll torque, beyond 1/sqrt2 at T = 0.5: 0.193 unallocated
    grow = (1 - (big / I_ZERO) ** 2) * 0.2 * big * DT
    c = loops()
    tick(c)  # tick 0: the status is read, all achieved
    assert c.sat_pos == [False, False, False]
    tick(c, rate_sp=(big, 0.0, 0.0))  # tick 1: saturated, but no status this tick
    assert c.sat_pos[0] is False and c.integral[0] == pytest.approx(grow)
    tick(c, rate_sp=(big, 0.0, 0.0))  # tick 2: I grows (the flags of tick 0), then the status flags roll
    assert c.integral[0] == pytest.approx(2 * grow) and c.sat_pos == [True, False, False]
    assert c.torque_sp[0] - allocated(X, allocate(X, c.torque_sp, 0.5))[0] == pytest.approx(0.9 + grow - 1 / R2)
    tick(c, rate_sp=(big, 0.0, 0.0))  # tick 3: e > 0 on a positively saturated axis: e -> 0, I held
    assert c.integral[0] == pytest.approx(2 * grow)
    tick(c, rate_sp=(-0.5, 0.0, 0.0))  # tick 4: e < 0 is let through (it unwinds), then the status clears
    assert c.integral[0] == pytest.approx(2 * grow - (1 - (0.5 / I_ZERO) ** 2) * 0.2 * 0.5 * DT)
    assert c.sat_pos == [False, False, False] and c.sat_neg == [False, False, False]
    c = loops()
    tick(c, rate_sp=(-big, 0.0, 0.0))
    assert c.sat_neg == [True, False, False] and c.sat_pos == [False, False, False]
    # "achieved": 0.0005 over the roll limit (0.0005^2 < 1e-6) raises no flag; 0.002 over does
    for over, flagged in ((0.0005, False), (0.002, True)):
        c = loops()
        tick(c, rate_sp=((1 / R2 + over) / 0.15, 0.0, 0.0))
        assert c.sat_pos[0] is flagged


def test_yaw_torque_is_low_passed_at_2_hz():
    """Spec 2.3.1: y += gamma (tau_z - y), gamma = dt/(dt + 1/(2 pi 2 Hz)) = 0.04785 (pole 0.952), integrator
    included; roll and pitch are not filtered; MC_YAW_TQ_CUTOFF 0 turns it off."""
    gamma = DT / (DT + 1 / (2 * math.pi * 2.0))
    assert gamma == pytest.approx(0.04785, abs=1e-5)
    c = loops()
    tick(c, rate_sp=(0.5, 0.0, 1.0))
    y1 = gamma * 0.2
    assert c.torque_sp == pytest.approx((0.15 * 0.5, 0.0, y1))
    tick(c, rate_sp=(0.5, 0.0, 1.0))
    raw = 0.2 + (1 - (1 / I_ZERO) ** 2) * 0.1 * 1.0 * DT  # P plus the integrator of tick 0
    assert c.torque_sp[2] == pytest.approx(y1 + gamma * (raw - y1))
    c = loops(MC_YAWRATE_I=0.0)
    for _ in range(20):
        tick(c, rate_sp=(0.0, 0.0, 1.0))
    assert c.torque_sp[2] == pytest.approx(0.2 * (1 - (1 - gamma) ** 20))  # 0.2 x 0.625 after 80 ms
    c = loops(MC_YAW_TQ_CUTOFF=0.0)
    tick(c, rate_sp=(0.0, 0.0, 1.0))
    assert c.torque_sp[2] == pytest.approx(0.2)


# --------------------------------------------------------------------------------- mc_att_control (spec 3)


def test_small_attitude_errors_see_the_roll_pitch_and_yaw_gains():
    """Spec 3: omega_sp = k 2 (q_e.x, q_e.y, q_e.z), k = (MC_ROLL_P, MC_PITCH_P, MC_YAW_P / w); for a small error
    that is (4 phi, 4 theta, 2.8 psi), whatever MC_YAW_WEIGHT (the yaw: (2.8/w) 2 sin(w psi / 2))."""
    c = loops()
    err = 0.01
    assert c.attitude_rates(LEVEL, from_euler(err, 0, 0), math.nan) == pytest.approx((8 * math.sin(err / 2), 0, 0))
    assert c.attitude_rates(LEVEL, from_euler(0, err, 0), math.nan) == pytest.approx((0, 8 * math.sin(err / 2), 0))
    assert c.attitude_rates(LEVEL, from_euler(-err, 0, 0), math.nan)[0] == pytest.approx(-4 * err, rel=1e-4)
    for weight in (0.4, 1.0, 0.1):
        got = loops(MC_YAW_WEIGHT=weight).attitude_rates(LEVEL, from_euler(0, 0, err), math.nan)
        assert got == pytest.approx((0, 0, 2.8 / weight * 2 * math.sin(weight * err / 2)), abs=1e-15)
        assert got[2] == pytest.approx(2.8 * err, rel=1e-4)
    # the error is about the vehicle's own axes: rolled 0.2 rad, a setpoint 0.01 further is still 4 x 0.01 of roll
    assert c.attitude_rates(from_euler(0.2, 0, 0), from_euler(0.21, 0, 0), math.nan) == pytest.approx(
        (8 * math.sin(err / 2), 0, 0)
    )


@pytest.mark.parametrize("yaw_err_deg", [90.0, 170.0, 180.0, -120.0])
def test_large_yaw_errors_grow_as_the_weighted_sine_and_are_clipped(yaw_err_deg):
    """Spec 3 "Consequences": the yaw command is (MC_YAW_P/w) 2 sin(w dpsi/2): 8.2 rad/s at 180 deg (below the
    linear 2.8 dpsi), which MC_YAWRATE_MAX 200 deg/s clips."""
    d = yaw_err_deg * DEG
    expected = 2.8 / 0.4 * 2 * math.sin(0.4 * d / 2)
    assert loops(MC_YAWRATE_MAX=1800.0).attitude_rates(LEVEL, from_euler(0, 0, d), math.nan) == pytest.approx(
        (0, 0, expected), abs=1e-12
    )
    assert abs(expected) < 2.8 * abs(d)
    if yaw_err_deg == 180.0:
        assert expected == pytest.approx(8.2, abs=0.03)
    clipped = math.copysign(min(abs(expected), 200 * DEG), expected)
    assert loops().attitude_rates(LEVEL, from_euler(0, 0, d), math.nan)[2] == pytest.approx(clipped)


def test_tilt_is_corrected_first_with_the_full_gain_whatever_the_yaw_error():
    """Spec 3 steps 2-6: q_red tilts the thrust axis first; with q level and q_d = yaw psi then roll phi, q_red's
    tilt is phi about (cos psi, sin psi, 0) and the remaining yaw psi, so q_e = (cos phi/2, sin phi/2 (cos psi,
    sin psi, 0)) (cos w psi/2, 0, 0, sin w psi/2): omega_xy = 8 sin(phi/2) (cos, sin)(psi (1 - w/2)),
    omega_z = 7 x 2 cos(phi/2) sin(w psi/2)."""
    phi, psi, w = 20 * DEG, 90 * DEG, 0.4
    got = loops(MC_YAWRATE_MAX=1800.0).attitude_rates(LEVEL, from_euler(phi, 0, psi), math.nan)
    turn = psi * (1 - w / 2)
    s, c = math.sin(phi / 2), math.cos(phi / 2)
    assert got == pytest.approx((8 * s * math.cos(turn), 8 * s * math.sin(turn), 14 * c * math.sin(w * psi / 2)))
    assert math.hypot(got[0], got[1]) == pytest.approx(8 * s)  # the tilt error sees MC_ROLL_P in full
    # the thrust axes opposite (|q_tilt.x| > 1 - 1e-5): q_red = q_d, a roll of 180 deg: e = (2, 0, 0), clipped
    assert loops().attitude_rates(LEVEL, from_euler(math.pi, 0, 0), math.nan) == pytest.approx(
        (220 * DEG, 0, 0), abs=1e-9
    )


def test_yaw_rate_feed_forward_is_about_the_world_z_axis():
    """Spec 3 step 7: omega_sp += psi_dot_ff R(q)^T e3: rolled phi, (0, sin phi, cos phi); pitched theta,
    (-sin theta, 0, cos theta); NaN: none."""
    c = loops()
    q = from_euler(60 * DEG, 0, 0)
    assert c.attitude_rates(q, q, 1.0) == pytest.approx((0, math.sin(60 * DEG), math.cos(60 * DEG)), abs=1e-12)
    q = from_euler(0, 30 * DEG, 0.7)
    assert c.attitude_rates(q, q, 0.5) == pytest.approx((-0.5 * math.sin(30 * DEG), 0, 0.5 * math.cos(30 * DEG)))
    assert c.attitude_rates(q, q, math.nan) == pytest.approx((0, 0, 0), abs=1e-12)


def test_attitude_loop_output_is_clipped_to_mc_rate_max_feed_forward_included():
    """Spec 3 step 8: each axis to +-MC_{ROLL,PITCH,YAW}RATE_MAX (after the feed-forward is added)."""
    c = loops(MC_ROLLRATE_MAX=60.0, MC_PITCHRATE_MAX=90.0)
    assert 8 * math.sin(15 * DEG) == pytest.approx(2.0706, abs=1e-4)  # 30 deg of roll error: 118.6 deg/s
    assert c.attitude_rates(LEVEL, from_euler(30 * DEG, 0, 0), math.nan)[0] == pytest.approx(60 * DEG)
    assert c.attitude_rates(LEVEL, from_euler(-30 * DEG, 0, 0), math.nan)[0] == pytest.approx(-60 * DEG)
    assert c.attitude_rates(LEVEL, from_euler(0, 20 * DEG, 0), math.nan)[1] == pytest.approx(8 * math.sin(10 * DEG))
    assert c.attitude_rates(LEVEL, LEVEL, 5.0)[2] == pytest.approx(200 * DEG)  # MC_YAWRATE_MAX's default
    correction = 7 * 2 * math.sin(0.4 * 10 * DEG / 2)  # 10 deg of yaw error: 0.489 rad/s
    assert c.attitude_rates(LEVEL, from_euler(0, 0, -10 * DEG), 3.4)[2] == pytest.approx(3.4 - correction)
    assert c.attitude_rates(LEVEL, from_euler(0, 0, 10 * DEG), 3.4)[2] == pytest.approx(200 * DEG)  # 3.89: clipped


# ------------------------------------------------------------------------------ setpoint rules (spec 1.1-1.4)


@pytest.mark.parametrize("mask", [RATES_ONLY | 1, RATES_ONLY | 2, RATES_ONLY | 3, RATES_ONLY | 7, 255])
def test_a_message_with_neither_attitude_nor_roll_pitch_rates_does_nothing(mask):
    """Spec 1.1: with ATTITUDE_IGNORE and a roll or pitch rate ignored nothing is published, not even the
    offboard signal: OFFBOARD stays refused, and in OFFBOARD the loss failsafe runs as if nothing came."""
    v = MockVehicle(MockSettings(armed_at_boot=True))
    assert v.set_attitude_target(mask, LEVEL, (0.5, 0.5, 0.5), 0.5) is False
    assert v.target is None and v.last_setpoint_t is None
    assert v.command(176, (1, 6, 0)) == MAV_RESULT_TEMPORARILY_REJECTED
    v = offboard()
    first = v.target
    for _ in range(round(1.1 / DT)):
        assert v.set_attitude_target(mask, LEVEL, (0.5, 0.5, 0.5), 0.5) is False
        v.step()
    assert v.target is first and v.custom_mode != OFFBOARD  # COM_OF_LOSS_T 1 s after the last real setpoint


def test_attitude_or_roll_pitch_rates_make_a_setpoint():
    """Spec 1.1: ``attitude`` = bit 7 clear, ``body_rates`` = bits 0 and 1 clear (bit 2 plays no part)."""
    cases = [(7, True, False), (1, True, False), (2, True, False), (0, True, True), (4, True, True)]
    for mask, has_q, rates_set in [*cases, (128, False, True), (132, False, True)]:
        v = offboard()
        assert v.set_attitude_target(mask, LEVEL, (0.1, 0.2, 0.3), 0.5) is True, mask
        assert (v.target.attitude_q is not None, v.target.body_rates_set) == (has_q, rates_set), mask


def test_an_ignored_yaw_rate_holds_the_filtered_yaw_rate():
    """Spec 1.1/1.4: bit 2 makes the yaw rate NaN; mc_rate_control then takes the measured filtered yaw rate as
    that axis's setpoint on that tick: no P error, the vehicle keeps yawing as it was."""
    v = offboard(initial_body_rates_rad_s=(0.0, 0.0, 0.4))
    for _ in range(3):
        assert v.set_attitude_target(RATES_ONLY | YAW_RATE_IGNORE, LEVEL, (0.3, -0.2, 5.0), 0.5)
        v.step()
        c = v.autopilot.control_loops
        assert c.rate_sp[:2] == (0.3, -0.2) and c.rate_sp[2] == c.rate_f[2] and 0.39 < c.rate_f[2] < 0.41
    assert math.isnan(v.target.body_rates_rad_s[2])
    assert 0.39 < v.state.body_rates_rad_s[2] < 0.41  # not driven to 5 rad/s, nor to 0


def test_an_ignored_yaw_rate_is_the_rate_of_the_arrival_tick_held_until_the_next_setpoint():
    """Spec 1.4 (``MulticopterRateControl::Run``): the NaN yaw is replaced by the filtered yaw rate when a new
    vehicle_rates_setpoint is taken, and that setpoint is held: on ticks without a message the yaw rate set is
    the one of the arrival tick, not the rate of the moment (the damper slows the yaw meanwhile)."""
    v = offboard(initial_body_rates_rad_s=(0.0, 0.0, 0.4), angular_damping_nm_s=0.05)
    c = v.autopilot.control_loops
    v.set_attitude_target(RATES_ONLY | YAW_RATE_IGNORE, LEVEL, (0.0, 0.0, 0.0), 0.5)
    v.step()
    held = c.rate_f[2]
    assert c.rate_sp[2] == held
    for _ in range(5):  # no message: the yaw decays (-0.05 x 0.4 / 0.055 = -0.36 rad/s^2), the setpoint stays
        v.step()
        assert c.rate_sp[2] == held and c.rate_f[2] < held - 1e-4
    v.set_attitude_target(RATES_ONLY | YAW_RATE_IGNORE, LEVEL, (0.0, 0.0, 0.0), 0.5)
    v.step()
    assert c.rate_sp[2] == c.rate_f[2] < held


def test_setpoints_sent_before_offboard_are_not_flown():
    """Spec 1.1/1.4: the receiver publishes the setpoints only in OFFBOARD (outside it a message is only the
    offboard signal); right after the switch the rate loop holds the previous mode's setpoint (the mock's
    POSCTL: zero rates at MPC_THR_HOVER) until the first setpoint sent in OFFBOARD, also on a second entry."""
    v = MockVehicle(MockSettings(armed_at_boot=True, params={"MPC_THR_HOVER": 0.45}))
    c = v.autopilot.control_loops
    assert v.set_attitude_target(RATES_ONLY, LEVEL, (0.5, 0.0, 0.0), 0.6) is False  # POSCTL: the signal only
    assert v.command(176, (1, 6, 0)) == MAV_RESULT_ACCEPTED and v.custom_mode == OFFBOARD
    for _ in range(3):
        v.step()
        assert c.rate_sp == (0.0, 0.0, 0.0)
    assert v.thrust == 0.45
    assert v.set_attitude_target(RATES_ONLY, LEVEL, (0.3, 0.0, 0.0), 0.6) is True
    v.step()
    assert c.rate_sp == (0.3, 0.0, 0.0)
    v.step()
    assert v.thrust == 0.6
    assert v.command(176, (1, 3, 0)) == MAV_RESULT_ACCEPTED  # POSCTL, then back with a setpoint sent meanwhile
    v.set_attitude_target(RATES_ONLY, LEVEL, (-0.4, 0.0, 0.0), 0.6)
    assert v.command(176, (1, 6, 0)) == MAV_RESULT_ACCEPTED
    v.step()
    assert c.rate_sp == (0.0, 0.0, 0.0)


def test_throttle_ignore_commands_zero_thrust_and_thrust_body_set_is_not_honoured_on_rates():
    """Spec 1.1: THROTTLE_IGNORE: ``fill_thrust`` is not called: thrust_body zeros on both paths (collective 0,
    the motors go to 0); THRUST_BODY_SET is not read on the body-rate path (the ``thrust`` field flies)."""
    for mask in (RATES_ONLY | THROTTLE_IGNORE, ATTITUDE_ONLY | THROTTLE_IGNORE):
        v = offboard()
        assert v.set_attitude_target(mask, LEVEL, (0.0, 0.0, 0.0), 0.7) is True
        assert v.target.thrust == 0.0
        v.step()
        v.step()
        assert v.thrust == 0.0 and v._held[0] == (0.0, 0.0, 0.0, 0.0)
    v = offboard()
    v.set_attitude_target(RATES_ONLY | THRUST_BODY_SET, LEVEL, (0.0, 0.0, 0.0), 0.6)
    v.step()
    v.step()
    assert v.thrust == 0.6 and v._held[0] == pytest.approx((0.6,) * 4)


def test_attitude_path_yaw_rate_is_the_world_z_feed_forward():
    """Spec 1.1: the attitude setpoint's yaw_sp_move_rate is body_yaw_rate (NaN with bit 2), mc_att_control's
    feed-forward about world z (spec 3 step 7); with q at the vehicle's attitude that is the whole yaw command."""
    for mask, yaw_sp in ((ATTITUDE_ONLY & ~YAW_RATE_IGNORE, 0.5), (ATTITUDE_ONLY, 0.0)):
        v = offboard()
        v.set_attitude_target(mask, LEVEL, (0.0, 0.0, 0.5), 0.5)
        v.step()
        v.step()
        assert v.rate_sp_rad_s.tolist() == pytest.approx([0.0, 0.0, yaw_sp], abs=1e-12)


def test_with_both_the_receivers_body_rates_fly_on_ticks_a_message_arrived():
    """Spec 1.3, as PX4 v1.17 SITL flies it (``test_mock_flies_attitude_and_rates_as_the_px4_sitl_did``): with an
    attitude and roll/pitch rates in one message both mc_att_control and the MAVLink receiver publish the rate
    setpoint; the receiver's, published on the message's arrival, is the newer on that tick; a tick with no
    message flies mc_att_control's output (4 x 2 sin(5 deg) of roll for a 10 deg roll setpoint)."""
    v = offboard()
    q10 = from_euler(10 * DEG, 0, 0)
    c = v.autopilot.control_loops
    v.set_attitude_target(BOTH, q10, (0.0, 0.0, 0.0), 0.5)
    v.step()
    assert c.rate_sp == (0.0, 0.0, 0.0)  # the message's rates
    v.step()  # no message since the last tick: the attitude controller, on the (still level) vehicle
    assert c.rate_sp[0] == pytest.approx(8 * math.sin(5 * DEG), rel=1e-3)
    v.set_attitude_target(BOTH, q10, (0.2, 0.0, 0.1), 0.5)
    v.step()
    assert c.rate_sp == (0.2, 0.0, 0.1)


# ------------------------------------------------------------------------------ timing and motors (spec 0, 5)


def test_a_setpoint_answering_step_k_moves_the_motors_in_step_k_plus_1_through_their_lag():
    """Spec 0 / 7.3 ("delay 1"): the setpoint answering the ATTITUDE of step k enters the rate loop at the end
    of the step after it, so the motors change in step k + 1 (the physics over [t_k+1, t_k+2]); spec 5.1.1:
    u += min(dt/tau, 1) (u_sp - u), dt/tau = 0.004/0.05 = 0.08."""
    v = offboard()
    for _ in range(5):
        v.set_attitude_target(RATES_ONLY, LEVEL, (0.0, 0.0, 0.0), 0.5)
        v.step()
    hover = v.plant.motors
    assert hover == pytest.approx((0.5,) * 4)
    v.set_attitude_target(RATES_ONLY, LEVEL, (1.0, 0.0, 0.0), 0.5)  # answers the state of step k
    v.step()  # step k: the motors of the last tick, the state unchanged; the rate loop takes the setpoint
    assert v.plant.motors == hover and v.state.body_rates_rad_s.tolist() == [0.0, 0.0, 0.0]
    # torque 0.15 x 1 (no error before, I = 0, a = 0): u_sp = 0.5 + s_r 0.15/sqrt2, to the thousandth
    u_sp = tuple(round(1000 * (0.5 + s * 0.15 / R2)) / 1000 for s in S_R)
    assert u_sp == (0.394, 0.606, 0.606, 0.394) and v._held[0] == pytest.approx(u_sp, abs=1e-12)
    v.set_attitude_target(RATES_ONLY, LEVEL, (1.0, 0.0, 0.0), 0.5)
    v.step()  # step k + 1
    assert v.plant.motors == pytest.approx(tuple(0.5 + 0.08 * (u - 0.5) for u in u_sp), abs=1e-12)
    assert v.state.body_rates_rad_s[0] > 0.0
    v = offboard(motor_time_constant_s=0.002)  # tau < dt: min(dt/tau, 1) = 1, the command at once
    v.set_attitude_target(RATES_ONLY, LEVEL, (1.0, 0.0, 0.0), 0.5)
    v.step()
    v.step()
    assert v.plant.motors == pytest.approx(u_sp, abs=1e-12)


def test_motor_lag_is_a_forward_euler_first_order_step():
    """Spec 5.1.1: each step u += 0.08 (u_sp - u): after n steps of a held command, u_sp + (u0 - u_sp) 0.92^n."""
    v = MockVehicle(MockSettings(armed_at_boot=True))
    v.plant.motors = (0.5,) * 4
    sp = (0.9, 0.1, 0.5, 0.3)
    for _ in range(10):
        v.plant.step(v.state, sp, 0.0, DT)
    assert v.plant.motors == pytest.approx(tuple(s + (0.5 - s) * 0.92**10 for s in sp), abs=1e-12)


def test_mock_flies_attitude_and_rates_as_the_px4_sitl_did():
    """PX4 v1.17 SITL (SIH sihsim_quadx, fly.sh --takeoff 10, OFFBOARD, every ATTITUDE at 250 Hz answered at
    once, thrust 0.5/cos tilt; two flights, 3 s each; 1.7-3.8 % of ticks had no ATTITUDE and so no message):

    | setpoint                                    | roll after 3 s [deg] |
    | type_mask 0, q roll 10 deg, rates 0         | 4.1, 3.8             |
    | type_mask 7, q roll 10 deg                  | 10.0, 9.9            |
    | type_mask 0, q level, roll rate 0.3 rad/s   | 43.3, 43.6           |
    | type_mask 128, roll rate 0.3 rad/s          | 49.7, 50.9           |

    The raw body rates fly on ticks with a message; mc_att_control's output only on the ticks without one. The
    mock, with every 30th message missing (3.3 %), on the SIH airframe without gyro noise, lands in between."""
    sih = dict(NAMED_AIRFRAMES["px4-sih-quadx"], gyro_noise_deg_s=(0.0, 0.0, 0.0))
    runs = {
        "both, q 10 deg": (BOTH, from_euler(10 * DEG, 0, 0), (0.0, 0.0, 0.0), (2.0, 6.0)),
        "q 10 deg": (ATTITUDE_ONLY, from_euler(10 * DEG, 0, 0), (0.0, 0.0, 0.0), (9.8, 10.2)),
        "both, roll rate": (BOTH, LEVEL, (0.3, 0.0, 0.0), (38.0, 47.0)),
        "roll rate": (RATES_ONLY, LEVEL, (0.3, 0.0, 0.0), (48.5, 52.5)),
    }
    for name, (mask, q, rates, (low, high)) in runs.items():
        v = offboard(**sih)
        for k in range(750):
            if k % 30 != 29:
                tilt = max(math.cos(v.state.euler_rad[0]) * math.cos(v.state.euler_rad[1]), 0.6)
                v.set_attitude_target(mask, q, rates, min(0.5 / tilt, 0.8))
            v.step()
        assert low < v.state.euler_rad[0] / DEG < high, name
