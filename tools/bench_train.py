#!/usr/bin/env python
"""Training speed: ``mavtrack train`` end to end against Stable-Baselines3, and the update.

Sections (``--sections``; default ``e2e,update``):

``e2e``
    Whole processes, interleaved (one of each row per round, ``--repeats`` rounds): wall
    time from start to exit and the process's CPU time (user + system); medians, and the
    ratio to the faster SB3 row of the block.

    - ``mavtrack train --algo td3 --task task1 --episodes 20 --seed 0`` at its defaults
      and with ``--threads 2`` against ``TD3("MlpPolicy",
      gym.make("mavtrack/Tracking-v0", task="task1"), <the paper's
      hyper-parameters>).learn(8000)`` (SB3 2.9; ``--sb3-threads`` picks its
      torch threads, default torch's own choice): 8000 env steps and 7000 updates each
      (``learning_starts`` 1000 for both).
    - ``mavtrack train --algo meta-td3 --episodes K --seed 0`` (5 tasks x K x 400 env
      steps, 5 x (K x 400 - 1000) task-updates), at its defaults and with ``--threads 2``,
      against one SB3 TD3 on task1 doing the same number of env steps
      (``learn(5 x K x 400)``) and of updates (``learning_starts`` 5000) in one process:
      SB3 pays one process start where training five SB3 agents one after another would
      pay five.

    ``--blocks``/``--rows`` pick rows and ``--e2e-log FILE`` appends each run to a JSON
    lines file, so rounds can run as separate (short) invocations; ``--report FILE``
    prints the medians of a log. Each run also records the hypervisor's steal share.

``update``
    Milliseconds per update of the paper's nets (batch 256) on a fixed batch, one agent
    and five stacked, fp32 and bf16 (ours: autograd with the critic weights detached in
    the actor step, ``torch.optim.Adam(fused=True)``), and SB3's own ``train()`` step;
    CPU time at one thread, wall time at more (``--update-threads``). Medians of
    interleaved chunks.

``bf16``
    TD3 on train-1 in fp32 and bf16 over ``--seeds``: evaluation returns after training.

``loop``
    The older in-process table: task-updates/s of the training loop in chunks of env
    steps, ours against SB3 at 1 and 2 threads, batched against sequential.

    python tools/bench_train.py             # e2e + update
    python tools/bench_train.py --quick     # shorter e2e runs and update chunks
    python tools/bench_train.py --sections bf16
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

import mavtrack  # noqa: F401  (registers the env)
from mavtrack.learn.buffers import MultiTaskReplayBuffer, ReplayBatch
from mavtrack.learn.config import TD3Config, TrainConfig
from mavtrack.learn.machine import describe, has_amx_bf16
from mavtrack.learn.nets import ACT_DIM, OBS_DIM
from mavtrack.learn.td3 import TD3
from mavtrack.learn.train import Trainer
from mavtrack.vector_env import TrackingVectorEnv
from sim.tasks import TRAIN_TASKS

HIDDEN = 256
BATCH = 256
WARMUP = 1000
"""``learning_starts`` per task, ours' default (TD3Config) and given to SB3."""


# ---- e2e: whole processes ------------------------------------------------------------------
SB3_SCRIPT = """
import sys
import gymnasium as gym
import numpy as np
import mavtrack  # registers mavtrack/Tracking-v0
from stable_baselines3 import TD3
from stable_baselines3.common.noise import NormalActionNoise
import torch
steps, starts, threads = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
if threads != "default":
    torch.set_num_threads(int(threads))
model = TD3(
    "MlpPolicy",
    gym.make("mavtrack/Tracking-v0", task="task1"),
    learning_rate=3e-4,
    buffer_size=100_000,
    learning_starts=starts,
    batch_size=256,
    tau=0.005,
    gamma=0.99,
    train_freq=1,
    gradient_steps=1,
    action_noise=NormalActionNoise(np.zeros(2), 0.2 * np.ones(2)),
    policy_delay=2,
    target_policy_noise=0.2,
    target_noise_clip=0.5,
    policy_kwargs={"net_arch": [256, 256]},
    seed=0,
    device="cpu",
)
model.learn(total_timesteps=steps)
"""
"""SB3 2.9 TD3 with the paper's hyper-parameters (§4.1), the rest SB3's defaults."""


