"""Per-datagram UDP input (:mod:`sim.mavlink.protocol.udp_input`) over real loopback UDP:
a datagram that ends inside a would-be frame does not swallow the next real one (it does
in pymavlink's stream parser), several frames in one datagram all arrive, a real frame
behind garbage is salvaged, the pre-filter drops on the header, and the address lock
keeps a stranger's claims and our replies apart."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from pymavlink import mavutil

from sim.mavlink.flood import pool
from sim.mavlink.protocol.client import MavClient
from sim.mavlink.protocol.dialect import mavlink, new_mav

pytestmark = pytest.mark.timeout(30)

VEHICLE = new_mav(1, 1)
TARGET = new_mav(2, 25)


def heartbeat(mav=VEHICLE) -> bytes:
    msg = mav.heartbeat_encode(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 4
    )
    return bytes(msg.pack(mav))


def attitude(mav=VEHICLE, yaw: float = 0.5) -> bytes:
    return bytes(mav.attitude_encode(1000, 0.0, 0.0, yaw, 0.0, 0.0, 0.0).pack(mav))


# A would-be frame: garbage ending in a MAVLink 2 start marker and a length of 40.
TRAP = bytes(30) + bytes([0xFD, 40, 0, 0, 0])


@pytest.fixture
def client():
    c = MavClient("udpin:127.0.0.1:0", 1, 191)
    yield c
    c.close()


@pytest.fixture
def sender():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    yield s
    s.close()


def received(c: MavClient, n: int, timeout_s: float = 2.0) -> list:
    out: list = []
    deadline = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < deadline:
        m = c.conn.recv_match(blocking=True, timeout=0.05)
        if m is not None and m.get_type() != "BAD_DATA":
            out.append(m)
    return out


def test_pymavlink_stream_parser_loses_the_frame_after_a_trap():
    """The cause of issue 18 §2, shown on pymavlink itself."""
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0")
    conn.mav = new_mav(1, 191)
    conn.first_byte = False
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        port = conn.port.getsockname()[1]
        for data in (TRAP, heartbeat()):
            s.sendto(data, ("127.0.0.1", port))
        time.sleep(0.05)
        got = [conn.recv_match(blocking=False) for _ in range(5)]
        assert "HEARTBEAT" not in [m.get_type() for m in got if m is not None]
    finally:
        s.close()
        conn.close()


def test_a_trap_does_not_swallow_the_next_datagram(client, sender):
    for data in (TRAP, heartbeat(), TRAP, attitude()):
        sender.sendto(data, ("127.0.0.1", client.local_port))
    got = received(client, 2)
    assert [m.get_type() for m in got] == ["HEARTBEAT", "ATTITUDE"]
    c = client.input.counts
    assert c["garbage_datagrams"] == 2 and c["messages"] == 2 and c["datagrams"] == 4


def test_several_frames_in_one_datagram_and_a_frame_behind_garbage(client, sender):
    sender.sendto(
        heartbeat() + attitude(yaw=0.25) + attitude(TARGET), ("127.0.0.1", client.local_port)
    )
    sender.sendto(b"\x01\x02garbage" + attitude(yaw=0.75), ("127.0.0.1", client.local_port))
    got = received(client, 4)
    assert [(m.get_type(), m.get_srcSystem()) for m in got] == [
        ("HEARTBEAT", 1), ("ATTITUDE", 1), ("ATTITUDE", 2), ("ATTITUDE", 1)
    ]  # fmt: skip
    assert got[-1].yaw == pytest.approx(0.75)
    assert client.input.counts["garbage_datagrams"] == 1


def test_every_real_message_survives_a_thousand_random_datagrams(client, sender):
    junk = pool("random", seed=1)[:1000]
    for i, data in enumerate(junk):
        sender.sendto(data, ("127.0.0.1", client.local_port))
        if i % 10 == 9:
            sender.sendto(attitude(yaw=i / 1000), ("127.0.0.1", client.local_port))
    got = [m for m in received(client, 100, 5.0) if m.get_srcSystem() == 1]
    assert len(got) == 100
    assert client.input.counts["datagrams"] == 1100


def test_pre_filter_drops_on_the_header(client, sender):
    client.input.accept = lambda sysid, _c, msgid: sysid == 1 and msgid == 30
    framed = pool("framed", seed=2)[:200]  # other systems; a quarter claim sysid 1 (bad CRC)
    for data in [*framed, attitude(), heartbeat()]:
        sender.sendto(data, ("127.0.0.1", client.local_port))
    got = received(client, 1)
    assert [m.get_type() for m in got] == ["ATTITUDE"]
    time.sleep(0.05)
    client.poll()
    c = client.input.counts
    assert c["messages"] == 1 and c["filtered"] + c["bad_crc"] == 201 and c["bad_crc"] > 0


def test_lock_sends_only_to_the_vehicle_and_drops_a_strangers_claims(client, sender):
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    stranger.settimeout(0.2)
    seen: list = []
    client.input.on_foreign = lambda addr, sysid, compid: seen.append((addr, sysid, compid))
    try:
        port = client.local_port
        sender.sendto(heartbeat(), ("127.0.0.1", port))
        stranger.sendto(heartbeat(new_mav(7, 1)), ("127.0.0.1", port))  # another system
        hb = client.wait_vehicle(2.0)
        assert hb.get_srcSystem() == 1
        client.input.lock(hb._sender, 1)
        for _ in range(3):  # claims to be the vehicle, from elsewhere
            stranger.sendto(heartbeat(), ("127.0.0.1", port))
        stranger.sendto(attitude(TARGET), ("127.0.0.1", port))  # not a claim: delivered
        got = received(client, 2)
        assert [(m.get_type(), m.get_srcSystem()) for m in got] == [
            ("HEARTBEAT", 7),
            ("ATTITUDE", 2),
        ]
        assert client.input.counts["foreign_address"] == 3
        assert seen == [(stranger.getsockname(), 1, 1)]  # warned once
        client.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, 0, 0, 0, 0)
        sender.settimeout(1.0)
        assert np.frombuffer(sender.recv(1000)[:1], np.uint8)[0] == 0xFD  # the vehicle hears us
        with pytest.raises(socket.timeout):
            stranger.recv(1000)  # the stranger does not
    finally:
        stranger.close()
