"""Hostile datagrams for link fault injection (``tools/bench_fly.py --flood``, the flood
tests), and a relay that injects them from the vehicle's own address.

Two kinds of garbage, after issue 18's fault-injecting proxy:

- ``random``: datagrams of 1 to 280 random bytes. About one in two holds a 0xFD or 0xFE
  near its end, which a stream parser takes for the start of a frame;
- ``framed``: well-formed MAVLink 2 frames from other systems (HEARTBEAT,
  GLOBAL_POSITION_INT, ATTITUDE, HOME_POSITION, FOLLOW_TARGET, COMMAND_ACK, SYS_STATUS,
  LOCAL_POSITION_NED with random fields, from system ids 3..254), and one in four a frame
  that claims the vehicle (sysid 1, compid 1) with a broken CRC;
- ``mixed``: the two, alternately.

The datagrams come from a pool generated once, so that the injector itself is cheap at
10,000 datagrams/s.

:class:`Relay` stands where ``mavtrack sim --udp`` pushes and forwards both ways between
the vehicle and the controller; :class:`Flooder` sends through the relay's socket toward
the controller, so the garbage comes from the address the controller talks to.
"""

from __future__ import annotations

import contextlib
import selectors
import socket
import threading
import time
from dataclasses import dataclass

import numpy as np

from sim.mavlink.protocol.dialect import mavlink, new_mav

KINDS = ("random", "framed", "mixed")
POOL = 4096
VEHICLE_SYSID = 1
SETPOINT_MSGID = mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED


def random_pool(rng: np.random.Generator, n: int = POOL) -> list[bytes]:
    sizes = rng.integers(1, 281, n)
    return [rng.integers(0, 256, int(s), dtype=np.uint8).tobytes() for s in sizes]


FRAMED_KINDS = 8


def hostile_message(mav, k: int, rng: np.random.Generator):
    """Message kind ``k`` (of :data:`FRAMED_KINDS`) with random fields, encoded by ``mav``."""

    def j(lo: float, hi: float) -> int:
        return int(rng.integers(lo, hi))

    def f() -> float:
        return float(rng.normal(0, 1e3))

    if k == 0:
        return mav.heartbeat_encode(j(0, 40), j(0, 20), j(0, 256), j(0, 2**31), j(0, 9))
    if k == 1:
        return mav.global_position_int_encode(
            j(0, 2**31), j(-9e8, 9e8), j(-18e8, 18e8), j(-1e6, 1e6), j(-1e6, 1e6),
            j(-3e4, 3e4), j(-3e4, 3e4), j(-3e4, 3e4), j(0, 36000),
        )  # fmt: skip
    if k == 2:
        return mav.attitude_encode(j(0, 2**31), f(), f(), f(), f(), f(), f())
    if k == 3:
        return mav.home_position_encode(
            j(-9e8, 9e8), j(-18e8, 18e8), j(-1e6, 1e6), f(), f(), f(), [1, 0, 0, 0], f(), f(), f()
        )
    if k == 4:
        return mav.follow_target_encode(
            j(0, 2**62), j(0, 256), j(-9e8, 9e8), j(-18e8, 18e8), f(), [f()] * 3, [f()] * 3,
            [1, 0, 0, 0], [0, 0, 0], [0, 0, 0], j(0, 2**62),
        )  # fmt: skip
    if k == 5:
        return mav.command_ack_encode(j(0, 65536), j(0, 10), 0, 0, VEHICLE_SYSID, 191)
    if k == 6:
        return mav.sys_status_encode(
            j(0, 2**31), j(0, 2**31), j(0, 2**31), j(0, 65536), j(0, 65536),
            j(-32768, 32768), j(-1, 101), *(j(0, 65536) for _ in range(6)),
        )  # fmt: skip
    return mav.local_position_ned_encode(j(0, 2**31), f(), f(), f(), f(), f(), f())


