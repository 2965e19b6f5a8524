"""JSBSim's F450 quadrotor as the mock's plant (``mock.plant: jsbsim-f450``): the whole vehicle, with its translation.

**What is JSBSim's** (no physics is written here): the 6-DoF rigid body of the F450 (1.4 kg, I 0.019/0.019/0.0252
kg m^2) over the WGS84 Earth with its gravity; four DJI E305 brushless motors (``FGBrushLessDCMotor``: voltage,
Kv, coil resistance, no-load current, 14.63 V) driving DJI 9450 propellers (``FGPropeller``: thrust C_T(J) rho n^2
D^4 and drag torque C_P(J)/(2 pi) rho n^2 D^5 from its tables, the rotor's inertia, so the spin-up lag and the
limits are the motor's and the propeller's, and the drag torque is what gives yaw its weak authority), the frame's
drag (C_D 1 on 0.016 m^2), the winds (steady, gusts, Dryden turbulence), and the ground: spring-damper contacts with
static and dynamic friction, the F450's three legs, plus the frame points below.

**What the overlay adds**, built at run time from the installed package's ``aircraft/F450/*.xml`` (written to a
temporary directory, loaded, and deleted; nothing is copied into the project or downloaded): the F450's metrics,
mass, gear, propulsion, ESCs (its ``Effectors.xml``: each motor command clipped to [0, 1]) and aerodynamics, without
its flight controller and sensors (the mock's autopilot flies it; the gyro is read here); three body moments in
``external_reactions`` for the config's disturbance torques; five STRUCTURE contacts (the four arm tips and the
top) so that a tipped or inverted vehicle rests on its frame instead of sinking through the ground; and the '+'
layout (the same arms turned 45 deg: right, left, front, back) beside the shipped 'x'. The motor order is the
autopilot's (``sitl_mock.airframe.FRAMES``): PX4/ArduPilot quad X front right, rear left, front left, rear right
(JSBSim's F450 engine order as shipped), ArduPilot quad + right, left, front, back; motors 1 and 2 turn
counter-clockwise seen from above (their drag torque yaws the body right, JSBSim's sense +1), 3 and 4 clockwise.

**Timing.** Each mock step of dt runs ``SUBSTEPS`` JSBSim frames of dt / SUBSTEPS. JSBSim integrates in a frame the
accelerations of the forces computed at the end of the frame before, so what is set before a step (the motor
commands, the disturbance torque, the gust) acts from its second frame to the first frame of the next step: the
disturbance and the gust are sampled at that interval's middle, t + dt/2 + dt/SUBSTEPS, and held.
"""

from __future__ import annotations

import math
import os
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import jsbsim
import numpy as np

from funnelpilot.expressions import scalar_values
from funnelpilot.types import VehicleState
from funnelpilot.vehicle.kinematics import body_to_euler_rates, euler_accel
from funnelpilot.vehicle.rigid_body import Disturbance, column, no_disturbance
from sitl_mock.plants import HOMES, JSBSIM_F450, Step, Translation
from sitl_mock.settings import MockSettings

FT = 0.3048  #: m per ft
IN = 0.0254  #: m per in
LBF = 4.4482216152605  #: N per lbf
LBFT = LBF * FT  #: N m per lbf ft
SLUGFT2 = 14.593902937206364 * FT * FT  #: kg m^2 per slug ft^2
TWO_PI = 2.0 * math.pi

#: JSBSim frames per mock step: 4 (1 kHz at the mock's 4 ms), chosen by accuracy against cost (docs/mock.md)
SUBSTEPS = 4
#: Resting on the ground at start: let the legs' springs settle this long before t = 0 [s]
SETTLE_S = 1.0
#: Arming in the air: the motors spin up this long while the body is held, before the step goes on [s]
SPIN_UP_S = 0.6
NAME = "F450-funnelpilot"
#: The shipped F450's ESC inputs, one per engine, in JSBSim's engine order (= the autopilot's motor order)
ESC_INPUTS = ("fcs/cmdEscFR_nd", "fcs/cmdEscAL_nd", "fcs/cmdEscFL_nd", "fcs/cmdEscAR_nd")

_SQRT_HALF = math.sqrt(0.5)
_STOPPED = (0.0, 0.0, 0.0, 0.0)


