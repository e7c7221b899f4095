"""The controller's import boundary: it flies on the protocol facts alone.

A companion computer runs ``mavtrack fly`` without the simulator: after a whole (short)
flight, run in a fresh interpreter, none of the simulated vehicle, target, server,
services or the sim's test client is loaded, and neither is torch (the pursuit policy,
or a ``policy.npz``), gymnasium nor rerun (no recording). The ``.npz`` flight normalises
with the scales stored in the file. ``mavtrack --help`` and a ``mavtrack sim`` run load
none of torch, gymnasium or rerun either: fly and sim are the core install
(tests/test_core_install.py installs it alone).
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
    "gymnasium",
    "rerun",
)
EXTRAS = ("torch", "gymnasium", "rerun", "matplotlib", "ray")

SCRIPT = """
import json, sys
from mavtrack.cli import main
code = main(["fly", "--sim", "--steps", "5", "--alt", "10", "--json", "-q", *sys.argv[1:]])
tops = ("sim", "mavtrack", "torch", "gymnasium", "rerun")
loaded = sorted(m for m in sys.modules if m.split(".")[0] in tops)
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


CORE_SCRIPT = """
import contextlib, io, json, socket, sys
from mavtrack.cli import main
out = io.StringIO()
with contextlib.redirect_stdout(out):
    try:
        main(["--help"])
    except SystemExit as exc:
        assert exc.code == 0, exc.code
    for cmd in ("fly", "sim", "train", "eval", "export", "experiment", "replay", "tasks"):
        try:
            main([cmd, "--help"])
        except SystemExit as exc:
            assert exc.code == 0, (cmd, exc.code)
help_loaded = sorted({m.split(".")[0] for m in sys.modules})
gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
gcs.bind(("127.0.0.1", 0))
port = gcs.getsockname()[1]
code = main(["sim", "--udp", f"127.0.0.1:{port}", "--speedup", "max", "--duration", "3",
             "--quiet"])
gcs.settimeout(5)
got = len(gcs.recv(4096))
print(json.dumps({"code": code, "got": got, "help": help_loaded,
                  "sim": sorted({m.split(".")[0] for m in sys.modules})}))
"""


def test_help_and_a_sim_run_load_no_extra():
    """Every subcommand's ``--help`` (the whole parser), then a 3 s ``mavtrack sim`` that
    really sends, import none of the extras' modules: the world and the vehicle are
    numpy and pymavlink alone."""
    out = subprocess.run(
        [sys.executable, "-c", CORE_SCRIPT], capture_output=True, text=True, timeout=80
    )
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert report["code"] == 0 and report["got"] > 0
    for phase in ("help", "sim"):
        assert [m for m in report[phase] if m in EXTRAS] == [], phase
    assert "pymavlink" in report["sim"] and "numpy" in report["sim"]
