"""Meta-TD3: the Eq. 14 meta step on hand-made tensors, and Table 1's reset order."""

from __future__ import annotations

import torch

from mavtrack.learn.buffers import MultiTaskReplayBuffer
from mavtrack.learn.meta_td3 import MetaTD3, MetaTD3Config, broadcast_members, meta_step


def test_meta_step_sum_and_mean_on_hand_made_tensors() -> None:
    meta = torch.tensor([[1.0, 2.0]])  # one group, two parameters
    tasks = torch.tensor([[2.0, 2.0], [4.0, 2.0], [1.0, 5.0]])  # theta_hat^{T_1..T_3}
    # sum_j (theta_hat^{T_j} - theta_meta) = [1 + 3 + 0, 0 + 0 + 3] = [4, 3]
    m = [meta.clone()]
    meta_step(m, [tasks], beta=0.5, reduce="sum")
    torch.testing.assert_close(m[0], torch.tensor([[3.0, 3.5]]))
    m = [meta.clone()]
    meta_step(m, [tasks], beta=0.5, reduce="mean")
    torch.testing.assert_close(m[0], torch.tensor([[1.0 + 2.0 / 3.0, 2.5]]))
    # sum with beta equals mean with n * beta
    a, b = [meta.clone()], [meta.clone()]
    meta_step(a, [tasks], beta=0.1, reduce="sum")
    meta_step(b, [tasks], beta=0.3, reduce="mean")
    torch.testing.assert_close(a[0], b[0])


def test_meta_step_groups_are_critic_major() -> None:
    """Two critics (groups) x two tasks: member i*n + j is critic i of task j."""
    meta = torch.tensor([[0.0], [10.0]])  # theta_1_meta, theta_2_meta
    tasks = torch.tensor([[1.0], [3.0], [12.0], [14.0]])  # Q1 of T1, T2; Q2 of T1, T2
    m = [meta.clone()]
    meta_step(m, [tasks], beta=1.0, reduce="mean")
    torch.testing.assert_close(m[0], torch.tensor([[2.0], [13.0]]))
    dst = torch.zeros(4, 1)
    broadcast_members([dst], m)
    torch.testing.assert_close(dst, torch.tensor([[2.0], [2.0], [13.0], [13.0]]))


def _filled_buffer(n_tasks: int, rows: int = 64) -> MultiTaskReplayBuffer:
    buf = MultiTaskReplayBuffer(n_tasks, 128, 6, 2, seed=0)
    g = torch.Generator().manual_seed(0)
    for _ in range(rows):
        buf.add(
            (torch.rand(n_tasks, 6, generator=g) * 2 - 1).numpy(),
            (torch.rand(n_tasks, 2, generator=g) * 2 - 1).numpy(),
            torch.randn(n_tasks, generator=g).numpy(),
            (torch.rand(n_tasks, 6, generator=g) * 2 - 1).numpy(),
            torch.zeros(n_tasks).numpy(),
        )
    return buf


def test_meta_update_applies_eq14_to_target_nets_then_resets() -> None:
    cfg = MetaTD3Config(
        hidden=(8, 8), batch_size=16, beta=0.3, meta_update_freq=4, reset="meta_step"
    )
    agent = MetaTD3(cfg, n_tasks=3, seed=0)
    buf = _filled_buffer(3)
    # Lines 4-5: every task starts as the meta nets.
    for p, m in zip(agent.inner.actor.flat_params(), agent.meta_actor.flat_params(), strict=True):
        torch.testing.assert_close(p, m.expand_as(p))
    old_meta = [p.clone() for p in agent.meta_actor.flat_params()]
    seen: list[list[torch.Tensor]] = []
    original = agent.meta_update

    def spy() -> None:
        seen.append([p.clone() for p in agent.inner.actor_target.flat_params()])
        original()

    agent.meta_update = spy  # type: ignore[method-assign]
    for _ in range(3):
        agent.train_step(buf)
    assert not seen
    # Between meta steps the task nets drift apart (each learns its own task).
    w = agent.inner.actor.flat_params()[0]
    assert not torch.equal(w[0], w[1])
    agent.train_step(buf)
    assert len(seen) == 1
    for m_new, m_old, task in zip(agent.meta_actor.flat_params(), old_meta, seen[0], strict=True):
        expect = m_old + 0.3 * (task - m_old).sum(dim=0, keepdim=True)
        torch.testing.assert_close(m_new, expect)
    # Lines 26-27: task online and target nets are reset from the new meta nets.
    for net in (agent.inner.actor, agent.inner.actor_target):
        for p, m in zip(net.flat_params(), agent.meta_actor.flat_params(), strict=True):
            torch.testing.assert_close(p, m.expand_as(p))
    for net in (agent.inner.critic, agent.inner.critic_target):
        p, m = net.flat_params()[2], agent.meta_critic.flat_params()[2]
        torch.testing.assert_close(
            p.view(2, 3, *p.shape[1:]), m.unsqueeze(1).expand(2, 3, *m.shape[1:])
        )


def test_episode_reset_reading_keeps_task_nets_between_meta_steps() -> None:
    cfg = MetaTD3Config(hidden=(8,), batch_size=8, meta_update_freq=2, reset="episode")
    agent = MetaTD3(cfg, n_tasks=2, seed=1)
    buf = _filled_buffer(2)
    for _ in range(4):
        agent.train_step(buf)
    w = agent.inner.actor.flat_params()[0]
    assert agent.n_meta_steps == 2 and not torch.equal(w[0], w[1])
    agent.end_episode()
    torch.testing.assert_close(w[0], w[1])


def test_optimizer_reset_option() -> None:
    cfg = MetaTD3Config(
        hidden=(8,), batch_size=8, meta_update_freq=2, reset="meta_step", reset_optimizer=True
    )
    agent = MetaTD3(cfg, n_tasks=2)
    buf = _filled_buffer(2)
    opt = agent.inner.critic_opt
    w = opt.param_groups[0]["params"][0]
    agent.train_step(buf)
    assert float(opt.state[w]["step"]) == 1 and float(opt.state[w]["exp_avg"].abs().sum()) > 0
    agent.train_step(buf)  # the meta step resets the task nets and forgets Adam's moments
    assert len(opt.state) == 0
    agent.train_step(buf)  # Adam starts afresh: step 1 again
    assert float(opt.state[w]["step"]) == 1