def rotor_layout(frame: str, arm_m: float) -> tuple[tuple[float, float], ...]:
    """The four rotors' (x, y) [m] in JSBSim's structural frame (x aft, y right) in the autopilot's motor order:
    "x" front right, rear left, front left, rear right; "+" right, left, front, back (``arm_m`` from the centre)."""
    if frame == "x":
        a = arm_m * _SQRT_HALF
        return ((-a, a), (a, -a), (-a, -a), (a, a))
    if frame == "+":
        return ((0.0, arm_m), (0.0, -arm_m), (-arm_m, 0.0), (arm_m, 0.0))
    raise ValueError(f"mock.frame: must be x or +, got {frame!r}")


def _shipped(name: str) -> ET.Element:
    """A file of the installed package's F450 (``aircraft/F450/NAME``), parsed."""
    return ET.parse(Path(jsbsim.get_default_root_dir()) / "aircraft" / "F450" / name).getroot()


def _text(parent: ET.Element, tag: str, value: float | str) -> ET.Element:
    child = ET.SubElement(parent, tag)
    child.text = f" {value} "
    return child


def overlay(frame: str) -> ET.Element:
    """The aircraft the plant loads: the installed F450 without its FCS and sensors, with the disturbance moments,
    the frame contacts and the rotors laid out for ``frame`` ("x" or "+")."""
    top = ET.Element("fdm_config", name=NAME, version="2.0", release="ALPHA")
    ET.SubElement(top, "fileheader")
    top.append(_shipped("Metrics.xml"))
    top.append(_shipped("Mass.xml"))
    propulsion = _shipped("Propulsion.xml")
    locations = [engine.find("thruster/location") for engine in propulsion.findall("engine")]
    arm_m = math.hypot(float(locations[0].findtext("x")), float(locations[0].findtext("y")))
    z_m = float(locations[0].findtext("z"))
    rotors = rotor_layout(frame, arm_m)
    for location, (x, y) in zip(locations, rotors):
        location.find("x").text, location.find("y").text = f" {x:.6f} ", f" {y:.6f} "
    gear = _shipped("Gear.xml")
    # the arm tips (30 % beyond the rotor hubs, at the hubs' height) and the top of the frame
    points = [(1.3 * x, 1.3 * y, z_m) for x, y in rotors] + [(0.0, 0.0, 0.08)]
    for i, point in enumerate(points):
        contact = ET.SubElement(gear, "contact", name=f"frame{i}", type="STRUCTURE")
        where = ET.SubElement(contact, "location", unit="M")
        for axis, value in zip("xyz", point):
            _text(where, axis, f"{value:.6f}")
        _text(contact, "static_friction", 0.8)
        _text(contact, "dynamic_friction", 0.5)
        ET.SubElement(contact, "spring_coeff", unit="N/M").text = " 3000 "
        ET.SubElement(contact, "damping_coeff", unit="N/M/SEC").text = " 100 "
    top.append(gear)
    top.append(propulsion)
    effectors = _shipped("Effectors.xml")  # the ESC clips [0, 1]; their inputs were the FCS's outputs
    for i, name in enumerate(ESC_INPUTS):
        effectors.insert(i, ET.Element("property", value="0"))
        effectors[i].text = name
    top.append(effectors)
    external = ET.SubElement(top, "external_reactions")
    for axis, direction in zip("lmn", ((1, 0, 0), (0, 1, 0), (0, 0, 1))):
        moment = ET.SubElement(external, "moment", name=f"disturbance_{axis}", frame="BODY")
        where = ET.SubElement(moment, "direction")
        for name, value in zip("xyz", direction):
            _text(where, name, value)
    top.append(_shipped("Aero.xml"))
    return top


def load(frame: str, dt_s: float) -> jsbsim.FGFDMExec:
    """A JSBSim executive with the overlay for ``frame`` loaded, frames of ``dt_s`` [s], quiet."""
    saved = os.environ.get("JSBSIM_DEBUG")
    os.environ["JSBSIM_DEBUG"] = "0"  # read by the constructor: no banner on the mock's stdout
    try:
        with tempfile.TemporaryDirectory(prefix="funnelpilot-f450-") as tmp:
            directory = Path(tmp) / "aircraft" / NAME
            directory.mkdir(parents=True)
            ET.ElementTree(overlay(frame)).write(directory / f"{NAME}.xml")
            fdm = jsbsim.FGFDMExec(root_dir=jsbsim.get_default_root_dir())
            fdm.set_debug_level(0)
            fdm.set_aircraft_path(str(Path(tmp) / "aircraft"))
            if not fdm.load_model(NAME):
                raise RuntimeError(f"JSBSim could not load the F450 overlay ({frame} frame)")
    finally:
        if saved is None:
            del os.environ["JSBSIM_DEBUG"]
        else:
            os.environ["JSBSIM_DEBUG"] = saved
    fdm.set_dt(dt_s)
    return fdm


