"""Test harness for ``mavtrack fly``: a real ``mavtrack sim`` process, a fault-injecting UDP
proxy between it and the controller, and a second ground station.

    sim --udp PROXY_IN  -->  proxy  -->  fly --udp 127.0.0.1:CTRL
        (and --udp GCS)       ^ drops / answers        |
                              '------------------------' replies go back to the sim

The proxy reads only MAVLink headers (and a few payload fields) of single-frame datagrams,
so it stays cheap at 20x. It logs what the controller sends (setpoints with their
velocity and vehicle-time stamp, commands) with the wall time it saw them, and knows the
vehicle's time from its telemetry stamps.
"""

from __future__ import annotations

import json
import selectors
import socket
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

from sim.mavlink.protocol.dialect import mavlink, new_mav

GPI, ATTITUDE, LPN = 33, 30, 32
HEARTBEAT, SETPOINT, COMMAND_LONG, COMMAND_ACK = 0, 84, 76, 77
STAMPED = {GPI, ATTITUDE, LPN}


def header(data: bytes) -> tuple[int, int, int, bytes] | None:
    """(sysid, compid, msgid, payload) of a one-frame MAVLink 2 datagram."""
    if len(data) < 12 or data[0] != 0xFD:
        return None
    n = data[1]
    if 12 + n + (13 if data[2] & 1 else 0) != len(data):
        return None
    return data[5], data[6], data[7] | data[8] << 8 | data[9] << 16, data[10 : 10 + n]


def padded(payload: bytes, size: int) -> bytes:
    return payload + bytes(max(0, size - len(payload)))  # MAVLink 2 trims trailing zeros


@dataclass
class Sent:
    """A message from the controller, as the proxy saw it."""

    wall: float
    vehicle_t: float
    kind: str
    vn: float = 0.0
    ve: float = 0.0
    stamp_s: float = 0.0
    command: int = 0
    p1: float = 0.0
    p2: float = 0.0


@dataclass
class Fix:
    """A GLOBAL_POSITION_INT of the vehicle, as the proxy forwarded it."""

    wall: float
    stamp_s: float
    lat_e7: int
    lon_e7: int
    vn: float
    """North velocity, m/s (the message's cm/s)."""
    ve: float
    rel_alt_m: float = 0.0


@dataclass
class Nose:
    """An ATTITUDE of the vehicle: its yaw, the nose."""

    wall: float
    stamp_s: float
    yaw: float


@dataclass
class Fault:
    """A drop rule, active from ``after`` vehicle seconds after the controller's first
    setpoint (its tracking start) for ``duration`` (None: to the end)."""

    what: str
    """``target``, ``telemetry`` or ``heartbeat``."""
    after: float
    duration: float | None = None
    onset_vehicle_t: float | None = None
    onset_wall: float | None = None
    last_forwarded_t: float | None = None
    """Vehicle time of the last message of this kind forwarded before the onset."""
    last_forwarded_wall: float | None = None

    def active(self, t: float | None) -> bool:
        """``t``: vehicle seconds since the tracking start (None before it)."""
        if t is None:
            return False
        return t >= self.after and (self.duration is None or t < self.after + self.duration)


