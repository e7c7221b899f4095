"""Choose ``policies/defaults.toml`` (what ``--policy auto`` flies) on validation seeds.

    python tools/choose_defaults.py [--episodes 40] [--write policies/defaults.toml] [--json]

For every test task, each candidate (the shipped learned policies ``residual-es`` and
``residual-pursuit``; ``meta-td3`` is shipped as a start for fine-tuning, not as a
tracker) and pursuit run the same episodes: validation seeds ``sim.seeds.DEFAULTS_SEED``
… + episodes - 1 (10^9 and up), never the sealed test block. The rule: a learned policy
flies on a task only where the lower end of the 95 % CI of its mean paired difference
from pursuit is above zero, and then the candidate with the largest mean difference;
everything else, and a real vehicle, gets pursuit. ``--write`` writes the file with this
evidence as comments (n, mean difference, 95 % CI, seeds below pursuit); the test block
is reported afterwards by ``tools/report_test.py``.

``--firmware-gap FILE`` (the JSON lines of ``tools/sim_gap.py --out``, flown on validation
seeds) adds the firmware vehicle model: per autopilot, a task whose env pick loses more
than pursuit there (its mean return over the paired firmware flights below pursuit's) gets
pursuit in a ``[firmware.AUTOPILOT]`` table, which ``mavtrack fly --sim`` (firmware model)
applies before ``[tasks]``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from mavtrack.evaluate import rollout
from mavtrack.policy import load_policy, policies_dir
from mavtrack.provenance import source_commit
from mavtrack.stats import paired
from sim.seeds import DEFAULTS_SEED, check_validation_seeds
from sim.tasks import TEST_TASKS, resolve_task

CANDIDATES: tuple[str, ...] = ("residual-es", "residual-pursuit")


def returns(spec: str, task: str, seeds: list[int]) -> np.ndarray:
    """Per-seed returns of ``spec`` on ``task`` (paper reward, Eq. 9)."""
    return rollout(load_policy(spec), resolve_task(task), seeds).rewards.sum(axis=0)


def choose(
    tasks: tuple[str, ...], seeds: list[int], candidates: tuple[str, ...] = CANDIDATES
) -> dict[str, dict]:
    """Per task: every candidate's :func:`mavtrack.stats.paired` against pursuit, and the pick."""
    out: dict[str, dict] = {}
    for task in tasks:
        base = returns("pursuit", task, seeds)
        rows = {c: paired(returns(c, task, seeds), base) for c in candidates}
        ok = {c: r for c, r in rows.items() if r["ci"] is not None and r["ci"][0] > 0}
        pick = max(ok, key=lambda c: ok[c]["mean"]) if ok else "pursuit"
        out[task] = {"pick": pick, "pursuit_mean": float(base.mean()), "candidates": rows}
    return out


def firmware_gap(path: Path) -> dict[tuple[str, str, str], list[float]]:
    """(policy, task, autopilot) -> per-seed return minus pursuit's on the firmware model,
    from ``tools/sim_gap.py``'s flights, paired and filtered by its own rule
    (:func:`sim_gap.pursuit_differences`: clean flights only). Validation seeds only: a
    flight on another seed is refused."""
    from sim_gap import pursuit_differences  # tools/, beside this script

    rows = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line]
    rows = [r for r in rows if r.get("model") == "firmware"]
    for r in rows:
        check_validation_seeds(int(r["seed"]), 1, "firmware-gap seed")
    return {
        (p, t, a): d for (p, t, _m, a), d in pursuit_differences(rows, per_task=True).items()
    }


def firmware_overrides(
    result: dict[str, dict], gap: dict[tuple[str, str, str], list[float]]
) -> dict[str, dict[str, str]]:
    """Per autopilot: the tasks whose env pick loses to pursuit on the firmware model."""
    out: dict[str, dict[str, str]] = {}
    for autopilot in sorted({k[2] for k in gap}):
        for task, r in result.items():
            d = gap.get((r["pick"], task, autopilot))
            if r["pick"] != "pursuit" and d and float(np.mean(d)) < 0:
                out.setdefault(autopilot, {})[task] = "pursuit"
    return out


