"""A real companion/GCS library: MAVSDK-Python (the ``mavsdk`` extra) flies both personas:
health, arm, takeoff, offboard velocity + yaw, stop (LOITER / HOLD) and land."""

from __future__ import annotations

import importlib.util
import sys
import warnings
from pathlib import Path

import pytest

with warnings.catch_warnings():
    warnings.simplefilter("ignore", FutureWarning)
    pytest.importorskip("mavsdk", reason="MAVSDK-Python is the optional 'mavsdk' extra")
pytestmark = pytest.mark.timeout(150)

TOOL = Path(__file__).resolve().parents[1] / "tools" / "mavsdk_session.py"


def load_tool():
    spec = importlib.util.spec_from_file_location("mavsdk_session", TOOL)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    ("autopilot", "version", "modes"),
    [
        ("ardupilot", "4.5.0", ["STABILIZED", "OFFBOARD", "HOLD", "LAND"]),
        ("px4", "1.14.0", ["HOLD", "TAKEOFF", "HOLD", "OFFBOARD", "HOLD", "LAND"]),
    ],
)
def test_mavsdk_flies_the_persona(autopilot, version, modes):
    # MAVSDK streams offboard setpoints at 20 Hz of wall time: at 10x that is 2 Hz of
    # vehicle time, and a 0.1 s stall of a loaded machine is PX4's 1 s offboard loss.
    s = load_tool().run_session(autopilot, speedup=4.0, alt_m=30.0, timeout_s=100.0)
    text = "\n".join(s.transcript)
    assert s.ok, text + "\n" + s.sim_log[-2000:]
    assert s.version == version
    seen = [m for i, m in enumerate(s.flight_modes) if i == 0 or m != s.flight_modes[i - 1]]
    assert seen == modes, text
    assert s.relative_alt_m == pytest.approx(30.0, abs=0.5)
    assert s.north_moved_m > 5.0 and s.east_speed_m_s == pytest.approx(5.0, abs=0.05)
    assert "mavtrack sim: vehicle 1/1 + target 2/25" in s.sim_log
    assert f"{autopilot} persona" in s.sim_log
    assert "stopped (SIGTERM)" in s.sim_log
