"""The policy interface every controller implements, and ``load_policy`` by name or path.

A policy maps a batch of Eq. 4 observations ``(N, 6)`` to actions in [-1, 1]^2 ``(N, 2)``.
Stateful policies (the pursuit baseline) reset at each episode start.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Policy(Protocol):
    name: str

    def reset(self, num_envs: int = 1) -> None:
        """Start new episodes in a batch of ``num_envs``."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions for observations ``(N, 6)``."""


class RandomPolicy:
    """Uniform random actions: the floor every policy must clear."""

    name = "random"

    def __init__(self, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(seed)

    def reset(self, num_envs: int = 1) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        n = np.atleast_2d(obs).shape[0]
        return self._rng.uniform(-1.0, 1.0, size=(n, 2)).astype(np.float32)


class HoldPolicy:
    """Zero action: keep the initial heading and speed."""

    name = "hold"

    def reset(self, num_envs: int = 1) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros((np.atleast_2d(obs).shape[0], 2), dtype=np.float32)


BUILTIN_POLICIES = ("pursuit", "random", "hold")


def load_policy(spec: str, seed: int | None = None) -> Policy:
    """A policy from a built-in name (``pursuit``, ``random``, ``hold``) or a file path.

    A path may be a training checkpoint or an exported policy (``mavtrack train``).
    """
    if spec == "pursuit":
        from mavtrack.pursuit import PursuitPolicy

        return PursuitPolicy()
    if spec == "random":
        return RandomPolicy(seed)
    if spec == "hold":
        return HoldPolicy()
    path = Path(spec)
    if not path.exists():
        raise ValueError(
            f"unknown policy {spec!r}: not one of {', '.join(BUILTIN_POLICIES)} and no such file"
        )
    from mavtrack.learn.export import policy_from_file

    return policy_from_file(path)
