"""One pymavlink connection as the offboard client uses it: opened from a URL for MAVLink 2 (signed or not), frames
read (on a UDP link, ATTITUDE decoded by ``codec`` and the messages the client does not read left undecoded),
messages and pre-packed frames sent and copied to the ``.tlog`` when there is one (so are the frames it drops
undecoded; the messages it returns are copied by the client, which leaves out what it rejects as bad data), and the
wait for data (poll for ``spin_s``, then sleep in ``select``).

I/O only: what the frames mean, and when to send what, is the client's (``client.py``).
"""

from __future__ import annotations

import socket
from typing import Any

from pymavlink import mavutil

from funnelpilot import mavframe
from funnelpilot.mavlink import codec
from funnelpilot.mavlink.flight import LinkError, TlogWriter
from funnelpilot.mavlink.signing import SigningMAVLink, refuse_unsigned, signing_timestamp
from funnelpilot.polling import poll

#: URL schemes pymavlink opens (a serial device is a path such as /dev/ttyUSB0 or COM3).
URL_SCHEMES = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")


def split_url(url: str) -> tuple[str, int]:
    """pymavlink device and baud rate from a URL; a serial device may carry ``,BAUD`` (default 57600)."""
    device, _, baud = url.rpartition(",")
    if device and baud.isdigit():
        return device, int(baud)
    return url, 57600


