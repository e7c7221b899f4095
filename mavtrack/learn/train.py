"""The training loop behind ``mavtrack train``: episodes, metrics.csv, checkpoints, resume.

One loop serves all three algorithms. The env is a :class:`TrackingVectorEnv` with one
sub-env per task (one for TD3/DDPG, n for Meta-TD3), stepped in lockstep; episodes are
run explicitly (reset at each boundary, never stepping into the autoreset), so every
stored ``next_obs`` is a real observation and time-limit truncation never cuts
bootstrapping. Each env step is followed by one update per task (after the warm-up).

Per run folder ``runs/NAME``:

- ``metrics.csv``: one row per episode and task (tracking metrics of
  :mod:`mavtrack.metrics`, plus steps, updates, wall time and the loop's task-updates
  per second of episode wall time, ``loop_updates_per_s``);
- ``checkpoint.pt``: written atomically every ``checkpoint_every`` episodes and at the
  end, holding nets, optimisers, replay buffers, generator states and the config;
- ``policy.pt``: the exported actor at the end (``mavtrack eval --policy``);
- ``policy.npz``: the same actor with its metadata, loadable without torch
  (:mod:`mavtrack.npz_policy`, docs/policies.md).

Checkpoints are taken at episode boundaries and env seeds derive from (seed, episode),
so ``resume=True`` continues exactly where the last checkpoint stood: ``metrics.csv``
rows past it are dropped and those episodes rerun, none lost and none repeated.
"""

from __future__ import annotations

import csv
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mavtrack.learn.buffers import MultiTaskReplayBuffer
from mavtrack.learn.checkpoint import (
    CHECKPOINT_FORMAT,
    VERSION,
    CheckpointError,
    atomic_save,
    load_file,
)
from mavtrack.learn.config import TrainConfig, make_agent_config
from mavtrack.learn.export import export_npz, export_policy, run_provenance, weights_from_file
from mavtrack.learn.machine import free_cores, has_amx_bf16, pick_threads, usable_cores
from mavtrack.learn.meta_td3 import MetaTD3, MetaTD3Config, MultiTaskTD3
from mavtrack.learn.nets import ACT_DIM, OBS_DIM
from mavtrack.learn.td3 import TD3, TD3Config
from mavtrack.metrics import METRIC_KEYS, episode_metrics
from mavtrack.vector_env import TrackingVectorEnv
from sim.seeds import train_env_seeds
from sim.tasks import resolve_task
from sim.tracking import RewardParams

SPEED_ONLY: frozenset[str] = frozenset({"compile", "bf16"})
"""Agent options a resumed run may change (they change speed and rounding, not the
algorithm)."""
CHECKPOINT_NAME = "checkpoint.pt"
POLICY_NAME = "policy.pt"
POLICY_NPZ_NAME = "policy.npz"
METRICS_NAME = "metrics.csv"
METRIC_COLUMNS: tuple[str, ...] = (
    "episode",
    "task",
    "member",
    *METRIC_KEYS,
    "final_distance",
    "env_steps",
    "updates",
    "episode_time_s",
    "wall_time_s",
    "loop_updates_per_s",
    "critic_loss",
    "actor_loss",
)


def make_agent(algo: str, config: TD3Config, members: int, seed: int) -> TD3 | MetaTD3:
    """Meta-TD3 or multi-task TD3 over ``members`` tasks, or ``members`` stacked TD3/DDPG
    agents."""
    if algo == "meta-td3":
        assert isinstance(config, MetaTD3Config)
        return MetaTD3(config, members, seed)
    if algo == "mt-td3":
        return MultiTaskTD3(config, members, seed)
    return TD3(config, agents=members, seed=seed)


def episode_seeds(seed: int, episode: int, n_tasks: int) -> list[int]:
    """Env seeds of one episode: a pure function of (seed, episode), so resume can rerun it.

    Always in the training range [0, 10^9) of :mod:`sim.seeds`; evaluation uses 10^9 up.
    """
    return train_env_seeds(seed, episode, n_tasks)


