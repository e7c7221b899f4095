"""The gymnasium env and the native vector env."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mavtrack
from mavtrack.env import TrackingEnv
from mavtrack.vector_env import TrackingVectorEnv
from sim.dynamics import Limits
from sim.tasks import BUILTIN_TASKS, get_task
from sim.tracking import ObservationScales, observation, unnormalise_observation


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
    """SB3's TD3 learns from the env's own transitions: its replay buffer holds exactly
    the episode a fresh env replays from the same seed and actions, and its actor moved."""
    sb3 = pytest.importorskip("stable_baselines3")
    import torch

    steps = 120
    model = sb3.TD3(
        "MlpPolicy",
        gym.make(mavtrack.ENV_ID, task="task2"),
        learning_starts=50,
        batch_size=32,
        policy_kwargs={"net_arch": [32, 32]},
        seed=0,
        device="cpu",
    )
    actor0 = [p.detach().clone() for p in model.actor.parameters()]
    model.learn(total_timesteps=steps)
    assert any(not torch.equal(a, b) for a, b in zip(actor0, model.actor.parameters(), strict=True))

    buf = model.replay_buffer
    assert buf.pos == steps
    env = gym.make(mavtrack.ENV_ID, task="task2")
    obs, _ = env.reset(seed=0)  # SB3 seeds its first reset with the model's seed
    for i in range(steps):
        np.testing.assert_array_equal(buf.observations[i, 0], obs, err_msg=f"obs at {i}")
        obs, reward, *_ = env.step(buf.actions[i, 0])
        np.testing.assert_array_equal(buf.next_observations[i, 0], obs, err_msg=f"next at {i}")
        assert buf.rewards[i, 0] == np.float32(reward), i


_LIMITS = Limits(speed_min=1.0, speed_max=11.0, accel_max=0.5, turn_rate_max=0.75)
"""UAV limits unlike the defaults in every field that scales an observation or action."""


def test_observations_are_normalised_by_the_tasks_uav_limits():
    task = dataclasses.replace(get_task("task1"), name="slow", uav_limits=_LIMITS)
    scales = ObservationScales(limits=_LIMITS)
    env = TrackingEnv(task)
    obs, info = env.reset(seed=0)
    assert info["uav"]["speed"] == 4.0
    assert obs[3] == pytest.approx(2 * (4.0 - 1.0) / 10.0 - 1.0)  # [1, 11] -> [-1, 1]
    rng = np.random.default_rng(0)
    for _ in range(30):
        obs, _, _, _, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        back = unnormalise_observation(obs, scales)
        assert back["speed"] == pytest.approx(info["uav"]["speed"], abs=1e-5)
        assert back["distance"] == pytest.approx(info["distance"], rel=1e-5)
    # Actions scale by the same limits (Eq. 5): full throttle adds accel_max per step.
    _, _, _, _, after = env.step(np.array([1.0, 1.0], dtype=np.float32))
    assert after["uav"]["speed"] == pytest.approx(min(info["uav"]["speed"] + 0.5, 11.0))
    assert after["uav"]["heading"] == pytest.approx(
        (info["uav"]["heading"] + 0.75 + np.pi) % (2 * np.pi) - np.pi
    )
    # The vector env, with tasks of both kinds in one batch, scales each by its own.
    venv = TrackingVectorEnv(tasks=[task, "task1", task])
    vobs, vinfo = venv.reset(seed=0)
    assert vinfo["uav"]["speed"].tolist() == [4.0, 4.0, 4.0]
    np.testing.assert_allclose(vobs[:, 3], [-0.4, -0.6, -0.4], rtol=1e-6)
    vobs, _, _, _, vinfo = venv.step(np.ones((3, 2), dtype=np.float32))
    np.testing.assert_allclose(vinfo["uav"]["speed"], [4.5, 6.0, 4.5])
    np.testing.assert_allclose(vobs[:, 3], [2 * 3.5 / 10 - 1, 2 * 6 / 20 - 1, 2 * 3.5 / 10 - 1])


@pytest.mark.parametrize("name", sorted(BUILTIN_TASKS))
def test_default_limit_tasks_observe_exactly_with_the_default_scales(name):
    """Built-in tasks use the default UAV limits, so their observations are bit for bit
    those of ``observation`` with its default scales (as before the limits fed it)."""
    env = TrackingEnv(name)
    assert env.task.uav_limits == Limits()
    obs, _ = env.reset(seed=4)
    rng = np.random.default_rng(4)
    for _ in range(50):
        expect = observation(env.world.uav, env.world.target)[0]
        np.testing.assert_array_equal(obs, expect)
        obs, *_ = env.step(rng.uniform(-1.2, 1.2, 2))


def test_docstring_example_runs():
    import doctest

    import mavtrack.env

    result = doctest.testmod(mavtrack.env, raise_on_error=False)
    assert result.attempted >= 4 and result.failed == 0
