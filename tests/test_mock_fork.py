"""The demo's forked mock (``sitl_mock.process.start_forked``): it flies as ``python -m sitl_mock`` does, keeps
none of the parent's sockets, reports through its own pipes even when the parent's stdout is captured, stops on
SIGTERM whatever handler the parent installed, refuses bad arguments with the mock's own message, and gives way to
a new interpreter while other threads run."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import threading

import pytest

from funnelpilot.flycli import OffboardClient, ReferenceSignal, _start_mock, build_law, load_config
from sitl_mock import process as mock_process

pytestmark = pytest.mark.skipif(not mock_process.FORK_START, reason="the forked start is Linux-only")


def _socket_inodes(pid: int) -> set[str]:
    fd_dir = f"/proc/{pid}/fd"
    out = set()
    for name in os.listdir(fd_dir):
        try:
            target = os.readlink(os.path.join(fd_dir, name))
        except OSError:
            continue
        if target.startswith("socket:"):
            out.add(target)
    return out


def test_forked_mock_flies_and_stops(capsys):
    cfg = load_config(None)
    client = OffboardClient("udpin:127.0.0.1:0", cfg).open()
    previous = signal.signal(signal.SIGTERM, lambda *_: None)  # the parent's handler must not reach the child
    try:
        mock = mock_process.start_forked("px4", client.local_address()[1])
        try:
            assert mock.poll() is None
            mine = _socket_inodes(os.getpid())
            theirs = _socket_inodes(mock.pid)
            assert theirs and not (theirs & mine)  # its own socket, none of ours (the client's among them)
            law, reference = build_law(cfg), ReferenceSignal(cfg["scenario"]["reference_deg"])
            result = client.fly(law, reference, 1.0, arm=True)
        finally:
            line = mock_process.stop(mock)
    finally:
        signal.signal(signal.SIGTERM, previous)
        client.close()
    assert result.engaged and result.stop_reason == "duration"
    assert result.t.size >= 240  # 1 s at 250 Hz
    assert line.startswith("sitl_mock: px4 stopped (SIGTERM)") and "errors=0" in line
    assert mock.returncode == 0
    assert "sitl_mock" not in capsys.readouterr().out  # the child wrote to its pipe, not into our capture


def test_forked_mock_refuses_bad_arguments():
    with pytest.raises(RuntimeError, match=r"--param expects NAME=VALUE, got 'NOPE'"):
        mock_process.start_forked("px4", 9, "--param", "NOPE")


def test_forked_mock_reports_an_unknown_option():
    with pytest.raises(RuntimeError, match=r"unrecognized arguments: --no-such-option"):
        mock_process.start_forked("px4", 9, "--no-such-option")


def test_stop_kills_a_forked_mock_that_ignores_sigterm():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
        sink.bind(("127.0.0.1", 0))
        mock = mock_process.start_forked("px4", sink.getsockname()[1], lockstep=False)
        os.kill(mock.pid, signal.SIGSTOP)  # a stopped child answers no signal but SIGKILL
        try:
            mock_process.stop(mock, timeout_s=0.5)
        finally:
            if mock.poll() is None:
                os.kill(mock.pid, signal.SIGKILL)
                mock.wait(5)
    assert mock.returncode == -signal.SIGKILL


def test_waiting_for_a_forked_mock_times_out_while_it_runs_and_returns_at_its_exit():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
        sink.bind(("127.0.0.1", 0))
        mock = mock_process.start_forked("px4", sink.getsockname()[1], lockstep=False)
        try:
            with pytest.raises(subprocess.TimeoutExpired):
                mock.wait(0.05)
            assert mock.poll() is None
        finally:
            line = mock_process.stop(mock)
    assert mock.returncode == 0 and "stopped (SIGTERM)" in line
    assert mock.wait(0.01) == 0  # reaped once, asked again


def test_demo_start_takes_a_new_interpreter_while_threads_run(tmp_path):
    cfg = load_config(None)
    could_fork = mock_process.can_fork()  # False where the test runner has threads of its own (pytest-xdist on 3.10)
    release = threading.Event()
    worker = threading.Thread(target=release.wait, daemon=True)
    worker.start()
    try:
        assert not mock_process.can_fork()  # a fork would copy only this thread; a lock the other held stays held
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
            sink.bind(("127.0.0.1", 0))
            mock = _start_mock("px4", sink.getsockname()[1], cfg, tmp_path, "fork")
            try:
                assert isinstance(mock, subprocess.Popen)
            finally:
                line = mock_process.stop(mock)
    finally:
        release.set()
        worker.join(5)
    assert line.startswith("sitl_mock: px4 stopped (SIGTERM)")
    assert mock_process.can_fork() == could_fork  # the thread gone, as it was before
