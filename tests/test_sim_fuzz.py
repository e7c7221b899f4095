"""Thousands of random and mutated datagrams: the simulator counts them and keeps serving."""

from __future__ import annotations

import dataclasses
import math
import random
import socket
import struct

import numpy as np
import pytest

from sim.mavlink.protocol.dialect import mavlink, new_mav
from sim.mavlink.protocol.modes import CopterMode
from sim.mavlink.server import MAV_CMD_STEP, SimConfig
from sim.mavlink.testing import sim_and_client

pytestmark = pytest.mark.timeout(90)

SPECIAL = [float("nan"), float("inf"), -float("inf"), 1e38, -1e38, 0.0, -0.0, 1e-45]
COMMANDS = [0, 16, 20, 21, 22, 115, 176, 178, 183, 241, 400, 510, 511, 512, 520, 2500, 65535]
FRAMES = [0, 1, 3, 5, 6, 7, 8, 9, 12, 21, 255]
MASKS = [2503, 1479, 3527, 4039, 0, 0xFFFF, 0x0DF8, 2503 & ~0x0008]


def number(rng: random.Random) -> float:
    return rng.choice(SPECIAL) if rng.random() < 0.3 else rng.uniform(-1e4, 1e4)


def valid_message(mav, rng: random.Random):
    """A well-formed message of a kind the vehicle handles, with hostile field values."""
    kind = rng.randrange(7)
    if kind == 0:
        cmd = rng.choice(COMMANDS)
        return mav.command_long_encode(1, 1, cmd, 0, *[number(rng) for _ in range(7)])
    if kind == 1:
        cmd = rng.choice(COMMANDS)
        p = [number(rng) for _ in range(5)]
        x, y = rng.randrange(-(2**31), 2**31), rng.randrange(-(2**31), 2**31)
        return mav.command_int_encode(1, 1, rng.choice(FRAMES), cmd, 0, 0, *p[:4], x, y, p[4])
    if kind == 2:
        vals = [number(rng) for _ in range(11)]
        return mav.set_position_target_local_ned_encode(
            0, 1, 1, rng.choice(FRAMES), rng.choice(MASKS), *vals
        )
    if kind == 3:
        name = rng.choice([b"GUID_TIMEOUT", b"LIM_SPEED_MAX", b"SR0_POSITION", b"NOPE", b""])
        return mav.param_set_encode(1, 1, name, number(rng), mavlink.MAV_PARAM_TYPE_REAL32)
    if kind == 4:
        return mav.param_request_read_encode(1, 1, b"x" * rng.randrange(17), rng.randrange(-5, 40))
    if kind == 5:
        return mav.request_data_stream_encode(
            1, 1, rng.randrange(256), rng.randrange(65536), rng.randrange(2)
        )
    return mav.mission_request_list_encode(1, 1, rng.randrange(256))


def unknown_msgid_frame(rng: random.Random) -> bytes:
    """A MAVLink 2 frame whose message id no dialect defines."""
    payload = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40)))
    msgid = rng.randrange(60000, 2**24)
    header = struct.pack(
        "<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, 255, 190, msgid & 0xFFFF, msgid >> 16
    )
    return header + payload + b"\x00\x00"


def corpus(n: int, seed: int = 7) -> list[bytes]:
    rng = random.Random(seed)
    mav = new_mav(255, 190)
    out: list[bytes] = []
    while len(out) < n:
        r = rng.random()
        if r < 0.2:
            out.append(bytes(rng.randrange(256) for _ in range(rng.randrange(0, 300))))
            continue
        frame = bytearray(valid_message(mav, rng).pack(mav))
        if r < 0.35:
            out.append(bytes(frame))  # valid frame, hostile values
        elif r < 0.55:
            for _ in range(rng.randrange(1, 4)):  # bit flips: bad CRC, bad lengths, ...
                frame[rng.randrange(len(frame))] ^= 1 << rng.randrange(8)
            out.append(bytes(frame))
        elif r < 0.7:
            out.append(bytes(frame[: rng.randrange(1, len(frame))]))  # truncated
        elif r < 0.8:
            out.append(unknown_msgid_frame(rng))
        elif r < 0.9:  # several frames, one truncated, in one datagram
            other = valid_message(mav, rng).pack(mav)
            out.append(bytes(frame[: rng.randrange(1, len(frame))]) + bytes(other))
        else:
            junk = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 20)))
            out.append(junk + bytes(frame) + junk)
    return out


def test_fuzzed_datagrams_are_counted_and_the_sim_keeps_serving():
    packets = corpus(6000)
    with sim_and_client(SimConfig(task="task1", lockstep=True)) as (srv, c):
        assert c.set_mode(CopterMode.GUIDED).accepted and c.arm().accepted
        assert c.takeoff(50).accepted
        c.step(1000)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        addr = srv.link.push_local
        sent = 0
        try:
            # Batches of 50 with a round trip each: a burst beyond the kernel's UDP receive
            # buffer (~200 kB) would be dropped before the simulator could count it.
            for i in range(0, len(packets), 50):
                for pkt in packets[i : i + 50]:
                    sock.sendto(pkt, addr)
                    sent += 1
                assert c.step(1, timeout_s=5).accepted  # STEP: a command the corpus never sends
        finally:
            sock.close()
        counts = srv.events.counts
        for kind in (
            "garbage",
            "bad_crc",
            "truncated",
            "unknown_msgid",
            "setpoint_nonfinite",
            "setpoint_unknown_frame",
            "setpoint_unsupported_mask",
            "command_unsupported",
            "param_rejected",
        ):
            assert counts[kind] > 0, kind
        assert "handler_error" not in counts and "command_error" not in counts
        assert srv.datagrams_in >= sent  # nothing lost on loopback (plus the client's own)
        # It still answers, and flies: no NaN ever reached the state.
        c.drain()
        assert c.set_mode(CopterMode.GUIDED).accepted
        assert np.all(np.isfinite(srv.vehicle.state)) and math.isfinite(srv.vehicle.alt_m)
        assert c.command(MAV_CMD_STEP, 50).accepted
        assert c.latest("HEARTBEAT") is not None
        print(f"fuzz: {sent} datagrams; events: {dict(sorted(counts.items()))}")


def test_fuzz_in_real_time_mode_keeps_heartbeating():
    packets = corpus(1500, seed=11)
    with sim_and_client(
        dataclasses.replace(SimConfig(task="cv"), speedup=20.0, lockstep=False)
    ) as (srv, c):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for pkt in packets:
                sock.sendto(pkt, srv.link.push_local)
        finally:
            sock.close()
        c.drain()
        c.recv("HEARTBEAT", timeout_s=2.0)  # 20 Hz of heartbeats at 20x
        # GET_HOME_POSITION: a command the corpus never sends, so its ACK is ours
        assert c.command(mavlink.MAV_CMD_GET_HOME_POSITION).accepted
        assert c.recv("HOME_POSITION").latitude == round(srv.config.home.lat_deg * 1e7)
