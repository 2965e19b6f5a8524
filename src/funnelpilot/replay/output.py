"""What a replay writes: a CSV per log, the JSON summary entry, the summary table and the figures (PNG)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from funnelpilot.plots import _plt
from funnelpilot.replay.estimate import DELTA_DOT_PERCENTILE, K_MAX_S, K_MIN_S, Estimate
from funnelpilot.replay.record import AXES, LogRecord
from funnelpilot.units import DEG
from funnelpilot.vehicle.kinematics import wrap_pi

UNITS = {
    "duration_s": "s",
    "rate_hz": "Hz",
    "skipped_bytes": "bytes of the file not part of a decoded message",
    "delta_hat_rms": "rad/s^2",
    "delta_hat_max": "rad/s^2",
    "delta_dot_bound": f"rad/s^3 ({DELTA_DOT_PERCENTILE:g}th percentile of |dDelta_hat/dt|)",
    "suggested_k": f"s (Theorem 3: target_error / delta_dot_bound, clipped to [{K_MIN_S:g}, {K_MAX_S:g}])",
    "target_error_rad_s2": "rad/s^2",
    "csv": "t_s [s]; angles [rad]; body rates and a rate setpoint [rad/s]; u and Delta_hat [rad/s^2]",
}
_INPUT_UNIT = {"rate_setpoint": "rad_s", "torque": "norm"}
_SHORT_NOTE = {
    "rate_setpoint": "u = Gamma (omega_sp - omega) / T_r",
    "torque": "u = Gamma torque authority / J",
    "none": "no input in the log: u = 0, Delta_hat includes the commanded part",
}


def stem_of(path: str) -> str:
    """File stem for a log's outputs: its name with the suffix kept (a.tlog -> a_tlog), so a.tlog and a.bin differ."""
    p = Path(path)
    return p.stem + ("_" + p.suffix.lstrip(".") if p.suffix else "")


def out_stem(record: LogRecord) -> str:
    """``stem_of`` the record's log."""
    return stem_of(record.path)


def csv_columns(record: LogRecord, est: Estimate) -> tuple[list[str], list[np.ndarray]]:
    """Header names (with units) and the (T,) columns of a log's CSV."""
    names = ["t_s", "segment"]
    cols = [record.t_s, np.cumsum(record.segment_start) - 1.0]
    names += [f"{a}_rad" for a in AXES]
    cols += list(record.euler_rad.T)
    names += [f"{a}_rate_rad_s" for a in ("p", "q", "r")]
    cols += list(record.body_rates_rad_s.T)
    if record.input is not None:
        names += [f"input_{a}_{_INPUT_UNIT[record.input_kind]}" for a in AXES]
        cols += list(record.input.T)
    for prefix, arr in (("u", est.u), ("delta_hat", est.delta_hat)):
        names += [f"{prefix}_{a}_rad_s2" for a in AXES]
        cols += list(arr.T)
    if est.reference is not None:
        names += [f"reference_{a}_rad" for a in AXES] + [f"margin_{a}" for a in AXES]
        cols += list(est.reference.T) + list(est.margin.T)
    if est.law_u is not None:
        names += [f"law_u_{a}_rad_s2" for a in AXES] + [f"law_margin_{a}" for a in AXES]
        cols += list(est.law_u.T) + list(est.law_margin.T)
    return names, cols


def write_csv(record: LogRecord, est: Estimate, path: Path) -> Path:
    """One row per valid grid point (rows inside gaps are left out; ``segment`` counts the restarts)."""
    names, cols = csv_columns(record, est)
    table = np.column_stack(cols)[record.valid]
    fmt = ["%.6f", "%d"] + ["%.7g"] * (len(names) - 2)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, table, delimiter=",", header=",".join(names), comments="", fmt=fmt)
    return path


