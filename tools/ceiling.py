"""The hindsight ceiling per task and seed, and where each policy loses its points.

    python tools/ceiling.py                       # 8 tasks x 5 seeds from 10^9
    python tools/ceiling.py --task task1 --episodes 5 --policy policies/x.npz --json

For every task and seed: the return of random actions, of pursuit, of the hindsight
planner (``mavtrack/hindsight.py``; it knows the episode's future, so no policy can
expect more) and, where the target is open-loop, a certified upper bound on any return
(:func:`mavtrack.hindsight.return_bound`). Each policy is reported as the fraction of the
way from random to the ceiling. The second table splits ``3 T - return`` of each policy
into approach time, time outside D after capture, the |Δψ| term and the distance term
(``mavtrack/reward_split.py``).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from rich.console import Console
from rich.table import Table

from mavtrack.evaluate import rollout
from mavtrack.hindsight import PlannerConfig, plan, replay
from mavtrack.metrics import json_safe
from mavtrack.policy import load_policy
from mavtrack.reward_split import SPLIT_KEYS, loss_split
from sim.seeds import EVAL_SEED_START
from sim.tasks import TEST_TASKS, resolve_task

DEFAULT_TASKS = TEST_TASKS
PAPER_META_TD3 = {"task1": 847.24, "task2": 1027.45, "task3": 715.84}
"""Table 2 of the paper (Meta-TD3, 5 trials, its own seeds)."""


def fraction(value: float, random: float, ceiling: float) -> float:
    """(value - random) / (ceiling - random): 0 at random actions, 1 at the ceiling."""
    return (value - random) / (ceiling - random)


def measure(task_name: str, seeds: list[int], policies: list[str], config: PlannerConfig) -> dict:
    """Everything of one task: per-seed returns, fractions and loss splits."""
    task = resolve_task(task_name)
    t0 = time.perf_counter()
    res = plan(task, seeds, config)
    plan_s = time.perf_counter() - t0
    rand = rollout(load_policy("random", seed=0), task, seeds).rewards.sum(axis=0)
    rows: dict[str, dict] = {}
    splits: dict[str, dict] = {}
    for spec in ["pursuit", *policies]:
        ro = rollout(load_policy(spec, task=task), task, seeds)
        rows[spec] = {"returns": ro.rewards.sum(axis=0).tolist()}
        splits[spec] = {k: float(v.mean()) for k, v in loss_split(ro).items()}
    splits["ceiling"] = {
        k: float(v.mean()) for k, v in loss_split(replay(task, seeds, res.actions)).items()
    }
    ceiling = float(res.ceiling.mean())
    r_mean = float(rand.mean())
    for row in rows.values():
        m = float(np.mean(row["returns"]))
        row.update(mean=m, fraction=fraction(m, r_mean, ceiling))
    out = {
        "task": task_name,
        "seeds": seeds,
        "random": rand.tolist(),
        "pursuit": res.pursuit.tolist(),
        "controller": res.controller.tolist(),
        "ceiling": res.ceiling.tolist(),
        "bound": None if res.bound is None else res.bound.tolist(),
        "ceiling_below_pursuit": int(np.sum(res.ceiling < res.pursuit)),
        "policies": rows,
        "loss_split": splits,
        "plan_seconds": plan_s,
    }
    if task_name in PAPER_META_TD3:
        out["paper_meta_td3_fraction"] = fraction(PAPER_META_TD3[task_name], r_mean, ceiling)
    return out


def markdown(results: list[dict], policies: list[str]) -> str:
    """The two tables as Markdown (for docs/results.md)."""
    head = ["task", "random", "pursuit (frac.)", *[f"{p} (frac.)" for p in policies]]
    head += ["ceiling", "bound", "paper Meta-TD3 (frac.)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        cells = [r["task"], f"{np.mean(r['random']):.1f}"]
        for p in ["pursuit", *policies]:
            row = r["policies"][p]
            cells.append(f"{row['mean']:.1f} ({row['fraction']:.3f})")
        cells.append(f"{np.mean(r['ceiling']):.1f}")
        cells.append("–" if r["bound"] is None else f"{np.mean(r['bound']):.1f}")
        paper = r.get("paper_meta_td3_fraction")
        t = r["task"]
        cells.append("–" if paper is None else f"{PAPER_META_TD3[t]:.1f} ({paper:.3f})")
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "| task | policy | "
        + " | ".join(SPLIT_KEYS)
        + " | psi from the target's step | return | capture step |",
    ]
    lines.append("|" + "---|" * (len(SPLIT_KEYS) + 5))
    for r in results:
        for who, s in r["loss_split"].items():
            vals = " | ".join(f"{s[k]:.1f}" for k in (*SPLIT_KEYS, "psi_target"))
            lines.append(
                f"| {r['task']} | {who} | {vals} | {s['return']:.1f} | {s['capture_step']:.1f} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--task", action="append", help=f"repeatable (default: {' '.join(DEFAULT_TASKS)})"
    )
    ap.add_argument("--episodes", type=int, default=5, help="seeds per task (default: 5)")
    ap.add_argument("--seed", type=int, default=EVAL_SEED_START, help="first seed (default: 10^9)")
    ap.add_argument(
        "--policy", action="append", default=[], help="another policy to place (repeatable)"
    )
    ap.add_argument("--gain-samples", type=int, default=PlannerConfig.gain_samples)
    ap.add_argument("--cem-iterations", type=int, default=PlannerConfig.iterations)
    ap.add_argument("--json", action="store_true", help="print JSON instead of tables")
    ap.add_argument("--markdown", action="store_true", help="print Markdown tables")
    args = ap.parse_args(argv)
    if args.episodes < 1 or args.gain_samples < 1 or args.cem_iterations < 0:
        ap.error("--episodes and --gain-samples must be >= 1, --cem-iterations >= 0")
    seeds = [args.seed + i for i in range(args.episodes)]
    config = PlannerConfig(gain_samples=args.gain_samples, iterations=args.cem_iterations)
    con = Console(stderr=args.json)
    results = []
    for name in args.task or DEFAULT_TASKS:
        with con.status(f"planning {name} ({len(seeds)} seeds)"):
            results.append(measure(name, seeds, args.policy, config))
    if args.json:
        print(json.dumps(json_safe(results), indent=1))
        return 0
    if args.markdown:
        print(markdown(results, args.policy))
        return 0
    cols = ["task", "random", "pursuit", "ceiling", "bound", "pursuit frac."]
    cols += [f"{p} (frac.)" for p in args.policy]
    cols += ["paper Meta-TD3 frac.", "plan s"]
    tab = Table(*cols, title=f"mean return over seeds {seeds[0]}..{seeds[-1]}")
    for r in results:
        bound = "closed loop" if r["bound"] is None else f"{np.mean(r['bound']):.1f}"
        cells = [
            r["task"],
            f"{np.mean(r['random']):.1f}",
            f"{np.mean(r['pursuit']):.1f}",
            f"{np.mean(r['ceiling']):.1f}",
            bound,
            f"{r['policies']['pursuit']['fraction']:.3f}",
        ]
        for p in args.policy:
            row = r["policies"][p]
            cells.append(f"{row['mean']:.1f} ({row['fraction']:.3f})")
        paper = r.get("paper_meta_td3_fraction")
        cells += ["-" if paper is None else f"{paper:.3f}", f"{r['plan_seconds']:.0f}"]
        tab.add_row(*cells)
    con.print(tab)
    split = Table(
        "task",
        "policy",
        *SPLIT_KEYS,
        "psi: target's step",
        "return",
        "capture step",
        title="points lost: 3 T - return",
    )
    for r in results:
        for who, s in r["loss_split"].items():
            split.add_row(
                r["task"],
                who,
                *(f"{s[k]:.1f}" for k in (*SPLIT_KEYS, "psi_target")),
                f"{s['return']:.1f}",
                f"{s['capture_step']:.1f}",
            )
    con.print(split)
    below = sum(r["ceiling_below_pursuit"] for r in results)
    con.print(f"seeds where the ceiling is below pursuit: {below}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
