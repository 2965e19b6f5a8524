"""The imperative shell: one UDP socket, the wall clock, the lockstep and the CSV log around a ``MockVehicle``.

Telemetry goes to the configured target and to the address that last sent us a datagram (so ``udpout:`` clients
work); replies (COMMAND_ACK, PARAM_VALUE, ...) go to the sender. Clocks:

- wall clock (``--realtime``, and ``--lockstep`` before the client engages): physics steps follow the wall clock
  times ``speed``;
- lockstep: once setpoints flow (one arrived within ``lockstep_timeout_s`` of wall time) and an attitude stream is on,
  the mock sends an ATTITUDE (or, if ATTITUDE is off, ATTITUDE_QUATERNION) and then waits until a SET_ATTITUDE_TARGET
  answers it before it steps on; if none comes within ``lockstep_timeout_s`` it falls back to the wall clock until the
  next setpoint. A setpoint from a client that echoes the time_boot_ms it answers (as funnelpilot does) answers only
  if it echoes the latest attitude message: an answer to an earlier one is flown, as any setpoint, but the step waits
  on (else a burst of steps, e.g. on the wall clock before the lockstep took over, would leave its answers in flight
  and every later step would fly a setpoint that many steps old: measured, 9 steps for a whole flight). A client is
  taken to echo while its last ``ECHO_RUN`` setpoints each carried the time_boot_ms of one of the latest
  ``LATE_ECHO_WINDOW`` attitude messages; the others (MAVSDK's time_boot_ms is its own clock, others send 0) answer
  with every setpoint.
  A step's ATTITUDE reports its physics and the autopilot's filtered gyro, so it goes out before the
  controllers run on the setpoint that answered (``MockVehicle.advance``, then ``finish_step``; the other way round on
  a step that also sends ATTITUDE_TARGET, which reports them). So while the client computes, the mock does the work
  that does not need its answer (those controllers, then, as it starts to wait, the next physics step, which flies the
  motor commands they hold, its disturbance, and the gyro's filters and the ATTITUDE frame of the state it reaches),
  then polls the socket for up to ``LOCKSTEP_SPIN_S`` before sleeping in ``select`` (a sleeping process takes tens of
  microseconds to wake; the client answers in about a hundred), as long as the client's last answer came within that
  time (a slow client, or a busy machine, is waited for asleep). The CSV rows of the steps flown wait in memory: for a
  client answering within the poll they are written ``LOCKSTEP_LOG_ROWS`` at a time (their truth on arrays, then their
  formatting), in one pause; a slower client's wait writes them a few at a time. Written a row per step between steps,
  they cost each step 8-16 us more (the row's truth and formatting evict the step's own code from the caches:
  measured, docs/performance.md).
  In lockstep a new peer (the first datagram from an address) is greeted with a HEARTBEAT at once, as the boot
  HEARTBEAT greets the target, rather than at the next 1 Hz one.

With ``latency_log`` the loop latency of the client is recorded: from just before each ATTITUDE is sent to the
kernel's receive time (SO_TIMESTAMPNS) of the SET_ATTITUDE_TARGET carrying its time_boot_ms, one CSV row each
(``time_boot_ms,latency_us,mock_us``; ``mock_us``: from the previous answer's arrival to this ATTITUDE's send, the
mock's own share of a lockstep step, -1 if there was no previous answer).
"""

from __future__ import annotations

import contextlib
import csv
import errno
import os
import select
import socket
import struct
import sys
import time
from collections import deque
from dataclasses import dataclass
from typing import IO, Any

from pymavlink.dialects.v20 import common as mavlink  # the constants; wire.Codec speaks the flavour's dialect

from funnelpilot.polling import poll
from sitl_mock.faults import LinkFaults
from sitl_mock.protocol import MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_SET_MODE, MSG_ATTITUDE, STREAMABLE, param_int
from sitl_mock.px4.modes import px4_mode_of, px4_requested_mode
from sitl_mock.vehicle import MockVehicle, StepRecord
from sitl_mock.wire import (
    MAV_CMD_GET_MESSAGE_INTERVAL,
    MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    MAV_CMD_REQUEST_MESSAGE,
    MSG_AUTOPILOT_VERSION,
    Codec,
    Setpoint,
    command_params,
    param_from_wire,
    param_name,
    setpoint_fields,
)

Address = tuple[str, int]

