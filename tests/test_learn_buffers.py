"""The multi-task replay buffer: equal samples per task, ring order, state round trip."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mavtrack.learn.buffers import MultiTaskReplayBuffer


def _add(buf: MultiTaskReplayBuffer, step: int) -> None:
    n = buf.n_tasks
    task_id = np.arange(n, dtype=np.float32)
    buf.add(
        np.tile(task_id[:, None], (1, 6)),
        np.full((n, 2), step, np.float32),
        task_id * 1000 + step,  # reward encodes (task, step)
        np.tile(task_id[:, None], (1, 6)) + 0.5,
        np.zeros(n),
    )


def test_samples_equally_from_each_task() -> None:
    buf = MultiTaskReplayBuffer(5, 50, 6, 2, seed=0)
    for step in range(30):
        _add(buf, step)
    batch = buf.sample(256)
    assert batch.obs.shape == (5, 256, 6) and batch.rewards.shape == (5, 256)
    for j in range(5):
        # every row of task j's batch comes from B_Tj, and all of B_Tj's steps show up
        assert torch.all(batch.obs[j] == j)
        assert torch.all(batch.next_obs[j] == j + 0.5)
        steps = batch.rewards[j] - 1000 * j
        assert torch.all((steps >= 0) & (steps < 30))
        assert torch.equal(batch.actions[j, :, 0], steps)
        assert len(torch.unique(steps)) > 20


def test_ring_buffer_overwrites_oldest() -> None:
    buf = MultiTaskReplayBuffer(2, 5, 6, 2)
    for step in range(7):
        _add(buf, step)
    assert len(buf) == 5 and buf.buffers[0].pos == 2 and buf.buffers[0].full
    stored = set(buf.storage["rewards"][0].tolist())
    assert stored == {2.0, 3.0, 4.0, 5.0, 6.0}


def test_each_task_buffer_owns_its_generator() -> None:
    a, b = MultiTaskReplayBuffer(3, 20, 6, 2, seed=4), MultiTaskReplayBuffer(3, 20, 6, 2, seed=4)
    for step in range(10):
        _add(a, step)
        _add(b, step)
    assert torch.equal(a.sample(16).rewards, b.sample(16).rewards)
    seeds = {tuple(buf.sample_indices(8).tolist()) for buf in a.buffers}
    assert len(seeds) == 3  # different streams per task


def test_state_round_trip_and_mismatch() -> None:
    a = MultiTaskReplayBuffer(2, 20, 6, 2, seed=1)
    for step in range(12):
        _add(a, step)
    a.sample(4)
    b = MultiTaskReplayBuffer(2, 20, 6, 2, seed=99)
    b.load_state_dict(a.state_dict())
    assert len(b) == 12 and torch.equal(a.sample(8).rewards, b.sample(8).rewards)
    with pytest.raises(ValueError, match="replay buffer mismatch"):
        MultiTaskReplayBuffer(3, 20, 6, 2).load_state_dict(a.state_dict())


def test_empty_buffer_refuses_to_sample() -> None:
    with pytest.raises(ValueError, match="empty"):
        MultiTaskReplayBuffer(1, 10, 6, 2).sample(4)
