"""The simulated vehicle: one autopilot flavour's rules and controllers flying one airframe. Pure, no sockets.

``MockVehicle`` is a state machine stepping on sim time (``t_s = step_index * dt_s`` since boot). The shell feeds it
decoded inputs (``set_attitude_target``, ``command``, ``set_param``) and calls ``step()`` once per physics step;
after each step ``due_messages()`` says which telemetry is due and ``measured`` holds the attitude to report
(delayed by ``latency_s`` and noisy by ``noise_deg``). Random draws (noise, loss) come from generators seeded with
``seed``, so a run is reproducible for the same inputs.

What is the same on both autopilots lives here: the clock, arming, the streams and SET_MESSAGE_INTERVAL, the
parameter table, the impairments, the step and the log's truth. What differs lives in the flavour's rooms, each
an ``Autopilot`` (``autopilot``): ``sitl_mock.px4`` (Commander's offboard rules, mc_att_control, mc_rate_control)
and ``sitl_mock.ardupilot`` (GUIDED's rules, AC_AttitudeControl and its rate PIDs). Both fly the same plant
(``plant``, a ``sitl_mock.plants.Plant``: ``mock.plant``): the controllers hand it four motor commands and it
returns the next state; ``translation`` is where the vehicle is. docs/mock.md names the source each rule follows.
"""

from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from funnelpilot.expressions import scalar_values
from funnelpilot.types import VehicleState
from funnelpilot.vehicle.kinematics import euler_to_quaternion, quaternion_to_euler
from funnelpilot.vehicle.rigid_body import no_disturbance
from sitl_mock.autopilot import Autopilot, Target
from sitl_mock.navigation import Home, Navigation, navigation
from sitl_mock.params import ParamTable
from sitl_mock.plants import RIGID_BODY, Translation, make_plant
from sitl_mock.protocol import (
    ATTITUDE_MESSAGES,
    MASK_ATTITUDE_IGNORE,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_UNSUPPORTED,
    MAX_INTERVAL_US,
    MSG_ATTITUDE,
    MSG_HEARTBEAT,
    MSG_SYS_STATUS,
    POSITION_STREAMS,
    RATE_IGNORE_MASK,
    RATE_IGNORED,
    STREAMABLE,
    param_int,
)
from sitl_mock.settings import ARDUPILOT, PX4, MockSettings

#: What a disarmed vehicle flies: motors off, no rate setpoint, no thrust.
_IDLE = ((0.0, 0.0, 0.0, 0.0), np.zeros(3), 0.0)
HALF_PI = 0.5 * math.pi
TWO_PI = 2.0 * math.pi


def _interval_steps(interval_s: float, dt_s: float) -> int | float:
    """A stream interval in physics steps: an int when it is a whole number of steps (within 1e-9), else the exact
    fraction (at least 1). A fractional interval is sent on the step at or after each multiple of the interval,
    as PX4's stream scheduler keeps the average rate (``_last_sent += interval``): 100 Hz at 4 ms steps is every
    3, 2, 3, 2, ... steps."""
    steps = max(1.0, interval_s / dt_s)
    whole = round(steps)
    return int(whole) if abs(steps - whole) <= 1e-9 * steps else steps


def canonical_euler(euler_rad: np.ndarray) -> np.ndarray:
    """Euler angles in their canonical ranges (roll, yaw in [-pi, pi], pitch in [-pi/2, pi/2]) [rad]."""
    return quaternion_to_euler(euler_to_quaternion(euler_rad))


def make_autopilot(settings: MockSettings) -> Autopilot:
    """The flavour's autopilot (its rules, parameters and controllers)."""
    if settings.flavor == PX4:
        from sitl_mock.px4.autopilot import Px4Autopilot

        return Px4Autopilot(settings)
    if settings.flavor == ARDUPILOT:
        from sitl_mock.ardupilot.autopilot import ArduPilotAutopilot

        return ArduPilotAutopilot(settings)
    raise ValueError(f"unknown flavor {settings.flavor!r}")


def default_params(settings: MockSettings) -> ParamTable:
    """The flavour's parameter table with ``settings.params`` applied; ValueError for an unknown name or a value
    the parameter's range refuses."""
    return make_autopilot(settings).params


