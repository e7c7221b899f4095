"""Replay buffers: one preallocated ring buffer per task, and the multi-task buffer (§3.2.1).

Layout follows Stable-Baselines3's ``ReplayBuffer``: preallocated arrays, a ring index
``pos`` and a ``full`` flag. Storage is torch tensors, so a batch is one gather with no
numpy-to-torch copy. Each task's buffer owns its ``torch.Generator``; the multi-task
buffer ``B`` stacks the task buffers ``B_{T_j}`` in one ``[n_tasks, capacity, ...]``
tensor per field and draws an equal number of transitions from each (Fig. 4).

Only ``terminated`` is stored as the done flag: a time-limit truncation keeps
bootstrapping, and the stored ``next_obs`` is the true final observation.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch

FIELDS: tuple[str, ...] = ("obs", "actions", "rewards", "next_obs", "terminated")


class ReplayBatch(NamedTuple):
    """A batch with a leading task (agent) axis: ``[E, B, ...]``."""

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    """[E, B]"""
    next_obs: torch.Tensor
    terminated: torch.Tensor
    """[E, B], 1.0 where the episode really ended (never for a time limit)."""


class ReplayBuffer:
    """Ring index and sampling generator of one task ``B_{T_j}``; its rows live in the
    :class:`MultiTaskReplayBuffer`'s shared storage."""

    def __init__(self, capacity: int, seed: int | None = None) -> None:
        self.capacity = int(capacity)
        self.pos = 0
        self.full = False
        self.generator = torch.Generator()
        if seed is not None:
            self.generator.manual_seed(int(seed))

    def __len__(self) -> int:
        return self.capacity if self.full else self.pos

    def advance(self) -> None:
        """Move the ring index after a row was written at ``pos``."""
        self.pos += 1
        if self.pos == self.capacity:
            self.pos, self.full = 0, True

    def sample_indices(self, batch_size: int) -> torch.Tensor:
        """``batch_size`` uniform indices of stored rows (with replacement, as SB3)."""
        n = len(self)
        if n == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        return torch.randint(0, n, (batch_size,), generator=self.generator)

    def state(self) -> dict[str, Any]:
        return {"pos": self.pos, "full": self.full, "generator": self.generator.get_state()}

    def load_state(self, state: dict[str, Any]) -> None:
        self.pos, self.full = int(state["pos"]), bool(state["full"])
        self.generator.set_state(state["generator"])


class MultiTaskReplayBuffer:
    """``B = {B_{T_1}, ..., B_{T_n}}``, sampled equally per task (§3.2.1, Table 1 l. 7, 13).

    A single-task agent uses ``n_tasks = 1``.
    """

    def __init__(
        self,
        n_tasks: int,
        capacity: int,
        obs_dim: int,
        act_dim: int,
        seed: int = 0,
    ) -> None:
        self.n_tasks = int(n_tasks)
        self.capacity = int(capacity)
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        n, c = self.n_tasks, self.capacity
        self.storage: dict[str, torch.Tensor] = {
            "obs": torch.zeros(n, c, obs_dim),
            "actions": torch.zeros(n, c, act_dim),
            "rewards": torch.zeros(n, c),
            "next_obs": torch.zeros(n, c, obs_dim),
            "terminated": torch.zeros(n, c),
        }
        self.buffers = [ReplayBuffer(c, seed=seed * 1000 + j) for j in range(n)]
        self._rows = torch.arange(n).unsqueeze(1)
        self._offsets = self._rows * c
        self._flat = {k: v.view(n * c, *v.shape[2:]) for k, v in self.storage.items()}
        self._tail = {k: tuple(v.shape[2:]) for k, v in self.storage.items()}

    def __len__(self) -> int:
        """Transitions in the smallest task buffer."""
        return min(len(b) for b in self.buffers)

    def add(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
    ) -> None:
        """Store one transition per task (Table 1 line 12); arrays have a leading task axis."""
        pos = torch.tensor([b.pos for b in self.buffers]) + self._offsets.view(-1)
        values = {
            "obs": obs,
            "actions": actions,
            "rewards": rewards,
            "next_obs": next_obs,
            "terminated": terminated,
        }
        for key, value in values.items():
            row = torch.from_numpy(np.asarray(value, dtype=np.float32))
            self._flat[key].index_copy_(0, pos, row.view(self.n_tasks, *self._tail[key]))
        for b in self.buffers:
            b.advance()

    def sample(self, batch_size: int) -> ReplayBatch:
        """``batch_size`` transitions from each task buffer: ``[n_tasks, batch_size, ...]``."""
        idx = torch.stack([b.sample_indices(batch_size) for b in self.buffers])
        flat = (idx + self._offsets).view(-1)  # row j*capacity + i of the flattened storage
        n = self.n_tasks
        return ReplayBatch(
            *(
                self._flat[k].index_select(0, flat).view(n, batch_size, *self._tail[k])
                for k in FIELDS
            )
        )

    def state_dict(self) -> dict[str, Any]:
        """Stored rows only (not the empty tail), ring indices and generator states."""
        n = max(len(b) for b in self.buffers)
        return {
            "n_tasks": self.n_tasks,
            "capacity": self.capacity,
            "data": {k: v[:, :n].clone() for k, v in self.storage.items()},
            "buffers": [b.state() for b in self.buffers],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if int(state["n_tasks"]) != self.n_tasks or int(state["capacity"]) != self.capacity:
            raise ValueError(
                f"replay buffer mismatch: checkpoint has {state['n_tasks']} tasks x "
                f"{state['capacity']} rows, config wants {self.n_tasks} x {self.capacity}"
            )
        for k, v in state["data"].items():
            self.storage[k][:, : v.shape[1]] = v
        for b, st in zip(self.buffers, state["buffers"], strict=True):
            b.load_state(st)
