"""Eq. 1 on hand-worked values."""

import math

import numpy as np
import pytest

from sim.dynamics import UAV_LIMITS, Limits, kinematics_step, make_state, wrap_angle


def test_eq1_uses_new_heading_and_speed():
    s = make_state(10.0, 20.0, 0.0, 4.0)
    out = kinematics_step(s, math.pi / 2, 1.0)  # omega = pi/2 rad/s, n = 1 m/s^2, dt = 1
    # phi' = pi/2, v' = 5: x' = 10 + 5 sin(pi/2) = 15, y' = 20 + 5 cos(pi/2) = 20
    np.testing.assert_allclose(out, [15.0, 20.0, math.pi / 2, 5.0], atol=1e-12)


def test_controls_and_speed_are_clipped():
    s = make_state(0.0, 0.0, 0.0, 19.0)
    out = kinematics_step(s, 10.0, 10.0)  # clipped to omega = 3, n = 2; v' = 21 -> 20
    assert out[3] == pytest.approx(20.0)
    assert out[2] == pytest.approx(3.0)
    np.testing.assert_allclose(out[:2], [20 * math.sin(3.0), 20 * math.cos(3.0)])
    slow = kinematics_step(make_state(0, 0, 0, 1.0), 0.0, -2.0)
    assert slow[3] == 0.0 and slow[0] == 0.0 and slow[1] == 0.0


def test_heading_wraps_to_minus_pi_pi():
    out = kinematics_step(make_state(0, 0, 3.0, 0.0), 3.0, 0.0)
    assert -math.pi <= out[2] < math.pi
    assert out[2] == pytest.approx(6.0 - 2 * math.pi)
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)


def test_vectorised_matches_rows():
    rng = np.random.default_rng(0)
    states = np.column_stack(
        [rng.normal(size=(5, 2)) * 100, rng.uniform(-3, 3, 5), rng.uniform(0, 20, 5)]
    )
    om, n = rng.normal(size=5) * 2, rng.normal(size=5) * 2
    batch = kinematics_step(states, om, n)
    for i in range(5):
        np.testing.assert_allclose(batch[i], kinematics_step(states[i], om[i], n[i]))


def test_custom_limits_and_dt():
    lim = Limits(speed_max=10.0, accel_max=1.0, turn_rate_max=0.5, dt=0.5)
    out = kinematics_step(make_state(0, 0, 0, 9.0), 1.0, 5.0, lim)
    assert out[3] == pytest.approx(9.5) and out[2] == pytest.approx(0.25)
    assert UAV_LIMITS.speed_max == 20.0
    with pytest.raises(ValueError):
        Limits(speed_min=5.0, speed_max=1.0)
