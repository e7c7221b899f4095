"""Evolution strategies for the residual policy of :mod:`mavtrack.residual` (beyond the paper).

OpenAI-ES (Salimans et al., 2017) on the flattened weights theta of the residual's MLP pi:

    for each generation:
        draw P directions eps_i ~ N(0, I); score theta + sigma eps_i and theta - sigma eps_i
        on the same E training episodes (common random numbers: one seed set per
        generation, the same for every candidate);
        fitness = mean return (the paper's Eq. 9, unchanged) -> centred ranks u;
        g = sum_i (u_i+ - u_i-) eps_i / (2 P sigma);  theta <- Adam ascent on g - wd theta

Every candidate of a generation runs in one batch of (2P + 1) * E episodes of
:class:`mavtrack.vector_env.TrackingVectorEnv`; the MLP is evaluated for all candidates at
once (batched weights). Why not only TD3: the residual's gains and losses over pursuit are
a few points per 400-step episode, well inside the noise of a learned critic
(docs/results.md, residual TD3); a paired whole-episode score sees them directly.

Training episodes come from the training tasks only (``train``: the five §4.2 modes;
``wide``/``mix``: plus draws of the widened §4.2 law that are no test task's motion,
:func:`mavtrack.learn.residual_td3.wide_pool`), with seeds of the training range. Every
``eval_every`` generations theta is validated against pursuit on fixed training-task
episodes (:class:`~mavtrack.learn.residual_td3.ResidualTrainer`'s validation set) and the
weights with the best worst-task gain are kept. Test tasks never enter training or
selection.

State is checkpointed atomically every generation (``state.npz``); ``resume=True``
continues a stopped run where it stopped.
"""

from __future__ import annotations

import csv
import dataclasses
import fcntl
import itertools
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mavtrack.learn.residual_td3 import validation_gains, validation_tasks, wide_pool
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
from sim.seeds import train_env_seeds
from sim.tasks import TRAIN_TASKS, Task, resolve_task


@dataclass
class ESConfig:
    """One ES run (``tools/train_residual_es.py`` builds it from flags)."""

    tasks: tuple[str, ...] = ("mix",)
    """``train``, ``wide``, ``mix`` (half the episodes each), or task names."""
    generations: int = 100
    pairs: int = 16
    """P: antithetic pairs per generation (2P + 1 candidates with the centre)."""
    episodes: int = 16
    """E: episodes per candidate per generation (the same for every candidate)."""
    sigma: float = 0.02
    """Std of the weight perturbation."""
    lr: float = 0.01
    """Adam step size on theta."""
    weight_decay: float = 0.0
    fitness: str = "zscore"
    """How a candidate's returns on the E episodes are combined (:func:`fitness`)."""
    seed: int = 0
    out: str = "runs/residual-es"
    max_steps: int = 400
    scale: tuple[float, float] = (0.05, 0.5)
    feature_set: str = "rich"
    gate_m: tuple[float, float] | None = None
    hidden: tuple[int, ...] = (64, 64)
    init: str | None = None
    """A residual ``.npz`` to start from; its scale, features, gate and sizes replace
    these. Without it the last layer starts at zero (the first policy is pursuit)."""
    widen_to: str | None = None
    """With ``init`` on ``rich`` features: go on with ``history`` (``rich`` plus two),
    the new inputs' weights zero, so the first policy is the file's exactly."""
    eval_every: int = 5
    val_episodes: int = 3
    pool_size: int = 128

    def __post_init__(self) -> None:
        self.tasks = tuple(self.tasks)
        sc = np.broadcast_to(np.asarray(self.scale, dtype=float), (2,))
        self.scale = (float(sc[0]), float(sc[1]))
        self.hidden = tuple(int(h) for h in self.hidden)
        if self.gate_m is not None:
            self.gate_m = (float(self.gate_m[0]), float(self.gate_m[1]))
        if self.feature_set not in FEATURE_SETS:
            raise ValueError(f"unknown feature set {self.feature_set!r}")
        if self.generations < 0 or self.pairs < 1 or self.episodes < 1 or self.sigma <= 0:
            raise ValueError("generations >= 0, pairs >= 1, episodes >= 1, sigma > 0 needed")


def _shapes(feature_set: str, hidden: tuple[int, ...]) -> list[tuple[int, ...]]:
    sizes = (FEATURE_SETS[feature_set], *hidden, 2)
    out: list[tuple[int, ...]] = []
    for a, b in itertools.pairwise(sizes):
        out += [(a, b), (b,)]
    return out


