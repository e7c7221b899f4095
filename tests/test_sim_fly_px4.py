"""``mavtrack fly`` against the simulator's PX4 persona, end to end over real loopback UDP:
each controller failsafe triggered by the simulator's own fault injection
(``--sim-arg``), read from both sides, the controller's JSON and the simulator's (its
mode changes and faults, in vehicle time). Capture and hold on PX4 is
tests/test_fly_sim.py's; the failsafes through a UDP proxy, on ArduPilot, are
tests/test_fly_failsafes.py's.

The speedup is 4, not fly's default 20, and COM_OF_LOSS_T is 3 s, not PX4's 1 s: the
offboard loss fires after COM_OF_LOSS_T of vehicle time without a setpoint, which at 20x
and 1 s is a 50 ms stall of the controller process, and a shared machine at load 15-20
stalls that long (the simulator is right to fail over then; tools/px4_offboard_loss.py
measures the default). Here that needs a 750 ms stall. MAVTRACK_FLY_PX4_SPEEDUP
overrides the speedup.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

if importlib.util.find_spec("mavtrack.fly") is None:  # until helper fly's controller lands
    pytest.skip("mavtrack fly is not in this tree", allow_module_level=True)
pytestmark = pytest.mark.timeout(240)

SPEEDUP = os.environ.get("MAVTRACK_FLY_PX4_SPEEDUP", "4")
LOSS_T = 3.0
"""COM_OF_LOSS_T for these flights (module docstring)."""
FAULT_AT = 25.0
"""Vehicle seconds: after the 10 m takeoff (6.7 s at 1.5 m/s) and the switch to OFFBOARD."""
LAST_HEARTBEAT = 24.0
"""The last 1 Hz heartbeat before a fault at FAULT_AT (the tick at 25.0 is already hit)."""
LAST_FIX = 24.76
"""The last 4 Hz position before FAULT_AT (phase-locked: 24.26, 24.5, 24.76, 25.0)."""


def fly_px4(tmp_path: Path, *args: str, sim_args: tuple[str, ...] = (), timeout: float = 200):
    """Run ``mavtrack fly --sim --autopilot px4``; (exit code, fly JSON, sim JSON, stderr)."""
    sim_json = tmp_path / "sim.json"
    sim_args = ("--json", str(sim_json), "--param", f"COM_OF_LOSS_T={LOSS_T:g}", *sim_args)
    extra = [f"--sim-arg={a}" for a in sim_args]
    out = subprocess.run(
        [sys.executable, "-m", "mavtrack", "fly", "--sim", "--autopilot", "px4",
         "--speedup", SPEEDUP, "--alt", "10", "--seed", "3", "--json", "-q", *extra, *args],
        capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip
    flown = json.loads(out.stdout) if out.stdout.strip() else {}
    sim = json.loads(sim_json.read_text()) if sim_json.exists() else {}
    return out.returncode, flown, sim, out.stderr


def events(flown: dict, kind: str) -> list[dict]:
    return [e for e in flown["flights"][0]["events"] if e["kind"] == kind]


def first(flown: dict, kind: str, text: str) -> dict:
    found = [e for e in events(flown, kind) if text in e["text"]]
    assert found, f"no {kind} event with {text!r}: {events(flown, kind)}"
    return found[0]


def changes(sim: dict) -> list[tuple[float, str, str]]:
    return [(c["t_s"], c["mode"], c["reason"]) for c in sim["vehicle"]["mode_changes"]]


def test_target_dropped_hover_then_hold_exit_5(tmp_path):
    code, flown, sim, err = fly_px4(
        tmp_path, "--steps", "200", "--lost-hold", "3",
        sim_args=("--drop-target-after", str(FAULT_AT)),
    )  # fmt: skip
    assert code == 5, err
    assert sim["vehicle"]["faults"] == [{"t_s": FAULT_AT, "what": "target dropped"}]
    lost = first(flown, "failsafe", "target-lost")
    # 3 s after the last fix, in the controller's clock (its estimate of vehicle time is
    # good to a few wall milliseconds, x4), checked once per loop pass on a busy machine.
    assert 2.8 <= lost["t_s"] - LAST_FIX < 3.6
    t_hold, mode, reason = changes(sim)[-1]
    assert (mode, reason) == ("HOLD", "command")
    # --lost-hold 3: the HOLD command as the simulator handled it (its clock) against the
    # controller's loss (its clock); on a machine at load 15-20 the two differ by up to
    # about 0.7 s (seen: 3.66 s).
    assert 2.5 <= t_hold - lost["t_s"] < 4.5
    assert not [c for c in changes(sim) if c[2] == "offboard loss"]
    print(f"\nREACTION target dropped: lost {lost['t_s'] - LAST_FIX:.2f} s after the last fix, "
          f"HOLD {t_hold - LAST_FIX:.2f} s after it (vehicle time, px4 persona)")  # fmt: skip


def test_pilot_takes_over_in_posctl_exit_4(tmp_path):
    code, flown, sim, err = fly_px4(
        tmp_path, "--steps", "200", sim_args=("--mode-change-after", str(FAULT_AT), "POSCTL")
    )
    assert code == 4, err
    override = first(flown, "failsafe", "pilot-override")
    # The 25.0 s heartbeat already shows POSCTL; the controller stops at once.
    assert 0.0 <= override["t_s"] - FAULT_AT < 1.3
    assert changes(sim)[-1][1:] == ("POSCTL", "pilot")  # the controller left it there
    assert sim["vehicle"]["mode"] == "POSCTL"
    print(f"\nREACTION pilot POSCTL: setpoints stopped {override['t_s'] - FAULT_AT:.2f} s "
          f"after the switch (vehicle time, px4 persona)")  # fmt: skip


def test_lost_link_stops_the_controller_and_px4_fails_over_to_hold(tmp_path):
    code, flown, sim, err = fly_px4(
        tmp_path, "--steps", "200", "--heartbeat-grace", "8",
        sim_args=("--silence-after", str(FAULT_AT)),
    )  # fmt: skip
    assert code == 3, err
    first(flown, "failsafe", "heartbeat-lost")
    first(flown, "end", "heartbeat lost")
    # In the simulator's clock: the controller streamed on until its heartbeat timeout
    # (3 s after the last heartbeat), then stopped; the vehicle still hears, so PX4's own
    # failsafe took it to HOLD exactly COM_OF_LOSS_T after the last setpoint
    # (--heartbeat-grace 8 keeps the simulator up until then).
    last = sim["vehicle"]["last_setpoint_s"]
    assert 2.8 <= last - LAST_HEARTBEAT < 4.0  # --heartbeat-timeout 3, + a late loop pass
    t_loss, mode, reason = changes(sim)[-1]
    assert (mode, reason) == ("HOLD", "offboard loss")
    assert t_loss - last == pytest.approx(LOSS_T, abs=0.021)  # to one 50 Hz tick
    print(f"\nREACTION link lost: last setpoint {last - LAST_HEARTBEAT:.2f} s after the last "
          f"heartbeat, PX4 HOLD {t_loss - last:.2f} s after that (sim clock)")  # fmt: skip


def test_frozen_telemetry_zero_velocity_keeps_offboard(tmp_path):
    code, flown, sim, err = fly_px4(
        tmp_path, "--steps", "32", sim_args=("--freeze-telemetry-after", str(FAULT_AT))
    )
    stale = first(flown, "failsafe", "telemetry-stale")
    assert 0.8 <= stale["t_s"] - LAST_FIX < 1.6  # 1 s after the last fix
    # Zero-velocity setpoints keep the offboard signal: no PX4 failsafe, and a clean
    # exit to HOLD (heartbeats still come).
    assert code == 0, err
    assert not [c for c in changes(sim) if c[2] == "offboard loss"]
    assert changes(sim)[-1][1:] == ("HOLD", "command")
    assert sim["vehicle"]["speed_m_s"] == pytest.approx(0.0, abs=1e-6)
    assert sim["vehicle"]["last_setpoint_s"] > FAULT_AT + 3.0  # it kept streaming (zeros)
    print(f"\nREACTION telemetry frozen: zero velocity {stale['t_s'] - LAST_FIX:.2f} s after "
          f"the last fix (vehicle time, px4 persona)")  # fmt: skip


def test_refused_arm_is_a_clear_error(tmp_path):
    code, _, sim, err = fly_px4(tmp_path, "--steps", "10", sim_args=("--refuse-arm",))
    assert code == 1
    # PX4 refuses a failed pre-arm check with TEMPORARILY_REJECTED (ArduPilot: FAILED).
    assert "refused COMPONENT_ARM_DISARM (arm): MAV_RESULT_TEMPORARILY_REJECTED" in err
    assert not sim["vehicle"]["armed"]