class Proxy(threading.Thread):
    """UDP relay sim <-> controller with drop rules and a log of the controller's output."""

    def __init__(self, controller_port: int, speedup: float) -> None:
        super().__init__(daemon=True)
        self.speedup = speedup
        self.sim_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sim_side.bind(("127.0.0.1", 0))
        self.ctl_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.ctl_side.bind(("127.0.0.1", 0))
        self.sim_side.setblocking(False)
        self.ctl_side.setblocking(False)
        self.port = self.sim_side.getsockname()[1]
        self.controller = ("127.0.0.1", controller_port)
        self.sim_addr: tuple[str, int] | None = None
        self.faults: list[Fault] = []
        self.refuse: dict[int, int] = {}
        """COMMAND_LONG id -> MAV_RESULT the proxy answers itself, as the vehicle."""
        self.in_progress: set[int] = set()
        """COMMAND_LONG ids the proxy first answers MAV_RESULT_IN_PROGRESS, then forwards."""
        self.drop_acks: dict[int, int] = {}
        """COMMAND_ACK command id -> how many of the vehicle's ACKs of it to drop."""
        self.noses: list[Nose] = []
        self.sent: list[Sent] = []
        self.fixes: list[Fix] = []
        """Every vehicle GLOBAL_POSITION_INT seen (also those a fault then drops)."""
        self.stamp_s = 0.0
        self.stamp_wall = time.monotonic()
        self.stamped = False
        self.t0: float | None = None
        """Vehicle time of the controller's first setpoint: its tracking start."""
        self.t_moving: float | None = None
        """Vehicle time of its first non-zero setpoint (on PX4 hold setpoints stream from
        the takeoff on, so this is the tracking start there)."""
        self.modes: list[tuple[float, float, int]] = []
        """(wall, vehicle_t, custom_mode) of each vehicle mode change seen."""
        self.stop_flag = threading.Event()
        self.vehicle_mav = new_mav(1, 1)
        self.lock = threading.Lock()

    def vehicle_t(self) -> float:
        """The vehicle's time: its last stamp, interpolated by wall time x speedup."""
        if not self.stamped:
            return 0.0
        return self.stamp_s + (time.monotonic() - self.stamp_wall) * self.speedup

    def run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.sim_side, selectors.EVENT_READ, "sim")
        sel.register(self.ctl_side, selectors.EVENT_READ, "ctl")
        while not self.stop_flag.is_set():
            for key, _ in sel.select(0.1):
                sock = key.fileobj
                while True:
                    try:
                        data, addr = sock.recvfrom(65535)
                    except BlockingIOError:
                        break
                    if key.data == "sim":
                        self.sim_addr = addr
                        self._from_vehicle(data)
                    else:
                        self._from_controller(data)
        sel.close()

    def _from_vehicle(self, data: bytes) -> None:
        h = header(data)
        now = time.monotonic()
        kind = None
        if h is not None:
            sysid, compid, msgid, payload = h
            if sysid == 1 and compid == 1 and msgid in STAMPED:
                self.stamp_s = struct.unpack_from("<I", padded(payload, 4))[0] * 1e-3
                self.stamp_wall = now
                self.stamped = True
            if sysid == 1 and compid == 1 and msgid == GPI:
                ms, lat, lon, _, rel, vx, vy = struct.unpack_from("<Iiiiihh", padded(payload, 28))
                self.fixes.append(Fix(now, ms * 1e-3, lat, lon, vx * 0.01, vy * 0.01, rel * 1e-3))
            if sysid == 1 and compid == 1 and msgid == ATTITUDE:
                ms, _, _, yaw = struct.unpack_from("<Ifff", padded(payload, 16))
                self.noses.append(Nose(now, ms * 1e-3, yaw))
            if sysid == 1 and msgid == COMMAND_ACK:
                command = struct.unpack_from("<H", padded(payload, 3))[0]
                if self.drop_acks.get(command, 0) > 0:
                    self.drop_acks[command] -= 1
                    return
            if sysid == 2:
                kind = "target"
            elif sysid == 1 and msgid == HEARTBEAT:
                kind = "heartbeat"
                mode = struct.unpack_from("<I", padded(payload, 4))[0]
                if not self.modes or self.modes[-1][2] != mode:
                    self.modes.append((now, self.vehicle_t(), mode))
            elif sysid == 1 and msgid in STAMPED:
                kind = "telemetry"
        t = self.vehicle_t()
        since = None if self.t0 is None else t - self.t0
        for f in self.faults:
            if f.what != kind:
                continue
            if f.active(since):
                if f.onset_vehicle_t is None:
                    f.onset_vehicle_t, f.onset_wall = t, now
                return  # dropped
            # before the onset: note the last one (telemetry: the last position fix's stamp)
            if f.onset_vehicle_t is None and (kind != "telemetry" or h[2] == GPI):
                f.last_forwarded_t = self.stamp_s if kind == "telemetry" else t
                f.last_forwarded_wall = now
        self.ctl_side.sendto(data, self.controller)

    def _from_controller(self, data: bytes) -> None:
        h = header(data)
        now = time.monotonic()
        if h is not None:
            _, _, msgid, payload = h
            if msgid == SETPOINT:
                p = padded(payload, 53)
                stamp = struct.unpack_from("<I", p)[0] * 1e-3
                vn, ve = struct.unpack_from("<ff", p, 16)
                if self.t0 is None:
                    self.t0 = self.vehicle_t()
                if self.t_moving is None and (vn != 0.0 or ve != 0.0):
                    self.t_moving = self.vehicle_t()
                self.sent.append(Sent(now, self.vehicle_t(), "setpoint", vn, ve, stamp))
            elif msgid == COMMAND_LONG:
                p = padded(payload, 33)
                p1, p2 = struct.unpack_from("<ff", p)
                command = struct.unpack_from("<H", p, 28)[0]
                self.sent.append(Sent(now, self.vehicle_t(), "command", command=command,
                                      p1=p1, p2=p2))  # fmt: skip
                if command in self.refuse:
                    ack = self.vehicle_mav.command_ack_encode(
                        command, self.refuse[command], 0, 0, h[0], h[1]
                    )
                    self.ctl_side.sendto(ack.pack(self.vehicle_mav), self.controller)
                    return
                if command in self.in_progress:
                    self.in_progress.discard(command)
                    ack = self.vehicle_mav.command_ack_encode(
                        command, mavlink.MAV_RESULT_IN_PROGRESS, 0, 0, h[0], h[1]
                    )
                    self.ctl_side.sendto(ack.pack(self.vehicle_mav), self.controller)
        if self.sim_addr is not None:
            self.sim_side.sendto(data, self.sim_addr)

    def inject(self, data: bytes) -> None:
        """Send ``data`` to the vehicle from the controller's side of the link (as a GCS
        sharing the link, e.g. MAVProxy in front of the controller, would)."""
        if self.sim_addr is not None:
            self.sim_side.sendto(data, self.sim_addr)

    def wait_vehicle_time(self, t: float, timeout: float = 60.0) -> None:
        """Block until the vehicle's telemetry stamps reach ``t`` seconds."""
        deadline = time.monotonic() + timeout
        while self.stamp_s < t:
            if time.monotonic() > deadline:
                raise TimeoutError(f"vehicle time did not reach {t:g} s")
            time.sleep(0.005)

    def wait_tracking(self, seconds: float, timeout: float = 60.0) -> None:
        """Block until ``seconds`` of vehicle time after the tracking start."""
        deadline = time.monotonic() + timeout
        while self.t0 is None or self.vehicle_t() < self.t0 + seconds:
            fly = getattr(self, "flight", None)
            if fly is not None and fly.fly is not None and fly.fly.poll() is not None:
                raise RuntimeError(f"the controller exited: {fly.fly.communicate()}")
            if time.monotonic() > deadline:
                raise TimeoutError("the controller did not track in time")
            time.sleep(0.002)

    def setpoints(self) -> list[Sent]:
        return [s for s in self.sent if s.kind == "setpoint"]

    def commands(self, command: int) -> list[Sent]:
        return [s for s in self.sent if s.kind == "command" and s.command == command]

    def close(self) -> None:
        self.stop_flag.set()
        self.join(2)
        self.sim_side.close()
        self.ctl_side.close()


