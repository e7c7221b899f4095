"""Our policies beside the paper's Tables 2-4 on Tasks 1-3, measured in this run.

    python tools/paper_tables.py [--policy pursuit] [--policy runs/x/policy.pt] [--episodes 20]

Each policy is evaluated on task1..task3 with seeds SEED..SEED+episodes-1, SEED = 10^9 by
default: validation seeds, which training never draws (sim/seeds.py); a seed below 10^9
is refused unless --allow-training-seeds, and the sealed test block always (its report is
tools/report_test.py). Table 2 is the mean episode return of the final
policy (the evaluation reading; the converged training return is tools/convergence.py's);
Table 3 the mean (over episodes) of the minimum distance; Table 4 the mean fluctuation
range over the steady-state window (second half of the episode), with the old reading
(after first capture) beside it, see docs/metrics.md. The paper's columns are copied from
its §5; its averages are over 5 training trials.
"""

from __future__ import annotations

import argparse
import json
import sys

from rich.console import Console
from rich.table import Table

from mavtrack.evaluate import evaluate
from mavtrack.metrics import json_safe
from mavtrack.policy import load_policy
from sim.seeds import EVAL_SEED_START, SeedRangeError, check_eval_seeds, check_validation_seeds
from sim.tasks import PAPER_TEST_TASKS

PAPER = {
    "Table 2: average reward": {
        "key": "mean_return",
        "Meta-TD3": (847.24, 1027.45, 715.84),
        "TD3": (717.66, 946.38, 154.12),
        "DDPG": (95.04, -20.42, 275.26),
    },
    "Table 3: average minimum tracking distance, m": {
        "key": "min_distance",
        "Meta-TD3": (0.79, 0.58, 2.02),
        "TD3": (1.46, 4.11, 2.99),
        "DDPG": (22.60, 45.77, 6.90),
    },
    "Table 4: fluctuation range of tracking distance, m (steady state: steps 201-400)": {
        "key": "steady_fluctuation",
        "Meta-TD3": (40.91, 85.63, 88.77),
        "TD3": (334.75, 150.80, 321.42),
        "DDPG": (660.72, 274.12, 160.01),
    },
    "Table 4, old reading: fluctuation after the first capture, m": {
        "key": "fluctuation",
        "Meta-TD3": (40.91, 85.63, 88.77),
        "TD3": (334.75, 150.80, 321.42),
        "DDPG": (660.72, 274.12, 160.01),
    },
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", action="append", help="policy name or file (default: pursuit)")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=EVAL_SEED_START, help="first seed (default 10^9)")
    ap.add_argument(
        "--allow-training-seeds",
        action="store_true",
        help="allow seeds below 10^9 (training seeds; the numbers may replay training)",
    )
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    try:
        check_validation_seeds(args.seed, args.episodes, "--seed")
    except SeedRangeError as exc:
        ap.error(str(exc).replace("Pass --test-block to report", "Report"))
    try:
        check_eval_seeds(args.seed, args.episodes, "--seed")
    except SeedRangeError as exc:
        if not args.allow_training_seeds:
            ap.error(str(exc))
        print(f"warning: {exc}", file=sys.stderr)
    specs = args.policy or ["pursuit"]
    ours: dict[str, dict[str, dict]] = {}
    for spec in specs:
        pol = load_policy(spec, seed=args.seed)
        ours[spec] = {
            t: evaluate(pol, t, args.episodes, args.seed).summary for t in PAPER_TEST_TASKS
        }
    if args.json:
        print(json.dumps(json_safe({"episodes": args.episodes, "seed": args.seed, "ours": ours})))
        return
    con = Console()
    for title, cols in PAPER.items():
        table = Table(title=f"{title} (ours: {args.episodes} episodes, seeds {args.seed}+)")
        table.add_column("task")
        for name in ("Meta-TD3", "TD3", "DDPG"):
            table.add_column(f"paper {name}", justify="right")
        for spec in specs:
            table.add_column(f"ours: {spec}", justify="right")
        for i, task in enumerate(PAPER_TEST_TASKS):
            row = [task] + [f"{cols[n][i]:.2f}" for n in ("Meta-TD3", "TD3", "DDPG")]
            for spec in specs:
                v = ours[spec][task][cols["key"]]
                row.append("-" if v is None else f"{v:.2f}")
            table.add_row(*row)
        con.print(table)


if __name__ == "__main__":
    main()
