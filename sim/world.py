"""A batch of N independent tracking episodes, stepped together in numpy.

This is the single world model behind the gymnasium env (N = 1), the native vector env,
and fast rollouts. Each episode has its own task and its own generator, so episode ``i``
of a batch is bit-for-bit the episode a single env would run with the same task and seed.

Step order (one decision period dt):

1. the target's controls come from its motion model and the states at t (the motion's
   clock reads t plus the episode's phase, ``Task.draw_start``);
2. the UAV moves by Eq. 1 with its (clipped) action, the target by Eq. 1 with its limits;
3. d_{t+1}, psi_{t+1} and the reward of Eqs. 6-9 are computed.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sim.dynamics import STATE_DIM, Limits, kinematics_step
from sim.targets import MotionModel
from sim.tasks import Task
from sim.tracking import (
    EPISODE_STEPS,
    OBS_DIM,
    REWARD_TERMS,
    ObservationScales,
    RewardParams,
    distance,
    los_angle,
    observation,
    reward_terms,
    scale_action,
)


def draw_target_noise(motion: MotionModel, rng: np.random.Generator, steps: int) -> np.ndarray:
    """The ``(steps, noise_dim)`` standard normals one episode of ``motion`` consumes.

    Drawing them one step at a time from the same generator gives the same numbers.
    """
    return rng.standard_normal((steps, motion.noise_dim))


class TrackingWorld:
    """N tracking episodes with per-episode tasks and generators."""

    def __init__(
        self,
        tasks: Sequence[Task],
        reward_params: RewardParams = RewardParams(),
        max_steps: int = EPISODE_STEPS,
    ) -> None:
        if not tasks:
            raise ValueError("TrackingWorld needs at least one task")
        self.n = len(tasks)
        self.tasks: list[Task] = list(tasks)
        self.reward_params = reward_params
        self.max_steps = int(max_steps)
        self._noise_dim = max(t.motion.noise_dim for t in self.tasks)
        self.uav = np.zeros((self.n, STATE_DIM))
        self.target = np.zeros((self.n, STATE_DIM))
        self.t = np.zeros(self.n, dtype=np.int64)
        self.clock0 = np.zeros(self.n, dtype=np.int64)
        """The step each episode's target motion clock started at (``Task.draw_start``)."""
        self.psi = np.zeros(self.n)
        self.noise = np.zeros((self.n, self.max_steps, self._noise_dim))
        self._regroup()

    def _regroup(self) -> None:
        """Index sets of episodes sharing a task, for vectorised target controls."""
        groups: dict[int, list[int]] = {}
        for i, task in enumerate(self.tasks):
            groups.setdefault(id(task), []).append(i)
        self._groups = [(self.tasks[idx[0]], np.array(idx)) for idx in groups.values()]
        # Observations (Eq. 4) and actions (Eq. 5) are scaled by each task's UAV limits.
        by_limits: dict[Limits, list[int]] = {}
        for i, task in enumerate(self.tasks):
            by_limits.setdefault(task.uav_limits, []).append(i)
        self._obs_groups = [
            (ObservationScales(limits=lim), np.array(idx)) for lim, idx in by_limits.items()
        ]
        self.turn_rate_max = np.array([t.uav_limits.turn_rate_max for t in self.tasks])
        self.accel_max = np.array([t.uav_limits.accel_max for t in self.tasks])
        dts = {t.uav_limits.dt for t in self.tasks} | {t.target_limits.dt for t in self.tasks}
        if len(dts) != 1:
            raise ValueError(f"all tasks in a world need one dt, got {sorted(dts)}")
        self.dt = dts.pop()

    def set_task(self, i: int, task: Task) -> None:
        """Give episode ``i`` a new task (applies from its next reset)."""
        self.tasks[i] = task
        if task.motion.noise_dim > self._noise_dim:
            self._noise_dim = task.motion.noise_dim
            pad = np.zeros((self.n, self.max_steps, self._noise_dim))
            pad[..., : self.noise.shape[-1]] = self.noise
            self.noise = pad
        self._regroup()

    def reset(self, rngs: Sequence[np.random.Generator], mask: np.ndarray | None = None) -> None:
        """Reset the episodes where ``mask`` is True (all by default), using ``rngs[i]``."""
        idx = range(self.n) if mask is None else np.flatnonzero(mask)
        for i in idx:
            task = self.tasks[i]
            uav, target, clock0 = task.draw_start(rngs[i])
            self.uav[i], self.target[i] = uav, target
            self.t[i] = 0
            self.clock0[i] = clock0
            self.noise[i] = 0.0
            k = task.motion.noise_dim
            if k:
                self.noise[i, :, :k] = draw_target_noise(task.motion, rngs[i], self.max_steps)
        self.psi = los_angle(self.uav, self.target)

    def observe(self) -> np.ndarray:
        """Eq. 4 observations, float32 ``(N, 6)``, normalised by each task's UAV limits."""
        if len(self._obs_groups) == 1:
            return observation(self.uav, self.target, self._obs_groups[0][0])
        obs = np.empty((self.n, OBS_DIM), dtype=np.float32)
        for scales, idx in self._obs_groups:
            obs[idx] = observation(self.uav[idx], self.target[idx], scales)
        return obs

    def distance(self) -> np.ndarray:
        return distance(self.uav, self.target)

    def next_target(self) -> np.ndarray:
        """The targets' states after this step (step 1 of the module docstring), ``(N, 4)``.

        They depend on the states at t only, not on this step's UAV action, so a planner
        may read them before choosing the action (``mavtrack/hindsight.py``).
        """
        new_target = np.empty_like(self.target)
        step_idx = np.minimum(self.t, self.max_steps - 1)
        for task, idx in self._groups:
            noise = self.noise[idx, step_idx[idx]]
            omega_t, n_t = task.motion.controls(
                (self.t[idx] + self.clock0[idx]) * self.dt,
                self.target[idx],
                self.uav[idx],
                noise,
                self.dt,
            )
            new_target[idx] = kinematics_step(self.target[idx], omega_t, n_t, task.target_limits)
        return new_target

    def step_normalised(self, actions: np.ndarray) -> dict[str, np.ndarray]:
        """:meth:`step` with actions in [-1, 1]^2, ``(N, 2)``, scaled by Eq. 5."""
        return self.step(*scale_action(actions, self.turn_rate_max, self.accel_max))

    def step(self, turn_rate: np.ndarray, accel: np.ndarray) -> dict[str, np.ndarray]:
        """Advance every episode one step with UAV controls in physical units.

        Returns the reward and its terms, each ``(N,)``.
        """
        new_target = self.next_target()
        new_uav = np.empty_like(self.uav)
        for task, idx in self._groups:
            new_uav[idx] = kinematics_step(
                self.uav[idx], np.asarray(turn_rate)[idx], np.asarray(accel)[idx], task.uav_limits
            )
        self.uav, self.target = new_uav, new_target
        self.t += 1
        psi_prev = self.psi
        self.psi = los_angle(self.uav, self.target)
        d = distance(self.uav, self.target)
        r_d, r_psi, r_e = reward_terms(d, self.psi, psi_prev, self.reward_params)
        terms = dict(zip(REWARD_TERMS, (r_d, r_psi, r_e), strict=True))
        return {"reward": r_d + r_psi + r_e, **terms, "distance": d}
