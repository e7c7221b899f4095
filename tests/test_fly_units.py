"""The controller's pieces on real MAVLink messages: frame, target, clock, setpoints, link."""

from __future__ import annotations

import math
import socket
import subprocess
import sys

import numpy as np
import pytest

from mavtrack.fly.clock import VehicleClock
from mavtrack.fly.setpoints import SafetyLimits, decide_setpoint
from mavtrack.fly.state import ArenaFrame, VehicleEstimate
from mavtrack.fly.target import TargetTracker
from mavtrack.link import CompanionLink, Identity, LinkError
from sim.dynamics import UAV_LIMITS, make_state
from sim.mavlink.protocol.dialect import new_mav
from sim.mavlink.protocol.geo import DEFAULT_HOME, GeoPoint, ned_to_geo, to_e7
from sim.mavlink.protocol.setpoint import eq1_setpoint
from sim.tracking import observation

pytestmark = pytest.mark.timeout(30)
MAV = new_mav(1, 1)


def gpi(north: float, east: float, vn=0.0, ve=0.0, t_ms=0, home=DEFAULT_HOME, hdg_deg=0.0):
    p = ned_to_geo(north, east, -50.0, home)
    return MAV.global_position_int_encode(
        t_ms, to_e7(p.lat_deg), to_e7(p.lon_deg), round(p.alt_m * 1000), 50_000,
        round(vn * 100), round(ve * 100), 0, round(hdg_deg * 100),
    )  # fmt: skip


def test_the_arena_frame_is_part_of_the_observation():
    """Eq. 4 holds absolute x, y: the same flight seen from an origin 1 km further north
    has y 1000 m smaller, obs[1] 0.4 smaller; psi and d do not change."""
    home = ArenaFrame(DEFAULT_HOME, "HOME_POSITION")
    shifted_origin = ned_to_geo(1000.0, 0.0, 0.0, DEFAULT_HOME)
    shifted = ArenaFrame(GeoPoint(shifted_origin.lat_deg, shifted_origin.lon_deg), "--origin")
    obs = []
    for frame in (home, shifted):
        est = VehicleEstimate(frame)
        est.on_global_position(gpi(200.0, 300.0, vn=4.0, hdg_deg=0.0), 0.0)
        tracker = TargetTracker(frame)
        target_msg = new_mav(2, 25).follow_target_encode(
            0, 0b11, *[to_e7(v) for v in _latlon(500.0, 300.0)], 0.0, [0, 0, 0], [0] * 3,
            [1, 0, 0, 0], [0] * 3, [0] * 3, 0,
        )  # fmt: skip
        tracker.on_message(target_msg, 0.0)
        uav, tgt = est.state_at(0.0), tracker.position_at(0.0)
        obs.append(observation(uav[None], tgt[None])[0])
    a, b = obs
    assert a[0] == pytest.approx(300.0 / 2500, abs=1e-5) and a[1] == pytest.approx(0.08, abs=1e-5)
    assert b[1] == pytest.approx(a[1] - 0.4, abs=1e-5)
    # (x moves by 3 cm: a degree of longitude is shorter 1 km further from the equator)
    np.testing.assert_allclose(a[[0, 2, 3, 4, 5]], b[[0, 2, 3, 4, 5]], atol=2e-5)
    assert a[5] == pytest.approx(2 * 300.0 / 6000 - 1, abs=1e-5)  # d = 300 m


def _latlon(north: float, east: float) -> tuple[float, float]:
    p = ned_to_geo(north, east, 0.0, DEFAULT_HOME)
    return p.lat_deg, p.lon_deg


