#!/usr/bin/env python3
"""Fly ``mavtrack sim`` with MAVSDK-Python (the 3.x gRPC API, whose wheel ships
``mavsdk_server``) as either autopilot, and print what MAVSDK reports.

MAVSDK is an optional extra (``pip install -e .[mavsdk]``; it pulls grpcio). Either let
the tool start the simulator itself, on a free loopback port:

    python tools/mavsdk_session.py --sim px4          # or --sim ardupilot

or point it at a simulator pushing to the port MAVSDK listens on:

    mavtrack sim --autopilot px4 --udp 127.0.0.1:14540 --speedup 5 &
    python tools/mavsdk_session.py --address udpin://0.0.0.0:14540

It connects, waits for health (GPS, home), arms, takes off to 50 m (MAVSDK sends the
altitude in param7 for ArduPilot, and sets MIS_TAKEOFF_ALT then sends NaN for PX4), flies
offboard velocity + yaw setpoints (MAVSDK switches to GUIDED or OFFBOARD itself), stops
offboard (LOITER / HOLD) and lands, printing MAVSDK's view at each stage.
"""

from __future__ import annotations

import argparse
import asyncio
import socket
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass, field

with warnings.catch_warnings():  # mavsdk 3.17 warns that its name moves to mavsdk-grpc
    warnings.simplefilter("ignore", FutureWarning)
    from mavsdk import System
    from mavsdk.offboard import OffboardError, VelocityNedYaw


@dataclass
class Session:
    """What MAVSDK reported; ``ok`` when every stage completed."""

    transcript: list[str] = field(default_factory=list)
    flight_modes: list[str] = field(default_factory=list)
    version: str = ""
    relative_alt_m: float | None = None
    north_moved_m: float | None = None
    east_speed_m_s: float | None = None
    ok: bool = False
    sim_log: str = ""


async def first(aiter):
    async for item in aiter:
        return item
    raise RuntimeError("stream ended")


async def fly(address: str, alt_m: float, session: Session, grpc_port: int = 50051) -> Session:
    # Each session its own mavsdk_server port: two on 50051 would talk to each other's drone.
    drone = System(port=grpc_port)
    try:
        return await _fly(drone, address, alt_m, session)
    finally:  # also on a timeout: a mavsdk_server left running can hang the exit
        stop = getattr(drone, "_stop_mavsdk_server", None)
        if stop is not None:
            stop()


async def _fly(drone: System, address: str, alt_m: float, session: Session) -> Session:
    await drone.connect(system_address=address)
    t0 = time.monotonic()

    def say(text: str) -> None:
        line = f"[{time.monotonic() - t0:6.2f} s] {text}"
        session.transcript.append(line)
        print(line, flush=True)

    async def mode(stage: str) -> None:
        m = str(await first(drone.telemetry.flight_mode()))
        session.flight_modes.append(m)
        say(f"{stage}, flight mode: {m}")

    async for state in drone.core.connection_state():
        if state.is_connected:
            say("connected")
            break
    info = await drone.info.get_version()
    session.version = f"{info.flight_sw_major}.{info.flight_sw_minor}.{info.flight_sw_patch}"
    say(f"flight software {session.version}")
    async for health in drone.telemetry.health():
        if health.is_global_position_ok and health.is_home_position_ok:
            say(f"health: {health}")
            break
    home = await first(drone.telemetry.home())
    say(f"home: lat {home.latitude_deg:.6f} lon {home.longitude_deg:.6f}")
    await mode("booted")

    await drone.action.set_takeoff_altitude(alt_m)
    await drone.action.arm()
    say(f"armed: {await first(drone.telemetry.armed())}")
    await drone.action.takeoff()
    await mode("takeoff sent")
    async for pos in drone.telemetry.position():
        if pos.relative_altitude_m >= alt_m - 0.5:
            session.relative_alt_m = pos.relative_altitude_m
            say(f"at altitude: {pos}")
            break
    await asyncio.sleep(0.5)
    await mode(f"landed state {await first(drone.telemetry.landed_state())}")

    await drone.offboard.set_velocity_ned(VelocityNedYaw(5.0, 0.0, 0.0, 0.0))
    try:
        await drone.offboard.start()
    except OffboardError as err:
        say(f"offboard start failed: {err._result.result}")
        return session
    await mode("offboard started")
    n0 = (await first(drone.telemetry.position_velocity_ned())).position.north_m
    await asyncio.sleep(3.0)
    session.north_moved_m = (
        await first(drone.telemetry.position_velocity_ned())
    ).position.north_m - n0
    await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 5.0, 0.0, 90.0))
    await asyncio.sleep(3.0)
    pv = await first(drone.telemetry.position_velocity_ned())
    session.east_speed_m_s = pv.velocity.east_m_s
    say(f"after offboard: moved {session.north_moved_m:.1f} m north, then east; {pv}")
    say(f"attitude: {await first(drone.telemetry.attitude_euler())}")
    await drone.offboard.stop()
    await mode("offboard stopped")
    await drone.action.land()
    await asyncio.sleep(0.5)
    await mode("land sent")
    session.ok = True
    return session


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_session(
    autopilot: str, speedup: float = 5.0, alt_m: float = 50.0, timeout_s: float = 120.0
) -> Session:
    """Start ``mavtrack sim --autopilot AUTOPILOT`` on a free loopback port and fly it."""
    port = free_port()
    sim = subprocess.Popen(
        [sys.executable, "-m", "mavtrack", "sim", "--autopilot", autopilot,
         "--udp", f"127.0.0.1:{port}", "--speedup", str(speedup), "--duration", "3600"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    session = Session()
    try:
        address = f"udpin://127.0.0.1:{port}"
        grpc = free_port(socket.SOCK_STREAM)
        asyncio.run(asyncio.wait_for(fly(address, alt_m, session, grpc), timeout_s))
    except TimeoutError:
        session.transcript.append(f"timed out after {timeout_s} s")
    finally:
        sim.terminate()
        try:
            session.sim_log = sim.communicate(timeout=10)[0]
        except subprocess.TimeoutExpired:
            sim.kill()
            session.sim_log = sim.communicate()[0]
    return session


def main() -> int:
    parser = argparse.ArgumentParser(description="MAVSDK-Python session against mavtrack sim")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--address", default="udpin://0.0.0.0:14540", help="MAVSDK address")
    where.add_argument(
        "--sim", choices=("ardupilot", "px4"), help="start mavtrack sim with this persona"
    )
    parser.add_argument("--alt", type=float, default=50.0)
    parser.add_argument("--speedup", type=float, default=5.0, help="with --sim")
    parser.add_argument("--grpc-port", type=int, default=50051, help="mavsdk_server's port")
    args = parser.parse_args()
    if args.sim:
        s = run_session(args.sim, args.speedup, args.alt)
        print(s.sim_log.strip().splitlines()[-1] if s.sim_log.strip() else "(no sim output)")
    else:
        s = asyncio.run(fly(args.address, args.alt, Session(), args.grpc_port))
    return 0 if s.ok else 1


if __name__ == "__main__":
    sys.exit(main())
