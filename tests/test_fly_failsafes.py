"""Each failsafe of ``mavtrack fly``, triggered over real loopback UDP, with its reaction time.

A ``mavtrack sim`` process pushes through a fault-injecting proxy (``fly_harness``) to a
``mavtrack fly --udp`` process; a second ground station takes over for the pilot
override. Faults start 5 vehicle seconds after the tracking start (the first setpoint).
Each test prints its reaction time in vehicle and wall seconds (``pytest -s``); the table
in docs/fly.md comes from such a run. MAVTRACK_FLY_TEST_SPEEDUP sets the speedup (10:
at 20x three Python processes on a loaded 2-core machine miss their wall deadlines).
Times compared across the controller's and the proxy's clocks get a small margin.
"""

from __future__ import annotations

import math
import os
import signal
import time

import pytest
from fly_harness import Fault, Flight, Gcs, events, first_event

from sim.mavlink.protocol.dialect import mavlink
from sim.mavlink.protocol.modes import CopterMode

pytestmark = pytest.mark.timeout(120)

SPEEDUP = float(os.environ.get("MAVTRACK_FLY_TEST_SPEEDUP", "10"))
FAULT_AT = 5.0
"""Vehicle seconds after the controller's first setpoint (its tracking start)."""
COMMON = ("--takeoff", "--alt", "10")
MARGIN = 0.2
"""Vehicle seconds: the controller's clock steps back by a vehicle's lag behind its speedup."""


def report(name: str, vehicle_s: float, wall_s: float) -> None:
    print(f"\nREACTION {name}: {vehicle_s:.3f} s vehicle, {wall_s * 1e3:.1f} ms wall "
          f"(speedup {SPEEDUP:g})")  # fmt: skip


@pytest.fixture
def flight():
    made: list[Flight] = []

    def make(**kw) -> Flight:
        f = Flight(speedup=SPEEDUP, **kw)
        made.append(f)
        return f

    yield make
    for f in made:
        f.close()


def zero(s) -> bool:
    return s.vn == 0.0 and s.ve == 0.0


def test_target_lost_hovers_then_brakes_and_exits_5(flight):
    fl = flight()
    fault = Fault("target", FAULT_AT)
    fl.proxy.faults.append(fault)
    fl.start_fly(*COMMON, "--steps", "200", "--lost-hold", "5")
    code, out, err = fl.wait_fly()
    sim = fl.stop_sim()
    assert code == 5, (err, out.get("flights"))
    f = out["flights"][0]
    assert f["reason"].startswith("target lost")
    lost = first_event(out, "failsafe", "target-lost: zero velocity")
    last_fix = fault.last_forwarded_t
    # Detected 3 s after the last fix (AP_Follow's timeout), to within a loop pass.
    assert 2.95 <= lost["t_s"] - last_fix < 4.0  # 3 s, + a loop pass (two clock estimates)
    hover = [s for s in fl.proxy.setpoints() if s.stamp_s >= lost["t_s"] + MARGIN]
    assert hover and all(zero(s) for s in hover)  # hover: zero velocity from then on
    brake = fl.proxy.commands(mavlink.MAV_CMD_DO_SET_MODE)[-1]
    assert brake.p2 == CopterMode.BRAKE  # holds height with the stick at minimum
    assert 5.0 <= brake.vehicle_t - lost["t_s"] < 6.0  # --lost-hold 5
    assert sim["vehicle"]["mode"] == "BRAKE"
    first_hover = hover[0]
    report("target lost -> hover (from the last fix)", first_hover.stamp_s - last_fix,
           first_hover.wall - fault.last_forwarded_wall)  # fmt: skip
    report("target lost -> BRAKE (after --lost-hold 5)", brake.vehicle_t - last_fix,
           brake.wall - fault.last_forwarded_wall)  # fmt: skip


def test_stale_telemetry_sends_zero_velocity_then_resumes(flight):
    fl = flight()
    fault = Fault("telemetry", FAULT_AT, duration=3.0)
    fl.proxy.faults.append(fault)
    fl.start_fly(*COMMON, "--steps", "25")
    code, out, err = fl.wait_fly()
    fl.stop_sim()
    assert code == 0, (err, out.get("flights"))
    stale = first_event(out, "failsafe", "telemetry-stale: zero velocity")
    cleared = first_event(out, "failsafe", "telemetry-stale cleared")
    assert 0.95 <= stale["t_s"] - fault.last_forwarded_t < 1.3  # (two clock estimates)
    during = [s for s in fl.proxy.setpoints()
              if stale["t_s"] + MARGIN <= s.stamp_s < cleared["t_s"] - MARGIN]  # fmt: skip
    assert len(during) >= 3 and all(zero(s) for s in during)
    after = [s for s in fl.proxy.setpoints() if s.stamp_s > cleared["t_s"] + 1.5]
    assert any(not zero(s) for s in after)  # tracking again
    assert out["flights"][0]["steps"] == 25
    first = during[0]
    dt_v = first.stamp_s - fault.last_forwarded_t
    report("telemetry stale -> zero velocity (from the last fix)", dt_v,
           first.wall - fault.last_forwarded_wall)  # fmt: skip


