"""Policies from files: ``policy_from_file`` for ``mavtrack eval``, and actor-only export.

Both a training checkpoint and an exported policy file are accepted. From a Meta-TD3
checkpoint the policy is the meta-actor pi_phi_meta (the meta-policy); from a TD3 or
DDPG checkpoint it is the agent's online actor.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from mavtrack.learn.checkpoint import (
    CHECKPOINT_FORMAT,
    POLICY_FORMAT,
    VERSION,
    CheckpointError,
    atomic_save,
    load_file,
)
from mavtrack.learn.nets import Actor
from mavtrack.learn.td3 import check_shapes


def _member(state: dict[str, torch.Tensor], groups: int, agents: int, index: int = 0) -> dict:
    """One agent's slice ``[groups, ...]`` of a stacked ``[groups * agents, ...]`` state."""
    out = {}
    for k, v in state.items():
        out[k] = v.view(groups, agents, *v.shape[1:])[:, index].clone()
    return out


def weights_from_file(
    path: str | Path,
) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor] | None, dict[str, Any]]:
    """``(actor_state, critic_state or None, info)`` of one agent in a file.

    The actor has 1 member; the critic (absent in an exported policy) has ``n_critics``.
    ``info`` holds ``algo``, ``hidden`` and ``n_critics`` where known.
    """
    obj = load_file(path)
    try:
        if obj["format"] == POLICY_FORMAT:
            info = {"algo": obj.get("algo"), "hidden": tuple(obj["hidden"]), "n_critics": None}
            return obj["actor"], None, info
        cfg = obj["agent_config"]
        info = {
            "algo": obj["algo"],
            "hidden": tuple(cfg["hidden"]),
            "n_critics": int(cfg["n_critics"]),
        }
        agent = obj["agent"]
        if obj["algo"] == "meta-td3":
            return agent["meta_actor"], agent["meta_critic"], info
        agents = int(agent["agents"])
        actor = _member(agent["actor"], 1, agents)
        critic = _member(agent["critic"], info["n_critics"], agents)
        return actor, critic, info
    except (KeyError, TypeError, RuntimeError) as exc:
        raise CheckpointError(f"{path}: checkpoint is missing or has malformed {exc}") from None


class ActorPolicy:
    """A deterministic actor pi_phi as a :class:`mavtrack.policy.Policy`."""

    def __init__(self, actor: Actor, name: str = "actor") -> None:
        self.actor = actor
        self.name = name

    def reset(self, num_envs: int = 1) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        s = torch.as_tensor(np.atleast_2d(np.asarray(obs, dtype=np.float32)))
        with torch.no_grad():
            a = self.actor(s.unsqueeze(0))[0]
        return a.numpy()


def policy_from_file(path: str | Path) -> ActorPolicy:
    """The policy in a training checkpoint or an exported policy file.

    Raises ValueError (:class:`CheckpointError`) for a corrupt or mismatched file.
    """
    actor_state, _, info = weights_from_file(path)
    actor = Actor(1, info["hidden"])
    check_shapes(actor, actor_state, f"{path}: actor")
    actor.load_state_dict(actor_state)
    return ActorPolicy(actor, name=f"{info.get('algo') or 'policy'}:{Path(path).name}")


def export_policy(checkpoint: str | Path, out: str | Path) -> Path:
    """Write the actor of ``checkpoint`` alone to ``out`` (a few hundred KB)."""
    actor_state, _, info = weights_from_file(checkpoint)
    obj = load_file(checkpoint, expect=CHECKPOINT_FORMAT)
    atomic_save(
        {
            "format": POLICY_FORMAT,
            "version": VERSION,
            "algo": info["algo"],
            "hidden": list(info["hidden"]),
            "actor": actor_state,
            "tasks": list(obj["train_config"]["tasks"]),
            "episodes": int(obj["episodes_done"]),
        },
        out,
    )
    return Path(out)
