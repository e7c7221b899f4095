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


def test_multi_task_td3_is_one_agent_updated_on_every_tasks_minibatch() -> None:
    """The control arm: one actor acts on all tasks; each step is one TD3 update on the
    union of one minibatch per task buffer (the n x N transitions Meta-TD3 samples)."""
    import numpy as np

    from mavtrack.learn.buffers import MultiTaskReplayBuffer
    from mavtrack.learn.config import TD3Config
    from mavtrack.learn.meta_td3 import MultiTaskTD3
    from mavtrack.learn.td3 import TD3

    cfg = TD3Config(hidden=(16, 16), batch_size=8, bf16=False)
    mt, ref = MultiTaskTD3(cfg, n_tasks=3, seed=4), TD3(cfg, agents=1, seed=4)
    obs = np.random.default_rng(0).uniform(-1, 1, (3, 6)).astype(np.float32)
    assert mt.act(obs, explore=False).shape == (3, 2)
    np.testing.assert_allclose(  # one actor: the same as the single agent's, row by row
        mt.act(obs, explore=False), [ref.act(o[None], explore=False)[0] for o in obs], atol=1e-6
    )
    buf = MultiTaskReplayBuffer(3, 100, 6, 2, seed=0)
    rng = np.random.default_rng(1)
    for _ in range(20):
        buf.add(*(rng.uniform(-1, 1, (3, k)).astype(np.float32) for k in (6, 2)),
                rng.normal(size=3), rng.uniform(-1, 1, (3, 6)).astype(np.float32),
                np.zeros(3, dtype=bool))  # fmt: skip
    twin = MultiTaskReplayBuffer(3, 100, 6, 2, seed=0)
    twin.load_state_dict(buf.state_dict())
    mt.train_step(buf)
    batch = twin.sample(8)
    ref.update(type(batch)(*(x.reshape(1, -1, *x.shape[2:]) for x in batch)))
    for a, b in zip(mt._online, ref._online, strict=True):
        torch.testing.assert_close(a, b)
    assert mt.state_dict()["agents"] == 1  # a one-agent TD3 checkpoint: exports, --init


def test_multi_task_td3_learns_at_a_small_scale(tmp_path) -> None:
    """Real learning: 30 short episodes on two training modes, small nets (~25 s on a
    loaded core). Random scores about -62 there and never captures; the run reached +129
    on both with every episode captured (at 25 episodes half of train-1's were)."""
    from mavtrack.evaluate import evaluate
    from mavtrack.learn.export import policy_from_file
    from mavtrack.learn.train import TrainConfig, Trainer
    from mavtrack.policy import RandomPolicy

    out = tmp_path / "mt"
    cfg = TrainConfig(
        algo="mt-td3", tasks=("train-1", "train-2"), episodes=30, max_steps=100, seed=0,
        out=str(out), checkpoint_every=100, threads=1,
        agent=dict(learning_starts=200, hidden=(64, 64), batch_size=64, actor_lr=1e-3,
                   critic_lr=1e-3, bf16=False),  # fp32, as measured, on every CPU
    )  # fmt: skip
    Trainer(cfg).run()
    pol = policy_from_file(out / "policy.pt")
    for task in ("train-1", "train-2"):
        kw = dict(episodes=10, seed=10**9, steps=100)
        got = evaluate(pol, task, **kw).summary
        floor = evaluate(RandomPolicy(0), task, **kw).summary["mean_return"]
        assert got["mean_return"] > floor + 100, task
        assert got["capture_rate"] >= 0.6, task


def test_eq14_with_beta_n_one_is_the_mean_of_the_task_nets() -> None:
    """docs/algorithm.md: with the defaults beta = 0.2 over n = 5 tasks, Eq. 14 sets the
    meta nets to the average of the task target nets, whatever they were before."""
    g = torch.Generator().manual_seed(0)
    meta = torch.randn(2, 3, generator=g)
    task = torch.randn(2 * 5, 3, generator=g)
    meta_step([meta], [task], beta=0.2, reduce="sum")
    torch.testing.assert_close(meta, task.view(2, 5, 3).mean(dim=1))
