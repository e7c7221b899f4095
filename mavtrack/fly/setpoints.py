"""From a policy action to the velocity + yaw setpoint that is flown, with the limits.

Per decision (the trained period, 1 s):

1. The action a in [-1, 1]^2 is checked: a NaN, an infinity or a value outside
   [-1, 1] is never sent. The step holds instead (zero velocity at the current
   heading) and is counted.
2. Eq. 5: (omega, n) = (a_0 turn_rate_max, a_1 accel_max) with the scales' limits.
3. Eq. 1 (:func:`sim.mavlink.protocol.setpoint.eq1_setpoint`, which calls
   ``kinematics_step``): the heading and speed reached after the step from the measured
   state, as velocity (north, east) along that heading and yaw = that heading; sent as
   SET_POSITION_TARGET_LOCAL_NED, MAV_FRAME_LOCAL_NED, type mask 2503.
4. ``--max-speed`` caps the commanded speed.
5. ``--fence-radius`` around the origin: a setpoint whose stopping point (one step at
   the commanded speed, then braking at accel_max) lies outside the fence and further
   out than the vehicle is, is replaced by a hold. Setpoints that head back in pass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.dynamics import HEADING, SPEED, Limits, X, Y
from sim.mavlink.protocol.setpoint import eq1_setpoint

ACTION_TOLERANCE = 1e-6


@dataclass(frozen=True)
class Setpoint:
    """A velocity + yaw setpoint (LOCAL_NED, mask 2503) and why it is what it is."""

    vn: float
    ve: float
    yaw: float
    kind: str = "policy"
    """``policy``, ``hold`` (failsafe or bad output), ``fence``."""

    @property
    def speed(self) -> float:
        return math.hypot(self.vn, self.ve)

    @classmethod
    def hold(cls, heading_rad: float, kind: str = "hold") -> Setpoint:
        """Zero velocity, keep the heading: hover in place."""
        return cls(0.0, 0.0, float(heading_rad), kind)


def valid_action(action: np.ndarray) -> bool:
    """Two finite numbers within [-1, 1]."""
    a = np.asarray(action, dtype=np.float64).reshape(-1)
    return (
        a.shape == (2,)
        and bool(np.all(np.isfinite(a)))
        and bool(np.all(np.abs(a) <= 1.0 + ACTION_TOLERANCE))
    )


def action_to_controls(action: np.ndarray, limits: Limits) -> tuple[float, float]:
    """Eq. 5: (omega rad/s, n m/s^2) for an action in [-1, 1]^2."""
    a = np.clip(np.asarray(action, dtype=np.float64).reshape(2), -1.0, 1.0)
    return float(a[0]) * limits.turn_rate_max, float(a[1]) * limits.accel_max


@dataclass(frozen=True)
class SafetyLimits:
    max_speed_m_s: float | None = None
    fence_radius_m: float | None = None

    def __post_init__(self) -> None:
        if self.max_speed_m_s is not None and not self.max_speed_m_s > 0:
            raise ValueError(f"max speed must be positive, got {self.max_speed_m_s}")
        if self.fence_radius_m is not None and not self.fence_radius_m > 0:
            raise ValueError(f"fence radius must be positive, got {self.fence_radius_m}")


def outside_fence(state: np.ndarray, sp: Setpoint, limits: Limits, radius_m: float) -> bool:
    """Whether ``sp`` would carry the vehicle (with its braking distance) past the fence."""
    x, y = float(state[X]), float(state[Y])
    v = sp.speed
    reach = v * limits.dt + v * v / (2.0 * limits.accel_max)
    if v > 1e-9:
        sx, sy = x + sp.ve / v * reach, y + sp.vn / v * reach
    else:
        sx, sy = x, y
    r_stop, r_now = math.hypot(sx, sy), math.hypot(x, y)
    return r_stop > radius_m and r_stop > r_now


def decide_setpoint(
    action: np.ndarray, state: np.ndarray, limits: Limits, safety: SafetyLimits = SafetyLimits()
) -> Setpoint:
    """The setpoint for ``action`` at ``state`` (module docstring); a hold if invalid."""
    heading = float(state[HEADING])
    if not valid_action(action):
        return Setpoint.hold(heading, "invalid")
    omega, n = action_to_controls(action, limits)
    vn, ve, yaw = eq1_setpoint(heading, float(state[SPEED]), omega, n, limits)
    sp = Setpoint(vn, ve, yaw)
    if safety.max_speed_m_s is not None and sp.speed > safety.max_speed_m_s:
        k = safety.max_speed_m_s / sp.speed
        sp = Setpoint(vn * k, ve * k, yaw, "max-speed")
    if safety.fence_radius_m is not None and outside_fence(
        state, sp, limits, safety.fence_radius_m
    ):
        return Setpoint.hold(heading, "fence")
    return sp
