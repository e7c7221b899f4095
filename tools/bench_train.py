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

    python tools/bench_train.py              # about 7 minutes on 2 cores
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


Runner = Callable[[], float]
"""Runs one timed chunk of env steps + updates and returns its task-updates/s."""


# ---- Stable-Baselines3 -------------------------------------------------------------------
def sb3_runner(steps: int, warmup: int) -> Runner:
    import gymnasium as gym
    from stable_baselines3 import TD3 as SB3TD3
    from stable_baselines3.common.noise import NormalActionNoise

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
    model.learn(total_timesteps=warmup + 10)

    def chunk() -> float:
        t = time.perf_counter()
        model.learn(total_timesteps=steps, reset_num_timesteps=False)
        return steps / (time.perf_counter() - t)

    return chunk


# ---- ours, through the real training loop ------------------------------------------------
def trainer_runner(
    algo: str, bf16: bool, steps: int, warmup: int, tmp: str, compile: bool = False
) -> Runner:
    cfg = TrainConfig(
        algo=algo,
        episodes=10**6,
        out=str(Path(tmp) / f"{algo}-{bf16}-{compile}"),
        max_steps=steps,
        threads=torch.get_num_threads(),
        agent={"bf16": bf16, "learning_starts": warmup, "compile": compile},
    )
    trainer = Trainer(cfg)
    while trainer.env_steps < warmup + steps:
        trainer.run_episode()
    return lambda: trainer.run_episode()[0]["updates_per_s"]


# ---- five agents: a Python loop of five networks vs one stacked ensemble ------------------
def five_runner(stacked: bool, bf16: bool, steps: int, warmup: int) -> Runner:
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

    chunk()
    return chunk


RUNS: tuple[tuple[str, str, int], ...] = (
    ("SB3 2.9 TD3, 1 thread", "fp32", 1),
    ("SB3 2.9 TD3, 2 threads", "fp32", 1),
    ("ours TD3 (1 task)", "fp32", 1),
    ("ours TD3 (1 task)", "bf16", 1),
    ("ours TD3 (1 task), compiled", "fp32", 1),
    ("ours TD3 (1 task), compiled", "bf16", 1),
    ("5 TD3 nets, Python loop", "bf16", 1),
    ("5 seeds stacked (TD3)", "bf16", 5),
    ("Meta-TD3, 5 tasks stacked", "fp32", 5),
    ("Meta-TD3, 5 tasks stacked", "bf16", 5),
    ("Meta-TD3, stacked, compiled", "bf16", 5),
)
"""(name, dtype, stacked members E) of each row. Both SB3 rows run in every block (at
their own thread count), so each block has its SB3 baseline measured alongside."""


def with_threads(run: Runner, threads: int) -> Runner:
    def chunk() -> float:
        before = torch.get_num_threads()
        torch.set_num_threads(threads)
        try:
            return run()
        finally:
            torch.set_num_threads(before)

    return chunk


def make_runner(name: str, dtype: str, steps: int, warmup: int, tmp: str) -> Runner:
    bf16 = dtype == "bf16"
    if name.startswith("SB3"):
        return with_threads(sb3_runner(steps, warmup), 1 if "1 thread" in name else 2)
    compiled = name.endswith("compiled")
    if name.startswith("ours TD3"):
        return trainer_runner("td3", bf16, steps, warmup, tmp, compiled)
    if name.startswith("Meta-TD3"):
        return trainer_runner("meta-td3", bf16, steps, warmup, tmp, compiled)
    return five_runner(name.startswith("5 seeds"), bf16, steps, warmup)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--steps", type=int, default=80, help="env steps per chunk")
    ap.add_argument("--chunks", type=int, default=5, help="chunks per row (median)")
    ap.add_argument("--warmup", type=int, default=300, help="env steps before timing")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--quick", action="store_true", help="3 chunks of 60 steps")
    args = ap.parse_args()
    if args.quick:
        args.steps, args.chunks = 60, 3
    s, k, w = args.steps, args.chunks, args.warmup
    flops = update_flops()
    print(
        f"torch {torch.__version__}; FLOP per TD3 update (paper nets, batch {BATCH}): "
        f"{flops / 1e6:.0f} M"
    )
    print("Rows are measured round-robin (one chunk of each row per round) so that load")
    print("from other processes hits all rows alike; each figure is the median chunk.")
    table: list[tuple[str, int, str, float, float, float]] = []
    gemms: dict[int, dict[tuple[str, int], float]] = {}
    for th in sorted({1, 2, *args.threads}):
        torch.set_num_threads(th)
        gemm = gemms[th] = {
            (dt, e): gemm_gflops(e, getattr(torch, {"fp32": "float32", "bf16": "bfloat16"}[dt]))
            for dt in ("fp32", "bf16")
            for e in (1, 5)
        }
        print(
            f"threads={th}: GEMM GFLOP/s, 1 x 256^3 fp32 {gemm['fp32', 1]:.0f}, "
            f"bf16 {gemm['bf16', 1]:.0f}; 5 x 256^3 fp32 {gemm['fp32', 5]:.0f}, "
            f"bf16 {gemm['bf16', 5]:.0f}",
            flush=True,
        )
    for th in args.threads:
        torch.set_num_threads(th)
        torch._dynamo.reset()  # compiled kernels bake in the thread count
        print(f"block: ours at {th} thread(s)", flush=True)
        with tempfile.TemporaryDirectory() as tmp:
            runners = [make_runner(name, dt, s, w, tmp) for name, dt, _ in RUNS]
            rates: list[list[float]] = [[] for _ in RUNS]
            for _ in range(k):
                for i, run in enumerate(runners):
                    rates[i].append(run())
        for (name, dt, e), r in zip(RUNS, rates, strict=True):
            rate = statistics.median(r)
            own = th if not name.startswith("SB3") else (1 if "1 thread" in name else 2)
            f32 = rate * flops / (gemms[own]["fp32", e] * 1e9)
            b16 = rate * flops / (gemms[own]["bf16", e] * 1e9)
            table.append((name, 0 if name.startswith("SB3") else th, dt, rate, f32, b16))
            print(f"  {name:28s} {dt} {rate:6.0f} /s", flush=True)
    print()
    print(f"task-updates/s (env step + update), median of {k} x {s} steps.")
    print("x SB3: against the faster SB3 row of the same block (measured alongside).")
    print(f"| {'run':28s} | thr | dtype | upd/s | x SB3 | of fp32 GEMM | of bf16 GEMM |")
    print(f"|{'-' * 30}|-----|-------|-------|-------|--------------|--------------|")
    per_block = len(RUNS)
    for b in range(len(args.threads)):
        block = table[b * per_block : (b + 1) * per_block]
        sb3 = max(r[3] for r in block if r[0].startswith("SB3"))
        for name, th, dt, rate, f32, b16 in block:
            thr = "" if th == 0 else str(th)
            print(
                f"| {name:28s} | {thr:>3s} | {dt:5s} | {rate:5.0f} | {rate / sb3:5.2f} "
                f"| {f32:12.0%} | {b16:12.0%} |"
            )


if __name__ == "__main__":
    main()
