"""Start and stop the mock as a subprocess, as the demo, the tests and the benchmarks do (no plant code here).

Two ways to start it: ``start`` runs ``python -m sitl_mock`` (a new interpreter: 130-250 ms here before it
listens, numpy and pymavlink imported again), and ``start_forked`` forks this process and runs the same
``sitl_mock.__main__.main`` in the child (15-25 ms: what this process imported is already there). Only the
demo forks, on Linux; see docs/mock.md.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable

#: Whether ``start_forked`` may be used: Linux only (macOS frameworks are not fork-safe; Windows has no fork).
FORK_START = sys.platform.startswith("linux")


def can_fork() -> bool:
    """``FORK_START``, and this process runs one thread (a fork copies only the calling thread: a lock another
    thread held at that moment would stay locked in the child)."""
    return FORK_START and threading.active_count() == 1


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
    _await_start(proc, proc.stdout.readline if proc.stdout else str)
    return proc


def _check_started(proc: subprocess.Popen | ForkedMock, line: str) -> None:
    """RuntimeError (with what the mock said) unless ``line``, its first, says it is listening."""
    if "listening on" not in line:
        proc.kill()
        _, err = proc.communicate()
        raise RuntimeError(f"the mock autopilot did not start: {(line + (err or '')).strip()}")


class ForkedMock:
    """The mock running in a forked child of this process: the parts of ``subprocess.Popen`` that ``stop`` uses
    (``pid``, ``returncode``, ``poll``, ``send_signal``, ``kill``, ``wait``, ``communicate``) and ``readline``, on
    the child's pid and two unbuffered pipes (its fds 1 and 2), so that nothing read is left in a buffer."""

    def __init__(self, argv: list[str]) -> None:
        self.args = ["sitl_mock", *argv]
        out_r, out_w = os.pipe()
        err_r, err_w = os.pipe()
        for stream in (sys.stdout, sys.stderr):  # what is buffered here must not be written twice
            if stream is not None:
                stream.flush()
        # Ctrl-C and SIGTERM held over the fork: one arriving in the fork's own hooks (logging's) would be lost
        # there, and one before this object exists would leave the child without a parent that stops it
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            pid = os.fork()
        except OSError:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
            for fd in (out_r, out_w, err_r, err_w):
                os.close(fd)
            raise
        if pid == 0:  # the child: never returns
            _run_child(argv, out_w, err_w, mask)
        os.close(out_w)
        os.close(err_w)
        self.pid = pid
        self.returncode: int | None = None
        self._pidfd = _pidfd_open(pid)  #: readable once the child has exited (None: wait by polling)
        self._pipes = (out_r, err_r)
        self._fds = [out_r, err_r]  # the pipes not yet at their end
        self._read: dict[int, list[bytes]] = {out_r: [], err_r: []}
        try:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)  # a signal held meanwhile is raised here
        except BaseException:
            self.kill()
            self.wait()
            raise

    def readline(self) -> str:
        """The child's next stdout line, read a byte at a time ("" at its end)."""
        out = bytearray()
        while not out.endswith(b"\n"):
            byte = os.read(self._pipes[0], 1)
            if not byte:
                break
            out += byte
        return out.decode(errors="replace")

    def poll(self) -> int | None:
        if self.returncode is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self._reaped(status)
        return self.returncode

    def _reaped(self, status: int) -> None:
        self.returncode = os.waitstatus_to_exitcode(status)
        if self._pidfd is not None:
            os.close(self._pidfd)
            self._pidfd = None

    def wait(self, timeout: float | None = None) -> int:
        """The exit status, once the child has exited; ``subprocess.TimeoutExpired`` after ``timeout`` [s]. Woken
        by the child's pidfd at its exit where Linux has one (a 1 ms poll otherwise)."""
        if timeout is None and self.returncode is None:
            self._reaped(os.waitpid(self.pid, 0)[1])
        end = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            left = end - time.monotonic()
            if left <= 0:
                raise subprocess.TimeoutExpired(self.args, timeout)
            if self._pidfd is not None:
                select.select([self._pidfd], (), (), left)
            else:
                time.sleep(min(0.001, left))
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def communicate(self, timeout: float | None = None) -> tuple[str, str]:
        """Read both pipes to their end, then reap the child: (stdout, stderr) as text;
        ``subprocess.TimeoutExpired`` after ``timeout`` [s] (what was read so far is kept for the next call)."""
        end = None if timeout is None else time.monotonic() + timeout
        while self._fds:
            left = None if end is None else end - time.monotonic()
            if left is not None and left <= 0:
                raise subprocess.TimeoutExpired(self.args, timeout)
            for fd in select.select(self._fds, (), (), left)[0]:
                chunk = os.read(fd, 65536)
                if chunk:
                    self._read[fd].append(chunk)
                else:
                    os.close(fd)
                    self._fds.remove(fd)
        self.wait(None if end is None else max(end - time.monotonic(), 0.0))
        out, err = (b"".join(self._read[fd]).decode(errors="replace") for fd in self._pipes)
        return out, err


def _pidfd_open(pid: int) -> int | None:
    """A pidfd of ``pid`` (Linux 5.3 and later), or None."""
    try:
        return os.pidfd_open(pid)
    except (AttributeError, OSError):
        return None


def _run_child(argv: list[str], out_w: int, err_w: int, mask: set) -> None:
    """In the forked child: stdout and stderr to the pipes (fds 1 and 2, and new ``sys.stdout``/``sys.stderr`` on
    them: the parent's may be a capture that writes nowhere near fd 1), every other inherited fd closed (the
    client's socket among them), the default signal handlers back and then the parent's signal ``mask``, then the
    mock's ``main``; ``os._exit`` with its status, so nothing of the parent (atexit, finalizers, buffered files)
    runs here."""
    code = 1
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_DFL)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        os.dup2(out_w, 1)
        os.dup2(err_w, 2)
        os.closerange(3, os.sysconf("SC_OPEN_MAX"))
        sys.stdout = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115 - lives until os._exit
        sys.stderr = open(2, "w", buffering=1, closefd=False)  # noqa: SIM115
        from sitl_mock.__main__ import main

        code = main(argv)
    except SystemExit as exc:  # argparse's refusals
        code = exc.code if isinstance(exc.code, int) else 2
    except BaseException:
        traceback.print_exc()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
            os.close(1)  # the parent reads to the end now, not after the kernel has freed this process's memory
            os.close(2)
        finally:
            os._exit(code)


def start_forked(flavor: str, target_port: int, *extra: str, lockstep: bool = True) -> ForkedMock:
    """As ``start``, in a forked child of this process (where ``can_fork()``); RuntimeError if it fails."""
    proc = ForkedMock(mock_argv(flavor, target_port, *extra, lockstep=lockstep)[3:])
    _await_start(proc, proc.readline)
    return proc


def _await_start(proc: subprocess.Popen | ForkedMock, readline: Callable[[], str]) -> None:
    """``_check_started`` on the mock's first line; a Ctrl-C or SIGTERM while waiting for it stops the mock first."""
    try:
        line = readline()
    except BaseException:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        raise
    _check_started(proc, line)


def stop(proc: subprocess.Popen | ForkedMock, timeout_s: float = 10.0) -> str:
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
