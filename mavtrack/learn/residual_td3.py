"""TD3 for the residual policy of :mod:`mavtrack.residual` (beyond the paper).

The learner is the paper's TD3 update (the pure gradient functions of
:mod:`mavtrack.learn.td3`: clipped double-Q target with smoothing, Eq. 11-12, delayed
actor step through Q_theta_1, Eq. 10, soft targets, Eq. 13) on a different state and
action: the state is the residual's feature vector, the action the residual u in
[-1, 1]^2, and the env executes clip(pursuit(s) + scale * u). The reward is the env's,
the paper's Eq. 9, unchanged.

What differs from ``mavtrack train`` (all measured in docs/results.md):

- the actor's last layer starts at zero, so the first policy is exactly pursuit;
- ``envs`` episodes run side by side, each on its own training task, with
  ``updates_per_step`` updates per vector step;
- the actor waits ``actor_starts`` transitions, so the critic learns pursuit's values
  before the policy moves;
- every ``eval_every`` rounds the deterministic policy is scored against pursuit on
  fixed validation episodes of the *training* tasks (seeds reserved inside the training
  range) and the best weights are kept; test tasks never enter training or selection.

Training tasks: ``train`` (the five §4.2 modes), ``wide`` (:func:`wide_task`: the §4.2
law with wider parameters and random starts), or ``mix`` (both), or explicit task names
(fine-tuning on one task, e.g. ``task1`` with training-range seeds).
"""

from __future__ import annotations

import csv
import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mavtrack.evaluate import rollout
from mavtrack.learn.buffers import ReplayBatch
from mavtrack.learn.nets import EnsembleMLP
from mavtrack.learn.td3 import (
    actor_gradients,
    adam_step,
    critic_gradients,
    make_adam,
    soft_update,
)
from mavtrack.pursuit import PursuitPolicy
from mavtrack.residual import (
    FEATURE_SETS,
    ResidualPolicy,
    TargetVelocity,
    compose,
    features,
    gate,
    load_residual,
)
from mavtrack.vector_env import TrackingVectorEnv
from sim.dynamics import TARGET_LIMITS
from sim.motion_stats import same_motion
from sim.seeds import TRAINER_VALIDATION_SEED, train_env_seeds
from sim.targets import PaperRandom
from sim.tasks import TEST_TASKS, TRAIN_TASKS, BodyStart, Task, resolve_task

VALIDATION_SEED = TRAINER_VALIDATION_SEED
"""First seed of the trainers' validation episodes: in the validation block of
``sim/seeds.py`` (1.4·10^9 and up), where every choice is made and no training run draws.
Runs before the three blocks used 990,000,000 and up (training range, never drawn by
:func:`round_seeds` for runs of fewer than ~10^8 rounds)."""


def round_seeds(seed: int, round_: int, n: int) -> list[int]:
    """Env seeds of one round of ``n`` episodes (``sim.seeds.train_env_seeds``: < 10^9)."""
    return train_env_seeds(seed, round_, n)


def wide_task(rng: np.random.Generator, name: str = "wide") -> Task:
    """A draw from the §4.2 training law widened: n ~ N(m, s), omega ~ N(mu, sigma) with
    m in [0, 0.12], s in [0.05, 0.3], mu in [-0.3, 0.3], sigma log-uniform in [0.1, 8]
    rad/s, the paper's target limits, and a random start: the target 150-2000 m away at
    any bearing, both headings random, speeds 0-6 m/s. Not a test task's motion
    (:func:`wide_pool` rejects those)."""
    motion = PaperRandom(
        float(rng.uniform(0.0, 0.12)),
        float(rng.uniform(0.05, 0.3)),
        float(rng.uniform(-0.3, 0.3)),
        float(np.exp(rng.uniform(np.log(0.1), np.log(8.0)))),
    )
    r, b = rng.uniform(150.0, 2000.0), rng.uniform(-np.pi, np.pi)
    uav = BodyStart(0.0, 0.0, float(rng.uniform(-np.pi, np.pi)), float(rng.uniform(0, 6)))
    target = BodyStart(
        float(r * np.sin(b)),
        float(r * np.cos(b)),
        float(rng.uniform(-np.pi, np.pi)),
        float(rng.uniform(0, 6)),
    )
    return Task(name, uav, target, motion, target_limits=TARGET_LIMITS)


