"""The moving target, stepped exactly as :class:`sim.world.TrackingWorld` steps it.

At each decision step k (every ``task.target_limits.dt`` = 1 s of target time) the motion
model gives the controls from the target and UAV states at k, clipped by the task's target
limits, and Eq. 1 (:func:`sim.dynamics.kinematics_step`, full ``dt``) gives the state at
k + 1. The noise for step k is ``noise_dim`` standard normals drawn from
``np.random.default_rng(seed)`` after the task's start variation (``Task.draw_start``:
jitter, UAV start, target phase), the same numbers the world draws for an episode reset
with that seed.

Between decision steps the target moves in a straight line from its state at k to its
state at k + 1. That is Eq. 1's own motion (the new heading and speed hold over the whole
step), so every broadcast position is exact, not an approximation, and at whole steps it
equals the world's position bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from sim.dynamics import HEADING, SPEED, X, Y, kinematics_step
from sim.tasks import Task


class TargetEmulator:
    """The target of one task, advanced by simulated time."""

    def __init__(self, task: Task, seed: int | None = None) -> None:
        self.task = task
        self.seed = task.seed if seed is None else int(seed)
        self.rng = np.random.default_rng(self.seed)
        _, start, self.clock0 = task.draw_start(self.rng)
        """The step the motion's clock starts at (the target's phase, ``Task.draw_start``)."""
        self.dt = task.target_limits.dt
        self.step_index = 0
        """Decision steps taken (k)."""
        self.start_time_s: float | None = None
        """Simulated time of target step 0; None until :meth:`start`."""
        self.prev = start
        self.next = start.copy()

    @property
    def started(self) -> bool:
        return self.start_time_s is not None

    def start(self, now_s: float, uav: np.ndarray) -> None:
        """Begin moving at simulated time ``now_s`` (step 0), given the UAV's state."""
        if self.start_time_s is None:
            self.start_time_s = now_s
            self._decide(uav)

    def _decide(self, uav: np.ndarray) -> None:
        """Draw step k's noise and compute the state at k + 1 (one world step, Eq. 1)."""
        motion = self.task.motion
        noise = self.rng.standard_normal((1, motion.noise_dim))
        target = self.prev.reshape(1, 4)
        omega, n = motion.controls(
            (self.clock0 + self.step_index) * self.dt,
            target,
            np.asarray(uav).reshape(1, 4),
            noise,
            self.dt,
        )
        self.next = kinematics_step(target, omega, n, self.task.target_limits)[0]

    def advance(self, now_s: float, uav: np.ndarray) -> None:
        """Take every decision step whose time has come by ``now_s``."""
        if self.start_time_s is None:
            return
        while now_s - self.start_time_s >= (self.step_index + 1) * self.dt - 1e-9:
            self.prev = self.next
            self.step_index += 1
            self._decide(uav)

    def state_at(self, now_s: float) -> np.ndarray:
        """``[x, y, heading, speed]`` at ``now_s``: state k at whole step k, then along the
        straight segment to k + 1 with the heading and speed of k + 1 (Eq. 1)."""
        if self.start_time_s is None:
            return self.prev.copy()
        frac = (now_s - self.start_time_s) / self.dt - self.step_index
        if frac <= 1e-9:  # at a whole step: the world's state there, exactly
            return self.prev.copy()
        frac = min(frac, 1.0)
        out = self.next.copy()
        out[X] = self.prev[X] + frac * (self.next[X] - self.prev[X])
        out[Y] = self.prev[Y] + frac * (self.next[Y] - self.prev[Y])
        return out

    @staticmethod
    def velocity_ne(state: np.ndarray) -> tuple[float, float]:
        """(north, east) velocity of a state row, m/s."""
        v, h = float(state[SPEED]), float(state[HEADING])
        return v * math.cos(h), v * math.sin(h)