def summary_entry(record: LogRecord, est: Estimate) -> dict[str, Any]:
    """The log's entry of the ``--json`` summary (the keys of docs/replay.md)."""
    entry: dict[str, Any] = {
        "path": record.path,
        "format": record.format,
        "duration_s": round(record.duration_s, 6),
        "t_start_s": float(record.t_s[0]),
        "samples": record.samples,
        "rate_hz": record.rate_hz,
        "input_kind": record.input_kind,
        "input_signal": record.input_signal,
        "input_note": est.input_note,
        "attitude_signal": record.attitude_signal,
        "rates_signal": record.rates_signal,
        "stream_rates_hz": {k: round(v, 3) for k, v in record.stream_rates_hz.items()},
        "gaps": [{"start_s": round(a, 6), "end_s": round(b, 6), "duration_s": round(b - a, 6)} for a, b in record.gaps],
        "skipped_bytes": record.skipped_bytes,
        "messages": record.messages,
        "axes": est.axes,
        "suggested_k": est.suggested_k,
        "suggested_k_clipped": est.suggested_k_clipped,
        "k_used_s": est.settings.k_s,
        "target_error_rad_s2": est.settings.target_error_rad_s2,
        "reference_signal": est.reference_signal,
        "funnel": est.funnel,
        "segments_choice": record.segments_choice,
        "used_s": round(record.samples / record.rate_hz, 3),
        "segments": est.segments,
        "vehicle": est.vehicle,
        "missing": record.missing,
        "notes": record.notes,
    }
    if est.what_if is not None:
        entry["what_if"] = est.what_if
    return entry


def segment_lines(entry: dict[str, Any]) -> list[str]:
    """The table's lines of a log's flight segments: start..end [s from the grid's start], mode, state."""
    t0 = entry["t_start_s"]
    parts = []
    for s in entry.get("segments", []):
        state = "airborne" if s["airborne"] else ("armed, on the ground" if s["armed"] else "disarmed")
        parts.append(
            f"{s['start_s'] - t0:.1f}-{s['end_s'] - t0:.1f} s {s['mode']} {state}" + (" [used]" if s["used"] else "")
        )
    if not parts:
        return []
    head = f"  segments ({entry['segments_choice']}; {entry['used_s']:.1f} s used, from the grid's start): "
    return [head + "; ".join(parts)]


def vehicle_lines(vehicle: dict[str, Any] | None) -> list[str]:
    """The table's lines of the vehicle learned from a log: rate loop per axis, hover thrust, noise floor."""
    if not vehicle:
        return []
    lines = []
    rl = vehicle["rate_loop"]
    if not rl.get("fitted"):
        lines.append(f"  rate loop: {rl['note']}")
    else:
        cells = []
        for a in AXES:
            f = rl["axes"][a]
            if f["time_constant_s"] is None:
                cells.append(f"{a} - ({f['note']})")
                continue
            sh = f["shaping"]
            shaped = (
                f"; slew-limited: A {sh['accel_limit_rad_s2']:.3g} rad/s^2, T {sh['time_constant_s']:.3f} s, "
                f"delay {sh['delay_s']:.3f} s"
                if sh.get("shows")
                else ""
            )
            cells.append(
                f"{a} T {f['time_constant_s']:.3f} s delay {f['delay_s']:.3f} s R^2 {f['r2']:.2f} ({f['quality']}"
                f"{shaped})"
            )
        lines.append(f"  rate loop ({rl['setpoint_signal']} -> {rl['rates_signal']}): " + "; ".join(cells))
        if rl.get("note"):
            lines.append(f"    {rl['note']}")
    h = vehicle["hover"]
    param = h["parameter"]
    beside = "" if not param or param["value"] is None else f" vs {param['name']} {param['value']:.3f}"
    if h.get("autopilot_estimate"):
        beside += f", the autopilot's estimate {h['autopilot_estimate']['median']:.3f}"
    if h["hover_thrust"] is not None:
        found = f"{h['hover_thrust']:.3f} ({h['thrust_signal']}, {h['hover_s']:.1f} s of hover)"
        lines.append(f"  hover thrust {found}{beside}")
    else:
        lines.append(f"  hover thrust: - ({h['note']}){beside}")
    n = vehicle["noise"]
    if n["sigma_rad"] is not None:
        sig = "/".join(f"{n['sigma_rad'][a] / DEG:.3f}" for a in AXES)
        lines.append(
            f"  attitude noise floor r/p/y {sig} deg ({n['signal']} at {n['rate_hz']:.0f} Hz): funnel gamma >= "
            f"{n['gamma_min_deg']:.2f} deg"
        )
    return lines


