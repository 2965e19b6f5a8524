"""What every log reader shares: the progress callback type and capturing what the parsers print (the shell)."""

from __future__ import annotations

import contextlib
import io
import os
import sys
import tempfile
from collections.abc import Callable

#: progress(fraction read, 0..1)
Progress = Callable[[float], None]


@contextlib.contextmanager
def captured():
    """Capture what the parsers print about corruption: Python's stdout/stderr and the C-level stderr (fd 2), where
    pymavlink's Cython DataFlash indexer writes one line per bad byte. Yields a StringIO holding the text."""
    buf = io.StringIO()
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no fd 2 to redirect
        saved = None
    with tempfile.TemporaryFile() as tmp:
        if saved is not None:
            os.dup2(tmp.fileno(), 2)
        try:
            with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
                yield buf
        finally:
            if saved is not None:
                os.dup2(saved, 2)
                os.close(saved)
                tmp.seek(0)
                buf.write(tmp.read().decode(errors="replace"))


def said(buf: io.StringIO, who: str) -> list[str]:
    """A note of what a parser printed (its first line and the count), or nothing."""
    lines = [line for line in buf.getvalue().splitlines() if line.strip()]
    return [f"{who} said ({len(lines)} lines): {lines[0][:120]}"] if lines else []
