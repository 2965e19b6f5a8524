"""Scenario configs: every setting declared once, with its unit, default and valid range, validated on load.

``load_config(path)`` reads YAML, refuses unknown keys, wrong types and out-of-range values with a
``ConfigError`` that names the key (the CLI turns it into one line and exit status 2), fills defaults and returns
a nested dict with the same keys as the file. Degrees appear only in keys that say ``_deg``; the consumers convert.
``docs/parameters.md`` is generated from ``SCHEMA`` by ``parameter_table()``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from funnelpilot.expressions import ExpressionError, parse_expression
from funnelpilot.vehicle.rate_loop import PX4_RATE_MAX_DEG_S


class ConfigError(ValueError):
    """A config was refused; the message names the offending key."""


@dataclass(frozen=True)
class Param:
    """One setting: kind ("float", "vec3", "expr3", "expr", "str", "bool", "enum", "int", "vec2", "dict"),
    default, unit, range."""

    kind: str
    default: Any
    unit: str
    doc: str
    low: float | None = None  # inclusive lower bound
    high: float | None = None  # inclusive upper bound
    low_open: bool = False  # lower bound exclusive
    choices: tuple[str, ...] = ()
    nullable: bool = False


REQUIRED = object()
_V0 = [0.0, 0.0, 0.0]

SCHEMA: dict[str, dict[str, Any]] = {
    "scenario": {
        "name": Param("str", "", "", "scenario name (default: the file's stem)"),
        "duration_s": Param("float", REQUIRED, "s", "length of the run", low=0.0, low_open=True, high=3600.0),
        "dt_s": Param("float", 0.001, "s", "control period and integration step", low=1e-5, high=0.1),
        "model": Param("enum", "rigid-body", "", "plant model", choices=("rigid-body", "euler-chain")),
        "disturbance_kind": Param(
            "enum", "torque", "", "what the disturbance expressions are", choices=("torque", "acceleration")
        ),
        "initial_attitude_deg": Param("vec3", _V0, "deg", "initial roll, pitch, yaw"),
        "initial_body_rates_deg_s": Param("vec3", _V0, "deg/s", "initial body rates p, q, r"),
        "reference_deg": Param("expr3", REQUIRED, "deg", "reference roll, pitch, yaw as expressions in t [s]"),
        "disturbance": Param(
            "expr3",
            None,
            "N m or rad/s^2",
            "disturbance in SI: torque [N m] or angular acceleration [rad/s^2]",
            nullable=True,
        ),
        "disturbance_deg_s2": Param(
            "expr3",
            None,
            "deg/s^2",
            "angular-acceleration disturbance in deg/s^2 (kind acceleration only)",
            nullable=True,
        ),
    },
    "plant": {
        "inertia": Param(
            "vec3", REQUIRED, "kg m^2", "nominal inertia J_Theta, known to the controller", low=0.0, low_open=True
        ),
        "inertia_uncertainty": Param("vec3", _V0, "kg m^2", "inertia uncertainty J*, unknown to the controller"),
        "torque_limit_nm": Param(
            "vec3", None, "N m", "actuator torque saturation (null: none)", low=0.0, low_open=True, nullable=True
        ),
    },
    "controller": {
        "usde": {"k": Param("float", 0.01, "s", "USDE filter constant k (4)", low=0.0, low_open=True, high=10.0)},
        "funnel": {
            "alpha_deg": Param("float", 5.0, "deg", "funnel alpha (17)", low=0.0, low_open=True),
            "l": Param("float", 0.6, "1/s", "funnel decay rate l (17)", low=0.0, low_open=True),
            "gamma_deg": Param(
                "float", 0.3, "deg", "funnel gamma (17), the steady-state bound", low=0.0, low_open=True
            ),
        },
        "gains": {
            "k_theta": Param("vec3", [1.0, 1.0, 1.0], "1/s", "k_Theta (21)", low=0.0, low_open=True),
            "k_omega": Param("vec3", [4.0, 4.0, 4.0], "1/s", "k_omega (24)", low=0.0, low_open=True),
            "cross_term_deg_s2": Param(
                "float", 0.0, "deg/s^2", "backstepping cross-term weight w (0: paper's 24)", low=0.0
            ),
        },
        "torque_limit_nm": Param(
            "vec3", None, "N m", "the law's own torque limit (null: the plant's)", low=0.0, low_open=True, nullable=True
        ),
        "pitch_limit_deg": Param("float", 85.0, "deg", "pitch at which Gamma is clipped", low=1.0, high=89.9),
        "hua2018": Param("dict", {}, "", "gains of the hua2018 baseline (docs/baselines.md)"),
        "pid": Param("dict", {}, "", "gains of the PX4-style pid baseline (docs/baselines.md)"),
    },
    "metrics": {
        "convergence_threshold_deg": Param(
            "float", 0.1, "deg", "|e| band for the convergence time", low=0.0, low_open=True
        ),
        "precision_window_s": Param(
            "vec2",
            None,
            "s",
            "window [start, end] of the tracking std/RMS, from the start of the run (fly, demo: from engagement); "
            "null: the second half of the run. --json names it (tracking_window_s); tracking_rms_whole_deg covers "
            "the whole run",
            nullable=True,
        ),
    },
    "offboard": {
        "rate_loop_time_constant_s": Param(
            "vec3", [0.07, 0.07, 0.3], "s", "nominal T_r of the autopilot's rate loop", low=0.0, low_open=True
        ),
        "rate_limit_deg_s": Param(
            "vec3", list(PX4_RATE_MAX_DEG_S), "deg/s", "body-rate setpoint limits", low=0.0, low_open=True
        ),
        "hover_thrust": Param("float", 0.5, "", "normalized hover thrust", low=0.0, high=1.0),
        "tilt_compensation": Param("bool", True, "", "divide thrust by cos(roll) cos(pitch)"),
        "attitude_rate_hz": Param("float", 250.0, "Hz", "ATTITUDE rate asked of the autopilot", low=1.0, high=2000.0),
        "stale_timeout_s": Param("float", 0.5, "s", "stop when no ATTITUDE for this long", low=0.0, low_open=True),
        "on_exit": Param("enum", "hold", "", "hand-back on exit", choices=("hold", "zero-rates")),
        "heartbeat_timeout_s": Param(
            "float",
            10.0,
            "s",
            "wait this long for the autopilot's HEARTBEAT (--heartbeat-timeout)",
            low=0.0,
            low_open=True,
        ),
        "first_attitude_timeout_s": Param(
            "float", 3.0, "s", "wait this long for the first ATTITUDE once asked for", low=0.0, low_open=True
        ),
        "command_timeout_s": Param(
            "float", 1.0, "s", "wait this long for one COMMAND_ACK or PARAM_VALUE", low=0.0, low_open=True
        ),
        "command_retries": Param("int", 3, "", "re-sends of a command that got no answer", low=0, high=100),
        "mode_retries": Param("int", 5, "", "re-sends of a mode change after TEMPORARILY_REJECTED", low=0, high=100),
        "mode_retry_delay_s": Param("float", 0.5, "s", "wait between those re-sends", low=0.0, high=60.0),
        "prestream_s": Param(
            "float", 0.5, "s", "setpoints streamed (autopilot clock) before the mode request", low=0.0, high=60.0
        ),
        "engage_timeout_s": Param(
            "float", 5.0, "s", "from the accepted mode change to control engaged", low=0.0, low_open=True
        ),
        "ardupilot_mode": Param(
            "enum", "guided-nogps", "", "ArduPilot mode flown (--ardupilot-mode)", choices=("guided-nogps", "guided")
        ),
        "allow_climb_rate_thrust": Param(
            "bool", False, "", "fly ArduPilot even when GUID_OPTIONS bit 3 is clear (thrust read as climb rate; warns)"
        ),
        "force_arm": Param("bool", False, "", "arm with the autopilot's force code, skipping checks (--force-arm)"),
        "relative_yaw": Param("bool", True, "", "reference yaw relative to the heading at engagement"),
        "telemetry_rate_hz": Param(
            "float", 5.0, "Hz", "NAMED_VALUE_FLOAT rate (Delta_hat, funnel margin)", low=0.0, low_open=True, high=100.0
        ),
        "exit_setpoints": Param("int", 10, "", "zero-rate setpoints sent on exit with on_exit zero-rates", low=0),
        "reboot_wait_s": Param(
            "float", 0.0, "s", "after lost telemetry, wait this long for a rebooted autopilot (--reboot-wait)", low=0.0
        ),
        "source_system": Param("int", 245, "", "the client's MAVLink system id", low=1, high=255),
        "source_component": Param("int", 191, "", "the client's MAVLink component id", low=1, high=255),
        "target_system": Param(
            "int", None, "", "the autopilot's system id (null: the first heard)", low=1, high=255, nullable=True
        ),
    },
    "vertical": {
        "mode": Param(
            "enum",
            "hold",
            "",
            "the thrust: hold the height at engagement with the height law, follow height_m or climb_rate_m_s "
            "with it, or send offboard.hover_thrust as before (docs/derivation.md section 8)",
            choices=("hold", "reference", "climb-rate", "fixed-thrust"),
        ),
        "height_m": Param(
            "expr",
            None,
            "m",
            "mode reference: the height above the height at engagement, an expression in t [s] since engagement",
            nullable=True,
        ),
        "climb_rate_m_s": Param(
            "expr", None, "m/s", "mode climb-rate: the climb rate (up), an expression in t [s]", nullable=True
        ),
        "usde": {"k": Param("float", 0.1, "s", "the height USDE's filter constant k (4)", low=0.0, low_open=True)},
        "funnel": {
            "alpha_m": Param("float", 1.5, "m", "the height funnel's alpha (17)", low=0.0, low_open=True),
            "l": Param("float", 0.5, "1/s", "the height funnel's decay rate l (17)", low=0.0, low_open=True),
            "gamma_m": Param("float", 0.2, "m", "the height funnel's gamma (17)", low=0.0, low_open=True),
        },
        "gains": {
            "k_theta": Param("float", 1.0, "1/s", "k_Theta (21) of the height", low=0.0, low_open=True),
            "k_omega": Param("float", 3.0, "1/s", "k_omega (24) of the climb rate", low=0.0, low_open=True),
            "cross_term_m_s2": Param("float", 0.0, "m/s^2", "backstepping cross-term weight w", low=0.0),
        },
        "thrust_limits": Param(
            "vec2", [0.08, 0.92], "", "the collective thrust the height law may send [min, max]", low=0.0, high=1.0
        ),
        "position_rate_hz": Param(
            "float", 50.0, "Hz", "LOCAL_POSITION_NED rate asked of the autopilot", low=1.0, high=500.0
        ),
        "position_timeout_s": Param(
            "float",
            0.5,
            "s",
            "no LOCAL_POSITION_NED for this long while the height law flies: the flight stops (stale-telemetry)",
            low=0.0,
            low_open=True,
        ),
        "takeoff_m": Param(
            "float",
            None,
            "m",
            "engaging on the ground: take off to this height above the ground first (--takeoff M); null: "
            "do not engage on the ground",
            low=0.0,
            low_open=True,
            high=500.0,
            nullable=True,
        ),
        "takeoff_by": Param(
            "enum",
            "auto",
            "",
            "who flies the take-off: the autopilot's own (PX4 AUTO.TAKEOFF, ArduPilot GUIDED NAV_TAKEOFF), the "
            "client's height law, or auto (the autopilot's where the vehicle has a position estimate)",
            choices=("auto", "autopilot", "client"),
        ),
        "land": Param("bool", False, "", "at the end of the flight descend and disarm (--land)"),
        "height_wait_s": Param(
            "float",
            60.0,
            "s",
            "with a take-off and no LOCAL_POSITION_NED yet: how long to wait for it (an autopilot's estimator "
            "coming up: ArduPilot 4.5 SITL streams none for its first 30-40 s) before refusing (on-ground)",
            low=0.0,
        ),
        "phase_rate_m_s": Param(
            "float",
            0.7,
            "m/s",
            "the climb rate of the client's take-off and the descent rate of its landing",
            low=0.05,
            high=5.0,
        ),
    },
    "mock": {
        "rate_gains": Param("dict", {}, "", "the mock autopilot's rate loop gains p, i, d, ff (3 each)"),
        "torque_per_unit_nm": Param(
            "vec3", [3.0, 3.0, 1.0], "N m", "torque at normalized torque 1", low=0.0, low_open=True
        ),
        "airframe": Param(
            "enum",
            "config",
            "",
            "the mock's vehicle: config (plant.* and the mock.* below), or a SITL's own (docs/mock.md)",
            choices=("config", "px4-sih-quadx", "ardupilot-sitl-quad"),
        ),
        "frame": Param(
            "enum",
            None,
            "",
            "the mock's motor layout (null: the flavour's SITL vehicle, PX4 x, ArduPilot +)",
            choices=("x", "+"),
            nullable=True,
        ),
        "motor_time_constant_s": Param(
            "float",
            None,
            "s",
            "first-order lag of each motor (null: the flavour's SITL vehicle, PX4 SIH 0.05, ArduPilot 0)",
            low=0.0,
            high=1.0,
            nullable=True,
        ),
        "angular_damping_nm_s": Param(
            "float", 0.0, "N m s", "viscous angular damper on every axis (PX4 SIH_KDW: 0.025)", low=0.0, high=10.0
        ),
        "gyro_noise_deg_s": Param(
            "vec3", _V0, "deg/s", "Gaussian noise on the gyro the autopilot reads (1 sigma; SIH: 8, 4, 1.7)", low=0.0
        ),
        "noise_deg": Param("float", 0.0, "deg", "attitude noise (1 sigma)", low=0.0),
        "latency_s": Param("float", 0.0, "s", "telemetry latency", low=0.0, high=1.0),
        "loss_ratio": Param("float", 0.0, "", "packet loss ratio", low=0.0, high=0.9),
        "seed": Param("int", 0, "", "random seed of the noise, loss and link faults"),
        "guid_options": Param("int", 8, "", "ArduPilot GUID_OPTIONS (bit 3: thrust is thrust)", low=0, high=65535),
        "link_delay_s": Param("float", 0.0, "s", "wall-clock delay of every outgoing datagram", low=0.0, high=1.0),
        "jitter_s": Param(
            "float", 0.0, "s", "extra uniform delay in [0, jitter_s] per outgoing datagram", low=0.0, high=1.0
        ),
        "reorder_ratio": Param("float", 0.0, "", "share of outgoing datagrams held back 20 ms", low=0.0, high=0.5),
        "duplicate_ratio": Param("float", 0.0, "", "share of outgoing datagrams sent twice", low=0.0, high=0.5),
        "outage_start_s": Param("float", None, "s", "sim time a telemetry outage starts", low=0.0, nullable=True),
        "outage_duration_s": Param("float", 0.0, "s", "length of the outage (sim time)", low=0.0, high=3600.0),
        "reboot_at_s": Param("float", None, "s", "sim time the autopilot reboots", low=0.0, nullable=True),
        "reboot_boot_s": Param(
            "float", 1.5, "s", "silence after a reboot before the first HEARTBEAT", low=0.0, high=60.0
        ),
        "accept_any_peer": Param("bool", False, "", "obey setpoints, arming and mode changes from any sender"),
        "plant": Param(
            "enum",
            "rigid-body",
            "",
            "the plant the mock flies (--plant): rigid-body, the attitude-only rigid body on a test rig, or "
            "jsbsim-f450, JSBSim's F450 quadrotor with its translation and the ground (the 'plant' extra; "
            "docs/mock.md)",
            choices=("rigid-body", "jsbsim-f450"),
        ),
        "position_estimate_after_s": Param(
            "float",
            0.0,
            "s",
            "sim time since boot from which the autopilot has a position estimate (null: never, as without GPS: no "
            "LOCAL_POSITION_NED on ArduPilot, the position modes refused)",
            low=0.0,
            nullable=True,
        ),
        "rig_height_m": Param(
            "float",
            10.0,
            "m",
            "rigid-body: the height of its test rig above home (its fixed position); jsbsim-f450: the height it "
            "starts at in the air",
            low=0.0,
            high=1000.0,
        ),
        "start": Param(
            "enum",
            "auto",
            "",
            "jsbsim-f450: where it starts, resting on the ground at home (ground), in the air at rig_height_m (air), "
            "or in the air when armed at boot, else on the ground (auto)",
            choices=("auto", "ground", "air"),
        ),
        "wind_ned_m_s": Param(
            "vec3", _V0, "m/s", "jsbsim-f450: steady wind, the air's velocity north, east, down (where it blows to)"
        ),
        "gust_ned_m_s": Param(
            "expr3",
            None,
            "m/s",
            "jsbsim-f450: gust added to the wind, north, east, down, as expressions in t [s] (null: none)",
            nullable=True,
        ),
        "turbulence": {
            "severity": Param(
                "int",
                0,
                "",
                "jsbsim-f450: JSBSim's MIL-F-8785C Dryden turbulence, probability-of-exceedance index 1 (light) "
                "to 7; 0: none (it needs an airspeed: with a wind)",
                low=0,
                high=7,
            ),
            "wind_20ft_m_s": Param(
                "float", 0.0, "m/s", "jsbsim-f450: the turbulence's wind speed 6.1 m (20 ft) above the ground", low=0.0
            ),
        },
    },
}

#: The configs shipped with the package (used when no ``--config`` is given).
BUNDLED = {"demo": "demo.yaml", "paper": "paper.yaml"}


def _fail(key: str, message: str) -> ConfigError:
    return ConfigError(f"{key}: {message}")


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(key, f"expected a number, got {value!r}")
    if not math.isfinite(value):
        raise _fail(key, f"expected a finite number, got {value!r}")
    return float(value)


def _check_range(key: str, p: Param, x: float) -> None:
    if p.low is not None and (x < p.low or (p.low_open and x == p.low)):
        raise _fail(key, f"must be {'>' if p.low_open else '>='} {p.low:g}, got {x:g}")
    if p.high is not None and x > p.high:
        raise _fail(key, f"must be <= {p.high:g}, got {x:g}")


def _coerce(key: str, p: Param, value: Any) -> Any:
    if value is None:
        if p.nullable:
            return None
        raise _fail(key, "must be given (null is not allowed)")
    if p.kind in ("float", "int"):
        x = _number(key, value)
        if p.kind == "int" and not float(x).is_integer():
            raise _fail(key, f"expected an integer, got {value!r}")
        _check_range(key, p, x)
        return int(x) if p.kind == "int" else x
    if p.kind in ("vec3", "vec2"):
        n = 3 if p.kind == "vec3" else 2
        if isinstance(value, (int, float)) and not isinstance(value, bool) and n == 3:
            value = [value] * 3
        if not isinstance(value, list) or len(value) != n:
            raise _fail(key, f"expected a list of {n} numbers, got {value!r}")
        xs = [_number(f"{key}[{i}]", v) for i, v in enumerate(value)]
        for i, x in enumerate(xs):
            _check_range(f"{key}[{i}]", p, x)
        return xs
    if p.kind == "expr3":
        if not isinstance(value, list) or len(value) != 3:
            raise _fail(key, f"expected a list of 3 expressions in t, got {value!r}")
        for i, text in enumerate(value):
            try:
                parse_expression(text, f"{key}[{i}]")
            except ExpressionError as exc:
                raise ConfigError(str(exc)) from None
        return [str(v) for v in value]
    if p.kind == "expr":
        try:
            parse_expression(value, key)
        except ExpressionError as exc:
            raise ConfigError(str(exc)) from None
        return value if isinstance(value, str) else repr(float(value))
    if p.kind == "str":
        if not isinstance(value, str):
            raise _fail(key, f"expected text, got {value!r}")
        return value
    if p.kind == "bool":
        if not isinstance(value, bool):
            raise _fail(key, f"expected true or false, got {value!r}")
        return value
    if p.kind == "enum":
        if value not in p.choices:
            raise _fail(key, f"must be one of {', '.join(p.choices)}, got {value!r}")
        return value
    if p.kind == "dict":
        if not isinstance(value, dict):
            raise _fail(key, f"expected a mapping, got {value!r}")
        return dict(value)
    raise AssertionError(p.kind)


def _walk(schema: dict[str, Any], data: Any, prefix: str) -> dict[str, Any]:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise _fail(prefix.rstrip(".") or "config", f"expected a mapping, got {data!r}")
    unknown = sorted(set(map(str, data)) - set(schema))
    if unknown:
        raise _fail(prefix + unknown[0], f"unknown key (known here: {', '.join(schema)})")
    out: dict[str, Any] = {}
    for name, spec in schema.items():
        key = prefix + name
        if isinstance(spec, dict):
            out[name] = _walk(spec, data.get(name), key + ".")
        elif name in data:
            out[name] = _coerce(key, spec, data[name])
        elif spec.default is REQUIRED:
            raise _fail(key, "missing (required)")
        else:
            out[name] = spec.default if not isinstance(spec.default, (list, dict)) else type(spec.default)(spec.default)
    return out


def validate(data: Any, name: str = "") -> dict[str, Any]:
    """Validate a parsed YAML document; return the nested dict with defaults filled. Raises ConfigError."""
    cfg = _walk(SCHEMA, data, "")
    sc, ctl = cfg["scenario"], cfg["controller"]
    if not sc["name"]:
        sc["name"] = name or "scenario"
    if sc["disturbance"] is not None and sc["disturbance_deg_s2"] is not None:
        raise _fail("scenario.disturbance_deg_s2", "give either scenario.disturbance or this, not both")
    if sc["disturbance_deg_s2"] is not None and sc["disturbance_kind"] != "acceleration":
        raise _fail("scenario.disturbance_deg_s2", "needs scenario.disturbance_kind: acceleration")
    if sc["dt_s"] > sc["duration_s"]:
        raise _fail("scenario.dt_s", f"must not exceed scenario.duration_s ({sc['duration_s']:g} s)")
    fun = ctl["funnel"]
    if fun["alpha_deg"] < fun["gamma_deg"]:
        raise _fail(
            "controller.funnel.alpha_deg",
            f"must be >= controller.funnel.gamma_deg (17): {fun['alpha_deg']:g} < {fun['gamma_deg']:g}",
        )
    _validate_vertical(cfg["vertical"])
    j = [a + b for a, b in zip(cfg["plant"]["inertia"], cfg["plant"]["inertia_uncertainty"])]
    if min(j) <= 0:
        raise _fail("plant.inertia_uncertainty", f"makes the true inertia non-positive: {j}")
    e0 = initial_error_deg(cfg)
    bound = fun["alpha_deg"] + fun["gamma_deg"]
    worst = max(range(3), key=lambda i: abs(e0[i]))
    if abs(e0[worst]) >= bound:
        raise _fail(
            "scenario.initial_attitude_deg",
            f"initial error {e0[worst]:g} deg on axis {('roll', 'pitch', 'yaw')[worst]} is not inside the funnel "
            f"|e(0)| < alpha + gamma = {bound:g} deg (17)",
        )
    return cfg


def _validate_vertical(vertical: dict[str, Any]) -> None:
    """The vertical section's keys that depend on each other."""
    needs = {"reference": "height_m", "climb-rate": "climb_rate_m_s"}.get(vertical["mode"])
    if needs is not None and vertical[needs] is None:
        raise _fail(f"vertical.{needs}", f"missing: vertical.mode {vertical['mode']} needs it")
    fun = vertical["funnel"]
    if fun["alpha_m"] < fun["gamma_m"]:
        raise _fail(
            "vertical.funnel.alpha_m",
            f"must be >= vertical.funnel.gamma_m (17): {fun['alpha_m']:g} < {fun['gamma_m']:g}",
        )
    low, high = vertical["thrust_limits"]
    if not low < high:
        raise _fail("vertical.thrust_limits", f"needs min < max, got [{low:g}, {high:g}]")


