"""Report the shipped policies on the sealed test block, once per release, and write the tables.

    python tools/report_test.py [--episodes 40] [--write] [--json]

Every choice (checkpoints, levers, ``policies/defaults.toml``) is made on validation
seeds (``sim/seeds.py``); this is the one command that touches the test block, seeds
3·10^9 … 3·10^9 + episodes - 1. On every test task, pursuit, ``residual-es``,
``residual-pursuit``, ``meta-td3`` (zero-shot) and what ``--policy auto`` flies run the
same episodes, so each difference from pursuit is paired. Every figure carries n: mean ±
sample std (ddof = 1) of the returns, and the mean paired difference from pursuit with
its 95 % t confidence interval and the seeds below pursuit (``mavtrack.stats``).

``--write`` replaces the generated blocks (between ``<!-- BEGIN report_test:NAME -->``
and ``<!-- END report_test:NAME -->``) in README.md, docs/results.md and policies/*.md,
and records the run in ``docs/test-report.json`` (seeds, commit, the policy files'
SHA-256). A rerun with the same policy files reproduces the same numbers (rollouts are
deterministic) and gives no new look at the block; the record says when it was reported.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
import sys
from pathlib import Path

import numpy as np

from mavtrack.evaluate import rollout
from mavtrack.policy import default_policy, load_policy, policies_dir
from mavtrack.provenance import source_commit
from mavtrack.stats import describe, paired
from sim.seeds import TEST_SEED_START, sealed_seeds
from sim.tasks import PAPER_TEST_TASKS, TEST_TASKS, resolve_task

ROOT = Path(__file__).resolve().parent.parent
POLICIES: tuple[str, ...] = ("residual-es", "residual-pursuit", "meta-td3")
PAPER_TABLE2 = {  # §4.3 Table 2, average reward (the paper's own seeds and 5 trials)
    "task1": (847.24, 717.66, 95.04),
    "task2": (1027.45, 946.38, -20.42),
    "task3": (715.84, 154.12, 275.26),
}
RECORD = ROOT / "docs" / "test-report.json"


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def measure(tasks: tuple[str, ...], seeds: list[int]) -> dict[str, dict]:
    """Per task: per-seed returns of pursuit, each shipped policy and auto's pick."""
    out: dict[str, dict] = {}
    for task in tasks:
        t = resolve_task(task)
        ret = {
            p: rollout(load_policy(p), t, seeds).rewards.sum(axis=0) for p in ("pursuit", *POLICIES)
        }
        auto = default_policy(task)
        if auto not in ret:
            ret[auto] = rollout(load_policy(auto), t, seeds).rewards.sum(axis=0)
        ret["auto"] = ret[auto]
        out[task] = {"auto": auto, "returns": {k: v.tolist() for k, v in ret.items()}}
        base = ret["pursuit"]
        out[task]["stats"] = {
            k: {"returns": describe(v), "vs_pursuit": paired(v, base) if k != "pursuit" else None}
            for k, v in ((k, np.asarray(v)) for k, v in out[task]["returns"].items())
        }
    return out


def _minus(text: str) -> str:
    """Typographic minus signs, as the docs write them."""
    return text.replace("-", "−")


def _ms(d: dict) -> str:
    return _minus(f"{d['mean']:.1f} ± {d['std']:.1f}")


def _diff(p: dict, bold: bool = True) -> str:
    lo, hi = p["ci"]
    text = _minus(f"{p['mean']:+.1f} [{lo:+.1f}, {hi:+.1f}]")
    return f"**{text}**" if bold and lo > 0 else text