def test_target_fixes_follow_ap_follow_rules():
    frame = ArenaFrame(DEFAULT_HOME)
    tr = TargetTracker(frame, sysid=2)
    tgt = new_mav(2, 25)
    assert tr.lost(0.0)
    tr.on_message(tgt.global_position_int_encode(0, 0, 0, 0, 0, 0, 0, 0, 0), 0.0)
    assert tr.fix is None  # lat = lon = 0: no fix
    lat, lon = (to_e7(v) for v in _latlon(100.0, 0.0))
    tr.on_message(tgt.global_position_int_encode(0, lat, lon, 0, 0, 500, 0, 0, 0), 10.0)
    # Projected forward by its velocity (5 m/s north) to the decision time.
    assert tr.position_at(12.0)[1] == pytest.approx(110.0, abs=0.05)
    assert not tr.lost(13.0) and tr.lost(13.01)  # 3 s without a fix
    ft = tgt.follow_target_encode(0, 0b11, lat, lon, 0.0, [0.0, 2.0, 0], [0] * 3,
                                  [1, 0, 0, 0], [0] * 3, [0] * 3, 0)  # fmt: skip
    tr.on_message(ft, 14.0)
    assert tr.fix.source == "FOLLOW_TARGET" and tr.position_at(15.0)[0] == pytest.approx(
        2.0, abs=0.05
    )
    lat2, lon2 = (to_e7(v) for v in _latlon(900.0, 0.0))
    tr.on_message(tgt.global_position_int_encode(0, lat2, lon2, 0, 0, 0, 0, 0, 0), 14.5)
    assert tr.fix.source == "FOLLOW_TARGET"  # once FOLLOW_TARGET is seen, GPI is ignored


def test_vehicle_time_interpolates_by_wall_time_times_speedup():
    wall = [100.0]
    clock = VehicleClock(speedup=20.0, wall=lambda: wall[0])
    assert clock.observe(5000)  # the first stamp
    assert clock.now() == pytest.approx(5.0)
    wall[0] += 0.05  # 50 ms wall = 1 s of vehicle time at 20x
    assert clock.now() == pytest.approx(6.0)
    # A vehicle that runs slower than its nominal speedup: the newest stamp wins, so the
    # age of fresh telemetry stays the wall time since it came, times the speedup.
    assert not clock.observe(5900)
    assert clock.now() == pytest.approx(5.9)
    wall[0] += 0.01
    assert clock.now() == pytest.approx(6.1)
    assert clock.wall_until(7.1) == pytest.approx(0.05)
    clock.observe(100)  # the vehicle rebooted
    assert clock.now() == pytest.approx(0.1)


def test_a_stamp_that_arrived_late_does_not_set_the_clock_back():
    """At 20x, 1 ms of wall delay on the link is 20 ms of vehicle time: a stamp up to
    2 ms wall behind the estimate (LATE_WALL_S) only pulls it back by 10 %, so the
    setpoint stream does not stutter with the delivery delay of each telemetry message."""
    wall = [100.0]
    clock = VehicleClock(speedup=20.0, wall=lambda: wall[0])
    clock.observe(5000)
    wall[0] += 0.01  # 5.2 s
    assert not clock.observe(5180)  # 20 ms behind: late, not slow
    assert clock.now() == pytest.approx(5.198) and clock.late_stamps == 1
    clock.observe(5300)  # ahead of the estimate: it was the late one, re-anchor
    assert clock.now() == pytest.approx(5.3)
    wall[0] += 0.01
    clock.observe(5400)  # 100 ms behind (5 ms wall): a slower vehicle, re-anchor
    assert clock.now() == pytest.approx(5.4)


def test_the_heading_is_the_course_when_moving_and_the_nose_when_not():
    """Eq. 4's psi is the velocity's direction (the env's): the course over ground from
    GLOBAL_POSITION_INT vx, vy at or above 1 m/s; the nose (ATTITUDE.yaw) below it."""
    from types import SimpleNamespace

    from sim.mavlink.protocol.geo import GeoPoint

    est = VehicleEstimate(ArenaFrame(GeoPoint(-35.0, 149.0, 0.0)), course_speed_m_s=1.0)
    est.on_attitude(SimpleNamespace(yaw=0.5), 10.0)

    def fix(vx_cm: int, vy_cm: int) -> SimpleNamespace:
        return SimpleNamespace(lat=-350000000, lon=1490000000, hdg=65535, relative_alt=10_000,
                               vx=vx_cm, vy=vy_cm, vz=0)  # fmt: skip

    est.on_global_position(fix(0, 500), 10.0)  # 5 m/s east, the nose 0.5 rad
    assert est.heading_rad == pytest.approx(math.pi / 2)
    assert est.nose_rad == pytest.approx(0.5)
    assert est.state_at(10.0)[2] == pytest.approx(math.pi / 2)
    est.on_global_position(fix(50, 50), 10.1)  # 0.7 m/s: below the threshold
    assert est.heading_rad == pytest.approx(0.5)