def _fmt(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else ""
    return v


class Trainer:
    """A training run in ``config.out``; :meth:`run` trains to ``config.episodes``.

    :param config: the run.
    :param resume: continue from ``out/checkpoint.pt`` instead of starting fresh.
    """

    def __init__(self, config: TrainConfig, resume: bool = False) -> None:
        # Subnormal floats flushed to zero (FTZ/DAZ), before torch starts its threads so
        # they inherit it: as the critic's loss falls, gradient products underflow into
        # subnormals, which x86 handles in microcode, and the whole loop ran ~30 % slower
        # from the third episode on (docs/performance.md). Values below 1.2e-38 become 0.
        self.flush_denormal = torch.set_flush_denormal(True)
        self.config = c = config
        self.out = Path(c.out)
        self.ckpt_path = self.out / CHECKPOINT_NAME
        self.metrics_path = self.out / METRICS_NAME
        self.agent_config = make_agent_config(c.algo, c.agent)
        # One sub-env, replay buffer and agent member per task (Meta-TD3) or per seed.
        self.tasks = [resolve_task(t) for t in c.tasks] * c.num_seeds
        self.n_tasks = len(self.tasks)
        self.agent = make_agent(c.algo, self.agent_config, self.n_tasks, c.seed)
        ac = self.agent_config
        self.buffer = MultiTaskReplayBuffer(
            self.n_tasks, ac.buffer_size, OBS_DIM, ACT_DIM, seed=c.seed
        )
        self.env = TrackingVectorEnv(
            tasks=self.tasks,
            max_steps=c.max_steps,
            reward_params=RewardParams(band_mode=c.band_mode),
        )
        self.free_cores = free_cores()
        self.threads = c.threads or pick_threads(self.n_tasks, self.free_cores)
        self.episodes_done = 0
        self.env_steps = 0
        self.wall_time_s = 0.0
        self.warmup_with_policy = False
        if resume:
            self._resume()
        else:
            if self.ckpt_path.exists() or self.metrics_path.exists():
                raise ValueError(
                    f"{self.out} already holds a run: resume it (--resume) or choose another "
                    "output folder"
                )
            if c.init:
                self._init_from(c.init)

    # ---- setup ------------------------------------------------------------------------------
    def speed_choices(self) -> str:
        """The speed choices made for this machine, as ``mavtrack train`` prints them."""
        c, bf16 = self.config, bool(self.agent_config.bf16)
        why = "AMX-BF16 found" if has_amx_bf16() else "no AMX-BF16"
        bf16_text = f"bf16 {'on' if bf16 else 'off'}"
        if "bf16" not in c.agent:
            bf16_text += f" ({why})"
        how = "--threads" if c.threads else f"{self.free_cores:.1f} of {usable_cores()} cores free"
        ftz = "; subnormals flushed to zero" if self.flush_denormal else ""
        return f"{bf16_text}; {self.threads} torch thread(s) ({how}){ftz}"

    def _init_from(self, path: str) -> None:
        """Fine-tuning: TD3/DDPG nets start from a checkpoint's (meta-)policy."""
        if self.config.algo in ("meta-td3", "mt-td3"):
            raise ValueError("--init starts TD3 or DDPG from a checkpoint, not a multi-task run")
        actor, critic, info = weights_from_file(path)
        if tuple(info["hidden"]) != tuple(self.agent_config.hidden):
            raise CheckpointError(
                f"{path}: networks have hidden sizes {info['hidden']}, this run "
                f"{self.agent_config.hidden}"
            )
        assert isinstance(self.agent, TD3)
        n = self.agent_config.n_critics
        if critic is None:
            critic = dict(self.agent.critic.state_dict())
        elif next(iter(critic.values())).shape[0] < n:
            raise CheckpointError(f"{path}: has {info['n_critics']} critics, this run needs {n}")
        else:  # DDPG from a twin-critic checkpoint keeps Q_theta_1
            critic = {k: v[:n] for k, v in critic.items()}
        self.agent.load_weights(actor, critic)
        self.warmup_with_policy = True

    def _checkpoint_config(self) -> dict[str, Any]:
        d = asdict(self.config)
        d["tasks"] = list(d["tasks"])
        return d

    def _resume(self) -> None:
        obj = load_file(self.ckpt_path, expect=CHECKPOINT_FORMAT)
        saved = obj["train_config"]
        mine = self._checkpoint_config()
        saved = {"num_seeds": 1, "band_mode": "band", **saved}  # files from before them
        for key in ("algo", "tasks", "seed", "max_steps", "num_seeds", "band_mode"):
            if saved.get(key) != mine[key]:
                raise CheckpointError(
                    f"{self.ckpt_path}: cannot resume: {key} is {saved.get(key)!r} in the "
                    f"checkpoint but {mine[key]!r} now"
                )
        mine_agent = asdict(self.agent_config)
        saved_agent = {**mine_agent, **obj["agent_config"]}  # fields newer than the file
        diff = sorted(
            k for k in mine_agent if k not in SPEED_ONLY and saved_agent[k] != mine_agent[k]
        )
        if diff:
            raise CheckpointError(
                f"{self.ckpt_path}: cannot resume: agent options differ ({', '.join(diff)})"
            )
        try:
            self.agent.load_state_dict(obj["agent"])
            self.buffer.load_state_dict(obj["buffer"])
        except (KeyError, RuntimeError) as exc:
            raise CheckpointError(f"{self.ckpt_path}: malformed checkpoint: {exc}") from None
        self.episodes_done = int(obj["episodes_done"])
        self.env_steps = int(obj["env_steps"])
        self.wall_time_s = float(obj["wall_time_s"])
        self.warmup_with_policy = bool(obj["warmup_with_policy"])
        self._truncate_metrics(self.episodes_done)

    def _truncate_metrics(self, episodes: int) -> None:
        """Keep metrics rows of episodes < ``episodes`` (later ones were never checkpointed)."""
        if not self.metrics_path.exists():
            return
        with self.metrics_path.open(newline="") as f:
            rows = [r for r in csv.DictReader(f) if int(r["episode"]) < episodes]
        tmp = self.metrics_path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=METRIC_COLUMNS)
            w.writeheader()
            w.writerows(rows)
        os.replace(tmp, self.metrics_path)

    def save_checkpoint(self) -> Path:
        atomic_save(
            {
                "format": CHECKPOINT_FORMAT,
                "version": VERSION,
                "algo": self.config.algo,
                "train_config": self._checkpoint_config(),
                "agent_config": asdict(self.agent_config),
                "episodes_done": self.episodes_done,
                "env_steps": self.env_steps,
                "wall_time_s": self.wall_time_s,
                "warmup_with_policy": self.warmup_with_policy,
                "agent": self.agent.state_dict(),
                "buffer": self.buffer.state_dict(),
                "provenance": run_provenance(self.tasks),
            },
            self.ckpt_path,
        )
        return self.ckpt_path

    # ---- the loop ---------------------------------------------------------------------------
    def run_episode(self) -> list[dict[str, Any]]:
        """One episode on every task (Table 1 lines 9-27); returns its metrics rows."""
        c, ac, agent, env, buf = self.config, self.agent_config, self.agent, self.env, self.buffer
        start = time.perf_counter()
        obs, _ = env.reset(seed=episode_seeds(c.seed, self.episodes_done, self.n_tasks))
        distances = np.empty((c.max_steps, self.n_tasks))
        rewards = np.empty((c.max_steps, self.n_tasks))
        updates = 0
        for t in range(c.max_steps):
            warm = self.env_steps < ac.learning_starts
            if warm and not self.warmup_with_policy:
                actions = agent.random_actions()
            else:
                actions = agent.act(obs, explore=True)  # line 10
            next_obs, r, terminated, truncated, info = env.step(actions)  # line 11
            buf.add(obs, actions, r, next_obs, terminated)  # line 12
            self.env_steps += 1
            if not warm:
                agent.train_step(buf)  # lines 13-24
                updates += self.n_tasks
            distances[t], rewards[t] = info["distance"], r
            obs = next_obs
            if terminated.any() or truncated.any():
                if not (terminated | truncated).all() or t + 1 < c.max_steps:
                    raise RuntimeError("episodes ended early; the loop needs fixed-length episodes")
                break
        agent.end_episode()
        elapsed = time.perf_counter() - start
        self.wall_time_s += elapsed
        losses = agent.losses()
        rows = []
        for j, task in enumerate(self.tasks):
            m = episode_metrics(distances[:, j], rewards[:, j])
            rows.append(
                {
                    "episode": self.episodes_done,
                    "task": task.name,
                    "member": j,
                    **{k: m[k] for k in METRIC_KEYS},
                    "final_distance": float(distances[-1, j]),
                    "env_steps": self.env_steps,
                    "updates": updates // self.n_tasks,
                    "episode_time_s": elapsed,
                    "wall_time_s": self.wall_time_s,
                    "loop_updates_per_s": updates / elapsed if updates else 0.0,
                    "critic_loss": losses.get("critic_loss"),
                    "actor_loss": losses.get("actor_loss"),
                }
            )
        self.episodes_done += 1
        return rows

    def _append_metrics(self, rows: list[dict[str, Any]]) -> None:
        new = not self.metrics_path.exists()
        with self.metrics_path.open("a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=METRIC_COLUMNS)
            if new:
                w.writeheader()
            w.writerows({k: _fmt(v) for k, v in r.items()} for r in rows)

    def run(
        self,
        progress: bool = False,
        on_episode: Callable[[Trainer, list[dict[str, Any]]], None] | None = None,
    ) -> Path:
        """Train until ``config.episodes``; returns the checkpoint path.

        ``on_episode(trainer, rows)`` is called after each episode's rows are written
        (tests use it to interrupt a run).
        """
        c = self.config
        torch.set_num_threads(self.threads)
        self.out.mkdir(parents=True, exist_ok=True)
        bar = _Bar(c, self.episodes_done) if progress else None
        try:
            while self.episodes_done < c.episodes:
                rows = self.run_episode()
                self._append_metrics(rows)
                if self.episodes_done % c.checkpoint_every == 0 or self.episodes_done == c.episodes:
                    self.save_checkpoint()
                if bar:
                    bar.update(self.episodes_done, rows)
                if on_episode:
                    on_episode(self, rows)
        finally:
            if bar:
                bar.close()
        if not self.ckpt_path.exists():  # episodes == episodes_done at start
            self.save_checkpoint()
        export_policy(self.ckpt_path, self.out / POLICY_NAME)
        export_npz(self.ckpt_path, self.out / POLICY_NPZ_NAME)
        return self.ckpt_path


class _Bar:
    """A rich progress bar: episode, return, distance and task-updates/s."""

    def __init__(self, config: TrainConfig, done: int) -> None:
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        self.progress = Progress(
            TextColumn(f"[bold]{config.algo}[/]"),
            BarColumn(),
            TextColumn("ep {task.completed}/{task.total}"),
            TextColumn("return {task.fields[ret]}"),
            TextColumn("d {task.fields[dist]}"),
            TextColumn("{task.fields[ups]} upd/s"),
            TimeElapsedColumn(),
        )
        self.progress.start()
        self.task = self.progress.add_task(
            "train", total=config.episodes, completed=done, ret="-", dist="-", ups="-"
        )

    def update(self, done: int, rows: list[dict[str, Any]]) -> None:
        ret = float(np.mean([r["return"] for r in rows]))
        dist = float(np.mean([r["final_distance"] for r in rows]))
        ups = rows[0]["loop_updates_per_s"]
        self.progress.update(
            self.task, completed=done, ret=f"{ret:8.1f}", dist=f"{dist:6.0f} m", ups=f"{ups:5.0f}"
        )

    def close(self) -> None:
        self.progress.stop()


def train(config: TrainConfig, resume: bool = False, progress: bool = False) -> Path:
    """Run (or resume) ``config``; returns the final checkpoint path."""
    return Trainer(config, resume=resume).run(progress=progress)
