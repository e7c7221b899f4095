"""Tables 2-5 and the held-out table from an experiment's ``summary.json``, beside the paper.

Every cell is mean ± sample std (``ddof=1``) over trials of a per-trial number, with n
(trials) in the table header; comparisons between arms are Welch's t-tests
(:func:`mavtrack.stats.welch`) on the per-trial numbers:

- Table 2, two readings (``docs/metrics.md``): the converged training return
  (:func:`mavtrack.metrics.converged_return`, the Figs. 8/10/12 plateau, the reading that
  compares with the paper's Table 2), and the final policy's mean return on the held-out
  evaluation seeds (the paper's numbers are printed beside it for scale).
- Table 3: minimum distance of the evaluation episodes (``min_distance``).
- Table 4: ``steady_fluctuation`` (our reading, the steady-state window), with the
  after-capture ``fluctuation`` beside it.
- Table 5: episodes to converge, both definitions of ``docs/metrics.md``:
  :func:`~mavtrack.metrics.episodes_to_reference` against the classical baseline's mean
  return on the task (from this experiment's pursuit job), and the paper's reading
  :func:`~mavtrack.metrics.episodes_to_flatten`. Runs that never reach it count as
  "not reached" (n/m reached); a run too short for the definition (shorter than its
  window) is reported as such, not as "not reached".
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mavtrack.metrics import (
    CURVE_WINDOW,
    converged_return,
    converged_tail,
    episodes_to_flatten,
    episodes_to_reference,
)
from mavtrack.stats import welch

PAPER: dict[str, dict[str, dict[str, float | str]]] = {
    "table2": {
        "task1": {"meta-td3": 847.24, "td3": 717.66, "ddpg": 95.04},
        "task2": {"meta-td3": 1027.45, "td3": 946.38, "ddpg": -20.42},
        "task3": {"meta-td3": 715.84, "td3": 154.12, "ddpg": 275.26},
    },
    "table3": {
        "task1": {"meta-td3": 0.79, "td3": 1.46, "ddpg": 22.60},
        "task2": {"meta-td3": 0.58, "td3": 4.11, "ddpg": 45.77},
        "task3": {"meta-td3": 2.02, "td3": 2.99, "ddpg": 6.90},
    },
    "table4": {
        "task1": {"meta-td3": 40.91, "td3": 334.75, "ddpg": 660.72},
        "task2": {"meta-td3": 85.63, "td3": 150.80, "ddpg": 274.12},
        "task3": {"meta-td3": 88.77, "td3": 321.42, "ddpg": 160.01},
    },
    "table5": {
        "task1": {"meta-td3": "400 ± 50", "td3": "950 ± 20", "ddpg": "–"},
        "task2": {"meta-td3": "350 ± 30", "td3": "900 ± 50", "ddpg": "–"},
        "task3": {"meta-td3": "500 ± 20", "td3": "–", "ddpg": "–"},
    },
}
"""The paper's Tables 2-5 (§4.3); "–" where the paper leaves the cell empty."""

ARMS: tuple[str, ...] = (
    "meta-td3", "mt-td3", "zero-shot", "mt-zero-shot", "td3", "ddpg", "pursuit"
)  # fmt: skip
ARM_NAMES = {
    "meta-td3": "Meta-TD3 fine-tuned",
    "mt-td3": "multi-task TD3 fine-tuned",
    "zero-shot": "Meta-TD3 zero-shot",
    "mt-zero-shot": "multi-task TD3 zero-shot",
    "td3": "TD3",
    "ddpg": "DDPG",
    "pursuit": "pursuit (classical)",
}
TRAINED: tuple[str, ...] = ("meta-td3", "mt-td3", "td3", "ddpg")
COMPARISONS: tuple[tuple[str, str], ...] = (
    ("meta-td3", "mt-td3"),  # the paper's claim: the meta step, against its control
    ("zero-shot", "mt-zero-shot"),
    ("meta-td3", "td3"),
    ("mt-td3", "td3"),  # what pre-training on the training tasks gives without a meta step
    ("meta-td3", "ddpg"),
    ("td3", "ddpg"),
)
"""Pairs of arms compared by Welch's test on each test task (first minus second)."""


