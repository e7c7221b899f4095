"""Roll out a policy on a task for several seeded episodes and compute tracking metrics."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mavtrack.env import EPISODE_STEPS
from mavtrack.metrics import batch_episode_metrics, summarize
from mavtrack.policy import Policy
from mavtrack.vector_env import TrackingVectorEnv
from sim.tasks import Task, resolve_task
from sim.tracking import RewardParams


@dataclass
class Rollout:
    """Per-step arrays of a batch of episodes, shaped ``(T, N, ...)``."""

    uav: np.ndarray
    """(T + 1, N, 4) UAV states, the initial one first."""
    target: np.ndarray
    """(T + 1, N, 4) target states."""
    actions: np.ndarray
    """(T, N, 2) normalised actions."""
    rewards: np.ndarray
    """(T, N)."""
    distances: np.ndarray
    """(T, N) metres, after each step."""
    seeds: list[int] = field(default_factory=list)
    reward_terms: dict[str, np.ndarray] = field(default_factory=dict)
    """``r_d``, ``r_psi``, ``r_e`` (Eqs. 6-8), each ``(T, N)``; they sum to ``rewards``."""
    dt: float = 1.0
    """Seconds of vehicle time per step."""


@dataclass
class EvalResult:
    task: str
    policy: str
    seed: int
    summary: dict[str, Any]
    episodes: list[dict[str, Any]]
    rollout: Rollout | None = None


def rollout(
    policy: Policy,
    task: Task,
    seeds: list[int],
    steps: int = EPISODE_STEPS,
    reward_params: RewardParams | None = None,
) -> Rollout:
    """Run ``len(seeds)`` episodes of ``task`` side by side; episode i uses ``seeds[i]``."""
    n = len(seeds)
    env = TrackingVectorEnv(num_envs=n, task=task, reward_params=reward_params, max_steps=steps)
    obs, _ = env.reset(seed=list(seeds))
    policy.reset(n)
    uav = np.empty((steps + 1, n, 4))
    target = np.empty((steps + 1, n, 4))
    actions = np.empty((steps, n, 2), dtype=np.float32)
    rewards = np.empty((steps, n))
    distances = np.empty((steps, n))
    terms = {k: np.empty((steps, n)) for k in ("r_d", "r_psi", "r_e")}
    uav[0], target[0] = env.world.uav, env.world.target
    for t in range(steps):
        a = np.asarray(policy.act(obs), dtype=np.float32).reshape(n, 2)
        obs, r, _term, _trunc, info = env.step(a)
        actions[t], rewards[t], distances[t] = a, r, info["distance"]
        for k, v in terms.items():
            v[t] = info[k]
        uav[t + 1], target[t + 1] = env.world.uav, env.world.target
    dt = float(task.uav_limits.dt)
    return Rollout(uav, target, actions, rewards, distances, list(seeds), terms, dt)


def evaluate(
    policy: Policy,
    task: str | Task,
    episodes: int = 20,
    seed: int | None = None,
    steps: int = EPISODE_STEPS,
    reward_params: RewardParams | None = None,
    keep_rollout: bool = False,
) -> EvalResult:
    """Evaluate ``policy`` on ``episodes`` episodes with seeds ``seed, seed+1, ...``.

    ``seed`` defaults to the task's own seed.
    """
    task = resolve_task(task)
    base = task.seed if seed is None else int(seed)
    seeds = [base + i for i in range(episodes)]
    ro = rollout(policy, task, seeds, steps, reward_params)
    rp = reward_params or RewardParams()
    per_ep = batch_episode_metrics(ro.distances, ro.rewards, rp.capture_radius_m)
    for s, m in zip(seeds, per_ep, strict=True):
        m["seed"] = s
    return EvalResult(
        task=task.name,
        policy=getattr(policy, "name", type(policy).__name__),
        seed=base,
        summary=summarize(per_ep),
        episodes=per_ep,
        rollout=ro if keep_rollout else None,
    )
