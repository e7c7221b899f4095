"""Actor and twin-critic networks, stored as stacked ensembles (§4.1, Fig. 6).

Every network here holds ``E`` independent members whose layer weights are stacked as
``[E, in, out]`` and applied with one ``torch.baddbmm`` per layer. One TD3 agent is
``E = 1``; Meta-TD3's per-task nets (Table 1, lines 4-5, one copy per task ``T_j``) are
``E = n_tasks``, so the five inner TD3 updates run as one batched update rather than a
Python loop over five networks.

Shapes: observations ``[E, B, 6]``, actions ``[E, B, 2]``. A critic ensemble holds
``n_critics`` Q-functions per agent, stacked critic-major: member ``i * E + e`` is
``Q_{theta_{i+1}}`` of agent ``e``, so ``Q_{theta_1}`` of all agents is the contiguous
slice ``[:E]`` (used by the actor step, Eq. 10).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

from sim.tracking import ACT_DIM, OBS_DIM


class EnsembleLinear(nn.Module):
    """The parameters of ``E`` independent linear layers, ``y[e] = x[e] @ W[e] + b[e]``
    (applied by :func:`mlp_forward`, one ``baddbmm`` per layer)."""

    def __init__(
        self,
        members: int,
        in_features: int,
        out_features: int,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        # nn.Linear's default init, U(-1/sqrt(in), 1/sqrt(in)), for each member.
        bound = 1.0 / math.sqrt(in_features)
        w = torch.empty(members, in_features, out_features).uniform_(
            -bound, bound, generator=generator
        )
        b = torch.empty(members, 1, out_features).uniform_(-bound, bound, generator=generator)
        self.weight = nn.Parameter(w)
        self.bias = nn.Parameter(b)


def mlp_forward(
    x: torch.Tensor, params: Sequence[torch.Tensor], tanh_out: bool = False
) -> torch.Tensor:
    """ReLU MLP over stacked ``(weight, bias)`` pairs ``params = [W1, b1, W2, b2, ...]``.

    Each layer runs in the dtype of its weight (bf16 weights from :func:`cast` give bf16
    products and activations; a critic's fp32 output layer from :func:`cast_critic` gives
    an fp32 Q); the output is fp32. Differentiable: updates take their
    gradients from autograd (:mod:`mavtrack.learn.td3`).
    """
    n = len(params) // 2
    for k in range(n):
        w, b = params[2 * k], params[2 * k + 1]
        x = torch.baddbmm(b, x.to(w.dtype), w)
        if k < n - 1:
            x = torch.relu_(x)  # x is fresh: in place saves an allocation
    x = x.float()
    return torch.tanh(x) if tanh_out else x


class EnsembleMLP(nn.Module):
    """A stack of ``members`` ReLU MLPs with layer sizes ``sizes``.

    The parameters are created with ``requires_grad=False`` (target and meta nets are
    never differentiated); :class:`mavtrack.learn.td3.TD3` turns it on for the nets it
    trains.
    """

    def __init__(
        self,
        members: int,
        sizes: Sequence[int],
        tanh_out: bool = False,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        self.members = int(members)
        self.sizes = tuple(int(s) for s in sizes)
        self.tanh_out = tanh_out
        self.layers = nn.ModuleList(
            EnsembleLinear(members, i, o, generator)
            for i, o in zip(self.sizes[:-1], self.sizes[1:], strict=True)
        )
        self.requires_grad_(False)
        self._flat = [t for layer in self.layers for t in (layer.weight, layer.bias)]

    def flat_params(self) -> list[torch.Tensor]:
        """``[W1, b1, W2, b2, ...]`` in layer order (the fp32 master weights, updated in
        place; the list is built once, not per call)."""
        return list(self._flat)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return mlp_forward(x, self.flat_params(), self.tanh_out)


class Actor(EnsembleMLP):
    """pi_phi: 6 x 256 x 256 x 2, ReLU, tanh output (§4.1), ``agents`` members."""

    def __init__(
        self,
        agents: int = 1,
        hidden: Sequence[int] = (256, 256),
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__(agents, (OBS_DIM, *hidden, ACT_DIM), tanh_out=True, generator=generator)
        self.agents = int(agents)


class Critic(EnsembleMLP):
    """Q_theta_1..Q_theta_n: 8 x 256 x 256 x 1, ReLU, linear output (§4.1), per agent."""

    def __init__(
        self,
        agents: int = 1,
        hidden: Sequence[int] = (256, 256),
        n_critics: int = 2,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__(n_critics * agents, (OBS_DIM + ACT_DIM, *hidden, 1), generator=generator)
        self.agents = int(agents)
        self.n_critics = int(n_critics)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        """All critics ``Q_theta_i(s, a)``: ``[n_critics, E, B]``."""
        x = critic_input(obs, action, self.n_critics)
        return mlp_forward(x, self.flat_params()).view(self.n_critics, self.agents, -1)


def critic_input(obs: torch.Tensor, action: torch.Tensor, n_critics: int) -> torch.Tensor:
    """``[s, a]`` of each agent ``[E, B, 8]``, repeated for the critic-major members."""
    return torch.cat([obs, action], dim=-1).repeat(n_critics, 1, 1)


def cast(params: Sequence[torch.Tensor], dtype: torch.dtype) -> list[torch.Tensor]:
    """The weights to compute with: the fp32 masters themselves, or a bf16 copy of each
    (cast once per update; masters and Adam stay fp32)."""
    return list(params) if dtype == torch.float32 else [p.to(dtype) for p in params]


def cast_critic(params: Sequence[torch.Tensor], dtype: torch.dtype) -> list[torch.Tensor]:
    """:func:`cast` for a critic, with its output layer kept in fp32.

    Under bf16 the hidden layers compute in bf16, but Q itself is an fp32 product: at
    Q ~ 300 bf16's spacing is 2.0, against reward terms of ~0.1 per step (Eqs. 6-8), so a
    bf16 output layer would round away the differences the TD targets (Eq. 11) and the
    losses (Eqs. 10, 12) are made of. Those stay fp32 from here on.
    """
    params = list(params)
    return [*cast(params[:-2], dtype), *params[-2:]]
