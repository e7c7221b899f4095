"""Meta-TD3 (paper §3.2, Table 1, Eq. 14): inner TD3 per task, Reptile-style meta step.

Reads in Table 1's order. The per-task nets of lines 4-5 are one stacked :class:`TD3`
with one agent per task, so the n inner TD3 updates (lines 13-21) are one batched
update. Every ``meta_update_freq`` steps the meta nets take the Eq. 14 step
(:func:`meta_step`, lines 22-24) over the tasks' **target** nets, and the task nets are
reset from the meta nets (lines 26-27). The readings of the paper's ambiguities are
options of :class:`MetaTD3Config`; ``docs/algorithm.md`` gives the reasons.

With the default beta = 0.2 over n = 5 tasks, beta n = 1 and Eq. 14 (``sum``) sets the
meta nets to the mean of the task target nets: theta_meta + sum_j (theta_hat_j -
theta_meta) / n = mean_j theta_hat_j.

:class:`MultiTaskTD3` is the control: the same tasks, episodes and updates, no meta step.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
import torch

from mavtrack.learn.buffers import MultiTaskReplayBuffer, ReplayBatch
from mavtrack.learn.config import MetaTD3Config, TD3Config
from mavtrack.learn.nets import Actor, Critic, EnsembleMLP
from mavtrack.learn.td3 import TD3, check_shapes, reset_adam


@torch.no_grad()
def meta_step(
    meta: list[torch.Tensor],
    task: list[torch.Tensor],
    beta: float,
    reduce: Literal["sum", "mean"] = "sum",
) -> None:
    """Eq. 14 in place: theta_meta <- theta_meta + beta * sum_j (theta_hat^{T_j} - theta_meta).

    ``meta[k]`` has shape ``[G, ...]`` and ``task[k]`` ``[G * n, ...]`` (``G`` groups, e.g.
    the two critics, each stacked over ``n`` tasks, critic-major as in
    :mod:`mavtrack.learn.nets`). ``reduce="mean"`` divides the sum by ``n`` (Reptile).
    """
    for m, t in zip(meta, task, strict=True):
        groups = m.shape[0]
        n = t.shape[0] // groups
        diff = t.view(groups, n, *t.shape[1:]) - m.unsqueeze(1)
        step = diff.sum(dim=1) if reduce == "sum" else diff.mean(dim=1)
        m.add_(step, alpha=beta)


@torch.no_grad()
def broadcast_members(dst: list[torch.Tensor], src: list[torch.Tensor]) -> None:
    """Set each task's copy in ``dst`` ``[G * n, ...]`` to ``src`` ``[G, ...]``."""
    for d, s in zip(dst, src, strict=True):
        groups = s.shape[0]
        n = d.shape[0] // groups
        d.view(groups, n, *d.shape[1:]).copy_(s.unsqueeze(1).expand(groups, n, *s.shape[1:]))


