"""The gymnasium env and the native vector env."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mavtrack
from mavtrack.env import TrackingEnv
from mavtrack.vector_env import TrackingVectorEnv


def _run(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, _term, _trunc, info = env.step(a)
        out.append(np.concatenate([obs, [r, info["distance"]]]))
    return np.concatenate(out)


def test_env_checker_passes():
    check_env(gym.make(mavtrack.ENV_ID).unwrapped)
    check_env(TrackingEnv("weave"))


def test_registered_env_truncates_at_400_and_never_terminates():
    env = gym.make(mavtrack.ENV_ID, task="task2")
    env.reset(seed=3)
    for t in range(400):
        _, _, term, trunc, info = env.step(env.action_space.sample())
        assert not term
        assert trunc == (t == 399)
    assert info["t"] == 400


def test_same_seed_same_episode_different_seed_differs():
    acts = np.random.default_rng(0).uniform(-1, 1, (60, 2)).astype(np.float32)
    a = _run(TrackingEnv("task1"), 5, acts)
    b = _run(TrackingEnv("task1"), 5, acts)
    c = _run(TrackingEnv("task1"), 6, acts)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_info_carries_physics_consistent_with_eq1():
    env = TrackingEnv("task1")
    _, info = env.reset(seed=0)
    u0 = info["uav"]
    _, _, _, _, info = env.step(np.array([0.5, 1.0], dtype=np.float32))
    u1 = info["uav"]
    heading = u0["heading"] + 0.5 * 3.0
    speed = u0["speed"] + 2.0
    assert u1["heading"] == pytest.approx(heading)
    assert u1["speed"] == pytest.approx(speed)
    assert u1["x"] == pytest.approx(u0["x"] + speed * np.sin(heading))
    assert u1["y"] == pytest.approx(u0["y"] + speed * np.cos(heading))
    d = np.hypot(info["target"]["x"] - u1["x"], info["target"]["y"] - u1["y"])
    assert info["distance"] == pytest.approx(d)
    assert {"r_d", "r_psi", "r_e"} <= set(info)


def test_reset_option_switches_task():
    env = TrackingEnv("task1")
    _, info = env.reset(seed=0, options={"task": "task3"})
    assert info["task"] == "task3"
    assert info["uav"]["x"] == -800.0


def test_vector_env_matches_single_envs_step_for_step():
    n, steps = 4, 450  # crosses an episode boundary (autoreset NEXT_STEP)
    rng = np.random.default_rng(1)
    acts = rng.uniform(-1, 1, (steps, n, 2)).astype(np.float32)
    venv = TrackingVectorEnv(num_envs=n, task="task2")
    sync = gym.vector.SyncVectorEnv([lambda: gym.make(mavtrack.ENV_ID, task="task2")] * n)
    o1, _ = venv.reset(seed=10)
    o2, _ = sync.reset(seed=10)
    np.testing.assert_allclose(o1, o2)
    for t in range(steps):
        r1 = venv.step(acts[t])
        r2 = sync.step(acts[t])
        np.testing.assert_allclose(r1[0], r2[0], err_msg=f"obs at {t}")
        np.testing.assert_allclose(r1[1], r2[1], err_msg=f"reward at {t}")
        np.testing.assert_array_equal(r1[2], r2[2])
        np.testing.assert_array_equal(r1[3], r2[3])
        np.testing.assert_allclose(r1[4]["distance"], r2[4]["distance"])


def test_vector_env_per_env_tasks_and_make_vec():
    venv = gym.make_vec(mavtrack.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (3, 6)
    mixed = TrackingVectorEnv(tasks=["train-1", "train-4", "cv"])
    obs, _info = mixed.reset(seed=0)
    assert [t.name for t in mixed.tasks] == ["train-1", "train-4", "cv"]
    single = TrackingEnv("cv")
    o, _ = single.reset(seed=2)
    np.testing.assert_allclose(obs[2], o)


def test_nan_action_is_rejected():
    env = TrackingEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0], dtype=np.float32))


def test_stable_baselines3_trains_on_the_registered_env_unchanged():
    sb3 = pytest.importorskip("stable_baselines3")
    env = gym.make(mavtrack.ENV_ID)
    model = sb3.TD3(
        "MlpPolicy",
        env,
        learning_starts=50,
        batch_size=32,
        policy_kwargs={"net_arch": [32, 32]},
        seed=0,
        device="cpu",
    )
    model.learn(total_timesteps=120)
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert env.action_space.contains(action)


def test_docstring_example_runs():
    import doctest

    import mavtrack.env

    result = doctest.testmod(mavtrack.env, raise_on_error=False)
    assert result.attempted >= 4 and result.failed == 0
