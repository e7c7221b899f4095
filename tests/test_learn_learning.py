"""Real learning at small scale (short 100-step episodes, the paper's nets and batch).

Budget: about a minute on 2 cores. Margins were set from runs on seeds 0-2 (see
docs/performance.md); they are far below what those runs reached.
"""

from __future__ import annotations

from pathlib import Path

from mavtrack.evaluate import evaluate
from mavtrack.learn.export import policy_from_file
from mavtrack.learn.train import TrainConfig, Trainer
from mavtrack.policy import RandomPolicy

STEPS = 100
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