def initial_error_deg(cfg: dict[str, Any]) -> list[float]:
    """e(0) = Theta(0) - r(0) per axis, wrapped to [-180, 180) [deg]."""
    sc = cfg["scenario"]
    refs = [parse_expression(x)(0.0) for x in sc["reference_deg"]]
    return [((a - r + 180.0) % 360.0) - 180.0 for a, r in zip(sc["initial_attitude_deg"], refs)]


def parse_yaml(text: str, source: str) -> Any:
    """The YAML document in ``text``; ConfigError naming ``source``, the line and the column if it is malformed.
    PyYAML is imported here, not at start-up (about 10 ms a process), and its libyaml safe loader is used when
    PyYAML was built with it (about 10x faster), else the pure-Python one; both safe."""
    import yaml

    try:
        return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = " ".join(str(getattr(exc, "problem", None) or exc).split())
        raise ConfigError(f"{source}: malformed YAML{where}: {problem}") from None


def parse_json(text: str, source: str) -> Any:
    """The JSON document in ``text`` (JSON is YAML's flow style: the same settings); ConfigError naming ``source``,
    the line and the column if it is malformed."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{source}: malformed JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}") from None


def read_config_data(path: str | Path | None = None) -> tuple[Any, str, str]:
    """The parsed, not yet validated, data of a config (``load_config``'s ``path``), its name and its source (the
    path, or "bundled demo")."""
    if path is None or str(path) in BUNDLED:
        from importlib import resources  # here, not at start-up: it imports tempfile, shutil, bz2... (about 5 ms)

        name = "demo" if path is None else str(path)
        text = resources.files("funnelpilot").joinpath("data", BUNDLED[name]).read_text()
        source, is_json = f"bundled {name}", False
    else:
        p = Path(path)
        try:
            text = p.read_text()
        except OSError as exc:
            raise ConfigError(f"{path}: cannot read config ({exc.strerror or exc})") from None
        except UnicodeDecodeError as exc:
            raise ConfigError(f"{path}: not a text file (byte {exc.start})") from None
        name, source, is_json = p.stem, str(path), p.suffix.lower() == ".json"
    return (parse_json(text, source) if is_json else parse_yaml(text, source)), name, source


def load_config(path: str | Path | None = None) -> dict[str, Any]:
    """Read and validate a YAML config (a ``.json`` file is read as JSON); ``None`` or a bundled name ("demo",
    "paper") loads the packaged one."""
    data, name, source = read_config_data(path)
    try:
        return validate(data, name)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def parameter_table() -> str:
    """The Markdown table of every setting (for docs/parameters.md)."""
    rows = ["| key | unit | default | meaning |", "|---|---|---|---|"]

    def walk(schema: dict[str, Any], prefix: str) -> None:
        for name, spec in schema.items():
            if isinstance(spec, dict):
                walk(spec, prefix + name + ".")
                continue
            default = "required" if spec.default is REQUIRED else spec.default
            rng = f" ({', '.join(spec.choices)})" if spec.choices else ""
            rows.append(f"| `{prefix}{name}` | {spec.unit} | {default} | {spec.doc}{rng} |")

    walk(SCHEMA, "")
    return "\n".join(rows) + "\n"
