"""PX4's rules for an offboard client, as Commander and the MAVLink receiver apply them, and its controllers.

- SET_ATTITUDE_TARGET counts as the offboard signal in any mode, and is flown only if it arrived in OFFBOARD
  (mavlink_receiver.cpp publishes the setpoints only while nav_state is OFFBOARD: spec 1.1, 1.4); right after
  the switch the rate loop holds the previous mode's setpoint (zero rates at MPC_THR_HOVER) until the first
  setpoint sent in OFFBOARD. OFFBOARD is refused
  (TEMPORARILY_REJECTED) unless a setpoint arrived within the last COM_OF_LOSS_T (offboardCheck.cpp
  ``data_is_recent``); in OFFBOARD with no setpoint for COM_OF_LOSS_T the vehicle switches to the mode
  COM_OBL_RC_ACT names (failsafe.cpp ``fromOffboardLossActParam``; 0, the default: POSCTL), where, as in every
  non-offboard mode, the body-rate setpoint is zero. A mode change Commander refuses is TEMPORARILY_REJECTED; one
  naming no mode it handles is ACCEPTED and changes nothing (Commander.cpp ``handle_command``).
- Rates are a rate setpoint only with the roll and pitch rates given; an ignored yaw rate becomes the filtered
  yaw rate of the tick the setpoint arrives, held until the next one (MulticopterRateControl.cpp, spec 1.4);
  THROTTLE_IGNORE commands zero thrust; thrust is clipped to [0, 1].
- Streams at boot: the onboard MAVLink instance PX4 SITL starts on 14580 -> 14540 (``-m onboard``,
  mavlink_main.cpp ``MAVLINK_MODE_ONBOARD``): ATTITUDE 100 Hz, ATTITUDE_QUATERNION 50 Hz, ATTITUDE_TARGET 10 Hz.
- Controllers: ``sitl_mock.px4.control``.
- With a plant that can move (not the rig): the land detector (``land_detector``: EXTENDED_SYS_STATE, the rate
  integrators held while landed or maybe landed, "Takeoff detected" / "Landing detected"), the position-controlled
  modes (``flight_tasks``: AUTO.TAKEOFF, AUTO.LOITER, AUTO.LAND, POSCTL and ALTCTL with centred sticks), Commander's
  auto-disarm (``handleAutoDisarm``: COM_DISARM_LAND after a landing, COM_SPOOLUP_TIME + COM_DISARM_PRFLT after an
  arming without take-off) and its arming checks (refused, TEMPORARILY_REJECTED with "Arming denied: Resolve system
  health failures first", in a mode that cannot run: OFFBOARD without a recent setpoint, a position mode without a
  position estimate, AUTO.LAND). Disarmed, every mode change is accepted (``UserModeIntention::change``: OFFBOARD
  shows in HEARTBEAT without a setpoint) and no failsafe acts (``FailsafeBase``: no action while disarmed), on the
  rig too.
"""

from __future__ import annotations

import math

import numpy as np

from funnelpilot.types import VehicleState
from funnelpilot.vehicle.kinematics import euler_to_quaternion
from sitl_mock.airframe import FRAMES
from sitl_mock.autopilot import Autopilot, Target
from sitl_mock.params import ParamTable
from sitl_mock.protocol import (
    FLAG_CUSTOM,
    MASK_THROTTLE_IGNORE,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_LANDED_STATE_IN_AIR,
    MAV_LANDED_STATE_LANDING,
    MAV_LANDED_STATE_ON_GROUND,
    MAV_LANDED_STATE_TAKEOFF,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MSG_ALTITUDE,
    MSG_ATTITUDE,
    MSG_ATTITUDE_QUATERNION,
    MSG_ATTITUDE_TARGET,
    MSG_EXTENDED_SYS_STATE,
    MSG_GLOBAL_POSITION_INT,
    MSG_LOCAL_POSITION_NED,
    MSG_VFR_HUD,
    SEVERITY_CRITICAL,
    SEVERITY_INFO,
)
from sitl_mock.px4.control import Px4Control
from sitl_mock.px4.flight_tasks import (
    AUTO_LAND,
    AUTO_LOITER,
    AUTO_TAKEOFF,
    Px4Flight,
    prevents_arming,
    requires_position,
    task_of,
)
from sitl_mock.px4.hover_thrust import HoverThrustEstimator, HteParams
from sitl_mock.px4.land_detector import (
    Hysteresis,
    LandDetected,
    LandDetectorInputs,
    LandDetectorParams,
    MulticopterLandDetector,
)
from sitl_mock.px4.modes import (
    PX4_AUTO,
    PX4_OFFBOARD,
    PX4_OFFBOARD_LOSS_MODES,
    PX4_POSCTL,
    PX4_UNSUPPORTED_MODE,
    px4_custom_mode,
    px4_mode_flags,
    px4_mode_name,
    px4_mode_of,
    px4_requested_mode,
)
from sitl_mock.px4.params import px4_params
from sitl_mock.settings import PX4, MockSettings

