"""Table 5 (episodes to converge) and Table 2's training reading, from runs' metrics.csv.

    python tools/convergence.py runs/ft-td3 [runs/ft-td3-2 ...] [--reference auto|VALUE]

For every (run, task, member) curve of training returns (``mavtrack train`` writes one row
per episode, task and member to ``metrics.csv``) it reports, with the definitions of
docs/metrics.md and ``mavtrack.metrics``:

- ``converged``: the mean training return over the last 10 % of episodes (Table 2, the
  training reading; compare with the paper's Table 2 and the ends of its Figs. 8/10/12);
- ``to reference``: episodes until the 20-episode moving average first reaches 95 % of
  the reference return (Table 5, our definition). The reference is the classical
  baseline's mean return on the task: ``auto`` (default) evaluates the frozen pursuit
  controller on the task's evaluation seeds (20 episodes from 10^9, the run's episode
  length); a number sets it for every task;
- ``to flatten``: episodes from which the moving average stays within 5 % of its span
  around the plateau (Table 5, the paper's reading of "where the curve flattens").

Several runs (trials) of one task are also summarised as mean ± std over all curves.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from mavtrack.metrics import CURVE_WINDOW, curve_summary, json_safe

EVAL_EPISODES = 20


def read_curves(path: Path) -> tuple[dict[tuple[str, int], list[float]], int]:
    """{(task, member): returns by episode} and the steps per episode of one run."""
    csv_path = path / "metrics.csv" if path.is_dir() else path
    try:
        with csv_path.open(newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as exc:
        raise SystemExit(f"convergence: error: {csv_path}: {exc.strerror or exc}") from None
    if not rows or "return" not in rows[0]:
        raise SystemExit(f"convergence: error: {csv_path}: no training rows")
    curves: dict[tuple[str, int], list[tuple[int, float]]] = defaultdict(list)
    env_steps: dict[int, int] = {}
    for r in rows:
        ep = int(r["episode"])
        curves[(r["task"], int(r.get("member") or 0))].append((ep, float(r["return"])))
        env_steps[ep] = int(r["env_steps"])
    eps = sorted(env_steps)
    steps = env_steps[eps[0]] if len(eps) == 1 else env_steps[eps[1]] - env_steps[eps[0]]
    return {k: [v for _, v in sorted(c)] for k, c in curves.items()}, steps


def pursuit_reference(task: str, steps: int, cache: dict[tuple[str, int], float]) -> float:
    """The frozen pursuit controller's mean return on ``task`` (evaluation seeds)."""
    key = (task, steps)
    if key not in cache:
        from mavtrack.evaluate import evaluate
        from mavtrack.pursuit import PursuitPolicy

        try:
            res = evaluate(PursuitPolicy(), task, EVAL_EPISODES, steps=steps)
        except ValueError as exc:
            raise SystemExit(
                f"convergence: error: {exc}; give the reference return with --reference"
            ) from None
        cache[key] = float(res.summary["mean_return"])
    return cache[key]


def analyse(paths: list[Path], reference: str, window: int) -> dict[str, Any]:
    cache: dict[tuple[str, int], float] = {}
    curves_out: list[dict[str, Any]] = []
    for path in paths:
        curves, steps = read_curves(path)
        for (task, member), returns in sorted(curves.items()):
            ref = pursuit_reference(task, steps, cache) if reference == "auto" else float(reference)
            s = curve_summary(returns, ref, window)
            curves_out.append({"run": str(path), "task": task, "member": member, **s})
    by_task: dict[str, dict[str, Any]] = {}
    for task in sorted({c["task"] for c in curves_out}):
        cs = [c for c in curves_out if c["task"] == task]
        agg: dict[str, Any] = {"curves": len(cs)}
        for key in ("converged_return", "episodes_to_reference", "episodes_to_flatten"):
            vals = [c[key] for c in cs if c[key] is not None]
            agg[key] = (
                {
                    "mean": float(np.mean(vals)),
                    "std": float(np.std(vals, ddof=1)) if len(vals) > 1 else None,
                    "n": len(vals),
                }
                if vals
                else None
            )
        by_task[task] = agg
    return {"window": window, "curves": curves_out, "tasks": by_task}


def _fmt(v: Any, digits: int = 1) -> str:
    if v is None:
        return "never"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders or metrics.csv files")
    ap.add_argument(
        "--reference",
        default="auto",
        help="reference return: 'auto' (pursuit on the task's evaluation seeds) or a number",
    )
    ap.add_argument("--window", type=int, default=CURVE_WINDOW, help="moving-average episodes")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.reference != "auto":
        try:
            float(args.reference)
        except ValueError:
            ap.error(f"--reference must be 'auto' or a number, got {args.reference!r}")
    if args.window < 1:
        ap.error("--window must be >= 1")
    out = analyse(args.runs, args.reference, args.window)
    if args.json:
        print(json.dumps(json_safe(out)))
        return 0
    con = Console()
    table = Table(
        title=f"training curves ({args.window}-episode moving average)",
        caption="converged: mean return of the last max(window, 10 %) episodes (Table 2, "
        "training; all of a shorter run); "
        "to ref: episodes until the moving average reaches 95 % of the reference (Table 5, "
        "ours); to flat: episodes from which it stays within 5 % of its span around the "
        "plateau (Table 5, the paper's reading; * = only in the last 10 %, not flat)",
    )
    for col in ("run", "task", "member", "episodes", "converged", "reference", "to ref", "to flat"):
        table.add_column(col, justify="left" if col in ("run", "task") else "right")
    for c in out["curves"]:
        flat = _fmt(c["episodes_to_flatten"])
        if c["episodes_to_flatten"] is not None and not c["flat_before_tail"]:
            flat += "*"
        table.add_row(
            c["run"],
            c["task"],
            str(c["member"]),
            str(c["episodes"]),
            _fmt(c["converged_return"]),
            _fmt(c["reference"]),
            _fmt(c["episodes_to_reference"]),
            flat,
        )
    con.print(table)
    if any(a["curves"] > 1 for a in out["tasks"].values()):
        agg = Table(title="over trials (mean ± sample std, n = curves where defined)")
        for col in ("task", "curves", "converged", "to ref", "to flat"):
            agg.add_column(col)
        for task, a in out["tasks"].items():
            cells = [
                "never"
                if a[k] is None
                else f"{a[k]['mean']:.1f} (n=1)"
                if a[k]["std"] is None
                else f"{a[k]['mean']:.1f} ± {a[k]['std']:.1f} (n={a[k]['n']})"
                for k in ("converged_return", "episodes_to_reference", "episodes_to_flatten")
            ]
            agg.add_row(task, str(a["curves"]), *cells)
        con.print(agg)
    return 0


if __name__ == "__main__":
    sys.exit(main())
