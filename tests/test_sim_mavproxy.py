"""A real GCS: MAVProxy (PyPI, headless) connects, shows mode and position, and flies it."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

pytest.importorskip("MAVProxy", reason="MAVProxy is in the dev extra")
pytestmark = pytest.mark.timeout(90)

TOOL = Path(__file__).resolve().parents[1] / "tools" / "mavproxy_session.py"


def load_tool():
    spec = importlib.util.spec_from_file_location("mavproxy_session", TOOL)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_mavproxy_sees_the_vehicle_and_flies_it():
    s = load_tool().run_session(speedup=10.0, timeout_s=60.0)
    text = "\n".join(s.transcript)
    why = f"{text[-3000:]}\n--- sim ---\n{s.sim_log[-1500:]}"
    assert s.ok, why
    assert "Detected vehicle 1:1" in text
    assert "online system 1" in text  # MAVProxy's target is the vehicle, not sysid 2
    assert "Got COMMAND_ACK: DO_SET_MODE: ACCEPTED" in text and "Mode GUIDED" in text
    assert "ARMED" in text and "NAV_TAKEOFF: ACCEPTED" in text
    assert s.relative_alt_mm is not None and s.relative_alt_mm >= 49_990
    # One 5 m/s setpoint, stopped by GUID_TIMEOUT = 10 simulated seconds: ~50 m, whatever
    # the load (the session waits on positions and their time_boot_ms, not on wall time).
    assert s.stopped and s.north_moved_m is not None and 45.0 < s.north_moved_m < 55.0, why
    assert "GUID_TIMEOUT     10.0" in text
    assert "custom_mode : 4" in text
    assert "stopped (SIGTERM)" in s.sim_log
