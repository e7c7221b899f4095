"""Adam as one fused kernel call over a list of stacked parameters.

The same update as ``torch.optim.Adam(fused=True)`` (checked in tests), without the
optimiser's per-step Python bookkeeping, and with a :meth:`FusedAdam.reset` for
Meta-TD3's optional optimiser reset.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch


class FusedAdam:
    """Adam (Kingma & Ba) over ``params``; gradients are passed to :meth:`step`.

    :param params: tensors updated in place.
    :param lr: learning rate.
    :param betas: moment decay rates.
    :param eps: denominator epsilon.
    """

    def __init__(
        self,
        params: Sequence[torch.Tensor],
        lr: float,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ) -> None:
        self.params = list(params)
        self.lr, self.betas, self.eps = float(lr), betas, float(eps)
        self.exp_avgs = [torch.zeros_like(p) for p in self.params]
        self.exp_avg_sqs = [torch.zeros_like(p) for p in self.params]
        self.steps = [torch.zeros((), dtype=torch.float32) for _ in self.params]

    def step(self, grads: Sequence[torch.Tensor]) -> None:
        torch._foreach_add_(self.steps, 1.0)
        torch._fused_adam_(
            self.params,
            list(grads),
            self.exp_avgs,
            self.exp_avg_sqs,
            [],
            self.steps,
            lr=self.lr,
            beta1=self.betas[0],
            beta2=self.betas[1],
            weight_decay=0.0,
            eps=self.eps,
            amsgrad=False,
            maximize=False,
        )

    def reset(self) -> None:
        """Forget the moments and the step count."""
        for t in (*self.exp_avgs, *self.exp_avg_sqs, *self.steps):
            t.zero_()

    def state_dict(self) -> dict[str, Any]:
        return {
            "lr": self.lr,
            "exp_avgs": [t.clone() for t in self.exp_avgs],
            "exp_avg_sqs": [t.clone() for t in self.exp_avg_sqs],
            "steps": [t.clone() for t in self.steps],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for dst, src in (
            (self.exp_avgs, state["exp_avgs"]),
            (self.exp_avg_sqs, state["exp_avg_sqs"]),
            (self.steps, state["steps"]),
        ):
            if len(dst) != len(src) or any(a.shape != b.shape for a, b in zip(dst, src)):  # noqa: B905
                raise ValueError("optimiser state does not match the networks' shapes")
            for a, b in zip(dst, src, strict=True):
                a.copy_(b)
