"""TD3 / DDPG: the gradients of the update's losses against autograd of the losses
written out independently (Eqs. 10-12, including their 2/N and -1/N scales), the Eq. 11
target, whole updates, the optimiser state across checkpoint layouts."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from mavtrack.learn.buffers import ReplayBatch
from mavtrack.learn.config import TD3Config, ddpg_config
from mavtrack.learn.td3 import (
    TD3,
    actor_gradients,
    critic_gradients,
    target_policy_smoothing,
    td_target,
)


def _autograd_params(net: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone().requires_grad_(True) for p in net.flat_params()]


def test_td_target_clipped_double_q_and_termination() -> None:
    r = torch.tensor([0.5, 0.5, -1.0])
    q_next = torch.tensor([[1.0, 5.0, 2.0], [3.0, 2.0, -4.0]])  # Q_hat_1, Q_hat_2
    terminated = torch.tensor([0.0, 1.0, 0.0])
    y = td_target(r, terminated, q_next, gamma=0.9)
    # min(1, 3) = 1 -> 0.5 + 0.9; terminated -> r only; min(2, -4) = -4 -> -1 - 3.6
    torch.testing.assert_close(y, torch.tensor([1.4, 0.5, -4.6]))


def test_target_policy_smoothing_clips_noise_and_action() -> None:
    a = torch.tensor([0.9, 0.0, -0.2, 0.1])
    eps = torch.tensor([0.8, -0.3, -2.0, 0.45])
    out = target_policy_smoothing(a, eps, noise_clip=0.5)
    torch.testing.assert_close(out, torch.tensor([1.0, -0.3, -0.7, 0.55]))


def _batch(agents: int, n: int, seed: int = 0, terminated: bool = False) -> ReplayBatch:
    g = torch.Generator().manual_seed(seed)
    return ReplayBatch(
        torch.rand(agents, n, 6, generator=g) * 2 - 1,
        torch.rand(agents, n, 2, generator=g) * 2 - 1,
        torch.randn(agents, n, generator=g),
        torch.rand(agents, n, 6, generator=g) * 2 - 1,
        torch.full((agents, n), float(terminated)),
    )


def _ref_mlp(x: torch.Tensor, params: list[torch.Tensor], tanh_out: bool = False) -> torch.Tensor:
    """A plain ReLU MLP over stacked [E, in, out] weights, written independently of nets.py."""
    for k in range(0, len(params), 2):
        x = x @ params[k] + params[k + 1]
        if k + 2 < len(params):
            x = torch.relu(x)
    return torch.tanh(x) if tanh_out else x


def _leaves(net: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().double().requires_grad_(True) for p in net.flat_params()]


@pytest.mark.parametrize("n_critics", [2, 1])
def test_critic_gradients_are_autograd_of_eq12(n_critics: int) -> None:
    """dL/dtheta of L = sum_agents 1/N sum_j sum_i (y_j - Q_theta_i(s_j, a_j))^2 (Eq. 12),
    y_j = r_j + gamma (1 - d_j) min_i Q_hat_i(s'_j, a~_j) (Eq. 11, line 14)."""
    e, n, gamma, clip = 2, 8, 0.9, 0.5
    agent = TD3(TD3Config(hidden=(16, 16), n_critics=n_critics, bf16=False), agents=e, seed=5)
    batch = _batch(e, n, seed=1)
    batch = batch._replace(terminated=(torch.arange(n) % 3 == 0).float().expand(e, n))
    eps = torch.randn(e, n, 2, generator=torch.Generator().manual_seed(2)) * 0.4
    grads, td_error = critic_gradients(
        agent.actor_target.flat_params(),
        agent.critic_target.flat_params(),
        agent.critic.flat_params(),
        batch,
        eps,
        gamma,
        clip,
        n_critics,
        torch.float32,
    )
    s, a, r, s2, d = (t.double() for t in batch)
    actor_t, critic_t, critic = (
        _leaves(agent.actor_target),
        _leaves(agent.critic_target),
        _leaves(agent.critic),
    )
    a_tilde = (_ref_mlp(s2, actor_t, True) + eps.double().clamp(-clip, clip)).clamp(-1, 1)
    q_hat = _ref_mlp(torch.cat([s2, a_tilde], -1).repeat(n_critics, 1, 1), critic_t)
    y = (r + gamma * (1 - d) * q_hat.view(n_critics, e, n).amin(0)).detach()
    q = _ref_mlp(torch.cat([s, a], -1).repeat(n_critics, 1, 1), critic).view(n_critics, e, n)
    loss = sum((1 / n) * ((y - q[i]) ** 2).sum() for i in range(n_critics))
    ref = torch.autograd.grad(loss, critic)
    torch.testing.assert_close(td_error.double(), (q - y).detach(), rtol=1e-5, atol=1e-5)
    for mine, theirs in zip(grads, ref, strict=True):
        torch.testing.assert_close(mine.double(), theirs, rtol=1e-4, atol=1e-6)


def test_actor_gradients_are_autograd_of_eq10() -> None:
    """dJ/dphi of -J = sum_agents -1/N sum_j Q_theta_1(s_j, pi_phi(s_j)) (Eq. 10), through
    Q_theta_1 only, with the critic weights held fixed."""
    e, n = 3, 8
    agent = TD3(TD3Config(hidden=(16, 16), bf16=False), agents=e, seed=6)
    s = _batch(e, n, seed=4).obs
    grads, q1_pi = actor_gradients(
        agent.actor.flat_params(), agent.critic.flat_params(), s, torch.float32
    )
    actor = _leaves(agent.actor)
    q1_w = [p[:e].detach().double() for p in agent.critic.flat_params()]  # Q_theta_1 of each
    q1 = _ref_mlp(torch.cat([s.double(), _ref_mlp(s.double(), actor, True)], -1), q1_w)
    neg_j = -(1 / n) * q1.sum()
    ref = torch.autograd.grad(neg_j, actor)
    torch.testing.assert_close(q1_pi.double(), q1.squeeze(-1).detach(), rtol=1e-5, atol=1e-5)
    for mine, theirs in zip(grads, ref, strict=True):
        torch.testing.assert_close(mine.double(), theirs, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("algo", ["td3", "ddpg"])
def test_update_matches_autograd_reference(algo: str) -> None:
    """Two updates (critic, then critic + actor + soft update) against a TD3 written out
    with the reference MLP and ``torch.optim.Adam``."""
    base = dict(hidden=(16, 16), batch_size=8, bf16=False)
    cfg = ddpg_config(**base) if algo == "ddpg" else TD3Config(**base)
    agent = TD3(cfg, agents=2, seed=3)
    actor, critic = _autograd_params(agent.actor), _autograd_params(agent.critic)
    actor_t, critic_t = _autograd_params(agent.actor_target), _autograd_params(agent.critic_target)
    opt_a, opt_c = torch.optim.Adam(actor, lr=cfg.actor_lr), torch.optim.Adam(critic, lr=3e-4)
    e = 2

    def q_all(params: list[torch.Tensor], s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        x = torch.cat([s, a], -1).repeat(cfg.n_critics, 1, 1)
        return _ref_mlp(x, params).view(cfg.n_critics, e, -1)

    for step in range(2):
        batch = _batch(e, 8, seed=step, terminated=(step == 1))
        gen = torch.Generator()
        gen.set_state(agent.generator.get_state())
        agent.update(batch)
        s, a, r, s2, term = batch
        with torch.no_grad():
            next_a = _ref_mlp(s2, actor_t, tanh_out=True)
            if cfg.target_noise > 0:
                eps = torch.randn(next_a.shape, generator=gen) * cfg.target_noise
                next_a = (next_a + eps.clamp(-0.5, 0.5)).clamp(-1, 1)
            y = r + cfg.gamma * (1 - term) * q_all(critic_t, s2, next_a).amin(0)
        loss = ((q_all(critic, s, a) - y) ** 2).mean(-1).sum()
        opt_c.zero_grad()
        loss.backward()
        opt_c.step()
        if (step + 1) % cfg.policy_delay == 0:
            pi = _ref_mlp(s, actor, tanh_out=True)
            q1 = q_all([p.detach() for p in critic], s, pi)[0]
            opt_a.zero_grad()
            (-q1.mean(-1).sum()).backward()
            opt_a.step()
            with torch.no_grad():
                for t, o in zip([*actor_t, *critic_t], [*actor, *critic], strict=True):
                    t.lerp_(o, cfg.tau)
        for mine, ref in zip(
            [*agent.critic.flat_params(), *agent.actor.flat_params()],
            [*critic, *actor],
            strict=True,
        ):
            torch.testing.assert_close(mine, ref.detach(), rtol=1e-4, atol=1e-6)
        for mine, ref in zip(agent._target, [*actor_t, *critic_t], strict=True):
            torch.testing.assert_close(mine, ref, rtol=1e-4, atol=1e-6)


def test_ddpg_is_td3_reparameterised() -> None:
    cfg = ddpg_config()
    assert (cfg.policy_delay, cfg.target_noise, cfg.n_critics) == (1, 0.0, 1)
    agent = TD3(ddpg_config(hidden=(8,), batch_size=4), seed=0)
    before = copy.deepcopy(agent.actor.state_dict())
    agent.update(_batch(1, 4))
    assert not torch.equal(before["layers.0.weight"], agent.actor.state_dict()["layers.0.weight"])


def test_bf16_update_follows_fp32_direction() -> None:
    """bf16 maths with fp32 master weights: the same step as fp32, up to rounding."""
    b = _batch(1, 256)
    deltas = {}
    for bf16 in (False, True):
        agent = TD3(TD3Config(bf16=bf16), seed=0)
        before = [p.clone() for p in agent._online]
        for _ in range(4):
            agent.update(b)
        assert all(p.dtype == torch.float32 for p in agent._online)
        deltas[bf16] = torch.cat(
            [(p - q).flatten() for p, q in zip(agent._online, before, strict=True)]
        )
    cos = torch.nn.functional.cosine_similarity(deltas[False], deltas[True], dim=0)
    assert cos > 0.95, cos


def test_bf16_keeps_the_critic_output_targets_and_losses_in_fp32() -> None:
    """At Q ~ 300 bf16's spacing is 2.0; the critic's output layer, Q, the TD target and
    the loss must stay fp32 so that differences of ~0.1 survive (a tiny net, any CPU)."""
    from mavtrack.learn.nets import Critic, cast_critic, critic_input, mlp_forward
    from mavtrack.learn.td3 import critic_loss

    critic = Critic(1, (8, 8), 2, generator=torch.Generator().manual_seed(0))
    params = critic.flat_params()
    params[-1].fill_(300.0)  # output bias: Q ~ 300
    params[-2].mul_(0.01)  # small output weights: Q within ~0.1 of 300
    b = _batch(1, 64)
    w = cast_critic(params, torch.bfloat16)
    assert all(p.dtype == torch.bfloat16 for p in w[:-2])
    assert w[-2].dtype == w[-1].dtype == torch.float32
    q = mlp_forward(critic_input(b.obs, b.actions, 2), w)
    assert q.dtype == torch.float32
    off = (q - 300.0).abs()
    assert 0 < float(off.max()) < 1.0  # bf16 would give only 298, 300 or 302
    assert len(torch.unique(q)) > 32
    actor = TD3(TD3Config(hidden=(8, 8), bf16=True), seed=0).actor_target.flat_params()
    loss, td = critic_loss(actor, params, params, b, None, 0.99, 0.5, 2, torch.bfloat16)
    assert loss.dtype == torch.float32 and td.dtype == torch.float32
    # the TD errors are those of fp32 Q and fp32 targets: r + gamma Q' - Q with Q, Q' ~ 300
    # spans ~|r| + 3, not multiples of bf16's spacing
    assert len(torch.unique(td)) > 64


def test_act_shapes_and_bounds() -> None:
    agent = TD3(TD3Config(hidden=(8,)), agents=3)
    a = agent.act(np.zeros((3, 6), np.float32))
    assert a.shape == (3, 2) and np.all(np.abs(a) <= 1)
    assert agent.random_actions().shape == (3, 2)


def test_compiled_update_matches_eager(monkeypatch: pytest.MonkeyPatch) -> None:
    """``compile=True`` runs the same maths (Inductor may reorder float sums).

    The graphs are captured by Dynamo and differentiated by AOTAutograd as under
    ``compile=True``, then run by the ``aot_eager`` backend: Inductor's code generation
    (torch's, not ours) costs about a minute of C++ compiling on 2 cores, so the suite
    leaves it to ``tools/bench_train.py``'s compiled rows."""
    compile_ = torch.compile
    monkeypatch.setattr(
        torch, "compile", lambda fn, **kw: compile_(fn, backend="aot_eager", **kw)
    )
    b = _batch(2, 16)
    agents = {
        c: TD3(TD3Config(hidden=(16, 16), batch_size=16, compile=c, bf16=False), agents=2)
        for c in (False, True)
    }
    for _ in range(2):
        for agent in agents.values():
            agent.update(b)
    for p, q in zip(
        agents[False]._online + agents[False]._target,
        agents[True]._online + agents[True]._target,
        strict=True,
    ):
        torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-5)


def test_optimiser_state_of_earlier_checkpoints_loads() -> None:
    """Checkpoints from before the library optimiser hold Adam's moments as lists
    (``exp_avgs``, ``exp_avg_sqs``, ``steps``); loading them gives the same Adam state."""
    cfg = TD3Config(hidden=(16, 16), batch_size=8, bf16=False)
    src, dst = TD3(cfg, seed=0), TD3(cfg, seed=1)
    for k in range(3):
        src.update(_batch(1, 8, seed=k))
    state = src.state_dict()
    for name in ("actor_opt", "critic_opt"):
        opt = getattr(src, name)
        moments = [opt.state[p] for p in opt.param_groups[0]["params"]]
        state[name] = {
            "lr": opt.param_groups[0]["lr"],
            "exp_avgs": [m["exp_avg"].clone() for m in moments],
            "exp_avg_sqs": [m["exp_avg_sq"].clone() for m in moments],
            "steps": [m["step"].clone() for m in moments],
        }
    dst.load_state_dict(state)
    b = _batch(1, 8, seed=9)
    src.update(b)
    dst.update(b)
    for p, q in zip(src._online + src._target, dst._online + dst._target, strict=True):
        torch.testing.assert_close(p, q)
    assert float(dst.critic_opt.state[dst.critic._flat[0]]["step"]) == 4
    bad = src.state_dict()
    bad["critic_opt"]["state"][0]["exp_avg"] = torch.zeros(3)
    with pytest.raises(ValueError, match="shapes"):
        dst.load_state_dict(bad)
