"""UDP transport and per-datagram MAVLink parsing.

pymavlink parses a byte stream, but UDP carries datagrams: one truncated frame would
swallow the frames of the following datagrams. :func:`parse_datagram` resets the parser
before each datagram and classifies everything that is not a clean message.

:class:`UdpLink` has the two ArduPilot SITL behaviours: it *pushes* to fixed addresses
(pymavlink ``udpout`` semantics: a GCS listening on 14550 sees the vehicle at once, and
replies come back to the pushing socket) and, optionally, *listens* on an address and
answers every client heard from there (``udpin`` semantics).
"""

from __future__ import annotations

import ipaddress
import selectors
import socket
from collections.abc import Iterable
from dataclasses import dataclass, field

from sim.mavlink.protocol.dialect import MAVLink, mavlink

Address = tuple[str, int]

MAX_DATAGRAM = 65535
MAX_LISTEN_CLIENTS = 16
"""Clients remembered on the listen socket; the least recently heard is dropped first."""


def parse_address(text: str, default_host: str = "127.0.0.1") -> Address:
    """``"HOST:PORT"`` or ``"PORT"`` (on ``default_host``) as a (host, port) pair."""
    text = text.strip()
    for prefix in ("udp:", "udpout:", "udpin:"):
        if text.startswith(prefix):
            text = text[len(prefix) :]
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = default_host, text
    host = host.strip("[]") or default_host
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"expected HOST:PORT, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"port must be in 0..65535, got {port}")
    try:
        host = socket.gethostbyname(host)
    except OSError:
        raise ValueError(f"cannot resolve host {host!r}") from None
    return host, port


def is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


# --- parsing ---------------------------------------------------------------------------


@dataclass
class ParsedDatagram:
    """The messages of one datagram and what was wrong with the rest of it."""

    messages: list[mavlink.MAVLink_message] = field(default_factory=list)
    errors: list[tuple[str, str]] = field(default_factory=list)
    """(kind, detail) per rejected frame; kinds listed in :data:`ERROR_KINDS`."""


ERROR_KINDS = (
    "garbage",
    "bad_crc",
    "bad_length",
    "bad_flags",
    "bad_signature",
    "unsigned",
    "unknown_msgid",
    "truncated",
    "bad_frame",
)


def _classify_bad(msg: mavlink.MAVLink_bad_data) -> tuple[str, str]:
    reason = str(msg.reason)
    data = bytes(msg.data)
    if reason.startswith("Bad prefix"):
        return "garbage", f"{len(data)} bytes without a MAVLink start marker"
    if "CRC" in reason:
        return "bad_crc", reason
    if "length" in reason:
        return "bad_length", reason
    if "incompat_flags" in reason:
        return "bad_flags", reason
    if reason == "Invalid signature":
        signed = len(data) > 2 and data[0] == mavlink.PROTOCOL_MARKER_V2 and data[2] & 1
        msgid = frame_msgid(data)
        what = f"msgid {msgid}" if msgid is not None else "frame"
        return ("bad_signature" if signed else "unsigned"), f"{what} rejected"
    return "bad_frame", reason


def frame_msgid(data: bytes) -> int | None:
    """The message id in a raw MAVLink 1 or 2 frame header, if the header is there."""
    if len(data) >= 10 and data[0] == mavlink.PROTOCOL_MARKER_V2:
        return data[7] | (data[8] << 8) | (data[9] << 16)
    if len(data) >= 6 and data[0] == mavlink.PROTOCOL_MARKER_V1:
        return data[5]
    return None


def reset_parser(mav: MAVLink) -> None:
    """Forget any partial frame so the next bytes start a fresh parse."""
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False


def parse_datagram(mav: MAVLink, data: bytes) -> ParsedDatagram:
    """Parse one datagram on its own; never raises."""
    out = ParsedDatagram()
    reset_parser(mav)
    try:
        msgs = mav.parse_buffer(data) or []
    except Exception as exc:  # robust parsing should not raise; be safe against any input
        out.errors.append(("bad_frame", f"{type(exc).__name__}: {exc}"))
        msgs = []
    for msg in msgs:
        if isinstance(msg, mavlink.MAVLink_bad_data):
            out.errors.append(_classify_bad(msg))
        elif isinstance(msg, mavlink.MAVLink_unknown):
            out.errors.append(("unknown_msgid", msg.get_type()))
        else:
            out.messages.append(msg)
    if mav.buf_len() > 0:
        out.errors.append(("truncated", f"{mav.buf_len()} bytes of an incomplete frame"))
    reset_parser(mav)
    return out


