#!/usr/bin/env python
"""Training speed, side by side in one run: ours vs Stable-Baselines3, batched vs sequential.

Every row times env steps *with* their updates (one update per task per env step, after
a warm-up), on the same env (``mavtrack/Tracking-v0``), nets ([256, 256] actor and twin
critics) and batch (256). A row is the median over ``--chunks`` chunks of ``--steps``
env steps. Rates are task-updates/s: for Meta-TD3 one env step updates all 5 tasks.

Columns: updates/s; ratio to the best SB3 row; and the fraction of the GEMM ceiling,
i.e. measured / (GEMM GFLOP/s / FLOP per update), with the GEMM rate measured here for a
256 x 256 x 256 product (single task), or E of them in one ``baddbmm`` (E stacked),
in fp32 and bf16.

    python tools/bench_train.py              # about 3-4 minutes on 2 cores
    python tools/bench_train.py --quick      # fewer chunks
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

import mavtrack  # noqa: F401  (registers the env)
from mavtrack.learn.buffers import MultiTaskReplayBuffer
from mavtrack.learn.nets import ACT_DIM, OBS_DIM
from mavtrack.learn.td3 import TD3, TD3Config
from mavtrack.learn.train import TrainConfig, Trainer
from mavtrack.vector_env import TrackingVectorEnv
from sim.tasks import TRAIN_TASKS

HIDDEN = 256
BATCH = 256


def update_flops(hidden: int = HIDDEN, batch: int = BATCH, policy_delay: int = 2) -> float:
    """FLOP of one TD3 update of one agent (matmuls only).

    Critic step: target actor and twin target critics forward, twin critics forward and
    backward (dW and dX, ~2x forward). Actor step every ``policy_delay``: actor forward,
    Q1 forward, Q1 backward to the action, actor backward.
    """
    a = OBS_DIM * hidden + hidden * hidden + hidden * ACT_DIM
    c = (OBS_DIM + ACT_DIM) * hidden + hidden * hidden + hidden
    critic_step = a + 2 * c + 2 * c + 4 * c
    actor_step = a + c + c + 2 * a
    return 2.0 * batch * (critic_step + actor_step / policy_delay)


def gemm_gflops(members: int, dtype: torch.dtype, reps: int = 60) -> float:
    """GFLOP/s of the nets' hidden-layer product: ``members`` x (256 x 256 @ 256 x 256)."""
    x = torch.randn(members, BATCH, HIDDEN, dtype=dtype)
    w = torch.randn(members, HIDDEN, HIDDEN, dtype=dtype)
    b = torch.randn(members, 1, HIDDEN, dtype=dtype)
    for _ in range(10):
        torch.baddbmm(b, x, w)
    t = time.perf_counter()
    for _ in range(reps):
        torch.baddbmm(b, x, w)
    return 2.0 * members * BATCH * HIDDEN * HIDDEN * reps / (time.perf_counter() - t) / 1e9


def median_rate(chunk: Callable[[], float], chunks: int) -> float:
    return statistics.median(chunk() for _ in range(chunks))


