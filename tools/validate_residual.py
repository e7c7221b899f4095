"""Pick a residual policy on training tasks: gains over pursuit on validation episodes.

    python tools/validate_residual.py runs/es-C/gen-05*.npz --episodes 20 [--json]

Each policy and pursuit run the same episodes of the training tasks a residual run
validates on (train-1…5 and five wide draws of the §4.2 law, ``mavtrack.learn.
residual_td3``), with seeds of the validation block (``sim.seeds.SELECTION_SEED`` =
1.5·10^9, + 1000 k + i: task k, episode i; the trainers' own validation uses 1.4·10^9 + …;
before the three seed blocks these were 990,500,000 and 990,000,000, training-range seeds
no run draws). The
table gives each policy's mean gain per task, the worst task's, and marks the policy with
the best worst-task gain. Test tasks are not touched: this is for choosing, they are for
reporting.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from rich.console import Console
from rich.table import Table

from mavtrack.env import EPISODE_STEPS
from mavtrack.learn.residual_td3 import validation_gains, validation_tasks
from mavtrack.policy import load_policy
from sim.seeds import SELECTION_SEED

SELECT_SEED = SELECTION_SEED


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policy", nargs="+", help="residual .npz files (or any policy spec)")
    ap.add_argument("--episodes", type=int, default=20, help="per task (default: 20)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    tasks = validation_tasks(("mix",), seed=0)  # the validation tasks of the residual runs
    names = [t.name for t in tasks]
    base: dict[int, np.ndarray] = {}
    rows = []
    for spec in args.policy:
        gains = validation_gains(
            load_policy(spec), tasks, args.episodes, EPISODE_STEPS, SELECT_SEED, base
        )
        rows.append(
            {
                "policy": spec,
                "gains": dict(zip(names, gains, strict=True)),
                "worst": min(gains),
                "mean": float(np.mean(gains)),
            }
        )
    best = max(rows, key=lambda r: r["worst"])
    if args.json:
        print(
            json.dumps({"episodes": args.episodes, "rows": rows, "best": best["policy"]}, indent=1)
        )
        return 0
    tab = Table(
        "policy",
        *names,
        "worst",
        "mean",
        title=f"gain over pursuit, {args.episodes} episodes per task",
    )
    for r in rows:
        mark = " *" if r is best else ""
        tab.add_row(
            r["policy"] + mark,
            *(f"{g:+.1f}" for g in r["gains"].values()),
            f"{r['worst']:+.1f}",
            f"{r['mean']:+.1f}",
        )
    Console(width=max(160, Console().width)).print(tab)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
