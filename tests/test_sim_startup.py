"""The cold start (issue 16 §1.9): simulated time starts with the loop, and commands are
answered between physics ticks, also while a starved simulator catches up."""

from __future__ import annotations

import dataclasses
import time

import pytest

from sim.mavlink.client import VehicleClient
from sim.mavlink.protocol.dialect import mavlink
from sim.mavlink.server import SimConfig, SimServer
from sim.mavlink.testing import SimThread

pytestmark = pytest.mark.timeout(60)

REALTIME = SimConfig(task="task1", speedup=20.0)


def _started(server: SimServer, client: VehicleClient) -> SimThread:
    runner = SimThread(server).start()
    client.wait_vehicle(timeout_s=10.0)
    return runner


def test_simulated_time_starts_when_the_loop_does_not_when_the_server_is_built():
    """A server built, then left 0.5 s before its loop runs (a cold start's imports and
    setup), starts at simulated time 0 as SITL does, instead of 10 s behind at 20x with a
    backlog to catch up while the GCS's first commands wait."""
    client = VehicleClient("udpin:127.0.0.1:0")
    server = SimServer(dataclasses.replace(REALTIME, push=[("127.0.0.1", client.local_port)]))
    time.sleep(0.5)
    runner = _started(server, client)
    try:
        first = client.latest("HEARTBEAT")
        assert first is not None
    finally:
        summary = runner.stop()
        client.close()
    assert summary.clock_slipped_s < 2.0  # 9.8 s if the clock had started at build time


def test_commands_are_answered_within_a_tick_while_the_loop_catches_up():
    """ArduPilot's scheduler reads its links every main loop (``GCS::update_receive``), so
    a command is answered within one loop whatever the telemetry load. Here every
    physics tick costs 4 ms wall at 20x (each needs 1 ms): the server is always behind,
    and still each SET_MESSAGE_INTERVAL is ACKed within a few ticks of arriving."""
    client = VehicleClient("udpin:127.0.0.1:0")
    server = SimServer(dataclasses.replace(REALTIME, push=[("127.0.0.1", client.local_port)]))
    tick = server.tick

    def slow_tick() -> None:
        time.sleep(0.004)
        tick()

    server.tick = slow_tick  # type: ignore[method-assign]
    runner = _started(server, client)
    try:
        spans = []
        for _ in range(10):
            before = server.ticks
            ack = client.command(
                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                float(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT),
                100_000.0,
                timeout_s=5.0,
            )
            assert ack.accepted
            spans.append(server.ticks - before)
    finally:
        summary = runner.stop()
        client.close()
    assert summary.clock_slipped_s > 0.0  # it was behind
    assert max(spans) <= 3, spans  # read between every two ticks (a batch was 10)
