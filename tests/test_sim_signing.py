"""MAVLink 2 signing: signed commands are obeyed, unsigned and wrongly signed ones are
rejected and counted, and everything the simulator sends is signed."""

from __future__ import annotations

import dataclasses
import time

import pytest

from sim.mavlink.client import VehicleClient
from sim.mavlink.protocol.dialect import mavlink
from sim.mavlink.protocol.modes import CopterMode
from sim.mavlink.server import SimConfig, SimServer
from sim.mavlink.testing import SimThread

pytestmark = pytest.mark.timeout(60)

KEY = bytes(range(32))
WRONG = bytes(32)


def _wait_until(condition, what: str, timeout_s: float = 20.0) -> None:
    """Bounded wait for the server thread to get to the datagrams (a loaded machine may
    delay it); the bound only turns a hang into a failure."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"{what} not seen in {timeout_s} s")
        time.sleep(0.01)


def test_signing_rejects_unsigned_and_wrongly_signed_commands():
    # Distinct GCS ids: the vehicle pushes every ACK to every client, and an ACK names
    # the GCS it answers in target_system.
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
    counts = server.events.counts
    try:
        hb = good.wait_vehicle()
        assert hb.get_signed()  # verified with the key
        assert hb._header.incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED
        assert good.set_mode(CopterMode.GUIDED).accepted

        plain.wait_vehicle()  # it can listen (pymavlink without a key does not verify)
        plain.drain()
        # `wrong` cannot verify what it hears, but a udpin link learns where to send from
        # any datagram: read until it has.
        _wait_until(lambda: wrong.drain() >= 0 and bool(wrong.conn.clients), "a datagram")
        unsigned0, bad0 = counts["unsigned"], counts["bad_signature"]
        # Sent without waiting: a rejected command has no ACK to wait for.
        plain.send_command(mavlink.MAV_CMD_DO_SET_MODE, 1, CopterMode.LOITER)
        _wait_until(lambda: counts["unsigned"] == unsigned0 + 1, "the unsigned command's rejection")
        wrong.send_command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        _wait_until(lambda: counts["bad_signature"] == bad0 + 1, "the bad signature's rejection")
        # Both were dropped, not obeyed ...
        assert server.vehicle.mode == CopterMode.GUIDED and not server.vehicle.armed
        # ... and not answered: the ACK of a later signed command is pushed after any ACK
        # of theirs would have been, and `plain` hears every ACK (it does not verify).
        assert good.set_mode(CopterMode.GUIDED).accepted
        acks: list = []
        plain.recv("COMMAND_ACK", 5.0, condition=lambda m: acks.append(m) or m.target_system == 250)
        assert [m.target_system for m in acks if m.target_system != 250] == []

        # every message the simulator sent carried a signature
        plain.drain()
        assert good.step(50).accepted
        seen = 0
        while (m := plain.conn.recv_match(blocking=True, timeout=0.3)) is not None:
            assert m._header.incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED, m.get_type()
            seen += 1
        assert seen > 5
        assert good.arm().accepted and server.vehicle.armed
        assert counts["unsigned"] == unsigned0 + 1 and counts["bad_signature"] == bad0 + 1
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
