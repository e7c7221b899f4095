"""The controller's import boundary: it flies on the protocol facts alone.

A companion computer runs ``mavtrack fly`` without the simulator: after a whole (short)
flight, run in a fresh interpreter, none of the simulated vehicle, target, server,
services or the sim's test client is loaded, and neither is torch (pursuit policy) nor
rerun (no recording).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.timeout(90)

FORBIDDEN = (
    "sim.mavlink.server",
    "sim.mavlink.vehicle",
    "sim.mavlink.target",
    "sim.mavlink.services",
    "sim.mavlink.client",
    "sim.mavlink.testing",
    "sim.mavlink.link",
    "torch",
    "rerun",
)

SCRIPT = """
import json, sys
from mavtrack.cli import main
code = main(["fly", "--sim", "--steps", "5", "--alt", "10", "--json", "-q"])
loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("sim", "mavtrack", "torch", "rerun"))
print(json.dumps({"code": code, "loaded": loaded}), file=sys.stderr)
"""


def test_a_flight_loads_no_simulator_torch_or_rerun():
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=80)
    assert out.returncode == 0, out.stderr
    flight = json.loads(out.stdout)
    assert flight["flights"][0]["reason"] == "completed 5 steps"
    report = json.loads(out.stderr.strip().splitlines()[-1])
    assert report["code"] == 0
    loaded = report["loaded"]
    bad = [m for m in loaded if any(m == f or m.startswith(f + ".") for f in FORBIDDEN)]
    assert bad == [], bad
    assert "sim.mavlink.protocol.client" in loaded  # what it did use
    assert "mavtrack.fly.loop" in loaded and "mavtrack.link.companion" in loaded
