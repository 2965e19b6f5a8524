"""``--suggest-config``: a config for ``fly`` from what a replay learned of the vehicle (pure: text in, text out).

It starts from the config the replay ran with (``--config``, or the bundled demo), keeps every key the user gave,
and sets the ones a user cannot guess for a vehicle from the log's replay entry (output.py):

- ``offboard.rate_loop_time_constant_s``: per axis the identified T (identify.py), the small-signal T of the
  slew-limited fit where the autopilot's shaping shows (the client slews its setpoint itself, docs/flying.md); an
  axis whose fit is poor or not resolved keeps the base value. The identified delay goes in the comment: the
  client models the autopilot's lags from its own parameters at connection ((M4), control/interface.py);
- ``offboard.hover_thrust``: the hover thrust found in the log, else the autopilot's parameter the log holds;
- ``controller.usde.k``: the suggested k of Theorem 3;
- ``controller.funnel.gamma_deg``: raised to the attitude noise floor's smallest gamma where the base is below it.

Every value carries a comment saying where it came from. The text is YAML in block style with flow lists; the
caller validates it (``funnelpilot.config.validate``) before writing it.
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

from funnelpilot.replay.record import AXES

#: Where each learned key lives.
T_R_KEY = ("offboard", "rate_loop_time_constant_s")
HOVER_KEY = ("offboard", "hover_thrust")
K_KEY = ("controller", "usde", "k")
GAMMA_KEY = ("controller", "funnel", "gamma_deg")
#: Fit qualities whose T is taken.
USABLE = ("good", "fair")


def _get(data: dict, key: tuple[str, ...], default: Any = None) -> Any:
    for part in key:
        if not isinstance(data, dict) or part not in data:
            return default
        data = data[part]
    return data


def _put(data: dict, key: tuple[str, ...], value: Any) -> None:
    for part in key[:-1]:
        data = data.setdefault(part, {})
    data[key[-1]] = value


def _time_constants(entry: dict[str, Any], base: list[float]) -> tuple[list[float], str]:
    """The T_r per axis [s] and the comment saying where each came from."""
    rl = (entry.get("vehicle") or {}).get("rate_loop") or {}
    if not rl.get("fitted"):
        return base, f"base value: {rl.get('note', 'no rate-loop identification')}"
    values, said, delays = [], [], []
    for i, axis in enumerate(AXES):
        fit = rl["axes"][axis]
        shaping = fit.get("shaping") or {}
        if fit["quality"] not in USABLE or (fit.get("note") or "").startswith("T below"):
            values.append(base[i])
            said.append(f"{axis} base ({fit['note'] or 'fit ' + str(fit['quality'])})")
            continue
        if shaping.get("shows"):
            values.append(round(shaping["time_constant_s"], 4))
            limit = shaping["accel_limit_rad_s2"]
            said.append(f"{axis} small-signal T of the slew-limited fit (A {limit:.3g} rad/s^2)")
            delays.append(f"{axis} {shaping['delay_s']:.3f}")
        else:
            values.append(round(fit["time_constant_s"], 4))
            said.append(f"{axis} fit R^2 {fit['r2']:.2f}")
            delays.append(f"{axis} {fit['delay_s']:.3f}")
    text = f"identified, {rl['setpoint_signal']} -> {rl['rates_signal']}: " + ", ".join(said)
    if delays:
        text += f"; delay {', '.join(delays)} s (the client models the lags from the autopilot's parameters, (M4))"
    return values, text


def learned_values(entry: dict[str, Any], base: dict[str, Any]) -> dict[tuple[str, ...], tuple[Any, str]]:
    """{key: (value, comment)} of the keys a replay entry sets (module docstring); ``base`` the validated base."""
    out: dict[tuple[str, ...], tuple[Any, str]] = {}
    log = Path(entry["path"]).name
    t_r, why = _time_constants(entry, list(_get(base, T_R_KEY)))
    out[T_R_KEY] = (t_r, f"{log}: {why}")
    hover = (entry.get("vehicle") or {}).get("hover") or {}
    param = hover.get("parameter") or {}
    if hover.get("hover_thrust") is not None:
        beside = f", {param['name']} {param['value']:.3f} in the log" if param.get("value") is not None else ""
        out[HOVER_KEY] = (
            round(hover["hover_thrust"], 3),
            f"{log}: median vertical {hover['thrust_signal']} over {hover['hover_s']:.1f} s of hover{beside}",
        )
    elif param.get("value") is not None:
        out[HOVER_KEY] = (round(float(param["value"]), 3), f"{log}: {param['name']} in the log ({hover.get('note')})")
    else:
        out[HOVER_KEY] = (_get(base, HOVER_KEY), f"base value: no hover in {log} ({hover.get('note', '')})")
    if entry.get("suggested_k") is not None:
        clipped = " (clipped)" if entry.get("suggested_k_clipped") else ""
        out[K_KEY] = (
            float(f"{entry['suggested_k']:.4g}"),
            f"{log}: Theorem 3, target error {entry['target_error_rad_s2']:g} rad/s^2 / delta{clipped}",
        )
    noise = (entry.get("vehicle") or {}).get("noise") or {}
    gamma = float(_get(base, GAMMA_KEY))
    if noise.get("gamma_min_deg") is not None:
        floor = math.ceil(noise["gamma_min_deg"] * 100.0) / 100.0
        sig = "/".join(f"{math.degrees(noise['sigma_rad'][a]):.3f}" for a in AXES)
        if floor > gamma:
            out[GAMMA_KEY] = (floor, f"{log}: raised to 5 x the attitude noise floor (r/p/y {sig} deg)")
        else:
            out[GAMMA_KEY] = (gamma, f"base value, above the attitude noise floor's {floor:g} deg of {log}")
    return out


def _scalar(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value) if isinstance(value, int) or math.isfinite(value) else json.dumps(str(value))
    return json.dumps(str(value))


def _flow(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_flow(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_flow(v)}" for k, v in value.items()) + "}"
    return _scalar(value)


def _emit(data: dict, comments: dict[tuple[str, ...], str], default: str, prefix: tuple[str, ...], indent: int) -> list:
    lines = []
    pad = "  " * indent
    for key, value in data.items():
        path = (*prefix, key)
        if isinstance(value, dict) and value and path not in comments:
            lines.append(f"{pad}{key}:")
            lines += _emit(value, comments, default, path, indent + 1)
        else:
            lines.append(f"{pad}{key}: {_flow(value)}  # {comments.get(path, default)}")
    return lines


def suggested_config(base_data: dict[str, Any], base_source: str, base: dict[str, Any], entry: dict[str, Any]) -> str:
    """The YAML text of the suggested config: ``base_data`` as the user wrote it (from ``base_source``), with the
    learned values of ``entry`` (``learned_values``; ``base`` the validated base) set and commented."""
    data = copy.deepcopy(base_data) if isinstance(base_data, dict) else {}
    comments: dict[tuple[str, ...], str] = {}
    for key, (value, comment) in learned_values(entry, base).items():
        _put(data, key, value)
        comments[key] = comment
    head = [
        f"# funnelpilot config suggested by `funnelpilot replay --suggest-config` from {entry['path']}",
        f"# (segments: {entry.get('segments_choice')}, {entry.get('used_s')} s used); every other value from "
        f"{base_source}.",
        "# Check it before flying: docs/replay.md, 'The vehicle learned from the log'.",
    ]
    return "\n".join(head + _emit(data, comments, f"from {base_source}", (), 0)) + "\n"
