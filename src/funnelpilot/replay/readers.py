"""The log formats: ``detect_format`` by magic bytes (or extension) and ``read_log``, which reads a log with its
format's reader (tlog.py, ulog.py, dataflash.py, each returning a ``RawLog``) and resamples it (record.py).

docs/replay.md has the table of the signals each reader uses, and what it falls back to.
"""

from __future__ import annotations

from pathlib import Path

from funnelpilot.replay.dataflash import DATAFLASH_FIELDS, read_dataflash
from funnelpilot.replay.logio import Progress
from funnelpilot.replay.record import LogRecord, ReplayError, resample
from funnelpilot.replay.tlog import read_tlog
from funnelpilot.replay.ulog import ULOG_TOPICS, read_ulog

__all__ = [
    "DATAFLASH_FIELDS",
    "FORMATS",
    "ULOG_TOPICS",
    "detect_format",
    "read_dataflash",
    "read_log",
    "read_tlog",
    "read_ulog",
]

FORMATS = ("tlog", "ulog", "dataflash")
ULOG_MAGIC = b"ULog\x01\x12\x35"
DATAFLASH_MAGIC = b"\xa3\x95"
MAVLINK_MAGICS = (0xFE, 0xFD)
EXTENSIONS = {".tlog": "tlog", ".ulg": "ulog", ".bin": "dataflash"}


def detect_format(path: str | Path) -> str:
    """The format of ``path`` from its first bytes (ULog, DataFlash, tlog); by extension when no magic matches.

    Raises ReplayError for a file that cannot be read or whose format is unknown.
    """
    p = Path(path)
    head = _head(p)
    if head.startswith(ULOG_MAGIC):
        return "ulog"
    if head.startswith(DATAFLASH_MAGIC):
        return "dataflash"
    if len(head) > 8 and head[8] in MAVLINK_MAGICS:
        return "tlog"
    if not head:
        raise ReplayError(f"{path}: empty file")
    by_ext = EXTENSIONS.get(p.suffix.lower())
    if by_ext is not None:
        return by_ext
    raise ReplayError(
        f"{path}: unknown log format (first bytes {head[:8].hex(' ')}; expected a ULog, a DataFlash .bin or a "
        "MAVLink .tlog; use --format to force one)"
    )


def _head(path: Path, n: int = 16) -> bytes:
    """The first ``n`` bytes of ``path``; ReplayError if it cannot be read."""
    try:
        with open(path, "rb") as f:
            return f.read(n)
    except FileNotFoundError:
        raise ReplayError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ReplayError(f"{path}: is a directory, not a log") from None
    except OSError as exc:
        raise ReplayError(f"{path}: cannot read ({exc.strerror or exc})") from None


def read_log(
    path: str | Path,
    fmt: str = "auto",
    rate_hz: float = 100.0,
    input_kind: str = "auto",
    progress: Progress | None = None,
    segments: str = "airborne",
) -> LogRecord:
    """Read ``path`` (format ``fmt`` or detected) and resample it onto a ``rate_hz`` grid, with the flight
    ``segments`` ("airborne" or "all", record.py). Raises ReplayError."""
    if fmt == "auto":
        fmt = detect_format(path)
    elif not _head(Path(path)):
        raise ReplayError(f"{path}: empty file")
    if fmt not in FORMATS:
        raise ReplayError(f"{path}: unknown format {fmt!r} (known: auto, {', '.join(FORMATS)})")
    reader = {"tlog": read_tlog, "ulog": read_ulog, "dataflash": read_dataflash}[fmt]
    return resample(reader(str(path), progress), rate_hz, input_kind, segments)