#: The properties read after every step, in ``_read``'s order: the attitude's, then the translation's
_ATTITUDE = (
    "attitude/phi-rad",
    "attitude/theta-rad",
    "attitude/psi-rad",
    "velocities/p-rad_sec",
    "velocities/q-rad_sec",
    "velocities/r-rad_sec",
    "accelerations/pdot-rad_sec2",
    "accelerations/qdot-rad_sec2",
    "accelerations/rdot-rad_sec2",
    "moments/l-prop-lbsft",
    "moments/m-prop-lbsft",
    "moments/n-prop-lbsft",
)
_TRANSLATION = (
    "position/from-start-neu-n-ft",
    "position/from-start-neu-e-ft",
    "position/h-agl-ft",
    "velocities/v-north-fps",
    "velocities/v-east-fps",
    "velocities/v-down-fps",
    "velocities/u-fps",
    "velocities/v-fps",
    "velocities/w-fps",
    "accelerations/udot-ft_sec2",
    "accelerations/vdot-ft_sec2",
    "accelerations/wdot-ft_sec2",
    "gear/wow",  # a leg touches (the legs' weight-on-wheels)
    "forces/fbx-gear-lbs",  # a frame point touches: the contacts' force (the STRUCTURE contacts have no WOW)
    "forces/fby-gear-lbs",
    "forces/fbz-gear-lbs",
)