_ZERO_RATES = (0.0, 0.0, 0.0)


class Px4Autopilot(Autopilot):
    flavor = PX4
    boot_mode = px4_custom_mode(PX4_POSCTL)
    force_arm_magic = 21196
    #: the onboard link's streams (mavlink_main.cpp MAVLINK_MODE_ONBOARD; the SITL's 14540 link carries them:
    #: LOCAL_POSITION_NED 30 Hz, GLOBAL_POSITION_INT 50, ALTITUDE 10, EXTENDED_SYS_STATE 5, VFR_HUD 10)
    default_intervals_s = {
        MSG_ATTITUDE: 0.01,
        MSG_ATTITUDE_QUATERNION: 0.02,
        MSG_ATTITUDE_TARGET: 0.1,
        MSG_LOCAL_POSITION_NED: 1.0 / 30.0,
        MSG_GLOBAL_POSITION_INT: 0.02,
        MSG_ALTITUDE: 0.1,
        MSG_EXTENDED_SYS_STATE: 0.2,
        MSG_VFR_HUD: 0.1,
    }

    def __init__(self, settings: MockSettings) -> None:
        self.params = ParamTable(px4_params(settings), settings.params, PX4)
        self.control_loops = Px4Control(self.params, settings.dt_s, FRAMES[settings.frame])
        self._last_seen_t = -math.inf  #: arrival time of the last setpoint the controllers saw [s]
        self._flown: Target | None = None  #: the last setpoint that arrived in OFFBOARD (what the controllers see)
        self._yaw_hold = 0.0  #: an ignored yaw rate's setpoint: the filtered yaw rate when its setpoint arrived
        self.flight = Px4Flight(self.params, settings.dt_s)
        self.detector = MulticopterLandDetector()
        self.hte = HoverThrustEstimator()
        self._detector_version = -1
        self.land = LandDetected(True, True, True, False, False)  #: vehicle_land_detected of the last cycle
        self.thrust_sp = 0.0  #: the collective of the last tick (what the land detector reads)
        self._climb_rate_control = False
        self._trajectory_vz = math.nan
        self._taken_off = False  #: _have_taken_off_since_arming
        self._armed_t: float | None = None
        self._auto_disarm = Hysteresis(False)
        self._after_disarm = self.boot_mode  #: _nav_state_after_disarming

    def mode_name(self, custom_mode: int) -> str:
        return px4_mode_name(custom_mode)

    def mode_flags(self, custom_mode: int) -> int:
        return px4_mode_flags(custom_mode)

    def in_offboard(self, custom_mode: int) -> bool:
        return (int(custom_mode) >> 16) & 0xFF == PX4_OFFBOARD  # px4_mode_of's main mode, inlined

    def set_mode_command(self, vehicle, base_mode: int, main: int, sub: int) -> int:
        """PX4's DO_SET_MODE (and SET_MODE, which PX4 turns into it), as Commander's ``handle_command`` answers it:
        a mode it refuses (OFFBOARD without a recent setpoint, an AUTO sub mode it does not handle) is
        TEMPORARILY_REJECTED; one naming no mode it handles is ACCEPTED and changes nothing."""
        custom_mode = px4_requested_mode(base_mode, main, sub)
        if custom_mode is None:
            return MAV_RESULT_ACCEPTED
        if custom_mode == PX4_UNSUPPORTED_MODE:
            return MAV_RESULT_TEMPORARILY_REJECTED
        if vehicle.armed and not self.can_run(vehicle, custom_mode) and not _is_land(custom_mode):
            return MAV_RESULT_TEMPORARILY_REJECTED  # disarmed, any mode is taken (UserModeIntention::change)
        vehicle.switch_mode(custom_mode)
        return MAV_RESULT_ACCEPTED

    def can_run(self, vehicle, custom_mode: int) -> bool:
        """``canRun``: OFFBOARD needs a setpoint within COM_OF_LOSS_T; the position modes a position estimate."""
        if px4_mode_of(custom_mode)[0] == PX4_OFFBOARD:
            return self._setpoint_fresh(vehicle)
        return vehicle.position_valid or not requires_position(custom_mode)

    def set_custom_mode(self, vehicle, custom_mode: int) -> int:
        main, sub = px4_mode_of(custom_mode)
        return self.set_mode_command(vehicle, FLAG_CUSTOM, main, sub)

    def _setpoint_fresh(self, vehicle) -> bool:
        """PX4 offers OFFBOARD only while the offboard signal is recent: a setpoint within COM_OF_LOSS_T
        (offboardCheck.cpp ``data_is_recent``)."""
        last = vehicle.last_setpoint_t
        return last is not None and vehicle.t_s - last <= self.params["COM_OF_LOSS_T"] + 1e-9

    def setpoint(self, vehicle, type_mask, attitude, rates, ignored, thrust) -> Target | None:
        """``handle_message_set_attitude_target``: an attitude (bit 7 clear) and/or body rates (bits 0 and 1 clear;
        an ignored yaw rate is NaN) count as the offboard signal, and are flown if they arrived in OFFBOARD; a
        message with neither does nothing. THROTTLE_IGNORE commands zero thrust (``fill_thrust`` is not
        called); thrust is clipped to [0, 1]."""
        body_rates = not (ignored[0] or ignored[1])
        if attitude is None and not body_rates:
            return None
        if ignored[2]:
            rates = np.array((rates[0], rates[1], math.nan))
        thrust = 0.0 if type_mask & MASK_THROTTLE_IGNORE else min(max(thrust, 0.0), 1.0)
        target = Target(rates, thrust, attitude, vehicle.t_s, None, body_rates)
        if self.in_offboard(vehicle.custom_mode):  # published only in OFFBOARD (spec 1.1); else only the signal
            self._flown = target
        return target

    def mode_changed(self, vehicle, old: int, new: int) -> None:
        """Entering OFFBOARD: what arrived before is not flown; the rate loop holds the previous mode's setpoint
        until the first setpoint sent in OFFBOARD (spec 1.4). Another mode: its flight task starts from the
        vehicle's state (a take-off keeps its target: MAV_CMD_NAV_TAKEOFF set it)."""
        if self.in_offboard(new) and not self.in_offboard(old):
            self._flown = None
        if not (_is_land(new) or _is_takeoff(new) or prevents_arming(new)):
            self._after_disarm = new
        if not vehicle.on_rig:
            tr = vehicle.translation
            yaw = float(vehicle.state.euler_rad[2])
            altitude = self.flight.takeoff_alt_amsl if _is_takeoff(new) else None
            self.flight.start(task_of(new), tr.position_ned_m, tr.velocity_ned_m_s, yaw)
            self.flight.takeoff_alt_amsl = altitude
            if _is_takeoff(new) and vehicle.armed:
                self._takeoff_text(vehicle)

    def _takeoff_text(self, vehicle) -> None:
        if self.flight.takeoff_alt_amsl is None:
            alt = self.params["MIS_TAKEOFF_ALT"]
            vehicle.statustext(SEVERITY_INFO, f"Using default takeoff altitude: {alt:.1f} m\t")

    def command(self, vehicle, command_id: int, params: tuple) -> int | None:
        """MAV_CMD_NAV_TAKEOFF (Commander ``handle_command``: the intention AUTO.TAKEOFF, refused armed where it
        cannot run; param7 the height AMSL, NaN: MIS_TAKEOFF_ALT) and MAV_CMD_NAV_LAND (AUTO.LAND, always)."""
        if command_id == MAV_CMD_NAV_TAKEOFF:
            mode = px4_custom_mode(PX4_AUTO, AUTO_TAKEOFF)
            if vehicle.armed and not self.can_run(vehicle, mode):
                return MAV_RESULT_TEMPORARILY_REJECTED
            alt = float(params[6])
            self.flight.takeoff_alt_amsl = alt if math.isfinite(alt) else None
            if vehicle.custom_mode == mode:
                vehicle.switch_mode(px4_custom_mode(PX4_AUTO, AUTO_LOITER))  # a new take-off: start it again
            vehicle.switch_mode(mode)
            self.flight.takeoff_alt_amsl = alt if math.isfinite(alt) else None
            return MAV_RESULT_ACCEPTED
        if command_id == MAV_CMD_NAV_LAND:
            vehicle.statustext(SEVERITY_INFO, "Landing at current position\t")
            vehicle.switch_mode(px4_custom_mode(PX4_AUTO, AUTO_LAND))
            return MAV_RESULT_ACCEPTED
        return None

    def arming_refusal(self, vehicle):
        """Commander ``arm``: refused (TEMPORARILY_REJECTED) in a mode that cannot run or prevents arming."""
        mode = vehicle.custom_mode
        if not self.can_run(vehicle, mode) or prevents_arming(mode):
            text = "Arming denied: Resolve system health failures first\t"
            return MAV_RESULT_TEMPORARILY_REJECTED, [(SEVERITY_CRITICAL, text)]
        return None

    def disarm_refusal(self, vehicle, param2: float):
        """Commander ``disarm``: not while flying (neither landed nor maybe landed) unless forced (param2 21196):
        TEMPORARILY_REJECTED, "Disarming denied: not landed". Not on the rig (it is held, never flying)."""
        if vehicle.on_rig or param2 == 21196.0 or self.land.landed or self.land.maybe_landed:
            return None
        return MAV_RESULT_TEMPORARILY_REJECTED, [(SEVERITY_CRITICAL, "Disarming denied: not landed\t")]

    def armed_changed(self, vehicle, armed: bool, in_air: bool) -> None:
        """Arming: "Armed by external command", the take-off state from spool-up (in the air: flying already);
        disarming: back to the mode kept for after disarming (AUTO.LAND and AUTO.TAKEOFF are left)."""
        self._taken_off = False
        self._auto_disarm = Hysteresis(False)
        self.flight.reset()
        grounded = not (armed and (in_air or vehicle.on_rig))  # armed in the air: flying, no ground contact
        self.land = LandDetected(grounded, grounded, grounded, False, False)
        self.detector = MulticopterLandDetector(self.detector.params)
        if armed:
            self._armed_t = vehicle.t_s
            if not vehicle.on_rig:
                vehicle.statustext(SEVERITY_INFO, "Armed by external command\t")
                tr = vehicle.translation
                self.flight.start(task_of(vehicle.custom_mode), tr.position_ned_m, tr.velocity_ned_m_s,
                                  float(vehicle.state.euler_rad[2]))  # fmt: skip
                if in_air:
                    self.flight.takeoff.state = 5  # FLIGHT: armed in the air
                    self._taken_off = True
                    self.detector.landed.state = self.detector.maybe_landed.state = False
                    self.detector.ground_contact.state = False
                if _is_takeoff(vehicle.custom_mode):
                    self._takeoff_text(vehicle)
        else:
            self._armed_t = None
            if vehicle.custom_mode != self._after_disarm and (
                _is_land(vehicle.custom_mode) or _is_takeoff(vehicle.custom_mode)
            ):
                vehicle.switch_mode(self._after_disarm)

    def landed_state(self, vehicle) -> int:
        """EXTENDED_SYS_STATE (streams/EXTENDED_SYS_STATE.hpp): ON_GROUND when the land detector says landed,
        else TAKEOFF or LANDING while the navigator's setpoint is a take-off or a landing, else IN_AIR (the rig: in
        the air)."""
        if vehicle.on_rig:
            return super().landed_state(vehicle)
        if self.land.landed:
            return MAV_LANDED_STATE_ON_GROUND
        if _is_takeoff(vehicle.custom_mode) and not self.flight.takeoff_done:
            return MAV_LANDED_STATE_TAKEOFF
        if _is_land(vehicle.custom_mode):
            return MAV_LANDED_STATE_LANDING
        return MAV_LANDED_STATE_IN_AIR

    def failsafes(self, vehicle) -> None:
        if not vehicle.armed:
            return  # FailsafeBase: no action while disarmed
        if not vehicle.on_rig:
            self._auto_disarm_check(vehicle)
            if not vehicle.armed:
                return
            if _is_takeoff(vehicle.custom_mode) and self.flight.takeoff_done:
                hold = list(self.flight.target)  # the navigator: take-off -> loiter at the take-off's point
                vehicle.switch_mode(px4_custom_mode(PX4_AUTO, AUTO_LOITER))
                self.flight.target = hold
        if self.in_offboard(vehicle.custom_mode):
            loss_s = self.params["COM_OF_LOSS_T"]
            last = vehicle.last_setpoint_t
            if last is None or vehicle.t_s - last > loss_s + 1e-9:
                action = int(self.params["COM_OBL_RC_ACT"])
                custom_mode = px4_custom_mode(*PX4_OFFBOARD_LOSS_MODES[action])
                name = px4_mode_name(custom_mode)
                vehicle._event(f"offboard lost (no setpoint for {loss_s:g} s) -> {name} (COM_OBL_RC_ACT {action})")
                if vehicle.on_rig:
                    vehicle.custom_mode = custom_mode
                else:
                    vehicle.switch_mode(custom_mode)

    def _auto_disarm_check(self, vehicle) -> None:
        """Commander ``handleAutoDisarm``: landed for COM_DISARM_LAND after a take-off; COM_SPOOLUP_TIME +
        COM_DISARM_PRFLT after arming without one."""
        p = self.params
        t = vehicle.t_s
        if p["COM_DISARM_LAND"] > 0.0 and self._taken_off:
            self._auto_disarm.delay_s = p["COM_DISARM_LAND"]
            due = self._auto_disarm.update(self.land.landed, t)
        elif p["COM_DISARM_PRFLT"] > 0.0 and not self._taken_off:
            self._auto_disarm.delay_s = p["COM_SPOOLUP_TIME"] + p["COM_DISARM_PRFLT"]
            due = self._auto_disarm.update(True, t)
        else:
            due = False
        if due:
            why = "landing" if self._taken_off else "auto preflight disarming"
            vehicle.statustext(SEVERITY_INFO, f"Disarmed by {why}\t")
            vehicle.disarm(why)

    def sense(self, gyro: tuple) -> None:
        self.control_loops.filter_gyro(gyro)

    def sense_state(self) -> tuple | None:
        return self.control_loops.sense_state()

    def set_sense_state(self, state: tuple) -> None:
        self.control_loops.set_sense_state(state)

    def act(self, vehicle, state: VehicleState, dt_s: float) -> tuple:
        """The rate setpoint of the tick: outside OFFBOARD (or before a setpoint sent in OFFBOARD) zero rates at
        MPC_THR_HOVER; body rates as sent (an ignored yaw rate: the filtered yaw rate of the tick the setpoint
        arrived, held); an attitude through ``attitude_rates``, unless body rates came with it and a message
        arrived since the last tick (both publish the rate setpoint: the receiver's is the newer; so PX4 v1.17
        SITL flies it, ``tests/test_mock_px4.py``)."""
        loops = self.control_loops
        w = loops.rate_f  # the gyro filtered by ``sense`` this tick
        target = self._flown
        q_sp = None
        offboard = target is not None and self.in_offboard(vehicle.custom_mode)
        task = None if vehicle.on_rig or offboard else task_of(vehicle.custom_mode)
        if task is not None:
            rate_sp, thrust, q_sp = self._position_mode(vehicle, state, w)
        elif not offboard:
            rate_sp, thrust = _ZERO_RATES, self.params["MPC_THR_HOVER"]
            self._climb_rate_control, self._trajectory_vz = False, math.nan
        else:
            self._climb_rate_control, self._trajectory_vz = False, math.nan
            fresh = target.t_s > self._last_seen_t
            self._last_seen_t = target.t_s
            rate_sp, thrust, q_sp = tuple(target.body_rates_rad_s.tolist()), target.thrust, target.attitude_q
            if q_sp is not None and not (target.body_rates_set and fresh):
                q = tuple(euler_to_quaternion(state.euler_rad).tolist())
                rate_sp = loops.attitude_rates(q, tuple(q_sp.tolist()), rate_sp[2])  # yaw rate: NaN if ignored
            elif rate_sp[2] != rate_sp[2]:  # yaw ignored: the rate of the arrival tick, held (spec 1.4)
                if fresh:
                    self._yaw_hold = w[2]
                rate_sp = (rate_sp[0], rate_sp[1], self._yaw_hold)
        self.thrust_sp = thrust
        if not vehicle.on_rig:
            self._detect(vehicle, w)
        motors = loops.rates_to_motors(rate_sp, thrust)
        return motors, np.array(loops.rate_sp), thrust, q_sp

    def _position_mode(self, vehicle, state: VehicleState, w: tuple) -> tuple:
        """A position-controlled mode's tick (``flight_tasks``): the attitude setpoint through mc_att_control."""
        tr = vehicle.translation
        nav = vehicle.navigation
        h = -tr.position_ned_m[2]
        dist = h if 0.0 <= h <= 100.0 else None  # SIH's range sensor (SIH_DISTSNSR_MAX)
        pos, vel = nav.position_ned_m, nav.velocity_ned_m_s
        estimate = self.hte.hover if self.hte.valid else None
        sp = self.flight.update(
            vehicle.t_s, vehicle.armed, self.land.landed, self.land.ground_contact, pos, vel, tr.accel_ned_m_s2,
            nav.alt_amsl_m, dist, estimate,
        )  # fmt: skip
        self._climb_rate_control, self._trajectory_vz = sp.climb_rate_control, sp.trajectory_vz
        q = tuple(euler_to_quaternion(state.euler_rad).tolist())
        rate_sp = self.control_loops.attitude_rates(q, sp.q_sp, math.nan)
        return (rate_sp[0], rate_sp[1], rate_sp[2]), sp.thrust, np.array(sp.q_sp)

    def _detect(self, vehicle, w: tuple) -> None:
        """The land detector's cycle (on every tick), its events, and the rate integrators' hold."""
        p = self.params
        if self._detector_version != p.version:
            self.detector.set_params(
                LandDetectorParams(
                    p["LNDMC_TRIG_TIME"], p["LNDMC_Z_VEL_MAX"], p["LNDMC_XY_VEL_MAX"], math.radians(p["LNDMC_ROT_MAX"]),
                    p["MPC_THR_MIN"], p["MPC_THR_HOVER"], p["MPC_MANTHR_MIN"], p["MPC_LAND_SPEED"], p["MPC_LAND_CRWL"],
                )
            )  # fmt: skip
            self.hte.params = HteParams(
                p["HTE_HT_NOISE"], p["HTE_ACC_GATE"], p["HTE_HT_ERR_INIT"], p["HTE_VXY_THR"], p["HTE_VZ_THR"],
                p["HTE_THR_RANGE"], p["MPC_THR_HOVER"],
            )  # fmt: skip
            self._detector_version = p.version
        tr = vehicle.translation
        a = tr.accel_ned_m_s2
        specific = math.sqrt(a[0] * a[0] + a[1] * a[1] + (a[2] - 9.80665) ** 2)
        h = -tr.position_ned_m[2]
        q = vehicle.state.euler_rad
        tilt_cos = math.cos(q[0]) * math.cos(q[1])
        v = tr.velocity_ned_m_s
        in_air = not self.land.landed and h > 1.0
        self.hte.update(
            vehicle.t_s, vehicle.armed, in_air, -a[2], self.thrust_sp * tilt_cos, (math.hypot(v[0], v[1]), v[2])
        )
        estimate = self.hte.hover if (self.hte.valid and p["MPC_USE_HTE"] != 0) else None
        inputs = LandDetectorInputs(
            vehicle.armed, self.thrust_sp, tr.velocity_ned_m_s, w, specific, h if 0.0 <= h <= 100.0 else None,
            self._climb_rate_control, self._trajectory_vz, True, estimate,
        )  # fmt: skip
        was = self.land
        self.land = now = self.detector.update(vehicle.t_s, inputs)
        if vehicle.armed and was.landed and not now.landed:
            vehicle.statustext(SEVERITY_INFO, "Takeoff detected\t")
            self._taken_off = True
        elif vehicle.armed and now.landed and not was.landed:
            vehicle.statustext(SEVERITY_INFO, "Landing detected\t")
        self.control_loops.landed = now.landed or now.maybe_landed

    @property
    def hover_thrust(self) -> float:
        return self.params["MPC_THR_HOVER"]

    @property
    def reported_rates(self) -> tuple:
        """ATTITUDE's body rates: ``vehicle_angular_velocity``, the filtered gyro [rad/s]."""
        return self.control_loops.rate_f

    def reset(self, state: VehicleState) -> None:
        self.control_loops.reset()
        self._last_seen_t = -math.inf


def _is_takeoff(custom_mode: int) -> bool:
    return px4_mode_of(custom_mode) == (PX4_AUTO, AUTO_TAKEOFF)


def _is_land(custom_mode: int) -> bool:
    return px4_mode_of(custom_mode) == (PX4_AUTO, AUTO_LAND)
