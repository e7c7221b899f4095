"""``mavtrack fly --sim``: the README's main job, end to end over real loopback UDP.

One pursuit episode on the ArduPilot persona: it takes off, captures (d < 100 m), holds,
stops well (zero velocity, LOITER), and its metrics come close to ``mavtrack eval`` on
the same task, seed and steps. 200 steps at 10x (about 25 s; the README's default run,
400 steps at 20x, is measured in docs/fly.md): on a loaded 2-core machine 20x sometimes
starves a process for more than the 1 s (vehicle time) telemetry failsafe.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mavtrack.evaluate import evaluate
from mavtrack.pursuit import PursuitPolicy

pytestmark = pytest.mark.timeout(180)
STEPS = 200


def fly(*args: str, timeout: float = 150) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mavtrack", "fly", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def episode() -> dict:
    out = fly("--sim", "--seed", "3", "--steps", str(STEPS), "--speedup", "10", "--json")
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_one_sim_episode_captures_holds_and_stops_well(episode):
    f = episode["flights"][0]
    assert episode["policy"] == "pursuit" and episode["autopilot"] == "ardupilot"
    assert f["reason"] == f"completed {STEPS} steps" and f["steps"] == STEPS
    m = f["metrics"]
    assert m["capture_step"] is not None and m["min_distance"] < 100.0  # capture
    assert m["within_fraction"] > 0.9  # and hold
    # The frame came from HOME_POSITION, the sim's arena origin.
    assert f["frame"]["source"] == "HOME_POSITION"
    kinds = [(e["kind"], e["text"]) for e in f["events"]]
    assert ("mode", "STABILIZE -> GUIDED") in kinds
    assert ("mode", "GUIDED -> LOITER") in kinds  # zero velocity, then LOITER
    assert any(k == "exit" and "zero velocity, then LOITER" in t for k, t in kinds)
    assert f["invalid_actions"] == 0 and f["failsafe_entries"] == {}
    # 1 decision per vehicle second. The 20 Hz stream at 20x is 400 sends per wall second,
    # which a loaded shared machine does not always schedule (docs/fly.md has figures):
    # asserted is what the autopilots need, > 2 Hz (PX4) and no gap of GUID_TIMEOUT.
    assert abs(f["decision_rate_hz"] - 1.0) < 0.05
    assert f["setpoint_rate_hz"] > 2.0 and f["max_setpoint_gap_s"] < 3.0
    # The simulator saw our companion heartbeat as no clash, and flew every setpoint.
    assert "anomalies: none" in f["sim"]  # no sysid_clash, setpoint_ignored, _clipped
    assert f["sim"].startswith("stopped (SIGTERM)")


def test_the_flight_matches_mavtrack_eval_on_the_same_seed(episode):
    env = evaluate(PursuitPolicy(), "task1", episodes=1, seed=3, steps=STEPS).summary
    m = episode["flights"][0]["metrics"]
    # 400 steps at 20x, seed 1: return 888.6 vs 901.0, capture step 76 vs 74; the gap is
    # the vehicle's speed ramp (the env's speed jumps) and telemetry timing.
    assert abs(m["return"] - env["mean_return"]) < 0.1 * abs(env["mean_return"])
    assert abs(m["capture_step"] - env["capture_step"]) <= 10
    assert abs(m["mean_distance"] - env["mean_distance"]) < 15.0
