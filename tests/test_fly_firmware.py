"""``mavtrack fly`` against the firmware vehicle model: what the firmware does that Eq. 1
does not, and the controller's answer to each, over real loopback UDP (``fly_harness``).

- Every end of a flight holds height with the RC throttle at SITL's default 1000 us (the
  stick at minimum): BRAKE on ArduPilot (``ArduCopter/mode_brake.cpp`` ``ModeBrake::run``
  ignores the stick; ``mode_loiter.cpp`` ``ModeLoiter::run`` sinks at PILOT_SPEED_DN),
  HOLD on PX4 (``navigator/loiter.cpp`` ``Loiter::set_loiter_position``). Measured 60 s of
  vehicle time after the controller exited. ``--exit-mode loiter`` is the control: it sinks.
- Eq. 4's heading is the course over ground (GLOBAL_POSITION_INT vx, vy), not the nose
  (ATTITUDE.yaw), which lags it in a turn (``AC_AttitudeControl`` yaw slew).
- The rate watchdog holds GLOBAL_POSITION_INT at >= 9 Hz while a GCS on the same link
  sends REQUEST_DATA_STREAM(ALL, 4 Hz) every 15 s, as MAVProxy does
  (``GCS_Common.cpp`` ``handle_request_data_stream``).
- PX4: MPC_XY_VEL_MAX is read and the commands capped there; MIS_TAKEOFF_ALT restored.
- MAV_RESULT_IN_PROGRESS is waited out; a NAV_TAKEOFF whose ACK is lost is not re-sent
  while the vehicle climbs.
"""

from __future__ import annotations

import math
import os
import signal
import time

import pytest
from fly_harness import Fault, Flight, events, first_event

from sim.mavlink.protocol.dialect import mavlink, new_mav

pytestmark = pytest.mark.timeout(120)

SPEEDUP = float(os.environ.get("MAVTRACK_FLY_TEST_SPEEDUP", "10"))
ALT = 10.0
HOLD_AFTER_S = 60.0
COMMON = ("--takeoff", "--alt", f"{ALT:g}")


@pytest.fixture
def flight():
    made: list[Flight] = []

    def make(**kw) -> Flight:
        f = Flight(speedup=kw.pop("speedup", SPEEDUP), **kw)
        made.append(f)
        return f

    yield make
    for f in made:
        f.close()


def alt_after(fl: Flight, seconds: float) -> tuple[float, float]:
    """(vehicle time, relative altitude) ``seconds`` of vehicle time from now."""
    t_end = fl.proxy.stamp_s + seconds
    timeout = seconds / fl.speedup * 4 + 10
    fl.proxy.wait_vehicle_time(t_end, timeout=timeout)
    # stamp_s follows every stamped message (ATTITUDE too): wait for a position fix as
    # late, or the last fix may be up to one telemetry period (0.1 s) short of t_end.
    deadline = time.monotonic() + timeout
    while fl.proxy.fixes[-1].stamp_s < t_end:
        assert time.monotonic() < deadline, "no position fix reached the vehicle time"
        time.sleep(0.005)
    last = fl.proxy.fixes[-1]
    return last.stamp_s, last.rel_alt_m


ENDINGS = {  # case: (autopilot, ending, extra fly flags)
    "ardupilot-steps": ("ardupilot", "steps", ()),
    "ardupilot-sigterm": ("ardupilot", "sigterm", ()),
    "ardupilot-target-lost": ("ardupilot", "target", ()),
    "px4-steps": ("px4", "steps", ()),
    "px4-sigterm": ("px4", "sigterm", ()),
    "px4-target-lost": ("px4", "target", ()),
}


@pytest.mark.parametrize("case", list(ENDINGS))
def test_every_ending_holds_height_with_the_stick_at_minimum(flight, case):
    autopilot, ending, extra = ENDINGS[case]
    fl = flight(sim_args=["--autopilot", autopilot, "--rc-throttle", "1000"])
    if ending == "target":
        fl.proxy.faults.append(Fault("target", 3.0))
    steps = "8" if ending == "steps" else "400"
    fl.start_fly(*COMMON, "--steps", steps, "--lost-hold", "1", *extra)
    if ending == "sigterm":
        deadline = time.monotonic() + 60
        while fl.proxy.t_moving is None or fl.proxy.vehicle_t() < fl.proxy.t_moving + 3.0:
            assert time.monotonic() < deadline and fl.fly.poll() is None
            time.sleep(0.005)
        fl.fly.send_signal(signal.SIGTERM)
    code, out, err = fl.wait_fly()
    assert code == {"steps": 0, "sigterm": 0, "target": 5}[ending], (err, out.get("flights"))
    f = out["flights"][0]
    want = "HOLD" if autopilot == "px4" else "BRAKE"
    assert f["exit_mode"] == want
    t_exit = fl.proxy.stamp_s
    t, alt = alt_after(fl, HOLD_AFTER_S)
    sim = fl.stop_sim()
    assert sim["vehicle"]["mode"] == want
    assert t - t_exit >= HOLD_AFTER_S
    assert abs(alt - ALT) < 2.0, (alt, sim["vehicle"])


