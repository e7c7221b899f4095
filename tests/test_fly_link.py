"""Who ``mavtrack fly`` listens to and talks to, over real loopback UDP (issue 18 §3,
issue 16 §1.7): once it has chosen its vehicle it sends only to the vehicle's address, a
stranger claiming the vehicle's system id is dropped (and warned about once), and cannot
keep a lost vehicle "alive"; with ``--signing-key`` it flies a signing vehicle, without it
it fails at once with an error that names the flag (a signing ArduPilot drops unsigned
messages silently on every link but USB: ``libraries/GCS_MAVLink/GCS_Signing.cpp``,
``accept_unsigned_callback``; ``mavtrack sim --signing-key`` does the same)."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time

import pytest
from fly_harness import SETPOINT, Fault, Flight, events, header

from mavtrack.cli import main
from sim.mavlink.protocol.dialect import mavlink, new_mav
from sim.mavlink.protocol.modes import CopterMode

pytestmark = pytest.mark.timeout(120)

SPEEDUP = float(os.environ.get("MAVTRACK_FLY_TEST_SPEEDUP", "10"))
KEY = bytes(range(32)).hex()
WRONG = bytes(32).hex()
COMMON = ("--takeoff", "--alt", "10", "-q")


class Stranger(threading.Thread):
    """Another program on another port: sends HEARTBEATs claiming to be vehicle 1/1 (armed,
    GUIDED) to the controller's port every 20 ms wall, and counts what comes back."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.02)
        self.dest = ("127.0.0.1", port)
        self.mav = new_mav(1, 1)
        self.sent = self.received = 0
        self.go = threading.Event()
        self.stop = threading.Event()

    def run(self) -> None:
        armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        while not self.stop.is_set():
            if self.go.is_set():
                hb = self.mav.heartbeat_encode(
                    mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, armed,
                    int(CopterMode.GUIDED), mavlink.MAV_STATE_ACTIVE,
                )  # fmt: skip
                self.sock.sendto(hb.pack(self.mav), self.dest)
                self.sent += 1
            try:
                while self.sock.recv(65535):
                    self.received += 1
            except (TimeoutError, BlockingIOError):
                pass
            except OSError:
                time.sleep(0.02)

    def close(self) -> None:
        self.stop.set()
        self.join(2)
        self.sock.close()


def test_a_stranger_hears_nothing_and_cannot_keep_a_lost_vehicle_alive():
    """The vehicle's heartbeats stop 3 s into tracking while a stranger on another port
    heartbeats as vehicle 1/1 all along: fly sends the stranger nothing, drops and counts
    its claims with one warning, and ends on the heartbeat loss (exit 3)."""
    fl = Flight(speedup=SPEEDUP)
    stranger = Stranger(fl.ctl_port)
    stranger.start()
    try:
        fl.proxy.faults.append(Fault("heartbeat", 3.0))
        fl.start_fly(*COMMON, "--steps", "60")
        fl.proxy.wait_tracking(0.5)
        stranger.go.set()
        code, data, err = fl.wait_fly()
        assert code == 3, (data.get("flights", [{}])[0].get("reason"), err[-2000:])
        flight = data["flights"][0]
        assert "heartbeat lost" in flight["reason"]
        assert stranger.sent > 10 and stranger.received == 0
        link = flight["link"]
        assert link["foreign_address"] > 0 and link["locked_to"] is not None
        warned = [e for e in events(data, "link") if "claiming vehicle sysid 1" in e["text"]]
        assert len(warned) == 1 and warned[0]["level"] == "WARN"
    finally:
        stranger.close()
        fl.close()


def test_fly_with_the_key_flies_a_signing_vehicle():
    out = subprocess.run(
        [sys.executable, "-m", "mavtrack", "fly", "--sim", "--signing-key", KEY, "--steps",
         "5", "--alt", "10", "--json", "-q"],
        capture_output=True, text=True, timeout=90,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    flight = json.loads(out.stdout)["flights"][0]
    assert flight["steps"] == 5 and flight["link"]["vehicle_signs"] and flight["link"]["signing"]
    assert "unsigned" not in flight["sim"] and "bad_signature" not in flight["sim"]


def test_fly_without_the_key_fails_fast_naming_it():
    fl = Flight(speedup=SPEEDUP, sim_args=["--signing-key", KEY])
    try:
        start = time.monotonic()
        fl.start_fly(*COMMON, "--steps", "5")
        code, _, err = fl.wait_fly(timeout=60)
        assert code == 1 and time.monotonic() - start < 30
        assert "signs its messages" in err and "--signing-key" in err, err
        # it stopped before commanding anything: no arming, no mode change was sent
        sent = {s.command for s in fl.proxy.sent if s.kind == "command"}
        assert sent == {mavlink.MAV_CMD_REQUEST_MESSAGE}
        assert fl.stop_sim()["events"].get("unsigned", 0) >= 1  # the vehicle dropped them
    finally:
        fl.close()


def test_a_wrong_key_is_named_as_such(capsys):
    fl = Flight(speedup=SPEEDUP, sim_args=["--signing-key", KEY])
    try:
        fl.start_fly(*COMMON, "--signing-key", WRONG, "--connect-timeout", "1.5")
        code, _, err = fl.wait_fly(timeout=60)
        assert code == 1 and "signature does not match --signing-key" in err, err
    finally:
        fl.close()
    assert main(["fly", "--signing-key", "abcd"]) == 2
    assert "32 bytes" in capsys.readouterr().err


def test_a_vehicle_that_ignores_our_setpoints_is_warned_about():
    """Commands get through, setpoints do not (the proxy drops them, as a signing vehicle
    drops unsigned ones): fly warns once, 10 s of vehicle time into tracking, that the
    vehicle does not follow them."""
    fl = Flight(speedup=SPEEDUP)
    forward = fl.proxy._from_controller

    def drop_setpoints(data: bytes) -> None:
        h = header(data)
        if h is None or h[2] != SETPOINT:
            forward(data)

    fl.proxy._from_controller = drop_setpoints
    try:
        fl.start_fly(*COMMON, "--steps", "20")
        code, data, err = fl.wait_fly()
        assert code == 0, err[-2000:]
        warned = [e for e in events(data, "link") if "does not follow our setpoints" in e["text"]]
        assert len(warned) == 1 and warned[0]["level"] == "WARN"
        tracking = next(e for e in events(data, "tracking"))
        assert 9.5 <= warned[0]["t_s"] - tracking["t_s"] <= 12.0
    finally:
        fl.close()