def framed_pool(rng: np.random.Generator, n: int = POOL) -> list[bytes]:
    """Frames from other systems, valid CRC; one round of kinds in four claims the
    vehicle's autopilot, with a broken CRC."""
    out = []
    for i in range(n):
        mav = new_mav(int(rng.integers(3, 255)), int(rng.integers(1, 256)))
        mav.seq = int(rng.integers(0, 256))
        frame = bytearray(hostile_message(mav, i % FRAMED_KINDS, rng).pack(mav))
        if (i // FRAMED_KINDS) % 4 == 3:
            frame[5], frame[6] = VEHICLE_SYSID, 1
            frame[-1] ^= 0x5A
        out.append(bytes(frame))
    return out


def pool(kind: str, seed: int = 0) -> list[bytes]:
    """:data:`POOL` datagrams of ``kind`` (module docstring)."""
    if kind not in KINDS:
        raise ValueError(f"flood kind must be one of {', '.join(KINDS)}, got {kind!r}")
    rng = np.random.default_rng(seed)
    if kind == "random":
        return random_pool(rng)
    if kind == "framed":
        return framed_pool(rng)
    a, b = random_pool(rng, POOL // 2), framed_pool(rng, POOL // 2)
    return [d for pair in zip(a, b, strict=True) for d in pair]


@dataclass
class FloodStats:
    sent: int = 0
    send_errors: int = 0
    started: float | None = None
    ended: float | None = None

    @property
    def duration_s(self) -> float:
        if self.started is None or self.ended is None:
            return 0.0
        return self.ended - self.started

    @property
    def rate(self) -> float:
        return self.sent / self.duration_s if self.duration_s > 0 else 0.0


class Flooder(threading.Thread):
    """Sends ``rate`` datagrams/s of ``kind`` from ``sock`` to ``dest`` for ``duration_s``
    wall seconds (paced every millisecond; :attr:`stats` has what it achieved)."""

    def __init__(
        self,
        sock: socket.socket,
        dest: tuple[str, int],
        rate: float,
        duration_s: float,
        kind: str = "random",
        seed: int = 0,
    ) -> None:
        super().__init__(daemon=True)
        self.sock, self.dest, self.rate, self.duration_s = sock, dest, rate, duration_s
        self.datagrams = pool(kind, seed)
        self.stats = FloodStats()
        self.stop_flag = threading.Event()

    def run(self) -> None:
        st, data, n = self.stats, self.datagrams, len(self.datagrams)
        st.started = t0 = time.monotonic()
        end = t0 + self.duration_s
        i = 0
        while not self.stop_flag.is_set():
            now = time.monotonic()
            if now >= end:
                break
            due = int((now - t0) * self.rate) + 1
            while st.sent < due:
                try:
                    self.sock.sendto(data[i % n], self.dest)
                    st.sent += 1
                except BlockingIOError:
                    st.send_errors += 1
                    break
                except OSError:
                    st.send_errors += 1
                    st.sent += 1
                i += 1
            time.sleep(0.001)
        st.ended = time.monotonic()


class Relay(threading.Thread):
    """Forwards vehicle <-> controller; notes the controller's first setpoint (its
    tracking start, on ArduPilot) and the wall times of every vehicle heartbeat and
    every setpoint it forwards."""

    def __init__(self, controller_port: int) -> None:
        super().__init__(daemon=True)
        self.vehicle_side = _udp()
        self.controller_side = _udp()
        self.port = self.vehicle_side.getsockname()[1]
        self.controller = ("127.0.0.1", controller_port)
        self.vehicle: tuple[str, int] | None = None
        self.first_setpoint: float | None = None
        self.heartbeats: list[float] = []
        self.setpoints: list[float] = []
        """Wall times of the controller's setpoints relayed to the vehicle."""
        self.to_controller = 0
        self.to_vehicle = 0
        self.stop_flag = threading.Event()
        self.tracking = threading.Event()

    def run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.vehicle_side, selectors.EVENT_READ, True)
        sel.register(self.controller_side, selectors.EVENT_READ, False)
        while not self.stop_flag.is_set():
            for key, _ in sel.select(0.05):
                from_vehicle = key.data
                sock: socket.socket = key.fileobj  # type: ignore[assignment]
                for _ in range(256):
                    try:
                        data, addr = sock.recvfrom(65535)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        break
                    if from_vehicle:
                        self.vehicle = addr
                        if _is(data, mavlink.MAVLINK_MSG_ID_HEARTBEAT, VEHICLE_SYSID, 1):
                            self.heartbeats.append(time.monotonic())
                        self._send(self.controller_side, data, self.controller)
                        self.to_controller += 1
                    elif self.vehicle is not None:
                        if _is(data, SETPOINT_MSGID):
                            self.setpoints.append(time.monotonic())
                            if self.first_setpoint is None:
                                self.first_setpoint = self.setpoints[-1]
                                self.tracking.set()
                        self._send(self.vehicle_side, data, self.vehicle)
                        self.to_vehicle += 1
        sel.close()

    @staticmethod
    def _send(sock: socket.socket, data: bytes, dest: tuple[str, int]) -> None:
        with contextlib.suppress(OSError):
            sock.sendto(data, dest)

    def flooder(self, rate: float, duration_s: float, kind: str, seed: int = 0) -> Flooder:
        """A :class:`Flooder` toward the controller from the address it talks to."""
        return Flooder(self.controller_side, self.controller, rate, duration_s, kind, seed)

    def longest_heartbeat_gap(self, start: float, end: float) -> float:
        """Wall seconds of the longest gap between vehicle heartbeats relayed in
        [start, end]; what the controller saw could only be worse."""
        t = [start, *(h for h in self.heartbeats if start <= h <= end), end]
        return float(max(np.diff(t))) if len(t) > 1 else 0.0

    def setpoint_count(self, start: float, end: float) -> int:
        return sum(start <= t <= end for t in self.setpoints)

    def longest_setpoint_gap(self, start: float, end: float) -> float:
        """Wall seconds of the longest gap between setpoints relayed to the vehicle in
        [start, end] (the window's ends count as setpoints' edges)."""
        t = [start, *(s for s in self.setpoints if start <= s <= end), end]
        return float(max(np.diff(t))) if len(t) > 1 else 0.0

    def close(self) -> None:
        self.stop_flag.set()
        self.join(2)
        self.vehicle_side.close()
        self.controller_side.close()


def _udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    for opt in (socket.SO_SNDBUF, socket.SO_RCVBUF):
        s.setsockopt(socket.SOL_SOCKET, opt, 1 << 22)
    return s


def _is(data: bytes, msgid: int, sysid: int | None = None, compid: int | None = None) -> bool:
    """A one-frame MAVLink 2 datagram of ``msgid`` (from ``sysid``/``compid``)."""
    if len(data) < 12 or data[0] != mavlink.PROTOCOL_MARKER_V2:
        return False
    if (data[7] | data[8] << 8 | data[9] << 16) != msgid:
        return False
    return (sysid is None or data[5] == sysid) and (compid is None or data[6] == compid)
