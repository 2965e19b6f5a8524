"""Start and stop the mock as a subprocess, as the demo, the tests and the benchmarks do (no plant code here)."""

from __future__ import annotations

import signal
import subprocess
import sys


def mock_argv(flavor: str, target_port: int, *extra: str, lockstep: bool = True) -> list[str]:
    """``python -m sitl_mock`` bound to a free loopback port and sending to ``target_port``."""
    clock = ["--lockstep"] if lockstep else []
    return [
        sys.executable,
        "-m",
        "sitl_mock",
        "--flavor",
        flavor,
        *clock,
        "--bind",
        "127.0.0.1:0",
        "--target",
        f"127.0.0.1:{target_port}",
        *extra,
    ]


def start(
    flavor: str, target_port: int, *extra: str, lockstep: bool = True, stderr=subprocess.PIPE, cwd=None
) -> subprocess.Popen:
    """Start the mock and wait for its first line (``sitl_mock: FLAVOR listening on ...``); RuntimeError if not."""
    proc = subprocess.Popen(
        mock_argv(flavor, target_port, *extra, lockstep=lockstep),
        stdout=subprocess.PIPE,
        stderr=stderr,
        text=True,
        cwd=cwd,
    )
    line = proc.stdout.readline() if proc.stdout else ""
    if "listening on" not in line:
        proc.kill()
        err = proc.stderr.read() if proc.stderr else ""
        raise RuntimeError(f"the mock autopilot did not start: {(line + err).strip()}")
    return proc


def stop(proc: subprocess.Popen, timeout_s: float = 10.0) -> str:
    """SIGTERM (then kill after ``timeout_s``); returns the mock's last stdout line, its summary."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        out, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    out = (out or "").strip()
    return out.splitlines()[-1] if out else ""
