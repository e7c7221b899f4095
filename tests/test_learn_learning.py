"""Real learning at small scale (short 100-step episodes, the paper's nets and batch).

Budget: about a minute on 2 idle cores. Margins were set from runs on seeds 0-2 (see
docs/performance.md); they are far below what those runs reached.
"""

from __future__ import annotations

import csv
from pathlib import Path

from mavtrack.evaluate import evaluate
from mavtrack.learn.export import policy_from_file
from mavtrack.learn.train import TrainConfig, Trainer
from mavtrack.policy import RandomPolicy

STEPS = 100
SEEDS = 3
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
        agent=dict(learning_starts=200),
    )
    Trainer(cfg).run()
    trained = evaluate(policy_from_file(tmp_path / "td3" / "policy.pt"), "train-1", **EVAL)
    random = evaluate(RandomPolicy(0), "train-1", **EVAL)
    # random: about -62 (never within 100 m); trained runs reached about +230.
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
        agent=dict(learning_starts=200, reset="episode"),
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
            agent=dict(learning_starts=0),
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
    # measured here (training modes of issue 8): with the hand-written backward, meta
    # +5.5 / -18.5 / +0.9, scratch -39.9 / -40.5 / -30.5, gaps 45 / 22 / 31; with autograd
    # (other float rounding, so another meta run), meta +39.1 / +109.3 / -24.3, scratch
    # -44.4 / -40.5 / -27.5, gaps 83 / 150 / 3. One member's gap is small while the mean is
    # large: the members' episodes differ, the spread with them. Were --init ignored, the
    # two arms would be the same run (same seeds, same warm-up) and every gap exactly 0.
    assert min(gaps) > 0, returns
    assert sum(gaps) / SEEDS > 20, returns
