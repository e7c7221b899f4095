"""The simulated copter and target without the network: rules, limits, and agreement
with the env's world model (the dynamics tolerance stated in docs/sim.md)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mavtrack.env import TrackingEnv, scale_action
from mavtrack.pursuit import PursuitPolicy
from sim.dynamics import HEADING, SPEED, UAV_LIMITS, X, Y, kinematics_step, make_state
from sim.mavlink.protocol.geo import DEFAULT_HOME, GeoPoint, geo_to_ned, ned_to_geo
from sim.mavlink.protocol.modes import CopterMode, base_mode
from sim.mavlink.protocol.setpoint import eq1_setpoint
from sim.mavlink.target import TargetEmulator
from sim.mavlink.vehicle import LandedState, Result, Vehicle, VelocityTarget
from sim.tasks import get_task

DT = 0.02  # 50 Hz physics


def airborne(state: np.ndarray) -> Vehicle:
    """A vehicle in GUIDED at 50 m with ``state`` (skipping the takeoff)."""
    v = Vehicle(state)
    assert v.set_mode(CopterMode.GUIDED) == Result.ACCEPTED
    assert v.arm(True) == Result.ACCEPTED
    v.landed_state, v.alt_m = LandedState.IN_AIR, 50.0
    v.state = np.array(state, dtype=np.float64)
    return v


def fly_decision_step(v: Vehicle, omega: float, n: float, ticks: int = 50) -> None:
    """One env decision step flown as the 2503 setpoint of :func:`eq1_setpoint`."""
    vn, ve, yaw = eq1_setpoint(v.heading_rad, v.speed_m_s, omega, n, UAV_LIMITS)
    assert v.set_velocity_target(VelocityTarget(vn, ve, yaw))
    for _ in range(ticks):
        v.step(DT)


def test_geo_round_trip_and_scale():
    p = ned_to_geo(1000.0, -2000.0, -50.0, DEFAULT_HOME)
    n, e, d = geo_to_ned(p, DEFAULT_HOME)
    assert (n, e, d) == pytest.approx((1000.0, -2000.0, -50.0), abs=1e-6)
    assert p.alt_m == pytest.approx(634.0)
    # 1 km north is 1/111.32 of a degree of latitude
    assert (p.lat_deg - DEFAULT_HOME.lat_deg) == pytest.approx(1000.0 / 111319.49, rel=1e-4)
    with pytest.raises(ValueError):
        GeoPoint.parse("91,0")


def test_heartbeat_flags_follow_arducopter():
    assert base_mode(guided=False, armed=False) == 1 | 16 | 64
    assert base_mode(guided=True, armed=True) == 1 | 16 | 64 | 8 | 128


def test_takeoff_needs_guided_and_armed_and_climbs_at_wpnav_speed_up():
    v = Vehicle(make_state(0.0, -300.0))
    assert v.takeoff(50.0) == Result.FAILED  # STABILIZE, disarmed
    v.set_mode(CopterMode.GUIDED)
    assert v.takeoff(50.0) == Result.FAILED  # disarmed
    assert v.takeoff(float("nan")) == Result.DENIED
    assert v.arm(True) == Result.ACCEPTED
    assert v.takeoff(50.0) == Result.ACCEPTED
    for _ in range(500):  # 10 s at 2.5 m/s
        v.step(DT)
    assert v.alt_m == pytest.approx(25.0)
    assert v.landed_state == LandedState.TAKEOFF
    for _ in range(500):
        v.step(DT)
    assert v.alt_m == 50.0 and v.landed_state == LandedState.IN_AIR
    assert v.arm(False) == Result.FAILED  # no disarm in flight without force
    assert v.takeoff(60.0) == Result.FAILED  # already flying


def test_land_descends_and_disarms():
    v = airborne(make_state(0.0, 0.0))
    assert v.land() == Result.ACCEPTED
    for _ in range(int(60 / DT)):  # 40 m at 1.5 m/s + 10 m at 0.5 m/s = 46.7 s
        v.step(DT)
    assert v.landed_state == LandedState.ON_GROUND and not v.armed and v.alt_m == 0.0


def test_limits_hold_for_any_setpoint():
    v = airborne(make_state(0.0, 0.0, 0.0, 0.0))
    prev = v.state.copy()
    for i in range(600):  # 12 s: 10 s to reach 20 m/s at 2 m/s^2
        if i % 50 == 0:  # fresh setpoints, well within GUID_TIMEOUT
            v.set_velocity_target(VelocityTarget(-100.0, 0.0, yaw_rad=math.pi - 1e-3))
        v.step(DT)
        dv = abs(v.state[SPEED] - prev[SPEED]) / DT
        dh = abs(math.remainder(v.state[HEADING] - prev[HEADING], 2 * math.pi)) / DT
        assert dv <= UAV_LIMITS.accel_max + 1e-9
        assert dh <= UAV_LIMITS.turn_rate_max + 1e-9
        assert v.state[SPEED] <= UAV_LIMITS.speed_max
        prev = v.state.copy()
    assert v.state[SPEED] == pytest.approx(20.0)  # the 100 m/s request flies at v_max


def test_guid_timeout_brakes_to_a_stop():
    v = airborne(make_state(0.0, 0.0, 0.0, 0.0))
    v.set_velocity_target(VelocityTarget(10.0, 0.0, yaw_rad=0.0))
    for _ in range(int(3.0 / DT)):  # the setpoint is fresh for GUID_TIMEOUT = 3 s
        v.step(DT)
    assert v.speed_m_s == pytest.approx(6.0)  # still accelerating at 2 m/s^2
    for _ in range(int(3.0 / DT) + 1):  # then it brakes at 2 m/s^2
        v.step(DT)
    assert v.speed_m_s == 0.0


def test_one_decision_step_matches_eq1_within_the_stated_bound():
    """Heading and speed equal the env's after every decision step; the position differs
    by at most dv^2 / (2 a_max) + v' dphi^2 / (2 omega_max) (docs/sim.md)."""
    rng = np.random.default_rng(0)
    lim = UAV_LIMITS
    for _ in range(300):
        s = make_state(0.0, 0.0, rng.uniform(-3, 3), rng.uniform(0, 20))
        omega, n = rng.uniform(-3, 3), rng.uniform(-2, 2)
        env = kinematics_step(s, omega, n)
        v = airborne(s)
        fly_decision_step(v, omega, n)
        assert v.state[HEADING] == pytest.approx(env[HEADING], abs=1e-9)
        assert v.state[SPEED] == pytest.approx(env[SPEED], abs=1e-9)
        dv = env[SPEED] - s[SPEED]
        bound = dv**2 / (2 * lim.accel_max) + env[SPEED] * omega**2 / (2 * lim.turn_rate_max)
        assert math.hypot(*(v.state[:2] - env[:2])) <= bound + 1e-9


