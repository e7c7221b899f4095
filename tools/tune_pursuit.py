"""Tune the pursuit baseline's gains on the meta-training tasks, never on the test tasks.

Random search over :class:`mavtrack.pursuit.PursuitParams` maximising the mean return on
train-1..train-5 (seeds disjoint from evaluation), then a report of the best gains on the
§4.2 test tasks beside the current defaults.

    python tools/tune_pursuit.py --trials 300 --episodes 10
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np
from rich.console import Console
from rich.progress import track
from rich.table import Table

from mavtrack.evaluate import evaluate
from mavtrack.pursuit import PursuitParams, PursuitPolicy
from sim.tasks import PAPER_TEST_TASKS, TRAIN_TASKS

SPACE = {
    "standoff_m": (0.0, 95.0),
    "speed_gain": (0.02, 0.6),
    "lead_s": (0.0, 3.0),
    "velocity_smoothing": (0.05, 1.0),
    "brake_margin": (0.3, 1.0),
    "psi_hold": (0.0, 1.0),
}


def score(params: PursuitParams, tasks: tuple[str, ...], episodes: int, seed: int) -> float:
    rets = [
        evaluate(PursuitPolicy(params), t, episodes, seed).summary["mean_return"] for t in tasks
    ]
    return float(np.mean(rets))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=300)
    ap.add_argument("--episodes", type=int, default=10, help="episodes per task per trial")
    ap.add_argument("--seed", type=int, default=1000, help="tuning seeds start here")
    ap.add_argument("--json", action="store_true", help="print the best gains as JSON")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    best = PursuitParams()
    best_score = score(best, TRAIN_TASKS, args.episodes, args.seed)
    default_score = best_score
    for _ in track(range(args.trials), description="tuning", transient=True):
        cand = PursuitParams(**{k: float(rng.uniform(*r)) for k, r in SPACE.items()})
        s = score(cand, TRAIN_TASKS, args.episodes, args.seed)
        if s > best_score:
            best, best_score = cand, s
    # Local refinement around the best point.
    for _ in track(range(args.trials // 2), description="refining", transient=True):
        cand = PursuitParams(
            **{
                k: float(np.clip(getattr(best, k) + rng.normal(0, 0.05 * (hi - lo)), lo, hi))
                for k, (lo, hi) in SPACE.items()
            }
        )
        s = score(cand, TRAIN_TASKS, args.episodes, args.seed)
        if s > best_score:
            best, best_score = cand, s
    elapsed = time.perf_counter() - t0
    if args.json:
        print(json.dumps(dataclasses.asdict(best)))
        return
    con = Console()
    con.print(
        f"train-1..5 mean return: default {default_score:.1f}, tuned {best_score:.1f} "
        f"({args.trials * 3 // 2} trials, {elapsed:.0f} s)"
    )
    con.print("tuned gains:", dataclasses.asdict(best))
    table = Table("task", "default gains", "tuned gains", title="20 episodes, seeds 0-19")
    for t in PAPER_TEST_TASKS:
        a = evaluate(PursuitPolicy(), t, 20, 0).summary["mean_return"]
        b = evaluate(PursuitPolicy(best), t, 20, 0).summary["mean_return"]
        table.add_row(t, f"{a:.1f}", f"{b:.1f}")
    con.print(table)


if __name__ == "__main__":
    main()
