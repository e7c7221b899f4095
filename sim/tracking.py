"""Tracking geometry, the observation of Eq. 4 and the reward of Eqs. 6-9.

Everything here is pure numpy over arrays of states shaped ``(N, 4)`` (see
:mod:`sim.dynamics`), so the env, the vectorised env, the MAVLink vehicle and the flight
controller all compute the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from sim.dynamics import HEADING, SPEED, UAV_LIMITS, Limits, X, Y, wrap_angle

OBS_DIM = 6
"""s = [x, y, phi, v, psi, d] (Eq. 4)."""

ACT_DIM = 2
"""a = [omega, n] (Eq. 5)."""

EPISODE_STEPS = 400
"""§4.1: an episode has 400 decision steps of dt = 1 s."""

D_MAX_M = 6000.0
"""d_max, the detection range: the normaliser of Eq. 6 and of d in Eq. 4."""

REWARD_TERMS = ("r_d", "r_psi", "r_e")
"""The terms of Eq. 9, as the world reports them and the envs put them in ``info``."""


def distance(uav: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Horizontal UAV-target distance d_t in metres."""
    return np.hypot(target[..., X] - uav[..., X], target[..., Y] - uav[..., Y])


def bearing(uav: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Compass bearing of the UAV->target line, clockwise from north, rad."""
    return np.arctan2(target[..., X] - uav[..., X], target[..., Y] - uav[..., Y])


def los_angle(uav: np.ndarray, target: np.ndarray) -> np.ndarray:
    """psi_t: signed angle from the UAV's velocity (heading) to the UAV->target line.

    Positive when the target lies clockwise (to the right) of the heading; in [-pi, pi).
    """
    return wrap_angle(bearing(uav, target) - uav[..., HEADING])


@dataclass(frozen=True)
class ObservationScales:
    """Normalisation of Eq. 4's state to [-1, 1]; values outside are clipped."""

    position_m: float = 2500.0
    """x and y are divided by this: half the 5000 m arena side (§4.1)."""
    d_max_m: float = D_MAX_M
    """d maps [0, d_max] -> [-1, 1]; d_max is the detection range of Eq. 6."""
    limits: Limits = UAV_LIMITS
    """v maps [speed_min, speed_max] -> [-1, 1]: the task's UAV limits
    (:class:`sim.world.TrackingWorld` passes ``task.uav_limits``)."""


def observation(
    uav: np.ndarray, target: np.ndarray, scales: ObservationScales = ObservationScales()
) -> np.ndarray:
    """Eq. 4, s = [x, y, phi, v, psi, d], each normalised to [-1, 1], as float32 ``(N, 6)``."""
    lim = scales.limits
    speed01 = (uav[..., SPEED] - lim.speed_min) / (lim.speed_max - lim.speed_min)
    obs = np.stack(
        [
            uav[..., X] / scales.position_m,
            uav[..., Y] / scales.position_m,
            uav[..., HEADING] / np.pi,
            2.0 * speed01 - 1.0,
            los_angle(uav, target) / np.pi,
            2.0 * distance(uav, target) / scales.d_max_m - 1.0,
        ],
        axis=-1,
    )
    return np.clip(obs, -1.0, 1.0).astype(np.float32)


def unnormalise_observation(
    obs: np.ndarray, scales: ObservationScales = ObservationScales()
) -> dict[str, np.ndarray]:
    """Invert :func:`observation` (exact inside the clipping range)."""
    obs = np.asarray(obs, dtype=np.float64)
    lim = scales.limits
    return {
        "x": obs[..., 0] * scales.position_m,
        "y": obs[..., 1] * scales.position_m,
        "heading": obs[..., 2] * np.pi,
        "speed": lim.speed_min + (obs[..., 3] + 1.0) / 2.0 * (lim.speed_max - lim.speed_min),
        "psi": obs[..., 4] * np.pi,
        "distance": (obs[..., 5] + 1.0) / 2.0 * scales.d_max_m,
    }


def scale_action(
    action: np.ndarray, turn_rate_max: float | np.ndarray, accel_max: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 5: actions in [-1, 1]^2 (clipped) -> (omega rad/s, n m/s^2).

    ``turn_rate_max`` and ``accel_max`` are the UAV limits, scalars or one per row.
    """
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    return a[..., 0] * turn_rate_max, a[..., 1] * accel_max


BandMode = Literal["band", "eq8"]


@dataclass(frozen=True)
class RewardParams:
    """Constants of Eqs. 6-9 (§4.1)."""

    delta: float = 0.7
    """Weight of the distance term r_d (Eq. 6)."""
    d_max_m: float = D_MAX_M
    """Normaliser of Eq. 6."""
    epsilon: float = 0.4
    """Weight of the psi-change term r_psi (Eq. 7)."""
    capture_radius_m: float = 100.0
    """D: the tracking distance; r_e = r_capture inside it (Eq. 8, §4.1)."""
    penalty_radius_m: float = 500.0
    """L: beyond it r_e = p_far (§4.1). Ignored with ``band_mode="eq8"``."""
    r_capture: float = 3.0
    """r > 0 of Eq. 8."""
    p_far: float = -1.0
    """p < 0 of Eq. 8."""
    band_mode: BandMode = "band"
    """``"band"`` (default, §4.1): +r if d < D, p if d > L, 0 between.
    ``"eq8"``: Eq. 8 literally, p whenever d >= D."""
    wrap_psi_change: bool = True
    """Take |psi_t - psi_{t-1}| as the wrapped angle difference (so a swing across
    +-pi counts as small). False uses the raw difference of the wrapped angles."""

    def __post_init__(self) -> None:
        if self.band_mode not in ("band", "eq8"):
            raise ValueError(f"band_mode must be 'band' or 'eq8', got {self.band_mode!r}")
        if self.capture_radius_m <= 0 or self.penalty_radius_m < self.capture_radius_m:
            raise ValueError("need 0 < capture_radius_m <= penalty_radius_m")


def reward_terms(
    d: np.ndarray, psi: np.ndarray, psi_prev: np.ndarray, params: RewardParams = RewardParams()
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The three terms (r_d, r_psi, r_e) of Eq. 9, each shaped like ``d``."""
    d = np.asarray(d, dtype=np.float64)
    r_d = -params.delta * d / params.d_max_m  # Eq. 6
    dpsi = np.asarray(psi, dtype=np.float64) - np.asarray(psi_prev, dtype=np.float64)
    if params.wrap_psi_change:
        dpsi = wrap_angle(dpsi)
    r_psi = -params.epsilon * np.abs(dpsi)  # Eq. 7
    inside = d < params.capture_radius_m
    if params.band_mode == "band":  # §4.1
        far = d > params.penalty_radius_m
    else:  # Eq. 8 as printed
        far = ~inside
    r_e = np.where(inside, params.r_capture, np.where(far, params.p_far, 0.0))  # Eq. 8
    return r_d, r_psi, r_e


def reward(
    d: np.ndarray, psi: np.ndarray, psi_prev: np.ndarray, params: RewardParams = RewardParams()
) -> np.ndarray:
    """r = r_d + r_psi + r_e (Eq. 9)."""
    r_d, r_psi, r_e = reward_terms(d, psi, psi_prev, params)
    return r_d + r_psi + r_e