@dataclass
class Flight:
    """A ``mavtrack sim`` and a ``mavtrack fly`` process with the proxy between them."""

    speedup: float = 20.0
    sim_args: list[str] = field(default_factory=list)
    extra_push: list[int] = field(default_factory=list)
    """More ports the sim pushes to (a second GCS)."""

    def __post_init__(self) -> None:
        # Hold the controller's port until it starts, so no other socket is given it.
        self._reserve = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._reserve.bind(("127.0.0.1", 0))
        self.ctl_port = self._reserve.getsockname()[1]
        self.proxy = Proxy(self.ctl_port, self.speedup)
        self.proxy.start()
        push = [f"--udp=127.0.0.1:{p}" for p in [self.proxy.port, *self.extra_push]]
        self.sim = subprocess.Popen(
            [sys.executable, "-m", "mavtrack", "sim", *push, "--speedup", f"{self.speedup:g}",
             "--quiet", "--json", "-", *self.sim_args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        self.fly: subprocess.Popen | None = None
        self.proxy.flight = self

    def start_fly(self, *args: str) -> subprocess.Popen:
        self._reserve.close()
        self.fly = subprocess.Popen(
            [sys.executable, "-m", "mavtrack", "fly", "--udp", f"127.0.0.1:{self.ctl_port}",
             "--speedup", f"{self.speedup:g}", "--json", *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        return self.fly

    def wait_fly(self, timeout: float = 90.0) -> tuple[int, dict, str]:
        assert self.fly is not None
        out, err = self.fly.communicate(timeout=timeout)
        self.fly_exit_wall = time.monotonic()
        data = json.loads(out) if out.strip() else {}
        return self.fly.returncode, data, err

    def stop_sim(self) -> dict:
        if self.sim.poll() is None:
            self.sim.terminate()
        out, _ = self.sim.communicate(timeout=20)
        return json.loads(out) if out.strip() else {}

    def close(self) -> None:
        self._reserve.close()
        for p in (self.fly, self.sim):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
        self.proxy.close()


def events(flight: dict, kind: str | None = None) -> list[dict]:
    evs = flight["flights"][0]["events"]
    return [e for e in evs if kind is None or e["kind"] == kind]


def first_event(flight: dict, kind: str, contains: str) -> dict:
    return next(e for e in events(flight, kind) if contains in e["text"])


class Gcs:
    """A second ground station (255/190) that the simulator also pushes to."""

    def __init__(self) -> None:
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255,
                                               source_component=190)  # fmt: skip
        self.conn.mav = new_mav(255, 190)
        self.conn.mav.file = self.conn
        self.conn.first_byte = False
        self.port = self.conn.port.getsockname()[1]

    def wait_heard(self, timeout: float = 20.0) -> None:
        """Until the vehicle has pushed to us (so our replies have an address)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2):
                return
        raise TimeoutError("the vehicle never reached the GCS")

    def set_mode(self, custom_mode: int) -> float:
        """DO_SET_MODE; returns the wall time it was sent."""
        self.conn.mav.command_long_send(
            1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1.0, float(custom_mode), 0, 0, 0, 0, 0
        )
        return time.monotonic()

    def command(self, command: int, *params: float) -> None:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(1, 1, command, 0, *p)

    def close(self) -> None:
        self.conn.close()
