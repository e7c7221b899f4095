"""Per-datagram MAVLink input for a pymavlink UDP connection, with a header pre-filter,
drop counts and an optional lock on one peer's address.

pymavlink's ``mavudp`` feeds every datagram into one stream parser
(``MAVLink.parse_char``), which carries a partial frame over to the next datagram. A
datagram that ends inside a would-be frame (random bytes holding a 0xFD or 0xFE) then
swallows the start of the next real one, whose CRC fails: under sustained garbage most of
the vehicle's real messages are lost. UDP carries whole frames in whole datagrams
(ArduPilot and PX4 may pack several in one, never split one), so :class:`DatagramInput`
parses each datagram on its own, as ``mavtrack sim`` does (``sim.mavlink.link``):

- the frames of a datagram are walked by their headers; where the walk does not end
  exactly at the datagram's end (garbage), every start marker is tried and what decodes
  cleanly is kept;
- a frame is decoded (CRC, signature, payload) only if its header passes ``accept``
  (system, component, message id): a flood of frames nobody reads costs a header read;
- once :meth:`lock` has named the vehicle's address, frames claiming the vehicle's
  system id from any other address are dropped before decoding, and pymavlink's
  ``udpin`` client list (where every outgoing message goes) holds that address only.

Everything dropped is counted in :attr:`DatagramInput.counts`.
"""

from __future__ import annotations

import contextlib
import errno
import socket
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from sim.mavlink.protocol.dialect import mavlink

Address = tuple[str, int]
MAX_DATAGRAM = 65535
RCVBUF_BYTES = 1 << 22
"""Asked of the kernel (it caps the request at net.core.rmem_max): Linux's 208 KiB
default holds a few hundred small datagrams, about 20 ms of a 10,000/s flood."""
MAX_DATAGRAMS_PER_CALL = 512
"""Datagrams one :meth:`DatagramInput.recv_msg` may read without finding a message
before it returns None, so that a flood of garbage cannot keep its caller from its
deadlines."""

V1, V2 = mavlink.PROTOCOL_MARKER_V1, mavlink.PROTOCOL_MARKER_V2
SIGNED = mavlink.MAVLINK_IFLAG_SIGNED

COUNT_KEYS = (
    "datagrams",
    "messages",
    "garbage_datagrams",
    "filtered",
    "bad_crc",
    "bad_signature",
    "unsigned",
    "bad_frame",
    "unknown_msgid",
    "foreign_address",
)
"""What :attr:`DatagramInput.counts` holds: datagrams read, messages delivered,
datagrams that were not a clean sequence of frames, frames not decoded because the
pre-filter did not want them, frames rejected by their CRC / signature / a missing
signature (a key is set) / another decode error, frames of message ids the dialect does
not know, and frames claiming the locked vehicle's system id from another address."""


def frame_header(data: bytes, i: int) -> tuple[int, int, int, int, bool] | None:
    """(size, sysid, compid, msgid, signed) of a frame header at ``data[i]``, if a
    complete frame of that size fits in ``data``; else None."""
    n = len(data) - i
    first = data[i]
    if first == V2 and n >= 12:
        signed = bool(data[i + 2] & SIGNED)
        size = 12 + data[i + 1] + (13 if signed else 0)
        if size > n:
            return None
        msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        return size, data[i + 5], data[i + 6], msgid, signed
    if first == V1 and n >= 8:
        size = 8 + data[i + 1]
        if size > n:
            return None
        return size, data[i + 3], data[i + 4], data[i + 5], False
    return None


def frames_of(data: bytes) -> list[tuple[int, tuple[int, int, int, int, bool]]] | None:
    """[(offset, header)] when ``data`` is exactly a sequence of whole frames; else None."""
    out = []
    i, n = 0, len(data)
    while i < n:
        h = frame_header(data, i)
        if h is None:
            return None
        out.append((i, h))
        i += h[0]
    return out or None