def wide_pool(size: int, seed: int) -> tuple[list[Task], int]:
    """``size`` :func:`wide_task` draws, none with a test task's motion
    (:func:`sim.motion_stats.same_motion`); also returns how many draws were rejected."""
    rng = np.random.default_rng(seed)
    tests = [resolve_task(t) for t in TEST_TASKS]
    pool: list[Task] = []
    rejected = 0
    while len(pool) < size:
        task = wide_task(rng, f"wide-{len(pool)}")
        if any(same_motion(task, t) for t in tests):
            rejected += 1
            continue
        pool.append(task)
    return pool, rejected


def validation_tasks(tasks: tuple[str, ...], seed: int) -> list[Task]:
    """The validation tasks of a run on ``tasks`` (``train``, ``wide``, ``mix`` or names):
    the five §4.2 modes with ``train``/``mix``, five :func:`wide_pool` draws (pool seed
    ``seed + 4``) with ``wide``/``mix``, and the named tasks."""
    names = [t for t in tasks if t not in ("train", "wide", "mix")]
    out: list[Task] = []
    if any(t in ("train", "mix") for t in tasks):
        out += [resolve_task(t) for t in TRAIN_TASKS]
    if any(t in ("wide", "mix") for t in tasks):
        out += wide_pool(5, seed + 4)[0]
    out += [resolve_task(t) for t in names]
    return out


def validation_gains(
    policy: Any,
    tasks: list[Task],
    episodes: int,
    max_steps: int,
    first_seed: int = VALIDATION_SEED,
    baseline: dict[int, np.ndarray] | None = None,
) -> list[float]:
    """Mean return gain over pursuit per task: ``episodes`` paired episodes of task k with
    seeds ``first_seed + 1000 k + i``. ``baseline`` caches pursuit's returns by k."""
    gains = []
    for k, task in enumerate(tasks):
        seeds = [first_seed + 1000 * k + i for i in range(episodes)]
        mine = rollout(policy, task, seeds, max_steps).rewards.sum(axis=0)
        base = None if baseline is None else baseline.get(k)
        if base is None:
            base = rollout(PursuitPolicy.for_task(task), task, seeds, max_steps).rewards.sum(axis=0)
            if baseline is not None:
                baseline[k] = base
        gains.append(float(np.mean(mine - base)))
    return gains


@dataclass
class ResidualConfig:
    """One residual training run (``tools/train_residual.py`` builds it from flags)."""

    tasks: tuple[str, ...] = ("mix",)
    """``train``, ``wide``, ``mix``, or task names / .toml paths."""
    rounds: int = 30
    """Rounds of ``envs`` parallel episodes."""
    envs: int = 8
    seed: int = 0
    out: str = "runs/residual"
    max_steps: int = 400
    scale: tuple[float, float] = (0.05, 0.5)
    """Residual scale on the normalised (turn, accel) action: at most 0.15 rad/s of turn
    and 1 m/s^2 of acceleration added to pursuit's."""
    feature_set: str = "rich"
    gate_m: tuple[float, float] | None = None
    """Residual on within gate_m[0] m of the target, off beyond gate_m[1] (None: always)."""
    hidden: tuple[int, ...] = (64, 64)
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    tau: float = 0.005
    gamma: float = 0.99
    exploration_noise: float = 0.2
    """Std of the Gaussian noise on the residual u (so scale * 0.2 on the action)."""
    target_noise: float = 0.2
    target_noise_clip: float = 0.5
    policy_delay: int = 2
    batch_size: int = 256
    buffer_size: int = 200_000
    learning_starts: int = 4000
    """Transitions collected (pursuit + noise) before the first critic update."""
    actor_starts: int = 20_000
    """Transitions before the first actor update (critic-only before)."""
    updates_per_step: int = 1
    """Updates per vector step (one vector step collects ``envs`` transitions)."""
    eval_every: int = 5
    """Rounds between validation scores (0: never; the final weights are kept)."""
    val_episodes: int = 3
    """Validation episodes per validation task (the five training modes, plus five wide
    draws when training on them); the best weights maximise the worst task's mean gain."""
    pool_size: int = 128
    init: str | None = None
    """A residual ``.npz`` to start the actor from (fine-tuning); its scale, feature set,
    gate and hidden sizes replace this config's."""
    threads: int = 1

    def __post_init__(self) -> None:
        self.tasks = tuple(self.tasks)
        sc = np.broadcast_to(np.asarray(self.scale, dtype=float), (2,))
        self.scale = (float(sc[0]), float(sc[1]))
        self.hidden = tuple(int(h) for h in self.hidden)
        if self.gate_m is not None:
            self.gate_m = (float(self.gate_m[0]), float(self.gate_m[1]))
        if self.feature_set not in FEATURE_SETS:
            raise ValueError(f"unknown feature set {self.feature_set!r}")
        if self.rounds < 0 or self.envs < 1 or self.updates_per_step < 0:
            raise ValueError("rounds >= 0, envs >= 1 and updates_per_step >= 0 needed")


