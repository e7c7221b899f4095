"""Policies from files: ``policy_from_file`` for ``mavtrack eval``, and actor-only export
to ``policy.pt`` (torch) and ``policy.npz`` (:mod:`mavtrack.npz_policy`, no torch needed).

A training checkpoint, an exported ``policy.pt`` and a ``policy.npz`` are accepted. From
a Meta-TD3 checkpoint the policy is the meta-actor pi_phi_meta (the meta-policy); from a
TD3 or DDPG checkpoint it is the online actor of one agent (``member`` K of a stacked
``--num-seeds`` run, default 0).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mavtrack.learn.checkpoint import (
    POLICY_FORMAT,
    VERSION,
    CheckpointError,
    atomic_save,
    load_file,
)
from mavtrack.learn.nets import Actor
from mavtrack.learn.td3 import check_shapes
from mavtrack.npz_policy import load_npz_policy, save_npz_policy, scales_to_dict
from mavtrack.provenance import source_commit
from sim.dynamics import Limits
from sim.tasks import Task, TaskFileError, resolve_task
from sim.tracking import ObservationScales


def _member(state: dict[str, torch.Tensor], groups: int, agents: int, index: int = 0) -> dict:
    """One agent's slice ``[groups, ...]`` of a stacked ``[groups * agents, ...]`` state."""
    out = {}
    for k, v in state.items():
        out[k] = v.view(groups, agents, *v.shape[1:])[:, index].clone()
    return out


def task_scales(tasks: Sequence[Task]) -> ObservationScales | None:
    """The observation scales and UAV limits a run on ``tasks`` used (Eqs. 4-5).

    As in :class:`sim.world.TrackingWorld`: the default position and distance scales,
    and the task's UAV limits for speed (Eq. 4) and the action scale (Eq. 5). None when
    the tasks disagree on their UAV limits (one policy file holds one set).
    """
    limits = {t.uav_limits for t in tasks}
    if len(limits) != 1:
        return None
    return ObservationScales(limits=limits.pop())


def run_provenance(tasks: Sequence[Task]) -> dict[str, Any]:
    """What a checkpoint records of its run for the files exported from it: the git commit
    of the training code and the observation scales and limits of its tasks."""
    scales = task_scales(tasks)
    obs, lim = scales_to_dict(scales) if scales is not None else (None, None)
    return {"commit": source_commit(), "observation_scales": obs, "limits": lim}


def _scales(path: str | Path, prov: dict[str, Any], tasks: Sequence[str]) -> ObservationScales:
    """The scales a file recorded, or (files from before provenance) those of its tasks."""
    if prov.get("limits") is not None and prov.get("observation_scales") is not None:
        return ObservationScales(
            **{k: float(v) for k, v in prov["observation_scales"].items()},
            limits=Limits(**{k: float(v) for k, v in prov["limits"].items()}),
        )
    try:
        scales = task_scales([resolve_task(t) for t in tasks])
    except (TaskFileError, ValueError) as exc:
        raise CheckpointError(
            f"{path}: records no observation scales and its tasks do not resolve: {exc}"
        ) from None
    if scales is None:
        raise CheckpointError(
            f"{path}: its tasks {', '.join(tasks)} have different UAV limits; a policy file "
            "holds one set of observation scales and action limits"
        )
    return scales


def _pick(path: str | Path, member: int | None, members: int, stored: int | None = None) -> int:
    held = stored if stored is not None else 0
    if member is None:
        return held
    if members == 1 and member != held:
        raise CheckpointError(f"{path}: holds one actor (member {held}), not member {member}")
    if not 0 <= member < members:
        raise CheckpointError(
            f"{path}: member {member} out of range: the run has {members} members "
            f"(0..{members - 1})"
        )
    return member


def _npz_weights(path: str | Path, member: int | None) -> tuple[dict[str, torch.Tensor], dict]:
    pol = load_npz_policy(path)
    meta = pol.meta
    _pick(path, member, 1, meta.get("member"))
    state = {}
    for k, (w, b) in enumerate(pol.layers):
        state[f"layers.{k}.weight"] = torch.from_numpy(w.copy())[None]
        state[f"layers.{k}.bias"] = torch.from_numpy(b.copy())[None, None]
    info = {
        "algo": meta["algo"],
        "hidden": tuple(meta["hidden"]),
        "n_critics": None,
        "tasks": list(meta["tasks"]),
        "episodes": meta["episodes"],
        "seed": meta["seed"],
        "member": meta["member"],
        "members": meta.get("members"),
        "commit": meta["commit"],
        "scales": pol.scales,
    }
    return state, info