class DatagramInput:
    """Replaces ``conn.recv_msg`` of a pymavlink ``mavudp`` (module docstring)."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn
        self.sock: socket.socket = conn.port
        with contextlib.suppress(OSError):
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        self.rcvbuf_bytes = self.sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        self.counts = dict.fromkeys(COUNT_KEYS, 0)
        self.accept: Callable[[int, int, int], bool] | None = None
        """Pre-filter on (sysid, compid, msgid); None decodes every frame."""
        self.peer: Address | None = None
        self.peer_sysid: int | None = None
        self.on_foreign: Callable[[Address, int, int], None] | None = None
        """Called with (address, sysid, compid) of the first frame dropped by the lock."""
        self.signed_from: set[int] = set()
        """System ids seen sending signed frames (also when we hold no key)."""
        self._queue: deque[Any] = deque()
        self._server = bool(getattr(conn, "udp_server", False))
        conn.recv_msg = self.recv_msg

    # --- the peer lock --------------------------------------------------------------------

    def lock(self, peer: Address, sysid: int) -> None:
        """From now on: send only to ``peer``, and drop frames that claim ``sysid`` from
        any other address."""
        self.peer, self.peer_sysid = peer, sysid
        conn = self.conn
        if self._server:
            conn.clients = {peer}
            conn.clients_last_alive = {peer: conn.clients_last_alive.get(peer, 0.0)}

    # --- receiving ------------------------------------------------------------------------

    def recv_msg(self) -> Any:
        """The next message (posted to the connection, so its hooks run), or None when
        no datagram holds one now."""
        conn = self.conn
        for _ in range(MAX_DATAGRAMS_PER_CALL):
            if self._queue:
                msg = self._queue.popleft()
                conn.post_message(msg)
                return msg
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return None
            except OSError as exc:  # an ICMP error reported on the socket
                if exc.errno in (errno.ECONNREFUSED, errno.EHOSTUNREACH, errno.ENETUNREACH):
                    return None
                raise
            self.datagram(data, addr)
        return None

    def datagram(self, data: bytes, addr: Address) -> int:
        """Parse one datagram into the queue; returns how many messages it gave."""
        c = self.counts
        c["datagrams"] += 1
        frames = frames_of(data)
        got = 0
        if frames is not None:
            for i, h in frames:
                got += self._frame(data, i, h, addr)
        else:
            c["garbage_datagrams"] += 1
            i = _next_marker(data, 0)
            while i >= 0:
                h = frame_header(data, i)
                if h is not None and self._frame(data, i, h, addr, salvage=True):
                    got += 1
                    i = _next_marker(data, i + h[0])
                else:
                    i = _next_marker(data, i + 1)
        # A udpin link answers whoever sent MAVLink (as pymavlink does, but not whoever
        # sent garbage): whole frames, also ones this side cannot verify.
        if (got or frames is not None) and self._server and self.peer is None:
            conn = self.conn
            conn.clients.add(addr)
            conn.clients_last_alive[addr] = time.time()
        return got

    def _frame(
        self,
        data: bytes,
        i: int,
        h: tuple[int, int, int, int, bool],
        addr: Address,
        salvage: bool = False,
    ) -> int:
        size, sysid, compid, msgid, signed = h
        c = self.counts
        if self.peer is not None and sysid == self.peer_sysid and addr != self.peer:
            if not salvage:
                c["foreign_address"] += 1
                if c["foreign_address"] == 1 and self.on_foreign is not None:
                    self.on_foreign(addr, sysid, compid)
            return 0
        if self.accept is not None and not self.accept(sysid, compid, msgid):
            if not salvage:
                c["filtered"] += 1
            return 0
        mav = self.conn.mav
        try:
            msg = mav.decode(bytearray(data[i : i + size]))
        except mavlink.MAVError as exc:
            if not salvage:
                c[_error_kind(str(exc.message), signed)] += 1
            return 0
        except Exception:  # a decoder bug must not take the link down
            if not salvage:
                c["bad_frame"] += 1
            return 0
        if isinstance(msg, mavlink.MAVLink_unknown):
            if not salvage:
                c["unknown_msgid"] += 1
            return 0
        if signed:
            self.signed_from.add(sysid)
        msg._sender = addr
        mav.total_packets_received += 1
        c["messages"] += 1
        self._queue.append(msg)
        return 1


def _next_marker(data: bytes, start: int) -> int:
    a, b = data.find(b"\xfd", start), data.find(b"\xfe", start)
    if a < 0:
        return b
    return a if b < 0 else min(a, b)


def _error_kind(reason: str, signed: bool) -> str:
    if "CRC" in reason:
        return "bad_crc"
    if reason == "Invalid signature":
        return "bad_signature" if signed else "unsigned"
    return "bad_frame"


def install(conn: Any) -> DatagramInput | None:
    """A :class:`DatagramInput` on ``conn`` if it is a pymavlink UDP connection."""
    from pymavlink import mavutil

    if isinstance(conn, mavutil.mavudp):
        return DatagramInput(conn)
    return None
