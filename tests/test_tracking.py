"""Geometry, observation (Eq. 4) and reward (Eqs. 6-9) on hand-worked values."""

import math

import numpy as np
import pytest

from sim.dynamics import make_state
from sim.tracking import (
    RewardParams,
    bearing,
    distance,
    los_angle,
    observation,
    reward,
    reward_terms,
    unnormalise_observation,
)


def test_bearing_and_psi_follow_compass_convention():
    uav = make_state(0.0, 0.0, heading=0.0)
    east = make_state(100.0, 0.0)
    north = make_state(0.0, 100.0)
    assert bearing(uav, east) == pytest.approx(math.pi / 2)
    assert bearing(uav, north) == pytest.approx(0.0)
    # Target to the east of a north-facing UAV lies clockwise: psi = +pi/2.
    assert los_angle(uav, east) == pytest.approx(math.pi / 2)
    facing_east = make_state(0.0, 0.0, heading=math.pi / 2)
    assert los_angle(facing_east, north) == pytest.approx(-math.pi / 2)
    assert distance(uav, make_state(30.0, 40.0)) == pytest.approx(50.0)


def test_reward_terms_by_hand():
    p = RewardParams()
    # d = 50 m (inside D), psi changes by 0.5 rad.
    r_d, r_psi, r_e = reward_terms(np.array([50.0]), np.array([0.7]), np.array([0.2]), p)
    assert r_d[0] == pytest.approx(-0.7 * 50 / 6000)  # Eq. 6
    assert r_psi[0] == pytest.approx(-0.4 * 0.5)  # Eq. 7
    assert r_e[0] == 3.0  # Eq. 8, d < D
    total = reward(np.array([50.0]), np.array([0.7]), np.array([0.2]), p)
    assert total[0] == pytest.approx(r_d[0] + r_psi[0] + r_e[0])  # Eq. 9


@pytest.mark.parametrize(
    ("d", "band", "eq8"),
    [
        (99.9, 3.0, 3.0),
        (100.0, 0.0, -1.0),
        (300.0, 0.0, -1.0),
        (500.0, 0.0, -1.0),
        (500.1, -1.0, -1.0),
    ],
)
def test_extra_term_band_and_eq8_readings(d, band, eq8):
    z = np.zeros(1)
    assert reward_terms(np.array([d]), z, z, RewardParams())[2][0] == band
    assert reward_terms(np.array([d]), z, z, RewardParams(band_mode="eq8"))[2][0] == eq8


def test_psi_change_is_wrapped():
    near_pi, near_minus_pi = np.array([3.1]), np.array([-3.1])
    wrapped = reward_terms(np.array([1.0]), near_pi, near_minus_pi, RewardParams())[1][0]
    assert wrapped == pytest.approx(-0.4 * (2 * math.pi - 6.2))
    raw = reward_terms(
        np.array([1.0]), near_pi, near_minus_pi, RewardParams(wrap_psi_change=False)
    )[1][0]
    assert raw == pytest.approx(-0.4 * 6.2)


def test_observation_normalisation_and_inverse():
    uav = make_state(1250.0, -500.0, heading=math.pi / 2, speed=15.0)
    tgt = make_state(1250.0, 2500.0)  # 3000 m due north
    obs = observation(uav, tgt)
    assert obs.dtype == np.float32
    np.testing.assert_allclose(obs, [0.5, -0.2, 0.5, 0.5, -0.5, 0.0], atol=1e-6)
    back = unnormalise_observation(obs)
    assert back["speed"] == pytest.approx(15.0, abs=1e-4)
    assert back["distance"] == pytest.approx(3000.0, abs=1e-2)
    far = observation(make_state(9000.0, 0.0), make_state(-9000.0, 0.0))
    assert far.max() <= 1.0 and far.min() >= -1.0


def test_bad_reward_params_rejected():
    with pytest.raises(ValueError, match="band_mode"):
        RewardParams(band_mode="other")  # type: ignore[arg-type]
