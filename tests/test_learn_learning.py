"""Real learning at small scale (short 100-step episodes, 128 x 128 nets, the paper's batch).

The budgets are counted in episodes, never in seconds: a slower CPU takes longer and
learns the same. 128-unit hidden layers (the paper's are 256) cost a quarter of the
multiply-adds and learn as surely at this scale; 64 units did not (TD3 on train-1 reached
-3 and +104 on seeds 0 and 1). About 30 s (TD3) and 55 s (Meta-TD3 + fine-tuning) of CPU
on an AMD EPYC in fp32. Margins were set from runs on seeds 0-2 (listed in each test);
every seed clears them.
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from mavtrack.evaluate import evaluate
from mavtrack.learn.export import policy_from_file
from mavtrack.learn.train import TrainConfig, Trainer
from mavtrack.policy import RandomPolicy

pytestmark = pytest.mark.timeout(1200)  # a hang guard only: the budgets are episodes

STEPS = 100
SEEDS = 3
HIDDEN = (128, 128)
BF16 = False
"""bf16 off in every run: the margins were measured in fp32, which every CPU runs natively
(bf16, the default on AMX machines, is another float realisation; tools/bench_train.py
--sections bf16 compares the two)."""
EVAL = dict(episodes=10, seed=500, steps=STEPS)


def test_td3_beats_random_on_a_short_task(tmp_path: Path) -> None:
    cfg = TrainConfig(
        algo="td3",
        tasks=("train-1",),
        episodes=40,
        max_steps=STEPS,
        seed=0,
        out=str(tmp_path / "td3"),
        checkpoint_every=100,
        agent=dict(learning_starts=200, hidden=HIDDEN, bf16=BF16),
    )
    Trainer(cfg).run()
    trained = evaluate(policy_from_file(tmp_path / "td3" / "policy.pt"), "train-1", **EVAL)
    random = evaluate(RandomPolicy(0), "train-1", **EVAL)
    # random: -63 (never within 100 m); trained runs (seeds 0, 1, 2) reached +141, +256 and
    # +259, every evaluation episode captured.
    assert trained.summary["mean_return"] > random.summary["mean_return"] + 150
    assert trained.summary["capture_rate"] >= 0.8


RELATED_TASK = """
name = "related"
description = "a motion near train-2 (c = +0.09), from a new start"
seed = 77
[uav]
x = 0.0
y = -100.0
speed = 4.0
[target]
x = -150.0
y = 150.0
speed = 3.0
[motion]
model = "paper"
accel_mean = 0.03
accel_sigma = 0.1
turn_mean = 0.1
turn_sigma = 2.0
"""


def test_fine_tune_from_meta_checkpoint_starts_better(tmp_path: Path) -> None:
    """Meta-TD3 on train-1..5, then TD3 on a new related task from the meta-checkpoint vs
    from random init: same budget (the first 2 episodes), same warm-up (none: both act
    with their initial policy plus noise and update from the first step), three seeds
    each (``num_seeds=3``: three independent agents, one per member, in both arms)."""
    meta = TrainConfig(
        algo="meta-td3",
        episodes=20,
        max_steps=STEPS,
        seed=0,
        out=str(tmp_path / "meta"),
        checkpoint_every=100,
        # the per-episode reset reading (docs/algorithm.md): steadier at this tiny scale
        agent=dict(learning_starts=200, reset="episode", hidden=HIDDEN, bf16=BF16),
    )
    ckpt = Trainer(meta).run()
    task = tmp_path / "related.toml"
    task.write_text(RELATED_TASK)
    returns: dict[str, list[float]] = {}
    for name, init in (("meta", str(ckpt)), ("scratch", None)):
        cfg = TrainConfig(
            algo="td3",
            tasks=(str(task),),
            episodes=2,
            max_steps=STEPS,
            seed=1,
            num_seeds=SEEDS,
            out=str(tmp_path / f"ft-{name}"),
            init=init,
            agent=dict(learning_starts=0, hidden=HIDDEN, bf16=BF16),
        )
        Trainer(cfg).run()
        with (tmp_path / f"ft-{name}" / "metrics.csv").open(newline="") as f:
            rows = list(csv.DictReader(f))
        assert len(rows) == 2 * SEEDS
        returns[name] = [
            sum(float(r["return"]) for r in rows if int(r["member"]) == j) / 2 for j in range(SEEDS)
        ]
    print("mean return of the first 2 episodes per seed:", returns)
    gaps = [m - s for m, s in zip(returns["meta"], returns["scratch"], strict=True)]
    # measured (fp32, meta seed s, fine-tuning seed s + 1, for s = 0, 1, 2): gaps
    # 52 / 8 / 88, 11 / 27 / 13 and 48 / 96 / 75 (means 50, 17, 73); the scratch arm's
    # members -55 to -40. One member's gap is small while the mean is large: the members'
    # episodes differ, the spread with them. Were --init ignored, the two arms would be the
    # same run (same seeds, same warm-up) and every gap exactly 0.
    assert min(gaps) > 0, returns
    assert sum(gaps) / SEEDS > 10, returns