OUT = "{out}"


def e2e_rows(
    td3_episodes: int, meta_episodes: int, sb3_threads: list[str]
) -> dict[str, list[tuple[str, list[str]]]]:
    """The blocks ``td3`` and ``meta`` of (name, argv) whole-process rows, SB3 rows first;
    ``{out}`` is replaced by a fresh folder."""
    py = sys.executable
    ours = [py, "-m", "mavtrack", "train"]
    td3 = ["--algo", "td3", "--task", "task1", "--episodes", str(td3_episodes), "--seed", "0"]
    meta = ["--algo", "meta-td3", "--episodes", str(meta_episodes), "--seed", "0"]
    td3_steps, meta_steps = 400 * td3_episodes, 5 * 400 * meta_episodes
    sb3 = [py, "-c", SB3_SCRIPT]

    def sb3_rows(steps: int, starts: int) -> list[tuple[str, list[str]]]:
        return [
            (
                f"SB3 TD3 learn({steps}), learning_starts {starts}, {th} thread(s)",
                [*sb3, str(steps), str(starts), th],
            )
            for th in sb3_threads
        ]

    meta_name = f"mavtrack train --algo meta-td3 --episodes {meta_episodes}"
    return {
        "td3": [
            *sb3_rows(td3_steps, WARMUP),
            (
                f"mavtrack train --algo td3 --episodes {td3_episodes}",
                [*ours, *td3, "--out", "{out}"],
            ),
            (
                f"mavtrack train --algo td3 --episodes {td3_episodes} --threads 2",
                [*ours, *td3, "--threads", "2", "--out", "{out}"],
            ),
        ],
        "meta": [
            *sb3_rows(meta_steps, 5 * WARMUP),
            (meta_name, [*ours, *meta, "--out", OUT]),
            (f"{meta_name} --threads 2", [*ours, *meta, "--threads", "2", "--out", OUT]),
        ],
    }


def cpu_times() -> tuple[float, float]:
    """(steal, total) jiffies of all CPUs since boot (/proc/stat; zeros elsewhere)."""
    try:
        with open("/proc/stat") as f:
            fields = [float(v) for v in f.readline().split()[1:]]
    except OSError:
        return 0.0, 0.0
    return (fields[7] if len(fields) > 7 else 0.0), sum(fields[:8])


