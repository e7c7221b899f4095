"""The safety limits in flight: ``--fence-radius`` and ``--max-speed`` over real loopback UDP.

A ``mavtrack sim`` (task1: the UAV starts 300 m south of the arena origin, the target
1.36 km away to the north-east, so pursuit flies out at up to 20 m/s) pushes through the
``fly_harness`` proxy to a ``mavtrack fly --udp`` process. The proxy logs every
GLOBAL_POSITION_INT the vehicle sends; the checks are on that measured track, not on what
the controller meant to do. MAVTRACK_FLY_TEST_SPEEDUP sets the speedup (default 10).
"""

from __future__ import annotations

import math
import os

import pytest
from fly_harness import Flight, first_event

from sim.dynamics import UAV_LIMITS
from sim.mavlink.protocol.geo import DEFAULT_HOME, GeoPoint, geo_to_ned

pytestmark = pytest.mark.timeout(90)

SPEEDUP = float(os.environ.get("MAVTRACK_FLY_TEST_SPEEDUP", "10"))
COMMON = ("--takeoff", "--alt", "10")
SPEED_TOLERANCE = 0.02
"""m/s: GLOBAL_POSITION_INT carries vx, vy in whole cm/s (each rounded by <= 0.005 m/s,
so the speed by <= 0.0071), and the setpoint is float32. The simulated vehicle slews its
speed to the setpoint's without overshoot (sim/mavlink/vehicle.py), as a tuned
autopilot's velocity loop does to within its own tolerance."""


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


def tracked_fixes(fl: Flight) -> list[tuple[float, float, float]]:
    """(radius from the origin m, ground speed m/s, stamp s) of each vehicle fix from the
    controller's first setpoint (its tracking start) on. The origin is HOME_POSITION,
    which the sim puts at its home."""
    setpoints = fl.proxy.setpoints()
    assert setpoints, "the controller sent no setpoint"
    t0 = setpoints[0].stamp_s
    out = []
    for f in fl.proxy.fixes:
        if f.stamp_s < t0:
            continue
        n, e, _ = geo_to_ned(GeoPoint(f.lat_e7 * 1e-7, f.lon_e7 * 1e-7, 0.0), DEFAULT_HOME)
        out.append((math.hypot(n, e), math.hypot(f.vn, f.ve), f.stamp_s))
    return out


def test_the_vehicle_holds_at_the_fence(flight):
    """Pursuit would fly out to the target; with a 400 m fence the vehicle stops at it.
    It may pass the fence by at most the braking distance from its fastest measured
    speed (v^2 / 2 a_max; the controller's check already includes it, so it should not
    pass at all), and the controller reports its holds."""
    radius = 400.0
    fl = flight()
    # 50 steps (397-398 m in three runs): the firmware model accelerates at WPNAV_ACCEL,
    # and at 35 steps one CI run reached only 339 m
    fl.start_fly(*COMMON, "--steps", "50", "--fence-radius", f"{radius:g}")
    code, out, err = fl.wait_fly()
    sim = fl.stop_sim()
    assert code == 0, (err, out.get("flights"))
    f = out["flights"][0]
    fixes = tracked_fixes(fl)
    r_max = max(r for r, _, _ in fixes)
    v_max = max(v for _, v, _ in fixes)
    braking = v_max**2 / (2.0 * UAV_LIMITS.accel_max)
    print(f"\nFENCE {radius:g} m at {SPEEDUP:g}x: farthest {r_max:.1f} m, fastest {v_max:.2f} m/s "
          f"(braking {braking:.1f} m), {f['fence_holds']} holds of {f['steps']} steps")  # fmt: skip
    assert r_max <= radius + braking
    assert r_max > radius - 50.0  # it flew out to the fence (from 300 m), it did not idle
    assert f["fence_holds"] >= 3
    assert "hold at the 400 m fence" in first_event(out, "fence", "hold at")["text"]
    assert sim["vehicle"]["mode"] == "BRAKE"  # and it stopped well


def test_max_speed_caps_the_measured_ground_speed(flight):
    """Pursuit accelerates to the 20 m/s limit; with --max-speed 8 the vehicle's measured
    ground speed never passes 8 m/s (plus the telemetry's rounding), and it does fly at it."""
    cap = 8.0
    fl = flight()
    fl.start_fly(*COMMON, "--steps", "15", "--max-speed", f"{cap:g}")
    code, out, err = fl.wait_fly()
    fl.stop_sim()
    assert code == 0, (err, out.get("flights"))
    f = out["flights"][0]
    speeds = [v for _, v, _ in tracked_fixes(fl)]
    print(f"\nMAX SPEED {cap:g} m/s at {SPEEDUP:g}x: fastest measured {max(speeds):.3f} m/s "
          f"over {len(speeds)} fixes, {f['speed_capped']} setpoints capped")  # fmt: skip
    assert max(speeds) <= cap + SPEED_TOLERANCE
    assert max(speeds) >= cap - 0.5  # it flew at the cap: the check can fail
    assert f["speed_capped"] >= 5