def unflatten(theta: np.ndarray, shapes: list[tuple[int, ...]]) -> list[np.ndarray]:
    """Weights ``[W1, b1, ...]`` (leading candidate axis kept) from flat ``(..., D)``."""
    out, i = [], 0
    for s in shapes:
        n = int(np.prod(s))
        out.append(theta[..., i : i + n].reshape(*theta.shape[:-1], *s))
        i += n
    return out


def batched_mlp(x: np.ndarray, weights: list[np.ndarray]) -> np.ndarray:
    """:func:`mavtrack.residual.mlp` for C weight sets at once: x ``(C, E, F)``."""
    n = len(weights) // 2
    for k in range(n):
        x = np.einsum("cef,cfh->ceh", x, weights[2 * k]) + weights[2 * k + 1][:, None, :]
        x = np.maximum(x, 0.0) if k < n - 1 else np.tanh(x)
    return x


def centred_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks of ``x`` mapped to [-0.5, 0.5] (ties get distinct ranks)."""
    r = np.empty(len(x))
    r[np.argsort(x)] = np.arange(len(x))
    return r / max(len(x) - 1, 1) - 0.5


def fitness(returns: np.ndarray, kind: str) -> np.ndarray:
    """Fitness ``(C,)`` of candidates from their returns ``(C, E)`` on shared episodes.

    ``mean``: the mean return. ``zscore``: the mean over episodes of each episode's
    returns standardised across the candidates, so every episode weighs the same
    whatever its scale (a wide draw's residual can move its return by hundreds of points,
    a §4.2 mode's by a few).
    """
    if kind == "mean":
        return returns.mean(axis=1)
    if kind != "zscore":
        raise ValueError(f"unknown fitness {kind!r}: mean or zscore")
    z = (returns - returns.mean(axis=0)) / (returns.std(axis=0) + 1e-6)
    return z.mean(axis=1)


def _atomic_savez(path: Path, **arrays: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("wb") as f:
        np.savez(f, **arrays)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class ESTrainer:
    """An ES run in ``config.out`` (module docstring)."""

    def __init__(self, config: ESConfig, resume: bool = False) -> None:
        self.config = c = config
        self.out = Path(c.out)
        state = self.out / "state.npz"
        if resume and not state.exists():
            raise ValueError(f"--resume: {state} does not exist")
        if not resume and (self.out / "metrics.csv").exists():
            raise ValueError(f"{self.out} already holds a run; use --resume or another folder")
        src = load_residual(c.init) if c.init else None
        weights: list[np.ndarray] | None = None
        if src is not None:
            c.scale = (float(src.scale[0]), float(src.scale[1]))
            c.feature_set, c.gate_m = src.feature_set, src.gate_m
            c.hidden = tuple(int(w.shape[1]) for w in src.weights[0:-2:2])
            weights = [np.asarray(w, dtype=np.float64) for w in src.weights]
            if c.widen_to is not None:
                if (src.feature_set, c.widen_to) != ("rich", "history"):
                    raise ValueError(
                        f"widen_to: only rich -> history, not {src.feature_set} -> {c.widen_to}"
                    )
                extra = FEATURE_SETS["history"] - FEATURE_SETS["rich"]
                weights[0] = np.vstack([weights[0], np.zeros((extra, weights[0].shape[1]))])
                c.feature_set = "history"
        self.shapes = _shapes(c.feature_set, c.hidden)
        self.dim = sum(int(np.prod(s)) for s in self.shapes)
        if weights is not None:
            self.theta = np.concatenate([w.ravel() for w in weights])
        else:  # He-uniform hidden layers, zero last layer: pi = 0, the policy is pursuit
            rng = np.random.default_rng(c.seed)
            parts = []
            for k, s in enumerate(self.shapes):
                last = k >= len(self.shapes) - 2
                bound = 0.0 if (last or len(s) == 1) else np.sqrt(1.0 / s[0])
                parts.append(rng.uniform(-bound, bound, s).ravel())
            self.theta = np.concatenate(parts)
        self.m = np.zeros(self.dim)
        self.v = np.zeros(self.dim)
        self.generation = 0
        self.episodes_run = 0
        self.wall_s = 0.0
        self.best_gain = -np.inf
        self.pool, self.pool_rejected = (
            wide_pool(c.pool_size, c.seed + 3)
            if any(t in ("wide", "mix") for t in c.tasks)
            else ([], 0)
        )
        self.val_tasks = validation_tasks(c.tasks, c.seed)
        self._val_base: dict[int, np.ndarray] = {}
        if resume:
            with np.load(state, allow_pickle=False) as z:
                if int(z["dim"]) != self.dim:
                    raise ValueError(
                        f"{state}: {int(z['dim'])} weights, this config has {self.dim}"
                    )
                self.theta, self.m, self.v = z["theta"].copy(), z["m"].copy(), z["v"].copy()
                self.generation = int(z["generation"])
                self.episodes_run = int(z["episodes_run"])
                self.wall_s = float(z["wall_s"])
                self.best_gain = float(z["best_gain"])

    # ---- tasks ------------------------------------------------------------------------------
    def _episode_tasks(self, rng: np.random.Generator) -> list[Task]:
        c = self.config
        named = [t for t in c.tasks if t not in ("train", "wide", "mix")]
        out = []
        for j in range(c.episodes):
            kind = c.tasks[j % len(c.tasks)]
            if kind == "mix":
                kind = "train" if j % 2 == 0 else "wide"
            if kind == "train":
                out.append(resolve_task(TRAIN_TASKS[j // 2 % len(TRAIN_TASKS)]))
            elif kind == "wide":
                out.append(self.pool[int(rng.integers(len(self.pool)))])
            else:
                out.append(resolve_task(named[j % len(named)]))
        return out

    # ---- policy -------------------------------------------------------------------------------
    def policy(self, theta: np.ndarray | None = None) -> ResidualPolicy:
        c = self.config
        w = unflatten(self.theta if theta is None else theta, self.shapes)
        return ResidualPolicy(
            [x.astype(np.float32) for x in w], c.scale, c.feature_set, gate_m=c.gate_m
        )

    def validate(self) -> tuple[float, float]:
        """(worst task's, mean) gain over pursuit on the validation episodes (the same
        episodes as :meth:`ResidualTrainer.validate`)."""
        c = self.config
        gains = validation_gains(
            self.policy(), self.val_tasks, c.val_episodes, c.max_steps, baseline=self._val_base
        )
        return min(gains), float(np.mean(gains))

    # ---- one generation -------------------------------------------------------------------
    def scores(self, thetas: np.ndarray, tasks: list[Task], seeds: list[int]) -> np.ndarray:
        """Returns ``(C, E)`` of each weight vector in ``thetas`` ``(C, D)`` on the same
        episodes (task i with seed i)."""
        c = self.config
        n_c, n_e = len(thetas), len(tasks)
        env = TrackingVectorEnv(tasks=tasks * n_c, max_steps=c.max_steps)
        obs, _ = env.reset(seed=list(seeds) * n_c)
        pursuit, vel = PursuitPolicy(), TargetVelocity()
        pursuit.reset(n_c * n_e)
        vel.reset(n_c * n_e)
        weights = unflatten(thetas, self.shapes)
        scale = np.asarray(c.scale)
        ret = np.zeros(n_c * n_e)
        for _ in range(c.max_steps):
            base = pursuit.act(obs)
            f = features(obs, base, vel.update(obs), c.feature_set, vel.history)
            u = batched_mlp(f.reshape(n_c, n_e, -1).astype(np.float64), weights)
            a = compose(base, u.reshape(n_c * n_e, 2), scale, gate(obs, c.gate_m))
            obs, r, _, _, _ = env.step(a)
            ret += r
        return ret.reshape(n_c, n_e)

    def step(self) -> dict[str, Any]:
        c = self.config
        t0 = time.perf_counter()
        g = self.generation
        rng = np.random.default_rng([c.seed, g])
        tasks = self._episode_tasks(rng)
        seeds = train_env_seeds(c.seed, g, c.episodes)
        eps = rng.standard_normal((c.pairs, self.dim))
        thetas = np.concatenate(
            [self.theta[None], self.theta + c.sigma * eps, self.theta - c.sigma * eps]
        )
        returns = self.scores(thetas, tasks, seeds)
        fit = fitness(returns, c.fitness)
        u = centred_ranks(fit[1:])  # the centre (row 0) is scored for the log only
        grad = (u[: c.pairs] - u[c.pairs :]) @ eps / (2 * c.pairs * c.sigma)
        grad -= c.weight_decay * self.theta
        # Adam, ascent.
        b1, b2 = 0.9, 0.999
        self.m = b1 * self.m + (1 - b1) * grad
        self.v = b2 * self.v + (1 - b2) * grad**2
        t = g + 1
        mhat, vhat = self.m / (1 - b1**t), self.v / (1 - b2**t)
        self.theta = self.theta + c.lr * mhat / (np.sqrt(vhat) + 1e-8)
        self.generation += 1
        self.episodes_run += len(thetas) * c.episodes
        dt = time.perf_counter() - t0
        self.wall_s += dt
        return {
            "generation": self.generation,
            "centre_return": float(returns[0].mean()),
            "best_candidate": float(returns.mean(axis=1).max()),
            "spread": float(returns[1:].mean(axis=1).std()),
            "episodes": self.episodes_run,
            "generation_s": dt,
            "wall_s": self.wall_s,
        }

    def run(self, progress: bool = False) -> dict[str, Any]:
        """Run to ``generations``; writes metrics.csv, ``best.npz``, ``final.npz``,
        ``gen-NNNN.npz`` at every validation and ``state.npz`` (for resume)."""
        c = self.config
        self.out.mkdir(parents=True, exist_ok=True)
        lock = (self.out / "lock").open("w")
        try:  # one run per folder: a second one (say, a --resume too early) is refused
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise ValueError(f"{self.out} is in use by another run") from None
        path = self.out / "metrics.csv"
        cols = ["generation", "centre_return", "best_candidate", "spread", "val_gain"]
        cols += ["val_gain_mean", "episodes", "generation_s", "wall_s"]
        if not path.exists():
            with path.open("w", newline="") as fh:
                csv.DictWriter(fh, cols).writeheader()
            if c.eval_every and c.init:  # the starting policy is a candidate
                self._validate_and_keep({"generation": 0}, path, cols)
        while self.generation < c.generations:
            row = self.step()
            row["val_gain"] = row["val_gain_mean"] = ""
            last = self.generation == c.generations
            if c.eval_every and (self.generation % c.eval_every == 0 or last):
                self._validate_and_keep(row, path, cols)
            else:
                self._write(path, cols, row)
            self._checkpoint()
            if progress:
                print(
                    f"gen {self.generation}/{c.generations} centre {row['centre_return']:.1f} "
                    f"spread {row['spread']:.2f} val_gain {row['val_gain']} "
                    f"{self.wall_s:.0f}s",
                    flush=True,
                )
        self.save(self.out / "final.npz", None)
        return {
            "best_val_gain": self.best_gain,
            "wall_s": self.wall_s,
            "episodes": self.episodes_run,
            "generations": self.generation,
        }

    def _write(self, path: Path, cols: list[str], row: dict[str, Any]) -> None:
        with path.open("a", newline="") as fh:
            csv.DictWriter(fh, cols).writerow(
                {k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()}
            )

    def _validate_and_keep(self, row: dict[str, Any], path: Path, cols: list[str]) -> None:
        gain, mean_gain = self.validate()
        row["val_gain"], row["val_gain_mean"] = gain, mean_gain
        self.save(self.out / f"gen-{self.generation:04d}.npz", gain)
        if gain > self.best_gain:
            self.best_gain = gain
            self.save(self.out / "best.npz", gain)
        self._write(path, cols, row)

    def _checkpoint(self) -> None:
        _atomic_savez(
            self.out / "state.npz",
            theta=self.theta,
            m=self.m,
            v=self.v,
            dim=np.array(self.dim),
            generation=np.array(self.generation),
            episodes_run=np.array(self.episodes_run),
            wall_s=np.array(self.wall_s),
            best_gain=np.array(self.best_gain),
            config=np.array(json.dumps(self._config_dict())),
        )

    def _config_dict(self) -> dict[str, Any]:
        c = self.config
        cfg = dataclasses.asdict(c)
        cfg["tasks"], cfg["hidden"] = list(c.tasks), list(c.hidden)
        return cfg

    def save(self, path: Path, val_gain: float | None) -> Path:
        tmp = path.with_name(path.stem + ".tmp.npz")
        self.policy().save(
            tmp,
            {
                "algo": "residual-es",
                "train_config": self._config_dict(),
                "generations": self.generation,
                "episodes": self.episodes_run,
                "transitions": self.episodes_run * self.config.max_steps,
                "val_worst_task_gain_over_pursuit": val_gain,
                "wide_draws_rejected_as_test_motion": self.pool_rejected,
                "train_wall_s": self.wall_s,
            },
        )
        os.replace(tmp, path)
        return path


__all__ = ["ESConfig", "ESTrainer", "batched_mlp", "centred_ranks", "unflatten"]
