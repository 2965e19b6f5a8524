"""The mock's settings, taken from a funnelpilot scenario config (``funnelpilot.config.load_config``).

Only the keys that describe the plant and the simulated autopilot are used: ``scenario.{dt_s, disturbance_kind,
disturbance | disturbance_deg_s2, initial_attitude_deg, initial_body_rates_deg_s}``, ``plant.*``,
``mock.*`` (``mock.plant`` and its keys among them) and ``offboard.{rate_limit_deg_s, hover_thrust}``. Everything
here is pure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from funnelpilot.config import ConfigError, load_config
from funnelpilot.expressions import Expression, degrees_to_radians, parse_expression
from funnelpilot.vehicle import rate_loop
from sitl_mock.faults import REBOOT_BOOT_S, FaultSettings

PX4 = "px4"
ARDUPILOT = "ardupilot"
FLAVORS = (PX4, ARDUPILOT)

#: ArduCopter's default rate-loop gains (ATC_RAT_RLL_*, ATC_RAT_PIT_*, ATC_RAT_YAW_*), roll, pitch, yaw.
ARDUPILOT_RATE_GAINS: dict[str, tuple[float, float, float]] = {
    "p": (0.135, 0.135, 0.18),
    "i": (0.135, 0.135, 0.018),
    "d": (0.0036, 0.0036, 0.0),
    "ff": (0.0, 0.0, 0.0),
    "int_limit": (0.5, 0.5, 0.5),  # ATC_RAT_*_IMAX
}
#: PX4's default rate-loop gains (MC_*RATE_P/I/D/FF, MC_*R_INT_LIM), used for keys absent from mock.rate_gains.
PX4_RATE_GAINS: dict[str, tuple[float, float, float]] = {
    "p": rate_loop.PX4_RATE_P,
    "i": rate_loop.PX4_RATE_I,
    "d": rate_loop.PX4_RATE_D,
    "ff": rate_loop.PX4_RATE_FF,
    "int_limit": rate_loop.PX4_RATE_INT_LIM,
}
_GAIN_KEYS = ("p", "i", "d", "ff", "int_limit")
#: The airframe of each flavour's SITL vehicle where the config leaves it open (``mock.frame``,
#: ``mock.motor_time_constant_s`` null): PX4's SIH ``sihsim_quadx`` (quad X, SIH_T_TAU 0.05 s) and ArduPilot's
#: ``sim_vehicle.py --model +`` (quad +, motors slewed at 150/s, no lag: SIM_Motor.cpp).
#: The vehicles of the SITLs the mock is compared with (``mock.airframe``), replacing ``plant.inertia`` (J_Theta + J*,
#: the true inertia), ``mock.torque_per_unit_nm`` and the frame keys:
#: PX4's SIH ``sihsim_quadx`` (sih_params.c, the 10040 airframe): 1 kg, I 0.025/0.025/0.030, arms 0.2 m, 5 N and
#: 0.1 N m per rotor (torque per unit of PX4's normalized torque: 2 sqrt2 L T_MAX, 4 Q_MAX), SIH_T_TAU 0.05 s,
#: SIH_KDW 0.025, gyro noise 0.14/0.07/0.03 rad/s; ArduPilot's ``--model +`` (SIM_Frame.cpp default_model): 3 kg,
#: I 0.0230/0.0230/0.0459 (the "50 % on a ring" estimate), 7.62/7.62/0.699 N m per unit of the mixer's input at
#: hover (18.86 N per motor at full command, arm 0.35 m, yaw 0.0175 c T per motor), no motor lag.
NAMED_AIRFRAMES: dict[str, dict[str, Any]] = {
    "px4-sih-quadx": {
        "inertia": (0.025, 0.025, 0.030),
        "torque_per_unit_nm": (2.828, 2.828, 0.4),
        "frame": "x",
        "motor_time_constant_s": 0.05,
        "angular_damping_nm_s": 0.025,
        "gyro_noise_deg_s": (8.02, 4.01, 1.72),
    },
    "ardupilot-sitl-quad": {
        "inertia": (0.0229688, 0.0229688, 0.0459375),
        "torque_per_unit_nm": (7.62, 7.62, 0.699),
        "frame": "+",
        "motor_time_constant_s": 0.0,
        "angular_damping_nm_s": 0.0,
        "gyro_noise_deg_s": (0.0, 0.0, 0.0),
    },
}
FLAVOR_AIRFRAME: dict[str, dict[str, Any]] = {
    PX4: {"frame": "x", "motor_time_constant_s": 0.05},
    ARDUPILOT: {"frame": "+", "motor_time_constant_s": 0.0},
}


@dataclass(frozen=True)
class MockSettings:
    """Everything the simulated vehicle needs; SI units and radians unless a name says ``_deg``."""

    flavor: str = PX4
    dt_s: float = 0.004  #: physics step [s]
    inertia: tuple[float, float, float] = (0.029, 0.029, 0.055)  #: nominal J_Theta [kg m^2]
    inertia_uncertainty: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: J* [kg m^2]
    torque_limit_nm: tuple[float, float, float] | None = None  #: plant torque saturation [N m]
    disturbance_kind: str = "torque"  #: "torque" [N m] or "acceleration" [rad/s^2]
    disturbance: tuple[Expression, Expression, Expression] | None = None  #: d(t), t = sim time since boot [s]
    initial_attitude_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    initial_body_rates_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rate_gains: dict[str, tuple[float, float, float]] = field(default_factory=lambda: dict(PX4_RATE_GAINS))
    torque_per_unit_nm: tuple[float, float, float] = (3.0, 3.0, 1.0)  #: torque at normalized torque 1 [N m]
    frame: str = "x"  #: motor layout (``airframe.FRAMES``): "x" (PX4 SIH quadx) or "+" (ArduPilot SITL --model +)
    motor_time_constant_s: float = 0.05  #: first-order lag of each motor [s] (0: none)
    angular_damping_nm_s: float = 0.0  #: viscous angular damper [N m s]
    gyro_noise_deg_s: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: noise on the gyro the autopilot reads [deg/s]
    #: PX4's MC_*RATE_MAX at boot [deg/s]: the attitude loop's output limit (body-rate setpoints fly unclipped)
    rate_limit_deg_s: tuple[float, float, float] = rate_loop.PX4_RATE_MAX_DEG_S
    hover_thrust: float = 0.5  #: normalized hover thrust [-]
    noise_deg: float = 0.0  #: 1-sigma noise on the reported attitude angles [deg]
    latency_s: float = 0.0  #: age of the reported attitude [s] (rounded to whole steps)
    loss_ratio: float = 0.0  #: probability that a telemetry message or an incoming setpoint is lost [-]
    seed: int = 0  #: seed of the noise and loss generators
    guid_options: int = 8  #: ArduPilot GUID_OPTIONS (bit 3 = 8: SET_ATTITUDE_TARGET thrust is thrust)
    params: dict[str, float] = field(default_factory=dict)  #: parameter overrides by name (e.g. COM_OF_LOSS_T)
    armed_at_boot: bool = False  #: start armed (for clients that never arm)
    faults: FaultSettings = field(default_factory=FaultSettings)  #: link faults (sitl_mock.faults)
    accept_any_peer: bool = False  #: obey setpoints, arming and mode changes from any sender
    plant: str = "rigid-body"  #: the plant flown (``sitl_mock.plants``): "rigid-body" or "jsbsim-f450"
    rig_height_m: float = 10.0  #: the rigid body's rig above home; where an outside plant starts in the air [m]
    start: str = "auto"  #: an outside plant starts "ground", "air" (at rig_height_m) or "auto" (air if armed at boot)
    wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: steady wind, the air's velocity (NED) [m/s]
    gust_ned_m_s: tuple[Expression, Expression, Expression] | None = None  #: gust added to it, in t [s] [m/s]
    turbulence_severity: int = 0  #: MIL-F-8785C Dryden turbulence, probability-of-exceedance index 1..7 (0: none)
    turbulence_wind_20ft_m_s: float = 0.0  #: its wind speed 20 ft above the ground [m/s]
    #: sim time since boot from which the autopilot has a position estimate [s] (None: never, no GPS)
    position_estimate_after_s: float | None = 0.0

    @property
    def starts_in_air(self) -> bool:
        """Whether an outside plant starts in the air (``start``; "auto": when armed at boot, as today's configs)."""
        return self.start == "air" or (self.start == "auto" and self.armed_at_boot)


def _vec3(cfg_key: str, value: Any) -> tuple[float, float, float]:
    try:
        xs = tuple(float(v) for v in value)
    except TypeError:
        xs = (float(value),) * 3
    if len(xs) != 3 or not all(math.isfinite(x) for x in xs):
        raise ConfigError(f"{cfg_key}: expected 3 finite numbers, got {value!r}")
    return xs  # type: ignore[return-value]


def rate_gains_for(flavor: str, cfg_gains: dict[str, Any] | None) -> dict[str, tuple[float, float, float]]:
    """The inner rate-loop gains of ``flavor``: PX4 uses ``mock.rate_gains`` over PX4 defaults; ArduPilot uses
    ArduCopter's defaults (ATC_RAT_RLL_P = 0.135, I = 0.135, D = 0.0036, ...) and ignores ``mock.rate_gains``."""
    if flavor == ARDUPILOT:
        return dict(ARDUPILOT_RATE_GAINS)
    gains = dict(PX4_RATE_GAINS)
    for key, value in (cfg_gains or {}).items():
        if key not in _GAIN_KEYS:
            raise ConfigError(f"mock.rate_gains.{key}: unknown key (known here: {', '.join(_GAIN_KEYS)})")
        xs = _vec3(f"mock.rate_gains.{key}", value)
        if any(x < 0 for x in xs):
            raise ConfigError(f"mock.rate_gains.{key}: must be >= 0 on every axis, got {value!r}")
        gains[key] = xs
    return gains


def faults_from_config(mock: dict[str, Any]) -> FaultSettings:
    """The link faults of a config's ``mock`` section (validated ranges: ``funnelpilot.config.SCHEMA``)."""
    start, reboot = mock.get("outage_start_s"), mock.get("reboot_at_s")
    return FaultSettings(
        link_delay_s=float(mock.get("link_delay_s", 0.0)),
        jitter_s=float(mock.get("jitter_s", 0.0)),
        reorder_ratio=float(mock.get("reorder_ratio", 0.0)),
        duplicate_ratio=float(mock.get("duplicate_ratio", 0.0)),
        outage_start_s=None if start is None else float(start),
        outage_duration_s=float(mock.get("outage_duration_s", 0.0)),
        reboot_at_s=None if reboot is None else float(reboot),
        reboot_boot_s=float(mock.get("reboot_boot_s", REBOOT_BOOT_S)),
        seed=int(mock.get("seed", 0)),
    )


def settings_from_config(cfg: dict[str, Any], flavor: str, **overrides: Any) -> MockSettings:
    """MockSettings of a validated config dict (as ``load_config`` returns) for ``flavor``; ``overrides`` replace
    fields (e.g. ``params``, ``armed_at_boot``). Raises ``ConfigError`` naming the key."""
    if flavor not in FLAVORS:
        raise ConfigError(f"flavor: must be one of {', '.join(FLAVORS)}, got {flavor!r}")
    sc, plant, mock, off = cfg["scenario"], cfg["plant"], cfg.get("mock", {}), cfg.get("offboard", {})
    kind = sc.get("disturbance_kind", "torque")
    disturbance = None
    if sc.get("disturbance") is not None:
        disturbance = tuple(parse_expression(x, f"scenario.disturbance[{i}]") for i, x in enumerate(sc["disturbance"]))
    elif sc.get("disturbance_deg_s2") is not None:
        kind = "acceleration"
        # the user's text parsed (errors quote it), then scaled in its tree as "(text)*pi/180" was before; the
        # simulator's scenario.disturbance scales the values instead, x * (pi/180): the last bit may differ
        disturbance = tuple(
            degrees_to_radians(parse_expression(x, f"scenario.disturbance_deg_s2[{i}]"))
            for i, x in enumerate(sc["disturbance_deg_s2"])
        )
    limit = plant.get("torque_limit_nm")
    values: dict[str, Any] = {
        "flavor": flavor,
        "dt_s": float(sc["dt_s"]),
        "inertia": _vec3("plant.inertia", plant["inertia"]),
        "inertia_uncertainty": _vec3("plant.inertia_uncertainty", plant.get("inertia_uncertainty", [0, 0, 0])),
        "torque_limit_nm": None if limit is None else _vec3("plant.torque_limit_nm", limit),
        "disturbance_kind": kind,
        "disturbance": disturbance,
        "initial_attitude_rad": tuple(math.radians(x) for x in sc.get("initial_attitude_deg", [0, 0, 0])),
        "initial_body_rates_rad_s": tuple(math.radians(x) for x in sc.get("initial_body_rates_deg_s", [0, 0, 0])),
        "rate_gains": rate_gains_for(flavor, mock.get("rate_gains")),
        "torque_per_unit_nm": _vec3("mock.torque_per_unit_nm", mock.get("torque_per_unit_nm", [3.0, 3.0, 1.0])),
        "frame": mock.get("frame") or FLAVOR_AIRFRAME[flavor]["frame"],
        "motor_time_constant_s": float(
            FLAVOR_AIRFRAME[flavor]["motor_time_constant_s"]
            if mock.get("motor_time_constant_s") is None
            else mock["motor_time_constant_s"]
        ),
        "angular_damping_nm_s": float(mock.get("angular_damping_nm_s", 0.0)),
        "gyro_noise_deg_s": _vec3("mock.gyro_noise_deg_s", mock.get("gyro_noise_deg_s", [0.0, 0.0, 0.0])),
        "rate_limit_deg_s": _vec3(
            "offboard.rate_limit_deg_s", off.get("rate_limit_deg_s", list(rate_loop.PX4_RATE_MAX_DEG_S))
        ),
        "hover_thrust": float(off.get("hover_thrust", 0.5)),
        "noise_deg": float(mock.get("noise_deg", 0.0)),
        "latency_s": float(mock.get("latency_s", 0.0)),
        "loss_ratio": float(mock.get("loss_ratio", 0.0)),
        "seed": int(mock.get("seed", 0)),
        "guid_options": int(mock.get("guid_options", 8)),
        "faults": faults_from_config(mock),
        "accept_any_peer": bool(mock.get("accept_any_peer", False)),
    }
    gust = mock.get("gust_ned_m_s")
    turbulence = mock.get("turbulence") or {}
    values.update(
        plant=mock.get("plant", "rigid-body"),
        rig_height_m=float(mock.get("rig_height_m", 10.0)),
        start=mock.get("start", "auto"),
        wind_ned_m_s=_vec3("mock.wind_ned_m_s", mock.get("wind_ned_m_s", [0.0, 0.0, 0.0])),
        gust_ned_m_s=None
        if gust is None
        else tuple(parse_expression(x, f"mock.gust_ned_m_s[{i}]") for i, x in enumerate(gust)),
        turbulence_severity=int(turbulence.get("severity", 0)),
        turbulence_wind_20ft_m_s=float(turbulence.get("wind_20ft_m_s", 0.0)),
    )
    fix = mock.get("position_estimate_after_s", 0.0)
    values["position_estimate_after_s"] = None if fix is None else float(fix)
    named = mock.get("airframe", "config")
    if named != "config":
        if values["plant"] != "rigid-body":
            raise ConfigError(f"mock.airframe: {named} is a vehicle of the rigid-body plant, not of {values['plant']}")
        values.update(NAMED_AIRFRAMES[named], inertia_uncertainty=(0.0, 0.0, 0.0))
    values.update(overrides)
    settings = MockSettings(**values)
    check_plant_keys(settings)
    return settings


def check_plant_keys(settings: MockSettings) -> None:
    """ConfigError naming the key that asks the rigid-body plant (on its test rig, no air) for wind or turbulence."""
    if settings.plant != "rigid-body":
        return
    asked = {
        "mock.wind_ned_m_s": any(settings.wind_ned_m_s),
        "mock.gust_ned_m_s": settings.gust_ned_m_s is not None,
        "mock.turbulence.severity": settings.turbulence_severity != 0,
    }
    for key, given in asked.items():
        if given:
            raise ConfigError(f"{key}: needs mock.plant jsbsim-f450 (the rigid-body plant is on a test rig, in no air)")


def load_settings(path: str | None, flavor: str, **overrides: Any) -> MockSettings:
    """Read the config at ``path`` (None: the bundled demo config) and build the settings of ``flavor``."""
    return settings_from_config(load_config(path), flavor, **overrides)
