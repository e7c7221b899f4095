"""TD3 (Fujimoto et al. 2018; paper §3.1, Eqs. 10-13) and DDPG as its reparameterisation.

Reads top to bottom: the config, then :class:`TD3` with ``act`` (Table 1 line 10) and
``update`` (lines 13-20 in order: smoothed target action, clipped double-Q target, critic
MSE, delayed actor step, soft update). Under bf16 the critics' output layers, the Q values,
the TD targets and the losses stay fp32 (:func:`mavtrack.learn.nets.cast_critic`). DDPG
(Lillicrap et al. 2016) is the same update with ``policy_delay=1``, no target-policy noise
and a single critic (:func:`ddpg_config`).

One :class:`TD3` holds ``agents`` independent agents as stacked ensembles
(:mod:`mavtrack.learn.nets`): their losses are summed, so each agent's gradient is that of
its own loss and Adam (elementwise) treats each exactly as if it had its own optimiser.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from mavtrack.learn.buffers import MultiTaskReplayBuffer, ReplayBatch
from mavtrack.learn.config import TD3Config
from mavtrack.learn.nets import (
    ACT_DIM,
    Actor,
    Critic,
    cast,
    cast_critic,
    critic_input,
    mlp_forward,
)


@torch.no_grad()
def soft_update(target: list[torch.Tensor], online: list[torch.Tensor], tau: float) -> None:
    """theta_hat <- tau theta + (1 - tau) theta_hat (Eq. 13), one foreach kernel."""
    torch._foreach_lerp_(target, online, tau)


def make_adam(params: list[torch.Tensor], lr: float) -> torch.optim.Adam:
    """``torch.optim.Adam(fused=True)`` over ``params`` (one fused kernel per step)."""
    return torch.optim.Adam(params, lr=lr, fused=True)


def adam_step(opt: torch.optim.Optimizer, grads: list[torch.Tensor]) -> None:
    """One optimiser step with the gradients ``grads`` of its (single group's) params."""
    for p, g in zip(opt.param_groups[0]["params"], grads, strict=True):
        p.grad = g
    opt.step()


def reset_adam(opt: torch.optim.Optimizer) -> None:
    """Forget the moments and step counts (Adam starts afresh at its next step)."""
    opt.state.clear()


def target_policy_smoothing(
    next_action: torch.Tensor, eps: torch.Tensor, noise_clip: float
) -> torch.Tensor:
    """a~ = clip(pi_phi_hat(s') + clip(eps, -c, c), -1, 1) (Table 1 line 14)."""
    return (next_action + eps.clamp(-noise_clip, noise_clip)).clamp(-1.0, 1.0)


def td_target(
    reward: torch.Tensor, terminated: torch.Tensor, q_next: torch.Tensor, gamma: float
) -> torch.Tensor:
    """y = r + gamma (1 - terminated) min_i Q_hat_i(s', a~) (Eq. 11, clipped double-Q).

    ``q_next`` is ``[n_critics, ...]``. Only a true termination stops bootstrapping; a
    time-limit truncation is not stored as one, so it bootstraps.
    """
    min_q_next_target = q_next.amin(dim=0)
    return reward + gamma * (1.0 - terminated) * min_q_next_target


def critic_loss(
    actor_target_w: list[torch.Tensor],
    critic_target_w: list[torch.Tensor],
    critic_w: list[torch.Tensor],
    batch: ReplayBatch,
    eps: torch.Tensor | None,
    gamma: float,
    noise_clip: float,
    n_critics: int,
    dtype: torch.dtype,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Table 1 lines 14-15 for every agent: the critic loss (Eq. 12, summed over agents)
    and the TD errors ``[n_critics, E, B]``. ``eps`` is the unclipped target-policy noise."""
    s, a, r, s_next, terminated = batch
    n_agents, n_batch = s.shape[0], s.shape[1]
    # Line 14: a~ = pi_phi_hat(s') + clip(eps, -c, c); y = r + gamma min_i Q_hat_i(s', a~)
    with torch.no_grad():
        next_a = mlp_forward(s_next, cast(actor_target_w, dtype), tanh_out=True)
        if eps is not None:
            next_a = target_policy_smoothing(next_a, eps, noise_clip)
        x_next = critic_input(s_next, next_a, n_critics)
        q_next_target = mlp_forward(x_next, cast_critic(critic_target_w, dtype))
        y = td_target(r, terminated, q_next_target.view(n_critics, n_agents, n_batch), gamma)
    # Line 15 / Eq. 12: L = 1/N sum_j sum_i (y_j - Q_theta_i(s_j, a_j))^2 for each agent.
    q = mlp_forward(critic_input(s, a, n_critics), cast_critic(critic_w, dtype))
    td_error = q.view(n_critics, n_agents, n_batch) - y
    return td_error.square().mean(dim=-1).sum(), td_error.detach()


def actor_loss(
    actor_w: list[torch.Tensor], critic_w: list[torch.Tensor], s: torch.Tensor, dtype: torch.dtype
) -> tuple[torch.Tensor, torch.Tensor]:
    """Table 1 lines 17-18 / Eq. 10 for every agent: -J = -1/N sum_j Q_theta_1(s_j,
    pi_phi(s_j)) summed over agents, and Q_theta_1(s, pi(s)) ``[E, B]``.

    The critic weights are detached: the gradient flows through Q_theta_1 to the action
    only, and no critic weight gradients are formed.
    """
    n_agents = s.shape[0]
    q1_w = cast_critic([p[:n_agents].detach() for p in critic_w], dtype)  # Q_theta_1, all agents
    pi = mlp_forward(s, cast(actor_w, dtype), tanh_out=True)
    q1_pi = mlp_forward(torch.cat([s, pi], dim=-1), q1_w).squeeze(-1)
    return -q1_pi.mean(dim=-1).sum(), q1_pi.detach()


def critic_gradients(
    actor_target_w: list[torch.Tensor],
    critic_target_w: list[torch.Tensor],
    critic_w: list[torch.Tensor],
    batch: ReplayBatch,
    eps: torch.Tensor | None,
    gamma: float,
    noise_clip: float,
    n_critics: int,
    dtype: torch.dtype,
) -> tuple[list[torch.Tensor], torch.Tensor]:
    """dL/dtheta of :func:`critic_loss` (autograd; ``critic_w`` must require grad) and
    the TD errors."""
    loss, td_error = critic_loss(
        actor_target_w, critic_target_w, critic_w, batch, eps, gamma, noise_clip, n_critics, dtype
    )
    return list(torch.autograd.grad(loss, critic_w)), td_error


def actor_gradients(
    actor_w: list[torch.Tensor], critic_w: list[torch.Tensor], s: torch.Tensor, dtype: torch.dtype
) -> tuple[list[torch.Tensor], torch.Tensor]:
    """d(-J)/dphi of :func:`actor_loss` (autograd; ``actor_w`` must require grad) and
    Q_theta_1(s, pi(s))."""
    loss, q1_pi = actor_loss(actor_w, critic_w, s, dtype)
    return list(torch.autograd.grad(loss, actor_w)), q1_pi


class TD3:
    """``agents`` independent TD3 agents stacked as ensembles (one per task or seed).

    Gradients come from autograd (the actor step detaches the critic weights, so it
    forms no critic weight gradients) and ``torch.optim.Adam(fused=True)`` applies them;
    under ``bf16`` each weight is cast once per update. A hand-written backward and Adam
    kernel call were measured against this and removed (docs/performance.md).

    :param config: hyper-parameters.
    :param agents: number of stacked agents E.
    :param seed: seeds network init and the agent's noise generator.
    """

    def __init__(self, config: TD3Config, agents: int = 1, seed: int = 0) -> None:
        self.config = config
        self.agents = int(agents)
        init = torch.Generator().manual_seed(int(seed))
        c = config
        # Table 1 lines 3-5: online nets, and target nets as copies of them.
        self.actor = Actor(agents, c.hidden, generator=init)
        self.critic = Critic(agents, c.hidden, c.n_critics, generator=init)
        self.actor_target = Actor(agents, c.hidden)
        self.critic_target = Critic(agents, c.hidden, c.n_critics)
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        for p in (*self.actor.flat_params(), *self.critic.flat_params()):
            p.requires_grad_(True)
        self.actor_opt = make_adam(self.actor.flat_params(), c.actor_lr)
        self.critic_opt = make_adam(self.critic.flat_params(), c.critic_lr)
        self.generator = torch.Generator().manual_seed(int(seed) + 1)
        self.n_updates = 0
        self.dtype = torch.bfloat16 if c.bf16 else torch.float32
        self._online = [*self.actor.flat_params(), *self.critic.flat_params()]
        self._target = [*self.actor_target.flat_params(), *self.critic_target.flat_params()]
        self.last_losses: dict[str, torch.Tensor] = {}
        self._critic_loss = critic_loss
        self._actor_loss = actor_loss
        if c.compile:
            self._critic_loss = torch.compile(critic_loss, dynamic=False)
            self._actor_loss = torch.compile(actor_loss, dynamic=False)

    # ---- Table 1 line 10: a ~ pi_phi(s) + eps, eps ~ N(0, sigma) --------------------------
    def act(self, obs: np.ndarray, explore: bool = True) -> np.ndarray:
        """Actions ``[E, 2]`` in [-1, 1] for one observation per agent ``[E, 6]``."""
        s = torch.as_tensor(np.asarray(obs, dtype=np.float32)).view(self.agents, 1, -1)
        return self._actions(s, explore)

    def _actions(self, s: torch.Tensor, explore: bool) -> np.ndarray:
        """pi_phi(s) + clipped exploration noise for states ``[E, B, 6]``, as ``[E * B, 2]``."""
        with torch.no_grad():
            a = self.actor(s).view(-1, ACT_DIM)
        if explore and self.config.exploration_noise > 0:
            eps = torch.randn(a.shape, generator=self.generator)
            a = (a + self.config.exploration_noise * eps).clamp_(-1.0, 1.0)
        return a.numpy()

    def random_actions(self, rows: int | None = None) -> np.ndarray:
        """Uniform actions ``[rows, 2]`` (default one per agent) for the warm-up, from the
        agent's generator."""
        n = self.agents if rows is None else rows
        return (torch.rand(n, ACT_DIM, generator=self.generator) * 2 - 1).numpy()

    # ---- Table 1 lines 13-20 ---------------------------------------------------------------
    def update(self, batch: ReplayBatch) -> None:
        """One TD3 update of every agent on its own minibatch ``[E, B, ...]`` (line 13)."""
        c = self.config
        s = batch.obs
        # Lines 14-15: clipped double-Q target and the critic step.
        eps = None
        if c.target_noise > 0:
            shape = (s.shape[0], s.shape[1], ACT_DIM)
            eps = torch.randn(shape, generator=self.generator) * c.target_noise
        loss, td_error = self._critic_loss(
            self.actor_target.flat_params(),
            self.critic_target.flat_params(),
            self.critic.flat_params(),
            batch,
            eps,
            c.gamma,
            c.target_noise_clip,
            c.n_critics,
            self.dtype,
        )
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()
        self.n_updates += 1
        self.last_losses["critic_loss"] = td_error.square().mean(dim=-1).sum(dim=0)
        # Line 16: the actor and the targets every policy_delay critic updates.
        if self.n_updates % c.policy_delay != 0:
            return
        # Lines 17-18: the deterministic policy gradient through Q_theta_1 (theta as just
        # updated in line 15).
        loss, q1_pi = self._actor_loss(
            self.actor.flat_params(), self.critic.flat_params(), s, self.dtype
        )
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()
        self.last_losses["actor_loss"] = -q1_pi.mean(dim=-1)
        # Lines 19-20 / Eq. 13: soft update of all target nets.
        soft_update(self._target, self._online, c.tau)

    def train_step(self, buffer: MultiTaskReplayBuffer) -> None:
        """Line 13 then :meth:`update`: one minibatch per agent from its task buffer."""
        self.update(buffer.sample(self.config.batch_size))

    def end_episode(self) -> None:
        """Nothing to do at an episode boundary (Meta-TD3 may reset here)."""

    def losses(self) -> dict[str, float]:
        """The last critic and actor losses, averaged over agents."""
        return {k: float(v.float().mean()) for k, v in self.last_losses.items()}

    # ---- state ------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {
            "agents": self.agents,
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "generator": self.generator.get_state(),
            "n_updates": self.n_updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if int(state["agents"]) != self.agents:
            raise ValueError(f"checkpoint has {state['agents']} agents, expected {self.agents}")
        for name in ("actor", "critic", "actor_target", "critic_target"):
            check_shapes(getattr(self, name), state[name], name)
            getattr(self, name).load_state_dict(state[name])
        self.actor_opt.load_state_dict(adam_state(state["actor_opt"], self.actor_opt))
        self.critic_opt.load_state_dict(adam_state(state["critic_opt"], self.critic_opt))
        self.generator.set_state(state["generator"])
        self.n_updates = int(state["n_updates"])

    @torch.no_grad()
    def load_weights(self, actor: dict[str, torch.Tensor], critic: dict[str, torch.Tensor]) -> None:
        """Start every agent from one agent's weights (fine-tuning, ``--init``).

        ``actor`` has 1 member, ``critic`` ``n_critics`` members (a TD3 checkpoint's
        agent, or Meta-TD3's meta nets); online and target nets become copies, Adam
        starts fresh.
        """
        for net, target, src in (
            (self.actor, self.actor_target, actor),
            (self.critic, self.critic_target, critic),
        ):
            for name, p in net.named_parameters():
                if name not in src:
                    raise ValueError(f"initial weights lack {name!r}")
                w = src[name]
                groups = p.shape[0] // self.agents
                if w.shape[0] != groups or w.shape[1:] != p.shape[1:]:
                    raise ValueError(
                        f"initial weights {name!r} have shape {tuple(w.shape)}, the networks "
                        f"need {(groups, *p.shape[1:])} (hidden sizes or critic count differ)"
                    )
                w = w.unsqueeze(1).expand(groups, self.agents, *w.shape[1:])
                p.copy_(w.reshape(p.shape))
            target.load_state_dict(net.state_dict())


def check_shapes(net: torch.nn.Module, state: dict[str, torch.Tensor], what: str) -> None:
    """Raise ValueError if ``state`` does not fit ``net`` exactly."""
    own = net.state_dict()
    if set(own) != set(state):
        raise ValueError(f"{what}: parameter names differ from the configured network")
    for k, v in own.items():
        if tuple(state[k].shape) != tuple(v.shape):
            raise ValueError(
                f"{what}.{k}: checkpoint shape {tuple(state[k].shape)} != {tuple(v.shape)}"
            )


def adam_state(state: dict[str, Any], opt: torch.optim.Optimizer) -> dict[str, Any]:
    """``state`` as ``opt.load_state_dict`` takes it, checked against ``opt``'s params.

    Checkpoints written before the library optimiser hold ``exp_avgs``, ``exp_avg_sqs``
    and ``steps`` lists (the same Adam moments); they are converted.
    """
    params = opt.param_groups[0]["params"]
    if "exp_avgs" in state:  # the earlier hand-written optimiser's layout
        own = opt.state_dict()
        per = zip(state["exp_avgs"], state["exp_avg_sqs"], state["steps"], strict=True)
        state = {
            "state": {
                i: {"step": st.clone(), "exp_avg": m.clone(), "exp_avg_sq": v.clone()}
                for i, (m, v, st) in enumerate(per)
                if float(st) > 0
            },
            "param_groups": own["param_groups"],
        }
    for i, moments in state.get("state", {}).items():
        p = params[int(i)] if int(i) < len(params) else None
        if p is None or moments["exp_avg"].shape != p.shape:
            raise ValueError("optimiser state does not match the networks' shapes")
    return state
