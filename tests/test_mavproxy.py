"""The client flies the mock through MAVProxy used headless as a router, as users run it in the field.

    mock autopilot --UDP--> mavproxy.py --master=udpin:127.0.0.1:M --out=udp:127.0.0.1:C --UDP--> funnelpilot fly

MAVProxy (PyPI package ``MAVProxy``, executable ``mavproxy.py``) runs with no stdin and no tty, as in CI:
``--daemon --non-interactive`` (no shell, no readline), ``--default-modules=`` (only the core link module: no
param/mission/fence/terrain traffic of its own and no GUI), ``--streamrate=-1`` (no REQUEST_DATA_STREAM: with
the default 4 Hz MAVProxy sends REQUEST_DATA_STREAM(ALL, 4 Hz) every 15 s, which on ArduPilot overrides the
client's 250 Hz ATTITUDE interval), ``HOME`` and ``--state-basedir`` in the test's temp dir (no
``~/.mavinit.scr``; its telemetry log goes there). It still sends its own GCS HEARTBEAT (system 255) to
the autopilot every second; the client must not take that for the autopilot.

The mock is ``python -m sitl_mock --flavor px4|ardupilot --lockstep``: the client answers every ATTITUDE, so
lockstep holds through the router and the 3 s flight takes about 2.5 s of wall time. Every process has a timeout
and is killed in ``finally`` (MAVProxy in its own session, killed as a process group).
"""

from __future__ import annotations

import json
import os
import selectors
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from funnelpilot.mavlink import codec

from .conftest import ROOT, cli_argv, free_udp_port, mock_argv

DURATION_S = 3.0
RATE_HZ = 250.0  #: offboard.attitude_rate_hz of the bundled demo scenario


def _mavproxy() -> str | None:
    """``mavproxy.py`` next to this interpreter (the venv's bin), else on PATH."""
    local = Path(sys.executable).parent / "mavproxy.py"
    if local.is_file() and os.access(local, os.X_OK):
        return str(local)
    return shutil.which("mavproxy.py")


def _first_line(proc: subprocess.Popen, timeout_s: float) -> str:
    """The first stdout line of ``proc``, or "" after ``timeout_s``."""
    with selectors.DefaultSelector() as sel:
        sel.register(proc.stdout, selectors.EVENT_READ)
        if not sel.select(timeout_s):
            return ""
    return proc.stdout.readline()


def _stop_group(proc: subprocess.Popen) -> None:
    """SIGTERM the process group (MAVProxy shuts down cleanly and closes its log), SIGKILL it after 5 s."""
    if proc.poll() is not None:
        return
    for sig, wait_s in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=wait_s)
            return
        except subprocess.TimeoutExpired:
            continue


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


def _read(path: Path) -> str:
    return path.read_text(errors="replace") if path.exists() else ""


def _heartbeats(tlog: Path) -> list:
    conn = mavutil.mavlink_connection(str(tlog))
    try:
        out = []
        while (msg := conn.recv_match(type="HEARTBEAT")) is not None:
            out.append(msg)
        return out
    finally:
        conn.close()


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_fly_the_mock_through_mavproxy(flavor, tmp_path):
    exe = _mavproxy()
    if exe is None:
        pytest.skip("mavproxy.py is not installed (pip install MAVProxy; the test extra should bring it)")
    master_port, client_port = free_udp_port(), free_udp_port()
    home = tmp_path / "mavproxy"
    home.mkdir()
    mp_out = home / "stdout.txt"
    mp_tlog = home / "mavproxy.tlog"
    mock_err = tmp_path / "mock.stderr"
    flight_tlog = tmp_path / "flight.tlog"
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    env.update(HOME=str(home), PYTHONUNBUFFERED="1")
    mavproxy_cmd = [
        exe,
        f"--master=udpin:127.0.0.1:{master_port}",
        f"--out=udp:127.0.0.1:{client_port}",
        "--daemon",
        "--non-interactive",
        "--default-modules=",
        "--streamrate=-1",
        f"--state-basedir={home}",
        f"--logfile={mp_tlog.name}",
    ]
    t0 = time.monotonic()
    mavproxy = mock = None
    try:
        with open(mp_out, "w") as out:
            mavproxy = subprocess.Popen(
                mavproxy_cmd,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                cwd=home,
                env=env,
                start_new_session=True,
            )
        with open(mock_err, "w") as err:
            mock = subprocess.Popen(
                mock_argv(flavor, master_port),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=err,
                text=True,
                cwd=ROOT,
            )
        line = _first_line(mock, 10.0)
        assert "listening on" in line, f"mock did not start: {line!r} {_read(mock_err)}"
        fly = subprocess.run(
            cli_argv(
                "fly",
                "--url",
                f"udpin:127.0.0.1:{client_port}",
                "--duration",
                str(DURATION_S),
                "--arm",
                "--json",
                "--heartbeat-timeout",
                "10",
                "--log",
                str(flight_tlog),
            ),
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            timeout=25,
            cwd=ROOT,
        )
        assert mavproxy.poll() is None, f"MAVProxy exited ({mavproxy.returncode}):\n{_read(mp_out)}"
    finally:
        if mock is not None:
            _stop(mock)
        if mavproxy is not None:
            _stop_group(mavproxy)
    context = f"\nclient stderr:\n{fly.stderr}\nMAVProxy:\n{_read(mp_out)}\nmock:\n{_read(mock_err)}"
    assert fly.returncode == 0, context
    flight = json.loads(fly.stdout)["flight"]
    assert flight["autopilot"] == flavor, context
    assert flight["engaged"] is True and flight["stop_reason"] == "duration", context
    assert flight["funnel_held"] is True, context
    assert flight["steps"] >= 0.9 * DURATION_S * RATE_HZ, context
    link = flight["link"]
    assert link["attitude_in"] >= 0.9 * DURATION_S * RATE_HZ, context
    assert abs(link["commands_out"] - link["attitude_in"]) <= 0.03 * link["attitude_in"], context
    assert link["rejected"] == 0 and link["out_of_order"] == 0, context
    assert "Detected vehicle 1:1" in _read(mp_out), context

    # MAVProxy's own GCS heartbeat (system 255) is no autopilot to the client; the client took system 1, comp 1
    gcs = [hb for hb in _heartbeats(mp_tlog) if hb.get_srcSystem() == 255]
    assert gcs, "no MAVProxy HEARTBEAT in its telemetry log" + context
    assert all(codec.autopilot_flavor(hb) is None for hb in gcs)
    heard = {(hb.get_srcSystem(), hb.get_srcComponent(), codec.autopilot_flavor(hb)) for hb in _heartbeats(flight_tlog)}
    assert (1, 1, flavor) in heard
    assert {kind for sysid, _, kind in heard if sysid != 1} <= {None}
    assert time.monotonic() - t0 < 40.0
