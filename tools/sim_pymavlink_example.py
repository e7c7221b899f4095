#!/usr/bin/env python3
"""A plain pymavlink script against ``mavtrack sim``: arm, take off, fly by velocity
setpoints, read the target. Nothing from mavtrack is imported.

    mavtrack sim --udp 127.0.0.1:14550 &        # the simulator pushes to 14550
    python tools/sim_pymavlink_example.py        # listens on 14550

Timing follows the simulator's clock (``time_boot_ms``), so it works at any --speedup.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

GUIDED = 4
VELOCITY_YAW_MASK = 0x09C7  # 2503: use vx, vy, vz and yaw


def recv(conn, kind: str, sysid: int = 1, timeout_s: float = 10.0, cond=None):
    """The next ``kind`` message from ``sysid`` (pymavlink does not filter by system)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = conn.recv_match(type=kind, blocking=True, timeout=0.2)
        if m is not None and m.get_srcSystem() == sysid and (cond is None or cond(m)):
            return m
    sys.exit(f"timed out waiting for {kind} from system {sysid}")


def command(conn, cmd: int, *params: float) -> None:
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(1, 1, cmd, 0, *p)
    ack = recv(conn, "COMMAND_ACK", cond=lambda m: m.command == cmd)
    name = mavutil.mavlink.enums["MAV_CMD"][cmd].name
    result = mavutil.mavlink.enums["MAV_RESULT"][ack.result].name
    print(f"{name}: {result}")
    if ack.result != mavutil.mavlink.MAV_RESULT_ACCEPTED:
        sys.exit(1)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", default="udpin:127.0.0.1:14550")
    parser.add_argument("--alt", type=float, default=50.0)
    parser.add_argument("--fly-s", type=float, default=20.0, help="simulated seconds to fly")
    args = parser.parse_args()

    conn = mavutil.mavlink_connection(args.connect, source_system=255, source_component=190)
    hb = recv(conn, "HEARTBEAT", cond=lambda m: m.get_srcComponent() == 1)
    print(f"vehicle: system 1, type {hb.type}, autopilot {hb.autopilot}, mode {hb.custom_mode}")

    command(conn, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED)
    command(conn, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    command(conn, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, args.alt)
    pos = recv(conn, "GLOBAL_POSITION_INT", timeout_s=120,
               cond=lambda m: m.relative_alt >= args.alt * 1000 - 10)  # fmt: skip
    print(f"at {pos.relative_alt / 1000:.1f} m after {pos.time_boot_ms / 1000:.1f} s")

    t_end = pos.time_boot_ms + args.fly_s * 1000
    while pos.time_boot_ms < t_end:  # 8 m/s on a course that swings +-30 degrees
        yaw = math.radians(30) * math.sin(pos.time_boot_ms / 5000)
        conn.mav.set_position_target_local_ned_send(
            0, 1, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED, VELOCITY_YAW_MASK,
            0, 0, 0, 8 * math.cos(yaw), 8 * math.sin(yaw), 0, 0, 0, 0, yaw, 0,
        )  # fmt: skip
        pos = recv(conn, "GLOBAL_POSITION_INT")
    lp = recv(conn, "LOCAL_POSITION_NED")
    print(f"vehicle: N {lp.x:.1f} m E {lp.y:.1f} m, {math.hypot(lp.vx, lp.vy):.1f} m/s")

    tgt = recv(conn, "GLOBAL_POSITION_INT", sysid=2)
    ft = recv(conn, "FOLLOW_TARGET", sysid=2)
    print(
        f"target (system 2): lat {tgt.lat / 1e7:.7f} lon {tgt.lon / 1e7:.7f}, "
        f"{math.hypot(ft.vel[0], ft.vel[1]):.2f} m/s, heading {tgt.hdg / 100:.0f} deg"
    )
    command(conn, mavutil.mavlink.MAV_CMD_NAV_LAND)
    return 0


if __name__ == "__main__":
    sys.exit(main())
