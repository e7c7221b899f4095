"""Policies against pursuit on paired evaluation seeds, per task.

    python tools/vs_pursuit.py --policy runs/res-A/best.npz --episodes 10 [--json]

Each policy and pursuit run the same episodes (seeds SEED.., default 10^9: the validation
block, which no training run draws; the sealed test block is refused, it is
tools/report_test.py's), so the difference per seed is paired; the table gives n, the mean
returns ± sample std, the mean difference, its standard error and 95 % t confidence
interval, and the seeds where the policy is below pursuit. The reward is the paper's
(Eq. 9, §4.1 band).
"""

from __future__ import annotations

import argparse
import json

from rich.console import Console
from rich.table import Table

from mavtrack.evaluate import rollout
from mavtrack.policy import load_policy
from mavtrack.stats import paired
from sim.seeds import EVAL_SEED_START, SeedRangeError, check_validation_seeds
from sim.tasks import TEST_TASKS, resolve_task


def compare(spec: str, task: str, seeds: list[int]) -> dict:
    t = resolve_task(task)
    mine = rollout(load_policy(spec, task=t), t, seeds).rewards.sum(axis=0)
    base = rollout(load_policy("pursuit", task=t), t, seeds).rewards.sum(axis=0)
    p = paired(mine, base)
    return {
        "task": task,
        "policy": spec,
        "mean": float(mine.mean()),
        "std": float(mine.std(ddof=1)) if len(mine) > 1 else None,
        "pursuit": float(base.mean()),
        "diff": p["mean"],
        "stderr": p["se"],
        "ci95": p["ci"],
        "seeds_below": p["below"],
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
    try:
        check_validation_seeds(args.seed, args.episodes, "--seed")
    except SeedRangeError as exc:
        ap.error(str(exc).replace("Pass --test-block to report", "Report"))
    seeds = [args.seed + i for i in range(args.episodes)]
    rows = [compare(p, t, seeds) for p in args.policy for t in (args.task or TEST_TASKS)]
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    tab = Table(
        "policy", "task", "n", "return ± std", "pursuit", "diff", "± s.e.", "95 % CI",
        "seeds below",
    )  # fmt: skip
    for r in rows:
        se = "-" if r["stderr"] is None else f"{r['stderr']:.1f}"
        ci = "-" if r["ci95"] is None else f"[{r['ci95'][0]:+.1f}, {r['ci95'][1]:+.1f}]"
        sd = "" if r["std"] is None else f" ± {r['std']:.1f}"
        tab.add_row(
            r["policy"],
            r["task"],
            str(r["episodes"]),
            f"{r['mean']:.1f}{sd}",
            f"{r['pursuit']:.1f}",
            f"{r['diff']:+.1f}",
            se,
            ci,
            f"{r['seeds_below']}/{r['episodes']}",
        )
    Console(width=max(140, Console().width)).print(tab)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
