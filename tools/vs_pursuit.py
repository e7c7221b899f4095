"""Policies against pursuit on paired evaluation seeds, per task.

    python tools/vs_pursuit.py --policy runs/res-A/best.npz --episodes 10 [--json]

Each policy and pursuit run the same episodes (seeds SEED.., default 10^9: a range no
training run draws), so the difference per seed is paired; the table gives the mean
returns, the mean difference and its standard error, and the seeds where the policy is
below pursuit. The reward is the paper's (Eq. 9, §4.1 band).
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from rich.console import Console
from rich.table import Table

from mavtrack.evaluate import rollout
from mavtrack.policy import load_policy
from sim.seeds import EVAL_SEED_START
from sim.tasks import TEST_TASKS, resolve_task


def compare(spec: str, task: str, seeds: list[int]) -> dict:
    t = resolve_task(task)
    mine = rollout(load_policy(spec, task=t), t, seeds).rewards.sum(axis=0)
    base = rollout(load_policy("pursuit", task=t), t, seeds).rewards.sum(axis=0)
    diff = mine - base
    return {
        "task": task,
        "policy": spec,
        "mean": float(mine.mean()),
        "pursuit": float(base.mean()),
        "diff": float(diff.mean()),
        "stderr": float(diff.std(ddof=1) / np.sqrt(len(diff))) if len(diff) > 1 else None,
        "seeds_below": int((diff < 0).sum()),
        "episodes": len(seeds),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", action="append", required=True)
    ap.add_argument("--task", action="append", help="repeatable (default: the 8 test tasks)")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=EVAL_SEED_START)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.seed < EVAL_SEED_START:
        ap.error(f"--seed must be >= {EVAL_SEED_START} (the evaluation range)")
    seeds = [args.seed + i for i in range(args.episodes)]
    rows = [compare(p, t, seeds) for p in args.policy for t in (args.task or TEST_TASKS)]
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    tab = Table("policy", "task", "return", "pursuit", "diff", "± s.e.", "seeds below")
    for r in rows:
        se = "-" if r["stderr"] is None else f"{r['stderr']:.1f}"
        tab.add_row(
            r["policy"],
            r["task"],
            f"{r['mean']:.1f}",
            f"{r['pursuit']:.1f}",
            f"{r['diff']:+.1f}",
            se,
            f"{r['seeds_below']}/{r['episodes']}",
        )
    Console().print(tab)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