def weights_from_file(
    path: str | Path, member: int | None = None
) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor] | None, dict[str, Any]]:
    """``(actor_state, critic_state or None, info)`` of one agent in a file.

    ``member`` picks one agent of a stacked ``--num-seeds`` checkpoint (default 0). The
    actor has 1 member; the critic (absent in an exported policy) has ``n_critics``.
    ``info`` holds ``algo``, ``hidden``, ``n_critics``, ``tasks``, ``episodes``, ``seed``,
    ``member``, ``members``, ``commit`` and ``scales`` (an ObservationScales) where known.
    A ``.npz`` policy file is read without its metadata's torch counterpart.
    """
    if Path(path).suffix == ".npz":
        state, info = _npz_weights(path, member)
        return state, None, info
    obj = load_file(path)
    try:
        prov = obj.get("provenance") or {}
        if obj["format"] == POLICY_FORMAT:
            tasks = list(obj.get("tasks", []))
            stored = obj.get("member")
            info = {
                "algo": obj.get("algo"),
                "hidden": tuple(obj["hidden"]),
                "n_critics": None,
                "tasks": tasks,
                "episodes": obj.get("episodes"),
                "seed": obj.get("seed"),
                "member": _pick(path, member, 1, stored),
                "members": obj.get("members"),
                "commit": prov.get("commit"),
                "provenance": prov,
            }
            return obj["actor"], None, info
        cfg = obj["agent_config"]
        train_cfg = obj["train_config"]
        info = {
            "algo": obj["algo"],
            "hidden": tuple(cfg["hidden"]),
            "n_critics": int(cfg["n_critics"]),
            "tasks": list(train_cfg["tasks"]),
            "episodes": int(obj["episodes_done"]),
            "seed": train_cfg.get("seed"),
            "commit": prov.get("commit"),
            "provenance": prov,
        }
        agent = obj["agent"]
        if obj["algo"] == "meta-td3":
            info["member"], info["members"] = _pick(path, member, 1), 1
            return agent["meta_actor"], agent["meta_critic"], info
        agents = int(agent["agents"])
        k = _pick(path, member, agents)
        info["member"], info["members"] = k, agents
        actor = _member(agent["actor"], 1, agents, k)
        critic = _member(agent["critic"], info["n_critics"], agents, k)
        return actor, critic, info
    except (KeyError, TypeError, RuntimeError) as exc:
        raise CheckpointError(f"{path}: checkpoint is missing or has malformed {exc}") from None


def file_scales(path: str | Path, info: dict[str, Any]) -> ObservationScales:
    """The observation scales and limits of the file ``info`` came from."""
    if info.get("scales") is not None:
        return info["scales"]
    return _scales(path, info.get("provenance") or {}, info["tasks"])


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


def _policy_name(path: str | Path, info: dict[str, Any]) -> str:
    name = f"{info.get('algo') or 'policy'}:{Path(path).name}"
    if (info.get("members") or 1) > 1:
        name += f"#{info['member']}"
    return name


def _actor(path: str | Path, actor_state: dict, info: dict[str, Any]) -> Actor:
    actor = Actor(1, info["hidden"])
    check_shapes(actor, actor_state, f"{path}: actor")
    actor.load_state_dict(actor_state)
    return actor


def policy_from_file(path: str | Path, member: int | None = None) -> ActorPolicy:
    """The (torch) policy in a training checkpoint or an exported policy file.

    ``member`` picks one agent of a stacked ``--num-seeds`` checkpoint (default 0).
    Raises ValueError (:class:`CheckpointError`) for a corrupt or mismatched file.
    """
    actor_state, _, info = weights_from_file(path, member)
    return ActorPolicy(_actor(path, actor_state, info), name=_policy_name(path, info))


def export_policy(checkpoint: str | Path, out: str | Path, member: int | None = None) -> Path:
    """Write the actor of ``checkpoint`` alone to ``out`` (a torch file, tens of KB)."""
    actor_state, _, info = weights_from_file(checkpoint, member)
    _actor(checkpoint, actor_state, info)
    scales = file_scales(checkpoint, info)
    obs, lim = scales_to_dict(scales)
    atomic_save(
        {
            "format": POLICY_FORMAT,
            "version": VERSION,
            "algo": info["algo"],
            "hidden": list(info["hidden"]),
            "actor": actor_state,
            "tasks": list(info["tasks"]),
            "episodes": info["episodes"],
            "seed": info["seed"],
            "member": info["member"],
            "members": info["members"],
            "provenance": {"commit": info["commit"], "observation_scales": obs, "limits": lim},
        },
        out,
    )
    return Path(out)


def export_npz(
    source: str | Path,
    out: str | Path,
    member: int | None = None,
    metrics: dict[str, Any] | None = None,
) -> Path:
    """Write the actor of a checkpoint or policy file as a torch-free ``policy.npz``.

    ``member`` picks one agent of a stacked ``--num-seeds`` checkpoint; ``metrics``
    (JSON-serialisable, e.g. evaluation summaries per task) go into the metadata.
    """
    actor_state, _, info = weights_from_file(source, member)
    actor = _actor(source, actor_state, info)
    layers = [(w[0].numpy(), b[0, 0].numpy()) for w, b in _pairs(actor)]
    meta = {
        k: info[k] for k in ("algo", "tasks", "episodes", "seed", "member", "members", "commit")
    }
    if metrics is not None:
        meta["metrics"] = metrics
    return save_npz_policy(out, layers, file_scales(source, info), meta)


def _pairs(actor: Actor) -> list[tuple[torch.Tensor, torch.Tensor]]:
    return [(layer.weight.detach(), layer.bias.detach()) for layer in actor.layers]
