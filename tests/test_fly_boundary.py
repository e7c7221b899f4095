"""The controller's import boundary: it flies on the protocol facts alone.

A companion computer runs ``mavtrack fly`` without the simulator: after a whole (short)
flight, run in a fresh interpreter, none of the simulated vehicle, target, server,
services or the sim's test client is loaded, and neither is torch (the pursuit policy,
or a ``policy.npz``) nor rerun (no recording). The ``.npz`` flight normalises with the
scales stored in the file.
"""

from __future__ import annotations

import itertools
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
code = main(["fly", "--sim", "--steps", "5", "--alt", "10", "--json", "-q", *sys.argv[1:]])
loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("sim", "mavtrack", "torch", "rerun"))
print(json.dumps({"code": code, "loaded": loaded}), file=sys.stderr)
"""


def small_npz(path) -> str:
    """A small actor (random weights) with non-default observation scales."""
    import numpy as np

    from mavtrack.npz_policy import save_npz_policy
    from sim.tracking import ObservationScales

    rng = np.random.default_rng(0)
    sizes = [6, 16, 16, 2]
    layers = [
        (rng.normal(0, 0.3, (a, b)).astype(np.float32), np.zeros(b, np.float32))
        for a, b in itertools.pairwise(sizes)
    ]
    info = {"algo": "td3", "tasks": ["task1"], "episodes": 0, "seed": 0, "member": 0,
            "commit": "test"}  # fmt: skip
    save_npz_policy(path, layers, ObservationScales(position_m=3000.0), info)
    return str(path)


@pytest.mark.parametrize("policy", ["pursuit", "npz", "residual-auto"])
def test_a_flight_loads_no_simulator_torch_or_rerun(policy, tmp_path):
    """Pursuit (the default on task1), a small actor ``.npz``, and the shipped learned
    residual ``.npz`` (``--policy auto`` on evasive: policies/defaults.toml)."""
    args = {"pursuit": [], "npz": ["--policy", small_npz(tmp_path / "small.npz")],
            "residual-auto": ["--task", "evasive"]}[policy]  # fmt: skip
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT, *args], capture_output=True, text=True, timeout=80
    )
    assert out.returncode == 0, out.stderr
    flight = json.loads(out.stdout)
    assert flight["flights"][0]["reason"] == "completed 5 steps"
    assert ("residual" in flight["policy"]) == (policy == "residual-auto")
    report = json.loads(out.stderr.strip().splitlines()[-1])
    assert report["code"] == 0
    loaded = report["loaded"]
    bad = [m for m in loaded if any(m == f or m.startswith(f + ".") for f in FORBIDDEN)]
    assert bad == [], bad
    assert "sim.mavlink.protocol.client" in loaded  # what it did use
    assert "mavtrack.fly.loop" in loaded and "mavtrack.link.companion" in loaded
    scales = flight["observation_scales"]
    assert scales["position_m"] == (3000.0 if policy == "npz" else 2500.0)
    if policy != "pursuit":  # the file was really read
        assert {"npz": "mavtrack.npz_policy", "residual-auto": "mavtrack.residual"}[
            policy
        ] in loaded
