"""``mavtrack fly --sim``: the README's main job, end to end over real loopback UDP.

One episode per case: it takes off, captures (d < 100 m), holds, stops well (zero
velocity, then BRAKE / HOLD), and its metrics come close to ``mavtrack eval`` with the
same policy, task, seed and steps. Pursuit on ArduPilot (150 steps at 5x) and on PX4
(sysid 7, 100 steps at 3x), and the shipped learned ``residual-pursuit.npz`` on
ArduPilot (150 steps at 5x), all from 20 m, about 35 s each. Slow speedups, because the
project's 2-core machine runs at load 15-20 and starves a process for 0.1-0.2 s wall at
times: at 10x that is more than PX4's COM_OF_LOSS_T (1 s) without a setpoint. The
README's run (400 steps at 20x) is measured in docs/fly.md. All on the firmware vehicle
model (the default); the PX4 vehicle has MPC_XY_VEL_MAX raised to the policy's 20 m/s
(at PX4's default 12 m/s pursuit does not capture task1 in 100 steps; fly then caps its
commands at 12, ``test_fly_firmware.py``)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mavtrack.evaluate import evaluate
from mavtrack.policy import load_policy

pytestmark = pytest.mark.timeout(180)
RUNS = {  # case: (autopilot, policy, flags)
    "ardupilot": ("ardupilot", "pursuit", ("--steps", "150", "--speedup", "5", "--alt", "20")),
    "px4": ("px4", "pursuit", ("--steps", "100", "--speedup", "3", "--alt", "20",
                               "--sim-arg=--sysid", "--sim-arg=7",
                               "--sim-arg=--param", "--sim-arg=MPC_XY_VEL_MAX=20")),
    "learned": ("ardupilot", "residual-pursuit",
                ("--steps", "150", "--speedup", "5", "--alt", "20")),
}  # fmt: skip


def fly(*args: str, timeout: float = 150) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mavtrack", "fly", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def starved_simulator(flight: dict) -> bool:
    """PX4's offboard loss fired although the controller never left a 1 s gap: the
    simulator was starved, then ran a second of ticks in one batch before it read the
    setpoints that had queued meanwhile. Not the controller's fault: fly once more."""
    return (
        "mode_offboard_loss" in (flight.get("sim") or "")
        and flight.get("max_setpoint_gap_s", 9.0) < 0.9
    )


@pytest.fixture(scope="module", params=list(RUNS))
def episode(request) -> dict:
    """One episode per case; the PX4 vehicle also has sysid 7 (no sysid 1 assumed)."""
    autopilot, policy, flags = RUNS[request.param]
    for _attempt in range(3):
        out = fly("--sim", "--autopilot", autopilot, "--policy", policy, "--json", *flags)
        data = json.loads(out.stdout) if out.stdout.strip() else {}
        flights = data.get("flights") or [{}]
        if not starved_simulator(flights[0]):
            break
    assert out.returncode == 0, (out.stderr, flights[0].get("events"), flights[0].get("sim"))
    data["stderr"] = out.stderr
    data["case"] = request.param
    return data


def test_one_sim_episode_captures_holds_and_stops_well(episode):
    f = episode["flights"][0]
    px4 = episode["autopilot"] == "px4"
    assert episode["vehicle_model"] == "firmware"
    assert f["exit_mode"] == ("HOLD" if px4 else "BRAKE")
    assert f["vehicle_speed_cap_m_s"] == (20.0 if px4 else None)
    assert f["autopilot"] == episode["autopilot"]
    if px4:
        assert "vehicle 7/1 (px4, mode HOLD)" in episode["stderr"]
        assert "we are 7/191" in episode["stderr"]
    steps = int(RUNS[episode["case"]][2][1])
    assert f["reason"] == f"completed {steps} steps" and f["steps"] == steps
    m = f["metrics"]
    assert m["capture_step"] is not None and m["min_distance"] < 100.0  # capture
    assert m["within_fraction"] > 0.9  # and hold
    # The frame came from HOME_POSITION, the sim's arena origin.
    assert f["frame"]["source"] == "HOME_POSITION"
    kinds = [(e["kind"], e["text"]) for e in f["events"]]
    offboard, hold = ("OFFBOARD", "HOLD") if px4 else ("GUIDED", "BRAKE")
    if px4:  # AUTO.TAKEOFF, then OFFBOARD at the top (hold setpoints stream since takeoff)
        assert ("mode", "HOLD -> AUTO.TAKEOFF") in kinds
        assert any(k == "mode" and t.endswith("-> OFFBOARD (ACKed)") for k, t in kinds)
    else:
        assert ("mode", "STABILIZE -> GUIDED") in kinds
    assert ("mode", f"{offboard} -> {hold}") in kinds  # zero velocity, then BRAKE / HOLD
    assert any(k == "exit" and f"zero velocity, then {hold}" in t for k, t in kinds)
    # A loaded machine may starve a process for 0.1 s wall (1 vehicle s at 10x): a brief
    # stale-telemetry hover is then the right reaction. Nothing else may fire.
    assert f["invalid_actions"] == 0
    assert set(f["failsafe_entries"]) <= {"telemetry-stale"}
    assert f["failsafe_entries"].get("telemetry-stale", 0) <= 3
    # 1 decision per vehicle second. The 20 Hz stream at 20x is 400 sends per wall second,
    # which a loaded shared machine does not always schedule (docs/fly.md has figures):
    # asserted is what the autopilots need, > 2 Hz (PX4) and no gap of GUID_TIMEOUT.
    assert abs(f["decision_rate_hz"] - 1.0) < 0.05
    assert f["setpoint_rate_hz"] > 2.0 and f["max_setpoint_gap_s"] < 3.0
    # The simulator saw our companion heartbeat as no clash, and flew every setpoint.
    assert "anomalies: none" in f["sim"]  # no sysid_clash, setpoint_clipped, offboard loss
    assert f["sim"].startswith("stopped (SIGTERM)")


def test_the_flight_matches_mavtrack_eval_on_the_same_seed(episode):
    _, policy, flags = RUNS[episode["case"]]
    steps = int(flags[1])
    env = evaluate(load_policy(policy), "task1", episodes=1, steps=steps).summary  # seed 10^9
    m = episode["flights"][0]["metrics"]
    # The gap: the firmware model's acceleration limits and yaw slew (the env's speed and
    # heading jump), and telemetry timing. An absolute floor: over 100 steps the return is
    # small (PX4: env 22.9, a flight under load 7.3, the widest gap seen, 15.6), and two
    # capture steps are 6. The floor is twice the widest gap seen.
    assert abs(m["return"] - env["mean_return"]) < max(0.1 * abs(env["mean_return"]), 31.0)
    assert abs(m["capture_step"] - env["capture_step"]) <= 10
    assert abs(m["mean_distance"] - env["mean_distance"]) < 15.0