def readme_table(res: dict, n: int) -> str:
    lines = [
        f"Sealed test block, seeds {TEST_SEED_START} … {TEST_SEED_START + n - 1} (n = {n} "
        "paired episodes per task; `python tools/report_test.py --write`). Returns: mean ± "
        "sample std; Δ: mean paired difference from pursuit [95 % CI]. The paper's columns "
        "are its Table 2 (its own seeds, 5 trials).",
        "",
        "| | paper Meta-TD3 | paper TD3 | paper DDPG | pursuit (ours) | residual-es (ours) "
        "| Δ residual-es | `auto` flies | Δ `auto` |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for task in PAPER_TEST_TASKS:
        s = res[task]["stats"]
        paper = " | ".join(_minus(f"{v:.2f}") for v in PAPER_TABLE2[task])
        auto = res[task]["auto"]
        d_auto = "0 (pursuit)" if auto == "pursuit" else _diff(s["auto"]["vs_pursuit"])
        lines.append(
            f"| {task.replace('task', 'Task ')} | {paper} | {_ms(s['pursuit']['returns'])} | "
            f"{_ms(s['residual-es']['returns'])} | {_diff(s['residual-es']['vs_pursuit'])} | "
            f"{auto} | {d_auto} |"
        )
    return "\n".join(lines)


def policy_table(res: dict, name: str, n: int) -> str:
    lines = [
        f"Sealed test block, seeds {TEST_SEED_START} … {TEST_SEED_START + n - 1}, n = {n} "
        "paired episodes per task, paper reward (`python tools/report_test.py --write`); "
        "mean ± sample std; Δ = mean paired difference from pursuit [95 % CI]:",
        "",
        "| task | return | pursuit | Δ [95 % CI] | seeds below pursuit |",
        "|---|---|---|---|---|",
    ]
    for task, r in res.items():
        s = r["stats"]
        p = s[name]["vs_pursuit"]
        lines.append(
            f"| {task} | {_ms(s[name]['returns'])} | {_ms(s['pursuit']['returns'])} | "
            f"{_diff(p)} | {p['below']}/{p['n']} |"
        )
    return "\n".join(lines)


def results_table(res: dict, n: int) -> str:
    lines = [
        f"Sealed test block, seeds {TEST_SEED_START} … {TEST_SEED_START + n - 1}, n = {n} "
        "paired episodes per task (`python tools/report_test.py --write`). Returns: mean ± "
        "sample std; Δ: mean paired difference from pursuit [95 % CI] (bold where the CI "
        "lies above 0); `auto` is what `policies/defaults.toml` (chosen on validation seeds) "
        "flies.",
        "",
        "| task | pursuit | residual-es | Δ residual-es | residual-pursuit | Δ residual-pursuit "
        "| meta-td3 (zero-shot) | `auto` | Δ `auto` |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for task, r in res.items():
        s = r["stats"]
        auto = r["auto"]
        d_auto = "0" if auto == "pursuit" else _diff(s["auto"]["vs_pursuit"])
        lines.append(
            f"| {task} | {_ms(s['pursuit']['returns'])} | {_ms(s['residual-es']['returns'])} | "
            f"{_diff(s['residual-es']['vs_pursuit'])} | "
            f"{_ms(s['residual-pursuit']['returns'])} | "
            f"{_diff(s['residual-pursuit']['vs_pursuit'])} | {_ms(s['meta-td3']['returns'])} | "
            f"{auto} | {d_auto} |"
        )
    return "\n".join(lines)


def replace_block(path: Path, name: str, body: str) -> None:
    """Replace the text between this block's markers in ``path`` (they must exist)."""
    text = path.read_text(encoding="utf-8")
    begin, end = f"<!-- BEGIN report_test:{name} -->", f"<!-- END report_test:{name} -->"
    pat = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.S)
    if not pat.search(text):
        raise SystemExit(f"{path}: no {begin} … {end} markers to write between")
    path.write_text(pat.sub(lambda _: f"{begin}\n{body}\n{end}", text), encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=40, help="paired test seeds per task")
    ap.add_argument("--write", action="store_true", help="write the tables and the record")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.episodes < 2:
        ap.error("--episodes must be >= 2")
    seeds = sealed_seeds(args.episodes)
    commit = source_commit()  # before the run: the code that measured
    print(
        f"sealed test block: seeds {seeds[0]}-{seeds[-1]} ({args.episodes} per task); "
        "report once per release, choose nothing on it",
        file=sys.stderr,
    )
    res = measure(tuple(TEST_TASKS), seeds)
    files = {p: policies_dir() / f"{p}.npz" for p in POLICIES}
    record = {
        "seeds": [seeds[0], seeds[-1]],
        "episodes": args.episodes,
        "commit": commit,
        "policies": {p: sha256(f) for p, f in files.items()},
        "defaults_sha256": sha256(policies_dir() / "defaults.toml"),
        "tasks": {t: {"auto": r["auto"], "stats": r["stats"]} for t, r in res.items()},
    }
    if args.write:
        replace_block(ROOT / "README.md", "readme", readme_table(res, args.episodes))
        replace_block(ROOT / "docs" / "results.md", "results", results_table(res, args.episodes))
        for name in ("residual-es", "residual-pursuit"):
            replace_block(
                policies_dir() / f"{name}.md", "policy", policy_table(res, name, args.episodes)
            )
        RECORD.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(record, indent=1))
    elif not args.write:
        print(results_table(res, args.episodes))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