# ---- Stable-Baselines3 -------------------------------------------------------------------
def bench_sb3(steps: int, chunks: int, warmup: int) -> float:
    import gymnasium as gym
    from stable_baselines3 import TD3 as SB3TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise

    class Timer(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.marks: list[float] = []

        def _on_step(self) -> bool:
            if self.num_timesteps >= warmup and (self.num_timesteps - warmup) % steps == 0:
                self.marks.append(time.perf_counter())
            return True

    env = gym.make("mavtrack/Tracking-v0", task="task1")
    model = SB3TD3(
        "MlpPolicy",
        env,
        learning_rate=3e-4,
        buffer_size=100_000,
        learning_starts=warmup,
        batch_size=BATCH,
        tau=0.005,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        action_noise=NormalActionNoise(np.zeros(2), 0.2 * np.ones(2)),
        policy_delay=2,
        target_policy_noise=0.2,
        target_noise_clip=0.5,
        policy_kwargs={"net_arch": [HIDDEN, HIDDEN]},
        seed=0,
        device="cpu",
    )
    timer = Timer()
    model.learn(total_timesteps=warmup + steps * chunks + 1, callback=timer)
    rates = [steps / (b - a) for a, b in zip(timer.marks, timer.marks[1:], strict=False)]
    return statistics.median(rates)


# ---- ours, through the real training loop ------------------------------------------------
def bench_trainer(algo: str, bf16: bool, steps: int, chunks: int, warmup: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        cfg = TrainConfig(
            algo=algo,
            episodes=10**6,
            out=str(Path(tmp) / "run"),
            max_steps=steps,
            threads=torch.get_num_threads(),
            agent={"bf16": bf16, "learning_starts": warmup},
        )
        trainer = Trainer(cfg)
        while trainer.env_steps < warmup:
            trainer.run_episode()
        return median_rate(lambda: trainer.run_episode()[0]["updates_per_s"], chunks)


# ---- five agents: a Python loop of five networks vs one stacked ensemble ------------------
def bench_five(stacked: bool, bf16: bool, steps: int, chunks: int, warmup: int) -> float:
    tasks = list(TRAIN_TASKS)
    n = len(tasks)
    env = TrackingVectorEnv(tasks=tasks)
    cfg = TD3Config(bf16=bf16)
    if stacked:
        agents = [TD3(cfg, agents=n)]
        buffers = [MultiTaskReplayBuffer(n, cfg.buffer_size, OBS_DIM, ACT_DIM)]
    else:
        agents = [TD3(cfg, seed=j) for j in range(n)]
        buffers = [MultiTaskReplayBuffer(1, cfg.buffer_size, OBS_DIM, ACT_DIM, j) for j in range(n)]
    obs, _ = env.reset(seed=0)
    parts = [slice(None)] if stacked else [slice(j, j + 1) for j in range(n)]

    def step(update: bool) -> None:
        nonlocal obs
        actions = np.concatenate([ag.act(obs[p]) for ag, p in zip(agents, parts, strict=True)])
        next_obs, r, term, trunc, _ = env.step(actions)
        for ag, buf, p in zip(agents, buffers, parts, strict=True):
            buf.add(obs[p], actions[p], r[p], next_obs[p], term[p])
            if update:
                ag.train_step(buf)
        obs = env.reset()[0] if trunc.any() else next_obs

    for _ in range(warmup):
        step(False)

    def chunk() -> float:
        t = time.perf_counter()
        for _ in range(steps):
            step(True)
        return n * steps / (time.perf_counter() - t)

    return median_rate(chunk, chunks)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--steps", type=int, default=100, help="env steps per chunk")
    ap.add_argument("--chunks", type=int, default=5, help="chunks per row (median)")
    ap.add_argument("--warmup", type=int, default=300, help="env steps before timing")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--quick", action="store_true", help="3 chunks of 60 steps")
    args = ap.parse_args()
    if args.quick:
        args.steps, args.chunks = 60, 3
    s, k, w = args.steps, args.chunks, args.warmup
    flops = update_flops()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} default threads")
    print(f"FLOP per TD3 update (paper nets, batch {BATCH}): {flops / 1e6:.0f} M")
    rows: list[tuple[str, int, str, float, int]] = []  # name, threads, dtype, rate, E
    gemms: dict[tuple[int, str, int], float] = {}
    for th in args.threads:
        torch.set_num_threads(th)
        gemm = {
            ("fp32", 1): gemm_gflops(1, torch.float32),
            ("bf16", 1): gemm_gflops(1, torch.bfloat16),
            ("fp32", 5): gemm_gflops(5, torch.float32),
            ("bf16", 5): gemm_gflops(5, torch.bfloat16),
        }
        print(
            f"threads={th}: GEMM GFLOP/s, 1 x 256^3 fp32 {gemm['fp32', 1]:.0f}, "
            f"bf16 {gemm['bf16', 1]:.0f}; 5 x 256^3 fp32 {gemm['fp32', 5]:.0f}, "
            f"bf16 {gemm['bf16', 5]:.0f}",
            flush=True,
        )
        for (dt, e), v in gemm.items():
            gemms[th, dt, e] = v
        measured = [
            ("SB3 2.9 TD3", "fp32", 1, lambda: bench_sb3(s, k, w)),
            ("ours TD3 (1 task)", "fp32", 1, lambda: bench_trainer("td3", False, s, k, w)),
            ("ours TD3 (1 task)", "bf16", 1, lambda: bench_trainer("td3", True, s, k, w)),
            ("5 TD3 nets, Python loop", "fp32", 1, lambda: bench_five(False, False, s, k, w)),
            ("5 TD3 nets, Python loop", "bf16", 1, lambda: bench_five(False, True, s, k, w)),
            ("5 seeds stacked (TD3)", "bf16", 5, lambda: bench_five(True, True, s, k, w)),
            (
                "Meta-TD3, 5 tasks stacked",
                "fp32",
                5,
                lambda: bench_trainer("meta-td3", False, s, k, w),
            ),
            (
                "Meta-TD3, 5 tasks stacked",
                "bf16",
                5,
                lambda: bench_trainer("meta-td3", True, s, k, w),
            ),
        ]
        for name, dtype, e, fn in measured:
            rate = fn()
            rows.append((name, th, dtype, rate, e))
            ceiling = gemm[dtype, e] * 1e9 / flops
            print(f"  {name:28s} {dtype} {rate:7.0f} /s  (ceiling {ceiling:.0f})", flush=True)
    sb3 = max(r[3] for r in rows if r[0].startswith("SB3"))
    print()
    print(f"task-updates/s (env step + update), median of {k} x {s} steps; SB3 = best SB3 row")
    print(f"| {'run':28s} | thr | dtype | upd/s | x SB3 | of fp32 GEMM | of bf16 GEMM |")
    print(f"|{'-' * 30}|-----|-------|-------|-------|--------------|--------------|")
    for name, th, dtype, rate, e in rows:
        f32 = rate * flops / (gemms[th, "fp32", e] * 1e9)
        b16 = rate * flops / (gemms[th, "bf16", e] * 1e9)
        print(
            f"| {name:28s} | {th:3d} | {dtype:5s} | {rate:5.0f} | {rate / sb3:5.2f} "
            f"| {f32:12.0%} | {b16:12.0%} |"
        )


if __name__ == "__main__":
    main()
