"""Evolution strategies for the residual policy (mavtrack/learn/residual_es.py)."""

from pathlib import Path

import numpy as np
import pytest

from mavtrack.evaluate import rollout
from mavtrack.learn.residual_es import ESConfig, ESTrainer, centred_ranks, fitness
from mavtrack.residual import FEATURE_SETS, ResidualPolicy, load_residual
from sim.tasks import resolve_task


def _braking_policy(path: Path) -> Path:
    """A residual whose accel channel brakes hard everywhere: far below pursuit."""
    f = FEATURE_SETS["rich"]
    rng = np.random.default_rng(0)
    w = [rng.normal(0, 0.3, (f, 16)), np.zeros(16), np.zeros((16, 2)), np.array([0.0, -2.0])]
    return ResidualPolicy(w, (0.05, 1.0), "rich").save(path)


def _config(tmp_path: Path, init: Path, **kw) -> ESConfig:
    base = dict(
        tasks=("train",),
        out=str(tmp_path / "run"),
        max_steps=80,
        episodes=4,
        pairs=6,
        sigma=0.1,
        lr=0.1,
        generations=10,
        eval_every=5,
        val_episodes=1,
        init=str(init),
    )
    base.update(kw)
    return ESConfig(**base)


def test_batched_scores_are_the_evaluator_returns(tmp_path: Path):
    tr = ESTrainer(_config(tmp_path, _braking_policy(tmp_path / "b.npz")))
    task = resolve_task("train-2")
    got = tr.scores(tr.theta[None], [task, task], [11, 12])[0]
    want = rollout(tr.policy(), task, [11, 12], 80).rewards.sum(axis=0)
    np.testing.assert_allclose(got, want, atol=1e-3)


def test_fitness_weighs_every_episode_alike():
    # Candidate 1 gains a point on two episodes; candidate 2 gains 10 on the third alone.
    r = np.array([[0.0, 0.0, 1000.0], [1.0, 1.0, 1000.0], [0.0, 0.0, 1010.0]])
    assert np.argmax(fitness(r, "mean")) == 2
    assert np.argmax(fitness(r, "zscore")) == 1
    np.testing.assert_allclose(centred_ranks(np.array([3.0, 1.0, 2.0])), [0.5, -0.5, 0.0])
    with pytest.raises(ValueError, match="fitness"):
        fitness(r, "median")


def test_es_learns_away_a_bad_residual(tmp_path: Path):
    tr = ESTrainer(_config(tmp_path, _braking_policy(tmp_path / "b.npz")))
    result = tr.run()
    rows = (tmp_path / "run" / "metrics.csv").read_text().splitlines()
    first = float(rows[2].split(",")[1])  # row 0: header, row 1: the start's validation
    tasks = [resolve_task(f"train-{i}") for i in (1, 2, 3, 4)]
    seeds = [123_456, 123_457, 123_458, 123_459]
    start = ESTrainer(_config(tmp_path / "s", tmp_path / "b.npz"))
    before = start.scores(start.theta[None], tasks, seeds).mean()
    after = tr.scores(tr.theta[None], tasks, seeds).mean()
    assert after > before + 20.0, (before, after, first)
    assert result["generations"] == 10 and result["best_val_gain"] > -np.inf
    best = load_residual(tmp_path / "run" / "best.npz")
    assert best.meta["algo"] == "residual-es" and best.meta["generations"] in (0, 5, 10)


def test_resume_continues_exactly_where_the_run_stopped(tmp_path: Path):
    init = _braking_policy(tmp_path / "b.npz")
    straight = ESTrainer(_config(tmp_path / "a", init, generations=4))
    straight.run()
    ESTrainer(_config(tmp_path / "b", init, generations=2)).run()
    with pytest.raises(ValueError, match="already holds a run"):
        ESTrainer(_config(tmp_path / "b", init, generations=4))
    resumed = ESTrainer(_config(tmp_path / "b", init, generations=4), resume=True)
    assert resumed.generation == 2
    resumed.run()
    np.testing.assert_array_equal(resumed.theta, straight.theta)
    with pytest.raises(ValueError, match="does not exist"):
        ESTrainer(_config(tmp_path / "c", init), resume=True)


def test_a_folder_in_use_is_refused(tmp_path: Path):
    import fcntl

    cfg = _config(tmp_path, _braking_policy(tmp_path / "b.npz"), generations=1)
    (tmp_path / "run").mkdir()
    with (tmp_path / "run" / "lock").open("w") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        with pytest.raises(ValueError, match="in use"):
            ESTrainer(cfg).run()


def test_widening_to_history_features_keeps_the_policy_and_the_features_tell_targets_apart(
    tmp_path: Path,
):
    init = _braking_policy(tmp_path / "b.npz")
    rich = ESTrainer(_config(tmp_path / "r", init))
    wide = ESTrainer(_config(tmp_path / "h", init, widen_to="history"))
    assert wide.config.feature_set == "history" and wide.dim == rich.dim + 2 * 16
    tasks, seeds = [resolve_task("train-3"), resolve_task("cv")], [5, 6]
    np.testing.assert_array_equal(
        wide.scores(wide.theta[None], tasks, seeds), rich.scores(rich.theta[None], tasks, seeds)
    )
    # The history statistics: large for a target that re-draws its heading every step.
    from mavtrack.pursuit import PursuitPolicy
    from mavtrack.residual import TargetVelocity
    from mavtrack.vector_env import TrackingVectorEnv

    env = TrackingVectorEnv(tasks=tasks, max_steps=100)
    obs, _ = env.reset(seed=seeds)
    pursuit, vel = PursuitPolicy(), TargetVelocity()
    pursuit.reset(2)
    vel.reset(2)
    for _ in range(100):
        vel.update(obs)
        obs, *_ = env.step(pursuit.act(obs))
    random_target, straight = vel.history
    assert random_target[0] > 5 * straight[0] and np.isfinite(vel.history).all()
    again = wide.policy().save(tmp_path / "wide.npz")
    with pytest.raises(ValueError, match="only rich"):
        ESTrainer(_config(tmp_path / "x", again, widen_to="history"))