class _Buffer:
    """A plain ring buffer of (f, u, r, f') rows for one agent."""

    def __init__(self, capacity: int, obs_dim: int, seed: int) -> None:
        self.obs = torch.zeros(capacity, obs_dim)
        self.act = torch.zeros(capacity, 2)
        self.rew = torch.zeros(capacity)
        self.next_obs = torch.zeros(capacity, obs_dim)
        self.capacity, self.pos, self.size = capacity, 0, 0
        self.gen = torch.Generator().manual_seed(seed)

    def add(self, f: np.ndarray, u: np.ndarray, r: np.ndarray, f2: np.ndarray) -> None:
        n = len(f)
        idx = (self.pos + torch.arange(n)) % self.capacity
        self.obs[idx] = torch.as_tensor(f)
        self.act[idx] = torch.as_tensor(u, dtype=torch.float32)
        self.rew[idx] = torch.as_tensor(r, dtype=torch.float32)
        self.next_obs[idx] = torch.as_tensor(f2)
        self.pos = (self.pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, b: int) -> ReplayBatch:
        i = torch.randint(0, self.size, (b,), generator=self.gen)
        zero = torch.zeros(1, b)
        return ReplayBatch(
            self.obs[i][None], self.act[i][None], self.rew[i][None], self.next_obs[i][None], zero
        )