def _f(x: float | None, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def _short(text: str, width: int) -> str:
    return text if len(text) <= width else text[: width - 1] + "~"


def summary_table(entries: list[dict[str, Any]]) -> str:
    """One row per log; Delta_hat RMS and delta per axis as roll/pitch/yaw; the notes underneath."""
    head = (
        f"{'log':<36} {'format':<9} {'dur [s]':>8} {'samples':>8} {'Hz':>5} {'input':<30} {'gaps':>4} "
        f"{'skip [B]':>8}  {'Delta_hat RMS r/p/y [rad/s^2]':<30} {'delta r/p/y [rad/s^3]':<24} {'k sugg [s]':>10}"
    )
    lines = [head, "-" * len(head)]
    for e in entries:
        rms = "/".join(_f(e["axes"][a]["delta_hat_rms"], ".3g") for a in AXES)
        dot = "/".join(_f(e["axes"][a]["delta_dot_bound"], ".3g") for a in AXES)
        k = _f(e["suggested_k"], ".4f") + ("*" if e["suggested_k_clipped"] else "")
        lines.append(
            f"{_short(Path(e['path']).name, 36):<36} {e['format']:<9} {e['duration_s']:>8.2f} {e['samples']:>8d} "
            f"{e['rate_hz']:>5g} {_short(e['input_signal'], 30):<30} {len(e['gaps']):>4d} {e['skipped_bytes']:>8d}  "
            f"{rms:<30} {dot:<24} {k:>10}"
        )
    lines.append(
        f"(delta: {DELTA_DOT_PERCENTILE:g}th percentile of |dDelta_hat/dt|; k sugg = target error / delta, Theorem 3;"
        f" * = clipped to [{K_MIN_S:g}, {K_MAX_S:g}] s; target error {entries[0]['target_error_rad_s2']:g} rad/s^2)"
        if entries
        else "(no log replayed)"
    )
    for e in entries:
        lines.append(f"{Path(e['path']).name}: input {e['input_signal']}")
        lines.append(f"  {e['input_note']}")
        f = e.get("funnel")
        if f is not None:
            outside = ", ".join(f"{a} {f['time_outside_s'][a]:.2f} s" for a in AXES)
            first = (
                "never"
                if f["first_exit_s"] is None
                else f"first at log time {f['first_exit_s']:.2f} s, {f['first_exit_s'] - e['t_start_s']:.2f} s in"
            )
            lines.append(f"  funnel vs {e['reference_signal']}: {f['exit_count']} exits ({first}); outside {outside}")
        if e.get("what_if"):
            w = e["what_if"]
            rms = "/".join(_f(w["law_u_rms"][a], ".3g") for a in AXES)
            lines.append(f"  what-if: law u RMS r/p/y {rms} rad/s^2; law funnel restarts {w['law_funnel_restarts']}")
        lines += segment_lines(e)
        lines += vehicle_lines(e.get("vehicle"))
        for missing in e.get("missing", []):
            lines.append(f"  - missing {missing}")
        for note in e["notes"]:
            lines.append(f"  - {note}")
    return "\n".join(lines)


def write_figures(record: LogRecord, est: Estimate, out: Path, stem: str | None = None) -> list[Path]:
    """PNGs: attitude (with the reference), body rates (with the rate setpoint), input u, Delta_hat, funnel margin.

    Time axis relative to the grid's start; gaps shaded grey, the flight segments left out (on the ground,
    disarmed) shaded sand.
    """
    plt = _plt()
    out.mkdir(parents=True, exist_ok=True)
    stem = stem or out_stem(record)
    t = record.t_s - record.t_s[0]
    nan = ~record.valid

    def masked(a: np.ndarray) -> np.ndarray:
        a = np.array(a, dtype=float)
        a[nan] = np.nan
        return a

    def figure(title: str):
        fig, axs = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
        fig.suptitle(f"{title} - {Path(record.path).name}")
        axs[-1].set_xlabel(f"t - {record.t_s[0]:.2f} s [s]")
        for ax in axs:
            for seg, used in zip(record.segments, record.segment_used):
                if not used:
                    ax.axvspan(seg.start_s - record.t_s[0], seg.end_s - record.t_s[0], color="#f3e6d0", lw=0)
            for a, b in record.gaps:
                ax.axvspan(a - record.t_s[0], b - record.t_s[0], color="0.85", lw=0)
            ax.grid(True, lw=0.3)
        return fig, axs

    def save(fig, name: str) -> Path:
        fig.tight_layout()
        path = out / f"{stem}_{name}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        return path

    paths = []
    fig, axs = figure(f"Attitude ({record.attitude_signal})")
    euler_deg = masked(record.euler_rad) / DEG
    for i, ax in enumerate(axs):
        if est.reference is not None:
            ax.plot(t, masked(est.reference)[:, i] / DEG, "k--", lw=0.8, label="reference")
        ax.plot(t, euler_deg[:, i], lw=1.0, label=AXES[i])
        ax.set_ylabel(f"{AXES[i]} [deg]")
        ax.legend(loc="upper right", fontsize=7)
    paths.append(save(fig, "attitude"))

    fig, axs = figure(f"Body rates ({record.rates_signal})")
    body_rates_deg_s = masked(record.body_rates_rad_s) / DEG
    for i, ax in enumerate(axs):
        if record.input_kind == "rate_setpoint":
            ax.plot(t, masked(record.input)[:, i] / DEG, "k", lw=0.6, alpha=0.7, label="setpoint")
        ax.plot(t, body_rates_deg_s[:, i], lw=1.0, label=("p", "q", "r")[i])
        ax.set_ylabel(f"{('p', 'q', 'r')[i]} [deg/s]")
        ax.legend(loc="upper right", fontsize=7)
    paths.append(save(fig, "rates"))

    fig, axs = figure("Input u fed to the USDE")
    for i, ax in enumerate(axs):
        ax.plot(t, est.u[:, i], lw=0.8, label="u from the log")
        if est.law_u is not None:
            ax.plot(t, est.law_u[:, i], color="tab:orange", lw=0.5, alpha=0.8, label="what-if: the law's u")
        ax.set_ylabel(f"u {AXES[i]} [rad/s^2]")
        ax.legend(loc="upper right", fontsize=7)
    axs[0].set_title(f"{_SHORT_NOTE[record.input_kind]}; signal: {record.input_signal[:70]}", fontsize=8)
    paths.append(save(fig, "input"))

    fig, axs = figure("USDE estimate Delta_hat")
    for i, ax in enumerate(axs):
        a = est.axes[AXES[i]]
        ax.plot(t, est.delta_hat[:, i], "r", lw=0.8, label="Delta_hat")
        if a["delta_hat_rms"] is not None:
            for s in (-1, 1):
                ax.axhline(s * a["delta_hat_rms"], color="k", lw=0.5, ls=":")
        ax.set_ylabel(f"{AXES[i]} [rad/s^2]")
        ax.legend(loc="upper right", fontsize=7)
    axs[0].set_title(f"k = {est.settings.k_s:g} s; dotted: +-RMS; {_SHORT_NOTE[record.input_kind]}", fontsize=8)
    paths.append(save(fig, "delta_hat"))

    if est.reference is not None:
        fig, axs = figure("Logged error in the configured funnel")
        error_deg = wrap_pi(masked(record.euler_rad) - est.reference) / DEG
        for i, ax in enumerate(axs):
            theta_b_deg = est.theta_b[:, i] / DEG
            ax.fill_between(t, -theta_b_deg, theta_b_deg, color="0.9", label="funnel")
            ax.plot(t, error_deg[:, i], lw=0.8, label="e")
            ax.set_ylabel(f"e {AXES[i]} [deg]")
            ax.legend(loc="upper right", fontsize=7)
        axs[0].set_title(f"reference: {est.reference_signal}", fontsize=8)
        paths.append(save(fig, "funnel"))
    return paths
