#!/usr/bin/env python3
"""Real-time factor of ``mavtrack sim`` (simulated seconds per wall second).

Scenarios, each run ``--repeats`` times (median and range reported):

- ``fast, idle``: ``mavtrack sim --speedup max`` as a process, nobody connected; all
  telemetry and target streams still encoded and sent (to a closed port).
- ``fast, flying``: the same process, flown by a pymavlink client in this process (GUIDED,
  arm, takeoff 50 m, then velocity + yaw setpoints as fast as it can send them).
- ``lockstep, policy loop``: ``--lockstep``; per decision step (1 s) the client sends a
  setpoint and a STEP of 50 ticks and waits for its ACK, as a controller test does.
- ``physics only``: :class:`sim.mavlink.vehicle.Vehicle` ticks with no MAVLink at all.

    python tools/bench_sim.py [--duration 2000] [--repeats 3]

The goal in the issue is >= 100x on the project's 2-core machine in fast mode.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time

from sim.dynamics import make_state
from sim.mavlink.client import VehicleClient
from sim.mavlink.protocol.modes import CopterMode
from sim.mavlink.vehicle import LandedState, Vehicle, VelocityTarget


def sim_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "mavtrack", "sim", "-q", "--json", "-", *args]


def fast_idle(duration_s: float) -> float:
    out = subprocess.run(
        sim_cmd("--udp", "127.0.0.1:9", "--speedup", "max", "--duration", str(duration_s)),
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    return json.loads(out.stdout)["real_time_factor"]


def fast_flying(duration_s: float) -> float:
    client = VehicleClient("udpin:127.0.0.1:0")
    proc = subprocess.Popen(
        sim_cmd("--udp", f"127.0.0.1:{client.local_port}", "--speedup", "max",
                "--duration", str(duration_s)),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        client.wait_vehicle(timeout_s=20)
        client.param_set("GUID_TIMEOUT", 60.0)  # setpoints are sparse in simulated time
        client.set_mode(CopterMode.GUIDED)
        client.arm()
        client.takeoff(50.0)
        k = 0
        while proc.poll() is None:
            yaw = 0.3 * math.sin(0.01 * k)
            client.send_velocity(10 * math.cos(yaw), 10 * math.sin(yaw), yaw_rad=yaw)
            client.drain()
            k += 1
            time.sleep(0.005)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        client.close()
    summary = json.loads(out)
    if summary["vehicle"]["landed_state"] != "IN_AIR":
        raise RuntimeError(f"the vehicle did not fly: {summary['vehicle']}")
    return summary["real_time_factor"]


def lockstep_loop(steps: int) -> float:
    client = VehicleClient("udpin:127.0.0.1:0")
    proc = subprocess.Popen(
        sim_cmd("--udp", f"127.0.0.1:{client.local_port}", "--lockstep"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        client.wait_vehicle(timeout_s=20)
        client.set_mode(CopterMode.GUIDED)
        client.arm()
        client.takeoff(50.0)
        client.step(1000)
        t0 = time.perf_counter()
        for k in range(steps):
            yaw = 0.3 * math.sin(0.05 * k)
            client.send_velocity(10 * math.cos(yaw), 10 * math.sin(yaw), yaw_rad=yaw)
            client.step(50)
        wall = time.perf_counter() - t0
    finally:
        proc.terminate()
        proc.communicate(timeout=10)
        client.close()
    return steps / wall


def physics_only(ticks: int) -> float:
    v = Vehicle(make_state(0.0, 0.0))
    v.set_mode(CopterMode.GUIDED)
    v.arm(True)
    v.landed_state, v.alt_m = LandedState.IN_AIR, 50.0
    v.set_velocity_target(VelocityTarget(10.0, 0.0, yaw_rad=1.0))
    v.params.guid_timeout_s = math.inf
    t0 = time.perf_counter()
    for _ in range(ticks):
        v.step(0.02)
    return ticks * 0.02 / (time.perf_counter() - t0)


def main() -> int:
    parser = argparse.ArgumentParser(description="Real-time factor of mavtrack sim.")
    parser.add_argument("--duration", type=float, default=2000.0, help="simulated s per fast run")
    parser.add_argument("--steps", type=int, default=1000, help="decision steps per lockstep run")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    scenarios = [
        ("fast, idle", lambda: fast_idle(args.duration)),
        ("fast, flying", lambda: fast_flying(args.duration)),
        ("lockstep, policy loop", lambda: lockstep_loop(args.steps)),
        ("physics only (no MAVLink)", lambda: physics_only(int(args.duration * 50))),
    ]
    print(f"mavtrack sim real-time factor; 50 Hz physics; {os.cpu_count()} CPUs; "
          f"median of {args.repeats}")  # fmt: skip
    print(f"{'scenario':<28} {'median':>10} {'min':>10} {'max':>10}")
    for name, fn in scenarios:
        rtf = [fn() for _ in range(args.repeats)]
        print(f"{name:<28} {statistics.median(rtf):>9.0f}x {min(rtf):>9.0f}x {max(rtf):>9.0f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
