"""What the commands print with ``--json``: strict JSON, with NaN and inf as null (JSON has neither, and
Python's ``json`` would write the non-standard ``NaN``, which most parsers refuse)."""

from __future__ import annotations

import json
import math
from typing import Any


def strict(x: Any) -> Any:
    """``x`` with every non-finite float replaced by None, recursively through dicts, lists and tuples."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: strict(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [strict(v) for v in x]
    return x


def dumps(obj: Any) -> str:
    """One line of strict JSON of ``obj`` (``strict``); ValueError if a non-finite value is left in another type."""
    return json.dumps(strict(obj), allow_nan=False)
