#!/usr/bin/env python3
"""Fly ``mavtrack sim`` with MAVSDK-Python (the 3.x gRPC API, whose wheel ships
``mavsdk_server``) and print what MAVSDK reports.

MAVSDK is not a project dependency (it pulls grpcio); run this from any environment
that has it, against a simulator pushing to the port MAVSDK listens on:

    mavtrack sim --udp 127.0.0.1:14540 --speedup 5 &
    python tools/mavsdk_session.py --address udpin://0.0.0.0:14540

It connects, waits for health (GPS, home), arms, takes off to 50 m, flies offboard
velocity + yaw setpoints (MAVSDK switches to GUIDED itself), stops offboard (LOITER) and
lands, printing MAVSDK's view at each stage.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import time

from mavsdk import System
from mavsdk.offboard import OffboardError, VelocityNedYaw


async def first(aiter):
    async for item in aiter:
        return item
    raise RuntimeError("stream ended")


async def run(address: str, alt_m: float) -> int:
    drone = System()
    await drone.connect(system_address=address)
    t0 = time.monotonic()

    def say(text: str) -> None:
        print(f"[{time.monotonic() - t0:6.2f} s] {text}", flush=True)

    async for state in drone.core.connection_state():
        if state.is_connected:
            say("connected")
            break
    info = await drone.info.get_identification()
    say(f"identification: {info}")
    async for health in drone.telemetry.health():
        if health.is_global_position_ok and health.is_home_position_ok:
            say(f"health: {health}")
            break
    home = await first(drone.telemetry.home())
    say(f"home: lat {home.latitude_deg:.6f} lon {home.longitude_deg:.6f}")
    say(f"flight mode: {await first(drone.telemetry.flight_mode())}")

    await drone.action.set_takeoff_altitude(alt_m)
    await drone.action.arm()
    say(f"armed: {await first(drone.telemetry.armed())}")
    await drone.action.takeoff()
    say("takeoff sent")
    async for pos in drone.telemetry.position():
        if pos.relative_altitude_m >= alt_m - 0.5:
            say(f"at altitude: {pos}")
            break
    say(f"landed state: {await first(drone.telemetry.landed_state())}")

    await drone.offboard.set_velocity_ned(VelocityNedYaw(5.0, 0.0, 0.0, 0.0))
    try:
        await drone.offboard.start()
    except OffboardError as err:
        say(f"offboard start failed: {err._result.result}")
        return 1
    say(f"offboard started, flight mode: {await first(drone.telemetry.flight_mode())}")
    n0 = (await first(drone.telemetry.position_velocity_ned())).position.north_m
    await asyncio.sleep(3.0)
    await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 5.0, 0.0, 90.0))
    await asyncio.sleep(3.0)
    pv = await first(drone.telemetry.position_velocity_ned())
    say(f"after offboard: moved {pv.position.north_m - n0:.1f} m north; {pv}")
    att = await first(drone.telemetry.attitude_euler())
    say(f"attitude: {att}")
    await drone.offboard.stop()
    say(f"offboard stopped, flight mode: {await first(drone.telemetry.flight_mode())}")
    await drone.action.land()
    say(f"land sent, flight mode: {await first(drone.telemetry.flight_mode())}")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description="MAVSDK-Python session against mavtrack sim")
    parser.add_argument("--address", default="udpin://0.0.0.0:14540")
    parser.add_argument("--alt", type=float, default=50.0)
    args = parser.parse_args()
    return asyncio.run(run(args.address, args.alt))


if __name__ == "__main__":
    sys.exit(main())