class MetaTD3:
    """Meta-TD3 over ``n_tasks`` tasks (Table 1).

    :param config: inner TD3 and meta-step hyper-parameters.
    :param n_tasks: number of training tasks n (line 6).
    :param seed: seeds the meta-net init and the inner agent's generator.
    """

    def __init__(self, config: MetaTD3Config, n_tasks: int, seed: int = 0) -> None:
        c = config
        self.config = config
        self.n_tasks = int(n_tasks)
        init = torch.Generator().manual_seed(int(seed))
        # Line 3: meta-critics Q_theta1_meta, Q_theta2_meta and meta-actor pi_phi_meta.
        self.meta_actor = Actor(1, c.hidden, generator=init)
        self.meta_critic = Critic(1, c.hidden, c.n_critics, generator=init)
        # Lines 4-5: task nets theta <- theta_meta, targets theta_hat <- theta, per task.
        self.inner = TD3(config, agents=self.n_tasks, seed=int(seed) + 7)
        self.t = 0
        self.n_meta_steps = 0
        self.reset_task_nets()

    # Line 10: a_Tj ~ pi_phi(s_Tj) + eps, for all tasks at once.
    def act(self, obs: np.ndarray, explore: bool = True) -> np.ndarray:
        return self.inner.act(obs, explore)

    def random_actions(self) -> np.ndarray:
        return self.inner.random_actions()

    def train_step(self, buffer: MultiTaskReplayBuffer) -> None:
        """One step t of Table 1's inner loop, after the transitions were stored (line 12)."""
        c = self.config
        # Line 13: an equal mini-batch from each B_Tj; lines 14-21: inner TD3 per task.
        self.inner.update(buffer.sample(c.batch_size))
        self.t += 1
        # Lines 22-24: the meta step every meta_update_freq steps.
        if self.t % c.meta_update_freq == 0:
            self.meta_update()
            # Lines 26-27: theta <- theta_meta, theta_hat <- theta.
            if c.reset == "meta_step":
                self.reset_task_nets()

    def losses(self) -> dict[str, float]:
        return self.inner.losses()

    def end_episode(self) -> None:
        """Lines 26-27 under the per-episode reading (``reset="episode"``)."""
        if self.config.reset == "episode":
            self.reset_task_nets()

    def meta_update(self) -> None:
        """Eq. 14 for phi, theta_1 and theta_2 from the tasks' (target) nets."""
        c = self.config
        inner = self.inner
        src: tuple[EnsembleMLP, EnsembleMLP] = (
            (inner.actor_target, inner.critic_target)
            if c.meta_source == "target"
            else (inner.actor, inner.critic)
        )
        meta_step(self.meta_actor.flat_params(), src[0].flat_params(), c.beta, c.meta_reduce)
        meta_step(self.meta_critic.flat_params(), src[1].flat_params(), c.beta, c.meta_reduce)
        self.n_meta_steps += 1

    def reset_task_nets(self) -> None:
        """Lines 4-5 / 26-27: every task's online and target nets become the meta nets."""
        inner = self.inner
        for meta, nets in (
            (self.meta_actor, (inner.actor, inner.actor_target)),
            (self.meta_critic, (inner.critic, inner.critic_target)),
        ):
            for net in nets:
                broadcast_members(net.flat_params(), meta.flat_params())
        if self.config.reset_optimizer:
            reset_adam(inner.actor_opt)
            reset_adam(inner.critic_opt)

    def state_dict(self) -> dict[str, Any]:
        return {
            "n_tasks": self.n_tasks,
            "meta_actor": self.meta_actor.state_dict(),
            "meta_critic": self.meta_critic.state_dict(),
            "inner": self.inner.state_dict(),
            "t": self.t,
            "n_meta_steps": self.n_meta_steps,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if int(state["n_tasks"]) != self.n_tasks:
            raise ValueError(f"checkpoint has {state['n_tasks']} tasks, expected {self.n_tasks}")
        check_shapes(self.meta_actor, state["meta_actor"], "meta_actor")
        check_shapes(self.meta_critic, state["meta_critic"], "meta_critic")
        self.meta_actor.load_state_dict(state["meta_actor"])
        self.meta_critic.load_state_dict(state["meta_critic"])
        self.inner.load_state_dict(state["inner"])
        self.t = int(state["t"])
        self.n_meta_steps = int(state["n_meta_steps"])


class MultiTaskTD3(TD3):
    """The control arm of Meta-TD3: one TD3 agent trained on all the training tasks at once.

    The same training tasks, env episodes and task-updates as Meta-TD3's meta-training,
    with no meta step (Eq. 14) and no task nets: one actor acts in all ``n_tasks`` sub-envs
    (line 10 for every task with one pi_phi), every transition goes to its task's buffer
    (line 12), and each step is one TD3 update (lines 14-20) on the union of one
    minibatch of ``batch_size`` from each task buffer (line 13), i.e. the same ``n x N``
    transitions Meta-TD3's n inner updates sample per step. It is fine-tuned and
    evaluated exactly as the meta-policy is (``mavtrack.experiment``): the fine-tuning
    starts from its actor and critics, as it starts from the meta nets.

    Its checkpoint is a one-agent TD3 checkpoint (``agents = 1``), so export, ``--init``
    and evaluation read it as they read TD3's.
    """

    def __init__(self, config: TD3Config, n_tasks: int, seed: int = 0) -> None:
        super().__init__(config, agents=1, seed=seed)
        self.n_tasks = int(n_tasks)

    def act(self, obs: np.ndarray, explore: bool = True) -> np.ndarray:
        """Actions ``[n_tasks, 2]`` of the one actor for one observation per task."""
        s = torch.as_tensor(np.asarray(obs, dtype=np.float32)).view(1, self.n_tasks, -1)
        return self._actions(s, explore)

    def random_actions(self, rows: int | None = None) -> np.ndarray:
        """Uniform actions ``[n_tasks, 2]`` for the warm-up."""
        return super().random_actions(self.n_tasks if rows is None else rows)

    def train_step(self, buffer: MultiTaskReplayBuffer) -> None:
        """Line 13 for every task, then one update on the union ``[1, n x N, ...]``."""
        batch = buffer.sample(self.config.batch_size)
        self.update(ReplayBatch(*(x.reshape(1, -1, *x.shape[2:]) for x in batch)))
