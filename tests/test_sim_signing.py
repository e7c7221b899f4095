"""MAVLink 2 signing: signed commands are obeyed, unsigned and wrongly signed ones are
rejected and counted, and everything the simulator sends is signed."""

from __future__ import annotations

import dataclasses
import time

import pytest

from sim.mavlink.client import ClientTimeout, VehicleClient
from sim.mavlink.protocol.dialect import mavlink
from sim.mavlink.protocol.modes import CopterMode
from sim.mavlink.server import SimConfig, SimServer
from sim.mavlink.testing import SimThread

pytestmark = pytest.mark.timeout(60)

KEY = bytes(range(32))
WRONG = bytes(32)


def test_signing_rejects_unsigned_and_wrongly_signed_commands():
    # Distinct GCS ids: the vehicle pushes every ACK to every client, and only an ACK
    # addressed to a client counts as the answer to its command.
    good = VehicleClient("udpin:127.0.0.1:0", source_system=250, signing_key=KEY)
    plain = VehicleClient("udpin:127.0.0.1:0", source_system=251)
    wrong = VehicleClient("udpin:127.0.0.1:0", source_system=252, signing_key=WRONG)
    cfg = SimConfig(
        task="task1",
        lockstep=True,
        signing_key=KEY,
        push=[("127.0.0.1", cl.local_port) for cl in (good, plain, wrong)],
    )
    server = SimServer(cfg)
    runner = SimThread(server).start()
    try:
        hb = good.wait_vehicle()
        assert hb.get_signed()  # verified with the key
        assert hb._header.incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED
        assert good.set_mode(CopterMode.GUIDED).accepted

        plain.wait_vehicle()  # it can listen (pymavlink without a key does not verify)
        for client in (plain, wrong):
            client.drain()
            with pytest.raises(ClientTimeout):  # no ACK: rejected before it was handled
                if client is plain:
                    client.command(mavlink.MAV_CMD_DO_SET_MODE, 1, CopterMode.LOITER, timeout_s=0.5)
                else:
                    client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=0.5)
        # The server thread counts them when it gets to them: poll, since a loaded
        # machine may delay it past the clients' 0.5 s.
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not (
            server.events.counts["unsigned"] >= 1 and server.events.counts["bad_signature"] >= 1
        ):
            time.sleep(0.05)
        assert server.events.counts["unsigned"] >= 1
        assert server.events.counts["bad_signature"] >= 1
        assert server.vehicle.mode == CopterMode.GUIDED and not server.vehicle.armed

        # every message the simulator sent carried a signature
        plain.drain()
        assert good.step(50).accepted
        seen = 0
        while (m := plain.conn.recv_match(blocking=True, timeout=0.3)) is not None:
            assert m._header.incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED, m.get_type()
            seen += 1
        assert seen > 5
        assert good.arm().accepted and server.vehicle.armed
    finally:
        runner.stop()
        for client in (good, plain, wrong):
            client.close()


def test_signing_key_must_be_32_bytes():
    from sim.mavlink.protocol.dialect import parse_signing_key

    assert parse_signing_key("00" * 32) == bytes(32)
    for bad in ("00" * 31, "zz" * 32, ""):
        with pytest.raises(ValueError):
            parse_signing_key(bad)
    assert dataclasses.replace(SimConfig(), signing_key=KEY).signing_key == KEY