def test_loiter_on_request_sinks_with_the_stick_at_minimum(flight):
    """The control: ArduCopter LOITER with RC3 at 1000 us descends (PILOT_SPEED_DN), so the
    height test above can fail; ``--exit-mode loiter`` says so when it ends."""
    fl = flight(sim_args=["--rc-throttle", "1000"])
    fl.start_fly(*COMMON, "--steps", "5", "--exit-mode", "loiter")
    code, out, err = fl.wait_fly()
    assert code == 0, err
    assert "sinks with the throttle stick" in first_event(out, "exit", "LOITER")["text"]
    _, alt = alt_after(fl, 10.0)
    fl.stop_sim()
    assert alt < ALT - 2.0


def test_the_heading_is_the_course_over_ground_in_a_turn(flight):
    """A target that turns (task3), the firmware model on a slow-yawing frame
    (ATC_SLEW_YAW 10 deg/s): the heading the policy saw at step k is the course of the fix
    at t_k, where the nose is measurably elsewhere."""
    fl = flight(speedup=20.0, sim_args=["--task", "task3", "--seed", "2", "--param",
                                        "ATC_SLEW_YAW=1000"])  # fmt: skip
    fl.start_fly(*COMMON, "--steps", "40")
    code, out, err = fl.wait_fly()
    fl.stop_sim()
    assert code == 0, err
    uav = out["flights"][0]["uav"]
    t0 = fl.proxy.t0

    def wrap(a: float) -> float:
        return abs((a + math.pi) % (2 * math.pi) - math.pi)

    course_err, nose_err = [], []
    for k, (_x, _y, heading, speed) in enumerate(uav, start=1):
        tk = t0 + k
        near = [fx for fx in fl.proxy.fixes if abs(fx.stamp_s - tk) < 0.25]
        if speed < 2.0 or not near:
            continue
        course_err.append(min(wrap(math.atan2(fx.ve, fx.vn) - heading) for fx in near))
        noses = [n.yaw for n in fl.proxy.noses if abs(n.stamp_s - tk) < 0.25]
        nose_err.append(min(wrap(y - heading) for y in noses))
    assert len(course_err) > 20
    assert max(course_err) < 0.02
    assert max(nose_err) > 0.05  # the nose lags the course there: a nose heading fails


def data_stream_request() -> bytes:
    """MAVProxy's REQUEST_DATA_STREAM(ALL, 4 Hz, start) to vehicle 1/1, from 255/230."""
    mav = new_mav(255, 230)
    return mav.request_data_stream_encode(1, 1, mavlink.MAV_DATA_STREAM_ALL, 4, 1).pack(mav)


def test_the_rate_watchdog_holds_10_hz_against_request_data_stream(flight):
    fl = flight(speedup=20.0)
    fl.start_fly(*COMMON, "--steps", "75")
    fl.proxy.wait_tracking(1.0)
    t0 = fl.proxy.stamp_s
    for k in range(5):  # at tracking t = 1, 16, 31, 46, 61 s
        fl.proxy.wait_vehicle_time(t0 + 15.0 * k, timeout=20)
        fl.proxy.inject(data_stream_request())
    code, out, err = fl.wait_fly()
    fl.stop_sim()
    assert code == 0, err
    window = [fx for fx in fl.proxy.fixes if t0 <= fx.stamp_s < t0 + 60.0]
    assert len(window) / 60.0 >= 9.0, len(window) / 60.0
    warns = [e for e in events(out, "rates") if "asking again" in e["text"]]
    assert len(warns) == 1 and "GLOBAL_POSITION_INT at" in warns[0]["text"]  # said once
    telemetry = out["flights"][0]["telemetry"]
    assert telemetry["GLOBAL_POSITION_INT"]["reasserts"] >= 4
    assert telemetry["tracking_gpi_hz"] >= 9.0


def test_px4_caps_at_mpc_xy_vel_max_and_restores_mis_takeoff_alt(flight):
    fl = flight(sim_args=["--autopilot", "px4", "--seed", "4"])
    fl.start_fly(*COMMON, "--steps", "30", "--policy", "pursuit")
    code, out, err = fl.wait_fly()
    fl.stop_sim()
    assert code == 0, err
    f = out["flights"][0]
    assert f["vehicle_speed_cap_m_s"] == 12.0
    assert "commands capped at 12 m/s" in first_event(out, "params", "MPC_XY_VEL_MAX")["text"]
    assert max(math.hypot(s.vn, s.ve) for s in fl.proxy.setpoints()) <= 12.0 + 1e-3
    assert f["speed_capped"] > 0
    first_event(out, "params", "MIS_TAKEOFF_ALT restored to")


def test_in_progress_is_waited_out_and_a_lost_takeoff_ack_is_not_resent(flight):
    fl = flight()
    fl.proxy.in_progress.add(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    fl.proxy.drop_acks[mavlink.MAV_CMD_NAV_TAKEOFF] = 1
    fl.start_fly(*COMMON, "--steps", "3")
    code, out, err = fl.wait_fly()
    fl.stop_sim()
    assert code == 0, err
    first_event(out, "command", "COMPONENT_ARM_DISARM in progress")
    first_event(out, "takeoff", "not ACKed, but the vehicle climbs")
    assert len(fl.proxy.commands(mavlink.MAV_CMD_NAV_TAKEOFF)) == 1
    assert len(fl.proxy.commands(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)) == 1
