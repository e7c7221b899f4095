"""A natively vectorised ``mavtrack/Tracking-v0``: N episodes stepped as one numpy batch.

Episode ``i`` with seed ``s + i`` is step-for-step the episode of a single
:class:`mavtrack.env.TrackingEnv` reset with seed ``s + i``, as in
``gymnasium.vector.SyncVectorEnv``, and autoreset follows the same ``NEXT_STEP`` mode.
Each episode may have its own task (``tasks=[...]``), which is how Meta-TD3 collects
from several tasks at once.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from mavtrack.env import body_info
from sim.tasks import Task, resolve_task
from sim.tracking import ACT_DIM, EPISODE_STEPS, OBS_DIM, REWARD_TERMS, RewardParams
from sim.world import TrackingWorld


class TrackingVectorEnv(VectorEnv):
    """``num_envs`` tracking episodes in one batch (see :class:`mavtrack.env.TrackingEnv`).

    ``info`` holds arrays of shape ``(num_envs,)``: ``distance``, ``psi``, ``t``, the
    reward terms, and ``uav`` / ``target`` dicts of arrays; each key ``k`` comes with a
    boolean mask ``_k``, as gymnasium's vector envs do.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        task: str | Task = "task1",
        tasks: Sequence[str | Task] | None = None,
        reward_params: RewardParams | None = None,
        max_steps: int = EPISODE_STEPS,
        terminate_distance_m: float | None = None,
        max_episode_steps: int | None = None,
    ) -> None:
        if tasks is not None:
            resolved = [resolve_task(t) for t in tasks]
            num_envs = len(resolved)
        else:
            one = resolve_task(task)
            resolved = [one] * int(num_envs)
        if num_envs < 1:
            raise ValueError("num_envs must be >= 1")
        self.num_envs = int(num_envs)
        self.max_steps = int(max_episode_steps or max_steps)
        self.reward_params = reward_params or RewardParams()
        self.terminate_distance_m = terminate_distance_m
        self.world = TrackingWorld(resolved, self.reward_params, self.max_steps)
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(ACT_DIM,), dtype=np.float32)
        self.single_observation_space = spaces.Box(-1.0, 1.0, shape=(OBS_DIM,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        self._done = np.zeros(self.num_envs, dtype=bool)

    @property
    def tasks(self) -> list[Task]:
        return self.world.tasks

    def _set_tasks(self, tasks: Sequence[Task]) -> None:
        for i, t in enumerate(tasks):
            self.world.set_task(i, t)

    def _info(self, terms: dict[str, np.ndarray] | None) -> dict[str, Any]:
        w = self.world
        info: dict[str, Any] = {
            "uav": body_info(w.uav),
            "target": body_info(w.target),
            "distance": w.distance(),
            "psi": w.psi.copy(),
            "t": w.t.copy(),
        }
        if terms is not None:
            for key in REWARD_TERMS:
                info[key] = terms[key]
        mask = np.ones(self.num_envs, dtype=bool)
        for key in list(info):
            info["_" + key] = mask
        return info

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else seed
            if len(seeds) != self.num_envs:
                raise ValueError(f"need {self.num_envs} seeds, got {len(seeds)}")
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        if options:
            if "tasks" in options:
                self._set_tasks([resolve_task(t) for t in options["tasks"]])
            elif "task" in options:
                self._set_tasks([resolve_task(options["task"])] * self.num_envs)
        self.world.reset(self._rngs)
        self._done[:] = False
        return self.world.observe(), self._info(None)

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        a = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, ACT_DIM)
        if not np.all(np.isfinite(a)):
            raise ValueError("actions must be finite")
        resetting = self._done.copy()
        terms = self.world.step_normalised(a)
        rewards = terms["reward"]
        d = terms["distance"]
        terminated = (
            d > self.terminate_distance_m
            if self.terminate_distance_m is not None
            else np.zeros(self.num_envs, dtype=bool)
        )
        truncated = self.world.t >= self.max_steps
        if resetting.any():
            # NEXT_STEP autoreset: envs that ended last step restart now; action ignored.
            self.world.reset(self._rngs, mask=resetting)
            rewards = np.where(resetting, 0.0, rewards)
            terminated = terminated & ~resetting
            truncated = truncated & ~resetting
        self._done = terminated | truncated
        return (
            self.world.observe(),
            rewards.astype(np.float64),
            terminated,
            truncated,
            self._info(terms),
        )
