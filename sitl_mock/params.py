"""Parameters the mock serves over PARAM_REQUEST_READ / PARAM_REQUEST_LIST / PARAM_SET: each declared once, beside
the flavour that reads it (``px4/params.py``, ``ardupilot/params.py``), with the autopilot's own name, default,
range, unit and the source it follows (as ArduPilot's ``@Param``/``@Range`` and PX4's ``params.c`` declare them).

Values are numbers in the parameter's own unit (deg/s, cdeg/s^2, Hz, ...); the flavour's controllers convert
them to SI once, where they read them. Pure: no I/O.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Mapping
from typing import NamedTuple

from sitl_mock.protocol import PARAM_INT32, PARAM_REAL32


class Param(NamedTuple):
    """One declared parameter: ``default`` in ``unit``, accepted range [``low``, ``high``] (PARAM_SET outside it
    is refused, as the autopilots' ground-station range checks do), MAV_PARAM_TYPE ``kind``."""

    name: str
    default: float
    low: float = -math.inf
    high: float = math.inf
    unit: str = ""
    kind: int = PARAM_REAL32
    doc: str = ""


def real(name: str, default: float, low: float, high: float, unit: str = "", doc: str = "") -> Param:
    """A REAL32 parameter."""
    return Param(name, float(default), float(low), float(high), unit, PARAM_REAL32, doc)


def integer(name: str, default: int, low: int, high: int, unit: str = "", doc: str = "") -> Param:
    """An INT32 parameter."""
    return Param(name, float(default), float(low), float(high), unit, PARAM_INT32, doc)


def number(x: float) -> str:
    """``x`` as written on a command line: 1800, 0.5, 2147483647."""
    return str(int(x)) if math.isfinite(x) and x == int(x) else f"{x:g}"


def unknown(flavor: str, name: str, known: Iterable[str]) -> str:
    """The error for a parameter name the flavour does not declare: the closest names, and how many there are."""
    names = list(known)
    close = difflib.get_close_matches(name, names, n=3)
    hint = f"did you mean {' or '.join(close)}? " if close else ""
    return f"unknown {flavor} parameter {name!r} ({hint}the mock knows {len(names)}: docs/mock.md lists them)"


def problem(spec: Param, value: float) -> str | None:
    """What is wrong with ``value`` for ``spec`` (not finite, outside its range, a fraction for an INT32), or None."""
    if not math.isfinite(value):
        return "must be a finite number"
    if not spec.low <= value <= spec.high:
        return f"must be in {number(spec.low)}..{number(spec.high)}"
    if spec.kind == PARAM_INT32 and value != round(value):
        return "must be an integer"
    return None


class ParamTable:
    """The values of a flavour's declared parameters. ``values`` maps name -> (value, MAV_PARAM_TYPE) in
    declaration order (the index PARAM_VALUE reports); ``version`` counts the changes, so a controller that
    converts parameters to SI can redo it only when one changed."""

    def __init__(self, specs: Iterable[Param], overrides: Mapping[str, float], flavor: str) -> None:
        self.specs = {p.name: p for p in specs}
        self.values: dict[str, tuple[float, int]] = {p.name: (p.default, p.kind) for p in self.specs.values()}
        self.rejected = 0  #: PARAM_SET refused (non-finite or out of range)
        self.version = 0
        for name, value in overrides.items():
            spec = self.specs.get(name)
            if spec is None:
                raise ValueError(unknown(flavor, name, self.specs))
            why = problem(spec, float(value))
            if why is not None:
                raise ValueError(f"parameter {name}={number(float(value))}: {why}")
            self.values[name] = (float(value), spec.kind)

    def __getitem__(self, name: str) -> float:
        return self.values[name][0]

    def set(self, name: str, value: float) -> bool:
        """PARAM_SET: False (and counted in ``rejected`` when known) for an unknown name or a refused value; an
        INT32 is rounded."""
        spec = self.specs.get(name)
        if spec is None:
            return False
        if problem(spec, value) not in (None, "must be an integer"):
            self.rejected += 1
            return False
        self.values[name] = (float(round(value)) if spec.kind == PARAM_INT32 else float(value), spec.kind)
        self.version += 1
        return True


def markdown_table(specs: Iterable[Param]) -> str:
    """The declarations as a Markdown table (docs/mock.md holds one per flavour; a test keeps them current)."""
    rows = ["| parameter | default | range | unit | what (source) |", "|---|---|---|---|---|"]
    for p in specs:
        kind = " (INT32)" if p.kind == PARAM_INT32 else ""
        rows.append(
            f"| `{p.name}` | {number(p.default)}{kind} | {number(p.low)}..{number(p.high)} | {p.unit} | {p.doc} |"
        )
    return "\n".join(rows)