#: Most physics steps taken between two looks at the socket.
MAX_BATCH = 64
#: Longest sleep between two looks at the socket and the stop flag [s].
MAX_WAIT_S = 0.05
#: When the wall clock runs this far [s of wall time] ahead of the sim, the sim gives up catching up.
MAX_LAG_S = 0.25
#: Most CSV rows left to write while a slow client computes before they are written whatever comes in.
MAX_PENDING = 256
#: Rows whose true d and Delta are computed at once, on (3, K) arrays, while a slow client computes: 32 rows cost
#: about as much as 7 one by one (113 us against 15 each).
TRUTH_CHUNK = 32
#: In lockstep with a client that answers within the poll, the CSV rows are written this many at a time (a pause
#: of 5-14 ms every 4 s of sim at 250 Hz; at most this many rows are lost if the mock is killed).
LOCKSTEP_LOG_ROWS = 1024
#: In lockstep, poll the socket this long [s] for the client's answer before sleeping (0 with a single CPU).
_CPUS = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
LOCKSTEP_SPIN_S = 1e-3 if _CPUS > 1 else 0.0
#: Messages that report only what ``MockVehicle.advance`` made (the physics and the filtered gyro): when nothing else
#: is due, the step's controllers (``finish_step``) run after they are sent, while the client computes.
_SENSED = frozenset({mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION})
#: How many of the latest attitude messages' time_boot_ms a late answer is recognised by (``MockServer._answers``).
LATE_ECHO_WINDOW = 256
#: How many setpoints in a row must echo an attitude message's time_boot_ms for the client to be taken to echo.
ECHO_RUN = 3
#: Linux SO_TIMESTAMPNS / SCM_TIMESTAMPNS (not in Python's socket module): kernel receive times in nanoseconds.
SO_TIMESTAMPNS = 35
_TIMESPEC = struct.Struct("@qq")
#: ArduPilot's REQUEST_DATA_STREAM ids and the streamed messages of the mock they cover (ArduCopter/GCS_Mavlink.cpp
#: ``STREAM_*_msgs``: POSITION = GLOBAL_POSITION_INT, LOCAL_POSITION_NED; EXTRA1 = ATTITUDE; EXTRA2 = VFR_HUD;
#: EXTENDED_SYS_STATE and ALTITUDE are in none; ALL: every group, here also ATTITUDE_QUATERNION and
#: ATTITUDE_TARGET, as the mock has always answered it).
_POSITION_GROUP = (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
DATA_STREAMS = {
    mavlink.MAV_DATA_STREAM_ALL: (
        mavlink.MAVLINK_MSG_ID_ATTITUDE,
        mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
        mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET,
        *_POSITION_GROUP,
        mavlink.MAVLINK_MSG_ID_VFR_HUD,
    ),
    mavlink.MAV_DATA_STREAM_POSITION: _POSITION_GROUP,
    mavlink.MAV_DATA_STREAM_EXTRA1: (mavlink.MAVLINK_MSG_ID_ATTITUDE,),
    mavlink.MAV_DATA_STREAM_EXTRA2: (mavlink.MAVLINK_MSG_ID_VFR_HUD,),
}

#: Messages the server acts on (``MockServer._handle``); datagrams of one frame of anything else are dropped undecoded.
HANDLED_MESSAGES = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
        mavlink.MAVLINK_MSG_ID_COMMAND_LONG,
        mavlink.MAVLINK_MSG_ID_COMMAND_INT,
        mavlink.MAVLINK_MSG_ID_SET_MODE,
        mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
        mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST,
        mavlink.MAVLINK_MSG_ID_PARAM_SET,
        mavlink.MAVLINK_MSG_ID_REQUEST_DATA_STREAM,
        mavlink.MAVLINK_MSG_ID_TIMESYNC,
    }
)

LOG_COLUMNS = (
    "t_s",
    "roll_rad",
    "pitch_rad",
    "yaw_rad",
    "p_rad_s",
    "q_rad_s",
    "r_rad_s",
    "p_sp_rad_s",
    "q_sp_rad_s",
    "r_sp_rad_s",
    "tau_x_nm",
    "tau_y_nm",
    "tau_z_nm",
    "d_x_nm",
    "d_y_nm",
    "d_z_nm",
    "delta_roll_rad_s2",
    "delta_pitch_rad_s2",
    "delta_yaw_rad_s2",
    "armed",
    "custom_mode",
)


def parse_address(text: str) -> Address:
    """ "HOST:PORT" -> (host, port); raises ValueError."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) < 65536:
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


def resolve_host(host: str) -> str:
    """The dotted quad of an IPv4 ``host``: a numeric address in its canonical form, a name resolved by the
    system (``socket.gethostbyname``; its first call costs 4-9 ms here, the IDNA codec's import among them, which a
    numeric address does not need). OSError if it cannot be resolved."""
    try:
        return socket.inet_ntoa(socket.inet_pton(socket.AF_INET, host))
    except OSError:
        return socket.gethostbyname(host)


def format_address(address: Address) -> str:
    return f"{address[0]}:{address[1]}"


#: What a failed ``bind`` means, by errno (others: the system's own words).
_BIND_ERRORS = {
    errno.EADDRINUSE: "address already in use",
    errno.EADDRNOTAVAIL: "not an address of this machine",
    errno.EACCES: "permission denied",
}


def bind_socket(sock: socket.socket, address: Address) -> None:
    """``sock.bind(address)`` with its host resolved first; ValueError naming ``--bind`` and the address."""
    where = f"--bind {format_address(address)}"
    try:
        host = resolve_host(address[0])
    except OSError:
        raise ValueError(f"{where}: cannot resolve host {address[0]!r}") from None
    try:
        sock.bind((host, address[1]))
    except OSError as exc:
        reason = _BIND_ERRORS.get(exc.errno or 0) or (exc.strerror or str(exc)).lower()
        raise ValueError(f"{where}: {reason}") from None


def open_output(option: str, path: str) -> IO[str]:
    """``path`` opened for writing (created or truncated) at start-up; ValueError naming ``option`` and the path."""
    try:
        return open(path, "w", newline="")  # noqa: SIM115 - the caller closes it
    except OSError as exc:
        raise ValueError(f"{option} {path}: cannot create the file ({exc.strerror or exc})") from None


@dataclass
class ServerOptions:
    """The shell's settings: addresses, clock, stop condition, log."""

    bind: Address
    target: Address | None
    lockstep: bool = False
    speed: float = 1.0  #: sim seconds per wall second on the wall clock
    duration_s: float | None = None  #: stop after this much sim time [s]
    log_path: str | None = None
    sysid: int = 1
    lockstep_timeout_s: float = 0.2  #: wall time to wait for the client's setpoint [s]
    latency_log: str | None = None  #: CSV of the client's loop latency, ATTITUDE sent -> its setpoint received
    signing_key: bytes | None = None  #: MAVLink 2 signing secret (32 bytes): sign what is sent, reject unsigned input
    accept_any_peer: bool | None = None  #: None: the config's mock.accept_any_peer


