"""Planar kinematics of the paper, Eq. 1, vectorised over N bodies.

State arrays have shape ``(N, 4)`` with columns :data:`X`, :data:`Y`, :data:`HEADING`,
:data:`SPEED`: x is east (m), y is north (m), heading is clockwise from north (rad,
the MAVLink yaw convention, wrapped to [-pi, pi)), speed is ground speed (m/s).

Eq. 1 (§2.1), with the new heading and speed used in the position update::

    phi_{t+1} = phi_t + omega_t dt
    v_{t+1}   = v_t + n_t dt
    x_{t+1}   = x_t + v_{t+1} sin(phi_{t+1}) dt
    y_{t+1}   = y_t + v_{t+1} cos(phi_{t+1}) dt

The same function moves the UAV (env, MAVLink vehicle, controller's predictor) and the
target (with the target's limits).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

X, Y, HEADING, SPEED = 0, 1, 2, 3
STATE_DIM = 4


@dataclass(frozen=True)
class Limits:
    """Bounds on speed, acceleration and turn rate (§4.1), and the decision period."""

    speed_min: float = 0.0
    """Minimum ground speed, m/s. A quadrotor can hover, so 0."""
    speed_max: float = 20.0
    """Maximum ground speed, m/s."""
    accel_max: float = 2.0
    """|n| bound, m/s^2."""
    turn_rate_max: float = 3.0
    """|omega| bound, rad/s (printed "3/s^2" in §4.1; it is a rate)."""
    dt: float = 1.0
    """Decision period, s."""

    def __post_init__(self) -> None:
        if not (self.speed_max > self.speed_min >= 0.0):
            raise ValueError(
                f"need 0 <= speed_min < speed_max, got {self.speed_min}, {self.speed_max}"
            )
        if self.accel_max <= 0 or self.turn_rate_max <= 0 or self.dt <= 0:
            raise ValueError("accel_max, turn_rate_max and dt must be positive")


UAV_LIMITS = Limits()
"""The paper's UAV limits (§4.1)."""

TARGET_LIMITS = Limits(speed_max=15.0, accel_max=0.25, turn_rate_max=3.0)
"""The paper's target limits (§4.1, §4.2): speed in [0, 15], accel clipped to ±0.25."""


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def clip_controls(
    turn_rate: np.ndarray, accel: np.ndarray, limits: Limits
) -> tuple[np.ndarray, np.ndarray]:
    """Clip (omega, n) to the limits' bounds."""
    omega = np.clip(turn_rate, -limits.turn_rate_max, limits.turn_rate_max)
    n = np.clip(accel, -limits.accel_max, limits.accel_max)
    return omega, n


def kinematics_step(
    state: np.ndarray,
    turn_rate: np.ndarray | float,
    accel: np.ndarray | float,
    limits: Limits = UAV_LIMITS,
    dt: float | None = None,
) -> np.ndarray:
    """Advance ``state`` by one step of Eq. 1 and return the new state.

    ``turn_rate`` (omega, rad/s) and ``accel`` (n, m/s^2) are clipped to ``limits``;
    the new speed is clipped to [speed_min, speed_max] and the new heading wrapped to
    [-pi, pi). ``dt`` defaults to ``limits.dt``; the MAVLink vehicle integrates the
    same equation at its physics rate with a smaller ``dt``.
    """
    dt = limits.dt if dt is None else dt
    state = np.asarray(state, dtype=np.float64)
    omega, n = clip_controls(np.asarray(turn_rate), np.asarray(accel), limits)
    heading = wrap_angle(state[..., HEADING] + omega * dt)
    speed = np.clip(state[..., SPEED] + n * dt, limits.speed_min, limits.speed_max)
    out = np.empty_like(state)
    out[..., X] = state[..., X] + speed * np.sin(heading) * dt
    out[..., Y] = state[..., Y] + speed * np.cos(heading) * dt
    out[..., HEADING] = heading
    out[..., SPEED] = speed
    return out


def make_state(x: float, y: float, heading: float = 0.0, speed: float = 0.0) -> np.ndarray:
    """One state row ``[x, y, heading, speed]`` as float64."""
    return np.array([x, y, heading, speed], dtype=np.float64)