def _line(task: str, c: str, r: dict) -> str:
    lo, hi = r["ci"] if r["ci"] is not None else (float("nan"), float("nan"))
    return (
        f"{task} {c}: {r['mean']:+.1f} [95 % CI {lo:+.1f}, {hi:+.1f}], "
        f"{r['below']}/{r['n']} seeds below"
    )


def render(
    result: dict[str, dict],
    seeds: list[int],
    commit: str | None,
    gap: dict[tuple[str, str, str], list[float]] | None = None,
    gap_file: str | None = None,
) -> str:
    """``defaults.toml`` with the evidence as comments."""
    n = len(seeds)
    lines = [
        "# What `--policy auto` (the default of `mavtrack eval` and `mavtrack fly`) flies on each",
        "# task. Written by `python tools/choose_defaults.py"
        + (f" --firmware-gap {gap_file}" if gap_file else "")
        + " --write policies/defaults.toml`",
        f"# (commit {commit or 'unknown'}), chosen on validation seeds {seeds[0]} … {seeds[-1]}",
        f"# (n = {n} paired episodes per task; sim/seeds.py), never on the sealed test block.",
        "# Rule: a learned policy flies only where the lower end of the 95 % CI of its mean",
        "# paired difference from pursuit is above zero, and then the candidate with the",
        "# largest mean difference. Every other task, and a real vehicle (whose target's motion",
        "# is unknown), gets `default`. The test-block figures: tools/report_test.py.",
        "# Evidence (mean paired difference from pursuit, paper reward):",
    ]
    for task, r in result.items():
        for c, row in r["candidates"].items():
            lines.append("#   " + _line(task, c, row))
    lines += ['default = "pursuit"', "", "[tasks]"]
    for task, r in result.items():
        if r["pick"] != "pursuit":
            row = r["candidates"][r["pick"]]
            lo, hi = row["ci"]
            lines.append(
                f'{task} = "{r["pick"]}"'.ljust(32) + f"# {row['mean']:+.1f} [{lo:+.1f}, {hi:+.1f}]"
            )
    if gap:
        lines += [
            "",
            "# The firmware vehicle model (`mavtrack fly --sim`, its default): where the pick",
            "# above loses more than pursuit there, pursuit flies. Evidence: `tools/sim_gap.py`",
            f"# flights ({gap_file}), return minus pursuit's per validation seed:",
        ]
        for (policy, task, autopilot), d in sorted(gap.items()):
            if result.get(task, {}).get("pick") == policy:
                cells = ", ".join(f"{x:+.1f}" for x in d)
                lines.append(f"#   {task} {policy} {autopilot}: {cells} (n = {len(d)})")
        for autopilot, table in firmware_overrides(result, gap).items():
            lines += ["", f"[firmware.{autopilot}]"]
            lines += [f'{task} = "{name}"' for task, name in table.items()]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=40, help="paired seeds per task (default 40)")
    ap.add_argument("--task", action="append", help="repeatable (default: the 8 test tasks)")
    ap.add_argument("--write", metavar="PATH", help="write the defaults file here")
    ap.add_argument(
        "--firmware-gap", metavar="JSONL", help="tools/sim_gap.py flights on validation seeds"
    )
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.episodes < 2:
        ap.error("--episodes must be >= 2 (a CI needs two paired seeds)")
    check_validation_seeds(DEFAULTS_SEED, args.episodes, "validation seed")
    seeds = [DEFAULTS_SEED + i for i in range(args.episodes)]
    tasks = tuple(args.task or TEST_TASKS)
    for c in CANDIDATES:
        if not (policies_dir() / f"{c}.npz").exists():
            ap.error(f"candidate {c} is not in {policies_dir()}")
    commit = source_commit()  # before the run: the code that measured
    result = choose(tasks, seeds)
    short = None if commit is None else commit[:7] + ("-dirty" if "dirty" in commit else "")
    gap = firmware_gap(Path(args.firmware_gap)) if args.firmware_gap else None
    text = render(result, seeds, short, gap, args.firmware_gap if gap else None)
    if args.write:
        Path(args.write).write_text(text, encoding="utf-8")
    if args.json:
        print(json.dumps({"seeds": [seeds[0], seeds[-1]], "tasks": result}, indent=1))
    elif not args.write:
        print(text, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