#: MAVLink 2 signing secret length [bytes].
SIGNING_KEY_BYTES = 32
#: MAVLink 2 signing epoch (2015-01-01 00:00 UTC) [s since the Unix epoch]; signing timestamps count 10 us from it.
SIGNING_EPOCH_S = 1420070400
#: Largest MAVLink message id (24 bits; MESSAGE_INTERVAL.message_id is a uint16).
MAX_MESSAGE_ID = 65535
#: Most internal errors shown on stderr (every one is counted in ``errors=``).
MAX_ERRORS_SHOWN = 3


def read_signing_key(path: str) -> bytes:
    """The 32-byte signing secret in the file ``path`` (raw bytes); ValueError naming the file, never the key."""
    try:
        with open(path, "rb") as f:
            key = f.read(SIGNING_KEY_BYTES + 1)
    except OSError as exc:
        raise ValueError(f"--signing-key: cannot read {path!r} ({exc.strerror or exc})") from None
    if len(key) != SIGNING_KEY_BYTES:
        size = f"{len(key)} bytes" if len(key) <= SIGNING_KEY_BYTES else f"more than {SIGNING_KEY_BYTES} bytes"
        raise ValueError(f"--signing-key: {path!r} must hold exactly {SIGNING_KEY_BYTES} bytes, it holds {size}")
    return key


class CsvLog:
    """What was flown, one row per physics step (see ``LOG_COLUMNS``)."""

    #: One row as ``csv.writer`` writes it (numbers need no quoting; its line terminator is CR LF).
    ROW = "{:.6f}," + ",".join(["{:.9g}"] * 18) + ",{:d},{:d}\r\n"

    def __init__(self, path: str) -> None:
        self._file: IO[str] = open_output("--log", path)
        csv.writer(self._file).writerow(LOG_COLUMNS)

    def write(self, rec: StepRecord) -> None:
        nan3 = [float("nan")] * 3
        d = nan3 if rec.disturbance_nm is None else rec.disturbance_nm.tolist()
        delta = nan3 if rec.delta_rad_s2 is None else rec.delta_rad_s2.tolist()
        values = rec.euler_rad.tolist() + rec.body_rates_rad_s.tolist() + rec.rate_sp_rad_s.tolist()
        values += rec.torque_nm.tolist() + d + delta
        self._file.write(self.ROW.format(float(rec.t_s), *values, int(rec.armed), int(rec.custom_mode)))

    def close(self) -> None:
        self._file.close()


