"""Env throughput: the native vector env against gymnasium's SyncVectorEnv and one env.

Prints env-steps/s (median of --repeats runs, random actions pre-drawn) and the ratio of
the native vector env to SyncVectorEnv with the same number of sub-envs, all measured in
this run on this machine.

    python tools/bench_env.py [--steps 2000] [--repeats 5] [--sizes 1 16 64 256]
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np
from rich.console import Console
from rich.table import Table

import mavtrack
from mavtrack.vector_env import TrackingVectorEnv


def steps_per_s(env, num_envs: int, steps: int) -> float:
    shape = (steps, max(num_envs, 1), 2)
    acts = np.random.default_rng(0).uniform(-1, 1, shape).astype(np.float32)
    if num_envs == 0:  # a bare single env
        env.reset(seed=0)
        acts = acts[:, 0]
        t0 = time.perf_counter()
        for a in acts:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        return steps / (time.perf_counter() - t0)
    env.reset(seed=0)
    t0 = time.perf_counter()
    for a in acts:
        env.step(a)
    return steps * num_envs / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000, help="vector steps per run")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 16, 64, 256])
    args = ap.parse_args()

    table = Table(title=f"env-steps/s, median of {args.repeats} (task1, random actions)")
    for col in ("num_envs", "single env", "SyncVectorEnv", "native vector", "native / sync"):
        table.add_column(col, justify="right")
    single = gym.make(mavtrack.ENV_ID)
    single_sps = statistics.median(steps_per_s(single, 0, args.steps) for _ in range(args.repeats))
    for n in args.sizes:
        sync = gym.vector.SyncVectorEnv([lambda: gym.make(mavtrack.ENV_ID)] * n)
        native = TrackingVectorEnv(num_envs=n, task="task1")
        steps = max(50, args.steps // n)
        s = statistics.median(steps_per_s(sync, n, steps) for _ in range(args.repeats))
        v = statistics.median(steps_per_s(native, n, steps) for _ in range(args.repeats))
        table.add_row(str(n), f"{single_sps:,.0f}", f"{s:,.0f}", f"{v:,.0f}", f"{v / s:.1f}x")
    Console().print(table)


if __name__ == "__main__":
    main()
