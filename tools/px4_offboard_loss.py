#!/usr/bin/env python3
"""Measure the PX4 persona's offboard-loss reaction over real loopback UDP, at a speedup.

A pymavlink client takes off (AUTO.TAKEOFF, then HOLD), streams 20 Hz (vehicle time)
velocity setpoints, switches to OFFBOARD, then stops the stream. Per trial it reports, in
simulated seconds after the last setpoint: when the vehicle switched out of OFFBOARD, and
when the client first saw the new mode in a HEARTBEAT (1 Hz, so up to 1 s later). Also
the DO_SET_MODE answer to OFFBOARD with no stream running, and the trials in which the
client itself stalled for longer than COM_OF_LOSS_T of vehicle time (at a speedup K, a
wall-clock stall of COM_OF_LOSS_T / K), so the loss fired while it meant to stream.

    python tools/px4_offboard_loss.py --speedup 1 --trials 5
    python tools/px4_offboard_loss.py --speedup 10 --trials 5 --loss-time 2.5
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time

from sim.mavlink.protocol.dialect import mavlink, result_name
from sim.mavlink.protocol.geo import DEFAULT_HOME
from sim.mavlink.protocol.modes import Px4Mode
from sim.mavlink.server import SimConfig
from sim.mavlink.testing import sim_and_client


def wait_sim_time(server, until_s: float, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while server.time_s < until_s:
        if time.monotonic() > deadline:
            raise TimeoutError(f"simulated time stuck at {server.time_s}")
        time.sleep(0.001)


def stream_for(c, server, seconds: float, rate_hz: float = 20.0) -> float:
    """Setpoints at ``rate_hz`` of vehicle time for ``seconds`` of vehicle time; returns
    the longest gap between two sends, in vehicle time (a stalled client shows here)."""
    t = server.time_s
    end = t + seconds
    gap, sent = 0.0, None
    while t < end:
        c.send_velocity(3.0, 0.0, yaw_rad=0.0)
        now = server.time_s
        gap = max(gap, now - sent) if sent is not None else gap
        sent = now
        t += 1.0 / rate_hz
        wait_sim_time(server, t)
        c.drain()
    return gap


def run(speedup: float, trials: int, loss_time_s: float) -> dict:
    config = SimConfig(task="task1", autopilot="px4", speedup=speedup)
    out: dict = {"speedup": speedup, "com_of_loss_t_s": loss_time_s, "trials": []}
    out["lost_during_stream"] = []  # the longest send gap (vehicle s) of each such trial
    with sim_and_client(config) as (server, c):
        assert c.param_set("COM_OF_LOSS_T", loss_time_s) == loss_time_s
        refused = c.set_mode(Px4Mode.OFFBOARD)
        out["offboard_without_stream"] = result_name(refused.result)
        assert c.arm().accepted
        p7 = DEFAULT_HOME.alt_m + 10.0
        assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, p7).accepted
        wait_sim_time(server, server.time_s + 10.0 / 1.5 + 1.0)
        assert server.vehicle.mode == Px4Mode.HOLD
        for _ in range(trials):
            stream_for(c, server, 1.0)
            assert c.set_mode(Px4Mode.OFFBOARD).accepted
            gap = stream_for(c, server, 2.0)
            if server.vehicle.mode != Px4Mode.OFFBOARD:  # the stream itself stalled
                out["lost_during_stream"].append(round(gap, 3))
                assert c.set_mode(Px4Mode.HOLD).accepted
                continue
            seen_at = None
            while seen_at is None:  # the client's view: the first heartbeat not in OFFBOARD
                hb = c.recv("HEARTBEAT", timeout_s=30.0)
                if hb.custom_mode != Px4Mode.OFFBOARD:
                    seen_at = server.time_s  # vehicle time when the client got it
            last = server.vehicle.last_setpoint_s  # read once the stream has surely landed
            seen = seen_at - last
            t_change, mode, reason = server.vehicle.mode_changes[-1]
            out["trials"].append(
                {
                    "switched_s": round(t_change - last, 3),
                    "seen_in_heartbeat_s": round(seen, 3),
                    "longest_send_gap_s": round(gap, 3),
                    "mode": server.persona.mode_name(mode),
                    "reason": reason,
                }
            )
            assert c.set_mode(Px4Mode.HOLD).accepted
    for key in ("switched_s", "seen_in_heartbeat_s"):
        values = [t[key] for t in out["trials"]] or [math.nan]
        out[f"{key}_median"] = statistics.median(values)
        out[f"{key}_max"] = max(values)
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--speedup", type=float, default=10.0)
    p.add_argument("--trials", type=int, default=5)
    p.add_argument("--loss-time", type=float, default=1.0, help="COM_OF_LOSS_T, s")
    args = p.parse_args()
    if not (math.isfinite(args.speedup) and args.speedup > 0 and args.trials > 0):
        p.error("--speedup and --trials must be positive")
    print(json.dumps(run(args.speedup, args.trials, args.loss_time), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