class MockServer:
    """The UDP loop around one vehicle. ``run()`` returns the one-line summary; ``request_stop`` ends it."""

    def __init__(self, vehicle: MockVehicle, options: ServerOptions, err: IO[str] | None = None) -> None:
        self.vehicle = vehicle
        self.options = options
        self.err = err if err is not None else sys.stderr
        self.codec = Codec(options.sysid, vehicle.flavor)
        if options.signing_key is not None:
            if len(options.signing_key) != SIGNING_KEY_BYTES:
                raise ValueError(f"the signing key must be {SIGNING_KEY_BYTES} bytes")
            signing = self.codec.mav.signing
            signing.secret_key = bytes(options.signing_key)
            signing.sign_outgoing = True
            signing.allow_unsigned_callback = None  # unsigned frames are rejected
            signing.timestamp = int((time.time() - SIGNING_EPOCH_S) * 100_000)
        self.faults = LinkFaults(vehicle.settings.faults)
        self._delays = vehicle.settings.faults.delays
        fault_settings = vehicle.settings.faults
        #: an outage or a reboot is configured (otherwise ``_silent`` is always False)
        self._may_fall_silent = fault_settings.outage_start_s is not None or fault_settings.reboot_at_s is not None
        any_peer = options.accept_any_peer
        self.accept_any_peer = vehicle.settings.accept_any_peer if any_peer is None else bool(any_peer)
        self.owner: tuple[int, int] | None = None  #: (sysid, compid) of the client obeyed
        self.foreign = 0  #: setpoints, arming and mode commands from another sender, ignored
        self.rejected = 0  #: datagrams with no valid frame (bad bytes, CRC, signature) + malformed values
        self.bad_signature = 0  #: frames refused for their signature (unsigned, wrong key, replayed)
        self.errors = 0  #: datagrams whose handling raised (a bug; the mock goes on)
        self.lost_out = self.lost_in = 0  #: telemetry and setpoints lost to loss_ratio
        self._reboot_t: float | None = None  #: sim time of the reboot [s]
        self.target: Address | None = None  #: the target with its host resolved (compared with senders)
        if options.target is not None:
            try:
                self.target = (resolve_host(options.target[0]), options.target[1])
            except OSError:
                where = f"--target {format_address(options.target)}"
                raise ValueError(f"{where}: cannot resolve host {options.target[0]!r}") from None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._log: CsvLog | None = None
        self._latency_file: IO[str] | None = None  #: the latency CSV, created at start-up, its rows written at the end
        try:
            bind_socket(self.sock, options.bind)
            # the outputs after the bind (a port in use leaves no file truncated) and before the run (nothing lost)
            self._log = CsvLog(options.log_path) if options.log_path else None
            if options.latency_log:
                self._latency_file = open_output("--latency-log", options.latency_log)
                self._latency_file.write("time_boot_ms,latency_us,mock_us\n")
        except BaseException:
            self.sock.close()
            if self._log is not None:
                self._log.close()
            raise
        self.sock.setblocking(False)
        self.address: Address = self.sock.getsockname()[:2]
        self.peer: Address | None = None  #: who last sent us a datagram
        self.stop_reason: str | None = None
        self.setpoints = 0  #: SET_ATTITUDE_TARGET messages for us (lost ones included)
        self.late_answers = 0  #: setpoints echoing an earlier attitude message's time_boot_ms (``_answers``)
        #: time_boot_ms of the attitude messages sent, the latest last (``LATE_ECHO_WINDOW`` of them), and as a set
        self._sent_ms: deque[int] = deque()
        self._sent_set: set[int] = set()
        self._echo_run = 0  #: the client's setpoints in a row that echoed a sent time_boot_ms
        self.lockstep_timeouts = 0
        self._last_setpoint_wall: float | None = None
        self._awaiting = False
        self._await_since = 0.0
        self._spin_s = LOCKSTEP_SPIN_S  #: how long the next lockstep wait polls before it sleeps [s]
        self._await_count = 0
        self._wall0 = self._sim0 = 0.0
        self._events_shown = 0
        self._pending: list[StepRecord] = []  #: steps flown whose CSV row is written while the client computes
        self._truthful: deque[StepRecord] = deque()  #: of those, the ones with their true d and Delta
        self._prepared = False  #: the next step's client-independent work is done
        self._attitude_ahead: tuple | None = None  #: the next step's ATTITUDE packed ahead (``attitude_frame_ahead``)
        self._wake_r, self._wake_w = socket.socketpair()  #: request_stop wakes a sleeping loop through this pair
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._rlist = (self.sock, self._wake_r)
        self._dests: list[Address] = [self.target] if self.target else []
        self._greeted: set[Address] = set(self._dests)  #: peers that had a HEARTBEAT from us
        #: time_boot_ms -> (time.time_ns() of its ATTITUDE, ns since the last answer arrived) (latency log)
        self._tx_ns: dict[int, tuple[int, int]] | None = None
        self._rx_ns = -1  #: kernel receive time of the last answer [ns]
        self._latency: list[tuple[int, int, int]] = []  #: (time_boot_ms, latency ns, mock ns) of answered ATTITUDEs
        if options.latency_log:
            self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
            self._tx_ns = {}

    # ------------------------------------------------------------------ public

    def start_line(self) -> str:
        target = format_address(self.target) if self.target else "(the last sender)"
        return f"sitl_mock: {self.vehicle.flavor} listening on {format_address(self.address)} sending to {target}"

    def request_stop(self, reason: str) -> None:
        """Ask the loop to end (safe from a signal handler); a sleeping loop wakes at once."""
        if self.stop_reason is None:
            self.stop_reason = reason
        with contextlib.suppress(OSError):
            self._wake_w.send(b"\0")

    def run(self) -> str:
        """Serve until ``request_stop`` or ``duration_s`` of sim time; return the summary line."""
        wall_start = time.monotonic()
        try:
            self._anchor(wall_start)
            self._emit()
            while self.stop_reason is None:
                if self._delays:
                    self._release()
                self._drain()
                if self._done():
                    break
                self._tick(time.monotonic())
        finally:
            try:
                self._flush_log()
            finally:
                self.sock.close()
                self._wake_r.close()
                self._wake_w.close()
                if self._log is not None:
                    self._log.close()
                self._write_latency_log()
        return self.summary(time.monotonic() - wall_start)

    def _write_latency_log(self) -> None:
        """The latency rows into the file opened at start-up (its header already there), then close it."""
        f, self._latency_file = self._latency_file, None
        if f is None:
            return
        with f:
            f.writelines(
                f"{t_ms},{ns / 1000.0:.3f},{mock / 1000.0 if mock >= 0 else -1:.3f}\n"
                for t_ms, ns, mock in self._latency
            )

    def summary(self, wall_s: float) -> str:
        v = self.vehicle
        return (
            f"sitl_mock: {v.flavor} stopped ({self.stop_reason}) t={v.t_s:.3f} s steps={v.step_index} "
            f"wall={wall_s:.2f} s setpoints={self.setpoints} obeyed={v.setpoints_obeyed} mode={v.mode_name} "
            f"armed={'yes' if v.armed else 'no'} lockstep_timeouts={self.lockstep_timeouts} "
            f"late_answers={self.late_answers} "
            f"rejected={self.rejected + v.setpoints_rejected + v.params_rejected} bad_signature={self.bad_signature} "
            f"foreign={self.foreign} errors={self.errors} lost_out={self.lost_out} lost_in={self.lost_in} "
            f"{self.faults.summary()} reboots={v.reboots} obeyed_since_boot={v.obeyed_since_boot}"
        )

    # ------------------------------------------------------------------ clock

    def _done(self) -> bool:
        d = self.options.duration_s
        if d is not None and self.vehicle.t_s >= d - 1e-9:
            self.request_stop("duration")
        return self.stop_reason is not None

    def _anchor(self, now: float) -> None:
        self._wall0, self._sim0 = now, self.vehicle.t_s

    def _locked(self, now: float) -> bool:
        """True when the lockstep paces the sim: setpoints are flowing and an attitude stream is on."""
        last = self._last_setpoint_wall
        return (
            self.options.lockstep
            and not self._silent()
            and self.vehicle.attitude_streaming
            and last is not None
            and now - last < self.options.lockstep_timeout_s
        )

    def _tick(self, now: float) -> None:
        """One pass of the loop: wait for the client, step in lockstep, or step on the wall clock."""
        if self._awaiting:
            waited = now - self._await_since
            if self.answers > self._await_count:
                self._awaiting = False
                # poll next time only for a client that answers within the poll (else it would only burn a CPU)
                self._spin_s = LOCKSTEP_SPIN_S if waited < LOCKSTEP_SPIN_S else 0.0
            elif waited > self.options.lockstep_timeout_s:
                self._awaiting = False
                self.lockstep_timeouts += 1
                self._anchor(now)  # the client went quiet: back to the wall clock
            else:
                self._wait(min(self.options.lockstep_timeout_s - waited, MAX_WAIT_S), self._spin_s)
                return
        if self._locked(now):
            for _ in range(MAX_BATCH):
                if self._step():
                    self._awaiting = True
                    self._await_since = time.monotonic()
                    self._await_count = self.answers
                    break
                if self._done():
                    break
            self._anchor(time.monotonic())
            return
        dt = self.vehicle.dt_s
        goal = self._sim0 + (now - self._wall0) * self.options.speed
        steps = 0
        while self.vehicle.t_s + dt <= goal + 1e-9 and steps < MAX_BATCH and not self._done():
            self._step()
            steps += 1
        if steps == MAX_BATCH and goal - self.vehicle.t_s > MAX_LAG_S * self.options.speed:
            self._anchor(now)  # cannot keep up: let the sim fall behind rather than burst
        if steps == 0:
            self._wait(min((self.vehicle.t_s + dt - goal) / self.options.speed, MAX_WAIT_S))

    def _wait(self, timeout_s: float, spin_s: float = 0.0) -> None:
        """Until a datagram arrives or ``timeout_s`` [s] passes: the idle work, a poll for ``spin_s``, then sleep.

        The CSV rows: with a poll (a client that answers within it) ``LOCKSTEP_LOG_ROWS`` at once; without, they
        yield to the client: written one by one while nothing has arrived, their truth computed ``TRUTH_CHUNK``
        rows at a time (the rest waits for the next idle moment, at most ``MAX_PENDING`` rows)."""
        self._prepare()
        pending, truthful = self._pending, self._truthful
        if spin_s > 0.0:
            if len(pending) + len(truthful) >= LOCKSTEP_LOG_ROWS:
                self._flush_log()
        elif pending or truthful:
            if len(pending) + len(truthful) > MAX_PENDING:
                self._flush_log()
            while not select.select(self._rlist, (), (), 0.0)[0]:
                if truthful:
                    self._log.write(truthful.popleft())
                elif len(pending) >= TRUTH_CHUNK:
                    truthful.extend(self.vehicle.with_truth_many(pending))
                    pending.clear()
                else:
                    break
        if self._delays:
            timeout_s = min(timeout_s, self.faults.next_release_s() - time.monotonic())
        if timeout_s <= 0.0:
            return
        left = poll(self._rlist, spin_s, timeout_s)
        if left is not None:
            select.select(self._rlist, [], [], left)

    def _prepare(self) -> None:
        """The next step's work that does not need the client's answer (once a step): ``MockVehicle.prepare_step``
        and its ATTITUDE packed ahead."""
        if not self._prepared:
            self.vehicle.prepare_step()
            self._prepared = True
            self._attitude_ahead = self.codec.attitude_frame_ahead(self.vehicle)

    def _step(self) -> bool:
        """One physics step and its telemetry; True if an attitude message went out."""
        v = self.vehicle
        if self.faults.reboot_due(v.t_s, self._reboot_t is not None):
            self._reboot_t = v.t_s
            self.owner = None  # the rebooted autopilot has forgotten whom it obeyed
            v.reboot()
            self._sent_ms.clear()  # time_boot_ms starts again: an echo of before is no longer recognised
            self._sent_set.clear()
        record = v.advance()
        self._prepared = False
        due = v.due_messages()
        if not _SENSED.issuperset(due):  # a message that reports the controllers' output: they run first
            v.finish_step()
        self._show_events()
        sent = self._emit(due)
        v.finish_step()  # the controllers on the setpoint that answered, while the client computes the next
        self._show_events()
        if v.statustexts:
            self._send_statustexts()
        if self._log is not None:
            self._pending.append(record)
            if not (sent and self.options.lockstep):  # in lockstep the row is written while the client computes
                self._flush_log()
        return sent

    def _flush_log(self) -> None:
        """Write the CSV rows of the steps flown, in order, with the true d and Delta (``MockVehicle.with_truth``)."""
        while self._truthful:
            self._log.write(self._truthful.popleft())
        if self._pending:
            for record in self.vehicle.with_truth_many(self._pending):
                self._log.write(record)
            self._pending.clear()

    def _show_events(self) -> None:
        events = self.vehicle.events
        while self._events_shown < len(events):
            print(f"sitl_mock: {events[self._events_shown]}", file=self.err, flush=True)
            self._events_shown += 1

    # ------------------------------------------------------------------ output

    def _set_peer(self, peer: Address) -> None:
        self.peer = peer
        dests = [self.target] if self.target else []
        if peer not in dests:
            dests.append(peer)
        self._dests = dests
        if peer not in self._greeted:
            self._greeted.add(peer)
            if self.options.lockstep:  # a new client learns of us at once, not at the next 1 Hz HEARTBEAT
                self._send(self.codec.heartbeat(self.vehicle), [peer])

    def _send(self, msg: Any, dests: list[Address]) -> None:
        self._sendto(self.codec.pack(msg), dests)

    def _silent(self) -> bool:
        """True while nothing goes out or comes in: the telemetry outage, the boot after a reboot (sim time)."""
        if not self._may_fall_silent:  # asked several times per step: skip the clock when it can never be
            return False
        t = self.vehicle.t_s
        if self._reboot_t is not None and t < self._reboot_t + self.faults.settings.reboot_boot_s - 1e-9:
            return True
        return self.faults.in_outage(t)

    def _sendto(self, data: bytes, dests: list[Address]) -> bool:
        """Send (or, with link faults, schedule) ``data`` to ``dests``; False if silenced (outage, reboot)."""
        if self._silent():
            self.faults.counts.silenced += 1
            return False
        if self._delays:
            now = time.monotonic()
            for dest in dests:
                for release_s, frame, to in self.faults.schedule(data, dest, now):
                    if release_s <= now:
                        self._raw_send(frame, to)
                    else:
                        self.faults.hold(release_s, frame, to)
            return True
        for dest in dests:
            self._raw_send(data, dest)
        return True

    def _raw_send(self, data: bytes, dest: Address) -> None:
        try:  # noqa: SIM105 - contextlib.suppress costs about a microsecond, and this runs every step
            self.sock.sendto(data, dest)
        except OSError:  # nobody listening (yet): UDP telemetry is best effort
            pass

    def _release(self) -> None:
        """Send the held-back datagrams now due."""
        for data, dest in self.faults.release(time.monotonic()):
            self._raw_send(data, dest)

    def _emit(self, due: list[int] | None = None) -> bool:
        """Send the telemetry due at this step (``due``: ``due_messages()`` if None); True if the lockstep's attitude
        message went out (not lost)."""
        v = self.vehicle
        lock_sent = False
        lock_id = v.lockstep_message
        dests = self._dests
        for msg_id in v.due_messages() if due is None else due:
            if msg_id in STREAMABLE and v.drop_outgoing(msg_id):
                self.lost_out += 1
                continue
            if msg_id == MSG_ATTITUDE:
                if not dests:
                    continue
                data = self.codec.attitude_frame(v, self._attitude_ahead)
                if self._tx_ns is not None:
                    self._stamp(v.time_boot_ms)
                sent = self._sendto(data, dests)
            else:
                if not dests:
                    continue
                data = self.codec.telemetry_frame(v, msg_id)
                if data is None:
                    continue
                sent = self._sendto(data, dests)
            if msg_id == lock_id and sent:
                lock_sent = True
                self._sent(v.time_boot_ms)
        return lock_sent

    def _send_statustexts(self, sender: Address | None = None) -> None:
        """The STATUSTEXTs the vehicle queued, to every destination of the telemetry (and the sender of the
        message that caused them)."""
        dests = list(self._dests)
        if sender is not None and sender not in dests:
            dests.append(sender)
        for msg in self.codec.statustexts(self.vehicle):
            self._send(msg, dests)

    def _stamp(self, time_boot_ms: int) -> None:
        """Remember when the ATTITUDE of ``time_boot_ms`` went out (just before its sendto) [ns, CLOCK_REALTIME]."""
        tx = self._tx_ns
        if len(tx) >= 1024:
            del tx[next(iter(tx))]
        now = time.time_ns()
        tx[time_boot_ms] = (now, now - self._rx_ns if self._rx_ns >= 0 else -1)

    # ------------------------------------------------------------------ input

    def _drain(self) -> None:
        """Handle every datagram waiting on the socket."""
        stamped = self._tx_ns is not None
        while True:
            try:
                if stamped:
                    data, ancillary, _, addr = self.sock.recvmsg(65535, socket.CMSG_SPACE(_TIMESPEC.size))
                else:
                    data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            got = self.receive(data, addr[:2], ancillary if stamped else None)
            if got and self._awaiting and self.answers > self._await_count:
                return  # the lockstep's answer: step now, read what else came after the step

    def receive(self, data: bytes, peer: Address, ancillary: list | None = None) -> bool:
        """Handle one datagram from ``peer``; True if it held a setpoint for us. Never raises: an error in the
        handling is counted (``errors``) and shown (the first few) and the mock goes on."""
        try:
            return self.receive_unguarded(data, peer, ancillary)
        except Exception as exc:  # noqa: BLE001 - a bad datagram must not stop the autopilot
            self.errors += 1
            if self.errors <= MAX_ERRORS_SHOWN:
                print(f"sitl_mock: t={self.vehicle.t_s:.3f} internal error on a datagram: {exc!r}", file=self.err)
            return False

    def receive_unguarded(self, data: bytes, peer: Address, ancillary: list | None = None) -> bool:
        """``receive`` without the guard (the fuzzer calls it to see any exception)."""
        if self._silent():
            self.faults.counts.silenced += 1
            return False
        if peer != self.peer:
            self._set_peer(peer)
        setpoint = self.codec.setpoint(data)
        if setpoint is not None:  # the lockstep's hot path, without pymavlink's generic parser
            if ancillary is not None:
                self._record_latency(setpoint.time_boot_ms, ancillary)
            if self.codec.for_us(setpoint):
                self._on_setpoint(setpoint, peer)
                self._show_events()
                return True
            return False
        if self.codec.ignorable(data, HANDLED_MESSAGES):  # e.g. the client's HEARTBEAT, NAMED_VALUE_FLOAT
            return False
        mav = self.codec.mav
        errors_before = mav.total_receive_errors
        msgs, bad_sig = self.codec.decode_counted(data)
        self.bad_signature += bad_sig
        if not msgs and (mav.total_receive_errors > errors_before or bad_sig or data):
            self.rejected += 1
        got_setpoint = False
        for msg in msgs:
            if msg.get_type() == "SET_ATTITUDE_TARGET":
                got_setpoint = got_setpoint or self.codec.for_us(msg)
                if ancillary is not None:
                    self._record_latency(msg.time_boot_ms, ancillary)
            self._handle(msg, peer)
        return got_setpoint

    # ------------------------------------------------------------------ peers

    def _obeys(self, msg: Any, claim: bool) -> bool:
        """Whether a setpoint, arming or mode command from ``msg``'s sender is obeyed: from the owner (the sender
        whose arming was accepted; before that the first sender of a setpoint), or anyone with
        ``accept_any_peer``. ``claim``: a sender that may become the owner when there is none yet."""
        if self.accept_any_peer:
            return True
        src = (
            (msg.src_system, msg.src_component)
            if type(msg) is Setpoint
            else (msg.get_srcSystem(), msg.get_srcComponent())
        )
        if self.owner is None and claim:
            self.owner = src
            return True
        if src == self.owner:
            return True
        self.foreign += 1
        return False

    def _record_latency(self, time_boot_ms: int, ancillary: list) -> None:
        sent = self._tx_ns.pop(time_boot_ms, None)
        if sent is None:
            return
        tx, mock = sent
        rx = None
        for level, kind, value in ancillary:
            if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(value) >= _TIMESPEC.size:
                sec, nsec = _TIMESPEC.unpack_from(value)
                rx = sec * 1_000_000_000 + nsec
        if rx is None:
            rx = time.time_ns()
        self._rx_ns = rx
        self._latency.append((time_boot_ms, rx - tx, mock))

    def _handle(self, msg: Any, sender: Address) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT" or not self.codec.for_us(msg):
            return
        handler = {
            "SET_ATTITUDE_TARGET": self._on_setpoint,
            "COMMAND_LONG": self._on_command,
            "COMMAND_INT": self._on_command,
            "SET_MODE": self._on_set_mode,
            "PARAM_REQUEST_READ": self._on_param_read,
            "PARAM_REQUEST_LIST": self._on_param_list,
            "PARAM_SET": self._on_param_set,
            "REQUEST_DATA_STREAM": self._on_data_stream,
            "TIMESYNC": self._on_timesync,
        }.get(kind)
        if handler is not None:
            handler(msg, sender)
            self._show_events()
            if self.vehicle.statustexts:
                self._send_statustexts(sender)

    def _on_setpoint(self, msg: Any | Setpoint, sender: Address) -> None:
        if not self._obeys(msg, claim=not self.vehicle.armed or self.vehicle.settings.armed_at_boot):
            return
        self.setpoints += 1
        self._last_setpoint_wall = time.monotonic()
        if not self._answers(msg.time_boot_ms):
            self.late_answers += 1
        if self.vehicle.drop_incoming():
            self.lost_in += 1
            return
        if type(msg) is Setpoint:  # the fast frame: its fields are already ints and floats
            rates = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
            self.vehicle.set_attitude_target(msg.type_mask, msg.q, rates, msg.thrust)
        else:
            self.vehicle.set_attitude_target(*setpoint_fields(msg))

    def _sent(self, time_boot_ms: int) -> None:
        """Remember the time_boot_ms of an attitude message sent (the lockstep's)."""
        sent = self._sent_ms
        if sent and sent[-1] == time_boot_ms:
            return
        sent.append(time_boot_ms)
        self._sent_set.add(time_boot_ms)
        if len(sent) > LATE_ECHO_WINDOW:
            self._sent_set.discard(sent.popleft())

    @property
    def answers(self) -> int:
        """The setpoints that answered the latest attitude message sent: the lockstep's counter."""
        return self.setpoints - self.late_answers

    def _answers(self, time_boot_ms: int) -> bool:
        """A setpoint of ``time_boot_ms`` answers the latest attitude message sent: it echoes that message's
        time_boot_ms, or the client does not echo (see the module's docstring)."""
        if time_boot_ms not in self._sent_set:
            self._echo_run = 0
            return True
        self._echo_run += 1
        return time_boot_ms == self._sent_ms[-1] or self._echo_run < ECHO_RUN

    def _ack(self, msg: Any, command: int, result: int, sender: Address) -> None:
        self._send(self.codec.command_ack(command, result, msg.get_srcSystem(), msg.get_srcComponent()), [sender])

    def _on_command(self, msg: Any, sender: Address) -> None:
        v = self.vehicle
        params = command_params(msg)
        if msg.command == MAV_CMD_COMPONENT_ARM_DISARM and not self._obeys(msg, claim=params[0] == 1.0):
            return
        if msg.command == MAV_CMD_DO_SET_MODE and not self._mode_allowed(msg, self._commanded_mode(params)):
            return
        result = v.command(msg.command, params)
        if result is not None:
            self._ack(msg, msg.command, result, sender)
            return
        reply = None
        msg_id = param_int(params[0])
        if msg.command == MAV_CMD_REQUEST_MESSAGE:
            reply = self.codec.telemetry(v, msg_id)
        elif msg.command == MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            reply = self.codec.telemetry(v, MSG_AUTOPILOT_VERSION)
        elif msg.command == MAV_CMD_GET_MESSAGE_INTERVAL and 0 <= msg_id <= MAX_MESSAGE_ID:
            reply = self.codec.message_interval(msg_id, v.message_interval_us(msg_id))
        ok = reply is not None
        self._ack(msg, msg.command, mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_UNSUPPORTED, sender)
        if ok:
            self._send(reply, [sender])

    def _commanded_mode(self, params: tuple[float, ...]) -> int:
        """The custom_mode a DO_SET_MODE asks for (PX4 main << 16 | sub << 24 as Commander reads it, the current
        mode if it names none; ArduPilot the mode number)."""
        base, main, sub = param_int(params[0]), param_int(params[1]), param_int(params[2])
        if self.vehicle.flavor != "px4":
            return main
        custom_mode = px4_requested_mode(base, main, sub)
        return self.vehicle.custom_mode if custom_mode is None or custom_mode < 0 else custom_mode

    def _mode_allowed(self, msg: Any, custom_mode: int) -> bool:
        """A mode change that leaves (or avoids) the offboard mode is obeyed from anyone, as a pilot or GCS takes
        over on a real vehicle; entering the offboard mode only from the owner (``_obeys``), if there is one (without
        one no setpoint came: PX4 refuses OFFBOARD then, ArduPilot's GUIDED flies nothing until a setpoint)."""
        v = self.vehicle
        saved = v.custom_mode
        v.custom_mode = custom_mode
        entering = v.in_offboard
        v.custom_mode = saved
        return not entering or self.owner is None or self._obeys(msg, claim=False)

    def _on_set_mode(self, msg: Any, sender: Address) -> None:
        v = self.vehicle
        if v.flavor == "px4":  # PX4 turns SET_MODE into DO_SET_MODE (base_mode, main, sub)
            main, sub = px4_mode_of(msg.custom_mode)
            params = (float(msg.base_mode), float(main), float(sub))
            if not self._mode_allowed(msg, self._commanded_mode(params)):
                return
            result = v.px4_set_mode(int(msg.base_mode), main, sub)
        elif not self._mode_allowed(msg, int(msg.custom_mode)):
            return
        elif msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result = v.set_custom_mode(msg.custom_mode)
        else:
            result = mavlink.MAV_RESULT_DENIED
        # ArduPilot acks SET_MODE with the message id; PX4 turns it into DO_SET_MODE and acks that.
        command = mavlink.MAVLINK_MSG_ID_SET_MODE if v.flavor == "ardupilot" else mavlink.MAV_CMD_DO_SET_MODE
        self._ack(msg, command, result, sender)

    def _param_reply(self, name: str, sender: Address) -> None:
        names = list(self.vehicle.params)
        value, kind = self.vehicle.params[name]
        self._send(self.codec.param_value(name, value, kind, len(names), names.index(name)), [sender])

    def _on_param_read(self, msg: Any, sender: Address) -> None:
        names = list(self.vehicle.params)
        name = param_name(msg)
        if msg.param_index >= 0:
            name = names[msg.param_index] if msg.param_index < len(names) else ""
        if name in self.vehicle.params:
            self._param_reply(name, sender)

    def _on_param_list(self, msg: Any, sender: Address) -> None:
        for name in self.vehicle.params:
            self._param_reply(name, sender)

    def _on_param_set(self, msg: Any, sender: Address) -> None:
        name = param_name(msg)
        known = self.vehicle.params.get(name)
        value = msg.param_value if known is None else param_from_wire(self.vehicle.flavor, msg.param_value, known[1])
        if self.vehicle.set_param(name, value):
            self._param_reply(name, sender)

    def _on_data_stream(self, msg: Any, sender: Address) -> None:
        if self.vehicle.flavor != "ardupilot":
            return
        for msg_id in DATA_STREAMS.get(msg.req_stream_id, ()):
            on = msg.start_stop and msg.req_message_rate > 0
            self.vehicle.set_message_interval(msg_id, 1e6 / msg.req_message_rate if on else -1)

    def _on_timesync(self, msg: Any, sender: Address) -> None:
        if msg.tc1 == 0:
            self._send(self.codec.timesync(time.monotonic_ns(), msg.ts1), [sender])
