"""Benchmark: the same experiment's trials as Ray tasks, stacked, or one after another.

Issue 8 asks which way of running an experiment's trials is fastest on this machine. The
spec here is one test task with both from-scratch baselines (TD3 and DDPG) and the
fine-tuned arm, ``--trials`` trials of ``--episodes`` episodes each, after a short
meta-training. Every way runs the same jobs into a fresh folder, and every way is timed as
a whole (planning, Ray start-up, training, evaluation):

- ``sequential``: one job after another in this process;
- ``sequential, stacked``: the trials of each baseline as one stacked ensemble
  (``--num-seeds``), the rest one after another;
- ``ray``: every job a Ray task on a local cluster (all CPUs), started and stopped by
  the run as ``mavtrack experiment run`` does;
- ``ray, stacked``: both.

Ways are interleaved over ``--repeats`` rounds; the table gives the median wall time and
its ratio to ``sequential``.

    python tools/bench_experiment.py                 # 3 trials x 5 episodes, 1 round
    python tools/bench_experiment.py --repeats 3 --json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from mavtrack.experiment.runner import ray_available, run_experiment
from mavtrack.experiment.spec import ExperimentSpec

WAYS = (
    ("sequential", "sequential", False),
    ("sequential, stacked", "sequential", True),
    ("ray", "ray", False),
    ("ray, stacked", "ray", True),
)


def bench_spec(trials: int, episodes: int, meta_episodes: int) -> ExperimentSpec:
    return ExperimentSpec(
        name="bench",
        trials=trials,
        meta_episodes=meta_episodes,
        finetune_episodes=episodes,
        test_tasks=("task1",),
        heldout_tasks=(),
        eval_episodes=2,
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=5, help="training episodes per baseline")
    ap.add_argument("--meta-episodes", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=1, help="interleaved rounds")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = ap.parse_args(argv)
    ways = [w for w in WAYS if w[1] != "ray" or ray_available()]
    if len(ways) < len(WAYS):
        print("ray is not installed: its rows are left out", file=sys.stderr)
    spec = bench_spec(args.trials, args.episodes, args.meta_episodes)
    times: dict[str, list[float]] = {w[0]: [] for w in ways}
    for r in range(args.repeats):
        for name, backend, stacked in ways:
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                run_experiment(spec, Path(tmp) / "exp", backend=backend, stack_seeds=stacked)
                times[name].append(time.perf_counter() - t0)
            print(f"round {r + 1}: {name}: {times[name][-1]:.1f} s", file=sys.stderr)
    base = statistics.median(times["sequential"])
    rows = [
        {
            "way": name,
            "median_wall_s": round(statistics.median(ts), 2),
            "vs_sequential": round(base / statistics.median(ts), 2),
            "runs": len(ts),
        }
        for name, ts in times.items()
    ]
    if args.json:
        print(json.dumps({"spec": spec.to_dict(), "cpus": os.cpu_count(), "rows": rows}, indent=1))
        return 0
    print(
        f"{args.trials} trials x {args.episodes} episodes of TD3, DDPG and fine-tuned TD3 on "
        f"task1 after {args.meta_episodes} meta-training round(s); {args.repeats} round(s); "
        f"{os.cpu_count()} CPU(s)"
    )
    print("| way | median wall s | speed vs sequential |\n|---|---|---|")
    for row in rows:
        print(f"| {row['way']} | {row['median_wall_s']:.1f} | {row['vs_sequential']:.2f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