# --- transport -------------------------------------------------------------------------


class UdpLink:
    """A pushing socket (fixed peers) and an optional listening socket (clients heard)."""

    def __init__(
        self,
        push: Iterable[Address] = (),
        listen: Address | None = None,
        bind_host: str = "127.0.0.1",
    ) -> None:
        self.push_peers: list[Address] = list(push)
        self.listen_clients: dict[Address, None] = {}
        self.selector = selectors.DefaultSelector()
        self.out_sock: socket.socket | None = None
        self.listen_sock: socket.socket | None = None
        self.send_errors = 0
        if self.push_peers:
            self.out_sock = self._socket((bind_host, 0))
            self.selector.register(self.out_sock, selectors.EVENT_READ, "push")
        if listen is not None:
            self.listen_sock = self._socket(listen)
            self.selector.register(self.listen_sock, selectors.EVENT_READ, "listen")
        if self.out_sock is None and self.listen_sock is None:
            raise ValueError("a link needs a push address or a listen address")

    @staticmethod
    def _socket(addr: Address) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setblocking(False)
        for opt in (socket.SO_SNDBUF, socket.SO_RCVBUF):  # the kernel caps these at its max
            sock.setsockopt(socket.SOL_SOCKET, opt, 1 << 22)
        try:
            sock.bind(addr)
        except OSError as exc:
            sock.close()
            raise OSError(
                exc.errno, f"cannot bind UDP {addr[0]}:{addr[1]}: {exc.strerror}"
            ) from None
        return sock

    @property
    def push_local(self) -> Address | None:
        return self.out_sock.getsockname() if self.out_sock else None

    @property
    def listen_local(self) -> Address | None:
        return self.listen_sock.getsockname() if self.listen_sock else None

    def send(self, data: bytes) -> None:
        """Send one encoded frame to every peer; errors are counted, never raised."""
        if self.out_sock is not None:
            for peer in self.push_peers:
                self._sendto(self.out_sock, data, peer)
        if self.listen_sock is not None:
            for peer in self.listen_clients:
                self._sendto(self.listen_sock, data, peer)

    def _sendto(self, sock: socket.socket, data: bytes, peer: Address) -> None:
        try:
            sock.sendto(data, peer)
        except OSError:
            self.send_errors += 1

    def add_client(self, peer: Address) -> None:
        """Remember a listen-socket client that sent a valid message (most recent last)."""
        self.listen_clients.pop(peer, None)
        self.listen_clients[peer] = None
        while len(self.listen_clients) > MAX_LISTEN_CLIENTS:
            self.listen_clients.pop(next(iter(self.listen_clients)))

    def poll(self, timeout_s: float | None) -> list[tuple[bytes, str, Address]]:
        """Datagrams ready within ``timeout_s``: (data, "push" | "listen", sender)."""
        out: list[tuple[bytes, str, Address]] = []
        for key, _ in self.selector.select(timeout_s):
            sock: socket.socket = key.fileobj  # type: ignore[assignment]
            for _ in range(256):  # drain, bounded so that ticks keep running
                try:
                    data, addr = sock.recvfrom(MAX_DATAGRAM)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:  # e.g. ICMP port unreachable reported on the socket
                    self.send_errors += 1
                    break
                out.append((data, key.data, addr))
        return out

    def close(self) -> None:
        self.selector.close()
        for sock in (self.out_sock, self.listen_sock):
            if sock is not None:
                sock.close()


class LinkWriter:
    """The ``file`` of a pymavlink encoder: every packed frame goes to the link, unless
    ``muted`` (fault injection: a system that stops sending)."""

    def __init__(self, link: UdpLink) -> None:
        self.link = link
        self.muted = False
        self.dropped = 0

    def write(self, data: bytes) -> None:
        if self.muted:
            self.dropped += 1
            return
        self.link.send(bytes(data))
