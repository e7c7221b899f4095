"""Connection strings for the controller, and bind errors a user can act on.

``--udp HOST:PORT`` listens where the vehicle pushes (pymavlink ``udpin:``), like a GCS on
14550: ArduPilot SITL and ``mavtrack sim`` push there. ``--connect STRING`` is any
pymavlink connection string (``udpout:``, ``tcp:``, ``/dev/ttyACM0`` with ``--baud``).
"""

from __future__ import annotations

import errno
import socket

GCS_PORT = 14550


def parse_host_port(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (or ``PORT``, on 0.0.0.0); ValueError."""
    text = text.strip()
    for prefix in ("udpin:", "udp:"):
        text = text.removeprefix(prefix)
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = "0.0.0.0", text
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"expected HOST:PORT, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"port must be in 0..65535, got {port}")
    return host.strip("[]") or "0.0.0.0", port


def check_udp_port_free(host: str, port: int) -> None:
    """Raise OSError with an explanation if ``host:port`` is already bound.

    pymavlink binds ``udpin`` with SO_REUSEADDR, which on Linux lets a second process
    share a port silently (and steal its datagrams); this probe binds without it, so a
    port held by a GCS is reported instead of shared.
    """
    if port == 0:
        return
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind((host, port))
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise OSError(
                exc.errno,
                f"UDP {host}:{port}: Address already in use: another program (a ground "
                "station such as QGroundControl or MAVProxy) already listens there. Close "
                "it, or have the vehicle (or MAVProxy --out) also send to another port and "
                "give that port to --udp",
            ) from None
        raise OSError(exc.errno, f"cannot listen on UDP {host}:{port}: {exc.strerror}") from None
    finally:
        probe.close()


def connection_string(udp: str | None, connect: str | None) -> str:
    """The pymavlink device for ``--udp`` / ``--connect`` (default ``udpin:0.0.0.0:14550``)."""
    if udp and connect:
        raise ValueError("give --udp or --connect, not both")
    if connect:
        return connect
    host, port = parse_host_port(udp or f"0.0.0.0:{GCS_PORT}")
    return f"udpin:{host}:{port}"