@pytest.mark.parametrize("name", ["task1", "task2", "evasive"])
def test_open_loop_replay_of_an_env_episode_stays_within_15_m(name):
    """The env's pursuit actions, replayed as setpoints: drift < 15 m over 400 s."""
    task = get_task(name)
    task = dataclasses.replace(task, uav=dataclasses.replace(task.uav, speed=0.0))
    env = TrackingEnv(task)
    obs, _ = env.reset(seed=task.seed)
    policy = PursuitPolicy()
    policy.reset(1)
    v = airborne(env.world.uav[0].copy())
    drift = []
    for _ in range(400):
        action = policy.act(obs)[0]
        omega, n = scale_action(action, task)
        obs, *_ = env.step(action)
        fly_decision_step(v, float(omega), float(n))
        drift.append(math.hypot(*(v.state[:2] - env.world.uav[0, :2])))
        assert v.state[HEADING] == pytest.approx(env.world.uav[0, HEADING], abs=1e-6)
    assert max(drift) < 15.0


@pytest.mark.parametrize("name", ["task1", "weave", "stop-and-go", "evasive"])
def test_target_matches_the_world_bit_for_bit(name):
    task = get_task(name)
    env = TrackingEnv(task)
    env.reset(seed=task.seed)
    target = TargetEmulator(task)
    np.testing.assert_array_equal(target.state_at(0.0), env.world.target[0])
    target.start(10.0, env.world.uav[0])
    rng = np.random.default_rng(1)
    for k in range(1, 120):
        before = env.world.target[0].copy()
        env.step(rng.uniform(-1, 1, 2))
        mid = target.state_at(10.0 + k - 0.5)  # halfway along Eq. 1's straight step
        target.advance(10.0 + k, env.world.uav[0])
        np.testing.assert_array_equal(target.state_at(10.0 + k), env.world.target[0])
        half = 0.5 * (env.world.target[0, [X, Y]] + before[[X, Y]])
        np.testing.assert_allclose(mid[[X, Y]], half, atol=1e-9)
