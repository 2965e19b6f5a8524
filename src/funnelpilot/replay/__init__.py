"""``funnelpilot replay``: telemetry logs (tlog, ULog, DataFlash) through the USDE, to show the disturbances met.

- ``record``: the raw streams a reader returns and their resampling onto one uniform grid (``LogRecord``), pure;
- ``readers``: one reader per format (pymavlink, pyulog), the shell that touches files;
- ``estimate``: the USDE (and optionally the whole law) over a ``LogRecord``, and the summary figures, pure;
- ``output``: CSV, JSON summary, table and figures;
- ``cli``: ``add_command(subparsers)`` registers the ``replay`` subcommand.

See docs/replay.md.
"""
