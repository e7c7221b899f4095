"""Tables 2-5 and the held-out table from an experiment's ``summary.json``, beside the paper.

Every cell is mean ± std over trials (population std, ``np.std``) of a per-trial number:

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
  "not reached" (n/m reached).
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mavtrack.metrics import converged_return, episodes_to_flatten, episodes_to_reference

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

ARMS: tuple[str, ...] = ("meta-td3", "zero-shot", "td3", "ddpg", "pursuit")
ARM_NAMES = {
    "meta-td3": "Meta-TD3 fine-tuned",
    "zero-shot": "Meta-TD3 zero-shot",
    "td3": "TD3",
    "ddpg": "DDPG",
    "pursuit": "pursuit (classical)",
}


def load_summary(exp: str | Path) -> dict[str, Any]:
    path = Path(exp) / "summary.json"
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"no experiment summary at {path}: {exc}") from None


def _cell(values: list[float | None], fmt: str = "{:.1f}") -> str:
    vals = [v for v in values if v is not None]
    if not values:
        return ""
    if not vals:
        return f"not reached (0/{len(values)})"
    text = fmt.format(float(np.mean(vals)))
    if len(vals) > 1:
        text += " ± " + fmt.format(float(np.std(vals)))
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
    value: Callable[[dict[str, Any]], float | None],
    paper: dict[str, dict[str, float | str]] | None,
    fmt: str = "{:.1f}",
) -> list[str]:
    head = ["task", *[ARM_NAMES[a] for a in arms]]
    if paper:
        head += ["paper Meta-TD3", "paper TD3", "paper DDPG"]
    lines = [f"### {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for task in tasks:
        cells = [task]
        for arm in arms:
            cells.append(_cell([value(r) for r in groups.get((task, arm), [])], fmt))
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
    trained = [a for a in arms if a in ("meta-td3", "td3", "ddpg")]
    ref = {
        t: groups[(t, "pursuit")][0]["eval"]["mean_return"]
        for t in tests
        if (t, "pursuit") in groups
    }

    def ev(key: str) -> Callable[[dict[str, Any]], float | None]:
        return lambda r: r["eval"].get(key)

    out = [
        f"Experiment `{spec['name']}`: {spec['trials']} trials; meta-training "
        f"{spec['meta_episodes']} episodes on {', '.join(spec['meta_tasks'])}; fine-tuning "
        f"{spec['finetune_episodes']} episodes; evaluation {spec['eval_episodes']} episodes "
        f"per policy on held-out seeds {rows[0]['eval_seeds'][0]}–{rows[0]['eval_seeds'][1]}."
        if rows
        else f"Experiment `{spec['name']}`: no results yet.",
        "",
    ]
    out += _table(
        "Table 2 — average return of the final policy on held-out seeds",
        tests, arms, groups, ev("mean_return"), PAPER["table2"],
    )  # fmt: skip
    out += _table(
        "Table 2 — converged training return, last 10 % of training episodes "
        "(the reading that compares with the paper)",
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
        "Table 5 — episodes until the 20-episode mean return reaches 95 % of pursuit's",
        tests, trained, groups,
        lambda r: episodes_to_reference(r["curve"], ref[r["task"]]) if r["task"] in ref else None,
        PAPER["table5"], "{:.0f}",
    )  # fmt: skip
    out += _table(
        "Table 5 (paper's reading) — episodes until the training curve flattens",
        tests, trained, groups, lambda r: episodes_to_flatten(r["curve"]), None, "{:.0f}",
    )  # fmt: skip
    if heldout:
        out += _table(
            "Held-out motion families — average return on held-out seeds",
            heldout, [a for a in arms if any(k == (t, a) for t in heldout for k in groups)],
            groups, ev("mean_return"), None,
        )  # fmt: skip
    return "\n".join(out)
