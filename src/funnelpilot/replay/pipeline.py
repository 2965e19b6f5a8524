"""One log through the replay: read, estimate, learn, write its CSV (and figures); the same in the CLI's process,
in a pool's worker process and on a Dask worker (fleet.py). ``ReplayOptions`` carries what a worker needs and
pickles (the validated config as a dict)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from funnelpilot.replay.estimate import DEFAULT_TARGET_ERROR, Settings, estimate
from funnelpilot.replay.logio import Progress
from funnelpilot.replay.output import stem_of, summary_entry, write_csv, write_figures
from funnelpilot.replay.readers import read_log
from funnelpilot.replay.record import ReplayError


@dataclass(frozen=True)
class ReplayOptions:
    """The replay's settings for every log: the validated config ``cfg`` (``funnelpilot.config.load_config``) and
    the CLI's options (docs/replay.md); ``out`` the folder of the CSVs and figures."""

    cfg: dict[str, Any]
    out: str = "replay-out"
    fmt: str = "auto"
    rate_hz: float = 100.0
    input_kind: str = "auto"
    segments: str = "airborne"
    target_error_rad_s2: float = DEFAULT_TARGET_ERROR
    plot: bool = False
    what_if: bool = False
    stems: dict[str, str] = field(default_factory=dict)  #: log path -> file stem of its outputs, where not the name's


def unique_stems(paths: list[str]) -> dict[str, str]:
    """Output stems for logs whose names collide (a fleet's ``log_0.ulg`` in many folders): the path below the
    colliding logs' common folder, its separators as ``__``; {} when every name is unique."""
    groups: dict[str, list[str]] = {}
    for p in paths:
        groups.setdefault(stem_of(p), []).append(p)
    out = {}
    for group in groups.values():
        if len(group) < 2:
            continue
        absolute = [os.path.abspath(p) for p in group]
        root = os.path.commonpath([os.path.dirname(a) for a in absolute])
        for p, a in zip(group, absolute):
            rel, ext = os.path.splitext(os.path.relpath(a, root))
            out[p] = rel.replace(os.sep, "__") + ("_" + ext.lstrip(".") if ext else "")
    return out


def replay_log(path: str, options: ReplayOptions, progress: Progress | None = None) -> dict[str, Any]:
    """Read, estimate and write one log; returns its summary entry (output.py). Raises ReplayError for a bad log,
    OSError when the outputs cannot be written."""
    settings = Settings.from_config(options.cfg, options.target_error_rad_s2)
    record = read_log(path, options.fmt, options.rate_hz, options.input_kind, progress, options.segments)
    law = None
    if options.what_if:
        from funnelpilot.scenario import build_law

        law = build_law(options.cfg)
    est = estimate(record, settings, law)
    if progress is not None:
        progress(1.0)
    entry = summary_entry(record, est)
    out = Path(options.out)
    stem = options.stems.get(path, stem_of(path))
    entry["csv"] = str(write_csv(record, est, out / f"{stem}.csv"))
    if options.plot:
        entry["plots"] = [str(p) for p in write_figures(record, est, out, stem)]
    return entry


def replay_path(path: str, options: ReplayOptions) -> dict[str, Any]:
    """``replay_log`` for a worker: never raises; {"path", "entry"} or {"path", "error"} (one line)."""
    try:
        return {"path": path, "entry": replay_log(path, options)}
    except ReplayError as exc:
        return {"path": path, "error": str(exc)}
    except OSError as exc:
        return {"path": path, "error": f"cannot write the outputs to {options.out}: {exc.strerror or exc}"}
    except Exception as exc:  # a log no reader anticipated: one line, never a traceback
        return {"path": path, "error": f"cannot replay this log ({type(exc).__name__}: {exc})"}