def check_url(url: str) -> None:
    """``LinkError`` for a URL pymavlink cannot open: an unknown scheme, a missing host or port."""
    device, _ = split_url(url)
    if device.startswith("/") or device.upper().startswith("COM"):
        return
    scheme, sep, rest = device.partition(":")
    if not sep or scheme not in URL_SCHEMES:
        raise LinkError(
            f"cannot open {url!r}: unknown URL scheme {scheme!r} (use {', '.join(URL_SCHEMES)} or a serial device)"
        )
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise LinkError(f"cannot open {url!r}: expected {scheme}:HOST:PORT with a port in 0..65535")
    try:  # pymavlink would send to an unresolvable udpout host without a word, and never hear back
        socket.getaddrinfo(host, int(port), socket.AF_INET, socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as exc:
        raise LinkError(f"cannot open {url!r}: cannot resolve host {host!r} ({exc})") from None


class Link:
    """An open pymavlink connection (``conn``, its parser ``mav``), with the ``.tlog`` of the flight (``tlog``,
    None: no log) and how long ``wait`` polls before it sleeps (``spin_s`` [s], 0: it does not poll)."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn
        self.mav = conn.mav
        self.udp = type(conn) is mavutil.mavudp  #: a UDP link: datagrams are read here, ATTITUDE decoded by codec
        fd = getattr(conn, "fd", None)
        self.fd: int | None = fd if isinstance(fd, int) and fd >= 0 else None  #: for polling (None: cannot poll)
        self.tlog: TlogWriter | None = None
        self.spin_s = 0.0

    @classmethod
    def open(
        cls,
        url: str,
        source_system: int,
        source_component: int,
        signing_key: bytes | None = None,
        signing_link_id: int = 0,
    ) -> Link:
        """Open ``url`` as ``source_system``/``source_component``, MAVLink 2 whatever MAVLINK20 says and with no
        auto-switch that would replace this parser; with ``signing_key`` (32 bytes) outgoing frames are signed and
        unsigned or wrongly signed incoming frames refused. ``LinkError`` if it cannot be opened."""
        check_url(url)
        device, baud = split_url(url)
        try:
            conn = mavutil.mavlink_connection(
                device, baud=baud, source_system=source_system, source_component=source_component
            )
        except Exception as err:  # noqa: BLE001 - pymavlink raises many kinds; each is "cannot open"
            raise LinkError(f"cannot open {url!r}: {err}") from None
        mav_class = codec.MAVLINK.MAVLink if signing_key is None else SigningMAVLink
        conn.mav = mav_class(conn, srcSystem=source_system, srcComponent=source_component)
        conn.mav.robust_parsing = True
        conn.WIRE_PROTOCOL_VERSION = "2.0"
        conn.first_byte = False
        if signing_key is not None:
            signing = conn.mav.signing
            signing.secret_key = signing_key
            signing.sign_outgoing = True
            signing.allow_unsigned_callback = refuse_unsigned
            signing.link_id = signing_link_id
            signing.timestamp = signing_timestamp()
        return cls(conn)

    def local_address(self) -> tuple[str, int] | None:
        """(host, port) the socket is bound to, for UDP/TCP links (e.g. ``udpin:127.0.0.1:0``)."""
        sock = getattr(self.conn, "port", None)
        try:
            return sock.getsockname()[:2]
        except (AttributeError, OSError):
            return None

    def close(self) -> None:
        self.conn.close()

    def wait(self, timeout_s: float) -> None:
        """Wait for data for up to ``timeout_s`` [s]: poll for ``spin_s`` first, then sleep."""
        fd = self.fd
        left = timeout_s if fd is None else poll((fd,), self.spin_s, timeout_s)
        if left is not None:
            self.conn.select(left)

    def recv(self, used_messages: frozenset[int]) -> Any:
        """The next message, or None: ``recv_msg``, with ATTITUDE decoded by codec on a UDP link, and a datagram
        that is one valid frame of a message outside ``used_messages`` (ids) counted, logged and dropped."""
        conn = self.conn
        mav = self.mav
        if not self.udp or mav.buf_len() or mav.signing.secret_key is not None or mav.callback is not None:
            return conn.recv_msg()
        # mavudp.recv_msg without pymavlink's generic parser for the one message of the hot path, and without
        # decoding the messages the client ignores
        while True:
            conn.pre_message()
            data = conn.recv()
            if not data:
                return None
            msg = codec.parse_attitude_frame(data)
            if msg is not None:
                self._count_frame(data)
                return msg
            if not codec.unused_frame(data, used_messages):
                msg = mav.parse_char(data)
                if msg is not None:
                    conn.post_message(msg)
                return msg
            self._count_frame(data)
            if self.tlog is not None:
                self.tlog.write(data)

    def heard_from(self, system: int, component: int) -> bool:
        """True when (system, component) has sent this link a frame whose checksum was verified: a known message
        (pymavlink's ``post_message`` and ``_count_frame`` keep one ``last_seq`` entry per such sender)."""
        return (system, component) in self.conn.last_seq

    def signature_ok(self, frame: bytes, system: int, component: int) -> bool:
        """Signing off: True. Signing on: True only for a frame signed with the key and newer than its stream's last
        timestamp (``check_signature``, which then records it). pymavlink returns a frame of an id outside the
        dialect before it checks the signature; the client checks those here."""
        mav = self.mav
        if mav.signing.secret_key is None:
            return True
        return bool(frame[2] & mavframe.IFLAG_SIGNED) and mav.check_signature(bytearray(frame), system, component)

    def _count_frame(self, data: bytes) -> None:
        """What pymavlink counts for a frame it parses: bytes, packets, and sequence gaps per (system, component)."""
        conn = self.conn
        mav = self.mav
        mav.total_bytes_received += len(data)
        mav.total_packets_received += 1
        src = (data[5], data[6])
        last = conn.last_seq.get(src, -1)
        if last != -1 and data[4] != (last + 1) % 256:
            conn.mav_loss += (data[4] - last - 1) % 256
        conn.last_seq[src] = data[4]
        conn.mav_count += 1

    def send(self, msg: Any) -> None:
        """Encode and send a pymavlink message (``mav.send``), and log it."""
        self.mav.send(msg)
        if self.tlog is not None:
            self.tlog.write(msg.get_msgbuf())

    def send_frame(self, frame: bytes) -> None:
        """Send a frame packed with ``mav.seq`` and the link's ids, counted as ``mav.send`` counts it, and log it."""
        self._write(frame)
        mav = self.mav
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(frame)
        if self.tlog is not None:
            self.tlog.write(frame)

    def _write(self, frame: bytes) -> None:
        """``conn.write(frame)``; on a ``udpin:`` link with a single peer, the one ``sendto`` that
        ``mavudp.write`` makes then (send errors ignored as there), without its per-frame bookkeeping."""
        conn = self.conn
        if self.udp and conn.udp_server and len(conn.clients) == 1:
            for address in conn.clients:
                try:  # noqa: SIM105 - contextlib.suppress costs about a microsecond, and this runs every step
                    conn.port.sendto(frame, address)
                except OSError:
                    pass
            return
        conn.write(frame)
