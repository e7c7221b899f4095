"""Throughput that sizes an experiment spec: task-updates/s of the training loop and the update.

    python tools/bench_protocol.py [--sections loop,update] [--json]

``loop``: one short run per way the protocol trains (Meta-TD3 over 5 tasks, multi-task
TD3 over 5, TD3 with 5 stacked seeds), 2 episodes of 400 steps, ``learning_starts`` 50,
the threads ``mavtrack train`` picks; the last episode's ``loop_updates_per_s`` (wall),
and the run's task-updates per CPU-second (process time, robust to other load).

``update``: CPU time of one stacked TD3 update (the paper's nets, batch 256, fp32, one
thread) for 1, 5, 25 and 45 members, as task-updates per CPU-second: what stacking more
trials, arms and tasks into one net would buy.

A spec's wall time is ``ExperimentSpec.task_updates()["total"]`` over the sustained
rate (``docs/results.md``, "The five-trial run"). The load average is printed with each
row: on a shared machine read the CPU-second rates.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import tempfile
import time
from pathlib import Path

import torch

from mavtrack.learn.buffers import ReplayBatch
from mavtrack.learn.config import TD3Config
from mavtrack.learn.td3 import TD3
from mavtrack.learn.train import TrainConfig, Trainer
from sim.tasks import TRAIN_TASKS

LOOP_WAYS = (("meta-td3", tuple(TRAIN_TASKS), 1), ("mt-td3", tuple(TRAIN_TASKS), 1),
             ("td3", ("task1",), 5))  # fmt: skip


def loop_rate(algo: str, tasks: tuple[str, ...], num_seeds: int, episodes: int = 2) -> dict:
    steps, starts = 400, 50
    with tempfile.TemporaryDirectory() as tmp:
        cfg = TrainConfig(
            algo=algo, tasks=tasks, episodes=episodes, max_steps=steps, seed=0,
            out=str(Path(tmp) / "r"), checkpoint_every=1000, num_seeds=num_seeds,
            agent=dict(learning_starts=starts),
        )  # fmt: skip
        tr = Trainer(cfg)
        c0, w0 = time.process_time(), time.perf_counter()
        tr.run()
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        with (Path(tmp) / "r" / "metrics.csv").open(newline="") as f:
            rows = list(csv.DictReader(f))
    members = len(tasks) * num_seeds
    updates = (episodes * steps - starts) * members
    last = next(r for r in rows if int(r["episode"]) == episodes - 1)
    return {
        "section": "loop",
        "algo": algo,
        "members": members,
        "threads": tr.threads,
        "bf16": bool(tr.agent_config.bf16),
        "last_episode_task_updates_per_s": round(float(last["loop_updates_per_s"]), 1),
        "task_updates_per_cpu_s": round(updates / cpu, 1),
        "wall_s": round(wall, 1),
        "cpu_s": round(cpu, 1),
        "loadavg": round(os.getloadavg()[0], 1),
    }


def update_rate(members: int) -> dict:
    torch.set_num_threads(1)
    g = torch.Generator().manual_seed(0)
    e = members
    batch = ReplayBatch(
        torch.rand(e, 256, 6, generator=g) * 2 - 1,
        torch.rand(e, 256, 2, generator=g) * 2 - 1,
        torch.randn(e, 256, generator=g),
        torch.rand(e, 256, 6, generator=g) * 2 - 1,
        torch.zeros(e, 256),
    )
    agent = TD3(TD3Config(bf16=False), agents=e, seed=0)
    for _ in range(3):
        agent.update(batch)
    n = max(4, 120 // e)
    c0 = time.process_time()
    for _ in range(n):
        agent.update(batch)
    cpu = time.process_time() - c0
    return {
        "section": "update",
        "members": e,
        "task_updates_per_cpu_s": round(e * n / cpu, 1),
        "ms_cpu_per_update": round(1000 * cpu / n, 1),
        "loadavg": round(os.getloadavg()[0], 1),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections", default="loop,update")
    ap.add_argument("--json", action="store_true", help="one JSON object per row")
    args = ap.parse_args(argv)
    torch.set_flush_denormal(True)
    rows = []
    sections = args.sections.split(",")
    if "update" in sections:
        rows += [update_rate(e) for e in (1, 5, 25, 45)]
    if "loop" in sections:
        rows += [loop_rate(*w) for w in LOOP_WAYS]
    for r in rows:
        print(json.dumps(r) if args.json else "  ".join(f"{k}={v}" for k, v in r.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