def load_summary(exp: str | Path) -> dict[str, Any]:
    path = Path(exp) / "summary.json"
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"no experiment summary at {path}: {exc}") from None


SHORT = "short"
"""A value function's answer for a run too short for its definition."""


def _cell(values: list[float | str | None], fmt: str = "{:.1f}", short: str = "") -> str:
    if values and all(v == SHORT for v in values):
        return short
    values = [None if v == SHORT else v for v in values]
    vals = [float(v) for v in values if v is not None]
    if not values:
        return ""
    if not vals:
        return f"not reached (0/{len(values)})"
    text = fmt.format(float(np.mean(vals)))
    if len(vals) > 1:
        text += " ± " + fmt.format(float(np.std(vals, ddof=1)))
    if len(vals) < len(values):
        text += f" ({len(vals)}/{len(values)} reached)"
    return text


def _group(rows: list[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    out: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        out[(r["task"], r["arm"])].append(r)
    return out


def _table(
    title: str,
    tasks: list[str],
    arms: list[str],
    groups: dict[tuple[str, str], list[dict[str, Any]]],
    value: Callable[[dict[str, Any]], float | str | None],
    paper: dict[str, dict[str, float | str]] | None,
    fmt: str = "{:.1f}",
    short: str = "",
) -> list[str]:
    head = ["task", *[ARM_NAMES[a] for a in arms]]
    if paper:
        head += ["paper Meta-TD3", "paper TD3", "paper DDPG"]
    lines = [f"### {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for task in tasks:
        cells = [task]
        for arm in arms:
            cells.append(_cell([value(r) for r in groups.get((task, arm), [])], fmt, short))
        if paper:
            p = paper.get(task, {})
            cells += [str(p.get(k, "")) for k in ("meta-td3", "td3", "ddpg")]
        lines.append("| " + " | ".join(cells) + " |")
    return [*lines, ""]


def report(summary: dict[str, Any]) -> str:
    """The markdown tables of an experiment."""
    spec = summary["spec"]
    rows = summary["rows"]
    groups = _group(rows)
    tests = list(spec["test_tasks"])
    heldout = list(spec["heldout_tasks"])
    arms = [a for a in ARMS if any(k[1] == a for k in groups)]
    trained = [a for a in arms if a in TRAINED]
    curve_len = max((len(r["curve"]) for r in rows if r["arm"] in TRAINED), default=0)
    tail = converged_tail(curve_len) if curve_len else 0
    flat_min = 2 * CURVE_WINDOW

    def to_flatten(r: dict[str, Any]) -> int | str | None:
        return SHORT if len(r["curve"]) < flat_min else episodes_to_flatten(r["curve"])

    def to_reference(r: dict[str, Any]) -> int | str | None:
        if r["task"] not in ref:
            return None
        if len(r["curve"]) < CURVE_WINDOW:
            return SHORT
        return episodes_to_reference(r["curve"], ref[r["task"]])

    ref = {
        t: groups[(t, "pursuit")][0]["eval"]["mean_return"]
        for t in tests
        if (t, "pursuit") in groups
    }

    def ev(key: str) -> Callable[[dict[str, Any]], float | None]:
        return lambda r: r["eval"].get(key)

    block = rows[0].get("eval_block", "validation") if rows else ""
    out = [
        f"Experiment `{spec['name']}`: n = {spec['trials']} trials per arm (every ± is the "
        f"sample std over trials, ddof = 1); meta-training "
        f"{spec['meta_episodes']} episodes on {', '.join(spec['meta_tasks'])}; fine-tuning "
        f"{spec['finetune_episodes']} episodes; evaluation {spec['eval_episodes']} episodes "
        f"per policy on seeds {rows[0]['eval_seeds'][0]}–{rows[0]['eval_seeds'][1]} "
        f"({block} block, sim/seeds.py)."
        if rows
        else f"Experiment `{spec['name']}`: no results yet.",
        "",
    ]
    out += _table(
        "Table 2 — average return of the final policy on the evaluation seeds",
        tests, arms, groups, ev("mean_return"), PAPER["table2"],
    )  # fmt: skip
    out += _table(
        f"Table 2 — converged training return: mean of the last {tail} of {curve_len} "
        f"training episodes (max({CURVE_WINDOW}, 10 %); the reading that compares with the "
        "paper)",
        tests, trained, groups, lambda r: converged_return(r["curve"]), None,
    )  # fmt: skip
    out += _table(
        "Table 3 — minimum tracking distance, m", tests, arms, groups, ev("min_distance"),
        PAPER["table3"], "{:.2f}",
    )  # fmt: skip
    out += _table(
        "Table 4 — fluctuation of d in the steady-state window (steps 201–400), m",
        tests, arms, groups, ev("steady_fluctuation"), PAPER["table4"],
    )  # fmt: skip
    out += _table(
        "Table 4 (old reading) — max − min of d after the first capture, m",
        tests, arms, groups, ev("fluctuation"), None,
    )  # fmt: skip
    out += _table(
        f"Table 5 — episodes until the {CURVE_WINDOW}-episode mean return reaches 95 % of "
        "pursuit's",
        tests, trained, groups, to_reference, PAPER["table5"], "{:.0f}",
        f"run shorter than the window ({CURVE_WINDOW} episodes)",
    )  # fmt: skip
    out += _table(
        "Table 5 (paper's reading) — episodes until the training curve flattens",
        tests, trained, groups, to_flatten, None, "{:.0f}",
        f"run shorter than the window ({flat_min} episodes: two {CURVE_WINDOW}-episode "
        "windows)",
    )  # fmt: skip
    out += comparisons(tests, groups)
    out += per_trial(tests, [a for a in arms if a != "pursuit"], groups)
    if heldout:
        out += _table(
            "Held-out motion families — average return on the evaluation seeds",
            heldout, [a for a in arms if any(k == (t, a) for t in heldout for k in groups)],
            groups, ev("mean_return"), None,
        )  # fmt: skip
        out += comparisons(heldout, groups, "held-out families: ")
    return "\n".join(out)


def per_trial(
    tasks: list[str], arms: list[str], groups: dict[tuple[str, str], list[dict[str, Any]]]
) -> list[str]:
    """The final policy's mean evaluation return of every trial (t0 / t1 / ...), per arm."""
    arms = [a for a in arms if any((t, a) in groups for t in tasks)]
    lines = [
        "### Per trial — mean evaluation return of each trial's final policy (t0 / t1 / …)",
        "",
        "| task | " + " | ".join(ARM_NAMES[a] for a in arms) + " |",
        "|---|" + "---|" * len(arms),
    ]
    for task in tasks:
        cells = []
        for a in arms:
            rs = sorted(groups.get((task, a), []), key=lambda r: r.get("trial", 0))
            cells.append(" / ".join(f"{r['eval']['mean_return']:.1f}" for r in rs) or "–")
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def comparisons(
    tasks: list[str], groups: dict[tuple[str, str], list[dict[str, Any]]], title: str = ""
) -> list[str]:
    """Welch's t-tests between arms on the final policy's mean evaluation return per trial,
    with the difference's 95 % confidence interval."""
    lines = [
        f"### Arms compared — {title}Welch's t-test on the per-trial evaluation return",
        "",
        "| task | comparison | difference | 95 % CI | t | df | p | n |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for task in tasks:
        for a, b in COMPARISONS:
            xa = [r["eval"]["mean_return"] for r in groups.get((task, a), [])]
            xb = [r["eval"]["mean_return"] for r in groups.get((task, b), [])]
            if len(xa) < 2 or len(xb) < 2:
                continue
            w = welch(xa, xb)
            lines.append(
                f"| {task} | {ARM_NAMES[a]} − {ARM_NAMES[b]} | {w['diff']:+.1f} | "
                f"[{w['ci'][0]:+.1f}, {w['ci'][1]:+.1f}] | {w['t']:.2f} | {w['df']:.1f} | "
                f"{w['p']:.3f} | {w['n'][0]} vs {w['n'][1]} |"
            )
    return [*lines, ""]
