"""The residual policy (mavtrack/residual.py), its trainer, and the shipped policy's guard."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from mavtrack.evaluate import rollout
from mavtrack.learn.residual_td3 import ResidualConfig, ResidualTrainer, wide_pool
from mavtrack.policy import load_policy
from mavtrack.pursuit import PursuitPolicy
from mavtrack.residual import FEATURE_SETS, ResidualPolicy, TargetVelocity, load_residual
from mavtrack.vector_env import TrackingVectorEnv
from sim.motion_stats import same_motion
from sim.tasks import TEST_TASKS, resolve_task

SEEDS = [1_000_000_000, 1_000_000_001]


def _zero_policy(kind: str = "rich") -> ResidualPolicy:
    f = FEATURE_SETS[kind]
    w = [np.zeros((f, 8)), np.zeros(8), np.zeros((8, 2)), np.zeros(2)]
    return ResidualPolicy(w, 0.3, kind)


def test_zero_residual_is_pursuit():
    task = resolve_task("evasive")
    a = rollout(_zero_policy(), task, SEEDS, steps=150)
    b = rollout(PursuitPolicy(), task, SEEDS, steps=150)
    np.testing.assert_array_equal(a.actions, b.actions)


def test_target_velocity_is_exact_outside_the_arena_box():
    env = TrackingVectorEnv(num_envs=2, task="evasive")
    obs, _ = env.reset(seed=SEEDS)
    pursuit, vel = PursuitPolicy(), TargetVelocity(smoothing=1.0)
    pursuit.reset(2)
    vel.reset(2)
    vel.update(obs)
    outside = 0
    for _ in range(400):
        obs, *_ = env.step(pursuit.act(obs))
        v = vel.update(obs)
        tgt = env.world.target
        true = np.stack([tgt[:, 3] * np.sin(tgt[:, 2]), tgt[:, 3] * np.cos(tgt[:, 2])], -1)
        assert np.abs(v - true).max() < 1e-2
        outside += int((np.abs(obs[:, :2]) >= 1.0).any())
    assert outside > 50  # the chase leaves the +-2500 m box, where x, y clip


def test_save_load_and_load_policy(tmp_path: Path):
    pol = _zero_policy("eq4")
    path = pol.save(tmp_path / "p.npz", {"note": "x"})
    back = load_policy(str(path))
    assert isinstance(back, ResidualPolicy) and back.feature_set == "eq4"
    assert back.meta["note"] == "x"
    back.scale = np.array([0.1, 0.2], dtype=np.float32)  # the loaded meta must not win
    assert load_residual(back.save(tmp_path / "q.npz")).scale.tolist() == pytest.approx([0.1, 0.2])
    bad = tmp_path / "bad.npz"
    np.savez(bad, meta=np.array(json.dumps({"format": "mavtrack-residual-policy", "version": 99})))
    with pytest.raises(ValueError, match="newer"):
        load_residual(bad)
    with pytest.raises(ValueError, match="inputs"):
        ResidualPolicy([np.zeros((5, 2)), np.zeros(2)], 0.3, "rich")


def test_wide_training_tasks_have_no_test_motion():
    pool, _ = wide_pool(8, seed=0)
    assert len(pool) == 8 and all(t.motion.name == "paper" for t in pool)
    assert not any(same_motion(t, resolve_task(n)) for t in pool for n in TEST_TASKS)


def test_trainer_runs_starts_at_pursuit_and_writes_policies(tmp_path: Path):
    cfg = ResidualConfig(
        out=str(tmp_path / "run"),
        rounds=2,
        envs=2,
        max_steps=100,
        learning_starts=100,
        actor_starts=300,
        eval_every=2,
        val_episodes=1,
        pool_size=4,
        hidden=(16, 16),
    )
    torch.set_flush_denormal(False)
    assert (torch.tensor([1e-39]) * 1.0).item() != 0.0
    tr = ResidualTrainer(cfg)
    # subnormals flushed, as in mavtrack train: an input reads as 0 (DAZ), a product too (FTZ)
    assert tr.flush_denormal and (torch.tensor([1e-39]) * 1.0).item() == 0.0
    assert (torch.tensor([1e-30]) * torch.tensor([1e-10])).item() == 0.0
    first = tr.policy()
    task = resolve_task("train-1")
    np.testing.assert_array_equal(
        rollout(first, task, SEEDS, steps=50).actions,
        rollout(PursuitPolicy(), task, SEEDS, steps=50).actions,
    )
    out = tr.run()
    assert out["updates"] > 0
    for name in ("best.npz", "final.npz"):
        pol = load_policy(str(tmp_path / "run" / name))
        assert pol.meta["algo"] == "residual-td3" and pol.meta["episodes"] == 4
    assert (tmp_path / "run" / "metrics.csv").read_text().count("\n") == 3


POLICIES = Path(__file__).resolve().parent.parent / "policies"


def _auto_learned() -> set[tuple[str, str]]:
    """(policy, task) for every task where ``--policy auto`` flies a learned policy."""
    import tomllib

    data = tomllib.loads((POLICIES / "defaults.toml").read_text(encoding="utf-8"))
    return {(name, task) for task, name in data["tasks"].items()}


GUARDED = {
    # (policy, task): (margin over pursuit, seeds of 8 allowed below). Set from the
    # validation seeds 10^9 ... 10^9+7 (mean differences +7.0, +10.1, +11.1, +11.9, +24.2
    # and +444.6; 0, 0, 0, 0, 2 and 0 seeds below), at about half the margin.
    ("residual-es", "task2"): (3.0, 1),
    ("residual-es", "cv"): (4.0, 1),
    ("residual-es", "circle"): (4.0, 1),
    ("residual-es", "weave"): (5.0, 1),
    ("residual-es", "stop-and-go"): (8.0, 3),
    ("residual-pursuit", "evasive"): (200.0, 1),
}


def test_the_guard_covers_every_task_auto_flies_a_learned_policy_on():
    assert _auto_learned() == set(GUARDED)


@pytest.mark.parametrize(("name", "task"), sorted(GUARDED))
def test_shipped_policy_still_clears_pursuit_on_validation_seeds(name, task):
    """Regression guard (not timed): where ``--policy auto`` flies a shipped residual
    (policies/defaults.toml), it still beats pursuit, on validation seeds that training
    never drew (never the sealed test block)."""
    margin, below = GUARDED[(name, task)]
    seeds = [1_000_000_000 + i for i in range(8)]
    t = resolve_task(task)
    mine = rollout(load_policy(str(POLICIES / f"{name}.npz")), t, seeds).rewards.sum(axis=0)
    base = rollout(PursuitPolicy(), t, seeds).rewards.sum(axis=0)
    assert int((mine < base).sum()) <= below
    assert mine.mean() >= base.mean() + margin
