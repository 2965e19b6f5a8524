"""The flavours' take-off, hold and landing on JSBSim's F450 (pure MockVehicle, no sockets), against what PX4 v1.17
and ArduPilot 4.5.5 SITL did with the same commands (docs/mock.md "The mock beside the SITLs": flown with
/tmp-side scripts; the bands below hold each SITL figure and the mock's), the refusals and auto-disarms with their
STATUSTEXTs, GUIDED_NOGPS on the ground, and the rig keeping today's rules."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pytest

pytest.importorskip("jsbsim", reason="the jsbsim-f450 plant needs the 'plant' extra: pip install -e '.[plant]'")

from funnelpilot.config import load_config  # noqa: E402
from sitl_mock.px4.modes import px4_custom_mode  # noqa: E402
from sitl_mock.settings import ARDUPILOT, PX4, settings_from_config  # noqa: E402
from sitl_mock.vehicle import MockVehicle  # noqa: E402

from .test_mock import RATES_ONLY  # noqa: E402

ON_GROUND, IN_AIR, TAKEOFF, LANDING = 1, 2, 3, 4
ACCEPTED, TEMPORARILY_REJECTED, FAILED = 0, 1, 4
PX4_POSCTL, PX4_OFFBOARD = px4_custom_mode(3), px4_custom_mode(6)
PX4_TAKEOFF, PX4_LOITER, PX4_LAND = px4_custom_mode(4, 2), px4_custom_mode(4, 3), px4_custom_mode(4, 6)
AP_GUIDED, AP_LOITER, AP_LAND, AP_BRAKE, AP_GUIDED_NOGPS = 4, 5, 9, 17, 20
NAN = math.nan


class Sample(NamedTuple):
    t: float
    h: float
    vz: float
    landed_state: int
    armed: bool
    mode: int
    on_ground: bool


class Flight:
    """A vehicle stepped in sim time, sampled every step, its STATUSTEXTs collected with their times."""

    def __init__(self, flavor: str, **overrides) -> None:
        settings = settings_from_config(load_config(None), flavor, plant="jsbsim-f450", **overrides)
        self.v = MockVehicle(settings)
        self.samples: list[Sample] = []
        self.texts: list[tuple[float, str]] = []

    def run(self, seconds: float, until=None) -> None:
        v = self.v
        for _ in range(round(seconds / v.dt_s)):
            v.step()
            tr = v.translation
            self.samples.append(
                Sample(
                    v.t_s,
                    -tr.position_ned_m[2],
                    tr.velocity_ned_m_s[2],
                    v.landed_state,
                    v.armed,
                    v.custom_mode,
                    tr.on_ground,
                )
            )
            self.texts += [(v.t_s, text.strip()) for _, text in v.statustexts]
            v.statustexts.clear()
            if until is not None and until(v):
                return

    def command(self, command_id: int, *params: float) -> int:
        result = self.v.command(command_id, tuple(params))
        self.texts += [(self.v.t_s, text.strip()) for _, text in self.v.statustexts]
        self.v.statustexts.clear()
        return result

    def text_t(self, text: str, after: float = 0.0) -> float | None:
        return next((t for t, x in self.texts if x == text and t >= after), None)

    def first(self, cond, after: float = 0.0) -> float | None:
        return next((s.t for s in self.samples if s.t >= after and cond(s)), None)

    def between(self, t0: float, t1: float) -> list[Sample]:
        return [s for s in self.samples if t0 <= s.t < t1]

    def timeline(self) -> list[int]:
        out: list[int] = []
        for s in self.samples:
            if not out or out[-1] != s.landed_state:
                out.append(s.landed_state)
        return out


def descent(samples: list[Sample], lo: float, hi: float) -> float:
    return float(np.mean([s.vz for s in samples if lo < s.h < hi]))


def test_px4_takes_off_holds_and_lands_as_px4_sitl_does():
    """AUTO.TAKEOFF to MIS_TAKEOFF_ALT 10 m (SITL: landed_state TAKEOFF 0.81 s after the command, climb at most
    1.49 m/s, IN_AIR and AUTO.LOITER 10.7 s after it at 9.4 m), AUTO.LOITER, AUTO.LAND (SITL: 0.97 m/s from 8 to 5 m,
    0.67 m/s from 5 to 2 m, MPC_LAND_CRWL below 1 m, ON_GROUND 4.0-4.6 s after touchdown, disarmed 2.0 s later)."""
    f = Flight(PX4, params={"MIS_TAKEOFF_ALT": 10.0})
    v = f.v
    f.run(1.0)
    assert v.custom_mode == PX4_POSCTL and f.command(400, 1, 0) == ACCEPTED
    f.run(1.0)
    assert f.command(22, NAN, 0, 0, NAN, NAN, NAN, NAN) == ACCEPTED and v.custom_mode == PX4_TAKEOFF
    cmd = v.t_s
    assert f.text_t("Using default takeoff altitude: 10.0 m") == pytest.approx(cmd)
    f.run(20.0, until=lambda v: v.custom_mode == PX4_LOITER)
    takeoff = f.first(lambda s: s.landed_state == TAKEOFF)
    in_air = f.first(lambda s: s.landed_state == IN_AIR)
    assert 0.6 < takeoff - cmd < 1.0 and f.text_t("Takeoff detected") == pytest.approx(takeoff, abs=0.01)
    assert 8.0 < in_air - cmd < 11.5 and v.custom_mode == PX4_LOITER
    climb = f.between(cmd, in_air)
    assert 1.4 < -min(s.vz for s in climb) < 1.55 and 9.1 < climb[-1].h < 9.6  # within NAV_MC_ALT_RAD
    f.run(10.0)
    hold = f.between(v.t_s - 4.0, v.t_s)
    assert abs(np.mean([s.h for s in hold]) - 10.0) < 0.1 and np.std([s.h for s in hold]) < 0.1
    assert f.command(176, 1, 4, 6) == ACCEPTED and v.custom_mode == PX4_LAND
    land = v.t_s
    f.run(40.0, until=lambda v: not v.armed)
    descent_samples = f.between(land, v.t_s)
    assert 0.8 < descent(descent_samples, 5.0, 8.0) < 1.05
    assert 0.6 < descent(descent_samples, 2.0, 5.0) < 0.8
    assert 0.25 < descent(descent_samples, 0.1, 0.9) < 0.4
    touchdown = f.first(lambda s: s.on_ground, after=land)
    on_ground = f.first(lambda s: s.landed_state == ON_GROUND, after=land)
    assert 3.0 < on_ground - touchdown < 5.0 and f.text_t("Landing detected") == pytest.approx(on_ground, abs=0.01)
    assert f.text_t("Disarmed by landing") - on_ground == pytest.approx(2.0, abs=0.02)  # COM_DISARM_LAND
    assert v.custom_mode == PX4_LOITER  # PX4 leaves AUTO.LAND for the mode kept for after disarming
    assert f.timeline() == [ON_GROUND, TAKEOFF, IN_AIR, LANDING, ON_GROUND]


def test_px4_ground_rules_refusals_and_disarms():
    f = Flight(PX4, params={"MIS_TAKEOFF_ALT": 10.0})
    v = f.v
    # disarmed, any mode is taken (UserModeIntention::change), OFFBOARD too; arming there is refused
    assert f.command(176, 1, 6) == ACCEPTED and v.custom_mode == PX4_OFFBOARD
    assert f.command(400, 1, 0) == TEMPORARILY_REJECTED and not v.armed
    assert f.texts[-1][1] == "Arming denied: Resolve system health failures first"
    assert f.command(176, 1, 4, 6) == ACCEPTED and f.command(400, 1, 0) == TEMPORARILY_REJECTED  # AUTO.LAND
    assert f.command(176, 1, 3) == ACCEPTED and f.command(400, 1, 0) == ACCEPTED
    f.run(12.0, until=lambda v: not v.armed)  # armed and never taken off: COM_SPOOLUP_TIME + COM_DISARM_PRFLT
    assert not v.armed and f.text_t("Disarmed by auto preflight disarming") == pytest.approx(11.0, abs=0.01)
    # MAV_CMD_NAV_TAKEOFF disarmed: the intention AUTO.TAKEOFF; arming in it takes off
    assert f.command(22, NAN, 0, 0, NAN, NAN, NAN, NAN) == ACCEPTED and v.custom_mode == PX4_TAKEOFF
    assert f.command(400, 1, 0) == ACCEPTED
    f.run(6.0)
    assert v.landed_state == TAKEOFF and f.samples[-1].h > 2.0
    assert f.command(400, 0, 0) == TEMPORARILY_REJECTED and v.armed  # not while flying
    assert f.texts[-1][1] == "Disarming denied: not landed"
    assert f.command(400, 0, 21196) == ACCEPTED and not v.armed  # forced
    no_fix = Flight(PX4, position_estimate_after_s=None)
    assert no_fix.command(400, 1, 0) == TEMPORARILY_REJECTED  # POSCTL needs a position estimate


def test_ardupilot_takes_off_holds_lands_and_loiters_down_as_ardupilot_sitl_does():
    """GUIDED with MAV_CMD_NAV_TAKEOFF 10 m one second after arming (SITL: landed_state TAKEOFF 2.26 s after the
    command, lift-off 2.8 s, climb at most 2.51 m/s, IN_AIR 9.3 s, 0.03 m over), the GUIDED hold, LAND (SITL:
    0.49 m/s, ON_GROUND 1.58 s after touchdown, disarmed 0.5 s later); again, BRAKE (held 10.05 m), then LOITER
    with the SITL's RC: down at 2.4 m/s (PILOT_SPEED_UP), ON_GROUND 1.42 s after touchdown, disarmed
    DISARM_DELAY (10.46 s) later."""
    f = Flight(ARDUPILOT)
    v = f.v
    f.run(1.0)
    assert f.command(176, 1, AP_GUIDED) == ACCEPTED and f.command(400, 1, 0) == ACCEPTED
    assert [x for _, x in f.texts] == ["Warning: Arming Checks Disabled", "Arming motors"]
    f.run(1.0)
    assert f.command(22, 0, 0, 0, 0, 0, 0, 10.0) == ACCEPTED
    cmd = v.t_s
    f.run(15.0, until=lambda v: v.landed_state == IN_AIR)
    takeoff = f.first(lambda s: s.landed_state == TAKEOFF)
    lift = f.first(lambda s: s.h > 0.1)
    in_air = f.first(lambda s: s.landed_state == IN_AIR)
    assert 2.0 < takeoff - cmd < 2.6 and 2.5 < lift - cmd < 3.1 and 8.8 < in_air - cmd < 10.0
    f.run(8.0)
    climb = f.between(cmd, v.t_s)
    assert 2.4 < -min(s.vz for s in climb) < 2.6 and max(s.h for s in climb) < 10.1
    hold = f.between(v.t_s - 5.0, v.t_s)
    assert abs(np.mean([s.h for s in hold]) - 10.0) < 0.05 and np.std([s.h for s in hold]) < 0.02
    assert f.command(176, 1, AP_LAND) == ACCEPTED and v.landed_state == LANDING
    land = v.t_s
    f.run(30.0, until=lambda v: not v.armed)
    assert 0.45 < descent(f.between(land, v.t_s), 0.5, 8.0) < 0.55
    touchdown = f.first(lambda s: s.on_ground, after=land)
    on_ground = f.first(lambda s: s.landed_state == ON_GROUND, after=land)
    assert 1.3 < on_ground - touchdown < 2.0 and 0.3 < f.text_t("Disarming motors", land) - on_ground < 0.7
    # again, then BRAKE and LOITER
    assert f.command(176, 1, AP_GUIDED) == ACCEPTED and f.command(400, 1, 0) == ACCEPTED
    f.run(1.0)
    assert f.command(22, 0, 0, 0, 0, 0, 0, 10.0) == ACCEPTED
    f.run(15.0, until=lambda v: v.landed_state == IN_AIR)
    f.run(3.0, until=lambda v: abs(v.translation.velocity_ned_m_s[2]) < 0.1)  # as the SITL's script waited
    assert f.command(176, 1, AP_BRAKE) == ACCEPTED
    brake = v.t_s
    f.run(5.0)
    assert all(abs(s.h - 10.0) < 0.15 for s in f.between(brake, v.t_s))
    assert f.command(176, 1, AP_LOITER) == ACCEPTED
    loiter = v.t_s
    f.run(25.0, until=lambda v: not v.armed)
    assert 2.35 < descent(f.between(loiter, v.t_s), 0.5, 8.0) < 2.55  # the stick at its bottom: PILOT_SPEED_UP
    touchdown = f.first(lambda s: s.on_ground, after=loiter)
    on_ground = f.first(lambda s: s.landed_state == ON_GROUND, after=loiter)
    assert 1.2 < on_ground - touchdown < 1.7
    assert f.text_t("Disarming motors", loiter) - on_ground == pytest.approx(10.45, abs=0.3)  # DISARM_DELAY
    assert f.timeline() == [ON_GROUND, TAKEOFF, IN_AIR, LANDING, ON_GROUND, TAKEOFF, IN_AIR, ON_GROUND]


def test_ardupilot_refusals_and_the_ground_disarm():
    f = Flight(ARDUPILOT, position_estimate_after_s=20.0)
    v = f.v
    assert f.command(176, 1, AP_LOITER) == ACCEPTED  # disarmed: any mode (Copter::set_mode ignores the checks)
    assert f.command(400, 1, 0) == FAILED and f.texts[-1][1] == "Arm: Need Position Estimate"
    assert f.command(176, 1, AP_LAND) == ACCEPTED
    assert f.command(400, 1, 0) == FAILED and f.texts[-1][1] == "Arm: LAND mode not armable"
    assert f.command(176, 1, AP_GUIDED_NOGPS) == ACCEPTED and f.command(400, 1, 0) == ACCEPTED
    assert f.command(176, 1, AP_LOITER) == FAILED and v.custom_mode == AP_GUIDED_NOGPS
    assert f.texts[-1][1] == "Mode change to LOITER failed: requires position"
    assert f.command(22, 0, 0, 0, 0, 0, 0, 10.0) == FAILED  # GUIDED_NOGPS has no user take-off
    f.run(11.0, until=lambda v: not v.armed)
    assert not v.armed and f.text_t("Disarming motors") == pytest.approx(10.0, abs=0.02)  # DISARM_DELAY
    f.run(10.0)  # the position estimate from 20 s on
    assert f.command(176, 1, AP_GUIDED) == ACCEPTED and f.command(22, 0, 0, 0, 0, 0, 0, 10.0) == FAILED  # disarmed


def test_ardupilot_guided_nogps_on_the_ground_idles_until_thrust_lifts_it():
    """``angle_control_run``: landed with no positive thrust, ground handling (ground idle, the controllers
    relaxed: the body-rate commands wind nothing up); a positive thrust spools up after the arming delay and the
    throttle takes it off, ending the landing as ArduPilot does (INTERNAL_ERROR flow_of_control)."""
    f = Flight(ARDUPILOT)
    v = f.v
    assert f.command(176, 1, AP_GUIDED_NOGPS) == ACCEPTED and f.command(400, 1, 0) == ACCEPTED
    for _ in range(round(4.0 / v.dt_s)):  # rates asked on the ground at zero thrust
        v.set_attitude_target(RATES_ONLY, (1.0, 0.0, 0.0, 0.0), np.array((1.0, -1.0, 1.0)), 0.0)
        f.run(v.dt_s)
    assert v.landed_state == ON_GROUND and f.samples[-1].on_ground
    assert max(v.plant.motors) < 0.1 and np.abs(v.state.euler_rad[:2]).max() < 0.02
    assert all(abs(pid.integrator) < 1e-6 for pid in v.autopilot.attitude_control.rate.pids)
    for _ in range(round(3.0 / v.dt_s)):
        v.set_attitude_target(RATES_ONLY, (1.0, 0.0, 0.0, 0.0), np.zeros(3), 0.55)
        f.run(v.dt_s)
    assert v.landed_state == IN_AIR and f.samples[-1].h > 0.5
    assert "Internal Errors 0x100000" in [x for _, x in f.texts]


@pytest.mark.parametrize("flavor", [PX4, ARDUPILOT])
def test_on_the_rig_the_modes_hold_level_at_hover_thrust_and_it_never_lands(flavor):
    v = MockVehicle(settings_from_config(load_config(None), flavor, armed_at_boot=True))
    assert v.on_rig and v.landed_state == IN_AIR
    modes = [PX4_TAKEOFF, PX4_LOITER, PX4_LAND] if flavor == PX4 else [AP_GUIDED, AP_LOITER, AP_LAND, AP_BRAKE]
    for mode in modes:
        assert v.set_custom_mode(mode) == ACCEPTED
        for _ in range(250):
            v.step()
        if flavor == PX4:  # zero rates at MPC_THR_HOVER
            assert np.all(v.rate_sp_rad_s == 0.0)
        else:  # the attitude target level at its yaw, at MOT_THST_HOVER
            q = v.autopilot.attitude_control.attitude_target
            assert math.hypot(q[1], q[2]) < 1e-9 or abs(q[0]) < 1e-9
        assert v.thrust == pytest.approx(0.5) and v.armed and v.landed_state in (IN_AIR, LANDING, TAKEOFF)
    assert not v.statustexts
    assert v.arm_disarm(0.0) == ACCEPTED and v.landed_state == IN_AIR  # disarmed too: the rig holds it up