def test_heartbeat_loss_stops_commanding_and_exits_3(flight):
    fl = flight()
    fault = Fault("heartbeat", FAULT_AT)
    fl.proxy.faults.append(fault)
    fl.start_fly(*COMMON, "--steps", "200", "--heartbeat-grace", "6")
    code, out, err = fl.wait_fly()
    fl.stop_sim()
    assert code == 3, (err, out.get("flights"))
    last_hb = fault.last_forwarded_t
    # (a starved simulator can pause its heartbeat before the fault too: take the loss
    # that follows the fault)
    stops = [e for e in events(out, "failsafe") if "heartbeat-lost: setpoints" in e["text"]]
    lost = next(e for e in stops if e["t_s"] > last_hb + 2.0)
    end = first_event(out, "end", "heartbeat lost")
    # 3 s, + up to 1 s heartbeat period (- 0.1 s: two clocks' estimates, a loaded host)
    assert 2.9 <= lost["t_s"] - last_hb < 4.2
    last_sp = fl.proxy.setpoints()[-1]
    assert last_sp.stamp_s <= lost["t_s"] + MARGIN  # not one setpoint after
    assert not fl.proxy.commands(mavlink.MAV_CMD_DO_SET_MODE)[1:]  # no BRAKE either
    assert 5.95 <= end["t_s"] - last_hb < 7.2
    report("heartbeat lost -> setpoints stopped (from the last heartbeat)",
           last_sp.stamp_s - last_hb, last_sp.wall - fault.last_forwarded_wall)  # fmt: skip
    exit_wall = fl.fly_exit_wall - fault.last_forwarded_wall
    report("heartbeat lost -> exit 3 (--heartbeat-grace 6; wall: until the process ended)",
           end["t_s"] - last_hb, exit_wall)  # fmt: skip


@pytest.mark.parametrize("resume", [False, True])
def test_pilot_override_stops_setpoints_at_once(flight, resume):
    gcs = Gcs()
    try:
        fl = flight(extra_push=[gcs.port])
        args = [*COMMON, "--steps", "40" if resume else "200"]
        fl.start_fly(*args, *(["--resume-on-guided"] if resume else []))
        gcs.wait_heard()
        fl.proxy.wait_tracking(FAULT_AT)
        t_switch_wall = gcs.set_mode(CopterMode.LOITER)
        t_switch = fl.proxy.vehicle_t()
        if resume:
            fl.proxy.wait_tracking(FAULT_AT + 5)
            gcs.set_mode(CopterMode.GUIDED)
        code, out, err = fl.wait_fly()
        fl.stop_sim()
    finally:
        gcs.close()
    override = first_event(out, "failsafe", "pilot-override: setpoints stopped")
    assert -MARGIN < override["t_s"] - t_switch < 2.0  # the next 1 Hz heartbeat (+ load)
    # The proxy forwards the heartbeat that shows LOITER; from then (plus a loop pass)
    # until the one that shows GUIDED again, not one setpoint may reach the vehicle.
    seen = [(w, mode) for w, _, mode in fl.proxy.modes]
    loiter_w = next(w for w, mode in seen if mode == CopterMode.LOITER and w > t_switch_wall)
    back_w = next((w for w, mode in seen if mode == CopterMode.GUIDED and w > loiter_w), math.inf)
    sps = fl.proxy.setpoints()
    leaked = [s for s in sps if loiter_w + 0.1 < s.wall < back_w]
    assert leaked == []
    last = [s for s in sps if s.wall < loiter_w + 0.1][-1]
    if not resume:
        assert code == 4, err
        assert out["flights"][0]["reason"] == "pilot override (mode LOITER)"
        assert not fl.proxy.commands(mavlink.MAV_CMD_DO_SET_MODE)[1:]  # the pilot has it
        dv, dw = last.vehicle_t - t_switch, last.wall - t_switch_wall
        report("pilot override -> setpoints stopped (from the mode switch)", dv, dw)
        dw = max(last.wall - loiter_w, 0.0)  # 0: the last one left before the heartbeat came
        report("pilot override -> setpoints stopped (from the LOITER heartbeat)", dw * SPEEDUP, dw)
    else:
        assert code == 0, err
        first_event(out, "failsafe", "pilot-override cleared")
        assert any(s.wall > back_w and not zero(s) for s in sps)  # tracking again
        assert out["flights"][0]["steps"] == 40


