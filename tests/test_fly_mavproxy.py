"""Real MAVProxy in the loop, the way people run SITL (``sim_vehicle.py``):

    mavtrack sim --udp 127.0.0.1:M
    mavproxy.py --master udpin:127.0.0.1:M --out udp:127.0.0.1:P --out udp:127.0.0.1:Q
    mavtrack fly --udp 127.0.0.1:P --takeoff

A full 400-step task1 episode (pursuit, ArduPilot persona, firmware vehicle model, RC
throttle at SITL's 1000 us). MAVProxy sends REQUEST_DATA_STREAM(ALL, 4 Hz) when it sees
the vehicle and every 15 s of *wall* time (``mavproxy.py`` ``set_stream_rates``), which
ArduPilot applies over our SET_MESSAGE_INTERVAL (``GCS_Common.cpp``
``handle_request_data_stream``): the rate watchdog re-asserts 10 Hz. The flight ends in
BRAKE, and 60 s of vehicle time later (read on MAVProxy's second output, Q) the copter
is still within 2 m of the tracking altitude.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import tempfile
import time

import pytest

pytest.importorskip("MAVProxy", reason="MAVProxy is in the dev extra")
pytestmark = pytest.mark.timeout(180)

SPEEDUP = 10.0
ALT = 20.0


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_fly_through_mavproxy_tracks_an_episode_and_ends_at_height():
    from pymavlink import mavutil

    from sim.mavlink.protocol.dialect import new_mav

    m, p = free_port(), free_port()
    watch = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=254)
    watch.mav = new_mav(254, 1)
    watch.first_byte = False
    q = watch.port.getsockname()[1]
    with tempfile.TemporaryDirectory() as tmp:
        sim = subprocess.Popen(
            [sys.executable, "-m", "mavtrack", "sim", "--udp", f"127.0.0.1:{m}", "--speedup",
             f"{SPEEDUP:g}", "--rc-throttle", "1000", "--quiet", "--json", "-"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp,
        )  # fmt: skip
        mp = subprocess.Popen(
            [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{m}",
             f"--out=udp:127.0.0.1:{p}", f"--out=udp:127.0.0.1:{q}", "--nowait",
             "--no-state", "--default-modules=link"],
            stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            cwd=tmp,
        )  # fmt: skip
        fly = None
        try:
            fly = subprocess.run(
                [sys.executable, "-m", "mavtrack", "fly", "--udp", f"127.0.0.1:{p}",
                 "--takeoff", "--alt", f"{ALT:g}", "--steps", "400", "--speedup",
                 f"{SPEEDUP:g}", "--connect-timeout", "30", "--json", "-q"],
                capture_output=True, text=True, timeout=150,
            )  # fmt: skip
            assert fly.returncode == 0, fly.stderr
            f = json.loads(fly.stdout)["flights"][0]
            # 60 s of vehicle time after the end, on MAVProxy's other output.
            last = None
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                msg = watch.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=1)
                if msg is None or msg.get_srcSystem() != 1:
                    continue
                if last is None:
                    t_end = msg.time_boot_ms / 1000.0
                last = msg
                if msg.time_boot_ms / 1000.0 >= t_end + 60.0:
                    break
        finally:
            for proc in (mp, sim):
                if proc.poll() is None:
                    proc.terminate()
            mp_out = mp.communicate(timeout=10)
            sim_out, _ = sim.communicate(timeout=20)
            watch.close()
    del mp_out
    tel = f["telemetry"]
    print(f"\nMAVPROXY {SPEEDUP:g}x: fly {f['wall_time_s']:.1f} s wall, return "
          f"{f['metrics']['return']:.1f}, capture {f['metrics']['capture_step']}, GPI "
          f"{tel['tracking_gpi_hz']:.2f} Hz, re-asserts {tel['GLOBAL_POSITION_INT']['reasserts']}"
          f", alt 60 s after {last.relative_alt / 1000.0:.2f} m")  # fmt: skip
    assert f["reason"] == "completed 400 steps" and f["steps"] == 400
    m_ = f["metrics"]
    assert m_["capture_step"] is not None and m_["within_fraction"] > 0.9
    assert tel["GLOBAL_POSITION_INT"]["reasserts"] >= 1  # MAVProxy did lower the rate
    assert tel["tracking_gpi_hz"] >= 9.0
    assert f["exit_mode"] == "BRAKE"
    assert last is not None and last.time_boot_ms / 1000.0 >= t_end + 60.0
    assert abs(last.relative_alt / 1000.0 - ALT) < 2.0
    assert json.loads(sim_out)["vehicle"]["mode"] == "BRAKE"
