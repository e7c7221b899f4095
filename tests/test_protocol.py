"""The protocol facts both MAVLink sides share, and the vehicle-filtering client."""

from __future__ import annotations

import subprocess
import sys
import threading

import pytest

from sim.mavlink.protocol.client import ClientTimeout, MavClient
from sim.mavlink.protocol.dialect import mavlink, new_mav
from sim.mavlink.protocol.ids import ONBOARD_COMPID
from sim.mavlink.protocol.modes import (
    ARDUPILOT_MODES,
    PX4_MODES,
    Autopilot,
    CopterMode,
    px4_custom_mode,
)


def test_px4_custom_mode_packing_matches_mavsdk():
    assert PX4_MODES.offboard == 6 << 16 == 393216
    assert PX4_MODES.name(PX4_MODES.hold) == "HOLD"
    assert PX4_MODES.set_mode_params(PX4_MODES.hold) == (1.0, 4.0, 3.0)
    assert PX4_MODES.from_set_mode_params(4.0, 3.0) == px4_custom_mode(4, 3)
    assert ARDUPILOT_MODES.set_mode_params(CopterMode.GUIDED) == (1.0, 4.0, 0.0)
    assert ARDUPILOT_MODES.parse("loiter") == CopterMode.LOITER
    assert ARDUPILOT_MODES.name(42) == "MODE(42)"
    with pytest.raises(ValueError, match="unknown px4 mode"):
        PX4_MODES.parse("GUIDED")
    assert Autopilot.from_heartbeat(mavlink.MAV_AUTOPILOT_PX4) is Autopilot.PX4
    with pytest.raises(ValueError, match="unsupported autopilot"):
        Autopilot.from_heartbeat(mavlink.MAV_AUTOPILOT_INVALID)


def test_importing_the_client_sets_no_environment_or_global_dialect():
    code = (
        "import os; import sim.mavlink.protocol.client as c; from pymavlink import mavutil;"
        "print('MAVLINK20' in os.environ, mavutil.mavlink.WIRE_PROTOCOL_VERSION)"
    )
    env = {k: v for k, v in __import__("os").environ.items() if k not in ("MAVLINK20", "MAVLINK09")}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    assert out.stdout.split() == ["False", "1.0"]


class FakeAutopilot(threading.Thread):
    """A bare pymavlink peer at sysid 7 that heartbeats, reports ATTITUDE and ACKs."""

    def __init__(self, port: int, sysid: int = 7) -> None:
        super().__init__(daemon=True)
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}")
        self.conn.mav = new_mav(sysid, 1)
        self.conn.mav.file = self.conn
        self.conn.first_byte = False
        self.target = new_mav(2, 25)  # a target-like system that must be ignored
        self.target.file = self.conn
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            self.target.heartbeat_send(mavlink.MAV_TYPE_GROUND_ROVER, 0, 0, 0, 0)
            self.target.attitude_send(0, 9.0, 9.0, 9.0, 0, 0, 0)
            self.conn.mav.heartbeat_send(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 3
            )
            self.conn.mav.attitude_send(0, 0.1, 0.2, 0.3, 0, 0, 0)
            msg = self.conn.recv_match(type="COMMAND_LONG", blocking=True, timeout=0.05)
            if msg is not None:
                self.conn.mav.command_ack_send(
                    msg.command, 0, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
                )


def test_client_follows_a_vehicle_whose_sysid_is_not_1():
    client = MavClient("udpin:127.0.0.1:0", source_system=7, source_component=ONBOARD_COMPID)
    peer = FakeAutopilot(client.local_port)
    peer.start()
    try:
        hb = client.wait_vehicle(timeout_s=5.0)
        assert hb.get_srcSystem() == 7 and client.vehicle_sysid == 7
        att = client.recv("ATTITUDE", timeout_s=2.0)
        assert att.get_srcSystem() == 7 and att.roll == pytest.approx(0.1)
        assert client.latest("ATTITUDE").yaw == pytest.approx(0.3)
        assert client.latest("ATTITUDE", 2).roll == pytest.approx(9.0)
        assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=3.0).accepted
    finally:
        peer.stop.set()
        peer.join(2.0)
        client.close()


def test_fixed_vehicle_sysid_ignores_other_autopilots():
    client = MavClient(
        "udpin:127.0.0.1:0", source_system=3, source_component=ONBOARD_COMPID, vehicle_sysid=3
    )
    peer = FakeAutopilot(client.local_port, sysid=7)
    peer.start()
    try:
        with pytest.raises(ClientTimeout):
            client.wait_vehicle(timeout_s=1.0)
    finally:
        peer.stop.set()
        peer.join(2.0)
        client.close()