def test_without_takeoff_it_waits_for_the_pilot_and_only_then_commands(flight):
    gcs = Gcs()
    try:
        fl = flight(extra_push=[gcs.port])
        fl.start_fly("--steps", "10", "--alt", "10")
        gcs.wait_heard()
        time.sleep(1.0)  # the controller is up and waiting
        assert fl.proxy.setpoints() == []
        gcs.set_mode(CopterMode.GUIDED)
        time.sleep(0.2)
        gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        time.sleep(0.2)
        t_takeoff = time.monotonic()
        gcs.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0)
        code, out, err = fl.wait_fly()
        fl.stop_sim()
    finally:
        gcs.close()
    assert code == 0, (err, out.get("flights"))
    assert out["flights"][0]["steps"] == 10
    first_event(out, "waiting", "for the pilot")
    flight_cmds = {mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                   mavlink.MAV_CMD_NAV_TAKEOFF}  # fmt: skip
    sent = fl.proxy.sent
    before = [s for s in sent if s.wall < t_takeoff]
    assert not [s for s in before if s.kind == "setpoint" or s.command in flight_cmds]
    sps = fl.proxy.setpoints()
    assert sps and any(not zero(s) for s in sps)  # it tracked once the pilot handed over
    # its own commands came only at the end: zero velocity, then BRAKE
    assert [s.p2 for s in fl.proxy.commands(mavlink.MAV_CMD_DO_SET_MODE)] == [CopterMode.BRAKE]


@pytest.mark.parametrize(("sig", "land"), [(signal.SIGINT, False), (signal.SIGTERM, True)])
def test_ctrl_c_and_sigterm_stop_the_vehicle_well(flight, sig, land):
    fl = flight()
    fl.start_fly(*COMMON, "--steps", "400", *(["--land-on-exit"] if land else []))
    fl.proxy.wait_tracking(FAULT_AT)
    t_sig, t_sig_wall = fl.proxy.vehicle_t(), time.monotonic()
    fl.fly.send_signal(sig)
    code, out, err = fl.wait_fly()
    sim = fl.stop_sim()
    assert code == 0, err
    name = signal.Signals(sig).name
    assert out["flights"][0]["reason"] == f"interrupted ({name})"
    after = [s for s in fl.proxy.setpoints() if s.wall > t_sig_wall]
    mode_cmd = fl.proxy.commands(mavlink.MAV_CMD_DO_SET_MODE)[-1]
    want = CopterMode.LAND if land else CopterMode.BRAKE
    assert mode_cmd.p2 == want and sim["vehicle"]["mode"] == want.name
    first_zero = next(s for s in after if zero(s))
    assert all(zero(s) for s in after if s.wall >= first_zero.wall)
    assert first_zero.wall < mode_cmd.wall  # zero velocity first, then the mode
    report(f"{name} -> zero velocity", first_zero.vehicle_t - t_sig, first_zero.wall - t_sig_wall)
    report(f"{name} -> {want.name}", mode_cmd.vehicle_t - t_sig, mode_cmd.wall - t_sig_wall)


def test_a_refused_arm_exits_naming_the_command_and_result(flight):
    fl = flight()
    fl.proxy.refuse[mavlink.MAV_CMD_COMPONENT_ARM_DISARM] = mavlink.MAV_RESULT_FAILED
    fl.start_fly(*COMMON)
    code, _, err = fl.wait_fly()
    sim = fl.stop_sim()
    assert code == 1
    assert "the vehicle refused COMPONENT_ARM_DISARM (arm): MAV_RESULT_FAILED" in err
    assert not sim["vehicle"]["armed"]


class BadPolicy:
    """Pursuit, except NaN at steps 3-5 and an out-of-range 1.5 at step 7."""

    name = "bad"

    def __init__(self) -> None:
        from mavtrack.pursuit import PursuitPolicy

        self.inner = PursuitPolicy()
        self.k = 0

    def reset(self, num_envs: int = 1) -> None:
        self.inner.reset(num_envs)
        self.k = 0

    def act(self, obs):
        a = self.inner.act(obs)
        self.k += 1
        if self.k in (4, 5, 6):
            a[:] = math.nan
        if self.k == 8:
            a[0, 0] = 1.5
        return a


def test_nan_or_out_of_range_policy_output_is_never_sent():
    from mavtrack.fly import FlightConfig, FlightController
    from mavtrack.link import CompanionLink

    link = CompanionLink("udpin:127.0.0.1:0")
    fl = Flight(speedup=SPEEDUP)
    fl.proxy.controller = ("127.0.0.1", link.local_port)
    try:
        link.connect(30)
        ctl = FlightController(link, FlightConfig(steps=12, takeoff=True, altitude_m=10,
                                                  speedup=SPEEDUP), BadPolicy())  # fmt: skip
        result = ctl.run()
        sim = fl.stop_sim()
    finally:
        link.close()
        fl.close()
    assert result.exit_code == 0, result.reason
    assert result.counters.invalid_actions == 4
    assert all(not math.isnan(s.vn) and not math.isnan(s.ve) for s in fl.proxy.setpoints())
    assert "setpoint_nonfinite" not in sim["events"] and "setpoint_clipped" not in sim["events"]
    held = [e for e in result.events if e.kind == "policy"]
    assert len(held) == 4 and "held" in held[0].text