class JsbsimF450:
    """JSBSim's F450 under the mock's autopilot (``sitl_mock.plants.Plant``): one ``step`` per physics step.

    It starts resting on the ground at home (where D = 0), or, with ``settings.starts_in_air``, at
    ``settings.rig_height_m`` above it in the scenario's initial attitude and rates. ``mass_kg`` and
    ``inertia_kg_m2`` are the F450's own (the config's ``plant.inertia`` is only the controller's nominal)."""

    name = JSBSIM_F450

    def __init__(
        self, settings: MockSettings, disturbance: Disturbance = no_disturbance, substeps: int = SUBSTEPS
    ) -> None:
        if settings.frame not in ("x", "+"):
            raise ValueError(f"mock.frame: must be x or +, got {settings.frame!r}")
        self.settings = settings
        self.dt_s = float(settings.dt_s)
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ValueError(f"substeps: a whole number >= 1, got {substeps!r}")
        self.substeps = substeps
        self.fdm = fdm = load(settings.frame, self.dt_s / substeps)
        node = fdm.get_property_manager().get_node
        self._esc = tuple(node(name).set_double_value for name in ESC_INPUTS)
        moment = "external_reactions/disturbance_{}/magnitude-lbsft"
        self._moment = tuple(node(moment.format(a)).set_double_value for a in "lmn")
        self._gust = tuple(node(f"atmosphere/gust-{a}-fps").set_double_value for a in ("north", "east", "down"))
        self._attitude_reads = tuple(node(name).get_double_value for name in _ATTITUDE)
        self._translation_reads = tuple(node(name).get_double_value for name in _TRANSLATION)
        self._run = fdm.run
        self.home = HOMES[settings.flavor]  #: latitude, longitude [deg], ground above sea level [m]
        self._disturbance = None if disturbance is no_disturbance else disturbance
        self._acceleration_kind = settings.disturbance_kind == "acceleration"  # d = J a, J the F450's
        self._gust_exprs = settings.gust_ned_m_s
        self._gust_scalar = None if self._gust_exprs is None else tuple(e.scalar_function() for e in self._gust_exprs)
        self._lead_s = 0.5 * self.dt_s + self.dt_s / substeps  #: where the values set before a step act, from t
        self._applied = np.zeros(3)  #: the disturbance torque in effect [N m]
        self._inertia_nominal = np.array(settings.inertia)  #: J_Theta, the config's plant.inertia [kg m^2]
        self.gyro_noise_rad_s = tuple(math.radians(x) for x in settings.gyro_noise_deg_s)
        self._noise = None
        if any(self.gyro_noise_rad_s):  # the stream the rigid-body plant's gyro draws from
            self._noise = np.random.default_rng(np.random.SeedSequence(int(settings.seed)).spawn(4)[3])
        self.motors = (0.0, 0.0, 0.0, 0.0)
        self._home_ne_ft = (0.0, 0.0)
        self._rest_agl_ft = 0.0
        self._translation: Translation | None = None
        self._ahead: tuple | None = None  #: the step ``prepare`` computed: (t [s], motor outputs, ``Step``)
        self._start(settings)
        self.mass_kg = fdm["inertia/mass-slugs"] * 14.593902937206364  #: [kg]
        self.inertia_kg_m2 = tuple(fdm[f"inertia/i{a}{a}-slugs_ft2"] * SLUGFT2 for a in "xyz")  #: diagonal [kg m^2]

    # ------------------------------------------------------------------ set-up

    def _initial_conditions(self, h_agl_m: float, euler_rad: tuple, rates_rad_s: tuple) -> None:
        """JSBSim's initial conditions at home, ``h_agl_m`` [m] (CG above the ground), no velocity, the attitude
        and body rates given; then the winds (``run_ic`` resets them). The rotors keep their speed (a brushless
        motor needs no start; JSBSim's ``set-running`` would stop them)."""
        fdm, s = self.fdm, self.settings
        lat, lon, ground_m = self.home
        fdm["ic/lat-geod-deg"], fdm["ic/long-gc-deg"] = lat, lon
        fdm["ic/terrain-elevation-ft"] = ground_m / FT
        fdm["ic/h-agl-ft"] = h_agl_m / FT
        for name in ("ic/u-fps", "ic/v-fps", "ic/w-fps"):
            fdm[name] = 0.0
        fdm["ic/phi-rad"], fdm["ic/theta-rad"] = euler_rad[0], euler_rad[1]
        fdm["ic/psi-true-rad"] = euler_rad[2] % TWO_PI
        fdm["ic/p-rad_sec"], fdm["ic/q-rad_sec"], fdm["ic/r-rad_sec"] = rates_rad_s
        if s.turbulence_severity:
            fdm["atmosphere/randomseed"] = int(s.seed)
            fdm["atmosphere/turb-type"] = 3  # ttMilspec: the Dryden spectrum of MIL-F-8785C
            fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = s.turbulence_wind_20ft_m_s / FT
            fdm["atmosphere/turbulence/milspec/severity"] = s.turbulence_severity
        if not fdm.run_ic():
            raise RuntimeError("JSBSim refused the F450's initial conditions")
        north, east, down = s.wind_ned_m_s
        fdm["atmosphere/wind-north-fps"], fdm["atmosphere/wind-east-fps"] = north / FT, east / FT
        fdm["atmosphere/wind-down-fps"] = down / FT

    def _start(self, s: MockSettings) -> None:
        """Rest on the ground first (where D = 0 is measured); then, in the air, at the rig height above it."""
        fdm = self.fdm
        leg_m = -min(fdm[f"gear/unit[{i}]/z-position"] for i in range(3)) * IN  # the legs' length below the CG
        self._initial_conditions(leg_m, (0.0, 0.0, s.initial_attitude_rad[2]), (0.0, 0.0, 0.0))
        for _ in range(round(SETTLE_S / fdm.get_delta_t())):
            self._run()
        self._home_ne_ft = (fdm["position/from-start-neu-n-ft"], fdm["position/from-start-neu-e-ft"])
        self._rest_agl_ft = fdm["position/h-agl-ft"]
        if s.starts_in_air:
            self._initial_conditions(
                self._rest_agl_ft * FT + s.rig_height_m, s.initial_attitude_rad, s.initial_body_rates_rad_s
            )
            self._home_ne_ft = (fdm["position/from-start-neu-n-ft"], fdm["position/from-start-neu-e-ft"])
        self._fresh = True  #: no step since the initial conditions (``spin_at`` may set them again)
        self._publish()

    # ------------------------------------------------------------------ the contract

    def spin_at(self, collective: float) -> bool:
        """Arming in the air: the motors spin up to ``collective`` [0..1] for ``SPIN_UP_S`` while the body is held
        (JSBSim's FGPropagate off), then the flight goes on from the same state. Refused (False) on the ground."""
        if self.translation.on_ground:
            return False
        u = min(max(float(collective), 0.0), 1.0)
        for set_u in self._esc:
            set_u(u)
        fdm = self.fdm
        fdm["simulation/models/FGPropagate/enabled"] = 0
        for _ in range(round(SPIN_UP_S / fdm.get_delta_t())):
            self._run()
        fdm["simulation/models/FGPropagate/enabled"] = 1
        if self._fresh:  # at boot: the same initial state again, so that the integrators start from the hover
            s = self.settings
            self._initial_conditions(
                self._rest_agl_ft * FT + s.rig_height_m, s.initial_attitude_rad, s.initial_body_rates_rad_s
            )
        state = self._read()  # the body did not move; the rotors' moment and omega_dot of the next record did
        if self._ahead is None:  # (else the state stays the one before the step computed ahead, until it is taken)
            self.state, self._translation = state, None
        self.motors = (u, u, u, u)
        return True

    def step(self, state: VehicleState, motor_sp: tuple, t_s: float, dt_s: float) -> Step:
        """One physics step of ``dt_s`` [s] from ``t_s`` flying the motor commands ``motor_sp`` (four, clipped to
        [0, 1] by the ESCs); ``state`` is not used (the plant has its own). The record's values are at ``t_s``.
        The step ``prepare`` computed ahead for ``t_s``, if any, is the one taken (with the commands it flew)."""
        ahead, self._ahead = self._ahead, None
        if ahead is None:
            motors, step = self._clip(motor_sp), self._advance(motor_sp, t_s, dt_s)
        elif ahead[0] == t_s:
            _, motors, step = ahead
        else:
            raise RuntimeError(f"the JSBSim plant computed the step at t={ahead[0]} s ahead, asked for t={t_s} s")
        self.motors, self.state, self._translation = motors, step.state, None
        return step

    def rest(self, state: VehicleState, t_s: float, dt_s: float) -> Step:
        """A disarmed step: the ESCs at 0 (the rotors run down against their drag), the body free (it rests on the
        ground, or falls)."""
        return self.step(state, _STOPPED, t_s, dt_s)

    def prepare(self, t_s: float, dt_s: float, state: VehicleState, motor_sp: tuple | None = None) -> VehicleState:
        """The next step computed ahead, while the mock waits for its client: it flies ``motor_sp`` (the commands
        held since the last control tick; None: disarmed, the ESCs at 0), whatever happens before ``step`` takes
        it (JSBSim's step cannot be undone: a command that changes the motors meanwhile, arming, disarming, a
        reboot, acts from the step after). ``state`` and ``translation`` stay those of ``t_s`` until then. The
        state the step reaches."""
        if self._ahead is None:
            self.translation  # noqa: B018 - read now: JSBSim's properties are the next step's once it ran
            motor_sp = _STOPPED if motor_sp is None else motor_sp
            self._ahead = (t_s, self._clip(motor_sp), self._advance(motor_sp, t_s, dt_s))
        return self._ahead[2].state

    @staticmethod
    def _clip(motor_sp: tuple) -> tuple[float, float, float, float]:
        """The ESCs' outputs of four commands: each clipped to [0, 1]."""
        u0, u1, u2, u3 = motor_sp
        return (min(max(u0, 0.0), 1.0), min(max(u1, 0.0), 1.0), min(max(u2, 0.0), 1.0), min(max(u3, 0.0), 1.0))

    def _advance(self, motor_sp: tuple, t_s: float, dt_s: float) -> Step:
        """JSBSim's frames of one step: the ESC commands, the disturbance moment and the gust set, ``substeps``
        frames run; the state reached and the values at the step's start."""
        if dt_s != self.dt_s:
            raise ValueError(f"the JSBSim plant steps {self.dt_s} s, asked for {dt_s} s")
        start = self._record
        esc = self._esc
        u0, u1, u2, u3 = motor_sp
        esc[0](u0), esc[1](u1), esc[2](u2), esc[3](u3)
        t_act = t_s + self._lead_s
        if self._disturbance is not None:
            d = self._disturbance(t_act)
            if self._acceleration_kind:
                j = self.inertia_kg_m2
                d = np.array((j[0] * d[0], j[1] * d[1], j[2] * d[2]))
            m = self._moment
            m[0](float(d[0]) / LBFT), m[1](float(d[1]) / LBFT), m[2](float(d[2]) / LBFT)
            self._applied = d
        if self._gust_exprs is not None:
            n, e, dn = scalar_values(self._gust_exprs, self._gust_scalar, t_act)
            g = self._gust
            g[0](n / FT), g[1](e / FT), g[2](dn / FT)
        run = self._run
        for _ in range(self.substeps):
            run()
        self._fresh = False
        return Step(self._read(), *start)

    @property
    def noisy(self) -> bool:
        """``gyro`` draws random numbers (gyro noise is set)."""
        return self._noise is not None

    def gyro(self, state: VehicleState) -> tuple[float, float, float]:
        """What the autopilot's gyro reads: the body rates [rad/s], plus noise when ``gyro_noise_deg_s`` is set."""
        w0, w1, w2 = state.body_rates_rad_s.tolist()
        if self._noise is None:
            return (w0, w1, w2)
        n0, n1, n2 = self._noise.standard_normal(3).tolist()
        s = self.gyro_noise_rad_s
        return (w0 + s[0] * n0, w1 + s[1] * n1, w2 + s[2] * n2)

    def truth(self, t_s, euler_rad, body_rates_rad_s, torque_nm, body_accel_rad_s2, disturbance_nm) -> tuple:
        """The disturbance torque that acted [N m] (as recorded) and the true Delta of eq. (3) [rad/s^2] of states,
        the rotors' torque F and JSBSim's omega_dot, (3,) or (3, K): what the nominal model leaves unexplained of
        the Euler-angle acceleration JSBSim applied, Delta = d/dt(Gamma omega) - Gamma J_Theta^-1 F (docs/mock.md)."""
        w = body_rates_rad_s
        u = body_to_euler_rates(euler_rad, torque_nm / column(self._inertia_nominal, w))
        return disturbance_nm, euler_accel(euler_rad, w, body_accel_rad_s2) - u

    # ------------------------------------------------------------------ reading JSBSim

    def _read(self) -> VehicleState:
        """The state JSBSim reached, and the next record's start values, from its properties (the translation is
        read when asked: ``translation``)."""
        phi, theta, psi, p, q, r, pd, qd, rd, ml, mm, mn = [f() for f in self._attitude_reads]
        if psi > math.pi:
            psi -= TWO_PI
        #: at the next step's start: the rotors' moment [N m], omega_dot [rad/s^2], the disturbance in effect [N m]
        self._record = (np.array((ml * LBFT, mm * LBFT, mn * LBFT)), np.array((pd, qd, rd)), self._applied)
        return VehicleState(np.array((phi, theta, psi)), np.array((p, q, r)))

    def _publish(self) -> None:
        """The state now is JSBSim's (after setting it up, not a step): read, the translation with it."""
        self.state, self._translation = self._read(), None

    @property
    def translation(self) -> Translation:
        """Where the vehicle is after the last step (``sitl_mock.plants.Translation``), from JSBSim's properties
        (read at the first call after a step, then kept)."""
        if self._translation is not None:
            return self._translation
        n, e, h, vn, ve, vd, u, v, w, ud, vd_, wd, wow, fx, fy, fz = [f() for f in self._translation_reads]
        phi, theta, psi = self.state.euler_rad.tolist()
        p, q, r = self.state.body_rates_rad_s.tolist()
        # the kinematic acceleration in NED: R(Theta) (d/dt of the body velocity + omega x v)
        ax, ay, az = ud + q * w - r * v, vd_ + r * u - p * w, wd + p * v - q * u
        sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
        ss, cs = math.sin(psi), math.cos(psi)
        a_n = ct * cs * ax + (sf * st * cs - cf * ss) * ay + (cf * st * cs + sf * ss) * az
        a_e = ct * ss * ax + (sf * st * ss + cf * cs) * ay + (cf * st * ss - sf * cs) * az
        a_d = -st * ax + sf * ct * ay + cf * ct * az
        home_n, home_e = self._home_ne_ft
        self._translation = Translation(
            ((n - home_n) * FT, (e - home_e) * FT, (self._rest_agl_ft - h) * FT),
            (vn * FT, ve * FT, vd * FT),
            (a_n * FT, a_e * FT, a_d * FT),
            wow != 0.0 or fx != 0.0 or fy != 0.0 or fz != 0.0,
        )
        return self._translation

    def hover_command(self) -> float:
        """The motor command [0..1] at which the four rotors hold the body's weight, level and still: a bisection
        on the vertical acceleration JSBSim computes with the rotors spun up while the body is held. The plant is
        left as it was but for the rotors' speed (a measurement for tests and documents, not for flight)."""
        fdm = self.fdm
        lo, hi = 0.0, 1.0
        fdm["simulation/models/FGPropagate/enabled"] = 0
        try:
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                for set_u in self._esc:
                    set_u(mid)
                for _ in range(round(SPIN_UP_S / fdm.get_delta_t())):
                    self._run()
                self._publish()
                lo, hi = (lo, mid) if self.translation.accel_ned_m_s2[2] < 0.0 else (mid, hi)
        finally:
            fdm["simulation/models/FGPropagate/enabled"] = 1
            self._publish()
        return 0.5 * (lo + hi)