def test_setpoints_follow_eq5_and_eq1_and_respect_the_limits():
    state = make_state(0.0, 900.0, 0.0, 10.0)
    sp = decide_setpoint(np.array([0.1, 0.5]), state, UAV_LIMITS)
    vn, ve, yaw = eq1_setpoint(0.0, 10.0, 0.3, 1.0, UAV_LIMITS)  # Eq. 5: 0.1*3, 0.5*2
    assert (sp.vn, sp.ve, sp.yaw, sp.kind) == (vn, ve, yaw, "policy")
    for bad in ([math.nan, 0.0], [0.0, math.inf], [1.5, 0.0], [0.0]):
        held = decide_setpoint(np.array(bad), state, UAV_LIMITS)
        assert (held.vn, held.ve, held.yaw, held.kind) == (0.0, 0.0, 0.0, "invalid")
    capped = decide_setpoint(np.array([0.0, 1.0]), state, UAV_LIMITS, SafetyLimits(max_speed_m_s=5))
    assert capped.speed == pytest.approx(5.0) and capped.kind == "max-speed"
    # 900 m north, heading north at 12 m/s: 12 m in the step + 36 m to brake: 948 m.
    fence = SafetyLimits(fence_radius_m=1000.0)
    assert decide_setpoint(np.array([0.0, 1.0]), state, UAV_LIMITS, fence).kind == "policy"
    near = make_state(0.0, 960.0, 0.0, 10.0)
    held = decide_setpoint(np.array([0.0, 1.0]), near, UAV_LIMITS, fence)
    assert (held.kind, held.speed) == ("fence", 0.0)
    # Heading back in passes.
    back = make_state(0.0, 1100.0, math.pi - 1e-9, 10.0)
    assert decide_setpoint(np.array([0.0, 1.0]), back, UAV_LIMITS, fence).kind == "policy"


def test_identity_is_a_companion_never_the_gcs():
    assert Identity().compid == 191 and Identity().sysid is None
    with pytest.raises(ValueError, match="255 is the ground station"):
        Identity(sysid=255)
    with pytest.raises(ValueError, match="1 is the autopilot"):
        Identity(compid=1)


def test_a_port_a_gcs_holds_is_explained():
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as pymavlink binds
    holder.bind(("127.0.0.1", 0))
    port = holder.getsockname()[1]
    try:
        with pytest.raises(LinkError, match=r"Address already in use.*ground station"):
            CompanionLink(f"udpin:127.0.0.1:{port}")
    finally:
        holder.close()


def test_no_heartbeat_exits_non_zero_naming_the_connection():
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    out = subprocess.run(
        [sys.executable, "-m", "mavtrack", "fly", "--udp", f"127.0.0.1:{port}",
         "--connect-timeout", "0.5"],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert out.returncode == 1
    assert f"no vehicle heartbeat on udpin:127.0.0.1:{port} in 0.5 s" in out.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--sysid", "255"], "255 is the ground station"),
        (["--sim", "--udp", "127.0.0.1:14550"], "drop --udp/--connect"),
        (["--episodes", "2"], "--episodes needs --sim"),
        (["--origin", "95,0"], "latitude"),
        (["--sim", "--task", "nope"], "nope"),
        (["--land-on-exit", "--exit-mode", "hold"], "contradicts --exit-mode"),
        (["--sim", "--rc-throttle", "5000"], "--rc-throttle must be in"),
    ],
)
def test_user_errors_exit_2(args, message, capsys):
    from mavtrack.cli import main

    assert main(["fly", *args]) == 2
    assert message in capsys.readouterr().err


def test_fly_help_names_the_default_policies_from_defaults_toml(tmp_path, monkeypatch, capsys):
    """The ``--policy auto`` sentence of ``fly --help`` is read from policies/defaults.toml."""
    from mavtrack.cli import build_parser
    from mavtrack.policy import POLICIES_ENV, default_policies

    def fly_help() -> str:
        with pytest.raises(SystemExit):
            build_parser().parse_args(["fly", "--help"])
        return " ".join(capsys.readouterr().out.split())

    default, tasks = default_policies()
    text = fly_help()
    assert tasks and f"The default policy is {default}, except" in text
    for task, name in tasks.items():
        assert task in text and name in text
    (tmp_path / "defaults.toml").write_text('default = "hold"\n[tasks]\nzig = "x"\nzag = "x"\n')
    monkeypatch.setenv(POLICIES_ENV, str(tmp_path))
    assert "(policies/defaults.toml: zig, zag: x)" in fly_help()
    (tmp_path / "defaults.toml").write_text("default = [")
    assert "the one policies/defaults.toml names for the task" in fly_help()  # still a help
