"""A classical guidance baseline: predictive pursuit with speed matching and a standoff.

It sees only the env's observation (Eq. 4), acts through the same normalised action
space and limits as a learned policy, and is registered as the policy ``pursuit``.

Per step, for every episode in the batch:

1. Reconstruct the UAV state and the target position from the observation
   (target = UAV + d (sin(phi + psi), cos(phi + psi))).
2. Estimate the target velocity by an exponential moving average of its displacement.
3. Predict the target ``lead_s`` seconds ahead and head for that point: the heading
   command is its bearing (less ``psi_hold`` times the current psi), so psi changes
   little from step to step and the psi-change penalty (Eq. 7) stays small.
4. Command the speed v* = clip(closing speed + k (d - r_standoff)), capped by the braking
   bound sqrt(2 a_max (d - r_standoff)) so the UAV never overshoots the standoff circle,
   and convert (heading, v*) to (omega, n) within the limits.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sim.dynamics import UAV_LIMITS, Limits, wrap_angle
from sim.tracking import ObservationScales, unnormalise_observation

if TYPE_CHECKING:
    from sim.tasks import Task


@dataclass(frozen=True)
class PursuitParams:
    """Gains of the pursuit law.

    Defaults: the best of a 450-trial random search on train-1..train-5 (never on the
    test tasks) by ``tools/tune_pursuit.py``, rounded.
    """

    standoff_m: float = 80.0
    """Distance the speed law settles at; inside it the UAV only turns and brakes."""
    speed_gain: float = 0.45
    """k: commanded closing speed per metre beyond the standoff, 1/s."""
    lead_s: float = 0.0
    """How far ahead the target is predicted, s."""
    velocity_smoothing: float = 0.67
    """EMA weight of the newest target-displacement sample, in (0, 1]."""
    brake_margin: float = 1.0
    """Fraction of a_max assumed for braking in the speed cap."""
    psi_hold: float = 0.85
    """kappa in [0, 1]: the heading command is bearing - kappa psi_t, so psi_{t+1} aims
    at kappa psi_t rather than 0. Eq. 7 penalises the change of psi, not psi itself, so
    holding part of the current psi halves the penalty of an unpredictable target."""


class PursuitPolicy:
    """Batched, stateful pursuit controller (see the module docstring)."""

    name = "pursuit"

    def __init__(
        self,
        params: PursuitParams = PursuitParams(),
        limits: Limits = UAV_LIMITS,
        scales: ObservationScales = ObservationScales(),
    ) -> None:
        self.params = params
        self.limits = limits
        self.scales = scales
        self._prev_target: np.ndarray | None = None
        self._vel: np.ndarray | None = None

    @classmethod
    def for_task(cls, task: Task, params: PursuitParams = PursuitParams()) -> PursuitPolicy:
        """Pursuit with ``task``'s UAV limits: its Eq. 1 bounds and decision period, and the
        speed scale of the Eq. 4 observation the env builds for that task."""
        lim = task.uav_limits
        return cls(params, limits=lim, scales=ObservationScales(limits=lim))

    def reset(self, num_envs: int = 1) -> None:
        """Forget the target-velocity estimate (call at every episode start)."""
        self._prev_target = None
        self._vel = np.zeros((num_envs, 2))

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions in [-1, 1]^2, shape (N, 2), for observations (N, 6)."""
        obs = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        p, lim = self.params, self.limits
        s = unnormalise_observation(obs, self.scales)
        uav_xy = np.stack([s["x"], s["y"]], axis=-1)
        bearing = s["heading"] + s["psi"]
        target_xy = uav_xy + s["distance"][:, None] * np.stack(
            [np.sin(bearing), np.cos(bearing)], axis=-1
        )
        if self._vel is None or self._vel.shape[0] != obs.shape[0]:
            self.reset(obs.shape[0])
        if self._prev_target is not None:
            sample = (target_xy - self._prev_target) / lim.dt
            a = p.velocity_smoothing
            self._vel = (1.0 - a) * self._vel + a * sample
        self._prev_target = target_xy

        aim = target_xy + self._vel * p.lead_s
        rel = aim - uav_xy
        d_aim = np.hypot(rel[:, 0], rel[:, 1])
        heading_cmd = np.arctan2(rel[:, 0], rel[:, 1]) - p.psi_hold * s["psi"]
        omega = wrap_angle(heading_cmd - s["heading"]) / lim.dt

        los = rel / np.maximum(d_aim, 1e-6)[:, None]
        closing = np.sum(self._vel * los, axis=-1)  # target speed along the line of sight
        gap = d_aim - p.standoff_m
        v_cmd = closing + p.speed_gain * gap
        v_brake = np.sqrt(2.0 * p.brake_margin * lim.accel_max * np.maximum(gap, 0.0))
        v_cmd = np.clip(np.minimum(v_cmd, np.maximum(closing, 0.0) + v_brake), 0.0, lim.speed_max)
        accel = (v_cmd - s["speed"]) / lim.dt

        action = np.stack([omega / lim.turn_rate_max, accel / lim.accel_max], axis=-1)
        return np.clip(action, -1.0, 1.0).astype(np.float32)
