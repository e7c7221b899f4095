"""A simulator in a background thread with a client on an ephemeral loopback port, and
a lockstep loop that flies an env policy through it.

For tests, benchmarks and tools: everything goes over real UDP on 127.0.0.1, the client
binds port 0 first (so parallel runs never clash) and the simulator pushes to it.
"""

from __future__ import annotations

import math
import os
import socket
import struct
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from sim.mavlink.client import VehicleClient
from sim.mavlink.protocol.geo import GeoPoint, geo_to_ned
from sim.mavlink.protocol.modes import CopterMode
from sim.mavlink.protocol.setpoint import eq1_setpoint
from sim.mavlink.server import SimConfig, SimServer, SimSummary
from sim.mavlink.services.heartbeat import TARGET_SYSID
from sim.mavlink.vehicle import LandedState
from sim.tasks import Task
from sim.tracking import observation


def bound_udp_port(proc: subprocess.Popen, host: str = "127.0.0.1", timeout_s: float = 20.0) -> int:
    """The UDP port that the child ``proc`` has bound on ``host`` (IPv4), once it has one.

    For a child process started on ``udpin:HOST:0``, which lets the kernel pick its port:
    nothing is picked, freed and bound later by the child, the race of a "free port"
    helper (another process may take the port in between; pymavlink's ``udpin`` sets
    SO_REUSEADDR, so two of them could even share it). Linux: the child's socket inodes
    from ``/proc/PID/fd``, their addresses from ``/proc/net/udp``. Raises RuntimeError if
    the process exits or binds nothing there within ``timeout_s``.
    """
    want = f"{struct.unpack('=I', socket.inet_aton(host))[0]:08X}"  # the kernel's byte order
    deadline = time.monotonic() + timeout_s
    pid = proc.pid
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"process {pid} exited ({proc.returncode}) before it bound a port")
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
        except FileNotFoundError:  # exiting: poll() says so next time
            fds = []
        inodes = set()
        for fd in fds:
            try:
                link = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue  # closed meanwhile
            if link.startswith("socket:["):
                inodes.add(link[8:-1])
        with open("/proc/net/udp") as table:
            for row in table.readlines()[1:]:
                cols = row.split()
                addr, _, port = cols[1].partition(":")
                if addr == want and cols[9] in inodes and int(port, 16):
                    return int(port, 16)
        if time.monotonic() > deadline:
            raise RuntimeError(f"process {pid} bound no UDP port on {host} in {timeout_s} s")
        time.sleep(0.02)


class SimThread:
    """Runs :meth:`SimServer.run` in a daemon thread; :meth:`stop` joins it."""

    def __init__(self, server: SimServer) -> None:
        self.server = server
        self.summary: SimSummary | None = None
        self.thread = threading.Thread(target=self._run, name="mavtrack-sim", daemon=True)

    def _run(self) -> None:
        self.summary = self.server.run()

    def start(self) -> SimThread:
        self.thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> SimSummary:
        self.server.stop()
        self.thread.join(timeout_s)
        if self.thread.is_alive():
            raise RuntimeError("simulator thread did not stop")
        self.server.close()
        assert self.summary is not None
        return self.summary


@contextmanager
def sim_and_client(
    config: SimConfig | None = None,
    signing_key: bytes | None = None,
    wait: bool = True,
    **overrides: Any,
) -> Iterator[tuple[SimServer, VehicleClient]]:
    """A running simulator pushing to a fresh client; ``overrides`` replace config fields.

    With ``wait`` the client has seen the vehicle's heartbeat when the block starts.
    """
    client = VehicleClient("udpin:127.0.0.1:0", signing_key=signing_key)
    config = replace(config or SimConfig(), push=[("127.0.0.1", client.local_port)], **overrides)
    server = SimServer(config)
    runner = SimThread(server).start()
    try:
        if wait:
            client.wait_vehicle(timeout_s=5.0)
        yield server, client
    finally:
        runner.stop()
        client.close()


@dataclass
class FlownEpisode:
    """Decision-step states seen over MAVLink while a policy flew the simulator."""

    uav: np.ndarray
    """(steps + 1, 4) vehicle states [x, y, heading, speed] at each decision step."""
    target: np.ndarray
    """(steps + 1, 2) target positions [x, y] at each decision step."""
    controls: np.ndarray
    """(steps, 2) (omega rad/s, n m/s^2) flown."""


def vehicle_state(client: VehicleClient) -> np.ndarray:
    """[x east, y north, heading, speed] from the latest LOCAL_POSITION_NED and ATTITUDE."""
    lp, att = client.latest("LOCAL_POSITION_NED"), client.latest("ATTITUDE")
    return np.array([lp.y, lp.x, att.yaw, math.hypot(lp.vx, lp.vy)], dtype=np.float64)


def target_position(client: VehicleClient, home: GeoPoint) -> np.ndarray:
    """[x east, y north] of the target from its latest GLOBAL_POSITION_INT."""
    m = client.latest("GLOBAL_POSITION_INT", TARGET_SYSID)
    north, east, _ = geo_to_ned(GeoPoint(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3), home)
    return np.array([east, north])


def fly_policy_lockstep(
    client: VehicleClient,
    controls: Callable[[np.ndarray], tuple[float, float]],
    task: Task,
    steps: int,
    home: GeoPoint,
    alt_m: float = 50.0,
    physics_hz: float = 50.0,
) -> FlownEpisode:
    """Take off, then fly ``steps`` env decision steps of a policy through the simulator.

    ``controls`` maps an Eq. 4 observation ``(1, 6)`` to the policy's (omega, n) in
    physical units (e.g. a policy's action through ``mavtrack.env.scale_action``).
    Per step: observe from the telemetry at the step's start, act, send the
    2503 setpoint of :func:`eq1_setpoint`, STEP one decision period. The simulator must
    run in lockstep with ``target_start="airborne"``, so target step 0 is the end of the
    takeoff, and stream telemetry at rates whose period divides the decision period.
    """
    ticks = round(task.uav_limits.dt * physics_hz)
    for ack in (client.set_mode(CopterMode.GUIDED), client.arm(), client.takeoff(alt_m)):
        if not ack.accepted:
            raise RuntimeError(f"command {ack.command} refused: result {ack.result}")
    climb_ticks = math.ceil(alt_m / 2.5 * physics_hz)
    t_ms = client.step(climb_ticks).result_param2
    while client.latest("EXTENDED_SYS_STATE").landed_state != LandedState.IN_AIR:
        t_ms = client.step(ticks).result_param2
    uav, target, flown = [], [], []
    for _ in range(steps):
        state, tgt = vehicle_state(client), target_position(client, home)
        if client.latest("LOCAL_POSITION_NED").time_boot_ms != t_ms:
            raise RuntimeError("telemetry is not aligned with the decision steps")
        uav.append(state)
        target.append(tgt)
        tgt_state = np.array([tgt[0], tgt[1], 0.0, 0.0])
        omega, n = controls(observation(state[None], tgt_state[None]))
        vn, ve, yaw = eq1_setpoint(state[2], state[3], float(omega), float(n), task.uav_limits)
        client.send_velocity(vn, ve, yaw_rad=yaw)
        t_ms = client.step(ticks).result_param2
        flown.append((float(omega), float(n)))
    uav.append(vehicle_state(client))
    target.append(target_position(client, home))
    return FlownEpisode(np.array(uav), np.array(target), np.array(flown))
