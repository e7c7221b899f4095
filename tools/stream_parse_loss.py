#!/usr/bin/env python3
"""How many real messages pymavlink's UDP stream parser loses to random datagrams, against
a per-datagram parse (issue 18 §2's hypothesis, measured).

Over real loopback UDP, N vehicle HEARTBEATs are sent, each after K random datagrams
(1 to 280 random bytes, :func:`sim.mavlink.flood.random_pool`). The receiver is either
pymavlink's ``mavudp`` (``recv_match``, one stream parser across datagrams, as
``mavtrack fly`` had it) or :class:`sim.mavlink.protocol.udp_input.DatagramInput` (each
datagram parsed on its own); it reads everything after each heartbeat, so nothing is
lost to a full socket buffer. Printed: the heartbeats each one decoded.

    python tools/stream_parse_loss.py              # K = 0, 1, 3, 10; N = 2000
"""

from __future__ import annotations

import argparse
import select
import socket
import sys

import numpy as np
from pymavlink import mavutil

from sim.mavlink.flood import random_pool
from sim.mavlink.protocol.dialect import mavlink, new_mav
from sim.mavlink.protocol.udp_input import DatagramInput


def heartbeat(mav) -> bytes:
    msg = mav.heartbeat_encode(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 4
    )
    return bytes(msg.pack(mav))


def count(k: int, n: int, per_datagram: bool, seed: int) -> int:
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=1, source_component=191)
    conn.mav = new_mav(1, 191)
    conn.mav.file = conn
    conn.first_byte = False
    conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    if per_datagram:
        DatagramInput(conn)
    dest = ("127.0.0.1", conn.port.getsockname()[1])
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    junk = random_pool(np.random.default_rng(seed))
    vehicle = new_mav(1, 1)
    got = j = 0

    def drain() -> None:
        nonlocal got
        while True:
            m = conn.recv_match(blocking=False)
            if m is None:
                # the stream parser may still hold complete frames behind a partial one
                if not select.select([conn.port], [], [], 0.001)[0]:
                    m = conn.recv_match(blocking=False)
                    if m is None:
                        return
                else:
                    continue
            if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1:
                got += 1

    try:
        for _ in range(n):
            for _ in range(k):
                tx.sendto(junk[j % len(junk)], dest)
                j += 1
            tx.sendto(heartbeat(vehicle), dest)
            drain()
    finally:
        tx.close()
        conn.close()
    return got


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--k", default="0,1,3,10", help="random datagrams before each heartbeat")
    p.add_argument("-n", type=int, default=2000, help="heartbeats per row (default 2000)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    print("| random datagrams before each heartbeat | pymavlink stream parser | per-datagram |")
    print("|---|---|---|")
    for k in (int(x) for x in args.k.split(",")):
        a = count(k, args.n, False, args.seed)
        b = count(k, args.n, True, args.seed)
        print(f"| {k} | {a} of {args.n} ({100 * a / args.n:.1f} %) | "
              f"{b} of {args.n} ({100 * b / args.n:.1f} %) |")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
