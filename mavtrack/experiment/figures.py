"""The paper's figures from an experiment folder (matplotlib, PNG), and a replay per task.

- ``curves_{task}.png``: training return per episode, mean with a ±1 sample-std band
  over trials, per learner, the multi-task TD3 control included (Figs. 8/10/12);
- ``trajectory_{task}.png``: the UAV's and the target's paths of the task's best
  fine-tuned policy on the first evaluation seed, beside pursuit (Figs. 7a/9a/11a);
- ``distance_{task}.png``: the distance per step of the same episodes (Figs. 7b/9b/11b);
- ``best_{task}.rrd``: a Rerun replay of the best policy's evaluation episodes.

"Best" is the trial whose final policy has the highest mean evaluation return.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mavtrack.experiment.report import ARM_NAMES, load_summary
from mavtrack.metrics import moving_average

COLORS = {
    "meta-td3": "tab:red",
    "mt-td3": "tab:purple",
    "td3": "tab:blue",
    "ddpg": "tab:green",
    "pursuit": "black",
}


def _best(rows: list[dict[str, Any]], task: str, arm: str) -> dict[str, Any] | None:
    cands = [r for r in rows if r["task"] == task and r["arm"] == arm]
    return max(cands, key=lambda r: r["eval"]["mean_return"]) if cands else None


def _policy_spec(exp: Path, row: dict[str, Any]) -> str:
    ckpt = exp / row["job"] / "checkpoint.pt"
    return f"{ckpt}#{row['trial']}" if row["job"].endswith("/s") else str(ckpt)


def make_figures(exp: str | Path, out: str | Path, window: int = 10) -> list[Path]:
    """Write every figure of the experiment in ``exp`` to ``out``; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mavtrack.evaluate import evaluate
    from mavtrack.policy import load_policy
    from mavtrack.recording import record_eval
    from sim.tasks import resolve_task

    exp, out = Path(exp), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = load_summary(exp)
    rows = summary["rows"]
    seed = rows[0]["eval_seeds"][0]
    written: list[Path] = []
    for task in summary["spec"]["test_tasks"]:
        fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=110)
        for arm in ("meta-td3", "mt-td3", "td3", "ddpg"):
            curves = [r["curve"] for r in rows if r["task"] == task and r["arm"] == arm]
            curves = [c for c in curves if len(c) >= window]
            if not curves:
                continue
            n = min(len(c) for c in curves)
            ma = np.stack([moving_average(c[:n], window) for c in curves])
            x = np.arange(window, n + 1)
            mean = ma.mean(0)
            std = ma.std(0, ddof=1) if len(curves) > 1 else np.zeros_like(mean)
            ax.plot(x, mean, color=COLORS[arm], label=f"{ARM_NAMES[arm]} ({len(curves)} trials)")
            ax.fill_between(x, mean - std, mean + std, color=COLORS[arm], alpha=0.2)
        ref = [r for r in rows if r["task"] == task and r["arm"] == "pursuit"]
        if ref:
            ax.axhline(ref[0]["eval"]["mean_return"], color="black", ls="--", lw=1,
                       label="pursuit (evaluation)")  # fmt: skip
        ax.set(xlabel="training episode", ylabel=f"return ({window}-episode mean)", title=task)
        ax.legend(fontsize=7, loc="lower right")
        fig.tight_layout()
        written.append(out / f"curves_{task}.png")
        fig.savefig(written[-1])
        plt.close(fig)

        best = _best(rows, task, "meta-td3") or _best(rows, task, "td3")
        runs = []
        if best is not None:
            pol = load_policy(_policy_spec(exp, best))
            res = evaluate(pol, task, episodes=summary["spec"]["eval_episodes"], seed=seed,
                           keep_rollout=True)  # fmt: skip
            written.append(record_eval(out / f"best_{task}.rrd", res))
            runs.append((ARM_NAMES[best["arm"]], COLORS[best["arm"]], res.rollout))
        pursuit = load_policy("pursuit", task=resolve_task(task))
        base = evaluate(pursuit, task, episodes=1, seed=seed, keep_rollout=True)
        runs.append(("pursuit", COLORS["pursuit"], base.rollout))
        fig, ax = plt.subplots(figsize=(5.2, 5.2), dpi=110)
        for i, (name, color, ro) in enumerate(runs):
            ax.plot(ro.uav[:, 0, 0], ro.uav[:, 0, 1], color=color, lw=1.2, label=f"UAV, {name}")
            if i == 0:
                ax.plot(ro.target[:, 0, 0], ro.target[:, 0, 1], color="tab:orange", lw=1.2,
                        label="target")  # fmt: skip
        ax.set(
            xlabel="x east, m", ylabel="y north, m", title=f"{task}, seed {seed}", aspect="equal"
        )
        ax.legend(fontsize=7)
        fig.tight_layout()
        written.append(out / f"trajectory_{task}.png")
        fig.savefig(written[-1])
        plt.close(fig)

        fig, ax = plt.subplots(figsize=(6.4, 3.2), dpi=110)
        for name, color, ro in runs:
            ax.plot(
                np.arange(1, len(ro.distances) + 1), ro.distances[:, 0], color=color, label=name
            )
        ax.axhline(100, color="gray", ls=":", lw=1, label="D = 100 m")
        ax.set(xlabel="step", ylabel="distance, m", title=f"{task}, seed {seed}", yscale="log")
        ax.legend(fontsize=7)
        fig.tight_layout()
        written.append(out / f"distance_{task}.png")
        fig.savefig(written[-1])
        plt.close(fig)
    return written