def run_e2e(
    td3_episodes: int,
    meta_episodes: int,
    repeats: int,
    sb3_threads: list[str],
    blocks: list[str],
    log_path: str | None,
    only: list[int] | None = None,
) -> None:
    """Run ``repeats`` interleaved rounds of the rows of ``blocks``; append each run to
    ``log_path`` (JSON lines) if given, then print the table of everything in the log."""
    all_rows = e2e_rows(td3_episodes, meta_episodes, sb3_threads)
    rows = [
        (blk, name, argv)
        for blk in blocks
        for i, (name, argv) in enumerate(all_rows[blk])
        if only is None or i in only
    ]
    runs: list[dict[str, object]] = []
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parent), *sys.path])}
    print(f"e2e: {len(rows)} whole processes per round, {repeats} rounds", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(repeats):
            for i, (blk, name, argv) in enumerate(rows):
                out = str(Path(tmp) / f"r{k}-{i}")
                cmd = [a.replace("{out}", out) for a in argv]
                steal0, total0 = cpu_times()
                t = time.perf_counter()
                with tempfile.TemporaryFile("w+") as log:
                    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
                    _, status, usage = os.wait4(proc.pid, 0)
                    dt = time.perf_counter() - t
                    proc.returncode = os.waitstatus_to_exitcode(status)
                    log.seek(0)
                    text = log.read()
                steal1, total1 = cpu_times()
                if proc.returncode != 0:
                    raise SystemExit(f"{name} failed:\n{text[-2000:]}")
                choice = ""
                for line in text.splitlines():
                    if line.startswith("mavtrack train:"):
                        choice = line.split("; ", 1)[1]
                rates = loop_rates(Path(out) / "metrics.csv")
                run = {
                    "loop_updates_per_s": rates,
                    "block": blk,
                    "name": name,
                    "wall_s": dt,
                    "cpu_s": usage.ru_utime + usage.ru_stime,
                    "steal": (steal1 - steal0) / max(total1 - total0, 1.0),
                    "load1": os.getloadavg()[0],
                    "choice": choice,
                    "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                }
                runs.append(run)
                if log_path:
                    with open(log_path, "a") as f:
                        f.write(json.dumps(run) + "\n")
                print(
                    f"  round {k + 1}: {name:55s} {dt:6.1f} s, CPU {run['cpu_s']:6.1f} s, "
                    f"steal {run['steal']:.0%} {choice} {rates}",
                    flush=True,
                )
    e2e_report(read_log(log_path) if log_path else runs)


def loop_rates(metrics: Path) -> list[float]:
    """Per-episode ``loop_updates_per_s`` of a ``mavtrack train`` run (first member)."""
    if not metrics.exists():
        return []
    with metrics.open() as f:
        rows = [r for r in csv.DictReader(f) if r["member"] == "0"]
    return [round(float(r["loop_updates_per_s"]), 1) for r in rows]


def read_log(path: str) -> list[dict[str, object]]:
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def e2e_report(runs: list[dict[str, object]]) -> None:
    """The e2e table: per row the median wall and CPU time and their ratio to the
    fastest SB3 row of the same block."""
    print()
    print("x SB3: the fastest SB3 row of the block (median) over this row's median.")
    print("CPU: user + system seconds of the process; steal: the hypervisor's share of")
    print("the machine's CPU time during the run (time the VM wanted but did not get).")
    print("| run (whole process) | n | wall s, median | x SB3 | CPU s, median | x SB3 | steal |")
    print("|---|---|---|---|---|---|---|")
    for blk in dict.fromkeys(str(r["block"]) for r in runs):
        mine = [r for r in runs if r["block"] == blk]
        names = list(dict.fromkeys(str(r["name"]) for r in mine))
        wall = {n: [float(r["wall_s"]) for r in mine if r["name"] == n] for n in names}  # type: ignore[arg-type]
        cpu = {n: [float(r["cpu_s"]) for r in mine if r["name"] == n] for n in names}  # type: ignore[arg-type]
        steal = {n: [float(r["steal"]) for r in mine if r["name"] == n] for n in names}  # type: ignore[arg-type]
        sb3 = [n for n in names if n.startswith("SB3")]
        sb3_wall = min(statistics.median(wall[n]) for n in sb3) if sb3 else float("nan")
        sb3_cpu = min(statistics.median(cpu[n]) for n in sb3) if sb3 else float("nan")
        for n in names:
            w, c = statistics.median(wall[n]), statistics.median(cpu[n])
            print(
                f"| {n} | {len(wall[n])} | {w:.1f} | {sb3_wall / w:.2f} | {c:.1f} "
                f"| {sb3_cpu / c:.2f} | {statistics.median(steal[n]):.0%} |"
            )
    for n, choice in {str(r["name"]): r["choice"] for r in runs if r["choice"]}.items():
        print(f"{n}: {choice}")


# ---- update: ms per update, hand-written vs library ------------------------------------------
def fixed_batch(agents: int) -> ReplayBatch:
    g = torch.Generator().manual_seed(0)
    return ReplayBatch(
        torch.rand(agents, BATCH, OBS_DIM, generator=g) * 2 - 1,
        torch.rand(agents, BATCH, ACT_DIM, generator=g) * 2 - 1,
        torch.randn(agents, BATCH, generator=g),
        torch.rand(agents, BATCH, OBS_DIM, generator=g) * 2 - 1,
        torch.zeros(agents, BATCH),
    )


def ours_update(cfg: TD3Config, agents: int) -> Callable[[ReplayBatch], None]:
    """One :meth:`TD3.update` of ``agents`` stacked agents."""
    return TD3(cfg, agents=agents).update


def sb3_update() -> Callable[[ReplayBatch], None]:
    """One SB3 TD3 ``train()`` step (gradient_steps=1, batch 256) after a 1000-step fill."""
    import gymnasium as gym
    from stable_baselines3 import TD3 as SB3TD3

    model = SB3TD3(
        "MlpPolicy",
        gym.make("mavtrack/Tracking-v0", task="task1"),
        learning_starts=WARMUP,
        batch_size=BATCH,
        policy_delay=2,
        policy_kwargs={"net_arch": [HIDDEN, HIDDEN]},
        seed=0,
        device="cpu",
    )
    model.learn(total_timesteps=WARMUP)
    return lambda _batch: model.train(gradient_steps=1, batch_size=BATCH)


def run_updates(chunks: int, reps: int, threads: int = 1) -> None:
    torch.set_num_threads(threads)
    clock = time.process_time if threads == 1 else time.perf_counter
    what = "CPU ms (process time)" if threads == 1 else "wall ms"
    print(
        f"update: {what} per update at {threads} thread(s), median of {chunks} "
        f"interleaved chunks of {reps}"
    )
    print("| agents | dtype | ours: autograd + Adam(fused=True) | SB3 2.9 train() |")
    print("|---|---|---|---|")
    for agents in (1, 5):
        batch = fixed_batch(agents)
        for bf16 in (False, True) if BF16_ROWS else (False,):
            cfg = TD3Config(bf16=bf16)
            fns = [ours_update(cfg, agents)]
            if agents == 1 and not bf16:
                fns.append(sb3_update())
            ms: list[list[float]] = [[] for _ in fns]
            for fn in fns:
                for _ in range(10):
                    fn(batch)
            for _ in range(chunks):
                for i, fn in enumerate(fns):
                    t = clock()
                    for _ in range(reps):
                        fn(batch)
                    ms[i].append((clock() - t) / reps * 1e3)
            med = [statistics.median(m) for m in ms]
            cells = " | ".join(f"{m:.2f} ({m / med[0]:.2f})" for m in med)
            cells += "" if len(med) > 1 else " | -"
            print(f"| {agents} | {'bf16' if bf16 else 'fp32'} | {cells} |", flush=True)


# ---- bf16: does it hurt learning? --------------------------------------------------------------
def run_bf16_learning(seeds: list[int], episodes: int) -> None:
    """TD3 on train-1 (100-step episodes, learning_starts 200) in fp32 and in bf16 per
    seed, then a deterministic evaluation (10 episodes, seeds 500-509)."""
    from mavtrack.evaluate import evaluate
    from mavtrack.learn.export import policy_from_file

    torch.set_num_threads(1)
    print(f"bf16 learning check: TD3 on train-1, {episodes} episodes of 100 steps, 1 thread")
    print("| seed | fp32 eval return | bf16 eval return | fp32 s | bf16 s |")
    print("|---|---|---|---|---|")
    means: dict[bool, list[float]] = {False: [], True: []}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            cells = []
            secs = []
            for bf16 in (False, True):
                out = Path(tmp) / f"s{seed}-{bf16}"
                cfg = TrainConfig(
                    tasks=("train-1",),
                    episodes=episodes,
                    max_steps=100,
                    seed=seed,
                    out=str(out),
                    threads=1,
                    checkpoint_every=10**6,
                    agent={"bf16": bf16, "learning_starts": 200},
                )
                t = time.perf_counter()
                Trainer(cfg).run()
                secs.append(time.perf_counter() - t)
                pol = policy_from_file(out / "policy.pt")
                ret = evaluate(pol, "train-1", episodes=10, seed=500, steps=100)
                means[bf16].append(ret.summary["mean_return"])
                cells.append(f"{ret.summary['mean_return']:.1f}")
            print(
                f"| {seed} | {cells[0]} | {cells[1]} | {secs[0]:.0f} | {secs[1]:.0f} |", flush=True
            )
    m32, m16 = statistics.mean(means[False]), statistics.mean(means[True])
    print(f"| mean | {m32:.1f} | {m16:.1f} | | |")


# ---- loop: the older in-process table ---------------------------------------------------------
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
    return lambda: trainer.run_episode()[0]["loop_updates_per_s"]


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

BF16_ROWS = True
"""Whether the bf16 rows run: only where AMX-BF16 is found, or with ``--force-bf16``."""


def loop_runs() -> tuple[tuple[str, str, int], ...]:
    """The rows of the loop table this run measures (bf16 ones only where they belong)."""
    return tuple(r for r in RUNS if BF16_ROWS or r[1] != "bf16")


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


def run_loop(args: argparse.Namespace) -> None:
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
            runs = loop_runs()
            runners = [make_runner(name, dt, s, w, tmp) for name, dt, _ in runs]
            rates: list[list[float]] = [[] for _ in runs]
            for _ in range(k):
                for i, run in enumerate(runners):
                    rates[i].append(run())
        for (name, dt, e), r in zip(runs, rates, strict=True):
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
    per_block = len(loop_runs())
    for b in range(len(args.threads)):
        block = table[b * per_block : (b + 1) * per_block]
        sb3 = max(r[3] for r in block if r[0].startswith("SB3"))
        for name, th, dt, rate, f32, b16 in block:
            thr = "" if th == 0 else str(th)
            print(
                f"| {name:28s} | {thr:>3s} | {dt:5s} | {rate:5.0f} | {rate / sb3:5.2f} "
                f"| {f32:12.0%} | {b16:12.0%} |"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument(
        "--sections", default="e2e,update", help="comma-separated: e2e,update,bf16,loop"
    )
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    ap.add_argument(
        "--force-bf16", action="store_true", help="run the bf16 rows on a CPU without AMX-BF16"
    )
    ap.add_argument("--repeats", type=int, default=3, help="e2e rounds (median)")
    ap.add_argument("--blocks", default="td3,meta", help="e2e: blocks to run (td3,meta)")
    ap.add_argument(
        "--rows", help="e2e: run only these rows of each block (0-based, comma-separated)"
    )
    ap.add_argument(
        "--e2e-log", help="e2e: append each run to this JSON-lines file; the table covers it all"
    )
    ap.add_argument(
        "--report", nargs="+", metavar="LOG", help="print the e2e table of these logs, run nothing"
    )
    ap.add_argument("--td3-episodes", type=int, default=20, help="e2e: episodes of td3")
    ap.add_argument("--meta-episodes", type=int, default=4, help="e2e: episodes of meta-td3")
    ap.add_argument(
        "--sb3-threads",
        nargs="+",
        default=["default"],
        help="e2e: SB3 rows at these torch thread counts ('default': torch's choice)",
    )
    ap.add_argument(
        "--update-threads",
        type=int,
        nargs="+",
        default=[1],
        help="update: torch threads (1: CPU time; more: wall time)",
    )
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="bf16: seeds")
    ap.add_argument("--bf16-episodes", type=int, default=40, help="bf16: training episodes")
    ap.add_argument("--steps", type=int, default=80, help="loop: env steps per chunk")
    ap.add_argument("--chunks", type=int, default=5, help="update/loop: chunks (median)")
    ap.add_argument("--warmup", type=int, default=300, help="loop: env steps before timing")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="loop: threads")
    args = ap.parse_args()
    reps = 30
    if args.quick:
        args.td3_episodes, args.meta_episodes = 6, 3
        args.steps, args.chunks, reps = 60, 3, 15
    sections = args.sections.split(",")
    print(f"torch {torch.__version__}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}")
    machine = describe()
    print(f"CPU: {machine['cpu']}; flags: {', '.join(machine['flags'])}; numerics: "
          f"{machine['numerics']}")
    global BF16_ROWS
    BF16_ROWS = has_amx_bf16() or args.force_bf16
    if not BF16_ROWS:
        print("bf16 rows skipped: no AMX-BF16 here, where torch runs bf16 emulated or widened "
              "(many times slower than fp32); --force-bf16 measures them anyway")
    if args.report:
        e2e_report([r for path in args.report for r in read_log(path)])
        return
    if "e2e" in sections:
        run_e2e(
            args.td3_episodes,
            args.meta_episodes,
            args.repeats,
            args.sb3_threads,
            args.blocks.split(","),
            args.e2e_log,
            only=[int(i) for i in args.rows.split(",")] if args.rows else None,
        )
    if "update" in sections:
        for th in args.update_threads:
            run_updates(args.chunks, reps, th)
    if "bf16" in sections and BF16_ROWS:
        run_bf16_learning(args.seeds, args.bf16_episodes)
    if "loop" in sections:
        run_loop(args)


if __name__ == "__main__":
    main()