class ResidualTrainer:
    """A residual TD3 run in ``config.out`` (module docstring)."""

    def __init__(self, config: ResidualConfig) -> None:
        self.config = c = config
        self.out = Path(c.out)
        if (self.out / "metrics.csv").exists():
            raise ValueError(f"{self.out} already holds a run; choose another output folder")
        # Subnormals flushed to zero before torch starts its threads, as mavtrack train
        # does (mavtrack.learn.train.Trainer): the critic's falling loss otherwise drives
        # gradient products into subnormals, which x86 handles in microcode.
        self.flush_denormal = torch.set_flush_denormal(True)
        torch.set_num_threads(max(1, c.threads))
        src = load_residual(c.init) if c.init else None
        if src is not None:  # fine-tuning: the policy's form comes from the file
            c.scale = (float(src.scale[0]), float(src.scale[1]))
            c.feature_set, c.gate_m = src.feature_set, src.gate_m
            c.hidden = tuple(int(w.shape[1]) for w in src.weights[0:-2:2])
        self.rng = np.random.default_rng(c.seed)
        self.obs_dim = FEATURE_SETS[c.feature_set]
        g = torch.Generator().manual_seed(c.seed)
        h = c.hidden
        self.actor = EnsembleMLP(1, (self.obs_dim, *h, 2), tanh_out=True, generator=g)
        self.critic = EnsembleMLP(2, (self.obs_dim + 2, *h, 1), generator=g)
        last_w, last_b = self.actor.flat_params()[-2:]
        last_w.zero_()  # pi = 0: the first policy is pursuit
        last_b.zero_()
        if src is not None:
            for p, w in zip(self.actor.flat_params(), src.weights, strict=True):
                p.copy_(torch.as_tensor(w).view(p.shape))
        self.actor_t = EnsembleMLP(1, (self.obs_dim, *h, 2), tanh_out=True)
        self.critic_t = EnsembleMLP(2, (self.obs_dim + 2, *h, 1))
        self.actor_t.load_state_dict(self.actor.state_dict())
        self.critic_t.load_state_dict(self.critic.state_dict())
        for p in (*self.actor.flat_params(), *self.critic.flat_params()):
            p.requires_grad_(True)
        self.actor_opt = make_adam(self.actor.flat_params(), c.actor_lr)
        self.critic_opt = make_adam(self.critic.flat_params(), c.critic_lr)
        self.noise_gen = torch.Generator().manual_seed(c.seed + 1)
        self.buffer = _Buffer(c.buffer_size, self.obs_dim, c.seed + 2)
        self.updates = 0
        self.transitions = 0
        self.pool: list[Task] = []
        self.pool_rejected = 0
        if any(t in ("wide", "mix") for t in c.tasks):
            self.pool, self.pool_rejected = wide_pool(c.pool_size, c.seed + 3)
        self.val_tasks = validation_tasks(c.tasks, c.seed)
        self._val_base: dict[int, np.ndarray] = {}
        self.best: tuple[float, list[np.ndarray]] | None = None
        self.wall_s = 0.0

    # ---- tasks --------------------------------------------------------------------------
    def _draw_tasks(self) -> list[Task]:
        c = self.config
        named = [t for t in c.tasks if t not in ("train", "wide", "mix")]
        out = []
        for j in range(c.envs):
            kind = c.tasks[j % len(c.tasks)]
            if kind == "mix":
                kind = "train" if j % 2 == 0 else "wide"
            if kind == "train":
                out.append(resolve_task(TRAIN_TASKS[int(self.rng.integers(len(TRAIN_TASKS)))]))
            elif kind == "wide":
                out.append(self.pool[int(self.rng.integers(len(self.pool)))])
            else:
                out.append(resolve_task(named[j % len(named)]))
        return out

    # ---- policy ---------------------------------------------------------------------------
    def weights(self) -> list[np.ndarray]:
        return [p.detach().numpy()[0].copy() for p in self.actor.flat_params()]

    def policy(self, weights: list[np.ndarray] | None = None) -> ResidualPolicy:
        c = self.config
        return ResidualPolicy(weights or self.weights(), c.scale, c.feature_set, gate_m=c.gate_m)

    def validate(self) -> tuple[float, float]:
        """(worst task's, mean) return gain over pursuit on the validation episodes:
        ``val_episodes`` paired seeds per validation task."""
        c = self.config
        gains = validation_gains(
            self.policy(), self.val_tasks, c.val_episodes, c.max_steps, baseline=self._val_base
        )
        return min(gains), float(np.mean(gains))

    # ---- learning ---------------------------------------------------------------------------
    def _actor_u(self, f: np.ndarray, explore: bool) -> np.ndarray:
        with torch.no_grad():
            u = self.actor(torch.as_tensor(f)[None])[0]
            if explore and self.config.exploration_noise > 0:
                eps = torch.randn(u.shape, generator=self.noise_gen)
                u = (u + self.config.exploration_noise * eps).clamp_(-1.0, 1.0)
        return u.numpy()

    def update(self) -> None:
        c = self.config
        batch = self.buffer.sample(c.batch_size)
        eps = torch.randn(1, c.batch_size, 2, generator=self.noise_gen) * c.target_noise
        grads, _ = critic_gradients(
            self.actor_t.flat_params(),
            self.critic_t.flat_params(),
            self.critic.flat_params(),
            batch,
            eps if c.target_noise > 0 else None,
            c.gamma,
            c.target_noise_clip,
            2,
            torch.float32,
        )
        adam_step(self.critic_opt, grads)
        self.updates += 1
        if self.updates % c.policy_delay:
            return
        if self.transitions >= c.actor_starts:
            a_grads, _ = actor_gradients(
                self.actor.flat_params(), self.critic.flat_params(), batch.obs, torch.float32
            )
            adam_step(self.actor_opt, a_grads)
            soft_update(self.actor_t.flat_params(), self.actor.flat_params(), c.tau)
        soft_update(self.critic_t.flat_params(), self.critic.flat_params(), c.tau)

    def run_round(self, round_: int) -> dict[str, Any]:
        c = self.config
        t0 = time.perf_counter()
        tasks = self._draw_tasks()
        env = TrackingVectorEnv(tasks=tasks, max_steps=c.max_steps)
        obs, _ = env.reset(seed=round_seeds(c.seed, round_, c.envs))
        pursuit, vel = PursuitPolicy(), TargetVelocity()
        pursuit.reset(c.envs)
        vel.reset(c.envs)
        base = pursuit.act(obs)
        f = features(obs, base, vel.update(obs), c.feature_set, vel.history)
        ret = np.zeros(c.envs)
        for _ in range(c.max_steps):
            u = self._actor_u(f, explore=True)
            a = compose(base, u, np.asarray(c.scale), gate(obs, c.gate_m))
            obs, r, _, _, _ = env.step(a)
            base = pursuit.act(obs)
            f2 = features(obs, base, vel.update(obs), c.feature_set, vel.history)
            self.buffer.add(f, u, r, f2)
            self.transitions += c.envs
            ret += r
            f = f2
            if self.transitions >= c.learning_starts:
                for _ in range(c.updates_per_step):
                    self.update()
        dt = time.perf_counter() - t0
        self.wall_s += dt
        return {
            "round": round_,
            "mean_return": float(ret.mean()),
            "transitions": self.transitions,
            "updates": self.updates,
            "round_s": dt,
            "wall_s": self.wall_s,
        }

    def run(self, progress: bool = False) -> dict[str, Any]:
        """Train ``rounds`` rounds; writes metrics.csv, ``best.npz``, ``final.npz`` and the
        weights of every validation, ``round-NNNN.npz``."""
        c = self.config
        self.out.mkdir(parents=True, exist_ok=True)
        path = self.out / "metrics.csv"
        cols = ["round", "mean_return", "val_gain", "val_gain_mean"]
        cols += ["transitions", "updates", "round_s", "wall_s"]
        with path.open("w", newline="") as fh:
            w = csv.DictWriter(fh, cols)
            w.writeheader()
            if c.eval_every and c.init:  # the starting policy is a candidate too
                gain, mean_gain = self.validate()
                self.best = (gain, self.weights())
                self.save(self.out / "best.npz", gain, 0)
                w.writerow({"round": -1, "val_gain": gain, "val_gain_mean": mean_gain})
        for k in range(c.rounds):
            row = self.run_round(k)
            row["val_gain"] = row["val_gain_mean"] = ""
            last = k == c.rounds - 1
            if c.eval_every and ((k + 1) % c.eval_every == 0 or last):
                gain, mean_gain = self.validate()
                row["val_gain"], row["val_gain_mean"] = gain, mean_gain
                self.policy().save(self.out / f"round-{k + 1:04d}.npz", {"val_gain": gain})
                if self.best is None or gain > self.best[0]:
                    self.best = (gain, self.weights())
                    self.save(self.out / "best.npz", gain, k + 1)
            with path.open("a", newline="") as fh:
                csv.DictWriter(fh, cols).writerow(
                    {k2: (f"{v:.6g}" if isinstance(v, float) else v) for k2, v in row.items()}
                )
            if progress:
                print(
                    f"round {k + 1}/{c.rounds} return {row['mean_return']:.1f} "
                    f"val_gain {row['val_gain']} updates {self.updates} {self.wall_s:.0f}s",
                    flush=True,
                )
        self.save(self.out / "final.npz", None, c.rounds)
        return {
            "best_val_gain": None if self.best is None else self.best[0],
            "wall_s": self.wall_s,
            "transitions": self.transitions,
            "updates": self.updates,
        }

    def save(self, path: Path, val_gain: float | None, rounds: int) -> Path:
        c = self.config
        pol = self.policy(self.best[1] if path.name == "best.npz" and self.best else None)
        cfg = dataclasses.asdict(c)
        cfg["tasks"], cfg["hidden"] = list(c.tasks), list(c.hidden)
        return pol.save(
            path,
            {
                "algo": "residual-td3",
                "train_config": cfg,
                "rounds": rounds,
                "episodes": rounds * c.envs,
                "transitions": self.transitions,
                "val_worst_task_gain_over_pursuit": val_gain,
                "wide_draws_rejected_as_test_motion": self.pool_rejected,
                "train_wall_s": self.wall_s,
            },
        )


__all__ = [
    "ResidualConfig",
    "ResidualTrainer",
    "round_seeds",
    "validation_gains",
    "validation_tasks",
    "wide_pool",
    "wide_task",
]