class DisturbanceSignal:
    """d(t) of the scenario's three expressions, as the plant asks for it; the last few values are kept per time.

    ``RigidBody.step`` asks for d at t, t + dt/2 and t + dt (``RigidBody.prepare_disturbance`` asks for the next
    step's two while the vehicle waits for its client), the log's truth again at t. The arrays returned are
    read-only (shared between those callers).
    """

    def __init__(self, exprs) -> None:
        self._exprs = tuple(exprs)
        self._scalar = tuple(e.scalar_function() for e in self._exprs)
        self._values: dict[float, np.ndarray] = {}

    def floats(self, t_s: float) -> list[float]:
        """d(t_s) as three floats: the values of ``self(t_s)`` (``RigidBody`` asks one vehicle's this way)."""
        return scalar_values(self._exprs, self._scalar, float(t_s))

    def __call__(self, t_s: float | np.ndarray) -> np.ndarray:
        """d(t_s), (3,), or at an array of times (K,), (3, K) (the log's truth for several steps at once)."""
        if isinstance(t_s, np.ndarray):
            return np.array([e(t_s) + np.zeros_like(t_s) for e in self._exprs])
        d = self._values.get(t_s)
        if d is None:
            d = np.array(scalar_values(self._exprs, self._scalar, float(t_s)))
            d.flags.writeable = False
            if len(self._values) >= 8:
                del self._values[next(iter(self._values))]  # the oldest
            self._values[t_s] = d
        return d


class StepRecord(NamedTuple):
    """What one physics step flew: state at ``t_s`` [s] and the inputs held over [t_s, t_s + dt].

    (A NamedTuple rather than a frozen dataclass: one is built per step, at a fifth of the cost.)"""

    t_s: float
    euler_rad: np.ndarray
    body_rates_rad_s: np.ndarray
    rate_sp_rad_s: np.ndarray
    torque_nm: np.ndarray  #: applied (saturated) torque F [N m]
    disturbance_nm: np.ndarray | None  #: true d(t) [N m] (with ``truth=True``; an outside plant's: at once)
    delta_rad_s2: np.ndarray | None  #: true lumped Delta of eq. (3) [rad/s^2] (with ``truth=True``)
    armed: bool
    custom_mode: int
    body_accel_rad_s2: np.ndarray | None = None  #: omega_dot at ``t_s`` as an outside plant measured it [rad/s^2]


