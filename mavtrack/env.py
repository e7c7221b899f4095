"""The gymnasium env ``mavtrack/Tracking-v0``: one UAV tracks one moving ground target."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mavtrack import register_env
from sim.dynamics import HEADING, SPEED, X, Y
from sim.tasks import Task, resolve_task
from sim.tracking import ACT_DIM, EPISODE_STEPS, OBS_DIM, REWARD_TERMS, RewardParams
from sim.tracking import scale_action as _scale_action
from sim.world import TrackingWorld

__all__ = ["EPISODE_STEPS", "TrackingEnv", "body_info", "scale_action"]

_BODY_COLUMNS = {"x": X, "y": Y, "heading": HEADING, "speed": SPEED}


def body_info(states: np.ndarray) -> dict[str, Any]:
    """States as ``{"x", "y", "heading", "speed"}`` (m, m, rad, m/s).

    One state row ``(4,)`` gives floats; a batch ``(N, 4)`` gives arrays (copies).
    """
    if states.ndim == 1:
        return {key: float(states[col]) for key, col in _BODY_COLUMNS.items()}
    return {key: states[:, col].copy() for key, col in _BODY_COLUMNS.items()}


def scale_action(action: np.ndarray, task: Task) -> tuple[np.ndarray, np.ndarray]:
    """Map actions in [-1, 1]^2 to (omega rad/s, n m/s^2) with the task's UAV limits (Eq. 5)."""
    lim = task.uav_limits
    return _scale_action(action, lim.turn_rate_max, lim.accel_max)


class TrackingEnv(gym.Env):
    """UAV maneuvering-target tracking (Li et al. 2020, §2).

    ## Description

    A quadrotor at fixed altitude moves in the plane by Eq. 1 (x east, y north, heading
    clockwise from north). A ground target moves by the task's motion model. The agent
    commands turn rate and acceleration to approach the target and stay within D = 100 m.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``, a = [omega, n] (Eq. 5), scaled by the task's UAV limits:

    | Num | Action | Unit | Physical range | Normalised |
    |-----|--------|------|----------------|------------|
    | 0 | omega, heading rate | rad/s | [-3, 3] | [-1, 1] |
    | 1 | n, acceleration | m/s^2 | [-2, 2] | [-1, 1] |

    ## Observation Space

    ``Box(-1, 1, (6,), float32)``, s = [x, y, phi, v, psi, d] (Eq. 4), clipped to [-1, 1].
    v is normalised by the task's UAV speed limits (shown: the default [0, 20] m/s):

    | Num | Observation | Unit | Normalisation | Physical range at +-1 |
    |-----|-------------|------|---------------|-----------------------|
    | 0 | x, UAV east | m | x / 2500 | [-2500, 2500] |
    | 1 | y, UAV north | m | y / 2500 | [-2500, 2500] |
    | 2 | phi, UAV heading | rad | phi / pi | [-pi, pi) |
    | 3 | v, UAV speed | m/s | 2 v / 20 - 1 | [0, 20] |
    | 4 | psi, heading-to-target angle | rad | psi / pi | [-pi, pi) |
    | 5 | d, UAV-target distance | m | 2 d / 6000 - 1 | [0, 6000] |

    ## Rewards

    r = r_d + r_psi + r_e (Eq. 9) with

    - r_d = -delta d_t / d_max, delta = 0.7, d_max = 6000 m (Eq. 6), in [-0.7, 0];
    - r_psi = -epsilon |psi_t - psi_{t-1}|, epsilon = 0.4 (Eq. 7), in [-0.4 pi, 0];
      the difference is wrapped to [-pi, pi);
    - r_e (Eq. 8, §4.1 band reading): +3 if d_t < D = 100 m, -1 if d_t > L = 500 m,
      else 0. ``reward_params=RewardParams(band_mode="eq8")`` gives Eq. 8 literally
      (-1 whenever d_t >= D).

    ## Starting State

    The task's initial UAV and target states (§4.2 for ``task1``-``task3``).

    ## Episode End

    The paper defines no terminal state: ``terminated`` is always False unless
    ``terminate_distance_m`` is set, when d_t beyond it terminates. The episode is
    truncated after 400 steps (``max_episode_steps`` of the registration).

    ## Info

    ``uav`` and ``target`` (dicts of x, y m; heading rad; speed m/s), ``distance`` (m),
    ``psi`` (rad), ``t`` (steps), ``task`` (name), and the reward terms ``r_d``,
    ``r_psi``, ``r_e``.

    ## Arguments

    ``gymnasium.make("mavtrack/Tracking-v0", task="task1")``; ``task`` is a built-in name,
    a ``.toml`` path or a :class:`sim.tasks.Task`. ``reset(options={"task": ...})``
    switches task.

    ## Example

    >>> import gymnasium as gym
    >>> import mavtrack
    >>> env = gym.make("mavtrack/Tracking-v0", task="task1")
    >>> obs, info = env.reset(seed=0)
    >>> [round(float(v), 3) for v in obs]
    [0.0, -0.12, 0.0, -0.6, 0.235, -0.504]
    >>> round(info["distance"], 1)
    1486.6

    ## Version History

    - v0: initial version.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        task: str | Task = "task1",
        reward_params: RewardParams | None = None,
        max_steps: int = EPISODE_STEPS,
        terminate_distance_m: float | None = None,
    ) -> None:
        self.task = resolve_task(task)
        self.reward_params = reward_params or RewardParams()
        self.max_steps = int(max_steps)
        self.terminate_distance_m = terminate_distance_m
        self.world = TrackingWorld([self.task], self.reward_params, self.max_steps)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(ACT_DIM,), dtype=np.float32)
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(OBS_DIM,), dtype=np.float32)

    def _info(self, terms: dict[str, np.ndarray] | None = None) -> dict[str, Any]:
        w = self.world
        info: dict[str, Any] = {
            "uav": body_info(w.uav[0]),
            "target": body_info(w.target[0]),
            "distance": float(w.distance()[0]),
            "psi": float(w.psi[0]),
            "t": int(w.t[0]),
            "task": self.task.name,
        }
        if terms is not None:
            for key in REWARD_TERMS:
                info[key] = float(terms[key][0])
        return info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if options and "task" in options:
            self.task = resolve_task(options["task"])
            self.world.set_task(0, self.task)
        self.world.reset([self.np_random])
        return self.world.observe()[0], self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float64).reshape(1, ACT_DIM)
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action must be finite, got {action[0].tolist()}")
        terms = self.world.step_normalised(action)
        d = float(terms["distance"][0])
        terminated = self.terminate_distance_m is not None and d > self.terminate_distance_m
        # The time limit lives in the TimeLimit wrapper of the registration; a bare env
        # also truncates so that direct construction behaves the same.
        truncated = int(self.world.t[0]) >= self.max_steps
        return (
            self.world.observe()[0],
            float(terms["reward"][0]),
            bool(terminated),
            bool(truncated),
            self._info(terms),
        )


register_env()
