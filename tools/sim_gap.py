"""The sim-to-firmware gap: every shipped policy and pursuit flown through ``mavtrack fly
--sim`` on the ``ideal`` (Eq. 1) and ``firmware`` vehicle models, both personas, beside
``mavtrack eval`` (the env) on the same seeds.

    python tools/sim_gap.py [--episodes 2] [--speedup 40] [--out gap.jsonl] [--json]

One ``mavtrack fly --sim --episodes 1`` per (policy, task, model, autopilot, seed): the
paper's three test tasks and the held-out families (``sim.tasks.TEST_TASKS``), seeds
SEED, SEED+1, ... (default 10^9, the evaluation range; ``--seed`` for validation seeds).
Columns: return (Eq. 9 sum over the 400 steps), capture step and time in D (the
fraction of steps within the 100 m band after the first capture), as ``mavtrack eval``
defines them (``mavtrack.metrics``). Each flight is one JSON line in ``--out`` as it
ends, so a run that is stopped resumes where it was (``--resume``, the default when the
file exists). Episodes go outermost: after the first pass every cell has one episode.

**Host load is not the vehicle.** On a loaded machine a starved process at 30x is 1.5
vehicle seconds without a setpoint or a heartbeat per 50 ms wall, and a simulator that
falls behind its speedup runs its ticks in batches on stale setpoints: pursuit on circle
(firmware, ArduPilot) returned 157 at 30x at load 12 and 912 at 10x. So the benchmark
flies at 12x, raises the timeouts a stall trips (:data:`BENCH_FLY_ARGS`,
:data:`BENCH_SIM_ARGS`: none changes how a vehicle flies a stream that keeps coming), and
counts only clean flights (:func:`clean`: 400 steps, the simulator's "clock slipped"
under 1 s, no stale-telemetry hover); another is flown again (``--retries``) and, if
still not clean, left out of the means (the ``n`` column says how many counted).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mavtrack.evaluate import evaluate  # noqa: E402
from mavtrack.policy import load_policy  # noqa: E402
from mavtrack.stats import describe  # noqa: E402
from sim.seeds import EVAL_SEED_START  # noqa: E402
from sim.tasks import TEST_TASKS  # noqa: E402

MODELS = ("ideal", "firmware")
AUTOPILOTS = ("ardupilot", "px4")
BENCH_FLY_ARGS = ("--heartbeat-timeout", "10", "--heartbeat-grace", "60",
                  "--telemetry-timeout", "3")  # fmt: skip
BENCH_SIM_ARGS = {"ardupilot": ("GUID_TIMEOUT=30",), "px4": ("COM_OF_LOSS_T=30",)}
MAX_SLIP_S = 1.0
"""Simulated seconds the simulator may fall behind its speedup in a flight that counts."""


def shipped_policies() -> list[str]:
    return ["pursuit", *sorted(p.stem for p in (ROOT / "policies").glob("*.npz"))]


def fly(policy: str, task: str, model: str, autopilot: str, seed: int, speedup: float) -> dict:
    """One ``mavtrack fly --sim`` episode; its metrics (or the error)."""
    cmd = [
        sys.executable, "-m", "mavtrack", "fly", "--sim", "--policy", policy, "--task", task,
        "--seed", str(seed), "--vehicle-model", model, "--autopilot", autopilot,
        "--speedup", f"{speedup:g}", "--json", "-q", *BENCH_FLY_ARGS,
    ]  # fmt: skip
    for param in BENCH_SIM_ARGS[autopilot]:
        cmd += ["--sim-arg=--param", f"--sim-arg={param}"]
    t = time.monotonic()
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
    row = {"policy": policy, "task": task, "model": model, "autopilot": autopilot, "seed": seed,
           "wall_s": round(time.monotonic() - t, 2), "exit_code": out.returncode}  # fmt: skip
    try:
        f = json.loads(out.stdout)["flights"][0]
    except (ValueError, KeyError, IndexError):
        row["error"] = out.stderr.strip()[-300:]
        return row
    m = f["metrics"] or {}
    row |= {
        "return": m.get("return"),
        "capture_step": m.get("capture_step"),
        "in_d": m.get("within_fraction"),
        "steps": f["steps"],
        "reason": f["reason"],
        "failsafes": f["failsafe_entries"],
        "slip_s": slip_s(f.get("sim") or ""),
    }
    return row


def slip_s(sim_line: str) -> float:
    """Seconds the simulator fell behind its speedup (its exit line's "clock slipped")."""
    m = re.search(r"clock slipped ([0-9.]+) s", sim_line)
    return float(m.group(1)) if m else 0.0


def clean(r: dict) -> bool:
    """Flown as on an unloaded host: 400 steps, exit 0, the simulator kept its speedup
    (slip under :data:`MAX_SLIP_S`) and no stale-telemetry hover (a starved process)."""
    return (
        r.get("steps") == 400
        and r.get("exit_code") == 0
        and r.get("slip_s", 0.0) < MAX_SLIP_S
        and "telemetry-stale" not in (r.get("failsafes") or {})
    )


def env_rows(policies: list[str], tasks: list[str], seed: int, episodes: int) -> list[dict]:
    """``mavtrack eval`` per episode on the same seeds (the env, Eq. 1)."""
    rows = []
    for p in policies:
        pol = load_policy(p)
        for t in tasks:
            for i in range(episodes):
                ep = evaluate(pol, t, episodes=1, seed=seed + i).episodes[0]
                rows.append({"policy": p, "task": t, "model": "env", "autopilot": "-",
                             "seed": seed + i, "return": ep["return"],
                             "capture_step": ep["capture_step"],
                             "in_d": ep["within_fraction"]})  # fmt: skip
    return rows


def mean(values: list) -> float | None:
    v = [x for x in values if x is not None]
    return float(np.mean(v)) if v else None


def complete(r: dict) -> bool:
    """A flight that counts (:func:`clean`; the env rows always do)."""
    return "error" not in r and (r["model"] == "env" or clean(r))


def summarize(rows: list[dict]) -> dict:
    """(policy, task, variant) -> mean return, capture step, time in D, n."""
    cells: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        if complete(r):
            cells[(r["policy"], r["task"], r["model"], r["autopilot"])].append(r)
    return {
        k: {
            "return": mean([r["return"] for r in v]),
            "capture_step": mean([r["capture_step"] for r in v]),
            "in_d": mean([r["in_d"] for r in v]),
            "n": len(v),
        }
        for k, v in cells.items()
    }


def pursuit_differences(rows: list[dict], per_task: bool = False) -> dict[tuple, list[float]]:
    """(policy, model, autopilot) -> per-flight return minus pursuit's on the same task and
    seed, over the flights that count (:func:`complete`); with ``per_task``, keyed
    (policy, task, model, autopilot) instead. The one pairing both this report and
    ``tools/choose_defaults.py --firmware-gap`` use."""
    by = {(r["policy"], r["task"], r["model"], r["autopilot"], r["seed"]): r["return"]
          for r in rows if complete(r) and r.get("return") is not None}  # fmt: skip
    groups: dict[tuple, list[float]] = defaultdict(list)
    for (p, t, m, a, s), ret in sorted(by.items()):
        base = by.get(("pursuit", t, m, a, s))
        if p != "pursuit" and base is not None:
            groups[(p, t, m, a) if per_task else (p, m, a)].append(ret - base)
    return dict(groups)


def paired_vs_pursuit(rows: list[dict]) -> dict:
    """(policy, variant) -> mean (policy - pursuit) return over every task and seed, its
    standard error and n: who loses more than pursuit where."""
    out: dict[tuple, dict] = {}
    for k, d in pursuit_differences(rows).items():
        st = describe(d)
        out[k] = {"diff": st["mean"], "stderr": st["se"], "n": st["n"]}
    return out


def _diff_cell(c: dict | None, n_fmt: str) -> str:
    """``+d ± se (n)`` of a :func:`paired_vs_pursuit` entry, ``-`` without one."""
    if c is None:
        return "-"
    se = "" if c["stderr"] is None else f" ± {c['stderr']:.1f}"
    return f"{c['diff']:+.1f}{se} " + n_fmt.format(c["n"])


VARIANTS = [("env", "-"), *[(m, a) for a in AUTOPILOTS for m in MODELS]]


def print_tables(rows: list[dict], console) -> None:
    from rich.table import Table

    s = summarize(rows)
    names = {("env", "-"): "eval (env)"} | {(m, a): f"{m} {a}" for m, a in VARIANTS[1:]}
    for metric, title, fmt in (
        ("return", "return (mean over seeds)", "{:.1f}"),
        ("capture_step", "capture step", "{:.0f}"),
        ("in_d", "time in D", "{:.3f}"),
    ):
        tab = Table(title=f"sim gap: {title}")
        tab.add_column("policy")
        tab.add_column("task")
        for v in VARIANTS:
            tab.add_column(names[v], justify="right")
        tab.add_column("n", justify="right")
        keys = sorted({(k[0], k[1]) for k in s})
        for p, t in keys:
            cells, ns = [], []
            for m, a in VARIANTS:
                c = s.get((p, t, m, a))
                val = None if c is None else c[metric]
                cells.append("-" if val is None else fmt.format(val))
                if c is not None and m != "env":
                    ns.append(c["n"])
            tab.add_row(p, t, *cells, str(min(ns)) if ns else "0")
        console.print(tab)
    tab = Table(title="policy - pursuit, return, paired over tasks and seeds (mean ± s.e.)")
    tab.add_column("policy")
    for v in VARIANTS:
        tab.add_column(names[v], justify="right")
    pv = paired_vs_pursuit(rows)
    for p in sorted({k[0] for k in pv}):
        tab.add_row(p, *(_diff_cell(pv.get((p, m, a)), "(n {})") for m, a in VARIANTS))
    console.print(tab)


def markdown_tables(rows: list[dict]) -> str:
    """The tables of :func:`print_tables` as Markdown (for docs/fly.md)."""
    s = summarize(rows)
    names = {("env", "-"): "eval (env)"} | {(m, a): f"{m} {a}" for m, a in VARIANTS[1:]}
    out = []
    for metric, title, fmt in (
        ("return", "Return", "{:.1f}"),
        ("capture_step", "Capture step", "{:.0f}"),
        ("in_d", "Time in D", "{:.3f}"),
    ):
        out += [f"{title}:", "", "| policy | task | " + " | ".join(names[v] for v in VARIANTS)
                + " |", "|---|---|" + "---:|" * len(VARIANTS)]  # fmt: skip
        for p, t in sorted({(k[0], k[1]) for k in s}):
            cells = []
            for m, a in VARIANTS:
                c = s.get((p, t, m, a))
                val = None if c is None else c[metric]
                cells.append("-" if val is None else fmt.format(val))
            out.append(f"| {p} | {t} | " + " | ".join(cells) + " |")
        out.append("")
    out += ["Policy - pursuit, return, per task (same seeds; *: loses more than pursuit):", "",
            "| policy | task | " + " | ".join(names[v] for v in VARIANTS) + " |",
            "|---|---|" + "---:|" * len(VARIANTS)]  # fmt: skip
    for p, t in sorted({(k[0], k[1]) for k in s if k[0] != "pursuit"}):
        cells = []
        for m, a in VARIANTS:
            c, b = s.get((p, t, m, a)), s.get(("pursuit", t, m, a))
            if c is None or b is None or c["return"] is None or b["return"] is None:
                cells.append("-")
                continue
            d = c["return"] - b["return"]
            cells.append(f"{d:+.1f}{'*' if d < 0 else ''}")
        out.append(f"| {p} | {t} | " + " | ".join(cells) + " |")
    out.append("")
    pv = paired_vs_pursuit(rows)
    out += ["Policy - pursuit, return, paired over the tasks (mean ± s.e., n):", "",
            "| policy | " + " | ".join(names[v] for v in VARIANTS) + " |",
            "|---|" + "---:|" * len(VARIANTS)]  # fmt: skip
    for p in sorted({k[0] for k in pv}):
        cells = [_diff_cell(pv.get((p, m, a)), "({})") for m, a in VARIANTS]
        out.append(f"| {p} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", action="append", help="repeatable (default: pursuit + shipped)")
    ap.add_argument("--task", action="append", help="repeatable (default: the 8 test tasks)")
    ap.add_argument("--model", action="append", choices=MODELS,
                    help="default: both, in this order (firmware first: --model firmware "
                    "--model ideal)")  # fmt: skip
    ap.add_argument("--autopilot", action="append", choices=AUTOPILOTS, help="default: both")
    ap.add_argument("--episodes", type=int, default=2, help="seeds per cell (default 2)")
    ap.add_argument("--seed", type=int, default=EVAL_SEED_START, help="first seed (10^9)")
    ap.add_argument("--speedup", type=float, default=12.0, help="fly --sim speedup (12)")
    ap.add_argument("--retries", type=int, default=2, help="re-flights of an incomplete one")
    ap.add_argument("--out", type=Path, help="JSON lines, one per flight (resumed if present)")
    ap.add_argument("--json", action="store_true", help="print every row and summary as JSON")
    ap.add_argument("--markdown", action="store_true", help="print the tables as Markdown")
    ap.add_argument("--report", action="store_true",
                    help="fly nothing: the tables of the flights already in --out")  # fmt: skip
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error("--episodes must be >= 1")
    if args.report and args.out is None:
        ap.error("--report needs --out")
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    console = Console(stderr=True)
    policies = args.policy or shipped_policies()
    tasks = args.task or list(TEST_TASKS)
    models = args.model or list(MODELS)
    autopilots = args.autopilot or list(AUTOPILOTS)
    plan = [(p, t, m, a, args.seed + i) for i in range(args.episodes) for m in models
            for p in policies for t in tasks for a in autopilots]  # fmt: skip
    done: dict[tuple, dict] = {}
    if args.out is not None and args.out.exists():
        for line in args.out.read_text().splitlines():
            r = json.loads(line)
            if complete(r):
                done[(r["policy"], r["task"], r["model"], r["autopilot"], r["seed"])] = r
    rows = [done[k] for k in plan if k in done]
    todo = [] if args.report else [k for k in plan if k not in done]
    t0 = time.monotonic()
    with Progress("[progress.description]{task.description}", BarColumn(),
                  MofNCompleteColumn(), TimeElapsedColumn(), console=console) as prog:  # fmt: skip
        bar = prog.add_task("flights", total=len(plan), completed=len(rows))
        for p, t, m, a, seed in todo:
            prog.update(bar, description=f"{p} {t} {m} {a} seed {seed}")
            for _ in range(1 + max(args.retries, 0)):
                r = fly(p, t, m, a, seed, args.speedup)
                if clean(r):
                    break
            rows.append(r)
            if args.out is not None:
                with args.out.open("a") as fh:
                    fh.write(json.dumps(r) + "\n")
            if not complete(r):
                why = r.get("error") or r.get("reason")
                console.print(f"[red]{p} {t} {m} {a} {seed}: {why}[/red]")
            prog.advance(bar)
    wall = time.monotonic() - t0
    rows += env_rows(policies, tasks, args.seed, args.episodes)
    if args.json:
        summary = {"|".join(map(str, k)): v for k, v in summarize(rows).items()}
        paired = {"|".join(k): v for k, v in paired_vs_pursuit(rows).items()}
        print(json.dumps({"rows": rows, "summary": summary, "vs_pursuit": paired,
                          "wall_s": wall, "flights": len(todo)}))  # fmt: skip
    elif args.markdown:
        print(markdown_tables(rows))
    else:
        print_tables(rows, Console(width=int(os.environ.get("COLUMNS", "200"))))
        console.print(f"{len(todo)} flights in {wall:.0f} s wall")
    return 0


if __name__ == "__main__":
    sys.exit(main())