class MockVehicle:
    """The simulated autopilot and airframe of one flavour ("px4" | "ardupilot")."""

    def __init__(self, settings: MockSettings) -> None:
        self.settings = settings
        self.flavor = settings.flavor
        self.dt_s = float(settings.dt_s)
        dist = no_disturbance
        if settings.disturbance is not None:
            dist = DisturbanceSignal(settings.disturbance)
        self._disturbance = dist
        self.plant = make_plant(settings, dist)  #: what the autopilot flies (``sitl_mock.plants``, ``mock.plant``)
        self.autopilot = make_autopilot(settings)
        self.param_table = self.autopilot.params
        self.params = self.param_table.values  #: name -> (value, MAV_PARAM_TYPE), in the order PARAM_VALUE counts
        self.step_index = 0
        self.state: VehicleState = self.plant.state  #: attitude and body rates now
        self.armed = bool(settings.armed_at_boot)
        self.custom_mode = self.autopilot.boot_mode
        self.target: Target | None = None  #: the last setpoint accepted (flown in the offboard mode)
        self.attitude_sp_q: np.ndarray | None = None  #: the attitude flown in the last step (w, x, y, z), or None
        self.last_setpoint_t: float | None = None  #: sim time of the last setpoint that counts for the timeouts [s]
        self.rate_sp_rad_s = np.zeros(3)  #: the body-rate setpoint of the rate loop in the last step [rad/s]
        self.thrust = 0.0  #: the thrust flown in the last step [-]
        self.torque_nm = np.zeros(3)  #: the applied torque of the last step [N m]
        self.setpoints_received = 0
        self.setpoints_obeyed = 0
        self.setpoints_rejected = 0  #: malformed setpoints refused (non-finite values, bad quaternion)
        self.reboots = 0
        self.obeyed_since_boot = 0  #: setpoints obeyed since the last (re)boot
        self._boot_step = 0  #: step_index of the last (re)boot: time_boot_ms counts from there
        self.events: list[str] = []
        self.statustexts: list[tuple[int, str]] = []  #: (MAV_SEVERITY, text) to send (the server takes them)
        self.intervals_steps: dict[int, int | float] = {}  #: stream interval in steps (``_interval_steps``)
        for msg_id, interval_s in self.autopilot.default_intervals_s.items():
            self.intervals_steps[msg_id] = _interval_steps(interval_s, self.dt_s)
        self._heartbeat_steps = self._steps(1.0)
        self._rngs: tuple[np.random.Generator, ...] | None = None  #: (noise, outgoing loss, incoming loss), lazily
        self._held = _IDLE  #: (motor commands, rate setpoint [rad/s], thrust) the next physics step flies
        self._reported = self.state  #: the state ATTITUDE reports now (true attitude, the autopilot's gyro)
        self._tick_due = False  #: ``advance`` ran, ``finish_step`` not yet
        #: the step ``prepare_step`` had the plant compute ahead: (the state it starts from, the commands held, the
        #: state it reaches, ``_sense_ahead``'s), or None
        self._ahead: tuple | None = None
        if self.armed:
            self.autopilot.reset(self.state)
            in_air = self.plant.spin_at(self.autopilot.hover_thrust)  # the body held: the state is as it was
            self.autopilot.armed_changed(self, True, in_air)
            self._control()
        latency_steps = max(0, round(settings.latency_s / self.dt_s))
        self._history: deque[VehicleState] = deque([self._reported] * (latency_steps + 1), maxlen=latency_steps + 1)
        self.measured = self._measure()

    # ------------------------------------------------------------------ clock and status

    @property
    def t_s(self) -> float:
        """Sim time since boot [s]."""
        return self.step_index * self.dt_s

    @property
    def time_boot_ms(self) -> int:
        """Time since the last (re)boot [ms], as the uint32 of MAVLink."""
        return round((self.step_index - self._boot_step) * self.dt_s * 1000.0) % (1 << 32)  # as time_boot_ms_at

    @property
    def translation(self) -> Translation:
        """Where the vehicle is and how it moves, after the last physics step (``sitl_mock.plants.Translation``: NED
        from home [m], [m/s], [m/s^2], ground contact); on the rigid-body plant a fixed point on its test rig."""
        return self.plant.translation

    @property
    def on_rig(self) -> bool:
        """True on the rigid-body plant, a vehicle on a test rig: it cannot move, and the autopilots' rules of the
        ground, the land detectors and the position controllers stay off (its modes hold level at hover thrust)."""
        return self.plant.name == RIGID_BODY

    @property
    def position_valid(self) -> bool:
        """The autopilot has a position estimate (from ``mock.position_estimate_after_s`` on; never if null)."""
        after = self.settings.position_estimate_after_s
        return after is not None and self.t_s >= after - 1e-9

    @property
    def navigation(self) -> Navigation:
        """What the estimator reports (``sitl_mock.navigation``): the true translation and heading."""
        tr = self.plant.translation
        yaw = float(self.state.euler_rad[2])
        home = Home(*self.plant.home)
        return navigation(self.flavor, self.position_valid, tr.position_ned_m, tr.velocity_ned_m_s, yaw, home)

    @property
    def landed_state(self) -> int:
        """EXTENDED_SYS_STATE.landed_state (MAV_LANDED_STATE) of the flavour's land detector and modes."""
        return self.autopilot.landed_state(self)

    def statustext(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT (MAV_SEVERITY, text as the autopilot words it) and note it as an event."""
        self.statustexts.append((int(severity), text))
        self._event(f"statustext: {text.rstrip()}")

    @property
    def boot_mode(self) -> int:
        """The flavour's custom_mode at boot (PX4 POSCTL, ArduPilot STABILIZE)."""
        return self.autopilot.boot_mode

    def reboot(self) -> None:
        """The autopilot restarts (the airframe's physics go on): time_boot_ms restarts at 0, disarmed, the boot
        mode, no setpoint, the streams at their defaults; parameters are kept (stored on a real autopilot)."""
        self._event("rebooting")
        self._boot_step = self.step_index
        self.reboots += 1
        self.obeyed_since_boot = 0
        self.armed = False
        self.custom_mode = self.boot_mode
        self.target = self.attitude_sp_q = None
        self.last_setpoint_t = None
        self.autopilot.reset(self.state)
        self.autopilot.armed_changed(self, False, False)
        self.statustexts.clear()  # a reboot says nothing
        self._control()
        defaults = self.autopilot.default_intervals_s
        self.intervals_steps = {m: _interval_steps(i, self.dt_s) for m, i in defaults.items()}

    @property
    def mode_name(self) -> str:
        return self.autopilot.mode_name(self.custom_mode)

    @property
    def in_offboard(self) -> bool:
        """True in the mode that flies SET_ATTITUDE_TARGET (PX4 OFFBOARD, ArduPilot GUIDED / GUIDED_NOGPS)."""
        return self.autopilot.in_offboard(self.custom_mode)

    @property
    def base_mode(self) -> int:
        """HEARTBEAT.base_mode: CUSTOM_MODE_ENABLED, SAFETY_ARMED when armed, and the mode's class flags."""
        flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | self.autopilot.mode_flags(self.custom_mode)
        return flags | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)

    @property
    def system_status(self) -> int:
        """MAV_STATE: ACTIVE when armed, STANDBY otherwise."""
        return mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY

    @property
    def params_rejected(self) -> int:
        """PARAM_SET with a non-finite or out-of-range value."""
        return self.param_table.rejected

    def param(self, name: str) -> float:
        return self.params[name][0]

    def _steps(self, interval_s: float) -> int:
        return max(1, round(interval_s / self.dt_s))

    def _event(self, text: str) -> None:
        self.events.append(f"t={self.t_s:.3f} {text}")

    # ------------------------------------------------------------------ inputs

    def set_attitude_target(self, type_mask: int, q: np.ndarray, body_rates_rad_s: np.ndarray, thrust: float) -> bool:
        """Handle a SET_ATTITUDE_TARGET addressed to us; True if it is (or will be, PX4) flown."""
        self.setpoints_received += 1
        if type(q) is tuple and type(body_rates_rad_s) is tuple:  # floats off the wire: check them as floats
            if not all(map(math.isfinite, (*q, *body_rates_rad_s, thrust))):
                self.setpoints_rejected += 1
                return False
            rates = np.array(body_rates_rad_s, dtype=float)
            if not type_mask & MASK_ATTITUDE_IGNORE:  # the quaternion as an array only when it is flown
                q = np.array(q, dtype=float)
        else:
            q = np.asarray(q, dtype=float)
            rates = np.array(body_rates_rad_s, dtype=float)  # a copy: the target keeps it
            if q.shape != (4,) or rates.shape != (3,):
                self.setpoints_rejected += 1
                return False
            if not (np.isfinite(rates).all() and np.isfinite(q).all() and math.isfinite(thrust)):
                self.setpoints_rejected += 1
                return False
        attitude = None
        if not type_mask & MASK_ATTITUDE_IGNORE:
            norm = float(np.linalg.norm(q))
            if abs(norm - 1.0) > 1e-3:
                self.setpoints_rejected += 1
                return False  # ill-defined quaternion: both autopilots drop the message
            attitude = q / norm
        ignored = RATE_IGNORED[type_mask & RATE_IGNORE_MASK]
        target = self.autopilot.setpoint(self, type_mask, attitude, rates, ignored, float(thrust))
        if target is None:
            return False
        self.target = target
        self.last_setpoint_t = target.t_s
        flown = self.in_offboard
        if flown:
            self.setpoints_obeyed += 1
            self.obeyed_since_boot += 1
        return flown

    def command(self, command_id: int, params: tuple[float, ...]) -> int | None:
        """Handle a COMMAND_LONG/INT state command; the MAV_RESULT, or None if not a command handled here."""
        p = tuple(params) + (0.0,) * (7 - len(params))
        if command_id == MAV_CMD_COMPONENT_ARM_DISARM:
            return self.arm_disarm(p[0], p[1])
        if command_id == MAV_CMD_DO_SET_MODE:
            return self.autopilot.set_mode_command(self, param_int(p[0]), param_int(p[1]), param_int(p[2]))
        if command_id == MAV_CMD_SET_MESSAGE_INTERVAL:
            return self.set_message_interval(param_int(p[0]), p[1])
        return self.autopilot.command(self, command_id, p)

    def arm_disarm(self, param1: float, param2: float = 0.0) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM: param1 1 arm / 0 disarm; param2 the force magic. The flavour's checks
        (``arming_refusal``, ``disarm_refusal``) may refuse it with their MAV_RESULT and STATUSTEXTs."""
        if param1 not in (0.0, 1.0):
            return MAV_RESULT_DENIED
        arm = param1 == 1.0
        if arm != self.armed:
            refused = self.autopilot.arming_refusal(self) if arm else self.autopilot.disarm_refusal(self, param2)
            if refused is not None:
                result, texts = refused
                for severity, text in texts:
                    self.statustext(severity, text)
                return result
            forced = " (forced)" if param2 == self.autopilot.force_arm_magic else ""
            self._set_armed(arm, ("armed" if arm else "disarmed") + forced)
        return MAV_RESULT_ACCEPTED

    def disarm(self, why: str) -> None:
        """The autopilot disarms itself (auto-disarm on landing, on the ground, in LAND), ``why`` for the event."""
        if self.armed:
            self._set_armed(False, f"disarmed ({why})")

    def _set_armed(self, arm: bool, event: str) -> None:
        self.armed = arm
        self.autopilot.reset(self.state)
        in_air = False
        if arm:  # no spool-up: in the air the motors start at hover thrust (on the ground the plant refuses)
            in_air = self.plant.spin_at(self.autopilot.hover_thrust)
        self.autopilot.armed_changed(self, arm, in_air)
        self._control()
        self._event(event)

    def set_custom_mode(self, custom_mode: int) -> int:
        """Switch to a flavour custom_mode (PX4 main << 16 | sub << 24, ArduPilot mode number); the MAV_RESULT."""
        return self.autopilot.set_custom_mode(self, custom_mode)

    def px4_set_mode(self, base_mode: int, main: int, sub: int) -> int:
        """PX4's DO_SET_MODE (and SET_MODE, which PX4 turns into it): ``Px4Autopilot.set_mode_command``."""
        return self.autopilot.set_mode_command(self, base_mode, main, sub)

    def switch_mode(self, custom_mode: int) -> None:
        """Enter ``custom_mode`` (already accepted by the flavour's rules), noting the change."""
        if custom_mode != self.custom_mode:
            self._event(f"mode {self.mode_name} -> {self.autopilot.mode_name(custom_mode)}")
            old = self.custom_mode
            self.custom_mode = custom_mode
            self.autopilot.mode_changed(self, old, custom_mode)

    def set_message_interval(self, msg_id: int, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: interval [us], -1 = stop, 0 = the flavour's default; the MAV_RESULT."""
        refused = self.autopilot.interval_refusal(self, msg_id)
        if refused is not None:
            return refused
        if msg_id not in STREAMABLE:
            return MAV_RESULT_UNSUPPORTED
        if not np.isfinite(interval_us) or interval_us > MAX_INTERVAL_US:
            return MAV_RESULT_DENIED
        if interval_us < 0:
            self.intervals_steps.pop(msg_id, None)
        elif interval_us == 0:
            default = self.autopilot.default_intervals_s.get(msg_id)
            if default is None:
                self.intervals_steps.pop(msg_id, None)
            else:
                self.intervals_steps[msg_id] = _interval_steps(default, self.dt_s)
        else:
            self.intervals_steps[msg_id] = _interval_steps(interval_us * 1e-6, self.dt_s)
        return MAV_RESULT_ACCEPTED

    def message_interval_us(self, msg_id: int) -> int:
        """The current interval of a stream [us] (-1: not streamed)."""
        steps = self.intervals_steps.get(msg_id)
        return -1 if steps is None else round(steps * self.dt_s * 1e6)

    def set_param(self, name: str, value: float) -> bool:
        """PARAM_SET of a known parameter (ints rounded); False if unknown or the value is non-finite or outside
        its declared range (counted in ``params_rejected``)."""
        return self.param_table.set(name, value)

    # ------------------------------------------------------------------ impairments

    def _rng(self, index: int) -> np.random.Generator:
        """The seeded generator of the noise (0), outgoing loss (1), incoming loss (2) or the position streams' loss
        (3), each its own stream of
        ``seed``. Made at the first draw: a run without noise or loss does not import numpy.random (6-8 ms of
        start-up)."""
        if self._rngs is None:
            seqs = np.random.SeedSequence(int(self.settings.seed)).spawn(3)
            # the fourth stream (the position streams' loss) from its own seed: the three above stay as they were
            extra = np.random.SeedSequence((int(self.settings.seed), 17))
            self._rngs = (*(np.random.default_rng(seq) for seq in seqs), np.random.default_rng(extra))
        return self._rngs[index]

    def drop_outgoing(self, msg_id: int = MSG_ATTITUDE) -> bool:
        """Whether the next telemetry message is lost (seeded; no draw when loss_ratio is 0). The height and
        flight-phase streams draw from a generator of their own, so that the attitude streams lose what they did
        before those streams existed."""
        if self.settings.loss_ratio <= 0.0:
            return False
        return bool(self._rng(3 if msg_id in POSITION_STREAMS else 1).random() < self.settings.loss_ratio)

    def drop_incoming(self) -> bool:
        """Whether the next incoming setpoint is lost (seeded; no draw when loss_ratio is 0)."""
        return self.settings.loss_ratio > 0.0 and bool(self._rng(2).random() < self.settings.loss_ratio)

    def _measure(self, old: VehicleState | None = None) -> VehicleState:
        """The reported state: delayed by latency_s (``old``, the oldest state kept: ``_history[0]`` if None), noise
        on the angles, angles in canonical ranges."""
        if old is None:
            old = self._history[0]
        euler = old.euler_rad
        if self.settings.noise_deg > 0.0:
            euler = euler + self._rng(0).normal(0.0, np.deg2rad(self.settings.noise_deg), 3)
        roll, pitch, yaw = euler.tolist()
        if -HALF_PI <= pitch <= HALF_PI:  # roll and yaw are 2 pi periodic: wrap them (what the quaternion gives)
            if not (-math.pi <= roll <= math.pi and -math.pi <= yaw <= math.pi):
                euler = np.array((math.remainder(roll, TWO_PI), pitch, math.remainder(yaw, TWO_PI)))
            elif euler is old.euler_rad:
                return old  # already canonical, no noise: the state itself (frozen; its arrays are never written)
        else:
            euler = canonical_euler(euler)
        return VehicleState(euler, old.body_rates_rad_s)

    # ------------------------------------------------------------------ stepping

    def step(self, truth: bool = False) -> StepRecord:
        """Advance the sim by one physics step dt_s; ``truth`` also computes the true d and Delta for the log
        (``with_truth`` does it later, from the record).

        The physics step flies the motor commands of the last control tick; the autopilot's controllers then run
        on the state reached and the setpoint at hand, and their commands are held over the next step. So a
        setpoint answering the ATTITUDE of step k moves the motors in step k + 1, as on PX4's lockstep SITL (and
        within ArduPilot's one to two 400 Hz loops).

        ``advance`` then ``finish_step``: the server sends the step's ATTITUDE between the two (it reports the
        physics and the filtered gyro, not the controllers' output)."""
        record = self.advance(truth)
        self.finish_step()
        return record

    def advance(self, truth: bool = False) -> StepRecord:
        """The first part of ``step``: the failsafes, the physics step (the one ``prepare_step`` computed ahead, if
        nothing it depends on changed since), and the gyro the autopilot reads of the state reached, so that
        ``measured`` is the step's. ``finish_step`` (the controllers on the setpoint at hand) must follow before
        anything else is asked of the vehicle."""
        if self._tick_due:
            self.finish_step()
        self.autopilot.failsafes(self)
        t = self.t_s
        state = self.state
        motors, rate_sp, thrust = held = self._held
        ahead, self._ahead = self._ahead, None
        # disarmed, the motors stop: the rigid body is held still, an outside plant rests on the ground or falls
        step = self.plant.step(state, motors, t, self.dt_s) if self.armed else self.plant.rest(state, t, self.dt_s)
        self.state, torque = step.state, step.torque_nm
        self.rate_sp_rad_s, self.thrust, self.torque_nm = rate_sp, thrust, torque
        self.step_index += 1
        self._tick_due = True
        history = self._history
        sensed = None
        if ahead is not None and self.armed and ahead[0] is state and ahead[1] is held and ahead[2] is step.state:
            sensed = ahead[3]  # the plant took the prepared step, and nothing the sense depends on changed since
        if sensed is not None and sensed[0] == self.param_table.version:
            # the gyro's filters after this state's sample, and what ATTITUDE reports, as prepare_step found them
            self.autopilot.set_sense_state(sensed[3])
            self._reported = sensed[1]
            history.append(sensed[1])
            self.measured = sensed[2]
        else:
            self._sense()
            history.append(self._reported)
            self.measured = self._measure()
        # t_s, euler_rad, body_rates_rad_s, rate_sp_rad_s, torque_nm, disturbance_nm, delta_rad_s2, armed, custom_mode,
        # body_accel_rad_s2
        record = StepRecord(
            t,
            state.euler_rad,
            state.body_rates_rad_s,
            rate_sp,
            torque,
            step.disturbance_nm,
            None,
            self.armed,
            self.custom_mode,
            step.body_accel_rad_s2,
        )
        return self.with_truth(record) if truth else record

    def finish_step(self) -> None:
        """The second part of ``step`` (after ``advance``; nothing if it is done): the autopilot's controllers on the
        state reached and the setpoint at hand, whose motor commands the next physics step flies."""
        if self._tick_due:
            self._tick_due = False
            self._act()

    def with_truth(self, record: StepRecord) -> StepRecord:
        """``record`` with the true d(t) [N m] and lumped Delta [rad/s^2] of its step (pure: from the record's state
        and applied torque, so it can be computed after the step, e.g. while waiting for the client)."""
        r = record
        dist, delta = self.plant.truth(
            r.t_s, r.euler_rad, r.body_rates_rad_s, r.torque_nm, r.body_accel_rad_s2, r.disturbance_nm
        )
        return StepRecord(*r[:5], dist, delta, *r[7:])

    def with_truth_many(self, records: list[StepRecord]) -> list[StepRecord]:
        """``with_truth`` of several records at once, on (3, K) arrays: the same equations, one numpy operation for
        all K rows; values within 1e-12 of ``with_truth``'s (tests). One record: ``with_truth``, on floats."""
        if len(records) < 2:
            return [self.with_truth(r) for r in records]
        t = np.array([r.t_s for r in records])
        euler = np.array([r.euler_rad for r in records]).T
        w = np.array([r.body_rates_rad_s for r in records]).T
        torque = np.array([r.torque_nm for r in records]).T
        accel = dist = None
        if records[0].body_accel_rad_s2 is not None:  # an outside plant: its omega_dot and d, as measured
            accel = np.array([r.body_accel_rad_s2 for r in records]).T
            dist = np.array([r.disturbance_nm for r in records]).T
        dist, delta = self.plant.truth(t, euler, w, torque, accel, dist)
        # StepRecord(*r[:5], d, Delta, *r[7:]): a quarter of the cost of NamedTuple._replace
        return [StepRecord(*r[:5], d, de, *r[7:]) for r, d, de in zip(records, dist.T, delta.T)]

    def _control(self) -> None:
        """The autopilot's control tick on the state just reached: the motor commands held over the next step, and
        the state ATTITUDE reports (the true attitude, the autopilot's filtered gyro)."""
        self._tick_due = False
        self._sense()
        self._act()

    def _sense(self) -> None:
        """The first part of the control tick: the gyro sample and its filters (what ATTITUDE reports)."""
        state = self.state
        if self.armed:
            self.autopilot.sense(self.plant.gyro(state))
            self._reported = VehicleState(state.euler_rad, np.array(self.autopilot.reported_rates))
        else:
            self._reported = state

    def _act(self) -> None:
        """The rest of the control tick: the controllers on the setpoint at hand (after ``_sense``)."""
        if self.armed:
            motors, rate_sp, thrust, self.attitude_sp_q = self.autopilot.act(self, self.state, self.dt_s)
            self._held = (motors, rate_sp, thrust)
        else:
            self._held, self.attitude_sp_q = _IDLE, None

    def prepare_step(self) -> None:
        """Work of the next ``step`` that does not depend on the client, done ahead; call it while waiting for a
        setpoint. Optional: ``step`` gives the same result without it (the rigid body: to the bit; JSBSim too,
        unless arming, disarming, a reboot or new motor commands come between: those act from the step after).
        ``Plant.prepare`` (the rigid body: the disturbance within the step and, armed, the step itself; JSBSim: the
        step itself), then, armed, the autopilot's sense of the state it reaches, computed and undone."""
        if self._tick_due:
            self.finish_step()
        self._ahead = None
        held = self._held
        new_state = self.plant.prepare(self.t_s, self.dt_s, self.state, held[0] if self.armed else None)
        if self.armed and new_state is not None:
            self._ahead = (self.state, held, new_state, self._sense_ahead(new_state))

    def _sense_ahead(self, new_state: VehicleState) -> tuple | None:
        """The sense of the state the prepared step reaches, computed ahead and undone (the autopilot is left as it
        was): (the parameter version, the state ATTITUDE reports, the measured state, the autopilot's sense state
        after it); None when it draws random numbers (gyro or attitude noise: their draws belong to the step) or
        the autopilot has parameters to re-read. The history of reported states changes only in a step, so the
        one measured from (its second entry, the first once the step appends) is the step's."""
        if self.plant.noisy or self.settings.noise_deg > 0.0:
            return None
        autopilot = self.autopilot
        before = autopilot.sense_state()
        if before is None:
            return None
        autopilot.sense(self.plant.gyro(new_state))
        reported = VehicleState(new_state.euler_rad, np.array(autopilot.reported_rates))
        after = autopilot.sense_state()
        autopilot.set_sense_state(before)
        history = self._history
        head = history[1] if len(history) > 1 else reported  # history[0] once ``reported`` is appended
        return self.param_table.version, reported, self._measure(head), after

    @property
    def measured_ahead(self) -> VehicleState | None:
        """The state the next step will report (``measured`` after it), when ``prepare_step`` computed it; else
        None. The next step may still find it out of date (a command since) and measure afresh."""
        ahead = self._ahead
        return None if ahead is None or ahead[3] is None else ahead[3][2]

    def time_boot_ms_at(self, step_index: int) -> int:
        """``time_boot_ms`` at ``step_index`` (since the last (re)boot) [ms]."""
        return round((step_index - self._boot_step) * self.dt_s * 1000.0) % (1 << 32)

    def due_messages(self) -> list[int]:
        """Message ids due at the current step (HEARTBEAT and SYS_STATUS at 1 Hz sim time, then the streams)."""
        k = self.step_index - self._boot_step
        due = [MSG_HEARTBEAT, MSG_SYS_STATUS] if k % self._heartbeat_steps == 0 else []
        intervals = self.intervals_steps
        for msg_id in STREAMABLE:  # a loop, not a comprehension: this runs before every ATTITUDE
            n = intervals.get(msg_id)
            if n is None:
                continue
            if type(n) is int:
                if k % n == 0:
                    due.append(msg_id)
            elif math.floor(k / n) != math.floor((k - 1) / n):  # a fractional interval: its multiple was passed
                due.append(msg_id)
        return due

    @property
    def attitude_streaming(self) -> bool:
        """True when ATTITUDE or ATTITUDE_QUATERNION is streamed."""
        return self.lockstep_message is not None

    @property
    def lockstep_message(self) -> int | None:
        """The message the lockstep waits on: ATTITUDE if streamed, else ATTITUDE_QUATERNION if streamed, else None."""
        for msg_id in ATTITUDE_MESSAGES:
            if msg_id in self.intervals_steps:
                return msg_id
        return None
